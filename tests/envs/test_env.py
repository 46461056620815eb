"""sourceseek.envs: the Gymnasium environment and the hybrid controller as a policy (issue 12)."""

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import sourceseek.envs  # noqa: E402,F401  (registers sourceseek/SourceSeek-v0)
from gymnasium.utils.env_checker import check_env  # noqa: E402

from sourceseek.closedloop.simulate import simulate  # noqa: E402
from sourceseek.envs import ENV_ID, HybridESPolicy, SourceSeekEnv  # noqa: E402
from sourceseek.world.scenario import ScenarioError, load_scenario, paper_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def run_policy(env, policy, obs, max_steps=None):
    ret, n = 0.0, 0
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        ret += r
        n += 1
        if terminated or truncated or (max_steps and n >= max_steps):
            return ret, info, terminated, truncated


@pytest.mark.parametrize("observation", ["position", "image", "both"])
def test_check_env_passes(observation):
    env = gym.make(ENV_ID, observation=observation, position_source="noisy", start="random")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # gymnasium's advice to normalise the Box action to [-1, 1]
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"position": {"position", "signal"}, "image": {"image", "signal"},
                        "both": {"image", "position", "signal"}}[observation]
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (120, 200, 3)


def test_policy_reaches_from_the_paper_start_like_simulate():
    env = SourceSeekEnv()
    obs, _ = env.reset(seed=0)
    policy = HybridESPolicy(env.scenario, dt=env.dt).reset(obs)
    ret, info, terminated, truncated = run_policy(env, policy, obs)
    assert terminated and info["reached"] and not info["collided"]
    ref = simulate(paper_scenario()).time_to_source_s          # RK4 with exact positions: 18.107 s
    assert info["t"] == pytest.approx(ref, abs=0.05)
    assert info["actions_clipped"] == 0 and policy.jumps == 0
    # the return is the progress in J from start to end: J(end) - J(start), J <= 0 with maximum 0 at the source
    j0 = float(env._field.values(0.25, 0.05))
    assert ret == pytest.approx(float(env._field.values(*(info["true_position_px"] / 100))) - j0, abs=1e-9)
    assert 0.4 < ret < 0.5


def test_policy_switches_and_reaches_in_a_three_obstacle_env():
    sc = load_scenario(ROOT / "examples" / "three_obstacles.toml")
    env = SourceSeekEnv(scenario=sc, position_source="noisy", noise_px=0.3)
    obs, _ = env.reset(seed=1, options={"start": (10.0, 30.0)})
    policy = HybridESPolicy(sc, dt=env.dt).reset(obs)
    _, info, terminated, _ = run_policy(env, policy, obs)
    assert terminated and info["reached"] and not info["collided"]
    assert policy.jumps > 0


def test_seeded_reset_gives_identical_episodes():
    def episode(seed):
        env = SourceSeekEnv(observation="both", position_source="noisy", start="random", t_final=0.3)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs["position"].copy(), obs["image"].copy()]
        rewards = []
        while True:
            obs, r, te, tr, info = env.step(env.action_space.sample())
            out += [obs["position"].copy(), obs["image"][::8, ::8].copy()]
            rewards.append(r)
            if te or tr:
                return out, rewards, info

    a, b, c = episode(5), episode(5), episode(6)
    assert len(a[0]) == len(b[0]) and all(np.array_equal(x, y) for x, y in zip(a[0], b[0]))
    assert a[1] == b[1] and a[2]["t"] == b[2]["t"]
    assert not np.array_equal(a[0][0], c[0][0])                     # another seed, another start


def test_bad_actions_and_options_name_the_field():
    env = SourceSeekEnv()
    env.reset(seed=0)
    for bad in (np.zeros(3), np.zeros((2, 1)), "fast", [np.nan, 0.0]):
        with pytest.raises(ScenarioError) as err:
            env.step(bad)
        assert err.value.field_name == "action" and "Fix:" in str(err.value)
    _, _, _, _, info = env.step(np.array([5e4, 0.0]))
    assert info["actions_clipped"] == 1 and info["true_position_px"][0] == pytest.approx(25.0 + 1000 * 1e-3)
    with pytest.raises(ScenarioError, match="observation"):
        SourceSeekEnv(observation="pixels")
    with pytest.raises(ScenarioError, match="options.start"):
        env.reset(options={"start": (44.0, 30.0)})                 # inside the covering
    with pytest.raises(ScenarioError, match="position estimate"):
        HybridESPolicy(env.scenario)({"image": np.zeros((120, 200, 3), np.uint8)})


def test_collision_terminates_with_the_penalty_and_truncation_at_t_final():
    env = SourceSeekEnv(collision_penalty=2.0)
    env.reset(seed=0, options={"start": (30.0, 30.0)})
    while True:                                                      # drive straight into the obstacle at (50, 30)
        _, r, te, tr, info = env.step(np.array([500.0, 0.0]))
        if te or tr:
            break
    assert te and info["collided"] and not info["reached"] and r < -1.9
    env = SourceSeekEnv(t_final=0.05)
    env.reset(seed=0)
    n = 0
    while True:
        _, _, te, tr, info = env.step(np.zeros(2))
        n += 1
        if te or tr:
            break
    assert tr and not te and n == 50 and info["t"] == pytest.approx(0.05)


def test_example_script_runs():
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "gym_hybrid_policy.py"), "--episodes", "1"],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    assert "HybridESPolicy" in out and "reached=True" in out


