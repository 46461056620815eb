"""Perception in the loop: the hybrid controller steered by camera-based position estimates.

At each camera frame (``rate_hz``; 0 = a frame every integration step, the paper's
idealisation) the loop

1. renders theta = h(p) at the *true* position with :class:`sourceseek.world.Camera`
   (the frame's occlusion bubbles and noise included; a pure function of p and the frame index),
2. runs the perception: YOLOv10, RT-DETR, the hybrid ECA selector, the oracle selector
   (needs the truth: a lower bound for any selector), or no camera at all ("exact", "noisy",
   "odometry": the known start and dead reckoning only, the baseline that shows what perception adds),
3. hands the estimate l(theta) (map px) to the controller's measurement input, which evaluates
   the control law *and* the flow/jump sets at it (eq. 12).

What happens between the perception and the controller is the loop configuration
(:class:`sourceseek.control.LoopConfig`, ``LoopOptions.loop``): the ``"paper"`` preset is eq. (12)
literally (the latest estimate held between frames, no gate, no dead reckoning); ``"robust"``
(the default) dead-reckons between frames and gates outliers; every safeguard (between-frames
mode, gate radius, odometry error, latency) is its own override. A frame with no estimate, or one
the gate rejects, keeps the previous (held or dead-reckoned) estimate and is counted.

Everything is in map pixels; the controller's own conversion to units lives in
:mod:`sourceseek.closedloop.adapter`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .. import config
from ..control import (CallbackMeasurement, FrameEstimate, FrameLog, LoopConfig, Measurement, NoisyMeasurement,
                       OdometryOnlyMeasurement)
from ..control.measurement import check_noisy_options
from ..errors import ConfigError
from ..limits import check_threads
from ..loopconfig import LOOP_PRESETS
from ..perception.eca import TRACKED_ECA
from ..world.scenario import Scenario, ScenarioError
from .simulate import SimulationResult, simulate

__all__ = ["DETECTORS", "LoopOptions", "ClosedLoopResult", "make_measurement", "run_closed_loop", "LOOP_OVERRIDES",
           "DEAD_RECKONING_WARN_SHARE", "dead_reckoning_warning"]

DETECTORS = config.POSITION_SOURCES
"""Position sources of the loop (:data:`sourceseek.config.POSITION_SOURCES`)."""

LOOP_OVERRIDES = LoopConfig.option_names()
"""The :class:`LoopOptions` fields that override the loop preset (None = the preset's value)."""


@dataclass(frozen=True)
class LoopOptions:
    """How the loop perceives. Rates in Hz, distances in map px, probabilities in [0, 1].

    detector: one of :data:`DETECTORS`. camera_rate_hz: frames per second (0 = every step).
    loop: the loop preset ("robust", the default, or "paper") or a whole
    :class:`~sourceseek.control.LoopConfig` (or its fields as a dict); between_frames, gate_px ("off" = no gate),
    gate_reset_frames, odometry_scale, odometry_heading_error_deg, latency_ms (ms or
    "measured"), second_opinion, gate_reset, gate_reset_tol_px, gate_reset_scale_bound,
    gate_reset_heading_bound_deg, gate_score and gate_score_motion override single settings of it (None = keep
    the preset's); the effective
    configuration is :attr:`loop_config`. background: a shipped name or an image file (default:
    the scenario's ``[world] background``). occlusion: test-time bubbles on/off (default: the
    scenario's ``[world] occlusion``). seed: renderer/noise seed (default ``sim.seed``). threads:
    onnxruntime intra-op threads. models_dir: a folder with ``yolo.onnx``, ``rtdetr.onnx``,
    ``eca.onnx`` (default: the shipped models). noise_px, dropout_prob, outlier_prob,
    outlier_px: the "noisy" oracle only. eca_interval: "hybrid" only, camera frames between two ECA
    decisions (1 = every frame, the paper's; k: the ECA runs on a run's first perceived frame and every
    k-th after it, the detector it chose being used in between; :class:`~sourceseek.perception.EcaSchedule`).
    eca: "hybrid" only, the ECA: a shipped variant's name ("shipped", "tracked": labels from the errors under the
    in-gate rule, for a loop run with ``gate_score``; :data:`sourceseek.perception.eca.ECA_VARIANTS`) or an
    ``eca.onnx`` file (default: ``models_dir``'s, else the shipped one).
    """

    detector: str = config.DETECTOR
    camera_rate_hz: float = config.CAMERA_RATE_HZ
    loop: Any = "robust"
    between_frames: str | None = None
    gate_px: Any = None
    gate_reset_frames: int | None = None
    odometry_scale: float | None = None
    odometry_heading_error_deg: float | None = None
    latency_ms: Any = None
    second_opinion: str | None = None
    gate_reset: str | None = None
    gate_reset_tol_px: float | None = None
    gate_reset_scale_bound: float | None = None
    gate_reset_heading_bound_deg: float | None = None
    gate_score: Any = None
    gate_score_motion: bool | None = None
    background: str | None = None
    occlusion: bool | None = None
    seed: int | None = None
    threads: int = 1
    models_dir: str | None = None
    noise_px: float = 0.5
    dropout_prob: float = 0.1
    outlier_prob: float = 0.02
    outlier_px: float = 20.0
    eca_interval: int = 1
    eca: str | None = None

    def __post_init__(self):
        config.check_choice(self.detector, DETECTORS, "loop.detector", what="detector")
        v = self.eca_interval
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < 1:
            raise ConfigError("loop.eca_interval", f"must be an integer >= 1 (camera frames between two ECA "
                              f"decisions), got {v!r}", "use 1 (every frame, the paper's) or e.g. 5")
        object.__setattr__(self, "eca_interval", int(v))
        object.__setattr__(self, "camera_rate_hz", config.check_rate_hz(self.camera_rate_hz, "loop.camera_rate_hz"))
        # the noisy oracle's options, refused here (a sweep spec's [options] up front), not at its first run
        check_noisy_options(prefix="loop.", noise_px=self.noise_px, dropout_prob=self.dropout_prob,
                            outlier_prob=self.outlier_prob, outlier_px=self.outlier_px)
        check_threads("loop.threads", self.threads)
        object.__setattr__(self, "_loop", self._resolve_loop())

    def _resolve_loop(self) -> LoopConfig:
        over = {k: getattr(self, k) for k in LOOP_OVERRIDES}
        if isinstance(self.loop, Mapping):  # a LoopConfig as a dict (dataclasses.asdict, JSON)
            object.__setattr__(self, "loop", LoopConfig(**self.loop))
        if isinstance(self.loop, LoopConfig):
            return replace(self.loop, **{k: v for k, v in over.items() if v is not None})
        return LoopConfig.from_preset(self.loop, **over)

    @property
    def loop_config(self) -> LoopConfig:
        """The effective loop configuration (preset + overrides)."""
        return self._loop  # type: ignore[attr-defined]

    @property
    def eca_choice(self) -> str | None:
        """The hybrid's ECA as run (:func:`sourceseek.perception.estimators.load_estimator`'s ``eca_path``): ``eca``
        where given; else, with the shipped models (no ``models_dir``) and a loop that uses the in-gate score
        (``gate_score`` on and a gate), the ``tracked`` variant, whose labels are the detectors' errors under that
        rule; else None (``models_dir``'s ``eca.onnx``, or the shipped prior-free one). None for other detectors."""
        if self.detector != "hybrid":
            return None
        if self.eca is not None:
            return self.eca
        c = self.loop_config
        if self.models_dir is None and c.gate_score is not None and c.gate_px is not None:
            return TRACKED_ECA
        return None

    @classmethod
    def from_scenario(cls, scenario: Scenario, **overrides) -> "LoopOptions":
        """Options from the scenario's ``[camera]`` and ``[loop]`` tables, with keyword overrides
        (None = keep). A ``loop`` preset given here starts from that preset (the scenario's
        ``[loop]`` keys are then ignored); single-setting overrides apply on top either way."""
        cam = scenario.camera
        base: dict[str, Any] = dict(detector=cam.detector, camera_rate_hz=cam.rate_hz, loop=scenario.loop)
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**base)

    def camera_scenario(self, scenario: Scenario) -> Scenario:
        """The scenario as the camera sees it: these options' ``background`` and ``occlusion`` (when
        set) replace the scenario's ``[world]`` ones."""
        world = scenario.world
        if self.background is not None:
            world = replace(world, background=self.background)
        if self.occlusion is not None:
            world = replace(world, occlusion=bool(self.occlusion))
        return replace(scenario, world=world)


