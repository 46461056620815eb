"""Hybrid / single / cascade / fused / oracle estimators: routing by the ECA, fusion, timings, misses, off-map, bad input.

The estimator logic (routing, picking, counting) is tested with the shipped models where they
exist; the no-detection and off-map branches are also driven deterministically by detectors that
return exactly those outputs (the estimator, not the detector, is under test there).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.eca import EcaError, default_eca_path
from sourceseek.perception.estimators import (CASCADE_ESCALATE_BELOW, FUSED_AGREE_PX, FUSED_WEIGHTS_RTDETR,
                                              CascadeEstimator, DetectorEstimator, EcaSchedule, EstimatorError,
                                              FusedEstimator, HybridEstimator, OracleEstimator, detector_model_path,
                                              fusion_weights, load_estimator)

SHAPE = (120, 200, 3)
# Models under test: the shipped ones, or a folder named by SOURCESEEK_TEST_MODELS_DIR (development).
MODELS_DIR = os.environ.get("SOURCESEEK_TEST_MODELS_DIR") or None


def _shipped(*names) -> bool:
    paths = [detector_model_path(k, MODELS_DIR) for k in names if k != "eca"]
    if "eca" in names:
        paths.append(Path(MODELS_DIR) / "eca.onnx" if MODELS_DIR else default_eca_path())
    return all(p.is_file() for p in paths)


needs_detectors = pytest.mark.skipif(not _shipped("yolo", "rtdetr"), reason="shipped detectors not built yet")
needs_all = pytest.mark.skipif(not _shipped("yolo", "rtdetr", "eca"), reason="shipped detectors/ECA not built yet")


class FixedDetector:
    """Returns the same boxes for every frame (drives the estimator's branches deterministically)."""

    render_scale = 2
    input_shape = SHAPE[:2]
    map_size_px = (100.0, 60.0)

    def __init__(self, boxes_xyxy, conf):
        self.dets = Detections(np.asarray(boxes_xyxy, float).reshape(-1, 4), np.asarray(conf, float),
                               np.zeros(len(conf), np.int64))
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        return DetectionResult(self.dets, {"pre": 0.1, "infer": 0.2, "post": 0.05})

    def detect_batch(self, images):
        return [self.detect(im) for im in images]


class FixedEca:
    """An ECA whose output is a fixed p_rtdetr."""

    input_shape = SHAPE
    threshold = 0.5
    path = "fixed"
    info: dict = {}

    def __init__(self, p):
        self.p = p

    def prob_rtdetr(self, frame):
        return self.p

    def prob_rtdetr_batch(self, frames):
        return np.full(len(frames), self.p)


def _frame(value=90):
    return np.full(SHAPE, value, np.uint8)


def test_no_detection_is_counted_not_raised():
    est = DetectorEstimator(FixedDetector(np.zeros((0, 4)), []), "yolo")
    r = est.estimate(_frame())
    assert r.position_px is None and not r.has_estimate
    assert r.n_detections == 0 and r.confidence == 0.0 and not r.off_map and r.model == "yolo"
    est.estimate(_frame())
    assert est.counters["frames"] == 2 and est.counters["no_detection"] == 2 and est.counters["off_map"] == 0


def test_highest_confidence_box_and_off_map():
    boxes = [[10, 10, 14, 12], [40, 20, 44, 24]]
    est = DetectorEstimator(FixedDetector(boxes, [0.4, 0.9]), "rtdetr")
    r = est.estimate(_frame())
    np.testing.assert_allclose(r.position_px, [42.0, 22.0])
    assert r.n_detections == 2 and r.confidence == pytest.approx(0.9) and r.model == "rtdetr"
    off = DetectorEstimator(FixedDetector([[98, 58, 106, 66]], [0.8]), "yolo")  # centre (102, 62): off the map
    r = off.estimate(_frame())
    assert r.position_px is None and r.off_map and off.counters["off_map"] == 1


def test_hybrid_routes_by_eca_output_and_falls_back():
    yolo = FixedDetector([[10, 10, 14, 12]], [0.9])
    rtdetr = FixedDetector([[50, 40, 54, 42]], [0.8])
    for p, want, pos in ((0.2, "yolo", [12, 11]), (0.7, "rtdetr", [52, 41])):
        h = HybridEstimator(FixedEca(p), {"yolo": yolo, "rtdetr": rtdetr})
        r = h.estimate(_frame())
        assert r.model == want and r.eca_prob_rtdetr == pytest.approx(p)
        np.testing.assert_allclose(r.position_px, pos)
        assert set(r.timings_ms) == {"eca", "pre", "infer", "post", "total"}
        assert r.timings_ms["pre"] == pytest.approx(0.1) and r.timings_ms["infer"] == pytest.approx(0.2)
        assert r.timings_ms["total"] >= r.timings_ms["eca"] >= 0
    calls = (yolo.calls, rtdetr.calls)
    assert calls == (1, 1)  # each frame ran only the picked detector
    # the picked detector misses: without fallback -> no estimate; with fallback -> the other one
    empty = FixedDetector(np.zeros((0, 4)), [])
    h = HybridEstimator(FixedEca(0.1), {"yolo": empty, "rtdetr": rtdetr})
    r = h.estimate(_frame())
    assert r.position_px is None and r.model == "yolo" and h.counters["no_detection"] == 1
    h = HybridEstimator(FixedEca(0.1), {"yolo": empty, "rtdetr": rtdetr}, fallback_on_miss=True)
    r = h.estimate(_frame())
    assert r.fallback and r.model == "rtdetr"
    np.testing.assert_allclose(r.position_px, [52, 41])
    assert r.timings_ms["infer"] == pytest.approx(0.4)  # both detectors' time is counted
    assert h.counters["fallback"] == 1


def test_cascade_escalates_on_miss_and_low_score_only():
    rtdetr = FixedDetector([[50, 40, 54, 42]], [0.8])
    sure, unsure = FixedDetector([[10, 10, 14, 12]], [0.9]), FixedDetector([[10, 10, 14, 12]], [0.7])
    # a confident YOLOv10 box: RT-DETR does not run, the estimate is YOLOv10's
    c = CascadeEstimator({"yolo": sure, "rtdetr": rtdetr}, escalate_below=0.8)
    r = c.estimate(_frame())
    assert r.model == "yolo" and not r.escalated and rtdetr.calls == 0 and r.eca_prob_rtdetr is None
    np.testing.assert_allclose(r.position_px, [12, 11])
    assert r.timings_ms["eca"] == 0.0 and r.timings_ms["infer"] == pytest.approx(0.2)
    # a box below escalate_below: RT-DETR runs and its estimate is used; both detectors' time counted
    c = CascadeEstimator({"yolo": unsure, "rtdetr": rtdetr}, escalate_below=0.8)
    r = c.estimate(_frame())
    assert r.model == "rtdetr" and r.escalated and rtdetr.calls == 1 and r.confidence == pytest.approx(0.8)
    np.testing.assert_allclose(r.position_px, [52, 41])
    assert r.timings_ms["infer"] == pytest.approx(0.4) and r.timings_ms["total"] >= 0
    # the default escalates misses only: the same unsure box is kept
    assert CASCADE_ESCALATE_BELOW == 0.0
    c = CascadeEstimator({"yolo": unsure, "rtdetr": rtdetr})
    r = c.estimate(_frame())
    assert r.model == "yolo" and not r.escalated and rtdetr.calls == 1
    # a YOLOv10 miss (no box, or off the map) escalates; RT-DETR also missing: no estimate, YOLOv10's record
    empty, off = FixedDetector(np.zeros((0, 4)), []), FixedDetector([[98, 58, 106, 66]], [0.95])
    for y in (empty, off):
        c = CascadeEstimator({"yolo": y, "rtdetr": rtdetr})
        r = c.estimate(_frame())
        assert r.escalated and r.model == "rtdetr" and c.counters["escalated"] == 1
    c = CascadeEstimator({"yolo": empty, "rtdetr": empty})
    r = c.estimate(_frame())
    assert r.escalated and r.position_px is None and r.model == "yolo" and c.counters["no_detection"] == 1
    # batched = one by one
    c = CascadeEstimator({"yolo": unsure, "rtdetr": rtdetr}, escalate_below=0.8)
    rb = c.estimate_batch(np.stack([_frame(), _frame(10)]))
    assert [x.model for x in rb] == ["rtdetr", "rtdetr"] and all(x.escalated for x in rb)


@pytest.mark.parametrize("bad", [-0.1, 1.5, "high", float("nan"), True])
def test_cascade_rejects_bad_threshold(bad):
    d = FixedDetector([[10, 10, 14, 12]], [0.9])
    with pytest.raises(EstimatorError, match="escalate_below"):
        CascadeEstimator({"yolo": d, "rtdetr": d}, escalate_below=bad)
    with pytest.raises(EstimatorError, match="rtdetr"):
        CascadeEstimator({"yolo": d})


@needs_detectors
def test_shipped_cascade_matches_its_parts():
    """With the shipped models: the cascade's estimate is YOLOv10's where YOLOv10 is sure and RT-DETR's where it
    escalated and RT-DETR found the robot, frame by frame (harsh frames, so that both branches are taken)."""
    from sourceseek.perception.evaluate import render_condition

    frames, _ = render_condition("grassland", "harsh", n_frames=24, scale=2, seed=5)
    y = load_estimator("yolo", models_dir=MODELS_DIR)
    rt = load_estimator("rtdetr", models_dir=MODELS_DIR)
    c = load_estimator("cascade", models_dir=MODELS_DIR, escalate_below=0.8)
    n_esc = 0
    for f, rb in zip(frames, c.estimate_batch(frames)):
        r, ry, rr = c.estimate(f), y.estimate(f), rt.estimate(f)
        want_esc = ry.position_px is None or ry.confidence < 0.8
        assert r.escalated == rb.escalated == want_esc
        n_esc += want_esc
        want = rr if (want_esc and rr.position_px is not None) else ry
        assert r.model == rb.model == ("rtdetr" if want is rr else "yolo")
        if want.position_px is None:
            assert r.position_px is None and rb.position_px is None
        else:
            np.testing.assert_allclose(r.position_px, want.position_px, atol=1e-6)
            np.testing.assert_allclose(rb.position_px, want.position_px, atol=1e-3)
    assert 0 < n_esc < len(frames)  # both branches taken


class SequenceEca(FixedEca):
    """An ECA whose outputs follow a sequence, one per call (counts its calls)."""

    def __init__(self, ps):
        self.ps = list(ps)
        self.calls = 0

    def prob_rtdetr(self, frame):
        self.calls += 1
        return self.ps[(self.calls - 1) % len(self.ps)]


def test_eca_schedule_runs_the_eca_every_interval_frames_and_holds_its_choice():
    yolo = FixedDetector([[10, 10, 14, 12]], [0.9])
    rtdetr = FixedDetector([[50, 40, 54, 42]], [0.8])
    eca = SequenceEca([0.9, 0.1, 0.9])  # one output per ECA call
    h = HybridEstimator(eca, {"yolo": yolo, "rtdetr": rtdetr})
    sched = EcaSchedule(3)
    got = [h.estimate(_frame(), schedule=sched) for _ in range(7)]
    assert eca.calls == 3  # frames 0, 3, 6 of the run
    # the ECA's outputs on those frames: 0.9 (rtdetr), 0.1 (yolo), 0.9 (rtdetr); held in between
    assert [r.model for r in got] == ["rtdetr"] * 3 + ["yolo"] * 3 + ["rtdetr"]
    assert [r.eca_prob_rtdetr for r in got] == [0.9] * 3 + [0.1] * 3 + [0.9]
    assert (yolo.calls, rtdetr.calls) == (3, 4)  # only the held detector ran on the frames in between
    # interval 1 (and no schedule) run the ECA on every frame
    eca1 = SequenceEca([0.9, 0.1])
    h1 = HybridEstimator(eca1, {"yolo": yolo, "rtdetr": rtdetr})
    s1 = EcaSchedule(1)
    assert [h1.estimate(_frame(), schedule=s1).model for _ in range(4)] == ["rtdetr", "yolo"] * 2
    assert [h1.estimate(_frame()).model for _ in range(2)] == ["rtdetr", "yolo"] and eca1.calls == 6


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "3", None])
def test_eca_interval_must_be_a_positive_integer(bad):
    from sourceseek.closedloop.camera import LoopOptions
    from sourceseek.errors import ConfigError

    with pytest.raises(EstimatorError, match="eca_interval.*Fix"):
        EcaSchedule(bad)
    with pytest.raises(ConfigError) as e:
        LoopOptions(detector="hybrid", eca_interval=bad)
    assert e.value.field == "loop.eca_interval" and "every frame" in str(e.value)


