"""The sweep report's throughput paragraph writes its counts in the singular for 1: 1 worker, 1 run."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sourceseek.experiments.sweep_report import sweep_report


def _row(i):
    return {"run_id": f"r{i}", "status": "ok", "error": None, "axis.start_x_px": 10.0 + i, "axis.start_y_px": 5.0,
            "start_x_px": 10.0 + i, "start_y_px": 5.0, "reached": True, "collided": False, "time_to_source_s": 4.0,
            "min_clearance_px": 3.0, "termination": "reached", "scenario.obstacle.center_x": 50.0,
            "scenario.obstacle.center_y": 30.0, "scenario.obstacle.radius": 5.0, "scenario.source.center_x": 80.0,
            "scenario.source.center_y": 30.0, "scenario.source.radius": 4.0}


@pytest.mark.parametrize("workers, computed, text", [(1, 1, "(1 run in 12 s, 1 worker, scheduler local)"),
                                                     (4, 2, "(2 runs in 12 s, 4 workers, scheduler local)")])
def test_throughput_counts_are_singular_for_one(tmp_path, workers, computed, text):
    pq.write_table(pa.Table.from_pylist([_row(0), _row(1)]), tmp_path / "runs.parquet")
    (tmp_path / "sweep.json").write_text(json.dumps({"name": "t", "runs_per_hour": 300.0, "computed_now": computed,
                                                     "compute_wall_s": 12.0, "workers": workers,
                                                     "scheduler": "local"}), encoding="utf-8")
    md = sweep_report(tmp_path)[0].read_text(encoding="utf-8")
    para = next(ln for ln in md.splitlines() if ln.startswith("Throughput of the last invocation"))
    assert text in para
