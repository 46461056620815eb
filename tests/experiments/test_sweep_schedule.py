"""Sweeps under a camera-condition schedule: a spec takes one (degrade axis, degrade.schedule override, the
scenario file's), the standard loop runs it, rows get per-segment columns, the report a per-segment table; the fast
loop refuses it naming the alternative; plain runs' ids are unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sourceseek.errors import ConfigError
from sourceseek.experiments.sweep_report import segment_stats, sweep_report
from sourceseek.experiments.sweep_rows import segment_columns
from sourceseek.experiments.sweep_run import consolidate, execute_runs, shard_path
from sourceseek.experiments.sweep_spec import build_spec, plan_runs
from sourceseek.loopconfig import LoopConfig
from sourceseek.io import atomic_write_json
from sourceseek.world.scenario import Scenario

SCHEDULE = "clean;1s=harsh;2s=clean"


def test_plain_run_ids_are_unchanged():
    # ids planned at bd1ac32, before sweeps took schedules (a mild base camera, a degrade axis of camera models); the
    # robust loop then had no in-gate score (session 10 made it its default: "off" gives the same loop and the old ids)
    plan = {"sweep": {"seed": 7, "t_final": 4.0}, "options": {"detector": "noisy", "gate_score": "off"},
            "scenario": {"degrade.preset": "mild"},
            "axes": {"start": {"random": 2}, "degrade": {"values": ["clean", "harsh,jpeg=50"]}}}
    old = ["1d72332473ba0ebd", "bdc356b0c72bda2e", "3fd49760732f4984", "14ad70c653bc152a"]
    assert [r.run_id for r in plan_runs(build_spec(plan))] == old
    del plan["options"]["gate_score"]                          # the default loop now differs: new ids, none reused
    assert not {r.run_id for r in plan_runs(build_spec(plan))} & set(old)


def test_a_run_planned_with_the_in_gate_score_off_runs_with_it_off():
    """The id leaves "off" out (old ids stay), but the run itself must say it: the robust loop's default is on."""
    from sourceseek.closedloop.camera import LoopOptions

    runs = plan_runs(build_spec({"options": {"detector": "hybrid"},
                                 "axes": {"gate_score": {"values": ["off", 0.5]}, "eca": {"values": [None, "shipped"]}}}))
    got = []
    for r in runs:  # as sweep_rows.execute_one builds them
        o = LoopOptions(**r.options)
        assert o.loop_config == LoopConfig.from_preset("robust", gate_score=r.axes["gate_score"])
        assert LoopOptions.from_scenario(Scenario.from_dict(r.scenario), **r.options).loop_config == o.loop_config
        got.append((o.loop_config.gate_score, o.eca_choice))
    assert got == [(None, None), (None, "shipped"), (0.5, "tracked"), (0.5, "shipped")], got


def test_a_spec_takes_a_schedule_from_an_axis_an_override_or_the_scenario(tmp_path):
    runs = plan_runs(build_spec({"options": {"detector": "yolo"},
                                 "axes": {"degrade": {"values": [SCHEDULE, "clean;1s=mild", "harsh"]}}}))
    scheds = [Scenario.from_dict(r.scenario).degrade.camera_schedule for r in runs]
    assert [None if s is None else s.boundaries_s for s in scheds] == [(1.0, 2.0), (1.0,), None]
    assert scheds[0].segments[1].label == "harsh" and len({r.run_id for r in runs}) == 3
    over = plan_runs(build_spec({"options": {"detector": "yolo"}, "scenario": {"degrade.schedule": "1s=harsh;2s=clean"},
                                 "axes": {"start": {"random": 2}}}))
    assert all(Scenario.from_dict(r.scenario).degrade.camera_schedule.to_text() == scheds[0].to_text() for r in over)
    scen = tmp_path / "s.toml"
    scen.write_text('[degrade]\npreset = "clean"\nschedule = "1s=harsh;2s=clean"\n')
    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\nscenario = "s.toml"\n[options]\ndetector = "yolo"\n[axes.start]\nrandom = 1\n')
    from sourceseek.experiments.sweep_spec import load_spec

    (run,) = plan_runs(load_spec(spec))
    assert Scenario.from_dict(run.scenario).degrade.camera_schedule.to_text() == scheds[0].to_text()


