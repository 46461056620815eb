"""ECA: the oracle rule, the architecture, smoke training + ONNX export + resume, bad input."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sourceseek.perception.eca import ECA_CLASSES, EcaArch, EcaError, EcaModel
from sourceseek.perception.eca_training import (OracleRule, condition_keys, condition_labels, oracle_labels,
                                                position_errors_px)
from sourceseek.perception.estimators import detector_model_path

INF = np.inf
# Models under test: the shipped ones, or a folder named by SOURCESEEK_TEST_MODELS_DIR (development).
MODELS_DIR = os.environ.get("SOURCESEEK_TEST_MODELS_DIR") or None


def _shipped_detectors_present() -> bool:
    return all(detector_model_path(k, MODELS_DIR).is_file() for k in ("yolo", "rtdetr"))


needs_detectors = pytest.mark.skipif(not _shipped_detectors_present(),
                                     reason="shipped detectors (perception/models/{yolo,rtdetr}.onnx) not built yet")


def test_oracle_rule_benefit_against_cost():
    # 6 ms extra at 0.05 px/ms: RT-DETR must be better by more than 0.3 px; a miss counts as 2 px
    rule = OracleRule(miss_equivalent_px=2.0, px_per_ms=0.05, extra_ms=6.0)
    assert rule.margin_px() == pytest.approx(0.3)
    e_y = np.array([0.1, 0.6, 0.6, 2.0, INF, INF, 0.4, 3.0, INF, 15.0, 0.45])
    e_r = np.array([0.0, 0.25, 0.35, 1.6, 0.9, INF, INF, INF, 17.0, 3.0, 0.1])
    # 0: better by 0.1 < 0.3 -> YOLO (per-frame noise between two good estimates makes no label)
    # 1: better by 0.35 -> RT-DETR; 2: by 0.25 -> YOLO; 3: by 0.4 -> RT-DETR
    # 4: YOLO misses (= 2 px), RT-DETR 0.9 px -> RT-DETR; 5: both miss -> YOLO (cheaper)
    # 6: RT-DETR misses -> YOLO; 7: YOLO 3 px off, RT-DETR misses (= 2 px) -> RT-DETR
    # 8: YOLO misses, RT-DETR 17 px off: the miss is better -> YOLO; 9: both far off, RT-DETR less so -> RT-DETR
    # 10: better by 0.35 -> RT-DETR
    assert oracle_labels(e_y, e_r, rule).tolist() == [0, 1, 0, 1, 1, 0, 0, 1, 0, 1, 1]
    # the price of a millisecond moves the margin: at 0.1 px/ms (0.6 px) frames 1, 3 and 10 go back to YOLO
    dear = OracleRule(miss_equivalent_px=2.0, px_per_ms=0.1, extra_ms=6.0)
    assert oracle_labels(e_y, e_r, dear).tolist() == [0, 0, 0, 0, 1, 0, 0, 1, 0, 1, 0]
    assert ECA_CLASSES == ("yolo", "rtdetr")


def test_oracle_rule_validates():
    with pytest.raises(EcaError, match="px_per_ms"):
        OracleRule(px_per_ms=-1)
    with pytest.raises(EcaError, match="extra_ms"):
        OracleRule(extra_ms=float("nan"))
    with pytest.raises(EcaError, match="extra_ms unknown"):
        OracleRule().margin_px()
    with pytest.raises(EcaError, match="shape"):
        oracle_labels(np.zeros(3), np.zeros(4))


def test_condition_labels_use_the_expected_benefit_of_the_frames_camera_condition():
    rule = OracleRule(extra_ms=6.0, expected_over="condition", min_condition_frames=4)  # margin 0.3 px
    inf = np.inf
    # noise@2: YOLOv10 misses every other frame, RT-DETR never (mean benefit (2 - 0.1) / 2 ~ 0.95 px > 0.3)
    ey = [inf, 0.1, inf, 0.1, inf, 0.1] + [0.1, 0.12, 0.1, 0.1] + [inf, 0.1]
    er = [0.1] * 6 + [0.1, 0.1, 0.1, 0.12] + [0.1, inf]
    cond = condition_keys(["noise"] * 6 + [""] * 4 + ["haze"] * 2, [2.0] * 6 + [0.0] * 4 + [1.0] * 2, [False] * 12)
    assert list(cond[[0, 6, 10]]) == ["noise@2", "clean", "haze@1"]
    labels, table = condition_labels(ey, er, cond, rule)
    # every noise@2 frame goes to RT-DETR, also those where YOLOv10 found the robot; clean frames never
    assert labels[:6].tolist() == [1] * 6 and labels[6:10].tolist() == [0] * 4
    # haze@1 has 2 < 4 frames: per-frame labels (frame 10: YOLOv10 missed; frame 11: RT-DETR missed)
    assert labels[10:].tolist() == [1, 0]
    rec = {c["condition"]: c for c in table}
    assert rec["noise@2"]["label"] == 1 and rec["noise@2"]["mean_benefit_px"] == pytest.approx((1.9 + 0) / 2)
    assert rec["haze@1"]["label"] is None and rec["clean"]["label"] == 0
    # per-frame labels of the same errors: only the missed frames
    assert oracle_labels(ey, er, OracleRule(extra_ms=6.0))[:6].tolist() == [1, 0] * 3
    # fitted on a subset: frames outside it are labelled by their condition's mean over the subset
    fit = np.array([1, 3, 5, 0, 6, 7, 8, 9])  # noise@2 frames 1, 3, 5 (found) and 0 (missed): mean 0.475 > 0.3
    lab2, _ = condition_labels(ey, er, cond, rule, fit_idx=fit)
    assert lab2[:6].tolist() == [1] * 6
    fit = np.array([1, 3, 5, 2, 6, 7, 8, 9])[:3].tolist() + [6, 7, 8, 9]  # noise@2 only found frames: 3 < 4
    lab3, t3 = condition_labels(ey, er, cond, rule, fit_idx=np.array(fit))
    assert lab3[:6].tolist() == [1, 0] * 3 and {c["condition"]: c for c in t3}["noise@2"]["label"] is None


def test_rare_conditions_take_their_degradations_mean_over_levels():
    """A level with too few frames is labelled from every level of the same degradation (rare_conditions="effect",
    the default), not from each frame's luck; with "frame" it keeps the per-frame labels."""
    rule = OracleRule(extra_ms=6.0, expected_over="condition", min_condition_frames=4)  # margin 0.3 px
    inf = np.inf
    # noise@1: 4 frames, YOLOv10 misses half (mean benefit 0.95); noise@2: 2 frames, both found by both detectors
    ey = [inf, 0.1, inf, 0.1] + [0.1, 0.1] + [0.1, 0.1]
    er = [0.1] * 4 + [0.1, 0.1] + [0.1, 0.1]
    cond = condition_keys(["noise"] * 6 + ["haze"] * 2, [1.0] * 4 + [2.0] * 2 + [1.0] * 2, [False] * 8)
    labels, table = condition_labels(ey, er, cond, rule)
    rec = {c["condition"]: c for c in table}
    assert labels[4:6].tolist() == [1, 1]  # noise's mean over its 6 frames (1.9 / 6 ~ 0.63 px > 0.3)
    assert rec["noise@2"]["label_from"] == "effect" and rec["noise@1"]["label_from"] == "condition"
    assert rec["haze@1"]["label"] is None and labels[6:].tolist() == [0, 0]  # haze: 2 frames in all: per frame
    per_frame, _ = condition_labels(ey, er, cond, OracleRule(extra_ms=6.0, expected_over="condition",
                                                             min_condition_frames=4, rare_conditions="frame"))
    assert per_frame[4:6].tolist() == [0, 0]
    from sourceseek.perception.eca_training import _effect_of

    assert _effect_of("all@1.5+occluded") == "all+occluded" and _effect_of("clean") == "clean"
    with pytest.raises(EcaError, match="rare_conditions"):
        OracleRule(rare_conditions="level")


