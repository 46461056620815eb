"""Score thresholds calibrated on robot-free frames (issue 13, item 13): a frame without a robot
gives no estimate; the threshold is stored per model file and recomputed by the same function."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from sourceseek.perception import load_estimator
from sourceseek.perception.calibration import (UNCALIBRATED_THRESHOLD, calibrate_score_threshold, stored_threshold,
                                               write_thresholds)
from sourceseek.perception.detectors import default_model_path, load_detector


@pytest.mark.parametrize("kind", ["yolo", "rtdetr", "hybrid"])
def test_an_all_white_frame_gives_no_estimate(kind):
    est = load_estimator(kind)
    r = est.estimate(np.full(est.input_shape, 255, np.uint8))
    assert r.position_px is None, (r.position_px, r.confidence)  # before: (2.29, 59.06) at 0.32


def test_the_shipped_models_carry_their_calibrated_threshold(tmp_path):
    for kind in ("yolo", "rtdetr"):
        t = stored_threshold(default_model_path(kind))
        assert t is not None and UNCALIBRATED_THRESHOLD < t < 1.0
        assert load_detector(kind).conf_threshold == t
        assert load_detector(kind, conf_threshold=0.3).conf_threshold == 0.3  # an explicit value wins
    # a model file without a calibration (e.g. just retrained) falls back to the documented default
    copy = tmp_path / "yolo.onnx"
    shutil.copy(default_model_path("yolo"), copy)
    assert stored_threshold(copy) is None
    assert load_detector("yolo", model_path=copy).conf_threshold == UNCALIBRATED_THRESHOLD


@pytest.mark.slow
def test_calibration_reproduces_the_stored_threshold_and_measures_the_rates(tmp_path):
    cal = calibrate_score_threshold("yolo")
    assert cal.threshold == stored_threshold(default_model_path("yolo"))
    assert cal.fpr_heldout_by_family["blank"] == 0.0
    assert cal.fpr_heldout <= cal.fpr_uncalibrated + 1e-12 and cal.miss_rate <= 0.01
    copy = tmp_path / "yolo.onnx"
    shutil.copy(default_model_path("yolo"), copy)
    write_thresholds([calibrate_score_threshold("yolo", model_path=copy, max_miss_rate=0.0)], tmp_path)
    t = stored_threshold(copy)
    assert t is not None and load_detector("yolo", model_path=copy).conf_threshold == t
