"""The camera model's batched path (``Camera.render_many``, ``render_frames``; session 4) against the
single-frame path: the same pixels (tolerance 0) for every model, scale and kind of frame, across
chunk boundaries and several cameras, and no state carried from one batch to the next."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sourceseek.errors import ConfigError
from sourceseek.world import Camera, OcclusionSpec, paper_scenario, parse_degrade, render_frames

SC = paper_scenario()
EDGES = [(0.3, 0.2), (99.9, 59.9), (0.0, 30.0), (50.0, 0.1), (99.5, 1.0), (2.0, 58.0), (100.0, 60.0), (0.0, 0.0)]


def _cam(text, *, scale=2, background="grassland", seed=5, pool=4):
    model = dataclasses.replace(parse_degrade(text), pool_size=pool)
    return Camera(SC, background=background, scale=scale, seed=seed, degrade=model)


def _requests(n, seed=11):
    """Positions (edges, random, None), frame indices (repeats, out of order) and velocities (default,
    zero, fast)."""
    rng = np.random.default_rng(seed)
    pos = EDGES + [tuple(p) for p in rng.uniform((0, 0), (100, 60), (n - len(EDGES), 2))]
    pos[5] = None
    ks = [int(k) for k in rng.integers(0, 500, n)]
    ks[3] = ks[9] = 17
    vs = [None, (0.0, 0.0), (-900.0, 350.0), (120.0, -40.0)] * (n // 4 + 1)
    return pos[:n], ks, vs[:n]


MODELS = [
    ("harsh,occlusion=3,texture=cracked_land", 2),  # everything on (the benchmark's ALL)
    ("harsh,occlusion=3,jpeg=off", 2),
    ("mild,occlusion=4", 1),  # padded frames (60 x 100 is not a multiple of 8)
    ("defocus=0.8,occlusion=3,jpeg=50", 1),
    ("motion_blur=20ms,defocus=1.2,jpeg=60", 3),
    ("noise=10", 2),  # one rectangle, no JPEG: noised in place, row-major noise
    ("noise=10,occlusion=2", 3),
    ("occlusion=3", 2),  # no noise: a pool of one
    ("low_light=0.6,haze=0.2,glare=0.3,shadow=0.5", 2),
]


@pytest.mark.parametrize("chunk", [7, 64])
@pytest.mark.parametrize("text,scale", MODELS)
def test_render_many_is_byte_identical_to_render(text, scale, chunk):
    cam = _cam(text, scale=scale)
    cam.pipeline().batch_chunk = chunk  # (7: several chunks, the last one short; 64: one chunk, vectorised boxes)
    pos, ks, vs = _requests(40)
    many = cam.render_many(pos, ks, vs)
    assert many.shape == (40,) + cam.image_shape and many.dtype == np.uint8
    for m in range(40):
        want = cam.render(pos[m], ks[m], velocity_px_s=vs[m])
        assert np.array_equal(many[m], want), (text, scale, m, pos[m], vs[m],
                                               int(np.abs(many[m].astype(int) - want).max()))


def test_render_many_mixed_weight_paths():
    """A chunk whose frames take different paths to the sprite's weights: accumulated together
    (2..16 samples, small accumulator), frame by frame (a larger accumulator than the limit, more than
    16 samples) and the exact single-sample sprite (zero velocity)."""
    cam = _cam("harsh,occlusion=2", seed=4)
    pipe = cam.pipeline()
    pipe._BATCH_MAX_AREA = 355  # some of these streaks exceed it (their accumulators: 330 to 380 px)
    rng = np.random.default_rng(2)
    pos = [tuple(p) for p in rng.uniform((0, 0), (100, 60), (30, 2))]
    vs = [None, (0.0, 0.0), (-900.0, 350.0), None, (300.0, 300.0), (0.0, -500.0)] * 5
    many = cam.render_many(pos, list(range(30)), vs)
    for m in range(30):
        assert np.array_equal(many[m], cam.render(pos[m], m, velocity_px_s=vs[m])), (m, vs[m])


def test_render_many_overlapping_bubbles():
    """Many large bubbles: the boxes of one frame overlap and are composited in turn (as in render),
    and the common box size of the batch's alphas is larger than any one frame's."""
    model = dataclasses.replace(parse_degrade("harsh"), pool_size=4,
                                occlusion=OcclusionSpec(count=9, radius_px=14, duty=1.0, opacity=0.8))
    cam = Camera(SC, background="grassland", scale=2, seed=2, degrade=model)
    pos, ks, vs = _requests(24, seed=5)
    many = cam.render_many(pos, ks, vs)
    for m in range(24):
        assert np.array_equal(many[m], cam.render(pos[m], ks[m], velocity_px_s=vs[m])), m


def test_render_many_default_chunk_and_no_state_between_batches():
    """Frame k is the same whichever batch it is in, in whatever order, and single frames after a batch
    equal those of a fresh camera."""
    text = "harsh,occlusion=3,texture=cracked_land"
    cam = _cam(text)
    pos, ks, vs = _requests(70, seed=3)
    a = cam.render_many(pos, ks, vs)
    order = np.random.default_rng(0).permutation(70)
    b = cam.render_many([pos[i] for i in order], [ks[i] for i in order], [vs[i] for i in order])
    assert np.array_equal(a[order], b)
    fresh = _cam(text)
    for m in (0, 5, 33, 69):
        assert np.array_equal(cam.render(pos[m], ks[m], velocity_px_s=vs[m]), a[m])
        assert np.array_equal(fresh.render(pos[m], ks[m], velocity_px_s=vs[m]), a[m])
    assert cam.render_many([], []).shape == (0,) + cam.image_shape
    other = _cam(text, seed=6).render_many(pos[:4], ks[:4], vs[:4])
    assert not any(np.array_equal(other[m], a[m]) for m in range(4))


def test_render_frames_across_cameras():
    """Several cameras (models, JPEG qualities, scales, one without a model) in one call: each frame
    is its camera's render; the blocks of cameras with the same quality share one JPEG round trip."""
    cams = [_cam("harsh,occlusion=3"), _cam("mild", seed=9, background="ocean2"), _cam("harsh,jpeg=75"),
            _cam("noise=10", scale=1), Camera(SC, background="ocean1", scale=2, occlusion=OcclusionSpec(count=2)),
            _cam("mild,occlusion=2", seed=5),  # the same sensor as the second camera's: its blocks share a JPEG
            _cam("harsh,occlusion=3", seed=8, background="cracked_land")]  # the first camera's model, another seed
    pos, ks, vs = _requests(49, seed=8)
    reqs = [(cams[m % len(cams)], pos[m], ks[m], vs[m]) for m in range(49)]
    got = render_frames(reqs)
    assert len(got) == 49
    for m, (cam, p, k, v) in enumerate(reqs):
        assert np.array_equal(got[m], cam.render(p, k, velocity_px_s=v)), (m, cam)
    assert render_frames([]) == []


