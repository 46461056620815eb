"""The obstacle-avoiding hybrid extremum seeker (and its smooth baseline) as an HDS.

Everything here is in **controller units** (1 unit = 100 px, :mod:`sourceseek.units`)
and seconds. The plant is a kinematic robot p' = u. The controller state is the logic
mode q in {1, 2} and the dither mu in S^1; the closed loop (8) is

    flow   (q, mu) in C:   p' = u = -F_q(p_hat) mu,   mu' = omega R mu,   q' = 0
    jump   (q, mu) in D:   p+ = p,                    mu+ = mu,           q+ = 3 - q

with R = [[0, 1], [-1, 0]], F_q(p) = -a omega R + (2k/a) V_q(p) I, so that
u = a omega R mu - (2k/a) V_q(p_hat) mu, and the hysteresis sets (9)

    C = {V_q(p_hat) <= chi V_{3-q}(p_hat)},   D = {V_q(p_hat) >= (chi - lam) V_{3-q}(p_hat)},

chi - lam > 1. All of u, C and D use the *measured* position p_hat (eq. 12); see
:mod:`sourceseek.control.measurement` for how p_hat is produced.

Localisation functions, kept positive::

    V_q(p) = (J_max - J(p)) + beta * B(s_q(p)) + v_floor   on O_q,   +inf outside,

with J the signal field (only its values are used), J_max its known maximum (0 for
the shipped fields, so J_max - J >= 0), B the barrier of
:mod:`sourceseek.control.barrier`, s_q the squared distance to the complement of O_q
(:class:`Covering`), beta = ``barrier_gain`` and ``v_floor`` > 0 a constant shift:
V_q >= v_floor > 0 everywhere, so the ratio tests stay meaningful near the source
(with V ~ 0 there, C and D would overlap and the mode would chatter). Adding a
constant to both V_q does not change u's averaged drift (-k grad V). ``+inf`` is
never passed to the integrator: V is **saturated** at ``v_max`` and every
saturated evaluation is counted (``SeekerStats.v_saturated``).

mu is kept on S^1 exactly: the flow step rotates it by the exact angle omega*h
(and uses the exact rotated mu at the RK4 stages of p), instead of integrating it.

The smooth baseline (:class:`SmoothSourceSeeker`) is the same extremum seeker with a
single potential V_0 = (J_max - J) + beta B(s_0) + v_floor, s_0 the squared distance
to the covering diamond, and no switching (D empty): the topological obstruction
makes it stall in front of the obstacle (or collide) from starts behind it.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..config import ControllerConfig
from ..hybrid import HybridSystem
from .barrier import barrier
from .fields import QuadraticField, SignalField
from .geometry import Covering
from .measurement import ExactMeasurement, Measurement
from .seeker_parts import (STATE_NAMES, STATE_NAMES_SAMPLED, SeekerHDS, SeekerStats, _FrameSampler,  # noqa: F401
                           _rk4_increments, odometry_gain, sqdist_to_cone, state_names, velocity_fn)

__all__ = [
    "HybridESParams",
    "ControllerConfig",
    "SeekerStats",
    "SeekerHDS",
    "ExtremumSeeker",
    "HybridSourceSeeker",
    "SmoothSourceSeeker",
    "STATE_NAMES",
    "STATE_NAMES_SAMPLED",
    "state_names",
]

HybridESParams = ControllerConfig
"""The controller's parameters: :class:`sourceseek.config.ControllerConfig` itself, the one home of
the gains' defaults and checks (the scenario's ``[controller]`` table is the same class, so a
scenario's gains reach the controller as they are, with no copy). Controller units (1 unit = 100 px),
seconds; ``covering_margin_px`` is used by the scenario to size the coverings the controller is given.
An invalid value raises :class:`sourceseek.errors.ConfigError` naming ``controller.<field>``."""


class ExtremumSeeker:
    """Common machinery of the hybrid seeker and the smooth baseline."""

    hybrid: bool = True

    def __init__(self, params: HybridESParams, covering: "Covering | Sequence[Covering]",
                 field: SignalField | None = None):
        if not isinstance(params, HybridESParams):
            raise TypeError(f"params must be a ControllerConfig (HybridESParams), got {type(params).__name__}")
        covs = (covering,) if isinstance(covering, Covering) else tuple(covering)
        if not covs or not all(isinstance(c, Covering) for c in covs):
            raise TypeError("covering must be a Covering or a non-empty sequence of Coverings")
        self.params = params
        self.coverings: tuple[Covering, ...] = covs
        self.covering = covs[0]
        self.field = field if field is not None else QuadraticField((0.0, 0.0))

    @property
    def multi(self) -> bool:
        """True with several obstacles (one mode per obstacle, :mod:`sourceseek.control.multi`)."""
        return len(self.coverings) > 1

    # ----------------------------------------------------------------- to override
    def _sqdist(self, q, X, Y):  # vectorised squared distance to the forbidden set of mode q
        raise NotImplementedError

    def _scalar_sqdist(self):
        raise NotImplementedError

    # ----------------------------------------------------------------- V
    def V(self, q, X, Y, *, saturate: bool = True):
        """Localisation function V_q at (X, Y) (units), vectorised. +inf outside O_q
        unless ``saturate`` (then ``v_max``). With several obstacles ``q`` is the mode
        vector (q_0, ..., q_{M-1}) (or an (N, M) array of them)."""
        if self.multi:
            from .multi import multi_V

            return multi_V(self, q, X, Y, saturate=saturate)
        p = self.params
        s = self._sqdist(q, X, Y)
        v = self.field.cost(X, Y) + p.barrier_gain * barrier(s, p.rho_b) + p.v_floor
        return np.minimum(v, p.v_max) if saturate else v

    def in_O(self, q: int, x: float, y: float) -> bool:
        return bool(self._sqdist(q, x, y) > 0.0)

    def initial_mode(self, x: float, y: float) -> int:
        """q0 from set membership: the only O_q containing (x, y), or, in O_1 ∩ O_2, the
        mode with the smaller V (ties: 1). Raises if (x, y) is in neither (the diamond)."""
        if self.multi:
            from .multi import multi_initial_mode

            return multi_initial_mode(self, x, y)
        if not self.hybrid:
            return 0
        in1, in2 = self.in_O(1, x, y), self.in_O(2, x, y)
        if in1 and not in2:
            return 1
        if in2 and not in1:
            return 2
        if not (in1 or in2):
            raise ValueError(f"start ({x:g}, {y:g}) units is inside the covering diamond: in neither O_1 nor O_2")
        return 1 if float(self.V(1, x, y)) <= float(self.V(2, x, y)) else 2

    def scalar_V(self, stats: SeekerStats | None = None):
        """A pure-Python, saturating ``V(q, x, y) -> float``; counts saturations in ``stats``
        (if given; the sets use an uncounted copy, since V_{3-q} = +inf outside O_{3-q}
        is part of their definition, not a numerical event)."""
        p = self.params
        cost = self.field.scalar_cost()
        sqd = self._scalar_sqdist()
        rho, gain, floor, vmax = p.rho_b, p.barrier_gain, p.v_floor, p.v_max
        L = max(1.0, rho)
        log = math.log
        st = stats if stats is not None else SeekerStats()
        if stats is None:
            def V(q, x, y):
                s = sqd(q, x, y)
                c = cost(x, y)
                if s < rho:
                    if s <= 0.0:
                        return vmax
                    d = s - rho
                    c += gain * d * d * log(L / s)
                c += floor
                return vmax if c > vmax else c

            return V

        def V(q, x, y):
            s = sqd(q, x, y)
            c = cost(x, y)
            if s < rho:
                if s <= 0.0:
                    st.v_saturated += 1
                    return vmax
                d = s - rho
                c += gain * d * d * log(L / s)
            c += floor
            if c > vmax:
                st.v_saturated += 1
                return vmax
            return c

        return V

    # ----------------------------------------------------------------- systems
    def build(self, measurement: Measurement | None = None, *, dt: float, t0: float = 0.0) -> SeekerHDS:
        """The closed loop (8) as a :class:`HybridSystem` for :func:`sourceseek.hybrid.solve`,
        with pure-Python state (a list) for speed. ``measurement`` None means exact.

        ``dt`` is the step the system will be solved with (the exact mu rotation for
        that step is cached; other step sizes are computed on demand).
        """
        if self.multi:
            from .multi import build_multi

            return build_multi(self, measurement, dt=dt, t0=t0)
        meas = measurement if measurement is not None else ExactMeasurement()
        p = self.params
        stats = SeekerStats()
        Vs = self.scalar_V(stats)   # in the control law: saturations counted
        Vset = self.scalar_V(None)  # in the sets: uncounted
        chi, lam = p.chi, p.lam
        hybrid = self.hybrid
        fb = p.flow_below
        cl = chi - lam
        sampled = not meas.continuous
        mode = "exact" if not sampled else ("dr" if meas.dead_reckoning else "zoh")
        increments = _rk4_increments(p, dt, Vs, stats)

        if mode == "exact":
            def flow_step(x, t, j, h, aux=None):
                px, py, m1, m2, q = x
                dx, dy, f1, f2 = increments(px, py, True, m1, m2, int(q), h, aux)
                return [px + dx, py + dy, f1, f2, q]
        else:
            moving = mode == "dr"
            # Odometry model of dead reckoning: the estimate integrates G u, where G = scale * Rot(heading
            # error); G = I (the default) is a robot whose commanded velocity is exactly its velocity.
            gc, gs, exact_odometry = odometry_gain(meas)

            def flow_step(x, t, j, h, aux=None):
                px, py, m1, m2, q, hx, hy = x
                dx, dy, f1, f2 = increments(hx, hy, moving, m1, m2, int(q), h, aux)
                if moving:
                    if exact_odometry:
                        return [px + dx, py + dy, f1, f2, q, hx + dx, hy + dy]
                    return [px + dx, py + dy, f1, f2, q, hx + gc * dx - gs * dy, hy + gs * dx + gc * dy]
                return [px + dx, py + dy, f1, f2, q, hx, hy]

        ix, iy = (0, 1) if mode == "exact" else (5, 6)

        if hybrid:
            def sets(x, t, j):
                q = x[4]
                vx, vy = x[ix], x[iy]
                v1 = Vset(1, vx, vy)
                v2 = Vset(2, vx, vy)
                vq, vo = (v1, v2) if q == 1.0 else (v2, v1)
                if vq <= fb:
                    return True, False, vq
                return vq <= chi * vo, vq >= cl * vo, vq
        else:
            def sets(x, t, j):
                return True, False

        def flow_set(x, t, j):
            return sets(x, t, j)[0]

        def jump_set(x, t, j):
            return sets(x, t, j)[1]

        def jump_map(x, t, j):
            y = list(x)
            y[4] = 3.0 - y[4]
            return y

        pre_flow = None
        if sampled:
            pre_flow = _FrameSampler(meas, t0=t0, dt=dt,
                                     velocity=velocity_fn(p, Vset, ix, iy, lambda x: int(x[4])))
            meas.reset()

        names = STATE_NAMES if mode == "exact" else STATE_NAMES_SAMPLED
        sys_ = HybridSystem(flow_map=None, jump_map=jump_map, flow_set=flow_set, jump_set=jump_set,
                            flow_step=flow_step, pre_flow=pre_flow, sets=sets, state_names=names,
                            name=type(self).__name__)
        return SeekerHDS(system=sys_, stats=stats, seeker=self, measurement=meas, state_names=names)

    def build_batch(self, measurement: Measurement | None = None, *, per_copy_stats: int | None = None) -> SeekerHDS:
        """Vectorised closed loop, for :func:`sourceseek.hybrid.solve_batch` (exact positions, state
        rows laid out as :data:`STATE_NAMES`) or for a lockstep driver of sampled measurements
        (``measurement`` a sampled :class:`Measurement`: rows laid out as :data:`STATE_NAMES_SAMPLED`;
        u, C and D at p_hat, which is dead-reckoned with the same increment or held, as in
        :meth:`build`; the frames themselves are the driver's business: no ``pre_flow`` here).
        Same arithmetic as :meth:`build`, written to keep the number of numpy operations per step
        small. ``per_copy_stats=N``: ``stats.v_saturated`` is an (N,) array of counts per state row
        (rows must then be passed in full, N at a time)."""
        if self.multi:
            if measurement is not None and not measurement.continuous:
                raise NotImplementedError("the batched system with a sampled measurement has one obstacle")
            from .multi import build_multi_batch

            return build_multi_batch(self)
        (stats, count, sampled, moving, gc, gs, exact_odometry, aw, g, omega, chi, lam, rho, gain, floor, vmax, L, fb,
         fld, quad, fcx, fcy, fsc, hybrid, cov, x0, y0, r) = _batch_constants(self, measurement, per_copy_stats)

        # Rows of a (2, n) array are (x, y): positions, dither vectors and RK4 slopes go through numpy as one array
        # each (half the calls per step); every element sees the same float operations as the scalar x / y code.
        ctr = np.array([[x0], [y0]])
        fctr = np.array([[fcx], [fcy]]) if quad else None
        arow = np.array([[aw], [-aw]])  # a omega R mu = (aw mu2, -aw mu1): arow * (mu2, mu1)
        umax = np.maximum.reduce

        def barrier_part(s, c, counted=True):
            """V from the squared distances ``s`` and the field cost ``c`` (floor included; modified in place):
            the barrier near a forbidden set, the saturations at v_max (counted if ``counted``)."""
            act = np.flatnonzero(s < rho)
            if act.size:  # barrier and saturation only on the (few) copies near a forbidden set
                sa = s[act]
                out = np.maximum(sa, 1e-300)
                np.divide(L, out, out=out)
                np.log(out, out=out)
                sa -= rho
                sa *= sa
                out *= sa
                out *= gain
                out += c[act]
                out[s[act] <= 0.0] = vmax
                if counted:
                    count(out >= vmax, act)
                np.minimum(out, vmax, out=out)
                c[act] = out
            if umax(c) > vmax:  # far-field saturation (not reached on the map with the shipped fields)
                sat = c > vmax
                if counted:
                    count(sat)
                c[sat] = vmax
            return c

        def cost(P):
            """The field cost plus the floor at positions P (2, n)."""
            if not quad:
                return fld.cost(P[0], P[1]) + floor
            d = P - fctr
            d *= d
            c = d[0] + d[1]
            if fsc != 1.0:
                c *= fsc
            c += floor
            return c

        def sqd(S, P):
            """Squared distance to the forbidden set at P (2, n); S = +1 (q=1) / -1 (q=2), scalar or (n,)."""
            if not hybrid:
                return cov.sqdist_to_diamond(P[0], P[1])
            d = P - ctr
            dx, dy = d[0], d[1]
            dy *= S  # sqdist_to_cone's arithmetic, both edge violations in one (2, n) array
            dy += r
            w = np.empty_like(d)
            np.add(dy, dx, out=w[0])
            np.subtract(dy, dx, out=w[1])
            np.minimum(w, 0.0, out=w)
            w *= w
            u = w[0] + w[1]
            u *= 0.5
            return u

        def Vb(S, P, counted=True):
            s = sqd(S, P)
            c = cost(P)
            if (s < rho).any() or umax(c) > vmax:
                return barrier_part(s, c, counted)
            return c

        rot_cache: dict[float, tuple] = {}

        def flow_step(Xs, t, j, h, aux=None):
            XT = Xs.T  # (n_state, n) views: rows are state entries
            M, Q = XT[2:4], XT[4]
            P = XT[5:7] if sampled else XT[0:2]  # u at p_hat: the stages move p_hat (dead reckoning) or hold it (ZOH)
            rc = rot_cache.get(h)
            if rc is None:
                ch_, sh_ = math.cos(0.5 * omega * h), math.sin(0.5 * omega * h)
                cf_, sf_ = math.cos(omega * h), math.sin(omega * h)
                rc = rot_cache[h] = (ch_, np.array([[sh_], [-sh_]]), cf_, np.array([[sf_], [-sf_]]))
            ch, shv, cf, sfv = rc
            S = 3.0 - 2.0 * Q if hybrid else 1.0
            Mr = M[::-1]
            N = M * ch  # (n1, n2) = (m1 ch + m2 sh, m2 ch - m1 sh)
            N += Mr * shv
            F = M * cf
            F += Mr * sfv
            hh = 0.5 * h
            out = np.empty(Xs.shape, order="F")
            OT = out.T
            A = OT[0:2]  # accumulate k1 + 2 k2 + 2 k3 + k4 in place

            held = []

            def stage(Pq, E, AE, v0=None):
                if held:  # ZOH: V at the held estimate for every stage
                    gv = held[0]
                elif v0 is None:
                    gv = Vb(S, Pq)
                    gv *= g
                else:  # V_q at the step's start, from the sets
                    if umax(v0) >= vmax:
                        count(v0 >= vmax)
                    gv = v0 * g
                if not moving and not held:
                    held.append(gv)
                K = E * gv  # (kx, ky) = (aw e2 - e1 gv, -aw e1 - e2 gv)
                np.subtract(AE, K, out=K)
                return K

            K = stage(P, M, arow * Mr, aux)
            A[...] = K
            AN = arow * N[::-1]
            K = stage(P + hh * K if moving else None, N, AN)
            A += 2.0 * K
            K = stage(P + hh * K if moving else None, N, AN)
            A += 2.0 * K
            K = stage(P + h * K if moving else None, F, arow * F[::-1])
            A += K
            A *= h / 6.0
            if sampled:
                if not moving:
                    OT[5:7] = P
                elif exact_odometry:
                    np.add(P, A, out=OT[5:7])
                else:
                    dx, dy = A[0], A[1]
                    OT[5] = P[0] + (gc * dx - gs * dy)
                    OT[6] = P[1] + (gs * dx + gc * dy)
                A += XT[0:2]
            else:
                A += P
            OT[2:4] = F
            OT[4] = Q
            return out

        sgn = np.array([[1.0], [-1.0]])

        def sets(Xs, t, j):
            n = Xs.shape[0]
            if not hybrid:
                return np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
            XT = Xs.T
            P, Q = (XT[5:7] if sampled else XT[0:2]), XT[4]
            # both modes' distances at once (rows: q = 1, q = 2), the field cost once (it has no mode)
            d = P - ctr
            dx = d[0]
            dy = d[1] * sgn
            dy += r
            w = np.empty((4, n))
            np.add(dy, dx, out=w[:2])
            np.subtract(dy, dx, out=w[2:])
            np.minimum(w, 0.0, out=w)
            w *= w
            s = w[:2] + w[2:]
            s *= 0.5
            c = cost(P)
            if (s < rho).any() or umax(c) > vmax:
                v1 = barrier_part(s[0], c.copy(), False)
                v2 = barrier_part(s[1], c, False)
            else:
                v1 = v2 = c
            two = Q != 1.0
            if two.any():
                vq = np.where(two, v2, v1)
                vo = np.where(two, v1, v2)
            else:
                vq, vo = v1, v2
            C = vq <= chi * vo
            D = vq >= (chi - lam) * vo
            if fb > 0:
                low = vq <= fb
                C, D = C | low, D & ~low
            return C, D, vq

        def jump_map(Xs, t, j):
            Y = Xs.copy()
            Y[:, 4] = 3.0 - Y[:, 4]
            return Y

        names = STATE_NAMES_SAMPLED if sampled else STATE_NAMES
        sys_ = HybridSystem(flow_map=None, jump_map=jump_map, flow_set=lambda X, t, j: sets(X, t, j)[0],
                            jump_set=lambda X, t, j: sets(X, t, j)[1], flow_step=flow_step, sets=sets,
                            state_names=names, name=type(self).__name__ + "[batch]")
        return SeekerHDS(system=sys_, stats=stats, seeker=self, measurement=measurement if sampled else None,
                         state_names=names, batched=True)


def _batch_constants(seeker: "ExtremumSeeker", measurement: Measurement | None, per_copy_stats: int | None):
    """What :meth:`ExtremumSeeker.build_batch` (one obstacle) computes before its closures: the parameters, the
    saturation counter ``count(mask, rows=None)`` and its stats, the measurement's mode and odometry, as one tuple
    (stats, count, sampled, moving, gc, gs, exact_odometry, aw, g, omega, chi, lam, rho, gain, floor, vmax, L, fb,
    field, quad, fcx, fcy, fsc, hybrid, covering, x0, y0, r)."""
    p = seeker.params
    stats = SeekerStats()
    sampled = measurement is not None and not measurement.continuous
    moving = (not sampled) or measurement.dead_reckoning
    gc, gs, exact_odometry = odometry_gain(measurement) if sampled else (1.0, 0.0, True)
    if per_copy_stats is not None:
        stats.v_saturated = np.zeros(int(per_copy_stats), dtype=np.int64)

    def count(mask, rows=None):
        """Add the saturations flagged by ``mask`` (over ``rows``, or all rows)."""
        if per_copy_stats is None:
            stats.v_saturated += int(np.count_nonzero(mask))
        elif rows is None:
            stats.v_saturated += mask
        else:
            np.add.at(stats.v_saturated, rows[mask], 1)

    fld = seeker.field
    quad = isinstance(fld, QuadraticField)
    fcx, fcy = fld.center if quad else (None, None)
    cov = seeker.covering
    fsc = float(fld.scale) if quad else None
    return (stats, count, sampled, moving, gc, gs, exact_odometry, p.a * p.omega, 2.0 * p.k / p.a, p.omega, p.chi,
            p.lam, p.rho_b, p.barrier_gain, p.v_floor, p.v_max, max(1.0, p.rho_b), p.flow_below, fld, quad, fcx, fcy,
            fsc, seeker.hybrid, cov, cov.center[0], cov.center[1], cov.radius)


class HybridSourceSeeker(ExtremumSeeker):
    """The paper's obstacle-avoiding hybrid extremum seeker (modes q in {1, 2})."""

    hybrid = True

    def _sqdist(self, q, X, Y):
        return self.covering.sqdist_to_complement(q, X, Y)

    def _scalar_sqdist(self):
        return self.covering.scalar_sqdist_to_complement()


class SmoothSourceSeeker(ExtremumSeeker):
    """Baseline: one potential with a barrier around the covering diamond, no switching (q = 0)."""

    hybrid = False

    def _sqdist(self, q, X, Y):
        return self.covering.sqdist_to_diamond(X, Y)

    def _scalar_sqdist(self):
        f = self.covering.scalar_sqdist_to_diamond()
        return lambda q, x, y: f(x, y)
