"""Theorem 1, measured: safety over the whole arc, practical convergence, eps*, and a vs omega.

    python benchmarks/bench_theorem1.py --out runs/theorem1            # everything (eps* is the long part)
    python benchmarks/bench_theorem1.py --skip-eps --out runs/t1       # without the eps* study

Writes ``theorem1.json`` and ``theorem1.md`` (the tables) to --out and prints them with the wall and CPU
times. The eps* study runs in worker processes (default: one per core).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

from sourceseek.closedloop.simulate import simulate
from sourceseek.control import BoundedErrorMeasurement, LoopConfig
from sourceseek.experiments.theorem1 import (DEFAULT_EPS_STARTS, a_omega_sweep, a_omega_table_markdown,
                                             eps_results_to_json, eps_table_markdown, epsilon_star_study)
from sourceseek.io import atomic_write_text
from sourceseek.world.scenario import paper_scenario


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def safety_and_settling(starts) -> tuple[str, list[dict]]:
    """Per start, both priorities, exact and perceived (paper loop, 1 px random error every step)."""
    sc0 = paper_scenario()
    rows, out = [], []
    for pr in ("flow", "jump"):
        sc = dataclasses.replace(sc0, controller=dataclasses.replace(sc0.controller, priority=pr))
        for start in starts:
            for label, meas in (("exact", None), ("perceived, 1 px random", BoundedErrorMeasurement(
                    eps_px=1.0, kind="random", seed=0, loop=LoopConfig.from_preset("paper")))):
                r = simulate(sc, measurement=meas, start_px=start, stop="never", t_final=60.0)
                cert, st = r.clearance_certificate(), r.settling()
                d = {"priority": pr, "start_px": list(start), "positions": label, "jumps": r.jumps,
                     "time_to_source_s": r.time_to_source_s, **cert, **st}
                out.append(d)
                f = (lambda v, nd=2: "-" if v is None else f"{v:.{nd}f}")
                rows.append(f"| {pr} | ({start[0]:g}, {start[1]:g}) | {label} | {r.jumps} | "
                            f"{f(cert['min_clearance_grid_px'])} | {f(cert['min_clearance_between_steps_px'])} | "
                            f"{f(cert['min_clearance_at_jumps_px'])} | {f(cert['max_step_motion_bound_px'], 3)} | "
                            f"{f(r.time_to_source_s)} | {f(st['settle_time_s'])} | {f(st['settled_radius_px'])} |")
    head = ("| priority | start | positions | jumps | min clearance, grid (px) | between steps, bound (px) | "
            "at jumps (px) | max motion per step (px) | first entry (s) | settled from (s) | settled radius (px) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    return head + "\n" + "\n".join(rows), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/theorem1")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--skip-eps", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    report, data = [], {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "cpus": os.cpu_count()}

    t0, c0 = time.perf_counter(), _cpu()
    table, rows = safety_and_settling(DEFAULT_EPS_STARTS[:3])
    data["safety"] = rows
    report += ["## Safety for all (t, j) and practical convergence (stop = never, 60 s)", "", table, ""]
    data["safety_wall_s"] = time.perf_counter() - t0
    print(table, flush=True)

    t0, c0 = time.perf_counter(), _cpu()
    ao = a_omega_sweep(workers=a.workers)
    data["a_omega"] = ao
    data["a_omega_cpu_s"] = _cpu() - c0
    report += ["## a and omega (exact positions; omega* = smallest omega from which every larger one succeeds)",
               "", a_omega_table_markdown(ao), "", f"wall {ao['wall_s']:.1f} s", ""]
    print(a_omega_table_markdown(ao), flush=True)

    if not a.skip_eps:
        t0, c0 = time.perf_counter(), _cpu()
        eps = epsilon_star_study(workers=a.workers, log=lambda m: print(m, flush=True))
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        data["eps"] = eps_results_to_json(eps)
        data["eps_wall_s"], data["eps_cpu_s"] = wall, cpu
        data["eps_load_avg_end"] = os.getloadavg()[0]
        md = eps_table_markdown(eps)
        report += ["## eps* (paper loop, a frame every step; error of size exactly eps)", "", md, "",
                   f"wall {wall:.1f} s with {a.workers} workers, CPU {cpu:.0f} s, "
                   f"load average at the end {os.getloadavg()[0]:.1f}", ""]
        print(md)
        print(f"eps* study: wall {wall:.1f} s, CPU {cpu:.0f} s (load average {os.getloadavg()[0]:.1f})")
    atomic_write_text(out / "theorem1.json", json.dumps(data, indent=2, default=str) + "\n")
    atomic_write_text(out / "theorem1.md", "\n".join(report) + "\n")


if __name__ == "__main__":
    main()
