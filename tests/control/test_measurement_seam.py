"""The measurement seam at its edges: frames in flight, the frame clock at rate boundaries, the gate radius."""

import math

import numpy as np
import pytest

from sourceseek.control import CallbackMeasurement, Covering, HybridESParams, HybridSourceSeeker, QuadraticField
from sourceseek.hybrid import solve

COV = Covering.around_disc((0.5, 0.3), 0.05, 0.01)
FIELD = QuadraticField((0.9, 0.3))


def run(measurement, *, start=(0.25, 0.05), t=1.0, dt=1e-3):
    sk = HybridSourceSeeker(HybridESParams(), COV, FIELD)
    h = sk.build(measurement, dt=dt)
    return solve(h.system, h.initial_state(start, mu_angle=0.3), t_span=(0, t), dt=dt, j_max=10_000,
                 priority=sk.params.priority, zeno_rate=None)


def offset(k):
    """Frame k's perception error, px: 0.5 px in a direction that turns with k."""
    return 0.5 * np.array([math.cos(1.3 * k), math.sin(1.3 * k)])


@pytest.mark.parametrize("latency_s", [0.01, 0.03, 0.05, 0.09])
def test_dead_reckoning_with_frames_in_flight_keeps_each_frame_error_once(latency_s):
    # 50 Hz camera, latency up to 4.5 frame periods: several frames are in flight at once. With perfect odometry
    # p_hat and p integrate the same u, so after an arrival p_hat - p is that frame's error, whatever arrived
    # in between: each arrival must not add the corrections of the frames that arrived since its capture (it did,
    # and the estimate diverged: 4e11 px after 4 s at 50 ms).
    m = CallbackMeasurement(lambda p, t, k: p + offset(k), rate_hz=50.0, between_frames="dead_reckoning",
                            latency_s=latency_s)
    sol = run(m)
    err = (sol.x[:, 5:7] - sol.x[:, 0:2]) * 100.0
    k_arrived = np.floor((sol.t - latency_s) * 50.0 + 1e-9).astype(int)  # the latest frame that has arrived
    after = k_arrived >= 0
    expect = np.array([offset(k) for k in k_arrived[after]])
    np.testing.assert_allclose(err[after], expect, atol=1e-9)
    np.testing.assert_allclose(err[~after], 0.0, atol=1e-12)  # before the first arrival: the known start


def test_reset_starts_the_in_gate_motion_check_afresh():
    # A measurement reused for a second run (build() calls reset()) must give the same run: the in-gate score's
    # motion check (InGateTrack: its boxes, odometry displacement and refusal count) is part of the run's state,
    # like the frame log and the gate.
    from sourceseek.control import LoopConfig

    def fn(p, t, k):  # no estimate on every third frame: the in-gate score is asked about those
        return None if k % 3 == 0 else p + offset(k)

    def weak(prior, radius, score):  # a weak box inside the gate, 1.5 px to one side or the other of the prior
        return prior + (1.5 if int(prior[0] * 10.0) % 2 else -1.5)

    loop = LoopConfig(gate_px=4.0, gate_score=0.5, gate_score_motion=True)
    m = CallbackMeasurement(fn, rate_hz=50.0, loop=loop, in_gate_fn=weak)
    first = run(m, t=2.0)
    d1, log1 = m.describe(), m.log.arrays()
    assert d1["in_gate_frames"] > 0 and d1["in_gate_refused_by_motion"] > 0  # both paths ran
    second = run(m, t=2.0)
    d2, log2 = m.describe(), m.log.arrays()
    np.testing.assert_array_equal(second.x, first.x)
    np.testing.assert_array_equal(log2["in_gate"], log1["in_gate"])
    assert d2 == d1


def test_an_initial_mode_outside_the_controllers_modes_is_refused():
    # q = 3 flowed as mode 2 and jumped to 0, 3, 0, ...: q left {1, 2}
    from sourceseek.errors import ConfigError

    h = HybridSourceSeeker(HybridESParams(), COV, FIELD).build(None, dt=1e-3)
    for q in (3, 0, (1, 2), 1.5):
        with pytest.raises(ConfigError) as err:
            h.initial_state((0.25, 0.05), q=q)
        assert err.value.field == "q"
    assert h.initial_state((0.25, 0.05), q=2)[4] == 2.0


@pytest.mark.parametrize("kw", [dict(noise_px=-1.0), dict(dropout_prob=math.nan), dict(outlier_prob=2.0),
                                dict(outlier_px=math.inf)])
def test_the_noisy_oracles_options_are_refused_up_front_naming_them(kw):
    # they were plain ValueErrors (no SourceseekError: a traceback on the command line), raised only when the run
    # built its measurement, so a sweep spec with such [options] was planned and failed in every run
    from sourceseek.closedloop.camera import LoopOptions
    from sourceseek.control import NoisyMeasurement
    from sourceseek.errors import ConfigError
    from sourceseek.experiments.sweep_spec import SweepSpecError, build_spec

    (name, _), = kw.items()
    with pytest.raises(ConfigError) as err:
        NoisyMeasurement(**kw)
    assert err.value.field == name
    with pytest.raises(ConfigError) as err:
        LoopOptions(detector="noisy", **kw)
    assert err.value.field == f"loop.{name}"
    with pytest.raises(SweepSpecError, match=f"loop.{name}"):
        build_spec({"sweep": {"name": "x"}, "options": {"detector": "noisy", **kw}})
