"""sourceseek sweep-compare: two sweeps of the same runs, paired run for run (McNemar, Wilcoxon)."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.stats import binomtest, wilcoxon
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.experiments.sweep_compare import pair_runs, paired_stats, sweep_compare
from sourceseek.experiments.sweep_spec import SweepSpecError


def _row(bg, i, *, reached, collided=False, t=None, score="off", status="ok"):
    return {"run_id": f"{bg}-{i}", "status": status, "axis.background": bg, "axis.start_x_px": 10.0 + i,
            "axis.start_y_px": 5.0, "reached": reached, "collided": collided,
            "time_to_source_s": t if reached else None, "options.gate_score": score, "options.detector": "hybrid",
            "mean_ms_per_frame": 4.0 if score == "off" else 6.0}


def _write(folder, rows):
    folder.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), folder / "runs.parquet")
    return folder


def _sweeps(tmp_path):
    """A and B on 2 backgrounds x 10 starts. A reaches all; B misses starts 0-5 on ocean2 (collides on 0-1) and
    is 0.5 s slower on every grassland start, 0.2 s faster on ocean2's 6-9."""
    a, b = [], []
    for i in range(10):
        a.append(_row("grassland", i, reached=True, t=10.0 + i, score=0.5))
        b.append(_row("grassland", i, reached=True, t=10.5 + i))
        a.append(_row("ocean2", i, reached=True, t=12.0 + i, score=0.5))
        b.append(_row("ocean2", i, reached=i >= 6, collided=i < 2, t=11.8 + i))
    return _write(tmp_path / "new", a), _write(tmp_path / "old", b), a, b


def test_pairs_count_discordant_runs_and_test_them_exactly(tmp_path):
    fa, fb, a, b = _sweeps(tmp_path)
    keys, pairs, ua, ub = pair_runs(a, b)
    assert keys == ["axis.background", "axis.start_x_px", "axis.start_y_px"] and len(pairs) == 20 and ua == ub == 0
    s = paired_stats(pairs)
    assert (s["reached_a"], s["reached_b"], s["a_won"], s["b_won"]) == (20, 14, 6, 0)
    assert s["reach_mcnemar_p"] == pytest.approx(binomtest(6, 6, 0.5).pvalue)  # 2 * 0.5**6
    assert (s["collided_a"], s["collided_b"], s["collided_only_b"]) == (0, 2, 2)
    assert s["both_reached"] == 14 and (s["a_faster"], s["a_slower"]) == (10, 4)
    d = [0.5] * 10 + [-0.2] * 4
    assert s["median_time_b_minus_a_s"] == pytest.approx(0.5)
    assert s["time_wilcoxon_p"] == pytest.approx(wilcoxon(d).pvalue)
    assert (s["ms_per_frame_median_a"], s["ms_per_frame_median_b"]) == (6.0, 4.0)
    assert s["ms_per_frame_ratio_b_over_a_median"] == pytest.approx(4.0 / 6.0)

    md, page = sweep_compare(fa, fb, labels=("new", "old"))
    assert md.parent == fa / "compare-old" and page.is_file()
    text = md.read_text()
    assert "| options.gate_score | 0.5 | \"off\" |" in text  # what differs, and only that
    assert "options.detector" not in text
    assert "| ocean2 | 10 | 10 / 4 | 6 / 0 |" in text and "| grassland | 10 | 10 / 10 | 0 / 0 |" in text
    summ = json.loads((md.parent / "summary.json").read_text())
    assert summ["all"]["a_won"] == 6 and set(summ["by_axis"]) == {"axis.background"}


def test_runs_are_paired_on_their_axes_not_on_their_order(tmp_path):
    _, _, a, b = _sweeps(tmp_path)
    _, pairs, _, _ = pair_runs(a, list(reversed(b)))
    assert all(x["axis.start_x_px"] == y["axis.start_x_px"] and x["axis.background"] == y["axis.background"]
               for x, y in pairs)
    assert paired_stats(pairs)["a_won"] == 6


def test_unpaired_and_failed_runs_are_left_out_and_counted(tmp_path):
    _, _, a, b = _sweeps(tmp_path)
    b = b[:-2] + [_row("ocean2", 99, reached=True, t=1.0), {**b[-1], "status": "error", "reached": False}]
    _, pairs, ua, ub = pair_runs(a, b)
    assert (len(pairs), ua, ub) == (19, 1, 1)
    s = paired_stats(pairs)
    assert s["pairs_skipped"] == 1 and s["pairs_ok"] == 18


def test_sweeps_that_cannot_be_paired_are_refused_with_the_fix(tmp_path):
    _, _, a, b = _sweeps(tmp_path)
    with pytest.raises(SweepSpecError, match="share no axis"):
        pair_runs(a, [{k: v for k, v in r.items() if not k.startswith("axis.")} for r in b])
    with pytest.raises(SweepSpecError, match="same values of the shared axes"):
        pair_runs(a + a[:1], b)
    with pytest.raises(SweepSpecError, match="no run of A has a twin"):
        pair_runs(a, [{**r, "axis.start_y_px": 50.0} for r in b])


def test_the_cli_writes_the_report_and_checks_its_input(tmp_path):
    fa, fb, _, _ = _sweeps(tmp_path)
    r = CliRunner().invoke(app, ["sweep-compare", str(fa), str(fb), "--out", str(tmp_path / "cmp"),
                                 "--labels", "new,old"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "cmp" / "report.html").is_file()
    r = CliRunner().invoke(app, ["sweep-compare", str(fa), str(fb), "--labels", "new"])
    assert r.exit_code == 2 and "--labels" in r.output
    r = CliRunner().invoke(app, ["sweep-compare", str(fa), str(tmp_path / "nowhere")])
    assert r.exit_code == 2 and "runs.parquet" in r.output and "Traceback" not in r.output
