"""``sourceseek/SourceSeek-v0``: the source-seeking scene as a Gymnasium environment.

The plant is the library's: a planar robot p' = u in a :class:`~sourceseek.world.scenario.Scenario`
(map, one or several obstacles, source region, signal field J), with the camera of
:mod:`sourceseek.world` and the detectors of :mod:`sourceseek.perception`.

**Step.** One step lasts ``control_dt`` seconds (default ``sim.dt`` = 1 ms: the hybrid
controller's dither, omega = 80 rad/s, needs about 80 steps per period). The action is held over
the step and the position advances exactly: p <- p + u * control_dt.

**Action.** The velocity u = (u_x, u_y) in **map px/s** (x right, y down), a ``Box(-u_max, u_max,
(2,), float64)`` with ``u_max_px_s`` = 1000 by default (the paper's dither alone moves at
a omega = 400 px/s). An action outside the box is clipped to it (counted in ``info``); an action
of the wrong shape or with NaN/inf is an error that names the field and the fix.

**Observation** (``observation=``, a documented choice; default "position"), a ``Dict``:

- ``"position"``: ``{"position": Box(2) px, "signal": Box(1)}``, the robot's position estimate
  and the measured signal J(p) at the true position (J <= 0, maximum 0 at the source centre,
  units^2 of the controller). This is what the paper's controller consumes; it is cheap.
- ``"image"``: ``{"image": Box(0, 255, (H, W, 3), uint8), "signal": Box(1)}``, the latest camera
  frame (rendered at the true position, with the scenario's occlusion and noise).
- ``"both"``: all three keys.

The position estimate comes from ``position_source``: "exact" (the true position), "noisy" (the
true position + Gaussian noise of ``noise_px``), or a perception pipeline "yolo", "rtdetr",
"hybrid", "cascade", "fused" (the shipped ONNX models on the rendered frame), or "odometry" (no camera: the known start
and dead reckoning alone, the baseline that shows what perception adds). Estimates (and images) are refreshed at
camera frames, ``camera_rate_hz`` (0 = every step); between frames the estimate is dead-reckoned
from the actions taken (last estimate + sum of G u * dt, G = ``odometry_scale`` * Rot(``odometry_heading_error_deg``),
G = I by default), and a frame without a detection keeps the
dead-reckoned estimate (counted in ``info``: ``frames_without_estimate``, of which ``frames_out_of_view``
when the dither carried the robot over the map edge), as in :mod:`sourceseek.closedloop.camera`. With perfect
odometry the dead-reckoned estimate *is* the position, so lost estimates cost nothing; give an odometry error to
make a degradation event matter.

**Reward.** The progress in J: r_k = J(p_{k+1}) - J(p_k) (true positions), minus
``collision_penalty`` (default 1.0) on the step that enters an obstacle disc. An episode's return is
therefore J(p_T) - J(p_0) minus the penalty if it collided: about +0.49 from the paper's start.

**Termination.** ``terminated`` when the true position enters the source region or an obstacle
disc; ``truncated`` when t reaches ``t_final`` (default ``sim.t_final``). ``step`` before the first ``reset`` or
after either raises :class:`ResetNeeded` (a :class:`gymnasium.error.ResetNeeded`): an ended episode is not
continued (the robot would move on inside the obstacle, paying the penalty again). ``reset(seed=...)`` seeds
everything random (the start if ``start="random"``, the noisy estimate, the camera's occlusion
bubbles and noise); ``options={"start": (x, y)}`` sets the start of one episode. ``render()``
returns the camera frame at the true position (uint8 RGB, ``render_mode="rgb_array"``).

**Camera conditions over time.** ``degrade=`` applies camera-model text on top of the scenario's
``[degrade]`` table, as ``sourceseek run --degrade`` does: one camera model (``"harsh"``,
``"mild,jpeg=30"``) or a camera-condition schedule (:mod:`sourceseek.world.camera_schedule`), segments
``TIME=CAMERA`` separated by ``;``, e.g. ``"clean;8s=harsh;16s=clean"`` or a stepped ramp
``"clean;4s..8s=harsh"`` (a scenario whose ``[degrade]`` table has a ``schedule`` key brings its own).
Times are the env's own sim time from ``reset``: step k ends at t = k * ``control_dt``, and a frame taken
after step k renders with the segment active at that t (a boundary belongs to the segment it starts; a
boundary within 1 ns after a step's t counts as reached, against the rounding of k * dt), exactly as a
camera with that segment's model alone renders it (same seed, frame index and velocity), with that
segment's label delay. The segments' cameras are built when a frame first needs them. ``info`` reports
``camera_segment`` (the index of the segment active at ``info["t"]``), ``camera`` (its name, e.g.
``"harsh"`` or a ramp's ``"harsh 3/8"``; without a schedule the camera model's text) and ``frame_segment``
(the segment of the latest camera frame, the one the observation's image and estimate come from); without a
schedule both indices are 0. ``env.unwrapped.camera_schedule`` is the
:class:`~sourceseek.world.camera_schedule.CameraSchedule` (None without one; ``describe()`` lists the
segments). A schedule is part of the config: a seeded ``reset`` gives the same episode.
``reset(options={"degrade": TEXT})`` sets the camera of one episode (on top of the configured camera, as
``degrade=`` is on top of the scenario's; e.g. an event time drawn per episode); the next ``reset`` without it
goes back to the configured camera. Errors name ``options.degrade...``.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..closedloop.adapter import build_controller
from ..errors import ConfigError, SourceseekError
from ..units import PX_PER_UNIT
from ..world.scenario import Scenario, ScenarioError, paper_scenario

__all__ = ["SourceSeekEnv", "OBSERVATIONS", "POSITION_SOURCES", "ResetNeeded"]

OBSERVATIONS = ("position", "image", "both")
POSITION_SOURCES = ("exact", "noisy", "yolo", "rtdetr", "hybrid", "cascade", "fused", "odometry")
_BOUNDARY_TOL_S = 1e-9  # a schedule boundary this close after a step's t = k * dt is reached at that step


class ResetNeeded(SourceseekError, gym.error.ResetNeeded):
    """``step`` called before the first ``reset`` or after the episode ended (``terminated`` or ``truncated``):
    the message says which; the fix is ``env.reset()``. Also a :class:`gymnasium.error.ResetNeeded`."""


class SourceSeekEnv(gym.Env):
    """Gymnasium environment for source seeking with obstacles (see the module docstring).

    Keyword options (all keyword-only): scenario (default: the paper's scene), observation,
    position_source, camera_rate_hz (50), noise_px (0.5), u_max_px_s (1000), control_dt (sim.dt),
    t_final (sim.t_final), collision_penalty (1.0), start ("scenario": robot.start, or "random":
    uniform on the map at least 10 px outside every covering and the source region), background
    (default: the scenario's), image_scale (render pixels per map pixel, 2), models_dir, render_mode,
    degrade (camera-model or schedule text on top of the scenario's ``[degrade]``, e.g.
    ``"clean;8s=harsh;16s=clean"``; see the module docstring), odometry_scale (1.0) and
    odometry_heading_error_deg (0.0): the dead reckoning between estimates integrates
    odometry_scale * Rot(heading error) * u, as the closed loop's (:class:`sourceseek.control.LoopConfig`;
    1 and 0 = perfect odometry, the default: then a lost estimate costs nothing, see the module docstring).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, *, scenario: Scenario | None = None, observation: str = "position",
                 position_source: str = "exact", camera_rate_hz: float = 50.0, noise_px: float = 0.5,
                 u_max_px_s: float = 1000.0, control_dt: float | None = None, t_final: float | None = None,
                 collision_penalty: float = 1.0, start: str = "scenario", background: str | None = None,
                 image_scale: int = 2, models_dir=None, render_mode: str | None = "rgb_array",
                 degrade: str | None = None, odometry_scale: float = 1.0, odometry_heading_error_deg: float = 0.0):
        self.scenario = paper_scenario() if scenario is None else scenario
        if not isinstance(self.scenario, Scenario):
            raise ScenarioError("scenario", f"expected a Scenario, got {type(scenario).__name__}",
                                "pass sourceseek.world.scenario.load_scenario(path) or leave it out")
        if degrade is not None:
            if not isinstance(degrade, str):
                raise ScenarioError("degrade", f"expected camera-model or schedule text, got {degrade!r}",
                                    'pass e.g. degrade="harsh" or a schedule degrade="clean;8s=harsh;16s=clean"')
            # errors name degrade.ITEM, or degrade.schedule[i].start_s / .ITEM for a schedule's segment
            self.scenario = self.scenario.replace(degrade=self.scenario.degrade.with_text(degrade))
        sc = self._config_scenario = self.scenario
        self._use_camera_of(sc)
        if observation not in OBSERVATIONS:
            raise ScenarioError("observation", f"unknown observation {observation!r}",
                                f"use one of {', '.join(OBSERVATIONS)}")
        if position_source not in POSITION_SOURCES:
            raise ScenarioError("position_source", f"unknown position source {position_source!r}",
                                f"use one of {', '.join(POSITION_SOURCES)}")
        if start not in ("scenario", "random"):
            raise ScenarioError("start", f"unknown start rule {start!r}", 'use "scenario" or "random"')
        if render_mode not in (None, "rgb_array"):
            raise ScenarioError("render_mode", f"unsupported {render_mode!r}", 'use "rgb_array" or None')
        for name, v, lo in (("camera_rate_hz", camera_rate_hz, 0.0), ("noise_px", noise_px, 0.0),
                            ("collision_penalty", collision_penalty, 0.0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= lo):
                raise ScenarioError(name, f"must be a finite number >= {lo:g}, got {v!r}", "pass a non-negative number")
        for name, v in (("u_max_px_s", u_max_px_s), ("control_dt", control_dt), ("t_final", t_final)):
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ScenarioError(name, f"must be a finite number > 0, got {v!r}", "pass a positive number")
        if int(image_scale) != image_scale or image_scale < 1:
            raise ScenarioError("image_scale", f"must be a positive integer, got {image_scale!r}", "use 1, 2, ...")
        from ..loopconfig import LoopConfig

        odo = LoopConfig.from_preset("robust", odometry_scale=odometry_scale,  # its checks name the field
                                     odometry_heading_error_deg=odometry_heading_error_deg)
        self.odometry_scale, self.odometry_heading_error_deg = odo.odometry_scale, odo.odometry_heading_error_deg
        gc, gs = odo.odometry_gain()
        self._G = np.array([[gc, -gs], [gs, gc]])
        self._exact_odometry = odo.perfect_odometry
        self.observation_mode = observation
        self.position_source = position_source
        self.camera_rate_hz = float(camera_rate_hz)
        self.noise_px = float(noise_px)
        self.u_max = float(u_max_px_s)
        self.dt = float(sc.sim.dt if control_dt is None else control_dt)
        self.t_final = float(sc.sim.t_final if t_final is None else t_final)
        self.collision_penalty = float(collision_penalty)
        self.start_rule = start
        self.render_mode = render_mode
        self._field = build_controller(sc).field  # J in controller units (values only)
        self._detector = None
        self._scale = int(image_scale)
        if position_source in ("yolo", "rtdetr", "hybrid", "cascade", "fused"):
            from ..perception import load_estimator

            self._detector = load_estimator(position_source, models_dir=models_dir,
                                            map_size_px=(sc.map.width, sc.map.height))
            self._scale = int(self._detector.render_scale)
        self._background = background
        self._seed_camera = sc.sim.seed
        self._rng_noise = np.random.default_rng(sc.sim.seed)
        H, W = int(round(sc.map.height * self._scale)), int(round(sc.map.width * self._scale))
        big = np.float64(1e6)
        obs: dict[str, spaces.Space] = {}
        if observation in ("image", "both"):
            obs["image"] = spaces.Box(0, 255, (H, W, 3), dtype=np.uint8)
        if observation in ("position", "both"):
            obs["position"] = spaces.Box(-big, big, (2,), dtype=np.float64)
        obs["signal"] = spaces.Box(-big, big, (1,), dtype=np.float64)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-self.u_max, self.u_max, (2,), dtype=np.float64)
        self._p = np.array(sc.robot.start, dtype=float)
        self._phat = self._p.copy()
        self._image = None
        self._t = 0.0
        self._k = 0
        self._frame = 0
        self._frame_segment = 0
        self._next_frame_t = 0.0
        self._counters: dict[str, int] = {}
        self._ended: str | None = "no episode has started (reset() was not called)"  # why step() needs a reset

    # ------------------------------------------------------------------ helpers
    def _use_camera_of(self, scenario: Scenario) -> None:
        """Take ``scenario``'s camera (its ``[degrade]``: one model or a schedule); the cameras are rebuilt."""
        self.scenario = scenario
        self.camera_schedule = scenario.degrade.camera_schedule
        self._plain_camera = None if self.camera_schedule is not None else scenario.degrade.model.to_text()
        self._starts_s = [] if self.camera_schedule is None else [seg.start_s for seg in self.camera_schedule.segments]
        self._camera = None
        self._cameras: dict[str, Any] = {}  # under a schedule: one camera per segment model, built on first use
        self._camera_seed = None

    def _episode_scenario(self, options: dict[str, Any]) -> Scenario:
        """The scenario of this episode: the configured one, with ``options["degrade"]`` on top if given."""
        if "degrade" not in options or options["degrade"] is None:
            return self._config_scenario
        text = options["degrade"]
        if not isinstance(text, str):
            raise ScenarioError("options.degrade", f"expected camera-model or schedule text, got {text!r}",
                                'pass e.g. options={"degrade": "clean;8s=harsh;16s=clean"}')
        base = self._config_scenario
        try:
            return base.replace(degrade=base.degrade.with_text(text))
        except ConfigError as exc:
            raise ScenarioError(f"options.{exc.field}", exc.problem, exc.fix) from None

    def _odometry(self, u: np.ndarray) -> np.ndarray:
        """What dead reckoning makes of the commanded velocity u (px/s): G u, G = scale * Rot(heading error)."""
        return u if self._exact_odometry else self._G @ u

    def _J(self, p) -> float:
        return float(self._field.values(p[0] / PX_PER_UNIT, p[1] / PX_PER_UNIT))

    def _segment_now(self) -> int:
        """The index of the schedule's segment active at the env's time t (0 without a schedule)."""
        if self.camera_schedule is None:
            return 0
        # CameraSchedule.index_at's rule (the last segment whose start is <= t), for one t per step without numpy
        return max(bisect.bisect_right(self._starts_s, self._t + _BOUNDARY_TOL_S) - 1, 0)

    def _cam(self, segment: int = 0):
        """The camera that renders a frame of ``segment`` (the scenario's one camera without a schedule)."""
        if self._camera_seed != self._seed_camera:  # a new episode's seed: new cameras
            self._camera, self._cameras = None, {}
            self._camera_seed = self._seed_camera
        if self.camera_schedule is None:
            if self._camera is None:
                from ..world import Camera

                self._camera = Camera.from_scenario(self.scenario, scale=self._scale, seed=self._seed_camera,
                                                    background=self._background)
            return self._camera
        model = self.camera_schedule.segments[segment].model
        key = model.to_text()
        if key not in self._cameras:
            from ..world.scheduled_camera import camera_for_model

            self._cameras[key] = camera_for_model(self.scenario, model, scale=self._scale, seed=self._seed_camera,
                                                  background=self._background)
        return self._cameras[key]

    def _render_at(self, p, velocity_px_s=None, segment: int = 0) -> np.ndarray:
        cam = self._cam(segment)
        if not self.scenario.map.contains(p):  # the robot is out of the camera's view
            return cam.render(None, self._frame)
        return cam.render(p, self._frame, velocity_px_s=velocity_px_s)

    def _camera_frame(self) -> None:
        """A camera frame: refresh the image (if observed) and the position estimate. With a
        motion-blurred camera (``Camera.label_delay_s`` = d > 0) the frame shows the robot streaked along
        its velocity (the last action) over the exposure that ends now, its label is the mid-exposure
        position p - u d, and a detector's estimate, d old, is dead-reckoned to now (+ u d), as in
        :mod:`sourceseek.control.measurement`. Under a camera-condition schedule the frame is the one of the
        segment active now (its camera, its label delay)."""
        needs_image = self.observation_mode != "position" or self._detector is not None
        seg = self._frame_segment = self._segment_now()
        d = self._cam(seg).label_delay_s if needs_image else 0.0
        label, v = (self._p, None) if d == 0.0 else (self._p - self._u * d, self._u)
        if needs_image:
            self._image = self._render_at(label, v, seg)
        self._counters["frames"] += 1
        if self.position_source == "exact":
            self._phat = self._p.copy()
        elif self.position_source == "noisy":
            self._phat = self._p + self._rng_noise.normal(0.0, self.noise_px, 2)
        elif self.position_source == "odometry":  # no camera: the frame gives nothing, dead reckoning goes on
            self._counters["frames_without_estimate"] += 1
        else:
            est = None
            if self.scenario.map.contains(label):
                est = self._detector.estimate(self._image).position_px
                if est is not None and d > 0.0:
                    est = np.asarray(est, dtype=float) + self._odometry(self._u) * d
            else:  # the dither carried the robot over the map edge: no image of it
                self._counters["frames_out_of_view"] += 1
            if est is None:
                self._counters["frames_without_estimate"] += 1
            else:
                self._phat = np.asarray(est, dtype=float)
        self._frame += 1
        if self.camera_rate_hz > 0:
            self._next_frame_t = self._frame / self.camera_rate_hz
        else:
            self._next_frame_t = self._t

    def _obs(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        if "image" in self.observation_space.spaces:
            out["image"] = self._image.copy()
        if "position" in self.observation_space.spaces:
            out["position"] = self._phat.astype(np.float64).copy()
        out["signal"] = np.array([self._J(self._p)], dtype=np.float64)
        return out

    def _info(self, **extra) -> dict[str, Any]:
        seg = self._segment_now()
        return {"t": self._t, "true_position_px": self._p.copy(), "clearance_px": float(self.scenario.clearance_px(
            self._p)[0]), **self._counters, "camera_segment": seg, "camera": self._camera_name(seg),
            "frame_segment": self._frame_segment, **extra}

    def _camera_name(self, segment: int) -> str:
        if self.camera_schedule is None:
            return self._plain_camera
        return self.camera_schedule.segments[segment].label

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self._seed_camera = int(rng.integers(2**31 - 1))
        self._rng_noise = np.random.default_rng(int(rng.integers(2**63 - 1)))
        options = dict(options or {})
        unknown = set(options) - {"start", "degrade"}
        if unknown:
            raise ScenarioError(f"options.{sorted(unknown)[0]}", "unknown reset option", 'use only "start" or "degrade"')
        episode = self._episode_scenario(options)  # checked before any state changes
        if episode is not self.scenario:
            self._use_camera_of(episode)
        if "start" in options:
            start = self.scenario.validate_start(options["start"], "options.start")
        elif self.start_rule == "random":
            from ..world.sampling import random_starts

            start = random_starts(self.scenario, 1, seed=int(rng.integers(2**31 - 1)))[0]
        else:
            start = self.scenario.robot.start
        self._p = np.array(start, dtype=float)
        self._u = np.zeros(2)  # the velocity of the last step (px/s): at rest before the first
        self._phat = self._p.copy()
        self._t, self._k, self._frame, self._next_frame_t, self._frame_segment = 0.0, 0, 0, 0.0, 0
        self._counters = {"frames": 0, "frames_without_estimate": 0, "frames_out_of_view": 0, "actions_clipped": 0}
        self._camera_frame()
        self._ended = None
        return self._obs(), self._info()

    def step(self, action):
        if self._ended is not None:
            raise ResetNeeded(f"step() called but {self._ended}", field="step",
                              fix="call env.reset() to start an episode (after terminated or truncated, always)")
        try:
            u = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError("action", f"expected 2 numbers (u_x, u_y) in px/s, got {action!r}",
                                "pass a numpy array of shape (2,), e.g. env.action_space.sample()") from None
        if u.shape != (2,):
            raise ScenarioError("action", f"expected shape (2,) (u_x, u_y in px/s), got shape {u.shape}",
                                "pass a numpy array of shape (2,), e.g. env.action_space.sample()")
        if not np.all(np.isfinite(u)):
            raise ScenarioError("action", f"must be finite, got {u}", "replace NaN/inf by finite velocities")
        if np.any(np.abs(u) > self.u_max):
            self._counters["actions_clipped"] += 1
            u = np.clip(u, -self.u_max, self.u_max)
        sc = self.scenario
        j0 = self._J(self._p)
        h = min(self.dt, self.t_final - self._t)
        self._p = self._p + u * h
        self._u = u
        self._phat = self._phat + self._odometry(u) * h  # dead reckoning: the velocity it commanded, through G
        self._k += 1
        self._t = self._k * self.dt if h == self.dt else self.t_final
        collided = bool(sc.clearance_px(self._p)[0] <= 0.0)
        reached = bool(sc.source.contains(self._p))
        reward = self._J(self._p) - j0 - (self.collision_penalty if collided else 0.0)
        terminated = collided or reached
        truncated = (not terminated) and self._t >= self.t_final - 1e-12
        if not terminated and self._t >= self._next_frame_t - 1e-12:
            self._camera_frame()
        if terminated or truncated:
            why = "collided with an obstacle" if collided else ("reached the source" if reached else
                                                                f"reached t_final = {self.t_final:g} s")
            self._ended = f"the episode has ended ({'terminated' if terminated else 'truncated'}: the robot {why})"
        return self._obs(), float(reward), terminated, truncated, self._info(reached=reached, collided=collided)

    def render(self):
        if self.render_mode is None:
            return None
        return self._render_at(self._p, segment=self._segment_now())
