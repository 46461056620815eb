"""sourceseek: perception-in-the-loop source seeking with a hybrid extremum-seeking controller.

The flat API (each name is imported on first use, so ``import sourceseek`` stays light: no
numpy, no onnxruntime, never torch)::

    import sourceseek as ss

    sc = ss.paper_scenario()                       # or ss.load_scenario("scene.toml")
    res = ss.simulate(sc)                          # exact positions; res.summary(), .plot(), .to_pandas()
    loop = ss.run_closed_loop(sc, options=ss.LoopOptions(detector="hybrid"))
    est = ss.load_estimator("hybrid")              # frame (H, W, 3) uint8 -> position in px
    cam = ss.Camera(sc)                            # renders theta = h(p)
    sol = ss.solve(ss.HybridSystem(...), x0, t_span=(0, 1), dt=1e-3)   # the generic HDS solver

Subpackages (imports flow one way, see docs/architecture.md):

- :mod:`sourceseek.config`, :mod:`sourceseek.errors`, :mod:`sourceseek.units`, :mod:`sourceseek.io`:
  the bottom: shared constants and checks, the error base, the px/unit conversion, atomic writers.
- :mod:`sourceseek.hybrid`: a generic hybrid dynamical system (HDS) solver; imports nothing of ours.
- :mod:`sourceseek.control`: obstacle covering, barrier, localisation functions, the hybrid
  controller, the smooth baseline and the measurement models; imports ``hybrid``.
- :mod:`sourceseek.world`: scenario config, backgrounds, renderer, occlusions, datasets.
- :mod:`sourceseek.perception`: detectors, the ECA, hybrid perception, training; never imports ``control``.
- :mod:`sourceseek.closedloop`: wires world, perception and control.
- :mod:`sourceseek.experiments`: the paper's table and figures, sweeps.

Units: scenes are in pixels, the controller in units of 100 px (:mod:`sourceseek.units`).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_API = {
    # scenario and world
    "Scenario": "sourceseek.world.scenario",
    "load_scenario": "sourceseek.world.scenario",
    "paper_scenario": "sourceseek.world.scenario",
    "Camera": "sourceseek.world.render",
    "NoiseSpec": "sourceseek.world.disturbances",
    "OcclusionSpec": "sourceseek.world.disturbances",
    # the controller alone and the closed loop
    "simulate": "sourceseek.closedloop.simulate",
    "SimulationResult": "sourceseek.closedloop.simulate",
    "run_closed_loop": "sourceseek.closedloop.camera",
    "write_outputs": "sourceseek.closedloop.outputs",
    "build_controller": "sourceseek.closedloop.adapter",
    "ControllerConfig": "sourceseek.config",
    "LoopOptions": "sourceseek.closedloop.camera",
    "ClosedLoopResult": "sourceseek.closedloop.camera",
    "HybridSourceSeeker": "sourceseek.control",
    "SmoothSourceSeeker": "sourceseek.control",
    "HybridESParams": "sourceseek.control",
    "ExactMeasurement": "sourceseek.control",
    "NoisyMeasurement": "sourceseek.control",
    "SampledMeasurement": "sourceseek.control",
    "CallbackMeasurement": "sourceseek.control",
    # perception
    "load_estimator": "sourceseek.perception",
    "load_detector": "sourceseek.perception.detectors",
    "load_eca": "sourceseek.perception",
    # the generic HDS solver
    "HybridSystem": "sourceseek.hybrid",
    "Event": "sourceseek.hybrid",
    "solve": "sourceseek.hybrid",
    "solve_batch": "sourceseek.hybrid",
    "HybridSolution": "sourceseek.hybrid",
    "Termination": "sourceseek.hybrid",
    # experiments
    "reproduce": "sourceseek.experiments.reproduce",
    "ReproduceConfig": "sourceseek.experiments.reproduce",
    # errors
    "SourceseekError": "sourceseek.errors",
    "ConfigError": "sourceseek.errors",
    "ModelFileError": "sourceseek.errors",
}

_SUBMODULES = ("config", "errors", "units", "io", "hybrid", "control", "world", "perception", "closedloop",
               "experiments", "cli")

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"sourceseek.{name}")
    mod = _API.get(name)
    if mod is None:
        raise AttributeError(f"module 'sourceseek' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_API) | set(_SUBMODULES))
