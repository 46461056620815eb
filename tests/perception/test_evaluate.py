"""Table-1 evaluation: the metric definitions, and a small end-to-end run with the shipped models."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

from sourceseek.perception.eca import default_eca_path
from sourceseek.perception.eca_training import OracleRule
from sourceseek.perception.estimators import detector_model_path
from sourceseek.perception.evaluate import EvalConfig, run_evaluation, summarize


def _run(pos, model, ms, prob=None, threshold=0.5):
    n = len(pos)
    r = {"pos": np.asarray(pos, float), "model": np.asarray(model), "prob": np.full(n, np.nan) if prob is None
         else np.asarray(prob, float), "ms_total": np.asarray(ms, float)}
    for s in ("eca", "pre", "infer", "post"):
        r[f"ms_{s}"] = np.zeros(n)
    if prob is not None:
        r["threshold"] = np.array([threshold])
    return r


def test_summarize_metric_definitions():
    truth = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]])
    nan = [np.nan, np.nan]
    runs = {
        # errors 0.3 (x), 0.4 (y), miss, 3.0 (x)
        "yolo": _run([[10.3, 10], [20, 20.4], nan, [43, 40]], ["yolo"] * 4, [1, 2, 3, 4]),
        # errors 0.1, 0.1, 0.2, 0.1
        "rtdetr": _run([[10.1, 10], [20, 20.1], [30.2, 30], [40.1, 40]], ["rtdetr"] * 4, [5, 5, 5, 5]),
        # ECA picks rtdetr on frames 2 and 3 (p >= 0.5)
        "hybrid": _run([[10.3, 10], [20, 20.4], [30.2, 30], [40.1, 40]], ["yolo", "yolo", "rtdetr", "rtdetr"],
                       [1, 1, 6, 6], prob=[0.1, 0.2, 0.9, 0.6]),
    }
    m = summarize(runs, truth, OracleRule(miss_equivalent_px=2.0, px_per_ms=0.05, extra_ms=4.4))
    y = m["yolo"]
    assert y["miss_rate"] == pytest.approx(0.25) and y["n_estimates"] == 3
    assert y["rmse_px"] == pytest.approx(np.sqrt((0.3 ** 2 + 0.4 ** 2 + 3.0 ** 2) / 3))
    # per axis: x errors 0.3, 0, 3.0; y errors 0, 0.4, 0 (over the 3 estimates)
    assert y["rmse_x_px"] == pytest.approx(np.sqrt((0.09 + 9.0) / 3))
    assert y["rmse_y_px"] == pytest.approx(np.sqrt(0.16 / 3))
    assert y["rmse_px"] ** 2 == pytest.approx(y["rmse_x_px"] ** 2 + y["rmse_y_px"] ** 2)
    assert y["gross_rate"] == pytest.approx(1 / 3)  # one of 3 estimates > 2 px
    assert y["fail_rate"] == pytest.approx(2 / 4)  # the miss and the gross error, of 4 frames
    assert y["ms_mean"] == pytest.approx(2.5)
    assert m["rtdetr"]["rmse_px"] == pytest.approx(np.sqrt((0.01 + 0.01 + 0.04 + 0.01) / 4))
    assert m["rtdetr"]["gross_rate"] == 0.0
    h = m["hybrid"]
    assert h["share"] == {"yolo": 0.5, "rtdetr": 0.5}
    # labels (margin 0.22 px): frame 0 (0.2 better: less than the margin) YOLO, 1 (0.3 better) RT-DETR,
    # 2 (YOLO missed) RT-DETR, 3 (3.0 vs 0.1) RT-DETR; the ECA picked 2 and 3
    assert h["oracle_share_rtdetr"] == pytest.approx(0.75)
    assert h["eca_accuracy"] == pytest.approx(0.75)
    assert h["eca_precision"] == pytest.approx(1.0) and h["eca_recall"] == pytest.approx(2 / 3)
    o = m["oracle"]
    assert o["rmse_px"] == pytest.approx(np.sqrt((0.09 + 0.01 + 0.04 + 0.01) / 4))
    assert o["ms_mean"] == pytest.approx(2.5 + 5.0)


def test_summarize_fused_share():
    truth = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]])
    runs = {"yolo": _run(truth + 0.2, ["yolo"] * 4, [1] * 4), "rtdetr": _run(truth + 0.1, ["rtdetr"] * 4, [2] * 4),
            "fused": _run(truth + 0.15, ["fused", "fused", "rtdetr", "yolo"], [3] * 4)}
    f = summarize(runs, truth, OracleRule(miss_equivalent_px=2.0, px_per_ms=0.05, extra_ms=1.0))["fused"]
    assert f["share"] == {"yolo": 0.25, "rtdetr": 0.25, "fused": 0.5} and f["ran_rtdetr"] == 1.0
    assert f["rmse_px"] == pytest.approx(0.15 * np.sqrt(2)) and f["ms_mean"] == pytest.approx(3.0)


def test_eval_config_validates():
    with pytest.raises(ValueError, match="regime 'sometimes'.*unknown preset"):
        EvalConfig(regimes=("clean", "sometimes"))
    with pytest.raises(ValueError, match="level must be in"):
        EvalConfig(regimes=("defocus@3",))
    with pytest.raises(ValueError, match="unknown degradation 'blurr'"):
        EvalConfig(regimes=("blurr@1",))
    with pytest.raises(ValueError, match="twice"):
        EvalConfig(regimes=("defocus@2", "defocus@2.0"))
    with pytest.raises(ValueError, match="estimators"):
        EvalConfig(estimators=("hybrid",))
    # the robust loop's hybrid (the tracked ECA) is a default row, except with a user's own detectors
    assert "hybrid_tracked" in EvalConfig().estimators
    assert "hybrid_tracked" not in EvalConfig(models_dir="my_models").estimators


@pytest.mark.parametrize("field, value", [("n_frames", float("nan")), ("n_frames", 2.5), ("n_frames", 1),
                                          ("n_frames", True), ("n_frames", "100"), ("n_frames", None),
                                          ("batch_size", float("nan")), ("warmup", float("inf"))])
def test_eval_config_refuses_a_count_that_is_no_whole_number(field, value):
    """NaN was a ValueError naming no option (cannot convert float NaN to integer), 2.5 ran 2 frames silently."""
    from sourceseek.errors import ConfigError

    with pytest.raises(ConfigError, match="must be an integer") as e:
        EvalConfig(**{field: value})
    assert e.value.field == field
    assert EvalConfig(n_frames=2.0).n_frames == 2


def test_backgrounds_whose_conditions_would_share_a_name_are_refused(tmp_path):
    # conditions are named by the background's stem: a/bg.png and b/bg.png (or one name listed twice) made one
    # condition "bg", the second overwrote the first's results and its cache file, and a resumed run gave the second
    # background the first one's cached frames, without a word
    from sourceseek.errors import ConfigError

    for bgs in ((str(tmp_path / "a" / "bg.png"), str(tmp_path / "b" / "bg.png")), ("grassland", "grassland"),
                ("ocean1", str(tmp_path / "ocean1.jpg"))):
        with pytest.raises(ConfigError, match="both name the test conditions") as e:
            EvalConfig(backgrounds=bgs)
        assert e.value.field == "backgrounds"
    assert EvalConfig(backgrounds=("grassland", str(tmp_path / "bg.png"))).backgrounds[1].endswith("bg.png")


def test_regime_strings():
    from sourceseek.perception.regimes import default_regimes, parse_regime, regime_model

    assert parse_regime("defocus@1").text == "defocus=0.5" and parse_regime("defocus@2").text == "defocus=1"
    assert parse_regime("motion_blur@2").text == "motion_blur=10ms"
    assert parse_regime("jpeg@1.5").text == "jpeg=55"  # between the mild (80) and harsh (30) quality
    assert parse_regime("defocus@2").name == "defocus@2" and parse_regime("occluded").text == "occlusion=3"
    assert regime_model("harsh").to_text() == regime_model("harsh").to_text() != "clean"
    assert regime_model("clean").is_identity and regime_model("occluded").occlusion_active
    assert parse_regime("jpeg=30,defocus=0.5").kind == "custom"
    regs = default_regimes()
    assert regs[0] == "clean" and regs[-1] == "occluded" and "mild" in regs and "harsh" in regs
    assert all(parse_regime(r) for r in regs) and len(regs) == len(set(regs))


def test_the_degraded_set_is_decided_by_the_camera_model_not_the_regimes_spelling():
    # a regime in camera-model text counted as degraded whatever it held: occlusion=3 (the occluded regime) and
    # jpeg=off (the clean camera) went into Table 1's degraded aggregate, while occluded and clean did not
    from sourceseek.perception.regimes import default_regimes, is_degraded

    assert not any(is_degraded(r) for r in ("clean", "occluded", "occlusion=3", "occlusion=5", "jpeg=off"))
    assert all(is_degraded(r) for r in ("harsh,occlusion=3", "jpeg=30,defocus=0.5", "mild", "defocus@1"))
    assert [r for r in default_regimes() if not is_degraded(r)] == ["clean", "occluded"]


def test_regimes_render_what_they_name():
    from sourceseek.perception.evaluate import render_condition

    clean, pos = render_condition("grassland", "clean", n_frames=3, scale=2, seed=1)
    again, _ = render_condition("grassland", "clean", n_frames=3, scale=2, seed=1)
    assert np.array_equal(clean, again)  # deterministic
    dark, pos2 = render_condition("grassland", "low_light@2", n_frames=3, scale=2, seed=1)
    assert np.array_equal(pos, pos2)  # same positions, only the camera differs
    assert dark.mean() < 0.6 * clean.mean()  # half the light
    blur, _ = render_condition("grassland", "defocus@2", n_frames=3, scale=2, seed=1)
    lap = lambda f: np.abs(np.diff(f.astype(float), 2, axis=2)).mean()  # noqa: E731
    assert lap(blur) < 0.8 * lap(clean)
    occl, _ = render_condition("grassland", "occluded", n_frames=3, scale=2, seed=1)
    assert not np.array_equal(occl, clean)


# Models under test: the shipped ones, or a folder named by SOURCESEEK_TEST_MODELS_DIR (development).
MODELS_DIR = os.environ.get("SOURCESEEK_TEST_MODELS_DIR") or None
needs_all = pytest.mark.skipif(
    not (all(detector_model_path(k, MODELS_DIR).is_file() for k in ("yolo", "rtdetr"))
         and (Path(MODELS_DIR) / "eca.onnx" if MODELS_DIR else default_eca_path()).is_file()),
    reason="shipped detectors/ECA not built yet")


@needs_all
@pytest.mark.slow
def test_small_evaluation_end_to_end(tmp_path, capsys):
    regimes = ("clean", "harsh", "occluded")
    cfg = EvalConfig(backgrounds=("grassland",), regimes=regimes, n_frames=6, batch_size=4, warmup=1,
                     models_dir=MODELS_DIR)
    logs: list[str] = []
    res = run_evaluation(cfg, out=tmp_path, log=logs.append)
    for f in ("table1.md", "table1.json", "per_frame.csv", "error_vs_position.png", "accuracy_vs_time.png"):
        assert (tmp_path / f).is_file(), f
    data = json.loads((tmp_path / "table1.json").read_text())
    assert set(data["conditions"]) == {"grassland", "grassland+harsh", "grassland+occluded"}
    aggs = data["aggregates"]
    assert {f"regime {r}" for r in regimes} <= set(aggs)
    assert "clean grassland" in aggs and any(k.startswith("degraded") for k in aggs)
    h = aggs["clean grassland"]["metrics"]["hybrid"]
    assert h["share"]["yolo"] + h["share"]["rtdetr"] == pytest.approx(1.0)
    assert 0.0 <= h["eca_accuracy"] <= 1.0
    assert h["ms_mean"] > 0 and h["ms_p95"] >= h["ms_mean"] * 0.5
    # the RMSE in the JSON is the one recomputed from the per-frame CSV
    rows = [r for r in csv.DictReader((tmp_path / "per_frame.csv").open()) if r["condition"] == "grassland"]
    errs = np.array([float(r["yolo_err_px"]) for r in rows if r["yolo_err_px"] != "miss"])
    assert aggs["clean grassland"]["metrics"]["yolo"]["rmse_px"] == pytest.approx(np.sqrt(np.mean(errs ** 2)),
                                                                                 rel=1e-3)
    md = (tmp_path / "table1.md").read_text()
    assert "Regimes side by side" in md and "harsh" in md and "RMSE px (x / y)" in md
    # the degraded target carries the paired bootstrap interval of the hybrid's RMSE minus the better single's
    tgt = res["targets"]["degraded: hybrid RMSE <= the better single model's"]
    ci = tgt["difference_ci"]
    assert ci["level"] == 0.95 and ci["n_boot"] == 2000
    assert ci["diff"] == pytest.approx(tgt["measured"] - tgt["best_single"], abs=1e-9, nan_ok=True)
    if np.isfinite(ci["diff"]):  # (6 harsh frames: a detector may find none)
        assert ci["lo"] <= ci["diff"] <= ci["hi"]
    assert "% CI" in md and "| model | RMSE 95 % CI | minus YOLOv10's | minus RT-DETR's |" in md
    assert res["throughput"]["hybrid"]["frames_per_s_batched"] > 0
    # the cascade ran, and its escalate-below sweep (recomputed from the single models' recorded results) gives,
    # at the cascade's own threshold, exactly the cascade's measured accuracy and routing
    deg = next(k for k in aggs if k.startswith("degraded"))
    c = aggs[deg]["metrics"]["cascade"]
    sw0 = next(r for r in aggs[deg]["cascade_sweep"] if r["escalate_below"] == 0.0)
    assert sw0["ran_rtdetr"] == pytest.approx(c["ran_rtdetr"]) and c["ran_rtdetr"] > 0
    assert sw0["rmse_px"] == pytest.approx(c["rmse_px"], abs=1e-4)
    assert sw0["miss_rate"] == pytest.approx(c["miss_rate"])
    assert "Cascade threshold sweep" in md and "cascade: degraded: ECA sends 5-60 %" in md
    # the fused row (a default estimator): both ran on every frame, and its estimate is within the two detectors'
    # where they agree, so its RMSE on the clean frames is at most the worse detector's
    fu = aggs["clean grassland"]["metrics"]["fused"]
    assert fu["ran_rtdetr"] == 1.0 and sum(fu["share"].values()) == pytest.approx(1.0)
    assert fu["share"]["fused"] > 0.5 and "fused (both, averaged)" in md
    assert fu["rmse_px"] <= max(aggs["clean grassland"]["metrics"][k]["rmse_px"] for k in ("yolo", "rtdetr")) + 1e-9
    if MODELS_DIR is None:  # the tracked ECA's hybrid (the robust loop's): its own row, routing and targets
        ht = aggs["clean grassland"]["metrics"]["hybrid_tracked"]
        assert ht["share"]["yolo"] + ht["share"]["rtdetr"] == pytest.approx(1.0)
        assert "hybrid (tracked ECA, the robust loop's)" in md and "tracked ECA: degraded: ECA sends 5-60 %" in md
    # a rerun resumes from the cached conditions
    logs.clear()
    run_evaluation(cfg, out=tmp_path, log=logs.append)
    assert sum("resumed" in line for line in logs) == 3
    # benchmarks/routing_what_if.py reads the recorded degraded conditions (here harsh only) and routes them
    import runpy
    import sys
    from pathlib import Path

    what_if = runpy.run_path(str(Path(__file__).parents[2] / "benchmarks" / "routing_what_if.py"))
    wruns, wtruth, reg, keys, seed = what_if["load_degraded"](tmp_path)
    assert len(wtruth) == 6 and set(reg) == {"harsh"} and set(keys) == {"grassland+harsh"} and seed == cfg.seed
    assert {"yolo", "rtdetr", "fused"} <= set(wruns) and wruns["yolo"]["pos"].shape == (6, 2)
    old_argv = sys.argv
    try:
        sys.argv = ["routing_what_if.py", str(tmp_path), "--yolo-ms-scale", "1,0.5"]
        what_if["main"]()
    finally:
        sys.argv = old_argv
    printed = capsys.readouterr().out
    assert "6 degraded frames" in printed and "| rtdetr | 0.5 |" in printed and "| fused | 1 |" in printed


def test_cascade_sweep_recomposes_from_recorded_runs():
    from sourceseek.perception.evaluate import cascade_sweep

    truth = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]])
    nan = [np.nan, np.nan]
    # YOLOv10: 1 px off at score 0.9, 0.5 px off at score 0.7, a miss; RT-DETR: 0.1 px off each, ms 2 vs 8
    runs = {"yolo": _run([[11.0, 10], [20, 20.5], nan], ["yolo"] * 3, [2, 2, 2]),
            "rtdetr": _run([[10.1, 10], [20, 20.1], [30, 30.1]], ["rtdetr"] * 3, [8, 8, 8])}
    runs["yolo"]["conf"] = np.array([0.9, 0.7, 0.0])
    rule = OracleRule(miss_equivalent_px=2.0, px_per_ms=0.01)
    sw = {r["escalate_below"]: r for r in cascade_sweep(runs, truth, rule, thresholds=(0.0, 0.8, 1.01))}
    # 0: the miss only -> errors 1, 0.5, 0.1; RT-DETR on 1 frame of 3
    assert sw[0.0]["ran_rtdetr"] == pytest.approx(1 / 3) and sw[0.0]["miss_rate"] == 0.0
    assert sw[0.0]["rmse_px"] == pytest.approx(np.sqrt((1 + 0.25 + 0.01) / 3))
    assert sw[0.0]["ms_estimated"] == pytest.approx(2 + 8 / 3)
    assert sw[0.0]["expected_cost_px"] == pytest.approx((1 + 0.5 + 0.1) / 3 + 0.01 * (2 + 8 / 3))
    # 0.8: frames 1 and 2 escalate -> errors 1, 0.1, 0.1
    assert sw[0.8]["ran_rtdetr"] == pytest.approx(2 / 3)
    assert sw[0.8]["rmse_px"] == pytest.approx(np.sqrt((1 + 0.01 + 0.01) / 3))
    # 1.01: RT-DETR everywhere
    assert sw[1.01]["ran_rtdetr"] == 1.0 and sw[1.01]["rmse_px"] == pytest.approx(0.1)
    assert sw[1.01]["ms_estimated"] == pytest.approx(10.0)
    # a YOLOv10 run recorded without scores gives no sweep
    del runs["yolo"]["conf"]
    assert cascade_sweep(runs, truth, rule) == []


def test_threshold_sweep_reselects_from_recorded_runs():
    from sourceseek.perception.evaluate import threshold_sweep

    truth = np.array([[10.0, 10.0], [20.0, 20.0]])
    runs = {"yolo": _run([[11.0, 10], [20, 20.1]], ["yolo"] * 2, [2, 2]),
            "rtdetr": _run([[10.1, 10], [20, 20.3]], ["rtdetr"] * 2, [8, 8]),
            "hybrid": _run([[10.1, 10], [20, 20.1]], ["rtdetr", "yolo"], [8, 2], prob=[0.9, 0.1])}
    runs["hybrid"]["ms_eca"] = np.array([0.5, 0.5])
    sweep = {r["threshold"]: r for r in threshold_sweep(runs, truth, thresholds=(0.0, 0.5, 1.01))}
    assert sweep[0.0]["share_rtdetr"] == 1.0 and sweep[0.0]["ms_estimated"] == pytest.approx(8.5)
    assert sweep[0.0]["rmse_px"] == pytest.approx(np.sqrt((0.01 + 0.09) / 2))
    # at 0.5 the ECA's picks: RT-DETR on frame 0 (0.1 px), YOLO on frame 1 (0.1 px)
    assert sweep[0.5]["rmse_px"] == pytest.approx(0.1) and sweep[0.5]["share_rtdetr"] == 0.5
    # random routing at the same share: sqrt(0.5 mse_yolo + 0.5 mse_rtdetr)
    mse_y, mse_r = (1.0 + 0.01) / 2, (0.01 + 0.09) / 2
    assert sweep[0.5]["random_routing_rmse_px"] == pytest.approx(np.sqrt(0.5 * mse_y + 0.5 * mse_r))
    assert sweep[1.01]["share_rtdetr"] == 0.0 and sweep[1.01]["gross_rate"] == 0.0
    assert sweep[1.01]["share_rtdetr"] == 0.0 and sweep[1.01]["rmse_px"] == pytest.approx(np.sqrt((1 + 0.01) / 2))
    assert sweep[0.5]["share_rtdetr"] == 0.5 and sweep[0.5]["ms_estimated"] == pytest.approx(0.5 + 5.0)
    assert sweep[0.5]["rmse_px"] == pytest.approx(0.1)


def test_routing_bound_routes_the_frames_that_pay_within_the_budget():
    from sourceseek.perception.evaluate import routing_bound

    n = 10
    truth = np.zeros((n, 2))
    # YOLOv10 (2 ms): 1 px off on frames 0-1, 0.1 px elsewhere, a miss on frame 9; RT-DETR (8 ms): 0.2 px
    # everywhere (worse than YOLOv10 on frames 2-8), a miss on frame 8
    yx = np.array([1.0, 1.0] + [0.1] * 7 + [np.nan])
    rx = np.array([0.2] * 8 + [np.nan, 0.2])
    runs = {"yolo": _run(np.c_[yx, np.zeros(n)], ["yolo"] * n, [2.0] * n),
            "rtdetr": _run(np.c_[rx, np.zeros(n)], ["rtdetr"] * n, [8.0] * n)}
    # the budget: 0.6 x 8 = 4.8 ms a frame on average -> (4.8 - 2) x 10 / 6 = 4.67 frames fit; 3 help
    b = routing_bound(runs, truth)
    assert b["budget_ms"] == pytest.approx(4.8)
    assert b["share_rtdetr"] == pytest.approx(0.3)  # the miss first, then frames 0 and 1; never a worse frame
    assert b["miss_rate"] == 0.0 and b["ms_estimated"] == pytest.approx(2 + 3 * 6 / 10)
    assert b["rmse_px"] == pytest.approx(np.sqrt((3 * 0.04 + 6 * 0.01 + 0.01) / 10))
    # a tighter budget routes the miss only; no budget routes every frame that helps (the same 3 here)
    t = routing_bound(runs, truth, budget_of_rtdetr=0.35)  # 2.8 ms: (2.8 - 2) x 10 / 6 = 1.3 frames fit
    assert t["share_rtdetr"] == pytest.approx(0.1) and t["miss_rate"] == 0.0
    assert t["rmse_px"] == pytest.approx(np.sqrt((2 * 1.0 + 6 * 0.01 + 0.04 + 0.01) / 10))
    assert b["frame_oracle_share_rtdetr"] == pytest.approx(0.3)
    assert routing_bound(runs, truth, budget_of_rtdetr=0.2)["share_rtdetr"] == 0.0  # nothing fits


def test_routing_bound_turns_a_yolo_gross_error_into_a_miss_where_rtdetr_misses():
    from sourceseek.perception.evaluate import routing_bound

    n = 10
    truth = np.zeros((n, 2))
    # YOLOv10: a 30 px gross error on frame 0 (RT-DETR misses it) and a 0.5 px error on frame 1 (RT-DETR misses
    # it too), 0.1 px elsewhere; RT-DETR: 0.1 px where it detects
    yx = np.array([30.0, 0.5] + [0.1] * 8)
    rx = np.array([np.nan, np.nan] + [0.1] * 8)
    runs = {"yolo": _run(np.c_[yx, np.zeros(n)], ["yolo"] * n, [2.0] * n),
            "rtdetr": _run(np.c_[rx, np.zeros(n)], ["rtdetr"] * n, [8.0] * n)}
    b = routing_bound(runs, truth)
    assert b["share_rtdetr"] == pytest.approx(0.1)  # the gross error only: the 0.5 px estimate is kept
    assert b["gross_rate"] == 0.0 and b["miss_rate"] == pytest.approx(0.1)
    assert b["rmse_px"] == pytest.approx(np.sqrt((0.25 + 8 * 0.01) / 9))


def _condition_runs(per_condition):
    """Runs and keys from {key: [(yolo err px or nan, rtdetr err px or nan), ...]}; YOLOv10 2 ms, RT-DETR 8 ms."""
    ey, er, keys = [], [], []
    for k, pairs in per_condition.items():
        for a, b in pairs:
            ey.append(a)
            er.append(b)
            keys.append(k)
    n = len(keys)
    z = np.zeros(n)
    runs = {"yolo": _run(np.c_[ey, z], ["yolo"] * n, [2.0] * n),
            "rtdetr": _run(np.c_[er, z], ["rtdetr"] * n, [8.0] * n)}
    return runs, np.zeros((n, 2)), keys


def test_condition_routing_bound_routes_whole_conditions_by_benefit_within_the_budget():
    from sourceseek.perception.evaluate import condition_routing_bound

    # A: RT-DETR far better; B: a little better; C: worse. 12 frames; the budget 0.6 x 8 = 4.8 ms a frame
    # -> (4.8 - 2) / 6 = 47 % of the frames fit: A (33 %), not A and B (67 %)
    runs, truth, keys = _condition_runs({"A": [(1.0, 0.1)] * 4, "B": [(0.3, 0.2)] * 4, "C": [(0.1, 0.2)] * 4})
    b = condition_routing_bound(runs, truth, keys)
    assert b["budget_ms"] == pytest.approx(4.8) and b["n_conditions"] == 3
    for ver in ("in_sample_", "cross_fit_"):  # every fold ranks the conditions alike here
        assert b[ver + "share_rtdetr"] == pytest.approx(1 / 3)
        assert b[ver + "rmse_px"] == pytest.approx(np.sqrt((4 * 0.01 + 4 * 0.09 + 4 * 0.01) / 12))
        assert b[ver + "ms_estimated"] == pytest.approx(2 + 6 / 3)
    # with no budget to speak of, B goes too; C (RT-DETR worse) never does
    w = condition_routing_bound(runs, truth, keys, budget_of_rtdetr=1.0)
    assert w["in_sample_share_rtdetr"] == pytest.approx(2 / 3)
    # nothing fits a budget below YOLOv10's own time
    assert condition_routing_bound(runs, truth, keys, budget_of_rtdetr=0.2)["cross_fit_share_rtdetr"] == 0.0


def test_condition_routing_bound_routes_to_an_alternative_run_within_rtdetrs_budget():
    from sourceseek.perception.evaluate import condition_routing_bound

    # the routed frames get the "fused" run (10 ms a frame: both detectors), the budget stays 0.6 x RT-DETR's 8 ms
    # = 4.8 ms: (4.8 - 2) / 8 = 35 % of the frames fit, so A (33 %) only, with fused's errors
    runs, truth, keys = _condition_runs({"A": [(1.0, 0.1)] * 4, "B": [(0.3, 0.2)] * 4, "C": [(0.1, 0.2)] * 4})
    fused_err = [0.05] * 4 + [0.1] * 4 + [0.3] * 4
    runs["fused"] = _run(np.c_[fused_err, np.zeros(12)], ["fused"] * 12, [10.0] * 12)
    b = condition_routing_bound(runs, truth, keys, alternative="fused")
    assert b["budget_ms"] == pytest.approx(4.8)
    for ver in ("in_sample_", "cross_fit_"):
        assert b[ver + "share_rtdetr"] == pytest.approx(1 / 3)
        assert b[ver + "rmse_px"] == pytest.approx(np.sqrt((4 * 0.05 ** 2 + 4 * 0.09 + 4 * 0.01) / 12))
        assert b[ver + "ms_estimated"] == pytest.approx(2 + 8 / 3)
    # the default alternative is RT-DETR itself
    assert condition_routing_bound(runs, truth, keys)["in_sample_rmse_px"] == pytest.approx(
        np.sqrt((4 * 0.01 + 4 * 0.09 + 4 * 0.01) / 12))
    with pytest.raises(ValueError, match="alternative 'cascade' has no recorded run.*Fix: use one of rtdetr, fused"):
        condition_routing_bound(runs, truth, keys, alternative="cascade")


def test_condition_routing_bound_cross_fitting_exposes_a_condition_picked_by_luck():
    from sourceseek.perception.evaluate import condition_routing_bound

    # D pays on its even frames (fold 0) and costs on its odd ones (fold 1): in-sample its mean benefit
    # (0.505 - 0.13 px^2) routes it; cross-fitted, fold 0 is judged by fold 1 (not routed) and fold 1 by fold 0
    # (routed, where RT-DETR is worse)
    runs, truth, keys = _condition_runs({"D": [(1.0, 0.1), (0.1, 0.5)] * 2, "E": [(0.1, 0.1)] * 4})
    b = condition_routing_bound(runs, truth, keys, budget_of_rtdetr=1.0)
    assert b["in_sample_share_rtdetr"] == pytest.approx(0.5)
    assert b["in_sample_rmse_px"] == pytest.approx(np.sqrt((2 * 0.01 + 2 * 0.25 + 4 * 0.01) / 8))
    assert b["cross_fit_share_rtdetr"] == pytest.approx(0.25)
    assert b["cross_fit_rmse_px"] == pytest.approx(np.sqrt((2 * 1.0 + 2 * 0.25 + 4 * 0.01) / 8))
    assert b["cross_fit_rmse_px"] > b["in_sample_rmse_px"]


def test_condition_routing_bound_misses_and_bad_input():
    from sourceseek.perception.evaluate import condition_routing_bound

    nan = float("nan")
    # F: YOLOv10 never detects, RT-DETR does (0.3 px); G: YOLOv10 5 px off (gross), RT-DETR never detects.
    # Routing G first would leave 4 misses of 8, more than either detector alone (2): not allowed. F first (its
    # misses become 0.3 px estimates), then G (its gross errors become misses: 2 misses, as either detector alone)
    runs, truth, keys = _condition_runs({"F": [(nan, 0.3)] * 2, "G": [(5.0, nan)] * 2, "H": [(0.1, 0.1)] * 4})
    b = condition_routing_bound(runs, truth, keys, budget_of_rtdetr=1.0)
    assert b["in_sample_share_rtdetr"] == pytest.approx(0.5)
    assert b["in_sample_gross_rate"] == 0.0 and b["in_sample_miss_rate"] == pytest.approx(0.25)
    assert b["in_sample_rmse_px"] == pytest.approx(np.sqrt((2 * 0.09 + 4 * 0.01) / 6))
    # a budget for one condition only (2 of 8 frames: 2 + 6 x 2 / 8 = 3.5 ms = 0.44 x 8): F, whose gain needs
    # no extra misses; G alone would double the misses
    o = condition_routing_bound(runs, truth, keys, budget_of_rtdetr=0.44)
    assert o["in_sample_share_rtdetr"] == pytest.approx(0.25) and o["in_sample_gross_rate"] == pytest.approx(2 / 8)
    with pytest.raises(ValueError, match="keys for 8 frames"):
        condition_routing_bound(runs, truth, keys[:-1])
    with pytest.raises(ValueError, match="folds must be >= 2"):
        condition_routing_bound(runs, truth, keys, folds=1)


def test_error_by_confidence_bins_both_detectors_by_yolo_score():
    from sourceseek.perception.evaluate import error_by_confidence

    rng = np.random.default_rng(0)
    n = 400
    truth = np.zeros((n, 2))
    conf = rng.uniform(0.5, 1.0, n)
    ey = 0.05 + 2.0 * (1.0 - conf)  # a score that predicts YOLOv10's error
    runs = {"yolo": _run(np.c_[ey, np.zeros(n)], ["yolo"] * n, [2.0] * n),
            "rtdetr": _run(np.c_[np.full(n, 0.1), np.zeros(n)], ["rtdetr"] * n, [8.0] * n)}
    runs["yolo"]["conf"] = conf
    rows = error_by_confidence(runs, truth)
    assert len(rows) == 10 and sum(r["n"] for r in rows) == n
    assert rows[0]["corr_score_error"] == pytest.approx(-1.0, abs=1e-9)
    assert rows[0]["yolo_rmse_px"] > rows[-1]["yolo_rmse_px"] + 0.5  # low scores: large errors
    assert all(r["rtdetr_rmse_px"] == pytest.approx(0.1) for r in rows)
    del runs["yolo"]["conf"]
    assert error_by_confidence(runs, truth) == []


def test_condition_cache_keys_model_files_by_content_not_folder_or_mtime(tmp_path):
    """evaluate's condition cache: the same model bytes in another folder (a worktree, a copied models folder) with
    another modification time have the same id, so they resume; one changed byte gives a new id, so they recompute."""
    import os

    from sourceseek.perception.evaluate import model_file_id

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    data = bytes(range(256)) * 64
    (a / "yolo.onnx").write_bytes(data)
    (b / "yolo.onnx").write_bytes(data)
    os.utime(b / "yolo.onnx", (1_000_000, 1_000_000))
    assert model_file_id(a / "yolo.onnx") == model_file_id(b / "yolo.onnx")
    assert model_file_id(a / "yolo.onnx").startswith(f"yolo.onnx:{len(data)}:")
    changed = bytearray(data)
    changed[100] ^= 1
    (b / "yolo.onnx").write_bytes(bytes(changed))
    assert model_file_id(a / "yolo.onnx") != model_file_id(b / "yolo.onnx")
    (b / "rtdetr.onnx").write_bytes(data)  # the same bytes under another name: another model
    assert model_file_id(a / "yolo.onnx") != model_file_id(b / "rtdetr.onnx")


def test_bootstrap_rmse_intervals_cover_the_true_rmse_and_pair_exactly():
    from sourceseek.perception.evaluate import bootstrap_rmse

    rng = np.random.default_rng(5)
    # coverage: 2-D Gaussian errors with sigma 0.1 px per axis have RMSE 0.1 * sqrt(2); 95 % intervals from 120
    # test sets of 150 frames (3 conditions) should hold it about 95 % of the time (binomial sd ~1.1 % over 400 sets;
    # a 90 % interval would hold it about 90 % of the time)
    true = 0.1 * np.sqrt(2)
    keys = np.repeat(["a", "b", "c"], 50)
    held = 0
    for _ in range(400):
        e = np.hypot(*rng.normal(0, 0.1, (2, 150)))
        lo, hi = bootstrap_rmse({"m": e}, keys, n_boot=400, seed=int(rng.integers(1 << 30)))["rmse"]["m"]
        held += lo <= true <= hi
    assert 0.915 <= held / 400 <= 0.985
    # pairing: errors exactly twice another run's, so RMSE_a - RMSE_b = RMSE_b in every resample
    e = np.hypot(*rng.normal(0, 0.1, (2, 150)))
    b = bootstrap_rmse({"a": 2 * e, "b": e}, keys, pairs=[("a", "b")], n_boot=300, seed=1)
    assert b["diff"]["a-b"]["lo"] == pytest.approx(b["rmse"]["b"][0])
    assert b["diff"]["a-b"]["hi"] == pytest.approx(b["rmse"]["b"][1])
    assert b["diff"]["a-b"]["diff"] == pytest.approx(np.sqrt(np.mean(e ** 2)))
    # resampling stays within each condition: a condition of 1 px errors and one of 0 px errors keep their
    # counts, so every resample has the same RMSE and the interval has no width
    flat = bootstrap_rmse({"m": np.r_[np.ones(20), np.zeros(20)]}, np.repeat(["x", "y"], 20), n_boot=200)
    assert flat["rmse"]["m"] == pytest.approx([np.sqrt(0.5)] * 2)
    # misses (NaN, inf) are left out of the RMSE, as in Table 1
    m = bootstrap_rmse({"m": np.r_[np.full(10, 0.2), np.full(5, np.nan), np.full(5, np.inf)]}, ["k"] * 20, n_boot=50)
    assert m["rmse"]["m"] == pytest.approx([0.2, 0.2])
    with pytest.raises(ValueError, match="one error per frame"):
        bootstrap_rmse({"m": np.zeros(3)}, ["k"] * 4)
    with pytest.raises(ValueError, match="pair .* names a run without errors"):
        bootstrap_rmse({"m": np.zeros(4)}, ["k"] * 4, pairs=[("m", "q")])
    with pytest.raises(ValueError, match="0 < level < 1"):
        bootstrap_rmse({"m": np.zeros(4)}, ["k"] * 4, level=95)