def test_condition_rule_options_are_checked():
    with pytest.raises(EcaError, match="expected_over.*Fix"):
        OracleRule(expected_over="scene")
    with pytest.raises(EcaError, match="min_condition_frames"):
        OracleRule(expected_over="condition", min_condition_frames=0)
    with pytest.raises(EcaError, match="3 condition keys for 2 frames"):
        condition_labels([0.1, 0.1], [0.1, 0.1], ["a", "b", "c"], OracleRule(extra_ms=1.0, expected_over="condition"))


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
    plain = EcaArch(stats=False, hidden=0)
    assert sum(p.numel() for p in build_torch_eca(plain).parameters()) == plain.count_params()
    # the complexity measures respond to what they measure: noise raises the camera-resolution
    # Laplacian, blur lowers it, darkening lowers the mean
    rng = np.random.default_rng(0)
    base = rng.integers(90, 160, size=(1, *arch.frame_hw, 3)).astype(np.float32)
    from scipy.ndimage import gaussian_filter

    smooth = gaussian_filter(base, sigma=(0, 3, 3, 0))
    noisy = np.clip(smooth + rng.normal(0, 20, smooth.shape), 0, 255)
    blurred = gaussian_filter(smooth, sigma=(0, 2, 2, 0))
    dark = smooth * 0.4
    st = {k: model.frame_stats(torch.from_numpy(v.astype(np.uint8)))[0].numpy()
          for k, v in (("smooth", smooth), ("noisy", noisy), ("blurred", blurred), ("dark", dark))}
    assert st["noisy"][4] > st["smooth"][4] > st["blurred"][4]
    assert st["dark"][0] < st["smooth"][0]
    with pytest.raises(EcaError, match="pool"):
        EcaArch(frame_hw=(121, 200), pool=2)


