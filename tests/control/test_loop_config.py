"""The loop configuration: presets, overrides, one home for defaults and checks, the seam's behaviour."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.control import LOOP_PRESETS, CallbackMeasurement, FrameEstimate, LoopConfig, SampledMeasurement
from sourceseek.errors import ConfigError
from sourceseek.world.scenario import Scenario, ScenarioError, paper_scenario

import tomllib


def test_presets_are_eq12_and_todays_loop():
    paper, robust = LOOP_PRESETS["paper"], LOOP_PRESETS["robust"]
    assert (paper.between_frames, paper.gate_px, paper.latency_ms) == ("zoh", None, 0.0)
    # the robust preset is the dataclass's defaults: written once
    assert dataclasses.replace(LoopConfig(), preset="robust") == robust
    assert (robust.between_frames, robust.gate_px) == ("dead_reckoning", 4.0)
    assert paper.overrides() == {} and robust.overrides() == {}


def test_an_explicit_setting_overrides_its_preset():
    c = LoopConfig.from_preset("paper", gate_px=3.0, latency_ms="measured", between_frames=None)
    assert c.preset == "paper" and c.gate_px == 3.0 and c.between_frames == "zoh"  # None keeps the preset's
    assert c.overrides() == {"gate_px": 3.0, "latency_ms": "measured"}
    r = LoopConfig.from_preset("robust", gate_px="off")
    assert r.gate_px is None and r.overrides() == {"gate_px": None}
    assert r.describe()["overrides"] == {"gate_px": "off"}
    opts = LoopOptions(loop="paper", between_frames="dead_reckoning")
    assert opts.loop_config.between_frames == "dead_reckoning" and opts.loop_config.gate_px is None


@pytest.mark.parametrize("kw, field, fix", [
    (dict(latency_ms=-1.0), "loop.latency_ms", "delay in ms"),
    (dict(latency_ms="soon"), "loop.latency_ms", "measured"),
    (dict(gate_px=0.0), "loop.gate_px", "off"),
    (dict(gate_px=-2.0), "loop.gate_px", "off"),
    (dict(gate_px="wide"), "loop.gate_px", "off"),
    (dict(odometry_scale=0.0), "loop.odometry_scale", "perfect odometry"),
    (dict(between_frames="hold"), "loop.between_frames", "dead_reckoning"),
    (dict(gate_reset_frames=0), "loop.gate_reset_frames", "5"),
    (dict(second_opinion="always"), "loop.second_opinion", "gate_or_miss"),
    (dict(second_opinion=True), "loop.second_opinion", "gate"),
    (dict(gate_reset="never"), "loop.gate_reset", "motion"),
    (dict(gate_reset_tol_px=0.0), "loop.gate_reset_tol_px", "px"),
    (dict(gate_reset_tol_px="2"), "loop.gate_reset_tol_px", "px"),
    (dict(gate_reset_scale_bound=0.8), "loop.gate_reset_scale_bound", "1/1.5"),
    (dict(gate_reset_heading_bound_deg=90.0), "loop.gate_reset_heading_bound_deg", "< 90"),
    (dict(gate_reset_heading_bound_deg=-5.0), "loop.gate_reset_heading_bound_deg", "< 90"),
    (dict(gate_reset="motion", between_frames="zoh"), "loop.gate_reset", "dead_reckoning"),
])
def test_bad_settings_name_the_field_and_the_fix(kw, field, fix):
    with pytest.raises(ConfigError) as err:
        LoopConfig.from_preset("robust", **kw)
    assert err.value.field == field and fix in err.value.fix
    assert str(err.value).startswith(field) and "Fix:" in str(err.value)


def test_unknown_preset_and_non_numeric_rate():
    with pytest.raises(ConfigError, match="loop.preset.*paper, robust"):
        LoopConfig.from_preset("ideal")
    with pytest.raises(ScenarioError, match="loop.preset"):
        LoopOptions(loop="ideal")
    with pytest.raises(ScenarioError, match="loop.camera_rate_hz.*Fix"):
        LoopOptions(camera_rate_hz="fast")


def _options(cmd: str) -> dict:
    click_cmd = typer.main.get_command(app).commands[cmd]
    return {o: p for p in click_cmd.params for o in p.opts}


@pytest.mark.parametrize("cmd", ["run", "reproduce"])
def test_cli_options_derive_from_the_dataclass(cmd):
    opts = _options(cmd)
    for name in LoopConfig.option_names():
        flag = "--" + name.replace("_", "-")
        assert flag in opts, flag
        assert opts[flag].default is None  # the preset decides unless the option is given
        assert LoopConfig.help(name) in opts[flag].help
    if cmd == "run":
        assert LoopConfig.help("preset") in opts["--loop"].help


def test_scenario_loop_table_and_camera_compatibility(tmp_path):
    sc = Scenario.from_dict({"loop": {"preset": "paper", "gate_px": 2.5, "latency_ms": "measured"}})
    assert sc.loop.preset == "paper" and sc.loop.gate_px == 2.5 and sc.loop.between_frames == "zoh"
    assert Scenario.from_dict(tomllib.loads(sc.to_toml())).loop == sc.loop  # round trip, gate "off" included
    off = Scenario.from_dict({"loop": {"gate_px": "off"}})
    assert off.loop.gate_px is None and Scenario.from_dict(tomllib.loads(off.to_toml())).loop == off.loop
    old = Scenario.from_dict({"camera": {"between_frames": "zoh"}})  # [camera] between_frames still works
    assert old.loop.between_frames == "zoh" and old.loop.preset == "robust"
    with pytest.raises(ScenarioError, match="camera.between_frames"):
        Scenario.from_dict({"camera": {"between_frames": "zoh"}, "loop": {"between_frames": "dead_reckoning"}})
    with pytest.raises(ScenarioError, match="loop.gate_px"):
        Scenario.from_dict({"loop": {"gate_px": -1}})
    with pytest.raises(ScenarioError, match="loop.gate_px.*expected a number"):
        Scenario.from_dict({"loop": {"gate_px": "4"}})  # strict TOML types: a quoted number is not a number
    with pytest.raises(ScenarioError, match="loop.gating"):
        Scenario.from_dict({"loop": {"gating": 1}})
    opts = LoopOptions.from_scenario(sc, gate_px="off")
    assert opts.loop_config.gate_px is None and opts.loop_config.latency_ms == "measured"


def test_run_records_the_effective_loop_configuration(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('[loop]\npreset = "robust"\nlatency_ms = 5\n')
    out = tmp_path / "r"
    r = CliRunner().invoke(app, ["run", "--scenario", str(toml), "--loop", "paper", "--gate-px", "3",
                                 "--detector", "noisy", "--t-final", "2", "--no-progress", "--no-animation",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    # --loop paper starts from the paper preset (the file's [loop] keys give way), --gate-px overrides it
    assert s["loop"]["preset"] == "paper" and s["loop"]["between_frames"] == "zoh"
    assert s["loop"]["gate_px"] == 3.0 and s["loop"]["overrides"] == {"gate_px": 3.0}
    assert s["measurement"]["loop"] == s["loop"]
    for key in ("perception_rmse_px", "perception_rmse_accepted_px", "frames_gated", "frames_accepted"):
        assert key in s
    assert s["frames_accepted"] + s["frames_gated"] + s["frames_without_estimate"] == s["frames"]


@pytest.mark.parametrize("args, field", [
    (["--latency-ms", "-5"], "loop.latency_ms (--latency-ms)"),
    (["--second-opinion", "always"], "loop.second_opinion (--second-opinion)"),
    (["--gate-reset-tol-px", "0"], "loop.gate_reset_tol_px (--gate-reset-tol-px)"),
    (["--gate-px", "0"], "loop.gate_px (--gate-px)"),
    (["--loop", "ideal"], "loop.preset (--loop)"),
    (["--camera-rate", "fast"], "loop.camera_rate_hz (--camera-rate)"),
])
def test_run_bad_input_names_the_field(tmp_path, args, field):
    r = CliRunner().invoke(app, ["run", "--detector", "noisy", "--out", str(tmp_path / "x"), *args])
    assert r.exit_code != 0
    text = " ".join(r.output.split())
    assert field in text and "Fix:" in text, text


def test_measured_latency_comes_from_the_perception():
    p = np.array([30.0, 20.0])
    m = CallbackMeasurement(lambda tp, t, k: FrameEstimate(tp, compute_ms=7.0), rate_hz=50.0,
                            loop=LoopConfig.from_preset("paper", latency_ms="measured"))
    assert m.latency_s is None
    est, lat = m.frame(p, 0.0, 0)
    assert np.allclose(est, p) and lat == pytest.approx(0.007)
    fixed = SampledMeasurement(rate_hz=50.0, loop=LoopConfig.from_preset("paper", latency_ms=14.33))
    assert fixed.frame(p, 0.0, 0)[1] == pytest.approx(0.01433)


def test_gate_is_a_switch_and_logs_what_the_perception_said():
    from sourceseek.closedloop.simulate import simulate

    def outliers(tp, t, k):
        return tp + (np.array([20.0, 0.0]) if k % 10 == 5 else 0.0)

    sc = paper_scenario()
    logs = {}
    for name, loop in (("paper", LoopConfig.from_preset("paper")), ("robust", LoopConfig.from_preset("robust")),
                       ("paper+gate", LoopConfig.from_preset("paper", gate_px=4))):
        logs[name] = simulate(sc, measurement=CallbackMeasurement(outliers, rate_hz=50.0, loop=loop),
                              t_final=2.0).frames
    assert logs["paper"].n_gated == 0
    # dead reckoning predicts the robot well: exactly the outliers (frames 5, 15, ..., 95) are rejected
    gated = np.flatnonzero(logs["robust"].arrays()["gated"])
    assert gated.tolist() == list(range(5, 100, 10))
    # a held estimate lags the dither's motion by up to a frame period, so the same gate also rejects
    # exact frames: the artefact behind the old "ZOH needs >= 200 Hz" finding
    a = logs["paper+gate"].arrays()
    exact_but_gated = a["gated"] & (np.arange(a["t"].size) % 10 != 5)
    assert exact_but_gated.sum() > 20
    # the log keeps what the perception said for every frame, gated or not
    assert np.nanmax(logs["robust"].error_px()) == pytest.approx(20.0, abs=1e-9)
    assert np.nanmax(logs["robust"].error_px(accepted_only=True)) < 1e-9


def test_paper_loop_every_step_with_the_noisy_oracle_records_all_frames():
    opts = LoopOptions(detector="noisy", loop="paper", camera_rate_hz=0.0, seed=1)
    r = run_closed_loop(paper_scenario(), options=opts, t_final=1.0)
    s = r.summary()
    assert s["frames"] == r.sim.solution.n_steps + 1  # a frame at every integration step (and at t0)
    assert s["gated_frames"] == 0 and s["loop"]["preset"] == "paper"
