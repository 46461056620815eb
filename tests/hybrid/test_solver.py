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
    # 12 bounces located by bisection: the analytic bounce times to 1e-8 s; the arc stops right after
    # the 12th jump (HyEQ: the solution ends when j reaches JSPAN(end))
    sol = solve(ball(), [1.0, 0.0], t_span=(0, 4), dt=1e-3, j_max=12, locate_jumps=True, zeno_rate=None)
    ref = closed_form_jump_times(1.0, 12)
    assert sol.n_jumps == 12 and sol.termination is Termination.J_HORIZON
    np.testing.assert_allclose(sol.jump_times, ref, atol=1e-8)
    assert sol.ends_with_jump and sol.t_final == sol.jump_times[-1] and sol.j[-1] == 12
    # the post-jump velocity is the restitution of the pre-jump one
    i = sol.jump_indices
    np.testing.assert_allclose(sol.x[i + 1, 1], -E_REST * sol.x[i, 1])
    assert np.all(sol.j[i + 1] == sol.j[i] + 1) and np.all(sol.t[i + 1] == sol.t[i])
    assert np.all(sol.x[:, 0] >= -1e-9)  # located: the ball never goes below the floor
    # flow intervals between bounces shrink geometrically by the restitution coefficient; no
    # zero-length interval after the final jump (HyEQ's flow_lengths)
    fl = sol.flow_lengths
    assert fl.size == sol.n_jumps and fl.sum() == pytest.approx(sol.total_flow_length)
    np.testing.assert_allclose(fl[2:] / fl[1:-1], E_REST, rtol=1e-6)
    assert sol.shortest_flow_length == pytest.approx(fl[-1])


def grid_lateness_bound(n, dt):
    """Bound on the cumulated lateness of bounce k = 1..n when jumps are taken on the grid.

    Each bounce is detected late by delta_k < dt, at a speed g * delta_k too high, so the next flight
    is 2 e delta_k longer and the speed error d_k (d_1 = 0, d_{k+1} = e d_k + e g delta_k) carries on:
    err_k <= sum_{i<=k} (dt + 2 d_i / g), with d_i / g <= e dt (1 - e^(i-1)) / (1 - e)."""
    i = np.arange(1, n + 1)
    per_bounce = dt + 2 * E_REST * dt * (1 - E_REST ** (i - 1)) / (1 - E_REST)
    return np.cumsum(per_bounce)


def test_bouncing_ball_grid_jumps_late_by_the_derived_bound_over_many_bounces():
    dt = 1e-3
    sol = solve(ball(), [1.0, 0.0], t_span=(0, 4), dt=dt, j_max=12, zeno_rate=None)
    assert sol.n_jumps == 12
    err = sol.jump_times - closed_form_jump_times(1.0, 12)
    bound = grid_lateness_bound(12, dt)
    assert np.all(err > 0) and np.all(err <= bound)  # always late, never by more than the bound
    # the naive bound of one dt per bounce (2 dt k) is exceeded after a few bounces: the error compounds
    assert np.any(err > 2 * dt * np.arange(1, 13))
    # without location the flow steps below the floor before the jump, by less than one step
    assert -math.sqrt(2 * G_ACC * 1.0) * dt < sol.x[:, 0].min() < 0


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
    for bad in (math.nan, None, "5", 2.5, -1, True):  # a clear ValueError, not an OverflowError or a TypeError
        with pytest.raises(ValueError, match="j_max must be a non-negative integer"):
            solve(ball(), [1, 0], t_span=(0, 1), dt=0.1, j_max=bad)


def test_no_jump_horizon_and_numpy_steps():
    # j_max = math.inf: no jump horizon (it was an OverflowError); the bouncing ball then runs to t_end
    sol = solve(ball(), [1.0, 0.0], t_span=(0, 2), dt=1e-3, j_max=math.inf, zeno_rate=None)
    assert sol.termination is Termination.T_HORIZON and sol.n_jumps == 3 and sol.t_final == 2.0
    b = solve_batch(ball_batch(), np.array([[1.0, 0.0]]), t_span=(0, 2), dt=1e-3, j_max=math.inf, zeno_rate=None)
    assert b.terminations == [Termination.T_HORIZON] and b.j_final.tolist() == [3]
    # a numpy float step (np.float32 was refused as "not a finite number > 0") is the same step as a float
    ref = solve(ball(), [1.0, 0.0], t_span=(0, 1), dt=0.0625, zeno_rate=None)
    for dt in (np.float32(0.0625), np.float64(0.0625)):
        np.testing.assert_array_equal(solve(ball(), [1.0, 0.0], t_span=(0, 1), dt=dt, zeno_rate=None).x, ref.x)


