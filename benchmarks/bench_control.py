"""Benchmarks of the hybrid solver and the controller (issue 2). Not a test: prints numbers.

    nice .venv/bin/python benchmarks/bench_control.py [--quick]

1. One run of the paper's scene at dt = 1e-3: until it reaches the source, and the full
   60 simulated seconds (no stop on reaching), with the pure-Python fast path; the
   generic numpy-RK4 path of the same closed loop (a plain flow_map) is the baseline.
2. Batched mode: 1,000 robots x 60 simulated seconds (no stop on reaching, so every
   robot takes 60,000 steps): robot-steps per second in one process and in 2 worker
   processes, and the ratio to running robots one by one with the fast scalar path
   (timed on a subset, per robot-step).
3. scipy.integrate.solve_ivp (RK45, events for the mode switch and the source region)
   on the same scene, as a user would write it, against sourceseek.hybrid.solve.

Wall times are medians of repeats; CPU time (process_time) is printed too, because the
machine is shared.
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time

import numpy as np

from sourceseek.closedloop.adapter import build_controller, scene_events
from sourceseek.experiments.sweep import random_starts
from sourceseek.hybrid import Event, HybridSystem, solve, solve_batch
from sourceseek.units import px_to_units
from sourceseek.world.scenario import paper_scenario


def timed(fn, repeat):
    walls, cpus, out = [], [], None
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), out


def generic_numpy_system(seeker):
    """The same closed loop written the plain way: numpy state, flow_map integrated by the
    solver's RK4 (mu integrated too, then renormalised by nothing: this is the baseline)."""
    p = seeker.params
    Vs = seeker.scalar_V()
    aw, g, om = p.a * p.omega, 2 * p.k / p.a, p.omega

    def F(x, t, j):
        v = Vs(int(x[4]), x[0], x[1])
        m1, m2 = x[2], x[3]
        return np.array([aw * m2 - g * v * m1, -aw * m1 - g * v * m2, om * m2, -om * m1, 0.0])

    def sets(x, t, j):
        q = x[4]
        v1, v2 = Vs(1, x[0], x[1]), Vs(2, x[0], x[1])
        vq, vo = (v1, v2) if q == 1 else (v2, v1)
        return vq <= p.chi * vo, vq >= (p.chi - p.lam) * vo

    def G(x, t, j):
        y = x.copy()
        y[4] = 3 - y[4]
        return y

    return HybridSystem(flow_map=F, jump_map=G, flow_set=lambda x, t, j: sets(x, t, j)[0],
                        jump_set=lambda x, t, j: sets(x, t, j)[1], sets=sets)


def bench_single(sc, repeat):
    print("## 1. one run of the paper's scene, dt = 1e-3 s (pure-Python fast path)")
    seeker = build_controller(sc)
    dt = sc.sim.dt
    x0p = px_to_units(sc.robot.start)
    for label, events in (("until reached", scene_events(sc)), ("full 60 s, no stop", [])):
        def run():
            h = seeker.build(None, dt=dt)
            return solve(h.system, h.initial_state(x0p), t_span=(0, 60.0), dt=dt, j_max=10_000,
                         priority=seeker.params.priority, events=events, zeno_rate=None)
        w, c, sol = timed(run, repeat)
        print(f"{label}: wall {w:.3f} s (cpu {c:.3f} s), {sol.n_steps} steps, {sol.n_steps / w:,.0f} steps/s, "
              f"t_end {sol.t_final:.3f} s, jumps {sol.n_jumps}, event {sol.event}")
        if not events:
            w_fast = w
    gen = generic_numpy_system(seeker)

    def run_gen():
        return solve(gen, seeker.build(None, dt=dt).initial_state(x0p), t_span=(0, 10.0), dt=dt, j_max=10_000,
                     priority=seeker.params.priority, zeno_rate=None)
    w, c, sol = timed(run_gen, 1)
    print(f"baseline, generic numpy RK4 path, 10 s: wall {w:.3f} s -> 60 s extrapolated {6 * w:.2f} s; "
          f"fast path is {6 * w / w_fast:.1f}x faster")


def _run_batch(sc, t_final, X):
    seeker = build_controller(sc)
    hb = seeker.build_batch()
    return solve_batch(hb.system, hb.initial_state(X), t_span=(0, t_final), dt=sc.sim.dt, j_max=100_000,
                       priority=seeker.params.priority, zeno_rate=None)


