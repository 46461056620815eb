"""Scenario configuration: the scene, the controller gains and the simulation settings.

Everything geometric here is in **map pixels** (origin top-left, x right, y down,
points (x, y)); see :mod:`sourceseek.units` for the one conversion to controller
units. A scenario is a tree of frozen dataclasses, validated on construction, and
can be read from / written to TOML::

    [map]        width = 100  height = 60
    [robot]      start = [25, 5]
    [obstacle]   center = [50, 30]  radius = 5      # one obstacle, or several:
    # [[obstacle]] center = [40, 15]  radius = 4      # one [[obstacle]] table per rock
    # [[obstacle]] center = [60, 45]  radius = 5
    [source]     center = [90, 30]  radius = 7
    [controller] a = 0.05  k = 0.05  omega = 80  chi = 1.1  lam = 0.09
    [sim]        t_final = 60  dt = 0.001
    [camera]     rate_hz = 50  detector = "hybrid"
    [loop]       preset = "robust"  gate_px = 4  latency_ms = 0   (see sourceseek.control.LoopConfig)

Unknown sections or keys are rejected (a typo must not silently fall back to a
default). Every error is a :class:`ScenarioError` whose message names the field
(``section.key``; with several obstacles ``obstacle[i].key``, i counted from 0 in file
order) and says how to fix it.

Several obstacles: each gets its own covering diamond (L1 radius rho_i*sqrt(2) + margin)
and its own logic mode in the controller. The scene is refused when two coverings
overlap, a covering comes within the source radius of the source centre, an obstacle
centre is off the map, or the start lies inside a covering. Conditions that the
controller's guarantees need but that are not enforced (the source beside every
obstacle, see :meth:`Scenario.guarantee_report`) are reported, not refused.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, fields
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np

from .. import config
from ..errors import ConfigError, LimitError
from ..io import read_toml_file
from ..loopconfig import LoopConfig
from ..units import units_to_px

__all__ = [
    "ScenarioError",
    "MapSpec",
    "RobotSpec",
    "DiscSpec",
    "ControllerSpec",
    "FieldSpec",
    "SimSpec",
    "WorldSpec",
    "CameraSpec",
    "DegradeSpec",
    "Scenario",
    "paper_scenario",
    "load_scenario",
    "diamond_vertices_px",
    "point_to_diamond_distance_px",
    "point_to_cones_distance_px",
]


ScenarioError = ConfigError
"""An invalid scenario: :class:`sourceseek.errors.ConfigError` (the message names the offending
field and the fix). Kept under this name for existing code."""


# --------------------------------------------------------------------------- helpers


# the strict number checks are the configuration layer's (one home; sourceseek.config)
_type_name = config.type_name
_parses = config.is_number_text
_finite = config.check_number
_positive = config.check_positive
_nonneg = config.check_nonneg


def _integer(name: str, value: Any, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (``3`` or ``3.0``); a boolean, a string or ``3.5`` is refused."""
    if not config.is_whole_number(value):
        raise ScenarioError(name, f"must be an integer, got {_type_name(value)}",
                            "write a whole number without quotes, e.g. 3")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ScenarioError(name, f"must be >= {minimum}, got {v}", f"use {minimum} or more")
    if maximum is not None and v > maximum:
        raise ScenarioError(name, f"must be <= {maximum:,}, got {v:,}", f"use at most {maximum:,}")
    return v


def _point(name: str, value: Any) -> tuple[float, float]:
    if isinstance(value, str):
        parts = value.replace(";", ",").split(",")
        fix = (f"write it as an array: {name.rsplit('.', 1)[-1]} = [{', '.join(p.strip() for p in parts)}]"
               if len(parts) == 2 and all(_parses(p) for p in parts) else "write it as [x, y] in pixels")
        raise ScenarioError(name, f"expected a point [x, y], got the string {value!r}", fix)
    try:
        seq = list(value)
    except TypeError:
        raise ScenarioError(name, f"expected a point [x, y], got {value!r}", "write it as [x, y] in pixels") from None
    if len(seq) != 2:
        raise ScenarioError(name, f"expected 2 coordinates, got {len(seq)}", "write it as [x, y] in pixels")
    return (_finite(f"{name}[0]", seq[0]), _finite(f"{name}[1]", seq[1]))


def _max_steps() -> int:
    from .. import limits

    return limits.MAX_STEPS


def _max_bubbles() -> int:
    from .. import limits

    return limits.MAX_OCCLUSION_BUBBLES


