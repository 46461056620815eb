"""Closed-loop speed: the default `sourceseek run` job, frames per second of the whole loop and the
split by stage (render, ECA, detector pre/infer/post, controller), against the exact-position run of
the same scene in the same process (the controller alone).

    python benchmarks/bench_closedloop.py [--detector hybrid] [--camera-rate 50] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

import numpy as np

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.closedloop.outputs import write_outputs
from sourceseek.world.scenario import paper_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--detector", default="hybrid")
    ap.add_argument("--camera-rate", type=float, default=50.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    sc = paper_scenario()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"detector={a.detector} camera={a.camera_rate:g} Hz dead reckoning")
    t_exact = min(run_closed_loop(sc, options=LoopOptions(detector="exact")).sim.wall_s for _ in range(a.repeat))
    walls, loops, fps, stage = [], [], [], []
    for i in range(a.repeat):
        t0 = time.perf_counter()
        r = run_closed_loop(sc, options=LoopOptions(detector=a.detector, camera_rate_hz=a.camera_rate))
        t_loop = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as d:
            write_outputs(r, d)
        walls.append(time.perf_counter() - t0)
        s = r.summary()
        loops.append(t_loop)
        fps.append(s["frames"] / r.sim.wall_s)
        stage.append({**s["mean_ms_per_stage"], "total": s["mean_ms_per_frame"]})
        print(f"run {i}: reached={s['reached']} t={s['time_to_source_s']} s frames={s['frames']} "
              f"loop {t_loop:.2f} s, with outputs (figures + GIF) {walls[-1]:.2f} s, {fps[-1]:.0f} frames/s")
    ms = {k: float(np.median([d[k] for d in stage])) for k in stage[0]}
    per_frame_ctrl = (np.median(loops) - ms["total"] * s["frames"] / 1e3) / s["frames"] * 1e3
    print("median ms per frame by stage: " + ", ".join(f"{k} {v:.3f}" for k, v in ms.items())
          + f", controller+glue {per_frame_ctrl:.3f}")
    print(f"exact-position run of the same scene (controller only): {t_exact:.3f} s; "
          f"perception loop / exact = {np.median(loops) / t_exact:.1f}x")
    print(f"`sourceseek run` equivalent, median wall incl. outputs: {np.median(walls):.2f} s (target < 60 s)")


if __name__ == "__main__":
    main()
