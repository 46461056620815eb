"""The Environmental Complexity Adapter (ECA), offline: labels, training frames, training, ONNX export, model card.

The runtime half (the architecture, the served model) is :mod:`sourceseek.perception.eca`; this
module may import ``sourceseek.world`` (it renders the training frames) and runs the estimators of
:mod:`sourceseek.perception.estimators` for the labels.

**Labels: benefit against cost (the oracle, :class:`OracleRule`).** For each training frame with
known robot position p (map px), both detectors run and their Euclidean position errors e_yolo,
e_rtdetr (px) and their times are measured. A miss (no estimate, or an off-map one) counts as an
error of ``miss_equivalent_px`` (2 px, the gross-error threshold: in the closed loop a miss is
bridged by dead reckoning, so it is better than a wrong estimate far away, but no better than a
gross error). The label is RT-DETR iff its benefit is worth its cost:

    e_yolo - e_rtdetr > px_per_ms * extra_ms

where ``extra_ms`` is RT-DETR's extra time per frame over YOLOv10 (measured while labelling) and
``px_per_ms`` what a millisecond is worth: by default the paper's own Table 1 trade, 0.016 px/ms
(:data:`PAPER_PX_PER_MS`), so with RT-DETR ~5.5 ms slower the margin is ~0.09 px. By default the benefit
is its **expected** value over the frame's camera condition (degradation, level, occlusion: the mean over
the training frames of that condition, ``expected_over = "condition"``), so every frame of a condition
where RT-DETR pays on average is labelled RT-DETR and the luck of two detectors on one frame makes no
label; ``expected_over = "frame"`` uses each frame's own errors (the rule before 2026-12-20, with 0.05 px/ms).

**Frames.** Half clean, half through the world's camera model (:mod:`sourceseek.perception.regimes`):
one effect (motion blur, defocus, sensor noise, low light, contrast, haze, glare, JPEG, shadow or
haze band) or all of them at once, at a level between 0 and the harsh preset's, so the ECA sees
where each degradation starts to matter; occlusions are test-time only, as in the paper.

Torch is imported only inside the training and export functions (the ``[train]`` extra).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from sourceseek.config import PAPER_BACKGROUNDS
from sourceseek.io import atomic_save_npz, atomic_write_json, atomic_write_text, atomic_write_with, md_cell
from sourceseek.perception.eca import (ECA_CLASSES, N_FRAME_STATS, EcaArch, EcaError, EcaModel, build_torch_eca,
                                       default_eca_arch, default_eca_path)
from sourceseek.perception.train_options import EcaTrainOptions, build_options

__all__ = [
    "OracleRule",
    "EcaTrainResult",
    "EcaTrainOptions",
    "oracle_labels",
    "condition_labels",
    "condition_keys",
    "routing_sweep",
    "label_holdout_check",
    "benefit_px",
    "position_errors_px",
    "export_eca_onnx",
    "train_eca",
    "EcaFrames",
    "render_eca_frames",
    "detector_positions",
    "default_occlusion",
    "default_training_backgrounds",
    "paper_backgrounds",
    "make_camera",
    "eca_model_card",
    "ECA_RENDER_SEED_OFFSET",
    "PAPER_PX_PER_MS",
    "TRACKED_GATE_PX",
    "tracked_estimate",
    "tracked_priors",
]

ECA_RENDER_SEED_OFFSET = 7_000_000
PAPER_PX_PER_MS = round((0.53 - 0.11) / (40.52 - 14.33), 3)
"""0.016 px/ms: the paper's Table 1 exchange rate between the two detectors, (YOLOv10's RMSE - RT-DETR's) /
(RT-DETR's ms - YOLOv10's) = 0.42 px / 26.19 ms, i.e. the price at which its RT-DETR breaks even with its YOLOv10."""
TRACKED_LABEL_SEED_OFFSET = 9_100
"""Added to ``train_eca``'s seed for the labelling frames' priors (``OracleRule.tracked_score``)."""
RARE_CONDITIONS = ("effect", "frame")
"""How a camera condition with too few labelling frames is labelled (:attr:`OracleRule.rare_conditions`)."""
EXPECTED_OVER = ("frame", "condition")
"""What the label's benefit is averaged over (:attr:`OracleRule.expected_over`)."""
"""Added to ``train_eca``'s seed for the frames it renders, so they never repeat a dataset export's."""


# --------------------------------------------------------------------------- oracle labels


@dataclass(frozen=True)
class OracleRule:
    """The per-frame benefit-against-cost label (see the module docstring).

    miss_equivalent_px: the error a miss (no or off-map estimate) counts as (px).
    px_per_ms: what one millisecond of extra computation is worth, in px of position error; default
    :data:`PAPER_PX_PER_MS`, the price the paper's Table 1 puts on RT-DETR's accuracy (0.016 px/ms; until
    2026-12-20 the default was 0.05, at which our RT-DETR is never worth its time).
    extra_ms: RT-DETR's extra time per frame over YOLOv10 (ms); None: measured when labelling.
    RT-DETR iff e_yolo - e_rtdetr > px_per_ms * extra_ms.
    expected_over: "frame" (the benefit is each frame's own e_yolo - e_rtdetr) or "condition" (its
    expected value: the mean over the labelling frames of the same camera condition, i.e. degradation,
    level and occlusion, so that every frame of a condition where RT-DETR is worth its cost on average is
    labelled RT-DETR, and the per-frame luck of two detectors on one frame makes no label);
    min_condition_frames: a condition with fewer labelling frames is labelled as ``rare_conditions`` says;
    rare_conditions: "effect" (the mean over every level of the same degradation and occlusion, when those have
    ``min_condition_frames`` or more; else the frame's own) or "frame" (the frame's own errors: the rule before
    2026-12-20 evening, which left a rare condition's frames with labels of single-frame luck).
    tracked_score: None (default: the prior-free errors, each detector's own estimate) or, as the loop's
    ``gate_score``, a fraction in (0, 1] of each detector's calibrated score threshold (an absolute box score with
    ``tracked_relative=False``): each detector's error under the closed loop's in-gate rule instead (Table 1's tracked block,
    :func:`tracked_estimate`): its estimate where within the robust loop's gate
    (``LoopConfig().gate_px``) of a prior drawn at ``truth + N(0, tracked_prior_px^2)`` per axis, else its best
    box scoring at least that inside the gate, else a miss (counted as ``miss_equivalent_px``), so
    a condition where RT-DETR finds the robot near the prior far more often is labelled RT-DETR.
    tracked_prior_px: that prior's spread (map px, >= 0; default 1.0). tracked_relative: see tracked_score.
    """

    miss_equivalent_px: float = 2.0
    px_per_ms: float = PAPER_PX_PER_MS
    extra_ms: float | None = None
    expected_over: str = "condition"
    min_condition_frames: int = 20
    rare_conditions: str = "effect"
    tracked_score: float | None = None
    tracked_prior_px: float = 1.0
    tracked_relative: bool = True

    def __post_init__(self):
        ts = self.tracked_score
        if ts is not None:
            try:
                ts = float(ts) if not isinstance(ts, bool) else float("nan")
            except (TypeError, ValueError):
                ts = float("nan")
            if not 0.0 < ts <= 1.0:
                raise EcaError(f"OracleRule.tracked_score: must be in (0, 1] or None, got "
                               f"{self.tracked_score!r}. Fix: e.g. 0.5 (x each detector's calibrated threshold, as "
                               f"the loop's gate_score), or None for the prior-free errors")
            object.__setattr__(self, "tracked_score", ts)
        if self.expected_over not in EXPECTED_OVER:
            raise EcaError(f"OracleRule.expected_over: {self.expected_over!r} is not one of {', '.join(EXPECTED_OVER)}. "
                           f"Fix: 'frame' (each frame's own errors) or 'condition' (the mean over the frames of its "
                           f"camera condition)")
        if self.rare_conditions not in RARE_CONDITIONS:
            raise EcaError(f"OracleRule.rare_conditions: {self.rare_conditions!r} is not one of "
                           f"{', '.join(RARE_CONDITIONS)}. Fix: 'effect' (the degradation's mean over its levels) or "
                           f"'frame' (the frame's own errors)")
        m = self.min_condition_frames
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or int(m) < 1:
            raise EcaError(f"OracleRule.min_condition_frames: must be an integer >= 1, got {m!r}. Fix: e.g. 20")
        object.__setattr__(self, "min_condition_frames", int(m))
        for name in ("miss_equivalent_px", "px_per_ms", "tracked_prior_px") + (
                ("extra_ms",) if self.extra_ms is not None else ()):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                v = float("nan")
            if not math.isfinite(v) or v < 0:
                raise EcaError(f"OracleRule.{name}: must be a finite number >= 0, got {getattr(self, name)!r}. "
                               f"Fix: pass e.g. " + {"miss_equivalent_px": "2.0 (px)", "px_per_ms": "0.05 (px/ms)",
                                                     "extra_ms": "6.0 (ms)", "tracked_prior_px": "1.0 (px)"}[name])
            object.__setattr__(self, name, v)

    def margin_px(self, extra_ms: float | None = None) -> float:
        """The error reduction (px) RT-DETR must bring to be worth ``extra_ms`` (default: the rule's)."""
        ms = self.extra_ms if extra_ms is None else float(extra_ms)
        if ms is None:
            raise EcaError("OracleRule.margin_px: extra_ms unknown. Fix: pass the measured extra ms of RT-DETR")
        return self.px_per_ms * max(ms, 0.0)

    def with_extra_ms(self, extra_ms: float) -> "OracleRule":
        return dataclasses.replace(self, extra_ms=float(extra_ms))

    def describe(self) -> str:
        ms = f"{self.extra_ms:.2f} ms" if self.extra_ms is not None else "extra_ms (measured)"
        m = f" = {self.margin_px():.3f} px" if self.extra_ms is not None else ""
        what = ("e_yolo - e_rtdetr" if self.expected_over == "frame" else
                f"the mean of e_yolo - e_rtdetr over the frame's camera condition (degradation, level, occlusion; "
                f"conditions with fewer than {self.min_condition_frames} labelling frames: "
                + ("the mean over every level of the same degradation, or where that too has fewer, the frame's own)"
                   if self.rare_conditions == "effect" else "the frame's own)"))
        trk = ("" if self.tracked_score is None else
               f"; errors under the closed loop's in-gate rule (prior = truth + N(0, {self.tracked_prior_px:g}^2 px^2), "
               f"the robust loop's gate, in-gate score {self.tracked_score:g}"
               f"{' x each detector' + chr(39) + 's calibrated threshold' if self.tracked_relative else ''})")
        return (f"RT-DETR iff {what} > {self.px_per_ms:g} px/ms x {ms}{m}, a miss counting as an error "
                f"of {self.miss_equivalent_px:g} px{trk}; otherwise YOLOv10")

    def tracked(self, truth_px: np.ndarray, seed: int) -> "tuple[np.ndarray, float, float, bool] | None":
        """For :func:`detector_positions`: (priors, gate radius px, in-gate score, relative) of frames at
        ``truth_px``, the priors drawn from ``seed``; None for the prior-free rule."""
        if self.tracked_score is None:
            return None
        return (tracked_priors(truth_px, self.tracked_prior_px, seed), TRACKED_GATE_PX, self.tracked_score,
                bool(self.tracked_relative))


