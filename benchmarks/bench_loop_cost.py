#!/usr/bin/env python
"""The closed loop's perception cost per frame, and what it buys, from the paper's start (benchmarks/RESULTS.md,
session 11).

YOLOv10, RT-DETR and the hybrid (the robust loop's defaults: in-gate score, tracked ECA) run interleaved per
background, two rounds, in the standard loop at batch 1 under the ``harsh`` camera with a 1.2x / 10 deg odometry
error. Each run prints its summary's ``mean_ms_per_frame`` (ECA + pre + inference + post, one onnxruntime
thread), its stages, RT-DETR's frames, the time to the source and the process CPU time. Compare the ms only within
one invocation (they are wall-clock).

Usage: ``OMP_NUM_THREADS=1 python benchmarks/bench_loop_cost.py OUT.json`` (~5 min on one core).
"""
from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop  # noqa: E402
from sourceseek.config import PAPER_BACKGROUNDS  # noqa: E402
from sourceseek.perception import load_estimator  # noqa: E402
from sourceseek.world.scenario import paper_scenario  # noqa: E402

SOURCES = ("yolo", "rtdetr", "hybrid")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("out", help="JSON file for the rows")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--degrade", default="harsh")
    ap.add_argument("--odometry", default="1.2,10", help="scale,heading error in deg")
    a = ap.parse_args()
    try:
        scale, heading = (float(x) for x in a.odometry.split(","))
    except ValueError:
        ap.error(f"--odometry: expected SCALE,HEADING_DEG such as 1.2,10, got {a.odometry!r}")
    sc = paper_scenario()
    sc = sc.replace(degrade=sc.degrade.with_text(a.degrade))
    estimators: dict = {}
    rows = []
    for rep in range(a.rounds):
        for bg in PAPER_BACKGROUNDS:
            for det in SOURCES:
                opts = LoopOptions.from_scenario(sc, detector=det, background=bg, odometry_scale=scale,
                                                 odometry_heading_error_deg=heading)
                key = (det, opts.eca_choice)  # the hybrid's ECA as the loop resolves it (the tracked one by default)
                if key not in estimators:
                    estimators[key] = load_estimator(det, eca_path=opts.eca_choice)
                t0 = time.process_time()
                s = run_closed_loop(sc, options=opts, estimator=estimators[key], t_final=60.0).summary()
                row = dict(round=rep, background=bg, detector=det, eca=s.get("eca"), reached=s["reached"],
                           collided=s["collided"], time_to_source_s=s.get("time_to_source_s"),
                           ms_per_frame=s.get("mean_ms_per_frame"), ms_per_stage=s.get("mean_ms_per_stage"),
                           frames=s.get("frames"), rtdetr_frames=(s.get("frames_per_model") or {}).get("rtdetr", 0),
                           cpu_s=time.process_time() - t0, load=os.getloadavg()[0])
                rows.append(row)
                print(json.dumps(row), flush=True)
    with open(a.out, "w", encoding="utf-8") as fh:
        json.dump(rows, fh, indent=1)
    for bg in PAPER_BACKGROUNDS:
        ms = {d: [r["ms_per_frame"] for r in rows if r["background"] == bg and r["detector"] == d] for d in SOURCES}
        mean = {d: sum(v) / len(v) for d, v in ms.items()}
        print(f"{bg:13s} " + "  ".join(f"{d} {mean[d]:.2f} ms" for d in SOURCES)
              + f"  hybrid / rtdetr {mean['hybrid'] / mean['rtdetr']:.2f}x")


if __name__ == "__main__":
    main()
