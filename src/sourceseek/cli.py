"""The ``sourceseek`` command line. Thin: each command parses options and calls the library.

Each command imports its implementation lazily so that ``sourceseek --help`` is fast and
commands that need only the runtime install never import torch.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from pathlib import Path
from typing import List, Optional

import typer
from typer.core import TyperCommand, TyperGroup, TyperOption

from sourceseek import config as _cfg  # defaults shared with the library (light: no numpy)
from sourceseek.errors import RunInterrupted, SourceseekError

# ---- the one error path ---------------------------------------------------------------------
# Every command runs inside _Group.invoke: a SourceseekError or OSError (bad input, a bad file or
# folder) is printed as one plain-text line (never through rich markup: user text such as a path
# with "[/old]" prints verbatim) and exits 2; Ctrl-C exits 130; anything else is a bug and prints
# one line asking for --debug. `sourceseek --debug CMD` (or SOURCESEEK_DEBUG=1) adds the traceback.
# The library names fields ("loop.gate_px"); only here are they mapped to the flags of the command.

_FIELD_TO_PARAM = {
    "loop.camera_rate_hz": "camera_rate", "camera_rate_hz": "camera_rate", "loop.models_dir": "models_dir",
    "occlusion.count": "occlusion_count", "occlusion.radius_px": "occlusion_radius",
    "occlusion.opacity": "occlusion_opacity", "occlusion.speed_px_per_frame": "occlusion_speed",
    "world.background": ("background", "backgrounds"), "backgrounds": "backgrounds", "n_frames": "frames", "batch_size": "batch",
    "eval_frames": "eval_frames", "noise.gaussian_std": "gaussian_std", "regimes": "regime",
    "init_weights": "init",
}
_DEBUG = {"on": bool(os.environ.get("SOURCESEEK_DEBUG"))}
_DEGRADE_HELP = ("camera model: a preset (clean, mild, harsh) and/or NAME=LEVEL items, comma-separated, e.g. "
                 "harsh,jpeg=50 or motion_blur=5ms,noise=20; applied on top of the scenario's [degrade] "
                 "(docs/world.md)")
_SCHEDULE_HELP = ("; or a camera-condition schedule, segments TIME=CAMERA separated by ';', e.g. "
                  "'clean;8s=harsh;16s=clean' (each frame renders with the segment active when it is taken; "
                  "T0..T1=CAMERA ramps there in 8 steps)")


def _flag_label(field: Optional[str], command) -> Optional[str]:
    """``field`` with the flag of ``command`` that sets it, e.g. "loop.gate_px (--gate-px)"."""
    if not field or field.startswith("-") or command is None:
        return field
    params = {p.name: p for p in command.params if isinstance(p, TyperOption)}
    alias = _FIELD_TO_PARAM.get(field, ())
    for cand in (*((alias,) if isinstance(alias, str) else alias), field.replace(".", "_"), field.rsplit(".", 1)[-1],
                 field.split(".", 1)[0], field.split(".", 1)[0].split("[", 1)[0]):
        if cand and cand in params:
            flag = next((o for o in params[cand].opts if o.startswith("--")), params[cand].opts[0])
            return f"{field} ({flag})"
    return field


def _error_text(exc: BaseException, command=None) -> str:
    if isinstance(exc, SourceseekError):
        return exc.message(_flag_label(exc.field, command))
    if isinstance(exc, OSError) and exc.filename is not None:
        what = exc.strerror or exc.__class__.__name__
        where = f"{exc.filename}" + (f" -> {exc.filename2}" if exc.filename2 else "")
        return f"{where}: {what}"
    return str(exc) or exc.__class__.__name__


def _this_command() -> str:
    import shlex

    if Path(sys.argv[0]).name in ("sourceseek", "cli.py", "__main__.py"):
        return shlex.join(["sourceseek", *sys.argv[1:]])
    return "the same command (same --out); finished parts are reused"


def _print_error(text: str, *, prefix: str = "error:") -> None:
    typer.echo(typer.style(prefix, fg="red", bold=True) + " " + text, err=True)


class _UserError(Exception):
    """Carries a caught bad-input exception to the one error path (see :func:`_fail`)."""

    def __init__(self, exc: BaseException):
        super().__init__(str(exc))
        self.exc = exc


def _fail(exc: BaseException) -> None:
    """Hand ``exc`` (bad input a command caught) to the one error path: printed plain, exit 2."""
    raise _UserError(exc) from exc


class _Group(TyperGroup):
    def invoke(self, ctx):
        from sourceseek.interrupts import StopOnSignal

        try:
            # every command: SIGTERM unwinds like Ctrl-C (temp files removed, INCOMPLETE says why);
            # parallel commands install the full policy (sourceseek.interrupts) inside
            with StopOnSignal(announce=False):
                return super().invoke(ctx)
        except (typer.Exit, typer.Abort, typer.TyperException):
            raise
        except (_UserError, SourceseekError, OSError) as exc:
            err = exc.exc if isinstance(exc, _UserError) else exc
            if _DEBUG["on"]:
                traceback.print_exception(err, file=sys.stderr)
            text = _error_text(err, self.commands.get(ctx.invoked_subcommand or ""))
            if isinstance(err, RunInterrupted):
                if not err.resume:
                    text += ". To resume, run the same command again: " + _this_command()
                _print_error(text, prefix="interrupted:")
                raise typer.Exit(code=128 + int(getattr(signal.Signals, err.signal_name, signal.SIGINT))) from None
            _print_error(text)
            raise typer.Exit(code=2) from None
        except KeyboardInterrupt as exc:
            if _DEBUG["on"]:
                traceback.print_exc()
            signum = int(getattr(exc, "signum", signal.SIGINT))
            _print_error(f"interrupted ({'Ctrl-C' if signum == signal.SIGINT else signal.Signals(signum).name}); "
                         "run the same command again (an output folder it had started is marked INCOMPLETE)")
            raise typer.Exit(code=128 + signum) from None
        except Exception as exc:  # a bug, not bad input: one line, the traceback with --debug
            if _DEBUG["on"]:
                traceback.print_exc()
            _print_error(f"{exc.__class__.__name__}: {exc}  (an internal error: rerun with "
                         "`sourceseek --debug ...` for the traceback and report it)", prefix="internal error:")
            raise typer.Exit(code=1) from None


# ---- old spellings -----------------------------------------------------------------------------
# One spelling per idea across commands (docs/reliability.md, "CLI spellings"); a plural name takes several
# values (repeat it or comma-separate), a singular one one. A command's old spellings still parse, to the same
# option with the same meaning, and print one notice on stderr naming the canonical flag. They are not options
# of their own: click's token_normalize_func (which it applies to option names only, never to values) maps each
# to its canonical flag while the command parses, so --help lists the canonical flag, whose help names the old one.
OLD_SPELLINGS: dict[str, dict[str, str]] = {  # command -> {old spelling: canonical flag}
    "dataset": {"--quiet": "--no-progress"},
    "evaluate": {"--background": "--backgrounds"},
    "calibrate": {"--background": "--backgrounds"},
    "reproduce": {"--animations": "--animation", "--no-animations": "--no-animation"},
}


class _Command(TyperCommand):
    """A command that accepts its OLD_SPELLINGS: each parses as its canonical flag, with one notice on stderr."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        old = OLD_SPELLINGS.get(self.name or "", {})
        for p in self.params:  # the canonical flag's help names its old spellings
            names = (*getattr(p, "opts", ()), *getattr(p, "secondary_opts", ()))
            marks = [f"{o}: old spelling of {new}" for o, new in old.items() if new in names]
            if marks:
                p.help = f"{p.help or ''} ({'; '.join(marks)})".strip()

    def parse_args(self, ctx, args):
        old = OLD_SPELLINGS.get(self.name or "", {})
        used: dict[str, str] = {}

        def canonical(name: str) -> str:  # an option name without its dashes ("quiet" for --quiet)
            new = old.get("--" + name)
            if new is None:
                return name
            used["--" + name] = new
            return new[2:]

        ctx.token_normalize_func = canonical if old else ctx.token_normalize_func
        rest = super().parse_args(ctx, args)
        for o, new in used.items():
            _say(f"note: {o} is the old spelling of {new}; it still works, but write {new}", err=True)
        return rest


