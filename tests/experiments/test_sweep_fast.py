"""The fast sweep loop: ROI crops are windows of the full network input, ROI boxes match full-frame boxes,
and lockstep batching gives the standard loop's runs."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.experiments.sweep_fast import RoiDetector
from sourceseek.experiments.sweep_run import execute_runs
from sourceseek.experiments.sweep_spec import build_spec, plan_runs


@pytest.fixture(scope="module")
def yolo():
    from sourceseek.perception import load_estimator

    return load_estimator("yolo").detector


def test_roi_crop_is_a_window_of_the_network_input_and_finds_the_same_boxes(yolo):
    from sourceseek.world import Camera
    from sourceseek.world.scenario import paper_scenario

    roi = RoiDetector(yolo)
    cam = Camera.from_scenario(paper_scenario(), scale=yolo.render_scale, seed=0)
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(1, 99, 24), rng.uniform(1, 59, 24)])
    P[:4] = [(1, 1), (99, 59), (1, 59), (99, 1)]  # corners: the crop is clamped to the input
    ims = np.stack([cam.render(p, i) for i, p in enumerate(P)])
    for im, p in zip(ims, P):
        r0, c0 = roi._origin(p)
        assert r0 % 32 == 0 and c0 % 32 == 0
        full = yolo.geometry.to_input(im[None])[0].transpose(1, 2, 0) * 255.0
        np.testing.assert_allclose(roi._crop_input(im, r0, c0), full[r0:r0 + 64, c0:c0 + 64], atol=1e-3)
    origins = [roi._origin(p) for p in P]
    small = RoiDetector(yolo, crop_hw=(32, 32), align=8)  # the fast loop's default crop, centred within 4 px
    for r in (roi, small):
        o = [r._origin(p) for p in P]
        np.testing.assert_array_equal(r.crops_batch(ims, o), np.stack([r._crop_input(im, *q) for im, q in zip(ims, o)]))
    assert origins == [roi._origin(p) for p in P]
    res, tm = roi.detect_batch(ims, P + 0.8)  # a prediction 1.1 px off
    assert set(tm) == {"pre", "infer", "post"}
    for r, im, p in zip(res, ims, P):
        full = yolo.detect(im).detections
        if r is None:  # lost: must be a frame where the full frame finds nothing usable either, or an edge case
            continue
        d = r.detections
        assert np.hypot(*(d.centers_px[d.best()] - full.centers_px[full.best()])) < 0.05
    assert sum(r is not None for r in res) >= 20


@pytest.mark.slow
def test_lockstep_batches_give_the_standard_loop(tmp_path):
    base = {"name": "f", "seed": 2, "t_final": 1.0}
    axes = {"start": {"random": 2}}
    std = build_spec({"sweep": base, "options": {"detector": "hybrid"}, "axes": axes})
    fast = build_spec({"sweep": {**base, "fast": True, "lockstep": 2, "roi": False}, "options": {"detector": "hybrid"},
                       "axes": axes})
    threads = build_spec({"sweep": {**base, "fast": True, "lockstep": 2, "roi": False, "vector": False},
                          "options": {"detector": "hybrid"}, "axes": axes})
    rows_std = execute_runs([r.to_dict() for r in plan_runs(std)])
    rows_fast = execute_runs([r.to_dict() for r in plan_runs(fast)])  # one scene: the vectorised driver
    rows_thr = execute_runs([r.to_dict() for r in plan_runs(threads)])  # one thread per run
    assert [r["fast.driver"] for r in rows_fast] == ["vector"] * 2 and "fast.driver" not in rows_thr[0]
    for a, b in [(a, b) for a, b, c in zip(rows_std, rows_fast, rows_thr) for b in (b, c)]:
        assert a["status"] == b["status"] == "ok", (a.get("error"), b.get("error"))
        assert b["lockstep_batch"] == 2 and b["roi_full_frames"] == b["frames"] - b["frames_out_of_view"]
        assert (a["start_x_px"], a["frames"], a["jumps"], a["steps"], a["termination"], a["frames_gated"]) == \
            (b["start_x_px"], b["frames"], b["jumps"], b["steps"], b["termination"], b["frames_gated"])
        assert b["final_position_x_px"] == pytest.approx(a["final_position_x_px"], abs=1e-3)
        assert b["final_position_y_px"] == pytest.approx(a["final_position_y_px"], abs=1e-3)
        assert b["min_clearance_px"] == pytest.approx(a["min_clearance_px"], abs=1e-3)
        assert b["perception_rmse_px"] == pytest.approx(a["perception_rmse_px"], abs=1e-3)
    roi = build_spec({"sweep": {**base, "fast": True, "lockstep": 2}, "options": {"detector": "hybrid"}, "axes": axes})
    rows_roi = execute_runs([r.to_dict() for r in plan_runs(roi)])
    for a, b in zip(rows_std, rows_roi):
        assert b["roi_full_frames"] >= 1 and b["roi_frames"] > 0.9 * (b["frames"] - b["frames_out_of_view"])
        assert abs(b["perception_rmse_px"] - a["perception_rmse_px"]) < 0.02
        assert np.hypot(b["final_position_x_px"] - a["final_position_x_px"],
                        b["final_position_y_px"] - a["final_position_y_px"]) < 0.5


def test_fast_options_are_checked():
    from sourceseek.errors import ConfigError

    with pytest.raises(ConfigError) as e:
        build_spec({"sweep": {"lockstep": 4}})
    assert e.value.field == "sweep.lockstep"
    with pytest.raises(ConfigError) as e:
        build_spec({"sweep": {"fast": True, "lockstep": 0}})
    assert e.value.field == "sweep.lockstep"


def test_loop_settings_the_fast_loop_does_not_know_send_the_run_to_the_standard_loop(monkeypatch):
    import dataclasses

    from sourceseek.closedloop.camera import LoopOptions
    from sourceseek.experiments import sweep_fast
    from sourceseek.world.scenario import paper_scenario

    opts = dataclasses.asdict(LoopOptions())
    assert sweep_fast._unsupported_options(opts, paper_scenario().to_dict()) == []
    # a loop option added later (simulated: one the fast loop is told it does not implement) and a new table
    monkeypatch.setattr(sweep_fast, "FAST_OPTION_FIELDS", sweep_fast.FAST_OPTION_FIELDS - {"gate_reset_frames"})
    later = {**paper_scenario().to_dict(), "loop": {"preset": "robust"}}
    assert sweep_fast._unsupported_options({**opts, "gate_reset_frames": 7}, later) == ["gate_reset_frames", "[loop]"]
    assert sweep_fast._unsupported_options(opts, paper_scenario().to_dict()) == []  # at its default: fine


@pytest.mark.parametrize("between_frames", ["dead_reckoning", "zoh"])
def test_the_batched_sampled_controller_steps_as_the_scalar_one(between_frames):
    from sourceseek.closedloop.simulate import build_controller
    from sourceseek.control import LoopConfig, SampledMeasurement
    from sourceseek.world.scenario import paper_scenario

    meas = SampledMeasurement(rate_hz=50.0, loop=LoopConfig(between_frames=between_frames))
    seeker = build_controller(paper_scenario())
    hds = seeker.build(meas, dt=1e-3)
    scalar = hds.system
    rng = np.random.default_rng(1)
    n = 64
    ang = rng.uniform(0, 2 * np.pi, n)
    P = np.column_stack([rng.uniform(0.05, 0.95, n), rng.uniform(0.05, 0.55, n)])
    X = np.column_stack([P, np.cos(ang), np.sin(ang), rng.integers(1, 3, n).astype(float),
                         P + rng.normal(0, 0.01, (n, 2))])  # p_hat a little off p
    X[:4, 5:7] = [(0.5, 0.3), (0.46, 0.3), (0.5, 0.26), (0.55, 0.3)]  # near and at the obstacle: V saturates
    batch = seeker.build_batch(meas, per_copy_stats=n)
    C, D, vq = batch.system.sets(X, 0.0, np.zeros(n))
    Y = batch.system.flow_step(np.asfortranarray(X), 0.0, np.zeros(n), 1e-3, vq)
    sat = []
    for i in range(n):
        c, d, v = scalar.sets(list(X[i]), 0.0, 0)
        assert (bool(C[i]), bool(D[i])) == (c, d) and vq[i] == pytest.approx(v, rel=1e-12)
        before = hds.stats.v_saturated
        np.testing.assert_allclose(scalar.flow_step(list(X[i]), 0.0, 0, 1e-3, v), Y[i], rtol=0, atol=1e-13)
        sat.append(hds.stats.v_saturated - before)
    np.testing.assert_array_equal(batch.stats.v_saturated, sat)
    assert sum(sat) > 0
    if between_frames == "zoh":
        np.testing.assert_array_equal(Y[:, 5:7], X[:, 5:7])



def test_eca_interval_holds_the_choice_in_the_fast_loop_as_in_the_standard_loop(monkeypatch):
    """With an ECA whose output is a hash of the frame (so that the choice changes from frame to frame, and is
    the same for the same frame in both loops), ``eca_interval = 4`` must give the same runs in the vectorised
    driver as in the standard loop, and differ from ``eca_interval = 1`` (the hold is real)."""
    from sourceseek.experiments import sweep_fast
    from sourceseek.perception import eca as eca_mod

    def hashed(self, frames):
        frames = np.asarray(frames)
        frames = frames[None] if frames.ndim == 3 else frames
        return np.array([float(int(f.astype(np.int64).sum()) % 2) for f in frames])

    monkeypatch.setattr(eca_mod.EcaModel, "prob_rtdetr_batch", hashed)
    monkeypatch.setattr(sweep_fast, "_CACHE", {})
    base = {"name": "e", "seed": 3, "t_final": 0.6}
    axes = {"start": {"random": 2}}

    def rows(fast, interval):
        sweep = {**base, "fast": True, "lockstep": 2, "roi": False} if fast else base
        spec = build_spec({"sweep": sweep, "options": {"detector": "hybrid", "eca_interval": interval}, "axes": axes})
        return execute_runs([r.to_dict() for r in plan_runs(spec)])

    std4, fast4, std1 = rows(False, 4), rows(True, 4), rows(False, 1)
    assert [r["fast.driver"] for r in fast4] == ["vector"] * 2
    for a, b, c in zip(std4, fast4, std1):
        assert a["status"] == b["status"] == c["status"] == "ok", (a.get("error"), b.get("error"))
        ya, ra = a.get("frames_per_model.yolo", 0), a.get("frames_per_model.rtdetr", 0)
        assert ya > 0 and ra > 0, "the hashed ECA should split the frames between the detectors"
        assert (ya, ra) == (b.get("frames_per_model.yolo", 0), b.get("frames_per_model.rtdetr", 0))
        assert (a["frames"], a["jumps"], a["steps"], a["termination"]) == (b["frames"], b["jumps"], b["steps"],
                                                                              b["termination"])
        assert b["final_position_x_px"] == pytest.approx(a["final_position_x_px"], abs=1e-3)
        assert b["perception_rmse_px"] == pytest.approx(a["perception_rmse_px"], abs=1e-3)
        # runs of 4 frames share one decision: the choices are not the every-frame ones (the counts may agree by
        # chance, as they did for one run with the phase-corrected detectors; the estimates then still differ)
        assert ((ya, ra) != (c.get("frames_per_model.yolo", 0), c.get("frames_per_model.rtdetr", 0))
                or abs(a["perception_rmse_px"] - c["perception_rmse_px"]) > 1e-9)
        assert a["frames"] - a["frames_out_of_view"] == ya + ra


def _roi_reference(roi, images, centers_px):
    """RoiDetector.detect_batch frame by frame, as it was before the batched decode (kept here as the reference):
    per-frame origins, decode, best centre and edge checks."""
    det = roi.det
    origins = [roi._origin(c) for c in centers_px]
    x = np.ascontiguousarray(roi.crops_batch(np.asarray(images), origins).transpose(0, 3, 1, 2))
    x *= np.float32(1.0 / 255.0)
    out = det._run(x)
    ch, cw = roi.crop_hw
    H, W = roi.g.input_hw
    res = []
    for i in range(len(images)):
        r0, c0 = origins[i]
        o = out[i].astype(np.float64, copy=True)
        o[0] += c0
        o[1] += r0
        d, n_off = det._decode_dense(o)
        j = d.best()
        lost = j is None or n_off > 0
        if not lost:
            u, v = roi._input_center(d.centers_px[j])
            e = roi.edge_px
            lost = ((c0 > 0 and u - c0 < e) or (c0 + cw < W and c0 + cw - u < e)
                    or (r0 > 0 and v - r0 < e) or (r0 + ch < H and r0 + ch - v < e))
        if REASONS is not None and j is not None:
            u, v = roi._input_center(d.centers_px[j])
            e = roi.edge_px
            REASONS.update(k for k, hit in (("off_map", n_off > 0), ("left", c0 > 0 and u - c0 < e),
                                            ("right", c0 + cw < W and c0 + cw - u < e), ("top", r0 > 0 and v - r0 < e),
                                            ("bottom", r0 + ch < H and r0 + ch - v < e)) if hit)
        res.append(None if lost else (d, n_off))
    return origins, res


REASONS: set | None = None  # why the reference lost frames (filled by the test below)


def test_batched_roi_detection_is_the_per_frame_roi_detection(yolo, monkeypatch):
    """The batched origins, decode and lost checks of RoiDetector.detect_batch give the per-frame reference's
    crops, boxes and lost frames exactly (predictions up to 4 px off: crops that lose the robot, edges, corners)."""
    from dataclasses import replace

    from sourceseek.experiments.sweep_fast import ROI_SIZES
    from sourceseek.world import Camera
    from sourceseek.world.scenario import paper_scenario

    global REASONS
    REASONS = set()
    rng = np.random.default_rng(3)
    lost = kept = 0
    for bg in ("grassland", "ocean2"):
        sc = paper_scenario()
        cam = Camera.from_scenario(replace(sc, world=replace(sc.world, background=bg)), scale=2, seed=5)
        P = np.column_stack([rng.uniform(2, 98, 60), rng.uniform(2, 58, 60)])
        P[:8] = [(0, 0), (100, 60), (0.3, 59.5), (99.2, 0.4), (0, 30), (100, 20), (40, 0), (60, 60)]  # off-map boxes
        ims = np.stack([cam.render(p, i) for i, p in enumerate(P)])
        pred = P + rng.uniform(-4, 4, P.shape)
        # the robot near an edge of the crop: 6.5-9 map px off the prediction along x or along y
        off = rng.uniform(6.5, 9, 40) * rng.choice([-1, 1], 40)
        pred[20:40, 0] += off[:20]
        pred[40:60, 1] += off[20:]
        pred[4:8] = [(-3, -3), (104, 63), (50.0, 30.0), (12.5, 7.5)]  # off the map; on the .5 rounding of the grid
        for side, align in ROI_SIZES.items():
            roi = RoiDetector(yolo, crop_hw=(side, side), align=align)
            grid = np.column_stack([np.linspace(-5, 105, 221), np.linspace(-5, 65, 221)])  # every half px
            assert roi._origins(grid).tolist() == [list(roi._origin(c)) for c in grid]
            origins, ref = _roi_reference(roi, ims, pred)
            got, tm = roi.detect_batch(ims, pred)
            assert roi._origins(pred).tolist() == [list(o) for o in origins]
            for r, g in zip(ref, got):
                assert (r is None) == (g is None)
                if r is None:
                    lost += 1
                    continue
                kept += 1
                assert g.n_off_map == r[1]
                np.testing.assert_array_equal(g.detections.xyxy, r[0].xyxy)
                np.testing.assert_array_equal(g.detections.confidence, r[0].confidence)
    assert lost > 5 and kept > 100
    # the network's boxes anywhere in and around the crop (a stand-in for YOLO's output: one strong box per frame,
    # centre up to 3 px outside the crop), so that every way to lose a crop occurs, off-map boxes included
    for side, align in ROI_SIZES.items():
        roi = RoiDetector(yolo, crop_hw=(side, side), align=align)

        def boxes(x, side=side):
            out = np.full((len(x), 5, 6), 0.01, dtype=np.float32)
            out[:, :2, 0] = rng.uniform(-3, side + 3, (len(x), 2))
            out[:, 2:4, 0] = (8.0, 5.0)
            out[:, 4, 0] = rng.uniform(0.3, 1.0, len(x))  # below the threshold too: no box
            out[:, :4, 1:] = out[:, :4, :1] + rng.normal(0, 0.5, (len(x), 4, 5))  # fused with the strong one
            return out

        for trial in range(6):
            state = rng.bit_generator.state
            monkeypatch.setattr(yolo, "_run", boxes)
            origins, ref = _roi_reference(roi, ims, pred)
            rng.bit_generator.state = state  # the same boxes for the batched path
            got, _ = roi.detect_batch(ims, pred)
            monkeypatch.undo()
            assert [r is None for r in ref] == [g is None for g in got]
            for r, g in zip(ref, got):
                if r is not None:
                    assert g.n_off_map == r[1]
                    np.testing.assert_array_equal(g.detections.xyxy, r[0].xyxy)
    assert REASONS == {"off_map", "left", "right", "top", "bottom"}  # every way to lose a crop, seen
    with pytest.raises(ValueError):
        RoiDetector(yolo)._origins([(np.nan, 3.0)])  # as _origin: a non-finite prediction is refused
