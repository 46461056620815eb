"""Robot positions for datasets: uniform over the free map, and along trajectories.

All positions are in map pixels. A position is *free* when the robot's whole label box
(the sprite extent, :attr:`SpriteGeometry.box_wh`) lies inside the map and the sprite's
footprint does not touch any obstacle disc (centre distance > obstacle radius + half the
sprite's length). The source region is free (the robot ends there).

Trajectories: the world package must not import the controller, so a caller with real
closed-loop trajectories passes them as ``trajectory_points`` (an (N, 2) array in px). By
default :func:`random_trajectories` generates a stand-in: smooth random paths from random
free starts toward the source region, steered around the obstacle by a potential field
(attraction to the source, a repulsive ring around each obstacle) plus a slowly varying
random heading perturbation, with a superimposed circular dither of random amplitude
0..5 px (the paper's a = 0.05 units = 5 px) at ~20 points per dither period. Points are
spaced ~0.5 px along the path. This is *not* the hybrid controller; it only mimics where the
robot spends its time (dense near the source, sweeping around the obstacle).
"""

from __future__ import annotations

import math

import numpy as np

from .. import config
from .disturbances import is_whole_number
from .render import SpriteGeometry
from .scenario import Scenario, ScenarioError, point_to_diamond_distance_px

__all__ = ["is_free", "free_map_positions", "random_trajectories", "sample_positions", "random_starts"]


def _margins(scenario: Scenario) -> tuple[float, float, float]:
    g = SpriteGeometry(float(scenario.robot.size_px))
    bw, bh = g.box_wh
    return bw / 2.0, bh / 2.0, bw / 2.0


def is_free(scenario: Scenario, points) -> np.ndarray:
    """Boolean mask over (N, 2) points (px): label box inside the map and clear of every obstacle."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    mx, my, reach = _margins(scenario)
    W, H = scenario.map.width, scenario.map.height
    inside = (p[:, 0] >= mx) & (p[:, 0] <= W - mx) & (p[:, 1] >= my) & (p[:, 1] <= H - my)
    clear = np.ones(p.shape[0], dtype=bool)
    for o in scenario.obstacles:
        clear &= np.hypot(p[:, 0] - o.center[0], p[:, 1] - o.center[1]) > o.radius + reach
    return inside & clear & np.all(np.isfinite(p), axis=1)


def free_map_positions(scenario: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` positions (px) uniform over the free map (rejection sampling)."""
    n = int(n)
    mx, my, _ = _margins(scenario)
    W, H = scenario.map.width, scenario.map.height
    if W <= 2 * mx or H <= 2 * my:
        raise ScenarioError("robot.size_px", f"the robot sprite ({2 * mx:g} x {2 * my:g} px) does not fit the "
                            f"{W:g} x {H:g} px map", "use a smaller robot.size_px or a larger map")
    out = np.empty((0, 2))
    tries = 0
    while len(out) < n:
        m = max(16, 2 * (n - len(out)))
        cand = np.column_stack([rng.uniform(mx, W - mx, m), rng.uniform(my, H - my, m)])
        out = np.vstack([out, cand[is_free(scenario, cand)]])
        tries += 1
        if tries > 1000:
            raise ScenarioError("obstacle", "could not find free positions in the map",
                                "shrink the obstacle or the robot")
    return out[:n]


def random_trajectories(scenario: Scenario, n_points: int, rng: np.random.Generator, *,
                        step_px: float = 0.5, max_steps_per_path: int = 600) -> np.ndarray:
    """``n_points`` positions (px) along smooth random paths toward the source (see module doc)."""
    n_points = int(n_points)
    if n_points <= 0:
        return np.empty((0, 2))
    sx, sy = scenario.source.center
    discs = [(o.center, o.radius) for o in scenario.obstacles]
    pts: list[np.ndarray] = []
    total = 0
    guard = 0
    while total < n_points:
        guard += 1
        if guard > 10 * n_points + 100:
            break
        p = free_map_positions(scenario, 1, rng)[0].copy()
        dither_a = rng.uniform(0.0, 5.0)
        dither_phase = rng.uniform(0, 2 * math.pi)
        wander = rng.uniform(0, 2 * math.pi)
        path = []
        for _ in range(max_steps_per_path):
            to_src = np.array([sx, sy]) - p
            dist_src = float(np.hypot(*to_src))
            att = to_src / max(dist_src, 1e-9)
            rep = np.zeros(2)
            tang = np.zeros(2)
            for (ox, oy), ro in discs:
                d_obs = p - np.array([ox, oy])
                r = float(np.hypot(*d_obs))
                rep = rep + d_obs / max(r, 1e-9) * (3.0 * ro / max(r - ro, 0.5)) ** 2 * 0.15
                # tangential push so paths go around the obstacle rather than stall in front of it
                tg = np.array([-d_obs[1], d_obs[0]]) / max(r, 1e-9)
                if np.dot(tg, att) < 0:
                    tg = -tg
                tang = tang + tg * (0.6 * math.exp(-max(r - ro, 0.0) / (2.0 * ro)))
            wander += rng.normal(0.0, 0.25)
            v = att + rep + tang + 0.5 * np.array([math.cos(wander), math.sin(wander)])
            p = p + step_px * v / max(float(np.hypot(*v)), 1e-9)
            dither_phase += 2 * math.pi / 20.0
            q = p + dither_a * np.array([math.cos(dither_phase), math.sin(dither_phase)])
            path.append(q)
            if dist_src < scenario.source.radius * rng.uniform(0.2, 1.0):
                # linger near the source, as the real robot does
                for _k in range(int(rng.integers(5, 40))):
                    dither_phase += 2 * math.pi / 20.0
                    path.append(p + dither_a * np.array([math.cos(dither_phase), math.sin(dither_phase)]))
                break
        arr = np.asarray(path)
        arr = arr[is_free(scenario, arr)] if len(arr) else arr
        if len(arr):
            pts.append(arr)
            total += len(arr)
    allp = np.vstack(pts) if pts else np.empty((0, 2))
    if len(allp) < n_points:
        raise ScenarioError("trajectory", "could not generate enough free trajectory points",
                            "check the scene geometry or pass trajectory_points")
    # take points spread along all paths, not just the first path's
    idx = rng.choice(len(allp), size=n_points, replace=False)
    return allp[np.sort(idx)]


