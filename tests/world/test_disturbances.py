"""Occlusion bubbles, noise, blur, brightness/contrast, complexity measures, scenario keys."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourceseek.world import (Camera, CameraModel, NoiseSpec, OcclusionSpec, ScenarioError, frame_complexity,
                              load_scenario, paper_scenario, sample_positions)
from sourceseek.world.disturbances import BubbleTrack, NoiseRange, bubbles_at

SC = paper_scenario()
BG = np.full((60, 100, 3), 100, np.uint8)


def _fully_inside_frame(cam: Camera, start: int = 0):
    for f in range(start, start + 5000):
        bs = cam.bubbles(f)
        if bs and all(b.radius + 1 < b.x < 100 - b.radius - 1 and b.radius + 1 < b.y < 60 - b.radius - 1
                      for b in bs):
            return f, bs
    raise AssertionError("no frame with all bubbles inside the map")


def test_occlusion_off_is_identical_to_clean_render():
    clean = Camera(SC, background="grassland", scale=2)
    for occ in (None, OcclusionSpec(count=0), OcclusionSpec(count=3, opacity=0.0)):
        cam = Camera(SC, background="grassland", scale=2, occlusion=occ, noise=NoiseSpec(), seed=4)
        for f, p in ((0, (10.0, 10.0)), (17, (70.3, 44.1))):
            assert np.array_equal(cam.render(p, f), clean.render(p, f))


@pytest.mark.parametrize("opacity,intensity,radius", [(0.5, 255.0, 6.0), (0.3, 0.0, 9.0), (1.0, 200.0, 4.0)])
def test_occlusion_opacity_and_area(opacity, intensity, radius):
    occ = OcclusionSpec(count=1, radius_px=radius, radius_jitter=0.0, wobble=0.0, opacity=opacity,
                        intensity=intensity, duty=1.0)
    cam = Camera(SC, background=BG, scale=2, occlusion=occ, seed=1)
    f, (b,) = _fully_inside_frame(cam)
    assert b.radius == pytest.approx(radius) and b.opacity == opacity
    img = cam.render(None, f).astype(float)
    clean = cam.render(None, f, disturbed=False).astype(float)
    # uniform intensity inside: out = (1 - opacity) * clean + opacity * intensity (8-bit rounding)
    ii, jj = np.indices(img.shape[:2])
    xc, yc = (jj + 0.5) / 2, (ii + 0.5) / 2
    inside = np.hypot(xc - b.x, yc - b.y) < radius - 1
    expect = (1 - opacity) * clean + opacity * intensity
    assert np.all(np.abs(img[inside] - expect[inside]) <= 0.5 + 1e-9)
    outside = np.hypot(xc - b.x, yc - b.y) > radius + 1
    assert np.array_equal(img[outside], clean[outside])
    # area (map px^2): the occlusion alpha integrates to opacity * pi r^2
    a = cam.occlusion_alpha(f)
    assert a.sum() / 4 == pytest.approx(opacity * math.pi * radius ** 2, rel=0.01)
    # and the same area is seen in the image where the bubble changes it
    # (pixels changed by at least half the full change: the disc's edge at distance r)
    full = opacity * np.abs(intensity - clean)
    changed = np.abs(img - clean).sum(axis=2) >= 0.5 * full.sum(axis=2)
    assert changed.sum() / 4 == pytest.approx(math.pi * radius ** 2, rel=0.04)


def test_bubbles_move_change_and_reappear():
    occ = OcclusionSpec(count=4, radius_px=6.0, speed_px_per_frame=0.5, lifetime_frames=40, duty=0.6)
    cam = Camera(SC, background="ocean1", scale=1, occlusion=occ, seed=9)
    counts = [len(cam.bubbles(f)) for f in range(400)]
    assert min(counts) < max(counts)  # bubbles vanish and reappear
    # continuous motion between consecutive frames of a visible bubble
    moved = 0
    for f in range(200):
        a, b = cam.bubbles(f), cam.bubbles(f + 1)
        if len(a) == len(b) == 4:
            d = [math.hypot(p.x - q.x, p.y - q.y) for p, q in zip(a, b)]
            if max(d) < 1.0:
                moved += 1
    assert moved > 10
    assert cam.bubbles(123) == cam.bubbles(123)
    other = Camera(SC, background="ocean1", scale=1, occlusion=occ, seed=10)
    assert [(b.x, b.y) for b in other.bubbles(5)] != [(b.x, b.y) for b in cam.bubbles(5)]


@pytest.mark.parametrize("spec", [
    OcclusionSpec(count=3),  # the default: blinking (duty 0.8), drifting, wobbling
    OcclusionSpec(count=9, radius_px=14, duty=1.0, opacity=0.8),  # always visible: wraps around the map
    OcclusionSpec(count=4, duty=0.3, lifetime_frames=7, speed_px_per_frame=2.5, wobble=0.6),  # short lives
    OcclusionSpec(count=2, opacity=0.0),  # inactive
])
def test_bubble_track_equals_bubbles_at(spec):
    """The renderer's per-frame bubbles (BubbleTrack, constants hoisted) are bubbles_at's, float for float."""
    for seed in (1, 7, 2 ** 40 + 3):
        track = BubbleTrack(spec, seed, 100.0, 60.0)
        for k in list(range(0, 700)) + [10 ** 7 + 3, 2 ** 33, -5]:
            want = [(b.x, b.y, b.radius) for b in bubbles_at(spec, seed, k, 100.0, 60.0)]
            assert track(k) == want, (spec, seed, k)
    assert BubbleTrack(OcclusionSpec(count=2), 1, 100.0, 60.0)(5) != BubbleTrack(OcclusionSpec(count=2), 2, 100.0, 60.0)(5)


def test_gaussian_noise_level_and_seeding():
    cam = Camera(SC, background=BG, scale=2, noise=NoiseSpec(gaussian_std=10.0), seed=3)
    clean = cam.render(None, 0, disturbed=False).astype(float)
    a = cam.render(None, 0).astype(float)
    assert np.std(a - clean) == pytest.approx(10.0, rel=0.05)
    assert np.array_equal(cam.render(None, 0), cam.render(None, 0))
    assert not np.array_equal(cam.render(None, 0), cam.render(None, 1))


def test_salt_pepper_fraction():
    cam = Camera(SC, background=BG, scale=2, noise=NoiseSpec(salt_pepper=0.1), seed=3)
    img = cam.render(None, 2)
    px = img.reshape(-1, 3)
    salt = np.all(px == 255, axis=1).mean()
    pepper = np.all(px == 0, axis=1).mean()
    assert salt == pytest.approx(0.05, abs=0.01) and pepper == pytest.approx(0.05, abs=0.01)


def test_brightness_contrast_and_blur():
    cam = Camera(SC, background=BG, scale=1, noise=NoiseSpec(brightness=20.0, contrast=1.5))
    v = cam.render(None)[0, 0].astype(float)
    assert v == pytest.approx([(100 - 127.5) * 1.5 + 127.5 + 20] * 3, abs=0.51)
    sharp = Camera(SC, background="cracked_land", scale=2)
    blurred = Camera(SC, background="cracked_land", scale=2, noise=NoiseSpec(blur_sigma_px=1.0))
    g = lambda im: np.abs(np.diff(im.astype(float), axis=1)).mean()  # noqa: E731
    assert g(blurred.render((30, 30))) < 0.6 * g(sharp.render((30, 30)))


def test_complexity_measures():
    occ = OcclusionSpec(count=1, radius_px=10.0, radius_jitter=0.0, wobble=0.0, opacity=0.5, duty=1.0)
    cam = Camera(SC, background=BG, scale=2, occlusion=occ, seed=1)
    f, (b,) = _fully_inside_frame(cam)
    assert frame_complexity(cam, (b.x, b.y), f).occluded_fraction == pytest.approx(0.5, abs=1e-9)
    far = next((x, y) for x in np.arange(4.0, 96.0, 3.0) for y in (3.0, 30.0, 57.0)
               if math.hypot(x - b.x, y - b.y) > 10 + 4 and math.hypot(x - 50, y - 30) > 9)
    assert frame_complexity(cam, far, f).occluded_fraction == 0.0
    edge = (b.x + 10.0, b.y) if b.x + 10 < 97 else (b.x - 10.0, b.y)  # robot half under the bubble's rim
    half = frame_complexity(cam, edge, f).occluded_fraction
    assert 0.1 < half < 0.4
    flat = frame_complexity(Camera(SC, background=BG, scale=2), (20.0, 10.0))
    rough = frame_complexity(Camera(SC, background="gravel", scale=2), (20.0, 10.0))
    assert flat.texture_energy_local == 0.0 < rough.texture_energy_local
    noisy = frame_complexity(Camera(SC, background=BG, scale=2, noise=NoiseSpec(gaussian_std=12)), (20.0, 10.0))
    assert noisy.noise_std == 12 and noisy.score > flat.score
    assert 0.2 < flat.robot_contrast <= 1.0


def test_spec_validation():
    for kwargs, field in (({"radius_px": -1.0}, "occlusion.radius_px"), ({"opacity": 1.5}, "occlusion.opacity"),
                          ({"count": -2}, "occlusion.count"), ({"speed_px_per_frame": -0.1}, "occlusion.speed")):
        with pytest.raises(ScenarioError, match=field):
            OcclusionSpec(**kwargs)
    with pytest.raises(ScenarioError, match="noise.gaussian_std"):
        NoiseSpec(gaussian_std=-1.0)
    with pytest.raises(ScenarioError, match="noise.salt_pepper"):
        NoiseSpec(salt_pepper=2.0)
    with pytest.raises(ScenarioError, match="noise.contrast"):
        NoiseRange(contrast=(0.0, 1.0))
    rng = np.random.default_rng(0)
    nz = NoiseRange(gaussian_std=(2.0, 3.0)).sample(rng)
    assert 2.0 <= nz.gaussian_std <= 3.0


def test_scenario_world_keys(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((30, 50, 3), 77, np.uint8)).save(tmp_path / "mybg.png")
    toml = tmp_path / "scene.toml"
    toml.write_text('[world]\nbackground = "mybg.png"\nocclusion = true\noccclusion_count = 2\n')
    with pytest.raises(ScenarioError, match="world.occclusion_count"):
        load_scenario(toml)
    toml.write_text('[world]\nbackground = "mybg.png"\nocclusion = true\nocclusion_count = 2\n'
                    'occlusion_opacity = 0.4\nnoise_std = 3.0\n')
    sc = load_scenario(toml)
    cam = Camera.from_scenario(sc, scale=1)
    assert cam.occlusion.count == 2 and cam.occlusion.opacity == 0.4 and cam.noise.gaussian_std == 3.0
    assert np.all(cam.background_rgb == 77)
    toml.write_text('[world]\nocclusion_radius_px = -3\n')
    with pytest.raises(ScenarioError, match="world.occlusion_radius_px"):
        load_scenario(toml)


@pytest.mark.parametrize("build, field", [
    (lambda: OcclusionSpec(count=math.nan), "occlusion.count"),
    (lambda: OcclusionSpec(count=math.inf), "occlusion.count"),
    (lambda: OcclusionSpec(count=None), "occlusion.count"),
    (lambda: CameraModel(pool_size=math.nan), "camera_model.pool_size"),
    (lambda: Camera(SC, background=BG, scale=math.nan), "scale"),
    (lambda: Camera(SC, background=BG, seed=math.inf), "seed"),
    (lambda: Camera(SC, background=BG, seed=None), "seed"),
    (lambda: sample_positions(SC, math.nan), "n"),
])
def test_a_whole_number_option_given_nan_inf_or_none_is_a_config_error_naming_it(build, field):
    # the checks int(v) != v raised ValueError / OverflowError / TypeError tracebacks (cannot convert float NaN to
    # integer) that named no option
    with pytest.raises(ScenarioError) as e:
        build()
    assert e.value.field == field
    assert OcclusionSpec(count=2.0).count == 2 and Camera(SC, background=BG, scale=2.0, seed=3.0).seed == 3


@pytest.mark.parametrize("build, field", [
    (lambda: NoiseSpec(gaussian_std=True), "noise.gaussian_std"),
    (lambda: NoiseSpec(contrast=False), "noise.contrast"),
    (lambda: OcclusionSpec(opacity=True), "occlusion.opacity"),
    (lambda: NoiseRange(brightness=(False, True)), "noise.brightness"),
])
def test_a_bool_is_no_disturbance_level(build, field):
    # NoiseSpec(gaussian_std=True) ran with a noise std of 1 and OcclusionSpec(opacity=True) with opaque bubbles
    # (float(True) is 1.0); the camera model's levels and the scenario's TOML keys already refused a bool
    with pytest.raises(ScenarioError, match="expected a number") as e:
        build()
    assert e.value.field == field
