"""``sourceseek reproduce``: the paper's experiments in one command, resumable and in parallel.

What it runs (every closed-loop run compares the same position sources: YOLOv10 only, RT-DETR
only, the hybrid ECA selector, the oracle selector and the exact position; the Fig. 4 / Fig. 5 runs and
the hybrid-vs-smooth comparison each in the robust loop (dead reckoning, innovation gate) and in the
paper's loop (eq. 12: the latest estimate held, no gate), side by side, at the same camera rate):

1. **Table 1** (grassland, Fig. 4(a)): the static perception evaluation of
   :mod:`sourceseek.perception.evaluate` (per background, clean and occluded) next to the
   closed-loop runs on grassland.
2. **Fig. 4**: closed-loop runs on the four paper backgrounds (grassland, cracked land, two oceans).
3. **Fig. 5**: the same with test-time occlusion bubbles, with snapshots of the camera view at
   several instants.
4. **Hybrid vs smooth**: both controllers, hybrid perception in the loop, from a start behind the
   obstacle.
5. **Fig. 4 under a camera-condition schedule** (only with ``ReproduceConfig.schedule``, CLI
   ``--schedule "clean;6s=harsh;12s=clean"``; off by default): every position source in the closed loop
   while the camera changes along the path (:mod:`sourceseek.world.camera_schedule`), the perceived path
   coloured by the detector the ECA chose, the segment boundaries marked, and per segment the frames, the
   share routed to RT-DETR and the frames without an estimate.
6. **Priority**: the hybrid controller from the starts behind the obstacle under flow priority (the
   default) and jump priority: jumps, clearance, time to source (lambda only matters under jump
   priority: with flow priority a jump needs "not in C", which already implies "in D").

Each run is a job of :mod:`sourceseek.experiments.runner`: it has its own folder under
``<out>/runs/``, is skipped when its ``done.json`` records the same spec (an interrupted
``reproduce`` resumes without recomputing finished runs; the spec includes the fingerprint of the model files the
run loads, so a run of other model files is computed again, never reported beside runs of the current ones),
and writes every file atomically. Runs
execute in parallel worker processes, one per core. The report (``report.md`` and a
self-contained ``report.html``) is rebuilt from the runs' files at the end.
"""

from __future__ import annotations

import os
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .. import config as _config
from ..io import atomic_write_json, read_json_or_none
from ..world.scenario import Scenario, paper_scenario
from .report import Report
from .runner import JobOutcome, run_jobs

__all__ = ["LoopJob", "EvalJob", "ReproduceConfig", "plan_jobs", "plan_reproduction", "run_loop_job", "run_eval_job",
           "reproduce"]

PAPER_BACKGROUNDS = _config.PAPER_BACKGROUNDS
LOOP_DETECTORS = _config.COMPARED_SOURCES  # the paper's comparison: no noisy oracle
NO_CAMERA = tuple(d for d in _config.CAMERA_FREE_SOURCES if d in LOOP_DETECTORS)  # compared, without a camera
DETECTOR_LABELS = _config.POSITION_SOURCE_LABELS


@dataclass(frozen=True)
class LoopJob:
    """One closed-loop run (all fields JSON-able; the scenario travels as TOML text)."""

    name: str
    scenario_toml: str
    detector: str
    background: str
    occlusion: bool
    start_px: tuple[float, float]
    baseline: str | None
    camera_rate_hz: float
    seed: int
    t_final: float
    animation: bool
    snapshots: int  # camera-view snapshots to save (Fig. 5); 0 = none
    models_dir: str | None = None
    loop: str = "robust"
    loop_overrides: tuple = ()  # ((setting, value), ...) on top of the preset
    priority: str | None = None  # None = the scenario's
    models: str | None = field(default=None, metadata={"omit_if_none": True})
    """:func:`~sourceseek.experiments.sweep_spec.models_fingerprint` of the model files the run uses (None: a
    source without models), so that a run computed with other model files is computed again, never reused."""


