"""The loop's in-gate score (``gate_score``) in the fast sweep loop: the vectorised driver and the threaded lockstep,
ROI crops on and off, give the standard loop's runs under ``harsh`` (the same outcomes, frames, gate rejections and
in-gate frames, run for run and frame for frame, positions to floating-point noise), the weaker boxes decoded
again from the batch's own network outputs (a crop's offset mapped back as for the confident boxes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sourceseek.experiments.sweep_rows import execute_one
from sourceseek.experiments.sweep_run import execute_runs
from sourceseek.experiments.sweep_spec import build_spec, plan_runs

STARTS = [[82.0, 18.0], [70.0, 30.0], [60.0, 45.0]]
# (detector, background, starts): where the harsh camera leaves frames without a confident estimate and weaker
# boxes inside the gate (measured with t_final 3 s: 8-28 in-gate frames per run for YOLOv10 on grassland, 0-15 for
# the hybrid and RT-DETR on ocean2)
CASES = {"yolo": ("yolo", "grassland", STARTS[::2]), "hybrid": ("hybrid", "ocean2", STARTS[1:]),
         "rtdetr": ("rtdetr", "ocean2", STARTS[1:])}
SAME = ("status", "reached", "collided", "termination", "frames", "frames_without_estimate", "frames_gated",
        "frames_out_of_view", "measurement.in_gate_frames", "jumps", "steps")
NEAR = ("final_position_x_px", "final_position_y_px", "min_clearance_px", "perception_rmse_px")


def _runs(detector, background, starts, t_final=3.0, **options):
    spec = build_spec({"sweep": {"name": "gs", "seed": 23, "t_final": t_final, "fast": True, "lockstep": len(starts)},
                       "options": {"detector": detector, "gate_score": 0.5, "background": background,
                                   "occlusion": False, "odometry_scale": 1.5, "odometry_heading_error_deg": 20.0,
                                   **options},
                       "scenario": {"degrade.preset": "harsh"}, "axes": {"start": {"values": starts}}})
    return plan_runs(spec)


class _Recorder:
    """Keeps every CallbackMeasurement a loop builds (its frame log, whether it was given an in_gate_fn)."""

    def __init__(self, monkeypatch):
        from sourceseek import control
        from sourceseek.closedloop import camera

        made = self.made = []

        class Recording(control.CallbackMeasurement):
            def __init__(self, *a, **k):
                super().__init__(*a, **k)
                made.append(self)

        monkeypatch.setattr(control, "CallbackMeasurement", Recording)  # the fast loop's (imported at call time)
        monkeypatch.setattr(camera, "CallbackMeasurement", Recording)  # the standard loop's

    def take(self, runs) -> list:
        """The measurements made since the last call, in the order of ``runs`` (matched by the first frame's
        position, the start less the half-exposure streak)."""
        made, self.made[:] = list(self.made), []
        assert len(made) == len(runs)
        out = []
        for r in runs:
            s = np.asarray(r.scenario["robot"]["start"], dtype=float)
            d = [float(np.hypot(*(np.asarray(m.log.true_px[0]) - s))) for m in made]
            out.append(made[int(np.argmin(d))])
            assert min(d) < 4.0
        assert len({id(m) for m in out}) == len(out)
        return out


def _compare_logs(std, fast, what):
    a, b = std.log.arrays(), fast.log.arrays()
    assert len(a["t"]) == len(b["t"]), what
    for k in ("frame_index", "had_estimate", "gated", "in_gate", "model", "in_view", "n_detections"):
        np.testing.assert_array_equal(b[k], a[k], err_msg=f"{what}: {k}")
    for k, tol in (("t", 1e-9), ("true_px", 1e-9), ("measured_px", 1e-6), ("confidence", 1e-5)):
        np.testing.assert_allclose(b[k], a[k], rtol=0, atol=tol, err_msg=f"{what}: {k}")


@pytest.mark.parametrize("case", [c if c != "rtdetr" else pytest.param(c, marks=pytest.mark.slow) for c in CASES])
def test_gate_score_in_the_fast_loop_gives_the_standard_loops_runs(case, monkeypatch):
    """Vectorised and threaded, ROI on and off (the same RunSpecs, so the same renderer seeds), against the standard
    loop: rows and frame logs. Under harsh YOLOv10 keeps no crop (the full frame runs every time), so ROI on must
    give the full frame's runs exactly."""
    det, bg, starts = CASES[case]
    rec = _Recorder(monkeypatch)
    runs = _runs(det, bg, starts)
    std_rows = [execute_one(r) for r in runs]
    std = rec.take(runs)
    assert all(m.in_gate_fn is not None for m in std)
    assert sum(r["measurement.in_gate_frames"] for r in std_rows) >= 5  # the option is exercised
    assert sum(r["frames_gated"] for r in std_rows) > 0
    for roi in (True, False):
        for vector in (True, False):
            what = f"{case} roi={roi} vector={vector}"
            rows = execute_runs([{**r.to_dict(), "fast": {**r.fast, "roi": roi, "vector": vector}} for r in runs])
            fast = rec.take(runs)
            for a, b, ma, mb in zip(std_rows, rows, std, fast):
                assert b["status"] == "ok", b.get("error")
                assert "fast.fallback" not in b and mb.in_gate_fn is not None, what
                assert (b.get("fast.driver") == "vector") == vector, what
                for k in SAME:
                    assert a[k] == b[k], (what, k, a[k], b[k])
                for k in NEAR:
                    assert b[k] == pytest.approx(a[k], abs=1e-6), (what, k)
                assert b["measurement.in_gate_frames"] == int(np.sum(mb.log.in_gate))
                if det == "hybrid":  # the robust loop's default ECA with the in-gate score, in both loops
                    assert a["eca"] == b["eca"] == "tracked" and a["eca_file"] == b["eca_file"] == "eca_tracked.onnx"
                _compare_logs(ma, mb, what)


