"""Position measurements fed to the controller: the one seam where perception plugs in.

The hybrid controller evaluates its localisation functions, its control law *and*
its flow/jump sets at the **measured** position p_hat, as in eq. (12) of the paper;
the true position p only moves the robot (p' = u).

Model (the choice made here): a sampled measurement is a **sample-and-hold state
p_hat inside the HDS**. Camera frames are taken at t_k = t0 + k / rate_hz by the
system's ``pre_flow`` hook (see :class:`sourceseek.hybrid.HybridSystem`), i.e. at
the first integration grid point at or after t_k (at most one frame per step;
``rate_hz`` of 0 or None means a frame at every step). A frame is not a jump of the
controller: ``j`` counts mode switches only.

**The loop's safeguards** are the fields of one frozen :class:`LoopConfig`, given to the
measurement's constructor (``loop=``); two presets name the ends of the range
(:data:`LOOP_PRESETS`):

* ``"paper"``: eq. (12) literally: the latest estimate is held between frames
  (zero-order hold), no innovation gate, no dead reckoning, no latency;
* ``"robust"``: the estimate is dead-reckoned between frames (p_hat' = G u with the
  commanded velocity u; G = ``odometry_scale`` * Rot(``odometry_heading_error_deg``),
  G = I is perfect odometry) and an innovation gate rejects an estimate farther than
  ``gate_px`` from the estimate the controller holds at that frame; after
  ``gate_reset_frames`` rejections in a row the next one is accepted whatever its distance.

``latency_ms`` delays each estimate: a frame captured at t_k (true position p(t_k)) reaches
the controller at the first grid point at or after t_k + latency, either a fixed delay (ms) or
``"measured"``: the perception's own measured compute time for that frame (what a
:class:`FrameEstimate` reports; 0 for estimates that report none). With ZOH p_hat then jumps to
the old measurement; with dead reckoning it becomes the measurement plus the dead-reckoned
displacement since t_k, so an exact but late measurement still gives p_hat = p.

**Exposure: the label is the position at mid-exposure** (``label_delay_s``, the camera's
``Camera.label_delay_s`` = half its motion-blur exposure). A frame taken at t_k (the shutter
closes at t_k) shows the robot smeared over [t_k - T, t_k]; its label, what a detector finds and
what its error is measured against, is the mid-exposure position p(t_k - d), d = T / 2. The
frame clock hands the measurement the robot's actual velocity u(t_k) (its commanded velocity:
p' = u), and with constant velocity over the half exposure (as the camera draws the streak) the
label is p(t_k) - u d: that is the position :meth:`Measurement.estimate` is asked about (a camera
renders it with that velocity) and the one the :class:`FrameLog` records as the true position.
The estimate is therefore d old when the frame is taken: the delay enters the latency path
(:class:`sourceseek.control.seeker_parts._FrameSampler`). With ZOH p_hat jumps to the old
measurement (eq. 12 with a delayed sensor); with dead reckoning the estimate is referred to the
dead-reckoned estimate of t_k - d, p_hat(t_k) - G u d, and p_hat becomes the measurement plus the
dead-reckoned displacement since then; ``latency_ms`` adds on top, counted from t_k. With
``label_delay_s = 0`` (no motion blur, the default) nothing of this runs.

A frame that yields no estimate (``None``, or NaN), or whose estimate the gate rejects,
leaves p_hat as it is (held or dead-reckoned) and is counted in the :class:`FrameLog`, which
keeps what the detector said (``measured_px``) for every frame, gated or not.

**One record per frame.** :class:`FrameLog` is the run's only per-frame record: time, frame
index, true and measured position, had_estimate, gated, latency, and what the perception reports
about the frame through its :class:`FrameEstimate` (model, confidence, number of detections, each
stage's ms, whether the robot was in view). The simulator, the camera loop, the figures, the
summaries and ``ClosedLoopResult.to_pandas("frames")`` all read it.
p_hat(t0) is the known start position; frame 0 is taken at t0.

:class:`ExactMeasurement` is the continuous special case p_hat = p (no held state;
the RK4 stages use the true position).

Measurements work in **pixels** (what a camera and a detector see); the controller
converts with :mod:`sourceseek.units`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .. import config
from ..errors import ConfigError
from ..loopconfig import LOOP_PRESETS, LoopConfig, LoopConfigError  # re-exported

__all__ = [
    "LoopConfig",
    "LoopConfigError",
    "LOOP_PRESETS",
    "FrameEstimate",
    "Measurement",
    "ExactMeasurement",
    "CallbackMeasurement",
    "SampledMeasurement",
    "NoisyMeasurement",
    "BoundedErrorMeasurement",
    "ERROR_KINDS",
    "FrameLog",
    "FrameFn",
    "FRAME_STAGES",
    "InnovationGate",
    "sector_distance",
]

FrameFn = Callable[[np.ndarray, float, int], "np.ndarray | FrameEstimate | None"]
"""``fn(true_position_px (2,), t_s, frame_index) -> measured position px (2,), a FrameEstimate, or None``."""



FRAME_STAGES: tuple[str, ...] = ("render", "eca", "pre", "infer", "post", "total")
"""The per-frame stage times (ms) a :class:`FrameLog` keeps: rendering, the ECA, pre-processing,
inference, post-processing and their total (0 for a stage a perception does not report)."""


@dataclass(frozen=True)
class FrameEstimate:
    """What a perception returns for one frame: a position (px) or None, and the time it took (ms),
    which ``latency_ms="measured"`` uses as the frame's latency; optionally what it did, for the
    frame's row of the :class:`FrameLog`: ``model`` (the detector that ran, "none" when nothing ran),
    ``confidence``, ``n_detections``, ``timings_ms`` (per stage, see :data:`FRAME_STAGES`) and
    ``in_view`` (False: the robot was out of the camera's view, so no image of it was taken)."""

    position_px: Any
    compute_ms: float = 0.0
    model: str = ""
    confidence: float = math.nan
    n_detections: int = 0
    timings_ms: Any = None
    in_view: bool = True


@dataclass
class FrameLog:
    """The run's one per-frame record, one row per camera frame: time (s), frame index, true position
    and what the perception said (px; NaN when the frame gave no estimate), whether it gave one,
    whether the gate rejected it, the latency it reached the controller with (s), and what the
    perception reported (:class:`FrameEstimate`): the model that ran ("" when the measurement is no
    perception, "none" when nothing ran), its confidence (NaN when not reported), the number of
    detections, each stage's ms (:data:`FRAME_STAGES`) and whether the robot was in view."""

    t: list[float] = field(default_factory=list)
    frame_index: list[int] = field(default_factory=list)
    true_px: list[tuple[float, float]] = field(default_factory=list)
    measured_px: list[tuple[float, float]] = field(default_factory=list)
    had_estimate: list[bool] = field(default_factory=list)
    gated: list[bool] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    model: list[str] = field(default_factory=list)
    confidence: list[float] = field(default_factory=list)
    n_detections: list[int] = field(default_factory=list)
    in_view: list[bool] = field(default_factory=list)
    timings_ms: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in FRAME_STAGES})
    velocity_px_s: list[tuple[float, float]] = field(default_factory=list)
    """The robot's velocity at the frame (px/s) where the measurement needed it (a motion-blurred
    camera, ``label_delay_s`` > 0), else NaN: with it a frame can be re-rendered as it was taken."""
    second_opinion: list[bool] = field(default_factory=list)
    """RT-DETR also ran on the frame as the loop's second opinion (``LoopConfig.second_opinion``); ``model``
    says whose estimate the row holds, the stage times include both detectors'."""
    in_gate: list[bool] = field(default_factory=list)
    """The row's estimate is a weaker box accepted inside the gate (``LoopConfig.gate_score``): the frame gave no
    estimate above the calibrated threshold, or the gate rejected it (the rejected one is not in the row)."""

    def append(self, t, k, true_px, measured_px, gated: bool = False, latency_s: float = 0.0, *,
               model: str = "", confidence: float = math.nan, n_detections: int = 0,
               timings_ms: dict[str, float] | None = None, in_view: bool = True, velocity_px_s=None,
               second_opinion: bool = False, in_gate: bool = False):
        ok = measured_px is not None
        self.t.append(float(t))
        self.frame_index.append(int(k))
        self.true_px.append((float(true_px[0]), float(true_px[1])))
        self.measured_px.append((float(measured_px[0]), float(measured_px[1])) if ok else (math.nan, math.nan))
        self.had_estimate.append(ok)
        self.gated.append(bool(gated))
        self.latency_s.append(float(latency_s))
        self.model.append(str(model))
        self.confidence.append(float(confidence))
        self.n_detections.append(int(n_detections))
        self.in_view.append(bool(in_view))
        tm = timings_ms or {}
        for s, col in self.timings_ms.items():
            col.append(float(tm.get(s, 0.0)))
        self.velocity_px_s.append((math.nan, math.nan) if velocity_px_s is None else
                                  (float(velocity_px_s[0]), float(velocity_px_s[1])))
        self.second_opinion.append(bool(second_opinion))
        self.in_gate.append(bool(in_gate))

    @property
    def n_frames(self) -> int:
        return len(self.t)

    @property
    def out_of_view(self) -> int:
        """Frames with the robot out of the camera's view (no image of it, so no estimate)."""
        return self.n_frames - int(sum(self.in_view))

    def model_counts(self) -> dict[str, int]:
        """Frames per perception model that ran (frames where none ran, or no perception, left out)."""
        out: dict[str, int] = {}
        for m in self.model:
            if m not in ("", "none"):
                out[m] = out.get(m, 0) + 1
        return out

    def mean_ms(self, *, seen_only: bool = False) -> dict[str, float]:
        """Mean ms per frame of each stage (``seen_only``: over the frames that were rendered and run
        through perception, leaving out those with the robot out of view); 0 without frames."""
        keep = np.array([m != "none" for m in self.model], dtype=bool) if seen_only else None
        out = {}
        for s, v in self.timings_ms.items():
            a = np.asarray(v, dtype=float)
            if keep is not None:
                a = a[keep]
            out[s] = float(a.mean()) if a.size else 0.0
        return out

    @property
    def n_missed(self) -> int:
        """Frames that yielded no estimate."""
        return self.n_frames - int(sum(self.had_estimate))

    @property
    def n_gated(self) -> int:
        """Frames whose estimate the innovation gate rejected."""
        return int(sum(self.gated))

    @property
    def n_accepted(self) -> int:
        """Frames whose estimate reached the controller."""
        return int(sum(h and not g for h, g in zip(self.had_estimate, self.gated)))

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t": np.asarray(self.t, dtype=float),
            "frame_index": np.asarray(self.frame_index, dtype=np.int64),
            "true_px": np.asarray(self.true_px, dtype=float).reshape(-1, 2),
            "measured_px": np.asarray(self.measured_px, dtype=float).reshape(-1, 2),
            "had_estimate": np.asarray(self.had_estimate, dtype=bool),
            "gated": np.asarray(self.gated, dtype=bool),
            "latency_s": np.asarray(self.latency_s, dtype=float),
            "model": np.asarray(self.model, dtype=str),
            "confidence": np.asarray(self.confidence, dtype=float),
            "n_detections": np.asarray(self.n_detections, dtype=np.int64),
            **{f"ms_{s}": np.asarray(v, dtype=float) for s, v in self.timings_ms.items()},
            "in_view": np.asarray(self.in_view, dtype=bool),
            "velocity_px_s": np.asarray(self.velocity_px_s, dtype=float).reshape(-1, 2),
            "second_opinion": np.asarray(self.second_opinion, dtype=bool),
            "in_gate": np.asarray(self.in_gate, dtype=bool),
        }

    def error_px(self, *, accepted_only: bool = False) -> np.ndarray:
        """Euclidean perception error per frame (px; NaN for frames without an estimate, and with
        ``accepted_only`` also for frames the gate rejected)."""
        a = self.arrays()
        e = np.hypot(*(a["measured_px"] - a["true_px"]).T)
        if accepted_only:
            e = np.where(a["gated"], np.nan, e)
        return e

    def error_stats(self) -> dict[str, Any]:
        """RMSE and p95 of the perception error along the path (px), over all frames with an estimate
        (what the perception said) and over the accepted ones (what reached the controller)."""
        out: dict[str, Any] = {}
        for tag, acc in (("", False), ("_accepted", True)):
            e = self.error_px(accepted_only=acc)
            e = e[np.isfinite(e)]
            out[f"rmse{tag}_px"] = float(np.sqrt(np.mean(e ** 2))) if e.size else None
            out[f"p95{tag}_px"] = float(np.percentile(e, 95)) if e.size else None
            out[f"max{tag}_px"] = float(e.max()) if e.size else None
        return out


