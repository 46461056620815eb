"""The vectorised lockstep driver with a motion-blurred camera (the ``mild`` preset: 5 ms exposure, the label at
mid-exposure, 2.5 ms old) and with the ``paper`` loop preset gives the standard loop's runs on the same seeds."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.experiments.sweep_rows import execute_one
from sourceseek.experiments.sweep_run import execute_runs
from sourceseek.experiments.sweep_spec import build_spec, plan_runs

# starts near the source so that the runs reach within the short horizon (measured: robust mild 3.05 s and
# 4.87 s, paper mild 6.03 s and 6.92 s, paper clean 5.01 s and 9.51 s); one start of each case passes the obstacle's
# covering (mode switches: 107 robust mild from (70, 30), 10 paper mild from (80, 40), 81 paper clean from
# (74, 42)), so the jump path is compared too
CASES = {
    "robust-mild": ("robust", "mild", [[82.0, 18.0], [70.0, 30.0]], 5.0),
    "paper-mild": ("paper", "mild", [[82.0, 18.0], [80.0, 40.0]], 7.5),
    "paper-clean": ("paper", "clean", [[82.0, 18.0], [74.0, 42.0]], 10.0),
}


def _runs(loop: str, degrade: str, starts, t_final: float, **fast):
    spec = build_spec({"sweep": {"name": "blur", "seed": 3, "t_final": t_final, "fast": True, "lockstep": len(starts),
                                 "roi": False, **fast},
                       "options": {"detector": "hybrid", "loop": loop}, "scenario": {"degrade.preset": degrade},
                       "axes": {"start": {"values": starts}}})
    return plan_runs(spec)


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c == "paper-clean" else c for c in CASES])
def test_the_vectorised_driver_gives_the_standard_loop_with_motion_blur_and_the_paper_loop(case):
    loop, degrade, starts, t_final = CASES[case]
    runs = _runs(loop, degrade, starts, t_final)
    fast = execute_runs([r.to_dict() for r in runs])
    std = [execute_one(r) for r in runs]  # the same RunSpecs: the same renderer seeds (the camera noise)
    delay_ms = 2.5 if degrade == "mild" else None
    assert all(a["reached"] for a in std)  # the comparison covers the time to source
    assert any(a["jumps"] > 0 for a in std)
    for a, b in zip(std, fast):
        assert a["status"] == b["status"] == "ok", (a.get("error"), b.get("error"))
        assert b["fast.driver"] == "vector" and "fast.fallback" not in b
        assert a["loop.preset"] == b["loop.preset"] == loop
        assert a.get("measurement.label_delay_ms") == b.get("measurement.label_delay_ms") == delay_ms
        for k in ("start_x_px", "start_y_px", "reached", "collided", "termination", "frames",
                  "frames_without_estimate", "frames_gated", "frames_out_of_view", "jumps", "steps"):
            assert a[k] == b[k], (k, a[k], b[k])
        if a["time_to_source_s"] is None:
            assert b["time_to_source_s"] is None
        else:
            assert b["time_to_source_s"] == pytest.approx(a["time_to_source_s"], abs=1e-9)
        for k in ("final_position_x_px", "final_position_y_px", "min_clearance_px", "perception_rmse_px"):
            assert b[k] == pytest.approx(a[k], abs=1e-3), k


def test_the_vectorised_driver_takes_the_standard_loops_blurred_frames():
    """Frame by frame: the mid-exposure label (the log's true position), the robot's velocity the frame was
    streaked along, the estimate and its latency are the standard loop's."""
    from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
    from sourceseek.experiments import sweep_fast, sweep_lockstep
    from sourceseek.world.scenario import Scenario

    runs = _runs("robust", "mild", [[82.0, 18.0], [70.0, 30.0]], 2.0)
    est = sweep_fast._estimator("hybrid", None, 1, (100.0, 60.0))
    robots = [sweep_lockstep._setup(r, sweep_fast.LockstepPerception(est, len(runs), roi=False)) for r in runs]
    sweep_lockstep._advance(robots, sweep_fast.LockstepPerception(est, len(runs), roi=False))
    for run, rb in zip(runs, robots):
        assert rb.cam.label_delay_s == pytest.approx(2.5e-3)
        std = run_closed_loop(Scenario.from_dict(run.scenario), options=LoopOptions(**run.options),
                              t_final=run.t_final, estimator=est).frames.arrays()
        vec = rb.meas.log.arrays()
        assert len(vec["t"]) == len(std["t"]) == 101
        np.testing.assert_array_equal(vec["frame_index"], std["frame_index"])
        speed = np.hypot(*std["velocity_px_s"].T)
        assert np.all(np.isfinite(speed)) and speed.min() > 10.0  # a real streak at every frame
        for k in ("t", "true_px", "velocity_px_s", "latency_s"):
            np.testing.assert_allclose(vec[k], std[k], rtol=0, atol=1e-9, err_msg=k)
        np.testing.assert_allclose(vec["measured_px"], std["measured_px"], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(vec["model"], std["model"])


@pytest.mark.slow
def test_random_starts_with_motion_blur_in_both_loops_vector_threads_and_standard_agree():
    """Longer runs from random starts (both presets under ``mild``): the vectorised driver, the threaded lockstep
    (one scalar loop per run) and the standard loop give the same outcomes."""
    for loop in ("robust", "paper"):
        spec = build_spec({"sweep": {"name": "blur", "seed": 5, "t_final": 20.0, "fast": True, "lockstep": 3,
                                     "roi": False},
                           "options": {"detector": "hybrid", "loop": loop}, "scenario": {"degrade.preset": "mild"},
                           "axes": {"start": {"random": 3}}})
        runs = plan_runs(spec)
        vec = execute_runs([r.to_dict() for r in runs])
        thr = execute_runs([{**r.to_dict(), "fast": {**r.fast, "vector": False}} for r in runs])
        std = [execute_one(r) for r in runs]
        for a, b, c in zip(std, vec, thr):
            assert b["fast.driver"] == "vector" and "fast.driver" not in c
            for other in (b, c):
                assert a["status"] == other["status"] == "ok", (a.get("error"), other.get("error"))
                for k in ("reached", "collided", "termination", "frames", "frames_without_estimate", "jumps", "steps"):
                    assert a[k] == other[k], (loop, k, a[k], other[k])
                for k in ("final_position_x_px", "final_position_y_px", "min_clearance_px"):
                    assert other[k] == pytest.approx(a[k], abs=1e-3), (loop, k)
