"""`reproduce --schedule`: Fig. 4 under a camera-condition schedule, every position source; off by default."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.errors import ConfigError
from sourceseek.experiments.reproduce import ReproduceConfig, plan_jobs, run_loop_job, schedule_rows
from sourceseek.world.scenario import Scenario

SCHED = "clean;1s=harsh;2s=clean"


def test_the_schedule_section_is_off_by_default_and_plans_every_source():
    _, loops = plan_jobs(ReproduceConfig(), stalling_start_px=(10.0, 26.4))
    assert not [j for j in loops if j.name.startswith("schedule__")]
    cfg = ReproduceConfig(schedule=SCHED, schedule_background="ocean1")
    ev, loops = plan_jobs(cfg, stalling_start_px=(10.0, 26.4))
    sched = [j for j in loops if j.name.startswith("schedule__")]
    assert [j.detector for j in sched] == list(cfg.detectors)
    assert {j.background for j in sched} == {"ocean1"}
    sc = Scenario.from_dict(tomllib.loads(sched[0].scenario_toml))
    assert sc.degrade.camera_schedule.starts_s.tolist() == [0.0, 1.0, 2.0]
    # the other runs keep one camera model throughout
    other = Scenario.from_dict(tomllib.loads(next(j for j in loops if j.name == "grassland__yolo").scenario_toml))
    assert other.degrade.camera_schedule is None


def test_a_schedule_in_degrade_runs_the_loops_and_table1_takes_the_camera_from_0s():
    ev, loops = plan_jobs(ReproduceConfig(degrade="mild;5s=harsh", degraded_loops=()), stalling_start_px=None)
    assert ev.degrade.startswith("motion_blur=5ms")  # mild, the camera from 0 s
    sc = Scenario.from_dict(tomllib.loads(loops[0].scenario_toml))
    assert len(sc.degrade.camera_schedule) == 2


def test_bad_schedules_are_refused_before_any_run(tmp_path):
    with pytest.raises(ConfigError) as e:
        ReproduceConfig(schedule="clean;8s=harsh;4s=clean")
    assert e.value.field == "schedule[2].start_s"
    with pytest.raises(ConfigError) as e:
        ReproduceConfig(schedule="harsh")
    assert e.value.field == "schedule"
    r = CliRunner().invoke(app, ["reproduce", "--schedule", "clean;8=harsh", "--out", str(tmp_path / "never")])
    assert r.exit_code == 2 and "schedule[1].start_s (--schedule)" in r.output.replace("\n", " "), r.output
    assert not (tmp_path / "never").exists()


def test_a_schedule_run_gives_its_per_segment_rows(tmp_path):
    cfg = ReproduceConfig(schedule=SCHED, detectors=("yolo",), camera_rate_hz=20.0, t_final=3.0)
    _, loops = plan_jobs(cfg)
    job = replace(next(j for j in loops if j.name == "schedule__yolo"), snapshots=2)
    s = run_loop_job(job, tmp_path)
    assert (tmp_path / "trajectory.png").is_file() and (tmp_path / "snapshots.png").is_file()
    rows = schedule_rows({"YOLOv10": s})
    assert [r[4] for r in rows] == ["clean", "harsh", "clean"]
    assert rows[0][0] == "YOLOv10" and rows[1][0] == ""
    assert sum(r[6] for r in rows) == s["frames"]
    assert rows[0][7].startswith("0.0 %")  # YOLOv10 only: nothing routed to RT-DETR


@pytest.mark.slow
def test_reproduce_with_a_schedule_writes_the_section(tmp_path):
    from sourceseek.experiments.reproduce import reproduce

    cfg = ReproduceConfig(backgrounds=("grassland",), detectors=("hybrid", "exact"), t_final=3.0, eval_frames=2,
                          camera_rate_hz=20.0, workers=2, animations=False, saddle_comparison=False, random_starts=0,
                          degraded_loops=(), eval_regimes=("clean",), loops=("robust",), priorities=("flow",),
                          schedule=SCHED)
    reproduce(tmp_path, config=cfg)
    md = (tmp_path / "report.md").read_text()
    assert "Fig. 4 under a camera-condition schedule" in md and "routed to RT-DETR" in md
    assert (tmp_path / "runs" / "schedule__hybrid" / "trajectory.png").is_file()
    assert "1: 1-2 s | harsh" in md


def test_a_ramp_in_the_schedule_keeps_its_step_names_in_the_runs():
    _, loops = plan_jobs(ReproduceConfig(schedule="clean;1s..2s=harsh", detectors=("hybrid",)))
    job = next(j for j in loops if j.name == "schedule__hybrid")
    sched = Scenario.from_dict(tomllib.loads(job.scenario_toml)).degrade.camera_schedule
    assert [g.label for g in sched.segments][:3] == ["clean", "harsh 1/8", "harsh 2/8"]
    _, loops = plan_jobs(ReproduceConfig(degrade="clean;1s..2s=harsh", degraded_loops=()))
    sched = Scenario.from_dict(tomllib.loads(loops[0].scenario_toml)).degrade.camera_schedule
    assert sched.segments[-1].label == "harsh 8/8"
