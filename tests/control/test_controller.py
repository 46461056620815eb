"""The hybrid controller as an HDS: invariants of the closed loop, and measurements."""

import math

import numpy as np
import pytest

from sourceseek.control import (CallbackMeasurement, Covering, HybridESParams, HybridSourceSeeker,
                                NoisyMeasurement, QuadraticField, SampledMeasurement)
from sourceseek.hybrid import Event, solve, solve_batch

COV = Covering.around_disc((0.5, 0.3), 0.05, 0.01)
FIELD = QuadraticField((0.9, 0.3))
REACHED = Event("reached", lambda x, t, j: (x[0] - 0.9) ** 2 + (x[1] - 0.3) ** 2 <= 0.07 ** 2)


def run(start=(0.10, 0.30), *, t=20.0, dt=1e-3, params=None, measurement=None, events=(REACHED,)):
    sk = HybridSourceSeeker(params or HybridESParams(), COV, FIELD)
    h = sk.build(measurement, dt=dt)
    sol = solve(h.system, h.initial_state(start, mu_angle=0.3), t_span=(0, t), dt=dt, j_max=10_000,
                priority=sk.params.priority, events=events, zeno_rate=None)
    return sk, h, sol


def test_mu_on_circle_q_in_12_and_jumps_only_toggle_q():
    sk, h, sol = run(t=30.0, events=())
    mu = sol.x[:, 2:4]
    assert np.max(np.abs(np.hypot(mu[:, 0], mu[:, 1]) - 1.0)) < 1e-9
    assert set(np.unique(sol.x[:, 4])) <= {1.0, 2.0} and sol.n_jumps >= 1
    i = sol.jump_indices
    assert np.all(sol.x[i + 1, 4] == 3 - sol.x[i, 4])
    np.testing.assert_array_equal(sol.x[i + 1, :4], sol.x[i, :4])
    # dither phase: mu rotates at omega (clockwise in (mu1, mu2), mu' = omega R mu)
    k = 1000
    ang = np.unwrap(np.arctan2(mu[: k + 1, 1], mu[: k + 1, 0]))
    assert ang[-1] - ang[0] == pytest.approx(-sk.params.omega * (sol.t[k] - sol.t[0]), rel=1e-9)


def test_jump_rate_bounded_on_hard_and_easy_starts():
    for start in [(0.10, 0.30), (0.05, 0.31), (0.25, 0.05), (0.45, 0.45)]:
        for prio in ("jump", "flow"):
            _, _, sol = run(start, t=40.0, params=HybridESParams(priority=prio))
            # hysteresis chi - lam = 1.01 > 1: a bounded number of jumps per unit time (no Zeno)
            assert sol.max_jump_rate <= 60.0, (start, prio, sol.max_jump_rate)
            assert sol.n_jumps <= 300


def test_flow_matches_rk4_of_the_plain_vector_field():
    """The structure-preserving step equals generic RK4 on (p, mu) to high order."""
    sk = HybridSourceSeeker(HybridESParams(), COV, FIELD)
    h = sk.build(dt=1e-3)
    x = [0.2, 0.1, math.cos(0.4), math.sin(0.4), 1.0]
    p = sk.params
    Vs = sk.scalar_V()

    def f(x, t, j):
        v = Vs(1, x[0], x[1])
        m1, m2 = x[2], x[3]
        return np.array([p.a * p.omega * m2 - 2 * p.k / p.a * v * m1, -p.a * p.omega * m1 - 2 * p.k / p.a * v * m2,
                         p.omega * m2, -p.omega * m1, 0.0])

    from sourceseek.hybrid import rk4_step
    y_ref = np.array(x)
    y = list(x)
    for _ in range(200):
        y = h.system.flow_step(y, 0.0, 0, 1e-3)
        y_ref = rk4_step(f, y_ref, 0.0, 0, 1e-3)
    # positions agree to RK4 accuracy; mu is exact here, RK4's mu has a phase error ~(omega dt)^5/120 a step
    np.testing.assert_allclose(y[:2], y_ref[:2], atol=1e-6)
    np.testing.assert_allclose(y[2:4], y_ref[2:4], atol=1e-5)
    ang = 0.4 - p.omega * 0.2
    np.testing.assert_allclose(y[2:4], [math.cos(ang), math.sin(ang)], atol=1e-12)


def test_batched_controller_matches_scalar_solutions():
    sk = HybridSourceSeeker(HybridESParams(), COV, FIELD)
    starts = np.array([[0.10, 0.30], [0.25, 0.05], [0.2, 0.5]])
    hb = sk.build_batch()
    ev = Event("reached", lambda X, t, j: (X[:, 0] - 0.9) ** 2 + (X[:, 1] - 0.3) ** 2 <= 0.07 ** 2)
    b = solve_batch(hb.system, hb.initial_state(starts, mu_angle=0.3), t_span=(0, 15), dt=1e-3, events=[ev],
                    priority=sk.params.priority,
                    keep_jump_times=True, zeno_rate=None)
    for i, s in enumerate(starts):
        _, _, sol = run(tuple(s), t=15.0)
        np.testing.assert_allclose(b.x_final[i], sol.x_final, atol=1e-9)
        assert b.j_final[i] == sol.n_jumps
        assert (b.event[i] == "reached") == (sol.event == "reached")