# --------------------------------------------------------------------------- tracked errors (the loop's in-gate rule)
# Table 1's tracked block (perception.evaluate) and the tracked labels (OracleRule.tracked_score) share these.


def _robust_gate_px() -> float:
    from sourceseek.loopconfig import LoopConfig

    return float(LoopConfig().gate_px)


TRACKED_GATE_PX = _robust_gate_px()
"""The tracked block's radius (map px): the robust loop's innovation gate, ``LoopConfig().gate_px``."""


def tracked_priors(truth: np.ndarray, sigma_px: float, seed: int) -> np.ndarray:
    """(N, 2) priors for the tracked block: ``truth + N(0, sigma_px^2)`` per axis, from ``seed``."""
    truth = np.asarray(truth, float).reshape(-1, 2)
    return truth + np.random.default_rng(seed).normal(0.0, float(sigma_px), truth.shape)


TRACKED_NONE, TRACKED_NORMAL, TRACKED_IN_GATE = 0, 1, 2
"""Where a tracked estimate came from: none, the frame's own estimate (inside the gate), the in-gate path."""


def tracked_estimate(estimator, result, prior_px, radius_px: float, min_score: float, relative: bool = True):
    """The closed loop's rule for one frame, right after ``result = estimator.estimate(image)`` (the per-frame
    path): ``result``'s estimate if its position lies within ``radius_px`` (inclusive, as the loop's gate) of
    ``prior_px``; else :func:`~sourceseek.perception.estimators.in_gate_estimate` (a box scoring at least
    ``min_score`` inside the gate: with ``relative``, as the loop's ``gate_score``, that fraction of each
    detector's calibrated threshold; else an absolute score); else none. Returns (position (2,) or None, source: :data:`TRACKED_NONE` /
    :data:`TRACKED_NORMAL` / :data:`TRACKED_IN_GATE`, model, box score, ms of the in-gate call (0 where it was
    not needed))."""
    from sourceseek.perception.estimators import in_gate_estimate

    prior = np.asarray(prior_px, float).reshape(2)
    pos = result.position_px
    if pos is not None and float(np.hypot(*(np.asarray(pos, float) - prior))) <= float(radius_px):
        return np.asarray(pos, float), TRACKED_NORMAL, result.model, float(result.confidence), 0.0
    t0 = time.perf_counter()
    g = in_gate_estimate(estimator, prior, radius_px, min_score, relative=relative)
    ms = (time.perf_counter() - t0) * 1e3
    if g is None:
        return None, TRACKED_NONE, "", 0.0, ms
    return np.asarray(g.position_px, float), TRACKED_IN_GATE, g.model, float(g.confidence), ms


def position_errors_px(estimates_px: np.ndarray, truth_px: np.ndarray) -> np.ndarray:
    """Euclidean errors (px) of (N, 2) estimates against (N, 2) truth; NaN rows (no estimate) give +inf."""
    est = np.asarray(estimates_px, dtype=float).reshape(-1, 2)
    tru = np.asarray(truth_px, dtype=float).reshape(-1, 2)
    err = np.hypot(est[:, 0] - tru[:, 0], est[:, 1] - tru[:, 1])
    err[~np.isfinite(err)] = np.inf
    return err


def oracle_labels(err_yolo_px: np.ndarray, err_rtdetr_px: np.ndarray, rule: OracleRule = OracleRule(extra_ms=6.0),
                  *, extra_ms: float | None = None) -> np.ndarray:
    """Oracle labels (0 = YOLOv10, 1 = RT-DETR) from both detectors' errors (px; inf = no estimate):
    RT-DETR iff ``e_yolo - e_rtdetr > rule.margin_px(extra_ms)``, misses counted as ``miss_equivalent_px``."""
    ey = np.asarray(err_yolo_px, dtype=float)
    er = np.asarray(err_rtdetr_px, dtype=float)
    if ey.shape != er.shape:
        raise EcaError(f"oracle_labels: error arrays differ in shape {ey.shape} vs {er.shape}")
    return (benefit_px(ey, er, rule) > rule.margin_px(extra_ms)).astype(np.int64)


def condition_labels(err_yolo_px: np.ndarray, err_rtdetr_px: np.ndarray, conditions: Sequence[str],
                     rule: OracleRule, *, fit_idx: np.ndarray | None = None
                     ) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """Labels from the *expected* benefit per camera condition (``rule.expected_over == "condition"``).

    ``conditions``: one key per frame (e.g. ``"noise@2"``); the mean benefit of a condition is taken over
    its frames among ``fit_idx`` (default: all; pass the training split so the held-out frames do not
    label themselves) and every frame of that condition gets label 1 iff it exceeds ``rule.margin_px()``.
    A condition with fewer than ``rule.min_condition_frames`` fitting frames keeps per-frame labels.
    Returns the labels and one record per condition (key, n, mean benefit px, label or None = per frame)."""
    cond = np.asarray(conditions, dtype=str)
    b = benefit_px(err_yolo_px, err_rtdetr_px, rule)
    if cond.shape != b.shape:
        raise EcaError(f"condition_labels: {cond.shape[0]} condition keys for {b.shape[0]} frames")
    fit = np.zeros(len(b), dtype=bool)
    fit[np.arange(len(b)) if fit_idx is None else np.asarray(fit_idx, dtype=int)] = True
    margin = rule.margin_px()
    labels = (b > margin).astype(np.int64)  # per frame, kept where a condition has too few frames
    effect = np.array([_effect_of(c) for c in cond.tolist()], dtype=str)
    table = []
    for key in sorted(set(cond.tolist())):
        m = cond == key
        n_fit = int((m & fit).sum())
        mean = float(b[m & fit].mean()) if n_fit else float("nan")
        lab, source = None, None
        if n_fit >= rule.min_condition_frames:
            lab, source = int(mean > margin), "condition"
        elif rule.rare_conditions == "effect":
            me = (effect == _effect_of(key)) & fit
            if int(me.sum()) >= rule.min_condition_frames:
                lab, source = int(float(b[me].mean()) > margin), "effect"
        if lab is not None:
            labels[m] = lab
        table.append({"condition": key, "n": n_fit, "mean_benefit_px": mean, "label": lab, "label_from": source})
    return labels, table