def test_strided_arch_counts_and_measures():
    """The default training architecture decimates the uint8 frame first (stride 4 at scale 2); its counts
    match torch, and its complexity measures still respond at the camera's pixel scale: noise raises the
    camera-resolution horizontal Laplacian, blur lowers it, darkening lowers the mean."""
    torch = pytest.importorskip("torch")
    from sourceseek.perception.eca import build_torch_eca, default_eca_arch

    arch = default_eca_arch((120, 200), 2)
    assert (arch.stride, arch.pool, arch.cnn_hw) == (4, 1, (30, 50))
    assert default_eca_arch((60, 100), 1).cnn_hw == (30, 50)
    assert default_eca_arch((122, 200), 2).stride == 2  # the largest stride <= 2 x scale that divides the frame
    model = build_torch_eca(arch)
    assert sum(p.numel() for p in model.parameters()) == arch.count_params()
    assert arch.count_macs() < EcaArch().count_macs() / 4
    assert tuple(model(torch.zeros((2, 120, 200, 3), dtype=torch.uint8)).shape) == (2, 2)
    rng = np.random.default_rng(0)
    from scipy.ndimage import gaussian_filter

    base = rng.integers(90, 160, size=(1, 120, 200, 3)).astype(np.float32)
    smooth = gaussian_filter(base, sigma=(0, 3, 3, 0))
    noisy = np.clip(smooth + rng.normal(0, 20, smooth.shape), 0, 255)
    blurred = gaussian_filter(smooth, sigma=(0, 2, 2, 0))
    st = {k: model.frame_stats(torch.from_numpy(v.astype(np.uint8)))[0].numpy()
          for k, v in (("smooth", smooth), ("noisy", noisy), ("blurred", blurred), ("dark", smooth * 0.4))}
    assert st["noisy"][4] > st["smooth"][4] > st["blurred"][4]  # camera-resolution horizontal Laplacian
    assert st["noisy"][2] > st["smooth"][2] > st["blurred"][2]  # camera-resolution horizontal gradient
    assert st["dark"][0] < st["smooth"][0] and st["dark"][1] < st["smooth"][1]
    # a pattern on the columns between the decimation grid's (4k + 1): invisible to the decimated frame's
    # measures (exactly), seen by the camera-resolution ones on the sampled rows
    striped = smooth.copy()
    striped[:, :, 1::4] += 40
    sp = model.frame_stats(torch.from_numpy(np.clip(striped, 0, 255).astype(np.uint8)))[0].numpy()
    sm = model.frame_stats(torch.from_numpy(smooth.astype(np.uint8)))[0].numpy()
    assert sp[4] > sm[4] + 0.5 and sp[2] > sm[2] + 0.5
    assert np.array_equal(sp[[0, 1, 3, 5]], sm[[0, 1, 3, 5]])
    # files written before the stride existed load as stride 1
    d = arch.to_dict()
    del d["stride"]
    assert EcaArch.from_dict(d).stride == 1
    assert EcaArch.from_dict(arch.to_dict()) == arch
    for bad in (0, 7, True):
        with pytest.raises(EcaError, match="EcaArch.stride"):
            EcaArch(frame_hw=(120, 200), stride=bad)


