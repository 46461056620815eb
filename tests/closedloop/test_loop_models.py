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
