"""Position estimators: one detector, the ECA-driven hybrid, and the oracle selector.

This is the perception step l(theta) of the closed loop: a camera frame in, a position estimate
in **map pixels** (origin top-left, x right, y down) out. Every estimator has the same interface::

    est = load_estimator("yolo" | "rtdetr" | "hybrid" | "cascade" | "fused" | "oracle", models_dir=None, threads=1)
    est.input_shape        # (H, W, 3): the uint8 frame it takes
    est.render_scale       # render pixels per map pixel of that frame
    r = est.estimate(frame)            # -> PositionEstimate; the oracle also needs true_position_px=

**No detection never raises**: ``position_px`` is None and the miss is counted in
``est.counters``. The position is the centre of the highest-confidence box; if that centre lies
outside the map (``map_size_px``), the estimate is None with ``off_map=True`` (also counted).

**The hybrid** runs the ECA on the frame, then only the detector it picks (the paper's
mechanism). With ``fallback_on_miss=True`` it additionally runs the other detector when the
picked one finds nothing (off by default, so that the timing is the paper's mechanism).

**The cascade** (our extension, not the paper's mechanism; :class:`CascadeEstimator`) decides from
the fast detector's own output instead of a separate network: YOLOv10 runs on every frame, and
RT-DETR as well where YOLOv10 finds nothing (no box, or the best box off the map) or where its best
box scores below ``escalate_below``; the estimate is RT-DETR's where RT-DETR finds the robot, else
YOLOv10's. Its default threshold (:data:`CASCADE_ESCALATE_BELOW`) escalates only YOLOv10's misses:
that is what the paper's price of a millisecond buys (measured, docs/perception.md).

**The fused estimator** (our extension; :class:`FusedEstimator`) runs both detectors on every frame and, where
their estimates agree within ``agree_px``, returns their weighted mean per axis (RT-DETR's weights
:data:`FUSED_WEIGHTS_RTDETR`, the minimum-variance weights of the two detectors' correlated errors); where they
disagree it returns RT-DETR's (the robust model), where one finds nothing the other's. It buys accuracy with
time: both detectors' milliseconds on every frame.

Timings (``PositionEstimate.timings_ms``, wall-clock ms of this call): ``eca`` (ECA, 0 for single
detectors), ``pre``/``infer``/``post`` (the detector's stages; summed over both detectors where two
ran), ``total`` (the whole ``estimate()`` call, >= the sum of the parts).
"""

from __future__ import annotations

from sourceseek.errors import SourceseekError

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = [
    "EstimatorError",
    "PositionEstimate",
    "DetectorEstimator",
    "HybridEstimator",
    "EcaSchedule",
    "OracleEstimator",
    "CascadeEstimator",
    "CASCADE_ESCALATE_BELOW",
    "rtdetr_second_opinion",
    "in_gate_estimate",
    "FusedEstimator",
    "FUSED_WEIGHTS_RTDETR",
    "FUSED_AGREE_PX",
    "fusion_weights",
    "load_estimator",
    "detector_model_path",
    "ESTIMATOR_KINDS",
]

ESTIMATOR_KINDS = ("yolo", "rtdetr", "hybrid", "cascade", "fused", "oracle")

CASCADE_ESCALATE_BELOW: float = 0.0
"""Default of :class:`CascadeEstimator`'s ``escalate_below`` (a box score in [0, 1]): RT-DETR runs on a frame
where YOLOv10's best box scores below it, and on every frame where YOLOv10 gives no estimate. 0 escalates
only the misses. Chosen on 1,760 degraded training frames (seed 777, 2026-12-20) at the paper's price of a
millisecond (``eca_training.PAPER_PX_PER_MS``, a miss counted as 2 px): every higher threshold cost more
(see docs/perception.md, "The cascade"); ``sourceseek evaluate`` reports the sweep over thresholds."""

FUSED_WEIGHTS_RTDETR: tuple[float, float] = (0.60, 0.66)
"""Default of :class:`FusedEstimator`'s ``weights_rtdetr``: RT-DETR's weight per axis (x, y) in the fused position,
YOLOv10's is one minus it. The minimum-variance weights :func:`fusion_weights` of the shipped detectors' errors on
5,520 degraded frames that no benchmark uses (every degradation of ``sourceseek.perception.regimes`` at levels 1
and 2, the presets and occlusion, 60 frames each on the paper's four backgrounds, seed 555 per condition as
``sourceseek evaluate`` derives it; 2026-12-21: 0.599 and 0.657; ``benchmarks/fit_fusion.py`` redoes it)."""

FUSED_AGREE_PX: float = 1.0
"""Default of :class:`FusedEstimator`'s ``agree_px`` (map px): the two estimates are fused when they lie within
it, else RT-DETR's is used. On the fitting frames above no pair of estimates was more than 1 px apart (both
detectors' errors stay below 0.5 px there); a larger gap means one of them took a false box."""

_STAGES = ("eca", "pre", "infer", "post", "total")


class EstimatorError(SourceseekError, ValueError):
    """Bad input to an estimator (wrong frame shape or dtype, unknown kind, missing truth for the oracle)."""