def sector_distance(d_ref, d_est, scale_bound: float, heading_bound_deg: float) -> float:
    """Distance (px) from the dead-reckoned displacement ``d_ref`` to the set {G d_est : G = s Rot(th),
    1/b <= s <= b, |th| <= h}: how far ``d_ref`` is from any displacement that odometry within the bound
    (scale error ``scale_bound`` = b, heading error ``heading_bound_deg`` = h, < 90 deg) could have made of
    the estimates' displacement ``d_est``. The set is an annular sector around ``d_est``'s direction."""
    rx, ry = float(d_ref[0]), float(d_ref[1])
    ex, ey = float(d_est[0]), float(d_est[1])
    r, e = math.hypot(rx, ry), math.hypot(ex, ey)
    lo, hi = e / scale_bound, e * scale_bound
    if e == 0.0:
        return r
    phi = abs(math.atan2(ex * ry - ey * rx, ex * rx + ey * ry))  # angle between them, [0, pi]
    h = math.radians(heading_bound_deg)
    if phi <= h:  # inside the wedge: only the radius can be off
        return max(0.0, lo - r, r - hi)
    # outside the wedge: the nearest point is on its nearer edge ray, between radii lo and hi
    along = r * math.cos(phi - h)
    t = min(max(along, lo), hi)
    return math.sqrt(max(0.0, r * r + t * t - 2.0 * r * t * math.cos(phi - h)))


