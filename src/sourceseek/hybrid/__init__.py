"""A generic hybrid dynamical system (HDS) solver; imports nothing else of sourceseek.

A system is its data ``(C, F, D, G)`` as functions of ``(x, t, j)``
(:class:`HybridSystem`); :func:`solve` returns a :class:`HybridSolution` (arrays
``t, j, x``, jump times, termination cause with advice, plots, CSV/NPZ export), and
:func:`solve_batch` advances N independent copies at once with numpy.

Example, a bouncing ball::

    from sourceseek.hybrid import HybridSystem, solve
    import numpy as np
    ball = HybridSystem(
        flow_map=lambda x, t, j: np.array([x[1], -9.81]),
        jump_map=lambda x, t, j: np.array([0.0, -0.8 * x[1]]),
        flow_set=lambda x, t, j: x[0] >= 0,
        jump_set=lambda x, t, j: x[0] <= 0 and x[1] <= 0,
        state_names=("height", "velocity"))
    sol = solve(ball, [1.0, 0.0], t_span=(0, 3), dt=1e-3, j_max=20, locate_jumps=True)
    sol.jump_times, sol.termination, sol.plot("t")
"""

from .solution import ChatteringWarning, HybridSolution, Termination
from .solver import BatchSolution, rk4_step, solve, solve_batch
from .system import Event, HybridSystem

__all__ = ["HybridSystem", "Event", "solve", "solve_batch", "rk4_step", "HybridSolution", "BatchSolution",
           "Termination", "ChatteringWarning"]
