"""The measurement seam's two safeguards of session 8 (``LoopConfig.second_opinion``, ``LoopConfig.gate_reset``):
RT-DETR asked about the same frame when the chosen estimate falls outside the gate, and a gate reset that
accepts a re-acquisition only when the rejected estimates move with the robot's dead-reckoned motion (a
stationary decoy does not). Each is checked on, and off (the old behaviour, exactly)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourceseek.control import CallbackMeasurement, FrameEstimate, LoopConfig
from sourceseek.control.measurement import InnovationGate, sector_distance
from sourceseek.world.scenario import paper_scenario

DECOY = np.array([60.0, 47.5])  # where YOLOv10 boxes a wave pattern on ocean2 under harsh (session 7)
YOLO_MS = {"render": 1.0, "eca": 0.0, "pre": 0.5, "infer": 2.0, "post": 0.5, "total": 4.0}
RTDETR_MS = {"render": 0.0, "eca": 0.0, "pre": 1.0, "infer": 6.0, "post": 1.0, "total": 8.0}


def _yolo(pos):
    return FrameEstimate(None if pos is None else np.asarray(pos, float), 3.0, model="yolo", confidence=0.7,
                         n_detections=0 if pos is None else 1, timings_ms=dict(YOLO_MS))


def _rtdetr(pos):
    return FrameEstimate(None if pos is None else np.asarray(pos, float), 8.0, model="rtdetr", confidence=0.9,
                         n_detections=0 if pos is None else 1, timings_ms=dict(RTDETR_MS))


# ------------------------------------------------------------------------------------------- second opinion
def _second_opinion_measurement(mode, yolo_pos, rtdetr_pos, calls, **loop):
    def second(tp, t, k):
        calls.append(k)
        return _rtdetr(rtdetr_pos(tp) if callable(rtdetr_pos) else rtdetr_pos)

    return CallbackMeasurement(lambda tp, t, k: _yolo(yolo_pos), rate_hz=50.0,
                               loop=LoopConfig(second_opinion=mode, latency_ms="measured", **loop),
                               second_opinion_fn=second)


def test_second_opinion_replaces_a_decoy_with_rtdetrs_estimate_and_counts_its_time():
    p = np.array([25.0, 5.0])
    calls: list = []
    m = _second_opinion_measurement("gate", DECOY, lambda tp: tp, calls)
    est, latency = m.frame(p, 0.0, 0, prior_px=p)
    np.testing.assert_allclose(est, p)  # RT-DETR's estimate, inside the gate: accepted
    assert calls == [0]
    a = m.log.arrays()
    assert a["model"].tolist() == ["rtdetr"] and a["second_opinion"].tolist() == [True]
    assert not a["gated"][0] and a["had_estimate"][0]
    np.testing.assert_allclose(a["measured_px"][0], p)
    # the frame's time is both detectors' (one render), its measured latency both compute times
    assert a["ms_total"][0] == pytest.approx(12.0) and a["ms_infer"][0] == pytest.approx(8.0)
    assert a["ms_render"][0] == pytest.approx(1.0) and latency == pytest.approx(0.011)
    assert m.describe()["second_opinion_frames"] == 1 and m.describe()["second_opinion_used"] == 1


def test_second_opinion_off_is_the_old_gate():
    p = np.array([25.0, 5.0])
    calls: list = []
    m = _second_opinion_measurement("off", DECOY, lambda tp: tp, calls)
    est, latency = m.frame(p, 0.0, 0, prior_px=p)
    assert est is None and calls == []  # rejected by the gate, nobody else asked
    a = m.log.arrays()
    assert a["model"].tolist() == ["yolo"] and a["gated"].tolist() == [True]
    assert a["second_opinion"].tolist() == [False] and a["ms_total"][0] == pytest.approx(4.0)
    assert latency == pytest.approx(0.003) and "second_opinion_frames" not in m.describe()


def test_second_opinion_only_where_the_estimate_is_doubted():
    p = np.array([25.0, 5.0])
    calls: list = []
    near = _second_opinion_measurement("gate", p + 1.0, lambda tp: tp, calls)
    np.testing.assert_allclose(near.frame(p, 0.0, 0, prior_px=p)[0], p + 1.0)  # inside the gate: YOLOv10's
    miss = _second_opinion_measurement("gate", None, lambda tp: tp, calls)
    assert miss.frame(p, 0.0, 0, prior_px=p)[0] is None  # a miss is not doubted under "gate"
    assert calls == []
    either = _second_opinion_measurement("gate_or_miss", None, lambda tp: tp, calls)
    np.testing.assert_allclose(either.frame(p, 0.0, 7, prior_px=p)[0], p)
    assert calls == [7] and either.log.model == ["rtdetr"]
    no_gate = _second_opinion_measurement("gate", DECOY, lambda tp: tp, calls, gate_px="off")
    np.testing.assert_allclose(no_gate.frame(p, 0.0, 0, prior_px=p)[0], DECOY)  # no gate: nothing doubted
    assert calls == [7]


def test_where_rtdetr_sees_nothing_the_doubted_estimate_goes_through_the_gate_as_before():
    # (a veto, RT-DETR's miss rejecting YOLOv10's box outright, was tried: on cracked land RT-DETR misses the robot
    # YOLOv10 sees, the rejections never reach the reset and the hybrid lost the run it won without the option)
    p = np.array([25.0, 5.0])
    calls: list = []
    m = _second_opinion_measurement("gate", DECOY, None, calls)
    accepted = [k for k in range(12) if m.frame(p, 0.02 * k, k, prior_px=p)[0] is not None]
    assert accepted == [5, 11]  # the gate's own reset, as without the option (gate_reset "any")
    a = m.log.arrays()
    assert a["second_opinion"].all() and (a["model"] == "yolo").all() and len(calls) == 12
    np.testing.assert_allclose(a["measured_px"], np.tile(DECOY, (12, 1)))
    assert a["ms_total"][0] == pytest.approx(12.0)  # RT-DETR's time counted all the same
    assert m.describe()["second_opinion_used"] == 0
    motion = _second_opinion_measurement("gate", DECOY, None, [], gate_reset="motion")
    assert all(motion.frame(p, 0.02 * k, k, prior_px=p)[0] is None for k in range(12))  # no motion: no reset


# ------------------------------------------------------------------------------------------- motion reset
def test_sector_distance():
    d = np.array([6.0, 0.0])
    assert sector_distance(d, d, 1.5, 20.0) == 0.0
    rot = np.array([6 * math.cos(math.radians(15)), 6 * math.sin(math.radians(15))])
    assert sector_distance(rot * 1.4, d, 1.5, 20.0) == 0.0  # G = 1.4 Rot(15 deg): inside the bound
    assert sector_distance(d * 2.0, d, 1.5, 20.0) == pytest.approx(3.0)  # 12 px against at most 9
    assert sector_distance(d, np.zeros(2), 1.5, 20.0) == pytest.approx(6.0)  # a stationary decoy: |d_ref|
    # outside the wedge: distance to its edge ray at 20 deg
    off = np.array([6 * math.cos(math.radians(50)), 6 * math.sin(math.radians(50))])
    assert sector_distance(off, d, 1.5, 20.0) == pytest.approx(6 * math.sin(math.radians(30)))
    assert sector_distance(-d, d, 1.5, 20.0) > 6.0


A, OMEGA = 5.0, 80.0  # the paper's dither: 5 px at 80 rad/s (400 px/s)


def _drive(m, estimate_at, *, scale, heading_deg, offset_px=(10.0, 0.0), frames=100):
    """A robot on the dither circle drifting right, seen by ``estimate_at(k, p)``; the prior is dead-reckoned with
    G = scale Rot(heading) from the start (``offset_px`` off the truth) and set to each accepted estimate.
    Returns the frame indices whose estimate was accepted."""
    th = math.radians(heading_deg)
    G = scale * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])

    def p(t):
        return np.array([25.0 + 4.0 * t + A * math.cos(OMEGA * t), 30.0 + A * math.sin(OMEGA * t)])

    anchor_t, anchor_hat = 0.0, p(0.0) + np.asarray(offset_px)
    accepted = []
    for k in range(frames):
        t = k / 50.0
        prior = anchor_hat + G @ (p(t) - p(anchor_t))
        est, _ = m.frame(p(t), t, k, prior_px=prior)
        if est is not None:
            accepted.append(k)
            anchor_t, anchor_hat = t, np.asarray(est, float)
    return accepted


def _scripted(fn, **loop):
    return CallbackMeasurement(fn, rate_hz=50.0, loop=LoopConfig(**loop))


@pytest.mark.parametrize("scale, heading", [(1.2, 10.0), (1.5, 20.0)])
def test_a_stationary_decoy_is_never_accepted_while_the_robot_moves(scale, heading):
    rng = np.random.default_rng(3)

    def decoy(tp, t, k):
        return DECOY + rng.normal(0.0, 0.2, 2)  # boxed again and again, with a little jitter

    m = _scripted(decoy, gate_reset="motion", odometry_scale=scale, odometry_heading_error_deg=heading)
    assert _drive(m, decoy, scale=scale, heading_deg=heading) == []
    assert m.log.n_gated == 100 and m.describe()["gate_resets_refused"] == 95
    # the old reset accepts it after every 5 rejections in a row
    old = _scripted(decoy, gate_reset="any", odometry_scale=scale, odometry_heading_error_deg=heading)
    assert _drive(old, decoy, scale=scale, heading_deg=heading)[0] == 5


@pytest.mark.parametrize("scale, heading", [(1.2, 10.0), (1.5, 20.0), (1 / 1.5, -20.0)])
def test_a_true_reacquisition_within_the_odometry_bound_is_accepted(scale, heading):
    rng = np.random.default_rng(4)

    def robot(tp, t, k):
        return tp + rng.normal(0.0, 0.3, 2)  # the detectors' error under harsh is 0.19 px median, 0.66 px p99

    m = _scripted(robot, gate_reset="motion", odometry_scale=scale, odometry_heading_error_deg=heading)
    accepted = _drive(m, robot, scale=scale, heading_deg=heading)  # 10 px off: the gate rejects the first five
    assert accepted[0] == 5 and m.describe()["gate_reacquisitions"] >= 1
    assert max(m.log.error_px(accepted_only=True)[accepted]) < 1.5


def test_interleaved_decoys_and_robot_only_the_robot_is_reacquired():
    rng = np.random.default_rng(5)

    def mixed(tp, t, k):
        return DECOY + rng.normal(0.0, 0.2, 2) if k % 3 else tp + rng.normal(0.0, 0.3, 2)

    m = _scripted(mixed, gate_reset="motion", odometry_scale=1.5, odometry_heading_error_deg=20.0)
    accepted = _drive(m, mixed, scale=1.5, heading_deg=20.0)
    assert accepted and all(k % 3 == 0 for k in accepted)  # never a decoy
    old = _scripted(mixed, gate_reset="any", odometry_scale=1.5, odometry_heading_error_deg=20.0)
    assert any(k % 3 for k in _drive(old, mixed, scale=1.5, heading_deg=20.0))  # the old reset takes decoys


def test_gate_reset_any_is_the_old_rule_exactly():
    rng = np.random.default_rng(6)
    gate = InnovationGate(LoopConfig(gate_px=4.0, gate_reset_frames=3))
    row = 0
    for _ in range(2000):
        prior = rng.uniform(0, 60, 2)
        est = None if rng.random() < 0.2 else prior + rng.normal(0, 4.0, 2)
        # the rule of sessions 1-7 (Measurement.frame before the InnovationGate)
        old = False
        if est is not None:
            if math.hypot(*(est - prior)) > 4.0 and row < 3:
                old, row = True, row + 1
            else:
                row = 0
        assert gate.decide(est, prior) == old
        assert gate.rejected_in_row == row


def test_motion_reset_in_the_closed_loop_keeps_the_decoy_out():
    """The simulator's own loop (dither, odometry error 1.5x / 20 deg): a perception that boxes the decoy on most
    frames and the robot on some. The old reset lets decoys through; the motion reset takes only the robot."""
    from sourceseek.closedloop.simulate import simulate

    def mixed(tp, t, k):  # the robot every 25th frame (half a second), the decoy on every other frame
        return np.asarray(tp, float) if k % 25 == 0 else (DECOY.copy() if k % 2 else None)

    out = {}
    for mode in ("any", "motion"):
        loop = LoopConfig(gate_reset=mode, odometry_scale=1.5, odometry_heading_error_deg=20.0)
        out[mode] = simulate(paper_scenario(), measurement=CallbackMeasurement(mixed, rate_hz=50.0, loop=loop),
                             t_final=6.0).frames
    assert np.nanmax(out["any"].error_px(accepted_only=True)) > 30.0
    e = out["motion"].error_px(accepted_only=True)
    assert out["motion"].n_accepted > 0 and np.nanmax(e) < 1e-6


# ------------------------------------------------------------------------------------------- bad values
# (the bad values of the new settings are in tests/control/test_loop_config.py, with the others)
def test_motion_reset_with_zoh_is_fine_without_a_gate():
    c = LoopConfig.from_preset("paper", gate_reset="motion")  # no gate: nothing to reset
    assert c.gate_px is None and c.gate_reset == "motion"
