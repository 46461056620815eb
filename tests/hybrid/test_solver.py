"""The generic HDS solver against systems with known solutions."""

import math

import numpy as np
import pytest

from sourceseek.hybrid import ChatteringWarning, Event, HybridSystem, Termination, solve, solve_batch

G_ACC, E_REST = 9.81, 0.8


def ball():
    return HybridSystem(
        flow_map=lambda x, t, j: np.array([x[1], -G_ACC]),
        jump_map=lambda x, t, j: np.array([0.0, -E_REST * x[1]]),
        flow_set=lambda x, t, j: x[0] >= 0,
        jump_set=lambda x, t, j: x[0] <= 0 and x[1] <= 0,
        state_names=("height", "velocity"))


def ball_batch():
    return HybridSystem(
        flow_map=lambda X, t, j: np.column_stack([X[:, 1], np.full(len(X), -G_ACC)]),
        jump_map=lambda X, t, j: np.column_stack([np.zeros(len(X)), -E_REST * X[:, 1]]),
        flow_set=lambda X, t, j: X[:, 0] >= 0,
        jump_set=lambda X, t, j: (X[:, 0] <= 0) & (X[:, 1] <= 0))


def closed_form_jump_times(h0, n):
    t = math.sqrt(2 * h0 / G_ACC)
    v = G_ACC * t
    out = [t]
    for _ in range(n - 1):
        v *= E_REST
        out.append(out[-1] + 2 * v / G_ACC)
    return np.array(out)


def test_bouncing_ball_located_jump_times_match_closed_form():
    sol = solve(ball(), [1.0, 0.0], t_span=(0, 4), dt=1e-3, j_max=8, locate_jumps=True, zeno_rate=None)
    ref = closed_form_jump_times(1.0, sol.n_jumps)
    assert sol.n_jumps == 8 and sol.termination is Termination.J_HORIZON
    np.testing.assert_allclose(sol.jump_times, ref, atol=1e-8)
    # the post-jump velocity is the restitution of the pre-jump one
    i = sol.jump_indices
    np.testing.assert_allclose(sol.x[i + 1, 1], -E_REST * sol.x[i, 1])
    assert np.all(sol.j[i + 1] == sol.j[i] + 1) and np.all(sol.t[i + 1] == sol.t[i])
    # flow intervals between bounces shrink geometrically by the restitution coefficient
    fl = sol.flow_lengths
    assert fl.size == sol.n_jumps + 1 and fl.sum() == pytest.approx(sol.total_flow_length)
    np.testing.assert_allclose(fl[2:-1] / fl[1:-2], E_REST, rtol=1e-6)
    assert sol.shortest_flow_length == pytest.approx(fl[-2])


def test_bouncing_ball_grid_jumps_within_one_step_per_bounce():
    dt = 1e-3
    sol = solve(ball(), [1.0, 0.0], t_span=(0, 2), dt=dt, j_max=4, zeno_rate=None)
    ref = closed_form_jump_times(1.0, sol.n_jumps)
    err = np.abs(sol.jump_times - ref)
    # each detection is late by < dt, and the lateness of earlier bounces accumulates
    assert np.all(err <= dt * np.arange(1, sol.n_jumps + 1) * 2)


def test_batched_ball_matches_scalar():
    sol = solve(ball(), [2.0, 0.0], t_span=(0, 2.5), dt=1e-3, j_max=50, zeno_rate=None)
    b = solve_batch(ball_batch(), np.array([[2.0, 0.0], [1.0, 0.0]]), t_span=(0, 2.5), dt=1e-3, j_max=50,
                    keep_jump_times=True, zeno_rate=None)
    np.testing.assert_allclose(b.jump_times[0], sol.jump_times)
    np.testing.assert_allclose(b.x_final[0], sol.x_final, rtol=1e-12, atol=1e-12)
    assert b.terminations[0] is Termination.T_HORIZON and b.t_final[0] == pytest.approx(2.5)