@dataclass(frozen=True)
class PositionEstimate:
    """One frame's position estimate.

    position_px: (2,) float (x, y) in map pixels, or None (no detection, or the best box's centre is off the map).
    model: the detector whose output this is, "yolo" or "rtdetr" (hybrid: the ECA's pick, or the
        fallback's model when ``fallback`` is True), or "fused" (:class:`FusedEstimator`: both detectors' mean).
    confidence: score of the box used (0.0 when there is none).
    n_detections: boxes the detector returned (before taking the highest-confidence one).
    off_map: the best box's centre lies outside the map.
    timings_ms: {"eca", "pre", "infer", "post", "total"} wall-clock milliseconds of this call.
    eca_prob_rtdetr: the ECA's softmax output for RT-DETR (hybrid only, else None).
    fallback: the hybrid's pick found nothing and the other detector's estimate is used.
    escalated: the cascade ran RT-DETR on this frame too (YOLOv10 gave no estimate, or its best box scored below
        ``escalate_below``); ``model`` says whose estimate is used.
    """

    position_px: np.ndarray | None
    model: str
    confidence: float
    n_detections: int
    off_map: bool
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    eca_prob_rtdetr: float | None = None
    fallback: bool = False
    escalated: bool = False

    @property
    def has_estimate(self) -> bool:
        return self.position_px is not None


def check_models_dir(models_dir: str | Path | None) -> None:
    """A ``models_dir`` must be an existing folder (the message says so, rather than asking for a retrain)."""
    if models_dir is None:
        return
    from sourceseek.errors import ModelFileError

    p = Path(models_dir)
    fix = ("pass the folder that holds yolo.onnx, rtdetr.onnx and eca.onnx (what `sourceseek train KIND --out DIR` "
           "exports), or leave it out to use the shipped models")
    if not p.exists():
        raise ModelFileError(p, "no such folder", fix)
    if not p.is_dir():
        raise ModelFileError(p, "is a file, not a folder", fix)


def detector_model_path(kind: str, models_dir: str | Path | None = None) -> Path:
    """The ONNX file of detector ``kind`` ("yolo" or "rtdetr"): ``models_dir/<kind>.onnx`` or the shipped one."""
    from sourceseek.perception import detectors as _det

    if models_dir is None:
        return Path(_det.default_model_path(kind))
    check_models_dir(models_dir)
    return Path(models_dir) / Path(_det.default_model_path(kind)).name


def _eca_path(models_dir: str | Path | None, eca_path: str | Path | None) -> Path:
    """The ECA file: ``eca_path`` (a file, or a shipped variant's name, :data:`~sourceseek.perception.eca.ECA_VARIANTS`),
    else ``models_dir/eca.onnx``, else the shipped one."""
    from sourceseek.perception.eca import ECA_VARIANTS, default_eca_path, eca_variant_path

    if eca_path is not None:
        p = Path(eca_path)
        if isinstance(eca_path, str) and (eca_path in ECA_VARIANTS or (not p.exists() and p.suffix == ""
                                                                        and len(p.parts) == 1)):
            return eca_variant_path(eca_path)  # a variant; another bare name gets the error listing them
        if not p.is_file():
            from sourceseek.perception.eca import EcaError

            raise EcaError(f"eca: {p} is not a file. Fix: give an eca.onnx file, or a shipped ECA by name "
                           f"({', '.join(ECA_VARIANTS)})")
        return p
    if models_dir is not None:
        return Path(models_dir) / "eca.onnx"
    return default_eca_path()


