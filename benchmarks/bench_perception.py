#!/usr/bin/env python
"""Hybrid perception benchmark: where the time goes, and the hybrid against its baseline (YOLOv10).

One process, onnxruntime with ``--threads`` intra-op threads per model, batch 1 unless stated,
the shipped models (or ``--models-dir``). Everything runs through ``load_estimator`` (the closed
loop's code path). Printed:

1. ms/frame (mean and p95) of YOLOv10 (the baseline), RT-DETR and the hybrid on clean grassland
   and on a mixed set (the four paper backgrounds, half the frames occluded); the ratio of each to
   YOLOv10 measured in this same process; the stage split (ECA, pre, infer, post).
2. The ECA alone (ms/frame), and its share of the hybrid's time.
3. Batched throughput (frames/s) at ``--batch`` against batch 1, for each estimator.
4. Position RMSE (px, over frames with an estimate) and miss rate on the same frames, so a speed-up
   is never reported without its accuracy.

Usage: ``python benchmarks/bench_perception.py [--frames 200] [--threads 1] [--batch 16]``
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sourceseek.config import PAPER_BACKGROUNDS  # noqa: E402
from sourceseek.perception.eca_training import position_errors_px  # noqa: E402
from sourceseek.perception.estimators import load_estimator  # noqa: E402
from sourceseek.perception.evaluate import render_condition  # noqa: E402


def frames_for(name: str, n: int, seed: int):
    if name == "clean grassland":
        return render_condition("grassland", "clean", n_frames=n, scale=2, seed=seed)
    fs, ps = [], []
    conds = [(bg, regime) for bg in PAPER_BACKGROUNDS for regime in ("clean", "occluded")]
    for i, (bg, regime) in enumerate(conds):
        f, p = render_condition(bg, regime, n_frames=max(1, n // len(conds)), scale=2, seed=seed + 10 * i)
        fs.append(f)
        ps.append(p)
    return np.concatenate(fs), np.concatenate(ps)


def time_single(est, frames, warmup=10):
    for f in frames[:warmup]:
        est.estimate(f)
    ms, stages, pos = [], {s: [] for s in ("eca", "pre", "infer", "post")}, []
    for f in frames:
        t0 = time.perf_counter()
        r = est.estimate(f)
        ms.append((time.perf_counter() - t0) * 1e3)
        for s in stages:
            stages[s].append(r.timings_ms.get(s, 0.0))
        pos.append(r.position_px if r.position_px is not None else (np.nan, np.nan))
    return np.array(ms), {s: float(np.mean(v)) for s, v in stages.items()}, np.array(pos, float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--models-dir", default=None)
    ap.add_argument("--seed", type=int, default=4242)
    args = ap.parse_args()

    ests = {k: load_estimator(k, models_dir=args.models_dir, threads=args.threads)
            for k in ("yolo", "rtdetr", "hybrid")}
    ests["hybrid+fallback"] = load_estimator("hybrid", models_dir=args.models_dir, threads=args.threads,
                                             fallback_on_miss=True)
    print(f"onnxruntime threads per model: {args.threads}; {os.cpu_count()} logical CPUs; batch 1 unless stated")
    for setname in ("clean grassland", "mixed (4 backgrounds, half occluded)"):
        frames, truth = frames_for(setname, args.frames, args.seed)
        print(f"\n== {setname}: {len(frames)} frames")
        res = {k: time_single(e, frames) for k, e in ests.items()}
        base = float(np.mean(res["yolo"][0]))
        print(f"{'model':18s} {'mean ms':>8s} {'p95 ms':>8s} {'x YOLO':>7s}  {'eca/pre/infer/post ms':24s} "
              f"{'RMSE px':>8s} {'miss':>6s} {'->RT-DETR':>9s}")
        for k, (ms, st, pos) in res.items():
            err = position_errors_px(pos, truth)
            ok = np.isfinite(err)
            rmse = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else float("nan")
            share = ests[k].counters["rtdetr"] / max(ests[k].counters["frames"], 1)
            split = "/".join(f"{st[s]:.2f}" for s in ("eca", "pre", "infer", "post"))
            print(f"{k:18s} {np.mean(ms):8.2f} {np.percentile(ms, 95):8.2f} {np.mean(ms) / base:7.2f}  {split:24s} "
                  f"{rmse:8.3f} {1 - ok.mean():6.3f} {share:9.2f}")
            ests[k].reset_counters()
        eca = ests["hybrid"].eca
        for f in frames[:10]:
            eca.prob_rtdetr(f)
        t0 = time.perf_counter()
        for f in frames:
            eca.prob_rtdetr(f)
        t_eca = (time.perf_counter() - t0) * 1e3 / len(frames)
        print(f"ECA alone: {t_eca:.3f} ms/frame = {t_eca / np.mean(res['hybrid'][0]):.1%} of the hybrid's time")
        if setname.startswith("mixed") and args.batch > 1:
            n = (len(frames) // args.batch) * args.batch
            print(f"\nthroughput, frames/s (batch 1 vs batch {args.batch}):")
            for k, e in ests.items():
                t0 = time.perf_counter()
                for f in frames[:n]:
                    e.estimate(f)
                fps1 = n / (time.perf_counter() - t0)
                e.estimate_batch(frames[: args.batch])
                t0 = time.perf_counter()
                for b in range(0, n, args.batch):
                    e.estimate_batch(frames[b:b + args.batch])
                fpsb = n / (time.perf_counter() - t0)
                print(f"  {k:18s} {fps1:8.0f} {fpsb:8.0f}  (x{fpsb / fps1:.2f})")


if __name__ == "__main__":
    main()