def test_the_run_id_pins_the_schedule_the_texts_expand_to(monkeypatch):
    # a preset redefined between plannings (as a retrained model would) gives new ids: the canonical text is pinned
    def ids():
        return [r.run_id for r in plan_runs(build_spec({"options": {"detector": "noisy"},
                                                        "axes": {"degrade": {"values": [SCHEDULE]}}}))]

    before = ids()
    from sourceseek.world import camera_model

    monkeypatch.setitem(camera_model.PRESET_TEXT, "harsh", camera_model.PRESET_TEXT["harsh"] + ",jpeg=20")
    assert ids() != before


@pytest.mark.parametrize("data, origin", [
    ({"axes": {"degrade": {"values": ["clean", SCHEDULE]}}}, "axes.degrade value"),
    ({"axes": {"degrade.schedule": {"values": ["1s=harsh"]}}}, 'axes."degrade.schedule" value'),
    ({"scenario": {"degrade.schedule": "1s=harsh"}}, "the scenario"),
])
def test_the_fast_loop_refuses_a_schedule_naming_the_standard_loop(data, origin):
    spec = build_spec({"sweep": {"fast": True}, "options": {"detector": "yolo"}, **data})
    with pytest.raises(ConfigError) as err:
        plan_runs(spec)
    e = err.value
    assert e.field == "sweep.fast" and origin in e.problem and "remove fast = true" in e.fix


def test_a_bad_schedule_in_a_spec_names_the_axis_value_and_the_segment():
    with pytest.raises(ConfigError) as err:
        build_spec({"axes": {"degrade": {"values": ["clean", "clean;2s=harsh;1s=clean"]}}})
    assert err.value.field == "axes.degrade.values[1]" and "degrade.schedule[2].start_s" in str(err.value)
    with pytest.raises(ConfigError) as err:
        build_spec({"scenario": {"degrade.schedule": "1=harsh"}})
    assert err.value.field == "degrade.schedule[0].start_s" and "unit" in str(err.value)  # [scenario]'s own key


def test_scheduled_rows_have_per_segment_columns_and_the_report_a_segment_table(tmp_path):
    spec = build_spec({"sweep": {"name": "sched", "t_final": 3.0}, "options": {"camera_rate_hz": 25},
                       "axes": {"start": {"values": [[25.0, 5.0]]}, "degrade": {"values": [SCHEDULE, "mild"]},
                                "detector": {"values": ["yolo", "rtdetr"]}}})
    runs = plan_runs(spec)
    rows = execute_runs([r.to_dict() for r in runs])
    sched_row, _, plain_row, _ = rows
    assert (sched_row["axis.detector"], sched_row["axis.degrade"]) == ("yolo", SCHEDULE)
    assert sched_row["status"] == plain_row["status"] == "ok"
    assert not any(k.startswith("segment") for k in plain_row) and "camera_schedule" not in plain_row
    assert "segments" not in sched_row                              # flat columns instead of a JSON list
    assert [sched_row[f"segment.{i}.text"] for i in range(3)] == ["clean", "harsh", "clean"]
    assert [sched_row[f"segment.{i}.start_s"] for i in range(3)] == [0.0, 1.0, 2.0]
    # 3 s at 25 Hz from the paper's start (not reached): 25 frames per segment, the run ends in the last one
    assert [sched_row[f"segment.{i}.frames"] for i in range(3)] == [25, 25, 26]
    assert sum(sched_row[f"segment.{i}.frames"] for i in range(3)) == sched_row["frames"]
    assert sched_row[f"segment.1.time_in_segment_s"] == pytest.approx(1.0)
    assert (sched_row["segment_at_end"], sched_row["camera_at_end"], sched_row["reached"]) == (2, "clean", False)
    assert sched_row["segment.0.frames_per_model.yolo"] == 25
    for i in range(3):
        assert sched_row[f"segment.{i}.perception_rmse_px"] > 0
    for row in rows:
        atomic_write_json(shard_path(tmp_path, row["run_id"]), row)
    consolidate(tmp_path)
    md, _ = sweep_report(tmp_path)
    text = md.read_text()
    assert "## Per camera segment" in text and "harsh" in text
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert "| detector | schedule |" in text                         # the detectors' segments kept apart
    segs = [d for d in summary["by_camera_segment"] if d["group"] == {"axis.detector": "yolo"}]
    assert len(summary["by_camera_segment"]) == 6
    assert [(d["segment"], d["text"], d["frames"], d["ended_here"]) for d in segs] == [
        (0, "clean", 25, 0), (1, "harsh", 25, 0), (2, "clean", 26, 1)]
    assert segs[1]["perception_rmse_px"] == pytest.approx(sched_row["segment.1.perception_rmse_px"])