def _effect_of(condition: str) -> str:
    """``"noise@1.5+occluded"`` -> ``"noise+occluded"``: the degradation without its level."""
    occl = condition.endswith("+occluded")
    return condition.split("@")[0].replace("+occluded", "") + ("+occluded" if occl else "")


def condition_keys(degradation: Sequence[str], level: Sequence[float], occluded: Sequence[bool]) -> np.ndarray:
    """The camera condition of each frame: ``"clean"``, ``"noise@1.5"``, ``"all@2+occluded"``, ..."""
    return np.array([f"{d or 'clean'}{'' if not d else f'@{float(lv):g}'}{'+occluded' if o else ''}"
                     for d, lv, o in zip(degradation, level, occluded)])


def benefit_px(err_yolo_px: np.ndarray, err_rtdetr_px: np.ndarray, rule: OracleRule = OracleRule()) -> np.ndarray:
    """e_yolo - e_rtdetr per frame (px), a miss counted as ``rule.miss_equivalent_px``."""
    ey = np.asarray(err_yolo_px, dtype=float)
    er = np.asarray(err_rtdetr_px, dtype=float)
    ey = np.where(np.isfinite(ey), ey, rule.miss_equivalent_px)
    er = np.where(np.isfinite(er), er, rule.miss_equivalent_px)
    return ey - er


# --------------------------------------------------------------------------- ONNX export


def export_eca_onnx(model, path: str | Path, *, threshold: float = 0.5, extra_info: Mapping[str, Any] | None = None
                    ) -> Path:
    """Export a torch ECA to ONNX (softmax included, dynamic batch), with its architecture,
    threshold and ``extra_info`` stored as JSON metadata ``sourceseek_eca``. Written atomically."""
    import onnx
    import torch

    arch: EcaArch = model.arch

    class WithSoftmax(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, frames):
            return torch.softmax(self.inner(frames), dim=1)

    wrapped = WithSoftmax(model).eval()
    dummy = torch.zeros((1, arch.frame_hw[0], arch.frame_hw[1], 3), dtype=torch.uint8)

    def write(tmp: Path):
        torch.onnx.export(wrapped, (dummy,), str(tmp), input_names=["frames"], output_names=["probs"],
                          dynamic_axes={"frames": {0: "batch"}, "probs": {0: "batch"}}, opset_version=17,
                          dynamo=False)
        m = onnx.load(str(tmp))
        info = {"arch": arch.to_dict(), "threshold": float(threshold), "classes": list(ECA_CLASSES),
                "input": "uint8 frames (N, H, W, 3) as rendered", "output": "softmax (N, 2): [p_yolo, p_rtdetr]"}
        info.update(dict(extra_info or {}))
        entry = m.metadata_props.add()
        entry.key = "sourceseek_eca"
        entry.value = json.dumps(info)
        onnx.save(m, str(tmp))

    with_suffix = Path(path)
    return atomic_write_with(with_suffix, write)


# --------------------------------------------------------------------------- link to the world renderer


def default_occlusion():
    """The test-time occlusion: the world's default :class:`OcclusionSpec` (3 translucent bubbles)."""
    from sourceseek.world.disturbances import OcclusionSpec

    return OcclusionSpec()


def paper_backgrounds() -> list[str]:
    """The paper's four backgrounds, as far as they are shipped."""
    from sourceseek.world.background import list_backgrounds

    have = set(list_backgrounds())
    return [b for b in PAPER_BACKGROUNDS if b in have]


def _scenario():
    from sourceseek.world.scenario import paper_scenario

    return paper_scenario()


def make_camera(scenario, *, background: str, scale: int, noise=None, occlusion=None, seed: int = 0, degrade=None):
    """A world camera (see ``sourceseek.world``): ``render(p_px, frame_index)`` -> uint8 frame;
    ``degrade``: a world ``CameraModel`` or None."""
    from sourceseek.world.render import Camera

    return Camera(scenario, background=background, scale=scale, occlusion=occlusion, noise=noise, seed=seed,
                  degrade=degrade)


# --------------------------------------------------------------------------- training data


@dataclass(frozen=True)
class EcaFrames:
    """Frames for ECA training/evaluation: uint8 frames (N, H, W, 3), true positions (N, 2) map px,
    background name, degradation name ("" = clean; :mod:`~sourceseek.perception.regimes`) and level
    (0 = clean .. 2 = harsh) per frame, and whether occlusion bubbles were on."""

    frames: np.ndarray
    positions_px: np.ndarray
    backgrounds: np.ndarray
    degradation: np.ndarray
    level: np.ndarray
    occluded: np.ndarray

    @property
    def noisy(self) -> np.ndarray:
        """Frames with a camera degradation."""
        return self.degradation != ""


def render_eca_frames(n_frames: int, *, backgrounds: Sequence[str], scale: int, seed: int,
                      degraded_fraction: float = 0.5, max_level: float = 2.0, occlusion_fraction: float = 0.0,
                      progress: Callable[[int], None] | None = None) -> EcaFrames:
    """Render ``n_frames`` camera frames at positions uniform over the free map (sprite inside the
    map, clear of the obstacle: ``world.free_map_positions``), cycling through ``backgrounds``; a
    ``degraded_fraction`` of them with one degradation of :mod:`~sourceseek.perception.regimes` at
    a level of the training grid up to ``max_level`` (the effect "all" = every effect at once, i.e. the
    camera model's presets and the levels between them), an ``occlusion_fraction`` with occluders.
    Deterministic given ``seed``."""
    from sourceseek.perception.regimes import degradation_text, random_degradation, regime_model
    from sourceseek.world.sampling import free_map_positions

    rng = np.random.default_rng(seed)
    scen = _scenario()
    positions = free_map_positions(scen, int(n_frames), np.random.default_rng([seed, 1]))
    frames, bgs, degs, levels, occl = [], [], [], [], []
    cameras: dict[tuple[str, str, float, bool], Any] = {}
    for i in range(int(n_frames)):
        bg = backgrounds[i % len(backgrounds)]
        deg, level = random_degradation(rng, max_level=max_level) if rng.random() < degraded_fraction else ("", 0.0)
        is_occl = bool(rng.random() < occlusion_fraction)
        key = (bg, deg, level, is_occl)
        if key not in cameras:
            text = degradation_text(deg, level) if deg else "clean"
            model = regime_model(text if text else "clean", pool_size=16)
            cameras[key] = make_camera(scen, background=bg, scale=scale,
                                       occlusion=default_occlusion() if is_occl else None,
                                       degrade=None if model.is_identity else model,
                                       seed=seed * 7919 + len(cameras))
        frames.append(cameras[key].render(positions[i], frame_index=i))
        bgs.append(bg)
        degs.append(deg)
        levels.append(level)
        occl.append(is_occl)
        if progress is not None:
            progress(1)
    return EcaFrames(np.stack(frames), np.asarray(positions, dtype=float), np.array(bgs), np.array(degs, dtype=str),
                     np.array(levels, dtype=float), np.array(occl))