@dataclass(frozen=True)
class EvalJob:
    """The static Table-1 perception evaluation."""

    name: str
    backgrounds: tuple[str, ...]
    n_frames: int
    seed: int
    models_dir: str | None = None
    degrade: str = "clean"
    regimes: tuple[str, ...] | None = None  # None: sourceseek.perception.regimes.default_regimes()
    models: str | None = field(default=None, metadata={"omit_if_none": True})  # the model files' fingerprint


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``reproduce`` runs. camera_rate_hz (Hz) and t_final (s) apply to every closed-loop run;
    eval_frames is the number of frames per background and occlusion condition of Table 1."""

    camera_rate_hz: float = _config.CAMERA_RATE_HZ
    loops: tuple[str, ...] = ("robust", "paper")
    loop_overrides: tuple = ()  # ((LoopConfig setting, value), ...): applied to every loop
    priorities: tuple[str, ...] = ("flow", "jump")
    t_final: float = 60.0
    seed: int = 0
    eval_frames: int = 20  # per background and regime: 24 regimes x 4 backgrounds = 1,920 frames
    backgrounds: tuple[str, ...] = PAPER_BACKGROUNDS
    detectors: tuple[str, ...] = LOOP_DETECTORS
    behind_start_px: tuple[float, float] = (10.0, 30.0)
    workers: int | None = None
    models_dir: str | None = None
    animations: bool = True
    saddle_comparison: bool = True  # also compare from the smooth baseline's saddle (bisection, ~15 s)
    random_starts: int = 12  # hybrid perception in the loop from this many random starts (0 = none)
    random_starts_seed: int = 7
    degrade: str = "clean"  # the world's camera model for every run and Table 1 (parse_degrade text)
    sweeps: tuple[str, ...] = ()  # sweep spec files to run into <out>/sweeps/<name> (see sourceseek sweep)
    sweep_max_runs: int | None = None  # per sweep and invocation (None = all); rerun to continue
    degraded_loops: tuple[str, ...] = ("mild", "harsh")  # closed loop also under these camera models, every source
    # ... and again under each of these odometry errors ((scale, heading error deg), ...), with the odometry-only
    # baseline beside them: with perfect odometry a detector that misses most frames still reaches on dead
    # reckoning alone, so the degraded-camera outcomes say nothing about perception without an odometry error
    degraded_odometry: tuple[tuple[float, float], ...] = ((1.2, 10.0),)
    eval_regimes: tuple[str, ...] | None = None  # Table 1's regimes (None: all of perception.regimes)
    schedule: str | None = None  # Fig. 4 under this camera-condition schedule, every source (None: not run)
    schedule_background: str | None = None  # its background (None: the first of backgrounds)

    def __post_init__(self):
        from ..world.scenario import ScenarioError

        _config.check_rate_hz(self.camera_rate_hz, "camera_rate_hz")
        if not (np.isfinite(self.t_final) and self.t_final > 0):
            raise ScenarioError("t_final", f"must be > 0 s, got {self.t_final!r}", "use e.g. 60")
        if int(self.eval_frames) != self.eval_frames or self.eval_frames < 2:
            raise ScenarioError("eval_frames", f"must be an integer >= 2, got {self.eval_frames!r}", "use e.g. 200")
        if self.workers is not None and (int(self.workers) != self.workers or self.workers < 1):
            raise ScenarioError("workers", f"must be a positive integer, got {self.workers!r}",
                                "use 1, 2, ... or leave it out for one per core")
        if int(self.random_starts) != self.random_starts or self.random_starts < 0:
            raise ScenarioError("random_starts", f"must be an integer >= 0, got {self.random_starts!r}", "use e.g. 12")
        from ..loopconfig import LoopConfig
        from ..world.camera_model import parse_degrade
        from ..world.camera_schedule import is_schedule_text, parse_schedule

        if is_schedule_text(self.degrade):  # the closed-loop runs follow it; Table 1 takes its camera from 0 s
            parse_schedule(self.degrade)  # checked here, kept as written (a ramp's steps keep their names)
            object.__setattr__(self, "degrade", self.degrade.strip())
        else:
            object.__setattr__(self, "degrade", parse_degrade(self.degrade).to_text())
        if self.schedule is not None:
            if not is_schedule_text(self.schedule):
                raise ScenarioError("schedule", f"{self.schedule!r} is one camera model, not a schedule",
                                    "write segments TIME=CAMERA separated by ';', e.g. clean;6s=harsh;12s=clean")
            parse_schedule(self.schedule, field_name="schedule")
        from ..world.background import background_path

        if not self.backgrounds:
            raise ScenarioError("backgrounds", "no background to run", "use e.g. grassland")
        checks = [("backgrounds", bg) for bg in self.backgrounds]
        if self.schedule_background:
            checks.append(("schedule_background", self.schedule_background))
        for name, value in checks:
            try:
                background_path(value)  # before any run: each one would fail on it
            except ScenarioError as exc:
                raise ScenarioError(name, exc.problem, exc.fix) from None
        if not self.loops:
            raise ScenarioError("loops", "no loop to run", 'use "robust", "paper" or both')
        for lp in self.loops:
            LoopConfig.from_preset(lp, **dict(self.loop_overrides))
        for pr in self.priorities:
            if pr not in ("flow", "jump"):
                raise ScenarioError("priorities", f"unknown priority {pr!r}", 'use "flow" and/or "jump"')
        for text in self.degraded_loops:
            parse_degrade(text, field_name="degraded_loops")
        odo = []
        for item in self.degraded_odometry:
            try:
                scale, heading = (float(v) for v in item)
            except (TypeError, ValueError):
                raise ScenarioError("degraded_odometry", f"{item!r} is not a (scale, heading error in degrees) "
                                    "pair", "use e.g. ((1.2, 10.0),), or () for none") from None
            LoopConfig.from_preset(self.loops[0], **{**dict(self.loop_overrides), "odometry_scale": scale,
                                                     "odometry_heading_error_deg": heading})  # its checks name the field
            odo.append((scale, heading))
        object.__setattr__(self, "degraded_odometry", tuple(odo))


def plan_jobs(config: ReproduceConfig, scenario: Scenario | None = None, *,
              stalling_start_px: tuple[float, float] | None = None) -> tuple[EvalJob, list[LoopJob]]:
    """The evaluation job and the closed-loop jobs of a reproduction. ``stalling_start_px`` (see
    :func:`stalling_start`) adds the hybrid-vs-smooth comparison from the smooth baseline's saddle."""
    sc = scenario or paper_scenario()
    sc = sc.replace(degrade=sc.degrade.with_text(config.degrade))
    toml = sc.to_toml()
    start = tuple(float(v) for v in sc.robot.start)
    jobs: list[LoopJob] = []

    over = tuple((str(k), v) for k, v in config.loop_overrides)

    def job(name, det, bg, occ, *, start_px=start, baseline=None, animation=False, snapshots=0, loop="robust",
            priority=None, scen_toml=None, extra_over=()):
        overrides = over + tuple(extra_over)
        return LoopJob(name=name + loop_suffix(loop) + (f"__{priority}_priority" if priority else ""),
                       scenario_toml=scen_toml or toml, detector=det, background=bg, occlusion=occ,
                       start_px=tuple(start_px), baseline=baseline, camera_rate_hz=float(config.camera_rate_hz),
                       seed=int(config.seed), t_final=float(config.t_final),
                       animation=animation, snapshots=snapshots, models_dir=config.models_dir, loop=loop,
                       loop_overrides=overrides, priority=priority,
                       models=loop_job_models(det, loop, overrides, config.models_dir))

    main_loop = config.loops[0]
    for loop in config.loops:
        for bg in config.backgrounds:
            for occ in (False, True):
                for det in config.detectors:
                    if det in NO_CAMERA and occ:
                        continue  # no camera: occlusion changes nothing
                    name = f"{bg}{'+occl' if occ else ''}/{det}"
                    first = loop == main_loop
                    anim = config.animations and first and det == "hybrid" and bg == config.backgrounds[0]
                    jobs.append(job(name.replace("/", "__"), det, bg, occ, animation=anim, loop=loop,
                                    snapshots=4 if (first and occ and det == "hybrid") else 0))
            if loop != main_loop:
                continue
            for odo in ((None,) + config.degraded_odometry) if config.degraded_loops else ():
                tag, extra = ("", ()) if odo is None else (odometry_tag(odo), (
                    ("odometry_scale", odo[0]), ("odometry_heading_error_deg", odo[1])))
                if odo is not None and "odometry" in config.detectors:  # the baseline under this odometry
                    jobs.append(job(f"{bg}__odometry{tag}", "odometry", bg, False, loop=loop, extra_over=extra))
                for text in config.degraded_loops:  # the closed loop under degraded cameras, every camera source
                    deg_toml = sc.replace(degrade=sc.degrade.with_text(text)).to_toml()
                    for det in config.detectors:
                        if det in NO_CAMERA:
                            continue  # no camera: the degradation changes nothing (see the clean run)
                        jobs.append(job(f"{bg}+{_loop_tag(text)}__{det}{tag}", det, bg, False, scen_toml=deg_toml,
                                        loop=loop, snapshots=3 if (det == "hybrid" and odo is None) else 0,
                                        extra_over=extra))
    if config.schedule:  # Fig. 4 under a camera-condition schedule, every position source, the main loop
        sched_toml = sc.replace(degrade=sc.degrade.with_text(config.schedule)).to_toml()
        bg_s = config.schedule_background or config.backgrounds[0]
        for det in config.detectors:
            jobs.append(job(f"schedule__{det}", det, bg_s, False, scen_toml=sched_toml, loop=main_loop,
                            snapshots=4 if det == "hybrid" else 0))
    bg0 = config.backgrounds[0]
    behind = {"behind": config.behind_start_px}
    if stalling_start_px is not None:
        behind["saddle"] = stalling_start_px
    for loop in config.loops:
        for tag, start_px in behind.items():
            for det in ("exact", "hybrid"):
                if det == "exact" and loop != main_loop:
                    continue  # exact positions: no camera, the loop settings change nothing
                for base in (None, "smooth"):
                    label = "smooth" if base else "hybrid_controller"
                    jobs.append(job(f"{tag}__{det}__{label}", det, bg0, False, start_px=start_px, baseline=base,
                                    loop=loop))
    for pr in config.priorities:
        if pr == sc.controller.priority:
            continue  # the runs above already use the scenario's priority
        for tag, start_px in behind.items():
            for det in ("exact", "hybrid"):
                jobs.append(job(f"{tag}__{det}__hybrid_controller", det, bg0, False, start_px=start_px,
                                loop=main_loop, priority=pr))
    if config.random_starts:
        from .sweep import random_starts

        pts = random_starts(sc, int(config.random_starts), seed=int(config.random_starts_seed), border_px=5.0)
        for i, p in enumerate(pts):
            for occ in (False, True):
                jobs.append(job(f"random{i:02d}{'+occl' if occ else ''}__hybrid", "hybrid", bg0, occ,
                                start_px=(float(p[0]), float(p[1]))))
    ev = EvalJob(name="table1", backgrounds=tuple(config.backgrounds), n_frames=int(config.eval_frames),
                 seed=_config.EVAL_SEED, models_dir=config.models_dir, degrade=sc.degrade.base_model.to_text(),
                 regimes=tuple(config.eval_regimes) if config.eval_regimes else None,
                 models=eval_job_models(config.models_dir))
    return ev, jobs


