"""Several obstacles: one logic mode per obstacle (a product of the paper's construction).

Units: controller units (1 unit = 100 px) and seconds, as in :mod:`sourceseek.control.controller`.

**Construction.** Each obstacle i has its own covering diamond and sets O^i_1, O^i_2
(:class:`~sourceseek.control.Covering`, the space covering of Sanfelice, Messina, Tuna and
Teel, "Robust hybrid controllers for continuous-time systems with applications to obstacle
avoidance and regulation to disconnected set of points", ACC 2006, as used for source
seeking by Poveda, Benosman, Teel and Sanfelice, "Robust coordinated hybrid source seeking
with obstacle avoidance in multivehicle autonomous systems", IEEE TAC 67(2), 2022, and by
the paper). The controller's logic state is the vector q = (q_0, ..., q_{M-1}) in {1, 2}^M
and the localisation function of mode q is

    V_q(p) = (J_max - J(p)) + beta * sum_i B(s_{i, q_i}(p)) + v_floor   on O_q = ∩_i O^i_{q_i},
    +inf outside,

with s_{i, m} the squared distance to the complement of O^i_m. The barrier terms add; the
field term is shared. Obstacle i has its own hysteresis test against the mode q^(i) that
differs from q in q_i only:

    C = ∩_i {V_q <= chi V_{q^(i)}},     D = ∪_i {V_q >= (chi - lam) V_{q^(i)}},

and a jump flips the q_i whose alternative V_{q^(i)} is smallest (a single-valued selection
of the set-valued jump map; it is in D whenever D holds). Flow map, dither, saturation at
v_max, ``flow_below`` and the priority rule are the single-obstacle ones. With M = 1 this is
exactly the paper's controller (and :mod:`~sourceseek.control.controller` runs its own code).

**When the guarantees carry over** (the cited results are proved for one obstacle):

1. the coverings are pairwise disjoint (refused otherwise by the scenario);
2. the source region is outside every covering (Assumption 2, per obstacle; refused
   otherwise) and the source lies in O^i_1 ∩ O^i_2 of every obstacle (the paper's
   A_J ⊆ O_1 ∩ O_2; reported by :meth:`Scenario.guarantee_report`);
3. the start is outside every covering (refused otherwise).

Under 1-3, near each obstacle whose barrier is the only active one, the closed loop is the
single-obstacle one up to the other obstacles' modes, which do not change there (their
barrier terms are 0 for both values of q_i, so their tests V_q <= chi V_{q^(i)} hold with
equality ratio 1 < chi - lam and they never jump). Where the barriers of two obstacles act
at the same place (two cones K^i_{q_i}, K^j_{q_j} crossing), V_q can have a spurious
minimum; the hysteresis then switches the mode of one of them, but no theorem here covers
that: the sweeps in the tests and ``benchmarks/RESULTS.md`` measure it.
"""

from __future__ import annotations

import math

import numpy as np

from ..hybrid import HybridSystem
from .barrier import barrier
from .measurement import ExactMeasurement, Measurement
from .seeker_parts import (SeekerHDS, SeekerStats, _FrameSampler, _rk4_increments, odometry_gain, sqdist_to_cone,
                           state_names, velocity_fn)

__all__ = ["multi_V", "multi_initial_mode", "scalar_V_multi", "build_multi", "build_multi_batch"]


def _sqdist(seeker, i: int, q, X, Y):
    """Squared distance (units^2) to obstacle i's forbidden set in mode q (the diamond for the baseline)."""
    cov = seeker.coverings[i]
    return cov.sqdist_to_complement(q, X, Y) if seeker.hybrid else cov.sqdist_to_diamond(X, Y)


def multi_V(seeker, q, X, Y, *, saturate: bool = True):
    """V_q at (X, Y) (units), vectorised; ``q`` is (M,) or (N, M) modes (ignored by the baseline)."""
    p = seeker.params
    Q = np.asarray(q, dtype=float)
    v = seeker.field.cost(X, Y) + p.v_floor
    for i in range(len(seeker.coverings)):
        v = v + p.barrier_gain * barrier(_sqdist(seeker, i, Q[..., i], X, Y), p.rho_b)
    return np.minimum(v, p.v_max) if saturate else v


