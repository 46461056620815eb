"""scripts/device_train_rtdetr.py end to end on the CPU (``--smoke``): render, train one epoch, export, calibrate,
evaluate, write $OUT within the device tool's limits (the checkpoint in parts), then ``--assemble`` here.

The GPU run itself needs a lent machine (issue 10); this is the part of it that can be checked without one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("ultralytics")
pytest.importorskip("onnx")

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "device_train_rtdetr.py"


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "OUT"}
    env["PYTHONPATH"] = str(REPO / "src")
    env["YOLO_CONFIG_DIR"] = str(cwd / "ultralytics_cfg")
    r = subprocess.run([sys.executable, str(SCRIPT), *args], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    return r


@pytest.mark.slow
def test_smoke_run_writes_what_the_device_tool_brings_back_and_assembles_here(tmp_path):
    out, work = tmp_path / "out", tmp_path / "work"
    # --part-mib 2: the 7 MB checkpoint comes back in 4 parts and the 14 MB ONNX is left out (rebuilt below),
    # as r18's 44 MB checkpoint and 87 MB ONNX are on the device
    _run("--smoke", "--out", str(out), "--work", str(work), "--part-mib", "2", cwd=tmp_path)
    summary = json.loads((out / "summary.json").read_text())
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted(summary["out"]["written"]) and len(files) <= 8 - 1  # one left for the caller's log
    assert all((out / f).stat().st_size <= 16 * 2**20 for f in files)
    assert sum((out / f).stat().st_size for f in files) <= 64 * 2**20
    parts = summary["weights"]["parts"]
    assert len(parts) >= 2 and "results.csv" in files and "rtdetr.onnx" not in files
    assert any("rtdetr.onnx" in s for s in summary["out"]["left_out"])
    assert summary["device"] == "cpu" and summary["epochs_done"] == 1
    info = summary["train_info"]
    assert info["arch"] == "tiny" and info["config"] == "rtdetr-tiny.yaml" and info["device"] == "cpu"
    assert summary["run_state"]["arch"] == "tiny" and summary["dataset"]["reused"] is False
    assert 0.0 < summary["score_threshold"]["threshold"] <= 1.0
    ev = summary["evaluation"]
    assert set(ev["new"]) == set(ev["shipped_tiny"]) == {"clean", "mild", "harsh"}
    assert ev["shipped_tiny"]["clean"]["frames"] == 2 * 4

    asm = tmp_path / "assembled"
    _run("--assemble", str(out), "--out", str(asm), "--data", str(work / "data"), "--phase-frames", "0", cwd=tmp_path)
    from sourceseek.perception.detectors import OnnxDetector

    det = OnnxDetector(asm / "rtdetr" / "rtdetr.onnx", kind="rtdetr")
    assert det.network_input_hw == (128, 160)  # the letterboxed input of the shipped RT-DETR
    assert json.loads(det.metadata["train_info"])["arch"] == "tiny"
    # a damaged part is refused, not exported
    (out / parts[0]).write_bytes(b"x" + (out / parts[0]).read_bytes()[1:])
    r = subprocess.run([sys.executable, str(SCRIPT), "--assemble", str(out), "--out", str(tmp_path / "bad")],
                       env={**os.environ, "PYTHONPATH": str(REPO / "src")}, capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "SHA-256" in r.stderr
