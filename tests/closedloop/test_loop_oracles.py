"""Closed loop with the exact position and the noisy oracle (no trained models needed)."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.world.scenario import ScenarioError, paper_scenario

SCENE = paper_scenario()


def _check_safe_and_reached(s):
    assert s["reached"], s
    assert not s["collided"], s
    assert s["min_clearance_px"] > 0.0
    if tuple(s["start_px"]) == SCENE.robot.start:  # starts near the map edge dither over it by up to a = 5 px
        assert not s["left_map"]


@pytest.mark.parametrize("start", [(25.0, 5.0), (10.0, 30.0)])
def test_exact_position_reaches(start):
    r = run_closed_loop(SCENE, options=LoopOptions(detector="exact"), start_px=start)
    s = r.summary()
    _check_safe_and_reached(s)
    assert s["perception_rmse_px"] == 0.0
    assert s["frames"] == 0


@pytest.mark.parametrize("start", [(25.0, 5.0), (10.0, 30.0), (5.0, 31.0)])
def test_noisy_oracle_with_dropouts_and_outliers_reaches(start):
    # 0.5 px noise, 10% dropped frames, occasional 20 px outliers, camera at 50 Hz with dead reckoning
    opts = LoopOptions(detector="noisy", noise_px=0.5, dropout_prob=0.10, outlier_prob=0.02, outlier_px=20.0,
                       camera_rate_hz=50.0, seed=3)
    r = run_closed_loop(SCENE, options=opts, start_px=start)
    s = r.summary()
    _check_safe_and_reached(s)
    frames = r.sim.frames.arrays()
    # the dropped frames and the gated outliers are counted, not silently replaced
    assert s["frames_without_estimate"] == int((~frames["had_estimate"]).sum())
    assert 0.05 * s["frames"] < s["frames_without_estimate"] < 0.25 * s["frames"]
    # accepted estimates carry only the Gaussian noise: sqrt(2) * 0.5 px RMS Euclidean; over all frames
    # (what the noisy oracle said) the 20 px outliers count too
    assert 0.5 < s["perception_rmse_accepted_px"] < 1.0
    assert s["perception_rmse_px"] > 2.0 * s["perception_rmse_accepted_px"]
    assert s["gated_frames"] >= 1


def test_gate_rejects_outliers_that_would_otherwise_reach_the_controller():
    base = dict(detector="noisy", noise_px=0.5, dropout_prob=0.0, outlier_prob=0.05, outlier_px=20.0, seed=1)
    gated = run_closed_loop(SCENE, options=LoopOptions(**base), t_final=5.0)
    open_ = run_closed_loop(SCENE, options=LoopOptions(**base, gate_px="off"), t_final=5.0)
    e_gated = gated.sim.frames.error_px(accepted_only=True)
    e_open = open_.sim.frames.error_px(accepted_only=True)
    assert np.nanmax(gated.sim.frames.error_px()) > 15.0  # the log keeps what the perception said
    assert np.nanmax(e_open) > 15.0          # outliers pass without the gate
    assert np.nanmax(e_gated) < 5.0          # and are rejected with it
    assert gated.summary()["gated_frames"] > 0


def test_fig4_draws_the_rejected_estimates_as_dots_not_as_the_perceived_path():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sourceseek.closedloop.figures import plot_paper_trajectory

    base = dict(detector="noisy", noise_px=0.5, dropout_prob=0.0, outlier_prob=0.05, outlier_px=20.0, seed=1)
    r = run_closed_loop(SCENE, options=LoopOptions(**base), t_final=5.0)
    fa = r.sim.frames.arrays()
    n_gated = int(fa["gated"].sum())
    assert n_gated > 0
    fig, ax = plt.subplots()
    plot_paper_trajectory(r, ax)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    path = next(ln for lab, ln in lines.items() if lab.startswith("perceived (noisy"))
    assert f"{n_gated} gated: dots" in path.get_label()
    # the dashed path holds exactly the accepted estimates; the dots, the rejected ones
    xy = np.asarray(path.get_xydata(), float)
    accepted = fa["had_estimate"] & ~fa["gated"]
    assert np.isfinite(xy[:, 0]).sum() == accepted.sum()
    np.testing.assert_allclose(xy[np.isfinite(xy[:, 0])], fa["measured_px"][accepted])
    dots = [ln for lab, ln in lines.items() if lab.startswith("_") and len(ln.get_xydata()) == n_gated]
    assert dots and np.allclose(np.asarray(dots[0].get_xydata()), fa["measured_px"][fa["gated"]])
    plt.close(fig)


def test_dead_reckoning_survives_a_camera_rate_where_zoh_degrades():
    # same noiseless camera at 10 Hz: dead reckoning keeps the estimate within a fraction of the dither,
    # the zero-order hold lets it lag by up to a dither period of motion
    dr = run_closed_loop(SCENE, options=LoopOptions(detector="noisy", noise_px=0.0, dropout_prob=0.0,
                                                    outlier_prob=0.0, camera_rate_hz=10.0,
                                                    between_frames="dead_reckoning"), t_final=3.0)
    zoh = run_closed_loop(SCENE, options=LoopOptions(detector="noisy", noise_px=0.0, dropout_prob=0.0,
                                                     outlier_prob=0.0, camera_rate_hz=10.0,
                                                     between_frames="zoh"), t_final=3.0)
    lag = lambda r: float(np.sqrt(np.mean(np.sum((r.sim.p_hat_px - r.sim.position_px) ** 2, axis=1))))
    assert lag(dr) < 0.05
    assert lag(zoh) > 2.0


def test_loop_options_reject_bad_input():
    with pytest.raises(ScenarioError, match="loop.detector"):
        LoopOptions(detector="resnet")
    with pytest.raises(ScenarioError, match="loop.camera_rate_hz"):
        LoopOptions(camera_rate_hz=-5)
    with pytest.raises(ScenarioError, match="loop.between_frames"):
        LoopOptions(between_frames="hold")
    with pytest.raises(ScenarioError, match="loop.gate_px"):
        LoopOptions(gate_px=0.0)


def test_robot_out_of_view_is_counted_not_raised(monkeypatch):
    # Near the map edge the 5 px dither carries the robot outside the camera's view. Such frames give
    # no estimate and are counted; they never reach the detector (nor raise in the renderer).
    import sourceseek.perception as perception
    from sourceseek.perception.estimators import PositionEstimate

    seen = []

    class NoDetection:  # a detector that never finds the robot: p_hat stays at the start
        render_scale = 1

        def estimate(self, image):
            seen.append(image.shape)
            return PositionEstimate(position_px=None, model="yolo", confidence=0.0, n_detections=0,
                                    off_map=False, timings_ms={"total": 0.1})

    monkeypatch.setattr(perception, "load_estimator", lambda *a, **k: NoDetection())
    res = run_closed_loop(SCENE, options=LoopOptions(detector="yolo", camera_rate_hz=50.0), start_px=(25.0, 0.5),
                          t_final=2.0)
    s = res.summary()
    assert s["frames_out_of_view"] > 0
    assert len(seen) + s["frames_out_of_view"] == s["frames"]
    assert s["frames_without_estimate"] == s["frames"]
    assert s["frames_per_model"] == {"yolo": len(seen)}


def test_one_per_frame_record_holds_what_the_perception_reported(monkeypatch):
    # FrameLog is the run's only per-frame record: the measurement seam logs, in the same row as the
    # position, the model, confidence, detections and stage times the perception reported; the summary,
    # frame_arrays and to_pandas("frames") read that row
    import sourceseek.perception as perception
    from sourceseek.perception.estimators import PositionEstimate

    class Scripted:  # a perception with a known report per frame
        render_scale = 2

        def __init__(self):
            self.k = 0

        def estimate(self, image):
            self.k += 1
            return PositionEstimate(position_px=np.array([25.0 + 0.01 * self.k, 5.0]),
                                    model="rtdetr" if self.k % 3 == 0 else "yolo", confidence=0.5 + 1e-3 * self.k,
                                    n_detections=1 + self.k % 2, off_map=False,
                                    timings_ms={"eca": 0.25, "infer": 1.0, "total": 1.5})

    monkeypatch.setattr(perception, "load_estimator", lambda *a, **k: Scripted())
    res = run_closed_loop(SCENE, options=LoopOptions(detector="hybrid", camera_rate_hz=50.0, loop="paper"),
                          t_final=1.0)
    fr = res.frames
    assert fr is res.sim.frames is res.sim.measurement.log
    a = res.frame_arrays()
    n = fr.n_frames
    assert n == 51 and {len(v) for v in a.values()} == {n}
    k = np.arange(1, n + 1)
    assert list(a["model"]) == ["rtdetr" if i % 3 == 0 else "yolo" for i in k]
    np.testing.assert_allclose(a["confidence"], 0.5 + 1e-3 * k)
    np.testing.assert_array_equal(a["n_detections"], 1 + k % 2)
    np.testing.assert_allclose(a["measured_px"][:, 0], 25.0 + 0.01 * k)  # the same row as the position
    assert (a["ms_infer"] == 1.0).all() and (a["ms_pre"] == 0.0).all() and (a["ms_render"] > 0).all()
    np.testing.assert_allclose(a["ms_total"], a["ms_render"] + 1.5)
    assert a["in_view"].all() and a["had_estimate"].all()
    s = res.summary()
    assert s["frames_per_model"] == {"yolo": int(np.sum(k % 3 != 0)), "rtdetr": int(np.sum(k % 3 == 0))}
    assert s["mean_ms_per_stage"]["infer"] == 1.0 and s["mean_ms_per_stage"]["eca"] == 0.25
    assert s["frames_out_of_view"] == 0 and s["frames"] == n
    pd = pytest.importorskip("pandas")
    df = res.to_pandas("frames")
    assert isinstance(df, pd.DataFrame) and len(df) == n and list(df["model"]) == list(a["model"])
    assert {"true_px_x", "measured_px_y", "confidence", "ms_total", "gated", "latency_s"} <= set(df.columns)


def test_odometry_error_enters_dead_reckoning_and_the_loop_still_reaches():
    kw = dict(detector="noisy", noise_px=0.0, dropout_prob=0.0, outlier_prob=0.0, camera_rate_hz=2.0)
    lag = lambda r: float(np.sqrt(np.mean(np.sum((r.sim.p_hat_px - r.sim.position_px) ** 2, axis=1))))
    perfect = run_closed_loop(SCENE, options=LoopOptions(**kw))
    biased = run_closed_loop(SCENE, options=LoopOptions(**kw, odometry_scale=1.2, odometry_heading_error_deg=10.0))
    assert lag(perfect) < 1e-6          # perfect odometry: the frame resets nothing
    assert lag(biased) > 0.5            # 20% / 10 deg odometry error shows between frames
    s = biased.summary()
    assert s["reached"] and not s["collided"]
    assert s["measurement"]["odometry_scale"] == 1.2
    with pytest.raises(ScenarioError, match="loop.odometry_scale"):
        LoopOptions(odometry_scale=0.0)


def _odometry_identity_residual(r, scale, heading_deg):
    """max |(p_hat - p0) - G (p - p0)| over the run (px): dead reckoning alone integrates G u, p' = u."""
    th = np.radians(heading_deg)
    G = scale * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    P, H = r.sim.position_px, r.sim.p_hat_px
    return float(np.max(np.abs((H - H[0]) - (P - P[0]) @ G.T)))


