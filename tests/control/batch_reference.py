"""The batched controller's step and sets as they were before session 5 (kept as the reference that the
rewritten :meth:`ExtremumSeeker.build_batch` must equal to the last bit: tests/control/test_batch_controller.py)."""

import math

from types import SimpleNamespace

import numpy as np

from sourceseek.control.controller import _batch_constants
from sourceseek.control.seeker_parts import sqdist_to_cone


def reference_build_batch(seeker, measurement=None, *, per_copy_stats=None):
    """``ExtremumSeeker.build_batch`` of commit 46ad301 (one obstacle): its flow step and sets, and the stats they count
    into (the jump map and the rest are unchanged)."""
    (stats, count, sampled, moving, gc, gs, exact_odometry, aw, g, omega, chi, lam, rho, gain, floor, vmax, L,
     fb, fld, quad, fcx, fcy, fsc, hybrid, cov, x0, y0, r) = _batch_constants(seeker, measurement, per_copy_stats)

    def sqd(S, X, Y):
        """Squared distance to the forbidden set; S = +1 (q=1) / -1 (q=2), scalar or array."""
        if not hybrid:
            return cov.sqdist_to_diamond(X, Y)
        return sqdist_to_cone(X - x0, Y - y0, S, r)

    def Vb(S, X, Y, counted=True):
        s = sqd(S, X, Y)
        if quad:
            c = X - fcx
            c *= c
            ey = Y - fcy
            ey *= ey
            c += ey
            if fsc != 1.0:
                c *= fsc
            c += floor
        else:
            c = fld.cost(X, Y) + floor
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
        if c.max() > vmax:  # far-field saturation (not reached on the map with the shipped fields)
            sat = c > vmax
            if counted:
                count(sat)
            c[sat] = vmax
        return c

    rot_cache: dict[float, tuple[float, float, float, float]] = {}

    def flow_step(Xs, t, j, h, aux=None):
        px, py, m1, m2, Q = Xs[:, 0], Xs[:, 1], Xs[:, 2], Xs[:, 3], Xs[:, 4]
        if sampled:  # u at p_hat: the stages move p_hat (dead reckoning) or hold it (ZOH)
            px, py = Xs[:, 5], Xs[:, 6]
        rc = rot_cache.get(h)
        if rc is None:
            rc = rot_cache[h] = (math.cos(0.5 * omega * h), math.sin(0.5 * omega * h),
                                 math.cos(omega * h), math.sin(omega * h))
        ch, sh, cf, sf = rc
        S = 3.0 - 2.0 * Q if hybrid else 1.0
        n1 = m1 * ch + m2 * sh
        n2 = m2 * ch - m1 * sh
        f1 = m1 * cf + m2 * sf
        f2 = m2 * cf - m1 * sf
        hh = 0.5 * h
        out = np.empty(Xs.shape, order="F")
        ax, ay = out[:, 0], out[:, 1]  # accumulate k1 + 2 k2 + 2 k3 + k4 in place

        held = []

        def stage(qx, qy, e1, e2, v0=None):
            if held:  # ZOH: V at the held estimate for every stage
                gv = held[0]
            elif v0 is None:
                gv = Vb(S, qx, qy)
                gv *= g
            else:  # V_q at the step's start, from the sets
                if v0.max() >= vmax:
                    count(v0 >= vmax)
                gv = v0 * g
            if not moving and not held:
                held.append(gv)
            kx = e1 * gv
            np.subtract(aw * e2, kx, out=kx)
            ky = e2 * gv
            ky += aw * e1
            np.negative(ky, out=ky)
            return kx, ky

        kx, ky = stage(px, py, m1, m2, aux)
        ax[:] = kx
        ay[:] = ky
        kx, ky = stage(px + hh * kx, py + hh * ky, n1, n2)
        ax += 2.0 * kx
        ay += 2.0 * ky
        kx, ky = stage(px + hh * kx, py + hh * ky, n1, n2)
        ax += 2.0 * kx
        ay += 2.0 * ky
        kx, ky = stage(px + h * kx, py + h * ky, f1, f2)
        ax += kx
        ay += ky
        ax *= h / 6.0
        ay *= h / 6.0
        if sampled:
            dx, dy = ax.copy(), ay.copy()
            if not moving:
                out[:, 5], out[:, 6] = px, py
            elif exact_odometry:
                out[:, 5], out[:, 6] = px + dx, py + dy
            else:
                out[:, 5], out[:, 6] = px + (gc * dx - gs * dy), py + (gs * dx + gc * dy)
            ax += Xs[:, 0]
            ay += Xs[:, 1]
        else:
            ax += px
            ay += py
        out[:, 2] = f1
        out[:, 3] = f2
        out[:, 4] = Q
        return out

    def sets(Xs, t, j):
        n = Xs.shape[0]
        if not hybrid:
            return np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        px, py, Q = (Xs[:, 5], Xs[:, 6], Xs[:, 4]) if sampled else (Xs[:, 0], Xs[:, 1], Xs[:, 4])
        two = Q != 1.0
        if two.any():
            v1 = Vb(1.0, px, py, False)
            v2 = Vb(-1.0, px, py, False)
            vq = np.where(two, v2, v1)
            vo = np.where(two, v1, v2)
        else:
            vq = Vb(1.0, px, py, False)
            vo = Vb(-1.0, px, py, False)
        C = vq <= chi * vo
        D = vq >= (chi - lam) * vo
        if fb > 0:
            low = vq <= fb
            C, D = C | low, D & ~low
        return C, D, vq

    return SimpleNamespace(system=SimpleNamespace(flow_step=flow_step, sets=sets), stats=stats)