def test_priority_rule_and_left_sets():
    # x' = 1 on C = {x <= 1}; D = {x >= 0.5}, G: x -> -x. Jump priority jumps as soon as x >= 0.5,
    # flow priority only when x leaves C.
    sys_ = HybridSystem(flow_map=lambda x, t, j: np.array([1.0]), jump_map=lambda x, t, j: -x,
                        flow_set=lambda x, t, j: x[0] <= 1.0, jump_set=lambda x, t, j: x[0] >= 0.5)
    sj = solve(sys_, [0.0], t_span=(0, 10), dt=0.01, j_max=1, zeno_rate=None)
    sf = solve(sys_, [0.0], t_span=(0, 10), dt=0.01, j_max=1, priority="flow", zeno_rate=None)
    assert sj.jump_times[0] == pytest.approx(0.5, abs=0.011)
    assert sf.jump_times[0] == pytest.approx(1.0, abs=0.011)
    # with D empty the solution ends when it leaves C
    sys2 = HybridSystem(flow_map=lambda x, t, j: np.array([1.0]), jump_map=lambda x, t, j: x,
                        flow_set=lambda x, t, j: x[0] <= 1.0, jump_set=lambda x, t, j: False)
    s2 = solve(sys2, [0.0], t_span=(0, 10), dt=0.01)
    assert s2.termination is Termination.LEFT_SETS and "neither" in s2.message
    assert s2.t_final == pytest.approx(1.0, abs=0.011)


def test_events_nonfinite_and_zeno_warning():
    lin = HybridSystem(flow_map=lambda x, t, j: x, jump_map=lambda x, t, j: x,
                       flow_set=lambda x, t, j: True, jump_set=lambda x, t, j: False)
    s = solve(lin, [1.0], t_span=(0, 5), dt=1e-3, events=[Event("big", lambda x, t, j: x[0] >= math.e)])
    assert s.termination is Termination.EVENT and s.event == "big"
    assert s.event_times["big"] == pytest.approx(1.0, abs=2e-3)
    blow = HybridSystem(flow_map=lambda x, t, j: x * x, jump_map=lambda x, t, j: x,
                        flow_set=lambda x, t, j: True, jump_set=lambda x, t, j: False)
    with np.errstate(over="ignore", invalid="ignore"):
        assert solve(blow, [1.0], t_span=(0, 2), dt=0.01).termination is Termination.NON_FINITE
    # the bouncing ball is Zeno at t = sqrt(2/g) * (1 + e) / (1 - e) ~ 4.07 s
    with pytest.warns(ChatteringWarning):
        z = solve(ball(), [1.0, 0.0], t_span=(0, 5), dt=1e-4, j_max=500, locate_jumps=True, zeno_rate=50)
    assert z.max_jump_rate > 50 and z.warnings


def test_export_and_plots(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    sol = solve(ball(), [1.0, 0.0], t_span=(0, 2), dt=1e-2, j_max=5, zeno_rate=None)
    data = np.load(sol.to_npz(tmp_path / "a.npz"))
    np.testing.assert_array_equal(data["x"], sol.x)
    rows = np.loadtxt(sol.to_csv(tmp_path / "a.csv"), delimiter=",", skiprows=1)
    assert rows.shape == (sol.t.size, 4)
    for kind in ("t", "j", "phase"):
        sol.plot(kind)
    with pytest.raises(ValueError, match="kind"):
        sol.plot("x")


def test_bad_arguments():
    with pytest.raises(ValueError, match="dt"):
        solve(ball(), [1, 0], t_span=(0, 1), dt=0)
    with pytest.raises(ValueError, match="priority"):
        solve(ball(), [1, 0], t_span=(0, 1), dt=0.1, priority="both")
    with pytest.raises(ValueError, match="t_span"):
        solve(ball(), [1, 0], t_span=(1, 0), dt=0.1)
    with pytest.raises(ValueError, match="flow_map"):
        HybridSystem(flow_map=None, jump_map=lambda *a: 0, flow_set=lambda *a: 1, jump_set=lambda *a: 0)
