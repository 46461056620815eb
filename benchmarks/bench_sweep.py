"""Sweep throughput: runs/hour of paper-length runs on 2 workers, against `sourceseek run` in a shell loop.

    python benchmarks/bench_sweep.py            # the headline table (expected about 6 min on the idle 2-core machine)
    python benchmarks/bench_sweep.py --quick    # the same table from fewer runs (27 min at load 6-8 on 2 cores)

    python benchmarks/bench_sweep.py --gate-score   # the in-gate score under harsh: fast loop vs standard loop

One invocation, one process tree, so that every ratio compares like with like on the same CPU:

1. **baseline**: ``sourceseek run --no-animation`` (the paper's scene from (25, 5), hybrid perception at
   50 Hz, the default robust loop, until reach or t_final) in two shell loops in parallel (one per core),
   interpreter start and model loading included: runs/hour on 2 cores; half of its runs before the
   headline sweep, half after it;
2. **headline**: ``sourceseek sweep``'s fast loop (vectorised lockstep of 32 runs, ROI 32 px, fp32) on a
   2-worker LocalCluster: the same paper-length run, one renderer seed per run (seed axis):
   runs/hour = runs / the sweep's compute wall (cluster start, model loading and shutdown included),
   and the ratio to the shell loop; target 10,000 runs/hour; the same runs again with the ECA deciding
   every 5th frame (``eca_interval = 5``: detectors at 50 Hz, the ECA at 10 Hz, its choice held between);
3. **accuracy beside it** (the same seeds): the fast loop with full frames (lockstep 32, no ROI) and the
   standard loop (``run_closed_loop`` per run, no lockstep): reach, collisions, time to source, min
   clearance and perception RMSE of every run, matched by seed;
4. **random starts**: the fast loop over random starts of the paper scene (run lengths differ, so the
   lockstep batches thin out as runs end): runs/hour and camera frames/s;
5. **static ROI accuracy**: YOLOv10 on 32 px and 64 px crops vs the full frame on the four paper
   backgrounds, clean and occluded (RMSE, max error, frames without estimate).

``--gate-score`` (a separate, smaller measurement; no shell loop, no cluster): a harsh sweep with the loop's in-gate
score (``gate_score = 0.5``, hybrid perception at 50 Hz, the robust loop, random starts on ocean2 and grassland) in
one process on one core, the fast loop (vectorised lockstep of all runs, ROI 32 px and full frame) and the standard
loop (``execute_one`` per run, as a sweep worker runs it) on the same RunSpecs, interleaved over ``--rounds`` rounds:
CPU seconds per run (``time.process_time``), the ratio standard / fast, and whether every run's outcome, frames and
in-gate frames agree; the fast loop without ``gate_score`` on the same starts as a reference (other run ids, so other
renderer seeds). Then (``--gate-score-clean N``, default 16) N of the headline's clean paper-length runs in the fast
loop with ``gate_score`` off and 0.5, interleaved: what the option costs the fast loop where the camera is clean.

Two throughput figures per row: **wall** (runs/hour as measured: the headline) and **CPU** (2 x 3600 s /
the CPU seconds per run, for the shell loop of the whole process trees, for a sweep of its worker tasks,
model loading included): what 2 fully available cores would give, a figure that a CPU shared with other
jobs inflates much less than wall time. Prints the table for benchmarks/RESULTS.md (machine, date, load average before and after) and writes
``<out>/bench_sweep.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

LOCKSTEP = 32


def paper_spec(n: int, fast: dict | None, name: str, *, random_starts: int | None = None, options: dict | None = None):
    """Paper-length runs: the paper's scene from (25, 5) with seeds 0..n-1 (or ``random_starts`` starts);
    ``options``: LoopOptions fields on top of hybrid perception."""
    from sourceseek.experiments.sweep_spec import build_spec

    axes = ({"start": {"random": random_starts}} if random_starts else
            {"start": {"values": [[25.0, 5.0]]}, "seed": {"values": list(range(n))}})
    return build_spec({"sweep": {"name": name, "seed": 0, **(fast or {})},
                       "options": {"detector": "hybrid", **(options or {})}, "axes": axes})


ROWS = ("fast_roi32", "fast_roi32_eca5", "fast_roi32_int8", "fast_full_frame", "standard", "fast_roi32_random_starts",
        "static_roi")
"""The benchmark's rows (``--rows``): the sweeps, then the static ROI accuracy."""

