"""Dataset export: YOLO labels, manifest read-back, determinism, resume, bad input."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sourceseek.world import Camera, OcclusionSpec, ScenarioError, paper_scenario
from sourceseek.world.dataset import export_dataset, read_label, read_manifest
from sourceseek.world.sampling import is_free

SC = paper_scenario()


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "data.yaml"}


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "a"
    summary = export_dataset(out, n=60, backgrounds=["grassland", "ocean1", "cracked_land"], scale=2,
                             seed=11, progress=False)
    return out, summary


def test_layout_and_yaml(small_dataset):
    out, summary = small_dataset
    assert summary.n_images == 60 and summary.n_written == 60
    assert summary.per_split == {"train": 48, "val": 6, "test": 6}
    for split in ("train", "val", "test"):
        imgs = sorted((out / "images" / split).glob("*.png"))
        labs = sorted((out / "labels" / split).glob("*.txt"))
        assert [p.stem for p in imgs] == [p.stem for p in labs]
        assert len(imgs) == summary.per_split[split]
    yaml = (out / "data.yaml").read_text()
    assert f'path: "{out.resolve()}"' in yaml and "train: images/train" in yaml and "0: robot" in yaml


def test_labels_inside_image_and_centred_on_p(small_dataset):
    out, _ = small_dataset
    rows = read_manifest(out)
    assert len(rows) == 60
    for r in rows:
        c, x, y, w, h = read_label(out / r["label_file"], map_width=100, map_height=60)
        assert c == 0
        assert abs(x - r["x_px"]) < 1e-6 and abs(y - r["y_px"]) < 1e-6
        assert x - w / 2 >= 0 and x + w / 2 <= 100 and y - h / 2 >= 0 and y + h / 2 <= 60
        assert (w, h) == pytest.approx((r["box_w_px"], r["box_h_px"]), abs=1e-9)
        with Image.open(out / r["file"]) as im:
            assert im.size == (r["image_width"], r["image_height"]) == (200, 120)


def test_manifest_reproduces_images(small_dataset):
    """Re-rendering from the manifest's position/background/noise gives the stored image."""
    out, _ = small_dataset
    from sourceseek.world.disturbances import NoiseSpec, apply_noise

    rows = read_manifest(out)
    for r in rows[:12]:
        cam = Camera(SC, background=r["background"], scale=r["scale"])
        img = cam.render((r["x_px"], r["y_px"]), r["frame_index"])
        nz = NoiseSpec(gaussian_std=r["noise_gaussian_std"], salt_pepper=r["noise_salt_pepper"],
                       blur_sigma_px=r["noise_blur_sigma_px"], brightness=r["noise_brightness"],
                       contrast=r["noise_contrast"])
        rng = np.random.default_rng([11, 0x9015E, r["index"]])
        f = apply_noise(img.astype(np.float32), nz, rng, cam.scale)
        expect = (np.clip(f, 0, 255) + 0.5).astype(np.uint8)
        stored = np.asarray(Image.open(out / r["file"]))
        assert np.array_equal(stored, expect)
    assert np.all(is_free(SC, np.array([[r["x_px"], r["y_px"]] for r in rows])))
    kinds = {r["position_kind"] for r in rows}
    assert kinds == {"free", "trajectory"}


def test_deterministic_and_resumable(small_dataset, tmp_path):
    out, _ = small_dataset
    other = tmp_path / "b"
    export_dataset(other, n=60, backgrounds=["grassland", "ocean1", "cracked_land"], scale=2, seed=11,
                   progress=False)
    assert _digest(out) == _digest(other)
    # interrupt: delete some files and corrupt one; the resumed export repairs exactly those
    victims = sorted((other / "images" / "train").glob("*.png"))[:3]
    victims[0].unlink()
    victims[1].write_bytes(b"broken")
    (other / "manifest.csv").unlink()
    s = export_dataset(other, n=60, backgrounds=["grassland", "ocean1", "cracked_land"], scale=2, seed=11,
                       progress=False)
    assert s.n_written == 2 and s.n_skipped == 58
    assert _digest(out) == _digest(other)
    # a different seed gives a different dataset, and refuses to mix into an existing one
    with pytest.raises(ScenarioError, match="other settings"):
        export_dataset(other, n=60, backgrounds=["grassland", "ocean1", "cracked_land"], seed=12, progress=False)


