"""Simulate a :class:`~sourceseek.world.scenario.Scenario` with the hybrid controller
(or the smooth baseline), with exact positions or any
:class:`~sourceseek.control.Measurement` (camera in the loop).

The scenario is in pixels; :func:`~sourceseek.closedloop.adapter.build_controller` converts it once
to controller units with :mod:`sourceseek.units`; results are reported back in pixels. Figures live in
:mod:`.figures`, the run's files in :mod:`.outputs` (both re-exported here).

    from sourceseek.world.scenario import paper_scenario
    from sourceseek.closedloop.simulate import simulate, write_outputs
    res = simulate(paper_scenario())
    res.summary()["reached"], write_outputs(res, "runs/paper")
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..config import check_nonneg
from ..control import Measurement, SeekerStats
from ..control.measurement import FrameLog
from ..hybrid import HybridSolution, solve
from ..hybrid.solution import dataframe
from ..limits import check_steps
from ..units import PX_PER_UNIT, px_to_units
from ..world.scenario import Scenario, ScenarioError
from .adapter import BASELINES, STOPS, build_controller, outward_mu_angle, scene_events  # noqa: F401 (re-exported)
from .figures import draw_obstacles, map_axes, plot_trajectory  # noqa: F401 (re-exported)
from .outputs import OUTPUTS, write_outputs  # noqa: F401 (re-exported)

__all__ = [
    "outward_mu_angle",
    "build_controller",
    "scene_events",
    "SimulationResult",
    "simulate",
    "write_outputs",
    "plot_trajectory",
    "map_axes",
    "draw_obstacles",
]

@dataclass
class SimulationResult:
    """One simulated run. ``solution`` is the hybrid arc in controller units; the
    properties give it in pixels. ``frames`` is the per-frame log of a sampled
    measurement (None for exact positions)."""

    scenario: Scenario
    baseline: str | None
    solution: HybridSolution
    stats: SeekerStats
    measurement: Measurement | None
    start_px: tuple[float, float]
    wall_s: float
    frames: FrameLog | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.solution.t

    @property
    def position_px(self) -> np.ndarray:
        """True robot position (K, 2), px."""
        return self.solution.x[:, 0:2] * PX_PER_UNIT

    @property
    def n_obstacles(self) -> int:
        return self.scenario.n_obstacles

    @property
    def p_hat_px(self) -> np.ndarray | None:
        """The controller's position estimate (K, 2), px (None for exact positions)."""
        ih = 4 + self.n_obstacles
        return self.solution.x[:, ih:ih + 2] * PX_PER_UNIT if self.solution.x.shape[1] >= ih + 2 else None

    @property
    def modes(self) -> np.ndarray:
        """Logic modes (K, M), one column per obstacle (0 for the smooth baseline)."""
        return self.solution.x[:, 4:4 + self.n_obstacles].astype(int)

    @property
    def q(self) -> np.ndarray:
        """The logic mode (K,) with one obstacle; with several, the mode of the obstacle nearest
        to the robot at each arc point (the one whose covering matters there; all of them: :attr:`modes`)."""
        if self.n_obstacles == 1:
            return self.solution.x[:, 4].astype(int)
        P = self.position_px
        d = np.stack([np.hypot(P[:, 0] - o.center[0], P[:, 1] - o.center[1]) - o.radius
                      for o in self.scenario.obstacles], axis=1)
        return self.modes[np.arange(P.shape[0]), np.argmin(d, axis=1)]

    @property
    def jumps_per_obstacle(self) -> list[int]:
        """Mode switches of each obstacle's q_i (their sum is :attr:`jumps`)."""
        m = self.modes
        return [int(np.count_nonzero(np.diff(m[:, i]))) for i in range(m.shape[1])]

    @property
    def mu(self) -> np.ndarray:
        return self.solution.x[:, 2:4]

    @property
    def reached(self) -> bool:
        """The true position entered the source disc (at any time of the run)."""
        return "reached" in self.solution.event_times

    @property
    def collided(self) -> bool:
        return self.solution.event == "collided" or self.min_clearance_px <= 0.0

    @property
    def time_to_source_s(self) -> float | None:
        """Time of the first entry into the source disc (s)."""
        return float(self.solution.event_times["reached"]) if self.reached else None

    def averaged_position_px(self) -> tuple[np.ndarray, np.ndarray]:
        """The dither-averaged true position: the mean of p over the last dither period 2 pi / omega,
        ``(t, P_bar)`` for the arc points with t >= t0 + period (px)."""
        t = self.solution.t
        P = self.position_px
        period = 2.0 * math.pi / float(self.scenario.controller.omega)
        inc = 0.5 * (P[1:] + P[:-1]) * np.diff(t)[:, None]
        C = np.vstack([np.zeros((1, 2)), np.cumsum(inc, axis=0)])
        keep = t >= t[0] + period - 1e-12
        tk = t[keep]
        back = np.column_stack([np.interp(tk - period, t, C[:, i]) for i in range(2)])
        return tk, (C[keep] - back) / period

    def settling(self, *, window_s: float = 10.0) -> dict[str, Any]:
        """Practical convergence: ``settle_time_s``, the time from which the dither-averaged position
        stays inside the source disc until the end of the run (None if it is outside at the end);
        ``settled_radius_px``, the largest distance of the averaged position from the source centre
        over the last ``window_s`` seconds of the run (at most the time since settling): the radius it
        settles within; ``settled_for_s``, how long it was observed to stay; ``final_avg_distance_px``."""
        tk, Pb = self.averaged_position_px()
        out: dict[str, Any] = {"settle_time_s": None, "settled_radius_px": None, "settled_for_s": 0.0,
                               "final_avg_distance_px": None}
        if tk.size == 0:
            return out
        d = np.hypot(*(Pb - np.asarray(self.scenario.source.center)).T)
        out["final_avg_distance_px"] = float(d[-1])
        inside = d <= self.scenario.source.radius
        if not inside[-1]:
            return out
        outside = np.flatnonzero(~inside)
        k = int(outside[-1]) + 1 if outside.size else 0
        out["settle_time_s"] = float(tk[k])
        tail = tk >= max(tk[k], tk[-1] - window_s)
        out["settled_radius_px"] = float(d[tail].max())
        out["settled_for_s"] = float(tk[-1] - tk[k])
        return out

    def clearance_certificate(self) -> dict[str, Any]:
        """Safety over the whole hybrid arc (Theorem 1 ii), px. At every arc point, both sides of every
        jump included, the clearance c (distance to the nearest obstacle's edge) is known; between grid points
        the robot moves at most l_i = max |u| * dt_i over the step, with |u| = sqrt((a omega)^2 + (2k V_q / a)^2)
        (u = a omega R mu - (2k/a) V mu, R mu ⊥ mu) taken at the controller's position input at both ends
        of the step (exact: p_i, p_i+1; held: p_hat_i; dead-reckoned: p_hat_i and its value just before the
        next frame; with several obstacles the global bound V <= v_max), so every point of the step has
        clearance >= (c_i + c_i+1 - l_i) / 2.
        ``chord_within_bound`` checks l_i against the step's actual displacement."""
        sol = self.solution
        X = sol.x
        P = self.position_px
        c = self.clearance_px
        par = self.scenario.controller
        multi = self.n_obstacles > 1
        seeker = None if multi else build_controller(self.scenario, baseline=self.baseline)
        q = X[:, 4]
        if self.p_hat_px is not None:
            # the controller's input over step i runs from p_hat_i to its value just before the next frame
            # resets it: held (ZOH) or p_hat_i + G (p_i+1 - p_i) (dead reckoning with odometry G)
            ih = 4 + self.n_obstacles
            H = X[:, ih:ih + 2]
            loop = self.measurement.loop if self.measurement is not None else None
            if loop is not None and loop.between_frames == "dead_reckoning":
                th = math.radians(loop.odometry_heading_error_deg)
                G = loop.odometry_scale * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
                end = H[:-1] + (X[1:, 0:2] - X[:-1, 0:2]) @ G.T
            else:
                end = H[:-1]
        else:
            H = X[:, 0:2]
            end = X[1:, 0:2]

        def speed(pts, qq):
            if multi:  # several obstacles: the global bound V <= v_max (valid, looser)
                V = np.full(len(pts), par.v_max)
            elif seeker.hybrid:
                V = np.where(qq == 1.0, seeker.V(1, pts[:, 0], pts[:, 1]), seeker.V(2, pts[:, 0], pts[:, 1]))
            else:
                V = seeker.V(0, pts[:, 0], pts[:, 1])
            return np.hypot(par.a * par.omega, 2.0 * par.k * V / par.a) * PX_PER_UNIT

        sp0 = speed(H, q)
        sp1 = speed(end, q[:-1]) if len(end) else np.array([])
        dtk = np.diff(sol.t)
        ell = np.maximum(sp0[:-1], sp1) * dtk
        speed_all = np.concatenate([sp0, sp1])
        chord = np.hypot(*(P[1:] - P[:-1]).T)
        between = 0.5 * (c[:-1] + c[1:] - ell) if ell.size else np.array([c.min()])
        jumps = np.flatnonzero(np.diff(sol.j) > 0)
        at_jumps = np.concatenate([c[jumps], c[jumps + 1]]) if jumps.size else np.array([])
        return {
            "min_clearance_grid_px": float(c.min()),
            "min_clearance_between_steps_px": float(min(between.min(), c.min())),
            "min_clearance_at_jumps_px": float(at_jumps.min()) if at_jumps.size else None,
            "max_speed_px_per_s": float(speed_all.max()),
            "max_step_motion_bound_px": float(ell.max()) if ell.size else 0.0,
            "chord_within_bound": bool(np.all(chord <= ell * (1 + 1e-9) + 1e-12)),
        }

    @property
    def clearance_px(self) -> np.ndarray:
        """Distance (px) from the robot to the nearest obstacle's edge at each arc point (< 0 inside)."""
        if self.n_obstacles > 1:
            return self.scenario.clearance_px(self.position_px)
        o = np.asarray(self.scenario.obstacle.center)
        return np.hypot(*(self.position_px - o).T) - self.scenario.obstacle.radius

    @property
    def min_clearance_px(self) -> float:
        return float(self.clearance_px.min())

    @property
    def jumps(self) -> int:
        """Mode switches q -> 3 - q (frames are not jumps)."""
        return self.solution.n_jumps

    @property
    def left_map(self) -> bool:
        P = self.position_px
        m = self.scenario.map
        return bool(np.any((P[:, 0] < 0) | (P[:, 0] > m.width) | (P[:, 1] < 0) | (P[:, 1] > m.height)))

    def to_dict(self) -> dict[str, np.ndarray]:
        """The arc as columns (times s, positions px): t, j, x_px, y_px, q, mu_1, mu_2,
        clearance_px, and p_hat_x_px, p_hat_y_px for a sampled measurement."""
        P = self.position_px
        out = {"t": self.t, "j": self.solution.j, "x_px": P[:, 0], "y_px": P[:, 1], "q": self.q,
               "mu_1": self.mu[:, 0], "mu_2": self.mu[:, 1], "clearance_px": self.clearance_px}
        ph = self.p_hat_px
        if ph is not None:
            out["p_hat_x_px"], out["p_hat_y_px"] = ph[:, 0], ph[:, 1]
        return out

    def to_pandas(self):
        """The arc (:meth:`to_dict`) as a ``pandas.DataFrame`` (pandas is optional)."""
        return dataframe(self.to_dict(), "SimulationResult")

    def plot(self, ax=None, *, title: str | None = None):
        """The run on the map (:func:`sourceseek.closedloop.figures.plot_trajectory`); returns the matplotlib Axes."""
        return plot_trajectory(self, ax, title=title)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (positions px, times s)."""
        sol = self.solution
        out: dict[str, Any] = {
            "reached": self.reached,
            "collided": self.collided,
            "time_to_source_s": self.time_to_source_s,
            "min_clearance_px": self.min_clearance_px,
            "jumps": self.jumps,
            "final_position_px": [float(v) for v in self.position_px[-1]],
            "start_px": [float(v) for v in self.start_px],
            "mu0_angle_rad": float(self.extra.get("mu_angle", 0.0)),
            "controller": "smooth" if self.baseline == "smooth" else "hybrid",
            "final_mode_q": int(self.q[-1]) if self.n_obstacles == 1 else [int(v) for v in self.modes[-1]],
            "termination": sol.event or sol.termination.value,
            "termination_message": sol.message,
            "t_end_s": sol.t_final,
            "steps": sol.n_steps,
            "dt_s": float(self.extra.get("dt", self.scenario.sim.dt)),
            "max_jump_rate_per_s": sol.max_jump_rate,
            "v_saturations": int(self.stats.v_saturated),
            "left_map": self.left_map,
            "warnings": list(sol.warnings),
            "wall_time_s": self.wall_s,
            "measurement": self.measurement.describe() if self.measurement is not None else {"kind": "exact"},
            "priority": self.scenario.controller.priority,
            "stop": self.extra.get("stop", "reach"),
            "lost": sol.event == "lost",
            "in_source_at_end": bool(self.scenario.source.contains(self.position_px[-1])),
        }
        if self.n_obstacles > 1:
            out["obstacles"] = self.n_obstacles
            out["jumps_per_obstacle"] = self.jumps_per_obstacle
        gr = self.scenario.guarantee_report()
        if not gr["met"]:
            out["guarantee_conditions"] = {k: v for k, v in gr.items() if k != "met"}
        out.update(self.settling())
        cert = self.clearance_certificate()
        out["min_clearance_between_steps_px"] = cert["min_clearance_between_steps_px"]
        out["min_clearance_at_jumps_px"] = cert["min_clearance_at_jumps_px"]
        out["clearance_certificate"] = cert
        if self.frames is not None:
            out["frames"] = self.frames.n_frames
            out["frames_without_estimate"] = self.frames.n_missed
            out["frames_gated"] = self.frames.n_gated
            out["frames_accepted"] = self.frames.n_accepted
            st = self.frames.error_stats()
            out["measurement_rmse_px"] = st["rmse_px"]
            out["measurement_p95_error_px"] = st["p95_px"]
            out["measurement_rmse_accepted_px"] = st["rmse_accepted_px"]
            out["measurement_p95_error_accepted_px"] = st["p95_accepted_px"]
            lat = np.asarray(self.frames.latency_s)
            out["mean_latency_ms"] = float(lat.mean() * 1e3) if lat.size else 0.0
        return out


def _rich_progress(t_end: float):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    prog = Progress(TextColumn("[bold]simulate"), BarColumn(), TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
                    TimeElapsedColumn(), TimeRemainingColumn(), transient=False)
    task = prog.add_task("sim", total=t_end)
    return prog, (lambda t: prog.update(task, completed=min(t, t_end)))


def simulate(
    scenario: Scenario,
    *,
    measurement: Measurement | None = None,
    baseline: str | None = None,
    progress: bool | Callable[[float], None] = False,
    start_px=None,
    mu_angle: float | None = None,
    dt: float | None = None,
    t_final: float | None = None,
    zeno_rate: float | None = 100.0,
    stop: str = "reach",
    lost_px: float | None = None,
) -> SimulationResult:
    """Run ``scenario`` and return a :class:`SimulationResult`.

    measurement: None for exact positions, or any :class:`~sourceseek.control.Measurement`
    (noisy, sampled at a camera rate, or a frame callback). baseline: None (hybrid) or
    "smooth". progress: True for a rich progress bar, or a callable ``f(t_s)``.
    start_px, dt, t_final override the scenario (start validated against the scene).
    mu_angle: initial dither direction (radians); None = :func:`outward_mu_angle`.
    The run stops when the robot enters the obstacle disc (true position), at t_final, and with
    ``stop="reach"`` (default) when it first enters the source region; ``stop="never"`` runs on to
    t_final (practical convergence: see :meth:`SimulationResult.settling`). ``lost_px``: also stop
    when the robot is more than that far outside the map (for studies; None = never).
    """
    if stop not in STOPS:
        raise ScenarioError("stop", f"unknown stop rule {stop!r}", 'use "reach" or "never"')
    if lost_px is not None:  # NaN never stopped a run (every comparison false), a negative one stopped it on the map
        lost_px = check_nonneg("lost_px", lost_px)
    if start_px is not None:
        start_px = scenario.validate_start(start_px, "start_px")
    else:
        start_px = scenario.robot.start
    dt = float(scenario.sim.dt if dt is None else dt)
    t_final = float(scenario.sim.t_final if t_final is None else t_final)
    if not (math.isfinite(dt) and dt > 0):
        raise ScenarioError("dt", f"must be > 0, got {dt!r}", "use e.g. 1e-3 s")
    if not (math.isfinite(t_final) and t_final > 0):
        raise ScenarioError("t_final", f"must be > 0 s, got {t_final!r}", "use e.g. 60")
    # the step count and the memory of the stored solution, refused before the first step
    check_steps(t_final, dt, field="sim.dt" if t_final == scenario.sim.t_final else "t_final")
    seeker = build_controller(scenario, baseline=baseline)
    hds = seeker.build(measurement, dt=dt)
    if mu_angle is None:
        mu_angle = outward_mu_angle(scenario, start_px)
    x0 = hds.initial_state(px_to_units(start_px), mu_angle=mu_angle)
    prog = None
    cb = None
    if progress is True:
        prog, cb = _rich_progress(t_final)
        prog.start()
    elif callable(progress):
        cb = progress
    t0 = time.perf_counter()
    try:
        sol = solve(hds.system, x0, t_span=(0.0, t_final), dt=dt, j_max=scenario.sim.max_jumps,
                    priority=seeker.params.priority, events=scene_events(scenario, stop=stop, lost_px=lost_px),
                    zeno_rate=zeno_rate,
                    progress=cb)
    finally:
        if prog is not None:
            prog.stop()
    wall = time.perf_counter() - t0
    meas = hds.measurement
    frames = meas.log if (meas is not None and not meas.continuous) else None
    return SimulationResult(scenario=scenario, baseline=baseline, solution=sol, stats=hds.stats,
                            measurement=None if (meas is None or meas.continuous) else meas,
                            start_px=tuple(start_px), wall_s=wall, frames=frames,
                            extra={"dt": dt, "mu_angle": float(mu_angle), "stop": stop})

