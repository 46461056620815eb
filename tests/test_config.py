"""sourceseek.config is the one home of the shared defaults and checks: every user of a default agrees
with it (the CLI's options included), and every place that takes a camera rate or a position source
accepts and refuses the same values."""

from __future__ import annotations

import math

import pytest
import typer.main

from sourceseek import config
from sourceseek.cli import app
from sourceseek.closedloop.camera import DETECTORS, LoopOptions
from sourceseek.control import CallbackMeasurement, LoopConfig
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
