"""Perception in the loop: the hybrid controller steered by camera-based position estimates.

At each camera frame (``rate_hz``; 0 = a frame every integration step, the paper's
idealisation) the loop

1. renders theta = h(p) at the *true* position with :class:`sourceseek.world.Camera`
   (the frame's occlusion bubbles and noise included; a pure function of p and the frame index),
2. runs the perception: YOLOv10, RT-DETR, the hybrid ECA selector, the oracle selector
   (needs the truth: a lower bound for any selector), or no camera at all ("exact", "noisy"),
3. hands the estimate l(theta) (map px) to the controller's measurement input, which evaluates
   the control law *and* the flow/jump sets at it (eq. 12). Between frames the estimate is held
   (zero-order hold) or dead-reckoned (last estimate + the commanded displacement since that
   frame, which the robot knows). A frame with no estimate keeps the previous (dead-reckoned)
   estimate and is counted.

An optional innovation gate (``gate_px``) rejects an estimate farther than ``gate_px`` from the
value the loop predicted for that instant (the dead-reckoned estimate); a rejected frame counts as
a frame without estimate. After ``gate_reset_frames`` consecutive rejections the next estimate is
accepted whatever its distance, so the loop re-acquires after a real loss of track.

Everything is in map pixels; the controller's own conversion to units lives in
:mod:`sourceseek.closedloop.simulate`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Literal

import numpy as np

from .. import config
from ..control import CallbackMeasurement, Measurement, NoisyMeasurement
from ..limits import check_threads
from ..world.scenario import Scenario, ScenarioError
from .simulate import SimulationResult, simulate

__all__ = ["DETECTORS", "LoopOptions", "PerceptionLog", "ClosedLoopResult", "make_measurement", "run_closed_loop"]

DETECTORS = config.POSITION_SOURCES
"""Position sources of the loop (:data:`sourceseek.config.POSITION_SOURCES`)."""

_STAGES = ("render", "eca", "pre", "infer", "post")


@dataclass(frozen=True)
class LoopOptions:
    """How the loop perceives. Rates in Hz, distances in map px, probabilities in [0, 1].

    detector: one of :data:`DETECTORS`. camera_rate_hz: frames per second (0 = every step).
    between_frames: "dead_reckoning" or "zoh". background: a shipped name or an image file
    (default: the scenario's ``[world] background``). occlusion: test-time bubbles on/off
    (default: the scenario's ``[world] occlusion``). seed: renderer/noise seed (default
    ``sim.seed``). threads: onnxruntime intra-op threads. models_dir: a folder with
    ``yolo.onnx``, ``rtdetr.onnx``, ``eca.onnx`` (default: the shipped models).
    gate_px / gate_reset_frames: the innovation gate (None = off).
    odometry_scale, odometry_heading_error_deg: dead reckoning integrates scale * Rot(error) * u
    between frames (1, 0 = perfect odometry, the default; the plant itself is p' = u).
    noise_px, dropout_prob, outlier_prob, outlier_px: the "noisy" oracle only.
    """

    detector: str = config.DETECTOR
    camera_rate_hz: float = config.CAMERA_RATE_HZ
    between_frames: Literal["zoh", "dead_reckoning"] = config.BETWEEN_FRAMES
    background: str | None = None
    occlusion: bool | None = None
    seed: int | None = None
    threads: int = 1
    models_dir: str | None = None
    gate_px: float | None = 4.0
    gate_reset_frames: int = 5
    odometry_scale: float = 1.0
    odometry_heading_error_deg: float = 0.0
    noise_px: float = 0.5
    dropout_prob: float = 0.1
    outlier_prob: float = 0.02
    outlier_px: float = 20.0

    def __post_init__(self):
        config.check_choice(self.detector, DETECTORS, "loop.detector", what="detector")
        object.__setattr__(self, "camera_rate_hz", config.check_rate_hz(self.camera_rate_hz, "loop.camera_rate_hz"))
        config.check_choice(self.between_frames, config.BETWEEN_FRAMES_MODES, "loop.between_frames", what="mode")
        if self.gate_px is not None and not (math.isfinite(self.gate_px) and self.gate_px > 0):
            raise ScenarioError("loop.gate_px", f"must be > 0 px or off, got {self.gate_px!r}",
                                "give a distance in px (about 4x the detector's error), or None to disable")
        if not (math.isfinite(self.odometry_scale) and self.odometry_scale > 0):
            raise ScenarioError("loop.odometry_scale", f"must be > 0, got {self.odometry_scale!r}",
                                "use 1.0 for perfect odometry, e.g. 1.05 for a 5% scale error")
        if not math.isfinite(self.odometry_heading_error_deg):
            raise ScenarioError("loop.odometry_heading_error_deg", f"must be finite, got {self.odometry_heading_error_deg!r}",
                                "give an angle in degrees, 0 for perfect odometry")
        check_threads("loop.threads", self.threads)

    @classmethod
    def from_scenario(cls, scenario: Scenario, **overrides) -> "LoopOptions":
        """Options from the scenario's ``[camera]`` table, with keyword overrides (None = keep)."""
        cam = scenario.camera
        base = dict(detector=cam.detector, camera_rate_hz=cam.rate_hz, between_frames=cam.between_frames)
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**base)


@dataclass
class PerceptionLog:
    """Per camera frame: which model ran, its confidence and each stage's wall time (ms)."""

    model: list[str] = field(default_factory=list)
    confidence: list[float] = field(default_factory=list)
    n_detections: list[int] = field(default_factory=list)
    gated: list[bool] = field(default_factory=list)
    out_of_view: int = 0
    timings_ms: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in _STAGES + ("total",)})

    def append(self, *, model: str, confidence: float, n_detections: int, gated: bool, timings: dict[str, float]):
        self.model.append(model)
        self.confidence.append(float(confidence))
        self.n_detections.append(int(n_detections))
        self.gated.append(bool(gated))
        for s in self.timings_ms:
            self.timings_ms[s].append(float(timings.get(s, 0.0)))

    def __len__(self) -> int:
        return len(self.model)

    def model_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for m in self.model:
            if m != "none":
                out[m] = out.get(m, 0) + 1
        return out

    def mean_ms(self, *, seen_only: bool = False) -> dict[str, float]:
        """Mean ms per frame of each stage (``seen_only``: over the frames that were rendered and
        run through perception, leaving out the frames with the robot out of view)."""
        keep = np.array([m != "none" for m in self.model], dtype=bool) if seen_only else None
        out = {}
        for s, v in self.timings_ms.items():
            a = np.asarray(v, dtype=float)
            if keep is not None and keep.size == a.size:
                a = a[keep]
            out[s] = float(a.mean()) if a.size else 0.0
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"model": np.asarray(self.model, dtype="U8"), "confidence": np.asarray(self.confidence),
               "n_detections": np.asarray(self.n_detections, dtype=np.int64), "gated": np.asarray(self.gated)}
        for s, v in self.timings_ms.items():
            out[f"ms_{s}"] = np.asarray(v)
        return out


