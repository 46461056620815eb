"""Table 1's tracked block: the closed loop's in-gate rule (``LoopConfig.gate_score``) with a prior drawn near the
truth, beside the prior-free figures (which it must leave as they are)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from sourceseek.errors import ConfigError
from sourceseek.loopconfig import LoopConfig
from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.estimators import DetectorEstimator, detector_model_path
from sourceseek.perception.evaluate import (TRACKED_GATE_PX, TRACKED_IN_GATE, TRACKED_NONE, TRACKED_NORMAL,
                                            EvalConfig, _err_stats, _run_estimators, render_condition,
                                            run_evaluation, tracked_estimate, tracked_priors, tracked_summary)


def test_the_radius_is_the_robust_loops_gate():
    assert TRACKED_GATE_PX == LoopConfig().gate_px == 4.0


@pytest.mark.parametrize("field,value", [("tracked_score", 0.0), ("tracked_score", 1.5), ("tracked_score", "high"),
                                         ("tracked_score", True), ("tracked_prior_px", -0.5),
                                         ("tracked_prior_px", float("nan")), ("tracked_prior_px", "wide")])
def test_bad_tracked_options_name_the_field_and_the_fix(field, value):
    with pytest.raises(ConfigError) as ei:
        EvalConfig(**{field: value})
    assert ei.value.field == field and "e.g." in ei.value.fix


def test_tracked_options_parse():
    assert EvalConfig(tracked_score="off").tracked_score is None
    assert EvalConfig(tracked_score=None).tracked_score is None
    assert EvalConfig(tracked_score="0.4", tracked_prior_px="0").tracked_score == 0.4
    c = EvalConfig()
    assert c.tracked_score == 0.5 and c.tracked_prior_px == 1.0 and c.tracked_relative is True
    with pytest.raises(ConfigError, match="tracked_relative"):
        EvalConfig(tracked_relative="yes")


def test_cli_refuses_a_bad_tracked_score(tmp_path):
    from sourceseek.cli import app

    r = CliRunner().invoke(app, ["evaluate", "--out", str(tmp_path / "o"), "--tracked-score", "2"])
    assert r.exit_code == 2 and "tracked_score" in r.output and "--tracked-score" in r.output
    assert not (tmp_path / "o" / "table1.md").exists()


def test_priors_are_reproducible_and_spread_as_asked():
    truth = np.tile([[50.0, 30.0]], (4000, 1))
    a, b = tracked_priors(truth, 1.0, 7), tracked_priors(truth, 1.0, 7)
    assert np.array_equal(a, b) and not np.array_equal(a, tracked_priors(truth, 1.0, 8))
    assert np.std(a - truth, axis=0) == pytest.approx([1.0, 1.0], abs=0.05)
    assert np.array_equal(tracked_priors(truth, 0.0, 7), truth)


class _Boxes:
    """A detector whose frame holds fixed boxes: detect() keeps those at or above its threshold, candidates(s)
    those at or above s."""

    render_scale, input_shape, map_size_px = 2, (120, 200), (100.0, 60.0)

    def __init__(self, centres, scores, threshold):
        c = np.asarray(centres, float).reshape(-1, 2)
        self.boxes = Detections(np.hstack([c - 1.5, c + 1.5]), np.asarray(scores, float), np.zeros(len(c), np.int64))
        self.threshold = self.conf_threshold = threshold

    def candidates(self, s):
        k = self.boxes.confidence >= s
        return Detections(self.boxes.xyxy[k], self.boxes.confidence[k], self.boxes.class_id[k])

    def detect(self, image):
        return DetectionResult(self.candidates(self.threshold), {"pre": 0.1, "infer": 0.3, "post": 0.02})


def test_the_rule_own_estimate_in_the_gate_else_a_weaker_box_in_the_gate_else_none():
    est = DetectorEstimator(_Boxes([[20, 20], [60, 40]], [0.45, 0.9], threshold=0.6), "yolo")
    r = est.estimate(np.zeros((120, 200, 3), np.uint8))
    assert np.allclose(r.position_px, (60, 40))                      # the confident box
    pos, src, model, conf, _ = tracked_estimate(est, r, (60, 36), 4.0, 0.3, relative=False)
    assert src == TRACKED_NORMAL and np.allclose(pos, (60, 40))     # exactly 4 px away: inside (inclusive)
    pos, src, model, conf, _ = tracked_estimate(est, r, (21, 21), 4.0, 0.3, relative=False)
    assert src == TRACKED_IN_GATE and np.allclose(pos, (20, 20)) and conf == pytest.approx(0.45)
    assert tracked_estimate(est, r, (21, 21), 4.0, 0.5, relative=False)[:2] == (None, TRACKED_NONE)  # below it
    assert tracked_estimate(est, r, (40, 10), 4.0, 0.3, relative=False)[:2] == (None, TRACKED_NONE)  # none near
    # as the loop's gate_score (the default): a fraction of the detector's calibrated threshold (0.6 here)
    assert tracked_estimate(est, r, (21, 21), 4.0, 0.7)[1] == TRACKED_IN_GATE       # 0.45 >= 0.42
    assert tracked_estimate(est, r, (21, 21), 4.0, 0.8)[:2] == (None, TRACKED_NONE)  # 0.45 < 0.48


MODELS_DIR = os.environ.get("SOURCESEEK_TEST_MODELS_DIR") or None
needs_detectors = pytest.mark.skipif(
    not all(detector_model_path(k, MODELS_DIR).is_file() for k in ("yolo", "rtdetr")),
    reason="shipped detectors not built yet")


@pytest.fixture(scope="module")
def harsh_ocean1():
    """Ten harsh ocean1 frames (a background where both detectors miss most of them prior-free) and the shipped
    YOLOv10 and RT-DETR and the cascade."""
    from sourceseek.perception.estimators import load_estimator

    ests = {k: load_estimator(k, models_dir=MODELS_DIR) for k in ("yolo", "rtdetr", "cascade")}
    frames, truth = render_condition("ocean1", "harsh", n_frames=10, scale=ests["yolo"].render_scale, seed=321)
    return ests, frames, truth


@needs_detectors
def test_above_every_calibrated_threshold_the_block_is_the_prior_free_estimates_inside_the_gate(harsh_ocean1):
    """With an in-gate score no box reaches (1.0) and the prior at the truth, the tracked figures are exactly the
    prior-free estimates restricted to those within the gate, and nothing comes from the in-gate path."""
    ests, frames, truth = harsh_ocean1
    runs = _run_estimators(ests, frames, warmup=0, tracked=(truth.copy(), TRACKED_GATE_PX, 1.0, False))
    trk = tracked_summary(runs, truth)
    for k, v in runs.items():
        d = np.hypot(*(v["pos"] - truth).T)
        inside = np.where((d <= TRACKED_GATE_PX)[:, None], v["pos"], np.nan)
        assert np.array_equal(v["trk_pos"], inside, equal_nan=True), k
        assert not (v["trk_src"] == TRACKED_IN_GATE).any()
        ref = _err_stats(inside, truth)
        for m in ("miss_rate", "rmse_px", "gross_rate"):
            assert trk[k][m] == pytest.approx(ref[m], nan_ok=True), (k, m)
        assert trk[k]["detection_rate"] == pytest.approx(1.0 - ref["miss_rate"])


@needs_detectors
def test_a_prior_far_from_the_truth_finds_nothing_in_the_gate(harsh_ocean1):
    ests, frames, truth = harsh_ocean1
    far = truth + np.array([30.0, 0.0])
    runs = _run_estimators(ests, frames, warmup=0, tracked=(far, TRACKED_GATE_PX, 0.05, True))
    trk = tracked_summary(runs, truth)
    for k, v in runs.items():
        assert (v["trk_src"] == TRACKED_NONE).all() and np.isnan(v["trk_pos"]).all(), k
        assert trk[k]["detection_rate"] == 0.0 and trk[k]["miss_rate"] == 1.0


@needs_detectors
def test_with_a_prior_near_the_truth_the_in_gate_path_finds_what_the_threshold_refused(harsh_ocean1):
    """At 0.5 x the calibrated thresholds under harsh: every tracked estimate follows the rule (own estimate where
    inside the gate, else an in-gate box reaching half its detector's threshold within 4 px of the prior),
    RT-DETR's in-gate boxes are found on frames it missed prior-free, and the detection rate is at least the
    prior-free one inside the gate."""
    ests, frames, truth = harsh_ocean1
    prior = tracked_priors(truth, 1.0, 99)
    thr = {k: d.conf_threshold for k, d in ests["cascade"].detectors.items()}
    runs = _run_estimators(ests, frames, warmup=0, tracked=(prior, TRACKED_GATE_PX, 0.5, True))
    trk = tracked_summary(runs, truth)
    for k, v in runs.items():
        own = np.isfinite(v["pos"]).all(1) & (np.hypot(*(v["pos"] - prior).T) <= TRACKED_GATE_PX)
        assert np.array_equal(v["trk_src"] == TRACKED_NORMAL, own), k
        assert np.array_equal(v["trk_pos"][own], v["pos"][own])
        ing = v["trk_src"] == TRACKED_IN_GATE
        assert (np.hypot(*(v["trk_pos"][ing] - prior[ing]).T) <= TRACKED_GATE_PX + 1e-9).all()
        need = np.array([0.5 * thr[m] for m in v["trk_model"][ing]])
        assert (v["trk_conf"][ing] >= need).all() and (v["trk_ms"][ing] > 0).all()
        assert trk[k]["detection_rate"] >= own.mean()
    r = runs["rtdetr"]
    assert (r["trk_conf"][r["trk_src"] == TRACKED_IN_GATE] < thr["rtdetr"]).any()  # boxes the threshold refused
    assert ((r["trk_src"] == TRACKED_IN_GATE) & ~np.isfinite(r["pos"]).all(1)).sum() >= 3
    assert trk["rtdetr"]["detection_rate"] >= 0.5 > 1.0 - _err_stats(r["pos"], truth)["miss_rate"]
    assert (runs["cascade"]["trk_model"][runs["cascade"]["trk_src"] == TRACKED_IN_GATE] == "rtdetr").any()


@needs_detectors
def test_the_block_leaves_the_prior_free_table_as_it_is(tmp_path):
    """An evaluation with the block and one without: the same prior-free figures (every metric but the timings),
    and the block in the JSON and the Markdown only where it is on."""
    kw = dict(backgrounds=("ocean1",), regimes=("clean", "harsh"), n_frames=4, batch_size=0, warmup=1,
              estimators=("yolo", "rtdetr", "cascade"), models_dir=MODELS_DIR)
    on = run_evaluation(EvalConfig(**kw), out=tmp_path / "on", log=lambda m: None)
    off = run_evaluation(EvalConfig(**kw, tracked_score="off"), out=tmp_path / "off", log=lambda m: None)

    def no_ms(d):  # every figure but the timings, NaN written as a string (NaN != NaN)
        if isinstance(d, dict):
            return {k: no_ms(v) for k, v in d.items() if not k.startswith("ms_")}
        return "nan" if isinstance(d, float) and np.isnan(d) else d

    for name in on["conditions"]:
        assert no_ms(on["conditions"][name]["metrics"]) == no_ms(off["conditions"][name]["metrics"]), name
        assert "tracked" in on["conditions"][name] and "tracked" not in off["conditions"][name]
    data = json.loads((tmp_path / "on" / "table1.json").read_text())
    t = data["aggregates"]["regime harsh"]["tracked"]["rtdetr"]
    assert {"detection_rate", "miss_rate", "rmse_px", "gross_rate", "in_gate_share", "ms_mean", "ms_ratio"} <= set(t)
    td = data["tracked_definition"]
    assert td["radius_px"] == 4.0 and td["score"] == 0.5 and td["relative"] is True
    assert "## Tracked" in (tmp_path / "on" / "table1.md").read_text()
    assert "## Tracked" not in (tmp_path / "off" / "table1.md").read_text()
