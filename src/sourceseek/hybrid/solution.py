"""Hybrid arcs: the solution object returned by :func:`sourceseek.hybrid.solve`.

File export (:meth:`HybridSolution.to_csv`, :meth:`HybridSolution.to_npz`) writes where it is told,
in place, as ``numpy.savetxt`` and ``numpy.savez_compressed`` do: this package is a generic solver
that imports nothing of sourceseek and has no file policy of its own. sourceseek's commands write
every result atomically through :mod:`sourceseek.io` (one set of atomic writers), e.g.
``sourceseek.io.atomic_write_with(path, sol.to_csv)``, which hands these methods a temporary path.
"""

from __future__ import annotations

import enum
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["Termination", "HybridSolution", "ChatteringWarning"]


class ChatteringWarning(UserWarning):
    """Jumps per unit of time suggest chattering or Zeno behaviour."""


class Termination(enum.Enum):
    """Why a hybrid solution ended. ``.advice`` says what to do about it."""

    T_HORIZON = "t_horizon"
    J_HORIZON = "j_horizon"
    LEFT_SETS = "left_sets"
    NON_FINITE = "non_finite"
    EVENT = "event"
    MAX_STEPS = "max_steps"

    @property
    def advice(self) -> str:
        return _ADVICE[self]


_ADVICE = {
    Termination.T_HORIZON: "the solution reached the end of t_span; extend t_span to see more of it",
    Termination.J_HORIZON: "the solution used up j_max jumps; raise j_max, or look for chattering/Zeno behaviour "
                           "(see HybridSolution.max_jump_rate and ChatteringWarning)",
    Termination.LEFT_SETS: "the state is in neither the flow set C nor the jump set D; check C and D cover the "
                           "reachable states, or reduce dt so that a flow step does not jump over D",
    Termination.NON_FINITE: "the state became NaN or infinite; reduce dt, or check the flow map for a singularity "
                            "(e.g. a barrier evaluated outside its domain)",
    Termination.EVENT: "a terminal user event fired; see HybridSolution.event for its name",
    Termination.MAX_STEPS: "the solver hit max_steps loop iterations; raise max_steps",
}