class _Base:
    """Shared frame checks, counters and result assembly."""

    kind: str = ""

    def __init__(self, *, input_shape: tuple[int, int, int], render_scale: float,
                 map_size_px: tuple[float, float]):
        self.input_shape = tuple(int(v) for v in input_shape)
        self.render_scale = render_scale
        try:
            w, h = (float(v) for v in map_size_px)
        except (TypeError, ValueError):
            w = h = math.nan
        if not (math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0):
            raise EstimatorError(f"{self.kind} estimator: map_size_px must be the map's (width, height) in px, two "
                                 f"finite numbers > 0, got {map_size_px!r}. Fix: leave it out for the map the "
                                 f"detectors were exported for (100 x 60), or give e.g. (100, 60)")
        self.map_size_px = (w, h)
        self.last_ran: tuple[str, ...] = ()  # the detectors the last per-frame estimate ran (in_gate_estimate)
        self.counters: dict[str, int] = {"frames": 0, "no_detection": 0, "off_map": 0, "yolo": 0, "rtdetr": 0,
                                         "fused": 0, "fallback": 0, "escalated": 0}

    def _check(self, image) -> np.ndarray:
        if not isinstance(image, np.ndarray):
            raise EstimatorError(f"{self.kind} estimator: expected a numpy uint8 array of shape {self.input_shape} "
                                 f"(H, W, 3), got {type(image).__name__}. Fix: pass the camera frame as rendered")
        if image.dtype != np.uint8:
            raise EstimatorError(f"{self.kind} estimator: expected dtype uint8 (shape {self.input_shape}), got "
                                 f"{image.dtype}. Fix: convert a 0..1 float frame with "
                                 f"(np.clip(img, 0, 1) * 255).round().astype(np.uint8), a 0..255 one with "
                                 f"np.clip(img, 0, 255).round().astype(np.uint8)")
        if image.shape != self.input_shape:
            raise EstimatorError(f"{self.kind} estimator: expected an image of shape {self.input_shape} (H, W, 3), "
                                 f"got {image.shape}. Fix: render with world.Camera(..., scale={self.render_scale})")
        return image

    def _check_batch(self, images) -> np.ndarray:
        if isinstance(images, (list, tuple)):
            for im in images:
                self._check(im)
            images = np.stack(images) if len(images) else np.zeros((0, *self.input_shape), np.uint8)
        if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.ndim != 4 \
                or images.shape[1:] != self.input_shape:
            got = (f"{type(images).__name__} {getattr(images, 'dtype', '')} {getattr(images, 'shape', '')}").strip()
            raise EstimatorError(f"{self.kind} estimator: estimate_batch expects a uint8 array of shape "
                                 f"(B, {', '.join(map(str, self.input_shape))}), got {got}. Fix: stack rendered frames")
        if images.shape[0] == 0:
            raise EstimatorError(f"{self.kind} estimator: estimate_batch got an empty batch. Fix: pass B >= 1 frames")
        return images

    def _from_result(self, res, model: str) -> tuple[np.ndarray | None, float, int, bool]:
        d = res.detections
        i = d.best()
        if i is None:
            return None, 0.0, 0, False
        c = np.array(d.centers_px[i], dtype=float)
        w, h = self.map_size_px
        off = not (0.0 <= c[0] <= w and 0.0 <= c[1] <= h)
        return (None if off else c), float(d.confidence[i]), len(d), off

    def _count(self, r: PositionEstimate) -> PositionEstimate:
        self.counters["frames"] += 1
        self.counters[r.model] += 1
        if r.position_px is None:
            self.counters["no_detection" if not r.off_map else "off_map"] += 1
        if r.fallback:
            self.counters["fallback"] += 1
        if r.escalated:
            self.counters["escalated"] += 1
        return r

    def reset_counters(self) -> None:
        for k in self.counters:
            self.counters[k] = 0


def _stage_times(*results) -> dict[str, float]:
    t = {s: 0.0 for s in _STAGES}
    for res in results:
        for s in ("pre", "infer", "post"):
            t[s] += float(res.timings_ms.get(s, 0.0))
    return t


class DetectorEstimator(_Base):
    """One detector: frame -> box -> centre. ``kind`` is "yolo" or "rtdetr"."""

    def __init__(self, detector, kind: str, *, map_size_px: tuple[float, float] = (100.0, 60.0)):
        self.kind = kind
        self.detector = detector
        self.detectors = {kind: detector}
        super().__init__(input_shape=_frame_shape(detector), render_scale=detector.render_scale,
                         map_size_px=map_size_px)

    def estimate(self, image: np.ndarray) -> PositionEstimate:
        t0 = time.perf_counter()
        image = self._check(image)
        res = self.detector.detect(image)
        self.last_ran = (self.kind,)
        pos, conf, n, off = self._from_result(res, self.kind)
        t = _stage_times(res)
        t["total"] = (time.perf_counter() - t0) * 1e3
        return self._count(PositionEstimate(pos, self.kind, conf, n, off, t))

    def estimate_batch(self, images) -> list[PositionEstimate]:
        """Estimates for a (B, H, W, 3) uint8 batch in one inference call (throughput for sweeps);
        timings are per-frame shares of the batch."""
        t0 = time.perf_counter()
        images = self._check_batch(images)
        results = self.detector.detect_batch(images)
        total = (time.perf_counter() - t0) * 1e3 / len(images)
        out = []
        for res in results:
            pos, conf, n, off = self._from_result(res, self.kind)
            t = _stage_times(res)
            t["total"] = total
            out.append(self._count(PositionEstimate(pos, self.kind, conf, n, off, t)))
        return out


class EcaSchedule:
    """When the hybrid's ECA runs within one run (one per run; state, not a parameter).

    ``interval``: the ECA runs on the run's first perceived frame and then on every ``interval``-th
    perceived frame; in between, the detector it chose last is used again and the ECA is skipped. 1 (the
    default, the paper's) runs it on every frame. The choice depends on the scene's complexity where the
    robot is (background, camera degradation), which changes on the time scale of the robot's motion, not
    from frame to frame: at 50 Hz an interval of 5 re-decides 10 times a second. Call :meth:`due` once per
    perceived frame, then :meth:`record` when it said True."""

    __slots__ = ("interval", "frames", "held")

    def __init__(self, interval: int = 1):
        if isinstance(interval, bool) or not isinstance(interval, (int, np.integer)) or int(interval) < 1:
            raise EstimatorError(f"eca_interval: must be an integer >= 1 (camera frames between ECA decisions), "
                                 f"got {interval!r}. Fix: use 1 (every frame, the paper's) or e.g. 5")
        self.interval = int(interval)
        self.frames = 0  # perceived frames so far in this run
        self.held: tuple[str, float] | None = None  # (model, p_rtdetr) of the last decision

    def due(self) -> bool:
        """Whether the ECA runs on this frame (counts the frame)."""
        k = self.frames
        self.frames += 1
        return self.held is None or k % self.interval == 0

    def record(self, model: str, p_rtdetr: float) -> None:
        self.held = (str(model), float(p_rtdetr))


