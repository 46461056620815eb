"""The files of a run: one writer, one layout, for ``sourceseek simulate`` and ``sourceseek run`` alike.

:func:`write_outputs` takes a :class:`~sourceseek.closedloop.simulate.SimulationResult` (exact
positions, or any measurement from Python) or a :class:`~sourceseek.closedloop.camera.ClosedLoopResult`
(the camera in the loop) and writes, each file atomically through :mod:`sourceseek.io`:

==================  ==========================================================================
``arc.npz``         the hybrid arc: t, j, x (controller units), state_names, position_px, q,
                    jump_times, termination and termination_message (why the arc ended, as in the
                    summary), and p_hat_px when the controller held an estimate
``arc.csv``         the same arc as a table: t, j, the state, x_px, y_px (, phat_x_px, phat_y_px)
``frames.npz``      one row per camera frame (:class:`sourceseek.control.FrameLog`), if there were frames
``trajectory.png``  ``result.plot()``: the path by mode q (simulate), Fig. 4 (the camera loop)
``xy_vs_time.png``  Fig. 2, perceived vs true x(t), y(t), if there were frames
``camera.gif``      the camera's view with the estimate, if a camera rendered frames (``animation=True``)
``summary.json``    ``result.summary()``, written **last**: its presence marks the folder complete
==================  ==========================================================================

The previous run's files in the folder (all of :data:`OUTPUTS`) are removed first, the summary
before anything else, so a rerun that writes fewer files (no animation, no camera) leaves none of
the earlier ones behind.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from ..io import atomic_save_npz, atomic_write_json, atomic_write_with, new_figure, remove_outputs
from .figures import plot_xy_vs_time, save_figure, write_animation

if TYPE_CHECKING:
    from .camera import ClosedLoopResult
    from .simulate import SimulationResult

__all__ = ["OUTPUTS", "write_outputs"]

OUTPUTS = ("summary.json", "arc.npz", "arc.csv", "frames.npz", "trajectory.png", "xy_vs_time.png", "camera.gif")
"""Every file :func:`write_outputs` may write (``summary.json`` last: the completeness marker); the
``outputs`` of ``simulate``'s and ``run``'s output folders."""


def write_outputs(result: "Union[SimulationResult, ClosedLoopResult]", out_dir: str | Path, *,
                  animation: bool = True) -> dict[str, Path]:
    """Write the run's files (see the module doc) into ``out_dir``; returns their paths by name
    (``arc``, ``arc_csv``, ``frames``, ``trajectory``, ``xy_vs_time``, ``animation``, ``summary``)."""
    sim = getattr(result, "sim", result)  # a ClosedLoopResult wraps the simulator's result
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    remove_outputs(out, OUTPUTS)  # the previous run's files, the summary (completeness marker) first
    paths: dict[str, Path] = {}
    sol = sim.solution
    P = sim.position_px
    arrays: dict[str, Any] = dict(t=sol.t, j=sol.j, x=sol.x, state_names=np.array(sol.names()), position_px=P,
                                  q=sim.q, jump_times=sol.jump_times,
                                  termination=np.array(sol.event or sol.termination.value),
                                  termination_message=np.array(sol.message))
    extra = {"x_px": P[:, 0], "y_px": P[:, 1]}
    if sim.p_hat_px is not None:
        arrays["p_hat_px"] = sim.p_hat_px
        extra.update(phat_x_px=sim.p_hat_px[:, 0], phat_y_px=sim.p_hat_px[:, 1])
    sched = getattr(result, "camera_schedule", None)
    if sched is not None:  # the camera-condition segment of every arc sample (exact positions included)
        arrays["segment"] = np.asarray(sched.index_at(sol.t), dtype=np.int64).reshape(-1)
    paths["arc"] = atomic_save_npz(out / "arc.npz", **arrays)
    paths["arc_csv"] = atomic_write_with(out / "arc.csv", lambda p: sol.to_csv(p, extra=extra))
    frames = result.frame_arrays() if hasattr(result, "frame_arrays") else (
        sim.frames.arrays() if sim.frames is not None else {})
    if frames:
        paths["frames"] = atomic_save_npz(out / "frames.npz", **frames)
    fig = new_figure((7.5, 4.8))  # bare figures: writing the files touches no matplotlib backend
    result.plot(ax=fig.subplots())
    fig.tight_layout()
    paths["trajectory"] = save_figure(fig, out / "trajectory.png")
    if sim.frames is not None:
        paths["xy_vs_time"] = save_figure(plot_xy_vs_time(result, pyplot=False), out / "xy_vs_time.png")
    if animation and getattr(result, "camera", None) is not None:
        gif = write_animation(result, out / "camera.gif")
        if gif is not None:
            paths["animation"] = gif
    # the summary goes last: its presence means the run's files are complete
    paths["summary"] = atomic_write_json(out / "summary.json", result.summary())
    return paths