class _GatedMeasurement(CallbackMeasurement):
    """A :class:`CallbackMeasurement` that keeps its own dead-reckoned prediction of the estimate
    (from the previous accepted estimate and the commanded displacement) to gate outliers."""

    def __init__(self, fn, *, rate_hz, between_frames, gate_px, gate_reset_frames, log: PerceptionLog,
                 inner: Measurement | None = None):
        super().__init__(fn, rate_hz=rate_hz, between_frames=between_frames)
        self.inner = inner  # a measurement whose estimate() is fn; reset (re-seeded) with this one
        self.gate_px = gate_px
        self.gate_reset_frames = int(gate_reset_frames)
        self.perception = log
        self._rejected_in_row = 0
        self._last_accepted: np.ndarray | None = None
        self.n_gated = 0

    def reset(self) -> None:
        super().reset()
        if self.inner is not None:
            self.inner.reset()
        self._rejected_in_row = 0
        self._last_accepted = None
        self.n_gated = 0

    def estimate(self, true_px, t, frame_index):
        est = super().estimate(true_px, t, frame_index)
        prior = getattr(self, "prior_px", None)
        if est is None or self.gate_px is None or prior is None:
            return est
        if float(np.hypot(*(np.asarray(est) - prior))) > self.gate_px and \
                self._rejected_in_row < self.gate_reset_frames:
            self._rejected_in_row += 1
            self.n_gated += 1
            if len(self.perception) and len(self.perception) == self.log.n_frames + 1:
                self.perception.gated[-1] = True
            return None
        self._rejected_in_row = 0
        return est

    def describe(self) -> dict:
        d = super().describe() if self.inner is None else self.inner.describe()
        d.update(gate_px=self.gate_px, gate_reset_frames=self.gate_reset_frames, gated_frames=self.n_gated)
        return d


def make_measurement(scenario: Scenario, options: LoopOptions) -> tuple[Measurement | None, PerceptionLog, Any]:
    m, log, cam = _make_measurement(scenario, options)
    for meas in (m, getattr(m, "inner", None)):
        if meas is not None:
            meas.odometry_scale = float(options.odometry_scale)
            meas.odometry_heading_error_deg = float(options.odometry_heading_error_deg)
    return m, log, cam


