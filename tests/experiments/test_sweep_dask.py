"""`sourceseek sweep` on a dask LocalCluster: determinism, resume, a killed worker, spec errors, the report."""

from __future__ import annotations

import math
import os
import signal
import threading

import pytest

from sourceseek.errors import ConfigError
from sourceseek.experiments.sweep_report import clopper_pearson, sweep_report, upper_bound_one_sided
from sourceseek.experiments.sweep_run import read_rows, run_sweep
from sourceseek.experiments.sweep_spec import build_spec, plan_runs

# timing columns differ between identical runs; everything else must not
_TIMING = ("run_wall_s", "wall_time_s", "controller_wall_s", "loop_frames_per_s", "mean_ms_per_frame", "task_cpu_s")


def _spec(n_starts=6, seed=3, **axes):
    return build_spec({"sweep": {"name": "t", "seed": seed, "t_final": 6.0},
                       "options": {"detector": "noisy", "camera_rate_hz": 50},
                       "axes": {"start": {"random": n_starts}, **axes}})


def _strip(rows):
    return [{k: v for k, v in r.items() if not (k in _TIMING or k.startswith("mean_ms_per_stage"))} for r in rows]


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0", processes=True,
                      silence_logs=40) as cluster, Client(cluster) as c:
        yield c


def test_same_seed_same_rows_and_resume_computes_only_missing(tmp_path, client):
    spec = _spec()
    assert [r.run_id for r in plan_runs(spec)] == [r.run_id for r in plan_runs(_spec())]
    assert [r.axes["start"] for r in plan_runs(spec)] != [r.axes["start"] for r in plan_runs(_spec(seed=4))]
    a = run_sweep(spec, tmp_path / "a", client=client, max_runs=2)
    assert (a.computed, a.reused) == (2, 0)
    first = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "a" / "shards").glob("*.json")}
    b = run_sweep(spec, tmp_path / "a", client=client)
    assert (b.computed, b.reused) == (4, 2)  # only the missing rows
    assert all((tmp_path / "a" / "shards" / n).stat().st_mtime_ns == t for n, t in first.items())
    # a lost shard is recomputed, alone
    victim = sorted((tmp_path / "a" / "shards").glob("*.json"))[0]
    victim.unlink()
    c = run_sweep(spec, tmp_path / "a", client=client)
    assert (c.computed, c.reused) == (1, 5)
    full = run_sweep(spec, tmp_path / "b", client=client)
    assert full.computed == 6
    rows_a, rows_b = read_rows(tmp_path / "a"), read_rows(tmp_path / "b")
    assert len(rows_a) == 6 and all(r["status"] == "ok" for r in rows_a)
    assert _strip(rows_a) == _strip(rows_b)  # same seed -> same rows, whatever the order of computation
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "a" / "runs.parquet")
    assert table.num_rows == 6
    for col in ("reached", "collided", "time_to_source_s", "min_clearance_px", "options.detector",
                "axis.start_x_px", "scenario.controller.k", "options.seed", "frames_without_estimate"):
        assert col in table.column_names
    assert len(set(table.column("options.seed").to_pylist())) == 6  # each run its own renderer/noise seed
    assert (tmp_path / "a" / "runs.csv").read_text().count("\n") == 7


@pytest.mark.slow
def test_killed_worker_loses_no_row(tmp_path):
    from dask.distributed import Client, LocalCluster

    spec = _spec(n_starts=10, seed=5)
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0", processes=True,
                      silence_logs=50) as cluster, Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        killed = threading.Event()

        def on_row(row, done, total):
            if not killed.is_set():
                os.kill(pids[0], signal.SIGKILL)  # mid-sweep: the other runs are queued or in flight
                killed.set()

        out = run_sweep(spec, tmp_path / "k", client=client, on_row=on_row)
        assert killed.is_set()
        assert pids[0] not in client.run(os.getpid).values() or len(client.run(os.getpid)) < 2
    rows = read_rows(tmp_path / "k")
    assert out.computed == 10 and len(rows) == 10 and all(r["status"] == "ok" for r in rows)
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in plan_runs(spec))


@pytest.mark.parametrize("axes, field", [
    ({"speed": {"values": [1, 2]}}, "axes.speed"),
    ({"detector": {"values": []}}, "axes.detector.values"),
    ({"start": {"random": 0}}, "axes.start.random"),
    ({"camera_rate_hz": {"values": [50, -1]}}, "axes.camera_rate_hz.values[1]"),
    ({"controller.k": {"random": 3, "uniform": [0.1, 0.01]}}, "axes.controller.k.uniform"),
    ({"scene": {"random": 2, "obstacle_radius_px": [20, 25], "obstacle_x_px": 80, "max_redraws": 50}}, "axes.scene"),
    # a fixed scene value is checked as a range is (NaN was an OverflowError, a negative radius 1001 redraws)
    ({"scene": {"random": 2, "obstacle_x_px": math.nan}}, "axes.scene.obstacle_x_px"),
    ({"scene": {"random": 2, "source_radius_px": -2.0}}, "axes.scene.source_radius_px"),
    # the values a random axis draws are checked up front, naming the axis (was: the loop's field, mid-planning)
    ({"camera_rate_hz": {"random": 3, "uniform": [-10, -1]}}, "axes.camera_rate_hz.uniform"),
    ({"controller.k": {"random": 3, "uniform": [-0.1, -0.01]}}, "axes.controller.k.uniform"),
    ({"detector": {"random": 2, "choice": ["nope"]}}, "axes.detector.choice"),
])
def test_spec_errors_name_the_field(axes, field):
    with pytest.raises(ConfigError) as err:
        spec = build_spec({"sweep": {"seed": 0}, "axes": axes})
        plan_runs(spec)
    assert err.value.field == field, str(err.value)


