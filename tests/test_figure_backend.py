"""Writing a figure file leaves the user's matplotlib backend alone (a Jupyter session keeps its inline
backend): the file writers draw on bare Figures (sourceseek.io.new_figure), never through pyplot."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.world.scenario import paper_scenario


@pytest.fixture
def svg_backend():
    """A backend other than Agg for the test (svg: no display needed), the previous one restored after."""
    before = matplotlib.get_backend()
    matplotlib.use("svg")
    yield "svg"
    matplotlib.use(before)


class _Blind:
    """A stand-in estimator (finds nothing): a camera run without trained models."""

    render_scale = 2
    input_shape = (120, 200)

    def estimate(self, image):
        from sourceseek.perception.estimators import PositionEstimate

        return PositionEstimate(None, "yolo", 0.0, 0, False, {"total": 0.0})


def test_run_files_and_snapshots_leave_the_backend(svg_backend, tmp_path):
    from sourceseek.closedloop.outputs import write_outputs
    from sourceseek.experiments.reproduce import _write_snapshots

    r = run_closed_loop(paper_scenario(), options=LoopOptions(detector="yolo", camera_rate_hz=10.0, seed=1),
                        t_final=0.5, estimator=_Blind())
    paths = write_outputs(r, tmp_path / "run", animation=False)
    assert matplotlib.get_backend() == svg_backend
    assert paths["trajectory"].stat().st_size > 0 and paths["xy_vs_time"].stat().st_size > 0
    assert _write_snapshots(r, tmp_path / "snap.png", 2).stat().st_size > 0
    assert matplotlib.get_backend() == svg_backend


def test_report_figures_leave_the_backend(svg_backend, tmp_path):
    from sourceseek.experiments.camera_rate import ModeThreshold, RateMode, RatePoint, plot_success_vs_rate
    from sourceseek.experiments.sweep_report import _fig_distributions, _fig_starts
    from sourceseek.perception.evaluate import DEGRADED_SET, _plot_accuracy_vs_time, _plot_error_vs_position

    pt = RatePoint(rate_hz=10.0, n_starts=1, reached=1, collided=0, lost=0, worst_time_s=3.0, frames=30,
                   mean_latency_ms=1.0, wall_s=1.0)
    written = [plot_success_vs_rate([ModeThreshold(RateMode("paper", "noisy"), [pt], 10.0)], tmp_path / "rate.png")]
    rows = [dict(status="ok", reached=i % 2 == 0, collided=False, time_to_source_s=10.0 + i, min_clearance_px=3.0 + i,
                 start_x_px=10.0 + i, start_y_px=20.0, **{"axis.k": i % 2, "scenario.source.center_x": 80.0,
                                                          "scenario.source.center_y": 30.0,
                                                          "scenario.source.radius": 5.0}) for i in range(6)]
    written += [_fig_distributions(rows, ["axis.k"], tmp_path / "dist.png"), _fig_starts(rows, tmp_path / "st.png")]
    truth = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 30.0]])
    runs = {"yolo": {"pos": truth + 0.1}, "rtdetr": {"pos": np.array([[10.0, 20.5], [np.nan, np.nan], [50, 30]])}}
    _plot_error_vs_position(tmp_path / "err.png", runs, truth, ["yolo", "rtdetr"])
    sweep = [dict(ms_estimated=ms, rmse_px=0.2, fail_rate=0.1, random_routing_rmse_px=0.3) for ms in (5.0, 9.0)]
    metrics = {"yolo": dict(ms_mean=5.0, rmse_px=0.3, fail_rate=0.2)}
    _plot_accuracy_vs_time(tmp_path / "acc.png", {DEGRADED_SET: dict(metrics=metrics, threshold_sweep=sweep)})
    written += [tmp_path / "err.png", tmp_path / "acc.png"]
    assert matplotlib.get_backend() == svg_backend
    assert all(p.stat().st_size > 0 for p in written)
