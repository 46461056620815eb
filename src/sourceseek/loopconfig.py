"""The loop's safeguards between perception and controller: one frozen dataclass, two presets.

This module sits at the bottom of the package (it imports only :mod:`sourceseek.config` and
:mod:`sourceseek.errors`, no numpy), so the controller's measurement seam
(:mod:`sourceseek.control.measurement`, which re-exports it), the scenario's ``[loop]`` table and the
command line's options and help all take their defaults and checks from here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal, Union

from . import config
from .errors import ConfigError

__all__ = ["LoopConfig", "LoopConfigError", "LOOP_PRESETS", "LOOP_PRESET_NAMES"]

LoopConfigError = ConfigError
"""Errors of the loop settings are :class:`sourceseek.errors.ConfigError` (field ``loop.<setting>``)."""


def _number(name: str, value: Any, fix: str) -> float:
    if isinstance(value, (bool, str)):  # strict: true or "4" is not a number (the CLI converts its text first)
        raise ConfigError(f"loop.{name}", f"expected a number, got {value!r}", fix)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"loop.{name}", f"expected a number, got {value!r}", fix) from None
    if not math.isfinite(v):
        raise ConfigError(f"loop.{name}", f"must be finite, got {value!r}", fix)
    return v


_OFF = ("off", "none", "false")


@dataclass(frozen=True)
class LoopConfig:
    """The loop's safeguards between the perception and the controller (one home for their
    defaults and checks; the CLI options and the scenario's ``[loop]`` table derive from it).
    The field defaults are the ``"robust"`` preset; see :data:`LOOP_PRESETS`.

    preset: the preset these values started from ("robust", "paper", or "custom" for a
    measurement built field by field); :meth:`overrides` lists what differs from it.
    between_frames: "zoh" (hold the latest estimate) or "dead_reckoning" (integrate the
    commanded velocity through the odometry model). gate_px: innovation gate radius (map px),
    None (or "off") = no gate. gate_reset_frames: rejections in a row after which the next
    estimate is accepted anyway. odometry_scale, odometry_heading_error_deg: dead reckoning
    integrates odometry_scale * Rot(heading error) * u (1, 0 = perfect). latency_ms: delay from
    capture to use, ms (>= 0), or "measured" (each frame's measured perception time).
    """

    preset: str = field(default="robust", metadata={
        "help": "loop preset: paper (eq. 12: held estimate, no gate, no dead reckoning) or robust "
                "(dead reckoning + 4 px gate); the options below override it"})
    between_frames: Literal["zoh", "dead_reckoning"] = field(default=config.BETWEEN_FRAMES, metadata={
        "help": "between camera frames: zoh (hold the latest estimate) or dead_reckoning "
                "(add the commanded displacement since the frame)"})
    gate_px: float | None = field(default=4.0, metadata={
        "help": "innovation gate: reject an estimate farther than this (map px) from the controller's "
                "current estimate; off = no gate"})
    gate_reset_frames: int = field(default=5, metadata={
        "help": "accept the next estimate after this many gate rejections in a row"})
    odometry_scale: float = field(default=1.0, metadata={
        "help": "dead-reckoning odometry gain (1 = perfect)"})
    odometry_heading_error_deg: float = field(default=0.0, metadata={
        "help": "dead-reckoning odometry heading error, degrees (0 = perfect)"})
    latency_ms: Union[float, str] = field(default=0.0, metadata={
        "help": "delay from capture to use, ms, or 'measured' (each frame's measured perception time)"})

    def __post_init__(self):
        if self.preset not in (*LOOP_PRESET_NAMES, "custom"):
            raise ConfigError("loop.preset", f"unknown preset {self.preset!r}",
                                  f"use one of {', '.join(LOOP_PRESET_NAMES)}")
        if self.between_frames not in config.BETWEEN_FRAMES_MODES:
            raise ConfigError("loop.between_frames", f"unknown mode {self.between_frames!r}",
                                  'use "zoh" or "dead_reckoning"')
        g = self.gate_px
        if isinstance(g, str) and g.strip().lower() in _OFF:
            g = None
        if g is not None:
            g = _number("gate_px", g, 'give a radius in px (e.g. 4, about 20x the detectors\' error) or "off"')
            if g <= 0:
                raise ConfigError("loop.gate_px", f"must be > 0 px, got {g:g}",
                                      'give a radius in px (e.g. 4) or "off" for no gate')
        object.__setattr__(self, "gate_px", g)
        r = self.gate_reset_frames
        if isinstance(r, bool) or not isinstance(r, (int, float)) or int(r) != r or r < 1:
            raise ConfigError("loop.gate_reset_frames", f"must be an integer >= 1, got {r!r}", "use e.g. 5")
        object.__setattr__(self, "gate_reset_frames", int(r))
        s = _number("odometry_scale", self.odometry_scale, "use 1.0 for perfect odometry, e.g. 1.05 for +5 %")
        if s <= 0:
            raise ConfigError("loop.odometry_scale", f"must be > 0, got {s:g}",
                                  "use 1.0 for perfect odometry, e.g. 1.05 for +5 %")
        object.__setattr__(self, "odometry_scale", s)
        object.__setattr__(self, "odometry_heading_error_deg", _number(
            "odometry_heading_error_deg", self.odometry_heading_error_deg, "give an angle in degrees, 0 = perfect"))
        lat = self.latency_ms
        if isinstance(lat, str) and lat.strip().lower() == "measured":
            lat = "measured"
        else:
            lat = _number("latency_ms", lat, 'give a delay in ms (e.g. 14.33) or "measured"')
            if lat < 0:
                raise ConfigError("loop.latency_ms", f"must be >= 0 ms, got {lat:g}",
                                      'give a delay in ms (0 = none, e.g. 14.33) or "measured"')
        object.__setattr__(self, "latency_ms", lat)

    # ----------------------------------------------------------------- presets
    @classmethod
    def from_preset(cls, preset: str = "robust", **overrides) -> "LoopConfig":
        """The preset's configuration with ``overrides`` (a value of None keeps the preset's)."""
        if preset not in LOOP_PRESETS:
            raise ConfigError("loop.preset", f"unknown preset {preset!r}",
                                  f"use one of {', '.join(LOOP_PRESET_NAMES)}")
        names = {f.name for f in dataclasses.fields(cls)} - {"preset"}
        bad = set(overrides) - names
        if bad:
            raise ConfigError(f"loop.{sorted(bad)[0]}", "unknown loop setting",
                                  f"use only {', '.join(sorted(names))}")
        return dataclasses.replace(LOOP_PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None})

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        """The settings a preset fixes and an option can override (every field but ``preset``)."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "preset")

    @classmethod
    def help(cls, name: str) -> str:
        """One-line help for a setting, with each preset's value (the CLI's help text)."""
        f = {f.name: f for f in dataclasses.fields(cls)}[name]
        if name == "preset":
            return f"{f.metadata['help']} (default: robust)"
        vals = ", ".join(f"{p}: {_show(getattr(c, name))}" for p, c in LOOP_PRESETS.items())
        return f"{f.metadata['help']} ({vals})"

    def overrides(self) -> dict[str, Any]:
        """Settings that differ from this configuration's preset."""
        base = LOOP_PRESETS.get(self.preset)
        if base is None:
            return {}
        return {n: getattr(self, n) for n in self.option_names() if getattr(self, n) != getattr(base, n)}

    def odometry_gain(self) -> tuple[float, float]:
        """Dead reckoning's G = odometry_scale * Rot(odometry_heading_error_deg) as (G[0, 0], G[1, 0]) = (cos part,
        sin part): G = [[c, -s], [s, c]]."""
        th = math.radians(self.odometry_heading_error_deg)
        return self.odometry_scale * math.cos(th), self.odometry_scale * math.sin(th)

    @property
    def perfect_odometry(self) -> bool:
        """G = I: dead reckoning integrates the commanded velocity exactly."""
        c, s = self.odometry_gain()
        return c == 1.0 and s == 0.0

    def fixed_latency_s(self) -> float | None:
        """The fixed latency in s, or None when it is the measured one."""
        return None if self.latency_ms == "measured" else float(self.latency_ms) / 1e3

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-ready: the effective configuration (gate off written as "off") and the overrides."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["gate_px"] = "off" if self.gate_px is None else self.gate_px
        return d

    def describe(self) -> dict[str, Any]:
        d = self.to_dict()
        d["overrides"] = {k: ("off" if (k == "gate_px" and v is None) else v) for k, v in self.overrides().items()}
        return d


def _show(v):
    return "off" if v is None else (f"{v:g}" if isinstance(v, float) else str(v))


LOOP_PRESET_NAMES = ("paper", "robust")
LOOP_PRESETS: dict[str, LoopConfig] = {}
LOOP_PRESETS["robust"] = LoopConfig(preset="robust")
LOOP_PRESETS["paper"] = LoopConfig(preset="paper", between_frames="zoh", gate_px=None)
"""The two named loops: "paper" (eq. 12: hold, no gate, no dead reckoning, no latency) and "robust"
(the defaults of :class:`LoopConfig`: dead reckoning with perfect odometry and a 4 px gate)."""