def test_hybrid_rejects_mismatched_eca():
    class OtherEca(FixedEca):
        input_shape = (60, 100, 3)

    det = FixedDetector([[10, 10, 14, 12]], [0.9])
    with pytest.raises(EcaError, match=r"\(60, 100, 3\).*retrain the ECA"):
        HybridEstimator(OtherEca(0.5), {"yolo": det, "rtdetr": det})


def test_bad_frames_name_expected_shape():
    est = DetectorEstimator(FixedDetector([[10, 10, 14, 12]], [0.9]), "yolo")
    with pytest.raises(EstimatorError, match=r"\(120, 200, 3\)"):
        est.estimate(np.zeros((60, 100, 3), np.uint8))
    with pytest.raises(EstimatorError, match=r"uint8.*\(120, 200, 3\)"):
        est.estimate(np.zeros(SHAPE, np.float32))
    with pytest.raises(EstimatorError, match="numpy uint8 array"):
        est.estimate([[0]])
    with pytest.raises(EstimatorError, match=r"\(B, 120, 200, 3\)"):
        est.estimate_batch(np.zeros((2, 60, 100, 3), np.uint8))
    with pytest.raises(EstimatorError, match="unknown estimator"):
        load_estimator("yolo11")


def test_oracle_needs_truth_and_picks_closer():
    yolo = FixedDetector([[10, 10, 14, 12]], [0.9])   # centre (12, 11)
    rtdetr = FixedDetector([[50, 40, 54, 42]], [0.8])  # centre (52, 41)
    o = OracleEstimator({"yolo": yolo, "rtdetr": rtdetr})
    with pytest.raises(EstimatorError, match="true_position_px"):
        o.estimate(_frame())
    assert o.estimate(_frame(), true_position_px=(13, 11)).model == "yolo"
    r = o.estimate(_frame(), true_position_px=(50, 40))
    assert r.model == "rtdetr"
    np.testing.assert_allclose(r.position_px, [52, 41])


