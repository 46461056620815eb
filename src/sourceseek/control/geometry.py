"""The obstacle covering: an L1 diamond, its four edge half-planes and the sets O_1, O_2.

Coordinates are the controller's (normalised units, see :mod:`sourceseek.units`) but
the formulas are scale-free, so the same class works in pixels. The axes are the
image's: x to the right, **y down**. With p0 = (x0, y0) the obstacle centre and
r = rho*sqrt(2) (+ margin) the diamond's L1 radius, the half-planes are

    L1a = {y < (x - x0) + y0 - r}      L1b = {y < -(x - x0) + y0 - r}
    L2a = {y > (x - x0) + y0 + r}      L2b = {y > -(x - x0) + y0 + r}

(the paper prints L1b and L2a with "+ x0"; that is a typo: with it the sets do not
cover the plane minus the diamond) and

    O_1 = L1a ∪ L1b,    O_2 = L2a ∪ L2b,    O_1 ∪ O_2 = R^2 \\ diamond.

Because y points down, O_1 (small y) is the region *above* the obstacle in the image
and O_2 the region below it. The complement of O_1 is the closed cone
K_1 = {y - (y0 - r) >= |x - x0|} with apex at the diamond's top vertex (image), the
complement of O_2 is K_2 = {(y0 + r) - y >= |x - x0|} with apex at its bottom vertex;
their intersection is the diamond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Covering"]


@dataclass(frozen=True)
class Covering:
    """L1 diamond ``|x - x0| + |y - y0| <= radius`` covering the obstacle (y down)."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self):
        c = tuple(float(v) for v in self.center)
        if len(c) != 2 or not all(math.isfinite(v) for v in c):
            raise ValueError(f"Covering.center must be a finite point (x, y), got {self.center!r}")
        if not (math.isfinite(float(self.radius)) and float(self.radius) > 0):
            raise ValueError(f"Covering.radius must be finite and > 0, got {self.radius!r}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", float(self.radius))

    @classmethod
    def around_disc(cls, center, disc_radius: float, margin: float = 0.0) -> "Covering":
        """The covering of a disc: L1 radius ``disc_radius*sqrt(2) + margin``. Its edges are
        tangent to the disc when ``margin == 0``."""
        return cls(center, float(disc_radius) * math.sqrt(2.0) + float(margin))

    # ------------------------------------------------------------------ half-planes
    def half_planes(self, X, Y) -> dict[str, np.ndarray]:
        """Membership of the four strict half-planes L1a, L1b, L2a, L2b (arrays of bool)."""
        x0, y0 = self.center
        r = self.radius
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        return {
            "L1a": Y < (X - x0) + y0 - r,
            "L1b": Y < -(X - x0) + y0 - r,
            "L2a": Y > (X - x0) + y0 + r,
            "L2b": Y > -(X - x0) + y0 + r,
        }

    def in_O(self, q: int, X, Y):
        """Membership of O_q (q in {1, 2}), from the half-planes."""
        hp = self.half_planes(X, Y)
        if q == 1:
            return hp["L1a"] | hp["L1b"]
        if q == 2:
            return hp["L2a"] | hp["L2b"]
        raise ValueError(f"q must be 1 or 2, got {q!r}")

    def in_diamond(self, X, Y):
        """Membership of the closed diamond."""
        x0, y0 = self.center
        return np.abs(np.asarray(X, float) - x0) + np.abs(np.asarray(Y, float) - y0) <= self.radius

    def vertices(self) -> np.ndarray:
        """(4, 2) vertices: right, bottom (image), left, top (image)."""
        x0, y0 = self.center
        r = self.radius
        return np.array([[x0 + r, y0], [x0, y0 + r], [x0 - r, y0], [x0, y0 - r]])

    # ------------------------------------------------------------------ distances
    def sqdist_to_complement(self, q: int, X, Y):
        """Squared Euclidean distance from (X, Y) to the complement of O_q (the cone K_q);
        0 exactly on K_q, > 0 exactly on O_q. Vectorised; q may be an array of 1/2."""
        x0, y0 = self.center
        r = self.radius
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        sgn = 3.0 - 2.0 * np.asarray(q, dtype=float)  # +1 for q=1, -1 for q=2
        dx = X - x0
        dy = sgn * (Y - y0) + r
        u = np.minimum(dy + dx, 0.0)
        w = np.minimum(dy - dx, 0.0)
        return 0.5 * (u * u + w * w)

    def sqdist_to_diamond(self, X, Y):
        """Squared Euclidean distance from (X, Y) to the closed diamond (0 inside). Vectorised."""
        x0, y0 = self.center
        r = self.radius
        dx = np.abs(np.asarray(X, dtype=float) - x0)
        dy = np.abs(np.asarray(Y, dtype=float) - y0)
        # Fold into the first quadrant; nearest point on the segment (r,0)-(0,r), clamped.
        tt = np.clip((dy - dx + r) / (2.0 * r), 0.0, 1.0)
        qx, qy = r * (1.0 - tt), r * tt
        d2 = (dx - qx) ** 2 + (dy - qy) ** 2
        return np.where(dx + dy <= r, 0.0, d2)

    # ------------------------------------------------------------------ scalar fast paths
    def scalar_sqdist_to_complement(self):
        """A pure-Python ``f(q, x, y) -> float`` equal to :meth:`sqdist_to_complement`."""
        x0, y0 = self.center
        r = self.radius
        top, bottom = y0 - r, y0 + r

        def f(q, x, y):
            dx = x - x0
            dy = (y - top) if q == 1 else (bottom - y)
            u = dy + dx
            w = dy - dx
            s = 0.0
            if u < 0.0:
                s += u * u
            if w < 0.0:
                s += w * w
            return 0.5 * s

        return f

    def scalar_sqdist_to_diamond(self):
        """A pure-Python ``f(x, y) -> float`` equal to :meth:`sqdist_to_diamond`."""
        x0, y0 = self.center
        r = self.radius

        def f(x, y):
            dx = abs(x - x0)
            dy = abs(y - y0)
            if dx + dy <= r:
                return 0.0
            tt = (dy - dx + r) / (2.0 * r)
            tt = 0.0 if tt < 0.0 else (1.0 if tt > 1.0 else tt)
            ex, ey = dx - r * (1.0 - tt), dy - r * tt
            return ex * ex + ey * ey

        return f
