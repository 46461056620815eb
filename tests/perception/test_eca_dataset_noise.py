"""ECA training from a ``sourceseek dataset`` export: which frames count as degraded ("dataset_noise")."""

import csv

import pytest

from sourceseek.perception.eca import EcaError
from sourceseek.perception.eca_training import _load_dataset_dir
from sourceseek.world.camera_model import parse_degrade
from sourceseek.world.dataset import export_dataset
from sourceseek.world.disturbances import NoiseSpec

ALL = ("train", "val", "test")


def _export(path, **kw):
    export_dataset(path, n=6, backgrounds=["grassland"], scale=1, seed=3, progress=False, trajectory_fraction=0.0,
                   **kw)
    return path


def _rewrite_manifest(d, edit):
    m = d / "manifest.csv"
    with m.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    rows = [edit(dict(r)) for r in rows]
    with m.open("w", encoding="utf-8", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)


def test_camera_model_dataset_frames_are_degraded(tmp_path):
    """A --degrade export's noise columns are NaN (not computed); its frames are degraded by their camera model."""
    d = _export(tmp_path / "mild", noise=None, degrade=parse_degrade("mild"))
    fr = _load_dataset_dir(d, None, splits=ALL)
    assert len(fr.frames) == 6
    assert fr.noisy.all() and set(fr.degradation) == {"dataset_noise"} and (fr.level == 1.0).all()
    # an older manifest without the camera_model column: the NaN noise columns still say degraded, not 0
    _rewrite_manifest(d, lambda r: {k: v for k, v in r.items() if k != "camera_model"})
    assert _load_dataset_dir(d, None, splits=ALL).noisy.all()


def test_clean_occluded_and_legacy_noise_datasets(tmp_path):
    clean = _load_dataset_dir(_export(tmp_path / "clean", noise=None), None, splits=ALL)
    assert not clean.noisy.any() and (clean.level == 0).all()
    occl = _load_dataset_dir(_export(tmp_path / "occl", noise=None, degrade=parse_degrade("occlusion=3")), None,
                             splits=ALL)
    assert not occl.noisy.any() and occl.occluded.any()  # bubbles alone: occluded, not degraded
    legacy = _load_dataset_dir(_export(tmp_path / "legacy", noise=NoiseSpec(gaussian_std=4.0)), None, splits=ALL)
    assert legacy.noisy.all()


def test_bad_camera_model_text_is_an_eca_error(tmp_path):
    d = _export(tmp_path / "bad", noise=None)
    _rewrite_manifest(d, lambda r: {**r, "camera_model": "sparkle=3"})
    with pytest.raises(EcaError, match="camera_model 'sparkle=3'"):
        _load_dataset_dir(d, None, splits=ALL)
