"""The barrier B(s) = (s - rho_B)^2 log(L / s) on (0, rho_B), 0 for s >= rho_B.

``s`` is a *squared* distance (controller units^2) to the set the robot must avoid.
With ``L = max(1, rho_B)`` this is the paper's ``(s - rho_B)^2 log(1/s)`` whenever
rho_B <= 1 (all practical settings: the map is 1 x 0.6 units), and it stays
non-negative when rho_B > 1 (where log(1/s) would change sign on (1, rho_B)). The
cut-off at s = rho_B is C^1 (value and slope vanish there), so far from the
obstacle the localisation function is the field alone. B -> +inf as s -> 0+.

The activation distance is sqrt(rho_B) units: rho_B = 0.01 acts within 10 px.
Its strength is set by the gain (see :class:`sourceseek.control.HybridESParams`):
as printed (gain 1, small rho_B) the barrier only wins against the attraction
within about 2 rho_B^2 / |grad J| of the set, far less than the 5 px dither.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["barrier", "barrier_scalar"]


def barrier(s, rho_b: float):
    """Vectorised B(s); ``+inf`` for s <= 0."""
    s = np.asarray(s, dtype=float)
    L = max(1.0, float(rho_b))
    with np.errstate(divide="ignore", invalid="ignore"):
        val = (s - rho_b) ** 2 * np.log(L / s)
    return np.where(s <= 0.0, np.inf, np.where(s < rho_b, val, 0.0))


def barrier_scalar(s: float, rho_b: float) -> float:
    """Pure-Python B(s); ``+inf`` for s <= 0."""
    if s <= 0.0:
        return math.inf
    if s >= rho_b:
        return 0.0
    d = s - rho_b
    return d * d * math.log(max(1.0, rho_b) / s)
