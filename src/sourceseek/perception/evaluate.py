"""Table 1: YOLOv10, RT-DETR and the hybrid, per background, in the clean, degraded and occluded regimes.

For each condition (background x regime; regimes of :mod:`sourceseek.perception.regimes`:
``clean``, each camera degradation ``NAME@LEVEL`` and ``occluded``) ``n_frames`` frames are
rendered by the world camera at robot positions uniform over the free map (fresh seed, not the
training seeds). Every estimator runs on the same frames through :func:`load_estimator` (the code
path of the closed loop), one frame at a time (batch 1), after a short warm-up, the estimators
taking turns in chunks of 25 frames.

Metrics (errors in map px against the rendered position):

* ``rmse_px`` — Euclidean RMSE over the frames **with an estimate**, and beside it ``rmse_x_px`` and
  ``rmse_y_px`` (per axis; the paper does not say which it reports); ``miss_rate`` — the share of
  frames without an estimate (no detection or off-map), reported next to it because a miss has no error;
* ``median_px``, ``p95_px``, ``max_px``; ``gross_rate`` — share of the estimates off by more than
  2 px; ``fail_rate`` — share of all frames that are a miss or a gross error;
* ``ms_mean``, ``ms_p95`` — wall-clock ms of ``estimate()`` (pre-processing, inference, post-processing
  and, for the hybrid, the ECA); ``ms_stage`` — the mean of each stage;
* hybrid: ``share`` of frames sent to each detector; the ECA's ``precision``/``recall`` for the
  frames where RT-DETR is better (the benefit-against-cost label stored in the ECA file, computed from
  the YOLOv10 and RT-DETR errors on the same frames) and its agreement with that label;
* ``oracle`` — the per-frame label-selected detector (a reference; its time would be the sum of both).

Aggregates: one per regime (over the backgrounds), "clean grassland", "degraded (all degradations
and levels)" and "all frames". A threshold sweep (the hybrid's accuracy/time curve, re-selected from
the recorded ECA outputs) and the random-routing curve are computed for the degraded and clean sets.
Tracked block (``tracked_score``; beside the prior-free table, which it leaves as it is): the closed loop's
in-gate rule (``LoopConfig.gate_score``: a fraction of each detector's calibrated score threshold) applied to each estimator's per-frame result with a prior drawn around
the truth, ``prior = truth + N(0, tracked_prior_px^2)`` per axis (one draw per frame, the same for every
estimator, a fixed seed per condition), radius :data:`TRACKED_GATE_PX` (the robust loop's gate,
``LoopConfig().gate_px``): the frame's estimate if it lies within the radius of the prior, else
:func:`~sourceseek.perception.estimators.in_gate_estimate` (the best box scoring at least ``tracked_score`` x
the detector's calibrated threshold, or ``tracked_score`` itself with ``tracked_relative=False``, within the radius, RT-DETR's first, re-decoded from the kept output), else none. Reported per regime and
summary set: detection rate, miss rate, RMSE, > 2 px rate, the share of the estimates that came from the
in-gate path (and of those, RT-DETR's boxes) and ms (``estimate()`` + the in-gate decode). It is what the
prior-free figures cannot show: which detector finds the robot *near where the loop expects it* when no box
clears the calibrated threshold. A static gate (the loop's gate reset is not modelled).

Outputs in ``out``: ``table1.md``, ``table1.json``, ``per_frame.csv``, ``error_vs_position.png``,
``accuracy_vs_time.png``; each condition is cached in ``out/conditions/`` so a rerun resumes.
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

from sourceseek.config import EVAL_SEED, PAPER_BACKGROUNDS, is_whole_number
from sourceseek.errors import ConfigError
from sourceseek.io import (atomic_save_figure, atomic_save_npz, atomic_write_json, atomic_write_text,
                           check_output_folder, md_cell, new_figure)
from sourceseek.limits import check_threads
from sourceseek.perception.eca_training import (TRACKED_GATE_PX, TRACKED_IN_GATE, TRACKED_NONE, TRACKED_NORMAL,
                                                OracleRule, make_camera, oracle_labels, position_errors_px,
                                                tracked_estimate, tracked_priors)
from sourceseek.perception.eca import TRACKED_ECA
from sourceseek.perception.regimes import default_regimes, is_degraded, parse_regime, regime_camera_kwargs
from sourceseek.perception.thresholds import model_sha256

__all__ = ["EvalConfig", "run_evaluation", "bootstrap_rmse", "PAPER_TABLE1", "table1_markdown", "summarize", "threshold_sweep",
           "render_condition", "condition_seed", "GROSS_PX", "DEGRADED_SET", "check_targets", "TRACKED_GATE_PX",
           "TRACKED_SCORE", "TRACKED_PRIOR_PX", "tracked_estimate", "tracked_priors", "tracked_summary",
           "routing_bound", "condition_routing_bound"]

PAPER_TABLE1 = {
    "yolo": {"rmse_px": 0.53, "ms_mean": 14.33},
    "rtdetr": {"rmse_px": 0.11, "ms_mean": 40.52},
    "hybrid": {"rmse_px": 0.28, "ms_mean": 23.45},
}
"""The paper's Table 1 (their hardware): position RMSE (px) and ms per frame."""

GROSS_PX = 2.0
"""An estimate off by more than this (map px) is a gross error."""

TRACKED_SCORE = 0.5
"""The tracked block's default in-gate score: as the loop's ``gate_score``, the fraction of each detector's
calibrated threshold a box inside the gate must reach (0.5: YOLOv10 0.32, RT-DETR 0.44). Measured under harsh:
benchmarks/RESULTS.md, session 9, "tracked"."""

TRACKED_PRIOR_PX = 1.0
"""The tracked block's default prior spread (map px, per axis): prior = truth + N(0, sigma^2)."""

TRACKED_SEED_OFFSET = 5_381
"""Added to the set's seed before :func:`condition_seed` for the tracked priors (a stream apart from the frames')."""

DEGRADED_SET = "degraded (every camera degradation and level, presets included)"
CLEAN_GRASS = "clean grassland"

ESTIMATOR_LABELS = {"yolo": "YOLOv10", "rtdetr": "RT-DETR", "hybrid": "hybrid (ECA)",
                    "hybrid_tracked": "hybrid (tracked ECA, the robust loop's)",
                    "hybrid_fallback": "hybrid + fallback on miss",
                    "cascade": "cascade (YOLOv10, RT-DETR where unsure)", "fused": "fused (both, averaged)",
                   "oracle": "label-selected (reference)"}


@dataclass(frozen=True)
class EvalConfig:
    """What to evaluate.

    backgrounds: shipped names or image files (default: the paper's four).
    regimes: regime strings of :mod:`sourceseek.perception.regimes` (default: clean, every
    degradation at levels 1 and 2, occluded).
    n_frames: frames per condition (robot positions uniform over the free map). seed: test-set seed.
    threads: onnxruntime threads per model. models_dir: detectors + ECA folder (default: shipped).
    estimators: which to time ("yolo", "rtdetr", "hybrid", "hybrid_tracked", "hybrid_fallback", "cascade", "fused").
      "hybrid_tracked" is the hybrid with the ``tracked`` ECA variant, the one the robust loop runs by default
      (:attr:`sourceseek.closedloop.LoopOptions.eca_choice`); with ``models_dir`` (a user's detectors, which that
      ECA was not trained for) it is left out.
    batch_size: for the throughput measurement (0 skips it). warmup: untimed frames per estimator.
    degrade: a camera model under every regime (``sourceseek.world.parse_degrade`` text, e.g. "jpeg=50";
      default "clean"; the regime's own items are applied on top of it; stored canonically).
    eca: the hybrid's ECA: a shipped variant's name ("shipped", "tracked") or an ``eca.onnx`` file (default:
      ``models_dir``'s, else the shipped one).
    tracked_score: the tracked block's in-gate score in (0, 1] (default :data:`TRACKED_SCORE`), or None / "off" to
      skip the block: as the loop's ``gate_score``, a fraction of each detector's calibrated score threshold, or,
      with ``tracked_relative=False``, one absolute box score for both detectors (the block's first version). tracked_prior_px: its prior's spread, sigma >= 0 map px per axis (default
      :data:`TRACKED_PRIOR_PX`). The radius is :data:`TRACKED_GATE_PX`.
    """

    backgrounds: tuple[str, ...] = PAPER_BACKGROUNDS
    regimes: tuple[str, ...] = default_regimes()
    n_frames: int = 100
    seed: int = EVAL_SEED
    threads: int = 1
    models_dir: str | None = None
    estimators: tuple[str, ...] = ("yolo", "rtdetr", "hybrid", "hybrid_tracked", "cascade", "fused")
    batch_size: int = 16
    warmup: int = 10
    degrade: str = "clean"
    tracked_score: float | None = TRACKED_SCORE
    tracked_prior_px: float = TRACKED_PRIOR_PX
    tracked_relative: bool = True
    eca: str | None = None

    def __post_init__(self):
        from sourceseek.world.camera_model import parse_degrade

        object.__setattr__(self, "tracked_score", _check_tracked_score(self.tracked_score))
        object.__setattr__(self, "tracked_prior_px", _check_tracked_prior(self.tracked_prior_px))
        if not isinstance(self.tracked_relative, (bool, np.bool_)):
            raise ConfigError("tracked_relative", f"must be True or False, got {self.tracked_relative!r}",
                              "True (the loop's gate_score: a fraction of the calibrated threshold) or False")
        object.__setattr__(self, "tracked_relative", bool(self.tracked_relative))

        object.__setattr__(self, "degrade", parse_degrade(self.degrade).to_text())
        if not is_whole_number(self.n_frames) or self.n_frames < 2:
            raise ConfigError("n_frames", f"must be an integer >= 2 (frames per condition), got {self.n_frames!r}",
                              "use e.g. 100")
        if not self.backgrounds:
            raise ValueError("backgrounds: empty. Fix: pass at least one --backgrounds NAME|FILE")
        if not self.regimes:
            raise ValueError("regimes: empty. Fix: pass at least one --regime (clean, occluded or NAME@LEVEL)")
        regimes = tuple(parse_regime(r).name for r in self.regimes)  # raises a clear error for a bad one
        if len(set(regimes)) != len(regimes):
            raise ValueError(f"regimes: {list(self.regimes)} lists a regime twice. Fix: name each once")
        bad = [e for e in self.estimators if e not in ESTIMATOR_LABELS or e == "oracle"]
        if bad or "yolo" not in self.estimators or "rtdetr" not in self.estimators:
            raise ValueError(f"estimators: {list(self.estimators)} must include yolo and rtdetr and only "
                             f"yolo/rtdetr/hybrid/hybrid_tracked/hybrid_fallback/cascade/fused")
        ests = tuple(self.estimators)
        if self.models_dir is not None:  # the tracked ECA belongs to the shipped detectors (see ``estimators``)
            ests = tuple(e for e in ests if e != "hybrid_tracked")
        object.__setattr__(self, "estimators", ests)
        object.__setattr__(self, "backgrounds", tuple(str(b) for b in self.backgrounds))
        stems: dict[str, str] = {}
        for bg in self.backgrounds:  # a condition (and its cache file) is named by the background's stem
            if _stem(bg) in stems:
                raise ConfigError("backgrounds", f"{stems[_stem(bg)]!r} and {bg!r} both name the test conditions "
                                  f"{_stem(bg)!r} (a background's conditions are named by its file name without "
                                  f"the folder and suffix)", "list each background once, and give image files "
                                  "of the same name different names")
            stems[_stem(bg)] = bg
        object.__setattr__(self, "regimes", regimes)
        object.__setattr__(self, "n_frames", int(self.n_frames))
        if not is_whole_number(self.batch_size) or self.batch_size < 0:
            raise ConfigError("batch_size", f"must be an integer >= 0, got {self.batch_size!r}",
                              "use e.g. 16, or 0 to skip the throughput measurement")
        if not is_whole_number(self.warmup) or self.warmup < 0:
            raise ConfigError("warmup", f"must be an integer >= 0, got {self.warmup!r}", "use e.g. 10")
        check_threads("threads", self.threads)

    def conditions(self) -> list[tuple[str, str]]:
        return [(bg, r) for bg in self.backgrounds for r in self.regimes]


