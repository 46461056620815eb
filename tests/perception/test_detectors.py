"""The torch-free detectors: Detections, geometry, the shipped ONNX models, bad input.

Runs on the runtime install (numpy + onnxruntime); the few checks that need onnx or OpenCV
skip without them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.detectors import (
    DetectorError,
    DetectorGeometry,
    ModelFileError,
    OnnxDetector,
    bilinear_resize,
    default_model_path,
    nms_xyxy,
)
from sourceseek.perception.detectors import (
    load_detector as _load_detector,
)
from sourceseek.world import Camera, paper_scenario, sample_positions

KINDS = ("yolo", "rtdetr")
# SOURCESEEK_TEST_MODELS_DIR points the tests at a development models folder (default: the shipped ones)
_DEV = os.environ.get("SOURCESEEK_TEST_MODELS_DIR")
SHIPPED = {k: (Path(_DEV) / f"{k}.onnx" if _DEV else default_model_path(k)) for k in KINDS}


def load_detector(kind, **kw):
    return _load_detector(kind, **({"model_path": SHIPPED[kind]} if "model_path" not in kw else {}), **kw)


def _need_shipped(kind: str):
    if not SHIPPED[kind].is_file():
        pytest.fail(f"shipped model {SHIPPED[kind]} is missing (rebuild: sourceseek train {kind} ... --ship)")


@pytest.fixture(scope="module")
def detectors():
    out = {}
    for k in KINDS:
        _need_shipped(k)
        out[k] = load_detector(k)
    return out


@pytest.fixture(scope="module")
def grassland_frames():
    """Fresh clean grassland frames (seed not used for any training set) and their true positions."""
    sc = paper_scenario()
    cam = Camera(sc, background="grassland", scale=2)
    pos, _ = sample_positions(sc, 40, seed=987_654)
    return np.stack([cam.render(p) for p in pos]), pos, cam


# --------------------------------------------------------------------------- Detections


def test_detections_validate_and_pick_best():
    d = Detections([[0, 0, 2, 4], [10, 10, 14, 12]], [0.3, 0.9], [0, 0])
    assert len(d) == 2 and d.best() == 1
    np.testing.assert_allclose(d.centers_px, [[1, 2], [12, 11]])
    np.testing.assert_allclose(d.best_center_px(), [12, 11])
    assert d.off_map_mask(11, 60).tolist() == [False, True]
    with pytest.raises(ValueError, match="xyxy"):
        Detections([[0, 0, 1]], [0.5], [0])
    with pytest.raises(ValueError, match="one confidence"):
        Detections([[0, 0, 1, 1]], [0.5, 0.2], [0])
    with pytest.raises(ValueError, match="x2 < x1"):
        Detections([[2, 0, 1, 1]], [0.5], [0])
    with pytest.raises(ValueError, match="NaN"):
        Detections([[0, 0, np.nan, 1]], [0.5], [0])
    e = Detections.empty()
    assert len(e) == 0 and e.best() is None and e.best_center_px() is None and e.centers_px.shape == (0, 2)
    with pytest.raises(AttributeError):
        d.xyxy = np.zeros((0, 4))  # frozen
    assert not d.xyxy.flags.writeable


def test_nms_keeps_best_of_overlapping_boxes():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [50, 50, 60, 60]], float)
    keep = nms_xyxy(boxes, np.array([0.5, 0.9, 0.7]), 0.5)
    assert keep.tolist() == [1, 2]


# --------------------------------------------------------------------------- geometry


def test_bilinear_resize_matches_opencv():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (120, 200, 3), dtype=np.uint8)
    for hw in ((96, 160), (128, 128), (77, 128)):
        ours = np.rint(bilinear_resize(img, hw))
        ref = cv2.resize(img, hw[::-1], interpolation=cv2.INTER_LINEAR).astype(np.float32)
        assert np.abs(ours - ref).max() <= 1.0  # OpenCV's fixed-point rounding
        assert np.mean(ours != ref) < 0.25


@pytest.mark.parametrize("preprocess,input_hw", [("letterbox", (96, 160)), ("letterbox", (96, 128)),
                                                 ("stretch", (128, 128))])
def test_geometry_maps_boxes_back_exactly(preprocess, input_hw):
    g = DetectorGeometry.build(image_hw=(120, 200), input_hw=input_hw, render_scale=2, preprocess=preprocess)
    # forward map of a map-pixel box through render (x s), resize (x resized/image) and pad
    box_map = np.array([[31.25, 17.5, 36.25, 20.5]])
    sx, sy = g.resized_hw[1] / 200, g.resized_hw[0] / 120
    box_in = box_map * 2 * np.array([sx, sy, sx, sy]) + np.array([g.pad_left, g.pad_top] * 2)
    np.testing.assert_allclose(g.input_xyxy_to_map(box_in), box_map, atol=1e-12)
    x = g.to_input(np.zeros((2, 120, 200, 3), np.uint8))
    assert x.shape == (2, 3, *input_hw) and x.dtype == np.float32
    if preprocess == "letterbox" and g.resized_hw != input_hw:  # grey padding like ultralytics' LetterBox
        assert g.resized_hw == (77, 128) and g.pad_top == 9
        assert np.allclose(x[0, :, 0, 0], 114 / 255)


# --------------------------------------------------------------------------- shipped models


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_model_loads_with_expected_geometry(kind, detectors):
    det = detectors[kind]
    assert det.kind == kind
    assert det.input_shape == (120, 200) and det.render_scale == 2
    assert det.map_size_px == (100.0, 60.0)
    assert SHIPPED[kind].stat().st_size <= 20 * 2**20
    raw = det.raw_outputs(np.zeros((2, 120, 200, 3), np.uint8))
    assert raw.shape[0] == 2
    if det.box_format == "cxcywh_input_px_dense":
        assert raw.shape[1] == 5
    else:
        assert raw.shape[2] == 6


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_model_is_accurate_on_fresh_grassland(kind, detectors, grassland_frames):
    """Every robot is found by the network (at the uncalibrated 0.25), at most 2 of 40 are lost to the
    calibrated score threshold (it may lose 1 % of the calibration's robot frames, by design: it is
    raised against false boxes on robot-free frames), and the boxes are sub-pixel."""
    det = detectors[kind]
    frames, pos, _ = grassland_frames
    low = load_detector(kind, conf_threshold=0.25)
    err, missed = [], 0
    for img, p in zip(frames, pos):
        assert low.detect(img).detections.best_center_px() is not None, f"{kind}: no box at all at {p}"
        res = det.detect(img)
        assert isinstance(res, DetectionResult) and set(res.timings_ms) == {"pre", "infer", "post"}
        c = res.detections.best_center_px()
        if c is None:
            missed += 1
            continue
        err.append(np.hypot(*(c - p)))
    assert missed <= 2, f"{kind}: {missed} of {len(frames)} clean frames lost to the calibrated threshold"
    rmse = float(np.sqrt(np.mean(np.square(err))))
    assert rmse < 1.0, f"{kind}: RMSE {rmse:.3f} px on clean grassland"
    # batch path gives the same boxes as the single-frame path
    batch = low.detect_batch(frames[:8])
    for r1, img in zip(batch, frames[:8]):
        r0 = low.detect(img)
        np.testing.assert_allclose(r1.detections.best_center_px(), r0.detections.best_center_px(), atol=1e-3)


@pytest.mark.parametrize("kind", KINDS)
def test_no_robot_gives_empty_detections_and_is_counted(kind, detectors, grassland_frames):
    det = load_detector(kind, conf_threshold=0.5)
    _, _, cam = grassland_frames
    res = det.detect(cam.render(None))
    assert len(res.detections) == 0 and res.detections.best() is None and res.n_off_map == 0
    assert det.counters["frames"] == 1 and det.counters["no_detection"] == 1


@pytest.mark.parametrize("kind", KINDS)
def test_off_map_and_multiple_boxes_are_counted_not_raised(kind, detectors, grassland_frames, monkeypatch):
    det = load_detector(kind, conf_threshold=0.25)  # the synthetic scores below assume the uncalibrated 0.25
    frames, _, _ = grassland_frames
    ih, iw = det.network_input_hw
    g = det.geometry
    # two boxes: one on the map, one whose centre maps to x < 0 (left of the map)
    if det.box_format == "cxcywh_normalized":
        out = np.array([[[0.5, 0.5, 0.05, 0.05, 0.9, 0], [-0.02, 0.5, 0.05, 0.05, 0.6, 0]]], np.float32)
    elif det.box_format == "xyxy_input_px":
        out = np.array([[[70, 40, 78, 45, 0.9, 0], [-9, 40, -1, 45, 0.6, 0], [0, 0, 1, 1, 0.01, 0]]], np.float32)
    else:
        a = np.zeros((1, 5, 3), np.float32)
        a[0, :, 0] = [74, 42, 8, 5, 0.9]
        a[0, :, 1] = [g.pad_left - 5, 42, 8, 5, 0.6]
        a[0, :, 2] = [20, 20, 8, 5, 0.01]
        out = a
    monkeypatch.setattr(det, "_run", lambda x: np.repeat(out, x.shape[0], axis=0))
    res = det.detect(frames[0])
    assert len(res.detections) == 2 and res.n_off_map == 1
    assert res.detections.best() == 0 and res.detections.confidence[0] == pytest.approx(0.9)
    assert det.counters == {"frames": 1, "no_detection": 0, "multiple_detections": 1, "off_map_detections": 1}
    c = res.detections.centers_px
    assert c[1, 0] < 0 <= c[0, 0] <= 100


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad,match", [
    (np.zeros((240, 400, 3), np.uint8), r"\(120, 200, 3\) uint8"),
    (np.zeros((120, 200), np.uint8), r"\(120, 200, 3\)"),
    (np.zeros((120, 200, 4), np.uint8), r"\(120, 200, 3\)"),
    (np.zeros((120, 200, 3), np.float32), "uint8"),
    ([[0, 0, 0]], "numpy array"),
])
def test_wrong_image_gets_a_clear_error(detectors, bad, match):
    det = detectors["yolo"]
    with pytest.raises(DetectorError, match=match) as err:
        det.detect(bad)
    assert "Fix:" in str(err.value)
    with pytest.raises(DetectorError, match="B, 120, 200, 3"):
        det.detect_batch(np.zeros((2, 240, 400, 3), np.uint8))


def test_unknown_kind_and_bad_threads():
    with pytest.raises(DetectorError, match="yolo, rtdetr"):
        _load_detector("yolo11")
    with pytest.raises(DetectorError, match="threads"):
        _load_detector("yolo", model_path=SHIPPED["yolo"], threads=0)


@pytest.mark.parametrize("kw, match", [
    ({"threads": 1.5}, "threads must be an integer"), ({"threads": "2"}, "threads must be an integer"),
    ({"conf_threshold": "0.3"}, "conf_threshold must be a score"), ({"conf_threshold": True}, "conf_threshold must"),
])
def test_bad_threads_and_score_threshold_name_the_option(kw, match):
    # threads = 1.5 ran silently on 1 thread and conf_threshold = True at a threshold of 1; a text was a TypeError
    # traceback; a min_score in text was a ValueError traceback
    with pytest.raises(DetectorError, match=match):
        _load_detector("yolo", model_path=SHIPPED["yolo"], **kw)
    with pytest.raises(DetectorError, match="min_score must be in"):
        _load_detector("yolo", model_path=SHIPPED["yolo"]).candidates("high")


def test_missing_and_corrupt_model_files_name_file_and_rebuild_command(tmp_path):
    missing = tmp_path / "yolo.onnx"
    with pytest.raises(ModelFileError, match="not found") as err:
        load_detector("yolo", model_path=missing)
    assert str(missing) in str(err.value) and "sourceseek train yolo" in str(err.value)
    corrupt = tmp_path / "rtdetr.onnx"
    corrupt.write_bytes(b"\x08\x01this is not a protobuf" * 10)
    with pytest.raises(ModelFileError, match="corrupt") as err:
        load_detector("rtdetr", model_path=corrupt)
    assert str(corrupt) in str(err.value) and "sourceseek train rtdetr" in str(err.value)


def _rewrite(src, dst, *, meta=None, static_hw=None, drop_meta=False):
    onnx = pytest.importorskip("onnx")
    m = onnx.load(str(src))
    if drop_meta:
        keep = [p for p in m.metadata_props if not p.key.startswith("sourceseek.")]
        del m.metadata_props[:]
        m.metadata_props.extend(keep)
    for k, v in (meta or {}).items():
        for p in m.metadata_props:
            if p.key == "sourceseek." + k:
                p.value = v
    if static_hw is not None:
        dims = m.graph.input[0].type.tensor_type.shape.dim
        dims[2].dim_value, dims[3].dim_value = static_hw
    onnx.save(m, str(dst))
    return dst


def test_foreign_or_mismatched_models_are_refused(tmp_path, detectors):
    _need_shipped("yolo")
    src = SHIPPED["yolo"]
    with pytest.raises(ModelFileError, match="no sourceseek metadata"):
        OnnxDetector(_rewrite(src, tmp_path / "plain.onnx", drop_meta=True))
    with pytest.raises(ModelFileError, match="another input size"):
        OnnxDetector(_rewrite(src, tmp_path / "static.onnx", static_hw=(64, 64)))
    with pytest.raises(ModelFileError, match="holds a 'yolo' detector"):
        load_detector("rtdetr", model_path=src)
    # a model trained for render scale 3 (180 x 300 frames) refuses scale-2 frames with the fix
    det3 = OnnxDetector(_rewrite(src, tmp_path / "s3.onnx", meta={"render_scale": "3", "image_hw": "180,300"}))
    assert det3.input_shape == (180, 300)
    with pytest.raises(DetectorError, match=r"\(180, 300, 3\).*scale=3"):
        det3.detect(np.zeros((120, 200, 3), np.uint8))


def test_runtime_path_needs_no_torch(tmp_path):
    """The shipped detectors run with torch, torchvision, ultralytics and OpenCV unimportable."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for m in ('torch', 'torchvision', 'ultralytics', 'cv2'): sys.modules[m] = None\n"
        "from sourceseek.perception.detectors import load_detector\n"
        "from sourceseek.world import Camera, paper_scenario\n"
        "cam = Camera(paper_scenario(), background='grassland', scale=2)\n"
        f"for k, path in {({k: str(v) for k, v in SHIPPED.items()})!r}.items():\n"
        "    c = load_detector(k, model_path=path).detect(cam.render((31.3, 17.8))).detections.best_center_px()\n"
        "    assert c is not None and abs(c[0] - 31.3) < 1 and abs(c[1] - 17.8) < 1, (k, c)\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_cli_train_requires_a_dataset_for_detectors(tmp_path):
    from typer.testing import CliRunner

    from sourceseek.cli import app

    r = CliRunner().invoke(app, ["train", "yolo", "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "data (--data)" in r.output and "is required" in r.output, r.output
    r = CliRunner().invoke(app, ["train", "yolo11", "--data", str(tmp_path), "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "yolo, rtdetr, eca" in r.output