def test_segment_columns_and_pooled_segment_stats():
    segs = [{"segment": 0, "start_s": 0.0, "end_s": 1.0, "text": "clean", "time_in_segment_s": 1.0, "frames": 4,
             "frames_without_estimate": 0, "gated_frames": 0, "perception_rmse_px": 0.1, "frames_per_model": {"yolo": 4}},
            {"segment": 1, "start_s": 1.0, "end_s": None, "text": "harsh", "time_in_segment_s": 0.5, "frames": 3,
             "frames_without_estimate": 1, "gated_frames": 1, "perception_rmse_px": 2.0, "frames_per_model": {}}]
    cols = segment_columns(segs, 1.0)                               # a boundary belongs to the segment it starts
    assert (cols["segment_at_end"], cols["camera_at_end"]) == (1, "harsh")
    assert segment_columns(segs, 0.999)["segment_at_end"] == 0 and segment_columns(None, 1.0) == {}
    assert cols["segment.0.frames_per_model.yolo"] == 4 and cols["segment.1.end_s"] is None
    a = {"status": "ok", "camera_schedule": "S", "reached": True, "collided": False, **cols}
    b = {**a, "segment.1.perception_rmse_px": 1.0, "segment.1.frames_without_estimate": 0, "reached": False,
         "collided": True}
    st = segment_stats([a, b, {"status": "ok", "reached": True}])
    assert [d["frames"] for d in st] == [8, 6] and st[1]["ended_here"] == 2 and st[1]["collided_here"] == 1
    assert [d["frames_without_estimate"] for d in st] == [0, 1] and st[0]["schedule"] == "clean;1s=harsh"
    # pooled over the frames with an estimate: 2 frames at 2.0 px and 3 at 1.0 px
    assert st[1]["perception_rmse_px"] == pytest.approx(np.sqrt((2 * 4.0 + 3 * 1.0) / 5))
    assert st[1]["gated_share"] == pytest.approx(2 / 6) and st[0]["perception_rmse_px"] == pytest.approx(0.1)


def test_segment_stats_keep_the_other_axes_apart():
    # a detector axis beside the schedule: the two detectors' segment frames are not pooled
    segs = [{"segment": 0, "start_s": 0.0, "end_s": None, "text": "clean", "time_in_segment_s": 1.0, "frames": 4,
             "frames_without_estimate": 0, "gated_frames": 0, "perception_rmse_px": 0.1}]
    a = {"status": "ok", "camera_schedule": "S", "axis.detector": "yolo", **segment_columns(segs, 1.0)}
    b = {**a, "axis.detector": "rtdetr", "segment.0.perception_rmse_px": 0.3}
    pooled = segment_stats([a, b])
    assert len(pooled) == 1 and pooled[0]["frames"] == 8
    apart = segment_stats([a, b], ["axis.detector"])
    assert [(d["group"]["axis.detector"], d["frames"], round(d["perception_rmse_px"], 6)) for d in apart] == [
        ("rtdetr", 4, 0.3), ("yolo", 4, 0.1)]