def detector_positions(detector_name: str, frames: np.ndarray, *, models_dir: str | Path | None = None,
                       threads: int = 1, progress: Callable[[int], None] | None = None,
                       with_ms: bool = False, tracked: "tuple[np.ndarray, float, float, bool] | None" = None):
    """Run one detector (through the same estimator code path as the closed loop) on every frame;
    (N, 2) estimates in map px, NaN where there is no estimate; with ``with_ms`` also the (N,)
    wall-clock ms of each ``estimate()`` call. ``tracked``: (priors (N, 2), gate radius px, in-gate score, relative):
    the estimates under the closed loop's in-gate rule instead (:func:`tracked_estimate`;
    the ms stay those of ``estimate()``)."""
    from sourceseek.perception.estimators import load_estimator

    est = load_estimator(detector_name, models_dir=models_dir, threads=threads)
    out = np.full((len(frames), 2), np.nan)
    ms = np.zeros(len(frames))
    for f in frames[:3]:  # warm-up
        est.estimate(f)
    for i, f in enumerate(frames):
        r = est.estimate(f)
        ms[i] = r.timings_ms.get("total", 0.0)
        pos = r.position_px
        if tracked is not None:
            pos = tracked_estimate(est, r, tracked[0][i], *tracked[1:])[0]
        if pos is not None:
            out[i] = pos
        if progress is not None:
            progress(1)
    return (out, ms) if with_ms else out


# --------------------------------------------------------------------------- training


@dataclass(frozen=True)
class EcaTrainResult:
    """What :func:`train_eca` produced: the ONNX file, the model card and the metrics."""

    onnx_path: Path
    card_path: Path
    metrics: dict[str, Any]


def _progress_bar(enabled: bool):
    """A rich progress context, or a no-op one."""
    if not enabled:
        class _Null:
            def __enter__(self):
                return self

            def __exit__(self, *a):
                return False

            def add_task(self, *a, **k):
                return 0

            def update(self, *a, **k):
                pass

        return _Null()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())


_LEGACY_NOISE_COLUMNS = ("noise_gaussian_std", "noise_salt_pepper", "noise_blur_sigma_px")


@functools.lru_cache(maxsize=256)
def _camera_text_degrades(text: str) -> bool:
    """Whether the camera-model ``text`` has an image effect (parsed once per distinct text: a dataset holds few;
    a ConfigError for bad text is raised again on each call, not cached)."""
    from sourceseek.world.camera_model import parse_degrade

    return parse_degrade(text, field_name="camera_model").has_image_effects


def _manifest_row_noisy(row: Mapping[str, str], manifest: Path) -> bool:
    """Whether a ``manifest.csv`` row's image is degraded: its ``camera_model`` (the frame's camera-model text,
    ``none`` for none) has an effect other than occlusion bubbles (``CameraModel.has_image_effects``, the rule of
    ``regimes.is_degraded``), or a legacy ``noise_*`` setting is > 0. A noise column that is NaN was not computed
    because a camera model degraded the image (``world.dataset``), so it counts as degraded, not as 0."""
    from sourceseek.errors import ConfigError

    cam = (row.get("camera_model") or "none").strip()
    if cam not in ("", "none"):
        try:
            if _camera_text_degrades(cam):
                return True
        except ConfigError as exc:
            raise EcaError(f"{manifest}: camera_model {cam!r} of {row.get('file')!r} is no camera-model text "
                           f"({exc.problem}). Fix: re-export the dataset with `sourceseek dataset`") from None
    for k in _LEGACY_NOISE_COLUMNS:
        v = (row.get(k) or "").strip()
        if not v:
            continue
        try:
            f = float(v)
        except ValueError:
            raise EcaError(f"{manifest}: {k} {v!r} of {row.get('file')!r} is not a number. "
                           f"Fix: re-export the dataset with `sourceseek dataset`") from None
        if math.isnan(f) or f > 0:
            return True
    return False


def _load_dataset_dir(dataset_dir: Path, max_frames: int | None,
                      splits: Sequence[str] = ("val", "test")) -> EcaFrames:
    """Frames from a ``sourceseek dataset`` export (``manifest.csv``: file, split, x_px, y_px, background,
    camera_model, noise_*, n_bubbles; a frame is degraded, "dataset_noise", by :func:`_manifest_row_noisy`). Only the rows of ``splits`` are used (default: the val/test images, which the
    detectors did not train on, so their errors are honest)."""
    import csv

    from PIL import Image

    manifest = dataset_dir / "manifest.csv"
    if not manifest.is_file():
        raise EcaError(f"{dataset_dir}: no manifest.csv. Fix: pass a folder written by `sourceseek dataset`, "
                       f"or leave data out to render frames on the fly")
    with manifest.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise EcaError(f"{manifest} has no rows. Fix: export a non-empty dataset")
    for need in ("file", "x_px", "y_px"):
        if need not in rows[0]:
            raise EcaError(f"{manifest}: column {need!r} missing (have {list(rows[0])}). Fix: re-export the dataset")
    if "split" in rows[0] and splits:
        rows = [r for r in rows if r["split"] in splits]
        if not rows:
            raise EcaError(f"{manifest}: no rows in splits {list(splits)}. Fix: export with val/test splits")
    if max_frames is not None:
        rows = rows[: int(max_frames)]
    frames, pos, bgs, noisy, occl = [], [], [], [], []
    for r in rows:
        p = Path(r["file"])
        if not p.is_absolute():
            p = dataset_dir / p
        with Image.open(p) as im:
            frames.append(np.asarray(im.convert("RGB"), dtype=np.uint8))
        pos.append((float(r["x_px"]), float(r["y_px"])))
        bgs.append(r.get("background", ""))
        noisy.append(_manifest_row_noisy(r, manifest))
        occl.append(float(r.get("n_bubbles") or 0) > 0)
    noisy = np.array(noisy)
    return EcaFrames(np.stack(frames), np.array(pos), np.array(bgs), np.where(noisy, "dataset_noise", ""),
                     noisy.astype(float), np.array(occl))


def default_training_backgrounds() -> list[str]:
    """The ECA's training backgrounds: every shipped background, the paper's four listed twice (so
    they get twice the frames of the others)."""
    from sourceseek.world.background import list_backgrounds

    paper = paper_backgrounds()
    return paper + paper + [b for b in list_backgrounds() if b not in paper]


