"""evaluate's error_vs_position.png (embedded in reproduce's report): each panel's title stays clear of the colour bar,
also for the longest estimator label ("hybrid (tracked ECA, the robust loop's)")."""

from __future__ import annotations

import numpy as np

import sourceseek.perception.evaluate as ev


def test_panel_titles_do_not_run_into_the_colour_bar(tmp_path, monkeypatch):
    saved = []
    monkeypatch.setattr(ev, "atomic_save_figure", lambda fig, path: saved.append(fig))
    truth = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 30.0], [90.0, 50.0]])
    keys = list(ev.ESTIMATOR_LABELS)
    runs = {k: {"pos": truth + 0.1} for k in keys}
    runs[keys[0]]["pos"][1] = np.nan  # a miss: the legend too
    ev._plot_error_vs_position(tmp_path / "err.png", runs, truth, keys)
    fig = saved[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    panels = [ax for ax in fig.axes if ax.get_title()]
    bar = next(ax for ax in fig.axes if not ax.get_title())
    assert len(panels) == len(keys)
    left_of_bar = bar.get_window_extent(renderer).x0
    for ax in panels:
        box = ax.title.get_window_extent(renderer)
        assert box.x1 <= left_of_bar, (ax.get_title(), box.x1, left_of_bar)