ECA_INTERVAL = 5
"""The ECA-hold row: the ECA re-decides every 5th camera frame (10 Hz at 50 Hz), detectors on every frame."""


def sweep_rate(spec, out: Path) -> dict:
    from sourceseek.experiments.sweep_run import read_rows, run_sweep

    res = run_sweep(spec, out, workers=2)
    meta = json.loads((out / "sweep.json").read_text())
    rows = read_rows(out)
    ok = [r for r in rows if r["status"] == "ok"]
    frames = sum(int(r["frames"]) for r in ok)
    cpu = float(np.mean([r["task_cpu_s"] for r in ok])) if ok else None
    return {"runs": res.computed, "ok": len(ok), "compute_wall_s": meta["compute_wall_s"],
            "runs_per_hour": res.runs_per_hour, "cpu_s_per_run": cpu,
            "runs_per_hour_cpu": 2 * 3600.0 / cpu if cpu else None, "frames_per_s": frames / meta["compute_wall_s"],
            "frames_mean": frames / max(len(ok), 1), "reached": sum(bool(r["reached"]) for r in ok),
            "collided": sum(bool(r["collided"]) for r in ok),
            "roi_full_frames_mean": float(np.mean([r.get("roi_full_frames") or 0 for r in ok])) if ok else None,
            "errors": [r.get("error") for r in rows if r["status"] != "ok"][:2], "rows": rows}


def shell_loop(n: int, out: Path, tag: str) -> dict:
    """Two `sourceseek run` shell loops in parallel (one per core): wall, CPU time of the whole process
    trees (interpreter start, imports, model loading, figures included), runs."""
    import resource

    exe = f"{sys.executable} -m sourceseek.cli"
    script = "; ".join(f"{exe} run --no-animation --no-progress --seed {{L}}{k} --out {out}/{tag}L{{L}}_{k} >/dev/null"
                       for k in range(n))
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    procs = [subprocess.Popen(["bash", "-c", script.replace("{L}", str(loop))], env=os.environ.copy())
             for loop in range(2)]
    for p in procs:
        p.wait()
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    summaries = [json.loads(p.read_text()) for p in sorted(out.glob(f"{tag}L*/summary.json"))]
    return {"runs": len(summaries), "wall_s": wall, "cpu_s": cpu, "summaries": summaries}


def shell_total(parts: list[dict]) -> dict:
    runs = sum(p["runs"] for p in parts)
    wall = sum(p["wall_s"] for p in parts)
    cpu = sum(p["cpu_s"] for p in parts) / max(runs, 1)
    ss = [s for p in parts for s in p["summaries"]]
    return {"runs": runs, "wall_s": wall, "runs_per_hour": 3600.0 * runs / wall, "cpu_s_per_run": cpu,
            "runs_per_hour_cpu": 2 * 3600.0 / cpu, "reached": sum(bool(s.get("reached")) for s in ss),
            "time_to_source_s": sorted({s.get("time_to_source_s") for s in ss}, key=str),
            "parts": [{k: v for k, v in p.items() if k != "summaries"} for p in parts]}