def test_occluded_dataset_records_occlusion(tmp_path):
    occ = OcclusionSpec(count=6, radius_px=10.0, opacity=0.7, duty=1.0)
    export_dataset(tmp_path / "o", n=20, backgrounds=["ocean2"], occlusion=occ, noise=None, seed=2, progress=False)
    rows = read_manifest(tmp_path / "o")
    assert all(r["occlusion"] == "on" and r["occlusion_opacity"] == 0.7 for r in rows)
    assert any(r["occluded_fraction"] > 0 for r in rows)
    assert all(0.0 <= r["occluded_fraction"] <= 0.7 + 1e-9 for r in rows)


def test_bad_inputs(tmp_path):
    with pytest.raises(ScenarioError, match="positive integer"):
        export_dataset(tmp_path / "z", n=0, progress=False)
    with pytest.raises(ScenarioError, match="unknown background"):
        export_dataset(tmp_path / "z", n=5, backgrounds=["nope"], progress=False)
    with pytest.raises(ScenarioError, match="splits"):
        export_dataset(tmp_path / "z", n=5, splits=(0.5, 0.1, 0.1), progress=False)
    # frame indices are drawn from [0, frame_index_range): 0, a negative or a fractional range gave frame 0 on every
    # image without a word (no variety of bubbles and noise), NaN a ValueError traceback
    for bad in (0, -5, 2.5, float("nan")):
        with pytest.raises(ScenarioError, match=r"\[0, frame_index_range\)") as e:
            export_dataset(tmp_path / "z", n=5, frame_index_range=bad, progress=False)
        assert e.value.field == "frame_index_range"
    assert not (tmp_path / "z").exists()


def test_degrade_mix_per_image_models_reproduce_and_resume(tmp_path):
    """A camera-model mixture: each image's model is in the manifest, the image is exactly that model's
    render (so the mixture is what it says), a rerun gives the same bytes, and resume repairs a gap."""
    from sourceseek.world.camera_levels import parse_degrade_mix
    from sourceseek.world.camera_model import parse_degrade

    mix = parse_degrade_mix("random")
    kw = dict(n=24, backgrounds=["grassland", "ocean2"], noise=None, seed=5, progress=False, degrade=mix)
    a = export_dataset(tmp_path / "a", **kw)
    rows = read_manifest(tmp_path / "a")
    models = [r["camera_model"] for r in rows]
    assert models == mix.plan(24, 5)
    assert "clean" in models and len(set(models)) >= 5  # a mixture, not one model
    for r in rows[:6]:
        model = parse_degrade(r["camera_model"])
        cam = Camera(SC, background=r["background"], scale=2, seed=5, degrade=None if model.is_identity else model)
        want = cam.render((r["x_px"], r["y_px"]), r["frame_index"])
        got = np.asarray(Image.open(tmp_path / "a" / r["file"]).convert("RGB"))
        assert np.array_equal(got, want), r["camera_model"]
    export_dataset(tmp_path / "b", **kw)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    (tmp_path / "b" / rows[3]["file"]).unlink()
    s = export_dataset(tmp_path / "b", **kw)
    assert s.n_written == 1 and s.n_skipped == 23 and a.n_written == 24
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    # choices: only the named models occur
    export_dataset(tmp_path / "c", **{**kw, "degrade": parse_degrade_mix("clean|harsh")})
    assert {r["camera_model"] for r in read_manifest(tmp_path / "c")} == {"clean", "harsh"}


@pytest.mark.parametrize("text, match", [("", "empty"), ("random:3", "outside"), ("random:x", "numbers"),
                                         ("random:1:2", "clean share"), ("clean||mild", "empty choice"),
                                         ("clean|mld", "did you mean 'mild'")])