def test_measured_position_drives_sets_and_control():
    """Eq. (12): with a constant offset in the measurement, the robot settles offset by it."""
    off = np.array([0.0, -4.0])  # px: the camera reports 4 px above the truth
    m = SampledMeasurement(rate_hz=None)
    m_off = CallbackMeasurement(lambda p, t, k: p + off, rate_hz=None, between_frames="zoh")
    _, _, s0 = run((0.6, 0.1), t=25.0, measurement=m, events=())
    _, h, s1 = run((0.6, 0.1), t=25.0, measurement=m_off, events=())
    # estimate columns hold the (offset) measurement
    np.testing.assert_allclose(s1.x[-1, 5:7] * 100 - s1.x[-1, 0:2] * 100, off, atol=0.5)
    end0 = s0.x[-2000:, :2].mean(axis=0) * 100
    end1 = s1.x[-2000:, :2].mean(axis=0) * 100
    np.testing.assert_allclose(end1 - end0, -off, atol=1.0)
    assert h.measurement.log.n_frames == s1.n_steps + 1


def test_frame_rate_dropouts_and_dead_reckoning():
    calls = []

    def fn(p, t, k):
        calls.append((t, k))
        return None if k % 4 == 3 else p  # every 4th frame has no detection

    m = CallbackMeasurement(fn, rate_hz=50.0, between_frames="dead_reckoning")
    _, h, sol = run((0.25, 0.05), t=2.0, measurement=m, events=())
    log = h.measurement.log
    a = log.arrays()
    assert log.n_frames == 101 and log.n_missed == 25
    np.testing.assert_allclose(np.diff(a["t"]), 0.02, atol=1.01e-3)  # on the 1 ms grid
    assert np.all(np.isnan(a["measured_px"][~a["had_estimate"]]))
    # exact frames + dead reckoning with the known u: the estimate equals the truth
    np.testing.assert_allclose(sol.x[:, 5:7], sol.x[:, 0:2], atol=1e-12)
    # zero-order hold: the estimate is piecewise constant between frames
    m2 = SampledMeasurement(rate_hz=20.0, between_frames="zoh")
    _, h2, sol2 = run((0.25, 0.05), t=1.0, measurement=m2, events=())
    est = sol2.x[:, 5:7]
    changes = np.flatnonzero(np.any(np.diff(est, axis=0) != 0, axis=1))
    assert 19 <= changes.size <= 20
    assert np.max(np.abs(est - sol2.x[:, :2])) > 0.005  # it lags the truth by up to a frame


def test_noisy_measurement_statistics_and_reproducibility():
    m = NoisyMeasurement(noise_px=0.5, dropout_prob=0.2, outlier_prob=0.05, outlier_px=20.0, seed=3)
    p = np.array([10.0, 20.0])
    est = [m.frame(p, 0.001 * k, k)[0] for k in range(4000)]
    ok = np.array([e is not None for e in est])
    assert 0.17 < 1 - ok.mean() < 0.23
    E = np.array([e for e in est if e is not None]) - p
    d = np.hypot(*E.T)
    assert 0.02 < np.mean(d > 10) < 0.08  # outliers
    inl = E[d < 5]
    assert np.std(inl, axis=0) == pytest.approx([0.5, 0.5], rel=0.1)
    m.reset()
    est2 = [m.frame(p, 0.001 * k, k)[0] for k in range(50)]
    assert all((a is None and b is None) or np.array_equal(a, b) for a, b in zip(est[:50], est2))
    with pytest.raises(ValueError, match="dropout_prob"):
        NoisyMeasurement(dropout_prob=1.5)
    with pytest.raises(ValueError, match="rate_hz"):
        SampledMeasurement(rate_hz=-1)


def test_latency_delays_the_estimate():
    lat = 0.05  # 50 steps of 1 ms
    m = SampledMeasurement(rate_hz=None, between_frames="zoh", latency_s=lat)
    _, h, sol = run((0.25, 0.05), t=1.0, measurement=m, events=())
    # ZOH with a frame every step: p_hat(t) = p(t - latency) once the first frame has arrived
    np.testing.assert_allclose(sol.x[60:, 5:7], sol.x[10:-50, 0:2], atol=1e-12)
    # dead reckoning compensates the latency exactly for an exact measurement
    m2 = SampledMeasurement(rate_hz=25.0, between_frames="dead_reckoning", latency_s=lat)
    _, _, sol2 = run((0.25, 0.05), t=1.0, measurement=m2, events=())
    np.testing.assert_allclose(sol2.x[:, 5:7], sol2.x[:, 0:2], atol=1e-12)
    with pytest.raises(ValueError, match="latency_s"):
        SampledMeasurement(rate_hz=10, latency_s=-1)


