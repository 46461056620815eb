"""Time-varying camera conditions (world.camera_schedule): the text and scenario forms, their errors,
the segment active at a time, and that a frame renders as the camera of its segment alone renders it."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from sourceseek.errors import ConfigError
from sourceseek.world import Camera
from sourceseek.world.camera_model import PRESETS, parse_degrade
from sourceseek.world.camera_schedule import CameraSchedule, ScheduleError, is_schedule_text, parse_schedule
from sourceseek.world.scenario import DegradeSpec, Scenario, paper_scenario
from sourceseek.world.scheduled_camera import ScheduledCamera

SCENE = paper_scenario()


def test_parse_the_segments_their_starts_and_models():
    s = parse_schedule("clean;8s=harsh;16s=clean")
    assert [seg.start_s for seg in s.segments] == [0.0, 8.0, 16.0]
    assert [seg.model for seg in s.segments] == [PRESETS["clean"], PRESETS["harsh"], PRESETS["clean"]]
    assert s.boundaries_s == (8.0, 16.0)
    # units, an explicit 0 s for the first segment, items on top of the previous segment
    s = parse_schedule("0s=harsh;500ms=jpeg=90;1.5s=mild")
    assert s.starts_s.tolist() == [0.0, 0.5, 1.5]
    assert s.segments[1].model == parse_degrade("harsh,jpeg=90")
    assert s.segments[2].model == PRESETS["mild"]  # a preset starts afresh
    # the first segment applies on top of the base camera
    assert parse_schedule("jpeg=30;2s=clean", base=PRESETS["mild"]).segments[0].model == parse_degrade("mild,jpeg=30")


def test_the_segment_active_at_a_time_boundaries_included():
    s = parse_schedule("clean;8s=harsh;16s=clean")
    assert s.index_at(0.0) == 0 and s.index_at(7.999999) == 0
    assert s.index_at(8.0) == 1  # a boundary belongs to the segment it starts
    assert s.index_at(15.99) == 1 and s.index_at(16.0) == 2 and s.index_at(1e6) == 2
    assert s.index_at(-1.0) == 0
    np.testing.assert_array_equal(s.index_at(np.array([0.0, 8.0, 8.1, 16.0])), [0, 1, 1, 2])
    assert s.model_at(9.0) == PRESETS["harsh"]


def test_canonical_text_parses_back_to_the_same_models():
    s = parse_schedule("harsh;2s=jpeg=90;4s=mild,shadow=0")
    again = parse_schedule(s.to_text())
    assert [g.model for g in again.segments] == [g.model for g in s.segments]
    assert again.starts_s.tolist() == s.starts_s.tolist()


@pytest.mark.parametrize("text, field, words", [
    ("clean;8=harsh", "degrade.schedule[1].start_s", "has no unit"),
    ("clean;-2s=harsh", "degrade.schedule[1].start_s", "negative"),
    ("clean;8s=harsh;4s=clean", "degrade.schedule[2].start_s", "not after the previous segment's 8 s"),
    ("clean;8s=harsh;8s=clean", "degrade.schedule[2].start_s", "not after"),
    ("5s=harsh;8s=clean", "degrade.schedule[0].start_s", "not 0 s"),
    ("clean;harsh", "degrade.schedule[1].start_s", "no start time"),
    ("clean;8s=", "degrade.schedule[1]", "no camera model"),
    ("clean;;8s=harsh", "degrade.schedule", "empty segment"),
    ("clean;8s=hrsh", "degrade.schedule[1]", "unknown preset 'hrsh'"),
    ("clean;8s=jpeg=500", "degrade.schedule[1].jpeg", "[1, 100]"),
    ("clean;8s=jpg=30", "degrade.schedule[1].jpg", "unknown degradation"),
    ("clean;infs=harsh", "degrade.schedule[1].start_s", "not finite"),
    ("clean;8s..6s=harsh", "degrade.schedule[1].end_s", "not after its start"),  # ramps
    ("6s..8s=harsh", "degrade.schedule[0].start_s", "is a ramp"),
    ("clean;6s..8=harsh", "degrade.schedule[1].end_s", "no unit"),
    ("clean;6s..8s=harsh;7s=clean", "degrade.schedule[2].start_s", "not after the previous segment's 8 s"),
])
def test_bad_schedules_name_the_field_and_the_fix(text, field, words):
    with pytest.raises(ConfigError) as e:
        SCENE.degrade.with_text(text)
    assert e.value.field == field, str(e.value)
    assert words in e.value.problem, str(e.value)
    assert e.value.fix
    if field.endswith("_s") or field == "degrade.schedule":
        assert isinstance(e.value, ScheduleError)


def test_a_plain_degrade_is_no_schedule_and_unchanged():
    assert not is_schedule_text("harsh,jpeg=50") and not is_schedule_text("motion_blur=5ms")
    assert is_schedule_text("clean;8s=harsh") and is_schedule_text("0s=harsh")
    spec = SCENE.degrade.with_text("harsh,jpeg=50")
    assert spec == DegradeSpec(preset="clean,harsh,jpeg=50") and spec.camera_schedule is None
    assert spec.model == parse_degrade("harsh,jpeg=50")


def test_one_camera_model_uses_refuse_a_schedule_clearly():
    spec = SCENE.degrade.with_text("clean;8s=harsh")
    with pytest.raises(ConfigError) as e:
        spec.model
    assert e.value.field == "degrade.schedule" and "sourceseek run" in e.value.fix
    with pytest.raises(ConfigError) as e:
        parse_degrade("clean;8s=harsh")
    assert "schedule" in e.value.problem
    with pytest.raises(ConfigError):
        Camera.from_scenario(SCENE.replace(degrade=spec))
    with pytest.raises(ConfigError) as e:
        DegradeSpec(preset="clean;8s=harsh")
    assert e.value.field == "degrade.preset"


def test_scenario_form_round_trips_and_cli_text_combines():
    sc = SCENE.replace(degrade=DegradeSpec(preset="mild", schedule="8s=harsh;16s=jpeg=20"))
    sched = sc.degrade.camera_schedule
    assert sched.segments[0].model == PRESETS["mild"]
    assert sched.segments[2].model == parse_degrade("harsh,jpeg=20")  # on top of the segment before
    back = Scenario.from_dict(tomllib.loads(sc.to_toml()))
    assert [g.model for g in back.degrade.camera_schedule.segments] == [g.model for g in sched.segments]
    # plain --degrade items apply to every segment; a schedule text replaces the schedule
    both = sc.degrade.with_text("jpeg=50")
    assert all(g.model.jpeg.quality == 50 for g in both.camera_schedule.segments)
    assert both.camera_schedule.segments[1].model == parse_degrade("harsh,jpeg=50")
    new = sc.degrade.with_text("jpeg=10;4s=clean")
    assert new.camera_schedule.segments[0].model == parse_degrade("mild,jpeg=10")
    assert new.camera_schedule.starts_s.tolist() == [0.0, 4.0]
    with pytest.raises(ConfigError) as e:
        DegradeSpec(preset="clean", schedule="0s=harsh")
    assert e.value.field == "degrade.schedule[0].start_s"
    with pytest.raises(ConfigError) as e:
        DegradeSpec(preset="clean", schedule=3)
    assert e.value.field == "degrade.schedule"


def test_a_frame_renders_as_its_segments_camera_alone_deterministically():
    sched = parse_schedule("clean;1s=harsh,occlusion=3;2s=motion_blur=8ms")
    sc = SCENE.replace(degrade=DegradeSpec(preset="clean", schedule="1s=harsh,occlusion=3;2s=motion_blur=8ms"))
    cam = ScheduledCamera.from_scenario(sc, sc.degrade.camera_schedule, scale=2, seed=5)
    alone = [Camera(SCENE, scale=2, seed=5, degrade=g.model) for g in sched.segments]
    p, v = (30.3, 12.7), (300.0, -150.0)
    for k, t in enumerate([0.0, 0.99, 1.0, 1.5, 2.0, 7.0]):
        i = sched.index_at(t)
        img = cam.render(p, k, t=t, velocity_px_s=v)
        np.testing.assert_array_equal(img, alone[i].render(p, k, velocity_px_s=v))
        np.testing.assert_array_equal(img, cam.render(p, k, t=t, velocity_px_s=v))  # the same again
    assert cam.label_delay_at(0.5) == 0.0 and cam.label_delay_at(2.5) == pytest.approx(0.004)
    assert cam.label_delay_s == pytest.approx(0.004)
    assert not np.array_equal(cam.render(p, 3, t=0.5), cam.render(p, 3, t=1.5))
    np.testing.assert_array_equal(cam.static_layer, alone[0].static_layer)


def test_schedule_object_checks_its_own_order():
    s = parse_schedule("clean;8s=harsh")
    with pytest.raises(ScheduleError):
        CameraSchedule(tuple(reversed(s.segments)))
    with pytest.raises(ScheduleError):
        CameraSchedule(())


def test_a_scenario_file_schedule_resolves_a_segments_texture_file_next_to_it(tmp_path):
    import shutil

    from sourceseek.world.background import background_path
    from sourceseek.world.scenario import load_scenario

    shutil.copy(background_path("cracked_land"), tmp_path / "tex.png")
    (tmp_path / "s.toml").write_text('[degrade]\npreset = "clean"\nschedule = "2s=harsh,texture=tex.png;4s=clean"\n')
    sched = load_scenario(tmp_path / "s.toml").degrade.camera_schedule
    assert sched.segments[1].model.regions.texture == str((tmp_path / "tex.png").resolve())
    assert sched.segments[2].model == PRESETS["clean"]
    (tmp_path / "bad.toml").write_text('[degrade]\nschedule = "2s=harsh;1s=clean"\n')
    with pytest.raises(ConfigError) as e:
        load_scenario(tmp_path / "bad.toml")
    assert e.value.field == "degrade.schedule[1].start_s"


def test_a_ramp_steps_from_the_previous_camera_to_the_target():
    s = parse_schedule("clean;6s..8s=harsh;14s=clean")
    assert s.starts_s.tolist() == [0.0] + [6.0 + 0.25 * k for k in range(1, 9)] + [14.0]
    assert s.segments[8].model == PRESETS["harsh"] and s.segments[8].label == "harsh 8/8"
    assert s.index_at(6.1) == 0 and s.index_at(6.25) == 1 and s.model_at(10.0) == PRESETS["harsh"]
    exp = [g.model.motion_blur.exposure_s for g in s.segments[:9]]
    assert exp == sorted(exp) and exp[4] == pytest.approx(0.004)  # linear: half way at 7 s
    light = [g.model.lighting.light for g in s.segments[:9]]
    assert light == sorted(light, reverse=True)
    snr = s.segments[4].model.noise.snr
    assert snr == pytest.approx(30.0)  # linear in the noise std 1/SNR: half of 1/15
    again = parse_schedule(s.to_text())
    assert [g.model for g in again.segments] == [g.model for g in s.segments]
    # a ramp in a scenario keeps its steps' names; plain items apply to both ends
    spec = SCENE.degrade.with_text("clean;6s..8s=harsh;14s=clean")
    assert spec.schedule == "6s..8s=harsh;14s=clean"
    assert spec.camera_schedule.segments[3].label == "harsh 3/8"
    both = spec.with_text("jpeg=50")
    assert all(g.model.jpeg.quality == 50 for g in both.camera_schedule.segments)
    assert both.camera_schedule.segments[3].model.defocus.radius_px == pytest.approx(0.3)



def test_segments_whose_models_differ_beyond_their_text_get_cameras_of_their_own():
    # segments with the same text but other models (occlusion bubbles of another opacity: the text form carries
    # the bubble count only) shared the first one's camera: the second segment rendered the first one's bubbles
    from sourceseek.world import CameraModel, OcclusionSpec
    from sourceseek.world.camera_schedule import ScheduleSegment
    from sourceseek.world.scheduled_camera import camera_for_model

    faint, dense = (CameraModel(occlusion=OcclusionSpec(count=3, opacity=o)) for o in (0.3, 0.9))
    assert faint.to_text() == dense.to_text() and faint != dense
    sched = CameraSchedule((ScheduleSegment(0.0, "faint", faint), ScheduleSegment(1.0, "dense", dense),
                            ScheduleSegment(2.0, "faint again", faint)))
    cam = ScheduledCamera.from_scenario(SCENE, sched, scale=2, seed=5)
    assert cam.cameras[0] is cam.cameras[2]  # equal models still share one camera
    for t, model in ((0.5, faint), (1.5, dense)):
        np.testing.assert_array_equal(cam.render((30.3, 12.7), 40, t=t),
                                      camera_for_model(SCENE, model, scale=2, seed=5).render((30.3, 12.7), 40))


@pytest.mark.parametrize("steps", [0, -1, 2.5, None])
def test_a_ramp_needs_at_least_one_step(steps):
    # ramp_steps = 0 or -1 dropped the ramp and its target camera (clean;1s..2s=harsh;3s=jpeg=30 stayed clean until
    # 3 s), 2.5 made steps at 1.5 s and 2 s, None was a TypeError traceback
    with pytest.raises(ScheduleError) as e:
        parse_schedule("clean;1s..2s=harsh;3s=jpeg=30", ramp_steps=steps)
    assert e.value.field == "ramp_steps"
    one = parse_schedule("clean;1s..2s=harsh", ramp_steps=1)
    assert [g.start_s for g in one.segments] == [0.0, 2.0] and one.segments[1].model == PRESETS["harsh"]
