"""The camera model (world.camera_model / camera_pipeline): parser, presets, determinism, the
mid-exposure label, the fast path against a full-frame reference, per-region complexity."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.ndimage import correlate

from sourceseek.world import Camera, CameraModel, PRESETS, ScenarioError, load_scenario, paper_scenario, parse_degrade
from sourceseek.world.camera_pipeline import disc_kernel, jpeg_roundtrip_reference
from sourceseek.world.render import DECK_RGB, HULL_RGB, OUTLINE_RGB

SC = paper_scenario()
GREY = np.full((60, 100, 3), 128, np.uint8)

SINGLE = ["motion_blur=5ms", "defocus=1", "noise=15", "low_light=0.5", "contrast=0.6", "haze=0.4", "glare=0.5",
          "jpeg=30", "occlusion=3", "shadow=0.5", "haze_band=0.5", "texture=cracked_land"]


def cam_of(text, *, background="grassland", seed=3, scale=2, sc=SC):
    return Camera(sc, background=background, scale=scale, seed=seed, degrade=parse_degrade(text))


# ----------------------------------------------------------------------------- parser


def test_presets_parse_and_round_trip():
    assert PRESETS["clean"].is_identity
    assert not PRESETS["mild"].is_identity and not PRESETS["harsh"].is_identity
    assert PRESETS["mild"].motion_blur.exposure_s == pytest.approx(0.005)
    assert PRESETS["harsh"].noise.snr < PRESETS["mild"].noise.snr
    for name, m in PRESETS.items():
        assert parse_degrade(name) == m
        assert parse_degrade(m.to_text()) == m
    m = parse_degrade("harsh,jpeg=50,occlusion=2")
    assert m.jpeg.quality == 50 and m.occlusion.count == 2 and m.defocus == PRESETS["harsh"].defocus
    assert parse_degrade("harsh,clean").is_identity  # a preset resets what came before
    assert parse_degrade("noise=26dB").noise.snr == pytest.approx(10 ** 1.3)
    assert parse_degrade("motion_blur=5000us") == parse_degrade("motion_blur=0.005s")


@pytest.mark.parametrize("text,field,words", [
    ("harsch", "degrade", ["unknown preset", "did you mean 'harsh'"]),
    ("motoin_blur=5ms", "degrade.motoin_blur", ["unknown degradation", "did you mean 'motion_blur'"]),
    ("motion_blur=5", "degrade.motion_blur", ["no unit", "5ms"]),
    ("motion_blur=fast", "degrade.motion_blur", ["cannot read"]),
    ("motion_blur=1s", "degrade.motion_blur", ["100 ms"]),
    ("jpeg=0", "degrade.jpeg", ["[1, 100]"]),
    ("jpeg=30.5", "degrade.jpeg", ["integer"]),
    ("noise=-3", "degrade.noise", ["SNR"]),
    ("haze=1.5", "degrade.haze", ["0.95"]),
    ("low_light=0", "degrade.low_light", ["(0, 1]"]),
    ("defocus=abc", "degrade.defocus", ["expected a number"]),
    ("occlusion=2.5", "degrade.occlusion", ["integer"]),
    ("texture=no_such_bg", "degrade.texture", ["unknown background"]),
    ("mild,,jpeg=3", "degrade", ["empty item"]),
    ("jpeg=", "degrade.jpeg", ["no level"]),
])
def test_bad_items_name_the_field_and_the_fix(text, field, words):
    with pytest.raises(ScenarioError) as ei:
        parse_degrade(text)
    assert ei.value.field_name == field
    msg = str(ei.value)
    assert "Fix:" in msg
    for w in words:
        assert w in msg


def test_dataclass_validation_names_the_field():
    from sourceseek.world.camera_model import Glare, Jpeg, MotionBlur, SensorNoise

    for ctor, kw, field in ((MotionBlur, {"exposure_s": -1}, "motion_blur.exposure_s"),
                            (SensorNoise, {"snr": 10, "read_fraction": 2}, "noise.read_fraction"),
                            (Glare, {"strength": float("nan")}, "glare.strength"),
                            (Jpeg, {"quality": True}, "jpeg.quality")):
        with pytest.raises(ScenarioError) as ei:
            ctor(**kw)
        assert ei.value.field_name == field
    with pytest.raises(ScenarioError, match="degrade"):
        Camera(SC, degrade="harsh")


def test_scenario_degrade_table(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[degrade]\npreset = "mild"\njpeg = 50\nmotion_blur = "8ms"\n', encoding="utf-8")
    sc = load_scenario(p)
    cam = Camera.from_scenario(sc, scale=2)
    assert cam.degrade.jpeg.quality == 50 and cam.degrade.defocus == PRESETS["mild"].defocus
    assert cam.label_delay_s == pytest.approx(0.004)
    # round trip through TOML (unset keys are left out: TOML has no null)
    p2 = tmp_path / "s2.toml"
    p2.write_text(sc.to_toml(), encoding="utf-8")
    assert load_scenario(p2).degrade.model == sc.degrade.model
    for body, field in (('[degrade]\njpg = 50\n', "degrade.jpg"), ('[degrade]\nmotion_blur = 5\n', "degrade.motion_blur"),
                        ('[degrade]\npreset = "hard"\n', "degrade.preset"), ('[degrade]\nhaze = true\n', "degrade.haze")):
        p.write_text(body, encoding="utf-8")
        with pytest.raises(ScenarioError) as ei:
            load_scenario(p)
        assert ei.value.field_name == field, body


def test_texture_path_in_toml_is_relative_to_the_file(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((30, 50, 3), 40, np.uint8)).save(tmp_path / "dark.png")
    p = tmp_path / "s.toml"
    p.write_text('[degrade]\ntexture = "dark.png"\n', encoding="utf-8")
    cam = Camera.from_scenario(load_scenario(p), scale=1)
    img = cam.render(None)
    assert img[:, 90:].mean() < 45 < img[:, :20].mean()  # the right of the seam is the user's texture


# ----------------------------------------------------------------------------- camera


def test_clean_is_byte_identical_and_conflicts_are_rejected():
    ref = Camera(SC, background="grassland", scale=2)
    cam = cam_of("clean")
    assert cam.degrade is None and cam.label_delay_s == 0.0
    assert np.array_equal(cam.render((40.0, 12.0), 5), ref.render((40.0, 12.0), 5))
    from sourceseek.world import NoiseSpec, OcclusionSpec

    with pytest.raises(ScenarioError) as ei:
        Camera(SC, noise=NoiseSpec(gaussian_std=3), degrade=parse_degrade("noise=20"))
    assert ei.value.field_name == "noise"
    with pytest.raises(ScenarioError) as ei:
        Camera(SC, occlusion=OcclusionSpec(count=5), degrade=parse_degrade("occlusion=3"))
    assert ei.value.field_name == "occlusion"


@pytest.mark.parametrize("item", SINGLE)
def test_each_degradation_is_deterministic_and_does_something(item):
    p = (37.3, 21.7)
    a = cam_of(item).render(p, 11)
    b = cam_of(item).render(p, 11)  # a fresh camera: nothing carried in state
    assert a.dtype == np.uint8 and a.shape == (120, 200, 3)
    assert np.array_equal(a, b)
    clean = Camera(SC, background="grassland", scale=2, seed=3).render(p, 11)
    assert np.abs(a.astype(int) - clean).sum() > 0, f"{item} changed nothing"
    random_in_frame = item.split("=")[0] in ("noise", "occlusion", "motion_blur")
    other_frame = cam_of(item).render(p, 12)
    assert (not np.array_equal(a, other_frame)) == random_in_frame
    if item.startswith(("noise", "glare", "shadow", "haze_band")):  # seeded placement / realisations
        assert not np.array_equal(a, cam_of(item, seed=4).render(p, 11))


def test_label_is_at_mid_exposure():
    """On a uniform background the streak's centroid is the position handed to render: the
    mid-exposure position. A streak drawn from p to p + v T (label at the exposure's start)
    would put the centroid v T / 2 = 2 px away."""
    cam = Camera(SC, background=GREY, scale=4, degrade=parse_degrade("motion_blur=10ms"))
    assert cam.label_delay_s == pytest.approx(0.005)
    base = cam.render(None).astype(float)
    jj, ii = np.meshgrid((np.arange(cam.width) + 0.5) / 4, (np.arange(cam.height) + 0.5) / 4)
    for p, v in (((30.0, 20.0), (400.0, 0.0)), ((61.3, 44.8), (-240.0, 320.0))):
        d = np.abs(cam.render(p, 0, velocity_px_s=v).astype(float) - base).sum(axis=2)
        c = np.array([(jj * d).sum(), (ii * d).sum()]) / d.sum()
        assert np.hypot(*(c - p)) < 0.05
        # the streak is really 4 px long: it reaches 2 px beyond the still sprite's ends along v
        still = np.abs(Camera(SC, background=GREY, scale=4).render(p).astype(float) - base).sum(axis=2)
        u = np.asarray(v) / np.hypot(*v)
        proj = (jj - p[0]) * u[0] + (ii - p[1]) * u[1]
        assert proj[d > 3].max() - proj[still > 3].max() == pytest.approx(2.0, abs=0.3)
        assert proj[d > 3].min() - proj[still > 3].min() == pytest.approx(-2.0, abs=0.3)
    # the helper for a loop that knows the end-of-exposure position
    assert cam.mid_exposure_px((32.0, 20.0), (400.0, 0.0)) == pytest.approx((30.0, 20.0))
    # a path over the exposure gives the same frame as the velocity, and the label at its middle
    img, label = cam.render_path([(28.0, 20.0), (32.0, 20.0)], 0)
    assert label == pytest.approx((30.0, 20.0))
    assert np.abs(img.astype(int) - cam.render((30.0, 20.0), 0, velocity_px_s=(400.0, 0.0))).max() <= 1


def test_default_velocity_is_the_dither_speed():
    cam = cam_of("motion_blur=5ms")
    v = cam.pipeline().default_velocity(7)
    assert np.hypot(*v) == pytest.approx(0.05 * 80 * 100)  # a * omega in px/s
    assert v != cam.pipeline().default_velocity(8)


def _reference_pre_noise(cam, p, frame_index):
    """The frame before the sensor, the slow way: composite the robot over the whole float scene,
    apply the affine map, blur the whole frame (scipy.ndimage.correlate), composite the bubbles."""
    pipe = cam.pipeline()
    f = pipe.scene.astype(np.float64).copy()
    if p is not None:
        i0, i1, j0, j1 = 0, cam.height, 0, cam.width
        acc = np.zeros_like(f)
        pts = pipe.quantised_samples(pipe.exposure_samples(p, pipe.default_velocity(frame_index)))
        for q in pts:
            a_out, a_hull, a_deck = (a[..., None] for a in cam.sprite_alphas(q[0], q[1], i0, i1, j0, j1))
            c = f + (OUTLINE_RGB - f) * a_out
            c = c + (HULL_RGB - c) * a_hull
            acc += c + (DECK_RGB - c) * a_deck
        f = acc / len(pts)
    f = f * pipe.G + pipe.O
    if cam.degrade.defocus.active:
        f = correlate(f, disc_kernel(cam.degrade.defocus.radius_px * cam.scale)[..., None], mode="nearest")
    for b in cam.bubbles(frame_index):
        sl, a = cam._bubble_alpha(b)
        if sl is not None:
            f[sl] += (pipe.G[sl] * b.intensity + pipe.O[sl] - f[sl]) * a[..., None]
    return f


@pytest.mark.parametrize("p", [(37.3, 21.7), (0.4, 59.8), (99.9, 0.2), (50.0, 58.0)])
def test_fast_path_matches_the_full_frame_reference(p):
    model = dataclasses.replace(parse_degrade("harsh,occlusion=4,jpeg=off"), noise=CameraModel().noise)
    cam = Camera(SC, background="grassland", scale=2, seed=3, degrade=model)
    for k in (0, 9):
        F, _ = cam.pipeline().pre_noise(cam.pipeline().exposure_samples(p, cam.pipeline().default_velocity(k)), k)
        ref = _reference_pre_noise(cam, p, k)
        assert np.abs(F[:cam.height, :cam.width] - ref).max() < 2e-3
        # without noise and JPEG the frame is the quantised reference
        img = cam.render(p, k)
        assert np.abs(img.astype(int) - (np.clip(ref, 0, 255) + 0.5).astype(np.uint8)).max() <= 1


def test_jpeg_of_the_dirty_blocks_equals_jpeg_of_the_whole_frame():
    cam = cam_of("jpeg=25,occlusion=3,defocus=0.7,motion_blur=5ms", scale=2)
    for k, p in ((0, (20.0, 30.0)), (4, (77.7, 11.1))):
        pipe = cam.pipeline()
        F, _ = pipe.pre_noise(pipe.exposure_samples(p, pipe.default_velocity(k)), k)
        whole = jpeg_roundtrip_reference(pipe._quantise(F), 25)[:cam.height, :cam.width]
        assert np.array_equal(cam.render(p, k), whole)


def test_sensor_noise_has_the_asked_snr_and_shot_noise_shape():
    flat = Camera(SC, background=GREY, scale=2, seed=1, degrade=parse_degrade("noise=16"))
    img = flat.render(None, 3).astype(float)[:, :80]  # left of the obstacle: uniform grey
    expect = 128.0 / 16 * np.sqrt((0.75 * 128 / 127.5 + 0.25))  # var = A I + B at I = 128
    assert img.std() == pytest.approx(expect, rel=0.05)
    dark = Camera(SC, background=np.full((60, 100, 3), 32, np.uint8), scale=2, seed=1,
                  degrade=parse_degrade("noise=16"))
    # shot noise: a quarter of the signal gives well under half... but more than the read floor
    s_dark = dark.render(None, 3).astype(float)[:, :80].std()
    assert np.sqrt(0.25) * (127.5 / 16) < s_dark < 0.7 * img.std()
    # consecutive frames: fresh noise in every 8-row band, almost never the same realisation
    a, b = (flat.render(None, k).astype(float)[:, :80] for k in (3, 4))
    same_rows = np.all(a == b, axis=(1, 2))
    assert same_rows.mean() < 0.3


def test_low_light_darkens_and_lowers_snr():
    cam = Camera(SC, background=GREY, scale=2, seed=1, degrade=parse_degrade("low_light=0.5,noise=16"))
    img = cam.render(None, 0).astype(float)[:, :80]
    assert img.mean() == pytest.approx(64, abs=1.5)
    full = Camera(SC, background=GREY, scale=2, seed=1, degrade=parse_degrade("noise=16")).render(None, 0)
    assert img.mean() / img.std() < 0.8 * full[:, :80].astype(float).mean() / full[:, :80].astype(float).std()


def _band_columns(cam, span):
    x = (np.arange(cam.width) + 0.5) / cam.scale
    inside = (x > (span[0] + 0.08) * cam.map_width) & (x < (span[1] - 0.08) * cam.map_width)
    outside = (x < (span[0] - 0.1) * cam.map_width) | (x > (span[1] + 0.1) * cam.map_width)
    return inside, outside


def test_spatial_complexity_varies_across_the_map():
    """Measured per region: the shadow band is darker by the asked depth, the haze band cuts
    the robot's contrast against the background, the texture changes right of the seam."""
    from sourceseek.world.camera_model import Regions

    sc = SC.replace(obstacle=SC.obstacle.__class__((50.0, 8.0), 2.0, "obstacle"),
                    source=SC.source.__class__((90.0, 8.0), 2.0, "source"))
    cam = Camera(sc, background=GREY, scale=2, degrade=parse_degrade("shadow=0.6"))
    img = cam.render(None).astype(float)[30:]
    inside, outside = _band_columns(cam, Regions.SHADOW_SPAN)
    assert img[:, inside].mean() / img[:, outside].mean() == pytest.approx(0.4, abs=0.02)

    cam = Camera(sc, background=GREY, scale=2, degrade=parse_degrade("haze_band=0.6"))
    base = cam.render(None).astype(float)

    def robot_contrast(x):
        return np.abs(cam.render((x, 40.0)).astype(float) - base).sum()

    lo, hi = Regions.HAZE_SPAN
    assert robot_contrast(0.75 * 100) / robot_contrast(0.3 * 100) == pytest.approx(0.4, abs=0.05)
    assert robot_contrast(0.3 * 100) == pytest.approx(robot_contrast(0.15 * 100), rel=0.02)

    cam = cam_of("texture=cracked_land", background="ocean2")
    ref = Camera(SC, background="ocean2", scale=2).render(None)
    diff = np.abs(cam.render(None).astype(float) - ref).mean(axis=(0, 2))
    x = (np.arange(200) + 0.5) / 2
    assert diff[x < 38].max() < 1.0 and diff[x > 52].mean() > 10.0


def test_glare_and_haze_and_contrast_are_what_they_say():
    cam = Camera(SC, background=GREY, scale=2, degrade=parse_degrade("haze=0.5"))
    img = cam.render(None).astype(float)[:, :80]
    assert img.mean(axis=(0, 1)) == pytest.approx(0.5 * 128 + 0.5 * np.array([200, 206, 214]), abs=1.0)
    cam = Camera(SC, background=GREY, scale=2, degrade=parse_degrade("glare=0.5"))
    img = cam.render(None).astype(float)[:, :80]
    assert img.max() > 128 + 0.2 * 255  # the spot's place is seeded; its peak may be off this part
    assert img.min() >= 127
    bg = np.zeros((60, 100, 3), np.uint8)
    bg[:, 50:] = 200
    cam = Camera(SC, background=bg, scale=1, degrade=parse_degrade("contrast=0.5"))
    img = cam.render(None).astype(float)
    assert img[5:55, 60:].mean() - img[5:55, 5:40].mean() == pytest.approx(100, abs=3)


def test_each_8_row_band_of_the_background_takes_one_precomputed_noise_realisation():
    # what CameraModel.pool_size and the pipeline's docstring now say (they said each 8 x 8 block takes one): every
    # block of a band comes from the same realisation, chosen per band from (seed, frame)
    cam = Camera(paper_scenario(), scale=2, seed=3, degrade=parse_degrade("noise=10"))
    pool = cam.pipeline().pool  # (realisation, band, 8 rows, width, 3)
    img = cam.render(None, 7)
    picks = []
    for b in range(img.shape[0] // 8):
        band = img[8 * b:8 * b + 8]
        per_block = {tuple(m for m in range(len(pool)) if np.array_equal(pool[m, b, :, j:j + 8], band[:, j:j + 8]))
                     for j in range(0, img.shape[1] - 7, 8)}
        assert len(per_block) == 1 and len(next(iter(per_block))) == 1, b
        picks.append(next(iter(per_block))[0])
    assert len(set(picks)) > 1  # the bands do not all take the same one