# ---------------------------------------------------------------- HyEQ semantics, case by case


def shuttle():
    """x' = 1 on C = [-inf, 2], D = [1, inf], G: x -> x - 1; C ∩ D = [1, 2]."""
    return HybridSystem(flow_map=lambda x, t, j: np.array([1.0]), jump_map=lambda x, t, j: x - 1.0,
                        flow_set=lambda x, t, j: x[0] <= 2.0, jump_set=lambda x, t, j: x[0] >= 1.0)


def test_priority_in_the_intersection_of_c_and_d():
    kw = dict(t_span=(0, 3.2), dt=0.01, zeno_rate=None, locate_jumps=True)
    # jump priority (the default, HyEQ rule 1): from 1.5 in C ∩ D it jumps at once, without flowing,
    # then every time the flow enters D at x = 1
    sj = solve(shuttle(), 1.5, **kw)
    np.testing.assert_allclose(sj.jump_times, [0.0, 0.5, 1.5, 2.5], atol=1e-9)
    assert sj.t[1] == 0.0 and sj.x[1, 0] == 0.5
    # flow priority (rule 2): it flows through C ∩ D and jumps only where the flow leaves C (x = 2),
    # landing in C ∩ D again; located, the state never passes the boundary of C
    sf = solve(shuttle(), 1.5, priority="flow", **kw)
    np.testing.assert_allclose(sf.jump_times, [0.5, 1.5, 2.5], atol=1e-9)
    assert sf.x[:, 0].max() <= 2.0 + 1e-9
    np.testing.assert_allclose(sf.x[sf.jump_indices + 1, 0], 1.0, atol=1e-9)
    # on the grid (no location) flow priority overshoots C by less than one step before jumping
    sg = solve(shuttle(), 1.5, priority="flow", t_span=(0, 3.2), dt=0.01, zeno_rate=None)
    assert 2.0 < sg.x[:, 0].max() < 2.0 + 0.01 + 1e-9
    # HyEQ's own checks: with C = D = everything, jump priority never flows, flow priority never jumps
    everywhere = HybridSystem(flow_map=lambda x, t, j: np.array([0.0]), jump_map=lambda x, t, j: x + 1.0,
                              flow_set=lambda x, t, j: True, jump_set=lambda x, t, j: True)
    a = solve(everywhere, 1.0, t_span=(0, 100), dt=1.0, j_max=99, zeno_rate=None)
    assert a.t_final == 0.0 and a.n_jumps == 99 and a.x_final[0] == 100.0 and a.termination is Termination.J_HORIZON
    b = solve(everywhere, 1.0, t_span=(0, 100), dt=1.0, j_max=99, priority="flow")
    assert b.n_jumps == 0 and b.t_final == 100.0 and np.all(b.x[:, 0] == 1.0)


def test_zeno_ball_is_stopped_right_after_the_j_max_th_jump():
    t_zeno = math.sqrt(2 / G_ACC) * (1 + E_REST) / (1 - E_REST)  # ~ 4.06 s
    with pytest.warns(ChatteringWarning):
        z = solve(ball(), [1.0, 0.0], t_span=(0, 10), dt=1e-3, j_max=40, locate_jumps=True, zeno_rate=20)
    assert z.termination is Termination.J_HORIZON and z.n_jumps == 40 and z.j[-1] == 40
    np.testing.assert_allclose(z.jump_times, closed_form_jump_times(1.0, 40), atol=1e-7)
    assert z.t_final == z.jump_times[-1] < t_zeno  # no flow after the last jump
    assert z.x_final[0] == 0.0 and z.x_final[1] == pytest.approx(-E_REST * z.x[-2, 1])
    assert z.flow_lengths.size == 40 and z.flow_lengths[-1] > 0
    # all jumps at one instant (x+ = x / 2 on C = D = everything): t stays at t0
    halve = HybridSystem(flow_map=lambda x, t, j: np.array([1e5]), jump_map=lambda x, t, j: x / 2,
                         flow_set=lambda x, t, j: True, jump_set=lambda x, t, j: True)
    h = solve(halve, 1.0, t_span=(3, 5), dt=0.1, j_max=30, zeno_rate=None)
    assert h.t_final == 3.0 and h.x_final[0] == 2.0 ** -30
    np.testing.assert_array_equal(h.flow_lengths, np.zeros(30))
    # the trivial arc: j0 already at the horizon, or x0 in neither C nor D
    assert solve(halve, 1.0, t_span=(3, 5), dt=0.1, j0=4, j_max=4).t.size == 1
    nowhere = HybridSystem(flow_map=lambda x, t, j: x, jump_map=lambda x, t, j: x,
                           flow_set=lambda x, t, j: False, jump_set=lambda x, t, j: False)
    tr = solve(nowhere, 1.5, t_span=(3, 5), dt=0.1)
    assert tr.termination is Termination.LEFT_SETS and tr.t.tolist() == [3.0] and tr.flow_lengths.tolist() == [0.0]