def test_render_frames_more_frames_of_a_camera_than_a_chunk_takes():
    """A camera with more frames in one call than batch_chunk: its pieces go to different chunks (two pieces of
    one camera in a chunk would paint into the same work slots)."""
    cam = _cam("harsh,occlusion=3")
    cam.pipeline().batch_chunk = 7
    other = _cam("harsh,occlusion=3", seed=8)
    pos, ks, vs = _requests(20, seed=6)
    reqs = [(cam, pos[m], ks[m], vs[m]) for m in range(20)] + [(other, pos[3], 4, None)]
    got = render_frames(reqs)
    for m, (c, p, k, v) in enumerate(reqs):
        assert np.array_equal(got[m], c.render(p, k, velocity_px_s=v)), m


def test_render_frames_one_frame_per_camera():
    """The lockstep sweep's pattern: many cameras, one frame each (rendered as one chunk: the motion-blur
    weights of the cameras sharing the sprite's templates in one batch, the bubbles' alphas, noise and JPEG
    of all of them together), over several steps; frames without any dirty block (no robot, no bubble) and
    a camera noised in place (one rectangle, no JPEG) included."""
    cams = [_cam("harsh,occlusion=3,texture=cracked_land", seed=20 + c) for c in range(4)]
    cams += [_cam("noise=10", seed=3), _cam("mild", seed=4, scale=1), _cam("jpeg=40,defocus=0.8", seed=6)]
    rng = np.random.default_rng(4)
    for step in range(6):
        pos = [tuple(p) for p in rng.uniform((0, 0), (100, 60), (len(cams), 2))]
        if step == 2:
            pos[4] = pos[6] = None  # robot out of view: no dirty block at all for these two
        reqs = [(c, pos[m], 10 * step + m, None if m % 2 else (250.0, -120.0)) for m, c in enumerate(cams)]
        for m, (img, (c, p, k, v)) in enumerate(zip(render_frames(reqs), reqs)):
            assert np.array_equal(img, c.render(p, k, velocity_px_s=v)), (step, m)


