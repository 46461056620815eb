"""Training, export and eager-vs-ONNX agreement (needs the [train] extra: torch, ultralytics, onnx).

CI never trains a full model: the smoke test runs one epoch on a tiny dataset rendered by
``sourceseek.world.dataset.export_dataset`` and checks the whole chain (offline ultralytics,
resume, ONNX export with our metadata, torch-free loading and inference).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("ultralytics")
pytest.importorskip("onnx")

from sourceseek.perception.detectors import MODELS_DIR, OnnxDetector, default_model_path, load_detector  # noqa: E402
from sourceseek.perception.train_options import RECIPES  # noqa: E402
from sourceseek.perception.training import (  # noqa: E402
    TrainError,
    configure_ultralytics,
    dataset_geometry,
    network_input_hw,
    train,
)
from sourceseek.world import Camera, paper_scenario, sample_positions  # noqa: E402


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from sourceseek.world.dataset import export_dataset

    out = tmp_path_factory.mktemp("tiny_ds")
    export_dataset(out, n=30, backgrounds=["grassland", "ocean1"], scale=2, noise=None, seed=7, progress=False)
    return out


@pytest.fixture(scope="module")
def yolo_config_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("ultralytics_cfg")
    configure_ultralytics(d)
    return d


def test_dataset_geometry_and_network_input(tiny_dataset):
    geo = dataset_geometry(tiny_dataset)
    assert geo["image_hw"] == (120, 200) and geo["render_scale"] == 2
    assert network_input_hw("yolo", (120, 200), 160, pad_rows=0) == (96, 160)  # exact x0.8, no padding
    assert network_input_hw("yolo", (120, 200), 160) == (128, 160)  # + 16 grey rows above and below
    assert network_input_hw("yolo", (120, 200), 128, pad_rows=0) == (96, 128)  # 77 rows padded to 96
    assert network_input_hw("rtdetr", (120, 200), 160) == (128, 160)  # the same geometry as YOLOv10
    with pytest.raises(TrainError, match="data.yaml"):
        dataset_geometry(tiny_dataset / "nowhere")


def test_rtdetr_trains_letterboxed_as_served(tiny_dataset, yolo_config_dir):
    """ultralytics' RTDETRDataset stretches 200 x 120 to a square; ours keeps the aspect ratio and pads
    with grey rows, as YOLOv10 trains and as both are served (16 grey input rows above and below)."""
    from ultralytics.cfg import get_cfg
    from ultralytics.models.rtdetr.val import RTDETRDataset

    from sourceseek.perception.training import letterbox_rtdetr_dataset_class

    kw = dict(img_path=str(tiny_dataset / "images" / "train"), imgsz=160, augment=False, hyp=get_cfg(),
              data={"names": {0: "robot"}, "channels": 3})
    stretched, ours = RTDETRDataset(**kw), letterbox_rtdetr_dataset_class()(**kw)
    assert stretched.load_image(0)[0].shape[:2] == (160, 160)
    assert ours.load_image(0)[0].shape[:2] == (96, 160)  # x0.8 on both axes, like YOLOv10's input
    item = ours[0]
    img = item["img"].numpy()
    assert img.shape == (3, 160, 160) and np.all(img[:, :32] == 114) and np.all(img[:, -32:] == 114)
    # the box keeps the robot's aspect ratio; the stretch scales x by 0.64 and y by 1.067 (ratio 0.6)
    w, h = item["bboxes"][0, 2:].tolist()
    ws, hs = stretched[0]["bboxes"][0, 2:].tolist()
    assert (w / h) * 0.6 == pytest.approx(ws / hs, rel=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["yolo", "rtdetr"])
def test_smoke_train_resume_export_and_serve(kind, tiny_dataset, yolo_config_dir, tmp_path):
    assert os.environ["YOLO_OFFLINE"] == "1"
    out = tmp_path / "run"
    res = train(kind, data=tiny_dataset, out=out, epochs=1, batch=8, threads=2, config_dir=yolo_config_dir,
                val=False, phase_frames=40)
    assert res.weights.is_file() and res.onnx.is_file() and res.epochs_done == 1
    assert res.shipped is None  # nothing is copied into the package unless ship=True
    # a finished run is not retrained on resume, only re-exported
    mtime = res.weights.stat().st_mtime
    again = train(kind, data=tiny_dataset, out=out, epochs=1, batch=8, threads=2, config_dir=yolo_config_dir,
                  phase_frames=40)
    assert again.weights.stat().st_mtime == mtime and again.onnx.is_file()
    with pytest.raises(TrainError, match="already holds"):
        train(kind, data=tiny_dataset, out=out, epochs=1, resume=False, config_dir=yolo_config_dir)
    det = OnnxDetector(res.onnx, kind=kind)
    assert det.input_shape == (120, 200) and det.render_scale == 2
    assert det.network_input_hw == network_input_hw(kind, (120, 200), RECIPES[kind].imgsz)
    assert int(det.metadata["params"]) > 1_000_000
    assert "calibration" in det.metadata  # measured on the val split, or recorded as skipped
    # the phase correction was attempted after export; one epoch on a tiny set finds too few robots: recorded
    assert det.phase_correction is None and "fit needs 400" in det.metadata["phase_calibration"]
    cam = Camera(paper_scenario(), background="grassland", scale=2)
    r = det.detect(cam.render((40.0, 20.0)))  # an untrained net: any number of boxes, never an exception
    assert set(r.timings_ms) == {"pre", "infer", "post"}
    assert len(det.detect_batch(np.stack([cam.render((40.0, 20.0))] * 3))) == 3


def _eager(kind: str):
    from ultralytics import RTDETR, YOLO

    pt = MODELS_DIR / f"{kind}.pt"
    if not pt.is_file():
        pytest.fail(f"{pt} missing: the training checkpoint ships next to the ONNX model")
    return (YOLO if kind == "yolo" else RTDETR)(str(pt))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["yolo", "rtdetr"])
def test_onnx_agrees_with_eager_ultralytics(kind, yolo_config_dir):
    det = load_detector(kind, box_fusion=False)  # fusion is our addition on top of the network's boxes
    model = _eager(kind)
    if kind == "yolo":  # run the eager head the ONNX graph was exported with
        model.model.model[-1].end2end = det.metadata.get("head") == "one2one"
    imgsz = int(det.metadata["imgsz"])
    if kind == "rtdetr" and det.geometry.preprocess == "letterbox":
        imgsz = list(det.network_input_hw)  # ultralytics' RT-DETR predictor stretches to imgsz: give it ours
    g = det.geometry
    # our letterbox may add grey rows (pad_rows); give ultralytics the same canvas by padding the camera
    # image first (exact here: 20 camera rows = 16 input rows at x0.8, and bilinear taps line up)
    pad_cam = g.pad_top * g.image_hw[0] / g.resized_hw[0] if g.preprocess == "letterbox" else 0.0
    assert pad_cam == int(pad_cam)
    pad_cam = int(pad_cam)
    sc = paper_scenario()
    cams = [Camera(sc, background=b, scale=2) for b in ("grassland", "ocean1", "cracked_land")]
    pos, _ = sample_positions(sc, 12, seed=4242)
    diffs = []
    for i, p in enumerate(pos):
        img = cams[i % len(cams)].render(p)
        onnx_c = det.detect(img).detections.best_center_px()
        bgr = np.pad(img[..., ::-1], ((pad_cam, pad_cam), (0, 0), (0, 0)), constant_values=114)
        r = model.predict(bgr, imgsz=imgsz, conf=det.conf_threshold, verbose=False, device="cpu")[0]
        assert (onnx_c is None) == (len(r.boxes) == 0)
        if onnx_c is None:
            continue
        j = int(r.boxes.conf.argmax())
        raw = (r.boxes.xyxy[j].numpy().reshape(2, 2).mean(0) - [0, pad_cam]) / det.render_scale
        eager_c = det.corrected_centers_px(raw)[0]  # the model's constant shift and phase correction
        diffs.append(float(np.hypot(*(eager_c - onnx_c))))
    assert len(diffs) >= 10
    assert max(diffs) < 0.05, f"{kind}: ONNX vs eager centre differences {np.round(diffs, 4)} px"


def test_shipped_checkpoints_match_shipped_onnx():
    for kind in ("yolo", "rtdetr"):
        meta = OnnxDetector(default_model_path(kind)).metadata
        assert meta["kind"] == kind and (MODELS_DIR / f"{kind}.pt").is_file()
        assert (MODELS_DIR / f"{kind}.md").is_file(), "model card missing"
