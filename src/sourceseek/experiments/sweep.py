"""Sweeps of many starts with exact positions, advanced together by
:func:`sourceseek.hybrid.solve_batch`.

    from sourceseek.world.scenario import paper_scenario
    from sourceseek.experiments.sweep import random_starts, sweep_starts
    sc = paper_scenario()
    res = sweep_starts(sc, random_starts(sc, 200, seed=1))
    res.reach_fraction, res.failures()
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..closedloop.adapter import build_controller, outward_mu_angle, scene_events
from ..hybrid import BatchSolution, solve_batch
from ..units import PX_PER_UNIT, px_to_units
from ..world.sampling import random_starts  # noqa: F401  (lives in world: envs draws starts too)
from ..world.scenario import Scenario, ScenarioError

__all__ = ["random_starts", "sweep_starts", "SweepResult"]


@dataclass
class SweepResult:
    """Per-start outcome of a sweep (positions px, times s)."""

    starts_px: np.ndarray
    reached: np.ndarray
    collided: np.ndarray
    time_to_source_s: np.ndarray
    min_clearance_px: np.ndarray
    jumps: np.ndarray
    final_px: np.ndarray
    cause: list[str]
    batch: BatchSolution | list[BatchSolution]
    v_saturations: int
    wall_s: float
    robot_steps: int
    min_edge_px: np.ndarray | None = None
    """Smallest distance inside the map border over the run (px; < 0: left the camera's view)."""

    @property
    def left_map(self) -> np.ndarray:
        return self.min_edge_px < 0 if self.min_edge_px is not None else np.zeros(self.n, dtype=bool)

    @property
    def n(self) -> int:
        return int(self.reached.size)

    @property
    def reach_fraction(self) -> float:
        return float(np.mean(self.reached))

    def failures(self) -> list[dict[str, Any]]:
        """Starts that did not reach the source, each with its cause."""
        return [{"start_px": [float(v) for v in self.starts_px[i]], "cause": self.cause[i],
                 "final_px": [float(v) for v in self.final_px[i]], "jumps": int(self.jumps[i]),
                 "min_clearance_px": float(self.min_clearance_px[i])}
                for i in np.flatnonzero(~self.reached)]

    def summary(self) -> dict[str, Any]:
        t = self.time_to_source_s[self.reached]
        return {"starts": self.n, "reached": int(self.reached.sum()), "collided": int(self.collided.sum()),
                "reach_fraction": self.reach_fraction,
                "time_to_source_s_median": float(np.median(t)) if t.size else None,
                "time_to_source_s_max": float(np.max(t)) if t.size else None,
                "min_clearance_px": float(np.min(self.min_clearance_px)),
                "jumps_max": int(self.jumps.max()), "v_saturations": self.v_saturations,
                "left_map": int(self.left_map.sum()),
                "wall_s": self.wall_s, "robot_steps": self.robot_steps, "failures": self.failures()}


def sweep_starts(scenario: Scenario, starts_px, *, baseline: str | None = None, t_final: float | None = None,
                 dt: float | None = None, mu_angle=None, workers: int = 1, progress=None) -> SweepResult:
    """Run every start in ``starts_px`` ((N, 2), px) with exact positions, in one batch
    (or in ``workers`` processes, each advancing a contiguous share of the starts).
    ``mu_angle``: initial dither direction(s), radians; None = outward from the map centre
    (:func:`sourceseek.closedloop.simulate.outward_mu_angle`), as in ``simulate``."""
    import time

    S = np.asarray(starts_px, dtype=float)
    if S.ndim != 2 or S.shape[1] != 2:
        raise ValueError(f"starts_px must have shape (N, 2), got {S.shape}")
    for i, p in enumerate(S):
        scenario.validate_start(p, f"starts_px[{i}]")
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    workers = min(int(workers), S.shape[0])
    angles = outward_mu_angle(scenario, S) if mu_angle is None else np.broadcast_to(
        np.asarray(mu_angle, dtype=float), (S.shape[0],))
    if workers == 1:
        return _sweep_chunk(scenario, S, baseline, t_final, dt, angles, progress)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    chunks = np.array_split(S, workers)
    angle_chunks = np.array_split(np.asarray(angles), workers)
    t0 = time.perf_counter()
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        parts = list(ex.map(_sweep_chunk, [scenario] * workers, chunks, [baseline] * workers,
                            [t_final] * workers, [dt] * workers, angle_chunks))
    wall = time.perf_counter() - t0
    cat = lambda name: np.concatenate([getattr(r, name) for r in parts])  # noqa: E731
    return SweepResult(starts_px=S, reached=cat("reached"), collided=cat("collided"),
                       time_to_source_s=cat("time_to_source_s"), min_clearance_px=cat("min_clearance_px"),
                       jumps=cat("jumps"), final_px=cat("final_px"), cause=[c for r in parts for c in r.cause],
                       batch=[r.batch for r in parts], v_saturations=sum(r.v_saturations for r in parts),
                       wall_s=wall, robot_steps=sum(r.robot_steps for r in parts), min_edge_px=cat("min_edge_px"))


def _sweep_chunk(scenario, S, baseline, t_final, dt, mu_angle, progress=None) -> SweepResult:
    import time

    dt = float(scenario.sim.dt if dt is None else dt)
    t_final = float(scenario.sim.t_final if t_final is None else t_final)
    if not (dt > 0 and t_final > 0):
        raise ScenarioError("dt", "dt and t_final must be > 0", "use e.g. dt=1e-3, t_final=60")
    seeker = build_controller(scenario, baseline=baseline)
    hds = seeker.build_batch()
    X0 = hds.initial_state(px_to_units(S), mu_angle=mu_angle)
    discs = [(float(o.center[0]) / PX_PER_UNIT, float(o.center[1]) / PX_PER_UNIT, o.radius / PX_PER_UNIT)
             for o in scenario.obstacles]
    ox, oy, r_obs = discs[0]

    W, H = scenario.map.width / PX_PER_UNIT, scenario.map.height / PX_PER_UNIT

    def edge(X):  # distance inside the map's border (units; < 0 outside the map)
        m = np.minimum(X[:, 0], W - X[:, 0])
        np.minimum(m, X[:, 1], out=m)
        np.minimum(m, H - X[:, 1], out=m)
        return m

    def sq_dist(X):  # squared distance to the obstacle centre (units^2); sqrt taken once at the end
        dx = X[:, 0] - ox
        dx *= dx
        dy = X[:, 1] - oy
        dy *= dy
        dx += dy
        return dx

    def clear(X):  # distance to the nearest obstacle edge (units), several obstacles
        out = np.full(X.shape[0], np.inf)
        for cx, cy, cr in discs:
            np.minimum(out, np.hypot(X[:, 0] - cx, X[:, 1] - cy) - cr, out=out)
        return out

    track = {"sq_dist": (sq_dist, "min")} if len(discs) == 1 else {"clearance": (clear, "min")}
    t0 = time.perf_counter()
    b = solve_batch(hds.system, X0, t_span=(0.0, t_final), dt=dt, j_max=scenario.sim.max_jumps,
                    priority=seeker.params.priority, events=scene_events(scenario, batched=True),
                    track={**track, "edge": (edge, "min")}, keep_jump_times=True, progress=progress)
    wall = time.perf_counter() - t0
    reached = b.event == "reached"
    clearance = np.sqrt(b.tracked["sq_dist"]) - r_obs if len(discs) == 1 else b.tracked["clearance"]
    collided = (b.event == "collided") | (clearance <= 0)
    tts = np.where(reached, b.event_time, np.nan)
    causes = []
    for i in range(b.n):
        if reached[i]:
            causes.append("reached")
        elif b.event[i]:
            causes.append(str(b.event[i]))
        else:
            term = b.termination_of(i)
            causes.append("timeout (did not reach by t_final)" if term.value == "t_horizon" else term.value)
    return SweepResult(starts_px=S, reached=reached, collided=collided, time_to_source_s=tts,
                       min_clearance_px=clearance * PX_PER_UNIT, jumps=b.j_final.copy(),
                       final_px=b.x_final[:, :2] * PX_PER_UNIT, cause=causes, batch=b,
                       min_edge_px=b.tracked["edge"] * PX_PER_UNIT,
                       v_saturations=int(hds.stats.v_saturated), wall_s=wall, robot_steps=int(b.n_steps.sum()))


def find_stalling_start(scenario: Scenario, *, x_px: float, y_lo_px: float, y_hi_px: float,
                        baseline: str | None = "smooth", iters: int = 60, mu_angle: float | None = None,
                        dt: float | None = None, horizon_s: float | None = None) -> dict[str, Any]:
    """Bisect along the vertical segment x = ``x_px``, y in [y_lo_px, y_hi_px], for the
    start whose path splits between passing the obstacle above and below it: the
    stable manifold of the saddle that every smooth single-potential controller has
    behind an obstacle (the topological obstruction). Each trial runs (exact
    positions) until the robot passes the obstacle's x, or collides, or ``horizon_s``
    (default 1.5 x sim.t_final); the first trial that does none of these is returned,
    so the start found stalls for longer than ``horizon_s`` minus its approach time.

    Returns ``{"y_px", "above", "below", "iterations", "bracket_px"}``; the ends of the
    segment must pass on different sides (else ValueError)."""
    from ..hybrid import Event, solve

    dt = float(scenario.sim.dt if dt is None else dt)
    horizon = float(1.5 * scenario.sim.t_final if horizon_s is None else horizon_s)
    seeker = build_controller(scenario, baseline=baseline)
    ox, oy = (float(v) for v in px_to_units(scenario.obstacle.center))

    def side(y_px: float) -> str:
        p = scenario.validate_start((x_px, y_px), "start")
        hds = seeker.build(None, dt=dt)
        ang = outward_mu_angle(scenario, p) if mu_angle is None else mu_angle
        x0 = hds.initial_state(px_to_units(p), mu_angle=ang)
        evs = scene_events(scenario) + [Event("passed", lambda x, t, j: x[0] >= ox)]
        sol = solve(hds.system, x0, t_span=(0.0, horizon), dt=dt, j_max=scenario.sim.max_jumps,
                    priority=seeker.params.priority, events=evs, zeno_rate=None)
        if sol.event == "passed":
            return "above" if sol.x_final[1] < oy else "below"  # image y down: smaller y is above
        return sol.event or sol.termination.value

    lo, hi = float(y_lo_px), float(y_hi_px)
    s_lo, s_hi = side(lo), side(hi)
    if s_lo == s_hi or {s_lo, s_hi} - {"above", "below"}:
        raise ValueError(f"the ends of the segment pass on {s_lo!r} and {s_hi!r}; choose y_lo_px / y_hi_px "
                         "that pass the obstacle on different sides")
    it = 0
    for it in range(1, iters + 1):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        s = side(mid)
        if s == s_lo:
            lo = mid
        elif s == s_hi:
            hi = mid
        else:  # stalled for the whole horizon, or collided: that is the point we were looking for
            lo = hi = mid
            break
    return {"y_px": 0.5 * (lo + hi), s_lo: lo, s_hi: hi, "iterations": it, "bracket_px": hi - lo}
