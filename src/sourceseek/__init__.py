"""sourceseek: perception-in-the-loop source seeking with a hybrid extremum-seeking controller.

Subpackages (imports flow one way):

- :mod:`sourceseek.hybrid`: a generic hybrid dynamical system (HDS) solver; imports nothing of ours.
- :mod:`sourceseek.control`: obstacle covering, barrier, localisation functions, the hybrid
  controller and the smooth baseline; imports ``hybrid``.
- :mod:`sourceseek.world`: scenario config, backgrounds, renderer, occlusions, datasets.
- :mod:`sourceseek.perception`: detectors, the ECA, hybrid perception, training; never imports ``control``.
- :mod:`sourceseek.closedloop`: wires world, perception and control.
- :mod:`sourceseek.experiments`: the paper's table and figures, sweeps.

Units: scenes are in pixels, the controller in units of 100 px (:mod:`sourceseek.units`).
"""

__version__ = "0.1.0"
