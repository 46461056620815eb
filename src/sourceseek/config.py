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
- :func:`check_rate_hz`, :func:`check_choice`, :func:`check_number`, :func:`check_positive`,
  :func:`check_nonneg`: the checks, raising :class:`sourceseek.errors.ConfigError` (field, problem, fix);
  the scenario's sections use the number checks too (strict: ``true`` or ``"5"`` is not a number).
- :class:`ControllerConfig`: the hybrid extremum seeker's gains, the one home of their defaults and
  checks: the scenario's ``[controller]`` table *is* this class (``world.scenario.ControllerSpec``), the
  controller takes it as its parameters (``control.HybridESParams``), and the command line's
  ``--controller KEY=VALUE`` items and their help come from it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Iterable, Literal

from .errors import ConfigError

__all__ = [
    "PAPER_BACKGROUNDS",
    "EVAL_SEED",
    "DETECTOR_KINDS",
    "POSITION_SOURCES",
    "POSITION_SOURCE_LABELS",
    "COMPARED_SOURCES",
    "CAMERA_FREE_SOURCES",
    "BETWEEN_FRAMES_MODES",
    "CAMERA_RATE_HZ",
    "BETWEEN_FRAMES",
    "DETECTOR",
    "check_rate_hz",
    "check_choice",
    "check_number",
    "check_positive",
    "check_nonneg",
    "MAX_GAIN",
    "ControllerConfig",
]


PAPER_BACKGROUNDS: tuple[str, ...] = ("grassland", "cracked_land", "ocean1", "ocean2")
"""The paper's four test backgrounds (Fig. 4: grassland, cracked land, two oceans), in order."""

EVAL_SEED: int = 20261213
"""Seed of the Table-1 test frames (``sourceseek evaluate``, ``reproduce``); not a training seed."""

DETECTOR_KINDS: tuple[str, str] = ("yolo", "rtdetr")
"""The trained detectors, fast then robust: YOLOv10 and RT-DETR. The ECA's class 0 / class 1."""

POSITION_SOURCES: tuple[str, ...] = DETECTOR_KINDS + ("hybrid", "cascade", "fused", "oracle", "exact", "noisy",
                                                                "odometry")
"""Where the loop's position comes from: a detector alone, the hybrid (the ECA picks a detector per
frame), the cascade (YOLOv10 on every frame, RT-DETR too where YOLOv10 finds nothing or is unsure; our
extension, ``perception.CascadeEstimator``), both detectors fused on every frame (our extension,
``perception.FusedEstimator``: the most accurate and the slowest), the oracle selector (the better detector per frame, from the truth: a lower bound for any
selector), the exact position (no camera), a noisy oracle with dropouts and outliers (no camera), or odometry
only (no camera: the known start, then the loop's dead reckoning alone, with its odometry error; the baseline
that shows whether perception carries a run)."""

CAMERA_FREE_SOURCES: tuple[str, ...] = ("exact", "noisy", "odometry")
"""The position sources without a camera: occlusion and camera degradations change nothing for them."""

COMPARED_SOURCES: tuple[str, ...] = tuple(d for d in POSITION_SOURCES if d not in ("noisy", "fused"))
"""The position sources ``reproduce`` compares in the closed loop by default: every one but the noisy oracle and
the fused estimator (both detectors on every frame: not a selector, and the plan's slowest source; name it in
``reproduce --detectors`` to add it)."""

POSITION_SOURCE_LABELS: dict[str, str] = {"yolo": "YOLOv10", "rtdetr": "RT-DETR", "hybrid": "hybrid (ECA)",
                                          "cascade": "cascade (YOLOv10, RT-DETR where unsure)",
                                          "fused": "fused (both, averaged)",
                                          "oracle": "oracle selector", "exact": "exact position",
                                          "noisy": "noisy oracle", "odometry": "odometry only (no camera)"}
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


# --------------------------------------------------------------------------- strict numbers


