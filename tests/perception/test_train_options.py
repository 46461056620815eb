"""Training options (issue 8): one frozen, keyword-only dataclass per trainer, the one home of every default
and check; the keyword form of train_eca / train_detector goes through it, and `sourceseek train` builds it
and takes its defaults and help from it (as test_config does for the other commands and their config
dataclasses)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from sourceseek.cli import _TRAIN_OPTIONS, app
from sourceseek.errors import ConfigError
from sourceseek.perception.train_options import (RECIPES, DetectorTrainOptions, EcaTrainOptions, build_options,
                                                 option_help)

BAD = [
    # (options class, field, bad value, a fragment of the problem)
    (EcaTrainOptions, "epochs", 0, ">= 1"), (EcaTrainOptions, "epochs", 2.5, "integer"),
    (EcaTrainOptions, "epochs", "30", "integer"), (EcaTrainOptions, "n_frames", -1, ">= 1"),
    (EcaTrainOptions, "val_fraction", 0.0, "(0, 1)"), (EcaTrainOptions, "val_fraction", 1.0, "(0, 1)"),
    (EcaTrainOptions, "degraded_fraction", 1.5, "[0, 1]"), (EcaTrainOptions, "occlusion_fraction", -0.1, "[0, 1]"),
    (EcaTrainOptions, "max_level", 0.0, "(0, 2]"), (EcaTrainOptions, "max_level", 2.5, "(0, 2]"),
    (EcaTrainOptions, "lr", 0.0, "> 0"), (EcaTrainOptions, "lr", math.nan, "finite"),
    (EcaTrainOptions, "batch_size", 0, ">= 1"), (EcaTrainOptions, "threads", 0, "positive"),
    (EcaTrainOptions, "threads", 10_000, "oversubscribes"), (EcaTrainOptions, "class_weight", "even", "sqrt"),
    (EcaTrainOptions, "class_weight", -1.0, "sqrt"), (EcaTrainOptions, "threshold", 1.5, "auto"),
    (EcaTrainOptions, "threshold", "0.5", "auto"), (EcaTrainOptions, "seed", -1, ">= 0"),
    (EcaTrainOptions, "max_steps", 0, ">= 1"), (EcaTrainOptions, "time_hours", 0.0, "> 0"),
    (EcaTrainOptions, "backgrounds", "grassland", "list"), (EcaTrainOptions, "backgrounds", [], "empty"),
    (EcaTrainOptions, "rule", {"px_per_ms": 0.05}, "OracleRule"), (EcaTrainOptions, "arch", (120, 200), "EcaArch"),
    (EcaTrainOptions, "resume", 1, "true or false"), (EcaTrainOptions, "ship", "yes", "true or false"),
    (DetectorTrainOptions, "epochs", 0, ">= 1"), (DetectorTrainOptions, "imgsz", 100, "multiple of 32"),
    (DetectorTrainOptions, "batch", -8, ">= 1"), (DetectorTrainOptions, "time_hours", -1.0, "> 0"),
    (DetectorTrainOptions, "fraction", 0.0, "(0, 1]"), (DetectorTrainOptions, "fraction", 1.1, "(0, 1]"),
    (DetectorTrainOptions, "patience", -1, ">= 0"), (DetectorTrainOptions, "threads", True, "integer"),
    (DetectorTrainOptions, "seed", 0.5, "integer"), (DetectorTrainOptions, "hyper", {1: 2}, "mapping"),
    (DetectorTrainOptions, "init_weights", 3, "path"), (DetectorTrainOptions, "calibrate", None, "true or false"),
]


@pytest.mark.parametrize("cls, name, bad, problem", BAD, ids=[f"{c.__name__}.{n}={b!r}" for c, n, b, _ in BAD])
def test_options_refuse_bad_values_naming_the_field(cls, name, bad, problem):
    with pytest.raises(ConfigError) as err:
        cls(**{name: bad})
    assert err.value.field == name and problem in err.value.problem and err.value.fix, str(err.value)


def test_every_field_has_help_and_a_checked_default():
    for cls in (EcaTrainOptions, DetectorTrainOptions):
        opts = cls()  # the defaults pass their own checks
        assert dataclasses.is_dataclass(opts) and cls.__dataclass_params__.frozen
        with pytest.raises(TypeError):
            cls(1)  # keyword-only
        with pytest.raises(dataclasses.FrozenInstanceError):
            opts.seed = 1
        for f in dataclasses.fields(cls):
            assert f.metadata["help"] and f.metadata["check"], f"{cls.__name__}.{f.name}"
    # values are normalised once: a whole float is an int, a list of backgrounds a tuple, a number a float
    o = EcaTrainOptions(epochs=3.0, backgrounds=["grassland"], class_weight=2, threshold=1)
    assert (o.epochs, o.backgrounds, o.class_weight, o.threshold) == (3, ("grassland",), 2.0, 1.0)
    assert type(o.epochs) is int and type(o.class_weight) is float


def test_keywords_go_through_the_options():
    assert build_options("eca") == EcaTrainOptions()
    assert build_options("yolo") == build_options("rtdetr") == DetectorTrainOptions()
    base = EcaTrainOptions(n_frames=100, seed=3)
    # keywords on top of the options; a keyword of None keeps the options' value
    assert build_options("eca", base, epochs=2, seed=None) == EcaTrainOptions(n_frames=100, seed=3, epochs=2)
    with pytest.raises(ConfigError) as err:
        build_options("eca", base, n_frame=10)  # a typo is named, with the right names in the fix
    assert err.value.field == "n_frame" and "n_frames" in err.value.fix
    with pytest.raises(ConfigError) as err:
        build_options("eca", base, epochs=0)  # a keyword is checked like a field
    assert err.value.field == "epochs"
    with pytest.raises(ConfigError) as err:
        build_options("yolo", base)
    assert err.value.field == "options" and "DetectorTrainOptions" in err.value.fix
    with pytest.raises(ConfigError) as err:
        build_options("yolov10")
    assert err.value.field == "kind"


def test_the_trainers_check_their_options_before_any_work(tmp_path):
    from sourceseek.perception.eca_training import train_eca
    from sourceseek.perception.training import train, train_detector

    with pytest.raises(ConfigError) as err:
        train_eca(out=tmp_path / "eca", epochs=0)
    assert err.value.field == "epochs" and not (tmp_path / "eca").exists()
    with pytest.raises(ConfigError) as err:
        train("eca", out=tmp_path / "eca", options=EcaTrainOptions(), batch=8)  # batch is a detector option
    assert err.value.field == "batch" and "batch_size" in err.value.fix
    with pytest.raises(ConfigError) as err:
        train_detector("yolo", data=None, out=tmp_path / "det")
    assert err.value.field == "data" and "sourceseek dataset" in err.value.fix
    with pytest.raises(ConfigError) as err:
        train("rtdetr", data=tmp_path, out=tmp_path / "det", options=DetectorTrainOptions(), fraction=2.0)
    assert err.value.field == "fraction" and not (tmp_path / "det").exists()


def _train_params() -> dict:
    cmd = typer.main.get_command(app).commands["train"]
    return {p.name: p for p in cmd.params}


def test_cli_train_defaults_and_help_come_from_the_options():
    params = _train_params()
    det, eca = DetectorTrainOptions(), EcaTrainOptions()
    for opt, (det_field, eca_field) in _TRAIN_OPTIONS.items():
        # no default of its own: an option left out is the dataclass's default
        assert params[opt].default is None, f"--{opt}"
        helps = params[opt].help
        for cls, name in ((DetectorTrainOptions, det_field), (EcaTrainOptions, eca_field)):
            if name is None:
                continue
            assert option_help(cls, name) in helps, f"--{opt}"
            default = getattr(cls(), name)
            if default is not None:
                assert f"default {default:g}" in helps if isinstance(default, float) else f"default {default}" in helps
    for kind, r in RECIPES.items():
        assert f"{kind} {r.epochs}" in params["epochs"].help and f"{kind} {r.batch}" in params["batch"].help
    assert f"default {eca.epochs}" in params["epochs"].help and f"default {eca.batch_size}" in params["batch"].help
    # the flags set the value that differs from the default
    assert params["no_resume"].default is False and det.resume is True and eca.resume is True
    assert params["ship"].default is False and det.ship is False and eca.ship is False
    # every field an option sets exists
    for det_field, eca_field in _TRAIN_OPTIONS.values():
        assert det_field is None or det_field in {f.name for f in dataclasses.fields(DetectorTrainOptions)}
        assert eca_field is None or eca_field in {f.name for f in dataclasses.fields(EcaTrainOptions)}


def test_cli_train_builds_the_options(tmp_path, monkeypatch):
    import sourceseek.perception.training as training

    seen = []
    monkeypatch.setattr(training, "train", lambda kind, *, data, out, options: seen.append((kind, data, options)))
    r = CliRunner().invoke(app, ["train", "eca", "--out", str(tmp_path / "e"), "--epochs", "3", "--batch", "8",
                                 "--frames", "100", "--models-dir", str(tmp_path), "--seed", "2", "--no-resume"])
    assert r.exit_code == 0, r.output
    assert seen.pop() == ("eca", None, EcaTrainOptions(epochs=3, batch_size=8, n_frames=100, models_dir=tmp_path,
                                                       seed=2, resume=False))
    r = CliRunner().invoke(app, ["train", "yolo", "--data", str(tmp_path), "--out", str(tmp_path / "y"), "--batch",
                                 "8", "--imgsz", "128", "--time-hours", "0.5", "--init", "w.pt", "--ship"])
    assert r.exit_code == 0, r.output
    assert seen.pop() == ("yolo", tmp_path, DetectorTrainOptions(batch=8, imgsz=128, time_hours=0.5,
                                                                 init_weights=Path("w.pt"), ship=True))
    r = CliRunner().invoke(app, ["train", "rtdetr", "--data", str(tmp_path), "--out", str(tmp_path / "r")])
    assert r.exit_code == 0 and seen.pop() == ("rtdetr", tmp_path, DetectorTrainOptions()), r.output


@pytest.mark.parametrize("args, label, problem", [
    (["eca", "--epochs", "0"], "epochs (--epochs)", "must be >= 1"),
    (["eca", "--init", "w.pt"], "init_weights (--init)", "not an option of `sourceseek train eca`"),
    (["yolo", "--data", ".", "--frames", "10"], "n_frames (--frames)", "not an option of `sourceseek train yolo`"),
    (["yolo", "--data", ".", "--imgsz", "100"], "imgsz (--imgsz)", "multiple of 32"),
    (["rtdetr", "--data", ".", "--threads", "10000"], "threads (--threads)", "oversubscribes"),
    (["yolo"], "data (--data)", "a dataset is required"),
])
def test_cli_train_errors_name_the_flag_and_claim_no_folder(tmp_path, args, label, problem):
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["train", *args, "--out", str(out)])
    assert r.exit_code == 2 and label in r.output and problem in r.output and "Fix:" in r.output, r.output
    assert not out.exists()
