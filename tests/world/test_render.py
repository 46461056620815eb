"""Renderer: determinism, sub-pixel placement, static layer, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.world import Camera, ScenarioError, free_map_positions, list_backgrounds, paper_scenario
from sourceseek.world.scenario import RobotSpec

SC = paper_scenario()


def _uniform(value: int) -> np.ndarray:
    return np.full((60, 100, 3), value, np.uint8)


def _centroid(cam: Camera, p) -> tuple[float, float]:
    """Intensity-weighted centroid (map px) of |render with robot - render without|."""
    d = np.abs(cam.render(p).astype(float) - cam.render(None).astype(float)).sum(axis=2)
    ii, jj = np.indices(d.shape)
    return (((jj + 0.5) / cam.scale * d).sum() / d.sum(), ((ii + 0.5) / cam.scale * d).sum() / d.sum())


def _test_positions(n: int, seed: int) -> np.ndarray:
    """Random free positions whose sprite does not overlap the source region (it is drawn
    on top of a uniform background only there)."""
    rng = np.random.default_rng(seed)
    p = free_map_positions(SC, 4 * n, rng)
    far = (np.hypot(p[:, 0] - 90, p[:, 1] - 30) > 7 + 4) & (np.hypot(p[:, 0] - 50, p[:, 1] - 30) > 5 + 4)
    return p[far][:n]


def test_shipped_backgrounds_present():
    names = list_backgrounds()
    for required in ("grassland", "cracked_land", "ocean1", "ocean2"):
        assert required in names
    assert len(names) >= 6


def test_image_shape_and_dtype():
    for scale in (1, 2, 3):
        cam = Camera(SC, background="grassland", scale=scale)
        img = cam.render((25.0, 5.0))
        assert img.shape == cam.image_shape == (60 * scale, 100 * scale, 3)
        assert img.dtype == np.uint8


def test_render_is_deterministic_and_pure():
    a = Camera(SC, background="ocean2", scale=2, seed=5)
    b = Camera(SC, background="ocean2", scale=2, seed=5)
    p = (33.3, 44.4)
    first = a.render(p, 7)
    a.render((70.0, 10.0), 3)  # rendering something else in between must not matter
    assert np.array_equal(first, a.render(p, 7))
    assert first.tobytes() == b.render(p, 7).tobytes()


@pytest.mark.parametrize("scale,bg", [(1, 0), (2, 0), (2, 255), (4, 0), (4, 255)])
def test_subpixel_centroid(scale, bg):
    """The intensity-weighted centroid of (with robot - without) is p within 0.05 px.

    Uniform black/white backgrounds: the sprite (black outline, white hull, red deck) is
    then everywhere on one side of the background, so |difference| is a smooth function of
    the coverage; on mid-grey the outline/hull transition passes through the background
    value and the metric itself aliases (see README)."""
    cam = Camera(SC, background=_uniform(bg), scale=scale)
    pts = _test_positions(60, seed=scale * 7 + bg)
    errs = [np.hypot(*(np.subtract(_centroid(cam, p), p))) for p in pts]
    assert max(errs) < 0.05, (max(errs), np.mean(errs))


def test_subpixel_move_changes_image_continuously():
    cam = Camera(SC, background="grassland", scale=2)
    rng = np.random.default_rng(3)
    for p in free_map_positions(SC, 20, rng):
        base = cam.render(p).astype(int)
        for d in ((0.1, 0.0), (0.0, 0.1)):
            moved = cam.render(p + np.array(d)).astype(int)
            diff = np.abs(moved - base)
            assert diff.max() > 0, p
            # continuity: a 0.1 px move changes no pixel by more than ~0.1 * scale of full contrast
            assert diff.max() <= 0.1 * 2 * 255 + 2


def test_robot_drawn_only_near_p():
    cam = Camera(SC, background="cracked_land", scale=2)
    p = (20.25, 40.75)
    diff = np.abs(cam.render(p).astype(int) - cam.render(None).astype(int)).sum(axis=2)
    ii, jj = np.nonzero(diff)
    xs, ys = (jj + 0.5) / 2, (ii + 0.5) / 2
    w, h = cam.label_box_wh_px
    assert np.all(np.abs(xs - p[0]) <= w / 2 + 0.5) and np.all(np.abs(ys - p[1]) <= h / 2 + 0.5)
    assert len(ii) > 10


def test_static_layer_draws_obstacle_and_source():
    cam = Camera(SC, background=_uniform(200), scale=2)
    img = cam.render(None).astype(int)
    # obstacle centre (50, 30) is dark; source centre (90, 30) is reddish; far corner is the background
    oc = img[60, 100]
    sc = img[60, 180]
    assert oc.max() < 60
    assert sc[0] > sc[1] + 40 and sc[0] > sc[2] + 40
    assert np.array_equal(img[2, 2], [200, 200, 200])


def test_user_background_file_and_array(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(0)
    arr = rng.integers(0, 256, (300, 700, 3), dtype=np.uint8)  # wider than 5:3: centre-cropped
    path = tmp_path / "bg.png"
    Image.fromarray(arr).save(path)
    cam_file = Camera(SC, background=str(path), scale=2)
    cam_arr = Camera(SC, background=arr, scale=2)
    assert cam_file.image_shape == (120, 200, 3)
    assert np.array_equal(cam_file.background_rgb, cam_arr.background_rgb)
    # an image of exactly the render size is used unchanged
    exact = rng.integers(0, 256, (120, 200, 3), dtype=np.uint8)
    assert np.array_equal(Camera(SC, background=exact, scale=2).background_rgb, exact)
    # scenario [world] background may name a file
    sc2 = SC.replace(world=type(SC.world)(background=str(path)))
    assert np.array_equal(Camera(sc2, scale=2).background_rgb, cam_file.background_rgb)


def test_bad_inputs(tmp_path):
    with pytest.raises(ScenarioError, match="unknown background name"):
        Camera(SC, background="no_such_background")
    with pytest.raises(ScenarioError, match="no such image file"):
        Camera(SC, background=str(tmp_path / "missing.png"))
    bad = tmp_path / "not_an_image.png"
    bad.write_text("this is text, not a PNG")
    with pytest.raises(ScenarioError, match="cannot read"):
        Camera(SC, background=str(bad))
    cam = Camera(SC, background="grassland", scale=1)
    for p in ((-0.1, 5.0), (100.1, 5.0), (5.0, 60.5), (float("nan"), 3.0)):
        with pytest.raises(ScenarioError, match="p_px"):
            cam.render(p)
    with pytest.raises(ScenarioError, match="scale"):
        Camera(SC, scale=0)
    with pytest.raises(ScenarioError, match="robot.size_px"):
        RobotSpec(size_px=-2.0)


@pytest.mark.parametrize("scale,tol", [(1, 0.05), (2, 0.015), (3, 0.01)])
def test_coverage_centroid_is_p_on_any_background(scale, tol):
    """The sprite's drawn footprint (coverage map) is centred on p, whatever the background
    (measured max error over 200 positions: 0.045 px at scale 1, 0.010 at 2, 0.003 at 3)."""
    cam = Camera(SC, background="gravel", scale=scale)
    rng = np.random.default_rng(scale)
    for p in free_map_positions(SC, 40, rng):
        cov = cam.robot_coverage(p)
        ii, jj = np.indices(cov.shape)
        c = np.array([((jj + 0.5) * cov).sum(), ((ii + 0.5) * cov).sum()]) / cov.sum() / scale
        assert np.hypot(*(c - p)) < tol


def test_other_map_sizes():
    from sourceseek.world.dataset import export_dataset, read_label, read_manifest
    from sourceseek.world.scenario import DiscSpec, MapSpec

    sc = SC.replace(map=MapSpec(width=160, height=90), source=DiscSpec((140.0, 45.0), 7.0, "source"))
    cam = Camera(sc, background="ocean1", scale=2)
    assert cam.render((150.0, 80.0)).shape == (180, 320, 3)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        export_dataset(d, n=8, scenario=sc, backgrounds=["meadow"], progress=False, seed=1)
        for r in read_manifest(d):
            _, x, y, _, _ = read_label(f"{d}/{r['label_file']}", map_width=160, map_height=90)
            assert abs(x - r["x_px"]) < 1e-6 and abs(y - r["y_px"]) < 1e-6
            assert (r["image_width"], r["image_height"]) == (320, 180)


def test_non_image_file_is_a_clear_error_even_after_ultralytics_patched_pil(tmp_path):
    # ultralytics (imported by training code in the same process) patches PIL.Image.open to retry
    # unidentified files with an optional HEIF plugin; the error must still be ours, naming the field.
    pytest.importorskip("ultralytics")
    import ultralytics.utils.patches  # noqa: F401  (applies the patch)

    from sourceseek.world.background import load_background
    from sourceseek.world.scenario import ScenarioError

    bad = tmp_path / "not_an_image.png"
    bad.write_text("hello")
    with pytest.raises(ScenarioError, match="world.background"):
        load_background(str(bad), 200, 120)