REJECTED_KEPT_PER_RESET = 4
"""The motion reset compares a new estimate with the last ``REJECTED_KEPT_PER_RESET * gate_reset_frames`` rejected
ones of the row (20 by default): enough that the robot's own boxes, rarer than a decoy's on ocean2 under harsh,
stay in reach; not so many that pairs seconds apart dominate."""


class InnovationGate:
    """The innovation gate of one run (:class:`LoopConfig` ``gate_px``, ``gate_reset_frames``, ``gate_reset``):
    an estimate farther than ``gate_px`` from the estimate the controller holds (the prior) is rejected; after
    ``gate_reset_frames`` rejections in a row

    * ``gate_reset = "any"``: the next estimate is accepted whatever its distance (and the count starts again);
    * ``gate_reset = "motion"``: the next estimate is accepted only as a **re-acquisition** consistent with the
      robot's own motion: for some earlier rejected estimate of the row (the last
      :data:`REJECTED_KEPT_PER_RESET` x ``gate_reset_frames`` are kept) the dead-reckoned displacement between
      the two frames, d_ref, must be informative (|d_ref| >= (1 + b) tol) and lie within ``tol`` of
      {G d_est : G = s Rot(th), 1/b <= s <= b, |th| <= h} (:func:`sector_distance`), d_est being the
      displacement between the two estimates; else it is rejected too and kept for the next test.
      (b, h, tol: ``gate_reset_scale_bound``, ``gate_reset_heading_bound_deg``, ``gate_reset_tol_px``.)

    Why this separates a decoy: for the robot's own boxes d_est = d_p + n (its true displacement plus the two
    estimates' errors n) and dead reckoning integrates d_ref = G d_p = G d_est - G n, so d_ref is within
    |G n| <= b |n| of the sector whenever the odometry's G is inside the bound (b, h): accepted when
    tol >= b |n|. The default tol = 2 px is b = 1.5 times two estimates' error of 0.66 px (the p99 of the
    detectors' non-gross error under harsh in session 7's runs, 4,775 estimates; max 1.12). A stationary decoy
    (a wave pattern boxed again and again) has d_est = its jitter j, ~0.2 px on ocean2, so the sector shrinks
    to within b |j| of 0, while the dither (5 px at 80 rad/s) moves the robot 7.2 px between two 50 Hz frames:
    d_ref is farther than tol from it once |d_ref| > tol + b |j|, which the informative threshold (1 + b) tol
    (5 px by default) guarantees for a jitter up to tol.
    The reference of each estimate is the dead-reckoned estimate of its own label's instant (``ref_px``:
    the prior, less G u d under motion blur), so that d_ref compares like with like. Rejections count
    only estimates (a frame without one does not break the row), and between rejections no estimate reached
    the controller, so the prior moved by dead reckoning alone: d_ref is the commanded displacement through G.
    Needs dead reckoning (under ZOH the prior does not move between frames).
    """

    def __init__(self, loop: LoopConfig):
        self.loop = loop
        self.rejected_in_row = 0
        self.rejected: list[tuple[np.ndarray, np.ndarray]] = []  # (estimate, its reference) of the row, px
        self.refused = 0  # motion resets refused: estimates rejected after gate_reset_frames in a row
        self.reacquired = 0  # motion resets granted

    def reset(self) -> None:
        self.rejected_in_row = 0
        self.rejected = []
        self.refused = self.reacquired = 0

    def outside(self, est, prior_px) -> bool:
        """Whether ``est`` lies outside the gate around ``prior_px`` (False without a gate, prior or estimate)."""
        gate = self.loop.gate_px
        if est is None or gate is None or prior_px is None:
            return False
        return math.hypot(est[0] - prior_px[0], est[1] - prior_px[1]) > gate

    def consistent(self, est, ref) -> bool:
        """Whether ``est`` (with reference ``ref``) moved like the robot from one of the kept rejected estimates."""
        c = self.loop
        tol, b, h = c.gate_reset_tol_px, c.gate_reset_scale_bound, c.gate_reset_heading_bound_deg
        for z, r in reversed(self.rejected):
            d_ref = ref - r
            if math.hypot(d_ref[0], d_ref[1]) < (1.0 + b) * tol:
                continue  # the robot barely moved between the two frames: no evidence either way
            if sector_distance(d_ref, est - z, b, h) <= tol:
                return True
        return False

    def decide(self, est, prior_px, ref_px=None) -> bool:
        """Gate ``est`` against ``prior_px``; True when it is rejected. ``ref_px``: the dead-reckoned estimate of
        the estimate's own instant (default ``prior_px``), used by the motion reset."""
        if est is None or self.loop.gate_px is None or prior_px is None:
            return False
        if not self.outside(est, prior_px):
            self.rejected_in_row = 0
            self.rejected = []
            return False
        ref = np.asarray(prior_px if ref_px is None else ref_px, dtype=float)
        est = np.asarray(est, dtype=float)
        if self.rejected_in_row >= self.loop.gate_reset_frames:
            if self.loop.gate_reset == "any" or self.consistent(est, ref):
                if self.loop.gate_reset == "motion":
                    self.reacquired += 1
                self.rejected_in_row = 0
                self.rejected = []
                return False
            self.refused += 1
        self.rejected_in_row += 1
        if self.loop.gate_reset == "motion":
            self.rejected.append((est, ref))
            del self.rejected[:-REJECTED_KEPT_PER_RESET * self.loop.gate_reset_frames]
        return True


