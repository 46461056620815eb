"""The in-gate score wired through the camera (``closedloop.camera.make_measurement``): the weak box comes from the
detectors that ran on the frame (``perception.estimators.in_gate_estimate``), and on harsh frames with the shipped
models it gives the controller more estimates than the calibrated threshold alone, none of them gross."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, make_measurement, run_closed_loop
from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.estimators import CascadeEstimator, DetectorEstimator, detector_model_path
from sourceseek.world.scenario import paper_scenario

SHAPE = (120, 200, 3)
ROBOT = np.array([25.0, 5.0])


class WeakDetector:
    """One box at ``centre`` scoring ``score`` on every frame, below the threshold ``threshold`` detect() applies."""

    render_scale = 2
    input_shape = SHAPE[:2]
    map_size_px = (100.0, 60.0)

    def __init__(self, centre, score, threshold):
        x, y = centre
        self.box = Detections(np.array([[x - 2, y - 2, x + 2, y + 2]]), np.array([score]), np.zeros(1, np.int64))
        self.threshold = self.conf_threshold = threshold
        self.candidate_calls = 0

    def detect(self, image):
        keep = self.box if self.box.confidence[0] >= self.threshold else Detections.empty()
        return DetectionResult(keep, {"pre": 0.1, "infer": 0.2, "post": 0.05})

    def candidates(self, s):
        self.candidate_calls += 1
        return self.box if self.box.confidence[0] >= s else Detections.empty()


def _frame(detector, estimator, gate_score):
    m, _ = make_measurement(paper_scenario(), LoopOptions(detector=detector, gate_score=gate_score),
                            estimator=estimator)
    est, _ = m.frame(ROBOT, 0.0, 0, prior_px=ROBOT + 0.5)
    return est, m.log.arrays()


def test_the_single_detectors_weak_box_is_used_inside_the_gate():
    det = WeakDetector(ROBOT + [0.3, 0.2], 0.4, threshold=0.6)
    est, a = _frame("yolo", DetectorEstimator(det, "yolo"), 0.5)     # 0.5 x 0.6 = 0.3 <= 0.4
    np.testing.assert_allclose(est, ROBOT + [0.3, 0.2])
    assert a["in_gate"].tolist() == [True] and a["model"].tolist() == ["yolo"] and det.candidate_calls == 1
    est, a = _frame("yolo", DetectorEstimator(det, "yolo"), 0.7)      # 0.42 > 0.4: relative to its threshold
    assert est is None and a["in_gate"].tolist() == [False]
    est, a = _frame("yolo", DetectorEstimator(det, "yolo"), "off")     # off: the old loop
    assert est is None and a["in_gate"].tolist() == [False] and det.candidate_calls == 2


def test_the_cascade_takes_rtdetrs_weak_box_where_yolo_has_none():
    yolo = WeakDetector(ROBOT, 0.1, threshold=0.6)                     # too weak even for the in-gate score
    rtdetr = WeakDetector(ROBOT + [-0.4, 0.1], 0.5, threshold=0.85)
    est, a = _frame("cascade", CascadeEstimator({"yolo": yolo, "rtdetr": rtdetr}), 0.5)  # RT-DETR's: 0.425 <= 0.5
    np.testing.assert_allclose(est, ROBOT + [-0.4, 0.1])
    assert a["model"].tolist() == ["rtdetr"] and a["in_gate"].tolist() == [True]


def test_without_a_gate_the_run_warns_that_it_does_nothing():
    det = WeakDetector(ROBOT + [0.3, 0.2], 0.4, threshold=0.6)
    r = run_closed_loop(paper_scenario(), options=LoopOptions(detector="yolo", loop="paper", gate_score=0.5,
                                                              gate_reset="motion"),
                        estimator=DetectorEstimator(det, "yolo"), t_final=0.1)
    w = r.summary().get("warnings") or []
    assert any("gate_score 0.5 has no effect" in x and "--gate-px" in x for x in w), w
    assert any("gate_reset motion has no effect" in x for x in w), w
    assert not r.frame_arrays()["in_gate"].any()
    r2 = run_closed_loop(paper_scenario(), options=LoopOptions(detector="yolo", gate_score=0.5),
                         estimator=DetectorEstimator(det, "yolo"), t_final=0.1)
    assert not any("gate_score" in x for x in r2.summary().get("warnings") or [])
    # the robust loop's own (default) in-gate score, left on by a run that turned the gate off, is not warned about
    r3 = run_closed_loop(paper_scenario(), options=LoopOptions(detector="yolo", gate_px="off"),
                         estimator=DetectorEstimator(det, "yolo"), t_final=0.1)
    assert r3.options.loop_config.gate_score == 0.5
    assert not any("gate_score" in x for x in r3.summary().get("warnings") or [])


needs_detectors = pytest.mark.skipif(not all(detector_model_path(k).is_file() for k in ("yolo", "rtdetr")),
                                     reason="shipped detectors not built yet")


@needs_detectors
def test_under_harsh_the_in_gate_score_gives_more_estimates_none_gross():
    """The first 4 s from the paper's start on grassland under harsh, odometry 1.2x / 10 deg, the cascade: the run
    with gate_score 0.5 has more accepted estimates than the run without it, and none of them is > 2 px off."""
    sc = paper_scenario()
    sc = sc.replace(degrade=sc.degrade.with_text("harsh"))
    counts = {}
    for gs in ("off", 0.5):
        opts = LoopOptions.from_scenario(sc, detector="cascade", background="grassland", odometry_scale=1.2,
                                         odometry_heading_error_deg=10.0, gate_score=gs)
        r = run_closed_loop(sc, options=opts, t_final=4.0)
        a = r.frame_arrays()
        acc = a["had_estimate"] & ~a["gated"]
        err = np.hypot(*(a["measured_px"] - a["true_px"]).T)[acc]
        assert np.all(err <= 2.0), err.max()
        counts[gs] = int(acc.sum())
        if gs != "off":
            assert int(a["in_gate"].sum()) == r.summary()["measurement"]["in_gate_frames"] > 0
    assert counts[0.5] > counts["off"] * 1.5, counts
