"""The process caches of loaded estimators (the fast sweep's, the camera-rate study's workers') and the camera-rate
study's rungs.jsonl are keyed on the content of the model files, not their path: a model retrained in the same
Python session (same folder, same file name) is loaded again, and its modes' cached rungs are computed again."""

from __future__ import annotations

import json
import os

import pytest

import sourceseek.perception as perception
from sourceseek.experiments import camera_rate, sweep_fast
from sourceseek.experiments.camera_rate import RateMode, camera_rate_study


class _Blind:
    """A stand-in estimator (finds nothing), with the shipped models' frame size."""

    render_scale = 2
    input_shape = (120, 200)
    kind = "yolo"

    def estimate(self, image):
        from sourceseek.perception.estimators import PositionEstimate

        return PositionEstimate(None, "yolo", 0.0, 0, False, {"total": 0.0})


@pytest.fixture
def models(tmp_path, monkeypatch):
    """A models folder of stand-in files and a load_estimator that counts its loads (no onnxruntime)."""
    folder = tmp_path / "models"
    folder.mkdir()
    for name in ("yolo.onnx", "rtdetr.onnx", "eca.onnx"):
        (folder / name).write_bytes(b"version 1 of " + name.encode())
    loads = []

    def load_estimator(kind, **kw):
        loads.append(kind)
        return _Blind()

    monkeypatch.setattr(perception, "load_estimator", load_estimator)
    monkeypatch.setattr(sweep_fast, "_CACHE", {})
    monkeypatch.setattr(camera_rate, "_EST_CACHE", {})
    return folder, loads


def _retrain(path):
    """The file replaced by another version (other bytes, a later modification time)."""
    path.write_bytes(path.read_bytes() + b", retrained")
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


@pytest.mark.parametrize("name", ["yolo.onnx", "score_thresholds.json"])
def test_fast_sweep_estimator_is_loaded_again_after_a_retrain(models, name):
    folder, loads = models
    a = sweep_fast._estimator("yolo", str(folder), 1, (100.0, 60.0))
    assert sweep_fast._estimator("yolo", str(folder), 1, (100.0, 60.0)) is a and loads == ["yolo"]
    if name == "score_thresholds.json":  # calibrated again: the detector reads its threshold from this file
        (folder / name).write_text("{}")
    else:
        _retrain(folder / name)
    assert sweep_fast._estimator("yolo", str(folder), 1, (100.0, 60.0)) is not a
    assert loads == ["yolo", "yolo"]


def test_camera_rate_worker_loads_a_retrained_model_again(models):
    folder, loads = models
    from sourceseek.world.scenario import paper_scenario

    args = dict(scenario_toml=paper_scenario().to_toml(), t_final=0.1, seed=0, models_dir=str(folder), lost_px=10.0)
    mode = RateMode("paper", "yolo", 0.0)
    camera_rate._run_task(mode, 10.0, (25.0, 5.0), **args)
    camera_rate._run_task(mode, 10.0, (25.0, 5.0), **args)
    assert loads == ["yolo"]
    _retrain(folder / "yolo.onnx")
    camera_rate._run_task(mode, 10.0, (25.0, 5.0), **args)
    assert loads == ["yolo", "yolo"]


def test_cached_rungs_of_other_model_files_are_computed_again(models, tmp_path):
    folder, loads = models
    cache = tmp_path / "rungs.jsonl"
    modes = [RateMode("paper", "noisy", 0.0), RateMode("paper", "yolo", 0.0)]
    kw = dict(modes=modes, ladder=(10.0,), starts=((25.0, 5.0),), workers=1, t_final=0.2, models_dir=str(folder),
              full_grid=lambda m: False, cache=cache)
    camera_rate_study(**kw)
    lines = cache.read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["models"] is None and json.loads(lines[1])["models"]
    camera_rate_study(**kw)  # the same files: both rungs from the cache
    assert cache.read_text().splitlines() == lines
    _retrain(folder / "yolo.onnx")
    logs: list[str] = []
    camera_rate_study(**kw, log=logs.append)  # the yolo rung again (appended), the noisy oracle's from the cache
    now = cache.read_text().splitlines()
    assert now[:2] == lines and len(now) == 3 and json.loads(now[2])["mode"]["detector"] == "yolo"
    assert json.loads(now[2])["models"] != json.loads(lines[1])["models"]
    assert any("other model files" in m for m in logs)
    # a cache written before rungs recorded their model files: the model modes' rungs are computed again
    old = [json.dumps({k: v for k, v in json.loads(ln).items() if k != "models"}) for ln in now]
    cache.write_text("\n".join(old) + "\n")
    camera_rate_study(**kw)
    again = cache.read_text().splitlines()
    assert len(again) == 4 and json.loads(again[3])["mode"]["detector"] == "yolo"
