"""The Table-1 evaluation: YOLOv10, RT-DETR and the hybrid, per background, with and without occlusions.

For each condition (background x occlusion on/off) ``n_frames`` frames are rendered by the world
camera at robot positions uniform over the free map (fresh seed, not the training seeds). Every
estimator runs on the same frames through :func:`load_estimator` (the code path of the closed loop),
one frame at a time (batch 1), after a short warm-up, the estimators taking turns in chunks of 25
frames.

Metrics (all errors Euclidean, in map px, against the rendered position):

* ``rmse_px`` — root mean square error over the frames **with an estimate**; ``miss_rate`` — the share
  of frames without one (no detection or off-map), reported next to it because a miss has no error;
* ``median_px``, ``p95_px``, ``max_px``, ``gross_rate`` (share of estimates off by more than 1 px);
* ``ms_mean``, ``ms_p95`` — wall-clock ms of ``estimate()`` (pre-processing, inference, post-processing
  and, for the hybrid, the ECA); ``ms_stage`` — the mean of each stage;
* hybrid: ``share`` of frames sent to each detector and ``eca_accuracy`` — agreement of the ECA's
  pick with the oracle label (the rule stored in the ECA file, computed from the YOLOv10 and RT-DETR
  errors on the same frames);
* ``oracle`` — the per-frame best of both detectors (a lower bound for any selector; its time would
  be the sum of both).

Aggregates: "clean grassland" and "mixed" (the four paper backgrounds, half the frames occluded: the
union of the occluded and clean conditions). Batched throughput (frames/s at ``batch_size``) is
measured on the mixed frames. Outputs in ``out``: ``table1.md``, ``table1.json``, ``per_frame.csv``,
``error_vs_position.png``; each condition is cached in ``out/conditions/`` so a rerun resumes.
"""

from __future__ import annotations

import csv
import io
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from sourceseek.config import EVAL_SEED
from sourceseek.errors import ConfigError
from sourceseek.io import atomic_save_npz, atomic_write_json, atomic_write_text, atomic_write_with, check_output_folder
from sourceseek.limits import check_threads
from sourceseek.perception.eca import (PAPER_BACKGROUNDS, OracleRule, default_occlusion, make_camera, oracle_labels,
                                       position_errors_px)

__all__ = ["EvalConfig", "run_evaluation", "PAPER_TABLE1", "TARGETS", "table1_markdown", "summarize",
           "threshold_sweep", "render_condition"]

PAPER_TABLE1 = {
    "yolo": {"rmse_px": 0.53, "ms_mean": 14.33},
    "rtdetr": {"rmse_px": 0.11, "ms_mean": 40.52},
    "hybrid": {"rmse_px": 0.28, "ms_mean": 23.45},
}
"""The paper's Table 1 (their hardware): position RMSE (px) and ms per frame."""

TARGETS = {
    "clean_grassland_hybrid_rmse_px": 0.15,
    "clean_grassland_hybrid_ms": 6.0,
    "mixed_hybrid_rmse_vs_best_single": 1.10,
    "mixed_hybrid_time_vs_yolo": 1.30,
}
"""The issue's targets on this 2-core CPU (batch 1, end to end)."""

ESTIMATOR_LABELS = {"yolo": "YOLOv10", "rtdetr": "RT-DETR", "hybrid": "hybrid (ECA)",
                    "hybrid_fallback": "hybrid + fallback on miss", "oracle": "oracle selector (reference)"}


