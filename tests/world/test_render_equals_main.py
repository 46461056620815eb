"""Session 10's speed-up against the renderer it replaced: ``camera_pipeline.py`` as it was on main at
ce6736b (loaded from git into this process, on the same cameras): the same pixels (tolerance 0) for every
preset and everything on, several seeds, scale 1 and 2, single frames, ``render_many`` and ``render_frames``.
Skipped outside a git checkout that has that commit."""

from __future__ import annotations

import dataclasses
import importlib.util
import os

import numpy as np
import pytest

from sourceseek.world import Camera, paper_scenario, parse_degrade, render_frames

SC = paper_scenario()
MAIN_REV = "ce6736b"  # main before session 10's renderer changes
TEXTS = ["mild", "harsh", "harsh,occlusion=3,texture=cracked_land", "harsh,occlusion=3,jpeg=off",
         "mild,occlusion=4", "noise=10", "occlusion=3", "defocus=0.8,occlusion=3,jpeg=50"]


def _main_pipeline():
    """benchmarks/bench_render.py's ``pipeline_before(MAIN_REV)`` (None without git or the commit)."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "benchmarks", "bench_render.py")
    spec = importlib.util.spec_from_file_location("_bench_render_for_tests", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench.pipeline_before(MAIN_REV)


@pytest.fixture(scope="module")
def main_cp():
    mod = _main_pipeline()
    if mod is None:
        pytest.skip(f"git or commit {MAIN_REV} not available")
    return mod


def _cam(text, scale, seed, pool=6):
    model = dataclasses.replace(parse_degrade(text), pool_size=pool)
    return Camera(SC, background="grassland", scale=scale, seed=seed, degrade=model)


def _requests(n, seed):
    rng = np.random.default_rng(seed)
    pos = [(0.3, 0.2), (99.9, 59.9), (0.0, 30.0), (50.0, 0.1)] + [tuple(p) for p in
                                                                   rng.uniform((0, 0), (100, 60), (n - 4, 2))]
    pos[6] = None
    ks = [int(k) for k in rng.integers(0, 400, n)]
    vs = [None, (0.0, 0.0), (-900.0, 350.0), (120.0, -40.0)] * (n // 4 + 1)
    return pos, ks, vs[:n]


def _old_request(old, p, k, v):
    if p is None:
        return None, k
    vx, vy = old.default_velocity(k) if v is None else v
    return old._sample_list(float(p[0]), float(p[1]), float(vx), float(vy)), k


@pytest.mark.parametrize("scale", [1, 2])
@pytest.mark.parametrize("text", TEXTS)
def test_frames_equal_mains(main_cp, text, scale):
    for seed in (1, 23):
        cam = _cam(text, scale, seed)
        old = main_cp.DegradedRenderer(cam, cam.degrade, cam.seed)
        pos, ks, vs = _requests(36, seed)
        reqs = [_old_request(old, p, k, v) for p, k, v in zip(pos, ks, vs)]
        want = [old.render(pts, k) for pts, k in reqs]
        for m in range(len(pos)):  # single frames
            got = cam.render(pos[m], ks[m], velocity_px_s=vs[m])
            assert np.array_equal(got, want[m]), (text, scale, seed, m, pos[m])
        many = cam.render_many(pos, ks, vs)  # batched
        assert np.array_equal(many, old.render_many(reqs)), (text, scale, seed)
        for m in range(len(pos)):
            assert np.array_equal(many[m], want[m]), (text, scale, seed, m)


@pytest.mark.parametrize("scale", [1, 2])
def test_render_frames_equal_mains(main_cp, scale):
    text = "harsh,occlusion=3,texture=cracked_land"
    cams = [_cam(text, scale, 100 + c) for c in range(5)] + [_cam("mild,occlusion=4", scale, 7)]
    olds = [main_cp.DegradedRenderer(c, c.degrade, c.seed) for c in cams]
    pos, ks, vs = _requests(24, 3)
    for step in range(3):
        req = [(c, pos[(step * 6 + u) % 24], ks[u] + step, vs[u]) for u, c in enumerate(cams)]
        got = render_frames(req)
        want = main_cp.render_requests([(o, *_old_request(o, p, k, v)) for o, (_, p, k, v) in zip(olds, req)])
        for a, b in zip(got, want):
            assert np.array_equal(a, b), (scale, step)
