"""The hybrid extremum-seeking controller as a Gymnasium policy, next to a random policy.

    python examples/gym_hybrid_policy.py                                   # paper scene, exact positions
    python examples/gym_hybrid_policy.py --scenario examples/three_obstacles.toml --position-source noisy
    python examples/gym_hybrid_policy.py --position-source hybrid          # camera + ECA + detectors in the loop
    python examples/gym_hybrid_policy.py --position-source hybrid --degrade "clean;6s=harsh;12s=clean"

Needs the gym extra (pip install 'sourceseek[gym]'). Replace ``policy`` by your own agent: it receives the
same observation dict and returns a velocity (px/s).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import sourceseek.envs  # noqa: F401  (registers sourceseek/SourceSeek-v0)
from sourceseek.envs import ENV_ID, HybridESPolicy
from sourceseek.world.scenario import load_scenario


def episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(obs)
    ret, t0 = 0.0, time.perf_counter()
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        ret += r
        if terminated or truncated:
            return ret, info, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=None, help="scenario TOML (default: the paper's scene)")
    ap.add_argument("--position-source", default="exact", choices=["exact", "noisy", "yolo", "rtdetr", "hybrid"])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--start", default="scenario", choices=["scenario", "random"])
    ap.add_argument("--degrade", default=None, help="camera model or camera-condition schedule on top of the "
                    "scenario's [degrade], e.g. harsh or 'clean;6s=harsh;12s=clean' (times from reset)")
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario)
    env = gym.make(ENV_ID, scenario=sc, observation="position", position_source=args.position_source,
                   start=args.start, degrade=args.degrade)
    base = env.unwrapped
    hybrid = HybridESPolicy(base.scenario, dt=base.dt)
    rng = np.random.default_rng(0)
    policies = {"HybridESPolicy": hybrid,
                "random": lambda obs: rng.uniform(-base.u_max, base.u_max, 2)}
    for name, pol in policies.items():
        for k in range(args.episodes):
            ret, info, wall = episode(env, pol, seed=k)
            print(f"{name:15s} episode {k}: return {ret:+.4f}  reached={info['reached']}  "
                  f"collided={info['collided']}  t={info['t']:.2f} s  camera {info['camera']!r}  wall {wall:.1f} s"
                  + (f"  jumps={pol.jumps}" if isinstance(pol, HybridESPolicy) else ""))
            if name == "random":
                break  # a random walk is truncated at t_final: one episode makes the point
    env.close()


if __name__ == "__main__":
    main()
