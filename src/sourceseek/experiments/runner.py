"""Resumable, parallel execution of independent experiment runs.

A *job* is a picklable, frozen description plus a module-level function that executes it
and writes its files into a folder of its own. The runner

- gives each job the folder ``<root>/<job.name>/``;
- skips a job whose folder already holds a ``done.json`` whose ``spec`` equals the job's
  (so an interrupted sweep resumes without recomputing finished runs, and a changed job is
  recomputed rather than silently reused);
- runs the rest in parallel worker processes (``concurrent.futures``), or on a
  ``dask.distributed`` cluster when one is given (for sweeps that outgrow one machine);
- writes ``done.json`` last and atomically, after the job function returned, so a job that
  was killed half-way is simply run again.

The job function must write its own outputs atomically too (see :mod:`sourceseek.io`).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Callable, Sequence

from sourceseek.errors import RunInterrupted
from sourceseek.interrupts import StopOnSignal, StopRequested, in_worker_job, stop_processes, worker_initializer
from sourceseek.io import atomic_write_json, read_json_or_none

__all__ = ["JobOutcome", "job_spec", "is_done", "run_jobs"]


def job_spec(job: Any) -> dict:
    """The JSON-able description of a job (its dataclass fields). A field added to a job later with
    ``metadata={"omit_if_none": True}`` is left out while it is None, so the jobs it does not concern keep the
    spec their ``done.json`` records (and are not recomputed)."""
    if dataclasses.is_dataclass(job):
        spec = dataclasses.asdict(job)
        for f in dataclasses.fields(job):
            if f.metadata.get("omit_if_none") and spec.get(f.name) is None:
                spec.pop(f.name, None)
        return json.loads(json.dumps(spec, default=str))
    raise TypeError(f"a job must be a dataclass instance, got {type(job).__name__}")


def is_done(job: Any, root: Path) -> bool:
    """True when ``root/<job.name>/done.json`` exists and records this exact job spec."""
    done = read_json_or_none(Path(root) / job.name / "done.json")
    return bool(done) and done.get("spec") == job_spec(job) and done.get("status") == "ok"


@dataclasses.dataclass(frozen=True)
class JobOutcome:
    """What happened to one job: ``status`` is "ok", "skipped" (already done) or "failed"."""

    name: str
    status: str
    wall_s: float
    result: dict | None = None
    error: str | None = None


def _execute(fn: Callable[[Any, Path], dict], job: Any, root: str) -> JobOutcome:
    folder = Path(root) / job.name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "done.json").unlink(missing_ok=True)  # the marker of an earlier, different spec goes first
    t0 = time.perf_counter()
    with in_worker_job():  # a SIGTERM from the parent unwinds the job and ends this worker
        try:
            result = fn(job, folder) or {}
        except Exception:  # a failed run must not take the sweep down; it is reported
            return JobOutcome(job.name, "failed", time.perf_counter() - t0, error=traceback.format_exc())
        wall = time.perf_counter() - t0
        atomic_write_json(folder / "done.json", {"status": "ok", "spec": job_spec(job), "wall_s": wall,
                                                 "result": result})
    return JobOutcome(job.name, "ok", wall, result=result)


def _interrupted(exc: StopRequested, outcomes: dict, names: list, root: Path) -> RunInterrupted:
    ok = [n for n in names if n in outcomes and outcomes[n].status == "ok"]
    skipped = [n for n in names if n in outcomes and outcomes[n].status == "skipped"]
    failed = [n for n in names if n in outcomes and outcomes[n].status == "failed"]
    left = len(names) - len(ok) - len(skipped) - len(failed)
    return RunInterrupted(
        f"stopped by {exc.signal_name}: {len(ok)} of {len(names)} runs finished in this invocation, "
        f"{len(skipped)} were already done, {len(failed)} failed, {left} not finished (cancelled or stopped); "
        f"the finished runs are kept in {root}",
        finished=ok + skipped, resume=None, signal_name=exc.signal_name)


def run_jobs(
    fn: Callable[[Any, Path], dict],
    jobs: Sequence[Any],
    root: str | Path,
    *,
    workers: int | None = None,
    dask_address: str | None = None,
    on_outcome: Callable[[JobOutcome], None] | None = None,
) -> list[JobOutcome]:
    """Run every job not yet done, ``workers`` processes at a time (default: the CPU count).

    ``fn(job, folder) -> dict`` must be a module-level function (it is pickled). Returns one
    :class:`JobOutcome` per job, in the order of ``jobs``. With ``dask_address`` (e.g.
    ``"tcp://host:8786"``) the jobs are submitted to that ``dask.distributed`` scheduler.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    names = [j.name for j in jobs]
    if len(set(names)) != len(names):
        raise ValueError("run_jobs: job names must be unique (each one names its output folder)")
    outcomes: dict[str, JobOutcome] = {}
    todo = []
    for job in jobs:
        if is_done(job, root):
            done = read_json_or_none(root / job.name / "done.json") or {}
            outcomes[job.name] = JobOutcome(job.name, "skipped", 0.0, result=done.get("result"))
            if on_outcome:
                on_outcome(outcomes[job.name])
        else:
            todo.append(job)
    if not todo:
        return [outcomes[n] for n in names]
    workers = max(1, int(workers or os.cpu_count() or 1))

    def record(out: JobOutcome) -> None:
        outcomes[out.name] = out
        if on_outcome:
            on_outcome(out)

    with StopOnSignal() as stop:
        try:
            if dask_address:
                from dask.distributed import Client, as_completed as dask_completed

                with Client(dask_address) as client:
                    futures = [client.submit(_execute, fn, job, str(root), pure=False) for job in todo]
                    stop.add_cleanup(lambda force: client.cancel(futures))
                    for fut in dask_completed(futures):
                        record(fut.result())
            elif workers == 1 or len(todo) == 1:
                for job in todo:
                    record(_execute(fn, job, str(root)))
            else:
                _run_pool(fn, todo, root, min(workers, len(todo)), stop, record)
        except StopRequested as exc:
            stop.stop()
            raise _interrupted(exc, outcomes, names, root) from None
    return [outcomes[n] for n in names]


def _run_pool(fn, todo, root: Path, workers: int, stop: StopOnSignal, record) -> None:
    """The jobs on a process pool whose workers die with this process (see :mod:`sourceseek.interrupts`)."""
    before = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_initializer, initargs=(os.getpid(),))

    def halt(force: bool) -> None:
        if not force:  # (from the second signal's handler: no locks, just kill)
            pool.shutdown(wait=False, cancel_futures=True)
        stop_processes(set(multiprocessing.active_children()) - before, force=force)

    stop.add_cleanup(halt)
    try:
        futures = [pool.submit(_execute, fn, job, str(root)) for job in todo]
        for fut in as_completed(futures):
            record(fut.result())
    except BaseException:
        halt(False)
        raise
    pool.shutdown(wait=True)