def multi_initial_mode(seeker, x: float, y: float) -> tuple[int, ...]:
    """q0 per obstacle from membership: the only O^i_m containing (x, y), or, in O^i_1 ∩ O^i_2,
    the mode with the smaller barrier term (ties: 1). The baseline has modes 0."""
    if not seeker.hybrid:
        return (0,) * len(seeker.coverings)
    rho = seeker.params.rho_b
    out = []
    for i, cov in enumerate(seeker.coverings):
        s1 = float(cov.sqdist_to_complement(1, x, y))
        s2 = float(cov.sqdist_to_complement(2, x, y))
        if s1 <= 0.0 and s2 <= 0.0:
            raise ValueError(f"start ({x:g}, {y:g}) units is inside the covering diamond of obstacle {i}: "
                             "in neither O_1 nor O_2")
        if s2 <= 0.0:
            out.append(1)
        elif s1 <= 0.0:
            out.append(2)
        else:
            out.append(1 if float(barrier(s1, rho)) <= float(barrier(s2, rho)) else 2)
    return tuple(out)


def _barrier_terms(seeker):
    """Pure-Python ``terms(x, y) -> list of (beta B(s_i1), beta B(s_i2))`` (inf on the forbidden set)."""
    p = seeker.params
    rho, gain = p.rho_b, p.barrier_gain
    L = max(1.0, rho)
    log, inf = math.log, math.inf
    if seeker.hybrid:
        fs = [c.scalar_sqdist_to_complement() for c in seeker.coverings]
    else:
        fs = [(lambda f: (lambda q, x, y: f(x, y)))(c.scalar_sqdist_to_diamond()) for c in seeker.coverings]

    def b(s):
        if s >= rho:
            return 0.0
        if s <= 0.0:
            return inf
        d = s - rho
        return gain * d * d * log(L / s)

    def terms(x, y):
        return [(b(f(1, x, y)), b(f(2, x, y))) for f in fs]

    return terms, fs, b


def scalar_V_multi(seeker, stats=None):
    """A pure-Python, saturating ``V(qs, x, y) -> float`` (qs: tuple of modes); counts
    saturations in ``stats`` when given (as :meth:`ExtremumSeeker.scalar_V`)."""
    p = seeker.params
    cost = seeker.field.scalar_cost()
    _, fs, b = _barrier_terms(seeker)
    floor, vmax = p.v_floor, p.v_max
    pairs = list(enumerate(fs))

    def V(qs, x, y):
        c = cost(x, y) + floor
        for i, f in pairs:
            c += b(f(qs[i], x, y))
        if c >= vmax:
            if stats is not None:
                stats.v_saturated += 1
            return vmax
        return c

    return V


def _mode_values(base: float, terms, qs, vmax: float):
    """(V_q, [V_{q^(i)} for each i]) saturated at vmax, from the barrier terms of both modes."""
    sel = [t[int(q) - 1] for t, q in zip(terms, qs)]
    vq = base + sum(sel)
    vflip = []
    for i, t in enumerate(terms):
        other = t[2 - int(qs[i])]
        vflip.append(min(vmax, base + sum(sel[:i]) + other + sum(sel[i + 1:])))
    return min(vmax, vq), vflip


