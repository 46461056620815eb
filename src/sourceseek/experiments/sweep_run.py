"""``sourceseek sweep``: many closed-loop runs on dask.distributed, one table row per run.

Execution (:func:`run_sweep`):

- the runs of a :class:`~sourceseek.experiments.sweep_spec.SweepSpec` are planned client-side
  (:func:`~sourceseek.experiments.sweep_spec.plan_runs`), each with a stable ``run_id``;
- runs whose shard ``DIR/shards/<run_id>.json`` exists are **not** recomputed (resume);
- the rest go to a dask.distributed cluster in chunks (a chunk is one task): by default a
  ``LocalCluster`` with one single-threaded worker process per core, or an existing cluster
  (``scheduler="tcp://HOST:8786"``, started with ``dask scheduler`` and ``dask worker``);
- each finished run comes back to the client, which writes its shard **atomically** (a row is
  written whole or not at all). A worker that dies mid-task loses nothing: the scheduler reruns
  its tasks on another worker (and the nanny restarts it); a client that is killed loses only
  the runs in flight;
- at the end (also after Ctrl-C) the shards are consolidated into ``runs.parquet`` and
  ``runs.csv`` (one row per run: every summary field and every parameter), then ``sweep.json``.

Row columns: ``run_id``, ``run_index``, ``status`` ("ok" | "error"), ``error``;
``axis.<name>`` (this run's value of each axis); ``scenario.<section>.<key>`` and
``options.<field>`` (every parameter of the run); ``start_x_px``, ``start_y_px``,
``scene_redraws``; and every field of the run's summary (``reached``, ``collided``,
``time_to_source_s``, ``min_clearance_px``, ... nested dicts flattened with ".").
"""

from __future__ import annotations

import importlib.util
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from ..io import atomic_write_json, atomic_write_with, read_json_or_none
from .sweep_rows import execute_one, flatten_summary, limit_threads, params_row, tune_malloc
from .sweep_spec import RunSpec, SweepSpec, check_models_unchanged, plan_runs

__all__ = ["execute_runs", "run_sweep", "consolidate", "read_rows", "flatten_summary", "SweepOutcome"]

SHARDS = "shards"
LOCKSTEP_DEFAULT = 32
"""Runs per task of the fast loop without ``[sweep] lockstep``: one lockstep batch (fewer when there are
fewer runs than that per worker, so that every worker gets a task). 32, measured through the dask workers: session 4
(idle) 1.028 CPU s per paper-length run at 32, 1.040 at 64, 1.121 at 128; session 5 (load 4-5, with the
workers' malloc fix) 0.522 at 32, 0.574 at 64 (benchmarks/RESULTS.md, "sweeps, session 4: the lead's reruns"
and "sweeps, session 5")."""


# --------------------------------------------------------------------------- one run (worker side)