def test_a_motion_blurred_camera_frame_is_taken_at_mid_exposure():
    # the env's camera, like the loop's: the frame after a step shows the robot streaked along the velocity it
    # moved with, labelled at mid-exposure (Camera.label_delay_s = 4 ms before the frame); clean: no change
    from sourceseek.world import Camera

    sc = paper_scenario()
    blurred = sc.replace(degrade=sc.degrade.with_text("motion_blur=8ms"))
    u = np.array([300.0, 120.0])
    for scen, delay in ((sc, 0.0), (blurred, 0.004)):
        env = SourceSeekEnv(scenario=scen, observation="image", position_source="exact", camera_rate_hz=50.0)
        env.reset(seed=3)
        for _ in range(20):  # 20 ms: the next frame is taken after the 20th step
            obs, *_ = env.step(u)
        p = env.unwrapped._p if hasattr(env, "unwrapped") else env._p
        cam = Camera.from_scenario(scen, scale=2, seed=env._seed_camera)
        want = cam.render(p - u * delay, 1, velocity_px_s=u if delay else None)
        np.testing.assert_array_equal(obs["image"], want)
        if delay:  # the streak is the one of the robot's velocity, not of the seeded default direction
            assert not np.array_equal(obs["image"], cam.render(p, 1))


def _rot(scale, deg):
    th = np.radians(deg)
    return scale * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def test_odometry_error_enters_the_envs_dead_reckoning_and_odometry_only_fails():
    # no camera: the estimate is the start plus the dead-reckoned G u dt, so p_hat - p0 = G (p - p0) at every step
    env = SourceSeekEnv(position_source="odometry", odometry_scale=1.2, odometry_heading_error_deg=10.0)
    obs, _ = env.reset(seed=0)
    p0 = obs["position"].copy()
    policy = HybridESPolicy(env.scenario, dt=env.dt).reset(obs)
    G = _rot(1.2, 10.0)
    worst = 0.0
    for _ in range(20_000):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        worst = max(worst, float(np.max(np.abs((obs["position"] - p0) - G @ (info["true_position_px"] - p0)))))
        if terminated or truncated:
            break
    assert worst < 1e-6
    assert not info["reached"] and info["frames_without_estimate"] == info["frames"] > 0
    # the same policy with perfect odometry: odometry only is the exact position, and reaches
    env2 = SourceSeekEnv(position_source="odometry")
    obs, _ = env2.reset(seed=0)
    policy = HybridESPolicy(env2.scenario, dt=env2.dt).reset(obs)
    _, info2, terminated, _ = run_policy(env2, policy, obs)
    assert terminated and info2["reached"]


def test_a_camera_fixes_the_odometry_drift():
    # noisy positions at 50 Hz under the same odometry error: each frame resets the estimate, so it stays within a
    # frame's drift of the truth and the policy reaches
    env = SourceSeekEnv(position_source="noisy", noise_px=0.0, odometry_scale=1.2, odometry_heading_error_deg=10.0)
    obs, _ = env.reset(seed=0)
    policy = HybridESPolicy(env.scenario, dt=env.dt).reset(obs)
    _, info, terminated, _ = run_policy(env, policy, obs)
    assert terminated and info["reached"] and not info["collided"]


def test_bad_odometry_names_the_field():
    with pytest.raises(ScenarioError, match="odometry_scale"):
        SourceSeekEnv(odometry_scale=0.0)
    with pytest.raises(ScenarioError, match="odometry_heading_error_deg"):
        SourceSeekEnv(odometry_heading_error_deg="10")


def test_the_fused_source_gives_the_fused_estimate_of_the_frame():
    # both detectors on the env's frame, averaged: with no motion the observed position at a frame is that estimate
    from sourceseek.perception import FusedEstimator

    env = SourceSeekEnv(observation="both", position_source="fused", camera_rate_hz=50, t_final=0.1)
    assert isinstance(env._detector, FusedEstimator)
    env.reset(seed=1, options={"start": (30.0, 40.0)})
    seen = 0
    last = 0
    for _ in range(45):
        obs, _, _, _, info = env.step(np.zeros(2))
        if info["frames"] > last:
            last = info["frames"]
            est = env._detector.estimate(obs["image"])
            assert est.model == "fused"
            np.testing.assert_allclose(obs["position"], est.position_px)
            assert np.hypot(*(est.position_px - info["true_position_px"])) < 0.5
            seen += 1
    assert seen >= 2


def test_step_before_reset_or_after_the_episode_ended_asks_for_a_reset():
    # the raw env (no gym.make wrapper): step() before reset() was a KeyError; after a collision the robot went on
    # moving inside the obstacle and paid the penalty again on every step; after t_final it went on with reward 0
    from gymnasium.error import ResetNeeded as GymResetNeeded

    from sourceseek.envs import ResetNeeded
    from sourceseek.errors import SourceseekError

    env = SourceSeekEnv(collision_penalty=2.0)
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=0, options={"start": (30.0, 30.0)})
    while True:
        _, _, te, tr, info = env.step(np.array([500.0, 0.0]))
        if te or tr:
            break
    assert te and info["collided"]
    with pytest.raises(ResetNeeded, match="terminated: the robot collided") as err:
        env.step(np.array([500.0, 0.0]))
    assert isinstance(err.value, SourceseekError) and isinstance(err.value, GymResetNeeded)
    assert "Fix:" in str(err.value) and info["true_position_px"][0] == env._p[0]  # the robot did not move on
    env = SourceSeekEnv(t_final=0.003)
    env.reset(seed=0)
    for _ in range(3):
        _, _, te, tr, _ = env.step(np.zeros(2))
    assert tr and not te
    with pytest.raises(ResetNeeded, match="truncated"):
        env.step(np.zeros(2))
    env.reset(seed=1)  # a reset starts the next episode
    env.step(np.zeros(2))