class HybridEstimator(_Base):
    """The paper's hybrid perception: ECA -> the detector it picks -> estimate."""

    kind = "hybrid"

    def __init__(self, eca, detectors: Mapping[str, Any], *, map_size_px: tuple[float, float] = (100.0, 60.0),
                 threshold: float | None = None, fallback_on_miss: bool = False):
        from sourceseek.perception.eca import EcaError, check_eca_threshold

        shape = _pair_frame_shape(detectors, "hybrid")
        if tuple(eca.input_shape) != shape:
            raise EcaError(f"the ECA ({eca.path}) was exported for frames {eca.input_shape}, the detectors take "
                           f"{shape}. Fix: retrain the ECA with these detectors (`sourceseek train eca`)")
        self.eca = eca
        self.detectors = dict(detectors)
        self.threshold = float(eca.threshold) if threshold is None else check_eca_threshold(threshold)
        self.fallback_on_miss = bool(fallback_on_miss)
        super().__init__(input_shape=shape, render_scale=detectors["yolo"].render_scale, map_size_px=map_size_px)

    def estimate(self, image: np.ndarray, *, schedule: "EcaSchedule | None" = None) -> PositionEstimate:
        """One frame. ``schedule``: the run's :class:`EcaSchedule` (None: the ECA runs on this frame); on a
        frame where it is not due the held choice is used and the ECA does not run (``timings_ms["eca"]`` 0)."""
        t0 = time.perf_counter()
        image = self._check(image)
        if schedule is not None and not schedule.due():
            model, p = schedule.held
        else:
            p = self.eca.prob_rtdetr(image)
            model = "rtdetr" if p >= self.threshold else "yolo"
            if schedule is not None:
                schedule.record(model, p)
        t_eca = (time.perf_counter() - t0) * 1e3
        res = self.detectors[model].detect(image)
        self.last_ran = (model,)
        pos, conf, n, off = self._from_result(res, model)
        results = [res]
        used_fallback = False
        if pos is None and self.fallback_on_miss:
            other = "yolo" if model == "rtdetr" else "rtdetr"
            res2 = self.detectors[other].detect(image)
            self.last_ran = (model, other)
            results.append(res2)
            pos2, conf2, n2, off2 = self._from_result(res2, other)
            if pos2 is not None:
                model, pos, conf, n, off, used_fallback = other, pos2, conf2, n2, off2, True
        t = _stage_times(*results)
        t["eca"] = t_eca
        t["total"] = (time.perf_counter() - t0) * 1e3
        return self._count(PositionEstimate(pos, model, conf, n, off, t, eca_prob_rtdetr=p, fallback=used_fallback))

    def estimate_batch(self, images) -> list[PositionEstimate]:
        """Batched hybrid: the ECA on the whole batch, then each detector on its share in one call.
        Timings are per-frame shares of the batch (eca: the ECA's batch time / B)."""
        t0 = time.perf_counter()
        images = self._check_batch(images)
        b = len(images)
        probs = self.eca.prob_rtdetr_batch(images)
        t_eca = (time.perf_counter() - t0) * 1e3 / b
        models = np.where(probs >= self.threshold, "rtdetr", "yolo")
        results: list[Any] = [None] * b
        for name in ("yolo", "rtdetr"):
            idx = np.flatnonzero(models == name)
            if len(idx):
                for i, res in zip(idx, self.detectors[name].detect_batch(images[idx])):
                    results[i] = res
        fb: dict[int, Any] = {}
        if self.fallback_on_miss:
            for name, other in (("yolo", "rtdetr"), ("rtdetr", "yolo")):
                idx = [i for i in range(b) if models[i] == name and self._from_result(results[i], name)[0] is None]
                if idx:
                    for i, res in zip(idx, self.detectors[other].detect_batch(images[idx])):
                        fb[i] = res
        total = (time.perf_counter() - t0) * 1e3 / b
        out = []
        for i in range(b):
            model = str(models[i])
            pos, conf, n, off = self._from_result(results[i], model)
            used = False
            parts = [results[i]]
            if i in fb:
                parts.append(fb[i])
                other = "yolo" if model == "rtdetr" else "rtdetr"
                pos2, conf2, n2, off2 = self._from_result(fb[i], other)
                if pos2 is not None:
                    model, pos, conf, n, off, used = other, pos2, conf2, n2, off2, True
            t = _stage_times(*parts)
            t["eca"] = t_eca
            t["total"] = total
            out.append(self._count(PositionEstimate(pos, model, conf, n, off, t, eca_prob_rtdetr=float(probs[i]),
                                                    fallback=used)))
        return out


