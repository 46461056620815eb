"""Hybrid dynamical systems H = (C, F, D, G) in the Goebel–Sanfelice–Teel sense.

A hybrid system is given by its *data*, each a function of the state ``x``, the
ordinary time ``t`` and the jump counter ``j``::

    x' = F(x, t, j)    while x in C        (flow map, flow set)
    x+ = G(x, t, j)    when  x in D        (jump map, jump set)

The flow and jump sets are *indicator* functions returning a bool (the same
convention as the HyEQ Toolbox's ``C`` and ``D`` functions). Nothing here knows
about units: the system's author picks them; times are whatever ``t`` means to
the system (seconds in sourceseek).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

__all__ = ["HybridSystem", "Event"]

StateFn = Callable[[Any, float, int], Any]
SetFn = Callable[[Any, float, int], bool]


@dataclass(frozen=True)
class HybridSystem:
    """The data (C, F, D, G) of a hybrid system, plus two optional hooks.

    Parameters
    ----------
    flow_map:
        ``F(x, t, j) -> dx/dt``, same shape as ``x``.
    jump_map:
        ``G(x, t, j) -> x+``.
    flow_set:
        ``C(x, t, j) -> bool``: may the solution flow from ``x``?
    jump_set:
        ``D(x, t, j) -> bool``: may the solution jump from ``x``?
    flow_step:
        Optional one-step integrator ``(x, t, j, h) -> x(t + h)`` that replaces the
        solver's RK4 (use it for a structure-preserving step, e.g. an exact rotation
        that keeps a state on S^1, or a pure-Python fast path on lists of floats).
        When it is given, the solver treats ``x`` as an opaque sequence of floats and
        never calls ``flow_map`` itself.
    pre_flow:
        Optional discrete update ``(x, t, j) -> x`` applied at the start of **every
        flow step**, before C and D are evaluated. It models sampled-data components
        that act on the integration grid (a camera frame refreshing a held
        measurement). It is *not* a jump: ``j`` does not increase and the arc is not
        split. It must be idempotent at a fixed ``t`` (it may be called again at the
        same ``t`` after a jump).
    sets:
        Optional ``(x, t, j) -> (in_C, in_D)`` evaluating both sets in one call, for
        systems where C and D share work (the solver then ignores ``flow_set`` and
        ``jump_set``, which must still describe the same sets). It may return a third
        value ``aux`` (anything computed at ``x``, e.g. a potential the flow needs too);
        the solver then calls ``flow_step(x, t, j, h, aux)`` for a flow from that same
        ``x`` (for batches, ``aux`` is per-row and indexed like ``x``).
    state_names:
        Names of the state components, used by plots and CSV/NPZ export.
    name:
        A label for messages.

    For :func:`sourceseek.hybrid.solve_batch` the same fields hold *vectorised*
    functions: ``x`` is an (N, n) array, ``t`` and ``j`` are (N,) arrays, the sets
    return (N,) bool arrays, and ``jump_map`` / ``flow_step`` are called on the rows
    that jump / flow only.
    """

    flow_map: StateFn | None
    jump_map: StateFn
    flow_set: SetFn
    jump_set: SetFn
    flow_step: Callable[[Any, float, int, float], Any] | None = None
    pre_flow: StateFn | None = None
    sets: Callable[[Any, float, int], tuple] | None = None
    state_names: Sequence[str] | None = None
    name: str = "hybrid system"

    def __post_init__(self):
        if self.flow_map is None and self.flow_step is None:
            raise ValueError("HybridSystem: give flow_map (integrated by RK4) or flow_step (your own integrator)")
        for fname in ("jump_map", "flow_set", "jump_set"):
            if not callable(getattr(self, fname)):
                raise TypeError(f"HybridSystem.{fname} must be callable, got {getattr(self, fname)!r}")
        if self.state_names is not None:
            object.__setattr__(self, "state_names", tuple(str(s) for s in self.state_names))


@dataclass(frozen=True)
class Event:
    """A user event ``fn(x, t, j) -> bool`` checked after every flow step and jump.

    ``terminal=True`` stops the solution the first time ``fn`` is true (termination
    cause :attr:`Termination.EVENT`, with :attr:`HybridSolution.event` set to
    ``name``); non-terminal events only record the first time they fired, in
    :attr:`HybridSolution.event_times`. Events are checked on the recorded grid (no
    root finding): the time reported is the first grid point where ``fn`` holds.
    """

    name: str
    fn: SetFn
    terminal: bool = True
