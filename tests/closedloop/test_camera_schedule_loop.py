"""The closed loop under a camera-condition schedule: every position source sees it, the record keeps the
segment of each frame (and of each arc sample), and the frames before the first boundary are those of a
run with the first segment's camera alone."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.closedloop.outputs import write_outputs
from sourceseek.world.scheduled_camera import ScheduledCamera
from sourceseek.world.scenario import paper_scenario

SCENE = paper_scenario()
SCHEDULE = "clean;1s=harsh;2s=clean"
SCHEDULED = SCENE.replace(degrade=SCENE.degrade.with_text(SCHEDULE))


def _run(sc, det, **kw):
    return run_closed_loop(sc, options=LoopOptions(detector=det, camera_rate_hz=25.0, seed=3, **kw), t_final=3.0)


@pytest.mark.parametrize("det", ["yolo", "rtdetr", "hybrid", "cascade", "fused", "oracle"])
def test_every_camera_source_records_the_segment_of_each_frame(det):
    r = _run(SCHEDULED, det)
    assert isinstance(r.camera, ScheduledCamera)
    fa = r.frame_arrays()
    seg = fa["segment"]
    np.testing.assert_array_equal(seg, np.searchsorted([0.0, 1.0, 2.0], fa["t"], side="right") - 1)
    assert set(seg.tolist()) == {0, 1, 2}
    s = r.summary()
    assert s["camera_schedule"].startswith("clean;1s=clean,motion_blur=8ms")
    rows = s["segments"]
    assert [row["frames"] for row in rows] == [int((seg == i).sum()) for i in range(3)]
    assert sum(row["frames"] for row in rows) == s["frames"]
    assert sum(row["frames_without_estimate"] for row in rows) == s["frames_without_estimate"]
    assert sum(row["gated_frames"] for row in rows) == s["gated_frames"]
    err = r.frames.error_px()
    for i, row in enumerate(rows):
        e = err[(seg == i) & fa["had_estimate"]]
        if e.size:
            assert row["perception_rmse_px"] == pytest.approx(float(np.sqrt(np.mean(e ** 2))))
    for row in rows:
        assert sum(row["frames_per_model"].values()) <= row["frames"]
        assert row["rtdetr_share"] is None or 0.0 <= row["rtdetr_share"] <= 1.0
    assert rows[1]["text"] == "harsh" and rows[1]["time_in_segment_s"] == pytest.approx(1.0)
    # the harsh segment's 8 ms exposure: its frames are labelled at mid-exposure (4 ms before the frame),
    # the clean segments' at the frame, as a camera with that segment's model alone does
    at_frame = r.sim.position_px[np.searchsorted(r.sim.solution.t, fa["t"] - 1e-12)]
    shift = np.hypot(*(fa["true_px"] - at_frame).T)
    assert np.all(shift[seg == 1] > 1.0) and np.all(shift[seg != 1] == 0.0)
    if det in ("yolo", "rtdetr"):
        assert set(s["frames_per_model"]) == {det}


def test_frames_before_the_first_boundary_are_those_of_the_first_cameras_run():
    plain = _run(SCENE, "hybrid").frame_arrays()
    sched = _run(SCHEDULED, "hybrid").frame_arrays()
    n = int((sched["t"] < 1.0).sum())
    assert n > 20
    for key in ("t", "true_px", "measured_px", "model", "confidence", "had_estimate"):
        np.testing.assert_array_equal(sched[key][:n], plain[key][:n], err_msg=key)
    assert not np.array_equal(sched["measured_px"][n:n + 25], plain["measured_px"][n:n + 25])


def test_a_scheduled_run_is_deterministic():
    a, b = _run(SCHEDULED, "yolo"), _run(SCHEDULED, "yolo")
    np.testing.assert_array_equal(a.sim.solution.x, b.sim.solution.x)
    np.testing.assert_array_equal(a.frame_arrays()["measured_px"], b.frame_arrays()["measured_px"])


def test_exact_positions_record_the_segment_of_each_arc_sample(tmp_path):
    r = _run(SCHEDULED, "exact")
    rows = r.summary()["segments"]
    assert [row["frames"] for row in rows] == [0, 0, 0]
    assert sum(row["time_in_segment_s"] for row in rows) == pytest.approx(float(r.sim.t[-1]))
    paths = write_outputs(r, tmp_path, animation=False)
    arc = np.load(paths["arc"])
    np.testing.assert_array_equal(arc["segment"], np.searchsorted([0.0, 1.0, 2.0], arc["t"], side="right") - 1)


def test_a_plain_run_has_no_schedule_fields():
    r = _run(SCENE.replace(degrade=SCENE.degrade.with_text("mild")), "yolo")
    assert r.camera_schedule is None and "segment" not in r.frame_arrays()
    s = r.summary()
    assert "segments" not in s and "camera_schedule" not in s


def test_sourceseek_run_takes_a_schedule_and_writes_the_segments(tmp_path):
    out = tmp_path / "o"
    res = CliRunner().invoke(app, ["run", "--detector", "yolo", "--camera-rate", "25", "--t-final", "2",
                                   "--no-progress", "--no-animation", "--degrade", "clean;1s=harsh",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert [row["text"] for row in s["segments"]] == ["clean", "harsh"]
    fr = np.load(out / "frames.npz")
    assert set(fr["segment"].tolist()) == {0, 1}


@pytest.mark.parametrize("cmd", [["run", "--detector", "exact", "--no-progress", "--no-animation"],
                                 ["evaluate"], ["dataset", "--quiet"]])
def test_bad_or_unusable_schedules_are_refused_on_the_command_line(cmd, tmp_path):
    bad = "clean;8s=harsh;4s=clean" if cmd[0] == "run" else "clean;8s=harsh"
    res = CliRunner().invoke(app, [*cmd, "--out", str(tmp_path / "o"), "--degrade", bad])
    assert res.exit_code == 2, res.output
    text = res.output.replace("\n", " ")
    if cmd[0] == "run":
        assert "degrade.schedule[2].start_s" in text and "increasing start times" in text
    else:
        assert "schedule" in text and "closed loop" in text
    assert not (tmp_path / "o" / "summary.json").exists()


class _Recorder:
    """A stand-in estimator that keeps every frame the loop hands it (and finds nothing)."""

    render_scale = 2
    input_shape = (120, 200)

    def __init__(self):
        self.images = []

    def estimate(self, image):
        from sourceseek.perception.estimators import PositionEstimate

        self.images.append(image.copy())
        return PositionEstimate(None, "yolo", 0.0, 0, False, {"total": 0.0})


def test_each_frame_is_rendered_by_its_segments_camera():
    from sourceseek.world import Camera

    rec = _Recorder()
    r = run_closed_loop(SCHEDULED, options=LoopOptions(detector="yolo", camera_rate_hz=25.0, seed=3),
                        t_final=3.0, estimator=rec)
    fa = r.frame_arrays()
    sched = r.camera_schedule
    alone = [Camera(SCENE, scale=2, seed=3, degrade=g.model) for g in sched.segments]
    assert len(rec.images) == len(fa["t"]) > 60
    for i, img in enumerate(rec.images):
        cam = alone[fa["segment"][i]]
        v = fa["velocity_px_s"][i] if cam.label_delay_s > 0 else None
        np.testing.assert_array_equal(img, cam.render(fa["true_px"][i], int(fa["frame_index"][i]), velocity_px_s=v))


def test_the_label_delay_path_without_a_schedule_is_byte_identical_to_before():
    # digests of the arc and frames of a 4 ms label delay run, computed before the per-frame delay
    # (Measurement.label_delay_at) existed: a plain motion-blurred camera's loop is unchanged
    import hashlib

    from sourceseek.closedloop.simulate import simulate
    from sourceseek.control import LoopConfig, SampledMeasurement

    want = {"zoh": "320a02690df48c72", "dead_reckoning": "3f602de2762b2945"}
    for bf, digest in want.items():
        m = SampledMeasurement(rate_hz=50.0, loop=LoopConfig.from_preset("robust", between_frames=bf),
                               label_delay_s=0.004)
        r = simulate(SCENE, measurement=m, t_final=3.0)
        fa = r.frames.arrays()
        h = hashlib.sha256()
        for a in (r.solution.x, r.solution.t, fa["true_px"], fa["measured_px"]):
            h.update(np.ascontiguousarray(a).tobytes())
        assert h.hexdigest()[:16] == digest, bf


def test_fig4_under_a_schedule_marks_the_boundaries_and_draws_gated_estimates_as_dots():
    r = _run(SCHEDULED, "yolo")
    ax = r.plot()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "segment boundary" in labels and any("gated: dots" in t for t in labels)
    assert {a.get_text() for a in ax.texts} >= {"1 s: harsh", "2 s: clean"}
    ax = _run(SCENE, "yolo").plot()  # a plain run's figure as before
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "segment boundary" not in labels and not any("gated" in t for t in labels)
