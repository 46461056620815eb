"""Theorem 1 of the paper, measured: safety for all (t, j), practical convergence, the error bound eps*
and the order of the quantifiers (a, then omega, then eps).

* :func:`check_run` gathers, for one run, the clearance certificate over the whole hybrid arc
  (:meth:`sourceseek.closedloop.simulate.SimulationResult.clearance_certificate`) and the settling of
  the dither-averaged position (:meth:`~sourceseek.closedloop.simulate.SimulationResult.settling`).
* :func:`epsilon_star_study`: a perception error of size exactly eps
  (:class:`sourceseek.control.BoundedErrorMeasurement`: random, or adversarial toward the obstacle /
  away from the source) in the paper's loop (eq. 12, a frame every integration step), swept upward per
  start until the run fails, then bisected; eps* is the largest size that passed. A run passes when it
  never collides (clearance bound between grid points > 0) and converges practically: the
  dither-averaged position is inside the source disc from some time on until the horizon (the run
  goes on after the first entry, ``stop="never"``).
* :func:`a_omega_sweep`: for each dither amplitude a, the smallest omega on a ladder for which every
  start reaches with no collision (exact positions, batched): the theorem picks a first, then omega.

Distances in map px, times in s; a and omega in controller units (1 unit = 100 px) and rad/s.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from typing import Any, Callable, Sequence


from ..units import units_to_px
from ..world.scenario import Scenario, paper_scenario

__all__ = ["check_run", "EpsResult", "epsilon_star_study", "eps_table_markdown", "a_omega_sweep",
           "a_omega_table_markdown", "DEFAULT_EPS_STARTS", "DEFAULT_EPS_LADDER"]

DEFAULT_EPS_STARTS = ((25.0, 5.0), (8.0, 30.0), (10.0, 30.5), (10.0, 30.0), (25.0, 55.0), (60.0, 50.0))
DEFAULT_EPS_LADDER = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


def check_run(result) -> dict[str, Any]:
    """Theorem-1 quantities of a :class:`~sourceseek.closedloop.simulate.SimulationResult`."""
    cert = result.clearance_certificate()
    return {**cert, **result.settling(), "reached": result.reached, "collided": result.collided,
            "time_to_source_s": result.time_to_source_s, "jumps": result.jumps}


@dataclass(frozen=True)
class EpsResult:
    """One (start, error kind): eps* (largest passing size, px), the first failing size and why."""

    start_px: tuple[float, float]
    kind: str
    eps_star_px: float | None
    first_fail_px: float | None
    fail_cause: str | None
    evaluated: tuple[tuple[float, str], ...]  # (eps, outcome) in evaluation order
    min_clearance_at_eps_star_px: float | None


def _eps_run(scenario_toml: str, start, kind: str, eps: float, t_final: float, loop: str, rate_hz: float,
             seed: int) -> tuple[str, float]:
    import tomllib

    from ..closedloop.simulate import simulate
    from ..control import BoundedErrorMeasurement, LoopConfig

    sc = Scenario.from_dict(tomllib.loads(scenario_toml), origin="eps* study")
    m = BoundedErrorMeasurement(eps_px=eps, kind=kind, obstacle_center_px=sc.obstacle.center,
                                source_center_px=sc.source.center, seed=seed, rate_hz=rate_hz or None,
                                loop=LoopConfig.from_preset(loop))
    r = simulate(sc, measurement=m, start_px=tuple(start), t_final=t_final, lost_px=10.0, stop="never")
    cert = r.clearance_certificate()
    c = cert["min_clearance_between_steps_px"]
    if r.collided or c <= 0:
        return "collided", c
    if r.solution.event == "lost":
        return "lost", c
    if r.settling()["settle_time_s"] is None:
        return ("entered, did not settle" if r.reached else "not reached"), c
    return "ok", c


def _eps_search(scenario_toml, start, kind, ladder, bisections, t_final, loop, rate_hz, seed) -> EpsResult:
    evaluated = []
    best, best_clear, fail, cause = None, None, None, None
    for eps in ladder:
        out, clear = _eps_run(scenario_toml, start, kind, eps, t_final, loop, rate_hz, seed)
        evaluated.append((eps, out))
        if out == "ok":
            best, best_clear = eps, clear
        else:
            fail, cause = eps, out
            break
    if fail is not None:
        lo = best if best is not None else 0.0
        hi = fail
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            out, clear = _eps_run(scenario_toml, start, kind, mid, t_final, loop, rate_hz, seed)
            evaluated.append((mid, out))
            if out == "ok":
                lo, best, best_clear = mid, mid, clear
            else:
                hi, fail, cause = mid, mid, out
    return EpsResult(tuple(start), kind, best, fail, cause, tuple(evaluated), best_clear)


def epsilon_star_study(*, scenario: Scenario | None = None, starts=DEFAULT_EPS_STARTS,
                       kinds: Sequence[str] = ("random", "toward_obstacle", "away_from_source"),
                       ladder: Sequence[float] = DEFAULT_EPS_LADDER, bisections: int = 2, t_final: float = 60.0,
                       loop: str = "paper", rate_hz: float = 0.0, seed: int = 0, workers: int | None = None,
                       log: Callable[[str], None] | None = None) -> list[EpsResult]:
    """eps* per (start, kind): the ladder upward until the first failure (a collision, or no settling of
    the dither-averaged position in the source disc by ``t_final``), then ``bisections`` halvings of
    the bracket. Default loop: the paper's (eq. 12), a frame every integration step (``rate_hz`` 0)."""
    sc = scenario or paper_scenario()
    for i, p in enumerate(starts):
        sc.validate_start(p, f"starts[{i}]")
    toml = sc.to_toml()
    tasks = [(toml, tuple(s), k, tuple(ladder), int(bisections), float(t_final), loop, float(rate_hz), int(seed))
             for s in starts for k in kinds]
    n = workers or os.cpu_count() or 1
    out: list[EpsResult] = []
    if n == 1:
        for t in tasks:
            out.append(_eps_search(*t))
            if log:
                log(_eps_line(out[-1]))
        return out
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as ex:
        for r in ex.map(_eps_search_star, tasks):
            out.append(r)
            if log:
                log(_eps_line(r))
    return out


