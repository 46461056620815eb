"""Position measurements fed to the controller: the seam where perception plugs in.

The hybrid controller evaluates its localisation functions, its control law *and*
its flow/jump sets at the **measured** position p_hat, as in eq. (12) of the paper;
the true position p only moves the robot (p' = u).

Model (the choice made here): a sampled measurement is a **sample-and-hold state
p_hat inside the HDS**. Camera frames are taken at t_k = t0 + k / rate_hz by the
system's ``pre_flow`` hook (see :class:`sourceseek.hybrid.HybridSystem`), i.e. at
the first integration grid point at or after t_k (at most one frame per step;
``rate_hz`` of 0 or None means a frame at every step). A frame is not a jump of the
controller: ``j`` counts mode switches only. Between frames p_hat

* stays constant (``between_frames="zoh"``, zero-order hold), or
* integrates the commanded velocity, p_hat' = u (``"dead_reckoning"``: the
  controller knows u, so p_hat = last frame's measurement + ∫ u dt since that frame).

A frame that yields no estimate (``None``, or NaN) leaves p_hat as it is (held or
dead-reckoned) and is counted in the :class:`FrameLog`. p_hat(t0) is the known
start position; frame 0 is taken at t0.

``latency_s`` > 0 delays each estimate: a frame captured at t_k (true position
p(t_k)) is used at the first grid point at or after t_k + latency_s. With ZOH p_hat
then jumps to the old measurement; with dead reckoning it becomes the measurement
plus the dead-reckoned displacement since t_k (∫ u dt over [t_k, now]), so an exact
but late measurement still gives p_hat = p. The log records capture times.

:class:`ExactMeasurement` is the continuous special case p_hat = p (no held state;
the RK4 stages use the true position).

Measurements work in **pixels** (what a camera and a detector see); the controller
converts with :mod:`sourceseek.units`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from .. import config

__all__ = [
    "Measurement",
    "ExactMeasurement",
    "CallbackMeasurement",
    "SampledMeasurement",
    "NoisyMeasurement",
    "FrameLog",
    "FrameFn",
]

FrameFn = Callable[[np.ndarray, float, int], "np.ndarray | None"]
"""``fn(true_position_px (2,), t_s, frame_index) -> measured position px (2,) or None``."""


@dataclass
class FrameLog:
    """One row per camera frame: time (s), frame index, true and measured position (px;
    NaN when the frame gave no estimate) and whether it gave one."""

    t: list[float] = field(default_factory=list)
    frame_index: list[int] = field(default_factory=list)
    true_px: list[tuple[float, float]] = field(default_factory=list)
    measured_px: list[tuple[float, float]] = field(default_factory=list)
    had_estimate: list[bool] = field(default_factory=list)

    def append(self, t, k, true_px, measured_px):
        ok = measured_px is not None
        self.t.append(float(t))
        self.frame_index.append(int(k))
        self.true_px.append((float(true_px[0]), float(true_px[1])))
        self.measured_px.append((float(measured_px[0]), float(measured_px[1])) if ok else (math.nan, math.nan))
        self.had_estimate.append(ok)

    @property
    def n_frames(self) -> int:
        return len(self.t)

    @property
    def n_missed(self) -> int:
        """Frames that yielded no estimate."""
        return self.n_frames - int(sum(self.had_estimate))

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t": np.asarray(self.t, dtype=float),
            "frame_index": np.asarray(self.frame_index, dtype=np.int64),
            "true_px": np.asarray(self.true_px, dtype=float).reshape(-1, 2),
            "measured_px": np.asarray(self.measured_px, dtype=float).reshape(-1, 2),
            "had_estimate": np.asarray(self.had_estimate, dtype=bool),
        }

    def error_px(self) -> np.ndarray:
        """Euclidean measurement error per frame (px; NaN for frames without estimate)."""
        a = self.arrays()
        return np.hypot(*(a["measured_px"] - a["true_px"]).T)


class Measurement:
    """Base class of position measurements.

    Subclasses implement :meth:`estimate`. ``rate_hz`` (> 0: frames per second; 0 or
    None: a frame every integration step) and ``between_frames`` ("zoh" or
    "dead_reckoning") describe the sampling; ``continuous`` is True only for
    :class:`ExactMeasurement`.
    """

    continuous: bool = False

    def __init__(self, *, rate_hz: float | None = None,
                 between_frames: Literal["zoh", "dead_reckoning"] = "zoh", latency_s: float = 0.0):
        if not (isinstance(latency_s, (int, float)) and math.isfinite(latency_s) and latency_s >= 0):
            raise ValueError(f"latency_s must be >= 0 (seconds from capture to use), got {latency_s!r}")
        self.latency_s = float(latency_s)
        if rate_hz is not None:
            rate_hz = config.check_rate_hz(rate_hz, "rate_hz")
        config.check_choice(between_frames, config.BETWEEN_FRAMES_MODES, "between_frames", what="mode")
        self.rate_hz = rate_hz or None
        self.between_frames = between_frames
        self.log = FrameLog()
        # Dead-reckoning odometry: between frames the estimate integrates scale * Rot(heading error) * u
        # (1.0 and 0 deg = perfect odometry, the default). Set these to study odometry error.
        self.odometry_scale = 1.0
        self.odometry_heading_error_deg = 0.0

    @property
    def dead_reckoning(self) -> bool:
        return self.between_frames == "dead_reckoning"

    def reset(self) -> None:
        """Start a new run: empty the frame log (subclasses may reset their state)."""
        self.log = FrameLog()

    def estimate(self, true_px: np.ndarray, t: float, frame_index: int) -> np.ndarray | None:
        raise NotImplementedError

    def frame(self, true_px: np.ndarray, t: float, frame_index: int) -> np.ndarray | None:
        """Take one frame: call :meth:`estimate`, sanitise (NaN -> None), log it."""
        est = self.estimate(true_px, t, frame_index)
        if est is not None:
            est = np.asarray(est, dtype=float).reshape(-1)
            if est.shape != (2,):
                raise ValueError(f"a measurement must be a position (x, y) in px or None, got shape {est.shape}")
            if not np.all(np.isfinite(est)):
                est = None
        self.log.append(t, frame_index, true_px, est)
        return est

    def describe(self) -> dict:
        d = {"kind": type(self).__name__, "rate_hz": self.rate_hz or 0.0, "between_frames": self.between_frames,
             "latency_s": self.latency_s}
        if self.dead_reckoning and (self.odometry_scale != 1.0 or self.odometry_heading_error_deg != 0.0):
            d.update(odometry_scale=self.odometry_scale, odometry_heading_error_deg=self.odometry_heading_error_deg)
        return d


class ExactMeasurement(Measurement):
    """p_hat = p, continuously (the RK4 stages see the true position); no frames."""

    continuous = True

    def __init__(self):
        super().__init__(rate_hz=None, between_frames="zoh")

    def estimate(self, true_px, t, frame_index):
        return np.asarray(true_px, dtype=float)

    def describe(self) -> dict:
        return {"kind": "ExactMeasurement"}


class CallbackMeasurement(Measurement):
    """Generic camera-in-the-loop measurement: at each frame the solver calls
    ``fn(true_position_px, t, frame_index)``, which returns the measured position in
    px or None (no detection). Put "render the camera image, run the detector" there.
    """

    def __init__(self, fn: FrameFn, *, rate_hz: float | None = config.CAMERA_RATE_HZ,
                 between_frames: Literal["zoh", "dead_reckoning"] = "dead_reckoning", latency_s: float = 0.0):
        if not callable(fn):
            raise TypeError(f"CallbackMeasurement needs a callable fn(true_px, t, frame_index), got {fn!r}")
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s)
        self.fn = fn

    def estimate(self, true_px, t, frame_index):
        return self.fn(np.array(true_px, dtype=float), float(t), int(frame_index))


class SampledMeasurement(Measurement):
    """The exact position, but only at camera frames (``rate_hz``), held or dead-reckoned between."""

    def __init__(self, *, rate_hz: float | None, between_frames: Literal["zoh", "dead_reckoning"] = "zoh",
                 latency_s: float = 0.0):
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s)

    def estimate(self, true_px, t, frame_index):
        return np.array(true_px, dtype=float)


class NoisyMeasurement(Measurement):
    """The exact position corrupted per frame: Gaussian noise (``noise_px`` std per axis),
    dropouts (no estimate, probability ``dropout_prob``) and outliers (probability
    ``outlier_prob``: an offset of ``outlier_px`` in a uniformly random direction).
    Randomness comes from a numpy Generator (``seed`` or ``rng``); ``reset()``
    re-seeds when built from a seed, so runs are reproducible.
    """

    def __init__(self, *, noise_px: float = 0.5, dropout_prob: float = 0.0, outlier_prob: float = 0.0,
                 outlier_px: float = 20.0, seed: int | None = 0, rng: np.random.Generator | None = None,
                 rate_hz: float | None = None, between_frames: Literal["zoh", "dead_reckoning"] = "zoh",
                 latency_s: float = 0.0):
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s)
        for name, v in (("noise_px", noise_px), ("outlier_px", outlier_px)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"NoisyMeasurement.{name} must be >= 0, got {v!r}")
        for name, v in (("dropout_prob", dropout_prob), ("outlier_prob", outlier_prob)):
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"NoisyMeasurement.{name} must be in [0, 1], got {v!r}")
        self.noise_px, self.dropout_prob = float(noise_px), float(dropout_prob)
        self.outlier_prob, self.outlier_px = float(outlier_prob), float(outlier_px)
        self.seed = seed
        self._rng_given = rng
        self.rng = rng if rng is not None else np.random.default_rng(seed)

    def reset(self) -> None:
        super().reset()
        if self._rng_given is None:
            self.rng = np.random.default_rng(self.seed)

    def estimate(self, true_px, t, frame_index):
        rng = self.rng
        if self.dropout_prob and rng.random() < self.dropout_prob:
            return None
        p = np.array(true_px, dtype=float)
        if self.noise_px:
            p = p + rng.normal(0.0, self.noise_px, size=2)
        if self.outlier_prob and rng.random() < self.outlier_prob:
            ang = rng.uniform(0.0, 2 * math.pi)
            p = p + self.outlier_px * np.array([math.cos(ang), math.sin(ang)])
        return p

    def describe(self) -> dict:
        d = super().describe()
        d.update(noise_px=self.noise_px, dropout_prob=self.dropout_prob, outlier_prob=self.outlier_prob,
                 outlier_px=self.outlier_px, seed=self.seed)
        return d
