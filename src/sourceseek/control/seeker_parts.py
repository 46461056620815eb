"""Pieces of the closed-loop systems shared by the single-obstacle controller
(:mod:`sourceseek.control.controller`) and the one-mode-per-obstacle one (:mod:`sourceseek.control.multi`):
state layouts, counters, the built system, the RK4 increment of the dithered flow, dead reckoning's odometry
model and the camera-frame sampler. Controller units (1 unit = 100 px) and seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from ..hybrid import HybridSystem
from ..units import PX_PER_UNIT
from .measurement import Measurement

if TYPE_CHECKING:
    from .controller import ExtremumSeeker, HybridESParams

__all__ = ["STATE_NAMES", "STATE_NAMES_SAMPLED", "state_names", "SeekerStats", "SeekerHDS", "odometry_gain",
           "velocity_fn"]

STATE_NAMES = ("px", "py", "mu1", "mu2", "q")
"""State layout with exact positions: position (units), dither mu, mode q (0 for the baseline)."""
STATE_NAMES_SAMPLED = STATE_NAMES + ("phat_x", "phat_y")
"""State layout with a sampled measurement: plus the held / dead-reckoned estimate p_hat (units)."""


def state_names(n_obstacles: int, sampled: bool) -> tuple[str, ...]:
    """State layout for ``n_obstacles`` modes: (px, py, mu1, mu2, q) for one obstacle, (px, py,
    mu1, mu2, q_0, ..., q_{M-1}) for M > 1, then (phat_x, phat_y) if the measurement is sampled."""
    qs = ("q",) if n_obstacles == 1 else tuple(f"q_{i}" for i in range(n_obstacles))
    return ("px", "py", "mu1", "mu2") + qs + (("phat_x", "phat_y") if sampled else ())



@dataclass
class SeekerStats:
    """Counters filled while a system built by :meth:`ExtremumSeeker.build` runs."""

    v_saturated: int = 0
    """V evaluations that hit ``v_max`` (outside O_q, or a huge barrier/field value)."""


@dataclass
class SeekerHDS:
    """A closed-loop system ready for :func:`sourceseek.hybrid.solve` (or ``solve_batch``)."""

    system: HybridSystem
    stats: SeekerStats
    seeker: "ExtremumSeeker"
    measurement: Measurement | None
    state_names: tuple[str, ...]
    batched: bool = False

    @property
    def sampled(self) -> bool:
        return self.state_names[-1] == "phat_y"

    @property
    def n_modes(self) -> int:
        """Number of logic modes in the state (one per obstacle)."""
        return len(self.seeker.coverings)

    def initial_state(self, p, *, mu_angle=0.0, q: int | None = None) -> np.ndarray:
        """x0 for a start ``p`` (units; (2,) or (N, 2) for batched systems). mu starts at
        (cos, sin)(mu_angle) (one angle, or one per start, radians); q from membership of
        the start (see ``initial_mode``). The first dither circle, radius a, is centred at
        p - a mu0."""
        P = np.atleast_2d(np.asarray(p, dtype=float))
        angles = np.broadcast_to(np.asarray(mu_angle, dtype=float), (P.shape[0],))
        if not np.all(np.isfinite(angles)):  # a NaN dither ends the run at t0 as "non_finite", with the wrong advice
            raise ConfigError("mu_angle", f"must be a finite angle in radians, got {mu_angle!r}",
                              "give the initial dither direction in radians, or leave it out (outward from the map)")
        if q is not None:
            modes = (1, 2) if self.seeker.hybrid else (0,)
            qs = np.atleast_1d(np.asarray(q, dtype=float))
            if qs.size != self.n_modes or not all(v in modes for v in qs):
                raise ConfigError("q", f"expected {self.n_modes} mode(s), each one of {modes}, got {q!r}",
                                  "leave q out (the mode follows from the start) or give "
                                  + ("1 or 2" if self.seeker.hybrid else "0") + " per obstacle")
        rows = []
        for (x, y), ang in zip(P, angles):
            qq = self.seeker.initial_mode(x, y) if q is None else q
            row = [x, y, math.cos(ang), math.sin(ang)] + [float(v) for v in np.atleast_1d(qq)]
            if self.sampled:
                row += [x, y]
            rows.append(row)
        X = np.asarray(rows, dtype=float)
        return X if (self.batched or np.ndim(p) == 2) else X[0]


def _rk4_increments(p: HybridESParams, dt: float, Vs, stats: SeekerStats):
    """``increments(vx, vy, moving, m1, m2, qi, h, v0=None)``: the RK4 increment of p over one
    step of the flow u = a omega R mu - (2k/a) V_qi(p_hat) mu, with mu rotated exactly; V is
    evaluated at (vx, vy) (and at the RK4 stages if ``moving``). ``v0``: V_qi(vx, vy) already
    computed by the sets (saturations counted here). ``qi`` is passed to ``Vs`` as is (an int
    mode, or a tuple of modes with several obstacles)."""
    a, k, omega = p.a, p.k, p.omega
    aw, g = a * omega, 2.0 * k / a
    vmax = p.v_max
    cos, sin = math.cos, math.sin
    rot_dt = (cos(0.5 * omega * dt), sin(0.5 * omega * dt), cos(omega * dt), sin(omega * dt))

    def rot(h):
        if h == dt:
            return rot_dt
        return cos(0.5 * omega * h), sin(0.5 * omega * h), cos(omega * h), sin(omega * h)

    def increments(vx, vy, moving, m1, m2, qi, h, v0=None):
        ch, sh, cf, sf = rot(h)
        n1, n2 = m1 * ch + m2 * sh, m2 * ch - m1 * sh
        f1, f2 = m1 * cf + m2 * sf, m2 * cf - m1 * sf
        hh = 0.5 * h
        if v0 is None:
            v = Vs(qi, vx, vy)
        else:
            v = v0
            if v0 >= vmax:
                stats.v_saturated += 1
        k1x, k1y = aw * m2 - g * v * m1, -aw * m1 - g * v * m2
        if moving:
            v = Vs(qi, vx + hh * k1x, vy + hh * k1y)
        gv = g * v
        k2x, k2y = aw * n2 - gv * n1, -aw * n1 - gv * n2
        if moving:
            v = Vs(qi, vx + hh * k2x, vy + hh * k2y)
            gv = g * v
        k3x, k3y = aw * n2 - gv * n1, -aw * n1 - gv * n2
        if moving:
            v = Vs(qi, vx + h * k3x, vy + h * k3y)
            gv = g * v
        k4x, k4y = aw * f2 - gv * f1, -aw * f1 - gv * f2
        h6 = h / 6.0
        return (h6 * (k1x + 2.0 * (k2x + k3x) + k4x), h6 * (k1y + 2.0 * (k2y + k3y) + k4y), f1, f2)

    return increments


def sqdist_to_cone(dx, dy, S, r):
    """Squared distance (units^2) from offsets (dx, dy) = p - x0 to the complement of O_q, where
    S = +1 for q = 1 and -1 for q = 2 and r is the diamond's L1 radius (units). O_q's two edges are
    the half-planes S dy + r > -dx and S dy + r > dx, so the distance is the L2 norm of the two
    (clipped) edge violations over sqrt 2. ``dy`` is overwritten; the hot-path kernel of the
    batched barriers (single and several obstacles)."""
    dy *= S
    dy += r
    u = dy + dx
    dy -= dx
    np.minimum(u, 0.0, out=u)
    np.minimum(dy, 0.0, out=dy)
    u *= u
    dy *= dy
    u += dy
    u *= 0.5
    return u


def velocity_fn(p: HybridESParams, V, ix: int, iy: int, modes):
    """``velocity(x) -> (ux, uy)``: the robot's velocity at the state ``x`` (units/s), u = a omega R mu
    - (2k/a) V_q(p_hat) mu with p_hat = (x[ix], x[iy]) and the mode ``modes(x)``: the first RK4 stage
    of :func:`_rk4_increments` (p' = u exactly). ``V`` must be an uncounted copy (the frame clock asks,
    the control law's saturation counter must not change)."""
    aw, g = p.a * p.omega, 2.0 * p.k / p.a

    def velocity(x):
        v = V(modes(x), x[ix], x[iy])
        m1, m2 = x[2], x[3]
        return aw * m2 - g * v * m1, -aw * m1 - g * v * m2

    return velocity


def odometry_gain(meas: Measurement) -> tuple[float, float, bool]:
    """Dead reckoning's odometry model: the estimate integrates G u with G = scale * Rot(heading
    error) (the measurement's :class:`~sourceseek.control.LoopConfig`); returns (cos part, sin part,
    exact) where exact means G = I (the default)."""
    gc, gs = meas.loop.odometry_gain()
    return gc, gs, (gc == 1.0 and gs == 0.0)


class _FrameSampler:
    """``pre_flow`` hook: takes camera frames at t0 + k / rate_hz (every step if rate is 0/None)
    and writes the estimate into p_hat (state entries ``ih``, ``ih + 1``: 5, 6 with one obstacle;
    units) once its latency has passed. The measurement decides (gate, latency) from its
    :class:`~sourceseek.control.LoopConfig`; the sampler hands it the estimate the controller holds
    at the frame (the gate's prior) and, when the frame's label is ``meas.label_delay_s`` old (motion
    blur: the mid-exposure position), the robot's velocity from ``velocity(x)`` (units/s, see
    :func:`velocity_fn`), and refers a dead-reckoned estimate to the dead-reckoned estimate of
    t - delay (p_hat - G u delay) on arrival (:mod:`sourceseek.control.measurement`).

    With dead reckoning, "the dead-reckoned displacement since capture" is the odometry's alone: when a latency
    longer than the frame period keeps several frames in flight, the corrections that the earlier ones make to
    p_hat on their arrival (``corr``, their running sum) are not part of a later frame's displacement, else each
    arrival would add its predecessor's innovation again (the estimate diverged, session 13)."""

    def __init__(self, meas: Measurement, *, t0: float, dt: float, ih: int = 5, velocity=None):
        self.ih = int(ih)
        self.meas = meas
        self.t0 = float(t0)
        self.rate = meas.rate_hz
        self.dr = meas.dead_reckoning
        self.delay = float(getattr(meas, "label_delay_s", 0.0))
        self._delay_at = getattr(meas, "label_delay_at", None)  # per frame (a camera-condition schedule)
        if self.delay > 0.0 and velocity is None:
            raise ValueError("a measurement with label_delay_s > 0 needs the system's velocity(x) in the frame sampler")
        self.velocity = velocity
        self.eps = 1e-9 * max(1.0, dt)
        self.k = 0
        self.next_t = self.t0
        self.pending: list[tuple[float, ...]] = []  # (t_use, mx, my, phx, phy, cx, cy)
        self.corr = [0.0, 0.0]  # the sum of the corrections arrivals made to p_hat (units; dead reckoning)

    def __call__(self, x, t, j):
        if t >= self.next_t - self.eps:
            x = self._capture(x, t)
        if self.pending and self.pending[0][0] <= t + self.eps:
            x = list(x)
            a, b = self.ih, self.ih + 1
            while self.pending and self.pending[0][0] <= t + self.eps:
                _, mx, my, phx, phy, cx, cy = self.pending.pop(0)
                if self.dr:  # the measurement plus the dead-reckoned displacement since capture (less the
                    # corrections other frames made since then)
                    nx = mx + (x[a] - phx) - (self.corr[0] - cx)
                    ny = my + (x[b] - phy) - (self.corr[1] - cy)
                    self.corr[0] += nx - x[a]
                    self.corr[1] += ny - x[b]
                    x[a], x[b] = nx, ny
                else:
                    x[a], x[b] = mx, my
        return x

    def _capture(self, x, t):
        k = self.k
        a, b = self.ih, self.ih + 1
        prior = (x[a] * PX_PER_UNIT, x[b] * PX_PER_UNIT)  # the estimate the controller holds now, px
        true_px = np.array((x[0] * PX_PER_UNIT, x[1] * PX_PER_UNIT))
        d = self.delay
        if d > 0.0:  # the label is the mid-exposure position: the measurement needs the robot's velocity
            if self._delay_at is not None:  # this frame's (a camera-condition schedule changes it over time)
                d = float(self._delay_at(t))
            ux, uy = self.velocity(x)
            est, latency = self.meas.frame(true_px, t, k, prior, velocity_px_s=(ux * PX_PER_UNIT, uy * PX_PER_UNIT))
        else:
            est, latency = self.meas.frame(true_px, t, k, prior)
        if self.rate:
            k_next = max(k + 1, int(math.floor((t - self.t0) * self.rate + 1e-9)) + 1)
            self.k = k_next
            self.next_t = self.t0 + k_next / self.rate
        else:
            self.k = k + 1
            self.next_t = t + 0.5 * self.eps + self.eps  # any later grid point
        if est is None:
            return x
        mx, my = float(est[0]) / PX_PER_UNIT, float(est[1]) / PX_PER_UNIT
        phx, phy = x[a], x[b]  # the dead-reckoned estimate of the instant the measurement is of
        if d > 0.0 and self.dr:  # ... d earlier: p_hat(t - d) = p_hat(t) - G u d (constant u over the half exposure)
            dx, dy = self.meas.loop.odometry_displacement(ux, uy, d)
            phx -= dx
            phy -= dy
        if latency > 0.0:
            # keep arrival order: a late frame never overwrites a newer one that arrived first
            t_use = max(t + latency, self.pending[-1][0]) if self.pending else t + latency
            self.pending.append((t_use, mx, my, phx, phy, self.corr[0], self.corr[1]))
            return x
        if self.pending:  # a zero-latency frame supersedes every frame still in flight
            self.pending.clear()
        y = list(x)
        if d > 0.0 and self.dr:
            y[a], y[b] = mx + (x[a] - phx), my + (x[b] - phy)
        else:
            y[a], y[b] = mx, my
        if self.dr:
            self.corr[0] += y[a] - x[a]
            self.corr[1] += y[b] - x[b]
        return y