def _make_measurement(scenario: Scenario, options: LoopOptions) -> tuple[Measurement | None, PerceptionLog, Any]:
    """The controller's measurement input for ``options``: ``(measurement, log, camera)``.

    "exact" gives ``measurement=None`` (true position, continuously); "noisy" a
    :class:`~sourceseek.control.NoisyMeasurement` at the camera rate; the perception
    pipelines a camera-in-the-loop measurement that renders and detects at each frame.
    """
    log = PerceptionLog()
    seed = scenario.sim.seed if options.seed is None else int(options.seed)
    rate = options.camera_rate_hz or None
    if options.detector == "exact":
        return None, log, None
    if options.detector == "noisy":
        noisy = NoisyMeasurement(noise_px=options.noise_px, dropout_prob=options.dropout_prob,
                                 outlier_prob=options.outlier_prob, outlier_px=options.outlier_px, seed=seed,
                                 rate_hz=rate, between_frames=options.between_frames)
        m = _GatedMeasurement(noisy.estimate, rate_hz=rate, between_frames=options.between_frames,
                              gate_px=options.gate_px, gate_reset_frames=options.gate_reset_frames, log=log,
                              inner=noisy)
        return m, log, None

    from ..perception import load_estimator
    from ..world import Camera

    est = load_estimator(options.detector, models_dir=options.models_dir, threads=options.threads,
                         map_size_px=(scenario.map.width, scenario.map.height))
    check_map_fits_models(scenario, est, options.detector)
    world = scenario.world
    if options.background is not None:
        world = replace(world, background=options.background)
    if options.occlusion is not None:
        world = replace(world, occlusion=bool(options.occlusion))
    scen = replace(scenario, world=world)
    cam = Camera.from_scenario(scen, scale=est.render_scale, seed=seed)
    oracle = options.detector == "oracle"

    def frame_fn(true_px: np.ndarray, t: float, frame_index: int):
        if not scen.map.contains(true_px):
            # the robot is out of the camera's view (the dither can carry it over the map edge):
            # no image of it, so no estimate; counted, and the loop dead-reckons on
            log.append(model="none", confidence=0.0, n_detections=0, gated=False, timings={})
            log.out_of_view += 1
            return None
        t0 = time.perf_counter()
        image = cam.render(true_px, frame_index)
        t_render = (time.perf_counter() - t0) * 1e3
        r = est.estimate(image, true_position_px=true_px) if oracle else est.estimate(image)
        timings = dict(r.timings_ms)
        timings["render"] = t_render
        timings["total"] = t_render + float(r.timings_ms.get("total", 0.0))
        log.append(model=r.model, confidence=r.confidence, n_detections=r.n_detections, gated=False,
                   timings=timings)
        return r.position_px

    m = _GatedMeasurement(frame_fn, rate_hz=rate, between_frames=options.between_frames,
                          gate_px=options.gate_px, gate_reset_frames=options.gate_reset_frames, log=log)
    return m, log, cam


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
    """A closed-loop run: the controller's :class:`SimulationResult` plus the perception log."""

    sim: SimulationResult
    options: LoopOptions
    perception: PerceptionLog
    camera: Any = None
    wall_s: float = 0.0

    @property
    def scenario(self) -> Scenario:
        return self.sim.scenario

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """Per-frame arrays: t, true and measured px, had_estimate, plus the perception log's columns."""
        out = self.sim.frames.arrays() if self.sim.frames is not None else {}
        if len(self.perception):
            out.update(self.perception.arrays())
        return out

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
        s["camera_rate_hz"] = self.options.camera_rate_hz
        s["between_frames"] = self.options.between_frames
        s["background"] = (self.options.background or self.scenario.world.background)
        s["occlusion"] = bool(self.scenario.world.occlusion if self.options.occlusion is None
                              else self.options.occlusion)
        s.setdefault("frames", 0)
        s.setdefault("frames_without_estimate", 0)
        s["frames_per_model"] = self.perception.model_counts()
        if self.sim.frames is not None:
            err = self.sim.frames.error_px()
            ok = np.isfinite(err)
            s["perception_rmse_px"] = s.get("measurement_rmse_px")  # the simulator's RMSE of the same frames
            s["perception_p95_error_px"] = float(np.percentile(err[ok], 95)) if ok.any() else None
        else:
            s["perception_rmse_px"] = 0.0 if self.options.detector == "exact" else None
        s["frames_out_of_view"] = int(self.perception.out_of_view)
        s["gated_frames"] = int(getattr(self.sim.measurement, "n_gated", 0))
        means = self.perception.mean_ms(seen_only=True)
        s["mean_ms_per_frame"] = means["total"]
        s["mean_ms_per_stage"] = {k: v for k, v in means.items() if k != "total"}
        s["controller_wall_s"] = max(0.0, self.sim.wall_s - sum(self.perception.timings_ms["total"]) / 1e3)
        s["wall_time_s"] = self.wall_s
        s["loop_frames_per_s"] = (s["frames"] / self.sim.wall_s) if self.sim.wall_s > 0 and s["frames"] else None
        return s


def run_closed_loop(
    scenario: Scenario,
    *,
    options: LoopOptions | None = None,
    baseline: str | None = None,
    start_px=None,
    progress: bool | Callable[[float], None] = False,
    t_final: float | None = None,
) -> ClosedLoopResult:
    """Run the scenario with the controller in the loop with the perception of ``options``."""
    options = options or LoopOptions.from_scenario(scenario)
    t0 = time.perf_counter()
    meas, log, cam = make_measurement(scenario, options)
    sim = simulate(scenario, measurement=meas, baseline=baseline, progress=progress, start_px=start_px,
                   t_final=t_final)
    return ClosedLoopResult(sim=sim, options=options, perception=log, camera=cam, wall_s=time.perf_counter() - t0)