def _eps_search_star(args):
    return _eps_search(*args)


def _eps_line(r: EpsResult) -> str:
    es = "none" if r.eps_star_px is None else f"{r.eps_star_px:.3g} px"
    ff = "" if r.first_fail_px is None else f", fails at {r.first_fail_px:.3g} px ({r.fail_cause})"
    return f"start {r.start_px} {r.kind}: eps* {es}{ff}"


def eps_table_markdown(results: Sequence[EpsResult], measured: dict[str, float] | None = None) -> str:
    """Markdown: rows = starts, columns = error kinds, cells = eps* (first failure, cause); plus the
    detectors' measured errors (``measured``: label -> px) for the margin."""
    kinds = list(dict.fromkeys(r.kind for r in results))
    starts = list(dict.fromkeys(r.start_px for r in results))
    cell = {(r.start_px, r.kind): r for r in results}
    lines = ["| start (px) | " + " | ".join(f"eps* {k.replace('_', ' ')}" for k in kinds) + " |",
             "|---|" + "---|" * len(kinds)]
    for s in starts:
        row = [f"({s[0]:g}, {s[1]:g})"]
        for k in kinds:
            r = cell.get((s, k))
            if r is None:
                row.append("-")
                continue
            es = "< " + f"{r.first_fail_px:.3g}" if r.eps_star_px is None else f"{r.eps_star_px:.3g}"
            ff = f" (fails at {r.first_fail_px:.3g}: {r.fail_cause})" if r.first_fail_px is not None else \
                f" (passed every size up to {max(e for e, _ in r.evaluated):g})"
            row.append(es + ff)
        lines.append("| " + " | ".join(row) + " |")
    for k in kinds:
        vals = [cell[(s, k)].eps_star_px for s in starts if (s, k) in cell]
        if vals and all(v is not None for v in vals):
            lines.append(f"\nSmallest eps* over the starts, {k.replace('_', ' ')}: {min(vals):.3g} px.")
    if measured:
        lines.append("\nMeasured perception errors for comparison: " +
                     "; ".join(f"{k} {v:.3g} px" for k, v in measured.items()) + ".")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ a and omega