MAX_MAP_PX = 100_000.0
"""Largest map side (px) a scenario may have (the paper's is 100 x 60; the shipped detectors need that)."""
MAX_GAIN = config.MAX_GAIN


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class MapSpec:
    """The map, in pixels. ``width`` is along x, ``height`` along y (y points down)."""

    width: float = 100.0
    height: float = 60.0

    def __post_init__(self):
        object.__setattr__(self, "width", _positive("map.width", self.width, maximum=MAX_MAP_PX))
        object.__setattr__(self, "height", _positive("map.height", self.height, maximum=MAX_MAP_PX))

    def contains(self, p) -> bool:
        x, y = float(p[0]), float(p[1])
        return 0.0 <= x <= self.width and 0.0 <= y <= self.height


@dataclass(frozen=True)
class RobotSpec:
    """The robot's start position (px) and its drawn size in the camera image (px across)."""

    start: tuple[float, float] = (25.0, 5.0)
    size_px: float = 4.0

    def __post_init__(self):
        object.__setattr__(self, "start", _point("robot.start", self.start))
        object.__setattr__(self, "size_px", _positive("robot.size_px", self.size_px, maximum=MAX_MAP_PX))


@dataclass(frozen=True)
class DiscSpec:
    """A disc in pixels: the obstacle or the source region."""

    center: tuple[float, float]
    radius: float
    _section: str = dc_field(default="disc", repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "center", _point(f"{self._section}.center", self.center))
        object.__setattr__(self, "radius", _positive(f"{self._section}.radius", self.radius, maximum=MAX_MAP_PX))

    def contains(self, p) -> bool:
        return math.hypot(float(p[0]) - self.center[0], float(p[1]) - self.center[1]) <= self.radius


ControllerSpec = config.ControllerConfig
"""The ``[controller]`` table: :class:`sourceseek.config.ControllerConfig` itself (gains in controller
units, the covering margin in px; one home for the defaults and checks, which the controller takes as
its parameters)."""


@dataclass(frozen=True)
class FieldSpec:
    """The signal field J that the robot seeks (measured values only, never its gradient).

    kind: "quadratic" (J = -|p - p*|^2, maximum 0 at the source centre) or "gaussian"
    (a plume, J = exp(-|p - p*|^2 / (2 sigma^2)) - 1, also maximum 0 at the source).
    sigma_px: plume width (pixels), for "gaussian" only.
    """

    kind: Literal["quadratic", "gaussian"] = "quadratic"
    sigma_px: float = 40.0

    def __post_init__(self):
        config.check_choice(self.kind, ("quadratic", "gaussian"), "field.kind", what="field")
        # below 1e-3 px the plume is a numerical spike (sigma^2 underflows: 1e-300 divided by zero)
        object.__setattr__(self, "sigma_px", _positive("field.sigma_px", self.sigma_px, minimum=1e-3,
                                                       maximum=1e3 * MAX_MAP_PX))


@dataclass(frozen=True)
class SimSpec:
    """Integration settings: horizon t_final (s), fixed RK4 step dt (s), jump budget, seed."""

    t_final: float = 60.0
    dt: float = 1e-3
    max_jumps: int = 10_000
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "t_final", _positive("sim.t_final", self.t_final))
        object.__setattr__(self, "dt", _positive("sim.dt", self.dt))
        if self.dt > self.t_final:
            raise ScenarioError("sim.dt", f"dt = {self.dt:g} s exceeds t_final = {self.t_final:g} s",
                                "use dt <= t_final (1e-3 s works for the paper's gains)")
        steps = self.t_final / self.dt
        if steps > _max_steps():
            raise LimitError("sim.dt", f"t_final / dt = {self.t_final:g} s / {self.dt:g} s = {steps:.3g} integration "
                             f"steps, more than the limit of {_max_steps():,} (sourceseek.limits.MAX_STEPS)",
                             "use a larger dt (1e-3 s works for the paper's gains) or a shorter t_final")
        object.__setattr__(self, "max_jumps", _integer("sim.max_jumps", self.max_jumps, minimum=0))
        if self.max_jumps == 0:  # the jump horizon j_max = 0 is reached before the first step (HyEQ's JSPAN)
            raise ScenarioError("sim.max_jumps", "0 ends every run at t = 0, before its first step (the solver "
                                "stops when j reaches max_jumps), also the smooth baseline's, which never jumps",
                                "use 1 or more (the default 10000 is a bound against chattering, not a target)")
        object.__setattr__(self, "seed", _integer("sim.seed", self.seed, minimum=0, maximum=2**63 - 1))


