"""The sweep report's map of starts is drawn from rows without the scene's columns (a hand-made runs.parquet:
no scenario.source.* or scenario.obstacle.*): the starts only, its title saying what it could not draw."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq

from sourceseek.experiments import sweep_report as sr

_SCENE = {"scenario.obstacle.center_x": 50.0, "scenario.obstacle.center_y": 30.0, "scenario.obstacle.radius": 5.0,
          "scenario.source.center_x": 80.0, "scenario.source.center_y": 30.0, "scenario.source.radius": 4.0}


def _rows(scene):
    return [{"run_id": f"r{i}", "status": "ok", "error": None, "axis.start_x_px": 10.0 + i, "axis.start_y_px": 5.0,
             "start_x_px": 10.0 + i, "start_y_px": 5.0, "reached": i == 0, "collided": False,
             "time_to_source_s": 4.0 if i == 0 else None, "min_clearance_px": 3.0, "termination": "t_horizon",
             **scene} for i in range(3)]


def _starts_figure(monkeypatch, tmp_path, rows):
    figs = {}
    save = sr.atomic_save_figure

    def keep(fig, path, **kw):
        figs[path.name] = fig
        return save(fig, path, **kw)

    monkeypatch.setattr(sr, "atomic_save_figure", keep)
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "runs.parquet")
    md = sr.sweep_report(tmp_path)[0].read_text(encoding="utf-8")
    assert "![each run's start" in md and (tmp_path / "report" / "starts.png").stat().st_size > 0
    ax = figs["starts.png"].axes[0]
    return ax.get_title(), len(ax.patches), sum(len(c.get_offsets()) for c in ax.collections)


def test_starts_without_the_scene_columns_are_drawn_alone(monkeypatch, tmp_path):
    title, patches, points = _starts_figure(monkeypatch, tmp_path, _rows({}))
    assert (patches, points) == (0, 3)
    assert title == "starts coloured by outcome (source and obstacle not in runs.parquet: not drawn)"


def test_starts_without_the_source_keep_the_obstacle(monkeypatch, tmp_path):
    scene = {k: v for k, v in _SCENE.items() if k.startswith("scenario.obstacle.")}
    title, patches, points = _starts_figure(monkeypatch, tmp_path, _rows(scene))
    assert (patches, points) == (2, 3)  # the disc and its covering diamond
    assert title == "starts coloured by outcome (source not in runs.parquet: not drawn)"


def test_starts_with_the_scene_draw_it(monkeypatch, tmp_path):
    title, patches, points = _starts_figure(monkeypatch, tmp_path, _rows(_SCENE))
    assert (patches, points, title) == (3, 3, "starts coloured by outcome")