def test_label_holdout_check_tells_paying_labels_from_noise():
    from sourceseek.perception.eca_training import label_holdout_check

    rule = OracleRule(extra_ms=5.0, px_per_ms=0.02)  # margin 0.1 px
    ey = np.array([0.3, 0.3, 0.1, 0.1, INF, 0.1])
    er = np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.1])  # frames 0, 1 gain 0.2 px, frame 4 gains 1.9 (a miss)
    c = label_holdout_check(ey, er, np.array([1, 1, 0, 0, 0, 0]), np.arange(6), rule)
    assert c["share_labelled_rtdetr"] == pytest.approx(2 / 6)
    assert c["benefit_labelled_rtdetr_px"] == pytest.approx(0.2)
    assert c["benefit_labelled_yolo_px"] == pytest.approx(1.9 / 4)
    assert c["margin_px"] == pytest.approx(0.1)
    assert c["cost_gain_vs_yolo_px"] == pytest.approx(2 * 0.1 / 6)
    noise = label_holdout_check(ey, er, np.array([0, 0, 1, 1, 0, 0]), np.arange(6), rule)
    assert noise["cost_gain_vs_yolo_px"] == pytest.approx(-0.2 / 6)  # labelled frames gain 0: cost only
    sub = label_holdout_check(ey, er, np.array([1, 1, 0, 0, 0, 0]), np.array([0, 2]), rule)
    assert sub["n"] == 2 and sub["share_labelled_rtdetr"] == pytest.approx(0.5)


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
    from sourceseek.perception.eca_training import train_eca

    logs: list[str] = []
    res = train_eca(out=tmp_path, n_frames=24, epochs=1, batch_size=8, max_steps=2,
                    backgrounds=["grassland", "ocean2"], models_dir=MODELS_DIR, progress=False, log=logs.append)
    assert res.onnx_path.is_file() and res.card_path.is_file()
    m = res.metrics
    assert m["steps"] == 2 and m["epochs_done"] == 1
    assert m["n_val"] + m["n_train"] == 24
    assert 0.0 <= m["accuracy_vs_oracle"] <= 1.0
    assert m["onnx_max_abs_diff"] < 1e-4  # onnxruntime reproduces torch
    assert 0.0 <= m["threshold"] <= 1.0 and len(m["threshold_sweep"]) > 3
    # measured while labelling: RT-DETR's extra median ms, 0 when timing noise makes it look faster
    diff = m["ms_median"]["rtdetr"] - m["ms_median"]["yolo"]
    assert m["rule"]["extra_ms"] == pytest.approx(max(0.0, diff))
    # the load it was measured at is recorded and in the card (a busy machine inflates the margin)
    assert m["extra_ms_source"] == "measured" and len(m["labelling_loadavg"]) == 2
    assert "measured while labelling (wall clock) at a 1-minute load average" in res.card_path.read_text()
    z = np.load(tmp_path / "frames.npz")
    from sourceseek.perception.regimes import DEGRADATIONS

    assert set(z["degradation"].tolist()) - {""} <= set(DEGRADATIONS) | {"all"}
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
    # labels from the expected benefit per camera condition: recorded per condition, stated in the card
    res3 = train_eca(out=tmp_path / "cond", n_frames=24, epochs=1, batch_size=8, max_steps=1,
                     backgrounds=["grassland", "ocean2"], models_dir=MODELS_DIR, progress=False, log=logs.append,
                     rule=OracleRule(expected_over="condition", min_condition_frames=2))
    conds = res3.metrics["conditions"]
    assert conds and sum(c["n"] for c in conds) == res3.metrics["n_train"]
    assert "clean" in {c["condition"] for c in conds}
    assert "conditions labelled RT-DETR" in res3.card_path.read_text()


def _shipped_eca_path():
    from pathlib import Path

    from sourceseek.perception.eca import default_eca_path

    path = Path(MODELS_DIR) / "eca.onnx" if MODELS_DIR else default_eca_path()
    if not path.is_file():
        pytest.skip("shipped ECA not built yet")
    return path


@needs_detectors
@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "the paper's behaviour is not reproduced by the detector pair shipped on 2026-12-20 (phase-corrected in "
    "session 6): RT-DETR is a little more accurate (Table 1, degraded: 0.100 vs 0.113 px RMSE) and misses about as "
    "often as YOLOv10 (7.6 % vs 6.8 %), so no camera condition pays for its extra time at the paper's price "
    "(0.016 px/ms): the held-out frames of the conditions labelled RT-DETR on the training split gain +0.005 px "
    "from it, against -0.005 px for the others and a margin of 0.088 px (perception/models/eca.md, 'held-out check "
    "of the condition labels'); the cost-optimal threshold (0.98) routes none. Selection itself is not the limit: "
    "truth-based routing within 0.6x RT-DETR's ms would reach 0.086 px at 28 % routed (benchmarks/"
    "perception_table1.md, 'What any selector could reach'), but nothing observable tells those frames (YOLOv10's "
    "score correlates -0.09 with its error; RT-DETR is the better one in every score decile). Remove this marker "
    "when a retrained pair passes."))