def train_eca(data: str | Path | None = None, *, out: str | Path, options: EcaTrainOptions | None = None,
              progress: bool = True, log: Callable[[str], None] = print, **keywords: Any) -> EcaTrainResult:
    """Train the ECA on benefit-against-cost labels computed with the detectors in ``options.models_dir``
    (shipped ones by default).

    ``options``: an :class:`~sourceseek.perception.train_options.EcaTrainOptions` (the one home of every
    default, unit and check; default: its defaults), with ``keywords`` set on top of it (a keyword of
    None keeps the option's value), so ``train_eca(out=O, n_frames=3000, epochs=30)`` is
    ``train_eca(out=O, options=EcaTrainOptions(n_frames=3000, epochs=30))``. ``progress``: rich
    progress bars; ``log``: where the status lines go.

    Frames come from ``data`` (a ``sourceseek dataset`` export with ``manifest.csv``; only its val and
    test splits are used, since the detectors' errors on their own training images are optimistic)
    or, when None (recommended, and how the shipped ECA was made), are rendered on the fly with a
    fresh seed (``seed + ECA_RENDER_SEED_OFFSET``, away from the dataset exporter's seeds):
    ``n_frames`` frames over ``backgrounds`` (default: :func:`default_training_backgrounds`), a
    ``degraded_fraction`` with one camera degradation at a random level up to ``max_level``
    (:mod:`~sourceseek.perception.regimes`) and an ``occlusion_fraction`` with occluders (default 0:
    as the paper, occlusions are test-time only).

    Labels: :class:`OracleRule`; when ``rule.extra_ms`` is None it is RT-DETR's measured extra ms
    per frame (median over these frames, batch 1, ``threads`` onnxruntime threads).
    ``threshold``: the decision threshold on p_rtdetr stored in the model; "auto" picks, on the
    held-out frames, the one minimising the rule's own cost, mean(error, a miss counted) +
    px_per_ms x mean(ms); a number fixes it.

    Everything is cached in ``out`` so that an interrupted run resumes: ``frames.npz`` (frames and
    truth), ``labels.npz`` (both detectors' estimates and times), ``checkpoint.pt`` (epoch, weights,
    optimiser), then ``eca.onnx``, ``metrics.json`` and ``eca.md``. ``class_weight``: loss weight of
    the RT-DETR class: "sqrt" (sqrt of the inverse class frequency, capped at 10), "balanced"
    (inverse frequency, capped at 20) or a number. ``max_steps`` caps the optimiser steps (smoke
    tests); ``time_hours`` caps the wall time of the epoch loop (checked after each epoch). ``ship``
    copies ``eca.onnx`` and ``eca.md`` into the package (``perception/models/``).
    """
    o = build_options("eca", options, **keywords)  # every check, before anything is imported or written
    epochs, resume, n_frames, backgrounds = o.epochs, o.resume, o.n_frames, o.backgrounds
    degraded_fraction, max_level, occlusion_fraction = o.degraded_fraction, o.max_level, o.occlusion_fraction
    val_fraction, rule, arch, models_dir, threads = o.val_fraction, o.rule, o.arch, o.models_dir, o.threads
    batch_size, lr, class_weight, threshold, seed = o.batch_size, o.lr, o.class_weight, o.threshold, o.seed
    max_steps, time_hours, ship = o.max_steps, o.time_hours, o.ship
    if rule is None:
        rule = OracleRule()
    import torch

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from sourceseek.perception.estimators import load_estimator

    # load both detectors first: a missing model fails here, before any rendering
    probes = {k: load_estimator(k, models_dir=models_dir, threads=threads) for k in ECA_CLASSES}
    frame_shape = probes["yolo"].input_shape
    scale = probes["yolo"].render_scale
    if probes["rtdetr"].input_shape != frame_shape:
        raise EcaError(f"train_eca: the detectors take different frames ({frame_shape} vs "
                       f"{probes['rtdetr'].input_shape}). Fix: export both for the same render scale")
    del probes
    arch = arch or default_eca_arch((frame_shape[0], frame_shape[1]), scale)
    if arch.frame_hw != tuple(frame_shape[:2]):
        raise EcaError(f"train_eca: arch.frame_hw {arch.frame_hw} differs from the detectors' input {frame_shape[:2]}")

    # 1. frames ---------------------------------------------------------------------------
    frames_path = out / "frames.npz"
    dataset_dir = data
    config = {"dataset_dir": str(dataset_dir) if dataset_dir else None, "n_frames": int(n_frames),
              "backgrounds": list(backgrounds) if backgrounds else None, "degraded_fraction": degraded_fraction,
              "max_level": max_level, "occlusion_fraction": occlusion_fraction, "seed": seed, "scale": scale,
              "frames_version": 3}
    data = None
    if resume and frames_path.is_file():
        z = np.load(frames_path, allow_pickle=False)
        if "config" in z.files and json.loads(str(z["config"])) == config:
            data = EcaFrames(z["frames"], z["positions_px"], z["backgrounds"], z["degradation"], z["level"],
                             z["occluded"])
            log(f"resume: {len(data.frames)} frames from {frames_path}")
    if data is None:
        if dataset_dir is not None:
            data = _load_dataset_dir(Path(dataset_dir), n_frames)
        else:
            bgs = list(backgrounds) if backgrounds else default_training_backgrounds()
            with _progress_bar(progress) as bar:
                task = bar.add_task("render frames", total=int(n_frames))
                data = render_eca_frames(n_frames, backgrounds=bgs, scale=scale,
                                         seed=seed + ECA_RENDER_SEED_OFFSET, degraded_fraction=degraded_fraction,
                                         max_level=max_level, occlusion_fraction=occlusion_fraction,
                                         progress=lambda k: bar.update(task, advance=k))
        atomic_save_npz(frames_path, frames=data.frames, positions_px=data.positions_px,
                        backgrounds=data.backgrounds.astype(str), degradation=data.degradation.astype(str),
                        level=data.level, occluded=data.occluded, config=np.array(json.dumps(config)))
    if data.frames.shape[1:] != tuple(frame_shape):
        raise EcaError(f"train_eca: frames have shape {data.frames.shape[1:]}, the detectors take {frame_shape}. "
                       f"Fix: export the dataset at render scale {scale}")
    n = len(data.frames)

    # 2. labels: both detectors' errors and times --------------------------------------------
    labels_path = out / "labels.npz"
    det_ids = _detector_ids(models_dir)
    tracked = rule.tracked(data.positions_px, seed + TRACKED_LABEL_SEED_OFFSET)
    tracked_key = json.dumps(None if tracked is None else [rule.tracked_score, rule.tracked_prior_px, tracked[1],
                                                           seed + TRACKED_LABEL_SEED_OFFSET, tracked[3]])
    lab = None
    if resume and labels_path.is_file():
        z = np.load(labels_path, allow_pickle=False)
        same_rule = str(z["tracked"]) == tracked_key if "tracked" in z.files else tracked is None
        if str(z["detectors"]) == json.dumps(det_ids) and len(z["est_yolo"]) == n and "ms_yolo" in z.files \
                and same_rule:
            lab = {k: z[k] for k in z.files}
            log(f"resume: detector estimates from {labels_path}")
    if lab is None:
        with _progress_bar(progress) as bar:
            lab = {"detectors": np.array(json.dumps(det_ids)), "loadavg_before": np.array(_loadavg()),
                   "tracked": np.array(tracked_key)}
            for name in ECA_CLASSES:
                task = bar.add_task(f"labels: run {name}", total=n)
                lab[f"est_{name}"], lab[f"ms_{name}"] = detector_positions(
                    name, data.frames, models_dir=models_dir, threads=threads, with_ms=True,
                    progress=lambda k, t=task: bar.update(t, advance=k), tracked=tracked)
            lab["loadavg_after"] = np.array(_loadavg())
        atomic_save_npz(labels_path, **lab)
    err_y = position_errors_px(lab["est_yolo"], data.positions_px)
    err_r = position_errors_px(lab["est_rtdetr"], data.positions_px)
    ms_y, ms_r = np.asarray(lab["ms_yolo"], float), np.asarray(lab["ms_rtdetr"], float)
    extra_ms_source = "given" if rule.extra_ms is not None else "measured"
    if rule.extra_ms is None:
        # RT-DETR's extra time; timing noise on a loaded machine (or a faster RT-DETR) can make the difference of
        # the medians negative: then RT-DETR costs nothing extra and the margin is 0
        rule = rule.with_extra_ms(max(0.0, float(np.median(ms_r) - np.median(ms_y))))
    rng = np.random.default_rng(seed + 1)
    order = rng.permutation(n)
    n_val = max(1, int(round(val_fraction * n)))
    val_idx, train_idx = np.sort(order[:n_val]), np.sort(order[n_val:])
    if len(train_idx) == 0:
        raise EcaError(f"train_eca: only {n} frames; need more than the validation share")
    condition_table: list[dict[str, Any]] = []
    cond_keys = condition_keys(data.degradation, data.level, data.occluded)
    if rule.expected_over == "condition":  # expected benefit per camera condition, fitted on the training split
        labels, condition_table = condition_labels(err_y, err_r, cond_keys, rule, fit_idx=train_idx)
    else:
        labels = oracle_labels(err_y, err_r, rule)
    log(f"labels: {rule.describe()}; RT-DETR on {labels.mean():.1%} of the frames "
        f"({labels[data.noisy].mean() if data.noisy.any() else float('nan'):.1%} of the degraded, "
        f"{labels[~data.noisy].mean() if (~data.noisy).any() else float('nan'):.1%} of the clean)")

    # 3. train -----------------------------------------------------------------------------
    torch.manual_seed(seed)
    torch.set_num_threads(max(1, int(threads)))
    model = build_torch_eca(arch)
    X = torch.from_numpy(data.frames)
    Y = torch.from_numpy(labels)
    if arch.stats:  # standardise the complexity measures with the training frames' statistics
        with torch.no_grad():
            st = torch.cat([model.frame_stats(X[train_idx[i:i + 256]]) for i in range(0, len(train_idx), 256)])
            model.stats_mean.copy_(st.mean(0))
            model.stats_std.copy_(st.std(0).clamp_min(1e-3))
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    n_pos = int(labels[train_idx].sum())
    inv = (len(train_idx) - n_pos) / max(n_pos, 1)
    if class_weight == "sqrt":
        w1 = float(np.clip(math.sqrt(inv), 1.0, 10.0))
    elif class_weight == "balanced":
        w1 = float(np.clip(inv, 1.0, 20.0))
    else:  # a number (checked by EcaTrainOptions)
        w1 = float(class_weight)
    loss_fn = torch.nn.CrossEntropyLoss(weight=torch.tensor([1.0, w1]))
    ckpt_path = out / "checkpoint.pt"
    train_cfg = {"lr": lr, "batch_size": batch_size, "class_weight": class_weight, "rule": dataclasses.asdict(rule),
                 "val_fraction": val_fraction, "epochs": epochs}
    start_epoch, history, steps_done, prev_wall = 0, [], 0, 0.0
    if resume and ckpt_path.is_file():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        same_run = {k: v for k, v in (ck.get("train_cfg") or {}).items() if k != "epochs"} == \
            {k: v for k, v in train_cfg.items() if k != "epochs"}
        if ck.get("arch") == arch.to_dict() and ck.get("detectors") == det_ids and ck.get("config") == config \
                and same_run:
            model.load_state_dict(ck["model"])
            opt.load_state_dict(ck["optim"])
            start_epoch, history, steps_done = int(ck["epoch"]), list(ck["history"]), int(ck.get("steps", 0))
            prev_wall = float(ck.get("wall_s", 0.0))
            log(f"resume: checkpoint at epoch {start_epoch}")
        else:
            log(f"{ckpt_path}: settings, frames or detectors differ; training from scratch")
    sched_total = max(1, epochs * math.ceil(len(train_idx) / batch_size))

    def lr_at(step: int) -> float:  # cosine decay
        return lr * 0.5 * (1 + math.cos(math.pi * min(step, sched_total) / sched_total))

    def predict(idx: np.ndarray) -> np.ndarray:
        model.eval()
        with torch.no_grad():
            return np.concatenate([torch.softmax(model(X[idx[i:i + 256]]), 1)[:, 1].numpy()
                                   for i in range(0, len(idx), 256)])

    with _progress_bar(progress) as bar:
        task = bar.add_task("train ECA (epochs)", total=epochs, completed=start_epoch)
        for epoch in range(start_epoch, epochs):
            if max_steps is not None and steps_done >= max_steps:
                break
            if time_hours is not None and time.perf_counter() - t_start > 3600.0 * float(time_hours):
                log(f"time cap of {time_hours} h reached after {len(history)} epochs")
                break
            model.train()
            perm = np.random.default_rng(seed + 100 + epoch).permutation(train_idx)
            tot, cnt = 0.0, 0
            for b in range(0, len(perm), batch_size):
                if max_steps is not None and steps_done >= max_steps:
                    break
                idx = perm[b:b + batch_size]
                xb = X[idx]
                if np.random.default_rng(steps_done).random() < 0.5:  # horizontal flip: labels are symmetric
                    xb = torch.flip(xb, dims=[2])
                for g in opt.param_groups:
                    g["lr"] = lr_at(steps_done)
                loss = loss_fn(model(xb), Y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(idx)
                cnt += len(idx)
                steps_done += 1
            pv = predict(val_idx)
            acc = float(np.mean((pv >= 0.5).astype(int) == labels[val_idx]))
            history.append({"epoch": epoch + 1, "train_loss": tot / max(cnt, 1), "val_acc": acc})
            ck = {"epoch": epoch + 1, "model": model.state_dict(), "optim": opt.state_dict(), "history": history,
                  "arch": arch.to_dict(), "detectors": det_ids, "config": config, "steps": steps_done,
                  "train_cfg": train_cfg, "wall_s": prev_wall + time.perf_counter() - t_start}
            atomic_write_with(ckpt_path, lambda p: torch.save(ck, p))
            bar.update(task, advance=1, description=f"train ECA: loss {tot / max(cnt, 1):.3f} val acc {acc:.3f}")

    # 4. threshold, metrics on the held-out frames, export ----------------------------------
    pv = predict(val_idx)
    yv = labels[val_idx]
    ev, rv, mv_y, mv_r = err_y[val_idx], err_r[val_idx], ms_y[val_idx], ms_r[val_idx]
    if extra_ms_source == "given":  # the price of the margin, not the (perhaps loaded) timing of this run
        mv_r = mv_y + rule.extra_ms
    sweep = routing_sweep(pv, yv, ev, rv, mv_y, mv_r, rule)
    if threshold == "auto":
        thr = float(min(sweep, key=lambda r: (r["cost"], -r["threshold"]))["threshold"])
    else:
        thr = float(threshold)
    pred = (pv >= thr).astype(int)
    metrics = _selection_metrics(pred, yv, ev, rv)
    deg_v = data.degradation[val_idx]
    check_idx = val_idx
    if condition_table:  # only the frames labelled from the training split's condition means say anything
        fitted = np.isin(cond_keys, [c["condition"] for c in condition_table if c["label"] is not None])
        check_idx = val_idx[fitted[val_idx]]
    metrics["label_check"] = label_holdout_check(err_y, err_r, labels, check_idx, rule)
    metrics.update({
        "n_frames": n, "n_train": int(len(train_idx)), "n_val": int(len(val_idx)),
        "oracle_rule": rule.describe(), "rule": dataclasses.asdict(rule),
        "oracle_rtdetr_share_train": float(labels[train_idx].mean()),
        "ms_median": {"yolo": float(np.median(ms_y)), "rtdetr": float(np.median(ms_r))},
        "extra_ms_source": extra_ms_source, "cpu_count": os.cpu_count(),
        "labelling_loadavg": [float(np.asarray(lab[k]).ravel()[0]) for k in ("loadavg_before", "loadavg_after")
                              if k in lab],
        "class_weight_rtdetr": w1, "threshold": thr, "threshold_rule": threshold if threshold == "auto" else "fixed",
        "threshold_sweep": sweep, "epochs_done": len(history), "steps": steps_done,
        "history": history, "arch": arch.to_dict(), "params": arch.count_params(), "macs": arch.count_macs(),
        "detectors": det_ids, "config": config, "wall_s": prev_wall + time.perf_counter() - t_start,
        "conditions": condition_table,
        "backgrounds_val": _per_group(pred, yv, data.backgrounds[val_idx]),
        "degradations_val": _per_group(pred, yv, np.where(deg_v == "", "clean", deg_v)),
        "clean_val": _selection_metrics(pred[deg_v == ""], yv[deg_v == ""], ev[deg_v == ""], rv[deg_v == ""])
        if (deg_v == "").any() else None,
        "degraded_val": _selection_metrics(pred[deg_v != ""], yv[deg_v != ""], ev[deg_v != ""], rv[deg_v != ""])
        if (deg_v != "").any() else None,
    })
    onnx_path = export_eca_onnx(model, out / "eca.onnx", threshold=thr,
                                extra_info={"oracle_rule": rule.describe(), "rule": dataclasses.asdict(rule),
                                            "val_accuracy_vs_oracle": metrics["accuracy_vs_oracle"],
                                            "val_precision_rtdetr": metrics["precision_rtdetr"],
                                            "val_recall_rtdetr": metrics["recall_rtdetr"],
                                            "conditions_rtdetr": [c["condition"] for c in condition_table
                                                                  if c["label"] == 1]})
    ort_p = EcaModel(onnx_path).prob_rtdetr_batch(data.frames[val_idx[:64]])
    metrics["onnx_max_abs_diff"] = float(np.max(np.abs(ort_p - pv[:64])))
    atomic_write_json(out / "metrics.json", metrics)
    card = out / "eca.md"
    atomic_write_text(card, eca_model_card(metrics))
    if ship:
        import shutil

        dest = default_eca_path()
        for src, dst in ((onnx_path, dest), (card, dest.with_name("eca.md"))):
            atomic_write_with(dst, lambda p, src=src: (shutil.copyfile(src, p), os.chmod(p, 0o644)))
        log(f"shipped {dest} and {dest.with_name('eca.md')}")
    log(f"ECA: held-out accuracy vs oracle {metrics['accuracy_vs_oracle']:.3f}, RT-DETR precision "
        f"{metrics['precision_rtdetr']:.3f} recall {metrics['recall_rtdetr']:.3f} at threshold {thr:.2f} "
        f"(RT-DETR share: oracle {metrics['oracle_rtdetr_share']:.3f}, ECA {metrics['eca_rtdetr_share']:.3f}); "
        f"wrote {onnx_path}")
    return EcaTrainResult(onnx_path=onnx_path, card_path=card, metrics=metrics)


def label_holdout_check(err_y: np.ndarray, err_r: np.ndarray, labels: np.ndarray, val_idx: np.ndarray,
                        rule: OracleRule) -> dict[str, float]:
    """Do the labels pay on frames that did not make them? Over the held-out frames: the share labelled
    RT-DETR, the measured mean benefit e_yolo - e_rtdetr (px, a miss counted) of the frames labelled RT-DETR
    and of the others, the margin, and the rule's cost (mean error, a miss counted, + px_per_ms x the picked
    detector's extra ms) of following the labels against always YOLOv10. With condition labels (fitted on the
    training split) a labelled condition whose held-out benefit falls below the margin was fitted to noise;
    pass as ``val_idx`` only the held-out frames labelled from the conditions (a per-frame label of a
    held-out frame uses that frame's own errors, and pays by construction)."""
    v = np.asarray(val_idx, dtype=int)
    b = benefit_px(err_y[v], err_r[v], rule)
    lab = np.asarray(labels)[v] == 1
    margin = rule.margin_px()
    return {"n": int(len(v)), "share_labelled_rtdetr": float(lab.mean()) if len(v) else float("nan"),
            "benefit_labelled_rtdetr_px": float(b[lab].mean()) if lab.any() else float("nan"),
            "benefit_labelled_yolo_px": float(b[~lab].mean()) if (~lab).any() else float("nan"),
            "margin_px": float(margin),
            "cost_gain_vs_yolo_px": float(np.sum(b[lab] - margin) / max(len(v), 1))}


SWEEP_THRESHOLDS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98)