class CascadeEstimator(_Base):
    """YOLOv10 first, RT-DETR where YOLOv10 is unsure (our extension of the paper's hybrid; see the module
    docstring). The choice reads YOLOv10's own output on the frame: RT-DETR also runs where YOLOv10 gives no
    estimate (no box, or its best box's centre off the map) or its best box scores below ``escalate_below``
    (a score in [0, 1]; default :data:`CASCADE_ESCALATE_BELOW`, misses only). The estimate is RT-DETR's
    where RT-DETR finds the robot on the map, else YOLOv10's. Timings add both detectors' stages where both
    ran (``timings_ms["eca"]`` is 0: there is no separate selector network)."""

    kind = "cascade"

    def __init__(self, detectors: Mapping[str, Any], *, map_size_px: tuple[float, float] = (100.0, 60.0),
                 escalate_below: float | None = None):
        shape = _pair_frame_shape(detectors, "cascade")
        thr = CASCADE_ESCALATE_BELOW if escalate_below is None else escalate_below
        try:
            thr_f = float(thr)
        except (TypeError, ValueError):
            thr_f = float("nan")
        if isinstance(thr, bool) or not (0.0 <= thr_f <= 1.0):
            raise EstimatorError(f"cascade estimator: escalate_below must be a box score in [0, 1], got {thr!r}. "
                                 f"Fix: 0 (escalate YOLOv10's misses only, the default), e.g. 0.8, or 1 (RT-DETR "
                                 f"on every frame)")
        self.detectors = dict(detectors)
        self.escalate_below = thr_f
        super().__init__(input_shape=shape, render_scale=detectors["yolo"].render_scale, map_size_px=map_size_px)

    def _escalate(self, pos, conf) -> bool:
        return pos is None or conf < self.escalate_below

    def _combine(self, res_y, first, res_r) -> PositionEstimate:
        """YOLOv10's result and its ``_from_result`` tuple ``first``, RT-DETR's result (None: it did not run) ->
        the estimate (timings without total)."""
        pos, conf, n, off = first
        model, parts = "yolo", [res_y]
        if res_r is not None:
            parts.append(res_r)
            pos2, conf2, n2, off2 = self._from_result(res_r, "rtdetr")
            if pos2 is not None:
                model, pos, conf, n, off = "rtdetr", pos2, conf2, n2, off2
        return PositionEstimate(pos, model, conf, n, off, _stage_times(*parts), escalated=res_r is not None)

    def estimate(self, image: np.ndarray) -> PositionEstimate:
        t0 = time.perf_counter()
        image = self._check(image)
        res_y = self.detectors["yolo"].detect(image)
        first = self._from_result(res_y, "yolo")
        res_r = self.detectors["rtdetr"].detect(image) if self._escalate(*first[:2]) else None
        self.last_ran = ("yolo",) if res_r is None else ("yolo", "rtdetr")
        r = self._combine(res_y, first, res_r)
        r.timings_ms["total"] = (time.perf_counter() - t0) * 1e3
        return self._count(r)

    def estimate_batch(self, images) -> list[PositionEstimate]:
        """Batched cascade: YOLOv10 on the whole batch, then RT-DETR on the escalated frames in one call.
        Timings are per-frame shares of the batch (total)."""
        t0 = time.perf_counter()
        images = self._check_batch(images)
        res_y = self.detectors["yolo"].detect_batch(images)
        firsts = [self._from_result(res, "yolo") for res in res_y]
        esc = [i for i, f in enumerate(firsts) if self._escalate(*f[:2])]
        res_r: dict[int, Any] = {}
        if esc:
            res_r = dict(zip(esc, self.detectors["rtdetr"].detect_batch(images[esc])))
        total = (time.perf_counter() - t0) * 1e3 / len(images)
        out = []
        for i, (ry, first) in enumerate(zip(res_y, firsts)):
            r = self._combine(ry, first, res_r.get(i))
            r.timings_ms["total"] = total
            out.append(self._count(r))
        return out


def fusion_weights(err_yolo_px, err_rtdetr_px) -> tuple[float, float]:
    """RT-DETR's minimum-variance fusion weight per axis from paired signed errors (N, 2) (estimate - truth, map
    px; rows where either is NaN are skipped): w = (var_y - cov) / (var_y + var_r - 2 cov), the weight that
    minimises the variance of (1 - w) e_yolo + w e_rtdetr for correlated errors. Raises :class:`EstimatorError`
    with fewer than 10 complete rows."""
    ey = np.asarray(err_yolo_px, dtype=float).reshape(-1, 2)
    er = np.asarray(err_rtdetr_px, dtype=float).reshape(-1, 2)
    if ey.shape != er.shape:
        raise EstimatorError(f"fusion_weights: err_yolo_px {ey.shape} and err_rtdetr_px {er.shape} differ. Fix: pass "
                             f"the two detectors' errors on the same frames")
    ok = np.isfinite(ey).all(axis=1) & np.isfinite(er).all(axis=1)
    if ok.sum() < 10:
        raise EstimatorError(f"fusion_weights: {int(ok.sum())} frames where both detectors gave an estimate; need "
                             f"at least 10. Fix: pass more frames")
    out = []
    for ax in (0, 1):
        c = np.cov(ey[ok, ax], er[ok, ax])
        den = c[0, 0] + c[1, 1] - 2.0 * c[0, 1]
        out.append(float(np.clip((c[0, 0] - c[0, 1]) / den, 0.0, 1.0)) if den > 0 else 0.5)
    return out[0], out[1]