def test_render_frames_ten_cameras_one_frame_each():
    """Ten cameras one frame each in one chunk (the robot windows of several renderers composited together, the
    bookkeeping frame by frame): cameras with other bubble opacities, one rectangle without JPEG (noised in place,
    row-major noise) and with JPEG (not), no bubbles, no robot; each frame its camera's render."""
    def occl(text, seed, opacity):
        model = dataclasses.replace(parse_degrade(text), pool_size=4)
        return Camera(SC, background="grassland", scale=2, seed=seed, degrade=model,
                      occlusion=OcclusionSpec(count=3, opacity=opacity, radius_px=6.0))

    cams = [_cam("harsh,occlusion=3,texture=cracked_land", seed=30 + c) for c in range(3)]
    cams += [_cam("noise=10", seed=3), _cam("jpeg=40,defocus=0.8", seed=6), occl("mild", 7, 0.35),
             occl("harsh,jpeg=off", 8, 0.9), _cam("occlusion=3", seed=9), _cam("harsh", seed=10),
             occl("noise=10,jpeg=off", 11, 0.5)]
    rng = np.random.default_rng(5)
    for step in range(5):
        pos = [tuple(p) for p in rng.uniform((0, 0), (100, 60), (len(cams), 2))]
        if step == 1:
            pos[3] = pos[7] = None
        reqs = [(c, pos[m], 7 * step + m, None if m % 3 else (300.0, 80.0)) for m, c in enumerate(cams)]
        for m, (img, (c, p, k, v)) in enumerate(zip(render_frames(reqs), reqs)):
            assert np.array_equal(img, c.render(p, k, velocity_px_s=v)), (step, m)


def test_render_many_without_a_camera_model():
    cam = Camera(SC, background="grassland", scale=2, occlusion=OcclusionSpec(count=3))
    pos, ks, _ = _requests(10)
    many = cam.render_many(pos, ks)
    for m in range(10):
        assert np.array_equal(many[m], cam.render(pos[m], ks[m]))


def test_render_many_bad_input_names_the_field():
    cam = _cam("mild")
    with pytest.raises(ConfigError, match="frame_indices"):
        cam.render_many([(1.0, 1.0), (2.0, 2.0)], [0])
    with pytest.raises(ConfigError, match="p_px"):
        cam.render_many([(1.0, 1.0), (200.0, 2.0)], [0, 1])
    with pytest.raises(ConfigError, match="velocity_px_s"):
        cam.render_many([(1.0, 1.0)], [0], [(np.nan, 0.0)])


def test_render_frames_in_threads():
    """The batch path's work buffers are per thread: cameras rendered in two threads at once give each
    camera's frames (as the sweep's threaded runs do)."""
    import threading

    cams = [[_cam("harsh,occlusion=3,texture=cracked_land", seed=40 + 4 * t + c) for c in range(4)] for t in range(2)]
    want = {}
    for t in range(2):
        for step in range(8):
            for c, cam in enumerate(cams[t]):
                want[t, step, c] = cam.render((10.0 + 9 * c + step, 20.0 + 3 * t), step)
    got, errors = {}, []

    def run(t):
        try:
            for step in range(8):
                reqs = [(cam, (10.0 + 9 * c + step, 20.0 + 3 * t), step, None) for c, cam in enumerate(cams[t])]
                for c, img in enumerate(render_frames(reqs)):
                    got[t, step, c] = img.copy()
        except Exception as e:  # noqa: BLE001 -- reported below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(t,)) for t in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors
    assert all(np.array_equal(got[key], want[key]) for key in want)


@pytest.mark.parametrize("text", ["defocus=2.0,motion_blur=0ms,noise=10", "harsh,defocus=1.6,jpeg=off",
                                  "defocus=0.8,motion_blur=20ms"])
def test_render_many_robot_windows_at_every_edge(text):
    """The batch's robot windows (DegradedRenderer._paint_many: composited in windows of a common size, the
    weights and the scene edge-replicated beyond the image where the patch touches its edge) along all four
    edges and in the corners, for several defocus radii (kernel ranks) and single-sample sprites."""
    cam = _cam(text)
    pos = ([(x, y) for x in (0.0, 0.7, 1.9, 3.3, 50.0, 96.4, 98.8, 100.0) for y in (0.0, 0.4, 2.2, 30.0, 57.1, 59.6, 60.0)]
           + [(50.0, 30.0), (20.0, 10.0)])
    vs = [None, (0.0, 0.0), (700.0, -300.0)] * (len(pos) // 3 + 1)
    many = cam.render_many(pos, list(range(len(pos))), vs[:len(pos)])
    for m, p in enumerate(pos):
        want = cam.render(p, m, velocity_px_s=vs[m])
        assert np.array_equal(many[m], want), (text, p, vs[m], int(np.abs(many[m].astype(int) - want).max()))