@dataclass(frozen=True)
class WorldSpec:
    """What the camera sees: background (a shipped name or an image file path; a relative
    path in a TOML file is resolved against the TOML file's folder), and test-time
    disturbances: ``occlusion`` switches the translucent bubbles on (count, mean radius in
    map px, opacity 0..1, drift speed in map px per frame); ``noise_std`` (Gaussian, 8-bit
    levels), ``salt_pepper`` (pixel fraction 0..1), ``blur_sigma_px`` (map px). Turned into
    specs by :meth:`sourceseek.world.Camera.from_scenario`."""

    background: str = "grassland"
    occlusion: bool = False
    noise_std: float = 0.0
    occlusion_count: int = 3
    occlusion_radius_px: float = 8.0
    occlusion_opacity: float = 0.6
    occlusion_speed_px_per_frame: float = 0.3
    salt_pepper: float = 0.0
    blur_sigma_px: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "occlusion_count", _integer("world.occlusion_count", self.occlusion_count,
                                                             minimum=0, maximum=_max_bubbles()))
        object.__setattr__(self, "occlusion_radius_px", _positive("world.occlusion_radius_px",
                                                                  self.occlusion_radius_px))
        for name in ("occlusion_opacity", "occlusion_speed_px_per_frame", "salt_pepper", "blur_sigma_px"):
            object.__setattr__(self, name, _nonneg(f"world.{name}", getattr(self, name)))
        for name in ("occlusion_opacity", "salt_pepper"):
            if getattr(self, name) > 1:
                raise ScenarioError(f"world.{name}", f"must be <= 1, got {getattr(self, name):g}",
                                    "use a fraction between 0 and 1")
        if not isinstance(self.background, str) or not self.background:
            raise ScenarioError("world.background", f"expected a name or a file path, got {self.background!r}",
                                "write a shipped background name (e.g. \"grassland\") or an image path")
        object.__setattr__(self, "noise_std", _nonneg("world.noise_std", self.noise_std))
        if not isinstance(self.occlusion, bool):
            raise ScenarioError("world.occlusion", f"expected true/false, got {self.occlusion!r}", "write true or false")


@dataclass(frozen=True)
class CameraSpec:
    """The camera in the loop: frame rate (Hz; 0 = a frame every integration step) and the
    detector. ``between_frames`` ("zoh" or "dead_reckoning") is kept for older files: it sets
    ``[loop] between_frames`` (None = the loop preset's; giving both with different values is an error)."""

    rate_hz: float = config.CAMERA_RATE_HZ
    between_frames: Literal["zoh", "dead_reckoning"] | None = None
    detector: str = config.DETECTOR  # one of sourceseek.config.POSITION_SOURCES

    def __post_init__(self):
        object.__setattr__(self, "rate_hz", config.check_rate_hz(self.rate_hz, "camera.rate_hz"))
        if self.between_frames is not None:
            config.check_choice(self.between_frames, config.BETWEEN_FRAMES_MODES, "camera.between_frames",
                                what="mode")
        config.check_choice(self.detector, config.POSITION_SOURCES, "camera.detector", what="detector")


_DEGRADE_KEYS = ("motion_blur", "defocus", "noise", "low_light", "contrast", "haze", "glare", "jpeg", "occlusion",
                 "shadow", "haze_band", "texture")