def loop_job_models(detector: str, loop: str, loop_overrides: tuple, models_dir: str | None) -> str | None:
    """The fingerprint of the model files a closed-loop run of ``detector`` loads (the detectors, and the ECA the
    loop options pick for the hybrid: :attr:`~sourceseek.closedloop.camera.LoopOptions.eca_choice`); None for a
    source without models. Part of the job's spec, so a finished run of other model files (retrained, shipped
    or copied into ``models_dir`` since) is not reused."""
    from ..closedloop.camera import LoopOptions
    from ..loopconfig import LoopConfig
    from .sweep_spec import models_fingerprint

    eca = None
    if detector == "hybrid":
        eca = LoopOptions(detector=detector, loop=LoopConfig.from_preset(loop, **dict(loop_overrides)),
                          models_dir=models_dir).eca_choice
    return models_fingerprint(detector, models_dir, eca)


def eval_job_models(models_dir: str | None) -> str:
    """The fingerprint of every model file Table 1's evaluation reads (both detectors, the ECA of ``models_dir``
    or the shipped one, and the shipped tracked ECA), part of the evaluation job's spec."""
    from ..perception.eca import TRACKED_ECA
    from .sweep_spec import models_fingerprint

    return "+".join(str(models_fingerprint("hybrid", models_dir, eca)) for eca in (None, TRACKED_ECA))


def odometry_tag(odo: tuple[float, float]) -> str:
    """The job-name tag of a degraded-camera run under an odometry error: (1.2, 10.0) -> "__odoerr1.2x10deg"."""
    return f"__odoerr{odo[0]:g}x{odo[1]:g}deg"


def _odometry_label(odo: tuple[float, float] | None) -> str:
    return "" if odo is None else f", odometry {odo[0]:g}x / {odo[1]:g} deg"


