"""The resumable job runner: finished runs are skipped, changed or interrupted ones rerun."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from sourceseek.experiments.runner import is_done, run_jobs
from sourceseek.io import atomic_write_json


@dataclass(frozen=True)
class Job:
    name: str
    value: int


def square(job: Job, folder: Path) -> dict:
    calls = folder / "calls.txt"
    calls.write_text(calls.read_text() + "x" if calls.exists() else "x")
    if job.value < 0:
        raise ValueError("negative")
    atomic_write_json(folder / "out.json", {"sq": job.value**2})
    return {"sq": job.value**2}


def n_calls(root: Path, name: str) -> int:
    return len((root / name / "calls.txt").read_text())


def test_resume_skips_finished_runs_and_reruns_changed_ones(tmp_path):
    jobs = [Job("a", 2), Job("b", 3)]
    first = run_jobs(square, jobs, tmp_path, workers=2)
    assert [o.status for o in first] == ["ok", "ok"]
    assert [o.result["sq"] for o in first] == [4, 9]
    second = run_jobs(square, jobs, tmp_path, workers=2)
    assert [o.status for o in second] == ["skipped", "skipped"]
    assert [o.result["sq"] for o in second] == [4, 9]
    assert n_calls(tmp_path, "a") == 1 and n_calls(tmp_path, "b") == 1
    # a changed spec under the same name is recomputed, not silently reused
    third = run_jobs(square, [Job("a", 5), Job("b", 3)], tmp_path, workers=1)
    assert [o.status for o in third] == ["ok", "skipped"]
    assert json.loads((tmp_path / "a" / "out.json").read_text())["sq"] == 25


def test_interrupted_run_without_done_marker_is_rerun(tmp_path):
    job = Job("a", 4)
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "out.json").write_text('{"sq": ')  # half-written by a killed process
    assert not is_done(job, tmp_path)
    (out,) = run_jobs(square, [job], tmp_path)
    assert out.status == "ok"
    assert json.loads((tmp_path / "a" / "out.json").read_text()) == {"sq": 16}


def test_failed_job_is_reported_not_marked_done(tmp_path):
    outs = run_jobs(square, [Job("bad", -1), Job("good", 1)], tmp_path, workers=2)
    assert outs[0].status == "failed" and "negative" in outs[0].error
    assert outs[1].status == "ok"
    assert not is_done(Job("bad", -1), tmp_path)