def test_gate_score_motion_in_the_fast_loop_gives_the_standard_loops_runs():
    """``gate_score_motion`` (the weak box's motion check) comes through each run's Measurement unchanged."""
    runs = _runs("yolo", "grassland", STARTS[:2], t_final=2.0, gate_score_motion=True)
    std = [execute_one(r) for r in runs]
    fast = execute_runs([r.to_dict() for r in runs])
    assert sum(r["measurement.in_gate_frames"] for r in std) > 0
    assert sum(r["measurement.in_gate_refused_by_motion"] for r in std) > 0
    for a, b in zip(std, fast):
        assert b["fast.driver"] == "vector" and "fast.fallback" not in b
        for k in (*SAME, "measurement.in_gate_refused_by_motion"):
            assert a[k] == b[k], (k, a[k], b[k])
        for k in NEAR:
            assert b[k] == pytest.approx(a[k], abs=1e-6), k


def test_the_hybrids_eca_option_runs_in_the_fast_loop_with_gate_score(monkeypatch):
    """``eca = "tracked"`` (the ECA trained for the in-gate rule) with gate_score: the fast loop loads that ECA for the
    group, as the standard loop does, and gives its runs; a run with another ECA is another group."""
    from sourceseek.experiments import sweep_fast

    monkeypatch.setattr(sweep_fast, "_CACHE", {})
    runs = _runs("hybrid", "ocean2", STARTS[1:], t_final=1.5, eca="tracked")
    shipped = _runs("hybrid", "ocean2", STARTS[1:2], t_final=1.5, eca="shipped")  # (unset: tracked, the default)
    rows = execute_runs([r.to_dict() for r in runs + shipped])
    std = [execute_one(r) for r in runs]
    ecas = {k[4]: Path(v.eca.path).name for k, v in sweep_fast._CACHE.items() if len(k) == 6 and k[0] == "hybrid"}
    assert ecas == {"tracked": "eca_tracked.onnx", "shipped": "eca.onnx"}
    assert sum(r.get("frames_per_model.rtdetr", 0) for r in std) > 0  # the tracked ECA sends harsh ocean2 to RT-DETR
    for a, b in zip(std, rows):
        assert b["fast.driver"] == "vector" and "fast.fallback" not in b and b["lockstep_batch"] == 2
        for k in (*SAME, "frames_per_model.rtdetr"):
            assert a.get(k) == b.get(k), (k, a.get(k), b.get(k))
        for k in NEAR:
            assert b[k] == pytest.approx(a[k], abs=1e-6), k
    assert rows[-1]["status"] == "ok" and rows[-1]["lockstep_batch"] == 1
    with pytest.raises(Exception, match="eca"):  # a file that is not there is refused where it is named
        _runs("hybrid", "ocean2", STARTS[1:2], t_final=1.5, eca="/nonexistent/eca.onnx")

    def broken(*a, **k):  # a model that fails to load when the task runs (e.g. replaced since planning)
        raise RuntimeError("the ECA would not load")

    monkeypatch.setattr(sweep_fast, "_estimator", broken)
    rows = execute_runs([r.to_dict() for r in runs])
    assert [r["status"] for r in rows] == ["error", "error"] and "would not load" in rows[0]["error"]