def make_measurement(scenario: Scenario, options: LoopOptions, *,
                     estimator: Any = None) -> tuple[Measurement | None, Any]:
    """The controller's measurement input for ``options``: ``(measurement, camera)``. Each frame's
    perception report (model, confidence, detections, stage times, in view) goes into the
    measurement's one per-frame record (:class:`~sourceseek.control.FrameLog`) with its position.

    "exact" gives ``measurement=None`` (true position, continuously); "noisy" a
    :class:`~sourceseek.control.NoisyMeasurement` at the camera rate; "odometry" an
    :class:`~sourceseek.control.OdometryOnlyMeasurement` (frames at the camera rate, none with an
    estimate: the loop's between-frames mode and odometry alone); the perception
    pipelines a camera-in-the-loop measurement that renders and detects at each frame. Each
    gets the effective :class:`~sourceseek.control.LoopConfig` of ``options``. ``estimator``: an
    already loaded :func:`sourceseek.perception.load_estimator` result for ``options.detector``
    (studies reuse one across runs), else it is loaded here.
    """
    seed = scenario.sim.seed if options.seed is None else int(options.seed)
    rate = options.camera_rate_hz or None
    loop = options.loop_config
    if options.detector == "exact":
        return None, None
    if options.detector == "noisy":
        m = NoisyMeasurement(noise_px=options.noise_px, dropout_prob=options.dropout_prob,
                             outlier_prob=options.outlier_prob, outlier_px=options.outlier_px, seed=seed,
                             rate_hz=rate, loop=loop)
        return m, None
    if options.detector == "odometry":
        return OdometryOnlyMeasurement(rate_hz=rate, loop=loop), None

    from ..perception import load_estimator
    from ..world import Camera

    est = estimator if estimator is not None else load_estimator(
        options.detector, models_dir=options.models_dir, threads=options.threads,
        map_size_px=(scenario.map.width, scenario.map.height), eca_path=options.eca_choice)
    check_map_fits_models(scenario, est, options.detector)
    scen = options.camera_scenario(scenario)
    sched = scen.degrade.camera_schedule
    if sched is None:
        cam = Camera.from_scenario(scen, scale=est.render_scale, seed=seed)
    else:  # time-varying camera conditions: the frame taken at t renders with the segment active at t
        from ..world.scheduled_camera import ScheduledCamera

        cam = ScheduledCamera.from_scenario(scen, sched, scale=est.render_scale, seed=seed)
    oracle = options.detector == "oracle"

    # The camera's timing: with motion blur the frame shows the robot smeared over the exposure that ends
    # when the frame is taken, so its label is the mid-exposure position, Camera.label_delay_s old. The
    # measurement knows that delay (it enters the latency path) and asks about the mid-exposure position,
    # with the robot's actual velocity at the frame (m.velocity_px_s), which the render streaks along.
    # A clean camera (no motion blur) has no delay and renders as before. Under a camera-condition schedule
    # each frame has its segment's delay (the measurement asks label_delay_fn; label_delay_s is the largest).
    delay = cam.label_delay_s
    m: CallbackMeasurement
    schedule = None
    if options.detector == "hybrid" and options.eca_interval > 1:  # this run's ECA schedule (else: every frame)
        from ..perception.estimators import EcaSchedule

        schedule = EcaSchedule(options.eca_interval)

    last: dict[str, Any] = {}  # the frame just perceived (image, estimate): the second opinion looks at the same

    def frame_fn(true_px: np.ndarray, t: float, frame_index: int):
        last.clear()
        if not scen.map.contains(true_px):
            # the robot is out of the camera's view (the dither can carry it over the map edge):
            # no image of it, so no estimate; counted, and the loop holds / dead-reckons on
            return OUT_OF_VIEW
        t0 = time.perf_counter()
        c = cam if sched is None else cam.at_time(t)
        image = c.render(true_px, frame_index, velocity_px_s=m.velocity_px_s if c.label_delay_s > 0 else None)
        t_render = (time.perf_counter() - t0) * 1e3
        if oracle:
            r = est.estimate(image, true_position_px=true_px)
        elif schedule is not None:
            r = est.estimate(image, schedule=schedule)
        else:
            r = est.estimate(image)
        last.update(image=image, first=r)
        return frame_estimate(r, t_render)

    def second_fn(true_px: np.ndarray, t: float, frame_index: int):
        """RT-DETR on the frame frame_fn just perceived (LoopConfig.second_opinion), None if it has nothing to add."""
        if "image" not in last:
            return None
        from ..perception.estimators import rtdetr_second_opinion

        r = rtdetr_second_opinion(est, last["image"], last["first"])
        return None if r is None else frame_estimate(r, 0.0)

    def in_gate_fn(prior_px: np.ndarray, radius_px: float, min_score: float):
        """A weaker box of the frame frame_fn just perceived inside the gate (LoopConfig.gate_score), or None."""
        if "image" not in last:
            return None
        from ..perception.estimators import in_gate_estimate

        r = in_gate_estimate(est, prior_px, radius_px, min_score, relative=True)
        return None if r is None else frame_estimate(r, 0.0)

    m = CallbackMeasurement(frame_fn, rate_hz=rate, loop=loop, label_delay_s=delay,
                            label_delay_fn=None if sched is None else cam.label_delay_at,
                            second_opinion_fn=second_fn if loop.second_opinion != "off" else None,
                            in_gate_fn=in_gate_fn if loop.gate_score is not None else None)
    return m, cam