@dataclass
class HybridSolution:
    """A hybrid arc sampled on the solver's grid.

    Arrays share their first axis: ``t[i]``, ``j[i]``, ``x[i]``; ``x`` is always 2-D
    (points, states), also for a scalar state. Each jump is recorded twice, before and
    after, at the same ``t`` with ``j`` and ``j + 1`` (HyEQ convention), so ``x`` against
    ``j`` shows the jumps as vertical segments.
    """

    t: np.ndarray
    j: np.ndarray
    x: np.ndarray
    jump_times: np.ndarray
    termination: Termination
    message: str
    event: str | None = None
    event_times: dict[str, float] = field(default_factory=dict)
    n_steps: int = 0
    max_jump_rate: float = 0.0
    zeno_window: float = 1.0
    state_names: tuple[str, ...] | None = None
    warnings: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=float)
        if self.x.ndim == 1:  # one state component: (points,) -> (points, 1)
            self.x = self.x.reshape(-1, 1)

    # ------------------------------------------------------------------ basics
    @property
    def n_jumps(self) -> int:
        return int(self.jump_times.size)

    @property
    def t_final(self) -> float:
        return float(self.t[-1])

    @property
    def x_final(self) -> np.ndarray:
        return self.x[-1]

    @property
    def jump_indices(self) -> np.ndarray:
        """Row indices ``i`` of the pre-jump points (``j[i+1] == j[i] + 1``)."""
        return np.flatnonzero(np.diff(self.j) > 0)

    @property
    def ends_with_jump(self) -> bool:
        """True when the last point is a post-jump point (e.g. the arc stopped at ``j_max``)."""
        return self.j.size > 1 and bool(self.j[-1] > self.j[-2])

    @property
    def flow_lengths(self) -> np.ndarray:
        """Duration of each flow interval: before the first jump, between jumps, and after
        the last jump unless the arc ends with that jump (HyEQ's ``flow_lengths``: an arc
        that stops right after its last jump has no zero-length interval appended). Several
        jumps at one instant give zero-length intervals between them. A trivial arc (one
        point) gives ``[0]``. Unlike HyEQ, the first interval starts at ``t[0]``, not 0."""
        jt = self.jump_times
        if jt.size == 0:
            return np.array([float(self.t[-1] - self.t[0])])
        fl = np.diff(np.concatenate([[self.t[0]], jt]))
        if not self.ends_with_jump:
            fl = np.append(fl, self.t[-1] - jt[-1])
        return fl

    @property
    def total_flow_length(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def shortest_flow_length(self) -> float:
        """Shortest flow interval between two jumps (inf with fewer than two jumps): a
        small value means a short dwell time between jumps (chattering). Differs on purpose
        from HyEQ's ``shortest_flow_length`` (the minimum of all ``flow_lengths``): the first
        and last intervals are cut by the start and the horizon and say nothing about dwell."""
        inner = np.diff(self.jump_times)
        return float(inner.min()) if inner.size else float("inf")

    def names(self) -> tuple[str, ...]:
        n = self.x.shape[1] if self.x.ndim == 2 else 1
        return tuple(self.state_names) if self.state_names else tuple(f"x{i}" for i in range(n))

    def __repr__(self) -> str:
        return (f"HybridSolution(points={self.t.size}, t_final={self.t_final:g}, jumps={self.n_jumps}, "
                f"termination={self.termination.value!r}, event={self.event!r})")

    # ------------------------------------------------------------------ export
    def to_dict(self) -> dict[str, np.ndarray]:
        out = {"t": self.t, "j": self.j}
        for i, n in enumerate(self.names()):
            out[n] = self.x[:, i]
        return out

    def to_npz(self, path: str | Path) -> Path:
        """Write t, j, x, jump_times and the state names to ``path`` (.npz), in place (see the
        module's note: for an atomic write use ``sourceseek.io.atomic_write_with(path, sol.to_npz)``)."""
        path = Path(path)
        with open(path, "wb") as fh:  # an open file: numpy adds no ".npz" to a path without it
            np.savez_compressed(fh, t=self.t, j=self.j, x=self.x, jump_times=self.jump_times,
                                state_names=np.array(self.names()), termination=self.termination.value)
        return path

    def to_csv(self, path: str | Path, *, extra: dict[str, np.ndarray] | None = None) -> Path:
        """Write the arc as CSV (columns t, j, state names, then ``extra`` columns) to ``path``, in place
        (for an atomic write: ``sourceseek.io.atomic_write_with(path, sol.to_csv)``)."""
        cols = self.to_dict()
        if extra:
            cols.update(extra)
        names = list(cols)
        data = np.column_stack([np.asarray(cols[n], dtype=float) for n in names])
        path = Path(path)
        np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
        return path

    def to_pandas(self):
        """A ``pandas.DataFrame`` of the arc (pandas is optional: ``pip install 'sourceseek[pandas]'``)."""
        return dataframe(self.to_dict(), "HybridSolution")

    # ------------------------------------------------------------------ plots
    def plot(self, kind: str = "t", *, components: Sequence[int | str] | None = None, ax=None, **kwargs):
        """Plot the arc: ``kind="t"`` state against t, ``"j"`` against j, ``"phase"``
        the first two selected components against each other (jumps drawn dashed).

        Returns the matplotlib Axes (or array of Axes for ``"t"``/``"j"`` with several
        components when ``ax`` is None).
        """
        import matplotlib.pyplot as plt

        names = self.names()
        idx = [names.index(c) if isinstance(c, str) else int(c) for c in (components or range(len(names)))]
        segments = np.split(np.arange(self.t.size), self.jump_indices + 1)
        if kind == "phase":
            if len(idx) < 2:
                raise ValueError("plot(kind='phase') needs two components")
            a, b = idx[:2]
            ax = ax or plt.subplots(figsize=(5, 4))[1]
            for k, seg in enumerate(segments):
                ax.plot(self.x[seg, a], self.x[seg, b], color=kwargs.get("color", f"C{k % 10}"), lw=1)
            for i in self.jump_indices:
                ax.plot(self.x[i:i + 2, a], self.x[i:i + 2, b], "k--", lw=0.6)
            ax.set_xlabel(names[a])
            ax.set_ylabel(names[b])
            return ax
        if kind not in ("t", "j"):
            raise ValueError(f"plot kind must be 't', 'j' or 'phase', got {kind!r}")
        if ax is None:
            fig, axes = plt.subplots(len(idx), 1, sharex=True, figsize=(6, 1.8 * len(idx)), squeeze=False)
            axes = axes[:, 0]
        else:
            axes = np.atleast_1d(ax)
        abscissa = self.t if kind == "t" else self.j
        for a_, i in zip(axes, idx):
            for seg in segments:
                a_.plot(abscissa[seg], self.x[seg, i], color=kwargs.get("color", "C0"), lw=1)
            for k in self.jump_indices:
                a_.plot(abscissa[k:k + 2], self.x[k:k + 2, i], ":", color="0.5", lw=0.8)
            a_.set_ylabel(names[i])
        axes[-1].set_xlabel("t" if kind == "t" else "j (jumps)")
        return axes if len(axes) > 1 else axes[0]


def dataframe(columns: dict, owner: str):
    """``pandas.DataFrame(columns)``; pandas is an optional dependency, so a clear error without it."""
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError(f"{owner}.to_pandas needs pandas, an optional dependency: "
                          "`pip install 'sourceseek[pandas]'` (or `pip install pandas`); without it use "
                          "to_dict(), to_csv() or to_npz()") from None
    return pd.DataFrame(columns)


def _jump_rate(jump_times: np.ndarray, window: float) -> float:
    """Largest number of jumps in any window of length ``window``, divided by it."""
    if jump_times.size == 0 or window <= 0:
        return 0.0
    ends = np.searchsorted(jump_times, jump_times + window, side="right")
    return float(np.max(ends - np.arange(jump_times.size))) / window


def _warn_chattering(sol: HybridSolution, zeno_rate: float | None, stacklevel: int = 3) -> None:
    if zeno_rate is None:
        return
    if sol.max_jump_rate > zeno_rate:
        msg = (f"{sol.max_jump_rate:.0f} jumps per unit time in the busiest window of {sol.zeno_window:g} "
               f"(threshold zeno_rate={zeno_rate:g}): the solution chatters or approaches Zeno behaviour; "
               "widen the hysteresis between C and D, use priority='flow', or reduce dt")
        sol.warnings.append(msg)
        warnings.warn(msg, ChatteringWarning, stacklevel=stacklevel)