def compare(a_rows, b_rows) -> dict:
    """Per-run outcomes of two sweeps over the same seeds: same (reached, collided), largest differences."""
    by = {r["axis.seed"]: r for r in b_rows if r["status"] == "ok"}
    pairs = [(r, by[r["axis.seed"]]) for r in a_rows if r["status"] == "ok" and r["axis.seed"] in by]

    def dmax(key):
        d = [abs(p[key] - q[key]) for p, q in pairs if p.get(key) is not None and q.get(key) is not None]
        return max(d) if d else None

    return {"runs": len(pairs), "same_outcome": sum((p["reached"], p["collided"]) == (q["reached"], q["collided"])
                                                    for p, q in pairs),
            "max_dt_source_s": dmax("time_to_source_s"), "max_d_rmse_px": dmax("perception_rmse_px"),
            "max_d_clearance_px": dmax("min_clearance_px"),
            "max_d_final_px": max((float(np.hypot(p["final_position_x_px"] - q["final_position_x_px"],
                                                  p["final_position_y_px"] - q["final_position_y_px"]))
                                   for p, q in pairs), default=None)}


def summary_stats(rows) -> dict:
    ok = [r for r in rows if r["status"] == "ok"]
    col = lambda k: np.array([r[k] for r in ok if r.get(k) is not None], dtype=float)  # noqa: E731
    tts, rmse, clr = col("time_to_source_s"), col("perception_rmse_px"), col("min_clearance_px")
    return {"n": len(ok), "reached": sum(bool(r["reached"]) for r in ok), "collided": sum(bool(r["collided"]) for r in ok),
            "time_to_source_median_s": float(np.median(tts)) if tts.size else None,
            "rmse_median_px": float(np.median(rmse)) if rmse.size else None,
            "rmse_max_px": float(rmse.max()) if rmse.size else None,
            "min_clearance_px": float(clr.min()) if clr.size else None}


def static_roi_accuracy(n: int) -> dict:
    from sourceseek.experiments.sweep_fast import ROI_SIZES, RoiDetector
    from sourceseek.perception import load_estimator
    from sourceseek.world import Camera
    from sourceseek.world.scenario import paper_scenario

    yolo = load_estimator("yolo").detector
    rois = {f"roi{s}": RoiDetector(yolo, crop_hw=(s, s), align=a) for s, a in ROI_SIZES.items()}
    rng = np.random.default_rng(11)
    P = np.column_stack([rng.uniform(3, 97, n), rng.uniform(3, 57, n)])
    pred = P + rng.normal(0, 0.7, P.shape)  # a prediction error above the loop's (dead reckoning: ~0.1 px)

    def err(d, p):
        j = d.best()
        return np.nan if j is None else float(np.hypot(*(d.centers_px[j] - p)))

    out = {}
    for bg in ("grassland", "cracked_land", "ocean1", "ocean2"):
        for occ in (False, True):
            sc = paper_scenario()
            sc = replace(sc, world=replace(sc.world, background=bg, occlusion=occ))
            cam = Camera.from_scenario(sc, scale=2, seed=3)
            ims = np.stack([cam.render(p, i) for i, p in enumerate(P)])
            row = {"full": np.array([err(yolo.detect(im).detections, p) for im, p in zip(ims, P)])}
            for name, r in rois.items():
                rr, _ = r.detect_batch(ims, pred)
                row[name] = np.array([np.nan if x is None else err(x.detections, p) for x, p in zip(rr, P)])
            out[f"{bg}{' + occlusion' if occ else ''}"] = {
                k: {"rmse_px": float(np.sqrt(np.nanmean(v ** 2))), "max_px": float(np.nanmax(v)),
                    "no_estimate": int(np.isnan(v).sum())} for k, v in row.items()}
    return out


GATE_SCORE = 0.5
"""The ``--gate-score`` measurement's in-gate score (half each detector's calibrated threshold)."""


