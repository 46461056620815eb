"""Detector output: boxes in **map pixels**, validated, immutable.

A :class:`Detections` holds N boxes of one frame (supervision-style arrays):

* ``xyxy``       (N, 4) float64 — x1, y1, x2, y2 in map pixels (origin top-left, x right, y down);
* ``confidence`` (N,)   float64 — detector score in [0, 1];
* ``class_id``   (N,)   int64   — class index (the robot is class 0).

Zero boxes is a valid, ordinary value (``len(d) == 0``, ``d.best() is None``): a detector
never raises because it found nothing. The position estimate of a frame is the centre
of the highest-confidence box (:meth:`Detections.best`, :attr:`Detections.centers_px`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

__all__ = ["Detections", "DetectionResult"]


def _as_array(name: str, value, dtype, ndim: int) -> np.ndarray:
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.size == 0:
        arr = arr.reshape((0, 4) if ndim == 2 else (0,))
    if arr.ndim != ndim:
        raise ValueError(f"Detections.{name}: expected a {ndim}-d array, got shape {arr.shape}. "
                         f"Fix: pass {'(N, 4)' if ndim == 2 else '(N,)'} values")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Detections:
    """Boxes of one frame in map pixels. Immutable; validated on construction."""

    xyxy: np.ndarray
    confidence: np.ndarray
    class_id: np.ndarray

    def __post_init__(self):
        xyxy = _as_array("xyxy", self.xyxy, np.float64, 2)
        conf = _as_array("confidence", self.confidence, np.float64, 1)
        cls = _as_array("class_id", self.class_id, np.int64, 1)
        if xyxy.shape[1] != 4:
            raise ValueError(f"Detections.xyxy: expected shape (N, 4), got {xyxy.shape}. Fix: pass x1, y1, x2, y2 per box")
        n = xyxy.shape[0]
        if conf.shape != (n,) or cls.shape != (n,):
            raise ValueError(f"Detections: xyxy has {n} boxes but confidence has shape {conf.shape} and class_id "
                             f"{cls.shape}. Fix: pass one confidence and one class_id per box")
        if not (np.all(np.isfinite(xyxy)) and np.all(np.isfinite(conf))):
            raise ValueError("Detections: xyxy/confidence contain NaN or inf. Fix: drop non-finite boxes first")
        if np.any(xyxy[:, 2] < xyxy[:, 0]) or np.any(xyxy[:, 3] < xyxy[:, 1]):
            raise ValueError("Detections.xyxy: a box has x2 < x1 or y2 < y1. Fix: order corners as x1, y1, x2, y2")
        object.__setattr__(self, "xyxy", xyxy)
        object.__setattr__(self, "confidence", conf)
        object.__setattr__(self, "class_id", cls)

    @classmethod
    def empty(cls) -> "Detections":
        """No boxes."""
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.xyxy.shape[0])

    @property
    def centers_px(self) -> np.ndarray:
        """(N, 2) box centres (x, y) in map pixels."""
        return np.stack([(self.xyxy[:, 0] + self.xyxy[:, 2]) / 2.0,
                         (self.xyxy[:, 1] + self.xyxy[:, 3]) / 2.0], axis=1)

    def best(self) -> int | None:
        """Index of the highest-confidence box, or None when there are none."""
        if len(self) == 0:
            return None
        return int(np.argmax(self.confidence))

    def best_center_px(self) -> np.ndarray | None:
        """(2,) centre of the highest-confidence box in map pixels, or None."""
        i = self.best()
        return None if i is None else self.centers_px[i]

    def best_near(self, center_px, radius_px: float, min_score: float = 0.0) -> int | None:
        """Index of the highest-confidence box scoring at least ``min_score`` whose centre lies within
        ``radius_px`` (map px, inclusive) of ``center_px`` (x, y map px), or None when there is none."""
        if len(self) == 0:
            return None
        c = np.asarray(center_px, dtype=np.float64).reshape(2)
        d = self.centers_px - c
        ok = (np.hypot(d[:, 0], d[:, 1]) <= float(radius_px)) & (self.confidence >= float(min_score))
        if not ok.any():
            return None
        idx = np.flatnonzero(ok)
        return int(idx[np.argmax(self.confidence[idx])])

    def off_map_mask(self, map_width_px: float, map_height_px: float) -> np.ndarray:
        """(N,) bool: box centre outside the closed map rectangle [0, W] x [0, H] (px)."""
        c = self.centers_px
        return (c[:, 0] < 0) | (c[:, 0] > map_width_px) | (c[:, 1] < 0) | (c[:, 1] > map_height_px)


@dataclass(frozen=True)
class DetectionResult:
    """One frame's detections and where the time went.

    ``timings_ms``: wall-clock milliseconds of ``"pre"`` (resize, normalise), ``"infer"``
    (onnxruntime; for a batch, the batch's inference time divided by its size) and
    ``"post"`` (decode, map back to map pixels). ``n_off_map``: how many boxes have their
    centre outside the map (they are kept in ``detections``; the caller decides).
    """

    detections: Detections
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    n_off_map: int = 0

    @property
    def n_detections(self) -> int:
        return len(self.detections)