def routing_sweep(prob: np.ndarray, label: np.ndarray, err_y: np.ndarray, err_r: np.ndarray, ms_y: np.ndarray,
                  ms_r: np.ndarray, rule: OracleRule, thresholds: Sequence[float] = SWEEP_THRESHOLDS
                  ) -> list[dict[str, float]]:
    """Per threshold on p_rtdetr: RT-DETR share, precision/recall for the frames where RT-DETR is
    better (label 1), the selected RMSE (px, over estimates), miss and gross (> 2 px) rates, mean ms
    (the picked detector's measured time) and the rule's cost mean(error, a miss counted) +
    px_per_ms x mean(ms)."""
    rows = []
    big = rule.miss_equivalent_px
    for t in thresholds:
        pick = prob >= t
        e = np.where(pick, err_r, err_y)
        ms = np.where(pick, ms_r, ms_y)
        tp = int((pick & (label == 1)).sum())
        ok = np.isfinite(e)
        rows.append({"threshold": float(t), "share_rtdetr": float(pick.mean()),
                     "precision": float(tp / max(int(pick.sum()), 1)),
                     "recall": float(tp / max(int(label.sum()), 1)),
                     "rmse_px": _rmse(e), "miss_rate": float(1 - ok.mean()),
                     "gross_rate": float(np.mean(e[ok] > 2.0)) if ok.any() else float("nan"),
                     "ms_mean": float(ms.mean()),
                     "cost": float(np.mean(np.where(ok, e, big)) + rule.px_per_ms * ms.mean())})
    return rows