def execute_runs(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Run each run (a :meth:`RunSpec.to_dict`) and return one flat row per run. Module level and
    free of client state, so a dask worker (local or remote) can run it; errors become rows with
    ``status="error"`` rather than exceptions, so one bad run does not stop a sweep."""
    limit_threads()
    tune_malloc()  # a dask nanny's MALLOC_TRIM_THRESHOLD_ would make every large temporary a fresh mmap
    cpu0 = time.process_time()
    specs = [r if isinstance(r, RunSpec) else RunSpec(**r) for r in runs]
    rows: dict[str, dict] = {}
    for s in specs:  # model files replaced since planning: an error row, never a row of other models
        msg = check_models_unchanged(s)
        if msg is not None:
            rows[s.run_id] = {**params_row(s), "status": "error", "error": msg, "run_wall_s": 0.0}
    specs_ok = [s for s in specs if s.run_id not in rows]
    fast = [s for s in specs_ok if s.fast.get("fast")]
    if fast:
        from .sweep_fast import execute_fast

        for s, row in zip(fast, execute_fast(fast)):
            rows[s.run_id] = row
    for s in specs:
        if s.run_id in rows:
            continue
        rows[s.run_id] = execute_one(s)
    cpu = (time.process_time() - cpu0) / max(len(specs), 1)
    for r in rows.values():
        r["task_cpu_s"] = cpu  # this task's CPU time (all threads, model loading included) per run
    return [rows[s.run_id] for s in specs]


# --------------------------------------------------------------------------- shards and tables


def shard_path(out: Path, run_id: str) -> Path:
    return Path(out) / SHARDS / f"{run_id}.json"


def read_rows(out: str | Path, run_ids: Iterable[str] | None = None) -> list[dict]:
    """The rows stored as shards in ``out`` (all, or those of ``run_ids``), by run_index."""
    folder = Path(out) / SHARDS
    if run_ids is None:
        paths = sorted(folder.glob("*.json")) if folder.is_dir() else []
    else:
        paths = [folder / f"{r}.json" for r in run_ids]
    rows = [r for r in (read_json_or_none(p) for p in paths) if isinstance(r, dict) and "run_id" in r]
    return sorted(rows, key=lambda r: r.get("run_index", 0))


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    first = ["run_id", "run_index", "status", "reached", "collided", "time_to_source_s", "min_clearance_px"]
    seen: dict[str, None] = {k: None for k in first if any(k in r for r in rows)}
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    return list(seen)


def rows_to_table(rows: Sequence[Mapping[str, Any]]):
    """A pyarrow Table of ``rows`` (union of keys; missing values null; mixed columns as text)."""
    import pyarrow as pa

    cols = {}
    for k in _columns(rows):
        vals = [r.get(k) for r in rows]
        try:
            arr = pa.array(vals)
            if pa.types.is_null(arr.type):
                arr = pa.array(vals, type=pa.string())
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arr = pa.array([None if v is None else (json.dumps(v) if not isinstance(v, str) else v) for v in vals],
                           type=pa.string())
        cols[k] = arr
    return pa.table(cols)


def consolidate(out: str | Path, run_ids: Sequence[str] | None = None) -> dict[str, Path]:
    """Write ``runs.parquet`` and ``runs.csv`` from the shards (atomically). Returns the paths."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    out = Path(out)
    rows = read_rows(out, run_ids)
    table = rows_to_table(rows)
    pq_path = atomic_write_with(out / "runs.parquet", lambda p: pq.write_table(table, p))
    csv_path = atomic_write_with(out / "runs.csv", lambda p: pacsv.write_csv(table, p))
    return {"parquet": pq_path, "csv": csv_path}


# --------------------------------------------------------------------------- the sweep (client side)


@dataclass
class SweepOutcome:
    """What a sweep did: runs planned, computed now, reused from shards, failed; paths; timing."""

    out: Path
    planned: int
    computed: int
    reused: int
    errors: int
    wall_s: float
    runs_per_hour: float | None
    paths: dict[str, Path]
    dashboard: str | None = None
    interrupted: bool = False


def _chunks(items: Sequence, size: int) -> list[list]:
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def _make_cluster(out: Path, workers: int):
    from dask.distributed import LocalCluster

    scratch = out / "dask-scratch"
    scratch.mkdir(parents=True, exist_ok=True)
    # ":0": a free port (dask's default 8787 may be another user's cluster); the page needs bokeh
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                        local_directory=str(scratch), silence_logs=40)


def _check_out(out: Path, spec: SweepSpec) -> None:
    """A folder holds one sweep: refuse a folder written by a spec with another name."""
    meta = read_json_or_none(out / "sweep.json") or read_json_or_none(out / "spec.json")
    if meta and meta.get("name") not in (None, spec.name):
        from ..errors import OutputFolderError

        raise OutputFolderError(out, f"holds the sweep {meta.get('name')!r}, not {spec.name!r}",
                                "use another --out folder, or the same [sweep] name to add runs to it")