app = typer.Typer(add_completion=False, no_args_is_help=True, cls=_Group,
                  help="Perception-in-the-loop source seeking with a hybrid extremum-seeking controller.")


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="show the Python traceback of an error "
                                     "(also SOURCESEEK_DEBUG=1)")) -> None:
    _DEBUG["on"] = debug or bool(os.environ.get("SOURCESEEK_DEBUG"))


def _say(*parts: object, err: bool = False) -> None:
    """Print plain text (user-supplied paths and names are never interpreted as markup)."""
    typer.echo(" ".join(str(p) for p in parts), err=err)


def _say_written(out: Path, paths) -> None:
    """The files a command actually wrote (summary.json, the completeness marker, last)."""
    names = [Path(p).name for p in (paths.values() if isinstance(paths, dict) else paths)]
    _say(f"wrote {out}/ ({', '.join(names)})")


_FORCE_HELP = ("write into an --out that holds files this command does not write (they are left untouched); "
               "without it such a folder is refused")


def _controller_help() -> str:
    return ("controller gains as KEY=VALUE items, comma-separated, applied on top of the scenario's [controller] "
            "table (e.g. k=0.1,omega=60); keys (default): " + _cfg.ControllerConfig.help())


def _parse_start(start: Optional[str]):
    if start is None:
        return None
    from sourceseek.errors import ConfigError

    parts = start.split(",")
    try:
        x, y = (float(v) for v in parts)
    except ValueError:
        raise ConfigError("--start", f"expected x,y in px, got {start!r}", "write e.g. --start 10,30") from None
    return (x, y)


def _split_names(values: Optional[List[str]]) -> Optional[List[str]]:
    """A plural option's values (``--backgrounds a,b --backgrounds c``: repeated and/or comma-separated) as one
    list; None when none is given."""
    if not values:
        return None
    return [v.strip() for item in values for v in item.split(",") if v.strip()]


# ---- commands are registered below by section; keep each one thin ----

