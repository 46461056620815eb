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

from sourceseek.errors import ConfigError
from sourceseek.world.camera_levels import DEGRADATIONS, LEVELS, TRAIN_LEVEL_GRID  # noqa: F401 (re-exported)
from sourceseek.world.camera_levels import degradation_text as _degradation_text
from sourceseek.world.camera_levels import random_degradation  # noqa: F401 (re-exported)

__all__ = ["LEVELS", "DEGRADATIONS", "DEFAULT_LEVELS", "Regime", "parse_regime", "degradation_text",
           "random_degradation", "default_regimes", "regime_camera_kwargs", "regime_model", "is_degraded", "RegimeError"]


class RegimeError(ConfigError):
    """A regime string that names no known regime or an invalid level (field ``regimes``)."""

    def __init__(self, problem: str, fix: str, field: str = "regimes"):
        super().__init__(field, problem, fix)

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.problem, self.fix, self.field))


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
    """Camera-model text of effect ``name`` at ``level`` in [0, 2] (``"all"``: every effect); see
    :func:`sourceseek.world.camera_levels.degradation_text` (the one home of the levels). Raises
    :class:`RegimeError`."""
    try:
        return _degradation_text(name, level, field="regimes")
    except ConfigError as exc:
        raise RegimeError(exc.problem, exc.fix) from None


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
    """A regime with a camera degradation other than occlusion bubbles alone (decided by its camera model, so that
    camera-model text means what its named form means: ``occlusion=3`` is ``occluded``, ``jpeg=off`` clean)."""
    return regime_model(regime).has_image_effects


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
