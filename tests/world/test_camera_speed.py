"""The camera model's fast per-frame path (2026-12-20) against the path it replaced
(tests/world/reference_pipeline.py): the same pixels (tolerance 0: byte-identical frames), the
same noise statistics, frames a pure function of (seed, frame index), and the direct JPEG codec
equal to Pillow's ordinary file path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sourceseek.world import Camera, OcclusionSpec, paper_scenario, parse_degrade
from sourceseek.world import camera_pipeline as CP
from sourceseek.world.camera_pipeline import JpegCodec, jpeg_codec, jpeg_roundtrip_reference

from reference_pipeline import reference_for  # tests/world, on sys.path under pytest's default import mode

SC = paper_scenario()
GREY = np.full((60, 100, 3), 128, np.uint8)
EDGES = [(0.3, 0.2), (99.9, 59.9), (0.0, 30.0), (50.0, 0.1), (99.5, 1.0), (2.0, 58.0), (100.0, 60.0)]


def _cam(text, *, scale=2, background="grassland", seed=5, pool=4):
    model = dataclasses.replace(parse_degrade(text), pool_size=pool)  # a small pool: a fast build
    return Camera(SC, background=background, scale=scale, seed=seed, degrade=model)


@pytest.mark.parametrize("text,scale", [
    ("harsh,occlusion=3,texture=cracked_land", 2),  # everything on (the benchmark's ALL)
    ("harsh,occlusion=3,jpeg=off", 2),
    ("mild,occlusion=4", 1),
    ("defocus=0.8,occlusion=3,jpeg=50", 1),  # no noise: the static layer has knife-edge .5 values
    ("motion_blur=20ms,defocus=1.2,jpeg=60", 3),
    ("noise=10", 2),
])
def test_fast_path_is_byte_identical_to_the_reference(text, scale):
    cam = _cam(text, scale=scale)
    pipe = cam.pipeline()
    ref = reference_for(pipe)
    rng = np.random.default_rng(11)
    pts = EDGES + [tuple(p) for p in rng.uniform((0, 0), (100, 60), (14, 2))]
    for k, p in enumerate(pts):
        for v in (pipe.default_velocity(k), (0.0, 0.0), (-900.0, 350.0)):
            got = cam.render(p, k, velocity_px_s=v)
            want = ref.render(ref.exposure_samples(p, v), k)
            assert np.array_equal(got, want), (text, scale, p, v, int(np.abs(got.astype(int) - want).max()))
    assert np.array_equal(cam.render(None, 3), ref.render(None, 3))
    path = [(30.0, 20.0), (31.0, 20.5), (33.0, 21.0)]
    img, label = cam.render_path(path, 4)
    samples = np.asarray([label]) if cam.exposure_s == 0 else ref.path_samples(np.asarray(path))
    assert np.array_equal(img, ref.render(samples, 4))


def test_vectorised_frame_hashes_equal_frame_hash():
    """The batch path hashes a chunk's frame indices in uint64 arrays: frame_hash's values exactly."""
    rng = np.random.default_rng(0)
    for seed in (0, 5, 2 ** 40 + 3, 2 ** 64 - 1):
        ks = [int(k) for k in rng.integers(0, 2 ** 62, 300)] + [0, 1, -1, -(2 ** 63), 2 ** 64 - 1, 2 ** 70 + 9]
        h1, h2 = CP._frame_hashes_np(CP._splitmix(seed & CP._M64), ks)
        assert h1.tolist() == [CP.frame_hash(seed, k, 1) for k in ks]
        assert h2.tolist() == [CP.frame_hash(seed, k, 2) for k in ks]


def test_channel_first_window_blur_equals_apply_small():
    """The robot's window is blurred channel-first (apply_small_cf): the same BLAS products, bit for bit,
    as apply_small on the (h, w, 3) window, for every window shape the frames can have (incl. one output
    row, where numpy takes another path for apply_small's transposed view)."""
    rng = np.random.default_rng(1)
    for radius in (0.8, 1.6, 2.4, 4.8):
        k = CP.SeparableKernel(CP.disc_kernel(radius))
        for h in range(2 * k.r + 1, 60, 3):
            for w in range(2 * k.r + 1, 60, 7):
                x = (rng.random((h, w, 3)) * 300 - 20).astype(np.float32)
                got = k.apply_small_cf(np.ascontiguousarray(x.transpose(2, 0, 1))).transpose(1, 2, 0)
                assert np.array_equal(got, k.apply_small(x)), (radius, h, w)


def test_batched_robot_window_products_give_the_single_frame_bits():
    """What DegradedRenderer._paint_many relies on (this machine's BLAS through numpy): the sprite's colour
    product (3 x 3 by 3 x N) gives a column the same bits wherever it stands among other columns, zero or
    not, in a stacked product; the window blur's two products give apply_small_cf's bits when the operands
    and the output are views into larger buffers; its terms' sum is the sequential one."""
    rng = np.random.default_rng(3)
    cam = _cam("harsh")
    A = cam.pipeline()._sprite_rgb
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(3, 30, 2))
        m = (rng.random((3, h, w)) * (rng.random((3, h, w)) < 0.7)).astype(np.float32)
        want = (A @ m.reshape(3, h * w)).reshape(3, h, w)
        oy, ox = (int(v) for v in rng.integers(0, 12, 2))
        n = int(rng.integers(1, 5))
        big = (rng.random((n, 3, h + oy + 5, w + ox + 7)) * (rng.random((n, 3, h + oy + 5, w + ox + 7)) < 0.5)).astype(np.float32)
        big[n - 1, :, oy:oy + h, ox:ox + w] = m
        got = np.matmul(A, big.reshape(n, 3, -1)).reshape(big.shape)[n - 1, :, oy:oy + h, ox:ox + w]
        assert np.array_equal(got, want), (h, w, oy, ox)
    for radius in (0.8, 1.6, 2.4, 4.8):
        k = CP.SeparableKernel(CP.disc_kernel(radius))
        for _ in range(40):
            h, w = (int(v) for v in rng.integers(4 * k.r + 1, 60, 2))
            x = (rng.random((3, h, w)) * 300 - 20).astype(np.float32)
            big = np.zeros((3, 3, h + 4, w + 9), np.float32)
            big[1, :, 2:h + 2, 5:w + 5] = x
            cv, ch = k._matrices(h, w)
            ob = np.zeros((2, len(k.cols), 3, h + 3, w + 2), np.float32)
            o = ob[1, :, :, :h - 2 * k.r, :w - 2 * k.r]
            np.matmul(np.matmul(cv, big[1, :, 2:h + 2, 5:w + 5][None]), ch, out=o)
            acc = o[0].copy()
            for r in range(1, len(k.cols)):
                acc += o[r]
            assert np.array_equal(acc, k.apply_small_cf(x)), (radius, h, w)


