"""sourceseek.config is the one home of the shared defaults and checks: every user of a default agrees
with it (the CLI's options included), and every place that takes a camera rate or a position source
accepts and refuses the same values."""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

import sourceseek

from sourceseek import config
from sourceseek.cli import app
from sourceseek.closedloop.camera import DETECTORS, LoopOptions
from sourceseek.config import ControllerConfig
from sourceseek.control import CallbackMeasurement, HybridESParams, LoopConfig
from sourceseek.experiments.reproduce import ReproduceConfig
from sourceseek.perception.evaluate import EvalConfig
from sourceseek.world.scenario import CameraSpec, Scenario, ScenarioError


def _cli_defaults(command: str) -> dict:
    cmd = typer.main.get_command(app).commands[command]
    return {p.name: p.default for p in cmd.params}


def test_library_defaults_come_from_config():
    assert CameraSpec().rate_hz == LoopOptions().camera_rate_hz == ReproduceConfig().camera_rate_hz \
        == CallbackMeasurement(lambda p, t, k: p).rate_hz == config.CAMERA_RATE_HZ
    # between frames is a loop setting now: the robust preset's (LoopConfig's default); [camera] keeps an
    # optional legacy key (None = the loop's) and LoopOptions an override (None = the preset's)
    assert LoopConfig().between_frames == LoopOptions().loop_config.between_frames == config.BETWEEN_FRAMES
    assert CameraSpec().between_frames is None and LoopOptions().between_frames is None
    assert CameraSpec().detector == LoopOptions().detector == config.DETECTOR
    assert EvalConfig().seed == config.EVAL_SEED
    assert EvalConfig().backgrounds == ReproduceConfig().backgrounds == config.PAPER_BACKGROUNDS
    assert DETECTORS == config.POSITION_SOURCES
    assert set(config.POSITION_SOURCE_LABELS) == set(config.POSITION_SOURCES)


# CLI option -> the library field it sets; where the CLI has a default of its own it must be the field's
CLI_TO_LIBRARY = {
    "reproduce": (ReproduceConfig, {"camera_rate": "camera_rate_hz", "t_final": "t_final", "eval_frames": "eval_frames",
                                    "workers": "workers", "seed": "seed", "animations": "animations",
                                    "degrade": "degrade", "random_starts": "random_starts",
                                    "saddle": "saddle_comparison"}),
    "evaluate": (EvalConfig, {"frames": "n_frames", "threads": "threads", "batch": "batch_size",
                              "seed": "seed", "degrade": "degrade", "models_dir": "models_dir"}),
    "run": (LoopOptions, {"threads": "threads", "models_dir": "models_dir"}),
}


def test_cli_defaults_agree_with_the_library():
    import dataclasses

    for command, (cls, mapping) in CLI_TO_LIBRARY.items():
        cli = _cli_defaults(command)
        lib = {f.name: f.default for f in dataclasses.fields(cls)}
        for opt, fld in mapping.items():
            got = float(cli[opt]) if opt == "camera_rate" and command == "reproduce" else cli[opt]  # read as text
            assert got == lib[fld], \
                f"sourceseek {command} --{opt.replace('_', '-')}: {cli[opt]!r} != {cls.__name__}.{fld} {lib[fld]!r}"
    # `run` takes the camera settings from the scenario (None = keep), whose defaults are config's
    assert all(_cli_defaults("run")[o] is None for o in ("detector", "camera_rate", "between_frames"))
    run = typer.main.get_command(app).commands["run"]
    helps = {p.name: p.help for p in run.params}
    for name in config.POSITION_SOURCES:
        assert name in helps["detector"]
    assert f"{config.CAMERA_RATE_HZ:g}" in helps["camera_rate"]


def test_toml_accepts_every_position_source_the_cli_accepts():
    for det in config.POSITION_SOURCES:
        sc = Scenario.from_dict({"camera": {"detector": det}})
        assert LoopOptions.from_scenario(sc).detector == det == LoopOptions(detector=det).detector


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, "fast", True])
def test_every_rate_check_refuses_the_same_values(bad):
    for build, field in [(lambda: CameraSpec(rate_hz=bad), "camera.rate_hz"),
                         (lambda: LoopOptions(camera_rate_hz=bad), "loop.camera_rate_hz"),
                         (lambda: ReproduceConfig(camera_rate_hz=bad), "camera_rate_hz"),
                         (lambda: CallbackMeasurement(lambda p, t, k: p, rate_hz=bad), "rate_hz")]:
        with pytest.raises(ScenarioError) as err:
            build()
        assert err.value.field_name == field and "Hz" in err.value.fix


