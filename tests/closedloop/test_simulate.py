"""The paper's scene and the hard starts with exact positions (closedloop.simulate)."""

import json

import numpy as np
import pytest

from sourceseek.closedloop.simulate import build_controller, simulate, write_outputs
from sourceseek.control import CallbackMeasurement, HybridSourceSeeker, NoisyMeasurement, SmoothSourceSeeker
from sourceseek.experiments.sweep import find_stalling_start
from sourceseek.world.scenario import ScenarioError, paper_scenario

SC = paper_scenario()


def test_build_controller_converts_pixels_to_units_once():
    sk = build_controller(SC)
    assert isinstance(sk, HybridSourceSeeker)
    assert sk.covering.center == pytest.approx((0.5, 0.3))
    assert sk.covering.radius == pytest.approx(SC.diamond_radius_px / 100)
    assert sk.field.center == pytest.approx((0.9, 0.3))
    assert isinstance(build_controller(SC, baseline="smooth"), SmoothSourceSeeker)
    with pytest.raises(ScenarioError, match="baseline"):
        build_controller(SC, baseline="gradient")


def test_paper_scene_reaches_without_collision(tmp_path):
    res = simulate(SC)
    s = res.summary()
    assert s["reached"] and not s["collided"]
    assert 5.0 < s["time_to_source_s"] < 60.0
    # clearance to the obstacle edge over the whole arc, dither included
    d = np.hypot(*(res.position_px - np.array([50.0, 30.0])).T) - 5.0
    assert s["min_clearance_px"] == pytest.approx(d.min()) and d.min() > 0
    assert np.hypot(*(np.array(s["final_position_px"]) - [90, 30])) <= 7.0
    assert s["v_saturations"] == 0 and s["termination"] == "reached"
    assert set(np.unique(res.q)) <= {1, 2}
    mu = res.mu
    assert np.max(np.abs(np.hypot(*mu.T) - 1)) < 1e-9
    paths = write_outputs(res, tmp_path / "out")
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    for key in ("reached", "collided", "time_to_source_s", "min_clearance_px", "jumps", "final_position_px"):
        assert on_disk[key] == s[key]
    arc = np.load(paths["arc"])
    np.testing.assert_allclose(arc["position_px"], res.position_px)
    assert str(arc["termination"]) == s["termination"] and str(arc["termination_message"]) == s["termination_message"]
    assert paths["trajectory"].stat().st_size > 10_000
    header = (tmp_path / "out" / "arc.csv").read_text().splitlines()[0]
    assert header.startswith("t,j,px,py,mu1,mu2,q") and "x_px" in header


@pytest.mark.parametrize("start", [(10.0, 30.0), (5.0, 31.0)])
def test_starts_behind_the_obstacle_need_a_jump_and_reach(start):
    res = simulate(SC, start_px=start)
    s = res.summary()
    assert s["jumps"] >= 1 and s["reached"] and not s["collided"], s
    assert s["min_clearance_px"] > 0


@pytest.mark.slow
def test_smooth_baseline_stalls_where_the_hybrid_reaches():
    """The topological obstruction: the smooth potential has a saddle behind the obstacle.
    Its stable manifold is found by bisection between starts that pass above and below;
    from there the smooth baseline stalls for the whole 60 s while the hybrid reaches."""
    found = find_stalling_start(SC, x_px=10.0, y_lo_px=15.0, y_hi_px=29.0, baseline="smooth")
    start = (10.0, found["y_px"])
    res = simulate(SC, start_px=start, baseline="smooth")
    smooth = res.summary()
    assert not smooth["reached"] and not smooth["collided"], smooth
    # stalled: the dither-averaged position sits still in front of the obstacle for >= 40 s
    P, t = res.position_px, res.t
    avg = np.array([P[np.searchsorted(t, tt) - 39: np.searchsorted(t, tt) + 40].mean(axis=0)
                    for tt in (10.0, 20.0, 30.0, 40.0, 50.0)])
    assert np.max(np.hypot(*(avg - avg.mean(axis=0)).T)) < 1.5, avg
    assert np.all(avg[:, 0] < SC.obstacle.center[0] - SC.diamond_radius_px)
    hybrid = simulate(SC, start_px=start).summary()
    assert hybrid["reached"] and not hybrid["collided"], hybrid
    assert hybrid["jumps"] >= 1