def test_bubble_size_classes_partition_the_boxes():
    """_size_classes: every box in exactly one class, at most 4 classes, and the classes' window area no more
    than one class's; boxes of one size stay one class, long thin boxes (cut by the image edge) get their own."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 200))
        hs, ws = rng.integers(1, 45, n), rng.integers(1, 45, n)
        cl = CP._size_classes(hs, ws)
        assert 1 <= len(cl) <= 4
        assert sorted(np.concatenate(cl).tolist()) == list(range(n))
        assert sum(len(c) * hs[c].max() * ws[c].max() for c in cl) <= n * hs.max() * ws.max()
    assert len(CP._size_classes(np.full(100, 30), np.full(100, 30))) == 1
    cl = CP._size_classes(np.array([30, 31, 2, 3, 30]), np.array([30, 29, 30, 31, 4]))
    assert sorted(sorted(c.tolist()) for c in cl) == [[0, 1], [2, 3], [4]]


def test_frames_are_a_pure_function_of_seed_and_frame_index():
    """The work buffer and caches carry nothing from one frame to the next: frame k rendered after
    any other frames equals frame k from a fresh camera."""
    text = "harsh,occlusion=3,texture=cracked_land"
    a = _cam(text)
    seq = [((20.0, 30.0), 0), ((0.5, 59.5), 7), ((77.7, 11.1), 3), ((20.0, 30.0), 0), ((45.0, 2.0), 7)]
    first = [a.render(p, k) for p, k in seq]
    assert np.array_equal(first[0], first[3])
    for (p, k), img in zip(seq, first):
        assert np.array_equal(img, _cam(text).render(p, k))
    assert not np.array_equal(first[1], a.render((0.5, 59.5), 8))
    assert not np.array_equal(first[1], _cam(text, seed=6).render((0.5, 59.5), 7))


def test_fresh_block_noise_has_the_asked_statistics():
    """Bubbles the colour of the uniform background change no value before the sensor, but their
    blocks take fresh noise per frame (not the static pool's): both have the std of
    var = A I + B at I = 128, and the SNR asked at mid-grey."""
    model = dataclasses.replace(parse_degrade("noise=16"), occlusion=OcclusionSpec(count=6, radius_px=9, intensity=128,
                                                                                    opacity=1.0, duty=1.0))
    cam = Camera(SC, background=GREY, scale=2, seed=1, degrade=model)
    pipe = cam.pipeline()
    a_, b_ = model.noise.variance_coefficients()
    expect = np.sqrt(a_ * 128 + b_)
    fresh, pool = [], []
    for k in range(6):
        img = cam.render(None, k).astype(float) - 128
        _, rects = pipe.pre_noise(None, k)
        dirty = np.zeros(img.shape[:2], bool)
        for i0, i1, j0, j1 in rects:
            dirty[i0:i1, j0:j1] = True
        dirty[:, 150:] = False  # the obstacle and the source
        clean = ~dirty
        clean[:, 80:] = False
        fresh.append(img[dirty])
        pool.append(img[clean])
    fresh, pool = np.concatenate(fresh), np.concatenate(pool)
    assert fresh.size > 20_000 and pool.size > 20_000
    for x in (fresh, pool):
        assert abs(x.mean()) < 0.2
        assert x.std() == pytest.approx(expect, rel=0.04)
    # the SNR asked is at mid-grey (127.5): 127.5 / std there; at 128 the shot noise is a hair larger
    assert 127.5 / np.sqrt(a_ * 127.5 + b_) == pytest.approx(16.0)
    assert fresh.std() / pool.std() == pytest.approx(1.0, abs=0.04)


@pytest.mark.parametrize("quality", [1, 25, 40, 75, 95, 100])
def test_direct_jpeg_codec_equals_pillow_file_path(quality):
    codec = JpegCodec(quality)
    assert codec.fast, "Pillow's codec objects are expected to be usable here (else the speed figures do not hold)"
    rng = np.random.default_rng(quality)
    for shape in ((8, 8, 3), (8, 8 * 57, 3), (24, 40, 3), (120, 200, 3)):
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        img[:, : shape[1] // 2] = np.linspace(0, 255, shape[1] // 2)[None, :, None].astype(np.uint8)
        assert np.array_equal(codec(img), jpeg_roundtrip_reference(img, quality))
    assert jpeg_codec(quality) is jpeg_codec(quality)


def test_jpeg_codec_falls_back_when_pillow_internals_differ(monkeypatch):
    from PIL import Image

    class Broken:
        def __getattr__(self, name):
            raise AttributeError(name)

    monkeypatch.setattr(Image, "core", Broken())
    codec = JpegCodec(30)
    monkeypatch.undo()
    assert not codec.fast
    img = np.random.default_rng(0).integers(0, 256, (16, 24, 3), dtype=np.uint8)
    assert np.array_equal(codec(img), jpeg_roundtrip_reference(img, 30))


def test_jpeg_blocks_packs_side_by_side():
    rng = np.random.default_rng(3)
    blocks = rng.integers(0, 256, (37, 8, 8, 3), dtype=np.uint8)
    out = CP.jpeg_blocks(blocks, 35)
    for k in (0, 17, 36):  # each block compresses as it would alone (4:4:4: blocks are independent)
        assert np.array_equal(out[k], jpeg_roundtrip_reference(blocks[k], 35))


def test_jpeg_packed_wide_images_give_the_pixels_of_narrow_ones(monkeypatch):
    """Session 7: a chunk's blocks go side by side into images of up to _JPEG_MAX_BLOCKS = 8,187 blocks (65,496 px,
    libjpeg's limit is 65,500), split beyond: the same pixels as packing them 1,000 or 3 blocks at a time."""
    rng = np.random.default_rng(7)
    blocks = rng.integers(0, 256, (8, CP._JPEG_MAX_BLOCKS + 50, 24), dtype=np.uint8)
    blocks[:, ::5] //= 3  # some smoother blocks
    codec = jpeg_codec(30)
    assert codec.fast
    wide = CP._jpeg_packed(codec, blocks.reshape(8, -1, 8, 3))  # one full-width image and one of 50 blocks
    for width in (1000, 3):
        monkeypatch.setattr(CP, "_JPEG_MAX_BLOCKS", width)
        assert np.array_equal(wide, CP._jpeg_packed(codec, blocks.reshape(8, -1, 8, 3))), width


def test_put_rows24_equals_the_fancy_assignment():
    rng = np.random.default_rng(8)
    dst = rng.integers(0, 256, (3, 16, 40, 3), dtype=np.uint8)
    want = dst.copy()
    rows = rng.permutation(dst.size // 24)[:74].reshape(37, 2)
    src = rng.integers(0, 256, (37, 2, 24), dtype=np.uint8)
    want.reshape(-1, 24)[rows] = src
    got = dst.copy()
    CP._put_rows24(got, rows, src)  # contiguous source: numpy's put of 24-byte elements
    assert np.array_equal(got, want)
    got = dst.copy()
    CP._put_rows24(got, rows, np.ascontiguousarray(src.transpose(1, 0, 2)).transpose(1, 0, 2))  # a strided view
    assert np.array_equal(got, want)
    with pytest.raises(ValueError, match="24 bytes"):
        CP._put_rows24(dst, rows, src[:, :1])


def test_banded_blur_matrices_equal_the_loop_built_ones():
    """SeparableKernel._matrices (session 10: per side, shared by kernels with equal taps, built by fancy
    indexing) gives the matrices the earlier Python loops built, element for element, for any window size
    and for two kernels with the same taps (one cache)."""
    for radius in (0.8, 1.6, 2.4, 4.8):
        k1, k2 = CP.SeparableKernel(CP.disc_kernel(radius)), CP.SeparableKernel(CP.disc_kernel(radius))
        kk = 2 * k1.r + 1
        for h, w in ((kk, kk), (kk + 1, 40), (37, kk + 3), (61, 29)):
            cv = np.zeros((len(k1.cols), h - kk + 1, h), np.float32)
            ch = np.zeros((len(k1.rows), w, w - kk + 1), np.float32)
            for t, (c, r) in enumerate(zip(k1.cols, k1.rows)):
                for i in range(h - kk + 1):
                    cv[t, i, i:i + kk] = c
                for j in range(w - kk + 1):
                    ch[t, j:j + kk, j] = r
            for k in (k1, k2):
                got_v, got_h = k._matrices(h, w)
                assert got_v.shape == (len(k.cols), 1) + cv.shape[1:] and got_h.shape == (len(k.rows), 1) + ch.shape[1:]
                assert np.array_equal(got_v[:, 0], cv) and np.array_equal(got_h[:, 0], ch), (radius, h, w)
            assert k1._matrices(h, w)[0] is k2._matrices(h, w)[0]  # shared