def test_sweep_t_final_is_a_number_not_a_boolean():
    # TOML types are strict (docs/reliability.md): t_final = true was taken as a 1 s horizon
    with pytest.raises(ConfigError) as err:
        build_spec({"sweep": {"t_final": True}})
    assert err.value.field == "sweep.t_final"


def test_random_scenes_are_valid_and_redraws_recorded():
    spec = build_spec({"sweep": {"seed": 1}, "options": {"detector": "exact"},
                       "axes": {"scene": {"random": 20, "obstacle_x_px": [20, 85], "obstacle_radius_px": [3, 9]},
                                "start": {"random": 2}}})
    runs = plan_runs(spec)
    assert len(runs) == 40 and len({r.axes["scene"] for r in runs}) == 20
    assert sum(r.scene_redraws for r in runs[::2]) > 0  # obstacles near the source are rejected and redrawn
    from sourceseek.world.scenario import Scenario

    for r in runs:
        Scenario.from_dict(r.scenario).validate_start(r.scenario["robot"]["start"])


def test_clopper_pearson_and_report(tmp_path, client):
    assert upper_bound_one_sided(0, 1200) == pytest.approx(1 - 0.05 ** (1 / 1200), rel=1e-9)  # "at most 0.25 %"
    lo, hi = clopper_pearson(5, 10)
    assert lo == pytest.approx(0.18709, abs=1e-4) and hi == pytest.approx(0.81291, abs=1e-4)
    assert clopper_pearson(0, 10)[0] == 0.0 and math.isnan(clopper_pearson(0, 0)[0])
    spec = _spec(n_starts=2, seed=1, **{"camera_rate_hz": {"values": [20, 50]}})
    run_sweep(spec, tmp_path / "r", client=client)
    md, page = sweep_report(tmp_path / "r")
    text = md.read_text()
    assert "Per camera_rate_hz" in text and "| 20 | 2 |" in text and "| 50 | 2 |" in text
    assert page.read_text().count("data:image/png;base64,") == 2
    # the paper's scene meets the guarantee conditions: one "yes" row with all 4 runs, none "no"
    assert "Per the controller's guarantee conditions" in text and "| yes | 4 |" in text and "| no |" not in text
    from sourceseek.experiments.sweep_report import headline_rows

    (row,) = headline_rows(tmp_path)  # what reproduce's report shows per sweep folder
    assert row[0] == "t" and row[1] == "4 of 4"
    # a second sweep of the same loop preset: a pooled row over both (6 runs), whose bound is the pooled one
    spec2 = build_spec({"sweep": {"name": "u", "seed": 2, "t_final": 6.0},
                        "options": {"detector": "noisy", "camera_rate_hz": 50}, "axes": {"start": {"random": 2}}})
    run_sweep(spec2, tmp_path / "u", client=client)
    rows = headline_rows(tmp_path)
    assert [r[0] for r in rows[:2]] == ["t", "u"] and rows[1][1] == "2 of 2"
    assert rows[2][0] == "all 2 sweeps, robust loop (pooled: t, u)" and rows[2][1] == "6"  # fails if not pooled
    from sourceseek.experiments.sweep_report import _pct, group_stats, load_rows

    both = load_rows(tmp_path / "r") + load_rows(tmp_path / "u")
    assert rows[2][4] == _pct(upper_bound_one_sided(group_stats(both)["collided"], 6))
    # a paper-loop sweep beside them is not pooled with the robust ones (one paper sweep: no pooled row)
    spec3 = build_spec({"sweep": {"name": "v", "seed": 4, "t_final": 6.0},
                        "options": {"detector": "noisy", "camera_rate_hz": 50, "loop": "paper"},
                        "axes": {"start": {"random": 2}}})
    run_sweep(spec3, tmp_path / "v", client=client)
    rows = headline_rows(tmp_path)
    assert [r[0] for r in rows] == ["t", "u", "v", "all 2 sweeps, robust loop (pooled: t, u)"]
    assert rows[3][1] == "6"