def timer(period):
    return HybridSystem(flow_map=lambda x, t, j: np.array([1.0]), jump_map=lambda x, t, j: np.zeros(1),
                        flow_set=lambda x, t, j: x[0] <= period, jump_set=lambda x, t, j: x[0] >= period,
                        state_names=("tau",))


def test_timer_whose_period_is_not_a_multiple_of_dt(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    T, dt = 0.37, 0.1
    k = np.arange(1, 11)
    # located (either priority): a jump every T exactly, the grid restarting at each jump
    for prio in ("jump", "flow"):
        s = solve(timer(T), 0.0, t_span=(0, 3.9), dt=dt, priority=prio, locate_jumps=True, zeno_rate=None)
        np.testing.assert_allclose(s.jump_times, T * k, atol=1e-9)
        assert s.x[:, 0].max() <= T + 1e-9
    # on the grid: the first grid point past T, so the period becomes ceil(T / dt) * dt = 0.4
    g = solve(timer(T), 0.0, t_span=(0, 3.9), dt=dt, zeno_rate=None)
    np.testing.assert_allclose(g.jump_times, 0.4 * np.arange(1, 10), atol=1e-9)
    # a scalar initial state, as HyEQ users write it, gives a (points, 1) state that exports and plots
    assert g.x.ndim == 2 and g.x.shape[1] == 1 and list(g.to_dict()) == ["t", "j", "tau"]
    rows = np.loadtxt(g.to_csv(tmp_path / "timer.csv"), delimiter=",", skiprows=1)
    assert rows.shape == (g.t.size, 3)
    for kind in ("t", "j"):
        g.plot(kind)
    with pytest.raises(ValueError, match="vector"):
        solve(timer(T), np.zeros((2, 2)), t_span=(0, 1), dt=dt)


def test_batch_record_starts_at_x0_and_pairs_each_time_with_its_state():
    X0 = np.array([[2.0, 0.0], [1.0, 0.0]])
    b = solve_batch(ball_batch(), X0, t_span=(0, 2.0), dt=1e-3, j_max=50, record_every=7, zeno_rate=None)
    assert b.t_rec.shape == b.j_rec.shape == (b.x_rec.shape[0], 2) and b.x_rec.shape[2] == 2
    np.testing.assert_array_equal(b.t_rec[0], [0.0, 0.0])
    np.testing.assert_array_equal(b.x_rec[0], X0)
    # before its first bounce each copy is in free fall: x(t) = h0 - g t^2 / 2 at the recorded t (RK4 is
    # exact for it), which a record one step behind would miss by g t dt
    for i, h0 in enumerate(X0[:, 0]):
        pre = (b.j_rec[:, i] == 0) & np.isfinite(b.t_rec[:, i])
        t = b.t_rec[pre, i]
        assert pre.sum() > 50
        np.testing.assert_allclose(b.x_rec[pre, i, 0], h0 - 0.5 * G_ACC * t ** 2, atol=1e-12)
    # every recorded (t, j, x) of copy 0 is a point of the scalar solution
    sol = solve(ball(), X0[0], t_span=(0, 2.0), dt=1e-3, j_max=50, zeno_rate=None)
    pts = {(round(float(t), 9), int(j)): x for t, j, x in zip(sol.t, sol.j, sol.x)}
    live = np.isfinite(b.t_rec[:, 0])
    for t, j, x in zip(b.t_rec[live, 0], b.j_rec[live, 0], b.x_rec[live, 0]):
        np.testing.assert_allclose(pts[(round(float(t), 9), int(j))], x, rtol=1e-12, atol=1e-12)


def test_batch_stops_each_copy_right_after_its_j_max_th_jump():
    X0 = np.array([[2.0, 0.0], [1.0, 0.0]])
    b = solve_batch(ball_batch(), X0, t_span=(0, 10.0), dt=1e-3, j_max=5, keep_jump_times=True, zeno_rate=None)
    for i in range(2):
        s = solve(ball(), X0[i], t_span=(0, 10.0), dt=1e-3, j_max=5, zeno_rate=None)
        assert b.termination_of(i) is s.termination is Termination.J_HORIZON
        assert b.j_final[i] == 5 and b.t_final[i] == pytest.approx(s.t_final) == pytest.approx(s.jump_times[-1])
        np.testing.assert_allclose(b.x_final[i], s.x_final, rtol=1e-12, atol=1e-12)
