"""The one home of constants and checks that several layers share.

This module sits at the bottom of the package (it imports only :mod:`sourceseek.errors`), so world, control,
perception, closedloop, experiments and the CLI can all take their defaults and checks from here
instead of writing their own copies:

- :data:`PAPER_BACKGROUNDS`: the paper's four test backgrounds (Fig. 4), in order.
- :data:`EVAL_SEED`: the seed of the Table-1 test frames (fresh, not a training seed).
- :data:`DETECTOR_KINDS`: the two trained detectors (also the ECA's two classes).
- :data:`POSITION_SOURCES`: every position source the loop accepts, from the CLI (``--detector``)
  and from a scenario's ``[camera] detector`` alike.
- :data:`BETWEEN_FRAMES_MODES`, :data:`CAMERA_RATE_HZ`, :data:`BETWEEN_FRAMES`, :data:`DETECTOR`:
  the camera's choices and defaults.
- :func:`check_rate_hz`, :func:`check_choice`: the checks, raising
  :class:`sourceseek.errors.ConfigError` (field, problem, fix).
"""

from __future__ import annotations

import math
from typing import Any, Iterable

from .errors import ConfigError

__all__ = [
    "PAPER_BACKGROUNDS",
    "EVAL_SEED",
    "DETECTOR_KINDS",
    "POSITION_SOURCES",
    "POSITION_SOURCE_LABELS",
    "BETWEEN_FRAMES_MODES",
    "CAMERA_RATE_HZ",
    "BETWEEN_FRAMES",
    "DETECTOR",
    "check_rate_hz",
    "check_choice",
]


PAPER_BACKGROUNDS: tuple[str, ...] = ("grassland", "cracked_land", "ocean1", "ocean2")
"""The paper's four test backgrounds (Fig. 4: grassland, cracked land, two oceans), in order."""

EVAL_SEED: int = 20261213
"""Seed of the Table-1 test frames (``sourceseek evaluate``, ``reproduce``); not a training seed."""

DETECTOR_KINDS: tuple[str, str] = ("yolo", "rtdetr")
"""The trained detectors, fast then robust: YOLOv10 and RT-DETR. The ECA's class 0 / class 1."""

POSITION_SOURCES: tuple[str, ...] = DETECTOR_KINDS + ("hybrid", "oracle", "exact", "noisy")
"""Where the loop's position comes from: a detector alone, the hybrid (the ECA picks a detector per
frame), the oracle selector (the better detector per frame, from the truth: a lower bound for any
selector), the exact position (no camera) or a noisy oracle with dropouts and outliers (no camera)."""

POSITION_SOURCE_LABELS: dict[str, str] = {"yolo": "YOLOv10", "rtdetr": "RT-DETR", "hybrid": "hybrid (ECA)",
                                          "oracle": "oracle selector", "exact": "exact position",
                                          "noisy": "noisy oracle"}
"""Display names of :data:`POSITION_SOURCES` in tables and figures."""

BETWEEN_FRAMES_MODES: tuple[str, str] = ("zoh", "dead_reckoning")
"""Between camera frames the estimate is held (zero-order hold) or dead-reckoned (last estimate plus
the commanded displacement since that frame)."""

CAMERA_RATE_HZ: float = 50.0
"""Default camera frame rate (Hz) of the loop, the scenario's ``[camera] rate_hz`` and every
camera-based measurement."""

BETWEEN_FRAMES: str = "dead_reckoning"
"""Default of ``[camera] between_frames`` / ``--between-frames``."""

DETECTOR: str = "hybrid"
"""Default of ``[camera] detector`` / ``--detector``."""


def check_rate_hz(value: Any, field: str) -> float:
    """A camera rate in Hz: a finite number >= 0 (0 = a frame at every integration step).

    Returns it as a float; raises :class:`~sourceseek.errors.ConfigError` naming ``field`` otherwise.
    """
    fix = "give a frame rate in Hz, or 0 for a frame every integration step"
    if isinstance(value, (bool, str)):  # strict: true or "50" is not a rate
        raise ConfigError(field, f"expected a number in Hz, got {value!r}", fix)
    try:
        rate = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field, f"expected a number in Hz, got {value!r}", fix) from None
    if not math.isfinite(rate) or rate < 0:
        raise ConfigError(field, f"must be >= 0 Hz, got {value!r}", fix)
    return rate


def check_choice(value: Any, choices: Iterable[str], field: str, *, what: str = "value") -> str:
    """``value`` must be one of ``choices``; raises :class:`~sourceseek.errors.ConfigError` naming ``field`` otherwise."""
    choices = tuple(choices)
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(field, f"unknown {what} {value!r}", "use one of " + ", ".join(f'"{c}"' for c in choices))
    return value
