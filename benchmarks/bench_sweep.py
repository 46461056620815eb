"""Sweep throughput: where the time goes per frame, the fast loop vs `sourceseek run` in a shell loop.

    python benchmarks/bench_sweep.py [--runs 32] [--shell-runs 3] [--out runs/bench_sweep]

All in one process and one invocation, so that the ratios compare like with like on a shared CPU:

1. per-frame split of the standard loop (`run_closed_loop`, hybrid, 50 Hz, paper start) and of the
   fast loop (lockstep 8, ROI, fp32 and int8): render, ECA, pre, infer, post, controller;
2. baseline: `sourceseek run --no-animation` from the paper start in a shell loop, two loops in
   parallel (one per core), seconds per run -> runs/hour on 2 cores;
3. `sourceseek sweep` on a 2-worker LocalCluster: paper-length runs (start (25, 5), one renderer seed
   per run), standard loop and fast loop -> runs/hour;
4. accuracy: static ROI vs full-frame YOLO RMSE on the four paper backgrounds, clean and occluded
   (fp32 and int8), and the closed-loop outcomes of the fast loop vs the standard loop on the same runs.

Writes ``<out>/bench_sweep.json`` and prints a Markdown summary for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def per_frame_standard():
    from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
    from sourceseek.world.scenario import paper_scenario

    res = run_closed_loop(paper_scenario(), options=LoopOptions(detector="hybrid"))
    s = res.summary()
    frames = s["frames"]
    split = dict(s["mean_ms_per_stage"])
    split["controller"] = s["controller_wall_s"] * 1e3 / frames
    return {"wall_s": s["wall_time_s"], "frames": frames, "ms_per_frame": split,
            "ms_per_frame_total": s["wall_time_s"] * 1e3 / frames, "reached": s["reached"],
            "time_to_source_s": s["time_to_source_s"], "perception_rmse_px": s["perception_rmse_px"]}


def paper_spec(n: int, fast: dict | None, name: str):
    from sourceseek.experiments.sweep_spec import build_spec

    return build_spec({"sweep": {"name": name, "seed": 0, **(fast or {})}, "options": {"detector": "hybrid"},
                       "axes": {"start": {"values": [[25.0, 5.0]]}, "seed": {"values": list(range(n))}}})


def sweep_rate(spec, out: Path):
    from sourceseek.experiments.sweep_run import read_rows, run_sweep

    res = run_sweep(spec, out, workers=2)
    rows = read_rows(out)
    meta = json.loads((out / "sweep.json").read_text())
    return {"runs": res.computed, "compute_wall_s": meta["compute_wall_s"], "runs_per_hour": res.runs_per_hour,
            "rows": rows}


def shell_loop(n: int, out: Path):
    """Two `sourceseek run` shell loops in parallel (one per core): seconds per run and runs/hour."""
    exe = [sys.executable, "-m", "sourceseek.cli"]
    script = "; ".join(f"{' '.join(exe)} run --no-animation --no-progress --seed {{L}}{k} --out {out}/L{{L}}_{k} "
                       f">/dev/null" for k in range(n))
    t0 = time.perf_counter()
    procs = [subprocess.Popen(["bash", "-c", script.replace("{L}", str(loop))], env=os.environ.copy())
             for loop in range(2)]
    for p in procs:
        p.wait()
    wall = time.perf_counter() - t0
    ok = sum((out / f"L{loop}_{k}" / "summary.json").is_file() for loop in range(2) for k in range(n))
    return {"runs": ok, "wall_s": wall, "s_per_run_per_core": 2 * wall / max(ok, 1) if ok else None,
            "runs_per_hour": 3600.0 * ok / wall}


def static_roi_accuracy(n: int = 200):
    import onnxruntime as ort

    from sourceseek.experiments.sweep_fast import RoiDetector, int8_model
    from sourceseek.perception import load_estimator
    from sourceseek.perception.detectors import cpu_session_options
    from sourceseek.world import Camera
    from sourceseek.world.scenario import paper_scenario

    yolo = load_estimator("yolo").detector
    rois = {"fp32": RoiDetector(yolo)}
    try:
        s8 = ort.InferenceSession(str(int8_model(yolo)), sess_options=cpu_session_options(1),
                                  providers=["CPUExecutionProvider"])
        rois["int8"] = RoiDetector(yolo, session=s8)
    except Exception as exc:  # no onnx package
        print("int8 skipped:", exc)
    rng = np.random.default_rng(11)
    P = np.column_stack([rng.uniform(3, 97, n), rng.uniform(3, 57, n)])
    pert = P + rng.normal(0, 0.7, P.shape)  # the loop's prediction error is well below this
    out = {}
    for bg in ("grassland", "cracked_land", "ocean1", "ocean2"):
        for occ in (False, True):
            sc = paper_scenario()
            sc = replace(sc, world=replace(sc.world, background=bg, occlusion=occ))
            cam = Camera.from_scenario(sc, scale=2, seed=3)
            ims = np.stack([cam.render(p, i) for i, p in enumerate(P)])

            def err(d, p):
                j = d.best()
                return np.nan if j is None else float(np.hypot(*(d.centers_px[j] - p)))

            row = {"full": np.array([err(yolo.detect(im).detections, p) for im, p in zip(ims, P)])}
            for name, r in rois.items():
                rr, _ = r.detect_batch(ims, pert)
                row[name] = np.array([np.nan if x is None else err(x.detections, p) for x, p in zip(rr, P)])
            out[f"{bg}{' + occlusion' if occ else ''}"] = {
                k: {"rmse_px": float(np.sqrt(np.nanmean(v ** 2))), "p95_px": float(np.nanpercentile(v, 95)),
                    "no_estimate": int(np.isnan(v).sum())} for k, v in row.items()}
    return out


def compare_rows(a, b):
    """Closed-loop outcomes of two sweeps over the same runs (matched by the seed axis)."""
    by = {r["axis.seed"]: r for r in b}
    same_outcome = dt = drmse = 0
    n = 0
    dts, drs = [], []
    for r in a:
        q = by.get(r["axis.seed"])
        if q is None:
            continue
        n += 1
        same_outcome += (r["reached"], r["collided"]) == (q["reached"], q["collided"])
        if r["time_to_source_s"] is not None and q["time_to_source_s"] is not None:
            dts.append(abs(r["time_to_source_s"] - q["time_to_source_s"]))
        drs.append((r["perception_rmse_px"], q["perception_rmse_px"]))
    drs = np.array(drs, dtype=float)
    return {"runs": n, "same_outcome": same_outcome, "max_abs_dt_source_s": max(dts) if dts else None,
            "rmse_px_mean": [float(drs[:, 0].mean()), float(drs[:, 1].mean())] if len(drs) else None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=32, help="paper-length runs of the fast sweep")
    ap.add_argument("--std-runs", type=int, default=8, help="paper-length runs of the standard sweep")
    ap.add_argument("--shell-runs", type=int, default=3, help="`sourceseek run` calls per shell loop (2 loops)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_sweep"))
    a = ap.parse_args(argv)
    import shutil

    shutil.rmtree(a.out, ignore_errors=True)
    a.out.mkdir(parents=True)
    t0 = time.time()
    res = {"machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "load_before": os.getloadavg()}
    print("standard loop, one run ...", flush=True)
    res["standard_one_run"] = per_frame_standard()
    print("shell loop ...", flush=True)
    res["shell_loop"] = shell_loop(a.shell_runs, a.out / "shell")
    sweeps = {}
    for name, n, fast in (("standard", a.std_runs, None),
                          ("fast_roi_fp32", a.runs, {"fast": True, "lockstep": 8}),
                          ("fast_roi_int8", a.runs, {"fast": True, "lockstep": 8, "int8": True}),
                          ("fast_full_frame", a.std_runs, {"fast": True, "lockstep": 8, "roi": False})):
        print(f"sweep {name} ({n} runs) ...", flush=True)
        if fast and fast.get("int8"):
            from sourceseek.experiments.sweep_fast import int8_model
            from sourceseek.perception import load_estimator

            int8_model(load_estimator("yolo").detector)  # build the cached int8 model outside the timing
        sweeps[name] = sweep_rate(paper_spec(n, fast, f"bench-{name}"), a.out / name)
    std_rows = sweeps["standard"]["rows"]
    res["sweeps"] = {}
    for name, s in sweeps.items():
        rows = s.pop("rows")
        ok = [r for r in rows if r["status"] == "ok"]
        split = {k.split(".", 1)[1]: float(np.mean([r[k] for r in ok])) for k in ok[0] if k.startswith("mean_ms_per_stage.")}
        s["ms_per_frame_split"] = split
        s["frames_mean"] = float(np.mean([r["frames"] for r in ok]))
        s["reached"] = sum(bool(r["reached"]) for r in ok)
        s["collided"] = sum(bool(r["collided"]) for r in ok)
        s["vs_standard"] = compare_rows(rows, std_rows) if name != "standard" else None
        s["roi_full_frames_mean"] = float(np.mean([r.get("roi_full_frames") or 0 for r in ok]))
        s["ratio_vs_shell_loop"] = s["runs_per_hour"] / res["shell_loop"]["runs_per_hour"]
        res["sweeps"][name] = s
    print("static ROI accuracy ...", flush=True)
    res["static_roi_accuracy"] = static_roi_accuracy()
    res["load_after"] = os.getloadavg()
    res["bench_wall_s"] = time.time() - t0
    (a.out / "bench_sweep.json").write_text(json.dumps(res, indent=2, default=float))
    sh = res["shell_loop"]
    print(f"\n{res['date']}, {res['machine']}, load average before/after {res['load_before'][0]:.1f} / "
          f"{res['load_after'][0]:.1f} (CPU shared with other developers)\n")
    print(f"`sourceseek run` shell loop, 2 in parallel: {sh['runs']} runs in {sh['wall_s']:.1f} s = "
          f"{sh['runs_per_hour']:.0f} runs/hour")
    print("| sweep (2-worker LocalCluster, paper-length runs) | runs | runs/hour | x shell loop | ms/frame: render / "
          "eca / pre / infer / post | reached | same outcome as standard | max |dt source| (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, s in res["sweeps"].items():
        sp = s["ms_per_frame_split"]
        vs = s["vs_standard"]
        print(f"| {name} | {s['runs']} | {s['runs_per_hour']:.0f} | {s['ratio_vs_shell_loop']:.2f} | "
              + " / ".join(f"{sp.get(k, 0):.2f}" for k in ("render", "eca", "pre", "infer", "post"))
              + f" | {s['reached']}/{s['runs']} | "
              + (f"{vs['same_outcome']}/{vs['runs']} | {vs['max_abs_dt_source_s']}" if vs else "– | –") + " |")
    one = res["standard_one_run"]
    print(f"\nstandard loop, one run in this process: {one['wall_s']:.2f} s, {one['frames']} frames, ms/frame "
          + ", ".join(f"{k} {v:.2f}" for k, v in one["ms_per_frame"].items()))
    print("\n| static YOLO, 200 frames | full frame RMSE / p95 / no estimate | ROI fp32 | ROI int8 |")
    print("|---|---|---|---|")
    for cond, d in res["static_roi_accuracy"].items():
        cells = [f"{d[k]['rmse_px']:.3f} / {d[k]['p95_px']:.3f} / {d[k]['no_estimate']}" if k in d else "–"
                 for k in ("full", "fp32", "int8")]
        print(f"| {cond} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