def gate_score_spec(n: int, t_final: float, gate_score, *, fast: dict | None = None):
    """The ``--gate-score`` sweep: ``n`` random starts of the paper scene under harsh, hybrid perception, on ocean2
    and grassland (an axis), the loop's in-gate score ``gate_score`` (None: off)."""
    from sourceseek.experiments.sweep_spec import build_spec

    options = {"detector": "hybrid", "occlusion": False}
    if gate_score is not None:
        options["gate_score"] = gate_score
    return build_spec({"sweep": {"name": "bench-gate-score", "seed": 41, "t_final": t_final, "fast": True,
                                 "lockstep": 2 * n, **(fast or {})},
                       "options": options, "scenario": {"degrade.preset": "harsh"},
                       "axes": {"background": {"values": ["ocean2", "grassland"]}, "start": {"random": n}}})


def gate_score_compare(n: int, t_final: float, rounds: int) -> dict:
    """The fast loop against the standard loop on the same harsh runs with ``gate_score``, in this process,
    interleaved: CPU s per run of each (``time.process_time``), their ratio, and the rows' agreement."""
    from sourceseek.experiments.sweep_rows import execute_one, limit_threads
    from sourceseek.experiments.sweep_run import execute_runs
    from sourceseek.experiments.sweep_spec import plan_runs

    limit_threads()
    runs = plan_runs(gate_score_spec(n, t_final, GATE_SCORE))
    off = plan_runs(gate_score_spec(n, t_final, None))
    arms = {"fast_roi32": lambda: execute_runs([r.to_dict() for r in runs]),
            "fast_full_frame": lambda: execute_runs([{**r.to_dict(), "fast": {**r.fast, "roi": False}} for r in runs]),
            "standard": lambda: [execute_one(r) for r in runs],
            "fast_roi32_gate_score_off": lambda: execute_runs([r.to_dict() for r in off])}
    arms["fast_roi32"]()  # load the models and build the caches outside the timed rounds
    cpu: dict[str, list[float]] = {k: [] for k in arms}
    rows: dict[str, list] = {}
    for _ in range(rounds):
        for name, fn in arms.items():
            c0 = time.process_time()
            rows[name] = fn()
            cpu[name].append((time.process_time() - c0) / len(runs))
    keys = ("status", "reached", "collided", "termination", "frames", "frames_without_estimate", "frames_gated",
            "measurement.in_gate_frames", "jumps", "steps")
    out: dict = {"runs": len(runs), "t_final_s": t_final, "rounds": rounds, "gate_score": GATE_SCORE, "arms": {}}
    for name, rs in rows.items():
        c = np.asarray(cpu[name])
        out["arms"][name] = {"cpu_s_per_run": float(np.median(c)), "cpu_s_per_run_rounds": c.tolist(),
                             "frames_mean": float(np.mean([r.get("frames") or 0 for r in rs])),
                             "in_gate_frames": int(sum(r.get("measurement.in_gate_frames") or 0 for r in rs)),
                             "reached": sum(bool(r.get("reached")) for r in rs),
                             "fallback": sum("fast.fallback" in r for r in rs),
                             "roi_frames": int(sum(r.get("roi_frames") or 0 for r in rs)),
                             "errors": [r.get("error") for r in rs if r["status"] != "ok"][:2]}
    std = rows["standard"]
    for name in ("fast_roi32", "fast_full_frame"):
        a = out["arms"][name]
        a["ratio_standard_over_fast"] = out["arms"]["standard"]["cpu_s_per_run"] / a["cpu_s_per_run"]
        a["rows_agree"] = sum(all(p.get(k) == q.get(k) for k in keys) for p, q in zip(std, rows[name]))
        a["max_d_final_px"] = max(float(np.hypot(p["final_position_x_px"] - q["final_position_x_px"],
                                                 p["final_position_y_px"] - q["final_position_y_px"]))
                                  for p, q in zip(std, rows[name]))
    return out