def loop_suffix(loop: str) -> str:
    """Folder-name suffix of a loop's runs: none for the robust loop (the names of earlier versions)."""
    return "" if loop == "robust" else f"__{loop}"


def _loop_tag(text: str) -> str:
    """A folder-name tag for a camera-model text ("harsh" -> "harsh", "jpeg=30" -> "jpeg-30")."""
    return "".join(c if c.isalnum() or c in "_-" else "-" for c in text)


def stalling_start(out: Path, config: ReproduceConfig, scenario: Scenario | None = None) -> tuple[float, float]:
    """The start behind the obstacle (at x = behind_start_px[0]) from which the smooth baseline
    (exact positions) runs into its saddle: the stable manifold of the saddle that every smooth
    single-potential controller has behind an obstacle, found by bisection
    (:func:`sourceseek.experiments.sweep.find_stalling_start`). Cached in ``out/stalling_start.json``."""
    from .sweep import find_stalling_start

    sc = scenario or paper_scenario()
    cache = Path(out) / "stalling_start.json"
    key = {"scenario": sc.to_toml(), "x_px": float(config.behind_start_px[0])}
    got = read_json_or_none(cache)
    if got and got.get("key") == key:
        return (float(got["x_px"]), float(got["y_px"]))
    x = float(config.behind_start_px[0])
    oy = float(sc.obstacle.center[1])
    found = find_stalling_start(sc, x_px=x, y_lo_px=oy - 15.0, y_hi_px=oy - 1.0, baseline="smooth")
    atomic_write_json(cache, {"key": key, "x_px": x, "y_px": found["y_px"], "bisection": found})
    return (x, float(found["y_px"]))


# ------------------------------------------------------------------ job functions (run in workers)


def _limit_threads() -> None:
    # one worker per core: keep numpy/BLAS from oversubscribing the machine
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_loop_job(job: LoopJob, folder: Path) -> dict:
    """Execute one :class:`LoopJob` into ``folder``; returns its summary. A job whose model files changed since it
    was planned (``job.models``) fails with a message saying so, rather than recording other models' results."""
    _limit_threads()
    now = None if job.models is None else loop_job_models(job.detector, job.loop, job.loop_overrides, job.models_dir)
    if now != job.models:
        from ..errors import ModelFileError
        from ..perception.detectors import MODELS_DIR

        raise ModelFileError(job.models_dir or MODELS_DIR, f"the model files of {job.detector!r} changed after "
                             f"reproduce planned this run (fingerprint {job.models}, now {now})",
                             "run the same reproduce command again: it plans with the current files and computes "
                             "the runs of the old ones again")
    from ..closedloop.camera import LoopOptions, run_closed_loop
    from ..closedloop.outputs import write_outputs

    sc = Scenario.from_dict(tomllib.loads(job.scenario_toml), origin=f"job {job.name}")
    sc = replace(sc, sim=replace(sc.sim, t_final=job.t_final, seed=job.seed))
    if job.priority:
        sc = replace(sc, controller=replace(sc.controller, priority=job.priority))
    from ..control.measurement import LoopConfig

    opts = LoopOptions(detector=job.detector, camera_rate_hz=job.camera_rate_hz,
                       loop=LoopConfig.from_preset(job.loop, **dict(job.loop_overrides)),
                       background=job.background, occlusion=job.occlusion, seed=job.seed, threads=1,
                       models_dir=job.models_dir)
    res = run_closed_loop(sc, options=opts, baseline=job.baseline, start_px=job.start_px)
    write_outputs(res, folder, animation=job.animation)
    if job.snapshots:
        _write_snapshots(res, folder / "snapshots.png", job.snapshots)
    return res.summary()


def _write_snapshots(result, path: Path, n: int) -> Path | None:
    """Fig. 5 (:func:`sourceseek.closedloop.figures.plot_camera_snapshots`) into ``path``, atomically."""
    from ..closedloop.figures import plot_camera_snapshots, save_figure

    fig = plot_camera_snapshots(result, n, pyplot=False)
    return None if fig is None else save_figure(fig, path, dpi=120)


def run_eval_job(job: EvalJob, folder: Path) -> dict:
    """Execute the Table-1 evaluation into ``folder``; returns its results (JSON)."""
    _limit_threads()
    from ..perception.evaluate import EvalConfig, run_evaluation

    from ..perception.regimes import default_regimes

    cfg = EvalConfig(backgrounds=job.backgrounds, n_frames=job.n_frames, seed=job.seed, threads=1,
                     models_dir=job.models_dir, degrade=job.degrade, regimes=job.regimes or default_regimes())
    res = run_evaluation(cfg, out=folder, resume=True, log=lambda s: None)
    return {"table1_md": str(folder / "table1.md"), "aggregates": res.get("aggregates")}


def _dispatch(job, folder: Path) -> dict:
    return run_eval_job(job, folder) if isinstance(job, EvalJob) else run_loop_job(job, folder)


# ------------------------------------------------------------------ driver and report


REPRODUCE_OUTPUTS = ("runs", "report.md", "report.html", "outcomes.json", "closed_loop_summaries.json",
                     "stalling_start.json", "sweeps")
"""Everything ``reproduce`` writes into its folder; ``report.html`` is written last (the completeness marker)."""
_REPORT_FILES = ("report.md", "report.html", "outcomes.json", "closed_loop_summaries.json")


