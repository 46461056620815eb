"""Starts near the obstacle: the default initial dither direction against the map-centre ("outward")
rule alone.

    python benchmarks/near_obstacle_starts.py            # paper scene, 12 angles x 9 gaps, 40 s horizon, exact positions
    python benchmarks/near_obstacle_starts.py --source oracle --loop paper --gaps 3,4 --angles 4   # camera loop

``--source exact`` runs ``simulate`` with exact positions; any other value is a position source of
``sourceseek run --detector`` (e.g. ``oracle``, ``yolo``) in the camera loop (``run_closed_loop``) with
``--loop`` (paper or robust) at ``--camera-rate`` Hz.

For each start (the obstacle disc's edge + gap, at each angle; starts the scene refuses are skipped) it
runs ``simulate`` twice: with ``mu_angle=None`` (the default, :func:`sourceseek.closedloop.simulate.outward_mu_angle`)
and with mu0 pointing from the map centre to the start. Prints reached / collided counts per gap.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sourceseek.closedloop.simulate import simulate
from sourceseek.world.scenario import ScenarioError, paper_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--gaps", default="2,3,4,5,6,8,10,12,15", help="px from the obstacle disc's edge")
    ap.add_argument("--angles", type=int, default=12, help="starts per gap, evenly spaced")
    ap.add_argument("--t-final", type=float, default=40.0)
    ap.add_argument("--source", default="exact", help="exact, or a --detector of sourceseek run (oracle, yolo, ...)")
    ap.add_argument("--loop", default="robust", choices=("paper", "robust"))
    ap.add_argument("--camera-rate", type=float, default=50.0, help="Hz (camera loop only)")
    a = ap.parse_args()
    sc = paper_scenario()
    (o,) = sc.obstacles
    rows, t0 = [], time.perf_counter()
    if a.source == "exact":
        def one(p, mu):
            return simulate(sc, start_px=p, mu_angle=mu, t_final=a.t_final)
    else:
        from sourceseek.closedloop.camera import LoopOptions, run_closed_loop

        opts = LoopOptions(detector=a.source, camera_rate_hz=a.camera_rate, loop=a.loop, seed=0)

        def one(p, mu):
            return run_closed_loop(sc, options=opts, start_px=p, mu_angle=mu, t_final=a.t_final).sim
        print(f"camera loop: {a.source}, {a.loop} loop, {a.camera_rate:g} Hz")
    print("| gap px | starts | default: reached / collided | outward only: reached / collided |")
    print("|---|---|---|---|")
    for gap in (float(g) for g in a.gaps.split(",")):
        n, res = 0, {"default": [0, 0], "outward": [0, 0]}
        for th in np.linspace(0, 2 * np.pi, a.angles, endpoint=False):
            p = (o.center[0] + (o.radius + gap) * np.cos(th), o.center[1] + (o.radius + gap) * np.sin(th))
            try:
                p = sc.validate_start(p, "start")
            except ScenarioError:
                continue
            n += 1
            outward = float(np.arctan2(p[1] - sc.map.height / 2, p[0] - sc.map.width / 2))
            for name, mu in (("default", None), ("outward", outward)):
                r = one(p, mu)
                res[name][0] += bool(r.reached)
                res[name][1] += bool(r.collided)
        rows.append((gap, n, res))
        print(f"| {gap:g} | {n} | {res['default'][0]} / {res['default'][1]} | {res['outward'][0]} / {res['outward'][1]} |")
    tot = {k: [sum(r[2][k][i] for r in rows) for i in (0, 1)] for k in ("default", "outward")}
    print(f"| all | {sum(r[1] for r in rows)} | {tot['default'][0]} / {tot['default'][1]} | "
          f"{tot['outward'][0]} / {tot['outward'][1]} |")
    print(f"wall {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
