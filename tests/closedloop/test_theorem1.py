"""Theorem 1, measured: safety for all (t, j), practical convergence, eps*, the order of a and omega."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.closedloop.simulate import simulate
from sourceseek.control import BoundedErrorMeasurement, LoopConfig
from sourceseek.experiments.theorem1 import a_omega_sweep, check_run, epsilon_star_study
from sourceseek.world.scenario import paper_scenario

SCENE = paper_scenario()


def _with_priority(priority: str, lam: float | None = None):
    c = dataclasses.replace(SCENE.controller, priority=priority, **({} if lam is None else {"lam": lam}))
    return dataclasses.replace(SCENE, controller=c)


def _assert_safe(res):
    cert = res.clearance_certificate()
    # the bound between grid points really bounds the motion of each step (checked against the arc)
    assert cert["chord_within_bound"], cert
    assert cert["min_clearance_between_steps_px"] <= cert["min_clearance_grid_px"]
    assert cert["min_clearance_between_steps_px"] >= cert["min_clearance_grid_px"] - cert["max_step_motion_bound_px"]
    # Theorem 1 ii): p(t, j) never enters the obstacle, at grid points, at jumps and in between
    assert cert["min_clearance_between_steps_px"] > 0, cert
    if res.jumps:
        assert cert["min_clearance_at_jumps_px"] > 0
    return cert


@pytest.mark.parametrize("priority", ["flow", "jump"])
@pytest.mark.parametrize("start", [(25.0, 5.0), (10.0, 30.0)])
def test_safety_over_the_whole_arc_exact_positions(priority, start):
    res = simulate(_with_priority(priority), start_px=start)
    assert res.reached
    _assert_safe(res)


@pytest.mark.parametrize("priority", ["flow", "jump"])
def test_safety_over_the_whole_arc_perceived_positions(priority):
    # the paper's loop with a random 1 px perception error at every step, and the noisy oracle at 50 Hz
    sc = _with_priority(priority)
    m = BoundedErrorMeasurement(eps_px=1.0, kind="random", seed=2, rate_hz=None, loop=LoopConfig.from_preset("paper"))
    res = simulate(sc, measurement=m, start_px=(8.0, 30.0))
    assert res.reached
    cert = _assert_safe(res)
    assert res.jumps > 0 and cert["min_clearance_at_jumps_px"] is not None
    noisy = run_closed_loop(sc, options=LoopOptions(detector="noisy", loop="robust", seed=4), start_px=(10.0, 30.5))
    assert noisy.sim.reached
    _assert_safe(noisy.sim)


def test_lambda_is_inert_under_flow_priority_and_matters_under_jump_priority():
    start = (10.0, 30.0)
    flow = [simulate(_with_priority("flow", lam), start_px=start) for lam in (0.09, 0.02)]
    jump = [simulate(_with_priority("jump", lam), start_px=start) for lam in (0.09, 0.02)]
    assert np.array_equal(flow[0].solution.x, flow[1].solution.x)  # leaving C already implies being in D
    assert flow[0].jumps == flow[1].jumps
    assert jump[0].jumps != jump[1].jumps


def test_practical_convergence_the_averaged_position_enters_for_good_and_stays():
    short = simulate(SCENE, stop="never", t_final=60.0)
    s = short.summary()
    assert s["stop"] == "never" and s["t_end_s"] == pytest.approx(60.0)
    # the first entry of the true position happens long before the dither-averaged position settles
    assert s["time_to_source_s"] < s["settle_time_s"] < 55.0
    assert s["settled_radius_px"] <= SCENE.source.radius
    # it stays: a longer run finds the same last entry (no later exit) and a settled radius still inside
    longer = simulate(SCENE, stop="never", t_final=90.0).settling()
    assert longer["settle_time_s"] == pytest.approx(s["settle_time_s"])
    assert longer["settled_for_s"] > 30.0 and longer["settled_radius_px"] <= SCENE.source.radius
    # a stop at the first entry reports no settling (the averaged position is still outside)
    first = simulate(SCENE).summary()
    assert first["settle_time_s"] is None and first["final_avg_distance_px"] > SCENE.source.radius


def test_bounded_error_kinds_point_where_they_say():
    p = np.array([40.0, 30.0])
    tow = BoundedErrorMeasurement(eps_px=2.0, kind="toward_obstacle", obstacle_center_px=(50, 30),
                                  source_center_px=(90, 30), rate_hz=10)
    away = BoundedErrorMeasurement(eps_px=2.0, kind="away_from_source", obstacle_center_px=(50, 30),
                                   source_center_px=(90, 30), rate_hz=10)
    rnd = BoundedErrorMeasurement(eps_px=2.0, kind="random", seed=0, rate_hz=10)
    assert np.allclose(tow.estimate(p, 0, 0), [38.0, 30.0])   # perceived farther from the obstacle
    assert np.allclose(away.estimate(p, 0, 0), [42.0, 30.0])  # perceived closer to the source
    errs = [np.hypot(*(rnd.estimate(p, 0, k) - p)) for k in range(20)]
    assert np.allclose(errs, 2.0)


@pytest.mark.slow
def test_epsilon_star_reduced_study():
    r = epsilon_star_study(starts=((25.0, 5.0),), kinds=("away_from_source",), ladder=(1.0, 16.0), bisections=1,
                           workers=1)
    (res,) = r
    # 1 px passes; 16 px keeps the averaged position out of the 7 px source disc; the bisection tries 8.5
    assert res.evaluated[0] == (1.0, "ok")
    assert res.evaluated[1][0] == 16.0 and res.evaluated[1][1] != "ok"
    assert res.evaluated[2][0] == pytest.approx(8.5)
    assert res.eps_star_px in (1.0, 8.5) and res.first_fail_px in (8.5, 16.0)


def test_smaller_dither_needs_a_faster_dither():
    res = a_omega_sweep(a_values=(0.02, 0.05), omega_ladder=(20.0, 80.0), starts=((25.0, 5.0),), workers=1)
    ok = {(c["a"], c["omega"]): c["ok"] for c in res["cells"]}
    assert ok[(0.05, 20.0)] and ok[(0.05, 80.0)]
    assert not ok[(0.02, 20.0)] and ok[(0.02, 80.0)]
    assert res["omega_star"] == {0.02: 80.0, 0.05: 20.0}
    assert check_run(simulate(SCENE))["reached"]