def plan_reproduction(out: str | Path, config: ReproduceConfig = ReproduceConfig(),
                      scenario: Scenario | None = None) -> list[EvalJob | LoopJob]:
    """Every job :func:`reproduce` runs into ``out``, in run order (the Table-1 evaluation first),
    the hybrid-vs-smooth comparison from the saddle included when ``config.saddle_comparison``
    (its start is found by bisection once and cached in ``out/stalling_start.json``). The one plan:
    :func:`reproduce` runs exactly this list, so a progress bar sized by it ends at N/N."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    saddle = stalling_start(out, config, scenario) if config.saddle_comparison else None
    ev, loops = plan_jobs(config, scenario, stalling_start_px=saddle)
    return [ev, *loops]


def reproduce(out: str | Path, *, config: ReproduceConfig = ReproduceConfig(), scenario: Scenario | None = None,
              on_outcome: Callable[[JobOutcome], None] | None = None,
              on_plan: Callable[[list[EvalJob | LoopJob]], None] | None = None, force: bool = False) -> Path:
    """Run (or resume) everything into ``out`` and write ``out/report.md`` and ``out/report.html``.
    ``on_plan(jobs)`` is called once with :func:`plan_reproduction`'s list before any job runs,
    ``on_outcome(outcome)`` once per job as it finishes. Returns the path of the HTML report.

    ``out`` is claimed first (:func:`sourceseek.io.output_folder`: locked, a folder holding other
    files is refused unless ``force``); the previous report is removed so that an interrupted run
    never shows a stale one. Ctrl-C / SIGTERM (:mod:`sourceseek.interrupts`) stops the workers
    within seconds and raises :class:`~sourceseek.errors.RunInterrupted`; rerunning resumes."""
    from ..errors import RunInterrupted
    from ..interrupts import StopOnSignal, StopRequested
    from ..io import output_folder

    from ..limits import check_steps

    out = Path(out)
    t0 = time.perf_counter()
    check_steps(config.t_final, (scenario or paper_scenario()).sim.dt, field="t_final")  # before any run starts
    with output_folder(out, command="reproduce", outputs=REPRODUCE_OUTPUTS, resumable=True, fresh=_REPORT_FILES,
                       force=force, marker="report.html"), StopOnSignal():
        try:
            jobs = plan_reproduction(out, config, scenario)
        except StopRequested as exc:
            raise RunInterrupted(f"stopped by {exc.signal_name} while searching the saddle start, before any "
                                 f"run started", signal_name=exc.signal_name) from None
        if on_plan is not None:
            on_plan(jobs)
        # the evaluation (jobs[0]) is the longest job: it starts first so it overlaps the closed-loop runs
        outcomes = run_jobs(_dispatch, jobs, out / "runs", workers=config.workers, on_outcome=on_outcome)
        if config.sweeps:
            from .sweep_run import run_sweep
            from .sweep_spec import load_spec

            for path in config.sweeps:
                spec = load_spec(path)
                run_sweep(spec, out / "sweeps" / spec.name, workers=config.workers, max_runs=config.sweep_max_runs)
        return _finish(out, config, jobs[1:], outcomes, time.perf_counter() - t0)


def _finish(out: Path, config: ReproduceConfig, loops: list[LoopJob], outcomes: list[JobOutcome],
            wall: float) -> Path:
    failed = [o for o in outcomes if o.status == "failed"]
    atomic_write_json(out / "outcomes.json", {
        "wall_s": wall, "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in config.__dict__.items()},
        "outcomes": [{"name": o.name, "status": o.status, "wall_s": o.wall_s, "error": o.error} for o in outcomes]})
    _, page = build_report(out, config, loops, wall_s=wall, failed=failed)
    return page


def _summary(out: Path, name: str) -> dict | None:
    return read_json_or_none(out / "runs" / name / "summary.json")


def _fmt(v, nd=2):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _loop_row(label: str, s: dict | None) -> list:
    if s is None:
        return [label] + ["(failed)"] * 8
    per = s.get("frames_per_model") or {}
    share = ", ".join(f"{k} {v}" for k, v in per.items()) if per else "-"
    return [label, _fmt(s.get("reached")), _fmt(s.get("collided")), _fmt(s.get("time_to_source_s")),
            _fmt(s.get("min_clearance_px")), s.get("jumps"), _fmt(s.get("perception_rmse_px"), 3),
            f"{s.get('frames_without_estimate', 0)}/{s.get('frames', 0)}", _fmt(s.get("mean_ms_per_frame")), share]


def _loops_text(config: ReproduceConfig) -> str:
    from ..control.measurement import LoopConfig

    parts = []
    for lp in config.loops:
        c = LoopConfig.from_preset(lp, **dict(config.loop_overrides))
        gate = "no gate" if c.gate_px is None else f"{c.gate_px:g} px gate"
        parts.append(f"{lp}: {c.between_frames.replace('_', ' ')} between frames, {gate}, latency {c.latency_ms} ms")
    return "; ".join(parts)


def _pair_row(label: str, runs: list[dict | None]) -> list:
    """One position source, several loops side by side: reached / time / clearance / jumps / RMSE."""
    row = [label]
    for s in runs:
        if s is None:
            row += ["(not run)"] * 4
            continue
        row += [f"{_fmt(s.get('reached'))}{', COLLIDED' if s.get('collided') else ''}"
                f"{', lost' if s.get('lost') else ''}",
                _fmt(s.get("time_to_source_s")), f"{_fmt(s.get('min_clearance_px'))} / {s.get('jumps')}",
                f"{_fmt(s.get('perception_rmse_px'), 3)} / {_fmt(s.get('perception_rmse_accepted_px'), 3)}"
                f" ({s.get('gated_frames', 0)} gated, {s.get('frames_without_estimate', 0)} missed "
                f"of {s.get('frames', 0)})"]
    return row


def _pair_header(loops) -> list[str]:
    h = ["position source"]
    for lp in loops:
        h += [f"{lp}: reached", f"{lp}: time (s)", f"{lp}: min clearance (px) / jumps",
              f"{lp}: RMSE all / accepted (px)"]
    return h


_LOOP_HEADER = ["position source", "reached", "collided", "time to source (s)", "min clearance (px)", "jumps",
                "perception RMSE (px)", "frames w/o estimate", "ms / frame", "frames per model"]


SCHEDULE_HEADER = ["position source", "reached", "time to source (s)", "segment", "camera", "time in segment (s)",
                   "frames", "routed to RT-DETR", "frames w/o estimate", "gated", "RMSE all / accepted (px)"]


def schedule_rows(summaries: dict[str, dict | None]) -> list[list]:
    """Rows of the schedule section's table: per position source (name -> run summary) and segment, the
    frames, the share of the frames a detector ran on that went to RT-DETR, and the frames without an estimate."""
    rows = []
    for label, s in summaries.items():
        if s is None:
            rows.append([label, "(failed)"] + [""] * (len(SCHEDULE_HEADER) - 2))
            continue
        for i, seg in enumerate(s.get("segments") or []):
            share = seg.get("rtdetr_share")
            per = seg.get("frames_per_model") or {}
            ran = sum(per.values())
            rows.append([label if i == 0 else "", _fmt(s.get("reached")) if i == 0 else "",
                         _fmt(s.get("time_to_source_s")) if i == 0 else "",
                         f"{i}: {seg['start_s']:g}-{'end' if seg['end_s'] is None else format(seg['end_s'], 'g')} s",
                         seg["text"], _fmt(seg.get("time_in_segment_s")), seg.get("frames", 0),
                         "-" if share is None else f"{100 * share:.1f} % ({per.get('rtdetr', 0)}/{ran})",
                         f"{seg.get('frames_without_estimate', 0)}/{seg.get('frames', 0)}",
                         seg.get("gated_frames", 0),
                         f"{_fmt(seg.get('perception_rmse_px'), 3)} / {_fmt(seg.get('perception_rmse_accepted_px'), 3)}"])
    return rows


def _schedule_section(rep: Report, out: Path, config: ReproduceConfig, jobs: list[LoopJob]) -> None:
    from ..world.camera_schedule import parse_schedule

    sched = parse_schedule(config.schedule)
    bg = jobs[0].background
    rep.heading("Fig. 4 under a camera-condition schedule: the scene changes along the path")
    rep.paragraph(
        f"The camera follows the schedule `{config.schedule}` (segments: " + "; ".join(
            f"from {g.start_s:g} s {g.label} ({g.model.to_text()})" for g in sched.segments)
        + f"), on {bg}, {config.loops[0]} loop, models "
        f"{config.models_dir or 'shipped'}; each frame renders with the segment active when it is taken. The "
        "perceived path is coloured by the detector that produced each frame's estimate (blue YOLOv10, green "
        "RT-DETR); orange diamonds mark where the robot was when a segment began. 'Routed to RT-DETR' is the "
        "share of a segment's frames (those a detector ran on) whose estimate came from RT-DETR: the ECA's "
        "choice for the hybrid, the escalation for the cascade.")
    summ = {DETECTOR_LABELS.get(j.detector, j.detector): _summary(out, j.name) for j in jobs}
    rep.table(SCHEDULE_HEADER, schedule_rows(summ), caption="per position source and segment")
    for det in ("hybrid", "cascade"):
        for j in jobs:
            if j.detector != det:
                continue
            fig = out / "runs" / j.name / "trajectory.png"
            if fig.is_file():
                rep.figure(fig.relative_to(out), f"{DETECTOR_LABELS.get(det, det)} perception under the schedule")
            snap = out / "runs" / j.name / "snapshots.png"
            if snap.is_file():
                rep.figure(snap.relative_to(out), "camera view at several instants under the schedule")


def _start_text(start) -> str:
    """A comparison's start, "(10.00, 30.00)": each coordinate to 2 decimals, or to 12 significant digits where it
    has more (the saddle's y, found by bisection, so that the run can be repeated from it)."""
    return "(" + ", ".join(f"{v:.2f}" if abs(v - round(v, 2)) < 1e-9 else f"{v:.12g}" for v in start) + ")"


def build_report(out: Path, config: ReproduceConfig, loops: list[LoopJob], *, wall_s: float,
                 failed: list[JobOutcome]) -> tuple[Path, Path]:
    """Assemble ``report.md`` / ``report.html`` from the runs' files."""
    rep = Report("sourceseek: reproduction of the paper's experiments")
    rep.paragraph(
        f"Generated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {os.cpu_count()} CPU cores; "
        f"total wall time of this invocation {wall_s:.0f} s (finished runs are reused on a rerun). Camera at "
        f"{config.camera_rate_hz:g} Hz for every loop ({_loops_text(config)}); horizon "
        f"{config.t_final:g} s; seed {config.seed}. Distances in map px (map 100 x 60), times in s; perception RMSE "
        "is the Euclidean error of the per-frame estimates along the closed-loop path (frames with an estimate).")
    if failed:
        rep.paragraph("FAILED runs: " + "; ".join(f"{o.name}: {(o.error or '').strip().splitlines()[-1]}"
                                                   for o in failed))

    rep.heading("Table 1: perception on static frames")
    t1 = out / "runs" / "table1" / "table1.md"
    if t1.is_file():
        rep.paragraph("Paper (their hardware): YOLOv10 0.53 px / 14.33 ms, RT-DETR 0.11 px / 40.52 ms, hybrid "
                      "0.28 px / 23.45 ms. Ours, measured here on this machine, batch 1, end to end. The timings are taken "
                      "while the other worker process runs closed-loop jobs, so they are higher than the idle-machine "
                      "figures in benchmarks/RESULTS.md:")
        text = t1.read_text(encoding="utf-8")
        rep.markdown(text.split("## Per regime")[0].split("## Per condition")[0].replace(
            "# Table 1: perception accuracy and time, clean, degraded and occluded", "", 1), shift=1)
        rep.paragraph(f"Per-condition tables: {t1.relative_to(out).as_posix()}.")
        png = out / "runs" / "table1" / "error_vs_position.png"
        if png.is_file():
            rep.figure(png.relative_to(out), "Perception error against position (static frames)")
        png = out / "runs" / "table1" / "accuracy_vs_time.png"
        if png.is_file():
            rep.figure(png.relative_to(out), "Accuracy against time: the single models, the hybrid and its ECA "
                       "threshold sweep (degraded and clean frames)")
    else:
        rep.paragraph("Table 1 evaluation did not finish (see outcomes.json).")

    by_name = {j.name: j for j in loops}
    main_loop = config.loops[0]
    rep.paragraph(
        "Each closed-loop table shows the loops side by side (" + _loops_text(config) + "). The paper's loop is "
        "eq. (12) literally: the controller and both sets use the latest estimate, held between frames; the robust "
        "loop adds dead reckoning and an innovation gate, which can hide what the perception does wrong. "
        "Perception RMSE is the Euclidean error along the path over all frames with an estimate (what the "
        "detector said) / over the accepted frames (what reached the controller).")
    bgs_text = "the four backgrounds" if tuple(config.backgrounds) == PAPER_BACKGROUNDS else ", ".join(config.backgrounds)
    for occ in (False, True):
        rep.heading("Fig. 5: closed loop with occlusion bubbles" if occ else
                    f"Fig. 4 and Table 1 (closed loop): {bgs_text}")
        for bg in config.backgrounds:
            rows = []
            for det in config.detectors:
                base = f"{bg}{'+occl' if occ else ''}__{det}"
                names = [base + loop_suffix(lp) for lp in config.loops]
                if any(n in by_name for n in names):
                    rows.append(_pair_row(DETECTOR_LABELS.get(det, det), [_summary(out, n) for n in names]))
            rep.table(_pair_header(config.loops), rows, caption=f"{bg}{' with occlusions' if occ else ''}")
            for lp in config.loops:
                hyb = f"{bg}{'+occl' if occ else ''}__hybrid" + loop_suffix(lp)
                fig = out / "runs" / hyb / "trajectory.png"
                if fig.is_file():
                    rep.figure(fig.relative_to(out), f"{bg}{' + occlusion' if occ else ''}, {lp} loop: hybrid "
                               "perception; true path solid, perceived path dashed, coloured by the chosen model")
            hyb = f"{bg}{'+occl' if occ else ''}__hybrid" + loop_suffix(main_loop)
            snap = out / "runs" / hyb / "snapshots.png"
            if snap.is_file():
                rep.figure(snap.relative_to(out), f"{bg} + occlusion: camera view at several instants")
            if not occ and bg == config.backgrounds[0]:
                xy = out / "runs" / hyb / "xy_vs_time.png"
                if xy.is_file():
                    rep.figure(xy.relative_to(out), f"Fig. 2: perceived vs true x(t), y(t) (hybrid, {bg}, "
                               f"{main_loop} loop)")
                gif = out / "runs" / hyb / "camera.gif"
                if gif.is_file():  # about 10 MB (120 frames): shown from beside the page
                    rep.figure(gif.relative_to(out), f"Animation of the camera view (hybrid, {bg}, {main_loop} "
                               f"loop): {gif.relative_to(out).as_posix()}, {gif.stat().st_size / 1e6:.1f} MB, "
                               "beside this report (not embedded)", embed=False)

    if config.degraded_loops:
        from ..world.camera_model import PRESET_TEXT, parse_degrade

        rep.heading("Fig. 4 under camera degradations: the closed loop with every position source")
        rep.paragraph("Camera models (the world's camera model, `--degrade` text): " + "; ".join(
            f"{t}: {PRESET_TEXT.get(t) or parse_degrade(t).to_text()}" for t in config.degraded_loops)
            + ". The perceived path is coloured by the detector that produced each frame's estimate (blue YOLOv10, "
            "green RT-DETR), as in the paper's Fig. 4; red crosses are frames without an estimate.")
        if config.degraded_odometry:
            rep.paragraph(
                "With perfect odometry (the loop's default) dead reckoning alone carries a run whose detector misses "
                "most frames: the odometry-only row (no camera) then reaches too, and the outcome says nothing about "
                "the perception. Each table therefore repeats the runs under an odometry error ("
                + "; ".join(f"scale {o[0]:g}, heading error {o[1]:g} deg" for o in config.degraded_odometry)
                + "), where odometry alone ends where its error puts it and a source that reaches is doing the work.")
        sfx = loop_suffix(config.loops[0])
        for text in config.degraded_loops:
            preset = _loop_tag(text)
            for bg in config.backgrounds:
                rows = []
                for odo in (None,) + config.degraded_odometry:
                    tag = "" if odo is None else odometry_tag(odo)
                    for det in config.detectors:
                        name = f"{bg}+{preset}__{det}{tag}{sfx}"
                        if name in by_name:
                            rows.append(_loop_row(DETECTOR_LABELS.get(det, det) + _odometry_label(odo),
                                                  _summary(out, name)))
                    for det in config.detectors:  # the camera-less references: their one (clean-camera) run
                        name = f"{bg}__{det}{tag}{sfx}"
                        if det in NO_CAMERA and name in by_name:
                            label = DETECTOR_LABELS.get(det, det)
                            rows.append(_loop_row(label + _odometry_label(odo) + (
                                "" if "no camera" in label else " (no camera)"), _summary(out, name)))
                if not rows:
                    continue
                rep.table(_LOOP_HEADER, rows, caption=f"{bg}, camera {preset}")
                fig = out / "runs" / f"{bg}+{preset}__hybrid{sfx}" / "trajectory.png"
                if fig.is_file():
                    rep.figure(fig.relative_to(out), f"{bg}, camera {preset}: hybrid perception in the loop")
                snap = out / "runs" / f"{bg}+{preset}__hybrid{sfx}" / "snapshots.png"
                if snap.is_file() and bg == config.backgrounds[0]:
                    rep.figure(snap.relative_to(out), f"{bg}, camera {preset}: camera view at several instants")

    sched_jobs = [j for j in loops if j.name.startswith("schedule__")]
    if sched_jobs:
        _schedule_section(rep, out, config, sched_jobs)

    rep.heading("Hybrid controller vs smooth baseline from behind the obstacle")
    rep.paragraph(
        "Every smooth single-potential controller has a saddle behind the obstacle (the topological "
        "obstruction the hybrid design removes). From a generic start such as the issue's "
        f"{config.behind_start_px} the rotating dither breaks the mirror symmetry and the smooth baseline "
        "gets round; from a start on the saddle's stable manifold (found by bisection, exact positions) "
        "it stalls, and only perception noise eventually pushes it off.")
    for tag in ("behind", "saddle"):
        rows, start = [], None
        for det in ("exact", "hybrid"):
            for key, lab in (("hybrid_controller", "hybrid controller"), ("smooth", "smooth baseline")):
                names = [f"{tag}__{det}__{key}" + loop_suffix(lp) for lp in config.loops]
                if det == "exact":
                    names = [names[0]] + [None] * (len(names) - 1)  # no camera: one run
                if names[0] in by_name:
                    start = by_name[names[0]].start_px
                    rows.append(_pair_row(f"{lab}, {DETECTOR_LABELS[det]}",
                                          [_summary(out, n) if n else None for n in names]))
        if not rows:
            continue
        rep.table(_pair_header(config.loops), rows, caption=f"start {_start_text(start)} px")
        for lp in config.loops:
            for key in ("hybrid_controller", "smooth"):
                fig = out / "runs" / (f"{tag}__hybrid__{key}" + loop_suffix(lp)) / "trajectory.png"
                if fig.is_file():
                    rep.figure(fig.relative_to(out), f"{key.replace('_', ' ')} from {_start_text(start)}, "
                               f"hybrid perception, {lp} loop")

    prs = [p_ for p_ in config.priorities]
    pri_jobs = [j for j in loops if j.priority]
    if pri_jobs:
        rep.heading("Flow priority vs jump priority")
        sc_pr = Scenario.from_dict(tomllib.loads(loops[0].scenario_toml)).controller
        rep.paragraph(
            f"Where C and D overlap the solver flows (flow priority, the default here) or jumps (jump priority, "
            f"the HDS convention). With chi = {sc_pr.chi:g}, lambda = {sc_pr.lam:g}: under flow priority a jump needs "
            "'not in C', i.e. V_q > chi V_{3-q}, which already implies V_q >= (chi - lambda) V_{3-q}, so lambda has "
            "no effect; only under jump priority does the band chi - lambda decide. Hybrid controller, "
            f"{main_loop} loop.")
        rows = []
        for tag in ("behind", "saddle"):
            for det in ("exact", "hybrid"):
                base = f"{tag}__{det}__hybrid_controller" + loop_suffix(main_loop)
                cells = [f"{tag} {DETECTOR_LABELS[det]}"]
                for pr in prs:
                    name = base if pr == sc_pr.priority else f"{base}__{pr}_priority"
                    s_ = _summary(out, name) if (name in by_name) else None
                    cells.append("n/a" if s_ is None else
                                 f"{_fmt(s_.get('reached'))}, {_fmt(s_.get('time_to_source_s'))} s, "
                                 f"{s_.get('jumps')} jumps, clearance {_fmt(s_.get('min_clearance_px'))} px")
                rows.append(cells)
        rep.table(["run"] + [f"{pr} priority: reached, time, jumps, clearance" for pr in prs], rows,
                  caption="both priorities")

    rand = [j for j in loops if j.name.startswith("random")]
    if rand:
        rep.heading("Random starts, hybrid perception in the loop")
        rows = []
        for j in rand:
            rows.append(_loop_row(f"({j.start_px[0]:.1f}, {j.start_px[1]:.1f}){' + occlusion' if j.occlusion else ''}",
                                  _summary(out, j.name)))
        summ = [_summary(out, j.name) for j in rand]
        ok = [s_ for s_ in summ if s_ is not None]
        n_reached = sum(bool(s_["reached"]) for s_ in ok)
        n_coll = sum(bool(s_["collided"]) for s_ in ok)
        rep.paragraph(f"{len(rand)} runs ({len(rand) // 2} uniform random starts at least 10 px outside the diamond and "
                      f"the source region and 5 px inside the map, each clean and with occlusion bubbles, "
                      f"{config.backgrounds[0]}): {n_reached} reached, {n_coll} collided, "
                      f"{len(rand) - len(ok)} failed to run.")
        rep.table(["start (px)"] + _LOOP_HEADER[1:], rows, caption="random starts")

    # machine-readable collection of everything
    everything = {j.name: _summary(out, j.name) for j in loops}
    atomic_write_json(out / "closed_loop_summaries.json", everything)
    from .sweep_report import HEADLINE_HEADER, headline_rows

    sweep_rows = headline_rows(out / "sweeps")
    if sweep_rows:
        rep.heading("Headline sweeps (sourceseek sweep)")
        rep.paragraph("Each row is one sweep under sweeps/ (full reports: `sourceseek sweep-report sweeps/NAME`). "
                      "Reach intervals are exact Clopper-Pearson 95 %; '≤' is the exact one-sided 95 % upper bound "
                      "of the collision rate. A sweep that has not finished shows the runs done so far.")
        rep.table(HEADLINE_HEADER, sweep_rows)
    return rep.write(out)