@dataclass(frozen=True)
class EvalConfig:
    """What to evaluate.

    backgrounds: shipped names or image files (default: the paper's four).
    occlusion: "none" (clean only), "on" (occluded only) or "both" (each background clean and occluded).
    n_frames: frames per condition (robot positions uniform over the free map). seed: test-set seed.
    threads: onnxruntime threads per model. models_dir: detectors + ECA folder (default: shipped).
    estimators: which to time ("yolo", "rtdetr", "hybrid", "hybrid_fallback").
    batch_size: for the throughput measurement (0 skips it). warmup: untimed frames per estimator.
    degrade: the world's camera model for every frame (``sourceseek.world.parse_degrade`` text:
      "clean", "mild", "harsh", "motion_blur=5ms,jpeg=30", ...; stored canonically).
    """

    backgrounds: tuple[str, ...] = PAPER_BACKGROUNDS
    occlusion: str = "both"
    n_frames: int = 200
    seed: int = EVAL_SEED
    threads: int = 1
    models_dir: str | None = None
    estimators: tuple[str, ...] = ("yolo", "rtdetr", "hybrid", "hybrid_fallback")
    batch_size: int = 16
    warmup: int = 10
    degrade: str = "clean"

    def __post_init__(self):
        from sourceseek.world.camera_model import parse_degrade

        object.__setattr__(self, "degrade", parse_degrade(self.degrade).to_text())
        if self.occlusion not in ("none", "on", "both"):
            raise ValueError(f"occlusion: {self.occlusion!r} is not one of none/on/both. Fix: pass --occlusion both")
        if int(self.n_frames) < 2:
            raise ValueError(f"n_frames: need at least 2 frames per condition, got {self.n_frames}")
        if not self.backgrounds:
            raise ValueError("backgrounds: empty. Fix: pass at least one --background NAME|FILE")
        bad = [e for e in self.estimators if e not in ESTIMATOR_LABELS or e == "oracle"]
        if bad or "yolo" not in self.estimators or "rtdetr" not in self.estimators:
            raise ValueError(f"estimators: {list(self.estimators)} must include yolo and rtdetr and only "
                             f"yolo/rtdetr/hybrid/hybrid_fallback")
        object.__setattr__(self, "backgrounds", tuple(str(b) for b in self.backgrounds))
        object.__setattr__(self, "estimators", tuple(self.estimators))
        object.__setattr__(self, "n_frames", int(self.n_frames))
        if isinstance(self.batch_size, bool) or int(self.batch_size) != self.batch_size or self.batch_size < 0:
            raise ConfigError("batch_size", f"must be an integer >= 0, got {self.batch_size!r}",
                              "use e.g. 16, or 0 to skip the throughput measurement")
        if isinstance(self.warmup, bool) or int(self.warmup) != self.warmup or self.warmup < 0:
            raise ConfigError("warmup", f"must be an integer >= 0, got {self.warmup!r}", "use e.g. 10")
        check_threads("threads", self.threads)

    def conditions(self) -> list[tuple[str, bool]]:
        occ = {"none": [False], "on": [True], "both": [False, True]}[self.occlusion]
        return [(bg, o) for bg in self.backgrounds for o in occ]


def _condition_name(bg: str, occluded: bool) -> str:
    stem = Path(bg).stem if ("/" in bg or "." in bg) else bg
    return f"{stem}{'+occl' if occluded else ''}"


def render_condition(bg: str, occluded: bool, *, n_frames: int, scale: int, seed: int,
                     scenario=None, degrade: str = "clean") -> tuple[np.ndarray, np.ndarray]:
    """(frames (N, H, W, 3) uint8, positions (N, 2) map px) for one test condition: positions
    uniform over the free map (``world.free_map_positions``), the camera model ``degrade`` (text,
    default none), occlusion bubbles if asked."""
    from sourceseek.world.camera_model import parse_degrade
    from sourceseek.world.sampling import free_map_positions
    from sourceseek.world.scenario import paper_scenario

    scen = scenario or paper_scenario()
    rng = np.random.default_rng(seed)
    model = parse_degrade(degrade)
    occlusion = default_occlusion() if occluded else None
    if occlusion is not None and model.occlusion_active:
        occlusion = None  # the camera model's bubbles
    cam = make_camera(scen, background=bg, scale=scale, noise=None, occlusion=occlusion, seed=seed,
                      degrade=model)
    pos = free_map_positions(scen, int(n_frames), rng)
    # spread the frame indices so that the occlusion bubbles differ from frame to frame
    frame_idx = rng.integers(0, 100_000, n_frames)
    frames = np.stack([cam.render(p, frame_index=int(k)) for p, k in zip(pos, frame_idx)])
    return frames, pos