SWEEP_OUTPUTS = ("shards", "spec.json", "sweep.json", "runs.parquet", "runs.csv", "dask-scratch", "report")
"""Everything ``sweep`` (and ``sweep-report``) writes into the sweep folder; ``sweep.json`` is written last."""
_TABLES = ("runs.parquet", "runs.csv", "sweep.json")


def run_sweep(spec: SweepSpec, out: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              chunk_size: int | None = None, client=None, on_start: Callable[[dict], None] | None = None,
              on_row: Callable[[dict, int, int], None] | None = None, retry_errors: bool = False,
              max_runs: int | None = None, force: bool = False) -> SweepOutcome:
    """Run every missing run of ``spec`` into ``out``; see the module docstring.

    scheduler: ``"tcp://HOST:8786"`` of an existing dask cluster (None: a LocalCluster with
    ``workers`` processes, default one per core). client: an existing ``dask.distributed.Client``
    (tests). chunk_size: runs per task (default: 1, or the lockstep batch of the fast loop: ``[sweep]
    lockstep``, else :data:`LOCKSTEP_DEFAULT` or fewer, so that every worker gets a task).
    on_start(info): called once with planned/todo counts and the dashboard address.
    on_row(row, done, total): called after each shard is written. retry_errors: recompute runs
    whose stored row has status "error". max_runs: compute at most this many missing runs.
    force: write into a folder that holds files a sweep does not write.

    ``out`` is claimed with :func:`sourceseek.io.output_folder` (locked; the tables of a previous
    invocation are rebuilt, the shards kept). The first Ctrl-C / SIGTERM (:mod:`sourceseek.interrupts`)
    cancels the queued tasks, closes the cluster's workers, consolidates the finished rows and
    raises :class:`~sourceseek.errors.RunInterrupted`; rerunning resumes.
    """
    from ..errors import RunInterrupted
    from ..interrupts import StopOnSignal, StopRequested
    from ..io import output_folder

    out = Path(out)
    with output_folder(out, command="sweep", outputs=SWEEP_OUTPUTS, resumable=True, fresh=_TABLES, force=force,
                       marker="sweep.json"), StopOnSignal() as stop:
        try:
            return _run_sweep(spec, out, scheduler=scheduler, workers=workers, chunk_size=chunk_size, client=client,
                              on_start=on_start, on_row=on_row, retry_errors=retry_errors, max_runs=max_runs,
                              stop=stop)
        except StopRequested as exc:
            info = read_json_or_none(out / "sweep.json") or {}
            raise RunInterrupted(
                f"sweep stopped by {exc.signal_name}: queued runs cancelled, workers closed; "
                f"{info.get('computed_now', 0)} runs finished in this invocation, {info.get('rows', 0)} of "
                f"{info.get('planned', '?')} rows are in {out}/runs.parquet",
                finished=[str(out / "runs.parquet")], signal_name=exc.signal_name) from None