@dataclass(frozen=True)
class DegradeSpec:
    """The camera model (``[degrade]`` table; see :mod:`sourceseek.world.camera_model`):
    ``preset`` ("clean", "mild", "harsh", or item text such as "harsh,jpeg=50"), then any of the
    items as keys, which override the preset: ``motion_blur = "5ms"`` (exposure, with a unit),
    ``defocus`` (blur-disc radius, map px), ``noise`` (SNR at mid-grey, or "26dB"), ``low_light``,
    ``contrast``, ``haze``, ``glare`` (fractions), ``jpeg`` (quality 1..100), ``occlusion``
    (bubble count), ``shadow``, ``haze_band`` (fractions), ``texture`` (background name or file).
    ``model`` is the validated :class:`~sourceseek.world.camera_model.CameraModel`.

    ``schedule``: time-varying camera conditions (:mod:`sourceseek.world.camera_schedule`): the
    segments after the table's own camera (which is the camera from 0 s), e.g. ``"8s=harsh;16s=clean"``,
    each applied on top of the segment before it. With a schedule, :attr:`camera_schedule` is the
    :class:`~sourceseek.world.camera_schedule.CameraSchedule` and :attr:`model` refuses (a use that
    takes one camera model cannot follow a schedule); :attr:`base_model` is the camera from 0 s."""

    preset: str = "clean"
    motion_blur: Any = None
    defocus: Any = None
    noise: Any = None
    low_light: Any = None
    contrast: Any = None
    haze: Any = None
    glare: Any = None
    jpeg: Any = None
    occlusion: Any = None
    shadow: Any = None
    haze_band: Any = None
    texture: Any = None
    schedule: Any = None

    def __post_init__(self):
        from .camera_model import degrade_from_table

        if not isinstance(self.preset, str):
            raise ScenarioError("degrade.preset", f"expected text, got {self.preset!r}",
                                'write a preset name such as "mild" (or item text "harsh,jpeg=50")')
        from .camera_schedule import is_schedule_text, parse_schedule

        if is_schedule_text(self.preset):
            raise ScenarioError("degrade.preset", f"{self.preset!r} is a schedule, not one camera model",
                                'write the camera from 0 s as the preset and the later segments as '
                                'schedule = "8s=harsh;16s=clean"')
        table = {"preset": self.preset, **{k: getattr(self, k) for k in _DEGRADE_KEYS}}
        object.__setattr__(self, "_model", degrade_from_table(table, field_name="degrade"))
        sched = None
        if self.schedule is not None:
            if not isinstance(self.schedule, str):
                raise ScenarioError("degrade.schedule", f"expected text, got {self.schedule!r}",
                                    'write the segments after 0 s as text, e.g. schedule = "8s=harsh;16s=clean"')
            if self.schedule.strip():
                sched = parse_schedule(self.schedule, first=self._model, field_name="degrade")
        object.__setattr__(self, "_schedule", sched)

    @property
    def model(self):
        """The :class:`~sourceseek.world.camera_model.CameraModel` (identity for "clean"). Refused
        with a schedule (use :attr:`camera_schedule`, or :attr:`base_model` for the camera from 0 s)."""
        if self._schedule is not None:
            raise ScenarioError("degrade.schedule", f"the camera changes over time (schedule "
                                f"{self._schedule.to_text()!r}), and this use takes one camera model",
                                "run the schedule in the closed loop (sourceseek run, reproduce's closed-loop runs), "
                                "or give one camera model here (e.g. --degrade harsh)")
        return self._model

    @property
    def base_model(self):
        """The camera from 0 s (the table's own model, without the schedule)."""
        return self._model

    @property
    def camera_schedule(self):
        """The :class:`~sourceseek.world.camera_schedule.CameraSchedule`, or None (one camera throughout)."""
        return self._schedule

    def with_text(self, text: str | None) -> "DegradeSpec":
        """This spec with ``text`` (e.g. from ``--degrade``) applied on top: camera-model items
        (a preset in ``text`` starts afresh) apply to every segment of a schedule; a schedule text
        (``clean;8s=harsh;16s=clean``) replaces this spec's schedule, its first segment applied on top
        of the camera from 0 s. Errors name ``degrade``/``degrade.NAME``/``degrade.schedule[i]...``."""
        from .camera_model import parse_degrade
        from .camera_schedule import is_schedule_text, parse_schedule

        if text is None or not str(text).strip():
            return self
        if is_schedule_text(text):
            sched = parse_schedule(text, base=self._model)  # errors name the segment and item
            later = ";".join(text.split(";")[1:]).strip()  # as written (ramps stay ramps), on top of segment 0
            return DegradeSpec(preset=sched.segments[0].model.to_text(), schedule=later or None)
        parse_degrade(text)  # errors name the item, not the combined text
        if self._schedule is None:
            return DegradeSpec(preset=f"{self._model.to_text()},{text}")
        # on top of every segment: appended to each (a ramp then ramps between the cameras with the items)
        later = ";".join(f"{seg.strip()},{text}" for seg in self.schedule.split(";") if seg.strip())
        return DegradeSpec(preset=f"{self._model.to_text()},{text}", schedule=later)


# --------------------------------------------------------------------------- geometry


def diamond_vertices_px(center, radius_px: float) -> np.ndarray:
    """Vertices (4, 2) of the L1 ball {|x - x0| + |y - y0| <= radius_px}, in pixels."""
    x0, y0 = float(center[0]), float(center[1])
    r = float(radius_px)
    return np.array([[x0 + r, y0], [x0, y0 + r], [x0 - r, y0], [x0, y0 - r]])