def sample_positions(scenario: Scenario, n: int, *, seed: int = 0, trajectory_fraction: float = 0.3,
                     trajectory_points=None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` robot positions (px) and their kinds (``"free"`` / ``"trajectory"``), in random order.

    ``round(n * trajectory_fraction)`` come from trajectories: drawn (with replacement) from
    ``trajectory_points`` when given (points that are not free are dropped; an error if none
    is left), else from :func:`random_trajectories`; the rest are uniform on the free map.
    ``trajectory_points`` with ``trajectory_fraction`` 0 are refused (none would be used); with a
    fraction > 0 and so small an ``n`` that ``round(n * trajectory_fraction)`` is 0, none is drawn."""
    if not is_whole_number(n) or n < 1:
        raise ScenarioError("n", f"must be a positive integer, got {n!r}", "ask for at least one position")
    f = config.check_number("trajectory_fraction", trajectory_fraction)  # a bool or a text is no share
    if not 0.0 <= f <= 1.0:
        raise ScenarioError("trajectory_fraction", f"must be in [0, 1], got {trajectory_fraction!r}",
                            "use e.g. 0.3")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5A4D])
    n = int(n)
    n_traj = int(round(n * f))
    tp = None
    if trajectory_points is not None:  # checked whenever given, used where positions come from trajectories
        try:
            tp = np.asarray(trajectory_points, dtype=float)
            got = f"shape {tp.shape}"
        except (TypeError, ValueError):
            tp, got = np.empty(0), f"{trajectory_points!r:.60}"
        if tp.ndim != 2 or tp.shape[1] != 2:
            raise ScenarioError("trajectory_points", f"expected an (N, 2) array of px positions, got {got}",
                                "pass positions as rows (x, y)")
        if f == 0.0:
            raise ScenarioError("trajectory_points", "given with trajectory_fraction 0, so no position would be "
                                "drawn from them", "give a trajectory_fraction > 0 (e.g. 0.3) to use them, or leave "
                                "the trajectory points out")
        tp = tp[is_free(scenario, tp)]
        if len(tp) == 0:
            raise ScenarioError("trajectory_points", "no point is inside the free map",
                                "pass trajectory points in map pixels, inside the map and off the obstacle")
    if n_traj and tp is not None:
        traj = tp[rng.integers(0, len(tp), n_traj)]
    else:
        traj = random_trajectories(scenario, n_traj, rng)
    free = free_map_positions(scenario, n - n_traj, rng)
    pos = np.vstack([free, traj]) if n_traj else free
    kinds = np.array(["free"] * (n - n_traj) + ["trajectory"] * n_traj)
    order = rng.permutation(n)
    return pos[order], kinds[order]


def random_starts(scenario: Scenario, n: int, *, seed: int = 0, min_gap_px: float = 10.0,
                  border_px: float = 0.0, max_tries: int = 1000) -> np.ndarray:
    """``n`` uniform random starts (px, (n, 2)) on the map, each at least ``min_gap_px``
    outside every covering diamond and outside the source region (and ``border_px`` from
    the map's edge). Bad options raise :class:`~sourceseek.errors.ConfigError` (also a ValueError) naming them."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ScenarioError("n", f"must be an integer >= 1, got {n!r}", "ask for at least one start")
    min_gap_px = config.check_nonneg("min_gap_px", min_gap_px)  # NaN or < 0 let starts into the obstacles
    border_px = config.check_nonneg("border_px", border_px)
    m = scenario.map
    if 2.0 * border_px >= min(m.width, m.height):
        raise ScenarioError("border_px", f"{border_px:g} px from every edge leaves no room on the {m.width:g} x "
                            f"{m.height:g} px map", f"use a border below {min(m.width, m.height) / 2:g} px")
    rng = np.random.default_rng(seed)
    out: list[tuple[float, float]] = []
    for _ in range(max_tries):
        cand = rng.uniform([border_px, border_px], [m.width - border_px, m.height - border_px], size=(4 * n, 2))
        for x, y in cand:
            if any((d := point_to_diamond_distance_px((x, y), o.center, scenario.covering_radius_px(i))) < min_gap_px
                   or d <= 0.0 for i, o in enumerate(scenario.obstacles)):  # (0: inside; a start is never there)
                continue
            if math.hypot(x - scenario.source.center[0], y - scenario.source.center[1]) < scenario.source.radius + min_gap_px:
                continue
            out.append((float(x), float(y)))
            if len(out) == n:
                return np.asarray(out)
    raise ValueError(f"could not place {n} starts {min_gap_px} px away from the diamond and the source")
