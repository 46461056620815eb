"""The flat public API: ``import sourceseek as ss`` is light, every name resolves to the object of its
home module, and the result objects have summary(), plot() and to_pandas()."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import numpy as np
import pytest

import sourceseek as ss


def test_import_is_light_and_torch_free():
    code = ("import sys, sourceseek as ss; ss.__version__; ss.config.POSITION_SOURCES; "
            "heavy = [m for m in ('numpy', 'torch', 'onnxruntime', 'matplotlib', 'ultralytics') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_flat_name_is_its_home_modules_object():
    for name, home in ss._API.items():
        assert getattr(ss, name) is getattr(importlib.import_module(home), name), name
    assert set(ss._API) <= set(dir(ss)) and set(ss._API) <= set(ss.__all__)
    with pytest.raises(AttributeError, match="no attribute 'simulated'"):
        ss.simulated  # noqa: B018
    # the names the README promises, by their deep paths
    from sourceseek.closedloop.camera import run_closed_loop
    from sourceseek.hybrid import HybridSystem, solve
    from sourceseek.perception.estimators import load_estimator
    from sourceseek.world.scenario import load_scenario
    assert (ss.run_closed_loop, ss.solve, ss.HybridSystem, ss.load_estimator, ss.load_scenario) == \
        (run_closed_loop, solve, HybridSystem, load_estimator, load_scenario)


def test_simulation_result_summary_plot_and_pandas():
    import matplotlib
    matplotlib.use("Agg")
    res = ss.simulate(ss.paper_scenario(), t_final=2.0)
    s = res.summary()
    json.dumps(s)
    df = res.to_pandas()
    assert len(df) == res.t.size and {"t", "x_px", "y_px", "q", "clearance_px"} <= set(df.columns)
    np.testing.assert_allclose(df["x_px"].to_numpy(), res.position_px[:, 0])
    assert df["clearance_px"].min() == pytest.approx(s["min_clearance_px"])
    ax = res.plot()
    assert ax.get_xlim() == (0.0, 100.0)


def test_closed_loop_result_summary_plot_and_pandas():
    import matplotlib
    matplotlib.use("Agg")
    opts = ss.LoopOptions(detector="noisy", camera_rate_hz=20.0)
    loop = ss.run_closed_loop(ss.paper_scenario(), options=opts, t_final=1.0)
    s = loop.summary()
    frames = loop.to_pandas("frames")
    assert len(frames) == s["frames"] == 21  # t = 0, 0.05, ..., 1.0
    assert {"t", "true_px_x", "true_px_y", "measured_px_x", "had_estimate"} <= set(frames.columns)
    assert int((~frames["had_estimate"]).sum()) == s["frames_without_estimate"]
    arc = loop.to_pandas()
    assert {"p_hat_x_px", "p_hat_y_px"} <= set(arc.columns) and len(arc) == loop.sim.t.size
    loop.plot()
    loop.plot("xy")
    with pytest.raises(ValueError, match="frames"):
        loop.to_pandas("frame")
