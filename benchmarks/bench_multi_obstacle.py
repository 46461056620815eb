"""Several obstacles and the Gymnasium env: outcome figures for benchmarks/RESULTS.md (issue 12).

    PYTHONPATH=src python benchmarks/bench_multi_obstacle.py [--starts 240]

1. examples/three_obstacles.toml: N random starts (seed 12, >= 10 px outside every covering and the
   source), exact positions, batched solver, hybrid controller and smooth baseline on the same starts;
2. examples/obstacles_on_the_line.toml: starts whose straight line to the source crosses both rocks, and
   the smooth baseline's stalling start behind the first rock (bisection), hybrid vs smooth;
3. SourceSeek-v0 with HybridESPolicy vs simulate() (exact positions, RK4): time to source, jumps, env steps
   per second; also with the hybrid perception (ECA + detectors at 50 Hz) as the position source.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from sourceseek.closedloop.simulate import simulate
from sourceseek.experiments.sweep import random_starts, sweep_starts
from sourceseek.world.scenario import load_scenario, paper_scenario

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", type=int, default=240)
    args = ap.parse_args()
    out = {"machine": platform.processor() or platform.machine(), "date": time.strftime("%Y-%m-%d")}
    sc3 = load_scenario(ROOT / "examples" / "three_obstacles.toml")
    S = random_starts(sc3, args.starts, seed=12)
    for ctrl in (None, "smooth"):
        r = sweep_starts(sc3, S, baseline=ctrl, t_final=60.0)
        s = r.summary()
        causes: dict[str, int] = {}
        for f in s["failures"]:
            causes[f["cause"]] = causes.get(f["cause"], 0) + 1
        out[f"three_obstacles_{ctrl or 'hybrid'}"] = {k: s[k] for k in (
            "starts", "reached", "collided", "time_to_source_s_median", "time_to_source_s_max", "min_clearance_px",
            "jumps_max", "v_saturations", "left_map", "wall_s", "robot_steps")} | {
            "jumps_median": float(np.median(r.jumps)), "failure_causes": causes}
        print(ctrl or "hybrid", json.dumps(out[f"three_obstacles_{ctrl or 'hybrid'}"]), flush=True)
    line = load_scenario(ROOT / "examples" / "obstacles_on_the_line.toml")
    rows = []
    for st in [(5.0, 30.0), (10.0, 30.0), (15.0, 30.0), (10.0, 27.0), (10.0, 33.0), (20.0, 30.5)]:
        for ctrl in (None, "smooth"):
            s = simulate(line, start_px=st, baseline=ctrl).summary()
            rows.append({"start": st, "controller": s["controller"], "reached": s["reached"],
                         "collided": s["collided"], "time_to_source_s": s["time_to_source_s"], "jumps": s["jumps"],
                         "min_clearance_px": round(s["min_clearance_px"], 2), "final_px": s["final_position_px"]})
            print(json.dumps(rows[-1]), flush=True)
    out["on_the_line"] = rows
    from sourceseek.experiments.sweep import find_stalling_start

    t0 = time.perf_counter()
    st = find_stalling_start(line, x_px=10.0, y_lo_px=27.0, y_hi_px=33.0)
    stall = {"bisection": st, "bisection_wall_s": time.perf_counter() - t0}
    for ctrl in (None, "smooth"):
        s = simulate(line, start_px=(10.0, st["y_px"]), baseline=ctrl).summary()
        stall[s["controller"]] = {k: s[k] for k in ("reached", "collided", "time_to_source_s", "jumps",
                                                     "min_clearance_px", "final_position_px")}
    out["on_the_line_stalling_start"] = stall
    print(json.dumps(stall), flush=True)
    try:
        from sourceseek.envs import HybridESPolicy, SourceSeekEnv
    except ImportError:
        print("gymnasium missing: env part skipped")
    else:
        two = load_scenario(ROOT / "examples" / "two_obstacles.toml")
        for name, sc, start, src in (("paper", paper_scenario(), (25.0, 5.0), "exact"),
                                     ("three_obstacles", sc3, (10.0, 30.0), "exact"),
                                     ("paper_hybrid_perception", paper_scenario(), (25.0, 5.0), "hybrid"),
                                     ("two_obstacles_hybrid_perception", two, (25.0, 5.0), "hybrid")):
            env = SourceSeekEnv(scenario=sc, position_source=src)
            obs, _ = env.reset(seed=0, options={"start": start})
            pol = HybridESPolicy(sc, dt=env.dt).reset(obs)
            n, t0 = 0, time.perf_counter()
            while True:
                obs, r, te, tr, info = env.step(pol(obs))
                n += 1
                if te or tr:
                    break
            wall = time.perf_counter() - t0
            ref = simulate(sc, start_px=start).summary()
            out[f"env_{name}"] = {"start": start, "position_source": src, "env_reached": info["reached"],
                                  "env_collided": info["collided"], "env_t_s": info["t"],
                                  "frames": info["frames"], "frames_without_estimate": info["frames_without_estimate"],
                                  "frames_out_of_view": info["frames_out_of_view"],
                                  "env_jumps": pol.jumps, "simulate_t_s": ref["time_to_source_s"],
                                  "simulate_jumps": ref["jumps"], "steps": n, "steps_per_s": n / wall}
            print(name, json.dumps(out[f"env_{name}"]), flush=True)
    (ROOT / "benchmarks" / "multi_obstacle.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
