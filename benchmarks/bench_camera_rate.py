"""Camera-rate study: the threshold rate per loop mode (paper / robust loop x noisy oracle, YOLOv10,
RT-DETR, hybrid x measured / paper latency), by bisection, from 6 starts (two behind the obstacle).

    python benchmarks/bench_camera_rate.py --out runs/camera_rate              # the full study
    python benchmarks/bench_camera_rate.py --detectors noisy --out runs/cr     # no models needed
    python benchmarks/bench_camera_rate.py --loops robust --detectors yolo,rtdetr,hybrid --latency paper \
        --ladder 0.5,10,50,100 --full-grid all --out runs/cr_robust   # every rung, not bisected

``--full-grid noisy`` (the default) evaluates every rung for the noisy oracle and bisects the detectors'
modes (lowest rung first: a mode that succeeds there is not run at higher rates, which assumes success is
monotone in the rate); ``--full-grid all`` evaluates every rung for every mode. ``--latency`` keeps only the
modes with the measured latency, the paper's Table-1 latency, or both (the default).

Writes ``camera_rate.json``, ``camera_rate.md`` (the table) and ``success_vs_rate.png`` (the figure) to
--out and prints the table and the wall time. Finished rungs are appended to ``--out/rungs.jsonl`` as they
complete; rerunning the same command resumes (rungs of model files retrained since are computed again; the
wall time printed is then that of the rerun; the CPU time sums every rung's runs).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from sourceseek.experiments.camera_rate import (DEFAULT_LADDER, DEFAULT_STARTS, camera_rate_study, default_modes,
                                                plot_success_vs_rate, rate_table_markdown)
from sourceseek.io import atomic_write_text


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/camera_rate")
    ap.add_argument("--detectors", default="noisy,yolo,rtdetr,hybrid")
    ap.add_argument("--loops", default="paper,robust")
    ap.add_argument("--ladder", default=",".join(f"{r:g}" for r in DEFAULT_LADDER))
    ap.add_argument("--starts", default=";".join(f"{x:g},{y:g}" for x, y in DEFAULT_STARTS), help='"x,y;x,y" px')
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--models-dir", default=None)
    ap.add_argument("--full-grid", choices=("noisy", "all"), default="noisy",
                    help="modes evaluated on every rung (the rest are bisected)")
    ap.add_argument("--latency", choices=("both", "measured", "paper"), default="both")
    ap.add_argument("--no-fail-fast", action="store_true", help="run every start of a failing rung")
    a = ap.parse_args()
    modes = default_modes(tuple(a.detectors.split(",")), tuple(a.loops.split(",")))
    if a.latency != "both":
        modes = [m for m in modes if (m.latency_ms == "measured") == (a.latency == "measured")]
    full_grid = (lambda m: True) if a.full_grid == "all" else (lambda m: m.detector == "noisy")
    starts = [tuple(float(v) for v in s.split(",")) for s in a.starts.split(";")]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = camera_rate_study(modes=modes, ladder=[float(r) for r in a.ladder.split(",")], starts=starts,
                            t_final=a.t_final, workers=a.workers, models_dir=a.models_dir,
                            full_grid=full_grid, fail_fast=not a.no_fail_fast, cache=out / "rungs.jsonl",
                            log=lambda m: print(m, flush=True))
    wall = time.perf_counter() - t0
    table = rate_table_markdown(res)
    cpu = sum(p.cpu_s for r in res for p in r.points)
    meta = {"wall_s": wall, "run_cpu_s": cpu, "workers": a.workers, "cpus": os.cpu_count(), "starts": starts, "t_final": a.t_final,
            "load_avg_1min_at_end": os.getloadavg()[0], "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    atomic_write_text(out / "camera_rate.json", json.dumps({"meta": meta, "modes": [r.to_dict() for r in res]},
                                                           indent=2) + "\n")
    atomic_write_text(out / "camera_rate.md", table + "\n")
    plot_success_vs_rate(res, out / "success_vs_rate.png")
    print(table)
    print(f"wall {wall:.1f} s with {a.workers} workers; CPU time of the runs {cpu:.0f} s "
          f"(load average at the end {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
