"""The loop's in-gate score (``LoopConfig.gate_score``): on a frame that gives the controller no estimate (none above
the calibrated threshold, or the gate rejected it), a weaker box inside the gate is accepted instead. Checked on the
measurement seam with stand-in perceptions: what is accepted, what is refused, what the log and the timings say,
that the gate's reset count is left as the confident estimates set it, and that off is the old loop exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourceseek.control import CallbackMeasurement, FrameEstimate, LoopConfig
from sourceseek.errors import ConfigError
from sourceseek.loopconfig import DEFAULT_GATE_SCORE

P = np.array([25.0, 5.0])
DECOY = np.array([60.0, 47.5])
MS = {"render": 1.0, "eca": 0.0, "pre": 0.5, "infer": 2.0, "post": 0.5, "total": 4.0}


def _main(pos):
    return FrameEstimate(None if pos is None else np.asarray(pos, float), 3.0, model="yolo", confidence=0.7,
                         n_detections=0 if pos is None else 1, timings_ms=dict(MS))


def _measurement(main_pos, weak_pos, calls, **loop):
    def weak(prior, radius, score):
        calls.append((tuple(prior), radius, score))
        if weak_pos is None:
            return None
        return FrameEstimate(np.asarray(weak_pos, float), 0.2, model="rtdetr", confidence=0.35, n_detections=3,
                             timings_ms={"post": 0.2, "total": 0.2})

    loop.setdefault("gate_score_motion", False)  # the motion check has its own tests below
    return CallbackMeasurement(lambda tp, t, k: _main(main_pos), rate_hz=50.0,
                               loop=LoopConfig(latency_ms="measured", **loop), in_gate_fn=weak)


def test_a_weak_box_inside_the_gate_is_accepted_on_a_miss_and_logged_as_such():
    calls: list = []
    m = _measurement(None, P + [1.0, -1.0], calls, gate_score=0.3)
    est, latency = m.frame(P, 0.0, 0, prior_px=P)
    np.testing.assert_allclose(est, P + [1.0, -1.0])
    assert calls == [((25.0, 5.0), 4.0, 0.3)]                 # asked with the gate's radius and the score
    a = m.log.arrays()
    assert a["in_gate"].tolist() == [True] and a["had_estimate"].tolist() == [True] and not a["gated"][0]
    assert a["model"].tolist() == ["rtdetr"] and a["confidence"][0] == pytest.approx(0.35)
    assert a["n_detections"][0] == 3
    assert a["ms_total"][0] == pytest.approx(4.2) and a["ms_post"][0] == pytest.approx(0.7)  # its decode added
    assert latency == pytest.approx(0.0032)                   # both compute times
    assert m.describe()["in_gate_frames"] == 1 and m.log.n_accepted == 1


def test_a_weak_box_outside_the_gate_is_refused():
    calls: list = []
    m = _measurement(None, P + [4.5, 0.0], calls, gate_score=0.3)  # the callback ignores the radius: checked again
    est, _ = m.frame(P, 0.0, 0, prior_px=P)
    assert est is None and m.log.arrays()["in_gate"].tolist() == [False] and len(calls) == 1


def test_a_rejected_confident_decoy_is_replaced_but_still_counts_towards_the_gate_reset():
    calls: list = []
    m = _measurement(DECOY, P + 0.5, calls, gate_score=0.3, gate_reset_frames=3)
    for k in range(3):
        est, _ = m.frame(P, 0.02 * k, k, prior_px=P)
        np.testing.assert_allclose(est, P + 0.5)              # the weak box near the robot each time
        assert m.gate.rejected_in_row == k + 1                # the decoy's rejections keep counting
    a = m.log.arrays()
    assert a["in_gate"].all() and not a["gated"].any()
    # without a weak box the old reset rule applies unchanged: the 4th decoy is accepted (gate_reset "any")
    m2 = _measurement(DECOY, None, [], gate_score=0.3, gate_reset_frames=3)
    got = [m2.frame(P, 0.02 * k, k, prior_px=P)[0] for k in range(4)]
    assert all(g is None for g in got[:3]) and np.allclose(got[3], DECOY)


def test_off_is_the_old_loop_and_nothing_is_asked_without_a_prior_or_where_the_estimate_is_accepted():
    calls: list = []
    off = _measurement(None, P, calls, gate_score="off")
    assert off.frame(P, 0.0, 0, prior_px=P)[0] is None and calls == []
    assert off.log.arrays()["in_gate"].tolist() == [False] and "in_gate_frames" not in off.describe()
    on = _measurement(None, P, calls, gate_score=0.3)
    assert on.frame(P, 0.0, 0, prior_px=None)[0] is None and calls == []     # no prior: no gate to look in
    good = _measurement(P + 1.0, P, calls, gate_score=0.3)
    np.testing.assert_allclose(good.frame(P, 0.0, 0, prior_px=P)[0], P + 1.0)  # the confident estimate
    assert calls == [] and good.log.arrays()["in_gate"].tolist() == [False]


@pytest.mark.parametrize("kw, fix", [
    (dict(gate_score=0.0), "(0, 1]"),
    (dict(gate_score=1.5), "(0, 1]"),
    (dict(gate_score="high"), "0.5"),
    (dict(gate_score=True), "0.5"),
])
def test_bad_gate_scores_name_the_field_and_the_fix(kw, fix):
    with pytest.raises(ConfigError) as err:
        LoopConfig.from_preset("robust", **kw)
    assert err.value.field == "loop.gate_score" and fix in err.value.fix


def test_the_motion_check_needs_dead_reckoning_and_a_bool():
    with pytest.raises(ConfigError) as err:
        LoopConfig.from_preset("robust", gate_score=0.3, between_frames="zoh", gate_score_motion=True)
    assert err.value.field == "loop.gate_score_motion" and "dead_reckoning" in err.value.fix
    LoopConfig.from_preset("robust", gate_score=0.3, between_frames="zoh")  # fine: the check is off by default
    with pytest.raises(ConfigError, match="loop.gate_score_motion"):
        LoopConfig.from_preset("robust", gate_score=0.3, gate_score_motion="yes")


# ---------------------------------------------------------------------------------------------- the motion check
DITHER_STEP = np.array([7.2, 0.0])  # about the dither's displacement between two 50 Hz frames (5 px at 80 rad/s)


def _walk(boxes, priors, truth=None):
    """A measurement with the motion check; frame k: the perception finds no confident box, the weak box is
    ``boxes[k]`` (or None), the controller's estimate ``priors[k]``. Returns the accepted estimates."""
    state = {"k": 0}

    def weak(prior, radius, score):
        b = boxes[state["k"]]
        return None if b is None else FrameEstimate(np.asarray(b, float), 0.1, model="rtdetr", confidence=0.4)

    m = CallbackMeasurement(lambda tp, t, k: _main(None), rate_hz=50.0,
                            loop=LoopConfig(gate_score=0.3, gate_score_motion=True), in_gate_fn=weak)
    out = []
    for k, pr in enumerate(priors):
        state["k"] = k
        est, _ = m.frame(np.asarray(pr if truth is None else truth[k], float), 0.02 * k, k,
                         prior_px=np.asarray(pr, float))
        out.append(est)
    return out, m