def test_the_motion_gate_reset_in_the_fast_loop_gives_the_standard_loops_runs():
    """``gate_reset = "motion"`` (the decoy-rejecting reset, with its bounds) as an option: each run's own Measurement
    decides on the per-robot path, so the fast loop gives the standard loop's runs (no fallback)."""
    # a tight gate with a quick reset (0.5 px, 2 rejections) under the odometry error, so the reset acts in 2 s
    runs = _runs("yolo", "grassland", STARTS[:2], t_final=2.0, gate_reset="motion", gate_reset_tol_px=2.5,
                 gate_px=0.5, gate_reset_frames=2)
    std = [execute_one(r) for r in runs]
    fast = execute_runs([r.to_dict() for r in runs])
    resets = ("measurement.gate_resets_refused", "measurement.gate_reacquisitions")
    assert sum(r["frames_gated"] for r in std) > 0 and sum(r[k] for r in std for k in resets) > 0  # the reset acts
    for a, b in zip(std, fast):
        assert b["status"] == "ok" and "fast.fallback" not in b, b.get("fast.fallback")
        assert a["measurement.loop.gate_reset"] == b["measurement.loop.gate_reset"] == "motion"
        for k in (*SAME, *resets):
            assert a[k] == b[k], (k, a[k], b[k])
        for k in NEAR:
            assert b[k] == pytest.approx(a[k], abs=1e-6), k


def test_gate_score_is_no_longer_sent_to_the_standard_loop():
    import dataclasses

    from sourceseek.closedloop.camera import LoopOptions
    from sourceseek.experiments import sweep_fast
    from sourceseek.world.scenario import paper_scenario

    opts = dataclasses.asdict(LoopOptions())
    sc = paper_scenario().to_dict()
    for extra in ({"gate_score": 0.5}, {"gate_score": 0.5, "gate_score_motion": True},
                  {"loop": {"preset": "robust", "gate_score": 0.5}}, {"gate_score": 0.5, "eca": "tracked"},
                  {"gate_reset": "motion", "gate_reset_tol_px": 3.0}):
        assert sweep_fast._unsupported_options({**opts, "detector": "hybrid", **extra}, sc) == [], extra
    # what the fast loop still does not implement keeps its fallback
    assert sweep_fast._unsupported_options({**opts, "detector": "hybrid", "gate_score": 0.5,
                                            "second_opinion": "gate"}, sc) == ["second_opinion"]


@pytest.fixture(scope="module")
def yolo_est():
    from sourceseek.experiments.sweep_fast import _estimator

    return _estimator("yolo", None, 1, (100.0, 60.0))


def _frames(preset, n, seed):
    from sourceseek.world import Camera
    from sourceseek.world.scenario import Scenario, paper_scenario

    d = paper_scenario().to_dict()
    d["degrade"] = {"preset": preset}
    cam = Camera.from_scenario(Scenario.from_dict(d), scale=2, seed=seed)
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(4, 96, n), rng.uniform(4, 56, n)])
    return P, np.stack([cam.render(p, i) for i, p in enumerate(P)])


