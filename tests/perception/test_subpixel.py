"""The sub-pixel phase correction (``sourceseek.perception.subpixel``): the fit recovers a known periodic bias
and measures itself on held-out frames, bad corrections are refused with the field named, and the detector
applies it in the per-frame and batched decoders alike, as a function of the box's phase on the stride grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourceseek.perception.detectors import load_detector
from sourceseek.perception.subpixel import (PhaseCorrection, PhaseCorrectionError, default_harmonics,
                                            fit_phase_correction)


def _bias(c):
    """A pixel-locking pattern: x error periodic in u, y error in v and in the mixed phase (map px)."""
    pu, pv = 2 * math.pi * c[:, 0] / 8.0, 2 * math.pi * c[:, 1] / 8.0
    return np.stack([0.08 * np.sin(pu) + 0.02, 0.10 * np.sin(pv) + 0.05 * np.cos(pu) * np.sin(pv) - 0.01], axis=1)


def test_default_harmonics_count_and_order():
    h = default_harmonics()
    assert h[0] == (0, 0) and len(h) == 13
    assert sum((2 if a else 1) * (2 if b else 1) for a, b in h) == 37
    assert all(a + b <= 4 and a <= 3 and b <= 3 for a, b in h)


def test_fit_recovers_a_known_bias_and_measures_it_on_held_out_frames():
    rng = np.random.default_rng(1)
    c = rng.uniform(0, 160, (3000, 2))
    e = _bias(c) + rng.normal(0, 0.02, (3000, 2))
    pc = fit_phase_correction(c, e, period_input_px=8.0)
    assert pc.fit["holdout_rmse_after_px"] < 0.3 * pc.fit["holdout_rmse_before_px"]
    assert pc.fit["holdout_rmse_after_px"] == pytest.approx(0.02 * math.sqrt(2), rel=0.15)  # down to the noise
    probe = rng.uniform(0, 160, (200, 2))
    np.testing.assert_allclose(pc.shift_map_px(probe), -_bias(probe), atol=0.01)  # the correction cancels the bias


def test_fit_on_white_errors_corrects_nothing():
    rng = np.random.default_rng(2)
    c = rng.uniform(0, 160, (3000, 2))
    pc = fit_phase_correction(c, rng.normal(0, 0.1, (3000, 2)))
    shift = pc.shift_map_px(rng.uniform(0, 160, (100, 2)))
    assert np.sqrt(np.mean(shift ** 2)) < 0.025 and np.abs(shift).max() < 0.08  # sampling noise of 37 terms
    assert pc.fit["holdout_rmse_after_px"] >= 0.98 * pc.fit["holdout_rmse_before_px"]


def test_table_lookup_matches_the_series():
    rng = np.random.default_rng(4)
    c = rng.uniform(-20, 180, (2000, 2))
    pc = fit_phase_correction(c, _bias(c) + rng.normal(0, 0.02, c.shape))
    probe = np.vstack([rng.uniform(-20, 180, (500, 2)), [[0.0, 0.0], [8.0, 16.0], [7.999, 3.2]]])
    np.testing.assert_allclose(pc.shift_map_px(probe), pc.series_map_px(probe), atol=1e-3)
    assert np.isnan(pc.shift_map_px(np.array([[np.nan, 1.0]]))).all()
    # a row's result does not depend on the batch it is in
    np.testing.assert_array_equal(pc.shift_map_px(probe)[7], pc.shift_map_px(probe[7:8])[0])


def test_json_round_trip_is_exact_to_the_stored_digits():
    rng = np.random.default_rng(3)
    c = rng.uniform(0, 160, (1000, 2))
    pc = fit_phase_correction(c, _bias(c))
    back = PhaseCorrection.from_json(pc.to_json())
    assert back.harmonics == pc.harmonics and back.period_input_px == 8.0
    np.testing.assert_allclose(back.shift_map_px(c[:50]), pc.shift_map_px(c[:50]), atol=1e-5)
    assert back.fit["frames"] == 1000


@pytest.mark.parametrize("kw,field", [
    ({"period_input_px": 0.0}, "period_input_px"),
    ({"period_input_px": float("nan")}, "period_input_px"),
    ({"coef_x": (0.0,) * 36}, "coef_x"),
    ({"coef_y": (0.0,) * 36 + (float("inf"),)}, "coef_y"),
    ({"harmonics": ((0, 0), (0, 0))}, "harmonics"),
    ({"harmonics": ((1, -1),)}, "harmonics"),
])
def test_bad_corrections_are_refused_naming_the_field(kw, field):
    args = dict(period_input_px=8.0, harmonics=default_harmonics(), coef_x=(0.0,) * 37, coef_y=(0.0,) * 37)
    args.update(kw)
    with pytest.raises(PhaseCorrectionError, match=field):
        PhaseCorrection(**args)


def test_bad_json_and_bad_fit_input_are_refused():
    with pytest.raises(PhaseCorrectionError, match="refit"):
        PhaseCorrection.from_json('{"period_input_px": 8}')
    with pytest.raises(PhaseCorrectionError, match="more frames"):
        fit_phase_correction(np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(PhaseCorrectionError, match="one error per centre"):
        fit_phase_correction(np.zeros((200, 2)), np.zeros((199, 2)))


def _only(term, cx=0.0, cy=0.0):
    """A correction with one nonzero coefficient per axis: basis function ``term`` (index)."""
    x, y = [0.0] * 37, [0.0] * 37
    x[term], y[term] = cx, cy
    return PhaseCorrection(period_input_px=8.0, harmonics=default_harmonics(), coef_x=tuple(x), coef_y=tuple(y))


@pytest.fixture(scope="module")
def frame_and_truth():
    from sourceseek.perception.evaluate import render_condition

    frames, pos = render_condition("grassland", "clean", n_frames=6, scale=2, seed=11)
    return frames, pos


@pytest.mark.parametrize("kind", ["yolo", "rtdetr"])
def test_detector_adds_the_constant_term_exactly(kind, frame_and_truth):
    frames, _ = frame_and_truth
    det = load_detector(kind)
    det.phase_correction = None
    base = [r.detections.xyxy.copy() for r in det.detect_batch(frames)]
    det.phase_correction = _only(0, 0.3, -0.2)
    got = [r.detections.xyxy for r in det.detect_batch(frames)]
    for b, g in zip(base, got):
        assert len(b) and len(b) == len(g)
        np.testing.assert_allclose(g - b, np.tile([0.3, -0.2, 0.3, -0.2], (len(b), 1)), atol=1e-12)


def test_detector_shift_follows_the_box_phase_on_the_stride_grid(frame_and_truth):
    frames, _ = frame_and_truth
    det = load_detector("yolo")
    det.phase_correction = None
    res = det.detect_batch(frames)
    base = np.array([r.detections.best_center_px() for r in res])
    det.phase_correction = _only(3, cx=0.25)  # basis 3 = harmonic (1, 0), cosine: 0.25 cos(2 pi u / 8) on x only
    got = np.array([r.detections.best_center_px() for r in det.detect_batch(frames)])
    u = det.geometry.map_xy_to_input(base - det.center_correction_px[:2])[:, 0]
    np.testing.assert_allclose(got[:, 0] - base[:, 0], 0.25 * np.cos(2 * math.pi * u / 8.0), atol=2e-3)
    np.testing.assert_allclose(got[:, 1], base[:, 1], atol=1e-12)
    assert np.ptp(got[:, 0] - base[:, 0]) > 0.05  # the frames sit at different phases: the shift differs


def test_batched_dense_decoder_applies_it_bit_for_bit(frame_and_truth):
    frames, _ = frame_and_truth
    det = load_detector("yolo")
    det.phase_correction = _only(5, cx=0.1, cy=-0.15)
    outs = det.raw_outputs(frames)
    batch = det.decode_dense_batch(outs)
    for o, (dg, ng) in zip(outs, batch):
        dr, nr = det._decode_dense(o.astype(np.float64))
        assert ng == nr
        np.testing.assert_array_equal(dg.xyxy, dr.xyxy)


def test_map_input_round_trip():
    det = load_detector("yolo")
    g = det.geometry
    xy = np.array([[0.0, 0.0], [12.3, 45.6], [99.9, 59.9]])
    back = g.input_xyxy_to_map(np.hstack([g.map_xy_to_input(xy)] * 2))[:, :2]
    np.testing.assert_allclose(back, xy, atol=1e-12)


def test_shipped_detectors_carry_a_correction_that_helps_on_fresh_frames():
    """The shipped models' corrections were fitted on seed-515 frames; on other frames (clean, the paper's four
    backgrounds) they lower the RMSE: YOLOv10's clearly (0.139 -> 0.091 px on 160 frames when fitted)."""
    from sourceseek.perception.evaluate import render_condition

    frames, truth = [], []
    for bg in ("grassland", "cracked_land", "ocean1", "ocean2"):
        f, t = render_condition(bg, "clean", n_frames=20, scale=2, seed=2024)
        frames.append(f)
        truth.append(t)
    frames, truth = np.concatenate(frames), np.concatenate(truth)
    rmse = {}
    for kind in ("yolo", "rtdetr"):
        det = load_detector(kind)
        assert det.phase_correction is not None and det.phase_correction.fit["holdout_rmse_after_px"] < \
            det.phase_correction.fit["holdout_rmse_before_px"]
        for on in (True, False):
            if not on:
                det.phase_correction = None
            c = np.array([r.detections.best_center_px() for r in det.detect_batch(frames)], dtype=float)
            rmse[kind, on] = float(np.sqrt(np.nanmean(np.sum((c - truth) ** 2, axis=1))))
    assert rmse["yolo", True] < 0.85 * rmse["yolo", False]
    assert rmse["rtdetr", True] < rmse["rtdetr", False]