def test_a_weak_box_that_stays_put_while_the_robot_moves_is_never_accepted():
    """A box of the scene (fixed) under a dead-reckoned estimate that circles with the dither (5 px at 1.6 rad per
    frame) and drifts 0.3 px a frame: whenever it lies inside the gate it is offered, and none is accepted, while
    the same run without the check accepts it every time."""
    ang = 1.6 * np.arange(60)
    priors = [P + 5.0 * np.array([math.cos(a), math.sin(a)]) + [0.3 * k, 0.0] for k, a in enumerate(ang)]
    junk = P + [8.0, 0.0]
    boxes = [junk if np.hypot(*(junk - pr)) <= 4.0 else None for pr in priors]
    offered = sum(b is not None for b in boxes)
    assert offered >= 8
    got, m = _walk(boxes, priors)
    assert all(g is None for g in got)
    assert m.describe()["in_gate_refused_by_motion"] == offered and m.describe()["in_gate_frames"] == 0
    m2 = CallbackMeasurement(lambda tp, t, k: _main(None), rate_hz=50.0,
                             loop=LoopConfig(gate_score=0.3, gate_score_motion=False),
                             in_gate_fn=lambda pr, r, sc: junk)
    got2 = [m2.frame(pr, 0.02 * k, k, prior_px=pr)[0] for k, pr in enumerate(priors)]
    assert sum(g is not None for g in got2) >= offered  # without the check the estimate is pulled onto it