def _run_estimators(ests: Mapping[str, Any], frames: np.ndarray, warmup: int, chunk: int = 25
                    ) -> dict[str, dict[str, np.ndarray]]:
    """Run every estimator on every frame, one frame per call. The estimators take turns in chunks of
    ``chunk`` frames so that a change in machine load during the run hits them alike."""
    n = len(frames)
    out = {}
    for k, est in ests.items():
        for f in frames[: min(warmup, n)]:
            est.estimate(f)
        out[k] = {"pos": np.full((n, 2), np.nan), "model": np.empty(n, dtype=object), "prob": np.full(n, np.nan),
                  **{f"ms_{s}": np.zeros(n) for s in ("eca", "pre", "infer", "post", "total")}}
    for c0 in range(0, n, chunk):
        for k, est in ests.items():
            rec = out[k]
            for i in range(c0, min(n, c0 + chunk)):
                r = est.estimate(frames[i])
                if r.position_px is not None:
                    rec["pos"][i] = r.position_px
                rec["model"][i] = r.model
                if r.eca_prob_rtdetr is not None:
                    rec["prob"][i] = r.eca_prob_rtdetr
                for s in ("eca", "pre", "infer", "post", "total"):
                    rec[f"ms_{s}"][i] = r.timings_ms.get(s, 0.0)
    for rec in out.values():
        rec["model"] = rec["model"].astype(str)
    return out


def _err_stats(err: np.ndarray) -> dict[str, float]:
    ok = np.isfinite(err)
    e = err[ok]
    if len(e) == 0:
        return {"n": int(len(err)), "n_estimates": 0, "miss_rate": 1.0, "rmse_px": float("nan"),
                "median_px": float("nan"), "p95_px": float("nan"), "max_px": float("nan"), "gross_rate": float("nan")}
    return {"n": int(len(err)), "n_estimates": int(ok.sum()), "miss_rate": float(1 - ok.mean()),
            "rmse_px": float(np.sqrt(np.mean(e ** 2))), "median_px": float(np.median(e)),
            "p95_px": float(np.percentile(e, 95)), "max_px": float(np.max(e)), "gross_rate": float(np.mean(e > 1.0))}


def summarize(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray, rule: OracleRule,
              ) -> dict[str, Any]:
    """Metrics of each estimator's per-frame results on frames with true positions ``truth`` (N, 2)."""
    errs = {k: position_errors_px(v["pos"], truth) for k, v in runs.items()}
    labels = oracle_labels(errs["yolo"], errs["rtdetr"], rule)
    out: dict[str, Any] = {}
    for k, v in runs.items():
        m = _err_stats(errs[k])
        tot = v["ms_total"]
        m.update({"ms_mean": float(np.mean(tot)), "ms_p95": float(np.percentile(tot, 95)),
                  "ms_stage": {s: float(np.mean(v[f"ms_{s}"])) for s in ("eca", "pre", "infer", "post")}})
        if k.startswith("hybrid"):
            m["share"] = {d: float(np.mean(v["model"] == d)) for d in ("yolo", "rtdetr")}
            pick = (v["prob"] >= runs_threshold(v)).astype(int)
            m["eca_share_rtdetr"] = float(pick.mean())
            m["eca_accuracy"] = float(np.mean(pick == labels))
            m["always_yolo_accuracy"] = float(np.mean(labels == 0))
            m["oracle_share_rtdetr"] = float(labels.mean())
        out[k] = m
    best = np.where(labels == 1, errs["rtdetr"], errs["yolo"])
    o = _err_stats(best)
    o["ms_mean"] = float(np.mean(runs["yolo"]["ms_total"]) + np.mean(runs["rtdetr"]["ms_total"]))
    o["share"] = {"yolo": float(1 - labels.mean()), "rtdetr": float(labels.mean())}
    out["oracle"] = o
    return out