def frame_estimate(r, t_render_ms: float) -> FrameEstimate:
    """A perception's :class:`~sourceseek.perception.PositionEstimate` -> the loop's :class:`FrameEstimate`: the
    perception's own time (ECA + pre + infer + post) as its compute time, the render's ms added to the stages."""
    timings = dict(r.timings_ms)
    timings["render"] = t_render_ms
    compute = float(r.timings_ms.get("total", 0.0))  # ECA + pre + infer + post: the perception's own time
    timings["total"] = t_render_ms + compute
    return FrameEstimate(r.position_px, compute, model=r.model, confidence=r.confidence,
                         n_detections=r.n_detections, timings_ms=timings)


OUT_OF_VIEW = FrameEstimate(None, 0.0, model="none", confidence=0.0, in_view=False)
"""A camera frame with the robot out of the camera's view: no image of it, no estimate, no perception ran."""


def check_map_fits_models(scenario: Scenario, estimator, detector: str) -> None:
    """Refuse, before the camera is built, a map whose frames the detectors were not trained for
    (the shipped models take 200 x 120 px frames: a 100 x 60 px map at render scale 2)."""
    shape = getattr(estimator, "input_shape", None)
    if shape is None:  # a user's estimator that takes any frame
        return
    h, w = int(shape[0]), int(shape[1])
    s = float(estimator.render_scale)
    W, H = scenario.map.width, scenario.map.height
    if (round(W * s), round(H * s)) != (w, h):
        raise ScenarioError("map.width" if round(W * s) != w else "map.height",
                            f"the {W:g} x {H:g} px map renders {W * s:g} x {H * s:g} px frames at the models' scale "
                            f"{s:g}, but the {detector} models take {w} x {h} px frames: they are trained for a "
                            f"{w / s:g} x {h / s:g} px map",
                            f"use map.width = {w / s:g} and map.height = {h / s:g} with these models, or train models "
                            "for this map (sourceseek dataset --scenario FILE, sourceseek train) and pass their "
                            "folder as models_dir")