def test_odometry_only_is_the_exact_run_with_perfect_odometry():
    # no camera at all: the known start, then dead reckoning; with G = I the estimate is the position, so the
    # run is the exact position's (the baseline that shows a perception source doing nothing)
    exact = run_closed_loop(SCENE, options=LoopOptions(detector="exact"))
    odo = run_closed_loop(SCENE, options=LoopOptions(detector="odometry"))
    s = odo.summary()
    _check_safe_and_reached(s)
    assert s["frames"] > 0 and s["frames_without_estimate"] == s["frames"] and s["frames_accepted"] == 0
    assert s["measurement"]["kind"] == "OdometryOnlyMeasurement"
    assert abs(s["time_to_source_s"] - exact.summary()["time_to_source_s"]) < 0.05
    assert _odometry_identity_residual(odo, 1.0, 0.0) < 1e-9


def test_odometry_only_ends_where_the_odometry_error_puts_it():
    # 20 % / 10 deg odometry error and nothing to correct it: p_hat - p0 = G (p - p0) along the whole run, the
    # controller takes p_hat to the source, so the robot ends near p0 + G^-1 (source - p0), not at the source
    r = run_closed_loop(SCENE, options=LoopOptions(detector="odometry", odometry_scale=1.2,
                                                   odometry_heading_error_deg=10.0), t_final=40.0)
    s = r.summary()
    assert not s["reached"] and not s["collided"]
    assert _odometry_identity_residual(r, 1.2, 10.0) < 1e-6
    th = np.radians(10.0)
    G = 1.2 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    p0, src = np.asarray(SCENE.robot.start, float), np.asarray(SCENE.source.center, float)
    predicted = p0 + np.linalg.solve(G, src - p0)
    assert np.linalg.norm(r.sim.averaged_position_px()[1][-1] - predicted) < 3.0
    assert np.linalg.norm(predicted - src) > 10.0  # far outside the source disc: the failure is visible


