"""Fig. 4's title (trajectory.png, reproduce's figures) names the loop and the camera, so that the robust loop's,
the paper loop's and a degraded camera's figures of the same run are told apart; two lines."""

from __future__ import annotations

import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.closedloop.figures import plot_paper_trajectory
from sourceseek.io import new_figure
from sourceseek.world.scenario import paper_scenario

SCENE = paper_scenario()


def _axes(scene, **opts):
    r = run_closed_loop(scene, options=LoopOptions(**opts), t_final=0.3)
    return plot_paper_trajectory(r, new_figure((7.5, 4.8)).subplots())  # write_outputs' trajectory.png size


@pytest.mark.parametrize("degrade, opts, first, second", [
    (None, dict(detector="oracle"), "hybrid controller, robust loop, oracle perception @ 50 Hz on grassland",
     "camera clean: not reached, 0 jumps"),
    (None, dict(detector="oracle", loop="paper"), "hybrid controller, paper loop, oracle perception @ 50 Hz",
     "camera clean: "),
    ("harsh", dict(detector="oracle", odometry_scale=1.2, odometry_heading_error_deg=10.0),
     "hybrid controller, robust loop, oracle perception @ 50 Hz on grassland",
     "camera harsh, odometry_scale=1.2, odometry_heading_error_deg=10: "),
    ("clean;0.1s=mild", dict(detector="oracle"), "robust loop, oracle", "camera schedule clean;0.1s=mild: "),
    (None, dict(detector="noisy", loop="paper"), "paper loop, noisy perception", "no camera: "),
])
def test_the_title_names_the_loop_and_the_camera(degrade, opts, first, second):
    scene = SCENE if degrade is None else SCENE.replace(degrade=SCENE.degrade.with_text(degrade))
    ax = _axes(scene, **opts)
    lines = ax.get_title().split("\n")
    assert len(lines) == 2 and first in lines[0] and lines[1].startswith(second), lines
    fig = ax.figure
    fig.canvas.draw()
    box = ax.title.get_window_extent(fig.canvas.get_renderer())
    assert 0 <= box.x0 and box.x1 <= fig.bbox.x1, (lines, box, fig.bbox)  # inside the figure's width