def build_multi(seeker, measurement: Measurement | None = None, *, dt: float, t0: float = 0.0):
    """The scalar closed loop with one mode per obstacle; same measurement handling (exact,
    ZOH, dead reckoning, frame callback) as :meth:`ExtremumSeeker.build`."""

    meas = measurement if measurement is not None else ExactMeasurement()
    p = seeker.params
    stats = SeekerStats()
    M = len(seeker.coverings)
    iq, ih = 4, 4 + M
    Vs = scalar_V_multi(seeker, stats)
    terms, _, _ = _barrier_terms(seeker)
    cost = seeker.field.scalar_cost()
    chi, cl, fb, floor, vmax = p.chi, p.chi - p.lam, p.flow_below, p.v_floor, p.v_max
    sampled = not meas.continuous
    moving = (not sampled) or meas.dead_reckoning
    increments = _rk4_increments(p, dt, Vs, stats)
    gc, gs, exact_odometry = odometry_gain(meas) if sampled else (1.0, 0.0, True)
    ix, iy = (0, 1) if not sampled else (ih, ih + 1)

    def flow_step(x, t, j, h, aux=None):
        y = list(x)
        vx, vy = x[ix], x[iy]
        dx, dy, f1, f2 = increments(vx, vy, moving, x[2], x[3], tuple(x[iq:ih]), h, aux)
        y[0], y[1], y[2], y[3] = x[0] + dx, x[1] + dy, f1, f2
        if sampled and moving:
            if exact_odometry:
                y[ih], y[ih + 1] = vx + dx, vy + dy
            else:
                y[ih], y[ih + 1] = vx + gc * dx - gs * dy, vy + gs * dx + gc * dy
        return y

    def values(x):
        vx, vy = x[ix], x[iy]
        return _mode_values(cost(vx, vy) + floor, terms(vx, vy), x[iq:ih], vmax)

    if seeker.hybrid:
        def sets(x, t, j):
            vq, vflip = values(x)
            if vq <= fb:
                return True, False, vq
            return all(vq <= chi * v for v in vflip), any(vq >= cl * v for v in vflip), vq
    else:
        def sets(x, t, j):
            return True, False

    def jump_map(x, t, j):
        _, vflip = values(x)
        i = min(range(M), key=vflip.__getitem__)
        y = list(x)
        y[iq + i] = 3.0 - y[iq + i]
        return y

    pre_flow = None
    if sampled:
        pre_flow = _FrameSampler(meas, t0=t0, dt=dt, ih=ih, velocity=velocity_fn(
            p, scalar_V_multi(seeker, None), ix, iy, lambda x: tuple(x[iq:ih])))
        meas.reset()
    names = state_names(M, sampled)
    sys_ = HybridSystem(flow_map=None, jump_map=jump_map, flow_set=lambda x, t, j: sets(x, t, j)[0],
                        jump_set=lambda x, t, j: sets(x, t, j)[1], flow_step=flow_step, pre_flow=pre_flow,
                        sets=sets, state_names=names, name=type(seeker).__name__ + f"[{M} obstacles]")
    return SeekerHDS(system=sys_, stats=stats, seeker=seeker, measurement=meas, state_names=names)