def test_odometry_only_under_the_paper_loop_holds_the_start():
    r = run_closed_loop(SCENE, options=LoopOptions(detector="odometry", loop="paper"), t_final=3.0)
    H = r.sim.p_hat_px
    assert np.all(H == H[0]) and not r.summary()["reached"]


def test_a_camera_run_carried_by_perfect_dead_reckoning_is_flagged():
    from sourceseek.closedloop.camera import dead_reckoning_warning

    w = dead_reckoning_warning(LoopOptions(detector="hybrid"), 906, 637)  # session 6's harsh grassland run
    assert w and "70%" in w and "--detector odometry" in w and "--odometry-scale" in w
    assert dead_reckoning_warning(LoopOptions(detector="hybrid"), 906, 400) is None        # most frames seen
    assert dead_reckoning_warning(LoopOptions(detector="yolo", odometry_scale=1.2), 906, 900) is None
    assert dead_reckoning_warning(LoopOptions(detector="yolo", odometry_heading_error_deg=5.0), 906, 900) is None
    assert dead_reckoning_warning(LoopOptions(detector="yolo", loop="paper"), 906, 900) is None  # ZOH: no DR
    for no_camera in ("exact", "noisy", "odometry"):
        assert dead_reckoning_warning(LoopOptions(detector=no_camera), 906, 906) is None
    assert dead_reckoning_warning(LoopOptions(detector="yolo"), 0, 0) is None


def test_the_camera_loop_takes_the_initial_dither_direction():
    # mu_angle goes through to the simulator (it had no such option: the camera loop always started outward)
    from sourceseek.closedloop.simulate import outward_mu_angle

    start = (54.0, 36.93)  # 3 px from the disc: the default turns the first dither circle away from it
    opts = LoopOptions(detector="oracle", camera_rate_hz=50, loop="paper", seed=0)
    r = run_closed_loop(SCENE, options=opts, start_px=start, t_final=0.05, mu_angle=1.25)
    assert r.sim.extra["mu_angle"] == pytest.approx(1.25)
    assert r.sim.mu[0] == pytest.approx([np.cos(1.25), np.sin(1.25)])
    d = run_closed_loop(SCENE, options=opts, start_px=start, t_final=0.05)
    assert d.sim.extra["mu_angle"] == pytest.approx(outward_mu_angle(SCENE, start))