class FusedEstimator(_Base):
    """Both detectors on every frame, their estimates fused (our extension, not the paper's mechanism; see the
    module docstring). Where both give an estimate within ``agree_px`` (map px; default :data:`FUSED_AGREE_PX`)
    of each other: x = (1 - w_x) x_yolo + w_x x_rtdetr, and the same in y, with ``weights_rtdetr`` = (w_x, w_y)
    in [0, 1] (default :data:`FUSED_WEIGHTS_RTDETR`), model "fused". Where they disagree: RT-DETR's estimate,
    model "rtdetr" (``escalated`` True marks the disagreement). Where one finds nothing: the other's (where neither
    does: no estimate, model "fused"). Confidence: the fused pair's mean score. Timings add both detectors' stages
    (``eca`` is 0)."""

    kind = "fused"

    def __init__(self, detectors: Mapping[str, Any], *, map_size_px: tuple[float, float] = (100.0, 60.0),
                 weights_rtdetr: tuple[float, float] | None = None, agree_px: float | None = None):
        shape = _pair_frame_shape(detectors, "fused")
        w = FUSED_WEIGHTS_RTDETR if weights_rtdetr is None else weights_rtdetr
        try:
            wx, wy = (float(v) for v in w)
        except (TypeError, ValueError):
            wx = wy = float("nan")
        if not (0.0 <= wx <= 1.0 and 0.0 <= wy <= 1.0):
            raise EstimatorError(f"fused estimator: weights_rtdetr must be two weights (x, y) in [0, 1], got {w!r}. "
                                 f"Fix: e.g. {FUSED_WEIGHTS_RTDETR} (the default), (0.5, 0.5), or fit them with "
                                 f"sourceseek.perception.fusion_weights")
        a = FUSED_AGREE_PX if agree_px is None else agree_px
        try:
            a_f = float(a)
        except (TypeError, ValueError):
            a_f = float("nan")
        if isinstance(a, bool) or not (a_f > 0.0) or not np.isfinite(a_f):
            raise EstimatorError(f"fused estimator: agree_px must be a distance > 0 in map px, got {a!r}. "
                                 f"Fix: e.g. {FUSED_AGREE_PX} (the default)")
        self.detectors = dict(detectors)
        self.weights_rtdetr = (wx, wy)
        self.agree_px = a_f
        super().__init__(input_shape=shape, render_scale=detectors["yolo"].render_scale, map_size_px=map_size_px)

    def _combine(self, res_y, res_r) -> PositionEstimate:
        py, cy, ny, oy = self._from_result(res_y, "yolo")
        pr, cr, nr, orr = self._from_result(res_r, "rtdetr")
        t = _stage_times(res_y, res_r)
        if py is not None and pr is not None:
            if math.hypot(pr[0] - py[0], pr[1] - py[1]) <= self.agree_px:
                w = np.asarray(self.weights_rtdetr)
                pos = (1.0 - w) * py + w * pr
                return PositionEstimate(pos, "fused", 0.5 * (cy + cr), max(ny, nr), False, t)
            return PositionEstimate(pr, "rtdetr", cr, nr, False, t, escalated=True)
        if pr is not None:
            return PositionEstimate(pr, "rtdetr", cr, nr, False, t)
        if py is not None:
            return PositionEstimate(py, "yolo", cy, ny, False, t)
        return PositionEstimate(None, "fused", 0.0, max(ny, nr), oy or orr, t)

    def estimate(self, image: np.ndarray) -> PositionEstimate:
        t0 = time.perf_counter()
        image = self._check(image)
        r = self._combine(self.detectors["yolo"].detect(image), self.detectors["rtdetr"].detect(image))
        self.last_ran = ("yolo", "rtdetr")
        r.timings_ms["total"] = (time.perf_counter() - t0) * 1e3
        return self._count(r)

    def estimate_batch(self, images) -> list[PositionEstimate]:
        """Both detectors on the whole batch (one call each); timings are per-frame shares of the batch (total)."""
        t0 = time.perf_counter()
        images = self._check_batch(images)
        res_y = self.detectors["yolo"].detect_batch(images)
        res_r = self.detectors["rtdetr"].detect_batch(images)
        total = (time.perf_counter() - t0) * 1e3 / len(images)
        out = []
        for ry, rr in zip(res_y, res_r):
            r = self._combine(ry, rr)
            r.timings_ms["total"] = total
            out.append(self._count(r))
        return out


