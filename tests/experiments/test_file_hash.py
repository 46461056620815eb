"""One file hash: perception.thresholds.model_sha256; the sweeps' cached content_sha256 and the evaluation cache's
model_file_id use it. The values (and so every cache key and stored calibration built on them) are pinned."""

from __future__ import annotations

import json
from pathlib import Path

import sourceseek.perception.thresholds as thresholds
from sourceseek.experiments import sweep_spec
from sourceseek.experiments.sweep_spec import content_sha256, models_fingerprint
from sourceseek.perception.evaluate import model_file_id
from sourceseek.perception.thresholds import THRESHOLDS_FILE, model_sha256

CONTENT = bytes(range(256)) * 5000  # 1,280,000 bytes: more than one of model_sha256's 1 MiB blocks
SHA = "7d471e4af16db5a30ce10aebbc29f5178b2edbad6c7dc2e8ff8ee6e4848a726f"


def test_the_file_hashes_keep_their_values(tmp_path):
    f = tmp_path / "m.onnx"
    f.write_bytes(CONTENT)
    assert model_sha256(f) == content_sha256(f) == SHA
    assert model_file_id(f) == "m.onnx:1280000:7d471e4af16db5a3"
    (tmp_path / "yolo.onnx").write_bytes(CONTENT)
    (tmp_path / "rtdetr.onnx").write_bytes(CONTENT * 2)
    assert models_fingerprint("yolo", str(tmp_path)) == "541309a55f2b10e0"
    assert models_fingerprint("cascade", str(tmp_path)) == "bfca2fbce6dcc3b4"
    # the shipped detectors: the hash their stored calibration holds
    models = Path(thresholds.__file__).resolve().parent / "models"
    stored = json.loads((models / THRESHOLDS_FILE).read_text(encoding="utf-8"))
    for name in ("yolo.onnx", "rtdetr.onnx"):
        assert content_sha256(models / name) == model_sha256(models / name) == stored[name]["sha256"]


def test_content_sha256_hashes_with_model_sha256_once_per_version(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(thresholds, "model_sha256", lambda p: calls.append(Path(p)) or "x" * 64)
    monkeypatch.setattr(sweep_spec, "_FINGERPRINTS", {})
    f = tmp_path / "a.onnx"
    f.write_bytes(b"one")
    assert content_sha256(f) == content_sha256(f) == "x" * 64
    assert calls == [f]  # the one home hashed it, once: the size + mtime cache answers the second call


def test_the_int8_cache_file_keeps_its_name(tmp_path, monkeypatch):
    """The fast sweep's int8 twin is cached as <16 hex of the fp32 file's SHA-256>-int8.onnx, hashed by the one home."""
    from types import SimpleNamespace

    from sourceseek.experiments.sweep_fast import int8_model

    f = tmp_path / "yolo.onnx"
    f.write_bytes(CONTENT)
    cached = tmp_path / "cache" / f"{SHA[:16]}-int8.onnx"
    cached.parent.mkdir()
    cached.write_bytes(b"int8")
    calls = []
    real = thresholds.model_sha256
    monkeypatch.setattr(thresholds, "model_sha256", lambda p: calls.append(Path(p)) or real(p))
    monkeypatch.setattr(sweep_spec, "_FINGERPRINTS", {})
    assert int8_model(SimpleNamespace(model_path=str(f)), cache_dir=tmp_path / "cache") == cached
    assert calls == [f]