class InGateTrack:
    """The in-gate score's motion check (:class:`LoopConfig` ``gate_score`` with ``gate_score_motion``): a weaker box
    inside the gate is accepted only when it moved like the robot from a box of an earlier frame.

    Why: inside the gate a false box is rare *while the controller's estimate is near the robot*. Once dead reckoning
    has drifted, the gate sits over background, and a weak box of that background accepted there pulls the estimate
    onto the background, where the next ones are found: the estimate walks on false boxes (measured under ``harsh``
    on cracked land, session 9). Such boxes belong to the scene, so they stay put while the robot's own boxes move
    with the commanded motion, which the dither makes large (7.2 px between two 50 Hz frames). The test is the
    motion reset's (:func:`sector_distance`, the ``gate_reset_tol_px`` / ``gate_reset_scale_bound`` /
    ``gate_reset_heading_bound_deg`` bound): for some kept box z_j of an earlier frame, the odometry displacement
    since then, d_ref = O_k - O_j, must be informative (|d_ref| >= (1 + b) tol) and within tol of the sector
    {G (c - z_j)} of the odometry bound.

    O_k is dead reckoning's own displacement, kept apart from the estimate's corrections: each frame adds the
    difference between its reference (the dead-reckoned estimate of the frame's label instant) and the previous
    frame's anchor (the estimate accepted there, else its reference). The boxes kept are those the frames gave
    inside or outside the gate, accepted or not (the last ``REJECTED_KEPT_PER_RESET * gate_reset_frames``).
    """

    def __init__(self, loop: LoopConfig):
        self.loop = loop
        self.odo = np.zeros(2)
        self.anchor: np.ndarray | None = None
        self.boxes: list[tuple[np.ndarray, np.ndarray]] = []
        self.refused = 0  # weak boxes inside the gate refused by the motion check

    def reference(self, ref_px) -> None:
        """Start a frame whose label-instant reference is ``ref_px``: advance the odometry displacement."""
        ref = np.asarray(ref_px, dtype=float)
        if self.anchor is not None:
            self.odo = self.odo + (ref - self.anchor)
        self.anchor = ref

    def accepted(self, est) -> None:
        """The frame's estimate ``est`` reached the controller: the estimate is re-based on it."""
        self.anchor = np.asarray(est, dtype=float)

    def seen(self, box) -> None:
        self.boxes.append((np.asarray(box, dtype=float), self.odo.copy()))
        del self.boxes[:-REJECTED_KEPT_PER_RESET * self.loop.gate_reset_frames]

    def consistent(self, box) -> bool:
        c = self.loop
        tol, b, h = c.gate_reset_tol_px, c.gate_reset_scale_bound, c.gate_reset_heading_bound_deg
        box = np.asarray(box, dtype=float)
        for z, o in reversed(self.boxes):
            d_ref = self.odo - o
            if math.hypot(d_ref[0], d_ref[1]) < (1.0 + b) * tol:
                continue
            if sector_distance(d_ref, box - z, b, h) <= tol:
                return True
        return False


