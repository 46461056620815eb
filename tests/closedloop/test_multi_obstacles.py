"""Several obstacles in the closed loop: random starts, obstacles on the straight line, hybrid perception (issue 12)."""

import json
from pathlib import Path

import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.closedloop.simulate import simulate, write_outputs
from sourceseek.experiments.sweep import random_starts, sweep_starts
from sourceseek.world.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.slow
def test_200_random_starts_in_a_three_obstacle_scene_reach_without_collision():
    sc = load_scenario(EXAMPLES / "three_obstacles.toml")
    starts = random_starts(sc, 200, seed=7)
    res = sweep_starts(sc, starts, t_final=45.0)
    s = res.summary()
    assert s["collided"] == 0, s["failures"]
    assert s["reached"] >= 198, s["failures"]                       # >= 99 %
    assert s["min_clearance_px"] > 0
    assert res.jumps.max() > 0                                       # the modes did switch somewhere


def _segment_hits_disc(a, b, c, r):
    a, b, c = (np.asarray(v, float) for v in (a, b, c))
    t = np.clip(np.dot(c - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.hypot(*(a + t * (b - a) - c)) < r


@pytest.mark.parametrize("start", [(5.0, 30.0), (10.0, 30.0), (15.0, 30.0), (10.0, 33.0)])
def test_obstacles_on_the_straight_line_to_the_source(start):
    sc = load_scenario(EXAMPLES / "obstacles_on_the_line.toml")
    assert all(_segment_hits_disc(start, sc.source.center, o.center, o.radius) for o in sc.obstacles)
    res = simulate(sc, start_px=start)
    assert res.reached and not res.collided, res.summary()
    assert res.min_clearance_px > 2.0
    # it went around both rocks: passed x of each obstacle off the line y = 30
    for o in sc.obstacles:
        k = np.argmin(np.abs(res.position_px[:, 0] - o.center[0]))
        assert abs(res.position_px[k, 1] - o.center[1]) > o.radius


def test_outputs_draw_every_obstacle_and_summarise_modes(tmp_path):
    sc = load_scenario(EXAMPLES / "three_obstacles.toml")
    res = simulate(sc, start_px=(10.0, 30.0))
    paths = write_outputs(res, tmp_path)
    s = json.loads(paths["summary"].read_text())
    assert s["obstacles"] == 3 and sum(s["jumps_per_obstacle"]) == s["jumps"] and len(s["final_mode_q"]) == 3
    assert "guarantee_conditions" not in s                      # the example scene meets them
    with np.load(tmp_path / "arc.npz") as z:
        assert [str(n) for n in z["state_names"]][4:7] == ["q_0", "q_1", "q_2"]
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000


@pytest.mark.slow  # ONNX perception in the loop: ~7 CPU-s; test_loop_models keeps one such run in the fast loop
def test_hybrid_perception_in_the_loop_with_two_obstacles(tmp_path):
    sc = load_scenario(EXAMPLES / "two_obstacles.toml")
    r = run_closed_loop(sc, options=LoopOptions(detector="hybrid", camera_rate_hz=25.0, seed=2))
    s = r.summary()
    assert s["reached"] and not s["collided"], s
    # every frame with the robot in view gave an estimate (passing above obstacle[0] the dither carries the
    # robot over the top edge of the map for a while: those frames are out of view and dead-reckoned)
    assert s["frames"] > 100 and s["frames_without_estimate"] - s["frames_out_of_view"] <= 0.02 * s["frames"]
    assert s["perception_rmse_px"] < 0.6                     # the rocks are scene; the detectors find the robot
    assert r.sim.p_hat_px.shape == r.sim.position_px.shape
    out = write_outputs(r, tmp_path)
    assert (tmp_path / "trajectory.png").exists() and out


def test_smooth_baseline_stalls_behind_the_first_rock_where_the_hybrid_switches():
    """On the line scene the smooth single-potential baseline has a saddle behind obstacle[0];
    from the start on its stable manifold (found by bisection with
    ``find_stalling_start(sc, x_px=10, y_lo_px=27, y_hi_px=33)``, 52 iterations, bracket 4e-15 px,
    see benchmarks/bench_multi_obstacle.py) it does not reach in 60 s; the hybrid controller switches and reaches."""
    sc = load_scenario(EXAMPLES / "obstacles_on_the_line.toml")
    start = (10.0, 30.46423406828775)
    hyb = simulate(sc, start_px=start)
    smooth = simulate(sc, start_px=start, baseline="smooth")
    assert hyb.reached and not hyb.collided and hyb.jumps > 0
    assert not smooth.reached and not smooth.collided
    # it stayed behind the first rock for most of the horizon
    assert np.mean(smooth.position_px[:, 0] < sc.obstacles[0].center[0]) > 0.5
