"""Closed loop with the shipped ONNX models: every paper background, with and without occlusions.

The camera runs at 25 Hz with dead reckoning here to keep CI short; the full-rate runs (50 Hz,
60 s horizon) are in ``sourceseek reproduce`` and benchmarks/RESULTS.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.config import PAPER_BACKGROUNDS
from sourceseek.world.scenario import paper_scenario

SCENE = paper_scenario()
SLOW = pytest.mark.slow  # `pytest -m "not slow"` keeps one camera-in-the-loop run: grassland, clean


@pytest.mark.parametrize("occlusion", [False, pytest.param(True, marks=SLOW)], ids=["clean", "occluded"])
@pytest.mark.parametrize("background", [pytest.param(b, marks=() if b == "grassland" else SLOW)
                                        for b in PAPER_BACKGROUNDS])
def test_hybrid_perception_in_the_loop_reaches_without_collision(background, occlusion):
    opts = LoopOptions(detector="hybrid", camera_rate_hz=25.0, background=background, occlusion=occlusion, seed=1)
    r = run_closed_loop(SCENE, options=opts)
    s = r.summary()
    assert s["reached"], s
    assert not s["collided"], s
    assert s["min_clearance_px"] > 0
    assert s["frames"] > 100
    # every frame went through a detector the ECA chose, and each was timed
    assert sum(s["frames_per_model"].values()) + s["frames_out_of_view"] == s["frames"]
    assert set(s["frames_per_model"]) <= {"yolo", "rtdetr"}
    assert s["mean_ms_per_frame"] > 0
    # the estimates the controller accepted are accurate (gross errors were gated and counted)
    assert s["perception_rmse_accepted_px"] < (1.5 if occlusion else 0.6), s
    assert s["perception_rmse_px"] >= s["perception_rmse_accepted_px"]
    assert s["frames_without_estimate"] < 0.2 * s["frames"]


@pytest.mark.slow
@pytest.mark.parametrize("detector", ["yolo", "rtdetr", "oracle"])
def test_single_models_and_oracle_selector_in_the_loop(detector):
    opts = LoopOptions(detector=detector, camera_rate_hz=25.0, background="grassland", seed=2)
    s = run_closed_loop(SCENE, options=opts).summary()
    assert s["reached"] and not s["collided"], s
    if detector != "oracle":
        assert set(s["frames_per_model"]) == {detector}
    assert s["perception_rmse_px"] < 0.6


@pytest.mark.slow
def test_sourceseek_run_with_no_arguments_writes_its_files(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "sourceseek.cli", "run", "--no-progress"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (out,) = list((tmp_path / "runs").iterdir())
    for f in ("summary.json", "trajectory.png", "xy_vs_time.png", "camera.gif", "arc.npz", "frames.npz"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    s = json.loads((out / "summary.json").read_text())
    for key in ("reached", "collided", "time_to_source_s", "min_clearance_px", "jumps", "frames",
                "frames_without_estimate", "frames_per_model", "perception_rmse_px", "mean_ms_per_frame",
                "wall_time_s"):
        assert key in s, key
    assert s["reached"] and not s["collided"]
    assert s["detector"] == "hybrid" and s["background"] == "grassland"
    frames = np.load(out / "frames.npz")
    assert frames["t"].size == s["frames"]


def test_a_motion_blurred_frame_is_estimated_at_the_mid_exposure_position():
    # With motion blur (8 ms) the loop renders the robot streaked along its actual velocity over the exposure
    # that ends at the frame, labels the frame with the mid-exposure position (4 ms old) and measures the
    # detector's error against that label; the clean camera labels with the position at the frame.
    blurred = SCENE.replace(degrade=SCENE.degrade.with_text("motion_blur=8ms"))
    out = {}
    for name, sc in (("clean", SCENE), ("blur", blurred)):
        r = run_closed_loop(sc, options=LoopOptions(detector="yolo", loop="paper"), t_final=2.0)
        fa, sol = r.frame_arrays(), r.sim.solution
        at_frame = r.sim.position_px[np.searchsorted(sol.t, fa["t"] - 1e-12)]  # p(t_k) on the arc
        ok = fa["had_estimate"]
        out[name] = (fa, at_frame, ok, r.summary())
    fa, at_frame, ok, s = out["clean"]
    np.testing.assert_array_equal(fa["true_px"], at_frame)
    assert "label_delay_ms" not in s["measurement"] and np.isnan(fa["velocity_px_s"]).all()
    fa, at_frame, ok, s = out["blur"]
    assert s["measurement"]["label_delay_ms"] == pytest.approx(4.0) and ok.sum() > 30
    shift = np.hypot(*(fa["true_px"] - at_frame).T)
    assert np.all((shift > 1.2) & (shift < 2.6))  # |u| x 4 ms, |u| >= a omega = 400 px/s
    # the record keeps the velocity each frame was rendered with, so the animation re-renders it as taken
    np.testing.assert_allclose(at_frame - fa["velocity_px_s"] * 0.004, fa["true_px"], atol=1e-9)
    e_label = np.hypot(*(fa["measured_px"] - fa["true_px"]).T)[ok]
    e_at_frame = np.hypot(*(fa["measured_px"] - at_frame).T)[ok]
    assert e_label.mean() < 0.35 * e_at_frame.mean()  # the detector finds the streak's centre: the label
    assert s["perception_rmse_px"] == pytest.approx(float(np.sqrt(np.mean(e_label ** 2))))