def point_to_diamond_distance_px(point, center, radius_px: float) -> float:
    """Euclidean distance (px) from ``point`` to the closed L1 diamond; 0 inside it."""
    px, py = float(point[0]), float(point[1])
    dx, dy = abs(px - float(center[0])), abs(py - float(center[1]))
    r = float(radius_px)
    if dx + dy <= r:
        return 0.0
    # Fold into the first quadrant: the edge from (r, 0) to (0, r).
    # Project onto the segment and clamp.
    t = ((dx - r) * (-r) + dy * r) / (2 * r * r)
    t = min(1.0, max(0.0, t))
    qx, qy = r - t * r, t * r
    return math.hypot(dx - qx, dy - qy)


def point_to_cones_distance_px(point, center, radius_px: float) -> float:
    """Euclidean distance (px) from ``point`` to the nearer of the two closed cones
    K_1 = {y - (y0 - r) >= |x - x0|} and K_2 = {(y0 + r) - y >= |x - x0|} (y down), the
    complements of O_1 and O_2 (:class:`sourceseek.control.Covering`); 0 inside either.
    A point with a positive distance lies in O_1 ∩ O_2 (beside the obstacle)."""
    px, py = float(point[0]), float(point[1])
    x0, y0, r = float(center[0]), float(center[1]), float(radius_px)
    out = math.inf
    for dy in (py - (y0 - r), (y0 + r) - py):
        dx = px - x0
        u, w = min(dy + dx, 0.0), min(dy - dx, 0.0)
        out = min(out, math.sqrt(0.5 * (u * u + w * w)))
    return out


# --------------------------------------------------------------------------- scenario


_SECTIONS = {
    "map": MapSpec,
    "robot": RobotSpec,
    "obstacle": DiscSpec,
    "source": DiscSpec,
    "controller": ControllerSpec,
    "field": FieldSpec,
    "sim": SimSpec,
    "world": WorldSpec,
    "camera": CameraSpec,
    "degrade": DegradeSpec,
    "loop": LoopConfig,
}