# <<< control commands (simulate) >>>
@app.command("simulate")
def simulate_cmd(
    out: Path = typer.Option(..., "--out", help="output folder: summary.json (written last), arc.npz, arc.csv, "
                             "trajectory.png"),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="scenario TOML (default: the paper's scene)"),
    baseline: Optional[str] = typer.Option(None, "--baseline", help='"smooth": single potential, no switching'),
    start: Optional[str] = typer.Option(None, "--start", help='override the start, "x,y" in px'),
    controller: Optional[str] = typer.Option(None, "--controller", help=_controller_help()),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Simulate the hybrid controller with exact positions and write the results to --out."""
    import json

    from rich.console import Console

    from sourceseek.closedloop.outputs import OUTPUTS, write_outputs
    from sourceseek.closedloop.simulate import simulate
    from sourceseek.io import output_folder
    from sourceseek.world.scenario import load_scenario

    try:
        sc = load_scenario(scenario)
        sc = sc.replace(controller=sc.controller.with_items(controller))
        start_px = _parse_start(start)
        with output_folder(out, command="simulate", outputs=OUTPUTS, force=force):
            res = simulate(sc, baseline=baseline, progress=progress, start_px=start_px)
            paths = write_outputs(res, out)
    except ValueError as exc:
        _fail(exc)
    s = res.summary()
    keys = ("reached", "collided", "time_to_source_s", "min_clearance_px", "jumps", "final_position_px",
            "v_saturations", "termination", "wall_time_s")
    Console().print_json(json.dumps({k: s[k] for k in keys}))
    _say_written(out, paths)
# <<< end control >>>

# <<< world commands (dataset, backgrounds) >>>
@app.command("dataset", cls=_Command)
def dataset_cmd(
    out: Path = typer.Option(..., "--out", help="output folder (created; an existing one with the same settings is resumed)"),
    backgrounds: Optional[List[str]] = typer.Option(
        None, "--backgrounds", "-b", help="shipped names or image files; repeat or comma-separate "
        f"(default: {', '.join(_cfg.PAPER_BACKGROUNDS)})"),
    n: int = typer.Option(2000, "--n", help="number of images"),
    scale: int = typer.Option(2, "--scale", help="render scale (render px per map px)"),
    seed: int = typer.Option(0, "--seed", help="seed: same seed, same bytes"),
    occlusion: bool = typer.Option(False, "--occlusion/--no-occlusion", help="translucent occlusion bubbles (off for training)"),
    occlusion_count: int = typer.Option(3, "--occlusion-count", help="bubbles per frame"),
    occlusion_radius: float = typer.Option(8.0, "--occlusion-radius", help="mean bubble radius (map px)"),
    occlusion_opacity: float = typer.Option(0.6, "--occlusion-opacity", help="bubble opacity 0..1"),
    occlusion_speed: float = typer.Option(0.3, "--occlusion-speed", help="bubble drift (map px per frame)"),
    noise: Optional[str] = typer.Option(None, "--noise", help="'mild' (random mild camera noise per image; the "
                                        "default without --degrade) or 'none'"),
    degrade: Optional[str] = typer.Option(None, "--degrade", help=_DEGRADE_HELP + "; default: the scenario's "
                                          "[degrade] alone (the paper's scene has none: then --noise applies)"),
    degrade_mix: Optional[str] = typer.Option(
        None, "--degrade-mix", help="a camera model per image, seeded: 'random' / 'random:MAX' / 'random:MAX:P_CLEAN' "
        "(one effect or all at a random level up to MAX in 0..2, clean with P_CLEAN = 0.25) or choices 'A|B|C' "
        "(e.g. clean|mild|harsh); instead of --degrade and --noise (training data for detectors)"),
    gaussian_std: Optional[float] = typer.Option(None, "--gaussian-std", help="fixed Gaussian noise std (8-bit levels); overrides --noise"),
    negatives: int = typer.Option(0, "--negatives", help="extra robot-free images (hard negatives, empty labels)"),
    trajectory_fraction: float = typer.Option(0.3, "--trajectory-fraction", help="share of positions along trajectories"),
    trajectory_points: Optional[Path] = typer.Option(None, "--trajectory-points", help=".npy or .csv of (x, y) px points, e.g. from closed-loop runs"),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="scenario TOML (default: the paper's scene)"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
):
    """Render a YOLO-format training dataset (images, labels, data.yaml, manifest.csv)."""
    from rich.console import Console

    try:
        import numpy as np

        from sourceseek.world import OcclusionSpec, ScenarioError, load_scenario
        from sourceseek.world.dataset import DEFAULT_TRAIN_NOISE, export_dataset
        from sourceseek.world.disturbances import NoiseSpec

        sc = load_scenario(scenario)
        occ = (OcclusionSpec(count=occlusion_count, radius_px=occlusion_radius, opacity=occlusion_opacity,
                             speed_px_per_frame=occlusion_speed) if occlusion else None)
        model = sc.degrade.with_text(degrade).model
        mix = None
        if degrade_mix is not None:
            from sourceseek.world.camera_levels import parse_degrade_mix

            if not model.is_identity:
                raise ScenarioError("--degrade-mix", "--degrade-mix and a camera model (--degrade or [degrade]) are both set",
                                    "use one of them: the mixture's choices can hold any camera-model text")
            if noise not in (None, "none") or gaussian_std is not None:
                raise ScenarioError("--degrade-mix", "--degrade-mix and --noise/--gaussian-std are both set",
                                    "drop --noise: the mixture's camera models have their own sensor noise")
            mix = parse_degrade_mix(degrade_mix, field="--degrade-mix")
            noise = "none"
        if not model.is_identity and (noise not in (None, "none") or gaussian_std is not None):
            raise ScenarioError("--noise", "--noise/--gaussian-std and a camera model (--degrade or [degrade]) "
                                "are both set", "use the camera model's noise (e.g. --degrade mild,noise=20)")
        if gaussian_std is not None:
            nz = NoiseSpec(gaussian_std=gaussian_std)
        elif not model.is_identity or noise == "none":
            nz = None
        elif noise in (None, "mild"):
            nz = DEFAULT_TRAIN_NOISE
        else:
            raise ScenarioError("--noise", f"unknown noise preset {noise!r}", "use --noise mild or --noise none")
        pts = None
        if trajectory_points is not None:
            if not trajectory_points.is_file():
                raise ScenarioError("--trajectory-points", f"no such file: {trajectory_points}", "pass a .npy or .csv file")
            try:
                pts = (np.load(trajectory_points, allow_pickle=False) if trajectory_points.suffix == ".npy"
                       else np.loadtxt(trajectory_points, delimiter=",", ndmin=2))
            except (ValueError, OSError) as exc:  # a header line, a non-number, a file that is not .npy
                raise ScenarioError("--trajectory-points", f"cannot read {trajectory_points} as (x, y) positions "
                                    f"({str(exc).rstrip('.')})", "write one x,y pair of map px per line, without a header, or save "
                                    "an (N, 2) array with numpy.save as a .npy file") from None
        summary = export_dataset(out, n=n, backgrounds=_split_names(backgrounds), scale=scale, occlusion=occ,
                                 noise=nz, seed=seed, trajectory_fraction=trajectory_fraction,
                                 trajectory_points=pts, scenario=sc, progress=progress,
                                 degrade=mix if mix is not None else None if model.is_identity else model,
                                 force=force, negatives=negatives)
    except (ValueError, OSError) as exc:
        _fail(exc)
    _say(f"dataset {summary.out_dir}: {summary.n_images} images "
         f"({summary.n_written} written, {summary.n_skipped} already there) "
         + ", ".join(f"{k} {v}" for k, v in summary.per_split.items()))
    _say(f"  ultralytics: data={summary.data_yaml}   manifest: {summary.manifest}")


@app.command("backgrounds")
def backgrounds_cmd(
    preview: Optional[Path] = typer.Option(None, "--preview", help="write a PNG montage of every background rendered with the scene"),
    scale: int = typer.Option(2, "--scale", help="render scale of the preview"),
):
    """List the shipped backgrounds (name, content, source, licence)."""
    from rich.console import Console
    from rich.table import Table

    from sourceseek.world.background import background_info, list_backgrounds

    t = Table("name", "content", "source", "licence")
    for name in list_backgrounds():
        info = background_info(name)
        t.add_row(name, info.get("content", ""), info.get("source package", ""), info.get("licence", ""))
    Console().print(t)
    if preview is not None:
        try:
            from sourceseek.errors import ConfigError
            from sourceseek.io import check_output_folder
            from sourceseek.world.render import write_preview

            if preview.is_dir() or str(preview).endswith(("/", "\\")):
                raise ConfigError("preview", f"{preview} is a folder", f"give a file name, e.g. "
                                  f"{preview / 'backgrounds.png'}")
            check_output_folder(preview.parent, field="preview", create=False)

            write_preview(preview, scale=scale)
        except (ValueError, OSError) as exc:
            _fail(exc)
        _say(f"preview: {preview}")
# <<< end world >>>

# <<< perception commands (train, evaluate, export) >>>
_TRAIN_OPTIONS = {
    # `sourceseek train` option -> (DetectorTrainOptions field, EcaTrainOptions field); None: not for that kind.
    # Defaults and help come from those dataclasses (sourceseek.perception.train_options), the one home of both.
    "epochs": ("epochs", "epochs"), "time_hours": ("time_hours", "time_hours"), "batch": ("batch", "batch_size"),
    "imgsz": ("imgsz", None), "frames": (None, "n_frames"), "models_dir": (None, "models_dir"),
    "threads": ("threads", "threads"), "seed": ("seed", "seed"), "init": ("init_weights", None),
    "arch": ("arch", None), "device": ("device", None), "workers": ("workers", None),
}


def _train_help(option: str) -> str:
    from sourceseek.perception.train_options import DetectorTrainOptions, EcaTrainOptions, option_help  # light

    det, eca = _TRAIN_OPTIONS[option]
    parts = ([("yolo, rtdetr: " if eca else "yolo, rtdetr only: ") + option_help(DetectorTrainOptions, det)]
             if det else []) + ([("eca: " if det else "eca only: ") + option_help(EcaTrainOptions, eca)] if eca else [])
    return ". ".join(parts) + "."


@app.command("train")
def train_cmd(
    kind: str = typer.Argument(..., help="yolo | rtdetr | eca"),
    data: Optional[Path] = typer.Option(None, "--data", help="Dataset folder made by `sourceseek dataset` (has "
                                        "data.yaml); required for yolo/rtdetr, optional for eca."),
    out: Path = typer.Option(..., "--out", help="Run folder (checkpoints, logs, the exported ONNX)."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help=_train_help("epochs")),
    time_hours: Optional[float] = typer.Option(None, "--time-hours", help=_train_help("time_hours")),
    batch: Optional[int] = typer.Option(None, "--batch", help=_train_help("batch")),
    imgsz: Optional[int] = typer.Option(None, "--imgsz", help=_train_help("imgsz")),
    frames: Optional[int] = typer.Option(None, "--frames", help=_train_help("frames")),
    models_dir: Optional[Path] = typer.Option(None, "--models-dir", help=_train_help("models_dir")),
    threads: Optional[int] = typer.Option(None, "--threads", help=_train_help("threads")),
    seed: Optional[int] = typer.Option(None, "--seed", help=_train_help("seed")),
    no_resume: bool = typer.Option(False, "--no-resume", help="Refuse to continue an existing run in --out."),
    ship: bool = typer.Option(False, "--ship", help="Copy the exported model into the package's models/."),
    init: Optional[Path] = typer.Option(None, "--init", help=_train_help("init")),
    arch: Optional[str] = typer.Option(None, "--arch", help=_train_help("arch")),
    device: Optional[str] = typer.Option(None, "--device", help=_train_help("device")),
    workers: Optional[int] = typer.Option(None, "--workers", help=_train_help("workers")),
    labels: Optional[str] = typer.Option(None, "--labels", help="eca only: condition (RT-DETR's expected benefit "
                                         "over the frame's camera condition, the default) | frame (each frame's own "
                                         "benefit)"),
    px_per_ms: Optional[float] = typer.Option(None, "--px-per-ms", help="eca only: what one millisecond of extra "
                                              "computation is worth in px of position error (default 0.016: the "
                                              "paper's Table 1 trade between RT-DETR and YOLOv10)"),
    extra_ms: Optional[float] = typer.Option(None, "--extra-ms", help="eca only: RT-DETR's extra time per frame "
                                             "over YOLOv10 (ms) for the labels' margin (default: measured while "
                                             "labelling, wall clock, which a loaded machine inflates; pin it to an "
                                             "idle measurement, e.g. benchmarks/bench_detectors.py)"),
    tracked_score: Optional[str] = typer.Option(None, "--tracked-score", help="eca only: label from each "
                                                  "detector's error under the closed loop's in-gate rule (a prior "
                                                  "near the truth, the robust loop's 4 px gate, boxes reaching this "
                                                  "fraction of the detector's calibrated threshold inside it; as "
                                                  "evaluate's tracked block) instead of the prior-free error "
                                                  "(off, the default), e.g. 0.5"),
    tracked_prior_px: Optional[float] = typer.Option(None, "--tracked-prior-px", help="eca only, with "
                                                     "--tracked-score: the prior's spread, px per axis (default 1.0)"),
) -> None:
    """Train a detector (YOLOv10n, RT-DETR-tiny or --arch r18 | l; ultralytics, offline, CPU or --device 0) or the
    ECA; export to ONNX; resumable."""
    from sourceseek.errors import ConfigError
    from sourceseek.perception.train_options import build_options

    tracked_score = _cli_score(tracked_score)
    given = {"epochs": epochs, "time_hours": time_hours, "batch": batch, "imgsz": imgsz, "frames": frames,
             "models_dir": models_dir, "threads": threads, "seed": seed, "init": init, "arch": arch,
             "device": device, "workers": workers}
    try:
        col = 1 if kind == "eca" else 0
        fields = {}
        for opt, value in given.items():
            name = _TRAIN_OPTIONS[opt][col]
            if value is not None and name is None:
                raise ConfigError(_TRAIN_OPTIONS[opt][1 - col], f"is not an option of `sourceseek train {kind}`",
                                  f"leave it out (it applies to {'yolo and rtdetr' if col else 'eca'} only)")
            if value is not None:
                fields[name] = value
        rule_flags = {"--labels": ("expected_over", labels), "--px-per-ms": ("px_per_ms", px_per_ms),
                      "--extra-ms": ("extra_ms", extra_ms), "--tracked-score": ("tracked_score", tracked_score),
                      "--tracked-prior-px": ("tracked_prior_px", tracked_prior_px)}
        rule_fields = {k: v for k, v in rule_flags.values() if v is not None}
        if tracked_prior_px is not None and tracked_score is None:
            raise ConfigError("--tracked-prior-px", "needs --tracked-score (the tracked labels)",
                              "add --tracked-score 0.3, or leave --tracked-prior-px out")
        if rule_fields:
            if kind != "eca":
                flag = next(f for f, (_, v) in rule_flags.items() if v is not None)
                raise ConfigError(flag, f"is not an option of `sourceseek train {kind}`", "leave it out "
                                  "(it applies to eca only)")
            from sourceseek.perception.eca_training import OracleRule

            fields["rule"] = OracleRule(**rule_fields)
        if no_resume:
            fields["resume"] = False
        if ship:
            fields["ship"] = True
        options = build_options(kind, **fields)  # every check, before --out is claimed
        from sourceseek.perception.training import require_dataset, train

        require_dataset(kind, data)
        from sourceseek.io import output_folder

        with output_folder(out, command="train", outputs=("*",), resumable=True, fresh=(), marker="the exported ONNX"):
            result = train(kind, data=data, out=out, options=options)
    except (ValueError, RuntimeError, FileNotFoundError, ImportError) as exc:
        _fail(exc)
    _say(result)


@app.command("evaluate", cls=_Command)
def evaluate_cmd(
    out: Path = typer.Option(..., "--out", help="Folder for table1.md, table1.json, per_frame.csv, the plot."),
    background: Optional[List[str]] = typer.Option(None, "--backgrounds", "-b", help="Shipped names or image files; "
                                                   "repeat or comma-separate (default: the paper's four)."),
    regime: Optional[List[str]] = typer.Option(None, "--regime", help="clean | occluded | mild | harsh | NAME@LEVEL "
                                               "(NAME a camera-model effect such as defocus, motion_blur, noise, "
                                               "low_light, jpeg; LEVEL 1 = its mild-preset value, 2 = harsh) | any "
                                               "--degrade text; repeatable (default: clean, every effect at 1 and 2, "
                                               "mild, harsh, occluded)."),
    frames: int = typer.Option(100, "--frames", help="Frames per background and regime."),
    models_dir: Optional[Path] = typer.Option(None, "--models-dir", help="Folder with yolo/rtdetr/eca.onnx "
                                              "(default: the shipped models)."),
    threads: int = typer.Option(1, "--threads", help="onnxruntime threads per model."),
    eca: Optional[str] = typer.Option(None, "--eca", help="the hybrid's ECA: shipped | tracked (labels from the "
                                      "errors under the in-gate rule) or an eca.onnx file (default: --models-dir's, "
                                      "else shipped)."),
    batch: int = typer.Option(16, "--batch", help="Batch size for the throughput measurement (0: skip)."),
    seed: int = typer.Option(_cfg.EVAL_SEED, "--seed", help="Test-set seed."),
    no_resume: bool = typer.Option(False, "--no-resume", help="Recompute cached conditions."),
    degrade: str = typer.Option("clean", "--degrade", help=_DEGRADE_HELP.replace(
        "; applied on top of the scenario's [degrade]", "") + "; under every regime (each regime's effects on top "
        "of it); default clean, the paper's scene's camera, so that each regime shows its own camera condition"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
    tracked_score: str = typer.Option("0.5", "--tracked-score", help="the tracked block (beside the prior-free "
                                      "table): the closed loop's in-gate rule with a prior near the truth; as the "
                                      "loop's --gate-score, the fraction in (0, 1] of each detector's calibrated "
                                      "threshold a box inside the gate must reach (default 0.5; benchmarks/"
                                      "RESULTS.md), or off to skip the block"),
    tracked_absolute: bool = typer.Option(False, "--tracked-absolute", help="the tracked block: --tracked-score is "
                                          "one absolute box score for both detectors instead (its first version)"),
    tracked_prior_px: float = typer.Option(1.0, "--tracked-prior-px", help="the tracked block's prior: truth + "
                                           "N(0, SIGMA^2) px per axis (default 1.0; the gate radius is the robust "
                                           "loop's, 4 px)"),
) -> None:
    """Table 1: RMSE (px, also per axis), misses, gross errors and ms/frame of YOLOv10, RT-DETR and the hybrid,
    per background, in the clean, degraded and occluded regimes; and the tracked block (the loop's in-gate rule
    with a prior near the truth)."""
    from rich.console import Console

    from sourceseek.config import PAPER_BACKGROUNDS
    from sourceseek.perception.evaluate import EvalConfig, run_evaluation

    console = Console()
    try:
        from sourceseek.perception.regimes import default_regimes

        cfg = EvalConfig(backgrounds=tuple(_split_names(background) or PAPER_BACKGROUNDS),
                         regimes=tuple(regime) if regime else default_regimes(), n_frames=frames, seed=seed,
                         threads=threads, models_dir=str(models_dir) if models_dir else None, batch_size=batch,
                         degrade=degrade, tracked_score=tracked_score, tracked_prior_px=tracked_prior_px,
                         tracked_relative=not tracked_absolute, eca=eca)
        run_evaluation(cfg, out=out, resume=not no_resume, log=lambda m: console.print(m, markup=False, highlight=False),
                       force=force)
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        _fail(exc)
    console.print((out / "table1.md").read_text(encoding="utf-8").split("## Per condition")[0], markup=False)


@app.command("calibrate", cls=_Command)
def calibrate_cmd(
    models_dir: Optional[Path] = typer.Option(None, "--models-dir", help="folder with yolo.onnx and rtdetr.onnx "
                                              "(default: the shipped models)"),
    target_fpr: float = typer.Option(0.01, "--target-fpr", help="false positives allowed on robot-free frames"),
    max_miss_rate: float = typer.Option(0.01, "--max-miss-rate", help="robot frames the threshold may lose"),
    seed: int = typer.Option(0, "--seed", help="seed of the calibration frames"),
    background: Optional[List[str]] = typer.Option(None, "--backgrounds", "-b", help="scene mode: calibrate for "
                                                   "these backgrounds (your own image files or shipped names; "
                                                   "repeat or comma-separate) on labelled robot frames; needs --out"),
    degrade: str = typer.Option("harsh", "--degrade", help="scene mode: also calibrate under this camera model "
                                "(preset or NAME=LEVEL items; default harsh: the bound on wrong estimates holds only "
                                "for the conditions calibrated on, so calibrate for the worst camera you expect)"),
    max_gross_rate: float = typer.Option(0.0, "--max-gross-rate", help="scene mode: share of robot frames allowed "
                                         "an estimate more than 2 px off"),
    out: Optional[Path] = typer.Option(None, "--out", help="scene mode: the models folder to write (the models "
                                       "with the scene's thresholds; use it as --models-dir)"),
    eca: bool = typer.Option(True, "--eca/--no-eca", help="scene mode: also retrain the ECA on frames of the scene, "
                             "labelled with the scene thresholds (a few minutes; resumes from DIR/eca_training)"),
    eca_frames: int = typer.Option(4000, "--eca-frames", help="scene mode: frames the scene ECA is trained on "
                                   "(a quarter held out)"),
    eca_extra_ms: Optional[float] = typer.Option(None, "--eca-extra-ms", help="scene mode: RT-DETR's extra ms per "
                                                 "frame for the scene ECA's labels (default: measured while "
                                                 "labelling; a loaded machine inflates it)"),
    eca_px_per_ms: Optional[float] = typer.Option(None, "--eca-px-per-ms", help="scene mode: what a millisecond is "
                                                  "worth in px for the scene ECA's labels (default 0.016, the "
                                                  "paper's Table 1 trade)"),
) -> None:
    """Calibrate the detectors' score thresholds: on robot-free frames (stored beside the models), or for your
    own scene (--backgrounds FILE --out DIR) on labelled robot frames of it."""
    import json

    from sourceseek.perception.calibration import (calibrate_scene_threshold, calibrate_score_threshold,
                                                   write_scene_models, write_thresholds)
    from sourceseek.perception.detectors import default_model_path
    from sourceseek.perception.estimators import detector_model_path

    background = _split_names(background)
    if background:
        if out is None:
            _fail(ValueError("--out: scene mode (--backgrounds) writes a models folder. Fix: pass --out DIR, then "
                             "use --models-dir DIR with run / evaluate / sweep"))
        if eca and eca_frames < 40:  # checked before any work
            _fail(ValueError(f"--eca-frames: {eca_frames} is too few to train and hold out frames. Fix: e.g. "
                             f"4000 (the default), or --no-eca"))
        if eca:
            from sourceseek.perception.eca_training import OracleRule

            for flag, key, value in (("--eca-extra-ms", "extra_ms", eca_extra_ms),
                                     ("--eca-px-per-ms", "px_per_ms", eca_px_per_ms)):
                if value is not None:
                    try:
                        OracleRule(**{key: value})
                    except ValueError as exc:
                        _fail(ValueError(f"{flag}: {exc}"))
        try:
            cals = [calibrate_scene_threshold(k, backgrounds=background, model_path=detector_model_path(k, models_dir),
                                              degrade=degrade, max_gross_rate=max_gross_rate, seed=seed)
                    for k in ("yolo", "rtdetr")]
        except (ValueError, FileNotFoundError) as exc:
            _fail(exc)
        path = write_scene_models(cals, out, models_dir=models_dir)
        for c in cals:
            _say(f"{c.kind}: threshold {c.threshold:g} (stored {c.stored_threshold:g}); held-out robot frames "
                 f"({c.n_heldout}): miss {100 * c.miss_rate:.1f} % (stored: {100 * c.miss_rate_stored:.1f} %), "
                 f"> 2 px {100 * c.gross_rate:.1f} % (stored: {100 * c.gross_rate_stored:.1f} %)")
        _say(f"wrote {path}")
        if eca:
            from sourceseek.perception.calibration import train_scene_eca

            try:
                m = train_scene_eca(out, backgrounds=background, n_frames=eca_frames, seed=seed, log=_say,
                                    extra_ms=eca_extra_ms, px_per_ms=eca_px_per_ms)
            except (ValueError, FileNotFoundError) as exc:
                _fail(exc)
            dv = m.get("degraded_val") or {}
            _say(f"scene ECA: threshold {m['threshold']:.2f}; held-out frames of the scene sent to RT-DETR: "
                 f"{100 * m['eca_rtdetr_share']:.1f} % (degraded {100 * dv.get('eca_rtdetr_share', float('nan')):.1f} "
                 f"%); card {out / 'eca.md'}")
        _say(f"use --models-dir {out}")
        return
    cals = [calibrate_score_threshold(k, model_path=detector_model_path(k, models_dir), target_fpr=target_fpr,
                                      max_miss_rate=max_miss_rate, seed=seed) for k in ("yolo", "rtdetr")]
    path = write_thresholds(cals, models_dir if models_dir is not None else default_model_path("yolo").parent)
    for c in cals:
        _say(json.dumps({k: v for k, v in c.to_dict().items() if k != "extra"}))
    _say(f"wrote {path}")


# <<< end perception >>>

# <<< closedloop commands (run, reproduce) >>>
def _loop_help(name: str) -> str:
    from sourceseek.loopconfig import LoopConfig  # light: no numpy

    return LoopConfig.help(name)


def _cli_number(value: Optional[str]):
    """Command-line text as a number when it is one; other text (e.g. "off", "measured", or a typo the
    library then reports by field) unchanged."""
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        return value


def _cli_score(value: Optional[str]):
    """An in-gate score from the command line, as evaluate's --tracked-score takes it: "off" (or "none") is None,
    other text as :func:`_cli_number` (the library checks the number, naming its field)."""
    if value is not None and value.strip().lower() in ("off", "none"):
        return None
    return _cli_number(value)


def _rate(value: Optional[str]) -> Optional[float]:
    """A camera rate from the command line (a number of Hz; 0 = every step), checked by field."""
    return None if value is None else _cfg.check_rate_hz(_cli_number(value), "loop.camera_rate_hz")


def _loop_option(name: str):
    """The command-line option of LoopConfig setting ``name``: ``--name-with-dashes`` (``--name/--no-name`` for a
    true/false setting), no default (the preset decides), the dataclass's help."""
    import dataclasses

    from sourceseek.loopconfig import LoopConfig

    flag = "--" + name.replace("_", "-")
    default = {f.name: f.default for f in dataclasses.fields(LoopConfig)}[name]
    if isinstance(default, bool):
        flag = f"{flag}/--no-{flag[2:]}"
    return typer.Option(None, flag, help=_loop_help(name))


