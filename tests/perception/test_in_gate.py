"""The in-gate score's perception side: ``Detections.best_near``, ``OnnxDetector.candidates`` (the last frame's
output decoded again at a lower score) and ``in_gate_estimate`` (which detector's weaker box near a prior)."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.estimators import (CascadeEstimator, DetectorEstimator, EstimatorError, FusedEstimator,
                                              HybridEstimator, detector_model_path, in_gate_estimate,
                                              rtdetr_second_opinion)

SHAPE = (120, 200, 3)


def _dets(centres, conf):
    c = np.asarray(centres, float).reshape(-1, 2)
    return Detections(np.concatenate([c - 1.0, c + 1.0], axis=1), np.asarray(conf, float), np.zeros(len(c), np.int64))


def test_best_near_picks_the_highest_score_inside_the_radius_above_the_score():
    d = _dets([[10, 10], [12, 10], [30, 30], [10, 13]], [0.9, 0.4, 0.95, 0.6])
    assert d.best_near((11, 10), 2.0) == 0              # 0.9 at distance 1; 0.95 is far away
    assert d.best_near((12, 10), 0.5) == 1               # only the 0.4 box is within 0.5 px
    assert d.best_near((12, 10), 0.5, min_score=0.5) is None
    assert d.best_near((10, 12), 1.0) == 3               # inclusive radius: (10, 13) is exactly 1 px away
    assert d.best_near((50, 50), 3.0) is None
    assert Detections.empty().best_near((0, 0), 100.0) is None


class ScoredDetector:
    """A detector whose last frame had boxes at several scores: detect() keeps those at or above its threshold,
    candidates(s) those at or above s (as OnnxDetector does from its kept output)."""

    render_scale = 2
    input_shape = SHAPE[:2]
    map_size_px = (100.0, 60.0)

    def __init__(self, centres, conf, threshold):
        self.all = _dets(centres, conf)
        self.threshold = self.conf_threshold = threshold

    def _above(self, s):
        keep = self.all.confidence >= s
        return Detections(self.all.xyxy[keep], self.all.confidence[keep], self.all.class_id[keep])

    def detect(self, image):
        return DetectionResult(self._above(self.threshold), {"pre": 0.1, "infer": 0.2, "post": 0.05})

    def candidates(self, s):
        return self._above(s)


def _frame():
    return np.full(SHAPE, 90, np.uint8)


def test_in_gate_estimate_uses_the_detectors_that_ran_rtdetr_first():
    yolo = ScoredDetector([[20, 20], [50, 30]], [0.45, 0.9], threshold=0.6)   # weak box near the prior, decoy far
    rtdetr = ScoredDetector([[21, 20]], [0.5], threshold=0.85)                 # weak box near the prior
    prior = (20.5, 20.0)
    single = DetectorEstimator(yolo, "yolo")
    assert in_gate_estimate(single, prior, 4.0, 0.3) is None                   # nothing ran yet
    r = single.estimate(_frame())
    assert r.model == "yolo" and np.allclose(r.position_px, (50, 30))          # the confident decoy
    g = in_gate_estimate(single, prior, 4.0, 0.3)
    assert g.model == "yolo" and np.allclose(g.position_px, (20, 20)) and g.confidence == pytest.approx(0.45)
    assert in_gate_estimate(single, prior, 4.0, 0.5) is None                   # below the in-gate score
    assert in_gate_estimate(single, (80, 50), 4.0, 0.3) is None                # nothing near that prior
    # relative: a fraction of the detector's calibrated threshold (0.6): 0.7 x 0.6 = 0.42 < 0.45 <= 0.8 x 0.6
    assert in_gate_estimate(single, prior, 4.0, 0.7, relative=True).confidence == pytest.approx(0.45)
    assert in_gate_estimate(single, prior, 4.0, 0.8, relative=True) is None
    assert single.counters["frames"] == 1                                      # counters untouched

    casc = CascadeEstimator({"yolo": yolo, "rtdetr": rtdetr})
    casc.estimate(_frame())                       # YOLOv10 has a confident box: RT-DETR does not run
    assert casc.last_ran == ("yolo",)
    assert in_gate_estimate(casc, prior, 4.0, 0.3).model == "yolo"
    fused = FusedEstimator({"yolo": yolo, "rtdetr": rtdetr})
    fused.estimate(_frame())                      # both ran: RT-DETR's box first
    g = in_gate_estimate(fused, prior, 4.0, 0.3)
    assert g.model == "rtdetr" and np.allclose(g.position_px, (21, 20))

    class Eca:
        input_shape, threshold, path, info = SHAPE, 0.5, "fixed", {}

        def prob_rtdetr(self, frame):
            return 0.1

    hyb = HybridEstimator(Eca(), {"yolo": yolo, "rtdetr": rtdetr})
    first = hyb.estimate(_frame())
    assert hyb.last_ran == ("yolo",) and in_gate_estimate(hyb, prior, 4.0, 0.3).model == "yolo"
    rtdetr_second_opinion(hyb, _frame(), first)   # RT-DETR looked at the frame too: its boxes count now
    assert hyb.last_ran == ("yolo", "rtdetr") and in_gate_estimate(hyb, prior, 4.0, 0.3).model == "rtdetr"


@pytest.mark.parametrize("kw", [dict(min_score=0.0), dict(min_score=1.5), dict(radius_px=0.0),
                                dict(radius_px=float("inf"))])
def test_in_gate_estimate_rejects_bad_arguments(kw):
    est = DetectorEstimator(ScoredDetector([[20, 20]], [0.5], 0.6), "yolo")
    args = dict(radius_px=4.0, min_score=0.3) | kw
    with pytest.raises(EstimatorError, match="Fix"):
        in_gate_estimate(est, (20, 20), **args)


needs_detectors = pytest.mark.skipif(not all(detector_model_path(k).is_file() for k in ("yolo", "rtdetr")),
                                     reason="shipped detectors not built yet")


@needs_detectors
@pytest.mark.parametrize("kind", ["yolo", "rtdetr"])
def test_candidates_decode_the_last_frame_again_at_a_lower_score(kind):
    """On harsh frames: candidates(threshold) gives detect()'s boxes exactly; a lower score gives a superset of
    scores, every one at least that score; before any frame, none; a bad score is refused."""
    from sourceseek.perception.detectors import DetectorError, load_detector
    from sourceseek.perception.evaluate import render_condition

    det = load_detector(kind)
    assert len(det.candidates(0.2)) == 0
    frames, _ = render_condition("grassland", "harsh", n_frames=8, scale=2, seed=11)
    more = 0
    for im in frames:
        res = det.detect(im)
        same = det.candidates(det.conf_threshold)
        np.testing.assert_array_equal(same.xyxy, res.detections.xyxy)
        np.testing.assert_array_equal(same.confidence, res.detections.confidence)
        low = det.candidates(0.2)
        assert np.all(low.confidence >= 0.2)
        assert len(low) >= len(res.detections)
        more += len(low) > len(res.detections)
    assert more > 0  # harsh frames have boxes below the calibrated threshold
    with pytest.raises(DetectorError, match="min_score"):
        det.candidates(0.0)
