"""Markdown table cells with a ``|`` in them (a user's background file ``a|b.png``): escaped ``\\|`` by the one
helper (io.md_cell), so each stays one cell, and read back as ``|`` by the HTML report's Markdown parser."""

from __future__ import annotations

import html
import re

import pyarrow as pa
import pyarrow.parquet as pq

from sourceseek.experiments.report import Report, _markdown_to_html
from sourceseek.experiments.sweep_report import sweep_report
from sourceseek.io import md_cell
from sourceseek.perception.evaluate import _side_by_side

SEP = re.compile(r"(?<!\\)\|")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in SEP.split(line.strip()[1:-1])]


def _row(bg, i, reached):
    return {"run_id": f"r{i}", "status": "ok", "axis.background": bg, "axis.start_x_px": 10.0 + i,
            "axis.start_y_px": 5.0, "start_x_px": 10.0 + i, "start_y_px": 5.0, "reached": reached, "collided": False,
            "time_to_source_s": 12.0 if reached else None, "min_clearance_px": 3.0, "termination": "t_final",
            "scenario.obstacle.center_x": 50.0, "scenario.obstacle.center_y": 30.0, "scenario.obstacle.radius": 5.0,
            "scenario.source.center_x": 80.0, "scenario.source.center_y": 30.0, "scenario.source.radius": 4.0}


def test_md_cell():
    assert md_cell("a|b.png") == "a\\|b.png" and md_cell("two\nlines") == "two lines" and md_cell(1.5) == "1.5"


def test_sweep_report_keeps_a_background_with_a_pipe_in_one_cell(tmp_path):
    rows = [_row("/data/a|b.png", i, True) for i in range(3)] + [_row("grassland", i + 3, i == 0) for i in range(3)]
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "runs.parquet")
    md, page = sweep_report(tmp_path)
    text = md.read_text(encoding="utf-8")
    lines = text.splitlines()
    head = lines.index(next(ln for ln in lines if ln.startswith("| background |")))
    width = len(_cells(lines[head]))
    body = lines[head + 2:head + 4]
    assert all(len(_cells(ln)) == width for ln in body)
    assert any(_cells(ln)[0] == "/data/a\\|b.png" for ln in body)
    assert "<td>/data/a|b.png</td>" in page.read_text(encoding="utf-8")  # the HTML page shows the name as is
    # the report's Markdown embedded in another report (Report.markdown): the parser honours \|
    back = _markdown_to_html(text, 1)
    assert "<td>/data/a|b.png</td>" in back
    tables = re.findall(r"<table>.*?</table>", back)
    bg = next(t for t in tables if "<th>background</th>" in t)
    assert all(r.count("<td>") == width for r in re.findall(r"<tr>(.*?)</tr>", bg)[1:])


def test_report_table_and_evaluate_regime_header(tmp_path):
    rep = Report("t").table(["name", "n"], [["x|y", 1]])
    md = rep.to_markdown()
    assert "| x\\|y | 1 |" in md
    rep2 = Report("u").markdown(md)
    assert "<td>x|y</td><td>1</td>" in rep2.to_html(tmp_path)
    m = {"rmse_px": 0.1, "miss_rate": 0.0, "gross_rate": 0.0, "ms_mean": 2.0}
    lines = _side_by_side({"regime a|b": {"metrics": {"yolo": m}}}, ["yolo"])
    assert len(_cells(lines[0])) == 2 and _cells(lines[0])[1] == "a\\|b"
    assert len(_cells(lines[2])) == 2
    assert html.escape("a|b") in _markdown_to_html("\n".join(lines), 1)
