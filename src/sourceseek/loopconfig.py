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

__all__ = ["LoopConfig", "LoopConfigError", "LOOP_PRESETS", "LOOP_PRESET_NAMES", "SECOND_OPINION_MODES",
           "GATE_RESET_MODES", "DEFAULT_GATE_SCORE", "drop_inactive_additions"]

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

SECOND_OPINION_MODES = ("off", "gate", "gate_or_miss")
"""``LoopConfig.second_opinion``: when the loop asks RT-DETR about a frame the hybrid or the cascade chose
YOLOv10 for (off; the chosen estimate outside the gate; that or no estimate)."""

GATE_RESET_MODES = ("any", "motion")
"""``LoopConfig.gate_reset``: what the gate accepts after ``gate_reset_frames`` rejections in a row."""


DEFAULT_GATE_SCORE = 0.5
"""The robust loop's in-gate score (``LoopConfig.gate_score``, default on since session 10): a weaker box is accepted
inside the gate where it scores at least half its detector's calibrated threshold. Measured under ``harsh`` (docs/
closedloop.md, "The in-gate score under harsh"; "The in-gate score and the tracked ECA by default"): more estimates
and earlier arrivals where the calibrated threshold throws the robot away, the same run where frames are clean.
``--gate-score off`` restores the calibrated threshold alone."""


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
    second_opinion: "off", "gate" or "gate_or_miss": with a position source that has both detectors
    (hybrid, cascade), RT-DETR also runs on a frame whose chosen YOLOv10 estimate falls outside the gate
    (rejected, or accepted only by the reset), or ("gate_or_miss") gives none, and its estimate is gated
    instead (see :mod:`sourceseek.control.measurement`). gate_reset: "any" (the next estimate after the
    rejections is accepted whatever its distance) or "motion" (only one whose displacement from an earlier
    rejected estimate matches the dead-reckoned displacement over the same frames, within the odometry
    error bound gate_reset_scale_bound / gate_reset_heading_bound_deg and gate_reset_tol_px).
    gate_score: None ("off") or a fraction in (0, 1] of each detector's calibrated score threshold: on a frame
    that gives the controller no estimate (none above the detector's calibrated threshold, or the gate rejected
    it), a box scoring at least gate_score x that threshold whose centre lies inside the gate (gate_px of the
    controller's estimate) is accepted instead, RT-DETR's first where it ran
    (:func:`sourceseek.perception.estimators.in_gate_estimate` with ``relative=True``). Without a gate (the paper
    loop, whose preset has it off) it does nothing, and a run whose setting differs from its preset's warns so.
    Default :data:`DEFAULT_GATE_SCORE` (the robust preset's); "off" in the paper preset.
    gate_score_motion (default False): accept such a box only when it moved like the robot from an earlier frame's
    box (:class:`sourceseek.control.measurement.InGateTrack`).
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
    second_opinion: str = field(default="off", metadata={
        "help": "hybrid / cascade: run RT-DETR on the same frame and gate its estimate instead when the chosen "
                "model's estimate falls outside the gate (gate) or also when it gives none (gate_or_miss); "
                "off = never"})
    gate_reset: str = field(default="any", metadata={
        "help": "after gate_reset_frames rejections in a row: any = accept the next estimate whatever its "
                "distance; motion = accept it only when its displacement from an earlier rejected estimate "
                "matches the dead-reckoned displacement (a stationary decoy does not move with the robot)"})
    gate_reset_tol_px: float = field(default=2.0, metadata={
        "help": "gate_reset motion: the estimates' error allowed in that comparison, px"})
    gate_reset_scale_bound: float = field(default=1.5, metadata={
        "help": "gate_reset motion: the odometry scale error it allows, the scale in [1/b, b]"})
    gate_reset_heading_bound_deg: float = field(default=20.0, metadata={
        "help": "gate_reset motion: the odometry heading error it allows, degrees"})
    gate_score: float | None = field(default=DEFAULT_GATE_SCORE, metadata={
        "help": "in-gate score: where the frame gives no accepted estimate, accept a box scoring at least this "
                "fraction of the detector's calibrated threshold if its centre lies inside the gate; "
                "off = only the calibrated threshold"})
    gate_score_motion: bool = field(default=False, metadata={
        "help": "gate_score: accept such a box only when it moved like the robot (the dead-reckoned displacement, "
                "within the gate_reset bound) from a box of an earlier frame; a decoy of the scene stays put"})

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
        if self.second_opinion not in SECOND_OPINION_MODES:
            raise ConfigError("loop.second_opinion", f"unknown mode {self.second_opinion!r}",
                              f"use one of {', '.join(SECOND_OPINION_MODES)}")
        if self.gate_reset not in GATE_RESET_MODES:
            raise ConfigError("loop.gate_reset", f"unknown mode {self.gate_reset!r}",
                              f"use one of {', '.join(GATE_RESET_MODES)}")
        tol = _number("gate_reset_tol_px", self.gate_reset_tol_px, "give the estimates' error in px, e.g. 2")
        if tol <= 0:
            raise ConfigError("loop.gate_reset_tol_px", f"must be > 0 px, got {tol:g}",
                              "give the estimates' error in px, e.g. 2")
        object.__setattr__(self, "gate_reset_tol_px", tol)
        b = _number("gate_reset_scale_bound", self.gate_reset_scale_bound,
                    "give the largest odometry scale error as a factor >= 1, e.g. 1.5 (scale in [1/1.5, 1.5])")
        if b < 1:
            raise ConfigError("loop.gate_reset_scale_bound", f"must be >= 1, got {b:g}",
                              "give the largest odometry scale error as a factor >= 1, e.g. 1.5 (scale in [1/1.5, 1.5])")
        object.__setattr__(self, "gate_reset_scale_bound", b)
        h = _number("gate_reset_heading_bound_deg", self.gate_reset_heading_bound_deg,
                    "give the largest odometry heading error in degrees, 0 <= it < 90, e.g. 20")
        if not 0 <= h < 90:
            raise ConfigError("loop.gate_reset_heading_bound_deg", f"must be in [0, 90) degrees, got {h:g}",
                              "give the largest odometry heading error in degrees, 0 <= it < 90, e.g. 20")
        object.__setattr__(self, "gate_reset_heading_bound_deg", h)
        gs = self.gate_score
        if isinstance(gs, str) and gs.strip().lower() in _OFF:
            gs = None
        if gs is not None:
            fix = 'give a fraction of the calibrated score threshold in (0, 1], e.g. 0.5, or "off"'
            gs = _number("gate_score", gs, fix)
            if not 0.0 < gs <= 1.0:
                raise ConfigError("loop.gate_score", f"must be a fraction in (0, 1], got {gs:g}", fix)
        object.__setattr__(self, "gate_score", gs)
        if not isinstance(self.gate_score_motion, bool):
            raise ConfigError("loop.gate_score_motion", f"expected true or false, got {self.gate_score_motion!r}",
                              "use true (the default: weak boxes must move with the robot) or false")
        if gs is not None and self.gate_score_motion and self.between_frames != "dead_reckoning":
            raise ConfigError("loop.gate_score_motion", "compares a weak box's motion with the dead-reckoned "
                              f"displacement, but between_frames is {self.between_frames!r}",
                              'use between_frames = "dead_reckoning", or gate_score_motion = false')
        if self.gate_reset == "motion" and self.gate_px is not None and self.between_frames != "dead_reckoning":
            raise ConfigError("loop.gate_reset", "motion compares the estimates with the dead-reckoned displacement, "
                              f"but between_frames is {self.between_frames!r} (the estimate is held between frames)",
                              'use gate_reset = "any" with zoh, or between_frames = "dead_reckoning"')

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

    def odometry_displacement(self, vx: float, vy: float, dt: float) -> tuple[float, float]:
        """What dead reckoning integrates for the commanded velocity (vx, vy) over ``dt``: G v dt (the units of v
        times those of dt), as two floats."""
        c, s = self.odometry_gain()
        return (c * vx - s * vy) * dt, (s * vx + c * vy) * dt

    @property
    def perfect_odometry(self) -> bool:
        """G = I: dead reckoning integrates the commanded velocity exactly."""
        c, s = self.odometry_gain()
        return c == 1.0 and s == 0.0

    def fixed_latency_s(self) -> float | None:
        """The fixed latency in s, or None when it is the measured one."""
        return None if self.latency_ms == "measured" else float(self.latency_ms) / 1e3

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-ready: the effective configuration (gate off written as "off"); the session-8 settings only
        where they change the loop (:func:`drop_inactive_additions`: a scenario's table, and the sweep run ids
        made from it, stay as they were without them), except ``gate_score``, written as "off" when off: the robust
        preset's default is on (:data:`DEFAULT_GATE_SCORE`), so a table without it would read back as on."""
        d = drop_inactive_additions(self._all_settings())
        if self.gate_score is None:
            d["gate_score"] = "off"
        return d

    def _all_settings(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["gate_px"] = "off" if self.gate_px is None else self.gate_px
        d["gate_score"] = "off" if self.gate_score is None else self.gate_score
        return d

    def describe(self) -> dict[str, Any]:
        """Every setting (the new ones too) and the overrides: what a run's summary records."""
        d = self._all_settings()
        d["overrides"] = {k: ("off" if (k in ("gate_px", "gate_score") and v is None) else v)
                          for k, v in self.overrides().items()}
        return d


_GATE_RESET_SETTINGS = ("gate_reset", "gate_reset_tol_px", "gate_reset_scale_bound", "gate_reset_heading_bound_deg")


def drop_inactive_additions(d: dict[str, Any]) -> dict[str, Any]:
    """``d`` (a loop configuration as a dict) without the settings added in sessions 8 and 9 where they leave the
    loop as it was before them: ``second_opinion`` "off", ``gate_reset`` "any" with its tolerance and bounds
    (unused then), ``gate_score`` off (with ``gate_score_motion``), and ``gate_score_motion`` false. Returns ``d``, changed in place."""
    if d.get("second_opinion", "off") == "off":
        d.pop("second_opinion", None)
    if d.get("gate_score", "off") in ("off", None):
        d.pop("gate_score", None)
        d.pop("gate_score_motion", None)
    if d.get("gate_score_motion") is False:
        d.pop("gate_score_motion", None)
    if d.get("gate_reset", "any") == "any":
        for k in _GATE_RESET_SETTINGS:
            d.pop(k, None)
    return d


def _show(v):
    return "off" if v is None else (f"{v:g}" if isinstance(v, float) else str(v))


LOOP_PRESET_NAMES = ("paper", "robust")
LOOP_PRESETS: dict[str, LoopConfig] = {}
LOOP_PRESETS["robust"] = LoopConfig(preset="robust")
LOOP_PRESETS["paper"] = LoopConfig(preset="paper", between_frames="zoh", gate_px=None, gate_score=None)
"""The two named loops: "paper" (eq. 12: hold, no gate, no dead reckoning, no latency, no in-gate score) and
"robust" (the defaults of :class:`LoopConfig`: dead reckoning with perfect odometry, a 4 px gate, and the in-gate
score at :data:`DEFAULT_GATE_SCORE` of each detector's calibrated threshold)."""


