"""The stored score thresholds of the detectors (runtime: read by ``load_detector``).

Calibrated offline by :mod:`sourceseek.perception.calibration` (``sourceseek calibrate``) and kept
in ``score_thresholds.json`` next to the model files, keyed by file name with the file's SHA-256 and
size: a retrained (changed) file has no stored threshold and uses :data:`UNCALIBRATED_THRESHOLD`, with a
:class:`StaleThresholdWarning` where the file holds an entry for that name (a calibration of another version of it).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

from sourceseek.errors import ModelFileError

__all__ = ["UNCALIBRATED_THRESHOLD", "THRESHOLDS_FILE", "model_sha256", "stored_threshold", "read_thresholds",
           "StaleThresholdWarning"]


class StaleThresholdWarning(UserWarning):
    """``score_thresholds.json`` calibrates another version of a model file (retrained or replaced since): the file
    runs at :data:`UNCALIBRATED_THRESHOLD`, whose false-positive rate is several times the calibrated one's."""

UNCALIBRATED_THRESHOLD = 0.25
"""The score threshold of a model file without a calibration (ultralytics' usual default)."""
THRESHOLDS_FILE = "score_thresholds.json"


def model_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def is_score(value, *, low_open: bool = False) -> bool:
    """Whether ``value`` is a real number (not a bool or text) in [0, 1] (``low_open``: in (0, 1])."""
    if isinstance(value, (bool, str, bytes)):
        return False
    try:
        v = float(value)
    except (TypeError, ValueError):
        return False
    return (0.0 < v if low_open else 0.0 <= v) and v <= 1.0


def stored_threshold(model_path: str | Path) -> float | None:
    """The calibrated threshold stored for this exact model file (same SHA-256), or None."""
    path = Path(model_path)
    table = read_thresholds(path.parent / THRESHOLDS_FILE)
    entry = table.get(path.name)
    if not entry:
        return None
    threshold = entry.get("threshold") if isinstance(entry, dict) else None
    if not is_score(threshold):
        raise ModelFileError(path.parent / THRESHOLDS_FILE, f"the entry of {path.name} holds no score threshold in "
                             f"[0, 1] (got {entry!r:.80})", _RECALIBRATE.format(folder=path.parent))
    try:
        st = path.stat()
        stale = entry.get("size") != st.st_size or entry.get("sha256") != model_sha256(path)
    except OSError:
        return None
    if stale:
        calibrate = "sourceseek calibrate" + ("" if path.parent == Path(__file__).resolve().parent / "models"
                                              else f" --models-dir {path.parent}")
        warnings.warn(f"{path}: {THRESHOLDS_FILE} holds the score threshold of another version of {path.name} "
                      f"(calibrated {entry.get('calibrated', '?')}; the file was retrained or replaced since), so it "
                      f"runs at the uncalibrated {UNCALIBRATED_THRESHOLD:g} and gives more false positives. Fix: "
                      f"`{calibrate}` calibrates this file (or pass conf_threshold)", StaleThresholdWarning,
                      stacklevel=3)
        return None
    return float(entry["threshold"])


_RECALIBRATE = ("fix the file, or remove it and run `sourceseek calibrate --models-dir {folder}` (the models then "
                "run at the uncalibrated 0.25 until calibrated)")


def read_thresholds(p: Path) -> dict:
    """The table of a ``score_thresholds.json`` (empty where there is none). A file that is not a JSON object
    (damaged, cut short, a merge conflict's markers) raises :class:`~sourceseek.errors.ModelFileError` naming it:
    read as empty, every model in the folder would run uncalibrated without a word, and the next calibration
    would drop the other models' entries."""
    p = Path(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(p, f"cannot be read ({type(exc).__name__}: {exc})",
                             _RECALIBRATE.format(folder=p.parent)) from None
    try:
        table = json.loads(text)
    except ValueError as exc:
        raise ModelFileError(p, f"is not valid JSON ({exc})", _RECALIBRATE.format(folder=p.parent)) from None
    if not isinstance(table, dict):
        raise ModelFileError(p, f"holds a JSON {type(table).__name__}, not an object keyed by model file",
                             _RECALIBRATE.format(folder=p.parent))
    return table
