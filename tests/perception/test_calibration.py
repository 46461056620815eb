"""Score thresholds calibrated on robot-free frames (issue 13, item 13): a frame without a robot
gives no estimate; the threshold is stored per model file and recomputed by the same function."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from sourceseek.perception import load_estimator
from sourceseek.perception.calibration import (UNCALIBRATED_THRESHOLD, calibrate_score_threshold, stored_threshold,
                                               write_thresholds)
from sourceseek.perception.detectors import default_model_path, load_detector


@pytest.mark.parametrize("kind", ["yolo", "rtdetr", "hybrid"])
def test_an_all_white_frame_gives_no_estimate(kind):
    est = load_estimator(kind)
    r = est.estimate(np.full(est.input_shape, 255, np.uint8))
    assert r.position_px is None, (r.position_px, r.confidence)  # before: (2.29, 59.06) at 0.32


def test_the_shipped_models_carry_their_calibrated_threshold(tmp_path):
    for kind in ("yolo", "rtdetr"):
        t = stored_threshold(default_model_path(kind))
        assert t is not None and UNCALIBRATED_THRESHOLD < t < 1.0
        assert load_detector(kind).conf_threshold == t
        assert load_detector(kind, conf_threshold=0.3).conf_threshold == 0.3  # an explicit value wins
    # a model file without a calibration (e.g. just retrained) falls back to the documented default
    copy = tmp_path / "yolo.onnx"
    shutil.copy(default_model_path("yolo"), copy)
    assert stored_threshold(copy) is None
    assert load_detector("yolo", model_path=copy).conf_threshold == UNCALIBRATED_THRESHOLD


@pytest.mark.slow
def test_calibration_reproduces_the_stored_threshold_and_measures_the_rates(tmp_path):
    cal = calibrate_score_threshold("yolo")
    assert cal.threshold == stored_threshold(default_model_path("yolo"))
    assert cal.fpr_heldout_by_family["blank"] == 0.0
    assert cal.fpr_heldout <= cal.fpr_uncalibrated + 1e-12 and cal.miss_rate <= 0.01
    copy = tmp_path / "yolo.onnx"
    shutil.copy(default_model_path("yolo"), copy)
    write_thresholds([calibrate_score_threshold("yolo", model_path=copy, max_miss_rate=0.0)], tmp_path)
    t = stored_threshold(copy)
    assert t is not None and load_detector("yolo", model_path=copy).conf_threshold == t


def test_scene_threshold_is_the_smallest_with_few_enough_wrong_estimates():
    from sourceseek.perception.calibration import scene_threshold

    # best boxes: right at 0.9, wrong (5 px off) at 0.8, right at 0.7 and 0.3, a miss
    score = np.array([0.9, 0.8, 0.7, 0.3, 0.0])
    err = np.array([0.1, 5.0, 0.2, 0.1, np.inf])
    assert scene_threshold(score, err, 0.0) == 0.9  # the wrong box at 0.8 must go: everything below goes too
    assert scene_threshold(score, err, 0.2) == UNCALIBRATED_THRESHOLD  # one wrong of five is allowed: keep all
    # every candidate wrong: nothing admissible but 1.0
    assert scene_threshold(np.array([0.9, 0.6]), np.array([3.0, 4.0]), 0.0) == 1.0
    # rounded down to 0.001, and the box at the rounded threshold is still kept
    assert scene_threshold(np.array([0.85678, 0.5]), np.array([0.1, 9.0]), 0.0) == 0.856


@pytest.mark.slow
def test_scene_calibration_writes_a_models_folder_the_estimators_load(tmp_path):
    from sourceseek.perception.calibration import calibrate_scene_threshold, write_scene_models
    from sourceseek.perception.thresholds import model_sha256, read_thresholds

    cals = [calibrate_scene_threshold(k, backgrounds=["grassland"], degrade="mild", n_per_condition=6, seed=3)
            for k in ("yolo", "rtdetr")]
    for c in cals:
        assert UNCALIBRATED_THRESHOLD <= c.threshold <= 1.0 and c.degrade != "clean"
        assert c.n_calibration + c.n_heldout == 6 * 4  # clean, occluded, mild, mild + occluded
        assert c.stored_threshold == stored_threshold(default_model_path(c.kind))
        assert 0.0 <= c.miss_rate <= 1.0 and 0.0 <= c.gross_rate_stored <= 1.0
    path = write_scene_models(cals, tmp_path / "scene")
    table = read_thresholds(path)
    for c in cals:
        model = tmp_path / "scene" / default_model_path(c.kind).name
        assert model_sha256(model) == model_sha256(default_model_path(c.kind))  # the same network
        assert table[model.name]["scene"] and table[model.name]["threshold"] == c.threshold
        assert load_detector(c.kind, model_path=model).conf_threshold == c.threshold
    est = load_estimator("cascade", models_dir=tmp_path / "scene")
    assert est.detectors["rtdetr"].conf_threshold == cals[1].threshold
    load_estimator("hybrid", models_dir=tmp_path / "scene")  # the ECA came along
    # rewriting is idempotent
    assert write_scene_models(cals, tmp_path / "scene") == path
    # the scene ECA: trained on the scene's frames with the scene thresholds, installed without touching the
    # shipped ECA the folder hard-linked
    from sourceseek.perception.calibration import SCENE_ECA_FOLDER, train_scene_eca
    from sourceseek.perception.eca import default_eca_path, load_eca

    shipped_sha = model_sha256(default_eca_path())
    m = train_scene_eca(tmp_path / "scene", backgrounds=["grassland"], n_frames=40, epochs=1, extra_ms=5.0,
                        px_per_ms=0.02)
    assert m["extra_ms_source"] == "given" and m["rule"]["extra_ms"] == 5.0  # pinned, not measured
    assert m["rule"]["px_per_ms"] == 0.02
    assert "5.00 ms, given" in (tmp_path / "scene" / "eca.md").read_text()
    assert model_sha256(default_eca_path()) == shipped_sha
    eca_file = tmp_path / "scene" / "eca.onnx"
    assert model_sha256(eca_file) != shipped_sha
    assert model_sha256(eca_file) == model_sha256(tmp_path / "scene" / SCENE_ECA_FOLDER / "eca.onnx")
    assert m["config"]["backgrounds"] == ["grassland"] and m["n_frames"] == 40
    assert all(f":thr={c.threshold:g}" in m["detectors"][c.kind] for c in cals)  # labelled with the scene thresholds
    est = load_estimator("hybrid", models_dir=tmp_path / "scene")
    assert est.eca.path == eca_file and load_eca(eca_file).threshold == m["threshold"]


def test_train_scene_eca_needs_a_scene_folder(tmp_path):
    from sourceseek.errors import ConfigError
    from sourceseek.perception.calibration import train_scene_eca

    with pytest.raises(ConfigError) as err:
        train_scene_eca(tmp_path, backgrounds=["grassland"])
    assert err.value.field == "out" and "sourceseek calibrate --background" in str(err.value)


def test_scene_calibration_rejects_bad_input():
    from sourceseek.errors import ConfigError
    from sourceseek.perception.calibration import calibrate_scene_threshold

    for kw, field in (({"backgrounds": []}, "backgrounds"), ({"backgrounds": "grassland"}, "backgrounds"),
                      ({"backgrounds": ["grassland"], "max_gross_rate": 1.5}, "max_gross_rate"),
                      ({"backgrounds": ["grassland"], "n_per_condition": 2}, "n_per_condition")):
        with pytest.raises(ConfigError) as err:
            calibrate_scene_threshold("yolo", **kw)
        assert err.value.field == field


def test_calibrate_cli_scene_mode_needs_out():
    from typer.testing import CliRunner

    from sourceseek.cli import app

    res = CliRunner().invoke(app, ["calibrate", "--background", "grassland"])
    assert res.exit_code == 2 and "--out" in res.output
    res = CliRunner().invoke(app, ["calibrate", "--background", "grassland", "--out", "x", "--eca-frames", "10"])
    assert res.exit_code == 2 and "--eca-frames" in res.output and "--no-eca" in res.output
    res = CliRunner().invoke(app, ["calibrate", "--background", "grassland", "--out", "x", "--eca-extra-ms", "-1"])
    assert res.exit_code == 2 and "--eca-extra-ms" in res.output and "Fix" in res.output
    res = CliRunner().invoke(app, ["calibrate", "--background", "grassland", "--out", "x", "--eca-px-per-ms", "nan"])
    assert res.exit_code == 2 and "--eca-px-per-ms" in res.output


def test_a_stale_threshold_entry_warns_and_names_the_fix(tmp_path):
    # a retrained yolo.onnx beside the score_thresholds.json of its predecessor (what `train --ship` or a copied
    # models folder leaves): it runs at the uncalibrated 0.25 (a false-positive rate several times the calibrated
    # one's), and says so instead of falling back silently; a calibrated or an uncalibrated file does not warn
    import json
    import warnings

    from sourceseek.perception.thresholds import THRESHOLDS_FILE, StaleThresholdWarning

    folder = tmp_path / "models"
    folder.mkdir()
    copy = folder / "yolo.onnx"
    shutil.copy(default_model_path("yolo"), copy)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert stored_threshold(copy) is None  # no thresholds file: uncalibrated, nothing to warn about
    table = json.loads((default_model_path("yolo").parent / THRESHOLDS_FILE).read_text())
    (folder / THRESHOLDS_FILE).write_text(json.dumps(table))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert stored_threshold(copy) == table["yolo.onnx"]["threshold"]  # the same file: calibrated
    table["yolo.onnx"]["sha256"] = "0" * 64  # ... another version of it
    (folder / THRESHOLDS_FILE).write_text(json.dumps(table))
    with pytest.warns(StaleThresholdWarning, match=f"calibrate --models-dir {folder}"):
        det = load_detector("yolo", model_path=copy)
    assert det.conf_threshold == UNCALIBRATED_THRESHOLD


@pytest.mark.parametrize("text, words", [
    ('{"yolo.onnx": {"threshold": 0.6', "is not valid JSON"),        # cut short
    ("<<<<<<< HEAD\n{}\n=======\n{}\n>>>>>>> b\n", "is not valid JSON"),  # a merge conflict's markers
    ("[]", "holds a JSON list"),
    ('{"yolo.onnx": 0.6}', "no score threshold"),
    ('{"yolo.onnx": {"threshold": "high"}}', "no score threshold"),
    ('{"yolo.onnx": {"threshold": 1.5}}', "no score threshold"),
])
def test_a_damaged_thresholds_file_is_refused_naming_it(tmp_path, text, words):
    # a score_thresholds.json that cannot be read as a table was taken as empty: every model in the folder ran at
    # the uncalibrated 0.25 without a word (and the next calibration wrote a file with the other entries dropped);
    # an entry without a usable threshold was a KeyError, TypeError or the detector's conf_threshold error
    from sourceseek.errors import ModelFileError
    from sourceseek.perception.thresholds import THRESHOLDS_FILE

    folder = tmp_path / "models"
    folder.mkdir()
    copy = folder / "yolo.onnx"
    shutil.copy(default_model_path("yolo"), copy)
    (folder / THRESHOLDS_FILE).write_text(text)
    with pytest.raises(ModelFileError, match=words) as e:
        load_detector("yolo", model_path=copy)
    assert str(folder / THRESHOLDS_FILE) in str(e.value)
    assert f"calibrate --models-dir {folder}" in str(e.value)