def threshold_sweep(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray,
                    thresholds: Sequence[float] = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9,
                                                   0.95, 0.98, 1.01)) -> list[dict[str, float]]:
    """What the hybrid would give at other ECA thresholds, from the recorded ECA outputs and the single
    models' results on the same frames: RMSE (px, over estimates), miss rate, RT-DETR share and an
    *estimated* ms/frame = mean ECA time + the picked model's measured time on that frame."""
    if "hybrid" not in runs:
        return []
    p = runs["hybrid"]["prob"]
    ey = position_errors_px(runs["yolo"]["pos"], truth)
    er = position_errors_px(runs["rtdetr"]["pos"], truth)
    t_eca = float(np.mean(runs["hybrid"]["ms_eca"]))
    out = []
    for thr in thresholds:
        pick = p >= thr
        e = np.where(pick, er, ey)
        st = _err_stats(e)
        ms = t_eca + float(np.mean(np.where(pick, runs["rtdetr"]["ms_total"], runs["yolo"]["ms_total"])))
        out.append({"threshold": float(thr), "rmse_px": st["rmse_px"], "miss_rate": st["miss_rate"],
                    "share_rtdetr": float(pick.mean()), "ms_estimated": ms})
    return out


def runs_threshold(run: Mapping[str, np.ndarray]) -> float:
    thr = run.get("threshold")
    return 0.5 if thr is None else float(np.asarray(thr).reshape(-1)[0])


