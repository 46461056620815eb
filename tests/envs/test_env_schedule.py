"""sourceseek.envs under a camera-condition schedule: the env's `degrade=` config (time from reset, in the env's
own sim time), each frame the frame of its segment's camera alone, info's segment, determinism, check_env, errors;
and a plain camera unchanged (digests taken before schedules reached the env)."""

import hashlib
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import sourceseek.envs  # noqa: E402,F401  (registers sourceseek/SourceSeek-v0)
from gymnasium.utils.env_checker import check_env  # noqa: E402

from sourceseek.envs import ENV_ID, SourceSeekEnv  # noqa: E402
from sourceseek.errors import ConfigError  # noqa: E402
from sourceseek.world import Camera  # noqa: E402
from sourceseek.world.scenario import paper_scenario  # noqa: E402

SCENE = paper_scenario()
SCHEDULE = "clean;20ms=harsh;40ms..48ms=mild"  # a harsh event at 20 ms, then a ramp to mild (steps 41..48 ms)


def _alone(model_text):
    """The paper's scene with one camera model throughout (built independently of the env's schedule code)."""
    return SCENE.replace(degrade=SCENE.degrade.with_text(model_text))


@pytest.mark.parametrize("observation", ["image", "both"])
def test_check_env_passes_under_a_schedule(observation):
    # boundaries after 1 and 3 steps, a frame at every step: check_env's steps cross them
    env = gym.make(ENV_ID, observation=observation, position_source="noisy", start="random", camera_rate_hz=0,
                   degrade="clean;1ms=harsh;3ms=mild")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # gymnasium's advice to normalise the Box action to [-1, 1]
        check_env(env.unwrapped)
    _, info = env.reset(seed=0)
    assert (info["camera_segment"], info["camera"]) == (0, "clean")
    _, _, _, _, info = env.step(np.zeros(2))
    assert (info["camera_segment"], info["camera"], info["frame_segment"]) == (1, "harsh", 1)


def _episode(seed, *, degrade=SCHEDULE, scenario=None, rate=0.0):
    env = SourceSeekEnv(scenario=scenario, observation="both", position_source="noisy", camera_rate_hz=rate,
                        t_final=0.06, degrade=degrade)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    steps = [(None, obs, info)]
    while True:
        u = env.action_space.sample() * 0.2          # <= 200 px/s: the robot stays on the map
        obs, r, te, tr, info = env.step(u)
        steps.append((u, obs, info))
        if te or tr:
            return env, steps


def test_each_frame_is_its_segment_cameras_frame_and_seeded_episodes_repeat():
    env, steps = _episode(5)
    sched = env.camera_schedule
    assert [s["text"] for s in sched.describe()][:3] == ["clean", "harsh", "mild 1/8"] and len(sched) == 10
    seen = set()
    cams = {}
    for u, obs, info in steps:
        seg = info["camera_segment"]
        assert info["frame_segment"] == seg                      # a frame at every step
        want_seg = int(np.searchsorted(sched.starts_s, info["t"] + 1e-12, side="right") - 1)
        assert seg == want_seg and info["camera"] == sched.segments[seg].label
        model = sched.segments[seg].model
        if seg not in cams:
            cams[seg] = Camera.from_scenario(_alone(model.to_text()), scale=2, seed=env._seed_camera)
        d = model.label_delay_s
        p = info["true_position_px"]
        if u is None or d == 0.0:
            want = cams[seg].render(p, info["frames"] - 1)
        else:                                                    # labelled at mid-exposure, streaked along u
            want = cams[seg].render(p - u * d, info["frames"] - 1, velocity_px_s=u)
        np.testing.assert_array_equal(obs["image"], want, err_msg=f"t={info['t']}, segment {seg}")
        seen.add(seg)
    assert seen == set(range(10))                                # every segment, every ramp step, was rendered
    # the same seed: the same episode, frame by frame; another seed: another camera
    _, again = _episode(5)
    assert len(again) == len(steps)
    for (_, a, ia), (_, b, ib) in zip(steps, again):
        for k in ("image", "position", "signal"):
            np.testing.assert_array_equal(a[k], b[k])
        assert (ia["camera_segment"], ia["t"]) == (ib["camera_segment"], ib["t"])
    _, other = _episode(6)
    assert not np.array_equal(other[25][1]["image"], steps[25][1]["image"])


