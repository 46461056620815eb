"""Gymnasium interface (the ``[gym]`` extra): ``sourceseek/SourceSeek-v0`` and the hybrid
controller as a ready policy.

    import gymnasium as gym
    import sourceseek.envs                      # registers sourceseek/SourceSeek-v0
    from sourceseek.envs import HybridESPolicy
    env = gym.make("sourceseek/SourceSeek-v0", observation="position")
    obs, info = env.reset(seed=0)
    policy = HybridESPolicy(env.unwrapped.scenario, dt=env.unwrapped.dt).reset(obs)
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break

See :mod:`sourceseek.envs.source_seek` for the spaces, units, reward and termination.
"""

from .policy import HybridESPolicy

try:
    import gymnasium as _gym
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError("sourceseek.envs needs gymnasium: pip install 'sourceseek[gym]'") from exc

from .source_seek import OBSERVATIONS, POSITION_SOURCES, ResetNeeded, SourceSeekEnv

ENV_ID = "sourceseek/SourceSeek-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="sourceseek.envs.source_seek:SourceSeekEnv",
                  disable_env_checker=False)

__all__ = ["SourceSeekEnv", "HybridESPolicy", "ENV_ID", "OBSERVATIONS", "POSITION_SOURCES", "ResetNeeded"]