def test_degrade_mix_bad_text_names_the_field(text, match):
    from sourceseek.world.camera_levels import parse_degrade_mix

    with pytest.raises(ScenarioError, match=match) as info:
        parse_degrade_mix(text)
    assert info.value.field == "degrade_mix"


def test_degrade_mix_refuses_noise(tmp_path):
    from sourceseek.world.camera_levels import parse_degrade_mix

    with pytest.raises(ScenarioError, match="both set"):
        export_dataset(tmp_path / "z", n=5, degrade=parse_degrade_mix("random"), progress=False)
    assert not (tmp_path / "z").exists()


def test_negatives_are_robot_free_and_leave_the_positives_unchanged(tmp_path):
    """Hard negatives: empty label files, no robot in the image (it equals the robot-free render), NaN
    positions in the manifest; the first n images are byte-identical to an export without them."""
    from sourceseek.world.camera_levels import parse_degrade_mix
    from sourceseek.world.camera_model import parse_degrade

    kw = dict(n=12, backgrounds=["grassland", "ocean2"], noise=None, seed=3, progress=False,
              degrade=parse_degrade_mix("random"))
    export_dataset(tmp_path / "a", **kw)
    s = export_dataset(tmp_path / "b", negatives=6, **kw)
    assert s.n_images == 18
    rows = read_manifest(tmp_path / "b")
    pos = read_manifest(tmp_path / "a")
    for r0, r1 in zip(pos, rows[:12]):
        assert (tmp_path / "a" / r0["file"]).read_bytes() == (tmp_path / "b" / r1["file"]).read_bytes()
    for r in rows[12:]:
        assert r["position_kind"] == "none" and np.isnan(r["x_px"]) and np.isnan(r["y_px"])
        assert (tmp_path / "b" / r["label_file"]).read_text() == ""
        model = parse_degrade(r["camera_model"])
        cam = Camera(SC, background=r["background"], scale=2, seed=3, degrade=None if model.is_identity else model)
        got = np.asarray(Image.open(tmp_path / "b" / r["file"]).convert("RGB"))
        assert np.array_equal(got, cam.render(None, r["frame_index"]))
    with pytest.raises(ScenarioError, match="robot-free"):
        export_dataset(tmp_path / "c", negatives=-1, **kw)


def test_complexity_columns_are_not_computed_under_a_degrading_camera_model(tmp_path):
    """The noise settings and complexity_score describe the legacy NoiseSpec only: under a camera model that
    degrades the image (blur, noise, JPEG, ...) they are NaN (not computed), not the 0 of no legacy noise; clean
    images of the mixture and an occlusion-only camera model keep them."""
    from sourceseek.world import frame_complexity
    from sourceseek.world.camera_levels import parse_degrade_mix
    from sourceseek.world.camera_model import parse_degrade

    export_dataset(tmp_path / "a", n=12, backgrounds=["grassland"], noise=None, seed=2, progress=False,
                   degrade=parse_degrade_mix("clean|harsh|occlusion=3"))
    rows = read_manifest(tmp_path / "a")
    cols = ("noise_gaussian_std", "noise_salt_pepper", "noise_blur_sigma_px", "noise_brightness", "noise_contrast",
            "complexity_score")
    assert {r["camera_model"] for r in rows} == {"clean", "harsh", "occlusion=3"}
    for r in rows:
        if r["camera_model"] == "harsh":
            assert all(np.isnan(r[c]) for c in cols), r
        else:
            assert r["noise_gaussian_std"] == 0.0 and r["noise_contrast"] == 1.0 and 0.0 <= r["complexity_score"] < 1
        assert np.isfinite(r["occluded_fraction"]) and np.isfinite(r["texture_energy_local"])
    cx = frame_complexity(Camera(SC, background="grassland", scale=2, degrade=parse_degrade("defocus=1")), (20.0, 10))
    assert np.isnan(cx.score) and np.isnan(cx.blur_sigma_px) and np.isfinite(cx.robot_contrast)