def test_the_scenario_controller_table_is_the_controller_parameters():
    # one home for the gains (sourceseek.config.ControllerConfig): the scenario's [controller] table and the
    # controller's parameters are the same class, and the adapter hands the scenario's object over as it is
    from sourceseek.closedloop.adapter import build_controller
    from sourceseek.config import ControllerConfig
    from sourceseek.world.scenario import ControllerSpec, paper_scenario

    assert ControllerSpec is HybridESParams is ControllerConfig
    sc = paper_scenario().replace(controller=ControllerConfig(k=0.07, priority="jump", v_max=50.0))
    for baseline in (None, "smooth"):
        assert build_controller(sc, baseline=baseline).params is sc.controller

def test_a_motion_blurred_label_is_the_mid_exposure_position_and_enters_the_latency_path():
    # A camera with a half exposure of d (Camera.label_delay_s): the frame taken at t_k is labelled with the
    # mid-exposure position p(t_k) - u(t_k) d, u the robot's actual velocity at t_k. The measurement is asked
    # about that position (with u, for the streak) and logs it; the estimate is d old when it is taken.
    d, dt, rate = 0.004, 1e-3, 25.0
    asked = []

    def exact_label(p, t, k):  # a perfect perception of the label it is shown
        asked.append((t, np.array(p), m.velocity_px_s.copy()))
        return p

    for between in ("zoh", "dead_reckoning"):
        asked.clear()
        m = CallbackMeasurement(exact_label, rate_hz=rate, between_frames=between, label_delay_s=d)
        _, h, sol = run((0.25, 0.05), t=1.0, measurement=m, events=())
        P = sol.x[:, 0:2] * 100.0
        assert len(asked) == m.log.n_frames == 26
        for (t, label, v), logged in zip(asked, m.log.true_px):
            i = int(round(t / dt))
            assert sol.t[i] == pytest.approx(t, abs=1e-12)
            if i >= 2:  # the robot's velocity as the shutter closes (second-order backward difference), px/s
                bd = (3 * P[i] - 4 * P[i - 1] + P[i - 2]) / (2 * dt)
                assert np.hypot(*(v - bd)) < 3.0
            assert np.hypot(*v) > 300.0  # the dither alone moves it at a omega = 400 px/s
            np.testing.assert_allclose(label, P[i] - v * d, atol=1e-9)  # mid-exposure, d before t_k
            np.testing.assert_allclose(logged, label, atol=1e-12)  # the log compares estimates with the label
        if between == "zoh":  # eq. (12) with a delayed sensor: the held estimate is the d-old label
            for t, label, _ in asked[:-1]:  # (the last frame is the arc's last point)
                i = int(round(t / dt))
                np.testing.assert_allclose(sol.x[i + 1, 5:7] * 100.0, label, atol=1e-9)
        else:  # dead reckoning refers the label to the estimate of t_k - d: an exact label leaves no error
            np.testing.assert_allclose(sol.x[:, 5:7], sol.x[:, 0:2], atol=1e-12)
    # the delay adds to a latency: arriving 20 ms after t_k, the d-old label is still exactly compensated
    m = CallbackMeasurement(exact_label, rate_hz=rate, between_frames="dead_reckoning", label_delay_s=d,
                            latency_s=0.02)
    _, _, sol = run((0.25, 0.05), t=1.0, measurement=m, events=())
    np.testing.assert_allclose(sol.x[:, 5:7], sol.x[:, 0:2], atol=1e-12)
    # ... and without the delay handling the same labels would leave the estimate u d behind
    lag = SampledMeasurement(rate_hz=rate, between_frames="zoh", label_delay_s=d)
    _, _, sol = run((0.25, 0.05), t=1.0, measurement=lag, events=())
    gap = np.hypot(*((sol.x[41, 5:7] - sol.x[40, 0:2]) * 100.0))
    assert 1.2 < gap < 2.5  # |u| d = 400-600 px/s x 4 ms
    assert "label_delay_ms" in lag.describe() and "label_delay_ms" not in SampledMeasurement(rate_hz=rate).describe()
    with pytest.raises(ValueError, match="label_delay_s"):
        SampledMeasurement(rate_hz=rate, label_delay_s=-1.0)
    with pytest.raises(ValueError, match="velocity_px_s"):
        SampledMeasurement(rate_hz=rate, label_delay_s=d).frame(np.array([10.0, 20.0]), 0.0, 0)