def test_shipped_eca_routes_easy_frames_to_yolo_and_hard_ones_to_rtdetr():
    """Easy: clean frames on the paper's backgrounds. Hard: every camera effect at level 1.5 (between the
    mild and harsh presets), where YOLOv10 misses (checked on the same frames). The ECA must keep almost every
    easy frame on YOLOv10 and send a good share of the hard ones, and a majority of those YOLOv10 gets wrong,
    to RT-DETR, and RT-DETR must find the robot on most of those; an ECA whose p_rtdetr is a per-background
    constant fails."""
    from sourceseek.config import PAPER_BACKGROUNDS
    from sourceseek.perception.eca import load_eca
    from sourceseek.perception.eca_training import detector_positions
    from sourceseek.perception.evaluate import render_condition

    eca = load_eca(_shipped_eca_path())
    easy, hard, truth = [], [], []
    for i, bg in enumerate(PAPER_BACKGROUNDS):
        easy.append(render_condition(bg, "clean", n_frames=8, scale=2, seed=4242 + i)[0])
        f, p = render_condition(bg, "all@1.5", n_frames=8, scale=2, seed=5252 + 10 * i)
        hard.append(f)
        truth.append(p)
    easy, hard, truth = np.concatenate(easy), np.concatenate(hard), np.concatenate(truth)
    est = detector_positions("yolo", hard, models_dir=MODELS_DIR)
    yolo_fail = ~(position_errors_px(est, truth) <= 2.0)
    assert yolo_fail.mean() >= 0.4, f"the hard frames are not hard for YOLOv10 (fails on {yolo_fail.mean():.0%})"
    to_rtdetr_easy = float(np.mean(eca.prob_rtdetr_batch(easy) >= eca.threshold))
    to_rtdetr_hard = float(np.mean(eca.prob_rtdetr_batch(hard) >= eca.threshold))
    to_rtdetr_fail = float(np.mean(eca.prob_rtdetr_batch(hard[yolo_fail]) >= eca.threshold))
    assert to_rtdetr_easy <= 0.05, to_rtdetr_easy
    assert to_rtdetr_hard >= 0.4, to_rtdetr_hard
    assert to_rtdetr_fail > 0.5, to_rtdetr_fail  # a majority of the frames YOLOv10 gets wrong
    est_r = detector_positions("rtdetr", hard[yolo_fail], models_dir=MODELS_DIR)
    assert np.mean(position_errors_px(est_r, truth[yolo_fail]) <= 2.0) > 0.5  # and RT-DETR gets them right



def test_cli_label_rule_options_are_checked(tmp_path):
    from typer.testing import CliRunner

    from sourceseek.cli import app

    r = CliRunner().invoke(app, ["train", "yolo", "--data", str(tmp_path), "--out", str(tmp_path / "y"),
                                 "--px-per-ms", "0.02"])
    assert r.exit_code != 0 and "--px-per-ms" in r.output and "eca only" in r.output
    r = CliRunner().invoke(app, ["train", "eca", "--out", str(tmp_path / "e"), "--labels", "scene"])
    assert r.exit_code != 0 and "expected_over" in r.output and "condition" in r.output
    r = CliRunner().invoke(app, ["train", "eca", "--out", str(tmp_path / "e"), "--px-per-ms", "-1"])
    assert r.exit_code != 0 and "px_per_ms" in r.output
    r = CliRunner().invoke(app, ["train", "eca", "--out", str(tmp_path / "e"), "--extra-ms", "-2"])
    assert r.exit_code != 0 and "extra_ms" in r.output
    r = CliRunner().invoke(app, ["train", "rtdetr", "--data", str(tmp_path), "--out", str(tmp_path / "y"),
                                 "--extra-ms", "5"])
    assert r.exit_code != 0 and "--extra-ms" in r.output and "eca only" in r.output
    assert not (tmp_path / "e").exists()  # checked before the output folder is claimed