class OracleEstimator(_Base):
    """Baseline: runs both detectors and keeps the estimate closer to the true position (needs the truth).

    Its time is both detectors' time; its error is a lower bound for any per-frame selector."""

    kind = "oracle"

    def __init__(self, detectors: Mapping[str, Any], *, map_size_px: tuple[float, float] = (100.0, 60.0)):
        self.detectors = dict(detectors)
        shape = _frame_shape(self.detectors["yolo"])
        super().__init__(input_shape=shape, render_scale=self.detectors["yolo"].render_scale,
                         map_size_px=map_size_px)

    def estimate(self, image: np.ndarray, *, true_position_px=None) -> PositionEstimate:
        if true_position_px is None:
            raise EstimatorError("oracle estimator: estimate(image, true_position_px=(x, y)) needs the true position "
                                 "(map px); it is a baseline, not a deployable estimator")
        truth = np.asarray(true_position_px, dtype=float).reshape(2)
        t0 = time.perf_counter()
        image = self._check(image)
        out = {}
        results = []
        for name in ("yolo", "rtdetr"):
            res = self.detectors[name].detect(image)
            results.append(res)
            out[name] = self._from_result(res, name)
        self.last_ran = ("yolo", "rtdetr")

        def err(name):
            pos = out[name][0]
            return np.inf if pos is None else float(np.hypot(*(pos - truth)))

        # ties and double misses go to the fast model
        model = "rtdetr" if err("rtdetr") < err("yolo") else "yolo"
        pos, conf, n, off = out[model]
        t = _stage_times(*results)
        t["total"] = (time.perf_counter() - t0) * 1e3
        return self._count(PositionEstimate(pos, model, conf, n, off, t))


def rtdetr_second_opinion(estimator, image: np.ndarray, first: PositionEstimate) -> PositionEstimate | None:
    """RT-DETR's estimate of the frame ``image`` that ``estimator`` gave ``first`` for: the closed loop's second
    opinion (``LoopConfig.second_opinion``) where the hybrid or the cascade used YOLOv10 and the loop doubts
    its estimate. None where there is nothing to ask: an estimator without both detectors (a single detector,
    the oracle, which ran both), or a frame RT-DETR already looked at (``first.model`` is RT-DETR's, the
    cascade escalated it, or the hybrid fell back). Timings are RT-DETR's stages and this call's total;
    the estimator's counters are not touched (the loop's frame log records the second opinion)."""
    if not isinstance(estimator, (HybridEstimator, CascadeEstimator)):
        return None
    if first.model == "rtdetr" or first.escalated or first.fallback:
        return None
    t0 = time.perf_counter()
    res = estimator.detectors["rtdetr"].detect(image)
    estimator.last_ran = (*estimator.last_ran, "rtdetr")
    pos, conf, n, off = estimator._from_result(res, "rtdetr")
    t = _stage_times(res)
    t["total"] = (time.perf_counter() - t0) * 1e3
    return PositionEstimate(pos, "rtdetr", conf, n, off, t)


def in_gate_estimate(estimator, prior_px, radius_px: float, min_score: float, *,
                     relative: bool = False) -> PositionEstimate | None:
    """The weaker box near an expected position: after ``estimator.estimate(image)`` (the per-frame path; not
    ``estimate_batch``), the highest-scoring box with a score of at least ``min_score`` (in (0, 1]; it may lie below
    the detectors' calibrated thresholds) whose centre lies within ``radius_px`` (map px) of ``prior_px`` (x, y map
    px) and on the map, among the boxes of the detectors that ran on that frame: RT-DETR's first where it ran and
    has one (the robust model), else YOLOv10's. The boxes are decoded again from each detector's kept output
    (:meth:`OnnxDetector.candidates`: no second inference). None where there is none, or for an estimator
    without detectors; a detector without ``candidates`` (or, with ``relative``, without ``conf_threshold``), e.g. one
    of the user's own, offers none, so the loop runs with it as without the in-gate score. Timings: this call's decode ("post", "total"). The estimator's counters are not touched.
    ``relative``: ``min_score`` is a fraction of each detector's calibrated threshold (``conf_threshold``), so that
    both detectors are asked the same in their own score scale (the loop's ``gate_score`` is such a fraction).

    This is the closed loop's in-gate score (``LoopConfig.gate_score``, :mod:`sourceseek.control.measurement`):
    a box the calibrated threshold refuses is accepted only inside the gate around the controller's own
    estimate, where a false box is unlikely; and ``sourceseek evaluate``'s tracked block applies the same rule
    to a prior drawn around the truth."""
    s = float(min_score)
    if not 0.0 < s <= 1.0:
        raise EstimatorError(f"in_gate_estimate: min_score must be a box score in (0, 1], got {min_score!r}. "
                             f"Fix: e.g. 0.3")
    r = float(radius_px)
    if not (r > 0.0 and np.isfinite(r)):
        raise EstimatorError(f"in_gate_estimate: radius_px must be a distance > 0 in map px, got {radius_px!r}. "
                             f"Fix: the loop's gate radius, e.g. 4")
    dets = getattr(estimator, "detectors", None)
    ran = getattr(estimator, "last_ran", ())
    if not dets or not ran:
        return None
    prior = np.asarray(prior_px, dtype=float).reshape(2)
    w, h = estimator.map_size_px
    t0 = time.perf_counter()
    for name in sorted(dict.fromkeys(ran), key=lambda n: n != "rtdetr"):
        det = dets[name]
        if not hasattr(det, "candidates") or (relative and not hasattr(det, "conf_threshold")):
            continue  # a detector of the user's own without the weaker boxes (or a threshold to scale): none here
        s_det = s * float(det.conf_threshold) if relative else s
        if not s_det > 0.0:
            continue  # a detector with threshold 0 has no weaker boxes to offer
        d = det.candidates(min(s_det, 1.0))
        i = d.best_near(prior, r, s_det)
        if i is None:
            continue
        c = np.array(d.centers_px[i], dtype=float)
        if not (0.0 <= c[0] <= w and 0.0 <= c[1] <= h):
            continue
        ms = (time.perf_counter() - t0) * 1e3
        return PositionEstimate(c, name, float(d.confidence[i]), len(d), False, {"post": ms, "total": ms})
    return None