def test_a_scenario_schedule_is_the_env_schedule_and_degrade_replaces_it():
    with_sched = SCENE.replace(degrade=SCENE.degrade.with_text(SCHEDULE))
    env_a, a = _episode(2, degrade=None, scenario=with_sched)
    env_b, b = _episode(2)
    assert env_a.camera_schedule == env_b.camera_schedule
    assert all(np.array_equal(x[1]["image"], y[1]["image"]) for x, y in zip(a, b))
    env_c = SourceSeekEnv(scenario=with_sched, degrade="clean;5ms=mild")
    assert env_c.camera_schedule.boundaries_s == (0.005,)
    # camera-model items on top apply to every segment
    env_d = SourceSeekEnv(scenario=with_sched, degrade="jpeg=90")
    assert all("jpeg=90" in s.model.to_text() for s in env_d.camera_schedule.segments[:2])


def test_the_segment_switches_at_the_step_whose_time_reaches_the_boundary():
    # control_dt = 30 ms: step 11 ends at 11 * 0.03 = 0.32999999999999996 s, a rounding below the 0.33 s
    # boundary; it is the step that reaches it (t = k dt is the env's time, the rounding is not)
    env = SourceSeekEnv(observation="image", control_dt=0.03, camera_rate_hz=0, t_final=1.0,
                        degrade="clean;0.33s=harsh")
    env.reset(seed=0, options={"start": (20.0, 20.0)})
    segs, images = [], []
    for _ in range(13):
        obs, _, _, _, info = env.step(np.zeros(2))
        segs.append(info["camera_segment"])
        images.append(obs["image"])
    assert segs == [0] * 10 + [1] * 3
    harsh = Camera.from_scenario(_alone("harsh"), scale=2, seed=env._seed_camera)
    clean = Camera.from_scenario(_alone("clean"), scale=2, seed=env._seed_camera)
    at_rest = np.zeros(2)                                        # the harsh frame: streaked along u = 0
    np.testing.assert_array_equal(images[10], harsh.render((20.0, 20.0), 11, velocity_px_s=at_rest))
    np.testing.assert_array_equal(images[9], clean.render((20.0, 20.0), 10))
    # at 50 Hz (a frame every 20 steps of 1 ms), the frame after the boundary's step is the first harsh one
    env = SourceSeekEnv(observation="image", camera_rate_hz=50, t_final=0.1, degrade="clean;30ms=harsh")
    env.reset(seed=0)
    rows = []
    for _ in range(60):
        _, _, _, _, info = env.step(np.zeros(2))
        rows.append((info["camera_segment"], info["frame_segment"], info["frames"]))
    assert rows[28] == (0, 0, 2) and rows[29] == (1, 0, 2)       # step 30 (t = 30 ms): segment 1, no frame yet
    assert rows[39] == (1, 1, 3)                                 # step 40: the frame, harsh


def test_a_detector_estimate_under_a_schedule_uses_the_segments_frame_and_label_delay():
    # YOLOv10 on the segment's frame; in the motion-blurred segment its estimate, 4 ms old, is dead-reckoned by u d
    env = SourceSeekEnv(observation="both", position_source="yolo", camera_rate_hz=50, t_final=0.1,
                        degrade="clean;20ms=motion_blur=8ms")
    env.reset(seed=1, options={"start": (30.0, 40.0)})
    u = np.array([150.0, -60.0])
    for k in range(40):
        obs, _, _, _, info = env.step(u)
        if k in (19, 39):                                        # the frames after steps 20 (t = 20 ms) and 40
            assert info["frame_segment"] == 1
            est = env._detector.estimate(obs["image"]).position_px
            np.testing.assert_allclose(obs["position"], np.asarray(est) + u * 0.004)
            blurred = Camera.from_scenario(_alone("motion_blur=8ms"), scale=2, seed=env._seed_camera)
            p = info["true_position_px"]
            np.testing.assert_array_equal(obs["image"], blurred.render(p - u * 0.004, info["frames"] - 1,
                                                                       velocity_px_s=u))