class Measurement:
    """Base class of position measurements.

    Subclasses implement :meth:`estimate` (a position in px, a :class:`FrameEstimate`, or None).
    ``rate_hz`` (> 0: frames per second; 0 or None: a frame every integration step) is the
    camera; ``loop`` (a :class:`LoopConfig`) holds every safeguard. ``between_frames`` and
    ``latency_s`` are shorthands that override the corresponding ``loop`` fields; without
    ``loop`` the measurement is a plain one (no gate; the class's default between-frames mode).
    ``label_delay_s`` (s, >= 0): how old a frame's label is when the frame is taken, half the
    exposure of a motion-blurred camera (see the module doc); 0 = none.
    ``continuous`` is True only for :class:`ExactMeasurement`.
    """

    continuous: bool = False
    default_between_frames: str = "zoh"

    def __init__(self, *, rate_hz: float | None = None, between_frames: str | None = None,
                 latency_s: float | None = None, loop: LoopConfig | None = None, label_delay_s: float = 0.0):
        if rate_hz is not None:
            rate_hz = config.check_rate_hz(rate_hz, "rate_hz")
        if isinstance(label_delay_s, bool) or not isinstance(label_delay_s, (int, float)) or \
                not (math.isfinite(label_delay_s) and label_delay_s >= 0):
            raise ConfigError("label_delay_s", f"must be a number >= 0 s, got {label_delay_s!r}",
                              "give half the camera's exposure in seconds (Camera.label_delay_s), 0 = none")
        if latency_s is not None and not (isinstance(latency_s, (int, float)) and math.isfinite(latency_s)
                                          and latency_s >= 0):
            raise ConfigError("loop.latency_ms", f"latency_s must be >= 0 s, got {latency_s!r}",
                                  "give the delay from capture to use in seconds (0 = none)")
        if loop is None:
            loop = LoopConfig(preset="custom", between_frames=between_frames or self.default_between_frames,
                              gate_px=None)
        elif not isinstance(loop, LoopConfig):
            raise TypeError(f"loop must be a LoopConfig, got {type(loop).__name__}")
        over = {}
        if between_frames is not None:
            over["between_frames"] = between_frames
        if latency_s is not None:
            over["latency_ms"] = float(latency_s) * 1e3
        self.loop = dataclasses.replace(loop, **over) if over else loop
        self.rate_hz = rate_hz or None
        self.label_delay_s = float(label_delay_s)
        self.log = FrameLog()
        self.gate = InnovationGate(self.loop)
        self.track = InGateTrack(self.loop)
        self.prior_px: np.ndarray | None = None  # the controller's estimate at the current frame (px)
        self.velocity_px_s: np.ndarray | None = None  # the robot's velocity at the current frame (px/s)

    @property
    def between_frames(self) -> str:
        return self.loop.between_frames

    @property
    def dead_reckoning(self) -> bool:
        return self.loop.between_frames == "dead_reckoning"

    @property
    def latency_s(self) -> float | None:
        """The fixed latency (s), or None when each frame's measured perception time is used."""
        return self.loop.fixed_latency_s()

    @property
    def n_gated(self) -> int:
        return self.log.n_gated

    def label_delay_at(self, t: float) -> float:
        """The label delay (s) of the frame taken at ``t``: :attr:`label_delay_s`, the upper bound, unless the
        camera's exposure changes over time (a camera-condition schedule: ``label_delay_fn``)."""
        return self.label_delay_s

    @property
    def _rejected_in_row(self) -> int:  # the gate's count (read and restored by the lockstep sweep driver)
        return self.gate.rejected_in_row

    @_rejected_in_row.setter
    def _rejected_in_row(self, n: int) -> None:
        self.gate.rejected_in_row = int(n)

    def reset(self) -> None:
        """Start a new run: empty the frame log, the gate's state and the in-gate score's motion track (subclasses
        may reset theirs)."""
        self.log = FrameLog()
        self.gate = InnovationGate(self.loop)
        self.track = InGateTrack(self.loop)

    def estimate(self, true_px: np.ndarray, t: float, frame_index: int):
        raise NotImplementedError

    def second_opinion(self, true_px: np.ndarray, t: float, frame_index: int):
        """RT-DETR's :class:`FrameEstimate` of the frame :meth:`estimate` just estimated (``LoopConfig.second_opinion``),
        or None where there is none to ask (the default: a measurement without a second detector)."""
        return None

    def in_gate(self, prior_px: np.ndarray, radius_px: float, min_score: float):
        """A weaker box of the frame :meth:`estimate` just estimated (``LoopConfig.gate_score``): its position (px) or
        :class:`FrameEstimate`, scoring at least ``min_score`` and within ``radius_px`` of ``prior_px``; or None
        (the default: a measurement without detector boxes)."""
        return None

    def frame(self, true_px: np.ndarray, t: float, frame_index: int,
              prior_px: np.ndarray | None = None, velocity_px_s=None) -> tuple[np.ndarray | None, float]:
        """Take one frame: call :meth:`estimate`, sanitise (NaN -> None), apply the gate against
        ``prior_px`` (the estimate the controller holds now, px; also kept as :attr:`prior_px` while
        :meth:`estimate` runs, e.g. for a region of interest), log it. Returns the estimate the
        controller may use (None: none, or rejected) and its latency from capture to use (s).

        ``true_px`` is the robot's position when the frame is taken (t). With ``label_delay_s`` > 0,
        ``velocity_px_s`` (the robot's velocity at t, px/s; kept as :attr:`velocity_px_s` while
        :meth:`estimate` runs, for a camera's motion blur) is required, and :meth:`estimate` is asked
        about, and the log records, the mid-exposure position ``true_px - velocity_px_s * label_delay_s``."""
        self.prior_px = None if prior_px is None else np.asarray(prior_px, dtype=float)
        self.velocity_px_s = None if velocity_px_s is None else np.asarray(velocity_px_s, dtype=float).reshape(2)
        if self.label_delay_s > 0.0:
            if self.velocity_px_s is None:
                raise ValueError("a measurement with label_delay_s > 0 needs velocity_px_s, the robot's velocity at "
                                 "the frame (px/s), to place the mid-exposure label")
            d = self.label_delay_at(t)
            if d > 0.0:
                true_px = np.asarray(true_px, dtype=float) - self.velocity_px_s * d
        raw = self.estimate(true_px, t, frame_index)
        compute_ms, info, est = self._unpack(raw)
        asked = False
        mode = self.loop.second_opinion
        if mode != "off" and self.loop.gate_px is not None and prior_px is not None and (
                self.gate.outside(est, prior_px) or (est is None and mode == "gate_or_miss")):
            second = self.second_opinion(true_px, t, frame_index)
            if second is not None:  # RT-DETR looked at the same frame: its estimate is gated instead
                asked = True
                ms2, info2, est2 = self._unpack(second)
                compute_ms += ms2
                tm = self._same_frame_timings(info, info2)
                if est2 is not None:  # where RT-DETR sees nothing, the doubted estimate goes through the gate
                    est, info = est2, {**info2, "in_view": info.get("in_view", True)}
                info["timings_ms"] = tm
        ref = None
        scored = self.loop.gate_score is not None and self.loop.gate_px is not None and prior_px is not None
        if prior_px is not None and ((est is not None and self.loop.gate_reset == "motion")
                                     or (scored and self.loop.gate_score_motion)):
            ref = np.asarray(prior_px, dtype=float)
            d = self.label_delay_at(t) if self.label_delay_s > 0.0 else 0.0
            if d > 0.0 and self.dead_reckoning:  # the dead-reckoned estimate of the label's instant: p_hat - G u d
                ref = ref - np.array(self.loop.odometry_displacement(*self.velocity_px_s, d))
        gated = self.gate.decide(est, prior_px, ref)
        weak = False
        check = scored and self.loop.gate_score_motion
        if check:
            self.track.reference(ref)
        if scored and (est is None or gated) and info.get("in_view", True):
            # a weaker box inside the gate (LoopConfig.gate_score); the gate's own count of rejections in a row is
            # left as decide() set it, so its reset (any / motion) behaves as without the option
            cand = self.in_gate(self.prior_px, self.loop.gate_px, self.loop.gate_score)
            if cand is not None:
                ms3, info3, est3 = self._unpack(cand)
                if est3 is not None and not self.gate.outside(est3, prior_px):
                    compute_ms += ms3
                    info["timings_ms"] = self._same_frame_timings(info, info3)
                    if not check or self.track.consistent(est3):
                        info = {**info, **{k: info3[k] for k in ("model", "confidence", "n_detections")
                                           if k in info3}}
                        est, gated, weak = est3, False, True
                    else:
                        self.track.refused += 1
                        self.track.seen(est3)
        if check:
            if est is not None:
                self.track.seen(est)
                if not gated:
                    self.track.accepted(est)
        fixed = self.loop.fixed_latency_s()
        latency = compute_ms / 1e3 if fixed is None else fixed
        self.log.append(t, frame_index, true_px, est, gated, latency, velocity_px_s=self.velocity_px_s,
                        second_opinion=asked, in_gate=weak, **info)
        return (None if gated else est), latency

    @staticmethod
    def _same_frame_timings(info: dict[str, Any], more: dict[str, Any]) -> dict[str, float]:
        """``info``'s stage times plus those of a second look at the same frame (``more``), its render left out
        (one frame, one render)."""
        tm = dict(info.get("timings_ms") or {})
        for k, v in (more.get("timings_ms") or {}).items():
            if k != "render":
                tm[k] = tm.get(k, 0.0) + float(v)
        return tm

    @staticmethod
    def _unpack(raw) -> tuple[float, dict[str, Any], np.ndarray | None]:
        """What :meth:`estimate` returned -> (compute ms, the log's perception fields, the position or None)."""
        compute_ms = 0.0
        info: dict[str, Any] = {}
        if isinstance(raw, FrameEstimate):
            info = dict(model=raw.model, confidence=raw.confidence, n_detections=raw.n_detections,
                        timings_ms=raw.timings_ms, in_view=raw.in_view)
            raw, compute_ms = raw.position_px, float(raw.compute_ms)
        est = raw
        if est is not None:
            est = np.asarray(est, dtype=float).reshape(-1)
            if est.shape != (2,):
                raise ValueError(f"a measurement must be a position (x, y) in px or None, got shape {est.shape}")
            if not np.all(np.isfinite(est)):
                est = None
        return compute_ms, info, est

    def describe(self) -> dict:
        d = {"kind": type(self).__name__, "rate_hz": self.rate_hz or 0.0, "loop": self.loop.describe(),
             "gated_frames": self.n_gated}
        if self.loop.second_opinion != "off":  # only with the option on (other runs' summaries are unchanged)
            so = np.asarray(self.log.second_opinion, dtype=bool)
            used = so & (np.asarray(self.log.model, dtype=str) == "rtdetr")
            d.update(second_opinion_frames=int(so.sum()), second_opinion_used=int(used.sum()))
        if self.loop.gate_reset == "motion":
            d.update(gate_resets_refused=self.gate.refused, gate_reacquisitions=self.gate.reacquired)
        if self.loop.gate_score is not None:  # only with the option on (other runs' summaries are unchanged)
            d["in_gate_frames"] = int(np.sum(np.asarray(self.log.in_gate, dtype=bool)))
            if self.loop.gate_score_motion:
                d["in_gate_refused_by_motion"] = int(self.track.refused)
        if self.label_delay_s > 0.0:  # only with motion blur (clean runs' summaries are unchanged)
            d["label_delay_ms"] = self.label_delay_s * 1e3
        # flat copies of the loop settings (older readers of summary.json)
        d.update(between_frames=self.loop.between_frames, latency_ms=self.loop.latency_ms,
                 gate_px=self.loop.to_dict()["gate_px"], odometry_scale=self.loop.odometry_scale,
                 odometry_heading_error_deg=self.loop.odometry_heading_error_deg)
        return d