def gate_score_clean_compare(n: int, rounds: int) -> dict:
    """The headline's paper-length runs (clean camera, the paper scene from (25, 5), seeds 0..n-1, hybrid at 50 Hz,
    robust loop; the fast loop: vectorised lockstep of all n, ROI 32 px) with ``gate_score`` off and 0.5, in this
    process, interleaved: CPU s per run of each and their ratio (what making the option a default costs the fast
    loop where the camera is clean; the two arms have other run ids, so other renderer seeds)."""
    from sourceseek.experiments.sweep_rows import limit_threads
    from sourceseek.experiments.sweep_run import execute_runs
    from sourceseek.experiments.sweep_spec import plan_runs

    limit_threads()
    fast = {"fast": True, "lockstep": n}
    arms = {name: plan_runs(paper_spec(n, fast, f"bench-clean-{name}", options=opt))
            for name, opt in (("gate_score_off", None), ("gate_score_0.5", {"gate_score": GATE_SCORE}))}
    execute_runs([r.to_dict() for r in arms["gate_score_off"][:2]])  # models and caches outside the timed rounds
    cpu: dict[str, list[float]] = {k: [] for k in arms}
    rows: dict[str, list] = {}
    for _ in range(rounds):
        for name, runs in arms.items():
            c0 = time.process_time()
            rows[name] = execute_runs([r.to_dict() for r in runs])
            cpu[name].append((time.process_time() - c0) / len(runs))
    out: dict = {"runs": n, "rounds": rounds, "arms": {}}
    for name, rs in rows.items():
        out["arms"][name] = {"cpu_s_per_run": float(np.median(cpu[name])), "cpu_s_per_run_rounds": cpu[name],
                             "frames_mean": float(np.mean([r.get("frames") or 0 for r in rs])),
                             "in_gate_frames": int(sum(r.get("measurement.in_gate_frames") or 0 for r in rs)),
                             "reached": sum(bool(r.get("reached")) for r in rs),
                             "fallback": sum("fast.fallback" in r for r in rs),
                             "errors": [r.get("error") for r in rs if r["status"] != "ok"][:2]}
    a = out["arms"]
    out["ratio_on_over_off"] = a["gate_score_0.5"]["cpu_s_per_run"] / a["gate_score_off"]["cpu_s_per_run"]
    return out


