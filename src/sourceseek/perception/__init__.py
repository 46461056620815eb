"""Perception: camera frame -> robot position (map px).

Detectors (YOLOv10, RT-DETR) served with onnxruntime, the Environmental Complexity Adapter (ECA)
that picks one per frame, and the hybrid estimator the closed loop uses::

    from sourceseek.perception import load_estimator, PositionEstimate
    est = load_estimator("hybrid")          # or "yolo", "rtdetr", "oracle"
    r = est.estimate(frame)                 # PositionEstimate; position_px None = no estimate

Names are imported lazily so that ``import sourceseek.perception`` stays cheap and never needs torch.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "load_estimator": "sourceseek.perception.hybrid",
    "PositionEstimate": "sourceseek.perception.hybrid",
    "EstimatorError": "sourceseek.perception.hybrid",
    "HybridEstimator": "sourceseek.perception.hybrid",
    "DetectorEstimator": "sourceseek.perception.hybrid",
    "OracleEstimator": "sourceseek.perception.hybrid",
    "ESTIMATOR_KINDS": "sourceseek.perception.hybrid",
    "EcaModel": "sourceseek.perception.eca",
    "EcaError": "sourceseek.perception.eca",
    "OracleRule": "sourceseek.perception.eca",
    "load_eca": "sourceseek.perception.eca",
    "train_eca": "sourceseek.perception.eca",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'sourceseek.perception' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