def test_camera_callback_measurement_in_the_loop():
    calls = []

    def detector(p, t, k):
        calls.append(k)
        return None if k % 10 == 9 else p + np.array([0.2, -0.1])

    m = CallbackMeasurement(detector, rate_hz=50.0, between_frames="dead_reckoning")
    res = simulate(SC, measurement=m, t_final=30.0)
    s = res.summary()
    assert s["reached"] and not s["collided"]
    assert s["frames"] == len(calls) == res.frames.n_frames
    assert s["frames_without_estimate"] == sum(1 for k in calls if k % 10 == 9)
    assert s["measurement_rmse_px"] == pytest.approx(np.hypot(0.2, 0.1))
    assert res.p_hat_px is not None and res.p_hat_px.shape == res.position_px.shape


def test_noisy_measurement_every_step_is_reproducible():
    a = simulate(SC, measurement=NoisyMeasurement(noise_px=0.3, seed=5), t_final=3.0)
    b = simulate(SC, measurement=NoisyMeasurement(noise_px=0.3, seed=5), t_final=3.0)
    np.testing.assert_array_equal(a.position_px, b.position_px)
    assert a.frames.n_frames == a.solution.n_steps + 1


def test_gaussian_plume_field_reaches_and_progress_callback():
    from sourceseek.world.scenario import FieldSpec

    seen = []
    sc = SC.replace(field=FieldSpec(kind="gaussian", sigma_px=40.0))
    res = simulate(sc, start_px=(10.0, 30.0), progress=seen.append)
    s = res.summary()
    assert s["reached"] and not s["collided"] and s["jumps"] >= 1
    assert seen and seen[-1] == pytest.approx(s["time_to_source_s"]) and seen == sorted(seen)


@pytest.mark.parametrize("kw,field", [(dict(mu_angle=float("nan")), "mu_angle"),  # ended at t0 as "non_finite"
                                      (dict(lost_px=float("nan")), "lost_px"),    # never stopped the run
                                      (dict(lost_px=-1.0), "lost_px")])       # stopped it on the map
def test_bad_run_options_name_the_option(kw, field):
    from sourceseek.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        simulate(SC, t_final=0.1, **kw)
    assert err.value.field == field and "Fix:" in str(err.value)


# Starts 3-5 px from the obstacle disc at angles where the map-centre rule alone (the paper map's centre is the
# obstacle's) started the first dither circle into the obstacle and the run collided with exact positions.
NEAR_STARTS = [(50 + 8 * np.cos(np.radians(d)), 30 + 8 * np.sin(np.radians(d))) for d in (60, 150, 240, 330)] + \
              [(50 + 9 * np.cos(np.radians(d)), 30 + 9 * np.sin(np.radians(d))) for d in (120, 210, 270)]


def test_default_dither_direction_turns_the_first_circle_away_from_a_near_obstacle():
    from sourceseek.closedloop.adapter import outward_mu_angle
    from sourceseek.units import units_to_px

    a = float(units_to_px(SC.controller.a))
    (o,) = SC.obstacles
    angs = outward_mu_angle(SC, np.array(NEAR_STARTS))
    for p, ang in zip(NEAR_STARTS, angs):
        c = np.array(p) - a * np.array([np.cos(ang), np.sin(ang)])  # the first circle's centre
        assert np.hypot(*(c - o.center)) - a - o.radius > 0, p  # the whole circle stays outside the disc
        assert outward_mu_angle(SC, p) == pytest.approx(ang)  # scalar and batched agree
    # far from every obstacle the outward direction (map centre -> start) is kept, so existing runs are unchanged
    for p in [(25.0, 5.0), (8.0, 30.0), (60.0, 50.0), (85.0, 10.0)]:
        assert outward_mu_angle(SC, p) == pytest.approx(np.arctan2(p[1] - 30, p[0] - 50))


@pytest.mark.parametrize("start", NEAR_STARTS[:4])
def test_starts_near_the_obstacle_reach_without_collision(start):
    res = simulate(SC, start_px=start, t_final=40)
    assert res.reached and not res.collided, (start, res.summary()["termination"])
