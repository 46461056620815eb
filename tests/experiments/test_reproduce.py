"""`reproduce` on a reduced plan: it writes the report, resumes without recomputing finished runs,
and recomputes a run that was interrupted (no done marker, half-written files)."""

from __future__ import annotations

import json

import pytest

from sourceseek.experiments.reproduce import ReproduceConfig, plan_jobs, reproduce

CFG = ReproduceConfig(backgrounds=("grassland",), detectors=("yolo", "exact", "odometry"), t_final=1.0, eval_frames=6,
                      camera_rate_hz=20.0, workers=2, animations=False,
                      saddle_comparison=False, random_starts=1, degraded_loops=("harsh",),
                      eval_regimes=("clean", "harsh", "occluded"))


def test_plan_covers_backgrounds_occlusions_detectors_and_the_smooth_comparison():
    ev, loops = plan_jobs(ReproduceConfig(), stalling_start_px=(10.0, 26.4))
    names = {j.name for j in loops}
    for bg in ("grassland", "cracked_land", "ocean1", "ocean2"):
        for det in ("yolo", "rtdetr", "hybrid", "oracle", "exact"):
            assert f"{bg}__{det}" in names
            if det != "exact":
                assert f"{bg}+occl__{det}" in names
                assert {f"{bg}+mild__{det}", f"{bg}+harsh__{det}"} <= names  # the closed loop under both presets
    for tag in ("behind", "saddle"):
        for det in ("exact", "hybrid"):
            assert {f"{tag}__{det}__hybrid_controller", f"{tag}__{det}__smooth"} <= names
    assert [j.baseline for j in loops if j.name == "saddle__exact__smooth"] == ["smooth"]
    assert [j.start_px for j in loops if j.name == "saddle__exact__smooth"] == [(10.0, 26.4)]
    assert ev.backgrounds == ("grassland", "cracked_land", "ocean1", "ocean2")
    rand = [j for j in loops if j.name.startswith("random")]
    assert len(rand) == 2 * ReproduceConfig().random_starts and all(j.detector == "hybrid" for j in rand)


@pytest.mark.slow
def test_reproduce_writes_report_and_resumes(tmp_path):
    statuses = {}
    page = reproduce(tmp_path, config=CFG, on_outcome=lambda o: statuses.__setitem__(o.name, o.status))
    assert page.is_file() and (tmp_path / "report.md").is_file()
    assert set(statuses.values()) == {"ok"}, statuses
    md = (tmp_path / "report.md").read_text()
    assert "Table 1" in md and "grassland" in md and "smooth baseline" in md
    assert "camera harsh" in md and "Regimes side by side" in md
    # under harsh: YOLOv10 with the loop's odometry and with the odometry error, the odometry-only baselines beside
    assert "| YOLOv10, odometry 1.2x / 10 deg |" in md and "| odometry only (no camera), odometry 1.2x / 10 deg |" in md
    assert "data:image/png;base64," in page.read_text()  # self-contained HTML
    # no temporary files anywhere: every write was atomic
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]

    # simulate an interrupted run: done marker gone, summary half-written
    victim = tmp_path / "runs" / "grassland__yolo"
    (victim / "done.json").unlink()
    (victim / "summary.json").write_text('{"reached": tr')
    statuses.clear()
    reproduce(tmp_path, config=CFG, on_outcome=lambda o: statuses.__setitem__(o.name, o.status))
    assert statuses.pop("grassland__yolo") == "ok"
    assert set(statuses.values()) == {"skipped"}, statuses
    assert json.loads((victim / "summary.json").read_text())["detector"] == "yolo"


def test_bad_options_are_refused_before_any_run():
    from sourceseek.world.scenario import ScenarioError

    from typer.testing import CliRunner

    from sourceseek.cli import app

    for kw, field, flag in [(dict(camera_rate_hz=-1.0), "camera_rate_hz", "--camera-rate"),
                            (dict(t_final=0.0), "t_final", "--t-final"),
                            (dict(eval_frames=1), "eval_frames", "--eval-frames"),
                            (dict(workers=0), "workers", "--workers")]:
        with pytest.raises(ScenarioError, match=field):
            ReproduceConfig(**kw)
        # the library names the field; the CLI adds the flag that sets it
        value = str(next(iter(kw.values())))
        r = CliRunner().invoke(app, ["reproduce", flag, value, "--out", "/nonexistent/never-created"])
        assert r.exit_code == 2 and f"{field} ({flag})" in r.output, r.output