def test_degrade_axis_applies_camera_model_text_then_keys():
    from sourceseek.world.scenario import Scenario

    spec = build_spec({"options": {"detector": "yolo"},
                       "axes": {"degrade": {"values": ["clean", "harsh"]}, "degrade.jpeg": {"values": [30]}}})
    texts = [Scenario.from_dict(r.scenario).degrade.model.to_text() for r in plan_runs(spec)]
    assert texts[0] == "jpeg=30" and "motion_blur" in texts[1] and "jpeg=30" in texts[1]
    with pytest.raises(ConfigError) as err:
        build_spec({"axes": {"degrade": {"values": ["clean", "bogus"]}}})
    assert err.value.field == "axes.degrade.values[1]"


def test_cli_dry_run_and_spec_error_exit_codes(tmp_path):
    from typer.testing import CliRunner

    from sourceseek.cli import app

    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "x"\n[axes.start]\nrandom = 7\n[axes.detector]\nvalues = ["yolo", "hybrid"]\n')
    r = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "o"), "--dry-run"])
    assert r.exit_code == 0 and "14 runs" in r.output
    spec.write_text('[axes.detctor]\nvalues = ["yolo"]\n')
    r = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "axes.detctor" in r.output
    assert not (tmp_path / "o").exists()


def test_run_ids_change_with_the_model_files_and_the_camera_model(tmp_path):
    from sourceseek.experiments.sweep_spec import models_fingerprint

    for name in ("yolo.onnx", "rtdetr.onnx", "eca.onnx"):
        (tmp_path / name).write_bytes(name.encode())
    a = models_fingerprint("hybrid", str(tmp_path))
    assert a == models_fingerprint("hybrid", str(tmp_path)) and models_fingerprint("exact", None) is None
    (tmp_path / "eca.onnx").write_bytes(b"retrained")
    assert models_fingerprint("hybrid", str(tmp_path)) != a and models_fingerprint("yolo", str(tmp_path)) is not None
    ids = {t: plan_runs(build_spec({"scenario": {"degrade.preset": t}, "axes": {"start": {"random": 1}}}))[0].run_id
           for t in ("mild", "mild,jpeg=90")}
    assert len(set(ids.values())) == 2


def test_rows_carry_the_guarantee_conditions_of_their_scene():
    """A parameter of the scene known before the run: the paper's scene meets the conditions, a scene with the
    source straight below an obstacle (in its cone K_1) does not; every row of a random-scenes sweep carries it,
    and scene draws do violate it (so the report's split is not empty)."""
    from sourceseek.experiments.sweep_rows import guarantee_columns, params_row
    from sourceseek.world.scenario import DiscSpec, paper_scenario

    assert guarantee_columns(paper_scenario().to_dict()) == {
        "scene.guarantee_met": True, "scene.source_beside_every_obstacle": True, "scene.barrier_clear_of_source": True}
    below = paper_scenario().replace(obstacles=(DiscSpec((50.0, 30.0), 5.0), DiscSpec((90.0, 10.0), 3.0)))
    g = guarantee_columns(below.to_dict())
    assert g["scene.guarantee_met"] is False and g["scene.source_beside_every_obstacle"] is False
    spec = build_spec({"sweep": {"name": "s", "seed": 5, "t_final": 6.0}, "options": {"detector": "noisy"},
                       "axes": {"scene": {"random": 40, "obstacle_x_px": [30.0, 70.0], "obstacle_y_px": [15.0, 45.0],
                                          "source_x_px": [75.0, 95.0], "source_y_px": [10.0, 50.0]}}})
    rows = [params_row(r) for r in plan_runs(spec)]
    met = [r["scene.guarantee_met"] for r in rows]
    assert all(isinstance(v, bool) for v in met) and any(met) and not all(met)


def test_a_model_file_replaced_after_planning_gives_error_rows_not_rows_of_other_models(tmp_path):
    """The run ids name the model files the sweep was planned with; a file replaced before a worker runs the task
    (e.g. a retrained ECA copied into the package) must not give rows of the new file under the old ids."""
    import shutil

    from sourceseek.experiments.sweep_run import execute_runs
    from sourceseek.experiments.sweep_spec import check_models_unchanged
    from sourceseek.perception.estimators import detector_model_path

    shutil.copy(detector_model_path("yolo"), tmp_path / "yolo.onnx")
    spec = build_spec({"sweep": {"name": "m", "seed": 1, "t_final": 2.0},
                       "options": {"detector": "yolo", "models_dir": str(tmp_path)}, "axes": {"start": {"random": 1}}})
    (run,) = plan_runs(spec)
    assert run.models is not None and check_models_unchanged(run) is None
    with open(tmp_path / "yolo.onnx", "ab") as f:  # the file changes after planning
        f.write(b"\0")
    msg = check_models_unchanged(run)
    assert msg is not None and "changed after the sweep was planned" in msg and "run the same sweep command" in msg
    (row,) = execute_runs([run.to_dict()])
    assert row["status"] == "error" and row["run_id"] == run.run_id and "changed after" in row["error"]
    assert [r.run_id for r in plan_runs(spec)] != [run.run_id]  # replanning gives the new files their own ids