# ---------------------------------------------------------------------------- with the shipped models


def _frames(n=12, seed=3):
    from sourceseek.perception.evaluate import render_condition

    out = []
    for i, (bg, regime) in enumerate((("grassland", "clean"), ("ocean2", "occluded"), ("cracked_land", "clean"))):
        f, p = render_condition(bg, regime, n_frames=n // 3, scale=2, seed=seed + i)
        out.append((f, p))
    return np.concatenate([f for f, _ in out]), np.concatenate([p for _, p in out])


@needs_all
@pytest.mark.slow
def test_shipped_hybrid_matches_its_parts():
    frames, _ = _frames()
    hyb = load_estimator("hybrid", models_dir=MODELS_DIR)
    singles = {k: load_estimator(k, models_dir=MODELS_DIR) for k in ("yolo", "rtdetr")}
    assert hyb.input_shape == SHAPE and hyb.render_scale == 2
    for thr in (None, 0.0, 1.01):  # stored threshold, all RT-DETR, all YOLOv10
        h = load_estimator("hybrid", models_dir=MODELS_DIR, threshold=thr)
        for f in frames:
            r = h.estimate(f)
            p = h.eca.prob_rtdetr(f)
            want = "rtdetr" if p >= h.threshold else "yolo"
            assert r.model == want and r.eca_prob_rtdetr == pytest.approx(p, abs=1e-6)
            s = singles[want].estimate(f)
            if s.position_px is None:
                assert r.position_px is None
            else:
                np.testing.assert_allclose(r.position_px, s.position_px, atol=1e-6)
            t = r.timings_ms
            assert t["total"] + 1e-6 >= t["eca"] + t["pre"] + t["infer"] + t["post"] - 0.05
        if thr == 0.0:
            assert h.counters["rtdetr"] == len(frames)
        if thr == 1.01:
            assert h.counters["yolo"] == len(frames)
    # batched path agrees with the per-frame path
    b = hyb.estimate_batch(frames)
    for f, rb in zip(frames, b):
        r1 = hyb.estimate(f)
        assert r1.model == rb.model
        assert (r1.position_px is None) == (rb.position_px is None)
        if r1.position_px is not None:
            np.testing.assert_allclose(r1.position_px, rb.position_px, atol=1e-3)


@needs_detectors
def test_shipped_detectors_find_nothing_in_a_blank_frame():
    for k in ("yolo", "rtdetr"):
        est = load_estimator(k, models_dir=MODELS_DIR)
        r = est.estimate(np.zeros(est.input_shape, np.uint8))
        assert r.position_px is None and est.counters["no_detection"] == 1


# --- the fused estimator: both detectors on every frame, averaged where they agree ---
def test_fused_averages_agreeing_estimates_with_the_weights():
    # YOLOv10's centre (12, 11), RT-DETR's (12.4, 11.6): 0.72 px apart, within the default 1 px
    y = FixedDetector([[10, 10, 14, 12]], [0.9])
    r = FixedDetector([[10.4, 10.6, 14.4, 12.6]], [0.7])
    f = FusedEstimator({"yolo": y, "rtdetr": r}, weights_rtdetr=(0.25, 0.75))
    e = f.estimate(_frame())
    assert e.model == "fused" and not e.escalated and y.calls == r.calls == 1
    np.testing.assert_allclose(e.position_px, [12 + 0.25 * 0.4, 11 + 0.75 * 0.6])
    assert e.confidence == pytest.approx(0.8)
    assert e.timings_ms["infer"] == pytest.approx(0.4) and e.timings_ms["eca"] == 0.0
    assert f.counters["fused"] == 1 and f.counters["frames"] == 1
    # the defaults: RT-DETR weighted more on both axes, fused within FUSED_AGREE_PX
    d = FusedEstimator({"yolo": y, "rtdetr": r})
    assert d.weights_rtdetr == FUSED_WEIGHTS_RTDETR and d.agree_px == FUSED_AGREE_PX
    np.testing.assert_allclose(d.estimate(_frame()).position_px,
                               [12 + FUSED_WEIGHTS_RTDETR[0] * 0.4, 11 + FUSED_WEIGHTS_RTDETR[1] * 0.6])


def test_fused_takes_rtdetr_where_they_disagree_and_the_other_where_one_misses():
    y = FixedDetector([[10, 10, 14, 12]], [0.9])
    far = FixedDetector([[50, 40, 54, 42]], [0.6])  # a false box 48 px away
    e = FusedEstimator({"yolo": y, "rtdetr": far}).estimate(_frame())
    assert e.model == "rtdetr" and e.escalated
    np.testing.assert_allclose(e.position_px, [52, 41])
    # just beyond agree_px: not fused
    near = FixedDetector([[10, 11.2, 14, 13.2]], [0.6])  # 1.2 px away
    assert FusedEstimator({"yolo": y, "rtdetr": near}, agree_px=1.0).estimate(_frame()).model == "rtdetr"
    assert FusedEstimator({"yolo": y, "rtdetr": near}, agree_px=1.5).estimate(_frame()).model == "fused"
    empty, off = FixedDetector(np.zeros((0, 4)), []), FixedDetector([[98, 58, 106, 66]], [0.95])
    for miss in (empty, off):
        e = FusedEstimator({"yolo": miss, "rtdetr": far}).estimate(_frame())
        assert e.model == "rtdetr" and not e.escalated
        np.testing.assert_allclose(e.position_px, [52, 41])
        e = FusedEstimator({"yolo": y, "rtdetr": miss}).estimate(_frame())
        assert e.model == "yolo"
        np.testing.assert_allclose(e.position_px, [12, 11])
    f = FusedEstimator({"yolo": empty, "rtdetr": off})
    e = f.estimate(_frame())
    assert e.position_px is None and e.off_map and f.counters["off_map"] == 1
    # batched = one by one
    f = FusedEstimator({"yolo": y, "rtdetr": far})
    rb = f.estimate_batch(np.stack([_frame(), _frame(10)]))
    assert [x.model for x in rb] == ["rtdetr", "rtdetr"] and f.counters["rtdetr"] == 2


@pytest.mark.parametrize("kw", [{"weights_rtdetr": (1.2, 0.5)}, {"weights_rtdetr": (0.5,)},
                                {"weights_rtdetr": "half"}, {"weights_rtdetr": (float("nan"), 0.5)},
                                {"agree_px": 0}, {"agree_px": -1}, {"agree_px": float("inf")}, {"agree_px": True},
                                {"agree_px": "far"}])
def test_fused_rejects_bad_options(kw):
    d = FixedDetector([[10, 10, 14, 12]], [0.9])
    with pytest.raises(EstimatorError, match=next(iter(kw))):
        FusedEstimator({"yolo": d, "rtdetr": d}, **kw)
    with pytest.raises(EstimatorError, match="rtdetr"):
        FusedEstimator({"yolo": d})


def test_fusion_weights_are_the_minimum_variance_weights():
    rng = np.random.default_rng(0)
    n = 200_000
    # independent errors: w = var_y / (var_y + var_r); x: sd 0.2 vs 0.1 -> 0.8; y: equal -> 0.5
    ey = np.stack([rng.normal(0, 0.2, n), rng.normal(0, 0.1, n)], 1)
    er = np.stack([rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)], 1)
    wx, wy = fusion_weights(ey, er)
    assert wx == pytest.approx(0.8, abs=0.01) and wy == pytest.approx(0.5, abs=0.01)
    # the fitted weights minimise the fused variance (a small step either way is worse)
    for ax, w in ((0, wx), (1, wy)):
        v = [np.var((1 - u) * ey[:, ax] + u * er[:, ax]) for u in (w - 0.05, w, w + 0.05)]
        assert v[1] < v[0] and v[1] < v[2]
    # correlated errors with a common part: the weight moves further toward the better detector
    c = rng.normal(0, 0.1, n)
    wc, _ = fusion_weights(np.stack([c + rng.normal(0, 0.15, n), c], 1), np.stack([c + rng.normal(0, 0.05, n), c], 1))
    assert wc == pytest.approx(0.15 ** 2 / (0.15 ** 2 + 0.05 ** 2), abs=0.01)
    # NaN rows (misses) are skipped; too few complete rows or mismatched shapes: a clear error
    ey[5:, 0] = np.nan
    with pytest.raises(EstimatorError, match="at least 10"):
        fusion_weights(ey, er)
    with pytest.raises(EstimatorError, match="same frames"):
        fusion_weights(ey[:4], er)