class ExactMeasurement(Measurement):
    """p_hat = p, continuously (the RK4 stages see the true position); no frames."""

    continuous = True

    def __init__(self):
        super().__init__(rate_hz=None, loop=LoopConfig(preset="custom", between_frames="zoh", gate_px=None))

    def estimate(self, true_px, t, frame_index):
        return np.asarray(true_px, dtype=float)

    def describe(self) -> dict:
        return {"kind": "ExactMeasurement"}


class CallbackMeasurement(Measurement):
    """Generic camera-in-the-loop measurement: at each frame the solver calls
    ``fn(true_position_px, t, frame_index)``, which returns the measured position in
    px, a :class:`FrameEstimate` (position and compute time) or None (no detection).
    Put "render the camera image, run the detector" there. With ``label_delay_s`` > 0 the position
    passed is the mid-exposure label and :attr:`velocity_px_s` the robot's velocity (render the
    frame with it: ``camera.render(p, k, velocity_px_s=m.velocity_px_s)``). ``reset`` (called at the start of
    each run) also calls ``on_reset`` if given (e.g. to re-seed a noise generator).
    ``label_delay_fn(t)``: the label delay (s) of the frame taken at t, for a camera whose exposure changes
    over time (:class:`~sourceseek.world.camera_schedule.ScheduledCamera`); ``label_delay_s`` is then its
    largest value (> 0 makes the loop hand over the robot's velocity at every frame).
    ``second_opinion_fn(true_px, t, frame_index)``: asked right after ``fn`` about the same frame when the
    loop's ``second_opinion`` calls for it; returns RT-DETR's estimate of that frame (as ``fn`` returns) or
    None when there is no second detector to ask (e.g. RT-DETR already ran on the frame).
    ``in_gate_fn(prior_px, radius_px, min_score)``: asked about the same frame when it gave the controller no
    estimate and the loop's ``gate_score`` is set; returns a weaker box's position or :class:`FrameEstimate` within
    ``radius_px`` of ``prior_px`` scoring at least ``min_score``, or None.
    """

    default_between_frames = "dead_reckoning"

    def __init__(self, fn: FrameFn, *, rate_hz: float | None = config.CAMERA_RATE_HZ, between_frames: str | None = None,
                 latency_s: float | None = None, loop: LoopConfig | None = None,
                 on_reset: Callable[[], None] | None = None, describe_extra: dict | None = None,
                 label_delay_s: float = 0.0, label_delay_fn: Callable[[float], float] | None = None,
                 second_opinion_fn: FrameFn | None = None,
                 in_gate_fn: Callable[[np.ndarray, float, float], Any] | None = None):
        if not callable(fn):
            raise TypeError(f"CallbackMeasurement needs a callable fn(true_px, t, frame_index), got {fn!r}")
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s, loop=loop,
                         label_delay_s=label_delay_s)
        self.label_delay_fn = label_delay_fn
        self.fn = fn
        self.second_opinion_fn = second_opinion_fn
        self.in_gate_fn = in_gate_fn
        self.on_reset = on_reset
        self.describe_extra = dict(describe_extra or {})

    def reset(self) -> None:
        super().reset()
        if self.on_reset is not None:
            self.on_reset()

    def describe(self) -> dict:
        d = super().describe()
        d.update(self.describe_extra)
        return d

    def label_delay_at(self, t: float) -> float:
        if self.label_delay_fn is None:
            return self.label_delay_s
        return min(self.label_delay_s, float(self.label_delay_fn(float(t))))

    def estimate(self, true_px, t, frame_index):
        return self.fn(np.array(true_px, dtype=float), float(t), int(frame_index))

    def second_opinion(self, true_px, t, frame_index):
        if self.second_opinion_fn is None:
            return None
        return self.second_opinion_fn(np.array(true_px, dtype=float), float(t), int(frame_index))

    def in_gate(self, prior_px, radius_px, min_score):
        if self.in_gate_fn is None:
            return None
        return self.in_gate_fn(np.array(prior_px, dtype=float), float(radius_px), float(min_score))


