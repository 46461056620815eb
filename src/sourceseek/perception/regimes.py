"""Test and training regimes for the perception, on the world's camera model.

An offline module (evaluation, ECA labelling and training; it imports :mod:`sourceseek.world`); the
runtime perception never imports it.

A *regime* is a string:

* ``"clean"`` — the identity camera;
* ``"occluded"`` — the paper's translucent occlusion bubbles (``occlusion=3``; test time only, as
  in the paper);
* ``"mild"``, ``"harsh"`` — the camera model's presets (every effect at once,
  :data:`sourceseek.world.camera_model.PRESET_TEXT`);
* ``"NAME@LEVEL"`` — one effect of the camera model at level 1 (its value in the ``mild`` preset)
  or 2 (its value in ``harsh``), or any level in between / below, e.g. ``"defocus@2"`` =
  ``defocus=1``; see :data:`LEVELS`;
* any other camera-model text (``"motion_blur=5ms,jpeg=30"``), used as it is.

:func:`degradation_text` interpolates an effect's level continuously (0 = off, 1 = mild, 2 = harsh);
the ECA's training frames draw from it (:func:`random_degradation`), the effect ``"all"`` meaning
every effect at once (level 1 = the mild preset, 2 = harsh).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sourceseek.errors import ConfigError

__all__ = ["LEVELS", "DEGRADATIONS", "DEFAULT_LEVELS", "Regime", "parse_regime", "degradation_text",
           "random_degradation", "default_regimes", "regime_camera_kwargs", "regime_model", "is_degraded", "RegimeError"]


class RegimeError(ConfigError):
    """A regime string that names no known regime or an invalid level (field ``regimes``)."""

    def __init__(self, problem: str, fix: str, field: str = "regimes"):
        super().__init__(field, problem, fix)

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.problem, self.fix, self.field))


LEVELS: dict[str, tuple[float, float, float]] = {
    # name: (value when off, level 1 = the mild preset's, level 2 = the harsh preset's)
    "motion_blur": (0.0, 5.0, 10.0),      # exposure, ms
    "defocus": (0.0, 0.5, 1.0),           # blur-disc radius, map px
    "noise": (400.0, 40.0, 12.0),         # SNR at mid-grey (interpolated in log; 400 ~ no visible noise)
    "low_light": (1.0, 0.85, 0.5),        # light level
    "contrast": (1.0, 0.9, 0.7),          # scene contrast
    "haze": (0.0, 0.1, 0.3),              # haze density
    "glare": (0.0, 0.15, 0.4),            # glare peak
    "jpeg": (100.0, 80.0, 30.0),          # JPEG quality (off at level 0)
    "shadow": (0.0, 0.3, 0.6),            # light lost in the cloud-shadow band
    "haze_band": (0.0, 0.3, 0.6),         # haze density in the haze band
}
"""Per camera-model effect, its value at levels 0, 1 and 2 (see the module doc)."""

DEGRADATIONS = tuple(LEVELS)
DEFAULT_LEVELS = (1, 2)


@dataclass(frozen=True)
class Regime:
    """A parsed regime: ``kind`` "clean" | "occluded" | "preset" | "degraded" | "custom"; ``degradation``
    and ``level`` for one effect; ``text`` the camera-model text it stands for."""

    kind: str
    text: str
    degradation: str | None = None
    level: float | None = None
    label: str | None = None

    @property
    def name(self) -> str:
        return self.label or self.text


def _level_str(level: float) -> str:
    return str(int(level)) if float(level).is_integer() else f"{level:g}"


def degradation_text(name: str, level: float) -> str:
    """Camera-model text of effect ``name`` at ``level`` in [0, 2] (``"all"``: every effect), linear
    between the values of :data:`LEVELS` (the SNR in log space; JPEG quality rounded, off at 0)."""
    if name == "all":
        return ",".join(t for t in (degradation_text(n, level) for n in LEVELS) if t) or "clean"
    if name not in LEVELS:
        raise RegimeError(f"unknown degradation {name!r}", f"use one of {', '.join(LEVELS)} or all")
    level = float(level)
    if not (math.isfinite(level) and 0.0 <= level <= 2.0):
        raise RegimeError(f"degradation {name}: level must be in [0, 2], got {level:g}", "use 1 (mild) or 2 (harsh)")
    if level == 0.0:
        return ""
    v0, v1, v2 = LEVELS[name]
    a, b, t = (v0, v1, level) if level <= 1.0 else (v1, v2, level - 1.0)
    v = math.exp((1 - t) * math.log(a) + t * math.log(b)) if name == "noise" else (1 - t) * a + t * b
    if name == "motion_blur":
        return f"motion_blur={v:.4g}ms"
    if name == "jpeg":
        return f"jpeg={int(round(v))}"
    return f"{name}={v:.4g}"


def parse_regime(text: str) -> Regime:
    """A regime string (see the module doc) -> :class:`Regime`; a clear error otherwise."""
    from sourceseek.world.camera_model import PRESET_TEXT, parse_degrade
    from sourceseek.world.scenario import ScenarioError

    s = str(text).strip()
    if s == "clean":
        return Regime("clean", "clean")
    if s == "occluded":
        return Regime("occluded", "occlusion=3", label="occluded")
    if s in PRESET_TEXT:
        return Regime("preset", s)
    name, sep, lv = s.partition("@")
    if sep:
        if name not in LEVELS and name != "all":
            raise RegimeError(f"regime {text!r}: unknown degradation {name!r}",
                              f"write NAME@LEVEL with NAME one of {', '.join(LEVELS)}, e.g. 'defocus@2'")
        try:
            level = float(lv)
        except ValueError:
            raise RegimeError(f"regime {text!r}: level {lv!r} is not a number", "use 1 (mild) or 2 (harsh)") from None
        if not (math.isfinite(level) and 0.0 < level <= 2.0):
            raise RegimeError(f"regime {text!r}: level must be in (0, 2], got {level:g}", "use 1 (mild) or 2 (harsh)")
        return Regime("degraded", degradation_text(name, level), name, level, label=f"{name}@{_level_str(level)}")
    try:
        model = parse_degrade(s, field_name="regime")
    except ScenarioError as exc:
        raise RegimeError(f"regime {text!r}: not clean, occluded, mild, harsh, NAME@LEVEL or camera-model text "
                          f"({exc.problem})", f"use one of those, NAME one of {', '.join(LEVELS)}") from None
    return Regime("custom", model.to_text())


def default_regimes(levels=DEFAULT_LEVELS) -> tuple[str, ...]:
    """clean, every effect at each of ``levels``, the mild and harsh presets, occluded."""
    return ("clean", *(f"{d}@{lv}" for d in LEVELS for lv in levels), "mild", "harsh", "occluded")


def is_degraded(regime: str) -> bool:
    """A regime with a camera degradation other than occlusion bubbles alone."""
    return parse_regime(regime).kind in ("degraded", "preset", "custom")


def regime_model(regime: str | Regime, *, base: str | None = "clean", pool_size: int | None = None):
    """The world ``CameraModel`` of a regime, applied on top of ``base`` (camera-model text)."""
    from sourceseek.world.camera_model import CameraModel, parse_degrade

    r = parse_regime(regime) if isinstance(regime, str) else regime
    start = CameraModel() if pool_size is None else CameraModel(pool_size=int(pool_size))
    model = parse_degrade(base or "clean", base=start)
    return parse_degrade("" if r.text == "clean" else r.text, base=model)


def regime_camera_kwargs(regime: str | Regime, *, base: str | None = "clean") -> dict[str, Any]:
    """The ``degrade=`` keyword of ``world.Camera`` for a regime (None for the identity)."""
    model = regime_model(regime, base=base)
    return {"degrade": None if model.is_identity else model}


TRAIN_LEVEL_GRID = (0.5, 1.0, 1.5, 2.0)
"""Levels the ECA's training frames draw from (a grid, so that the cameras can be reused)."""


def random_degradation(rng: np.random.Generator, *, max_level: float = 2.0, p_all: float = 0.4) -> tuple[str, float]:
    """An effect name (``"all"`` with probability ``p_all``) and a level from :data:`TRAIN_LEVEL_GRID`
    up to ``max_level`` (ECA training frames)."""
    grid = [lv for lv in TRAIN_LEVEL_GRID if lv <= max_level] or [max_level]
    name = "all" if rng.random() < p_all else DEGRADATIONS[int(rng.integers(len(DEGRADATIONS)))]
    return name, float(grid[int(rng.integers(len(grid)))])
