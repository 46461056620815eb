"""One sweep row: a run's parameters and its summary, flat (shared by the standard and the fast loop)."""

from __future__ import annotations

import json
import math
import os
import sys
import time
import traceback
from typing import Any, Mapping

from .sweep_spec import RunSpec

__all__ = ["flatten_summary", "params_row", "guarantee_columns", "segment_columns", "execute_one", "limit_threads"]


def flatten_summary(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts -> "a.b" keys; 2-number lists -> _x/_y; other lists -> JSON text."""
    out: dict[str, Any] = {}
    for k, v in summary.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_summary(v, key + "."))
        elif isinstance(v, (list, tuple)):
            if len(v) == 2 and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v):
                stem = key[:-3] if key.endswith("_px") else key
                out[f"{stem}_x_px" if key.endswith("_px") else f"{key}_x"] = float(v[0])
                out[f"{stem}_y_px" if key.endswith("_px") else f"{key}_y"] = float(v[1])
            else:
                out[key] = json.dumps(v, default=str)
        elif isinstance(v, float) and not math.isfinite(v):
            out[key] = None
        elif hasattr(v, "item") and not isinstance(v, (str, bytes)):
            out[key] = v.item()
        else:
            out[key] = v
    return out


def params_row(run: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": run.run_id, "run_index": run.index, "scene_redraws": run.scene_redraws,
                           "controller_kind": run.baseline or "hybrid", "t_final_s": run.t_final}
    for k, v in run.axes.items():
        if k == "start":
            row["axis.start_x_px"], row["axis.start_y_px"] = float(v[0]), float(v[1])
        else:
            row[f"axis.{k}"] = v
    for k, v in run.options.items():
        if isinstance(v, Mapping):  # the loop configuration: one column per setting
            row.update(flatten_summary(v, f"options.{k}."))
        else:
            row[f"options.{k}"] = v
    for sec, tab in run.scenario.items():
        # several [[obstacle]] tables: scenario.obstacle.0.center_x, scenario.obstacle.1.center_x, ...
        tables = [(f"{sec}.{i}", t) for i, t in enumerate(tab)] if isinstance(tab, list) else [(sec, tab)]
        for name, t in tables:
            for k, v in t.items():
                if isinstance(v, list):
                    row[f"scenario.{name}.{k}_x"], row[f"scenario.{name}.{k}_y"] = float(v[0]), float(v[1])
                else:
                    row[f"scenario.{name}.{k}"] = v
    row["start_x_px"], row["start_y_px"] = (float(c) for c in run.scenario["robot"]["start"])
    row.update(guarantee_columns(run.scenario))
    for k in ("fast", "roi", "lockstep", "int8", "vector", "roi_px"):
        if k in run.fast:
            row[f"fast.{k}"] = run.fast[k]
    return row


def guarantee_columns(scenario: Mapping[str, Any]) -> dict[str, Any]:
    """The run's scene against the conditions of the hybrid controller's guarantees
    (:meth:`~sourceseek.world.scenario.Scenario.guarantee_report`, the cited theorem's assumptions that the
    scenario checks report but do not enforce), as row columns: ``scene.guarantee_met``,
    ``scene.source_beside_every_obstacle``, ``scene.barrier_clear_of_source``. A parameter of the scene, known
    before the run, so the report can split outcomes by it."""
    from ..world.scenario import Scenario

    gr = Scenario.from_dict(scenario).guarantee_report()
    return {"scene.guarantee_met": bool(gr["met"]),
            "scene.source_beside_every_obstacle": bool(gr["source_beside_every_obstacle"]),
            "scene.barrier_clear_of_source": bool(gr["barrier_clear_of_source"])}


SEGMENT_KEYS = ("start_s", "end_s", "text", "time_in_segment_s", "frames", "frames_without_estimate", "gated_frames",
                "rtdetr_share", "perception_rmse_px", "perception_rmse_accepted_px", "frames_per_model")
"""The per-segment figures of a run under a camera-condition schedule that become row columns ``segment.I.KEY``."""


def segment_columns(segments: list[Mapping[str, Any]] | None, t_end_s: float | None) -> dict[str, Any]:
    """A run's per-segment table (:meth:`~sourceseek.closedloop.camera.ClosedLoopResult.segment_table`, the
    summary's ``segments``) as flat row columns: ``segment.I.KEY`` for each key of :data:`SEGMENT_KEYS`
    (``frames_per_model`` as ``segment.I.frames_per_model.MODEL``), and the outcome's segment:
    ``segment_at_end`` / ``camera_at_end``, the index and name of the segment active when the run ended (the
    segment it reached the source, collided or ran out of time in). Empty without a schedule."""
    if not segments:
        return {}
    out: dict[str, Any] = {}
    for d in segments:
        out.update(flatten_summary({k: d[k] for k in SEGMENT_KEYS if k in d}, f"segment.{int(d['segment'])}."))
    if t_end_s is not None:
        last = max((d for d in segments if float(d["start_s"]) <= float(t_end_s)), key=lambda d: float(d["start_s"]),
                   default=segments[0])
        out["segment_at_end"], out["camera_at_end"] = int(last["segment"]), last["text"]
    return out


def limit_threads() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


MALLOC_MMAP_THRESHOLD = 32 << 20
"""Bytes: allocations below this come from the heap, not from fresh mmaps (glibc's own cap for its dynamic threshold)."""
MALLOC_TRIM_THRESHOLD = 64 << 20
"""Bytes of free heap top kept rather than returned to the system (glibc's dynamic default: twice the mmap threshold)."""
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_malloc_tuned: bool | None = None


def tune_malloc() -> bool:
    """Let glibc keep freed memory for reuse, as it does by default once a process has freed a few large blocks.

    A dask nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` (distributed's
    ``nanny.pre-spawn-environ``), which also freezes glibc's mmap threshold at 128 KiB: then every
    temporary of more than 128 KiB (a lockstep batch's frames, crops, float copies) is a fresh mmap
    whose pages fault in and are zeroed by the kernel on first use, and is unmapped again when freed.
    Measured on the fast loop: 0.2-0.28 CPU s more per paper-length run (mostly system time), and the
    more the wider the lockstep batch (benchmarks/RESULTS.md, "sweeps, session 5"). Sets the mmap
    threshold to :data:`MALLOC_MMAP_THRESHOLD` and the trim threshold to :data:`MALLOC_TRIM_THRESHOLD`
    once per process (glibc only; elsewhere nothing happens). Returns whether both were set.
    Allocation only: no result changes."""
    global _malloc_tuned
    if _malloc_tuned is None:
        ok = False
        if sys.platform.startswith("linux"):
            try:
                import ctypes

                mallopt = ctypes.CDLL(None).mallopt
                mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
                ok = bool(mallopt(_M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD)) and \
                    bool(mallopt(_M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD))
            except (OSError, AttributeError):  # not glibc (musl has no mallopt)
                ok = False
        _malloc_tuned = ok
    return _malloc_tuned


def execute_one(run: RunSpec) -> dict[str, Any]:
    """Run one sweep run with the standard loop (:func:`~sourceseek.closedloop.camera.run_closed_loop`); a run
    that raises becomes a row with ``status="error"``."""
    from ..closedloop.camera import LoopOptions, run_closed_loop
    from ..world.scenario import Scenario

    row = params_row(run)
    t0 = time.perf_counter()
    try:
        sc = Scenario.from_dict(run.scenario, origin=f"run {run.run_id}")
        res = run_closed_loop(sc, options=LoopOptions(**run.options), baseline=run.baseline, t_final=run.t_final)
        summ = res.summary()
        summ.pop("start_px", None)
        segments = summ.pop("segments", None)  # under a camera-condition schedule: one column per segment figure
        row.update(flatten_summary(summ))
        row.update(segment_columns(segments, summ.get("t_end_s")))
        row["status"], row["error"] = "ok", None
    except Exception as exc:  # reported in the row; the sweep goes on
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"
    row["run_wall_s"] = time.perf_counter() - t0
    return row