class SampledMeasurement(Measurement):
    """The exact position, but only at camera frames (``rate_hz``), held or dead-reckoned between."""

    def __init__(self, *, rate_hz: float | None, between_frames: str | None = None, latency_s: float | None = None,
                 loop: LoopConfig | None = None, label_delay_s: float = 0.0):
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s, loop=loop,
                         label_delay_s=label_delay_s)

    def estimate(self, true_px, t, frame_index):
        return np.array(true_px, dtype=float)


class OdometryOnlyMeasurement(Measurement):
    """No camera: frames are taken at ``rate_hz`` (and counted) but none yields an estimate, so the
    controller runs on the known start p_hat(t0) and, between and across frames, on what the loop's
    between-frames mode makes of it: dead reckoning (the default) integrates the commanded velocity
    through the loop's odometry gain G, zero-order hold keeps p_hat at the start.

    The baseline that says whether perception carries a run: with perfect odometry (G = I) it reaches
    the source as the exact position does, whatever the camera; with an odometry error it ends where
    the error puts it. A perception source that beats it under the same odometry is doing work.
    """

    default_between_frames = "dead_reckoning"

    def estimate(self, true_px, t, frame_index):
        return None

    def describe(self) -> dict:
        d = super().describe()
        d["kind"] = "OdometryOnlyMeasurement"
        return d


