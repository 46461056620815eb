"""ECA: the oracle rule, the architecture, smoke training + ONNX export + resume, bad input."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sourceseek.perception.eca import (ECA_CLASSES, EcaArch, EcaError, EcaModel, OracleRule, oracle_labels,
                                       position_errors_px)
from sourceseek.perception.hybrid import detector_model_path

INF = np.inf
# Models under test: the shipped ones, or a folder named by SOURCESEEK_TEST_MODELS_DIR (development).
MODELS_DIR = os.environ.get("SOURCESEEK_TEST_MODELS_DIR") or None


def _shipped_detectors_present() -> bool:
    return all(detector_model_path(k, MODELS_DIR).is_file() for k in ("yolo", "rtdetr"))


needs_detectors = pytest.mark.skipif(not _shipped_detectors_present(),
                                     reason="shipped detectors (perception/models/{yolo,rtdetr}.onnx) not built yet")


def test_oracle_rule_cases():
    rule = OracleRule(tolerance_px=0.5, margin_px=0.25, miss_equivalent_px=2.0)
    e_y = np.array([0.1, 0.6, 0.6, 2.0, INF, INF, 0.4, 3.0, INF, 15.0])
    e_r = np.array([0.0, 0.3, 0.4, 1.7, 0.9, INF, INF, INF, 17.0, 3.0])
    # 0: YOLO within tolerance -> YOLO even though RT-DETR is better
    # 1: YOLO beyond tolerance, RT-DETR better by 0.3 > margin -> RT-DETR
    # 2: better by only 0.2 < margin -> YOLO
    # 3: better by 0.3 -> RT-DETR
    # 4: YOLO misses (= 2 px), RT-DETR 0.9 px -> RT-DETR
    # 5: both miss -> YOLO (cheaper)
    # 6: RT-DETR misses, YOLO within tolerance -> YOLO
    # 7: YOLO 3 px off, RT-DETR misses (= 2 px): a miss beats a wrong estimate -> RT-DETR
    # 8: YOLO misses, RT-DETR 17 px off: the miss is better -> YOLO
    # 9: both far off, RT-DETR less so -> RT-DETR
    assert oracle_labels(e_y, e_r, rule).tolist() == [0, 1, 0, 1, 1, 0, 0, 1, 0, 1]
    assert ECA_CLASSES == ("yolo", "rtdetr")


def test_oracle_rule_validates():
    with pytest.raises(EcaError, match="tolerance_px"):
        OracleRule(tolerance_px=-1)
    with pytest.raises(EcaError, match="shape"):
        oracle_labels(np.zeros(3), np.zeros(4))


def test_position_errors_euclidean_and_misses():
    est = np.array([[3.0, 4.0], [np.nan, np.nan], [1.0, 1.0]])
    truth = np.array([[0.0, 0.0], [5.0, 5.0], [1.0, 2.0]])
    err = position_errors_px(est, truth)
    assert err[0] == pytest.approx(5.0)
    assert err[1] == INF
    assert err[2] == pytest.approx(1.0)


def test_arch_counts_match_torch():
    torch = pytest.importorskip("torch")
    from sourceseek.perception.eca import build_torch_eca

    arch = EcaArch()
    model = build_torch_eca(arch)
    n = sum(p.numel() for p in model.parameters())
    assert n == arch.count_params()
    assert n <= 300_000  # "a few hundred thousand parameters at most"
    out = model(torch.zeros((2, *arch.frame_hw, 3), dtype=torch.uint8))
    assert tuple(out.shape) == (2, 2)
    with pytest.raises(EcaError, match="pool"):
        EcaArch(frame_hw=(121, 200), pool=2)


def test_missing_and_corrupt_eca_files(tmp_path):
    with pytest.raises(EcaError, match=r"not found.*sourceseek train eca"):
        EcaModel(tmp_path / "nope.onnx")
    bad = tmp_path / "eca.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(EcaError, match=r"eca\.onnx.*not a loadable ONNX"):
        EcaModel(bad)


@needs_detectors
def test_detector_file_is_not_an_eca():
    with pytest.raises(EcaError, match="not a sourceseek ECA"):
        EcaModel(detector_model_path("yolo", MODELS_DIR))


@needs_detectors
@pytest.mark.slow
def test_smoke_train_export_load_resume(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from sourceseek.perception.eca import train_eca

    logs: list[str] = []
    res = train_eca(out=tmp_path, n_frames=24, epochs=1, batch_size=8, max_steps=2,
                    backgrounds=["grassland", "ocean2"], models_dir=MODELS_DIR, progress=False, log=logs.append)
    assert res.onnx_path.is_file() and res.card_path.is_file()
    m = res.metrics
    assert m["steps"] == 2 and m["epochs_done"] == 1
    assert m["n_val"] + m["n_train"] == 24
    assert 0.0 <= m["accuracy_vs_oracle"] <= 1.0
    assert m["onnx_max_abs_diff"] < 1e-4  # onnxruntime reproduces torch
    eca = EcaModel(res.onnx_path)
    frames = np.load(tmp_path / "frames.npz")["frames"][:5]
    p = eca.prob_rtdetr_batch(frames)
    assert p.shape == (5,) and np.all((p >= 0) & (p <= 1))
    assert eca.prob_rtdetr(frames[0]) == pytest.approx(p[0], abs=1e-6)
    assert eca.choose(frames[0])[0] in ECA_CLASSES
    # bad frames name the expected shape
    with pytest.raises(EcaError, match=r"\(120, 200, 3\)"):
        eca.prob_rtdetr(frames[0][:100])
    with pytest.raises(EcaError, match="uint8"):
        eca.prob_rtdetr(frames[0].astype(np.float32))
    # resume: frames, labels and the checkpoint are reused; one more epoch is trained
    logs.clear()
    res2 = train_eca(out=tmp_path, n_frames=24, epochs=2, batch_size=8, max_steps=4,
                     backgrounds=["grassland", "ocean2"], models_dir=MODELS_DIR, progress=False, log=logs.append)
    joined = "\n".join(logs)
    assert "resume: 24 frames" in joined and "resume: detector estimates" in joined
    assert "resume: checkpoint at epoch 1" in joined
    assert res2.metrics["epochs_done"] == 2 and res2.metrics["steps"] == 4


# Accuracy the shipped ECA must reach against the oracle on fresh frames (its held-out accuracy at
# training time is in models/eca.md; this is a floor with room for sampling noise on 64 frames). It
# must also stay within 5 points of the trivial "always YOLOv10" selector, which is strong here
# because the oracle rarely prefers RT-DETR.
SHIPPED_MIN_ACCURACY = 0.90


@needs_detectors
@pytest.mark.slow
def test_shipped_eca_accuracy_vs_oracle_on_fresh_frames():
    from pathlib import Path

    from sourceseek.perception.eca import (PAPER_BACKGROUNDS, default_eca_path, detector_positions, load_eca,
                                           render_eca_frames)

    path = Path(MODELS_DIR) / "eca.onnx" if MODELS_DIR else default_eca_path()
    if not path.is_file():
        pytest.skip("shipped ECA not built yet")
    eca = load_eca(path)
    assert eca.input_shape == (120, 200, 3)
    assert eca.arch.count_params() <= 300_000
    rule = OracleRule(**eca.info["rule"])
    data = render_eca_frames(64, backgrounds=list(PAPER_BACKGROUNDS), scale=2, seed=987_654, noise_fraction=0.5)
    err = {k: position_errors_px(detector_positions(k, data.frames, models_dir=MODELS_DIR), data.positions_px)
           for k in ECA_CLASSES}
    labels = oracle_labels(err["yolo"], err["rtdetr"], rule)
    pick = (eca.prob_rtdetr_batch(data.frames) >= eca.threshold).astype(int)
    accuracy = float(np.mean(pick == labels))
    always_yolo = float(np.mean(labels == 0))
    assert accuracy >= SHIPPED_MIN_ACCURACY, (accuracy, labels.mean(), pick.mean())
    assert accuracy >= always_yolo - 0.05, (accuracy, always_yolo)