def test_the_cli_progress_bar_is_sized_by_the_plan_reproduce_runs(tmp_path, monkeypatch):
    """The bug: the bar ended at 69/65 because the CLI planned without the saddle comparison."""
    import re

    from typer.testing import CliRunner

    import sourceseek.experiments.reproduce as rep
    from sourceseek.cli import app
    from sourceseek.experiments.runner import JobOutcome

    monkeypatch.setattr(rep, "stalling_start", lambda out, config, scenario=None: (10.0, 26.4))  # skip the bisection
    ran = []

    def fake_run_jobs(fn, jobs, root, *, workers=None, on_outcome=None, **kw):
        outs = [JobOutcome(name=j.name, status="ok", wall_s=0.0) for j in jobs]
        for o in outs:
            ran.append(o.name)
            on_outcome(o)
        return outs

    monkeypatch.setattr(rep, "run_jobs", fake_run_jobs)
    monkeypatch.setattr(rep, "build_report", lambda out, *a, **k: (out / "report.md", out / "report.html"))
    res = CliRunner().invoke(app, ["reproduce", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    planned = rep.plan_reproduction(tmp_path / "p", rep.ReproduceConfig())
    # Table 1; Fig. 4/5 (48 runs: 4 backgrounds x (5 camera sources x 2 occlusions + exact + odometry only)) in
    # the robust and the paper loop; behind + saddle: 8 robust, 4 paper (hybrid perception), 4 under jump priority; 24 random starts;
    # the robust loop under mild and harsh cameras (4 backgrounds x 5 camera sources x 2), again under the 1.2x / 10 deg
    # odometry error with the odometry-only baseline (4 backgrounds x (5 x 2 + 1))
    assert len(ran) == len(planned) == 1 + 2 * 48 + 8 + 4 + 4 + 24 + 40 + 44
    assert [j.name for j in planned].count("saddle__hybrid__smooth") == 1
    done, total = map(int, re.findall(r"(\d+)/(\d+)", res.output)[-1])
    assert done == total == len(ran)
def test_plan_runs_the_paper_and_robust_loops_side_by_side_and_both_priorities():
    import pytest

    from sourceseek.world.scenario import ScenarioError

    ev, loops = plan_jobs(ReproduceConfig(loop_overrides=(("latency_ms", 5.0),)), stalling_start_px=(10.0, 26.4))
    by = {j.name: j for j in loops}
    for bg in ("grassland", "ocean2"):
        for occ in ("", "+occl"):
            robust, paper = by[f"{bg}{occ}__hybrid"], by[f"{bg}{occ}__hybrid__paper"]
            assert (robust.loop, paper.loop) == ("robust", "paper")
            assert robust.camera_rate_hz == paper.camera_rate_hz  # like with like
            assert dict(paper.loop_overrides) == {"latency_ms": 5.0}
    assert {"behind__hybrid__smooth__paper", "saddle__hybrid__hybrid_controller__paper"} <= set(by)
    jump = [j for j in loops if j.priority == "jump"]
    assert {j.name for j in jump} == {f"{t}__{d}__hybrid_controller__jump_priority"
                                      for t in ("behind", "saddle") for d in ("exact", "hybrid")}
    with pytest.raises(ScenarioError, match="loop.preset"):
        ReproduceConfig(loops=("robust", "ideal"))
    with pytest.raises(ScenarioError, match="loop.latency_ms"):
        ReproduceConfig(loop_overrides=(("latency_ms", -1.0),))
    with pytest.raises(ScenarioError, match="priorities"):
        ReproduceConfig(priorities=("flow", "sometimes"))


def test_degraded_camera_runs_are_repeated_under_an_odometry_error_with_the_odometry_only_baseline():
    _, loops = plan_jobs(ReproduceConfig(), stalling_start_px=None)
    by = {j.name: j for j in loops}
    for bg in ("grassland", "ocean2"):
        base = by[f"{bg}__odometry__odoerr1.2x10deg"]
        assert base.detector == "odometry" and dict(base.loop_overrides) == {"odometry_scale": 1.2,
                                                                            "odometry_heading_error_deg": 10.0}
        for text in ("mild", "harsh"):
            for det in ("yolo", "rtdetr", "hybrid", "cascade"):
                plain, odo = by[f"{bg}+{text}__{det}"], by[f"{bg}+{text}__{det}__odoerr1.2x10deg"]
                assert dict(plain.loop_overrides) == {} and plain.scenario_toml == odo.scenario_toml
                assert dict(odo.loop_overrides)["odometry_scale"] == 1.2
    assert not any("__odoerr" in n for n in by if "occl" in n or n.startswith(("behind", "saddle", "random")))
    # none asked: no odometry-error runs; a user's own loop overrides stay under the odometry error's
    _, none = plan_jobs(ReproduceConfig(degraded_odometry=()), stalling_start_px=None)
    assert not [j for j in none if "__odoerr" in j.name] and len(none) == len(loops) - 44
    _, mine = plan_jobs(ReproduceConfig(loop_overrides=(("gate_px", None),), degraded_odometry=((1.05, 3.0),)))
    j = next(j for j in mine if j.name == "grassland+harsh__hybrid__odoerr1.05x3deg")
    assert dict(j.loop_overrides) == {"gate_px": None, "odometry_scale": 1.05, "odometry_heading_error_deg": 3.0}


def test_bad_degraded_odometry_is_refused_naming_the_field():
    from typer.testing import CliRunner

    from sourceseek.cli import app
    from sourceseek.errors import ConfigError

    with pytest.raises(ConfigError, match="degraded_odometry"):
        ReproduceConfig(degraded_odometry=((1.2,),))
    with pytest.raises(ConfigError, match="odometry_scale"):
        ReproduceConfig(degraded_odometry=((-1.0, 0.0),))
    r = CliRunner().invoke(app, ["reproduce", "--degraded-odometry", "1.2;x", "--out", "/nonexistent/never-created"])
    assert r.exit_code == 2 and "--degraded-odometry" in r.output and "SCALE,HEADING_DEG" in r.output, r.output


def test_a_finished_run_of_other_model_files_is_computed_again_not_reused(tmp_path):
    # reproduce resumes a run whose done.json records its spec; the spec names the models folder, and now also the
    # model files' contents: after a retrained rtdetr.onnx lands in that folder, its runs (and Table 1) are computed
    # again instead of being reported beside runs of the new file, while runs without models stay done
    import shutil

    from sourceseek.errors import ModelFileError
    from sourceseek.experiments.reproduce import run_loop_job
    from sourceseek.experiments.runner import is_done, job_spec
    from sourceseek.io import atomic_write_json
    from sourceseek.perception.detectors import MODELS_DIR

    models = tmp_path / "models"
    models.mkdir()
    for name in ("yolo.onnx", "rtdetr.onnx", "eca.onnx"):
        shutil.copyfile(MODELS_DIR / name, models / name)
    cfg = ReproduceConfig(backgrounds=("grassland",), detectors=("yolo", "rtdetr", "hybrid", "exact"),
                          degraded_loops=(), random_starts=0, priorities=("flow",), models_dir=str(models))
    root = tmp_path / "runs"

    def finish(jobs):  # what the runner records for a finished job
        for job in jobs:
            atomic_write_json(root / job.name / "done.json", {"status": "ok", "spec": job_spec(job), "result": {}})

    ev, loops = plan_jobs(cfg)
    finish([ev, *loops])
    assert all(is_done(j, root) for j in [ev, *loops])
    assert "models" not in job_spec(next(j for j in loops if j.detector == "exact"))  # as before: runs stay done
    with open(models / "rtdetr.onnx", "ab") as fh:  # another RT-DETR in the same folder
        fh.write(b"retrained")
    ev2, loops2 = plan_jobs(cfg)
    redo = {j.name for j in [ev2, *loops2] if not is_done(j, root)}
    assert redo == {j.name for j in loops2 if j.detector in ("rtdetr", "hybrid")} | {"table1"}
    assert any(j.detector == "yolo" for j in loops2) and not redo & {j.name for j in loops2 if j.detector == "yolo"}
    # a job planned with the old files whose files change before it runs fails, naming the change
    old = next(j for j in loops if j.detector == "rtdetr")
    with pytest.raises(ModelFileError, match="changed after reproduce planned"):
        run_loop_job(old, tmp_path / "x")


def test_the_report_names_the_backgrounds_that_were_run_not_the_papers(tmp_path):
    from sourceseek.experiments.reproduce import build_report

    hyb = tmp_path / "runs" / "coral_sea__hybrid"
    hyb.mkdir(parents=True)
    (hyb / "xy_vs_time.png").write_bytes(b"\x89PNG\r\n\x1a\n")  # any file: the report embeds it as it is
    cfg = ReproduceConfig(backgrounds=("coral_sea",), detectors=("hybrid",), saddle_comparison=False)
    md = build_report(tmp_path, cfg, [], wall_s=0.0, failed=[])[0].read_text()
    assert "## Fig. 4 and Table 1 (closed loop): coral_sea" in md and "four backgrounds" not in md
    assert "(hybrid, coral_sea, robust loop)" in md and "grassland" not in md.split("## Fig. 4", 1)[1]
    md = build_report(tmp_path, ReproduceConfig(saddle_comparison=False), [], wall_s=0.0, failed=[])[0].read_text()
    assert "## Fig. 4 and Table 1 (closed loop): the four backgrounds" in md


def test_an_unknown_background_is_refused_before_any_run(tmp_path):
    from typer.testing import CliRunner

    from sourceseek.cli import app
    from sourceseek.world.scenario import ScenarioError

    for kw, field in [(dict(backgrounds=("grassland", "nosuchbg")), "backgrounds"),
                      (dict(backgrounds=()), "backgrounds"),
                      (dict(schedule="clean;2s=harsh", schedule_background="nosuchbg"), "schedule_background")]:
        with pytest.raises(ScenarioError, match=field):
            ReproduceConfig(**kw)
    ReproduceConfig(backgrounds=("coral_sea",))  # a shipped name that is not the paper's
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["reproduce", "--backgrounds", "nosuchbg", "--out", str(out)])
    assert r.exit_code == 2 and "backgrounds (--backgrounds)" in r.output and "nosuchbg" in r.output, r.output
    assert not (out / "report.html").exists()  # before, every run failed on it and a report of failures was written


def test_the_comparison_starts_are_written_alike_in_the_caption_and_the_figures(tmp_path):
    from sourceseek.experiments.reproduce import build_report

    cfg = ReproduceConfig(backgrounds=("grassland",), detectors=("exact",), random_starts=0, priorities=("flow",))
    _, loops = plan_jobs(cfg, stalling_start_px=(10.0, 26.401234567891))
    for tag in ("behind", "saddle"):
        run = tmp_path / "runs" / f"{tag}__hybrid__smooth"
        run.mkdir(parents=True)
        (run / "trajectory.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    md = build_report(tmp_path, cfg, loops, wall_s=0.0, failed=[])[0].read_text()
    assert "*start (10.00, 30.00) px*" in md and "smooth from (10.00, 30.00), hybrid perception" in md
    assert "*start (10.00, 26.4012345679) px*" in md and "smooth from (10.00, 26.4012345679), hybrid" in md


def test_the_camera_animation_is_shown_from_its_relative_path_not_as_a_bare_path(tmp_path):
    import re
    import shutil

    from sourceseek.experiments.reproduce import build_report

    hyb = tmp_path / "rep" / "runs" / "grassland__hybrid"
    hyb.mkdir(parents=True)
    gif = b"GIF89a" + bytes(2000)  # any file: the page refers to it (a real one is about 10 MB, 120 frames)
    (hyb / "camera.gif").write_bytes(gif)
    (hyb / "xy_vs_time.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    cfg = ReproduceConfig(backgrounds=("grassland",), detectors=("hybrid",), saddle_comparison=False)
    md, page = build_report(tmp_path / "rep", cfg, [], wall_s=0.0, failed=[])
    assert "![Animation of the camera view (hybrid, grassland, robust loop)" in md.read_text()
    assert "](runs/grassland__hybrid/camera.gif)" in md.read_text()
    text = page.read_text()
    assert "data:image/gif" not in text and "data:image/png" in text  # the PNG is embedded as before
    assert re.search(r"<figure><a href='runs/grassland__hybrid/camera\.gif'><img src='runs/grassland__hybrid/"
                     r"camera\.gif' alt='Animation of the camera view", text)
    shutil.move(tmp_path / "rep", tmp_path / "moved")  # the relative path resolves wherever the folder goes
    src = re.search(r"<img src='([^']+\.gif)'", (tmp_path / "moved" / "report.html").read_text()).group(1)
    assert ((tmp_path / "moved") / src).read_bytes() == gif