def build_multi_batch(seeker):
    """Vectorised closed loop with exact positions and one mode per obstacle, for
    :func:`sourceseek.hybrid.solve_batch` (rows laid out as :func:`state_names` (M, False))."""

    p = seeker.params
    stats = SeekerStats()
    M = len(seeker.coverings)
    a, k, omega, chi, lam = p.a, p.k, p.omega, p.chi, p.lam
    aw, g = a * omega, 2.0 * k / a
    rho, gain, floor, vmax, fb = p.rho_b, p.barrier_gain, p.v_floor, p.v_max, p.flow_below
    hybrid = seeker.hybrid
    fld = seeker.field
    iq = 4

    # obstacle geometry as (M, 1) columns: every barrier evaluation works on (M, N) arrays at once
    x0 = np.array([[c.center[0]] for c in seeker.coverings])
    y0 = np.array([[c.center[1]] for c in seeker.coverings])
    r0 = np.array([[c.radius] for c in seeker.coverings])
    L = max(1.0, rho)

    def sq_all(S, X, Y):
        """(M, N) squared distances to each obstacle's forbidden set; S = +1 (q = 1) / -1 (q = 2),
        a scalar or (M, N) (ignored by the baseline, whose forbidden sets are the diamonds)."""
        if not hybrid:
            return np.stack([c.sqdist_to_diamond(X, Y) for c in seeker.coverings])
        return sqdist_to_cone(X[None, :] - x0, Y[None, :] - y0, S, r0)

    def bar(s):
        """beta B(s) elementwise (0 beyond rho_b, inf at s <= 0), computed only where s < rho_b."""
        out = np.zeros(s.shape)
        idx = np.flatnonzero(s < rho)
        if idx.size:
            sa = s.ravel()[idx]
            val = np.full(sa.shape, np.inf)
            pos = sa > 0.0
            sp = sa[pos]
            d = sp - rho
            val[pos] = gain * d * d * np.log(L / sp)
            out.ravel()[idx] = val
        return out

    def Vb(Xs, X, Y, count=True):
        S = 3.0 - 2.0 * Xs[:, iq:iq + M].T
        v = fld.cost(X, Y) + floor
        v += bar(sq_all(S, X, Y)).sum(axis=0)
        sat = v >= vmax
        if sat.any():
            if count:
                stats.v_saturated += int(np.count_nonzero(sat))
            v[sat] = vmax
        return v

    def values(Xs):
        px, py = Xs[:, 0], Xs[:, 1]
        base = fld.cost(px, py) + floor
        b1, b2 = bar(sq_all(1.0, px, py)), bar(sq_all(-1.0, px, py))
        one = Xs[:, iq:iq + M].T == 1.0
        sel = np.where(one, b1, b2)
        oth = np.where(one, b2, b1)
        vq = np.minimum(base + sel.sum(axis=0), vmax)
        vflip = np.empty((Xs.shape[0], M))
        for i in range(M):  # sums without subtraction: the barrier terms may be +inf
            rest = base + oth[i]
            for kk in range(M):
                if kk != i:
                    rest = rest + sel[kk]
            vflip[:, i] = np.minimum(rest, vmax)
        return vq, vflip

    rot_cache: dict[float, tuple[float, float, float, float]] = {}

    def flow_step(Xs, t, j, h, aux=None):
        px, py, m1, m2 = Xs[:, 0], Xs[:, 1], Xs[:, 2], Xs[:, 3]
        rc = rot_cache.get(h)
        if rc is None:
            rc = rot_cache[h] = (math.cos(0.5 * omega * h), math.sin(0.5 * omega * h),
                                 math.cos(omega * h), math.sin(omega * h))
        ch, sh, cf, sf = rc
        n1, n2 = m1 * ch + m2 * sh, m2 * ch - m1 * sh
        f1, f2 = m1 * cf + m2 * sf, m2 * cf - m1 * sf

        def stage(qx, qy, e1, e2, v0=None):
            if v0 is None:
                v = Vb(Xs, qx, qy)
            else:
                if v0.max() >= vmax:
                    stats.v_saturated += int(np.count_nonzero(v0 >= vmax))
                v = v0
            gv = g * v
            return aw * e2 - gv * e1, -aw * e1 - gv * e2

        k1x, k1y = stage(px, py, m1, m2, aux)
        k2x, k2y = stage(px + 0.5 * h * k1x, py + 0.5 * h * k1y, n1, n2)
        k3x, k3y = stage(px + 0.5 * h * k2x, py + 0.5 * h * k2y, n1, n2)
        k4x, k4y = stage(px + h * k3x, py + h * k3y, f1, f2)
        out = Xs.copy()
        out[:, 0] = px + h / 6.0 * (k1x + 2.0 * (k2x + k3x) + k4x)
        out[:, 1] = py + h / 6.0 * (k1y + 2.0 * (k2y + k3y) + k4y)
        out[:, 2], out[:, 3] = f1, f2
        return out

    def sets(Xs, t, j):
        n = Xs.shape[0]
        if not hybrid:
            return np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        vq, vflip = values(Xs)
        C = np.all(vq[:, None] <= chi * vflip, axis=1)
        D = np.any(vq[:, None] >= (chi - lam) * vflip, axis=1)
        if fb > 0:
            low = vq <= fb
            C, D = C | low, D & ~low
        return C, D, vq

    def jump_map(Xs, t, j):
        _, vflip = values(Xs)
        i = np.argmin(vflip, axis=1)
        Y = Xs.copy()
        rows = np.arange(Xs.shape[0])
        Y[rows, iq + i] = 3.0 - Y[rows, iq + i]
        return Y

    names = state_names(M, False)
    sys_ = HybridSystem(flow_map=None, jump_map=jump_map, flow_set=lambda X, t, j: sets(X, t, j)[0],
                        jump_set=lambda X, t, j: sets(X, t, j)[1], flow_step=flow_step, sets=sets,
                        state_names=names, name=type(seeker).__name__ + f"[{M} obstacles, batch]")
    return SeekerHDS(system=sys_, stats=stats, seeker=seeker, measurement=None, state_names=names, batched=True)