def test_calibrate_phase_correction_writes_a_fit_the_detector_loads(tmp_path):
    """The offline fit on a copy of the shipped YOLOv10: stored in the metadata, loaded by the detector, and the
    held-out RMSE it records goes down; with too few frames it refuses, or records why with require=False."""
    pytest.importorskip("onnx")
    import json
    import shutil

    from sourceseek.perception.detectors import OnnxDetector, default_model_path
    from sourceseek.perception.training import TrainError, calibrate_phase_correction

    path = tmp_path / "yolo.onnx"
    shutil.copyfile(default_model_path("yolo"), path)
    fit = calibrate_phase_correction(path, n_frames=600, seed=77, backgrounds=["grassland", "ocean2"])
    det = OnnxDetector(path)
    assert det.phase_correction is not None and det.phase_correction.fit["seed"] == 77
    assert fit["holdout_rmse_after_px"] < fit["holdout_rmse_before_px"]
    with pytest.raises(TrainError, match="needs 400"):
        calibrate_phase_correction(path, n_frames=100, seed=78)
    assert OnnxDetector(path).phase_correction.fit["seed"] == 77  # a refused fit leaves the file as it was
    stats = calibrate_phase_correction(path, n_frames=100, seed=78, require=False)
    det = OnnxDetector(path)
    assert det.phase_correction.fit["seed"] == 77 and "fit needs 400" in stats["skipped"]
    assert json.loads(det.metadata["phase_calibration"])["seed"] == 78


def test_roi_crops_must_keep_the_stride_grid():
    from sourceseek.experiments.sweep_fast import ROI_ALIGN, RoiDetector

    det = load_detector("yolo")
    assert det.phase_correction is not None and ROI_ALIGN % 8 == 0
    RoiDetector(det)  # the default alignment keeps the grid
    with pytest.raises(ValueError, match="multiple of the phase correction's period"):
        RoiDetector(det, align=4)


def test_phase_correction_is_an_option_of_the_detector(frame_and_truth):
    frames, _ = frame_and_truth
    on, off = load_detector("yolo"), load_detector("yolo", phase_correction=False)
    assert on.phase_correction is not None and off.phase_correction is None
    a = np.array([r.detections.best_center_px() for r in on.detect_batch(frames)])
    b = np.array([r.detections.best_center_px() for r in off.detect_batch(frames)])
    np.testing.assert_allclose(a, on.corrected_centers_px(b - on.center_correction_px[:2]), atol=1e-12)
    assert np.abs(a - b).max() > 1e-3
