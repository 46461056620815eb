"""The loop's second opinion wired through the camera (``closedloop.camera.make_measurement``): the hybrid's and the
cascade's frame is rendered once, and where the gate doubts YOLOv10's estimate RT-DETR looks at the same image
(``perception.estimators.rtdetr_second_opinion``); a frame RT-DETR already saw is not asked again, and with the
option off nothing changes. The detectors are stand-ins that return fixed boxes (the wiring is under test)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, make_measurement, run_closed_loop
from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.estimators import (CascadeEstimator, DetectorEstimator, HybridEstimator,
                                              rtdetr_second_opinion)
from sourceseek.world.scenario import paper_scenario

SHAPE = (120, 200, 3)
DECOY = (60.0, 47.5)
ROBOT = (25.0, 5.0)


class BoxDetector:
    """Returns one box centred at ``centre`` (or none) for every frame; counts its calls."""

    render_scale = 2
    input_shape = SHAPE[:2]
    map_size_px = (100.0, 60.0)

    def __init__(self, centre, conf=0.7):
        if centre is None:
            self.dets = Detections.empty()
        else:
            x, y = centre
            self.dets = Detections(np.array([[x - 2, y - 2, x + 2, y + 2]]), np.array([conf]), np.zeros(1, np.int64))
        self.calls = 0
        self.images: list = []

    def detect(self, image):
        self.calls += 1
        self.images.append(image)
        return DetectionResult(self.dets, {"pre": 0.1, "infer": 0.2, "post": 0.05})


def FixedEca(p):
    """An ECA whose output is a fixed p_rtdetr (threshold 0.5)."""
    return SimpleNamespace(input_shape=SHAPE, threshold=0.5, path="fixed", prob_rtdetr=lambda frame: p)


def _pair(yolo_centre, rtdetr_centre):
    return {"yolo": BoxDetector(yolo_centre), "rtdetr": BoxDetector(rtdetr_centre, conf=0.9)}


def _frame(source, second_opinion, *, prior=ROBOT, **opts):
    m, _ = make_measurement(paper_scenario(), LoopOptions(detector=source[0], second_opinion=second_opinion, **opts),
                            estimator=source[1])
    est, _ = m.frame(np.array(ROBOT), 0.0, 0, prior_px=np.array(prior))
    return est, m.log.arrays()


@pytest.mark.parametrize("kind", ["cascade", "hybrid"])
def test_a_doubted_yolo_estimate_gets_rtdetrs_on_the_same_frame(kind):
    dets = _pair(DECOY, ROBOT)
    est_ = CascadeEstimator(dets) if kind == "cascade" else HybridEstimator(FixedEca(0.1), dets)
    est, a = _frame((kind, est_), "gate")
    np.testing.assert_allclose(est, ROBOT)
    assert a["model"].tolist() == ["rtdetr"] and a["second_opinion"].tolist() == [True] and not a["gated"][0]
    assert dets["yolo"].calls == 1 and dets["rtdetr"].calls == 1
    assert dets["rtdetr"].images[0] is dets["yolo"].images[0]  # one render, both detectors on it
    # both detectors' stages in the frame's time
    assert a["ms_infer"][0] == pytest.approx(0.4) and a["ms_pre"][0] == pytest.approx(0.2)
    assert a["ms_total"][0] > a["ms_render"][0]


@pytest.mark.parametrize("kind", ["cascade", "hybrid"])
def test_off_is_the_old_loop(kind):
    dets = _pair(DECOY, ROBOT)
    est_ = CascadeEstimator(dets) if kind == "cascade" else HybridEstimator(FixedEca(0.1), dets)
    est, a = _frame((kind, est_), "off")
    assert est is None and a["gated"].tolist() == [True] and a["model"].tolist() == ["yolo"]
    assert dets["rtdetr"].calls == 0 and not a["second_opinion"].any()
    assert a["ms_infer"][0] == pytest.approx(0.2)


def test_a_frame_rtdetr_already_saw_is_not_asked_again():
    # the ECA picked RT-DETR: its estimate is doubted, but there is no second detector to ask
    dets = _pair(ROBOT, DECOY)
    est, a = _frame(("hybrid", HybridEstimator(FixedEca(0.9), dets)), "gate")
    assert est is None and a["model"].tolist() == ["rtdetr"] and not a["second_opinion"][0]
    assert dets["rtdetr"].calls == 1 and dets["yolo"].calls == 0
    # the cascade escalated YOLOv10's miss: RT-DETR's box is the estimate, not asked twice under gate_or_miss
    dets = _pair(None, DECOY)
    est, a = _frame(("cascade", CascadeEstimator(dets)), "gate_or_miss")
    assert est is None and dets["rtdetr"].calls == 1 and not a["second_opinion"][0]
    # a single detector has no second opinion
    single = DetectorEstimator(BoxDetector(DECOY), "yolo")
    assert rtdetr_second_opinion(single, np.zeros(SHAPE, np.uint8), single.estimate(np.zeros(SHAPE, np.uint8))) \
        is None


def test_the_run_reports_the_second_opinion():
    dets = _pair(DECOY, ROBOT)  # RT-DETR's stand-in always says (25, 5): the run's first frames only
    r = run_closed_loop(paper_scenario(), options=LoopOptions(detector="cascade", second_opinion="gate"),
                        estimator=CascadeEstimator(dets), t_final=0.2)
    s = r.summary()
    assert s["measurement"]["second_opinion_frames"] >= 1
    assert s["frames_per_model"].get("rtdetr", 0) == s["measurement"]["second_opinion_used"]
    assert s["loop"]["second_opinion"] == "gate" and s["loop"]["overrides"] == {"second_opinion": "gate"}
    r.plot()  # Fig. 4's colouring by the frame's model


def test_the_new_settings_are_written_only_where_they_act_and_sweeps_fall_back_for_them():
    from sourceseek.control import LoopConfig
    from sourceseek.experiments.sweep_fast import _unsupported_options
    from sourceseek.world.scenario import Scenario

    plain = LoopConfig().to_dict()  # a scenario's [loop] table and the sweep run ids made from it: as before
    assert not {"second_opinion", "gate_reset", "gate_reset_tol_px"} & set(plain)
    on = LoopConfig(second_opinion="gate", gate_reset="motion", gate_reset_tol_px=3.0)
    d = on.to_dict()
    assert d["second_opinion"] == "gate" and d["gate_reset"] == "motion" and d["gate_reset_tol_px"] == 3.0
    assert Scenario.from_dict({"loop": d}).loop == on and on.describe()["gate_reset_scale_bound"] == 1.5
    # the fast loop has no second opinion: such a run goes to the standard loop, whichever way it is set
    assert "second_opinion" in _unsupported_options({"detector": "hybrid", "second_opinion": "gate"})
    assert "second_opinion" in _unsupported_options({"detector": "cascade", "loop": d})
    assert _unsupported_options({"detector": "yolo", "loop": d}) == []  # one detector: nothing to ask