@pytest.mark.parametrize("text, field", [
    ("clean;8s=harsh;4s=clean", "degrade.schedule[2].start_s"),   # out of order
    ("clean;8=harsh", "degrade.schedule[1].start_s"),            # no unit
    ("clean;-1s=harsh", "degrade.schedule[1].start_s"),          # negative
    ("clean;8s=harsh,jpeg=500", "degrade.schedule[1].jpeg"),     # a bad level in a segment
    ("clean;8s=bogus", "degrade.schedule[1]"),                   # an unknown preset
    ("clean;2s..1s=harsh", "degrade.schedule[1].end_s"),         # a ramp that ends before it starts
])
def test_bad_schedules_are_refused_naming_the_field(text, field):
    with pytest.raises(ConfigError) as err:
        SourceSeekEnv(degrade=text)
    assert err.value.field == field and "Fix:" in str(err.value)
    with pytest.raises(ConfigError) as err:                      # the same through gym.make
        gym.make(ENV_ID, degrade=text)
    assert err.value.field == field


def test_degrade_must_be_text():
    with pytest.raises(ConfigError) as err:
        SourceSeekEnv(degrade=["clean", "8s=harsh"])
    assert err.value.field == "degrade" and "Fix:" in str(err.value)
    assert "clean;8s=harsh;16s=clean" in str(err.value)          # the fix shows a schedule, not only a preset


def _digest(text, source, seed=4, *, positions=True):
    """A 0.2 s episode's digest; with ``positions=False`` it leaves out the position observations and
    returns them as an (n, 2) array beside it."""
    sc = SCENE if text is None else _alone(text)
    env = SourceSeekEnv(scenario=sc, observation="both", position_source=source, start="random", t_final=0.2)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    assert (info["camera_segment"], info["frame_segment"]) == (0, 0) and env.camera_schedule is None
    h, pos = hashlib.sha256(), [obs["position"].copy()]
    h.update(obs["image"].tobytes())
    if positions:
        h.update(obs["position"].tobytes())
    while True:
        obs, r, te, tr, info = env.step(env.action_space.sample())
        pos.append(obs["position"].copy())
        for k in ("image", "position", "signal") if positions else ("image", "signal"):
            h.update(obs[k].tobytes())
        h.update(np.float64(r).tobytes())
        if te or tr:
            break
    h.update(env.render().tobytes())
    if positions:
        return h.hexdigest()[:16], info["frames"], info["camera"]
    return h.hexdigest()[:16], info["frames"], info["camera"], np.array(pos)


# YOLOv10's perceived positions in the episode below (px; the env reports them as its position observation).
# An exact digest of them, taken at bd1ac32, fails on an AVX2-only EPYC host with bd1ac32's own code, while
# the noisy-oracle digests (no network) still match there: the network's output differs in its last bits
# between hosts (most likely onnxruntime's kernels, chosen by the CPU's instruction set). Taken on that host
# with main at 72ad266; bd1ac32's code gives the same positions there to 4 decimals.
YOLO_MILD_OCCLUDED_POSITIONS = np.array([  # every 20th step (0, 20 ms, ..., 200 ms)
    [30.1714, 39.9478], [36.4753, 41.2488], [37.801, 42.2045], [35.2357, 41.8793],
    [37.4492, 47.4223], [41.8774, 46.5213], [44.1522, 52.0579], [42.6201, 56.4354],
    [46.8865, 57.6344], [45.7578, 57.564], [43.778, 57.9804],
])