def _throughput(est, frames: np.ndarray, batch_size: int) -> float:
    """Frames per second of ``estimate_batch`` at ``batch_size`` (after one warm-up batch)."""
    n = (len(frames) // batch_size) * batch_size
    if n == 0:
        return float("nan")
    est.estimate_batch(frames[:batch_size])
    t0 = time.perf_counter()
    for b in range(0, n, batch_size):
        est.estimate_batch(frames[b:b + batch_size])
    return n / (time.perf_counter() - t0)


def _throughput_single(est, frames: np.ndarray) -> float:
    t0 = time.perf_counter()
    for f in frames:
        est.estimate(f)
    return len(frames) / (time.perf_counter() - t0)


def run_evaluation(config: EvalConfig = EvalConfig(), *, out: str | Path, resume: bool = True,
                   log: Callable[[str], None] = print, force: bool = False) -> dict[str, Any]:
    """Run the evaluation and write ``table1.md``, ``table1.json``, ``per_frame.csv`` and
    ``error_vs_position.png`` to ``out``. Returns the JSON-able results dict."""
    from sourceseek.perception.hybrid import load_estimator

    from sourceseek.io import output_folder

    t_start = time.perf_counter()
    out = Path(out)
    check_output_folder(out, create=False)
    _check_backgrounds(config.backgrounds)  # every background, before the first is evaluated
    with output_folder(out, command="evaluate", outputs=EVAL_OUTPUTS, resumable=True, fresh=EVAL_OUTPUTS[1:],
                       force=force, marker="table1.md"):
        (out / "conditions").mkdir(parents=True, exist_ok=True)
        return _run_evaluation(config, out, resume, log, t_start)


EVAL_OUTPUTS = ("conditions", "table1.json", "table1.md", "per_frame.csv", "error_vs_position.png")
"""What :func:`run_evaluation` writes (``conditions/`` is the resumable cache; ``table1.md`` goes last)."""


def _check_backgrounds(backgrounds) -> None:
    from sourceseek.world.background import load_background

    for bg in backgrounds:
        load_background(bg, 200, 120)  # resolves the name or file and decodes it within the pixel budget


def _run_evaluation(config: EvalConfig, out: Path, resume: bool, log, t_start: float) -> dict[str, Any]:
    from sourceseek.perception.hybrid import load_estimator

    ests = {}
    for name in config.estimators:
        kind = "hybrid" if name.startswith("hybrid") else name
        ests[name] = load_estimator(kind, models_dir=config.models_dir, threads=config.threads,
                                    fallback_on_miss=(name == "hybrid_fallback"))
    scale = ests["yolo"].render_scale
    rule = OracleRule()
    eca_info: dict[str, Any] = {}
    if "hybrid" in ests:
        eca = ests["hybrid"].eca
        eca_info = {"path": str(eca.path), "threshold": ests["hybrid"].threshold, **{
            k: v for k, v in eca.info.items() if k in ("oracle_rule", "val_accuracy_vs_oracle", "rule")}}
        if "rule" in eca.info:
            rule = OracleRule(**eca.info["rule"])
    cfg_json = {**asdict(config), "backgrounds": list(config.backgrounds), "estimators": list(config.estimators),
                "model_files": _model_ids(ests)}

    cond_results: dict[str, Any] = {}
    per_cond_runs: dict[str, dict] = {}
    for ci, (bg, occluded) in enumerate(config.conditions()):
        name = _condition_name(bg, occluded)
        cache = out / "conditions" / f"{name}.npz"
        runs = None
        if resume and cache.is_file():
            z = np.load(cache, allow_pickle=False)
            if str(z["config"]) == json.dumps(cfg_json, sort_keys=True):
                truth = z["truth"]
                runs = {k: {f.split("/", 1)[1]: z[f] for f in z.files if f.startswith(k + "/")}
                        for k in config.estimators}
                log(f"[{name}] resumed from {cache}")
        if runs is None:
            t0 = time.perf_counter()
            frames, truth = render_condition(bg, occluded, n_frames=config.n_frames, scale=scale,
                                             seed=config.seed + 1000 * ci, degrade=config.degrade)
            t_render = time.perf_counter() - t0
            runs = _run_estimators(ests, frames, config.warmup)
            for k, est in ests.items():
                if k.startswith("hybrid"):
                    runs[k]["threshold"] = np.array([est.threshold])
            flat = {f"{k}/{f}": v for k, r in runs.items() for f, v in r.items()}
            atomic_save_npz(cache, truth=truth, config=np.array(json.dumps(cfg_json, sort_keys=True)), **flat)
            log(f"[{name}] {config.n_frames} frames (render {t_render:.1f} s, run "
                f"{time.perf_counter() - t0 - t_render:.1f} s)")
        per_cond_runs[name] = {"runs": runs, "truth": truth, "background": bg, "occluded": occluded}
        cond_results[name] = {"background": bg, "occluded": occluded, "metrics": summarize(runs, truth, rule)}
        _log_condition(log, name, cond_results[name]["metrics"])

    def merged(names: Sequence[str]) -> dict[str, Any] | None:
        names = [n for n in names if n in per_cond_runs]
        if not names:
            return None
        truth = np.concatenate([per_cond_runs[n]["truth"] for n in names])
        runs = {k: {f: np.concatenate([per_cond_runs[n]["runs"][k][f] for n in names])
                    for f in per_cond_runs[names[0]]["runs"][k] if f != "threshold"}
                for k in config.estimators}
        for k in runs:
            if "threshold" in per_cond_runs[names[0]]["runs"][k]:
                runs[k]["threshold"] = per_cond_runs[names[0]]["runs"][k]["threshold"]
        return {"conditions": names, "metrics": summarize(runs, truth, rule),
                "threshold_sweep": threshold_sweep(runs, truth), "_runs": runs, "_truth": truth}

    aggregates: dict[str, Any] = {}
    grass = [n for n in per_cond_runs if per_cond_runs[n]["background"] == "grassland"
             and not per_cond_runs[n]["occluded"]]
    if grass:
        aggregates["clean grassland"] = merged(grass)
    paper_conds = [n for n in per_cond_runs if per_cond_runs[n]["background"] in PAPER_BACKGROUNDS]
    if config.occlusion == "both" and set(PAPER_BACKGROUNDS) <= set(config.backgrounds):
        aggregates["mixed (4 paper backgrounds, half occluded)"] = merged(paper_conds)
    clean = [n for n in per_cond_runs if not per_cond_runs[n]["occluded"]]
    occl = [n for n in per_cond_runs if per_cond_runs[n]["occluded"]]
    if clean:
        aggregates["all clean"] = merged(clean)
    if occl:
        aggregates["all occluded"] = merged(occl)
    aggregates["all frames"] = merged(list(per_cond_runs))

    # batched throughput on the mixed (or all) frames
    throughput: dict[str, Any] = {}
    if config.batch_size and config.batch_size > 1:
        frames_tp, _ = _mixed_frames(config, scale, n=4 * config.batch_size)
        for k, est in ests.items():
            throughput[k] = {"batch": config.batch_size,
                             "frames_per_s_batched": _throughput(est, frames_tp, config.batch_size),
                             "frames_per_s_batch1": _throughput_single(est, frames_tp)}

    targets = _check_targets(aggregates)
    results = {
        "config": cfg_json, "eca": eca_info, "oracle_rule": rule.describe(), "paper_table1": PAPER_TABLE1,
        "targets": targets, "error_definition": "Euclidean distance (map px) between the estimate and the rendered "
        "robot position; RMSE over frames with an estimate, misses reported as miss_rate",
        "timing_definition": "wall-clock ms of one estimate() call at batch 1 (ECA + pre + infer + post), "
        f"onnxruntime intra-op threads = {config.threads}, after {config.warmup} warm-up frames",
        "aggregates": {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in aggregates.items()
                       if v is not None},
        "conditions": cond_results, "throughput": throughput, "wall_s": time.perf_counter() - t_start,
        "machine": _machine(),
    }
    atomic_write_json(out / "table1.json", results)
    _write_per_frame(out / "per_frame.csv", per_cond_runs, config.estimators)
    full = aggregates["all frames"]
    _plot_error_vs_position(out / "error_vs_position.png", full["_runs"], full["_truth"], config.estimators)
    atomic_write_text(out / "table1.md", table1_markdown(results))  # last: the completeness marker
    log(f"wrote {out / 'table1.md'} ({time.perf_counter() - t_start:.0f} s)")
    return results


def _mixed_frames(config: EvalConfig, scale: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    frames, pos = [], []
    conds = config.conditions()
    per = max(1, n // len(conds))
    for ci, (bg, o) in enumerate(conds):
        f, p = render_condition(bg, o, n_frames=per, scale=scale, seed=config.seed + 77 + ci, degrade=config.degrade)
        frames.append(f)
        pos.append(p)
    return np.concatenate(frames), np.concatenate(pos)


def _model_ids(ests) -> dict[str, str]:
    ids = {}
    for k, est in ests.items():
        if hasattr(est, "detector"):
            p = Path(est.detector.model_path)
            ids[k] = f"{p}:{p.stat().st_size}:{int(p.stat().st_mtime)}"
        elif hasattr(est, "eca"):
            p = Path(est.eca.path)
            ids[k] = f"{p}:{p.stat().st_size}:{int(p.stat().st_mtime)}"
    return ids


def _machine() -> str:
    import os
    import platform

    return f"{platform.machine()} {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}"


def _log_condition(log, name: str, metrics: Mapping[str, Any]) -> None:
    parts = []
    for k, m in metrics.items():
        if k == "oracle":
            continue
        parts.append(f"{k} {m['rmse_px']:.3f}px/{m['ms_mean']:.2f}ms miss {m['miss_rate']:.2f}")
    log(f"  {name}: " + "; ".join(parts))


def _check_targets(aggregates: Mapping[str, Any]) -> dict[str, Any]:
    t: dict[str, Any] = {}
    g = aggregates.get("clean grassland")
    if g is not None and "hybrid" in g["metrics"]:
        h = g["metrics"]["hybrid"]
        t["clean grassland: hybrid RMSE <= 0.15 px"] = {"measured": h["rmse_px"],
                                                        "pass": bool(h["rmse_px"] <= 0.15)}
        t["clean grassland: hybrid <= 6 ms/frame (ECA incl.)"] = {"measured": h["ms_mean"],
                                                                   "pass": bool(h["ms_mean"] <= 6.0)}
    mx = aggregates.get("mixed (4 paper backgrounds, half occluded)")
    if mx is not None and "hybrid" in mx["metrics"]:
        m = mx["metrics"]
        best = min(m["yolo"]["rmse_px"], m["rtdetr"]["rmse_px"])
        ratio = m["hybrid"]["rmse_px"] / best
        t["mixed: hybrid RMSE within 10% of the better single model"] = {
            "measured": ratio, "hybrid_rmse_px": m["hybrid"]["rmse_px"], "best_single_rmse_px": best,
            "pass": bool(ratio <= 1.10)}
        tr = m["hybrid"]["ms_mean"] / m["yolo"]["ms_mean"]
        t["mixed: hybrid time <= 1.3x YOLOv10"] = {"measured": tr, "hybrid_ms": m["hybrid"]["ms_mean"],
                                                   "yolo_ms": m["yolo"]["ms_mean"], "pass": bool(tr <= 1.30)}
        if "hybrid_fallback" in m:
            fb = m["hybrid_fallback"]
            t["mixed (fallback variant): RMSE ratio / time ratio"] = {
                "measured": [fb["rmse_px"] / best, fb["ms_mean"] / m["yolo"]["ms_mean"]],
                "pass": bool(fb["rmse_px"] / best <= 1.10 and fb["ms_mean"] / m["yolo"]["ms_mean"] <= 1.30)}
    return t


def _fmt(v, nd=3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{v:.{nd}f}"


def _table(metrics: Mapping[str, Any], estimators: Sequence[str]) -> list[str]:
    rows = ["| model | RMSE px | miss rate | median px | p95 px | >1 px | mean ms | p95 ms | "
            "ECA / pre / infer / post ms | share YOLO / RT-DETR | ECA acc. vs oracle |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in list(estimators) + ["oracle"]:
        if k not in metrics:
            continue
        m = metrics[k]
        st = m.get("ms_stage")
        stage = " / ".join(_fmt(st[s], 2) for s in ("eca", "pre", "infer", "post")) if st else "—"
        share = (f"{m['share']['yolo']:.2f} / {m['share']['rtdetr']:.2f}" if "share" in m else
                 ("1.00 / 0.00" if k == "yolo" else "0.00 / 1.00"))
        acc = (f"{_fmt(m['eca_accuracy'])} (always-YOLO {_fmt(m['always_yolo_accuracy'])})"
               if "eca_accuracy" in m else "—")
        ms_p95 = _fmt(m.get("ms_p95"), 2) if "ms_p95" in m else "—"
        ms_mean = _fmt(m["ms_mean"], 2) + (" (sum)" if k == "oracle" else "")
        rows.append(f"| {ESTIMATOR_LABELS[k]} | {_fmt(m['rmse_px'])} | {_fmt(m['miss_rate'])} | "
                    f"{_fmt(m['median_px'])} | {_fmt(m['p95_px'])} | {_fmt(m['gross_rate'])} | {ms_mean} | "
                    f"{ms_p95} | {stage} | {share} | {acc} |")
    return rows


def table1_markdown(results: Mapping[str, Any]) -> str:
    """The Table-1 layout (Markdown) from :func:`run_evaluation`'s results."""
    cfg = results["config"]
    est = cfg["estimators"]
    L = ["# Table 1: perception accuracy and time", "",
         f"- error: {results['error_definition']}",
         f"- time: {results['timing_definition']}",
         f"- frames: {cfg['n_frames']} per condition, robot uniform over the free map (sprite inside the map, clear "
         f"of the obstacle), seed {cfg['seed']}; camera model (--degrade): {cfg.get('degrade', 'clean')}; occlusions: the world's default OcclusionSpec "
         f"(translucent bubbles, test time only)",
         f"- oracle label: {results['oracle_rule']}",
         f"- machine: {results['machine']}", ""]
    if results.get("eca"):
        L += [f"- ECA: {results['eca'].get('path')} (threshold {results['eca'].get('threshold')})", ""]
    L += ["## Paper (their hardware)", "", "| model | RMSE px | ms/frame |", "|---|---|---|"]
    for k, v in results["paper_table1"].items():
        L.append(f"| {ESTIMATOR_LABELS[k]} | {v['rmse_px']} | {v['ms_mean']} |")
    L += [""]
    for name, agg in results["aggregates"].items():
        L += [f"## {name}", ""] + _table(agg["metrics"], est) + [""]
    sweep_on = next((n for n in ("mixed (4 paper backgrounds, half occluded)", "all frames")
                     if results["aggregates"].get(n, {}).get("threshold_sweep")), None)
    if sweep_on:
        L += [f"## ECA threshold sweep ({sweep_on})", "",
              "Re-selection from the recorded ECA outputs and the single models' results on the same frames; "
              "ms is estimated (mean ECA time + the picked model's measured time), not timed end to end.", "",
              "| threshold on p_rtdetr | RMSE px | miss rate | share RT-DETR | ms (est.) |", "|---|---|---|---|---|"]
        for r in results["aggregates"][sweep_on]["threshold_sweep"]:
            L.append(f"| {r['threshold']:.2f} | {_fmt(r['rmse_px'])} | {_fmt(r['miss_rate'])} | "
                     f"{r['share_rtdetr']:.2f} | {r['ms_estimated']:.2f} |")
        L += [""]
    if results.get("targets"):
        L += ["## Targets", "", "| target | measured | pass |", "|---|---|---|"]
        for k, v in results["targets"].items():
            meas = v["measured"]
            meas_s = ", ".join(_fmt(x) for x in meas) if isinstance(meas, list) else _fmt(meas)
            L.append(f"| {k} | {meas_s} | {'yes' if v['pass'] else '**no**'} |")
        L += [""]
    if results.get("throughput"):
        L += ["## Throughput (frames/s, mixed frames)", "", "| model | batch 1 | batched |", "|---|---|---|"]
        for k, v in results["throughput"].items():
            L.append(f"| {ESTIMATOR_LABELS[k]} | {v['frames_per_s_batch1']:.0f} | "
                     f"{v['frames_per_s_batched']:.0f} (batch {v['batch']}) |")
        L += [""]
    L += ["## Per condition", ""]
    for name, c in results["conditions"].items():
        L += [f"### {name}", ""] + _table(c["metrics"], est) + [""]
    return "\n".join(L)


def _write_per_frame(path: Path, per_cond_runs: Mapping[str, Any], estimators: Sequence[str]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["condition", "frame", "x_px", "y_px"] + [f"{k}_{f}" for k in estimators
                                                          for f in ("x_px", "y_px", "err_px", "model", "ms")])
    for name, c in per_cond_runs.items():
        truth = c["truth"]
        errs = {k: position_errors_px(c["runs"][k]["pos"], truth) for k in estimators}
        for i in range(len(truth)):
            row = [name, i, f"{truth[i, 0]:.4f}", f"{truth[i, 1]:.4f}"]
            for k in estimators:
                r = c["runs"][k]
                row += [f"{r['pos'][i, 0]:.4f}", f"{r['pos'][i, 1]:.4f}",
                        f"{errs[k][i]:.4f}" if np.isfinite(errs[k][i]) else "miss", r["model"][i],
                        f"{r['ms_total'][i]:.3f}"]
            w.writerow(row)
    atomic_write_text(path, buf.getvalue())


def _plot_error_vs_position(path: Path, runs: Mapping[str, Any], truth: np.ndarray, estimators: Sequence[str]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    ks = [k for k in estimators if k in runs]
    fig, axes = plt.subplots(len(ks), 1, figsize=(7, 2.6 * len(ks)), sharex=True, constrained_layout=True)
    axes = np.atleast_1d(axes)
    norm = LogNorm(vmin=0.02, vmax=5.0)
    sc = None
    for ax, k in zip(axes, ks):
        err = position_errors_px(runs[k]["pos"], truth)
        ok = np.isfinite(err)
        sc = ax.scatter(truth[ok, 0], truth[ok, 1], c=np.clip(err[ok], 0.02, 5.0), s=6, cmap="viridis", norm=norm)
        ax.scatter(truth[~ok, 0], truth[~ok, 1], marker="x", c="red", s=14, label=f"miss ({(~ok).sum()})")
        rmse = np.sqrt(np.mean(err[ok] ** 2)) if ok.any() else float("nan")
        ax.set_title(f"{ESTIMATOR_LABELS[k]}: RMSE {rmse:.3f} px over {ok.sum()} estimates", fontsize=9)
        ax.set_xlim(0, 100)
        ax.set_ylim(60, 0)
        ax.set_aspect("equal")
        ax.set_ylabel("y (px)")
        if (~ok).any():
            ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("x (px)")
    if sc is not None:
        fig.colorbar(sc, ax=list(axes), label="position error (px, log)")

    def write(p: Path):
        fig.savefig(p, dpi=110, format="png")

    atomic_write_with(path, write)
    plt.close(fig)
