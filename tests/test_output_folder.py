"""The output-folder policy (issue 13, items 3, 4, 8, 9, 14): one writer per folder, no stale or
foreign files mixed in, --out checked first, an interrupted run says it is incomplete."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.errors import OutputFolderError
from sourceseek.io import INCOMPLETE_NAME, LOCK_NAME, atomic_write_json, output_folder

SRC = str(Path(__file__).resolve().parents[1] / "src")


def test_a_second_writer_is_refused_and_the_lock_goes_with_the_first(tmp_path):
    claim = ("import sys; from sourceseek.io import output_folder\n"
             "from sourceseek.errors import OutputFolderError\n"
             "try:\n    with output_folder(sys.argv[1], command='run', outputs=('summary.json',)): pass\n"
             "except OutputFolderError as e:\n    print(e); sys.exit(2)\n")
    env = {**os.environ, "PYTHONPATH": SRC}
    with output_folder(tmp_path / "o", command="run", outputs=("summary.json",)):
        assert (tmp_path / "o" / INCOMPLETE_NAME).is_file()
        other = subprocess.run([sys.executable, "-c", claim, str(tmp_path / "o")], env=env, capture_output=True,
                               text=True, timeout=60)
        assert other.returncode == 2, other.stdout + other.stderr
        assert "being written by another sourceseek process" in other.stdout and f"pid {os.getpid()}" in other.stdout
        atomic_write_json(tmp_path / "o" / "summary.json", {"ok": 1})
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["summary.json"]  # no lock, no INCOMPLETE
    again = subprocess.run([sys.executable, "-c", claim, str(tmp_path / "o")], env=env, capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 0, again.stdout + again.stderr


def test_foreign_files_are_refused_without_force_and_left_alone_with_it(tmp_path):
    (tmp_path / "thesis.tex").write_text("mine")
    with pytest.raises(OutputFolderError, match=r"does not write \(thesis.tex\)"):
        with output_folder(tmp_path, command="run", outputs=("summary.json",)):
            pass
    assert not (tmp_path / INCOMPLETE_NAME).exists()
    with output_folder(tmp_path, command="run", outputs=("summary.json",), force=True):
        atomic_write_json(tmp_path / "summary.json", {})
    assert (tmp_path / "thesis.tex").read_text() == "mine"


def test_out_that_is_a_file_or_read_only_is_refused_before_any_work(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    t0 = time.perf_counter()
    for cmd in (["run", "--detector", "exact", "--no-progress"], ["simulate", "--no-progress"],
                ["evaluate", "--frames", "2"], ["dataset", "--n", "2", "--quiet"]):
        r = CliRunner().invoke(app, [*cmd, "--out", str(f)])
        assert r.exit_code == 2 and "out (--out)" in r.output and "is a file, not a folder" in r.output, r.output
        assert "Traceback" not in r.output
    assert time.perf_counter() - t0 < 20  # refused up front, not after the work
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        r = CliRunner().invoke(app, ["evaluate", "--frames", "2", "--out", str(ro / "x")])
        assert r.exit_code == 2 and "not writable" in r.output, r.output


def _summary_matches_arc(out: Path) -> bool:
    s = json.loads((out / "summary.json").read_text())
    p0 = np.load(out / "arc.npz")["position_px"][0]
    return bool(np.allclose(p0, s["start_px"]))


def test_a_rerun_removes_its_stale_outputs_and_lists_what_it_wrote(tmp_path):
    out = tmp_path / "o"
    toml = tmp_path / "s.toml"
    toml.write_text("[sim]\nt_final = 1\n")
    r = CliRunner().invoke(app, ["run", "--detector", "noisy", "--scenario", str(toml), "--out", str(out),
                                 "--no-progress"])
    assert r.exit_code == 0, r.output
    assert (out / "frames.npz").is_file() and (out / "xy_vs_time.png").is_file()
    r = CliRunner().invoke(app, ["run", "--detector", "exact", "--no-animation", "--scenario", str(toml),
                                 "--out", str(out), "--no-progress"])
    assert r.exit_code == 0, r.output
    assert not (out / "frames.npz").exists() and not (out / "xy_vs_time.png").exists()
    assert "frames.npz" not in r.output and "camera.gif" not in r.output and "summary.json" in r.output
    assert json.loads((out / "summary.json").read_text())["detector"] == "exact"


@pytest.mark.slow
def test_two_concurrent_runs_into_one_folder_never_mix(tmp_path):
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": SRC}
    slow, fast = tmp_path / "a.toml", tmp_path / "b.toml"
    # the first writer runs its whole 600 s horizon (--stop never): seconds of work, so it still holds the folder
    # when the second one (a fresh interpreter) arrives, even on an idle machine
    slow.write_text("[robot]\nstart = [25, 5]\n[sim]\nt_final = 600\n")
    fast.write_text("[robot]\nstart = [10, 50]\n[sim]\nt_final = 1\n")
    cmd = [sys.executable, "-m", "sourceseek.cli", "run", "--detector", "exact", "--no-progress", "--out", str(out)]
    a = subprocess.Popen([*cmd, "--scenario", str(slow), "--stop", "never"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    t0 = time.monotonic()
    while not (out / LOCK_NAME).exists() and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    b = subprocess.run([*cmd, "--scenario", str(fast)], env=env, capture_output=True, text=True, timeout=120)
    a_out = a.communicate(timeout=300)[0]
    assert a.returncode == 0, a_out
    assert b.returncode == 2 and "out (--out)" in b.stderr and "being written by another sourceseek process" in \
        b.stderr, b.stderr
    assert _summary_matches_arc(out) and json.loads((out / "summary.json").read_text())["start_px"] == [25.0, 5.0]
    assert not (out / INCOMPLETE_NAME).exists()


def test_an_interrupted_run_leaves_a_folder_that_says_incomplete(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out, command="run", outputs=("summary.json", "arc.npz")):
            atomic_write_json(out / "arc.npz", {})
            raise KeyboardInterrupt
    text = (out / INCOMPLETE_NAME).read_text()
    assert "INCOMPLETE" in text and "interrupted" in text and "summary.json" in text
    assert not (out / "summary.json").exists() and not (out / LOCK_NAME).exists()


def test_a_refused_dataset_call_does_not_poison_its_folder(tmp_path):
    out = tmp_path / "d"
    r = CliRunner().invoke(app, ["dataset", "--out", str(out), "--n", "4", "--quiet", "--trajectory-fraction", "2"])
    assert r.exit_code == 2 and "trajectory_fraction" in r.output, r.output
    assert not out.exists()
    r = CliRunner().invoke(app, ["dataset", "--out", str(out), "--n", "4", "--quiet", "--scale", "1"])
    assert r.exit_code == 0, r.output
    assert (out / "data.yaml").is_file() and not (out / INCOMPLETE_NAME).exists()