def test_a_plain_camera_is_unchanged():
    # digests of 0.2 s episodes (11 frames, random actions, random start) taken at bd1ac32, before the env
    # followed schedules: clean and a motion-blurred harsh camera (label delay), with the noisy oracle
    want = {(None, "noisy"): "9794ad163293d7d8", ("harsh", "noisy"): "81f330ac57466bed"}
    for (text, source), digest in want.items():
        got, frames, camera = _digest(text, source)
        assert (got, frames) == (digest, 11), (text, source)
        assert camera == (_alone(text) if text else SCENE).degrade.model.to_text()
    # YOLOv10 on a mild occluded camera: the images, signals and rewards do not depend on the position source,
    # and the perceived positions match the recorded ones to well within a pixel
    text = "mild,occlusion=3"
    got, frames, camera, pos = _digest(text, "yolo", positions=False)
    ref, ref_frames, _, _ = _digest(text, "noisy", positions=False)
    assert (got, frames) == (ref, ref_frames) == (got, 11)
    assert camera == _alone(text).degrade.model.to_text()
    assert len(pos) == 201
    np.testing.assert_allclose(pos[::20], YOLO_MILD_OCCLUDED_POSITIONS, atol=0.05)
    # degrade= with one camera model is that camera: the same episode as the scenario's [degrade]
    env = SourceSeekEnv(observation="image", degrade="harsh")
    assert env.camera_schedule is None and env.scenario.degrade.model == _alone("harsh").degrade.model


def test_a_reset_option_sets_one_episodes_camera():
    # options={"degrade": TEXT}: this episode's camera (on top of the configured one); the next reset without it
    # goes back; the episode is the one of an env configured with that camera, frame for frame
    env = SourceSeekEnv(observation="image", camera_rate_hz=0, t_final=0.03)
    ref = SourceSeekEnv(observation="image", camera_rate_hz=0, t_final=0.03, degrade="clean;10ms=harsh")

    def frames(e, **kw):
        obs, info = e.reset(seed=3, **kw)
        out, segs = [obs["image"]], [info["camera_segment"]]
        for _ in range(15):
            obs, _, _, _, info = e.step(np.array([80.0, 40.0]))
            out.append(obs["image"])
            segs.append(info["camera_segment"])
        return out, segs

    plain, plain_segs = frames(env)
    got, segs = frames(env, options={"degrade": "clean;10ms=harsh"})
    want, want_segs = frames(ref)
    assert segs == want_segs == [0] * 10 + [1] * 6 and env.camera_schedule == ref.camera_schedule
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    assert not np.array_equal(got[12], plain[12])
    back, back_segs = frames(env)                                # no option: the configured (plain) camera again
    assert env.camera_schedule is None and back_segs == plain_segs
    assert all(np.array_equal(a, b) for a, b in zip(back, plain))
    # on top of the configured camera: items apply to every segment of the configured schedule
    ref.reset(seed=0, options={"degrade": "jpeg=90"})
    assert all("jpeg=90" in s.model.to_text() for s in ref.camera_schedule.segments)
    # one camera model for one episode, the same seed: that camera's frame, not the configured camera's
    mild = SourceSeekEnv(observation="image", degrade="mild")
    obs_mild, _ = mild.reset(seed=3)
    obs, info = mild.reset(seed=3, options={"degrade": "harsh"})
    assert info["camera"] == _alone("harsh").degrade.model.to_text() and mild.camera_schedule is None
    harsh = Camera.from_scenario(_alone("harsh"), scale=2, seed=mild._seed_camera)
    np.testing.assert_array_equal(obs["image"], harsh.render(mild._p, 0, velocity_px_s=np.zeros(2)))
    assert not np.array_equal(obs["image"], obs_mild["image"])


@pytest.mark.parametrize("value, field", [
    ("clean;8s=harsh;4s=clean", "options.degrade.schedule[2].start_s"),
    ("clean;8s=harsh,jpeg=500", "options.degrade.schedule[1].jpeg"),
    (3, "options.degrade"),
])
def test_a_bad_reset_option_names_the_field(value, field):
    env = SourceSeekEnv(degrade="clean;5ms=mild")
    with pytest.raises(ConfigError) as err:
        env.reset(seed=0, options={"degrade": value})
    assert err.value.field == field and "Fix:" in str(err.value)
    assert env.camera_schedule.boundaries_s == (0.005,)            # the configured camera is kept
