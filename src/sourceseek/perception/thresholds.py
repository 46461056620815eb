"""The stored score thresholds of the detectors (runtime: read by ``load_detector``).

Calibrated offline by :mod:`sourceseek.perception.calibration` (``sourceseek calibrate``) and kept
in ``score_thresholds.json`` next to the model files, keyed by file name with the file's SHA-256 and
size: a retrained (changed) file has no stored threshold and uses :data:`UNCALIBRATED_THRESHOLD`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

__all__ = ["UNCALIBRATED_THRESHOLD", "THRESHOLDS_FILE", "model_sha256", "stored_threshold", "read_thresholds"]

UNCALIBRATED_THRESHOLD = 0.25
"""The score threshold of a model file without a calibration (ultralytics' usual default)."""
THRESHOLDS_FILE = "score_thresholds.json"


def model_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stored_threshold(model_path: str | Path) -> float | None:
    """The calibrated threshold stored for this exact model file (same SHA-256), or None."""
    path = Path(model_path)
    table = read_thresholds(path.parent / THRESHOLDS_FILE)
    entry = table.get(path.name)
    if not entry:
        return None
    try:
        st = path.stat()
        if entry.get("size") != st.st_size or entry.get("sha256") != model_sha256(path):
            return None
    except OSError:
        return None
    return float(entry["threshold"])


def read_thresholds(p: Path) -> dict:
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