def _rmse(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan")


def _selection_metrics(pred: np.ndarray, label: np.ndarray, err_y: np.ndarray, err_r: np.ndarray) -> dict[str, Any]:
    """Accuracy of a selection against the oracle, and the RMSE/miss rate each policy would give."""
    sel_err = np.where(pred == 1, err_r, err_y)
    ora_err = np.where(label == 1, err_r, err_y)
    tp = int(((pred == 1) & (label == 1)).sum())
    return {
        "n": int(len(label)),
        "accuracy_vs_oracle": float(np.mean(pred == label)),
        "always_yolo_accuracy": float(np.mean(label == 0)),
        "recall_rtdetr": float(tp / max(int(label.sum()), 1)),
        "precision_rtdetr": float(tp / max(int(pred.sum()), 1)),
        "oracle_rtdetr_share": float(label.mean()),
        "eca_rtdetr_share": float(pred.mean()),
        "rmse_px": {"yolo": _rmse(err_y), "rtdetr": _rmse(err_r), "eca": _rmse(sel_err), "oracle": _rmse(ora_err)},
        "miss_rate": {"yolo": float(np.mean(~np.isfinite(err_y))), "rtdetr": float(np.mean(~np.isfinite(err_r))),
                      "eca": float(np.mean(~np.isfinite(sel_err))), "oracle": float(np.mean(~np.isfinite(ora_err)))},
    }


def _per_group(pred: np.ndarray, label: np.ndarray, groups: np.ndarray) -> dict[str, Any]:
    res = {}
    for g in sorted(set(groups.tolist())):
        m = groups == g
        tp = int(((pred[m] == 1) & (label[m] == 1)).sum())
        res[str(g)] = {"n": int(m.sum()), "accuracy": float(np.mean(pred[m] == label[m])),
                       "oracle_rtdetr_share": float(label[m].mean()), "eca_rtdetr_share": float(pred[m].mean()),
                       "precision": float(tp / max(int(pred[m].sum()), 1)),
                       "recall": float(tp / max(int(label[m].sum()), 1))}
    return res


def _detector_ids(models_dir: str | Path | None) -> dict[str, str]:
    """Identify the detectors used for the labels (file name, size, mtime, and the score threshold they are served
    with: a scene folder hard-links the shipped files with its own thresholds), so a cache is reused only for
    them."""
    from sourceseek.perception.estimators import detector_model_path
    from sourceseek.perception.thresholds import stored_threshold

    ids = {}
    for name in ECA_CLASSES:
        p = detector_model_path(name, models_dir)
        st = p.stat() if p.is_file() else None
        ids[name] = f"{p.name}:{st.st_size if st else 0}:{int(st.st_mtime) if st else 0}"
        thr = stored_threshold(p) if st else None
        if thr is not None:
            ids[name] += f":thr={thr:g}"
    return ids


def _condition_lines(table: Sequence[Mapping[str, Any]]) -> list[str]:
    """Card lines for condition-expected labels: the conditions labelled RT-DETR and the closest others."""
    if not table:
        return []
    pos = [c for c in table if c["label"] == 1]
    rest = sorted((c for c in table if c["label"] == 0), key=lambda c: -c["mean_benefit_px"])[:5]
    fmt = lambda c: f"{c['condition']} ({c['n']} frames, {c['mean_benefit_px']:+.3f} px)"  # noqa: E731
    n_eff = sum(c.get("label_from") == "effect" for c in table)
    return [f"- conditions labelled RT-DETR (expected benefit over the training frames): "
            f"{', '.join(fmt(c) for c in pos) if pos else 'none'}; closest of the others: "
            f"{', '.join(fmt(c) for c in rest) if rest else 'none'}; "
            + (f"{n_eff} conditions with too few frames labelled from their degradation's mean over every level; "
               if n_eff else "")
            + f"per-frame labels kept for {sum(c['label'] is None for c in table)} conditions with too few frames"]


def _input_line(a: Mapping[str, Any]) -> str:
    h, w = a["frame_hw"]
    stride, pool = int(a.get("stride", 1)), int(a["pool"])
    hc, wc = h // (stride * pool), w // (stride * pool)
    steps = ([f"decimated x{stride} (every {stride}th row and column of the uint8 frame, before the float "
              f"conversion)"] if stride > 1 else []) + ([f"average-pooled x{pool}"] if pool > 1 else [])
    return (f"- input: the uint8 camera frame {h} x {w} x 3, " + (" then ".join(steps) if steps else "as rendered")
            + f" inside the graph: the convolutions see {hc} x {wc}")


def _loadavg() -> float:
    """The 1-minute load average (nan where the platform has none)."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return float("nan")


def _timing_lines(metrics: Mapping[str, Any]) -> list[str]:
    la, cores = metrics.get("labelling_loadavg") or [], metrics.get("cpu_count") or 0
    if metrics.get("extra_ms_source") == "given":
        return [f"- RT-DETR's extra time in the margin: {metrics['rule']['extra_ms']:.2f} ms, given (--extra-ms)"]
    if not la:
        return []
    busy = cores and max(la) > 0.75 * cores
    return [f"- RT-DETR's extra time in the margin: measured while labelling (wall clock) at a 1-minute load average "
            f"of {' -> '.join(f'{v:.1f}' for v in la)} on {cores} cores"
            + ("; **the machine was busy, which inflates the measured time and so the margin: pin it with "
               "`--extra-ms` (e.g. from benchmarks/bench_detectors.py on an idle machine)**" if busy else "")]


def _label_check_lines(c: Mapping[str, Any] | None) -> list[str]:
    if not c:
        return []
    pays = c["cost_gain_vs_yolo_px"] > 0
    return [f"- held-out check of the condition labels ({c['n']} frames that did not make them, of conditions "
            f"labelled from the training split's means): "
            f"{c['share_labelled_rtdetr']:.1%} labelled RT-DETR, whose measured benefit is "
            f"{c['benefit_labelled_rtdetr_px']:+.3f} px on average against the margin of {c['margin_px']:.3f} px "
            f"(the frames labelled YOLOv10: {c['benefit_labelled_yolo_px']:+.3f} px); following the labels "
            f"{'gains' if pays else 'loses'} {abs(c['cost_gain_vs_yolo_px']):.4f} px of cost per frame against "
            f"always YOLOv10" + ("" if pays else " — **the labelled conditions do not pay on new frames: the "
                                 "cost-optimal routing of these detectors on these frames is none**")]


def eca_model_card(metrics: Mapping[str, Any]) -> str:
    """The Markdown model card for a trained ECA."""
    a = metrics["arch"]
    cfg = metrics["config"]
    r, m = metrics["rmse_px"], metrics["miss_rate"]
    hist = metrics["history"]
    ms = metrics.get("ms_median", {})
    lines = [
        "# ECA (Environmental Complexity Adapter) — model card",
        "",
        "A VGG-style CNN that picks the detector per frame: a = (1, 0) YOLOv10, a = (0, 1) RT-DETR.",
        "",
        "## Architecture",
        _input_line(a),
        f"- 3x3 conv + ReLU stages of widths {a['widths']} ({a['convs_per_stage']} convs per stage), 2x2 max pool "
        f"between stages, global average pool"
        + (f"; plus {N_FRAME_STATS} complexity measures computed from the frame in the graph ("
           + ("log of luminance mean and std, mean |gradient| x and y and mean |Laplacian| at camera resolution, "
              "mean |Laplacian| at map resolution" if int(a.get("stride", 1)) == 1 else
              "log of: luminance mean and std, mean |vertical gradient| and |Laplacian| of the decimated frame; "
              "mean |horizontal gradient| and |horizontal Laplacian| at camera resolution on every "
              f"{int(a['stride'])}th row")
           + "; standardised with the training frames' statistics)" if a.get("stats") else "")
        + (f"; head: linear {a['hidden']} + ReLU + linear 2, softmax" if a.get("hidden") else "; linear 2, softmax"),
        f"- parameters: {metrics['params']:,}; multiply-accumulates per frame: {metrics['macs']:,}",
        f"- decision: RT-DETR iff p_rtdetr >= {metrics['threshold']:.2f} "
        + ("(chosen on the held-out frames as the threshold minimising the rule's cost, mean error with a miss "
           "counted + px_per_ms x mean ms)" if metrics.get("threshold_rule") == "auto" else "(fixed)"),
        "",
        "## Labels: benefit against cost",
        f"- {metrics['oracle_rule']}",
        f"- measured median ms per frame while labelling (batch 1, the same CPU): YOLOv10 "
        f"{ms.get('yolo', float('nan')):.2f}, RT-DETR {ms.get('rtdetr', float('nan')):.2f}",
        "- errors: Euclidean distance (px) between each detector's estimate (through the estimator code path) "
        "and the rendered robot position",
        f"- detectors used: {metrics['detectors']}",
        *_condition_lines(metrics.get("conditions") or []),
        *_timing_lines(metrics),
        *_label_check_lines(metrics.get("label_check")),
        "",
        "## Data",
        f"- {metrics['n_frames']} frames ({metrics['n_train']} train, {metrics['n_val']} held out), "
        + (f"from {cfg['dataset_dir']}" if cfg.get("dataset_dir") else
           f"rendered on the fly over backgrounds {cfg.get('backgrounds') or 'all shipped (paper four x2)'}; "
           f"{cfg['degraded_fraction']:.0%} through the world's camera model (sourceseek.perception.regimes: one of "
           f"motion blur, defocus, sensor noise, low light, contrast, haze, glare, JPEG, shadow, haze band, or all "
           f"at once, 40 %) at levels {{0.5, 1, 1.5, 2}} up to {cfg['max_level']:g} (1 = the mild preset's value, "
           f"2 = harsh), occlusions on {cfg['occlusion_fraction']:.0%} (test-time only unless > 0)"),
        f"- RT-DETR share of the labels (train): {metrics['oracle_rtdetr_share_train']:.3f}; "
        f"class weight for RT-DETR {metrics['class_weight_rtdetr']:.2f}",
        "",
        "## Training",
        f"- {metrics['epochs_done']} epochs, {metrics['steps']} AdamW steps, cosine learning rate, random horizontal "
        f"flips; wall time {metrics['wall_s']:.0f} s over all sessions (including rendering and running both "
        f"detectors for the labels, when not resumed from the cache) on a 2-core x86-64 CPU shared with other jobs",
        f"- final train loss {hist[-1]['train_loss']:.4f}" if hist else "- no epochs recorded",
        "",
        "## Held-out metrics (against the labels)",
        f"- frames where RT-DETR is better (label 1): **precision {metrics['precision_rtdetr']:.3f}, recall "
        f"{metrics['recall_rtdetr']:.3f}**; accuracy {metrics['accuracy_vs_oracle']:.3f} (always-YOLOv10: "
        f"{metrics['always_yolo_accuracy']:.3f})",
        f"- RT-DETR share: labels {metrics['oracle_rtdetr_share']:.3f}, ECA {metrics['eca_rtdetr_share']:.3f}",
        f"- position RMSE (px, over frames with an estimate): YOLOv10 {r['yolo']:.3f}, RT-DETR {r['rtdetr']:.3f}, "
        f"ECA-selected {r['eca']:.3f}, label-selected {r['oracle']:.3f}",
        f"- miss rate: YOLOv10 {m['yolo']:.3f}, RT-DETR {m['rtdetr']:.3f}, ECA-selected {m['eca']:.3f}, "
        f"label-selected {m['oracle']:.3f}",
    ]
    for key, title in (("clean_val", "clean held-out frames"), ("degraded_val", "degraded held-out frames")):
        v = metrics.get(key)
        if v:
            lines.append(f"- {title} ({v['n']}): RT-DETR share labels {v['oracle_rtdetr_share']:.3f}, ECA "
                         f"{v['eca_rtdetr_share']:.3f}; precision {v['precision_rtdetr']:.3f}, recall "
                         f"{v['recall_rtdetr']:.3f}; RMSE YOLOv10 {v['rmse_px']['yolo']:.3f} / RT-DETR "
                         f"{v['rmse_px']['rtdetr']:.3f} / ECA {v['rmse_px']['eca']:.3f} px")
    lines += [f"- ONNX vs torch max |p| difference: {metrics.get('onnx_max_abs_diff', float('nan')):.2e}", "",
              "Per degradation (held out):", "",
              "| frames | n | label RT-DETR share | ECA RT-DETR share | precision | recall | accuracy |",
              "|---|---|---|---|---|---|---|"]
    for g, v in metrics.get("degradations_val", {}).items():
        lines.append(f"| {md_cell(g)} | {v['n']} | {v['oracle_rtdetr_share']:.3f} | {v['eca_rtdetr_share']:.3f} | "
                     f"{v['precision']:.3f} | {v['recall']:.3f} | {v['accuracy']:.3f} |")
    lines += ["", "Per background (held out):", "",
              "| background | n | label RT-DETR share | ECA RT-DETR share | precision | recall | accuracy |",
              "|---|---|---|---|---|---|---|"]
    for g, v in metrics["backgrounds_val"].items():
        lines.append(f"| {md_cell(g)} | {v['n']} | {v['oracle_rtdetr_share']:.3f} | {v['eca_rtdetr_share']:.3f} | "
                     f"{v['precision']:.3f} | {v['recall']:.3f} | {v['accuracy']:.3f} |")
    if metrics.get("threshold_sweep"):
        given = metrics.get("extra_ms_source") == "given"
        lines += ["", "Threshold sweep (held out; ms = the picked detector's measured ms while labelling, ECA "
                  "excluded" + ("; RT-DETR's = YOLOv10's + the given extra ms" if given else "") + "):", "",
                  "| threshold | RT-DETR share | precision | recall | RMSE px | miss | > 2 px | ms | cost |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for row in metrics["threshold_sweep"]:
            lines.append(f"| {row['threshold']:.2f} | {row['share_rtdetr']:.3f} | {row['precision']:.3f} | "
                         f"{row['recall']:.3f} | {row['rmse_px']:.3f} | {row['miss_rate']:.3f} | "
                         f"{row['gross_rate']:.3f} | {row['ms_mean']:.2f} | {row['cost']:.3f} |")
    lines += ["", "Rebuild: `sourceseek train eca --out DIR` (see README, perception).", ""]
    return "\n".join(lines)