def test_a_weak_box_that_moves_with_the_dead_reckoned_motion_is_accepted_from_the_second_frame():
    priors = [P + k * DITHER_STEP for k in range(6)]                    # dead reckoning moves 7.2 px a frame
    boxes = [pr + [0.4, -0.3] for pr in priors]                          # the robot's weak boxes move alike
    got, m = _walk(boxes, priors)
    assert got[0] is None                                                # nothing earlier to compare with
    for g, b in zip(got[1:], boxes[1:]):
        np.testing.assert_allclose(g, b)
    assert m.describe()["in_gate_frames"] == 5 and m.describe()["in_gate_refused_by_motion"] == 1


def test_the_check_uses_dead_reckonings_displacement_not_the_corrected_estimate():
    """After an accepted box the controller's estimate jumps onto it; the next frame's dead-reckoned motion is
    measured from there (the anchor), so a robot whose estimate keeps being corrected is still followed."""
    truth = [P + k * DITHER_STEP for k in range(6)]
    boxes = [tp + [0.2, 0.1] for tp in truth]
    # the controller's estimate: 1.5 px off at each frame before the correction (what the accepted box then fixes)
    priors = [tp + [1.5, 0.0] for tp in truth]
    got, m = _walk(boxes, priors, truth)
    assert got[0] is None and all(g is not None for g in got[1:])


def test_gate_score_is_written_only_where_it_acts():
    from sourceseek.experiments.sweep_fast import _unsupported_options
    from sourceseek.world.scenario import Scenario

    off = LoopConfig(gate_score="off")
    assert off.gate_score is None and off.describe()["gate_score"] == "off"
    # the robust loop's default is on (session 10), so "off" is written and reads back as off
    assert off.to_dict()["gate_score"] == "off" and Scenario.from_dict({"loop": off.to_dict()}).loop == off
    assert LoopConfig().gate_score == DEFAULT_GATE_SCORE == 0.5 and LoopConfig().to_dict()["gate_score"] == 0.5
    assert LoopConfig.from_preset("paper").gate_score is None       # the paper's loop (eq. 12) has none
    on = LoopConfig(gate_score=0.3)
    assert on.to_dict()["gate_score"] == 0.3 and on.overrides() == {"gate_score": 0.3}
    assert Scenario.from_dict({"loop": on.to_dict()}).loop == on
    assert Scenario.from_dict({"loop": {"preset": "robust"}}).loop.gate_score == 0.5  # a table without it: default
    paper = LoopConfig.from_preset("paper", gate_score=0.5)  # no gate: allowed (reproduce runs both loops), inert
    calls: list = []
    m = CallbackMeasurement(lambda tp, t, k: _main(None), rate_hz=50.0, loop=paper,
                            in_gate_fn=lambda *a: calls.append(a) or P)
    assert m.frame(P, 0.0, 0, prior_px=P)[0] is None and calls == []
    # the fast sweep loop implements the in-gate score, whichever way it is set
    # (tests/experiments/test_sweep_fast_gate_score.py)
    assert _unsupported_options({"detector": "yolo", "gate_score": 0.3}) == []
    assert _unsupported_options({"detector": "yolo", "loop": on.to_dict()}) == []
    assert _unsupported_options({"detector": "yolo", "loop": LoopConfig().to_dict()}) == []
    assert _unsupported_options({"detector": "yolo", "loop": off.to_dict()}) == []


def test_the_command_line_takes_gate_score(tmp_path):
    import json

    from typer.testing import CliRunner

    from sourceseek.cli import app

    r = CliRunner().invoke(app, ["run", "--detector", "noisy", "--out", str(tmp_path / "x"), "--gate-score", "0"])
    assert r.exit_code != 0 and "loop.gate_score" in " ".join(r.output.split())
    out = tmp_path / "ok"
    r = CliRunner().invoke(app, ["run", "--detector", "noisy", "--t-final", "0.2", "--no-animation", "--no-progress",
                                 "--gate-score", "0.25", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert json.loads((out / "summary.json").read_text())["loop"]["gate_score"] == 0.25


def test_reproduce_takes_gate_score_for_both_loops():
    from sourceseek.experiments.reproduce import ReproduceConfig, plan_jobs

    cfg = ReproduceConfig(loops=("robust", "paper"), loop_overrides=(("gate_score", 0.5),), backgrounds=("grassland",),
                          detectors=("yolo",), random_starts=0, saddle_comparison=False)
    _, jobs = plan_jobs(cfg)
    loops = {LoopConfig.from_preset(j.loop, **dict(j.loop_overrides)) for j in jobs}
    assert {c.gate_score for c in loops} == {0.5} and {c.gate_px for c in loops} == {4.0, None}