def _loop_overrides(**raw) -> dict:
    """The loop options given on the command line (numbers converted), for LoopConfig.from_preset."""
    return {k: (v if k in ("between_frames", "gate_reset_frames", "second_opinion", "gate_reset", "gate_score_motion")
                or (k == "gate_score" and str(v).strip().lower() in ("off", "none", "false")) else _cli_number(v))
            for k, v in raw.items() if v is not None}


@app.command("run")
def run_cmd(
    out: Optional[Path] = typer.Option(None, "--out", help="output folder (default: a fresh folder under ./runs/)"),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="scenario TOML (default: the paper's scene)"),
    background: Optional[str] = typer.Option(None, "--background", help="shipped background name or image file "
                                             "(default: the scenario's, grassland)"),
    occlusion: Optional[bool] = typer.Option(None, "--occlusion/--no-occlusion", help="test-time occlusion bubbles"),
    detector: Optional[str] = typer.Option(None, "--detector", help=" | ".join(_cfg.POSITION_SOURCES)
                                           + f" (default: the scenario's, {_cfg.DETECTOR})"),
    camera_rate: Optional[str] = typer.Option(None, "--camera-rate", help="camera frames per second (0 = a frame "
                                              f"every integration step; default: the scenario's, {_cfg.CAMERA_RATE_HZ:g})"),
    loop: Optional[str] = typer.Option(None, "--loop", help=_loop_help("preset") + "; default: the scenario's [loop]"),
    between_frames: Optional[str] = typer.Option(None, "--between-frames", help=_loop_help("between_frames")),
    gate_px: Optional[str] = typer.Option(None, "--gate-px", help=_loop_help("gate_px")),
    gate_reset_frames: Optional[int] = typer.Option(None, "--gate-reset-frames", help=_loop_help("gate_reset_frames")),
    odometry_scale: Optional[str] = typer.Option(None, "--odometry-scale", help=_loop_help("odometry_scale")),
    odometry_heading_error_deg: Optional[str] = typer.Option(None, "--odometry-heading-error-deg",
                                                             help=_loop_help("odometry_heading_error_deg")),
    latency_ms: Optional[str] = typer.Option(None, "--latency-ms", help=_loop_help("latency_ms")),
    second_opinion: Optional[str] = _loop_option("second_opinion"),
    gate_reset: Optional[str] = _loop_option("gate_reset"),
    gate_reset_tol_px: Optional[str] = _loop_option("gate_reset_tol_px"),
    gate_reset_scale_bound: Optional[str] = _loop_option("gate_reset_scale_bound"),
    gate_reset_heading_bound_deg: Optional[str] = _loop_option("gate_reset_heading_bound_deg"),
    gate_score: Optional[str] = _loop_option("gate_score"),
    gate_score_motion: Optional[bool] = _loop_option("gate_score_motion"),
    stop: str = typer.Option("reach", "--stop", help="reach: stop at the first entry into the source disc; never: "
                             "run to t_final and report when the dither-averaged position settles"),
    t_final: Optional[float] = typer.Option(None, "--t-final", help="horizon, s (default: the scenario's sim.t_final)"),
    seed: Optional[int] = typer.Option(None, "--seed", help="renderer / noise seed (default: sim.seed)"),
    start: Optional[str] = typer.Option(None, "--start", help='override the start, "x,y" in px'),
    baseline: Optional[str] = typer.Option(None, "--baseline", help='"smooth": the non-hybrid baseline'),
    controller: Optional[str] = typer.Option(None, "--controller", help=_controller_help()),
    threads: int = typer.Option(1, "--threads", help="onnxruntime threads per model"),
    models_dir: Optional[Path] = typer.Option(None, "--models-dir", help="folder with yolo.onnx, rtdetr.onnx, "
                                              "eca.onnx (default: the shipped models)"),
    eca: Optional[str] = typer.Option(None, "--eca", help="hybrid: the ECA, shipped (prior-free labels) | tracked "
                                      "(labels from the errors under the in-gate rule) or an eca.onnx file "
                                      "(default: --models-dir's; else tracked where the loop uses the in-gate "
                                      "score, the robust loop's default, and shipped where it does not)"),
    eca_interval: int = typer.Option(1, "--eca-interval", help="hybrid: camera frames between two ECA decisions "
                                     "(1 = every frame, the paper's; the chosen detector is held in between)"),
    animation: bool = typer.Option(True, "--animation/--no-animation", help="write camera.gif"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
    degrade: Optional[str] = typer.Option(None, "--degrade", help=_DEGRADE_HELP + _SCHEDULE_HELP + "; default: "
                                          "the scenario's [degrade] alone (the paper's scene has none: a clean "
                                          "camera)"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """The main job: the hybrid controller steered by camera-based estimates; writes summary, figures, animation."""
    import json
    import time as _time

    from rich.console import Console

    from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
    from sourceseek.closedloop.outputs import OUTPUTS, write_outputs
    from sourceseek.io import output_folder
    from sourceseek.world.scenario import load_scenario

    try:
        sc = load_scenario(scenario)
        sc = sc.replace(degrade=sc.degrade.with_text(degrade), controller=sc.controller.with_items(controller))
        opts = LoopOptions.from_scenario(sc, detector=detector, camera_rate_hz=_rate(camera_rate), loop=loop,
                                         **_loop_overrides(between_frames=between_frames, gate_px=gate_px,
                                                           gate_reset_frames=gate_reset_frames,
                                                           odometry_scale=odometry_scale,
                                                           odometry_heading_error_deg=odometry_heading_error_deg,
                                                           latency_ms=latency_ms, second_opinion=second_opinion,
                                                           gate_reset=gate_reset, gate_reset_tol_px=gate_reset_tol_px,
                                                           gate_reset_scale_bound=gate_reset_scale_bound,
                                                           gate_reset_heading_bound_deg=gate_reset_heading_bound_deg,
                                                           gate_score=gate_score,
                                                           gate_score_motion=gate_score_motion),
                                         background=background, occlusion=occlusion,
                                         seed=seed, threads=threads, eca_interval=eca_interval, eca=eca,
                                         models_dir=None if models_dir is None else str(models_dir))
        start_px = _parse_start(start)
        if out is None:
            out = Path("runs") / _time.strftime("run-%Y%m%d-%H%M%S")
            k = 1
            while out.exists():
                out = out.with_name(out.name.split("~")[0] + f"~{k}")
                k += 1
        with output_folder(out, command="run", outputs=OUTPUTS, force=force):
            res = run_closed_loop(sc, options=opts, start_px=start_px, baseline=baseline, progress=progress,
                                  stop=stop, t_final=t_final)
            paths = write_outputs(res, out, animation=animation)
    except (ValueError, RuntimeError) as exc:
        _fail(exc)
    s = res.summary()
    keys = ("reached", "collided", "time_to_source_s", "settle_time_s", "settled_radius_px", "min_clearance_px",
            "jumps", "frames", "frames_without_estimate", "gated_frames", "frames_per_model", "perception_rmse_px",
            "perception_rmse_accepted_px", "mean_ms_per_frame", "wall_time_s", "loop")
    console = Console()
    console.print_json(json.dumps({k: s.get(k) for k in keys}))
    for w in s.get("warnings") or ():
        console.print(f"[yellow]warning:[/yellow] {w}", highlight=False)
    _say_written(out, paths)


def _odometry_pairs(text: str) -> tuple:
    """``"1.2,10;1.05,3"`` -> ((1.2, 10.0), (1.05, 3.0)); ``"none"`` or "" -> ()."""
    from sourceseek.errors import ConfigError

    if text.strip().lower() in ("", "none"):
        return ()
    pairs = []
    for item in text.split(";"):
        parts = [v.strip() for v in item.split(",")]
        try:
            scale, heading = (float(v) for v in parts)
        except ValueError:
            raise ConfigError("--degraded-odometry", f"{item.strip()!r} is not SCALE,HEADING_DEG",
                              "write pairs such as 1.2,10 separated by ';', or none") from None
        pairs.append((scale, heading))
    return tuple(pairs)


@app.command("reproduce", cls=_Command)
def reproduce_cmd(
    out: Path = typer.Option(Path("runs/reproduce"), "--out", help="output folder (rerun with the same folder "
                             "to resume: finished runs are not recomputed)"),
    camera_rate: str = typer.Option(f"{_cfg.CAMERA_RATE_HZ:g}", "--camera-rate", help="camera frames per second "
                                    "for every run (0 = a frame every integration step)"),
    loops: str = typer.Option("robust,paper", "--loops", help="loop presets to run side by side (comma-separated; "
                              "the first also runs the random starts and the priority comparison)"),
    between_frames: Optional[str] = typer.Option(None, "--between-frames", help=_loop_help("between_frames")),
    gate_px: Optional[str] = typer.Option(None, "--gate-px", help=_loop_help("gate_px")),
    gate_reset_frames: Optional[int] = typer.Option(None, "--gate-reset-frames", help=_loop_help("gate_reset_frames")),
    odometry_scale: Optional[str] = typer.Option(None, "--odometry-scale", help=_loop_help("odometry_scale")),
    odometry_heading_error_deg: Optional[str] = typer.Option(None, "--odometry-heading-error-deg",
                                                             help=_loop_help("odometry_heading_error_deg")),
    latency_ms: Optional[str] = typer.Option(None, "--latency-ms", help=_loop_help("latency_ms")),
    second_opinion: Optional[str] = _loop_option("second_opinion"),
    gate_reset: Optional[str] = _loop_option("gate_reset"),
    gate_reset_tol_px: Optional[str] = _loop_option("gate_reset_tol_px"),
    gate_reset_scale_bound: Optional[str] = _loop_option("gate_reset_scale_bound"),
    gate_reset_heading_bound_deg: Optional[str] = _loop_option("gate_reset_heading_bound_deg"),
    gate_score: Optional[str] = _loop_option("gate_score"),
    gate_score_motion: Optional[bool] = _loop_option("gate_score_motion"),
    priorities: str = typer.Option("flow,jump", "--priorities", help="priorities to compare on the starts behind "
                                   "the obstacle (comma-separated: flow, jump)"),
    t_final: float = typer.Option(60.0, "--t-final", help="horizon of each closed-loop run (s)"),
    eval_frames: int = typer.Option(20, "--eval-frames", help="Table-1 frames per background and regime"),
    workers: Optional[int] = typer.Option(None, "--workers", help="parallel processes (default: one per core)"),
    seed: int = typer.Option(0, "--seed", help="seed of the renderer and occlusions"),
    animations: bool = typer.Option(True, "--animation/--no-animation", help="write camera.gif for the hybrid run"),
    degrade: str = typer.Option("clean", "--degrade", help=_DEGRADE_HELP.replace(
        "the scenario's [degrade]", "the paper's scene") + "; every closed-loop run and Table 1" + _SCHEDULE_HELP
        + " (closed-loop runs; Table 1 takes the camera from 0 s); default clean, the paper's scene's camera (the "
        "degraded-camera runs take mild and harsh themselves, Table 1 its regimes)"),
    backgrounds: Optional[List[str]] = typer.Option(None, "--backgrounds", "-b", help="shipped names or image "
                                                    "files; repeat or comma-separate (default: the paper's four)"),
    detectors: Optional[List[str]] = typer.Option(None, "--detectors", help="position sources of the closed-loop "
                                                  "runs (default: " + ", ".join(_cfg.COMPARED_SOURCES) + ")"),
    degraded_odometry: str = typer.Option("1.2,10", "--degraded-odometry", help="repeat the degraded-camera runs "
                                          "(mild, harsh) under these odometry errors, SCALE,HEADING_DEG pairs "
                                          "separated by ';', with the odometry-only baseline beside them ('none': "
                                          "only the loop's own odometry)"),
    random_starts: int = typer.Option(12, "--random-starts", help="hybrid runs from this many random starts "
                                      "(each clean and occluded; 0 = none)"),
    saddle: bool = typer.Option(True, "--saddle/--no-saddle", help="also compare from the smooth baseline's "
                                "saddle (bisection, about 15 s)"),
    models_dir: Optional[Path] = typer.Option(None, "--models-dir", help="folder with yolo.onnx, rtdetr.onnx, "
                                              "eca.onnx for every run and Table 1 (default: the shipped models)"),
    schedule: Optional[str] = typer.Option(None, "--schedule", help="also run Fig. 4 under this camera-condition "
                                           "schedule with every position source, e.g. 'clean;6s=harsh;12s=clean' "
                                           "(segments TIME=CAMERA; docs/world.md); default: not run"),
    schedule_background: Optional[str] = typer.Option(None, "--schedule-background", help="background of the "
                                                      "--schedule runs (default: the first of --backgrounds)"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
    sweep: Optional[List[Path]] = typer.Option(None, "--sweep", help="also run this sweep spec into OUT/sweeps/NAME "
                                               "and summarise it in the report (repeatable; e.g. "
                                               "examples/sweeps/starts-1000-clean.toml)"),
    sweep_max_runs: Optional[int] = typer.Option(None, "--sweep-max-runs", help="compute at most this many missing "
                                                 "runs per sweep now (rerun to continue)"),
) -> None:
    """The paper's experiments in one command: Table 1, Fig. 4 backgrounds, Fig. 5 occlusions, hybrid vs smooth.

    Ctrl-C (or SIGTERM) stops it within seconds: queued runs are cancelled, the workers stopped,
    finished runs kept; the same command resumes. A second Ctrl-C exits at once."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sourceseek.experiments.reproduce import ReproduceConfig, reproduce

    console = Console()
    try:
        extra = {}
        if backgrounds:
            extra["backgrounds"] = tuple(_split_names(backgrounds))
        if detectors:
            extra["detectors"] = tuple(_split_names(detectors))
        over = _loop_overrides(between_frames=between_frames, gate_px=gate_px, gate_reset_frames=gate_reset_frames,
                               odometry_scale=odometry_scale, odometry_heading_error_deg=odometry_heading_error_deg,
                               latency_ms=latency_ms, second_opinion=second_opinion, gate_reset=gate_reset,
                               gate_reset_tol_px=gate_reset_tol_px, gate_reset_scale_bound=gate_reset_scale_bound,
                               gate_reset_heading_bound_deg=gate_reset_heading_bound_deg, gate_score=gate_score,
                               gate_score_motion=gate_score_motion)
        extra["degraded_odometry"] = _odometry_pairs(degraded_odometry)
        cfg = ReproduceConfig(camera_rate_hz=_rate(camera_rate), t_final=t_final, eval_frames=eval_frames,
                              workers=workers, seed=seed, animations=animations, degrade=degrade,
                              random_starts=random_starts, saddle_comparison=saddle,
                              loops=tuple(v.strip() for v in loops.split(",") if v.strip()),
                              loop_overrides=tuple(over.items()),
                              priorities=tuple(v.strip() for v in priorities.split(",") if v.strip()),
                              sweeps=tuple(str(p) for p in (sweep or ())), sweep_max_runs=sweep_max_runs,
                              models_dir=None if models_dir is None else str(models_dir), schedule=schedule,
                              schedule_background=schedule_background, **extra)
        with Progress(TextColumn("[bold]reproduce"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
                      TimeElapsedColumn(), console=console) as prog:
            task = prog.add_task("planning (the saddle start is found by bisection once)", total=None)

            def planned(jobs):  # the library's one plan sizes the bar
                prog.update(task, total=len(jobs), description="")

            def tick(o):
                prog.update(task, advance=1, description=f"{o.name}: {o.status}")
                if o.status == "failed":
                    console.print(f"failed {o.name}:\n{o.error}", markup=False, highlight=False)

            page = reproduce(out, config=cfg, on_outcome=tick, on_plan=planned, force=force)
    except (ValueError, RuntimeError) as exc:
        _fail(exc)
    _say(f"report: {page}  (and {page.with_suffix('.md')})")
# <<< end closedloop >>>


# <<< sweeps (issue 11) >>>
@app.command("sweep")
def sweep_cmd(
    spec: Optional[Path] = typer.Argument(None, help="sweep spec TOML (axes as grids or seeded random draws); "
                                          "or use the flags below for the common axes"),
    out: Path = typer.Option(..., "--out", help="output folder (rerun the same command to resume: only missing "
                             "rows are computed)"),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="scenario TOML (flags mode; default: paper)"),
    starts: Optional[int] = typer.Option(None, "--starts", help="random starts over the free map (flags mode)"),
    detector: Optional[str] = typer.Option(None, "--detector", help=" | ".join(_cfg.POSITION_SOURCES)),
    background: Optional[str] = typer.Option(None, "--background", help="shipped background name or image file"),
    occlusion: Optional[bool] = typer.Option(None, "--occlusion/--no-occlusion", help="test-time occlusion bubbles"),
    camera_rate: Optional[str] = typer.Option(None, "--camera-rate", help="camera frames per second (0 = a frame "
                                              "every integration step; default: the scenario's, "
                                              f"{_cfg.CAMERA_RATE_HZ:g})"),
    t_final: Optional[float] = typer.Option(None, "--t-final", help="horizon of each run (s)"),
    seed: int = typer.Option(0, "--seed", help="seed of every random axis (flags mode)"),
    fast: bool = typer.Option(False, "--fast/--no-fast", help="flags mode: the fast loop (region-of-interest "
                              "detection, see docs/sweeps.md)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="address of an existing dask scheduler, "
                                            "e.g. tcp://HOST:8786 (default: a LocalCluster on this machine)"),
    workers: Optional[int] = typer.Option(None, "--workers", help="LocalCluster worker processes (default: cores)"),
    retry_errors: bool = typer.Option(False, "--retry-errors", help="recompute runs whose stored row is an error"),
    max_runs: Optional[int] = typer.Option(None, "--max-runs", help="compute at most this many missing runs now"),
    dry_run: bool = typer.Option(False, "--dry-run", help="validate the spec and print the number of runs"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Thousands of perception-in-the-loop runs on dask.distributed: one Parquet/CSV row per run, resumable."""
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    from sourceseek.experiments.sweep_run import run_sweep
    from sourceseek.experiments.sweep_spec import load_spec, plan_runs, spec_from_flags

    console = Console()
    try:
        if spec is not None:
            given = [n for n, v in (("--scenario", scenario), ("--starts", starts), ("--detector", detector),
                                    ("--background", background), ("--occlusion", occlusion),
                                    ("--camera-rate", camera_rate), ("--t-final", t_final)) if v is not None]
            if given:
                from sourceseek.experiments.sweep_spec import SweepSpecError

                raise SweepSpecError(given[0], "a flag for an axis was given together with a spec file",
                                     "put it in the spec's [options] / [axes.*] tables, or drop the spec file")
            sw = load_spec(spec)
        else:
            sw = spec_from_flags(scenario=scenario, starts=starts, detector=detector, background=background,
                                 occlusion=occlusion, seed=seed, t_final=t_final, camera_rate_hz=_rate(camera_rate),
                                 fast=fast)
        if dry_run:
            runs = plan_runs(sw)
            console.print(f"{sw.name}: {len(runs)} runs; axes: "
                          + (", ".join(f"{a.name} ({a.size})" for a in sw.axes) or "none"))
            return
    except (ValueError, OSError, RuntimeError) as exc:
        _fail(exc)

    prog = Progress(TextColumn("[bold]sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
                    TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=console)
    task = None

    def on_start(info):
        nonlocal task
        console.print(f"{sw.name}: {info['planned']} runs planned, {info['reused']} already done, "
                      f"{info['todo']} to compute on {info['workers']} workers ({info['scheduler']})")
        if info.get("dashboard"):
            console.print(f"dask dashboard: {info['dashboard']}")
        elif info["todo"]:
            console.print("dask dashboard: none (pip install bokeh to get one)")
        prog.start()
        task = prog.add_task("", total=info["todo"])

    def on_row(row, done, total):
        prog.update(task, completed=done, description=f"{row['run_id']}: "
                    + ("error" if row.get("status") != "ok" else "collided" if row.get("collided")
                       else "reached" if row.get("reached") else "not reached"))

    try:
        res = run_sweep(sw, out, scheduler=scheduler, workers=workers, on_start=on_start, on_row=on_row,
                        retry_errors=retry_errors, max_runs=max_runs, force=force)
    finally:  # Ctrl-C / SIGTERM: run_sweep cancels the queued runs and closes the workers (RunInterrupted)
        prog.stop()
    rate = f", {res.runs_per_hour:.0f} runs/hour" if res.runs_per_hour else ""
    console.print(f"{res.computed} computed, {res.reused} reused, {res.errors} errors{rate}; wrote "
                  f"{res.paths['parquet']}, {res.paths['csv']}, {res.paths['sweep']}")


@app.command("sweep-report")
def sweep_report_cmd(
    folder: Path = typer.Argument(..., help="a sweep's --out folder (with runs.parquet)"),
    out: Optional[Path] = typer.Option(None, "--out", help="report folder (default: FOLDER/report)"),
) -> None:
    """Reach and collision rates per group with Clopper-Pearson 95 % intervals; Markdown + self-contained HTML."""
    from rich.console import Console

    from sourceseek.experiments.sweep_report import sweep_report

    try:
        md, page = sweep_report(folder, out=out)
    except (ValueError, OSError, RuntimeError) as exc:
        _fail(exc)
    Console().print(f"report: {page}  (and {md})")


@app.command("sweep-compare")
def sweep_compare_cmd(
    a: Path = typer.Argument(..., help="sweep A's --out folder (with runs.parquet)"),
    b: Path = typer.Argument(..., help="sweep B's --out folder: the same runs (seed and axes) with a setting changed"),
    out: Optional[Path] = typer.Option(None, "--out", help="report folder (default: A/compare-<B's folder name>)"),
    labels: Optional[str] = typer.Option(None, "--labels", help="the two sweeps' names in the tables, e.g. new,old "
                                         "(default: their folder names)"),
) -> None:
    """Two sweeps of the same runs compared run for run: reach and collisions (exact McNemar), time (Wilcoxon)."""
    from rich.console import Console

    from sourceseek.experiments.sweep_compare import sweep_compare

    names = None
    if labels is not None:
        names = tuple(x.strip() for x in labels.split(","))
        if len(names) != 2:
            _fail(ValueError(f"--labels: expected two names separated by a comma, got {labels!r}. "
                             f"Fix: pass e.g. --labels new,old"))
    try:
        md, page = sweep_compare(a, b, out=out, labels=names)
    except (ValueError, OSError, RuntimeError) as exc:
        _fail(exc)
    Console().print(f"report: {page}  (and {md})")
# <<< end sweeps >>>


def main() -> None:  # console-script entry point
    app()


if __name__ == "__main__":
    sys.exit(main())