def _a_omega_cell(scenario_toml: str, a: float, omega: float, start, t_final: float, steps_per_period: int):
    import tomllib

    from ..closedloop.simulate import simulate

    sc = Scenario.from_dict(tomllib.loads(scenario_toml), origin="a-omega sweep")
    period = 2 * math.pi / omega
    dt = min(sc.sim.dt, period / steps_per_period)
    sc = replace(sc, controller=replace(sc.controller, a=a, omega=omega),
                 sim=replace(sc.sim, dt=dt, t_final=t_final))
    r = simulate(sc, start_px=tuple(start), lost_px=10.0, zeno_rate=None)
    return {"a": a, "omega": omega, "start_px": list(start), "dt": dt, "reached": bool(r.reached),
            "collided": bool(r.collided), "time_to_source_s": r.time_to_source_s,
            "min_clearance_px": r.min_clearance_px, "termination": r.solution.event or r.solution.termination.value}


def _a_omega_star(args):
    return _a_omega_cell(*args)


A_OMEGA_STARTS = ((25.0, 5.0), (8.0, 30.0), (60.0, 50.0))


def a_omega_sweep(*, scenario: Scenario | None = None, a_values=(0.02, 0.035, 0.05),
                  omega_ladder=(5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0), starts=A_OMEGA_STARTS,
                  t_final: float = 60.0, steps_per_period: int = 40, workers: int | None = None) -> dict[str, Any]:
    """For each a (units) and each omega of the ladder, every start with exact positions (dt =
    min(sim.dt, period / steps_per_period)); ``omega_star`` per a is the smallest omega from which
    every larger omega on the ladder succeeds (every start reaches, none collides; None: none does)."""
    sc = scenario or paper_scenario()
    toml = sc.to_toml()
    tasks = [(toml, float(a), float(w), tuple(st), float(t_final), int(steps_per_period))
             for a in a_values for w in omega_ladder for st in starts]
    n = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    if n == 1:
        runs = [_a_omega_star(t) for t in tasks]
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as ex:
            runs = list(ex.map(_a_omega_star, tasks))
    cells = []
    for a in a_values:
        for w in omega_ladder:
            rr = [r for r in runs if r["a"] == float(a) and r["omega"] == float(w)]
            times = [r["time_to_source_s"] for r in rr if r["reached"]]
            cells.append({"a": float(a), "omega": float(w), "dt": rr[0]["dt"], "n": len(rr),
                          "reached": sum(r["reached"] for r in rr), "collided": sum(r["collided"] for r in rr),
                          "ok": all(r["reached"] and not r["collided"] for r in rr),
                          "worst_time_s": max(times) if times else None,
                          "min_clearance_px": min(r["min_clearance_px"] for r in rr)})
    star = {}
    for a in a_values:
        w_star = None
        for c in sorted((c for c in cells if c["a"] == float(a)), key=lambda c: -c["omega"]):
            if not c["ok"]:
                break
            w_star = c["omega"]
        star[float(a)] = w_star
    return {"cells": cells, "runs": runs, "omega_star": star, "wall_s": time.perf_counter() - t0,
            "starts": [list(s) for s in starts], "t_final": t_final}


def a_omega_table_markdown(res: dict[str, Any]) -> str:
    cells = res["cells"]
    omegas = sorted({c["omega"] for c in cells})
    a_values = sorted({c["a"] for c in cells})
    lines = ["| a (px) | " + " | ".join(f"omega {w:g}" for w in omegas) + " | omega* |",
             "|---|" + "---|" * (len(omegas) + 1)]
    for a in a_values:
        row = [f"{float(units_to_px(a)):g}"]  # a in controller units, the table in px
        for w in omegas:
            c = next(c for c in cells if c["a"] == a and c["omega"] == w)
            row.append(("OK" if c["ok"] else "fail") + f" {c['reached']}/{c['n']}" +
                       (f", {c['collided']} coll." if c["collided"] else ""))
        ws = res["omega_star"].get(a)
        row.append("none" if ws is None else f"{ws:g}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def eps_results_to_json(results: Sequence[EpsResult]) -> list[dict]:
    return [asdict(r) for r in results]