def type_name(value: Any) -> str:
    """E.g. "a boolean true", "a string '5'" (TOML spelling for booleans)."""
    kind = {bool: "a boolean", str: "a string", list: "an array", tuple: "an array", dict: "a table"}.get(
        type(value), type(value).__name__)
    shown = ("true" if value else "false") if isinstance(value, bool) else repr(value)
    return f"{kind} {shown}"


def is_number_text(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def is_whole_number(value) -> bool:
    """Whether ``value`` is a finite real number with an integer value (3, 3.0, np.int64(3); not True, "3", None,
    NaN or inf), so that ``int(value)`` neither raises nor rounds."""
    if isinstance(value, (bool, str, bytes)):
        return False
    try:
        return math.isfinite(float(value)) and int(value) == value
    except (TypeError, ValueError, OverflowError):
        return False


def check_number(field: str, value: Any) -> float:
    """A finite float. Strict: a boolean (``true``) or a string (``"5"``) is not a number (numpy
    scalars are). Raises :class:`~sourceseek.errors.ConfigError` naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        fix = "write a plain number"
        if isinstance(value, str):
            fix = f"write {value.strip()} without quotes" if is_number_text(value) else "write a plain number, e.g. 5"
        raise ConfigError(field, f"expected a number, got {type_name(value)}", fix)
    try:
        v = float(value)
    except OverflowError:
        raise ConfigError(field, f"{value!r} is too large for a float", "use a value below 1e300") from None
    if not math.isfinite(v):
        raise ConfigError(field, f"must be finite, got {value!r}", "replace NaN/inf with a finite number")
    return v


def check_positive(field: str, value: Any, *, maximum: float | None = None, minimum: float = 0.0) -> float:
    """A finite number > ``minimum`` (0 by default) and, if given, <= ``maximum``."""
    v = check_number(field, value)
    if v <= minimum:
        raise ConfigError(field, f"must be > {minimum:g}, got {v:g}",
                          "use a strictly positive value" if minimum == 0 else f"use a value above {minimum:g}")
    if maximum is not None and v > maximum:
        raise ConfigError(field, f"must be <= {maximum:g}, got {v:g}", f"use a value up to {maximum:g}")
    return v


def check_nonneg(field: str, value: Any) -> float:
    """A finite number >= 0."""
    v = check_number(field, value)
    if v < 0:
        raise ConfigError(field, f"must be >= 0, got {v:g}", "use zero or a positive value")
    return v


# --------------------------------------------------------------------------- the controller's gains

MAX_GAIN = 1e6
"""Largest controller gain/frequency accepted (the paper's are below 100; 1e300 overflows in the first step)."""

_POSITIVE_GAINS = ("a", "k", "omega", "rho_b", "barrier_gain", "v_floor", "v_max", "chi", "lam")


@dataclass(frozen=True)
class ControllerConfig:
    """Gains of the hybrid extremum seeker, in **controller units** (1 unit = 100 px) and seconds.

    The one home of these defaults and checks. The scenario's ``[controller]`` table is this class
    (``sourceseek.world.scenario.ControllerSpec`` is the same class), the controller takes it as its
    parameters (``sourceseek.control.HybridESParams`` is the same class) and the command line's
    ``--controller KEY=VALUE`` items and their help come from its fields. Errors name
    ``controller.<field>`` whichever way the value came in (TOML, Python, command line).

    ``covering_margin_px`` is the one field in pixels: the scenario adds it to each obstacle's
    covering radius (the controller itself receives the covering, already in units).
    Defaults rho_b = 0.01 (acts within 10 px) and barrier_gain = 300: the printed barrier (gain 1)
    is too weak against the 5 px dither (docs/control.md); priority "flow" (not the HDS
    convention "jump") widens the effective band from chi - lam to chi and cuts the dither-driven
    chattering.
    """

    a: float = field(default=0.05, metadata={"help": "dither amplitude, units (0.05 = 5 px)"})
    k: float = field(default=0.05, metadata={"help": "gradient gain, 1/s"})
    omega: float = field(default=80.0, metadata={"help": "dither frequency, rad/s"})
    chi: float = field(default=1.1, metadata={"help": "hysteresis: flow set V_q <= chi V_(3-q); chi - lam > 1"})
    lam: float = field(default=0.09, metadata={"help": "hysteresis: jump set V_q >= (chi - lam) V_(3-q)"})
    rho_b: float = field(default=0.01, metadata={
        "help": "barrier cut-off, a squared distance in units^2 (0.01 acts within 10 px): "
                "B(s) = (s - rho_b)^2 log(1/s) on 0 < s < rho_b, 0 beyond"})
    barrier_gain: float = field(default=300.0, metadata={"help": "barrier weight beta"})
    covering_margin_px: float = field(default=1.0, metadata={
        "help": "clearance added to each covering diamond's L1 radius rho*sqrt(2), px"})
    priority: Literal["jump", "flow"] = field(default="flow", metadata={
        "help": "which wins where the flow and jump sets overlap: flow or jump"})
    v_floor: float = field(default=1e-3, metadata={"help": "V is shifted to stay >= v_floor > 0"})
    v_max: float = field(default=100.0, metadata={"help": "V is saturated at v_max instead of +inf (counted)"})
    flow_below: float = field(default=0.0, metadata={
        "help": "always flow (never switch) while V_q <= flow_below; 0 = off"})

    def __post_init__(self):
        for name in _POSITIVE_GAINS:
            object.__setattr__(self, name, check_positive(f"controller.{name}", getattr(self, name),
                                                          maximum=MAX_GAIN))
        object.__setattr__(self, "covering_margin_px",
                           check_nonneg("controller.covering_margin_px", self.covering_margin_px))
        object.__setattr__(self, "flow_below", check_nonneg("controller.flow_below", self.flow_below))
        if self.v_max <= self.v_floor:
            raise ConfigError("controller.v_max", f"must exceed v_floor = {self.v_floor:g}, got {self.v_max:g}",
                              "use a large cap such as 100")
        if self.chi - self.lam <= 1.0:
            raise ConfigError(
                "controller.chi",
                f"chi - lam must be > 1 for the hysteresis to prevent Zeno behaviour, got "
                f"chi - lam = {self.chi - self.lam:g}",
                "raise chi or lower lam (the paper uses chi = 1.1, lam = 0.09)",
            )
        check_choice(self.priority, ("jump", "flow"), "controller.priority", what="rule")

    @classmethod
    def help(cls) -> str:
        """One line per field with its default (the command line's ``--controller`` help)."""
        return "; ".join(f"{f.name} ({f.default!s}): {f.metadata['help']}" for f in dataclasses.fields(cls))

    def with_items(self, text: str | None) -> "ControllerConfig":
        """A copy with ``KEY=VALUE`` items applied (comma-separated, as ``--controller k=0.1,omega=60``);
        numbers are read from the text, ``priority`` is a word. Errors name ``controller.KEY``."""
        if text is None or not str(text).strip():
            return self
        names = [f.name for f in dataclasses.fields(self)]
        over: dict[str, Any] = {}
        for item in str(text).split(","):
            key, eq, value = item.partition("=")
            key, value = key.strip(), value.strip()
            if not eq or not key or not value:
                raise ConfigError("controller", f"cannot read the item {item.strip()!r}",
                                  "write KEY=VALUE items, comma-separated, e.g. k=0.1,omega=60")
            if key not in names:
                raise ConfigError(f"controller.{key}", "unknown controller setting", "use one of " + ", ".join(names))
            if key == "priority":
                over[key] = value
            else:
                try:
                    over[key] = float(value)
                except ValueError:
                    over[key] = value  # refused by the field's own check, which names it
        return dataclasses.replace(self, **over)
