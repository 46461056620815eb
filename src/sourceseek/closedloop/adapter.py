"""The scenario -> controller adapter: the one place where a :class:`~sourceseek.world.scenario.Scenario`
(pixels) becomes a controller (controller units, :mod:`sourceseek.units`), its initial dither
direction and the events on the true position. Used by the simulator (:mod:`.simulate`), hence by
the camera loop (:mod:`.camera`) and the fast sweep loop, and directly by the exact-position sweeps
(:mod:`sourceseek.experiments.sweep`), the Gymnasium environment, the benchmarks and the tests.

The scenario's ``[controller]`` table is the controller's own parameter type
(:class:`sourceseek.config.ControllerConfig`), so the gains go through unchanged; what converts is
the geometry: each obstacle's covering diamond (radius rho*sqrt(2) + ``covering_margin_px``) and the
source, from px to units.
"""

from __future__ import annotations

import numpy as np

from ..control import Covering, ExtremumSeeker, GaussianPlume, HybridSourceSeeker, QuadraticField, SmoothSourceSeeker
from ..hybrid import Event
from ..units import PX_PER_UNIT, px_to_units, units_to_px
from ..world.scenario import Scenario, ScenarioError

__all__ = ["BASELINES", "STOPS", "build_controller", "outward_mu_angle", "scene_events"]

BASELINES = (None, "smooth")


def build_controller(scenario: Scenario, *, baseline: str | None = None) -> ExtremumSeeker:
    """The controller for ``scenario`` in controller units: the hybrid seeker, or the
    smooth baseline with ``baseline="smooth"``."""
    if baseline not in BASELINES:
        raise ScenarioError("baseline", f"unknown baseline {baseline!r}", 'use "smooth" or leave it out')
    covs = [Covering(tuple(px_to_units(o.center)), scenario.covering_radius_px(i) / PX_PER_UNIT)
            for i, o in enumerate(scenario.obstacles)]
    cov = covs[0] if len(covs) == 1 else covs
    src = tuple(px_to_units(scenario.source.center))
    if scenario.field.kind == "quadratic":
        fld = QuadraticField(src)
    else:
        fld = GaussianPlume(src, scenario.field.sigma_px / PX_PER_UNIT)
    klass = SmoothSourceSeeker if baseline == "smooth" else HybridSourceSeeker
    return klass(scenario.controller, cov, fld)  # [controller] is the controller's own ControllerConfig


_N_DIRECTIONS = 360
"""Candidate initial dither directions searched when the outward one would start near an obstacle."""


def outward_mu_angle(scenario: Scenario, start_px) -> np.ndarray | float:
    """The default initial dither direction (radians; one per start for an (N, 2) array).

    The first dither circle has radius a (``[controller] a``, in px via :mod:`sourceseek.units`) and is
    centred at start - a mu0. By default mu0 points from the map centre to the start, so that circle
    lies on the map's inner side of the start and the robot stays in the camera's view. Where that
    circle would come within a of an obstacle disc (on the paper's map, whose centre is the obstacle's,
    from any start within 3a of the disc), mu0 is instead the direction, among 360, whose first circle
    keeps the largest clearance to the obstacles and the map's edges (ties: the one nearest the
    outward direction). Before, such starts began by dithering into the obstacle: with exact positions
    the paper scene collided from 18 of 100 starts 2-15 px from the disc (all of them 2-6 px away),
    and with this rule from none."""
    P = np.asarray(start_px, dtype=float)
    ang = np.arctan2(P[..., 1] - scenario.map.height / 2, P[..., 0] - scenario.map.width / 2)
    if scenario.obstacles:
        a = float(units_to_px(scenario.controller.a))
        flat = np.atleast_1d(ang).astype(float).copy()
        pts = P.reshape(-1, 2)

        def obstacle_clearance(centres):  # (..., 2) circle centres -> the circle's clearance to the nearest disc, px
            return scenario.clearance_px(centres.reshape(-1, 2)).reshape(centres.shape[:-1]) - a

        c0 = pts - a * np.stack([np.cos(flat), np.sin(flat)], axis=-1)
        near = obstacle_clearance(c0) < a
        if near.any():
            th = np.linspace(0.0, 2 * np.pi, _N_DIRECTIONS, endpoint=False)
            cand = pts[near, None, :] - a * np.stack([np.cos(th), np.sin(th)], axis=-1)[None]  # (M, K, 2)
            w, h = float(scenario.map.width), float(scenario.map.height)
            edge = np.minimum.reduce([cand[..., 0] - a, w - cand[..., 0] - a, cand[..., 1] - a, h - cand[..., 1] - a])
            score = np.minimum(obstacle_clearance(cand), edge)
            best = score >= score.max(axis=1, keepdims=True) - 1e-9
            turn = np.abs(np.angle(np.exp(1j * (th[None, :] - flat[near, None]))))  # angular distance to outward
            flat[near] = th[np.argmin(np.where(best, turn, np.inf), axis=1)]
        ang = flat.reshape(np.shape(ang))
    return float(ang) if np.ndim(ang) == 0 else ang