def bench_batch(sc, n_robots, t_final, repeat, n_scalar):
    print(f"## 2. batched: {n_robots} robots x {t_final:g} s, dt = {sc.sim.dt:g} s (no stop on reaching)")
    seeker = build_controller(sc)
    S = random_starts(sc, n_robots, seed=1)
    X0u = px_to_units(S)
    dt = sc.sim.dt
    steps = int(round(t_final / dt))

    run_batch = functools.partial(_run_batch, sc, t_final)
    w1, c1, b = timed(lambda: run_batch(X0u), repeat)
    rs = int(b.n_steps.sum())
    print(f"1 process: wall {w1:.2f} s (cpu {c1:.2f} s), {rs:,} robot-steps, {rs / w1:,.0f} robot-steps/s "
          f"(per cpu-s {rs / c1:,.0f})")
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    def run_par():
        with ProcessPoolExecutor(2, mp_context=mp.get_context("fork")) as ex:
            return list(ex.map(run_batch, np.array_split(X0u, 2)))
    w2, _, parts = timed(run_par, repeat)
    rs2 = sum(int(p.n_steps.sum()) for p in parts)
    print(f"2 processes: wall {w2:.2f} s, {rs2 / w2:,.0f} robot-steps/s")
    # one by one, fast scalar path, on a subset
    sub = X0u[:n_scalar]

    def one_by_one():
        n = 0
        for x in sub:
            h = seeker.build(None, dt=dt)
            sol = solve(h.system, h.initial_state(x), t_span=(0, t_final), dt=dt, j_max=100_000,
                        priority=seeker.params.priority, zeno_rate=None, record_every=steps)
            n += sol.n_steps
        return n
    w3, c3, n = timed(one_by_one, 1)
    per = n / w3
    print(f"one by one (fast scalar path, {n_scalar} robots): {per:,.0f} robot-steps/s -> "
          f"{n_robots} robots would take {n_robots * steps / per:.0f} s")
    print(f"ratio batched/one-by-one: 1 process {rs / w1 / per:.1f}x, 2 processes {rs2 / w2 / per:.1f}x")
    # agreement of batch and scalar on the subset
    hb_last = b.x_final[:n_scalar]
    h = seeker.build(None, dt=dt)
    sol = solve(h.system, h.initial_state(sub[0]), t_span=(0, t_final), dt=dt, j_max=100_000,
                priority=seeker.params.priority, zeno_rate=None, record_every=steps)
    print(f"batch vs scalar, robot 0 final state max |diff| = {np.max(np.abs(hb_last[0] - sol.x_final)):.2e}")


def bench_scipy(sc, repeat):
    from scipy.integrate import solve_ivp

    print("## 3. scipy solve_ivp (RK45 + events) vs sourceseek.hybrid.solve, paper's scene until reached")
    seeker = build_controller(sc)
    p = seeker.params
    Vs = seeker.scalar_V()
    aw, g, om = p.a * p.omega, 2 * p.k / p.a, p.omega
    sx, sy = (float(v) for v in px_to_units(sc.source.center))
    rs = sc.source.radius / 100
    thr = p.chi if p.priority == "flow" else p.chi - p.lam
    x0 = px_to_units(sc.robot.start)

    def scipy_run(rtol):
        q = seeker.initial_mode(*x0)
        y = np.array([x0[0], x0[1], 1.0, 0.0])
        t, jumps, nfev = 0.0, 0, 0
        while t < 60.0:
            def f(t_, y_):
                v = Vs(q, y_[0], y_[1])
                return [aw * y_[3] - g * v * y_[2], -aw * y_[2] - g * v * y_[3], om * y_[3], -om * y_[2]]

            def switch(t_, y_):
                return Vs(q, y_[0], y_[1]) - thr * Vs(3 - q, y_[0], y_[1])
            switch.terminal, switch.direction = True, 1

            def reached(t_, y_):
                return (y_[0] - sx) ** 2 + (y_[1] - sy) ** 2 - rs ** 2
            reached.terminal, reached.direction = True, -1
            r = solve_ivp(f, (t, 60.0), y, method="RK45", rtol=rtol, atol=rtol * 1e-3, events=[switch, reached])
            nfev += r.nfev
            t, y = r.t[-1], r.y[:, -1]
            if r.status == 1 and r.t_events[1].size:
                return t, jumps, nfev
            if r.status == 1:
                q, jumps = 3 - q, jumps + 1
                t = t + 1e-12
        return None, jumps, nfev

    def ours():
        h = seeker.build(None, dt=sc.sim.dt)
        return solve(h.system, h.initial_state(x0), t_span=(0, 60.0), dt=sc.sim.dt, j_max=10_000,
                     priority=p.priority, events=scene_events(sc), zeno_rate=None)
    w0, _, sol = timed(ours, repeat)
    print(f"sourceseek.hybrid.solve (RK4, dt 1e-3): wall {w0:.3f} s, reached at {sol.event_times.get('reached')} s, "
          f"jumps {sol.n_jumps}, {4 * sol.n_steps} flow evaluations")
    for rtol in (1e-6, 1e-8):
        w, _, (tr, jumps, nfev) = timed(lambda: scipy_run(rtol), 1)
        print(f"solve_ivp RK45 rtol {rtol:g}: wall {w:.3f} s, reached at {tr} s, jumps {jumps}, {nfev} evaluations; "
              f"ratio scipy/sourceseek {w / w0:.1f}x")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer robots and repeats")
    a = ap.parse_args()
    sc = paper_scenario()
    print(f"# bench_control ({time.strftime('%Y-%m-%d %H:%M')}), numpy {np.__version__}")
    bench_single(sc, 1 if a.quick else 3)
    bench_batch(sc, 200 if a.quick else 1000, 10.0 if a.quick else 60.0, 1, 5 if a.quick else 10)
    bench_scipy(sc, 1 if a.quick else 3)


if __name__ == "__main__":
    main()