def _run_sweep(spec, out: Path, *, scheduler, workers, chunk_size, client, on_start, on_row, retry_errors, max_runs,
               stop) -> SweepOutcome:
    from dask.distributed import Client, as_completed

    _check_out(out, spec)
    t0 = time.perf_counter()
    runs = plan_runs(spec)
    atomic_write_json(out / "spec.json", {"name": spec.name, "origin": spec.origin, "seed": spec.seed,
                                          "planned": len(runs),
                                          "axes": [{"name": a.name, "values": a.values, "random": a.random,
                                                    "draw": dict(a.draw)} for a in spec.axes],
                                          "options": dict(spec.options), "fast": dict(spec.fast),
                                          "scenario_overrides": dict(spec.scenario_overrides)})
    todo = []
    for r in runs:
        stored = read_json_or_none(shard_path(out, r.run_id))
        if isinstance(stored, dict) and stored.get("run_id") == r.run_id and \
                (stored.get("status") == "ok" or not retry_errors):
            continue
        todo.append(r)
    reused = len(runs) - len(todo)
    if max_runs is not None:
        todo = todo[:max(0, int(max_runs))]
    computed = errors = 0
    interrupted = False
    dashboard = None
    auto_chunk = chunk_size is None and bool(spec.fast.get("fast")) and "lockstep" not in spec.fast
    if chunk_size is None:
        chunk_size = int(spec.fast.get("lockstep", LOCKSTEP_DEFAULT)) if spec.fast.get("fast") else 1
    if chunk_size > 1:  # lockstep batches share one perception pipeline: keep runs of one detector together
        todo.sort(key=lambda r: (str(r.options.get("detector")), str(r.options.get("models_dir")), r.index))
    cluster = None
    own_client = client is None
    t_run = time.perf_counter()
    n_workers = None
    try:
        if todo:
            if own_client:
                if scheduler:
                    client = Client(scheduler, timeout="20s")
                else:
                    cluster = _make_cluster(out, max(1, int(workers or os.cpu_count() or 1)))
                    stop.add_cleanup(lambda force: cluster.close(timeout=2 if force else 10))
                    client = Client(cluster)
            # a dashboard only where the scheduler runs one (bokeh installed, not --no-dashboard)
            info_s = client.scheduler_info()
            serves = "dashboard" in info_s.get("services", {}) and (
                cluster is None or importlib.util.find_spec("bokeh") is not None)
            dashboard = getattr(client, "dashboard_link", None) if serves else None
            n_workers = len(info_s.get("workers", {}))
        if on_start:
            on_start({"planned": len(runs), "todo": len(todo), "reused": reused, "dashboard": dashboard,
                      "scheduler": scheduler or ("local" if todo else None), "workers": n_workers or 0})
        if todo and auto_chunk:  # the default batch, but never fewer tasks than workers
            chunk_size = max(1, min(chunk_size, -(-len(todo) // max(1, n_workers or workers or os.cpu_count() or 1))))
        if todo:
            futures = [client.submit(execute_runs, [r.to_dict() for r in ch], key=f"sweep-{ch[0].run_id}-{len(ch)}",
                                     pure=False, retries=2)
                       for ch in _chunks(todo, chunk_size)]
            stop.add_cleanup(lambda force: client.cancel(futures))
            try:
                for fut in as_completed(futures):
                    for row in fut.result():
                        atomic_write_json(shard_path(out, row["run_id"]), row)
                        computed += 1
                        errors += int(row.get("status") != "ok")
                        if on_row:
                            on_row(row, computed, len(todo))
            except KeyboardInterrupt:  # StopRequested (Ctrl-C / SIGTERM): cancel the queued tasks
                interrupted = True
                client.cancel(futures)
                raise
    finally:
        if own_client and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        run_wall = time.perf_counter() - t_run
        paths = consolidate(out, [r.run_id for r in runs])
        rows = read_rows(out, [r.run_id for r in runs])
        done_ids = {r["run_id"] for r in rows}
        info = {"name": spec.name, "planned": len(runs), "rows": len(rows), "missing": len(runs) - len(done_ids),
                "computed_now": computed, "reused": reused, "errors": sum(r.get("status") != "ok" for r in rows),
                "scene_redraws_total": int(sum({r.axes["scene"]: r.scene_redraws for r in runs
                                                if "scene" in r.axes}.values())),
                "wall_s": time.perf_counter() - t0, "compute_wall_s": run_wall,
                "runs_per_hour": (3600.0 * computed / run_wall) if computed and run_wall > 0 else None,
                "workers": n_workers or workers or os.cpu_count(), "scheduler": scheduler or "LocalCluster",
                "chunk_size": chunk_size, "interrupted": interrupted,
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        atomic_write_json(out / "sweep.json", info)
    return SweepOutcome(out=out, planned=len(runs), computed=computed, reused=reused, errors=info["errors"],
                        wall_s=info["wall_s"], runs_per_hour=info["runs_per_hour"],
                        paths={**paths, "sweep": out / "sweep.json"}, dashboard=dashboard, interrupted=interrupted)