def print_gate_score(res: dict) -> None:
    g = res["gate_score"]
    lb, la = res["load_before"], res["load_after"]
    print(f"\n{res['date']}, {res['machine']}; load average (1/5/15 min) before {lb[0]:.1f}/{lb[1]:.1f}/{lb[2]:.1f}, "
          f"after {la[0]:.1f}/{la[1]:.1f}/{la[2]:.1f}; {g['runs']} harsh runs of {g['t_final_s']:g} s, gate_score "
          f"{g['gate_score']:g}, {g['rounds']} interleaved rounds in one process, one core\n")
    print("| arm | CPU s per run (median of rounds) | rounds | x standard loop | rows equal to the standard loop's | max "
          "final-position difference (px) | frames per run | in-gate frames | reached | fast.fallback rows | ROI frames |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, a in g["arms"].items():
        ratio = a.get("ratio_standard_over_fast")
        agree = a.get("rows_agree")
        n_runs = g["runs"]
        print(f"| {name} | {a['cpu_s_per_run']:.3f} | {', '.join(f'{v:.3f}' for v in a['cpu_s_per_run_rounds'])} | "
              f"{fmt(ratio)} | {'–' if agree is None else f'{agree}/{n_runs}'} | "
              f"{fmt(a.get('max_d_final_px'), '.2e')} | {a['frames_mean']:.1f} | {a['in_gate_frames']} | {a['reached']} | "
              f"{a['fallback']} | {a['roi_frames']} |")
    c = res.get("gate_score_clean")
    if c is not None:
        print(f"\nclean paper-length runs, fast loop (vectorised lockstep {c['runs']}, ROI 32 px), {c['rounds']} interleaved "
              f"rounds: CPU s per run with gate_score {GATE_SCORE:g} / off = {c['ratio_on_over_off']:.3f}\n")
        print("| arm | CPU s per run (median) | rounds | frames per run | in-gate frames | reached | fast.fallback rows |")
        print("|---|---|---|---|---|---|---|")
        for name, a in c["arms"].items():
            print(f"| {name} | {a['cpu_s_per_run']:.3f} | {', '.join(f'{v:.3f}' for v in a['cpu_s_per_run_rounds'])} | "
                  f"{a['frames_mean']:.1f} | {a['in_gate_frames']} | {a['reached']}/{c['runs']} | {a['fallback']} |")
    errs = [e for a in g["arms"].values() for e in a["errors"]]
    errs += [e for a in (c or {}).get("arms", {}).values() for e in a["errors"]]
    if errs:
        print("\nERRORS:", *errs, sep="\n")


def fmt(v, spec=".2f"):
    return "–" if v is None else format(v, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer runs: the same table")
    ap.add_argument("--runs", type=int, help="paper-length runs of the headline sweep (default 256; quick 64)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_sweep"))
    ap.add_argument("--lockstep", type=int, default=LOCKSTEP, help=f"runs advanced together per task (default {LOCKSTEP})")
    ap.add_argument("--rows", help="only these sweep rows, comma-separated (of: " + ", ".join(ROWS) + "); the shell "
                    "loop always runs (the ratios' baseline); default: all")
    ap.add_argument("--gate-score", action="store_true", help="only the in-gate score's measurement under harsh: the "
                    "fast loop against the standard loop in one process (see the module docstring)")
    ap.add_argument("--gate-score-runs", type=int, default=4, help="--gate-score: random starts per background "
                    "(default 4: 8 runs)")
    ap.add_argument("--gate-score-t-final", type=float, default=10.0, help="--gate-score: run length, s (default 10)")
    ap.add_argument("--rounds", type=int, default=2, help="--gate-score: interleaved rounds (default 2)")
    ap.add_argument("--gate-score-clean", type=int, default=16, metavar="N", help="--gate-score: also N clean "
                    "paper-length runs in the fast loop with gate_score off and on (default 16; 0: skip)")
    a = ap.parse_args(argv)
    if a.gate_score:
        if a.gate_score_runs < 1 or a.rounds < 1 or not a.gate_score_t_final > 0:
            ap.error("--gate-score-runs and --rounds must be >= 1, --gate-score-t-final > 0")
        a.out.mkdir(parents=True, exist_ok=True)
        res = {"machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
               "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "load_before": os.getloadavg()}
        res["gate_score"] = gate_score_compare(a.gate_score_runs, a.gate_score_t_final, a.rounds)
        if a.gate_score_clean > 0:
            res["gate_score_clean"] = gate_score_clean_compare(a.gate_score_clean, a.rounds)
        res["load_after"] = os.getloadavg()
        (a.out / "bench_sweep_gate_score.json").write_text(json.dumps(res, indent=2, default=float))
        print_gate_score(res)
        return
    if a.lockstep < 1:
        ap.error(f"--lockstep: expected an integer >= 1, got {a.lockstep}")
    only = set(ROWS) if a.rows is None else {r.strip() for r in a.rows.split(",") if r.strip()}
    if only - set(ROWS):
        ap.error(f"--rows: unknown row(s) {', '.join(sorted(only - set(ROWS)))}; use some of {', '.join(ROWS)}")
    lock = a.lockstep
    q = a.quick
    n_fast = a.runs or (64 if q else 256)
    n_full = 32 if not q else 8
    n_std = 8 if not q else 2
    n_shell = 2 if not q else 1  # per shell loop, before and after the headline sweep: 4 x n_shell runs
    n_random = 128 if not q else 64
    n_static = 200 if not q else 40
    shutil.rmtree(a.out, ignore_errors=True)
    a.out.mkdir(parents=True)
    t0 = time.time()
    res = {"machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "load_before": os.getloadavg(),
           "quick": q, "lockstep": lock, "rows": sorted(only)}
    sweeps = {}
    shells = []
    if "fast_roi32_int8" in only:  # build (or find) the cached int8 model here, not inside a timed worker task
        try:
            from sourceseek.experiments.sweep_fast import int8_model
            from sourceseek.perception import load_estimator

            int8_model(load_estimator("yolo").detector)
        except Exception as exc:  # e.g. no onnx package: the row is left out, and said so
            print(f"int8 row left out: {exc}", flush=True)
            only.discard("fast_roi32_int8")
            res["int8_left_out"] = str(exc)
    # the shell loop runs before and after the headline sweep (half each), so that a load that changes
    # during the benchmark weighs on both sides of the ratio
    options = {"fast_roi32_eca5": {"eca_interval": ECA_INTERVAL}}
    for name, n, extra, rs in (("shell", n_shell, None, None), ("fast_roi32", n_fast, {}, None),
                               ("fast_roi32_eca5", n_fast, {}, None),
                               ("shell", n_shell, None, None),
                               ("fast_roi32_int8", n_fast, {"int8": True}, None),
                               ("fast_full_frame", n_full, {"roi": False}, None),
                               ("standard", n_std, None, None),
                               ("fast_roi32_random_starts", n_random, {}, n_random)):
        if name == "shell":
            print(f"shell loop: 2 x {n} `sourceseek run` ...", flush=True)
            shells.append(shell_loop(n, a.out / "shell", f"p{len(shells)}"))
            continue
        if name not in only:
            continue
        # every worker gets a task: at most half the runs per lockstep batch
        fast = {"fast": True, "lockstep": max(1, min(lock, -(-n // 2)))}
        print(f"sweep {name}: {n} runs ...", flush=True)
        spec = paper_spec(n, None if extra is None else {**fast, **extra}, f"bench-{name}", random_starts=rs,
                          options=options.get(name))
        sweeps[name] = sweep_rate(spec, a.out / name)
        sweeps[name]["lockstep"] = fast["lockstep"] if extra is not None else None
    sh = res["shell_loop"] = shell_total(shells)
    for name, s in sweeps.items():
        s["ratio_vs_shell_loop"] = s["runs_per_hour"] / sh["runs_per_hour"] if s["runs_per_hour"] else None
        s["cpu_ratio_vs_shell_loop"] = sh["cpu_s_per_run"] / s["cpu_s_per_run"] if s["cpu_s_per_run"] else None
        s["stats"] = summary_stats(s["rows"])
    pairs = (("fast_roi32", "standard"), ("fast_roi32_eca5", "fast_roi32"), ("fast_roi32_int8", "fast_roi32"),
             ("fast_roi32", "fast_full_frame"), ("fast_full_frame", "standard"))
    res["accuracy"] = {f"{x} vs {y}": compare(sweeps[x]["rows"], sweeps[y]["rows"]) for x, y in pairs
                       if x in sweeps and y in sweeps}
    res["sweeps"] = {k: {kk: vv for kk, vv in s.items() if kk != "rows"} for k, s in sweeps.items()}
    if "static_roi" in only:
        print(f"static ROI accuracy: {n_static} frames x 8 conditions ...", flush=True)
        res["static_roi_accuracy"] = static_roi_accuracy(n_static)
    res["load_after"] = os.getloadavg()
    res["bench_wall_s"] = time.time() - t0
    (a.out / "bench_sweep.json").write_text(json.dumps(res, indent=2, default=float))

    lb, la = res["load_before"], res["load_after"]
    print(f"\n{res['date']}, {res['machine']}; load average (1/5/15 min) before {lb[0]:.1f}/{lb[1]:.1f}/{lb[2]:.1f}, "
          f"after {la[0]:.1f}/{la[1]:.1f}/{la[2]:.1f}; benchmark wall {res['bench_wall_s'] / 60:.1f} min"
          f"{' (--quick)' if q else ''}\n")
    print("| paper-length runs, 2 cores | runs | runs/hour (wall) | x shell loop | CPU s per run | runs/hour at 2 full "
          "cores (CPU) | x shell loop (CPU) | frames/s | reached | collided | time to source median (s) | perception "
          "RMSE median / max (px) | full-frame re-acquisitions per run |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print(f"| `sourceseek run --no-animation`, 2 shell loops | {sh['runs']} | {sh['runs_per_hour']:,.0f} | 1.00 | "
          f"{sh['cpu_s_per_run']:.2f} | {sh['runs_per_hour_cpu']:,.0f} | 1.00 | – | "
          f"{sh['reached']}/{sh['runs']} | – | {', '.join(fmt(v, '.3f') for v in sh['time_to_source_s'])} | – | – |")
    def ls(name):
        return res["sweeps"][name]["lockstep"]

    labels = {"fast_roi32": lambda: f"**sweep, fast loop: vectorised lockstep {ls('fast_roi32')}, ROI 32 px, fp32**",
              "fast_roi32_eca5": lambda: f"sweep, fast loop, ROI 32 px, ECA every {ECA_INTERVAL} frames "
                                         f"(`eca_interval = {ECA_INTERVAL}`)",
              "fast_roi32_int8": lambda: "sweep, fast loop, ROI 32 px, YOLOv10 int8 on the crops (`int8 = true`, an "
                                         "option: accuracy below)",
              "fast_full_frame": lambda: f"sweep, fast loop: vectorised lockstep {ls('fast_full_frame')}, full frame",
              "standard": lambda: "sweep, standard loop (`run_closed_loop` per run)",
              "fast_roi32_random_starts": lambda: "sweep, fast loop (ROI 32), random starts (lengths differ)"}
    for name, s in res["sweeps"].items():
        st = s["stats"]
        print(f"| {labels[name]()} | {s['runs']} | {s['runs_per_hour']:,.0f} | {fmt(s['ratio_vs_shell_loop'])} | "
              f"{fmt(s['cpu_s_per_run'], '.3f')} | {fmt(s['runs_per_hour_cpu'], ',.0f')} | "
              f"{fmt(s['cpu_ratio_vs_shell_loop'])} | {s['frames_per_s']:,.0f} | {s['reached']}/{s['ok']} | {s['collided']} | "
              f"{fmt(st['time_to_source_median_s'], '.3f')} | {fmt(st['rmse_median_px'], '.3f')} / "
              f"{fmt(st['rmse_max_px'], '.3f')} | {fmt(s['roi_full_frames_mean'], '.1f')} |")
    print("\n| same seeds | runs | same (reached, collided) | max abs difference: time to source (s) / perception "
          "RMSE (px) / min clearance (px) / final position (px) |")
    print("|---|---|---|---|")
    for k, c in res["accuracy"].items():
        print(f"| {k} | {c['runs']} | {c['same_outcome']}/{c['runs']} | {fmt(c['max_dt_source_s'], '.3f')} / "
              f"{fmt(c['max_d_rmse_px'], '.4f')} / {fmt(c['max_d_clearance_px'], '.3f')} / "
              f"{fmt(c['max_d_final_px'], '.3f')} |")
    if "static_roi_accuracy" in res:
        print(f"\n| static YOLOv10, {n_static} frames | full frame RMSE / max / no estimate (px) | ROI 32 px | ROI 64 px |")
        print("|---|---|---|---|")
    for cond, d in res.get("static_roi_accuracy", {}).items():
        cells = [f"{d[k]['rmse_px']:.3f} / {d[k]['max_px']:.2f} / {d[k]['no_estimate']}" for k in ("full", "roi32", "roi64")]
        print(f"| {cond} | " + " | ".join(cells) + " |")
    errs = [e for s in res["sweeps"].values() for e in s["errors"]]
    if errs:
        print("\nERRORS:", *errs, sep="\n")


if __name__ == "__main__":
    main()
