"""The signal policy (issue 13, items 1 and 2): Ctrl-C and SIGTERM end every process of the group
within seconds with a message saying what finished and how to resume; no worker outlives its
parent; a second Ctrl-C exits at once. Real processes, real signals."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sourceseek.io import LOCK_NAME

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

SRC = str(Path(__file__).resolve().parents[2] / "src")


def group_pids(pgid: int) -> list[int]:
    """Live (non-zombie) processes whose process group is ``pgid``."""
    pids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            pids.append(int(d))
    return pids


def wait_group_gone(pgid: int, timeout: float) -> float:
    t0 = time.monotonic()
    while group_pids(pgid):
        if time.monotonic() - t0 > timeout:
            left = group_pids(pgid)
            for pid in left:  # do not leave them behind for the next test
                os.kill(pid, signal.SIGKILL)
            pytest.fail(f"processes {left} of the group still alive after {timeout} s")
        time.sleep(0.05)
    return time.monotonic() - t0


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen([sys.executable, *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def wait_for(cond, timeout: float, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.1)


REPRODUCE = ["-m", "sourceseek.cli", "reproduce", "--out", "rp", "--backgrounds", "grassland", "--detectors", "exact",
             "--random-starts", "3", "--no-saddle", "--eval-frames", "2", "--t-final", "30", "--workers", "2",
             "--no-animations"]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_interrupted_reproduce_ends_every_process_of_its_group_within_10_s(tmp_path, how):
    proc = start(REPRODUCE, tmp_path)
    try:
        # wait until the pool's workers run jobs (the parent plus two workers)
        wait_for(lambda: len(group_pids(proc.pid)) >= 3 and (tmp_path / "rp" / "runs").is_dir(), 60, "the workers")
        time.sleep(1.0)
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)  # what a terminal does: the whole foreground group
        else:
            os.kill(proc.pid, signal.SIGTERM)  # `kill PID`: the parent only
        elapsed = wait_group_gone(proc.pid, 10.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = proc.communicate(timeout=10)[0]
    assert elapsed < 10.0
    assert proc.returncode == (130 if how == "ctrl-c" else 143), out
    assert "Traceback" not in out
    assert "runs finished" in out and "To resume, run the same command again" in out, out
    rp = tmp_path / "rp"
    assert (rp / "INCOMPLETE").is_file() and "interrupted" in (rp / "INCOMPLETE").read_text()
    assert not (rp / "report.html").exists()
    # no temporary file; a lock file may stay only where a worker had to be SIGKILLed after the grace
    # period (stuck in C code, e.g. loading a model), and then it is not held: the kernel released it
    assert not [p for p in rp.rglob(".*") if p.is_file() and p.name != LOCK_NAME], "temporary files left behind"
    for lock in rp.rglob(LOCK_NAME):
        fd = os.open(lock, os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises if anybody still held it
        finally:
            os.close(fd)
    # every run folder is either finished (done.json) or has no summary: nothing half-marked
    for d in (rp / "runs").iterdir():
        assert (d / "done.json").is_file() or not (d / "summary.json").exists(), d


TINY = textwrap.dedent("""
    import os, signal, sys, time
    from dataclasses import dataclass
    from sourceseek.experiments.runner import run_jobs

    @dataclass(frozen=True)
    class Job:
        name: str

    def busy(job, folder):
        if os.environ.get("IGNORE_TERM"):  # a worker stuck where SIGTERM does not get through
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        (folder / "started").write_text("1")
        t = time.time()
        while time.time() - t < 60:
            sum(range(1000))
        return {}

    if __name__ == "__main__":
        run_jobs(busy, [Job(f"j{i}") for i in range(6)], sys.argv[1], workers=2)
""")


def _tiny(tmp_path: Path, **env) -> subprocess.Popen:
    script = tmp_path / "tiny.py"
    script.write_text(TINY)
    os.environ.update(env)
    try:
        proc = start([str(script), str(tmp_path / "jobs")], tmp_path)
    finally:
        for k in env:
            os.environ.pop(k)
    wait_for(lambda: len(list((tmp_path / "jobs").glob("*/started"))) >= 2, 30, "two running jobs")
    return proc


def test_workers_die_with_a_killed_parent(tmp_path):
    proc = _tiny(tmp_path)
    try:
        workers = [p for p in group_pids(proc.pid) if p != proc.pid]
        assert len(workers) == 2
        os.kill(proc.pid, signal.SIGKILL)  # no handler runs: only the kernel's parent-death signal helps
        proc.wait(5)
        wait_group_gone(proc.pid, 10.0)
    finally:
        for p in group_pids(proc.pid):
            os.kill(p, signal.SIGKILL)


def test_a_second_ctrl_c_exits_at_once(tmp_path):
    proc = _tiny(tmp_path, IGNORE_TERM="1")  # the graceful stop would wait for its grace period
    try:
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.3)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(5)
        wait_group_gone(proc.pid, 5.0)
        assert time.monotonic() - t0 < 2.0
    finally:
        for p in group_pids(proc.pid):
            os.kill(p, signal.SIGKILL)
    out = proc.stdout.read()
    assert proc.returncode == 130 and "second SIGINT" in out, out


@pytest.mark.slow
def test_sigterm_on_a_single_process_run_unwinds_and_marks_the_folder(tmp_path):
    # A 600 s horizon run to the end (--stop never): several seconds of work after the claim even on an idle
    # machine, where the default run (stop at the source, ~0.1 s of simulation) finished before the signal came.
    proc = start(["-m", "sourceseek.cli", "run", "--detector", "noisy", "--out", "o", "--no-progress",
                  "--stop", "never", "--t-final", "600"], tmp_path)
    wait_for(lambda: (tmp_path / "o" / "INCOMPLETE").is_file(), 60, "the claim of --out")
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 143 and "interrupted (SIGTERM)" in out and "Traceback" not in out, out
    o = tmp_path / "o"
    assert not o.exists() or ((o / "INCOMPLETE").is_file() and not (o / "summary.json").exists())
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()], "temporary files or a lock left behind"
