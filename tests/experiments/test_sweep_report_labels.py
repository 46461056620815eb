"""A bool axis (occlusion) is labelled yes / no in the sweep report's per-axis and per-group tables and in
sweep-compare's, as the table of runs that did not reach labels it; other values as written."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq

from sourceseek.experiments.sweep_compare import sweep_compare
from sourceseek.experiments.sweep_report import sweep_report


def _rows(reached_first: bool):
    out = []
    for i in range(4):
        occ, scale = bool(i % 2), (1.0005, 1.001)[i // 2]
        out.append({"run_id": f"r{i}", "status": "ok", "error": None, "axis.start_x_px": 10.0 + i,
                    "axis.start_y_px": 5.0, "axis.occlusion": occ, "axis.odometry_scale": scale,
                    "start_x_px": 10.0 + i, "start_y_px": 5.0, "reached": i == 0 and reached_first, "collided": False,
                    "time_to_source_s": 4.0 if i == 0 and reached_first else None, "min_clearance_px": 3.0,
                    "termination": "t_horizon", "scenario.obstacle.center_x": 50.0,
                    "scenario.obstacle.center_y": 30.0, "scenario.obstacle.radius": 5.0,
                    "scenario.source.center_x": 80.0, "scenario.source.center_y": 30.0, "scenario.source.radius": 4.0})
    return out


def _first_cells(md: str, header: str) -> list[list[str]]:
    lines = md.splitlines()
    i = lines.index(next(ln for ln in lines if ln.startswith(header)))
    body = []
    for ln in lines[i + 2:]:
        if not ln.startswith("|"):
            break
        body.append([c.strip() for c in ln.strip("|").split("|")][:2])
    return body


def test_bool_axis_values_read_yes_and_no(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for folder, first in ((a, True), (b, False)):
        folder.mkdir()
        pq.write_table(pa.Table.from_pylist(_rows(first)), folder / "runs.parquet")
    md = sweep_report(a)[0].read_text(encoding="utf-8")
    assert [c[0] for c in _first_cells(md, "| occlusion |")] == ["no", "yes"]
    assert [c[0] for c in _first_cells(md, "| odometry_scale |")] == ["1.0005", "1.001"]
    assert sorted(_first_cells(md, "| occlusion | odometry_scale |")) == [["no", "1.0005"], ["no", "1.001"],
                                                                           ["yes", "1.0005"], ["yes", "1.001"]]
    assert "True" not in md and "False" not in md
    cmp = sweep_compare(a, b)[0].read_text(encoding="utf-8")
    assert [c[0] for c in _first_cells(cmp, "| occlusion |")] == ["no", "yes"]