def _frame_shape(detector) -> tuple[int, int, int]:
    """The (H, W, 3) frame a detector takes."""
    shape = getattr(detector, "frame_shape", None)
    if shape is None:
        shape = detector.input_shape
    shape = tuple(int(v) for v in shape)
    if len(shape) == 2:
        shape = shape + (3,)
    return shape


def _pair_frame_shape(detectors: Mapping[str, Any], kind: str) -> tuple[int, int, int]:
    """The one (H, W, 3) frame both detectors of a two-detector estimator take (else a clear error)."""
    missing = [k for k in ("yolo", "rtdetr") if k not in detectors]
    if missing:
        raise EstimatorError(f"{kind} estimator: detectors {missing} missing; pass both 'yolo' and 'rtdetr'")
    shapes = {k: _frame_shape(d) for k, d in detectors.items()}
    if len(set(shapes.values())) != 1:
        raise EstimatorError(f"{kind} estimator: the detectors take different frames {shapes}. Fix: export both "
                             f"for the same render scale and input size")
    return shapes["yolo"]


def load_estimator(kind: str, *, models_dir: str | Path | None = None, threads: int = 1,
                   map_size_px: tuple[float, float] | None = None, eca_path: str | Path | None = None,
                   threshold: float | None = None, fallback_on_miss: bool = False,
                   escalate_below: float | None = None, fused_weights: tuple[float, float] | None = None,
                   agree_px: float | None = None):
    """Build a position estimator from ONNX models (onnxruntime, no torch).

    kind: "yolo", "rtdetr", "hybrid" (ECA + both detectors), "cascade" (YOLOv10, then RT-DETR where YOLOv10 is
    unsure; :class:`CascadeEstimator`), "fused" (both detectors on every frame, their estimates averaged;
    :class:`FusedEstimator`) or "oracle" (both detectors, truth-based pick).
    models_dir: folder holding ``yolo.onnx`` / ``rtdetr.onnx`` / ``eca.onnx`` (default: the shipped models).
    threads: onnxruntime intra-op threads per detector (the ECA always uses one). map_size_px: (width, height) of the map (px);
    default: the one the detectors were exported for (100 x 60).
    eca_path: overrides the ECA file (a path, or a shipped variant's name: "shipped", "tracked"); threshold: overrides its stored decision threshold on p_rtdetr;
    fallback_on_miss: hybrid only, see the module docstring. escalate_below: cascade only (default
    :data:`CASCADE_ESCALATE_BELOW`). fused_weights, agree_px: fused only (defaults :data:`FUSED_WEIGHTS_RTDETR`,
    :data:`FUSED_AGREE_PX`).
    """
    from sourceseek.perception.detectors import load_detector

    if kind not in ESTIMATOR_KINDS:
        raise EstimatorError(f"unknown estimator {kind!r}. Fix: use one of {', '.join(ESTIMATOR_KINDS)}")

    def det(name):
        path = None if models_dir is None else detector_model_path(name, models_dir)
        return load_detector(name, model_path=path, threads=threads)

    if kind in ("yolo", "rtdetr"):
        d = det(kind)
        return DetectorEstimator(d, kind, map_size_px=map_size_px or d.map_size_px)
    detectors = {"yolo": det("yolo"), "rtdetr": det("rtdetr")}
    map_size_px = map_size_px or detectors["yolo"].map_size_px
    if kind == "oracle":
        return OracleEstimator(detectors, map_size_px=map_size_px)
    if kind == "cascade":
        return CascadeEstimator(detectors, map_size_px=map_size_px, escalate_below=escalate_below)
    if kind == "fused":
        return FusedEstimator(detectors, map_size_px=map_size_px, weights_rtdetr=fused_weights, agree_px=agree_px)
    from sourceseek.perception.eca import EcaModel

    # The ECA always runs on one thread: it is tiny, and an idle multi-thread pool spinning right after the
    # ECA's run steals cores from the detector that runs next (measured: 2x slower hybrid at threads=2).
    eca = EcaModel(_eca_path(models_dir, eca_path), threads=1)
    return HybridEstimator(eca, detectors, map_size_px=map_size_px, threshold=threshold,
                           fallback_on_miss=fallback_on_miss)