@needs_detectors
def test_shipped_fused_matches_its_parts():
    """With the shipped models, frame by frame: the fused estimate is the weighted mean of YOLOv10's and RT-DETR's
    estimates where both found the robot within agree_px, else the one that did (mild frames: both branches)."""
    from sourceseek.perception.evaluate import render_condition

    frames, truth = render_condition("cracked_land", "mild", n_frames=16, scale=2, seed=9)
    y = load_estimator("yolo", models_dir=MODELS_DIR)
    rt = load_estimator("rtdetr", models_dir=MODELS_DIR)
    f = load_estimator("fused", models_dir=MODELS_DIR)
    w = np.asarray(FUSED_WEIGHTS_RTDETR)
    n_fused = 0
    for fr, fb in zip(frames, f.estimate_batch(frames)):
        e, ey, er = f.estimate(fr), y.estimate(fr), rt.estimate(fr)
        if ey.position_px is not None and er.position_px is not None:
            want = (1 - w) * ey.position_px + w * er.position_px
            assert e.model == fb.model == "fused"
            n_fused += 1
        else:
            want = ey.position_px if er.position_px is None else er.position_px
        if want is None:
            assert e.position_px is None and fb.position_px is None
        else:
            np.testing.assert_allclose(e.position_px, want, atol=1e-6)
            np.testing.assert_allclose(fb.position_px, want, atol=1e-3)
    assert n_fused >= len(frames) // 2


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "high", True, None])
def test_hybrid_refuses_a_threshold_that_is_no_finite_number(bad):
    # the hybrid took any threshold: NaN sent every frame to YOLOv10 without a word (p >= NaN is never true), a text
    # or None was a ValueError/TypeError traceback; 0 (every frame to RT-DETR) and 1.01 (none) stay valid
    from sourceseek.perception.eca import check_eca_threshold

    d = FixedDetector([[10, 10, 14, 12]], [0.9])
    if bad is not None:
        with pytest.raises(EcaError, match="threshold must be a finite number"):
            HybridEstimator(FixedEca(0.7), {"yolo": d, "rtdetr": d}, threshold=bad)
    with pytest.raises(EcaError, match="the threshold stored in"):
        check_eca_threshold(bad, "the threshold stored in eca.onnx")
    for ok, want in ((0.0, "rtdetr"), (1.01, "yolo")):
        assert HybridEstimator(FixedEca(0.7), {"yolo": d, "rtdetr": d}, threshold=ok).estimate(_frame()).model == want


@pytest.mark.parametrize("bad", [(float("nan"), 60.0), (100.0,), (100.0, -60.0), None, "100x60"])
def test_a_bad_map_size_is_refused_naming_it(bad):
    # map_size_px = (nan, 60) was taken: no estimate is on such a map, so every frame counted as off_map with no
    # estimate, without a word; a pair of the wrong length was an IndexError traceback
    with pytest.raises(EstimatorError, match="map_size_px must be the map's"):
        DetectorEstimator(FixedDetector([[10, 10, 14, 12]], [0.9]), "yolo", map_size_px=bad)
