"""The vectorised driver's camera frames (sweep_lockstep.VectorFrames) equal each robot's own frame sampler and
measurement (the per-robot path it replaces where it applies), run for run and frame for frame: the arcs, the
frame logs, the gate's state; with estimates that the gate rejects (and its reset after gate_reset_frames),
frames without an estimate, half-NaN estimates and a robot that leaves the camera's view, in both loop presets.
And the batched _from_result (sweep_fast.from_results) equals the estimator's on every kind of frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourceseek.experiments import sweep_lockstep
from sourceseek.experiments.sweep_fast import LockstepPerception, _estimator, from_results
from sourceseek.experiments.sweep_spec import build_spec, plan_runs


class _Injecting(LockstepPerception):
    """The real perception, then per run slot and perceived frame: outliers 9 px off (a run of seven in a row for
    slot 1, past the gate's reset), frames without an estimate, an estimate with one NaN coordinate."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.calls: dict[int, int] = {}

    def perceive_batch(self, ids, images, priors, first):
        out = super().perceive_batch(ids, images, priors, first)
        pos = out["position_px"]
        for k, i in enumerate(ids):
            c = self.calls[i] = self.calls.get(i, -1) + 1
            if c % 7 == 3 or (i == 1 and 20 <= c < 27):
                pos[k] += 9.0
            elif c % 11 == 5:
                pos[k] = np.nan
            elif c == 8:
                pos[k, 1] = np.nan
        return out


def _runs(preset):
    # the in-gate score (the robust loop's default since session 10) runs through the per-robot samplers, not
    # VectorFrames (tests/experiments/test_sweep_fast_gate_score.py): off here, so that VectorFrames is what is tested
    spec = build_spec({"sweep": {"name": "vf", "seed": 1, "t_final": 2.0, "fast": True, "lockstep": 3},
                       "options": {"detector": "yolo", "loop": preset, "gate_score": "off"},
                       "axes": {"start": {"values": [[25.0, 5.0], [0.3, 1.0], [0.3, 59.7]]}}})
    return plan_runs(spec)


def _advance(runs, vector, monkeypatch):
    monkeypatch.setattr(sweep_lockstep, "VECTOR_FRAMES", vector)
    est = _estimator("yolo", None, 1, (100.0, 60.0))
    perc = _Injecting(est, len(runs), roi=True)
    robots = [sweep_lockstep._setup(r, perc) for r in runs]
    res = sweep_lockstep._advance(robots, perc)
    assert all(r.vector_frames == vector for r in robots)
    return robots, res


@pytest.mark.parametrize("preset", ["robust", "paper"])
def test_vector_frames_equal_the_per_robot_samplers(preset, monkeypatch):
    runs = _runs(preset)
    rob_v, res_v = _advance(runs, True, monkeypatch)
    rob_s, res_s = _advance(runs, False, monkeypatch)
    gated = out_of_view = missed = 0
    for rv, rs, av, as_ in zip(rob_v, rob_s, res_v, res_s):
        for key in ("t", "x", "j", "jump_times"):
            np.testing.assert_array_equal(av[key], as_[key])
        assert (av["cause"], av["event"], av["n_steps"], av["v_saturated"]) == \
            (as_["cause"], as_["event"], as_["n_steps"], as_["v_saturated"])
        lv, ls = rv.meas.log.arrays(), rs.meas.log.arrays()
        assert set(lv) == set(ls)
        for key in lv:
            if key.startswith("ms_"):  # measured times: each path its own
                continue
            np.testing.assert_array_equal(lv[key], ls[key], err_msg=key)
        assert rv.meas.log.model == rs.meas.log.model and rv.meas.log.true_px == rs.meas.log.true_px
        assert all(type(v) is float for v in rv.meas.log.t) and all(type(v) is tuple for v in rv.meas.log.true_px)
        assert rv.meas._rejected_in_row == rs.meas._rejected_in_row and rv.counts == rs.counts
        gated += rv.meas.log.n_gated
        missed += rv.meas.log.n_missed
        out_of_view += rv.meas.log.out_of_view
    assert missed > 0 and out_of_view > 0  # the cases the stand-in and the start at the map's edge should reach
    if preset == "robust":
        assert gated > 0


def test_vector_frames_leave_blur_and_latency_to_the_samplers(monkeypatch):
    monkeypatch.setattr(sweep_lockstep, "VECTOR_FRAMES", True)
    est = _estimator("yolo", None, 1, (100.0, 60.0))
    for options, scenario in (({"latency_ms": 5.0}, {}), ({"latency_ms": "measured"}, {}),
                              ({}, {"degrade.preset": "mild"})):
        spec = build_spec({"sweep": {"name": "vf2", "seed": 1, "t_final": 0.1, "fast": True},
                           "options": {"detector": "yolo", **options}, "scenario": scenario,
                           "axes": {"seed": {"values": [0, 1]}}})
        runs = plan_runs(spec)
        perc = LockstepPerception(est, len(runs), roi=True)
        robots = [sweep_lockstep._setup(r, perc) for r in runs]
        sweep_lockstep._advance(robots, perc)
        assert not any(r.vector_frames for r in robots), (options, scenario)


def test_from_results_is_the_estimators_from_result():
    from sourceseek.perception.detections import DetectionResult, Detections

    est = _estimator("yolo", None, 1, (100.0, 60.0))
    cases = [Detections.empty(),
             Detections(np.array([[10.0, 10.0, 14.0, 13.0]]), np.array([0.9]), np.array([0])),
             Detections(np.array([[10.0, 10.0, 14.0, 13.0], [50.1, 20.3, 54.7, 24.9], [3.0, 4.0, 5.0, 6.0]]),
                        np.array([0.5, 0.8, 0.8]), np.array([0, 0, 1])),  # a tie: the first of the best
             Detections(np.array([[98.0, 10.0, 103.0, 14.0]]), np.array([0.7]), np.array([0])),  # centre off the map
             Detections(np.array([[-3.0, 58.0, 1.0, 63.0], [20.0, 20.0, 24.0, 24.0]]), np.array([0.9, 0.2]),
                        np.array([0, 0])),  # best off, second on the map: off (the best box decides)
             Detections(np.array([[98.0, 57.0, 102.0, 63.0]]), np.array([0.6]), np.array([0])),  # centre on the corner
             ]
    results = [DetectionResult(d) for d in cases]
    pos, conf, n = from_results(results, est.map_size_px)
    for k, res in enumerate(results):
        p, c, m, _ = est._from_result(res, "yolo")
        if p is None:
            assert np.isnan(pos[k]).all()
        else:
            np.testing.assert_array_equal(pos[k], p)
        assert (conf[k], n[k]) == (c, m)
    assert math.isnan(pos[3, 0]) and not math.isnan(pos[5, 0])
