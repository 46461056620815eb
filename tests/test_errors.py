"""The one error base and the CLI's one error path (issue 13, items 5, 6 and 12)."""

from __future__ import annotations

import pickle

import pytest
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.errors import ConfigError, ModelFileError, OutputFolderError, SourceseekError
from sourceseek.world.scenario import ScenarioError


def test_scenario_error_is_the_config_error_and_pickles():
    e = ScenarioError("sim.dt", "must be > 0", "use 1e-3")
    assert isinstance(e, ConfigError) and isinstance(e, SourceseekError) and isinstance(e, ValueError)
    assert str(e) == "sim.dt: must be > 0. Fix: use 1e-3" and e.field_name == "sim.dt"
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is ConfigError and str(back) == str(e)
    for cls in (ModelFileError, OutputFolderError):
        err = cls("/x/y", "is not a folder", "pass a folder")
        again = pickle.loads(pickle.dumps(err))
        assert str(again) == str(err) and "/x/y: is not a folder" in str(err)


def test_library_errors_name_fields_and_the_cli_maps_them_to_flags(tmp_path):
    from sourceseek.closedloop.camera import LoopOptions

    with pytest.raises(ConfigError) as ei:
        LoopOptions(gate_px=-1.0)
    assert ei.value.field == "loop.gate_px" and "--" not in str(ei.value)
    r = CliRunner().invoke(app, ["run", "--detector", "resnet", "--out", str(tmp_path / "o"), "--no-progress"])
    assert r.exit_code == 2 and "loop.detector (--detector): unknown detector 'resnet'" in r.output, r.output
    assert "Traceback" not in r.output


@pytest.mark.parametrize("folder", ["a[/old]", "b[red]c", "[bold]"])
def test_error_text_is_printed_verbatim_never_as_markup(tmp_path, folder):
    d = tmp_path / folder
    d.mkdir(parents=True)
    toml = d / "s.toml"
    toml.write_text('[map]\nwidth = "wide"\n')
    r = CliRunner().invoke(app, ["simulate", "--scenario", str(d / "missing.toml"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and str(d / "missing.toml") in r.output and "Traceback" not in r.output, r.output
    r = CliRunner().invoke(app, ["simulate", "--scenario", str(toml), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "map.width" in r.output, r.output


def test_debug_shows_the_traceback(tmp_path):
    args = ["simulate", "--scenario", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]
    quiet = CliRunner().invoke(app, args)
    loud = CliRunner().invoke(app, ["--debug", *args])
    assert quiet.exit_code == loud.exit_code == 2
    assert "Traceback" not in quiet.output and "Traceback" in loud.output


def test_a_folder_passed_as_scenario_is_called_a_folder(tmp_path):
    r = CliRunner().invoke(app, ["simulate", "--scenario", str(tmp_path), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "is a folder, not a scenario file" in r.output, r.output
