"""Levels of the camera model's effects, and per-image mixtures of camera models.

One home for what a *level* of a degradation means (used by the dataset export here, and by the
perception's regimes, evaluation and ECA training above): each effect of
:mod:`sourceseek.world.camera_model` has a value when off (level 0), at level 1 (about the ``mild``
preset's value) and at level 2 (about ``harsh``); :func:`degradation_text` interpolates between
them, ``"all"`` meaning every effect at once.

:class:`DegradeMix` is a seeded per-image choice of camera model for training data
(``sourceseek dataset --degrade-mix``):

* ``"random"`` or ``"random:MAX"`` or ``"random:MAX:P_CLEAN"``: each image is clean with probability
  ``P_CLEAN`` (default 0.25), otherwise one effect (or ``all`` with probability 0.4) at a level drawn
  from :data:`TRAIN_LEVEL_GRID` up to ``MAX`` (default 2);
* ``"A|B|C"``: each image takes one of the camera-model texts A, B, C (presets or ``NAME=LEVEL``
  items, e.g. ``clean|mild|harsh``) with equal probability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sourceseek.errors import ConfigError

__all__ = ["LEVELS", "DEGRADATIONS", "TRAIN_LEVEL_GRID", "degradation_text", "random_degradation", "DegradeMix",
           "parse_degrade_mix"]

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

TRAIN_LEVEL_GRID = (0.5, 1.0, 1.5, 2.0)
"""Levels that training frames draw from (a grid, so that the cameras can be reused)."""


def degradation_text(name: str, level: float, *, field: str = "degrade") -> str:
    """Camera-model text of effect ``name`` at ``level`` in [0, 2] (``"all"``: every effect), linear
    between the values of :data:`LEVELS` (the SNR in log space; JPEG quality rounded, off at 0)."""
    if name == "all":
        return ",".join(t for t in (degradation_text(n, level, field=field) for n in LEVELS) if t) or "clean"
    if name not in LEVELS:
        raise ConfigError(field, f"unknown degradation {name!r}", f"use one of {', '.join(LEVELS)} or all")
    level = float(level)
    if not (math.isfinite(level) and 0.0 <= level <= 2.0):
        raise ConfigError(field, f"degradation {name}: level must be in [0, 2], got {level:g}",
                          "use 1 (mild) or 2 (harsh)")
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


def random_degradation(rng: np.random.Generator, *, max_level: float = 2.0, p_all: float = 0.4) -> tuple[str, float]:
    """An effect name (``"all"`` with probability ``p_all``) and a level from :data:`TRAIN_LEVEL_GRID`
    up to ``max_level``."""
    grid = [lv for lv in TRAIN_LEVEL_GRID if lv <= max_level] or [max_level]
    name = "all" if rng.random() < p_all else DEGRADATIONS[int(rng.integers(len(DEGRADATIONS)))]
    return name, float(grid[int(rng.integers(len(grid)))])


@dataclass(frozen=True)
class DegradeMix:
    """A seeded per-image choice of camera-model text (see the module doc). ``text`` is what the user
    wrote (recorded in the dataset's config); :meth:`plan` gives the text of each image."""

    text: str
    choices: tuple[str, ...] = ()
    max_level: float = 2.0
    p_clean: float = 0.25

    @property
    def is_random(self) -> bool:
        return not self.choices

    def plan(self, n: int, seed: int) -> list[str]:
        """Camera-model text per image (``"clean"`` for the identity), a pure function of (seed, n)."""
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xDE6A])
        if not self.is_random:
            idx = rng.integers(0, len(self.choices), int(n))
            return [self.choices[int(i)] for i in idx]
        out = []
        for _ in range(int(n)):
            if rng.random() < self.p_clean:
                out.append("clean")
            else:
                name, level = random_degradation(rng, max_level=self.max_level)
                out.append(degradation_text(name, level))
        return out


def parse_degrade_mix(text: str, *, field: str = "degrade_mix") -> DegradeMix:
    """``"random[:MAX[:P_CLEAN]]"`` or ``"A|B|..."`` -> :class:`DegradeMix` (each choice checked
    with :func:`sourceseek.world.camera_model.parse_degrade`); a clear error otherwise."""
    from .camera_model import parse_degrade

    s = str(text).strip()
    if not s:
        raise ConfigError(field, "empty mixture", "write random, random:2, or choices such as clean|mild|harsh")
    if s == "random" or s.startswith("random:"):
        parts = s.split(":")[1:]
        if len(parts) > 2:
            raise ConfigError(field, f"{s!r} has more than two parameters", "write random:MAX or random:MAX:P_CLEAN")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ConfigError(field, f"{s!r}: the parameters must be numbers",
                              "write e.g. random:2 (levels up to 2) or random:2:0.25 (25 % clean)") from None
        max_level = vals[0] if vals else 2.0
        p_clean = vals[1] if len(vals) > 1 else 0.25
        if not (math.isfinite(max_level) and 0.0 < max_level <= 2.0):
            raise ConfigError(field, f"maximum level {max_level:g} is outside (0, 2]", "use 1 (mild) to 2 (harsh)")
        if not (math.isfinite(p_clean) and 0.0 <= p_clean <= 1.0):
            raise ConfigError(field, f"clean share {p_clean:g} is outside [0, 1]", "use e.g. 0.25")
        return DegradeMix(s, (), max_level, p_clean)
    choices = tuple(c.strip() for c in s.split("|"))
    if any(not c for c in choices):
        raise ConfigError(field, f"{s!r} has an empty choice", "separate camera-model texts by |, e.g. clean|mild|harsh")
    for c in choices:
        parse_degrade(c, field_name=field)  # raises naming the field
    return DegradeMix(s, choices)