@dataclass
class ClosedLoopResult:
    """A closed-loop run: the controller's :class:`SimulationResult` (its :attr:`frames`, the one
    per-frame record, holds what the perception did at each frame) and the loop's options and camera."""

    sim: SimulationResult
    options: LoopOptions
    camera: Any = None
    wall_s: float = 0.0

    @property
    def scenario(self) -> Scenario:
        return self.sim.scenario

    @property
    def camera_schedule(self):
        """The run's :class:`~sourceseek.world.camera_schedule.CameraSchedule` (the scenario's ``[degrade]``
        schedule), or None: one camera model throughout."""
        return self.scenario.degrade.camera_schedule

    @property
    def frames(self) -> FrameLog:
        """The per-frame record (:class:`~sourceseek.control.FrameLog`; empty for exact positions)."""
        return self.sim.frames if self.sim.frames is not None else FrameLog()

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """Per-frame arrays (:meth:`FrameLog.arrays`: t, true and measured px, had_estimate, gated, latency,
        model, confidence, detections, per-stage ms, in view; under a camera-condition schedule also
        ``segment``, the index of the segment each frame was taken in); empty for exact positions."""
        if self.sim.frames is None:
            return {}
        a = self.sim.frames.arrays()
        if self.camera_schedule is not None:
            a["segment"] = np.asarray(self.camera_schedule.index_at(a["t"]), dtype=np.int64).reshape(-1)
        return a

    def segment_table(self) -> list[dict[str, Any]] | None:
        """Per segment of the camera-condition schedule (None without one): its start, end and camera, the
        time the run spent in it (s), and of its frames: how many, per model, the share routed to RT-DETR
        (of the frames a detector ran on), and how many gave no estimate."""
        sched = self.camera_schedule
        if sched is None:
            return None
        t = np.asarray(self.sim.t, dtype=float)
        t_end = float(t[-1]) if t.size else 0.0
        fa = self.frame_arrays()
        seg = fa.get("segment", np.zeros(0, np.int64))
        models = fa.get("model", np.zeros(0, str))
        had = fa.get("had_estimate", np.zeros(0, bool))
        gated = fa.get("gated", np.zeros(0, bool))
        err = self.frames.error_px() if fa else np.zeros(0)
        rows = []
        for d in sched.describe():
            i = d["segment"]
            sel = seg == i
            per = {}
            for mname in models[sel]:
                if mname not in ("", "none"):
                    per[str(mname)] = per.get(str(mname), 0) + 1
            ran = sum(per.values())
            end = t_end if d["end_s"] is None else min(float(d["end_s"]), t_end)
            e_all, e_acc = err[sel & had], err[sel & had & ~gated]
            rows.append({**d, "time_in_segment_s": max(0.0, end - d["start_s"]), "frames": int(sel.sum()),
                         "frames_per_model": per,
                         "rtdetr_share": (per.get("rtdetr", 0) / ran) if ran else None,
                         "frames_without_estimate": int((sel & ~had).sum()), "gated_frames": int((sel & gated).sum()),
                         "perception_rmse_px": float(np.sqrt(np.mean(e_all ** 2))) if e_all.size else None,
                         "perception_rmse_accepted_px": float(np.sqrt(np.mean(e_acc ** 2))) if e_acc.size else None})
        return rows

    def to_pandas(self, table: Literal["arc", "frames"] = "arc"):
        """A ``pandas.DataFrame`` (pandas is optional): ``"arc"`` the controller's arc
        (:meth:`SimulationResult.to_dict`), ``"frames"`` one row per camera frame
        (:meth:`frame_arrays`, 2-D columns split into ``_x`` / ``_y``)."""
        if table == "arc":
            return self.sim.to_pandas()
        if table != "frames":
            raise ValueError(f'table must be "arc" or "frames", got {table!r}')
        cols: dict[str, np.ndarray] = {}
        for k, v in self.frame_arrays().items():
            v = np.asarray(v)
            if v.ndim == 2 and v.shape[1] == 2:
                cols[f"{k}_x"], cols[f"{k}_y"] = v[:, 0], v[:, 1]
            else:
                cols[k] = v
        from ..hybrid.solution import dataframe

        return dataframe(cols, "ClosedLoopResult")

    def plot(self, kind: Literal["trajectory", "xy"] = "trajectory", ax=None, *, title: str | None = None):
        """The paper's figures of this run: ``"trajectory"`` (Fig. 4: background, true path and
        perceived path coloured by model; returns the Axes) or ``"xy"`` (Fig. 2: perceived vs
        true x(t), y(t); returns the Figure)."""
        from .figures import plot_paper_trajectory, plot_xy_vs_time

        if kind == "trajectory":
            return plot_paper_trajectory(self, ax, title=title)
        if kind == "xy":
            return plot_xy_vs_time(self)
        raise ValueError(f'kind must be "trajectory" or "xy", got {kind!r}')

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: the simulator's plus the loop's perception figures."""
        s = self.sim.summary()
        s["detector"] = self.options.detector
        if self.options.detector == "hybrid":  # which ECA chose (the loop's default depends on its in-gate score)
            from ..perception.estimators import _eca_path

            s["eca"] = self.options.eca_choice or ("models_dir" if self.options.models_dir else "shipped")
            s["eca_file"] = Path(_eca_path(self.options.models_dir, self.options.eca_choice)).name
        s["camera_rate_hz"] = self.options.camera_rate_hz
        s["between_frames"] = self.options.loop_config.between_frames
        s["background"] = (self.options.background or self.scenario.world.background)
        s["occlusion"] = bool(self.scenario.world.occlusion if self.options.occlusion is None
                              else self.options.occlusion)
        s.setdefault("frames", 0)
        s.setdefault("frames_without_estimate", 0)
        fr = self.frames
        s["frames_per_model"] = fr.model_counts()
        if self.sim.frames is not None:
            # the simulator's error statistics of the same frames: over every frame with an estimate
            # (what the perception said) and over the accepted ones (what reached the controller)
            s["perception_rmse_px"] = s.get("measurement_rmse_px")
            s["perception_p95_error_px"] = s.get("measurement_p95_error_px")
            s["perception_rmse_accepted_px"] = s.get("measurement_rmse_accepted_px")
            s["perception_p95_error_accepted_px"] = s.get("measurement_p95_error_accepted_px")
        else:
            zero = 0.0 if self.options.detector == "exact" else None
            s["perception_rmse_px"] = s["perception_rmse_accepted_px"] = zero
        s["frames_out_of_view"] = int(fr.out_of_view)
        s["gated_frames"] = int(self.sim.frames.n_gated) if self.sim.frames is not None else 0
        s["loop"] = self.options.loop_config.describe()
        means = fr.mean_ms(seen_only=True)
        s["mean_ms_per_frame"] = means["total"]
        s["mean_ms_per_stage"] = {k: v for k, v in means.items() if k != "total"}
        table = self.segment_table()
        if table is not None:  # only under a camera-condition schedule (plain runs' summaries are unchanged)
            s["camera_schedule"] = self.camera_schedule.to_text()
            s["segments"] = table
        w = dead_reckoning_warning(self.options, s["frames"], s["frames_without_estimate"])
        if w:
            s["warnings"] = list(s.get("warnings") or []) + [w]
        c = self.options.loop_config
        inert = []
        if c.gate_px is None and self.options.detector not in config.CAMERA_FREE_SOURCES:
            preset = LOOP_PRESETS.get(c.preset)
            if c.gate_score is not None and (preset is None or c.gate_score != preset.gate_score):
                # (the robust preset's own in-gate score, inherited by a run that turned its gate off, is not news)
                inert.append(f"gate_score {c.gate_score:g} has no effect: this loop has no gate (gate_px off), and the "
                             f"in-gate score accepts weaker boxes only inside it. Give --gate-px 4 (the robust loop's) "
                             f"to use it")
            if c.gate_reset == "motion":
                inert.append("gate_reset motion has no effect: this loop has no gate (gate_px off), so nothing is "
                             "rejected and nothing reset. Give --gate-px 4 (the robust loop's) to use it")
        if inert:
            s["warnings"] = list(s.get("warnings") or []) + inert
        s["controller_wall_s"] = max(0.0, self.sim.wall_s - sum(fr.timings_ms["total"]) / 1e3)
        s["wall_time_s"] = self.wall_s
        s["loop_frames_per_s"] = (s["frames"] / self.sim.wall_s) if self.sim.wall_s > 0 and s["frames"] else None
        return s


DEAD_RECKONING_WARN_SHARE = 0.5
"""A camera run whose frames give no estimate more often than this, dead-reckoned with perfect odometry, gets a
warning in its summary: its outcome may be dead reckoning's, not the perception's."""


def dead_reckoning_warning(options: LoopOptions, frames: int, without_estimate: int) -> str | None:
    """The warning of :data:`DEAD_RECKONING_WARN_SHARE` (None when it does not apply): a camera source, dead
    reckoning with perfect odometry, and more than that share of the frames without an estimate."""
    c = options.loop_config
    if (options.detector in config.CAMERA_FREE_SOURCES or c.between_frames != "dead_reckoning" or not frames
            or not c.perfect_odometry):
        return None
    share = without_estimate / frames
    if share <= DEAD_RECKONING_WARN_SHARE:
        return None
    return (f"{share:.0%} of the frames gave no estimate, and dead reckoning uses perfect odometry, which alone "
            f"reaches like the exact position: this outcome may not depend on the perception. Compare with "
            f"--detector odometry, or give an odometry error (--odometry-scale 1.2 --odometry-heading-error-deg 10)")


def run_closed_loop(
    scenario: Scenario,
    *,
    options: LoopOptions | None = None,
    baseline: str | None = None,
    start_px=None,
    progress: bool | Callable[[float], None] = False,
    t_final: float | None = None,
    stop: str = "reach",
    lost_px: float | None = None,
    estimator: Any = None,
    mu_angle: float | None = None,
) -> ClosedLoopResult:
    """Run the scenario with the controller in the loop with the perception of ``options``.
    ``stop``, ``lost_px``, ``mu_angle`` (the initial dither direction, radians; None = the default,
    :func:`sourceseek.closedloop.simulate.outward_mu_angle`): see :func:`sourceseek.closedloop.simulate.simulate`."""
    options = options or LoopOptions.from_scenario(scenario)
    t0 = time.perf_counter()
    meas, cam = make_measurement(scenario, options, estimator=estimator)
    sim = simulate(scenario, measurement=meas, baseline=baseline, progress=progress, start_px=start_px,
                   t_final=t_final, stop=stop, lost_px=lost_px, mu_angle=mu_angle)
    return ClosedLoopResult(sim=sim, options=options, camera=cam, wall_s=time.perf_counter() - t0)