STOPS = ("reach", "never")


def scene_events(scenario: Scenario, *, batched: bool = False, stop: str = "reach",
                 lost_px: float | None = None) -> list[Event]:
    """Events on the **true** position (state entries 0, 1; units): ``collided`` (inside an
    obstacle disc; terminal), ``reached`` (inside the source disc; terminal with ``stop="reach"``,
    recorded only with ``"never"``) and, with ``lost_px``, ``lost`` (terminal: the robot is more
    than ``lost_px`` outside the map, where the camera cannot see it)."""
    sx, sy = px_to_units(scenario.source.center)
    rs2 = (scenario.source.radius / PX_PER_UNIT) ** 2
    sx, sy = float(sx), float(sy)
    term = stop == "reach"
    discs = [(float(o.center[0]) / PX_PER_UNIT, float(o.center[1]) / PX_PER_UNIT, (o.radius / PX_PER_UNIT) ** 2)
             for o in scenario.obstacles]
    if batched and len(discs) == 1:
        ((ox, oy, ro2),) = discs
        return [Event("collided", lambda X, t, j: (X[:, 0] - ox) ** 2 + (X[:, 1] - oy) ** 2 <= ro2),
                Event("reached", lambda X, t, j: (X[:, 0] - sx) ** 2 + (X[:, 1] - sy) ** 2 <= rs2, terminal=term)]
    if batched:
        def hit_b(X, t, j):
            out = np.zeros(X.shape[0], dtype=bool)
            for ox, oy, ro2 in discs:
                out |= (X[:, 0] - ox) ** 2 + (X[:, 1] - oy) ** 2 <= ro2
            return out

        return [Event("collided", hit_b),
                Event("reached", lambda X, t, j: (X[:, 0] - sx) ** 2 + (X[:, 1] - sy) ** 2 <= rs2, terminal=term)]
    if len(discs) == 1:
        ((ox, oy, ro2),) = discs
        hit = lambda x, t, j: (x[0] - ox) ** 2 + (x[1] - oy) ** 2 <= ro2  # noqa: E731
    else:
        def hit(x, t, j):
            return any((x[0] - ox) ** 2 + (x[1] - oy) ** 2 <= ro2 for ox, oy, ro2 in discs)
    evs = [Event("collided", hit),
           Event("reached", lambda x, t, j: (x[0] - sx) ** 2 + (x[1] - sy) ** 2 <= rs2, terminal=term)]
    if lost_px is not None:
        m = float(lost_px) / PX_PER_UNIT
        w, h = scenario.map.width / PX_PER_UNIT, scenario.map.height / PX_PER_UNIT
        evs.append(Event("lost", lambda x, t, j: x[0] < -m or x[1] < -m or x[0] > w + m or x[1] > h + m))
    return evs