def _paper_obstacles() -> tuple[DiscSpec, ...]:
    return (DiscSpec((50.0, 30.0), 5.0, "obstacle"),)


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scene. Geometry in pixels; controller gains in controller units.

    ``obstacles`` is a tuple of discs (one or more); ``obstacle`` is the first one (the
    whole scene for the paper's single-obstacle case). TOML: one ``[obstacle]`` table, or
    one ``[[obstacle]]`` table per obstacle."""

    map: MapSpec = dc_field(default_factory=MapSpec)
    robot: RobotSpec = dc_field(default_factory=RobotSpec)
    obstacles: tuple[DiscSpec, ...] = dc_field(default_factory=_paper_obstacles)
    source: DiscSpec = dc_field(default_factory=lambda: DiscSpec((90.0, 30.0), 7.0, "source"))
    controller: ControllerSpec = dc_field(default_factory=ControllerSpec)
    field: FieldSpec = dc_field(default_factory=FieldSpec)
    sim: SimSpec = dc_field(default_factory=SimSpec)
    world: WorldSpec = dc_field(default_factory=WorldSpec)
    camera: CameraSpec = dc_field(default_factory=CameraSpec)
    degrade: DegradeSpec = dc_field(default_factory=DegradeSpec)
    loop: LoopConfig = dc_field(default_factory=LoopConfig)

    def __post_init__(self):
        obs = self.obstacles
        if isinstance(obs, DiscSpec):
            obs = (obs,)
        try:
            obs = tuple(obs)
        except TypeError:
            raise ScenarioError("obstacle", f"expected one or more obstacle discs, got {obs!r}",
                                "write an [obstacle] table, or one [[obstacle]] table per obstacle") from None
        if not obs:
            raise ScenarioError("obstacle", "the scene has no obstacle",
                                "add an [obstacle] table (center, radius), or one [[obstacle]] table per obstacle")
        for i, o in enumerate(obs):
            if not isinstance(o, DiscSpec):
                raise ScenarioError(self.obstacle_name(i, len(obs)), f"expected a disc, got {o!r}",
                                    "give center = [x, y] and radius in pixels")
        object.__setattr__(self, "obstacles", obs)
        cam_bf = self.camera.between_frames
        if cam_bf is not None and cam_bf != self.loop.between_frames:  # (from_dict has already moved it into the loop)
            raise ScenarioError("camera.between_frames", f"{cam_bf!r} contradicts loop.between_frames = "
                                f"{self.loop.between_frames!r}, which is what the loop runs",
                                f"set the mode in the loop, e.g. loop=LoopConfig.from_preset(\"robust\", "
                                f"between_frames={cam_bf!r}), and leave camera.between_frames out (kept for older "
                                "files)")
        self.validate_start(self.robot.start, "robot.start")
        if not self.map.contains(self.source.center):
            raise ScenarioError("source.center", f"{self.source.center} is outside the "
                                f"{self.map.width:g} x {self.map.height:g} px map", "move the source inside the map")
        for i, o in enumerate(self.obstacles):
            name = self.obstacle_name(i)
            if not self.map.contains(o.center):
                raise ScenarioError(f"{name}.center", f"{o.center} is outside the "
                                    f"{self.map.width:g} x {self.map.height:g} px map",
                                    f"move {name} inside the map (0 <= x <= map.width, 0 <= y <= map.height)")
            r = self.covering_radius_px(i)
            gap = point_to_diamond_distance_px(self.source.center, o.center, r)
            if gap <= self.source.radius:
                raise ScenarioError(
                    "source" if len(self.obstacles) == 1 else f"{name}.center",
                    f"the covering diamond of {name} (L1 radius {r:.2f} px around "
                    f"{o.center}) comes within {gap:.2f} px of the source centre, inside the source "
                    f"radius {self.source.radius:g} px (Assumption 2: the covering must not touch the source region)",
                    f"move the source or {name} apart, or shrink {name}.radius / source.radius / "
                    "controller.covering_margin_px",
                )
        for j in range(1, len(self.obstacles)):
            for i in range(j):
                a, b = self.obstacles[i], self.obstacles[j]
                l1 = abs(a.center[0] - b.center[0]) + abs(a.center[1] - b.center[1])
                need = self.covering_radius_px(i) + self.covering_radius_px(j)
                if l1 <= need:
                    raise ScenarioError(
                        f"{self.obstacle_name(j)}.center",
                        f"its covering diamond overlaps that of {self.obstacle_name(i)} (centres {b.center} and "
                        f"{a.center}: L1 distance {l1:.2f} px <= the sum of the diamonds' L1 radii {need:.2f} px); "
                        "the hybrid controller needs disjoint coverings",
                        f"move the obstacles more than {need - l1:.2f} px further apart (L1), shrink their radii or "
                        "controller.covering_margin_px, or model touching rocks as one obstacle disc that covers both",
                    )

    # -- geometry ---------------------------------------------------------------------
    @property
    def obstacle(self) -> DiscSpec:
        """The first obstacle (the only one in the paper's scene)."""
        return self.obstacles[0]

    @property
    def n_obstacles(self) -> int:
        return len(self.obstacles)

    def obstacle_name(self, i: int, n: int | None = None) -> str:
        """How errors name obstacle ``i``: ``obstacle`` for a single one, else ``obstacle[i]`` (0-based)."""
        n = len(self.obstacles) if n is None else n
        return "obstacle" if n == 1 else f"obstacle[{i}]"

    def covering_radius_px(self, i: int = 0) -> float:
        """L1 radius of obstacle ``i``'s covering diamond: rho_i*sqrt(2) plus the covering margin (px)."""
        return self.obstacles[i].radius * math.sqrt(2.0) + self.controller.covering_margin_px

    @property
    def diamond_radius_px(self) -> float:
        """L1 radius of the (first) obstacle's covering diamond: rho*sqrt(2) plus the covering margin (px)."""
        return self.covering_radius_px(0)

    @property
    def diamond_radii_px(self) -> tuple[float, ...]:
        """L1 radius of every obstacle's covering diamond (px)."""
        return tuple(self.covering_radius_px(i) for i in range(len(self.obstacles)))

    def clearance_px(self, points) -> np.ndarray:
        """Distance (px) from each of the (K, 2) points to the nearest obstacle edge (< 0 inside one)."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        return np.min([np.hypot(P[:, 0] - o.center[0], P[:, 1] - o.center[1]) - o.radius
                       for o in self.obstacles], axis=0)

    def guarantee_report(self) -> dict[str, Any]:
        """The conditions under which the hybrid controller's guarantees hold, checked on this scene.

        Enforced on construction (a scene violating them is refused): coverings pairwise
        disjoint, no covering within the source radius of the source centre, the start
        outside every covering. Reported here, not enforced:

        - ``source_beside_every_obstacle``: the source centre lies in O_1 ∩ O_2 of every
          covering (|x_s - x_i| > |y_s - y_i| + r_i), as the paper's construction requires
          (A_J ⊆ O_1 ∩ O_2), so that every V_q of every mode has its minimum at the source;
        - ``barrier_clear_of_source``: the source centre is farther than sqrt(rho_b) from
          every cone K_1, K_2, so no barrier acts at the source.

        A scene that violates them usually still works (the robot switches to the mode whose
        set contains the source), but that is not covered by the theory; measure it.
        """
        act_px = float(units_to_px(math.sqrt(self.controller.rho_b)))  # the barrier acts within sqrt(rho_b) units
        beside, clear = [], []
        for i, o in enumerate(self.obstacles):
            d = point_to_cones_distance_px(self.source.center, o.center, self.covering_radius_px(i))
            if d <= 0.0:
                beside.append(self.obstacle_name(i))
            elif d <= act_px:
                clear.append(self.obstacle_name(i))
        return {"met": not beside and not clear,
                "source_beside_every_obstacle": not beside, "source_not_beside": beside,
                "barrier_clear_of_source": not clear, "barrier_reaches_source": clear}

    def validate_start(self, start, field_name: str = "robot.start") -> tuple[float, float]:
        """Check a start position (px) against this scene; returns it as a float tuple."""
        p = _point(field_name, start)
        if not self.map.contains(p):
            raise ScenarioError(field_name, f"{p} is outside the {self.map.width:g} x {self.map.height:g} px map",
                                "choose a start with 0 <= x <= map.width and 0 <= y <= map.height")
        for i, o in enumerate(self.obstacles):
            name = self.obstacle_name(i)
            if o.contains(p):
                raise ScenarioError(field_name, f"{p} is inside the {name} disc (centre {o.center}, "
                                    f"radius {o.radius:g} px)", f"start the robot outside {name}")
            r = self.covering_radius_px(i)
            if point_to_diamond_distance_px(p, o.center, r) <= 0.0:
                raise ScenarioError(field_name, f"{p} is inside the covering diamond of {name} (centre {o.center}, "
                                    f"L1 radius {r:.2f} px), where both localisation functions are infinite",
                                    f"start the robot outside the diamond |x-x0|+|y-y0| <= rho*sqrt(2)+margin of "
                                    f"{name}")
        return p

    def with_start(self, start) -> "Scenario":
        """A copy with another start position (validated)."""
        return dataclasses.replace(self, robot=dataclasses.replace(self.robot, start=tuple(start)))

    def replace(self, **sections) -> "Scenario":
        """A copy with whole sections replaced, e.g. ``s.replace(sim=SimSpec(t_final=10))``;
        ``obstacle=disc`` replaces all obstacles by that one, ``obstacles=[...]`` by several."""
        if "obstacle" in sections:
            if "obstacles" in sections:
                raise ScenarioError("obstacle", "both obstacle= and obstacles= given", "pass only one of them")
            sections["obstacles"] = (sections.pop("obstacle"),)
        return dataclasses.replace(self, **sections)

    # -- TOML -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, origin: str = "<dict>") -> "Scenario":
        unknown = set(data) - set(_SECTIONS)
        if unknown:
            raise ScenarioError(sorted(unknown)[0], f"unknown section in {origin}",
                                f"use only the sections {', '.join(_SECTIONS)}")
        kwargs = {}
        for section, klass in _SECTIONS.items():
            if section not in data:
                continue
            values = data[section]
            if section == "obstacle":
                kwargs["obstacles"] = _obstacles_from(values, origin)
                continue
            if not isinstance(values, Mapping):
                raise ScenarioError(section, f"expected a table [{section}]", f"write it as a [{section}] table")
            allowed = {f.name for f in fields(klass) if not f.name.startswith("_")}
            bad = set(values) - allowed
            if bad:
                raise ScenarioError(f"{section}.{sorted(bad)[0]}", f"unknown key in {origin}",
                                    f"use only the keys {', '.join(sorted(allowed))}")
            vals = dict(values)
            if klass is LoopConfig:
                continue  # below, after [camera] (whose between_frames it may take)
            if klass is DiscSpec:
                vals.setdefault("center", (90.0, 30.0))
                vals.setdefault("radius", 7.0)
                vals["_section"] = section
            kwargs[section] = klass(**vals)
        vals = dict(data.get("loop", {}))
        cam_bf = kwargs["camera"].between_frames if "camera" in kwargs else None
        if cam_bf is not None:
            if vals.get("between_frames", cam_bf) != cam_bf:
                raise ScenarioError("camera.between_frames", f"{cam_bf!r} contradicts loop.between_frames = "
                                    f"{vals['between_frames']!r}", "keep only [loop] between_frames")
            vals["between_frames"] = cam_bf
        kwargs["loop"] = LoopConfig.from_preset(vals.pop("preset", "robust"), **vals)
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Sections as dicts; ``obstacle`` is one dict for a single obstacle (``[obstacle]``),
        a list of dicts for several (``[[obstacle]]``)."""
        def table(spec):
            return {f.name: (list(v) if isinstance(v, tuple) else v)
                    for f in fields(spec) if not f.name.startswith("_") for v in [getattr(spec, f.name)]
                    if v is not None}  # TOML has no null: an unset optional key is left out

        out: dict[str, Any] = {}
        for section in _SECTIONS:
            if section == "obstacle":
                obs = [table(o) for o in self.obstacles]
                out[section] = obs[0] if len(obs) == 1 else obs
            elif section == "loop":
                out[section] = self.loop.to_dict()
            else:
                out[section] = table(getattr(self, section))
        return out

    def to_toml(self) -> str:
        lines = []
        for section, tables in self.to_dict().items():
            for values in (tables if isinstance(tables, list) else [tables]):
                lines.extend(_toml_table(section, values, array=isinstance(tables, list)))
        return "\n".join(lines)


def _toml_table(section: str, values: Mapping[str, Any], *, array: bool) -> list[str]:
    lines = [f"[[{section}]]" if array else f"[{section}]"]
    for k, v in values.items():
        if isinstance(v, bool):
            lines.append(f"{k} = {'true' if v else 'false'}")
        elif isinstance(v, str):
            lines.append(f"{k} = {_toml_string(v)}")
        elif isinstance(v, list):
            lines.append(f"{k} = [{', '.join(repr(float(x)) for x in v)}]")
        else:
            lines.append(f"{k} = {v!r}")
    lines.append("")
    return lines


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string: JSON's escapes (quote, backslash, control characters) are TOML's too, and
    DEL, which JSON leaves as it is and TOML does not allow raw, is escaped as well."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _obstacles_from(values: Any, origin: str) -> tuple[DiscSpec, ...]:
    """``[obstacle]`` (a table) or ``[[obstacle]]`` (a list of tables) as discs; the field
    names are ``obstacle.key`` for one obstacle and ``obstacle[i].key`` for several."""
    tables = [values] if isinstance(values, Mapping) else values
    if not isinstance(tables, list) or not tables or not all(isinstance(t, Mapping) for t in tables):
        raise ScenarioError("obstacle", f"expected an [obstacle] table or [[obstacle]] tables, got {values!r}",
                            "write [obstacle] with center and radius, or one [[obstacle]] table per obstacle")
    out = []
    allowed = {"center", "radius"}
    for i, t in enumerate(tables):
        name = "obstacle" if len(tables) == 1 else f"obstacle[{i}]"
        bad = set(t) - allowed
        if bad:
            raise ScenarioError(f"{name}.{sorted(bad)[0]}", f"unknown key in {origin}",
                                f"use only the keys {', '.join(sorted(allowed))}")
        if len(tables) > 1:
            for key in ("center", "radius"):
                if key not in t:
                    raise ScenarioError(f"{name}.{key}", f"missing in {origin}",
                                        f"give every [[obstacle]] table its {key} (pixels)")
        out.append(DiscSpec(t.get("center", (50.0, 30.0)), t.get("radius", 5.0), name))
    return tuple(out)


def paper_scenario() -> Scenario:
    """The paper's scene: 100 x 60 px map, start (25, 5), obstacle (50, 30) r 5,
    source (90, 30) r 7, lambda 0.09, chi 1.1, a 0.05, k 0.05, omega 80."""
    return Scenario()


def load_scenario(path: str | Path | None) -> Scenario:
    """Read and validate a scenario TOML; ``None`` gives :func:`paper_scenario`."""
    if path is None:
        return paper_scenario()
    path = Path(path)
    data = read_toml_file(path, field="scenario", what="scenario", error=ScenarioError)
    world = data.get("world")
    if isinstance(world, dict) and isinstance(world.get("background"), str):
        bg = Path(world["background"]).expanduser()
        if (bg.suffix or "/" in world["background"]) and not bg.is_absolute():
            data["world"] = {**world, "background": str((path.parent / bg).resolve())}
    degrade = data.get("degrade")
    if isinstance(degrade, dict) and isinstance(degrade.get("texture"), str):
        from .camera_model import resolve_texture_path

        data["degrade"] = {**degrade, "texture": resolve_texture_path(degrade["texture"], path.parent)}
    degrade = data.get("degrade")
    if isinstance(degrade, dict) and isinstance(degrade.get("schedule"), str):  # texture=FILE in a later segment
        import re

        from .camera_model import resolve_texture_path

        text = re.sub(r"(texture\s*=\s*)([^,;]+)",
                      lambda m: m.group(1) + resolve_texture_path(m.group(2).strip(), path.parent), degrade["schedule"])
        data["degrade"] = {**degrade, "schedule": text}
    return Scenario.from_dict(data, origin=str(path))
