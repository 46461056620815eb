"""Signal fields J(p) the robot seeks, in controller units. Both have their maximum,
``j_max = 0``, at the source centre, so the cost J_max - J(p) is >= 0.

The controller evaluates J only at points (measured values), never its gradient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SignalField", "QuadraticField", "GaussianPlume"]


class SignalField:
    """Base class: ``value(x, y)`` (float), ``values(X, Y)`` (arrays), ``scalar_cost()``
    (a fast pure-Python ``cost(x, y) = j_max - J(x, y)``), and ``j_max``."""

    j_max: float = 0.0
    center: tuple[float, float]

    def value(self, x: float, y: float) -> float:
        return self.j_max - self.scalar_cost()(float(x), float(y))

    def values(self, X, Y) -> np.ndarray:
        raise NotImplementedError

    def cost(self, X, Y) -> np.ndarray:
        """j_max - J, vectorised (>= 0)."""
        return self.j_max - self.values(X, Y)

    def scalar_cost(self):
        raise NotImplementedError


@dataclass(frozen=True)
class QuadraticField(SignalField):
    """J(p) = -scale * |p - center|^2 (units), concave, maximum 0 at ``center``."""

    center: tuple[float, float]
    scale: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "center", (float(self.center[0]), float(self.center[1])))
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"QuadraticField.scale must be > 0, got {self.scale!r}")

    def values(self, X, Y):
        X, Y = np.asarray(X, float), np.asarray(Y, float)
        return -self.scale * ((X - self.center[0]) ** 2 + (Y - self.center[1]) ** 2)

    def scalar_cost(self):
        cx, cy = self.center
        sc = float(self.scale)
        if sc == 1.0:
            def cost(x, y):
                dx, dy = x - cx, y - cy
                return dx * dx + dy * dy
        else:
            def cost(x, y):
                dx, dy = x - cx, y - cy
                return sc * (dx * dx + dy * dy)
        return cost


@dataclass(frozen=True)
class GaussianPlume(SignalField):
    """A plume-like field J(p) = exp(-|p - center|^2 / (2 sigma^2)) - 1 (sigma in units),
    maximum 0 at ``center``, flat (J -> -1) far away."""

    center: tuple[float, float]
    sigma: float = 0.4

    def __post_init__(self):
        object.__setattr__(self, "center", (float(self.center[0]), float(self.center[1])))
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"GaussianPlume.sigma must be > 0, got {self.sigma!r}")

    def values(self, X, Y):
        X, Y = np.asarray(X, float), np.asarray(Y, float)
        d2 = (X - self.center[0]) ** 2 + (Y - self.center[1]) ** 2
        return np.exp(-d2 / (2.0 * self.sigma ** 2)) - 1.0

    def scalar_cost(self):
        cx, cy = self.center
        inv = 1.0 / (2.0 * self.sigma ** 2)
        exp = math.exp

        def cost(x, y):
            dx, dy = x - cx, y - cy
            return 1.0 - exp(-(dx * dx + dy * dy) * inv)
        return cost