class NoisyMeasurement(Measurement):
    """The exact position corrupted per frame: Gaussian noise (``noise_px`` std per axis),
    dropouts (no estimate, probability ``dropout_prob``) and outliers (probability
    ``outlier_prob``: an offset of ``outlier_px`` in a uniformly random direction).
    Randomness comes from a numpy Generator (``seed`` or ``rng``); ``reset()``
    re-seeds when built from a seed, so runs are reproducible.
    """

    def __init__(self, *, noise_px: float = 0.5, dropout_prob: float = 0.0, outlier_prob: float = 0.0,
                 outlier_px: float = 20.0, seed: int | None = 0, rng: np.random.Generator | None = None,
                 rate_hz: float | None = None, between_frames: str | None = None, latency_s: float | None = None,
                 loop: LoopConfig | None = None):
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s, loop=loop)
        check_noisy_options(noise_px=noise_px, dropout_prob=dropout_prob, outlier_prob=outlier_prob,
                            outlier_px=outlier_px)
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


def check_noisy_options(*, prefix: str = "", **values) -> None:
    """The noisy oracle's options (:class:`NoisyMeasurement`): ``noise_px`` and ``outlier_px`` finite and >= 0 px,
    ``dropout_prob`` and ``outlier_prob`` in [0, 1]; a :class:`~sourceseek.errors.ConfigError` naming
    ``prefix + name`` otherwise (also a ValueError)."""
    for name, v in values.items():
        v = config.check_nonneg(prefix + name, v)
        if name.endswith("_prob") and v > 1.0:
            raise ConfigError(prefix + name, f"must be a probability in [0, 1], got {v:g}", "use e.g. 0.1")


ERROR_KINDS = ("random", "toward_obstacle", "away_from_source")


class BoundedErrorMeasurement(Measurement):
    """The exact position plus a perception error e of size exactly ``eps_px`` (Theorem 1's
    |e| <= eps at its bound), per frame:

    * ``"random"``: a uniformly random direction, independent per frame (seeded);
    * ``"toward_obstacle"``: e points from the obstacle centre to the robot, so the perceived position
      is eps farther from the obstacle than the robot: the barrier and the switching act late and
      the controller steers the robot toward the obstacle (adversarial for safety);
    * ``"away_from_source"``: e points from the robot to the source centre, so the perceived position
      is eps closer to the source than the robot: the seeker settles up to eps short of it
      (adversarial for convergence).

    Centres in px. ``rate_hz``/``loop`` as for every measurement.
    """

    def __init__(self, *, eps_px: float, kind: str = "random", obstacle_center_px=(50.0, 30.0),
                 source_center_px=(90.0, 30.0), seed: int | None = 0, rate_hz: float | None = None,
                 between_frames: str | None = None, latency_s: float | None = None, loop: LoopConfig | None = None):
        super().__init__(rate_hz=rate_hz, between_frames=between_frames, latency_s=latency_s, loop=loop)
        if not (isinstance(eps_px, (int, float)) and math.isfinite(eps_px) and eps_px >= 0):
            raise LoopConfigError("eps_px", f"must be >= 0 px, got {eps_px!r}", "give an error size in px")
        if kind not in ERROR_KINDS:
            raise LoopConfigError("kind", f"unknown error kind {kind!r}", f"use one of {', '.join(ERROR_KINDS)}")
        self.eps_px, self.kind, self.seed = float(eps_px), kind, seed
        self.obstacle = np.asarray(obstacle_center_px, dtype=float)
        self.source = np.asarray(source_center_px, dtype=float)
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        super().reset()
        self.rng = np.random.default_rng(self.seed)

    def estimate(self, true_px, t, frame_index):
        p = np.array(true_px, dtype=float)
        if self.kind == "random":
            ang = self.rng.uniform(0.0, 2 * math.pi)
            d = np.array([math.cos(ang), math.sin(ang)])
        else:
            d = (p - self.obstacle) if self.kind == "toward_obstacle" else (self.source - p)
            n = math.hypot(d[0], d[1])
            d = d / n if n > 0 else np.zeros(2)
        return p + self.eps_px * d

    def describe(self) -> dict:
        d = super().describe()
        d.update(eps_px=self.eps_px, error_kind=self.kind, seed=self.seed)
        return d