def _tracked_number(field: str, v, what: str, fix: str) -> float:
    """``v`` as a float, else a ConfigError naming ``field`` (a bool is no number here)."""
    try:
        if isinstance(v, bool):
            raise TypeError
        return float(v)
    except (TypeError, ValueError):
        raise ConfigError(field, f"must be {what}, got {v!r}", fix) from None


def _check_tracked_score(v) -> float | None:
    fix = ("give a fraction of the calibrated threshold (or with --tracked-absolute a box score) in (0, 1], e.g. "
           "0.5 (--tracked-score 0.5), or off to skip the tracked block")
    if v is None or (isinstance(v, str) and v.strip().lower() in ("off", "none")):
        return None
    s = _tracked_number("tracked_score", v, "a number in (0, 1] or off", fix)
    if not 0.0 < s <= 1.0:
        raise ConfigError("tracked_score", f"must be in (0, 1], got {v!r}", fix)
    return s


def _check_tracked_prior(v) -> float:
    fix = "give the prior's spread in map px, >= 0 and finite, e.g. 1.0 (--tracked-prior-px 1)"
    s = _tracked_number("tracked_prior_px", v, "a distance in px", fix)
    if not (np.isfinite(s) and s >= 0.0):
        raise ConfigError("tracked_prior_px", f"must be >= 0 and finite, got {v!r}", fix)
    return s


def _stem(bg: str) -> str:
    return Path(bg).stem if ("/" in bg or "." in bg) else bg


def _condition_name(bg: str, regime: str) -> str:
    return _stem(bg) if regime == "clean" else f"{_stem(bg)}+{regime}"


def condition_seed(base_seed: int, name: str) -> int:
    """The seed of test condition ``name`` (``_condition_name``'s "background+regime") derived from a set's
    ``base_seed``: it depends on the background and regime, not on the order of the conditions in the config."""
    return int(base_seed + (sum(map(ord, name)) * 7919) % 1_000_003)


def render_condition(bg: str, regime: str, *, n_frames: int, scale: int, seed: int,
                     scenario=None, degrade: str = "clean") -> tuple[np.ndarray, np.ndarray]:
    """(frames (N, H, W, 3) uint8, positions (N, 2) map px) for one test condition: positions
    uniform over the free map (``world.free_map_positions``), the regime's camera model on top of
    ``degrade`` (camera-model text)."""
    from sourceseek.world.sampling import free_map_positions
    from sourceseek.world.scenario import paper_scenario

    scen = scenario or paper_scenario()
    rng = np.random.default_rng(seed)
    cam = make_camera(scen, background=bg, scale=scale, seed=seed, **regime_camera_kwargs(regime, base=degrade))
    pos = free_map_positions(scen, int(n_frames), rng)
    # spread the frame indices so that the occlusion bubbles and the noise differ from frame to frame
    frame_idx = rng.integers(0, 100_000, n_frames)
    # one batch (Camera.render_many: the same pixels as frame-by-frame render, tested byte for byte)
    frames = cam.render_many(pos, frame_idx)
    return frames, pos