def test_batch_candidates_are_the_boxes_of_each_frame_decoded_again(yolo_est):
    """At the calibrated threshold the kept outputs give the batch's confident boxes exactly (full frames and ROI
    crops, the crop's offset mapped back as the confident boxes'); a lower score gives a superset; and the in-gate
    box of a full-frame batch is the standard loop's (``in_gate_estimate`` after the per-frame ``estimate``)."""
    from sourceseek.experiments.sweep_fast import LockstepPerception, RoiDetector
    from sourceseek.experiments.sweep_lockstep import in_gate_frame
    from sourceseek.perception.estimators import in_gate_estimate

    det = yolo_est.detector
    thr = det.conf_threshold
    P, ims = _frames("mild", 12, 4)  # the crops keep the robot under mild
    roi = RoiDetector(det, crop_hw=(32, 32), align=8)
    res, _ = roi.detect_batch(ims, P + 0.6)
    outs, offsets = roi.last_batch
    kept = 0
    for j, r in enumerate(res):
        if r is None:
            continue
        kept += 1
        d = det.candidates_from(outs[j], thr, offset=offsets[j])
        np.testing.assert_array_equal(d.xyxy, r.detections.xyxy)
        np.testing.assert_array_equal(d.confidence, r.detections.confidence)
        low = det.candidates_from(outs[j], 0.5 * thr, offset=offsets[j])
        assert len(low) >= len(d) and low.confidence.min() >= 0.5 * thr
    assert kept >= 8
    # the in-gate box of a crop's output is the full frame's within the crop's approximation (0.06 px measured), at
    # the crop's place in the frame
    perc = LockstepPerception(yolo_est, len(ims), roi=True)
    out = perc.perceive_batch(list(range(len(ims))), ims, [tuple(p) for p in P + 0.6], [False] * len(ims))
    crops = 0
    for j, (p, im) in enumerate(zip(P, ims)):
        if out["raw"][j][2] is None:
            continue
        crops += 1
        got = in_gate_frame(yolo_est, out["raw"][j], p + 0.6, 4.0, 0.5)
        yolo_est.estimate(im)
        want = in_gate_estimate(yolo_est, p + 0.6, 4.0, 0.5, relative=True)
        assert got is not None and want is not None
        assert np.hypot(*(got.position_px - want.position_px)) < 0.15
        pos = out["position_px"][j]  # the crop's confident estimate, inside the gate: the best box there
        if np.hypot(*(pos - (p + 0.6))) <= 4.0:
            np.testing.assert_array_equal(got.position_px, pos)
    assert crops >= 8
    with pytest.raises(Exception, match="min_score"):
        det.candidates_from(outs[0], 0.0)

    P, ims = _frames("harsh", 24, 5)  # harsh: frames without a confident box, weaker ones near the robot
    full = det.detect_batch(ims)
    for j, r in enumerate(full):
        d = det.candidates_from(det.last_batch_output[j], thr)
        np.testing.assert_array_equal(d.xyxy, r.detections.xyxy)
    perc = LockstepPerception(yolo_est, len(ims), roi=False)
    out = perc.perceive_batch(list(range(len(ims))), ims, [None] * len(ims), [True] * len(ims))
    found = 0
    for j, (p, im) in enumerate(zip(P, ims)):
        prior = p + 1.0
        got = in_gate_frame(yolo_est, out["raw"][j], prior, 4.0, 0.5)
        yolo_est.estimate(im)  # the standard loop's frame, then its in-gate box
        want = in_gate_estimate(yolo_est, prior, 4.0, 0.5, relative=True)
        assert (got is None) == (want is None), j
        if want is not None:
            found += 1
            np.testing.assert_allclose(got.position_px, want.position_px, rtol=0, atol=1e-6)
            assert (got.model, got.n_detections) == (want.model, want.n_detections)
            assert got.confidence == pytest.approx(want.confidence, abs=1e-5)
            assert set(got.timings_ms) == {"post", "total", "render"}
    assert found >= 5 and sum(np.isnan(out["position_px"][:, 0])) >= 3  # weaker boxes where no confident one
