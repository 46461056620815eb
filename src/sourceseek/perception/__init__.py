"""Perception: camera frame -> robot position (map px).

Detectors (YOLOv10, RT-DETR) served with onnxruntime, the Environmental Complexity Adapter (ECA)
that picks one per frame, and the hybrid estimator the closed loop uses::

    from sourceseek.perception import load_estimator, PositionEstimate
    est = load_estimator("hybrid")          # or "yolo", "rtdetr", "cascade", "oracle"
    r = est.estimate(frame)                 # PositionEstimate; position_px None = no estimate

Names are imported lazily so that ``import sourceseek.perception`` stays cheap and never needs torch.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "load_estimator": "sourceseek.perception.estimators",
    "PositionEstimate": "sourceseek.perception.estimators",
    "EstimatorError": "sourceseek.perception.estimators",
    "HybridEstimator": "sourceseek.perception.estimators",
    "EcaSchedule": "sourceseek.perception.estimators",
    "DetectorEstimator": "sourceseek.perception.estimators",
    "OracleEstimator": "sourceseek.perception.estimators",
    "CascadeEstimator": "sourceseek.perception.estimators",
    "CASCADE_ESCALATE_BELOW": "sourceseek.perception.estimators",
    "FusedEstimator": "sourceseek.perception.estimators",
    "FUSED_WEIGHTS_RTDETR": "sourceseek.perception.estimators",
    "FUSED_AGREE_PX": "sourceseek.perception.estimators",
    "fusion_weights": "sourceseek.perception.estimators",
    "in_gate_estimate": "sourceseek.perception.estimators",
    "ESTIMATOR_KINDS": "sourceseek.perception.estimators",
    "EcaModel": "sourceseek.perception.eca",
    "EcaError": "sourceseek.perception.eca",
    "load_eca": "sourceseek.perception.eca",
    "OracleRule": "sourceseek.perception.eca_training",
    "train_eca": "sourceseek.perception.eca_training",
    "EcaTrainOptions": "sourceseek.perception.train_options",
    "DetectorTrainOptions": "sourceseek.perception.train_options",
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