def _run_estimators(ests: Mapping[str, Any], frames: np.ndarray, warmup: int, chunk: int = 25,
                    tracked: tuple[np.ndarray, float, float, bool] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Run every estimator on every frame, one frame per call. The estimators take turns in chunks of
    ``chunk`` frames so that a change in machine load during the run hits them alike. ``tracked``:
    (priors (N, 2), radius px, in-gate score, relative): after each frame's estimate (and its timing), the tracked rule
    (:func:`tracked_estimate`), recorded in the ``trk_*`` fields."""
    n = len(frames)
    out = {}
    for k, est in ests.items():
        for f in frames[: min(warmup, n)]:
            est.estimate(f)
        out[k] = {"pos": np.full((n, 2), np.nan), "model": np.empty(n, dtype=object), "prob": np.full(n, np.nan),
                  "conf": np.zeros(n), "escalated": np.zeros(n, bool),
                  **{f"ms_{s}": np.zeros(n) for s in ("eca", "pre", "infer", "post", "total")}}
        if tracked is not None:
            out[k].update({"trk_pos": np.full((n, 2), np.nan), "trk_src": np.zeros(n, np.int8),
                           "trk_model": np.empty(n, dtype=object), "trk_conf": np.zeros(n), "trk_ms": np.zeros(n)})
    for c0 in range(0, n, chunk):
        for k, est in ests.items():
            rec = out[k]
            for i in range(c0, min(n, c0 + chunk)):
                r = est.estimate(frames[i])
                if r.position_px is not None:
                    rec["pos"][i] = r.position_px
                    rec["conf"][i] = r.confidence
                rec["model"][i] = r.model
                rec["escalated"][i] = r.escalated
                if r.eca_prob_rtdetr is not None:
                    rec["prob"][i] = r.eca_prob_rtdetr
                for s in ("eca", "pre", "infer", "post", "total"):
                    rec[f"ms_{s}"][i] = r.timings_ms.get(s, 0.0)
                if tracked is not None:
                    pos, src, model, conf, ms = tracked_estimate(est, r, tracked[0][i], *tracked[1:])
                    if pos is not None:
                        rec["trk_pos"][i] = pos
                    rec["trk_src"][i], rec["trk_model"][i], rec["trk_conf"][i], rec["trk_ms"][i] = src, model, conf, ms
    for rec in out.values():
        rec["model"] = rec["model"].astype(str)
        if "trk_model" in rec:
            rec["trk_model"] = rec["trk_model"].astype(str)
    return out


def tracked_summary(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray) -> dict[str, Any]:
    """The tracked block's metrics of each estimator that has ``trk_*`` fields: ``detection_rate`` (share of
    frames with an estimate under the rule), ``miss_rate``, ``rmse_px``, ``gross_rate`` (> 2 px, over the
    estimates), ``fail_rate``, ``in_gate_share`` (share of the estimates from the in-gate path),
    ``in_gate_rtdetr_share`` (share of those that are RT-DETR boxes), ``ms_mean`` (``estimate()`` + the in-gate
    decode) and ``ms_ratio`` (that over the same estimator's prior-free mean ms, the same frames and run)."""
    out: dict[str, Any] = {}
    for k, v in runs.items():
        if "trk_pos" not in v:
            continue
        m = _err_stats(v["trk_pos"], truth)
        src = np.asarray(v["trk_src"])
        ing = src == TRACKED_IN_GATE
        n_est = int((src != TRACKED_NONE).sum())
        ms = np.asarray(v["ms_total"], float) + np.asarray(v["trk_ms"], float)
        base = float(np.mean(v["ms_total"]))
        m.update({"detection_rate": float(1.0 - m["miss_rate"]) if len(src) else float("nan"),
                  "in_gate_share": float(ing.sum() / n_est) if n_est else float("nan"),
                  "in_gate_rtdetr_share": float(np.mean(np.asarray(v["trk_model"])[ing] == "rtdetr"))
                  if ing.any() else float("nan"),
                  "ms_mean": float(np.mean(ms)), "ms_ratio": float(np.mean(ms) / base) if base > 0 else float("nan")})
        out[k] = m
    return out


def _nan_stats(n: int) -> dict[str, float]:
    nan = float("nan")
    return {"n": int(n), "n_estimates": 0, "miss_rate": 1.0 if n else nan, "rmse_px": nan, "rmse_x_px": nan,
            "rmse_y_px": nan, "median_px": nan, "p95_px": nan, "max_px": nan, "gross_rate": nan,
            "fail_rate": 1.0 if n else nan}


def _err_stats(pos: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Error statistics of (N, 2) estimates (NaN rows = misses) against (N, 2) truth (map px)."""
    d = np.asarray(pos, float) - np.asarray(truth, float)
    err = np.hypot(d[:, 0], d[:, 1])
    ok = np.isfinite(err)
    if not ok.any():
        return _nan_stats(len(err))
    e, dd = err[ok], d[ok]
    return {"n": int(len(err)), "n_estimates": int(ok.sum()), "miss_rate": float(1 - ok.mean()),
            "rmse_px": float(np.sqrt(np.mean(e ** 2))), "rmse_x_px": float(np.sqrt(np.mean(dd[:, 0] ** 2))),
            "rmse_y_px": float(np.sqrt(np.mean(dd[:, 1] ** 2))), "median_px": float(np.median(e)),
            "p95_px": float(np.percentile(e, 95)), "max_px": float(np.max(e)),
            "gross_rate": float(np.mean(e > GROSS_PX)),
            "fail_rate": float(np.mean(~ok | (np.where(ok, err, 0.0) > GROSS_PX)))}


def summarize(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray, rule: OracleRule,
              ) -> dict[str, Any]:
    """Metrics of each estimator's per-frame results on frames with true positions ``truth`` (N, 2)."""
    errs = {k: position_errors_px(v["pos"], truth) for k, v in runs.items()}
    labels = oracle_labels(errs["yolo"], errs["rtdetr"], rule)
    out: dict[str, Any] = {}
    for k, v in runs.items():
        m = _err_stats(v["pos"], truth)
        tot = v["ms_total"]
        m.update({"ms_mean": float(np.mean(tot)), "ms_p95": float(np.percentile(tot, 95)),
                  "ms_stage": {s: float(np.mean(v[f"ms_{s}"])) for s in ("eca", "pre", "infer", "post")}})
        if k.startswith("hybrid"):
            m["share"] = {d: float(np.mean(v["model"] == d)) for d in ("yolo", "rtdetr")}
            pick = (v["prob"] >= runs_threshold(v)).astype(int)
            tp = int(((pick == 1) & (labels == 1)).sum())
            m["eca_share_rtdetr"] = float(pick.mean())
            m["eca_accuracy"] = float(np.mean(pick == labels))
            m["eca_precision"] = float(tp / pick.sum()) if pick.sum() else float("nan")
            m["eca_recall"] = float(tp / labels.sum()) if labels.sum() else float("nan")
            m["always_yolo_accuracy"] = float(np.mean(labels == 0))
            m["oracle_share_rtdetr"] = float(labels.mean())
        if k == "cascade":
            # share: whose estimate is used; ran_rtdetr: the frames RT-DETR ran on (what the routing costs)
            m["share"] = {d: float(np.mean(v["model"] == d)) for d in ("yolo", "rtdetr")}
            esc = np.asarray(v["escalated"], bool)
            m["ran_rtdetr"] = float(np.mean(esc))
            tp = int((esc & (labels == 1)).sum())
            m["eca_precision"] = float(tp / esc.sum()) if esc.sum() else float("nan")
            m["eca_recall"] = float(tp / labels.sum()) if labels.sum() else float("nan")
        if k == "fused":
            # both detectors ran on every frame; share: whose estimate is used (the mean of both: "fused")
            m["share"] = {d: float(np.mean(v["model"] == d)) for d in ("yolo", "rtdetr", "fused")}
            m["ran_rtdetr"] = 1.0
        out[k] = m
    best = np.where((labels == 1)[:, None], runs["rtdetr"]["pos"], runs["yolo"]["pos"])
    o = _err_stats(best, truth)
    o["ms_mean"] = float(np.mean(runs["yolo"]["ms_total"]) + np.mean(runs["rtdetr"]["ms_total"]))
    o["share"] = {"yolo": float(1 - labels.mean()), "rtdetr": float(labels.mean())}
    out["oracle"] = o
    return out


SWEEP_THRESHOLDS = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 1.01)


def threshold_sweep(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray,
                    thresholds: Sequence[float] = SWEEP_THRESHOLDS) -> list[dict[str, float]]:
    """What the hybrid would give at other ECA thresholds, from the recorded ECA outputs and the single
    models' results on the same frames: RMSE (px, over estimates), miss and gross rates, RT-DETR share,
    an *estimated* ms/frame = mean ECA time + the picked model's measured time on that frame, and the
    RMSE of *random* routing at the same share (sqrt of the share-weighted mean squared errors), the
    baseline a selector must beat."""
    if "hybrid" not in runs:
        return []
    p = runs["hybrid"]["prob"]
    py, pr = runs["yolo"]["pos"], runs["rtdetr"]["pos"]
    ey, er = position_errors_px(py, truth), position_errors_px(pr, truth)
    t_eca = float(np.mean(runs["hybrid"]["ms_eca"]))
    mse_y = np.mean(ey[np.isfinite(ey)] ** 2) if np.isfinite(ey).any() else np.nan
    mse_r = np.mean(er[np.isfinite(er)] ** 2) if np.isfinite(er).any() else np.nan
    out = []
    for thr in thresholds:
        pick = p >= thr
        st = _err_stats(np.where(pick[:, None], pr, py), truth)
        ms = t_eca + float(np.mean(np.where(pick, runs["rtdetr"]["ms_total"], runs["yolo"]["ms_total"])))
        s = float(pick.mean())
        out.append({"threshold": float(thr), "rmse_px": st["rmse_px"], "miss_rate": st["miss_rate"],
                    "gross_rate": st["gross_rate"], "fail_rate": st["fail_rate"], "share_rtdetr": s,
                    "ms_estimated": ms, "random_routing_rmse_px": float(np.sqrt((1 - s) * mse_y + s * mse_r))})
    return out


CASCADE_THRESHOLDS = (0.0, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.01)


def cascade_sweep(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray, rule: OracleRule,
                  thresholds: Sequence[float] = CASCADE_THRESHOLDS) -> list[dict[str, float]]:
    """What the cascade gives at each ``escalate_below``, from the single models' recorded results on the same
    frames (YOLOv10's estimate and box score, RT-DETR's estimate, each one's measured ms): RMSE (px, over
    estimates), miss / gross / fail rates, the share of frames RT-DETR runs on, an *estimated* ms per frame
    (YOLOv10's + RT-DETR's on the escalated frames) and the expected cost per frame at ``rule``'s price,
    mean(min(error, miss_equivalent_px), a miss counting as miss_equivalent_px) + px_per_ms x ms, the figure
    :data:`~sourceseek.perception.estimators.CASCADE_ESCALATE_BELOW` was chosen by. 1.01 = RT-DETR on every
    frame."""
    if "conf" not in runs["yolo"]:
        return []
    py, pr = runs["yolo"]["pos"], runs["rtdetr"]["pos"]
    conf = np.asarray(runs["yolo"]["conf"], float)
    y_miss = ~np.isfinite(py).all(axis=1)
    r_hit = np.isfinite(pr).all(axis=1)
    ms_y, ms_r = runs["yolo"]["ms_total"], runs["rtdetr"]["ms_total"]
    out = []
    for thr in thresholds:
        esc = y_miss | (conf < thr)
        pos = np.where((esc & r_hit)[:, None], pr, py)
        st = _err_stats(pos, truth)
        err = position_errors_px(pos, truth)
        ms = float(np.mean(ms_y + np.where(esc, ms_r, 0.0)))
        cost = float(np.mean(np.minimum(err, rule.miss_equivalent_px))) + rule.px_per_ms * ms
        out.append({"escalate_below": float(thr), "ran_rtdetr": float(esc.mean()), "rmse_px": st["rmse_px"],
                    "miss_rate": st["miss_rate"], "gross_rate": st["gross_rate"], "fail_rate": st["fail_rate"],
                    "ms_estimated": ms, "expected_cost_px": cost})
    return out


BUDGET_OF_RTDETR = 0.6
"""The issue's time budget for the hybrid on the degraded set: at most this fraction of RT-DETR's mean ms."""


def routing_bound(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray, *,
                  budget_of_rtdetr: float = BUDGET_OF_RTDETR) -> dict[str, float]:
    """What truth-based per-frame routing reaches inside the time budget: how far *any* selector could go
    with this detector pair, and so whether a missed target is the selector's failure or the pair's.

    Frames are sent to RT-DETR greedily by their benefit (a YOLOv10 miss RT-DETR finds first, then the largest
    squared-error reduction e_yolo^2 - e_rtdetr^2, a YOLOv10 gross error (> ``GROSS_PX``) that RT-DETR misses
    counting as e_yolo^2, since routing it turns the gross error into a miss; never another frame RT-DETR misses,
    nor one it makes worse) while the
    mean ms (the hybrid's mean ECA time + the picked model's measured time per frame) stays at or below
    ``budget_of_rtdetr`` x RT-DETR's mean ms. Returns the budget (ms), the share routed, RMSE (px, over
    estimates), miss rate and the estimated ms; ``frame_oracle_*``: the same routing with no budget (every
    frame it helps). The truth picks the frames, so this is a reference, like the label-selected row, not a
    deployable selector. Greedy by benefit is not the exact optimum of this budgeted choice (a knapsack), but with
    RT-DETR's extra time nearly the same on every frame it is close to it."""
    ey = position_errors_px(runs["yolo"]["pos"], truth)
    er = position_errors_px(runs["rtdetr"]["pos"], truth)
    ms_y = np.asarray(runs["yolo"]["ms_total"], float)
    ms_r = np.asarray(runs["rtdetr"]["ms_total"], float)
    t_eca = float(np.mean(runs["hybrid"]["ms_eca"])) if "hybrid" in runs else 0.0
    n = len(ey)
    hit_y, hit_r = np.isfinite(ey), np.isfinite(er)
    with np.errstate(invalid="ignore"):
        gain = np.where(hit_y & hit_r, ey ** 2 - er ** 2, -np.inf)
    gain = np.where(~hit_y & hit_r, np.inf, gain)  # a miss RT-DETR finds: first
    # a YOLOv10 gross error where RT-DETR misses: routing it turns the gross error into a miss (its whole squared
    # error leaves the RMSE, and the gross-error rate drops)
    ey0 = np.where(hit_y, ey, 0.0)
    gain = np.where(hit_y & ~hit_r & (ey0 > GROSS_PX), ey0 ** 2, gain)
    order = np.argsort(-gain, kind="stable")
    useful = gain[order] > 0
    budget = budget_of_rtdetr * float(np.mean(ms_r))
    extra = np.cumsum((ms_r - ms_y)[order])
    base = t_eca + float(np.mean(ms_y))
    ok = useful & (base + extra / max(n, 1) <= budget)  # the longest prefix of the order that helps and fits
    k = n if ok.all() else int(np.argmin(ok))

    def routed(kk):
        pick = np.zeros(n, bool)
        pick[order[:kk]] = True
        st = _err_stats(np.where(pick[:, None], runs["rtdetr"]["pos"], runs["yolo"]["pos"]), truth)
        ms = t_eca + float(np.mean(np.where(pick, ms_r, ms_y)))
        return {"share_rtdetr": float(pick.mean()), "rmse_px": st["rmse_px"], "miss_rate": st["miss_rate"],
                "gross_rate": st["gross_rate"], "ms_estimated": ms}

    out = {"budget_ms": budget, "budget_of_rtdetr": float(budget_of_rtdetr)}
    out.update(routed(k))
    out.update({f"frame_oracle_{kk}": v for kk, v in routed(int(useful.sum())).items()})
    return out


CROSS_FIT_FOLDS = 2
"""Folds of :func:`condition_routing_bound`'s cross-fitting (each frame routed by a rule fitted on the others)."""


def condition_routing_bound(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray,
                            keys: Sequence[str], *, budget_of_rtdetr: float = BUDGET_OF_RTDETR,
                            folds: int = CROSS_FIT_FOLDS, alternative: str = "rtdetr") -> dict[str, float]:
    """What a selector that knows each frame's condition exactly reaches inside the time budget: the best an ECA
    that recognises the camera condition (or background and condition) could do with this detector pair.

    ``keys``: the frame's condition (one string per frame, e.g. its regime ``"noise@2"`` or its background and
    regime). Whole conditions go to RT-DETR greedily on the RMSE target itself: each step routes the condition
    that lowers the RMSE (px, over the frames with an estimate) of the fitting frames most, among those that keep
    the estimated mean ms (the hybrid's mean ECA time + the picked model's measured time per frame) within
    ``budget_of_rtdetr`` x RT-DETR's mean ms and the misses at or below the worse single model's (so estimates
    are not traded for misses beyond what a detector alone would lose; a YOLOv10 gross error in a condition
    where RT-DETR misses may become a miss); it stops when no condition lowers the RMSE.

    Two versions: ``in_sample_*`` fits the benefits on the very frames it is scored on (optimistic: the
    per-condition luck of these frames picks the conditions), and ``cross_fit_*`` routes each frame by benefits
    fitted on the other ``folds - 1`` folds only (a frame's fold: its index among its condition's frames, modulo
    ``folds``), which is what a rule learnt from other frames can expect. Returns, for each version, the share
    routed, RMSE (px, over estimates), miss and gross-error rates and the estimated ms; and the budget (ms).

    ``alternative``: the run a routed frame gets, "rtdetr" (the ECA's choice) or another recorded one with
    ``pos`` and ``ms_total``, e.g. "fused" (both detectors run and averaged where RT-DETR is paid for); the
    budget and the miss limit stay those of the two single detectors."""
    keys = np.asarray(keys, dtype=str)
    n = len(truth)
    if keys.shape != (n,):
        raise ValueError(f"condition_routing_bound: {keys.shape} keys for {n} frames. Fix: pass one condition key "
                         f"per frame")
    if int(folds) < 2:
        raise ValueError(f"condition_routing_bound: folds must be >= 2, got {folds!r}. Fix: e.g. folds=2")
    if alternative not in runs or not {"pos", "ms_total"} <= set(runs[alternative]):
        raise ValueError(f"condition_routing_bound: alternative {alternative!r} has no recorded run (pos and "
                         f"ms_total). Fix: use one of {', '.join(k for k in runs if k != 'yolo')}")
    ey = position_errors_px(runs["yolo"]["pos"], truth)
    er = position_errors_px(runs[alternative]["pos"], truth)
    hit_rtdetr = np.isfinite(position_errors_px(runs["rtdetr"]["pos"], truth))
    ms_y = np.asarray(runs["yolo"]["ms_total"], float)
    ms_r = np.asarray(runs[alternative]["ms_total"], float)
    t_eca = float(np.mean(runs["hybrid"]["ms_eca"])) if "hybrid" in runs else 0.0
    budget = budget_of_rtdetr * float(np.mean(runs["rtdetr"]["ms_total"]))
    names, cond = np.unique(keys, return_inverse=True)
    n_cond = len(names)
    order = np.argsort(cond, kind="stable")  # each condition's frames in frame order
    rank = np.empty(n, dtype=int)
    rank[order] = np.arange(n) - np.searchsorted(cond[order], cond[order])
    fold = rank % int(folds)  # a frame's index among its condition's frames, modulo folds
    hit_y, hit_r = np.isfinite(ey), np.isfinite(er)
    per_frame = np.stack([np.where(hit_y, ey, 0.0) ** 2, hit_y, np.where(hit_r, er, 0.0) ** 2, hit_r, ms_r - ms_y])

    def chosen(fit: np.ndarray) -> np.ndarray:
        """The conditions (a mask over ``names``) routed by the greedy rule fitted on the frames ``fit``."""
        route = np.zeros(n_cond, dtype=bool)
        n_fit = int(fit.sum())
        if n_fit == 0:
            return route
        # per condition: YOLOv10's squared errors and estimates, RT-DETR's, and the extra ms of routing it
        sy, ny, sr, nr, dms = (np.bincount(cond[fit], weights=w[fit], minlength=n_cond) for w in per_frame)
        sse, n_est = float(sy.sum()), float(ny.sum())
        max_miss = n_fit - min(ny.sum(), hit_rtdetr[fit].sum())  # the worse single model's misses
        ms = t_eca + float(ms_y[fit].mean())
        while True:
            s2, n2, ms2 = sse - sy + sr, n_est - ny + nr, ms + dms / n_fit
            with np.errstate(divide="ignore", invalid="ignore"):
                r2 = np.sqrt(s2 / n2)
            ok = ~route & (n2 > 0) & (ms2 <= budget) & (n_fit - n2 <= max_miss)
            ok &= r2 < (np.sqrt(sse / n_est) if n_est else np.inf)
            if not ok.any():
                return route
            k = int(np.flatnonzero(ok)[np.argmin(r2[ok])])
            route[k] = True
            sse, n_est, ms = float(s2[k]), float(n2[k]), float(ms2[k])

    def scored(pick: np.ndarray, prefix: str) -> dict[str, float]:
        st = _err_stats(np.where(pick[:, None], runs[alternative]["pos"], runs["yolo"]["pos"]), truth)
        return {f"{prefix}share_rtdetr": float(pick.mean()), f"{prefix}rmse_px": st["rmse_px"],
                f"{prefix}miss_rate": st["miss_rate"], f"{prefix}gross_rate": st["gross_rate"],
                f"{prefix}ms_estimated": t_eca + float(np.mean(np.where(pick, ms_r, ms_y)))}

    everything = np.ones(n, dtype=bool)
    out = {"budget_ms": budget, "budget_of_rtdetr": float(budget_of_rtdetr), "folds": int(folds),
           "n_conditions": len(names)}
    out.update(scored(chosen(everything)[cond], "in_sample_"))
    cross = np.zeros(n, dtype=bool)
    for f in range(int(folds)):
        held = fold == f
        cross[held] = chosen(~held)[cond[held]]
    out.update(scored(cross, "cross_fit_"))
    return out


BOOTSTRAP_RESAMPLES = 2000
"""Resamples of :func:`bootstrap_rmse` (Table 1's confidence intervals)."""
BOOTSTRAP_LEVEL = 0.95


def bootstrap_rmse(errors: Mapping[str, np.ndarray], strata: Sequence[str], *, pairs: Sequence[tuple[str, str]] = (),
                   n_boot: int = BOOTSTRAP_RESAMPLES, level: float = BOOTSTRAP_LEVEL, seed: int = 0) -> dict[str, Any]:
    """Percentile bootstrap confidence intervals of RMSEs (px, over each run's estimates) and of paired RMSE
    differences, resampling frames with replacement within each stratum (a test condition: the set's mix of
    conditions is fixed by design, the frames drawn in each are the sample).

    ``errors``: per run, the Euclidean error (px) of each frame, NaN or inf for a miss; every run has the same
    frames.
    ``strata``: one key per frame. ``pairs``: (a, b) runs whose difference RMSE_a - RMSE_b is taken on the same
    resampled frames (paired). Returns ``{"n_boot", "level", "rmse": {run: [lo, hi]}, "diff": {"a-b": {"diff",
    "lo", "hi"}}}``; a resample in which a run has no estimate is left out of that run's interval."""
    strata = np.asarray(strata, dtype=str)
    names = list(errors)
    n = len(strata)
    if not names or any(np.shape(errors[k]) != (n,) for k in names):
        raise ValueError(f"bootstrap_rmse: every run needs one error per frame ({n} strata keys). Fix: pass "
                         f"errors of shape ({n},), NaN for a miss")
    for a, b in pairs:
        if a not in errors or b not in errors:
            raise ValueError(f"bootstrap_rmse: pair ({a!r}, {b!r}) names a run without errors. Fix: use runs of "
                             f"{', '.join(names)}")
    if not 0.0 < float(level) < 1.0 or int(n_boot) < 10:
        raise ValueError(f"bootstrap_rmse: need 0 < level < 1 and n_boot >= 10, got {level!r}, {n_boot!r}")
    rng = np.random.default_rng(seed)
    _, cond = np.unique(strata, return_inverse=True)
    order = np.argsort(cond, kind="stable")
    starts = np.searchsorted(cond[order], np.arange(cond.max() + 1))
    sizes = np.diff(np.append(starts, n))
    offs, span = np.repeat(starts, sizes), np.repeat(sizes, sizes)
    sq = {k: np.where(np.isfinite(e := np.asarray(errors[k], float)), e, 0.0) ** 2 for k in names}
    hit = {k: np.isfinite(np.asarray(errors[k], float)).astype(float) for k in names}
    boot = {k: np.empty(int(n_boot)) for k in names}
    step = max(1, 2_000_000 // max(n, 1))  # resamples per chunk: about 16 MB of indices
    for b0 in range(0, int(n_boot), step):
        m = min(step, int(n_boot) - b0)
        # (m, n) frame indices: each stratum's frames drawn from itself
        idx = order[offs + (rng.random((m, n)) * span).astype(np.intp)]
        with np.errstate(divide="ignore", invalid="ignore"):
            for k in names:
                boot[k][b0:b0 + m] = np.sqrt(sq[k][idx].sum(axis=1) / hit[k][idx].sum(axis=1))
    q = (100 * (1 - level) / 2, 100 * (1 + level) / 2)

    def interval(v: np.ndarray) -> list[float]:
        v = v[np.isfinite(v)]
        return [float(x) for x in np.percentile(v, q)] if v.size else [float("nan")] * 2

    out: dict[str, Any] = {"n_boot": int(n_boot), "level": float(level), "rmse": {k: interval(boot[k]) for k in names},
                           "diff": {}}
    for a, b in pairs:
        point = (np.sqrt(sq[a].sum() / hit[a].sum()) - np.sqrt(sq[b].sum() / hit[b].sum())
                 if hit[a].any() and hit[b].any() else float("nan"))
        lo, hi = interval(boot[a] - boot[b])
        out["diff"][f"{a}-{b}"] = {"diff": float(point), "lo": lo, "hi": hi}
    return out


CONF_BINS = 10


def error_by_confidence(runs: Mapping[str, Mapping[str, np.ndarray]], truth: np.ndarray,
                        bins: int = CONF_BINS) -> list[dict[str, float]]:
    """Whether YOLOv10's own box score tells where RT-DETR is worth running: both detectors' RMSE (px) on the
    frames where both have an estimate, by decile of YOLOv10's score (the input a cascade can route on), with
    the correlation of score and YOLOv10's error in the first row's ``corr_score_error``."""
    if "conf" not in runs["yolo"]:
        return []
    ey = position_errors_px(runs["yolo"]["pos"], truth)
    er = position_errors_px(runs["rtdetr"]["pos"], truth)
    c = np.asarray(runs["yolo"]["conf"], float)
    ok = np.isfinite(ey) & np.isfinite(er) & np.isfinite(c)
    if ok.sum() < 2 * bins:
        return []
    edges = np.quantile(c[ok], np.linspace(0, 1, bins + 1))
    idx = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, bins - 1)
    corr = float(np.corrcoef(c[ok], ey[ok])[0, 1])
    rows = []
    for b in range(bins):
        m = ok & (idx == b)
        if not m.any():
            continue
        rows.append({"score_from": float(edges[b]), "score_to": float(edges[b + 1]), "n": int(m.sum()),
                     "yolo_rmse_px": float(np.sqrt(np.mean(ey[m] ** 2))),
                     "rtdetr_rmse_px": float(np.sqrt(np.mean(er[m] ** 2)))})
    rows[0]["corr_score_error"] = corr
    return rows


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
    """Run the evaluation and write ``table1.md``, ``table1.json``, ``per_frame.csv``,
    ``error_vs_position.png`` and ``accuracy_vs_time.png`` to ``out``. Returns the JSON-able results."""
    from sourceseek.io import output_folder

    t_start = time.perf_counter()
    out = Path(out)
    check_output_folder(out, create=False)
    _check_backgrounds(config.backgrounds)  # every background, before the first is evaluated
    with output_folder(out, command="evaluate", outputs=EVAL_OUTPUTS, resumable=True, fresh=EVAL_OUTPUTS[1:],
                       force=force, marker="table1.md"):
        (out / "conditions").mkdir(parents=True, exist_ok=True)
        return _run_evaluation(config, out, resume, log, t_start)


EVAL_OUTPUTS = ("conditions", "table1.json", "table1.md", "per_frame.csv", "error_vs_position.png",
                "accuracy_vs_time.png")
"""What :func:`run_evaluation` writes (``conditions/`` is the resumable cache; ``table1.md`` goes last)."""


def _check_backgrounds(backgrounds) -> None:
    from sourceseek.world.background import load_background

    for bg in backgrounds:
        load_background(bg, 200, 120)  # resolves the name or file and decodes it within the pixel budget


def _run_evaluation(config: EvalConfig, out: Path, resume: bool, log, t_start: float) -> dict[str, Any]:
    from sourceseek.perception.estimators import load_estimator

    ests = {}
    for name in config.estimators:
        kind = "hybrid" if name.startswith("hybrid") else name
        eca = TRACKED_ECA if name == "hybrid_tracked" else (config.eca if kind == "hybrid" else None)
        ests[name] = load_estimator(kind, models_dir=config.models_dir, threads=config.threads,
                                    fallback_on_miss=(name == "hybrid_fallback"), eca_path=eca)
    scale = ests["yolo"].render_scale
    rule = OracleRule(extra_ms=6.0)
    eca_info: dict[str, Any] = {}
    hyb = next((ests[k] for k in ests if k.startswith("hybrid")), None)
    if hyb is not None:
        eca_info = {"path": str(hyb.eca.path), "threshold": hyb.threshold, **{
            k: v for k, v in hyb.eca.info.items() if k in ("oracle_rule", "val_accuracy_vs_oracle", "rule")}}
        if "rule" in hyb.eca.info:
            try:
                rule = OracleRule(**hyb.eca.info["rule"])
                if rule.extra_ms is None:
                    rule = rule.with_extra_ms(6.0)
            except TypeError:  # an ECA file written with the earlier rule's fields
                log(f"{hyb.eca.path}: its label rule {hyb.eca.info['rule']} predates the benefit/cost rule; "
                    f"reporting against {rule.describe()}")
    cfg_json = {**asdict(config), "backgrounds": list(config.backgrounds), "regimes": list(config.regimes),
                "estimators": list(config.estimators), "model_files": _model_ids(ests)}
    if config.tracked_score is not None:
        cfg_json["tracked_radius_px"] = TRACKED_GATE_PX
    if config.eca is None:  # (the ECA file itself is in model_files) older caches stay valid
        cfg_json.pop("eca", None)

    cond_results: dict[str, Any] = {}
    per_cond: dict[str, dict] = {}
    for bg, regime in config.conditions():
        name = _condition_name(bg, regime)
        cache = out / "conditions" / f"{name}.npz"
        seed = condition_seed(config.seed, name)
        key = json.dumps({**cfg_json, "condition": name, "seed_c": seed}, sort_keys=True)
        runs = None
        if resume and cache.is_file():
            z = np.load(cache, allow_pickle=False)
            if str(z["config"]) == key:
                truth = z["truth"]
                runs = {k: {f.split("/", 1)[1]: z[f] for f in z.files if f.startswith(k + "/")}
                        for k in config.estimators}
                log(f"[{name}] resumed from {cache}")
        if runs is None:
            t0 = time.perf_counter()
            frames, truth = render_condition(bg, regime, n_frames=config.n_frames, scale=scale, seed=seed,
                                             degrade=config.degrade)
            t_render = time.perf_counter() - t0
            tracked = None
            if config.tracked_score is not None:
                priors = tracked_priors(truth, config.tracked_prior_px,
                                        condition_seed(config.seed + TRACKED_SEED_OFFSET, name))
                tracked = (priors, TRACKED_GATE_PX, config.tracked_score, config.tracked_relative)
            runs = _run_estimators(ests, frames, config.warmup, tracked=tracked)
            for k, est in ests.items():
                if k.startswith("hybrid"):
                    runs[k]["threshold"] = np.array([est.threshold])
            flat = {f"{k}/{f}": v for k, r in runs.items() for f, v in r.items()}
            atomic_save_npz(cache, truth=truth, config=np.array(key), **flat)
            log(f"[{name}] {config.n_frames} frames (render {t_render:.1f} s, run "
                f"{time.perf_counter() - t0 - t_render:.1f} s)")
        per_cond[name] = {"runs": runs, "truth": truth, "background": bg, "regime": regime}
        cond_results[name] = {"background": bg, "regime": regime, "metrics": summarize(runs, truth, rule)}
        if config.tracked_score is not None:
            cond_results[name]["tracked"] = tracked_summary(runs, truth)
        _log_condition(log, name, cond_results[name]["metrics"])

    def merged(names: Sequence[str], sweep: bool = False) -> dict[str, Any] | None:
        names = [n for n in names if n in per_cond]
        if not names:
            return None
        truth = np.concatenate([per_cond[n]["truth"] for n in names])
        runs = {k: {f: np.concatenate([per_cond[n]["runs"][k][f] for n in names])
                    for f in per_cond[names[0]]["runs"][k] if f != "threshold"}
                for k in config.estimators}
        for k in runs:
            if "threshold" in per_cond[names[0]]["runs"][k]:
                runs[k]["threshold"] = per_cond[names[0]]["runs"][k]["threshold"]
        trk = {"tracked": tracked_summary(runs, truth)} if config.tracked_score is not None else {}
        if sweep:
            by = {"camera condition": [per_cond[n]["regime"] for n in names],
                  "background and camera condition": names}
            routers = {what: condition_routing_bound(runs, truth, np.repeat(
                np.asarray(k, dtype=str), [len(per_cond[n]["truth"]) for n in names])) for what, k in by.items()}
        boot = {}
        if sweep:
            keys = np.repeat(np.asarray(names, dtype=str), [len(per_cond[n]["truth"]) for n in names])
            errs = {k: position_errors_px(runs[k]["pos"], truth) for k in runs}
            singles = [k for k in ("yolo", "rtdetr") if k in errs]
            pairs = [(k, s1) for k in errs if k not in singles for s1 in singles]
            boot = bootstrap_rmse(errs, keys, pairs=pairs + ([("yolo", "rtdetr")] if len(singles) == 2 else []))
        return {"conditions": names, "n_frames": int(len(truth)), "metrics": summarize(runs, truth, rule), **trk,
                "bootstrap": boot,
                "condition_routing": routers if sweep else {},
                "threshold_sweep": threshold_sweep(runs, truth) if sweep else [],
                "cascade_sweep": cascade_sweep(runs, truth, rule) if sweep else [],
                "routing_bound": routing_bound(runs, truth) if sweep else {},
                "error_by_confidence": error_by_confidence(runs, truth) if sweep else [],
                "_runs": runs, "_truth": truth}

    def where(pred) -> list[str]:
        return [n for n, c in per_cond.items() if pred(c)]

    aggregates: dict[str, Any] = {}
    for regime in config.regimes:
        aggregates[f"regime {regime}"] = merged(where(lambda c, r=regime: c["regime"] == r))
    grass = where(lambda c: c["background"] == "grassland" and c["regime"] == "clean")
    if grass:
        aggregates[CLEAN_GRASS] = merged(grass, sweep=True)
    deg = where(lambda c: is_degraded(c["regime"]))
    if deg:
        aggregates[DEGRADED_SET] = merged(deg, sweep=True)
    clean = where(lambda c: c["regime"] == "clean")
    if clean:
        aggregates["all clean"] = merged(clean, sweep=True)
    aggregates["all frames"] = merged(list(per_cond), sweep=True)
    aggregates = {k: v for k, v in aggregates.items() if v is not None}

    throughput: dict[str, Any] = {}
    if config.batch_size and config.batch_size > 1:
        frames_tp = _mixed_frames(config, scale, n=4 * config.batch_size)
        for k, est in ests.items():
            throughput[k] = {"batch": config.batch_size,
                             "frames_per_s_batched": _throughput(est, frames_tp, config.batch_size),
                             "frames_per_s_batch1": _throughput_single(est, frames_tp)}

    results = {
        "config": cfg_json, "eca": eca_info, "oracle_rule": rule.describe(), "paper_table1": PAPER_TABLE1,
        "error_definition": "Euclidean distance (map px) between the estimate and the rendered robot position "
        "(per-axis RMSE beside it); RMSE over frames with an estimate, misses reported as miss_rate; gross error: "
        f"an estimate off by more than {GROSS_PX:g} px (gross_rate over estimates, fail_rate = miss or gross over "
        "all frames)",
        "timing_definition": "wall-clock ms of one estimate() call at batch 1 (ECA + pre + infer + post), "
        f"onnxruntime intra-op threads = {config.threads}, after {config.warmup} warm-up frames",
        "aggregates": {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in aggregates.items()},
        "conditions": cond_results, "throughput": throughput, "machine": _machine(),
    }
    if config.tracked_score is not None:
        score_text = (f"{config.tracked_score:g} x each detector's calibrated threshold (the loop's gate_score)"
                      if config.tracked_relative else f"{config.tracked_score:g} (absolute, both detectors)")
        results["tracked_definition"] = {
            "score": config.tracked_score, "relative": config.tracked_relative, "prior_px": config.tracked_prior_px,
            "radius_px": TRACKED_GATE_PX,
            "text": f"the closed loop's in-gate rule with a prior = truth + N(0, {config.tracked_prior_px:g}^2 px^2) "
                    f"per axis (fixed seed per condition, the same prior for every estimator), gate radius "
                    f"{TRACKED_GATE_PX:g} px (LoopConfig().gate_px, inclusive), in-gate score {score_text}:"
                    f" the frame's estimate if within the radius of the prior, else the best box scoring at least "
                    f"that within it (in_gate_estimate: RT-DETR's first where it ran), else "
                    f"none; a static gate (no gate reset)"}
    results["targets"] = check_targets(results["aggregates"])
    results["wall_s"] = time.perf_counter() - t_start
    atomic_write_json(out / "table1.json", results)
    _write_per_frame(out / "per_frame.csv", per_cond, config.estimators)
    full = aggregates["all frames"]
    _plot_error_vs_position(out / "error_vs_position.png", full["_runs"], full["_truth"], config.estimators)
    _plot_accuracy_vs_time(out / "accuracy_vs_time.png", results["aggregates"])
    atomic_write_text(out / "table1.md", table1_markdown(results))  # last: the completeness marker
    log(f"wrote {out / 'table1.md'} ({time.perf_counter() - t_start:.0f} s)")
    return results


def _mixed_frames(config: EvalConfig, scale: int, n: int) -> np.ndarray:
    frames = []
    conds = config.conditions()
    per = max(1, n // len(conds))
    for ci, (bg, r) in enumerate(conds):
        frames.append(render_condition(bg, r, n_frames=per, scale=scale, seed=config.seed + 77 + ci,
                                       degrade=config.degrade)[0])
    return np.concatenate(frames)


def model_file_id(path: str | Path) -> str:
    """A model file's identity for the condition cache: its name, size (bytes) and the first 16 hex digits of its
    SHA-256. The content, not the folder or the modification time: the same models run from another checkout (a
    worktree, a copied models folder) resume the cache, and a retrained file of the same name does not."""
    p = Path(path)
    return f"{p.name}:{p.stat().st_size}:{model_sha256(p)[:16]}"


def _model_ids(ests) -> dict[str, str]:
    """Per estimator, the ids (:func:`model_file_id`) of the model files it runs: the ECA's first, then the
    detectors'."""
    ids = {}
    for k, est in ests.items():
        paths = [est.detector.model_path] if hasattr(est, "detector") else []
        if hasattr(est, "eca"):
            paths = [est.eca.path] + [d.model_path for d in est.detectors.values()]
        ids[k] = ";".join(model_file_id(p) for p in paths)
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
        extra = f" RT-DETR {m['share']['rtdetr']:.2f}" if "share" in m else ""
        parts.append(f"{k} {m['rmse_px']:.3f}px/{m['ms_mean']:.2f}ms miss {m['miss_rate']:.2f}{extra}")
    log(f"  {name}: " + "; ".join(parts))


def check_targets(aggregates: Mapping[str, Any]) -> dict[str, Any]:
    """The issue's targets that a Table-1 run can check (each with its measured figure and pass/fail), for the
    hybrid (the paper's ECA; keys as they are) and, where they ran, the hybrid with the tracked ECA (the robust
    loop's; keys prefixed "tracked ECA: ") and the cascade (keys prefixed "cascade: "; its routing share is the
    share of frames RT-DETR runs on)."""
    t: dict[str, Any] = {}
    for k, prefix in (("hybrid", ""), ("hybrid_tracked", "tracked ECA: "), ("cascade", "cascade: ")):
        t.update({prefix + key: v for key, v in _targets_for(aggregates, k).items()})
    return t


def _routed(m: Mapping[str, Any]) -> float:
    """The share of frames sent to RT-DETR: the frames it ran on (cascade) or was picked for (hybrid)."""
    return float(m["ran_rtdetr"]) if "ran_rtdetr" in m else float(m["share"]["rtdetr"])


def _targets_for(aggregates: Mapping[str, Any], k: str) -> dict[str, Any]:
    t: dict[str, Any] = {}
    g = aggregates.get(CLEAN_GRASS)
    if g is not None and k in g["metrics"]:
        m = g["metrics"]
        h = m[k]
        t["clean grassland: hybrid RMSE <= 0.12 px"] = {"measured": h["rmse_px"], "pass": bool(h["rmse_px"] <= 0.12)}
        r = h["ms_mean"] / m["yolo"]["ms_mean"]
        t["clean grassland: hybrid ms <= 1.2x YOLOv10's"] = {"measured": r, "pass": bool(r <= 1.2)}
    d = aggregates.get(DEGRADED_SET)
    if d is not None and k in d["metrics"]:
        m = d["metrics"]
        h, y, r = m[k], m["yolo"], m["rtdetr"]
        # the better single model: the lower RMSE; one without an estimate (NaN) is never the better one
        better = min((("yolo", y), ("rtdetr", r)), key=lambda km: (not np.isfinite(km[1]["rmse_px"]), km[1]["rmse_px"]))
        best = better[1]["rmse_px"]
        t["degraded: hybrid RMSE <= the better single model's"] = {
            "measured": h["rmse_px"], "best_single": best, "pass": bool(h["rmse_px"] <= best)}
        diff = (d.get("bootstrap") or {}).get("diff", {}).get(f"{k}-{better[0]}")
        if diff is not None:
            t["degraded: hybrid RMSE <= the better single model's"]["difference_ci"] = {
                **diff, "level": d["bootstrap"]["level"], "n_boot": d["bootstrap"]["n_boot"]}
        gbest = min(y["gross_rate"], r["gross_rate"])
        t["degraded: hybrid gross-error rate <= the better single model's"] = {
            "measured": h["gross_rate"], "best_single": gbest, "pass": bool(h["gross_rate"] <= gbest)}
        fbest = min(y["fail_rate"], r["fail_rate"])
        t["degraded (also): hybrid miss-or-gross rate <= the better single model's"] = {
            "measured": h["fail_rate"], "best_single": fbest, "pass": bool(h["fail_rate"] <= fbest)}
        ratio = h["ms_mean"] / r["ms_mean"]
        t["degraded: hybrid ms <= 0.6x RT-DETR's"] = {"measured": ratio, "pass": bool(ratio <= 0.6)}
        s = _routed(h)
        mse_mix = (1 - s) * y["rmse_px"] ** 2 + s * r["rmse_px"] ** 2
        dom = bool(h["rmse_px"] <= r["rmse_px"] and h["ms_mean"] < r["ms_mean"]
                   and h["rmse_px"] <= y["rmse_px"] and h["rmse_px"] <= np.sqrt(mse_mix))
        t["degraded: hybrid dominates (RMSE <= both, faster than RT-DETR, below random routing at its share)"] = {
            "measured": [h["rmse_px"], h["ms_mean"]], "pass": dom}
        t["degraded: ECA sends 5-60 % of the frames to RT-DETR"] = {"measured": s, "pass": bool(0.05 <= s <= 0.60)}
    c = aggregates.get("all clean")
    if c is not None and k in c["metrics"]:
        s = _routed(c["metrics"][k])
        t["clean: ECA sends <= 5 % of the frames to RT-DETR"] = {"measured": s, "pass": bool(s <= 0.05)}
    return t


def _fmt(v, nd=3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{v:.{nd}f}"


def _signed(v, nd=3) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:+.{nd}f}"


def _pct(v) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"


def _table(metrics: Mapping[str, Any], estimators: Sequence[str]) -> list[str]:
    rows = ["| model | RMSE px (x / y) | miss | > 2 px | median px | p95 px | mean ms | p95 ms | "
            "ECA / pre / infer / post ms | to RT-DETR | ECA precision / recall |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in list(estimators) + ["oracle"]:
        if k not in metrics:
            continue
        m = metrics[k]
        st = m.get("ms_stage")
        stage = " / ".join(_fmt(st[s], 2) for s in ("eca", "pre", "infer", "post")) if st else "—"
        share = _pct(m["share"]["rtdetr"]) if "share" in m else ("0 %" if k == "yolo" else "100 %")
        if "ran_rtdetr" in m:
            share = f"{_pct(m['ran_rtdetr'])} ran, {share} used"
            if "fused" in m["share"]:
                share += f", {_pct(m['share']['fused'])} fused"
        pr = f"{_fmt(m['eca_precision'], 2)} / {_fmt(m['eca_recall'], 2)}" if "eca_precision" in m else "—"
        ms_p95 = _fmt(m.get("ms_p95"), 2) if "ms_p95" in m else "—"
        ms_mean = _fmt(m["ms_mean"], 2) + (" (sum)" if k == "oracle" else "")
        rows.append(f"| {ESTIMATOR_LABELS[k]} | {_fmt(m['rmse_px'])} ({_fmt(m.get('rmse_x_px'))} / "
                    f"{_fmt(m.get('rmse_y_px'))}) | {_pct(m['miss_rate'])} | {_pct(m['gross_rate'])} | "
                    f"{_fmt(m['median_px'])} | {_fmt(m['p95_px'])} | {ms_mean} | {ms_p95} | {stage} | {share} | "
                    f"{pr} |")
    return rows


def _prior_free_cell(m: Mapping[str, Any]) -> str:
    sh = f", {_pct(m['share']['rtdetr'])} RT-DETR" if "share" in m else ""
    if "share" in m and "fused" in m["share"]:  # both ran on every frame: say how many were fused
        sh = f", {_pct(m['share']['fused'])} fused"
    return (f"{_fmt(m['rmse_px'])} px, miss {_pct(m['miss_rate'])}, >2 px {_pct(m['gross_rate'])}, "
            f"{_fmt(m['ms_mean'], 2)} ms{sh}")


def _tracked_cell(m: Mapping[str, Any]) -> str:
    return (f"det {_pct(m['detection_rate'])}, {_fmt(m['rmse_px'])} px, >2 px {_pct(m['gross_rate'])}, "
            f"in-gate {_pct(m['in_gate_share'])}")


def _side_by_side(aggs: Mapping[str, Any], estimators: Sequence[str], block: str = "metrics",
                  cell: Callable[[Mapping[str, Any]], str] = _prior_free_cell) -> list[str]:
    """One row per model, one column group per regime: RMSE / miss / > 2 px / ms / to RT-DETR (prior-free), or
    what ``cell`` writes of another ``block`` (the tracked one: detection / RMSE / > 2 px / from the in-gate path)."""
    cols = [k for k in aggs if k.startswith("regime ") and block in aggs[k]]
    if not cols:
        return []
    head = "| model | " + " | ".join(md_cell(c.replace("regime ", "")) for c in cols) + " |"
    rows = [head, "|---|" + "---|" * len(cols)]
    for k in estimators:
        cells = []
        for c in cols:
            m = aggs[c][block].get(k)
            cells.append("—" if m is None else cell(m))
        rows.append(f"| {ESTIMATOR_LABELS[k]} | " + " | ".join(cells) + " |")
    return rows


def _tracked_table(tracked: Mapping[str, Any], metrics: Mapping[str, Any], estimators: Sequence[str]) -> list[str]:
    rows = ["| model | detection | miss | RMSE px | > 2 px | miss or > 2 px | from the in-gate path (RT-DETR boxes) | "
            "mean ms (x prior-free) | prior-free: miss / RMSE px |", "|---|---|---|---|---|---|---|---|---|"]
    for k in estimators:
        if k not in tracked:
            continue
        m, p = tracked[k], metrics.get(k, {})
        rows.append(f"| {ESTIMATOR_LABELS[k]} | {_pct(m['detection_rate'])} | {_pct(m['miss_rate'])} | "
                    f"{_fmt(m['rmse_px'])} | {_pct(m['gross_rate'])} | {_pct(m['fail_rate'])} | "
                    f"{_pct(m['in_gate_share'])} ({_pct(m['in_gate_rtdetr_share'])}) | {_fmt(m['ms_mean'], 2)} "
                    f"({_fmt(m['ms_ratio'], 2)}x) | {_pct(p.get('miss_rate'))} / {_fmt(p.get('rmse_px'))} |")
    return rows


def _tracked_markdown(results: Mapping[str, Any], estimators: Sequence[str]) -> list[str]:
    td = results.get("tracked_definition")
    if not td:
        return []
    aggs = results["aggregates"]
    L = ["## Tracked: the closed loop's in-gate rule with a prior near the truth", "",
         f"- rule: {td['text']}",
         "- detection: share of frames with an estimate under the rule; RMSE and > 2 px over those estimates; "
         "from the in-gate path: share of the estimates that are a weaker box found inside the gate (in brackets: "
         "the share of those that are RT-DETR's); ms: estimate() + the in-gate decode, and its ratio to the same "
         "model's prior-free ms in this run. The prior-free table above is unchanged by this block.", ""]
    L += ["### Regimes side by side", ""] + _side_by_side(aggs, estimators, "tracked", _tracked_cell) + [""]
    for name in (CLEAN_GRASS, DEGRADED_SET, "all clean", "all frames"):
        if name in aggs and "tracked" in aggs[name]:
            L += [f"### {name} ({aggs[name]['n_frames']} frames)", ""]
            L += _tracked_table(aggs[name]["tracked"], aggs[name]["metrics"], estimators) + [""]
    return L


def _bootstrap_markdown(b: Mapping[str, Any] | None) -> list[str]:
    """The RMSE confidence intervals of an aggregate (:func:`bootstrap_rmse`) as a table under its table: each
    run's interval, and its paired RMSE difference to each single model on the same resampled frames."""
    if not b or not b.get("rmse"):
        return []
    lvl = f"{100 * b['level']:.0f} %"
    diff = b.get("diff") or {}

    def cell(a: str, c: str) -> str:
        v = diff.get(f"{a}-{c}")
        return "—" if v is None else f"{_signed(v['diff'])} ({_signed(v['lo'])} to {_signed(v['hi'])})"

    L = [f"RMSE {lvl} confidence intervals (percentile bootstrap, {b['n_boot']} resamples of the frames within each "
         f"condition) and paired RMSE differences to each single model on the same resampled frames (px; an interval "
         f"that holds 0 does not tell the two apart on this set):", "",
         f"| model | RMSE {lvl} CI | minus YOLOv10's | minus RT-DETR's |", "|---|---|---|---|"]
    for k, (lo, hi) in b["rmse"].items():
        L.append(f"| {ESTIMATOR_LABELS.get(k, k)} | {_fmt(lo)}-{_fmt(hi)} | {cell(k, 'yolo')} | {cell(k, 'rtdetr')} |")
    return L + [""]


def table1_markdown(results: Mapping[str, Any]) -> str:
    """The Table-1 layout (Markdown) from :func:`run_evaluation`'s results."""
    cfg = results["config"]
    est = cfg["estimators"]
    aggs = results["aggregates"]
    L = ["# Table 1: perception accuracy and time, clean, degraded and occluded", "",
         f"- error: {results['error_definition']}",
         f"- time: {results['timing_definition']}",
         f"- frames: {cfg['n_frames']} per background and regime, robot uniform over the free map (sprite inside the "
         f"map, clear of the obstacle), seed {cfg['seed']}; camera model under every regime (--degrade): {cfg.get('degrade', 'clean')}; backgrounds {', '.join(cfg['backgrounds'])}; regimes "
         f"{', '.join(cfg['regimes'])} (sourceseek.perception.regimes; occlusion bubbles are test-time only)",
         f"- label (RT-DETR better, worth its cost): {results['oracle_rule']}",
         f"- machine: {results['machine']}", ""]
    if results.get("eca"):
        L += [f"- ECA: {results['eca'].get('path')} (threshold {results['eca'].get('threshold')})", ""]
    L += ["## Paper (their hardware, regime unstated)", "", "| model | RMSE px | ms/frame |", "|---|---|---|"]
    for k, v in results["paper_table1"].items():
        L.append(f"| {ESTIMATOR_LABELS[k]} | {v['rmse_px']} | {v['ms_mean']} |")
    L += ["", "## Regimes side by side (all backgrounds of the run)", ""] + _side_by_side(aggs, est) + [""]
    L += _tracked_markdown(results, est)
    for name in (CLEAN_GRASS, DEGRADED_SET, "all clean", "all frames"):
        if name in aggs:
            L += [f"## {name} ({aggs[name]['n_frames']} frames)", ""] + _table(aggs[name]["metrics"], est) + [""]
            L += _bootstrap_markdown(aggs[name].get("bootstrap"))
    for name in (DEGRADED_SET, "all clean"):
        sw = aggs.get(name, {}).get("threshold_sweep")
        if sw:
            L += [f"## ECA threshold sweep ({name})", "",
                  "Re-selection from the recorded ECA outputs and the single models' results on the same frames; "
                  "ms is estimated (mean ECA time + the picked model's measured time), not timed end to end. "
                  "Random routing: the RMSE of sending the same share to RT-DETR at random.", "",
                  "| threshold on p_rtdetr | to RT-DETR | RMSE px | random routing RMSE px | miss | > 2 px | "
                  "ms (est.) |", "|---|---|---|---|---|---|---|"]
            for r in sw:
                L.append(f"| {r['threshold']:.2f} | {_pct(r['share_rtdetr'])} | {_fmt(r['rmse_px'])} | "
                         f"{_fmt(r['random_routing_rmse_px'])} | {_pct(r['miss_rate'])} | {_pct(r['gross_rate'])} | "
                         f"{r['ms_estimated']:.2f} |")
            L += [""]
    for name in (DEGRADED_SET, "all clean"):
        sw = aggs.get(name, {}).get("cascade_sweep")
        if sw:
            L += [f"## Cascade threshold sweep ({name})", "",
                  "RT-DETR runs where YOLOv10 gives no estimate or its best box scores below the threshold "
                  "(1.01: every frame). From the single models' recorded results on the same frames; ms is "
                  "estimated (YOLOv10's + RT-DETR's on the escalated frames). Expected cost: mean error with a miss "
                  "(and any error above it) counted as the rule's miss error, plus the rule's px per ms x ms; the "
                  "lowest cost is in bold.", "",
                  "| escalate below | RT-DETR runs on | RMSE px | miss | > 2 px | miss or > 2 px | ms (est.) | "
                  "expected cost px |", "|---|---|---|---|---|---|---|---|"]
            best = min(r["expected_cost_px"] for r in sw)
            for r in sw:
                c = f"{r['expected_cost_px']:.4f}"
                L.append(f"| {r['escalate_below']:.2f} | {_pct(r['ran_rtdetr'])} | {_fmt(r['rmse_px'])} | "
                         f"{_pct(r['miss_rate'])} | {_pct(r['gross_rate'])} | {_pct(r['fail_rate'])} | "
                         f"{r['ms_estimated']:.2f} | {('**' + c + '**') if r['expected_cost_px'] == best else c} |")
            L += [""]
    rb = aggs.get(DEGRADED_SET, {}).get("routing_bound")
    if rb:
        L += [f"## What any selector could reach ({DEGRADED_SET})", "",
              "Truth-based routing (a reference, not deployable): frames go to RT-DETR in order of their benefit "
              "(a YOLOv10 miss RT-DETR finds, then the largest squared-error reduction, a YOLOv10 gross error RT-DETR "
              "misses counting as its whole squared error) while the estimated mean ms "
              f"stays within {rb['budget_of_rtdetr']:g}x RT-DETR's ({rb['budget_ms']:.2f} ms); the frame oracle "
              "routes every frame it helps, with no budget. If it meets a target the hybrid misses, the selector "
              "fails; if it does not, the detector pair does.", "",
              "| routing | to RT-DETR | RMSE px | miss | > 2 px | ms (est.) |", "|---|---|---|---|---|---|",
              f"| truth-based, within the budget | {_pct(rb['share_rtdetr'])} | {_fmt(rb['rmse_px'])} | "
              f"{_pct(rb['miss_rate'])} | {_pct(rb['gross_rate'])} | {rb['ms_estimated']:.2f} |",
              f"| frame oracle, no budget | {_pct(rb['frame_oracle_share_rtdetr'])} | "
              f"{_fmt(rb['frame_oracle_rmse_px'])} | {_pct(rb['frame_oracle_miss_rate'])} | "
              f"{_pct(rb['frame_oracle_gross_rate'])} | {rb['frame_oracle_ms_estimated']:.2f} |"]
        cr = aggs.get(DEGRADED_SET, {}).get("condition_routing") or {}
        for what, c in cr.items():
            for ver, label in (("in_sample_", "fitted on these frames"),
                               ("cross_fit_", f"cross-fitted, {c['folds']} folds")):
                L.append(f"| {what} known, {label} | {_pct(c[ver + 'share_rtdetr'])} | {_fmt(c[ver + 'rmse_px'])} | "
                         f"{_pct(c[ver + 'miss_rate'])} | {_pct(c[ver + 'gross_rate'])} | "
                         f"{c[ver + 'ms_estimated']:.2f} |")
        L += [""]
        if cr:
            L += ["The condition rows route whole conditions, as an ECA that recognises them perfectly would: "
                  "greedily, each step the condition that lowers the RMSE most, within the same budget and no more "
                  "misses than the worse single model (`condition_routing_bound`). Fitted on these frames, the "
                  "conditions' luck on them picks the conditions; cross-fitted, each frame is routed by the other "
                  "folds' "
                  "frames (a frame's fold: its index among its condition's frames), which is what a rule learnt "
                  "from other frames can expect. If the cross-fitted rows miss the RMSE target too, no ECA that "
                  "routes by camera condition meets it with this detector pair.", ""]
    bc = aggs.get(DEGRADED_SET, {}).get("error_by_confidence")
    if bc:
        L += [f"## Does YOLOv10's score tell where RT-DETR pays? ({DEGRADED_SET})", "",
              "Both detectors' RMSE on the frames where both have an estimate, by decile of YOLOv10's best-box "
              f"score; correlation of the score with YOLOv10's error: {bc[0]['corr_score_error']:.2f}.", "",
              "| YOLOv10 score | frames | YOLOv10 RMSE px | RT-DETR RMSE px |", "|---|---|---|---|"]
        for r in bc:
            L.append(f"| {r['score_from']:.3f}-{r['score_to']:.3f} | {r['n']} | {_fmt(r['yolo_rmse_px'])} | "
                     f"{_fmt(r['rtdetr_rmse_px'])} |")
        L += [""]
    if results.get("targets"):
        L += ["## Targets", "", "| target | measured | pass |", "|---|---|---|"]
        for k, v in results["targets"].items():
            meas = v["measured"]
            # rates as percentages with two decimals: one gross error in thousands of frames must not read 0.000
            f = (lambda x: f"{100 * x:.2f} %") if "rate" in k else _fmt  # noqa: E731
            meas_s = ", ".join(f(x) for x in meas) if isinstance(meas, list) else f(meas)
            if "best_single" in v:
                ci = v.get("difference_ci")
                ci_s = (f"; difference {_signed(ci['diff'])} px, {100 * ci['level']:.0f} % CI {_signed(ci['lo'])} to "
                        f"{_signed(ci['hi'])}" if ci else "")
                meas_s += f" (better single: {f(v['best_single'])}{ci_s})"
            L.append(f"| {k} | {meas_s} | {'yes' if v['pass'] else '**no**'} |")
        L += [""]
    if results.get("throughput"):
        L += ["## Throughput (frames/s, frames of every condition)", "", "| model | batch 1 | batched |",
              "|---|---|---|"]
        for k, v in results["throughput"].items():
            L.append(f"| {ESTIMATOR_LABELS[k]} | {v['frames_per_s_batch1']:.0f} | "
                     f"{v['frames_per_s_batched']:.0f} (batch {v['batch']}) |")
        L += [""]
    L += ["## Per regime", ""]
    for name, agg in aggs.items():
        if name.startswith("regime "):
            L += [f"### {name.replace('regime ', '')}", ""] + _table(agg["metrics"], est) + [""]
            if "tracked" in agg:
                L += ["Tracked:", ""] + _tracked_table(agg["tracked"], agg["metrics"], est) + [""]
    L += ["## Per condition", ""]
    for name, c in results["conditions"].items():
        L += [f"### {name}", ""] + _table(c["metrics"], est) + [""]
    return "\n".join(L)


def _write_per_frame(path: Path, per_cond: Mapping[str, Any], estimators: Sequence[str]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["condition", "regime", "frame", "x_px", "y_px"]
               + [f"{k}_{f}" for k in estimators for f in ("x_px", "y_px", "err_px", "model", "ms")])
    for name, c in per_cond.items():
        truth = c["truth"]
        errs = {k: position_errors_px(c["runs"][k]["pos"], truth) for k in estimators}
        for i in range(len(truth)):
            row = [name, c["regime"], i, f"{truth[i, 0]:.4f}", f"{truth[i, 1]:.4f}"]
            for k in estimators:
                r = c["runs"][k]
                row += [f"{r['pos'][i, 0]:.4f}", f"{r['pos'][i, 1]:.4f}",
                        f"{errs[k][i]:.4f}" if np.isfinite(errs[k][i]) else "miss", r["model"][i],
                        f"{r['ms_total'][i]:.3f}"]
            w.writerow(row)
    atomic_write_text(path, buf.getvalue())


def _plot_error_vs_position(path: Path, runs: Mapping[str, Any], truth: np.ndarray, estimators: Sequence[str]):
    from matplotlib.colors import LogNorm

    ks = [k for k in estimators if k in runs]
    fig = new_figure((7, 2.6 * len(ks)), constrained_layout=True)  # bare: no matplotlib backend is touched
    axes = fig.subplots(len(ks), 1, sharex=True)
    axes = np.atleast_1d(axes)
    norm = LogNorm(vmin=0.02, vmax=5.0)
    sc = None
    for ax, k in zip(axes, ks):
        err = position_errors_px(runs[k]["pos"], truth)
        ok = np.isfinite(err)
        sc = ax.scatter(truth[ok, 0], truth[ok, 1], c=np.clip(err[ok], 0.02, 5.0), s=6, cmap="viridis", norm=norm)
        ax.scatter(truth[~ok, 0], truth[~ok, 1], marker="x", c="red", s=14, label=f"miss ({(~ok).sum()})")
        rmse = np.sqrt(np.mean(err[ok] ** 2)) if ok.any() else float("nan")
        # two lines: on one, the longest labels ran past the axes into the colour bar
        ax.set_title(f"{ESTIMATOR_LABELS[k]}\nRMSE {rmse:.3f} px over {ok.sum()} estimates", fontsize=9)
        ax.set_xlim(0, 100)
        ax.set_ylim(60, 0)
        ax.set_aspect("equal")
        ax.set_ylabel("y (px)")
        if (~ok).any():
            ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("x (px)")
    if sc is not None:
        # a bar about 0.2 in wide whatever the panel count (matplotlib's aspect 20 made it 0.8 in beside 6 panels)
        fig.colorbar(sc, ax=list(axes), label="position error (px, log)", aspect=12 * len(ks))
    atomic_save_figure(fig, path)


def _plot_accuracy_vs_time(path: Path, aggs: Mapping[str, Any]) -> None:
    """The accuracy/time plane: the single models, the hybrid, its threshold sweep and random routing, the
    cascade and its escalate-below sweep."""
    sets = [n for n in (DEGRADED_SET, "all clean") if aggs.get(n, {}).get("threshold_sweep")]
    if not sets:
        return
    fig = new_figure((5.2 * len(sets), 7), constrained_layout=True)  # bare: no matplotlib backend is touched
    axes = fig.subplots(2, len(sets), squeeze=False)
    for j, name in enumerate(sets):
        m, sw = aggs[name]["metrics"], aggs[name]["threshold_sweep"]
        ms = [r["ms_estimated"] for r in sw]
        for i, (key, lab) in enumerate((("rmse_px", "RMSE (px, over estimates)"),
                                        ("fail_rate", "miss or > 2 px (share of frames)"))):
            ax = axes[i, j]
            ax.plot(ms, [r[key] for r in sw], "-", color="0.5", marker=".", label="hybrid, ECA threshold sweep")
            csw = aggs[name].get("cascade_sweep") or []
            if csw:
                ax.plot([r["ms_estimated"] for r in csw], [r[key] for r in csw], "--", color="tab:purple",
                        marker=".", label="cascade, escalate-below sweep")
            if key == "rmse_px":
                ax.plot(ms, [r["random_routing_rmse_px"] for r in sw], ":", color="0.6",
                        label="random routing, same share")
            for k, c, mk in (("yolo", "tab:blue", "s"), ("rtdetr", "tab:green", "^"), ("hybrid", "tab:red", "o"),
                             ("hybrid_tracked", "tab:brown", "v"), ("cascade", "tab:purple", "D"),
                             ("fused", "tab:orange", "P")):
                if k in m:
                    ax.plot(m[k]["ms_mean"], m[k][key], mk, color=c, ms=8, label=ESTIMATOR_LABELS[k])
            ax.set_xlabel("ms per frame (batch 1)")
            ax.set_ylabel(lab)
            ax.set_title(name, fontsize=9)
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    atomic_save_figure(fig, path)
