"""The paper's obstacle-avoiding hybrid extremum-seeking controller, as an HDS on
:mod:`sourceseek.hybrid`.

- :class:`Covering`: the L1 diamond, half-planes L1a, L1b, L2a, L2b, sets O_1, O_2 (y down);
- :func:`barrier`: B(s) = (s - rho_B)^2 log(1/s) on (0, rho_B);
- :class:`QuadraticField`, :class:`GaussianPlume`: signal fields (values only);
- :class:`HybridSourceSeeker`, :class:`SmoothSourceSeeker`: ``build(measurement, dt=...)``
  gives the closed loop for :func:`sourceseek.hybrid.solve`, ``build_batch()`` the
  vectorised one for :func:`sourceseek.hybrid.solve_batch`;
- measurements (:mod:`sourceseek.control.measurement`): exact, noisy, sampled, and a per-frame
  callback for camera-in-the-loop perception, each with a :class:`LoopConfig` (the loop's
  safeguards: between-frames mode, gate, odometry, latency; presets "paper" and "robust").

Units: controller units (1 unit = 100 px) and seconds; measurements are in px.
"""

from .barrier import barrier, barrier_scalar
from .controller import (STATE_NAMES, STATE_NAMES_SAMPLED, ControllerConfig, ExtremumSeeker, HybridESParams,
                         HybridSourceSeeker, SeekerHDS, SeekerStats, SmoothSourceSeeker)
from .fields import GaussianPlume, QuadraticField, SignalField
from .geometry import Covering
from .measurement import (ERROR_KINDS, LOOP_PRESETS, BoundedErrorMeasurement, CallbackMeasurement, ExactMeasurement, FrameEstimate, FrameFn, FrameLog, FRAME_STAGES,
                          LoopConfig, LoopConfigError, Measurement, NoisyMeasurement, OdometryOnlyMeasurement,
                          SampledMeasurement)

__all__ = [
    "Covering", "barrier", "barrier_scalar", "SignalField", "QuadraticField", "GaussianPlume",
    "HybridESParams", "ControllerConfig", "ExtremumSeeker", "HybridSourceSeeker", "SmoothSourceSeeker", "SeekerHDS", "SeekerStats",
    "STATE_NAMES", "STATE_NAMES_SAMPLED",
    "Measurement", "ExactMeasurement", "CallbackMeasurement", "SampledMeasurement", "NoisyMeasurement", "OdometryOnlyMeasurement",
    "FrameLog", "FrameFn", "FrameEstimate", "FRAME_STAGES", "LoopConfig", "LoopConfigError", "LOOP_PRESETS",
    "BoundedErrorMeasurement", "ERROR_KINDS",
]
