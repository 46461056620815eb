"""The sweep report's table of runs that did not reach shows why a run that raised failed: the first line of its
error, also when runs.parquet has a termination column (every sweep's, None in an error row)."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq

from sourceseek.experiments.sweep_report import sweep_report


def _row(i, **kw):
    row = {"run_id": f"r{i}", "status": "ok", "error": None, "axis.start_x_px": 10.0 + i, "axis.start_y_px": 5.0,
           "start_x_px": 10.0 + i, "start_y_px": 5.0, "reached": False, "collided": False, "time_to_source_s": None,
           "min_clearance_px": 3.0, "termination": "t_horizon", "scenario.obstacle.center_x": 50.0,
           "scenario.obstacle.center_y": 30.0, "scenario.obstacle.radius": 5.0, "scenario.source.center_x": 80.0,
           "scenario.source.center_y": 30.0, "scenario.source.radius": 4.0}
    return {**row, **kw}


def test_an_error_row_shows_its_error_not_an_empty_termination(tmp_path):
    rows = [_row(0), _row(1, status="error", reached=None, collided=None, min_clearance_px=None, termination=None,
                          error="ValueError: the detector's input is empty\nTraceback (most recent call last):\n  ...")]
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "runs.parquet")
    md = sweep_report(tmp_path)[0].read_text(encoding="utf-8")
    lines = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| r")}
    assert "| error | (11.00, 5.00) | ValueError: the detector's input is empty | – |" in lines["r1"]
    assert "Traceback" not in md
    assert "| not reached | (10.00, 5.00) | t_horizon | 3.00 |" in lines["r0"]
