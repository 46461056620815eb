"""The Gymnasium env under a camera-condition schedule (benchmarks/RESULTS.md, "envs, session 7").

    python benchmarks/bench_env_schedule.py steps [ROUNDS]    # env steps per CPU second, plain vs schedule
    python benchmarks/bench_env_schedule.py policy            # HybridESPolicy, hybrid perception, plain vs schedule

``steps``: CPU time (time.process_time) of 2,000-step episodes, the plain camera and a schedule interleaved round
by round in one process: position observation with exact positions (no camera: the schedule's bookkeeping alone),
and image observation at 50 Hz with a schedule whose three segments are all "mild" against the plain "mild" camera
(the same frames, checked byte for byte, so the difference is the schedule's mechanism, not the render).
``policy``: the paper's start, HybridESPolicy on the env's hybrid-perception estimate, plain clean camera vs
"clean;6s=harsh;12s=clean": outcome, time, and per segment of the last frame the frames without an estimate.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from sourceseek.envs import HybridESPolicy, SourceSeekEnv


def _episode(env, seed, n):
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed, options={"start": (20.0, 40.0)})
    frames = [obs.get("image")]
    t = time.process_time()
    for _ in range(n):
        obs, _, te, tr, info = env.step(env.action_space.sample() * 0.02)
        if "image" in obs and len(frames) < info["frames"]:  # a frame was taken at this step
            frames.append(obs["image"])
        if te or tr:
            break
    return time.process_time() - t, frames


def steps(rounds: int = 5, n: int = 2000) -> None:
    print("load", os.getloadavg(), time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), flush=True)
    pairs = {
        "position, exact": (dict(observation="position", position_source="exact"),
                            dict(observation="position", position_source="exact",
                                 degrade="clean;0.5s=harsh;1s..1.5s=clean")),
        "image 50 Hz, mild": (dict(observation="image", degrade="mild"),
                              dict(observation="image", degrade="mild;0.5s=mild;1s=mild")),
    }
    for name, (plain_kw, sched_kw) in pairs.items():
        plain, sched = SourceSeekEnv(t_final=10.0, **plain_kw), SourceSeekEnv(t_final=10.0, **sched_kw)
        cpu = {"plain": [], "schedule": []}
        for r in range(rounds):
            tp, fp = _episode(plain, r, n)
            ts, fs = _episode(sched, r, n)
            cpu["plain"].append(tp)
            cpu["schedule"].append(ts)
            if fp[0] is not None:
                assert len(fp) == len(fs) and all(np.array_equal(a, b) for a, b in zip(fp, fs)), "frames differ"
        p, s = np.median(cpu["plain"]), np.median(cpu["schedule"])
        ratios = [b / a for a, b in zip(cpu["plain"], cpu["schedule"])]
        print(f"{name}: plain {n / p:,.0f} steps/CPU s, schedule {n / s:,.0f} (median over {rounds} rounds; "
              f"schedule/plain CPU per round {min(ratios):.3f}-{max(ratios):.3f})", flush=True)
    print("load", os.getloadavg(), flush=True)


def policy() -> None:
    print("load", os.getloadavg(), time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), flush=True)
    for degrade in (None, "clean;6s=harsh;12s=clean"):
        env = SourceSeekEnv(observation="position", position_source="hybrid", degrade=degrade)
        obs, _ = env.reset(seed=0)
        pol = HybridESPolicy(env.scenario, dt=env.dt).reset(obs)
        per: dict[int, list] = {}  # frame segment -> [name, frames, frames without an estimate]
        last, missed = 1, 0
        t0, w0 = time.process_time(), time.perf_counter()
        while True:
            obs, _, te, tr, info = env.step(pol(obs))
            if info["frames"] > last:  # a frame was taken at this step
                d = per.setdefault(info["frame_segment"], [env.camera_schedule.segments[info["frame_segment"]].label
                                                           if env.camera_schedule else "plain", 0, 0])
                d[1] += 1
                d[2] += info["frames_without_estimate"] - missed
                last, missed = info["frames"], info["frames_without_estimate"]
            if te or tr:
                break
        cpu, wall = time.process_time() - t0, time.perf_counter() - w0
        print(f"degrade={degrade!r}: reached={info['reached']} collided={info['collided']} t={info['t']:.3f} s "
              f"frames={info['frames']} without estimate={info['frames_without_estimate']} jumps={pol.jumps} "
              f"camera at end={info['camera']!r}; CPU {cpu:.1f} s, wall {wall:.1f} s; per segment (name, frames after "
              f"reset, without estimate): {[per[k] for k in sorted(per)]}", flush=True)
    print("load", os.getloadavg(), flush=True)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "steps"
    if what == "steps":
        steps(int(sys.argv[2]) if len(sys.argv) > 2 else 5)
    elif what == "policy":
        policy()
    else:
        raise SystemExit(f"unknown {what!r}: use steps or policy")