def test_rate_zero_means_every_step_everywhere():
    assert CameraSpec(rate_hz=0).rate_hz == LoopOptions(camera_rate_hz=0).camera_rate_hz == 0.0
    assert CallbackMeasurement(lambda p, t, k: p, rate_hz=0).rate_hz is None  # None: a frame every step


# --------------------------------------------------------------------------- the controller's gains, once

GAIN_FIELDS = {f.name for f in dataclasses.fields(ControllerConfig)} - {"priority"}  # "priority" is also the solver's


def _declared_defaults(tree: ast.AST) -> list[tuple[str, int]]:
    """Class-level field declarations with a value and function-parameter defaults named like a gain."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            for st in node.body:
                if isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name) and st.value is not None \
                        and st.target.id in GAIN_FIELDS:
                    out.append((st.target.id, st.lineno))
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            pos = a.posonlyargs + a.args
            for arg, d in list(zip(pos[len(pos) - len(a.defaults):], a.defaults)) + \
                    [(k, d) for k, d in zip(a.kwonlyargs, a.kw_defaults) if d is not None]:
                if arg.arg in GAIN_FIELDS and isinstance(d, ast.Constant) and d.value is not None:
                    out.append((arg.arg, node.lineno))
    return out


def test_each_controller_default_is_declared_once():
    root = Path(sourceseek.__file__).parent
    found = {}
    for path in root.rglob("*.py"):
        for name, line in _declared_defaults(ast.parse(path.read_text(encoding="utf-8"))):
            found.setdefault(name, []).append(f"{path.relative_to(root)}:{line}")
    assert set(found) == GAIN_FIELDS  # the scan sees the one home
    twice = {k: v for k, v in found.items() if len(v) != 1 or not v[0].startswith("config.py:")}
    assert not twice, f"controller defaults declared outside sourceseek/config.py: {twice}"


def test_the_cli_takes_the_controller_keys_and_defaults_from_the_dataclass():
    for command in ("simulate", "run"):
        helps = {p.name: p.help for p in typer.main.get_command(app).commands[command].params}
        defaults = _cli_defaults(command)
        assert defaults["controller"] is None  # None = the scenario's [controller] table
        for f in dataclasses.fields(ControllerConfig):
            assert f"{f.name} ({f.default!s}): {f.metadata['help']}" in helps["controller"], (command, f.name)
    assert ControllerConfig().with_items("k=0.1, priority=jump") == ControllerConfig(k=0.1, priority="jump")


@pytest.mark.parametrize("key,bad", [("k", -1.0), ("omega", 2e6), ("chi", 1.05), ("flow_below", -0.5),
                                     ("v_max", 1e-4), ("priority", "both"), ("covering_margin_px", -1.0)])
def test_a_bad_gain_is_the_same_error_from_toml_python_and_the_command_line(key, bad, tmp_path):
    errors = []
    for build in (lambda: Scenario.from_dict({"controller": {key: bad}}),
                  lambda: ControllerConfig(**{key: bad}),
                  lambda: HybridESParams(**{key: bad}),
                  lambda: ControllerConfig().with_items(f"{key}={bad}")):
        with pytest.raises(ScenarioError) as err:
            build()
        errors.append(err.value)
    assert len({e.field_name for e in errors}) == 1 and errors[0].field_name == f"controller.{key}"
    assert len({str(e) for e in errors}) == 1, [str(e) for e in errors]
    r = CliRunner().invoke(app, ["simulate", "--controller", f"{key}={bad}", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and f"controller.{key} (--controller): " in r.output, r.output
    assert not (tmp_path / "x").exists()  # refused before any work


def test_toml_types_stay_strict_for_the_gains():
    with pytest.raises(ScenarioError, match="without quotes") as err:
        Scenario.from_dict({"controller": {"omega": "80"}})
    assert err.value.field_name == "controller.omega"
    with pytest.raises(ScenarioError, match="unknown controller setting"):
        ControllerConfig().with_items("gain=3")
