"""Hostile input is refused up front with the field and the number (issue 13, items 6, 7, 10, 11, 12, 14)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.errors import ConfigError, LimitError
from sourceseek.world.scenario import Scenario, load_scenario


def _toml(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, field, words", [
    ('[map]\nwidth = 1e308\n', "map.width", "must be <= 100000"),
    ('[field]\nkind = "gaussian"\nsigma_px = 1e-300\n', "field.sigma_px", "must be > 0.001"),
    ('[controller]\nk = 1e300\n', "controller.k", "must be <= 1e+06"),
    ('[sim]\ndt = 1e-9\n', "sim.dt", "6e+10 integration steps"),
    ('[world]\nocclusion_count = 1000000\n', "world.occlusion_count", "must be <= 1,000"),
    ('[obstacle]\nradius = "5"\n', "obstacle.radius", "write 5 without quotes"),
    ('[obstacle]\nradius = true\n', "obstacle.radius", "got a boolean true"),
    ('[sim]\nt_final = true\n', "sim.t_final", "got a boolean true"),
    ('[robot]\nstart = ["25", "5"]\n', "robot.start[0]", "got a string '25'"),
    ('[sim]\nseed = "x"\n', "sim.seed", "must be an integer, got a string 'x'"),
    ('[robot]\nstart = "25,5"\n', "robot.start", "start = [25, 5]"),
    ('[camera]\nrate_hz = "50"\n', "camera.rate_hz", "expected a number"),
])
def test_hostile_scenario_values_name_the_field_and_the_fix(tmp_path, text, field, words):
    with pytest.raises(ConfigError) as ei:
        load_scenario(_toml(tmp_path, text))
    assert ei.value.field == field and words in str(ei.value), str(ei.value)
    r = CliRunner().invoke(app, ["simulate", "--scenario", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"),
                                 "--no-progress"])
    assert r.exit_code == 2 and field in r.output and "Traceback" not in r.output, r.output


def _png_header(w: int, h: int) -> bytes:
    """A PNG whose header declares w x h (a few bytes on disk; decoding it would need w * h bytes)."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    idat = zlib.compress(b"\0" * (w + 1) * 4)  # a few rows; never reached
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", idat) + chunk(b"IEND", b""))


def test_a_decompression_bomb_background_is_refused_by_its_decoded_size(tmp_path):
    bomb, big = tmp_path / "bomb.png", tmp_path / "big.png"
    bomb.write_bytes(_png_header(20000, 20000))  # 400 Mpx when decoded: PIL itself calls it a bomb
    big.write_bytes(_png_header(8000, 7000))  # 56 Mpx: under PIL's limit, over ours
    for img in (bomb, big):
        for cmd in (["run", "--background", str(img), "--no-progress", "--out", str(tmp_path / "r")],
                    ["dataset", "-b", str(img), "--n", "2", "--quiet", "--out", str(tmp_path / "d")],
                    ["evaluate", "--background", str(img), "--frames", "2", "--out", str(tmp_path / "e")]):
            r = CliRunner().invoke(app, cmd)
            assert r.exit_code == 2 and "world.background" in r.output and "Mpx" in r.output, r.output
            assert "Traceback" not in r.output


def test_a_map_the_models_were_not_trained_for_is_refused_before_the_camera(tmp_path):
    toml = _toml(tmp_path, "[map]\nwidth = 2000\nheight = 1200\n")
    t0 = time.perf_counter()
    r = CliRunner().invoke(app, ["run", "--scenario", str(toml), "--out", str(tmp_path / "o"), "--no-progress"])
    assert r.exit_code == 2, r.output
    assert "map.width" in r.output and "map.height = 60" in r.output and "trained for a 100 x 60 px map" in r.output
    assert time.perf_counter() - t0 < 30
    assert not (tmp_path / "o").exists()  # a refused call leaves no folder behind


def test_step_thread_and_batch_budgets(tmp_path):
    from sourceseek.closedloop.simulate import simulate
    from sourceseek.limits import check_threads

    with pytest.raises(LimitError, match="t_final"):
        simulate(Scenario(), t_final=1e9)  # 1e12 steps at dt = 1e-3
    r = CliRunner().invoke(app, ["reproduce", "--t-final", "1e9", "--out", str(tmp_path / "rp")])
    assert r.exit_code == 2 and "t_final (--t-final)" in r.output and not (tmp_path / "rp").exists(), r.output
    with pytest.raises(LimitError, match="1000 threads"):
        check_threads("loop.threads", 1000)
    r = CliRunner().invoke(app, ["run", "--threads", "1000", "--out", str(tmp_path / "o"), "--no-progress"])
    assert r.exit_code == 2 and "loop.threads (--threads)" in r.output, r.output
    r = CliRunner().invoke(app, ["evaluate", "--batch", "-3", "--out", str(tmp_path / "e")])
    assert r.exit_code == 2 and "batch_size (--batch)" in r.output, r.output
    r = CliRunner().invoke(app, ["dataset", "--n", "2", "--occlusion", "--occlusion-count", "1000000", "--quiet",
                                 "--out", str(tmp_path / "d")])
    assert r.exit_code == 2 and "occlusion.count (--occlusion-count)" in r.output, r.output


def test_dataset_size_is_checked_against_memory_and_disk(tmp_path, monkeypatch):
    import sourceseek.limits as limits

    monkeypatch.setattr(limits, "available_memory_bytes", lambda: 10_000_000)  # a 10 MB machine
    r = CliRunner().invoke(app, ["dataset", "--n", "10000", "--quiet", "--out", str(tmp_path / "d")])
    assert r.exit_code == 2 and "n (--n)" in r.output and "of memory" in r.output, r.output
    assert not (tmp_path / "d").exists()


def test_misleading_fixes_are_gone(tmp_path):
    r = CliRunner().invoke(app, ["backgrounds", "--preview", str(tmp_path)])
    assert r.exit_code == 2 and "is a folder" in r.output and "backgrounds.png" in r.output, r.output
    r = CliRunner().invoke(app, ["run", "--models-dir", str(tmp_path / "nope"), "--out", str(tmp_path / "o"),
                                 "--no-progress"])
    assert r.exit_code == 2 and "no such folder" in r.output and "retrain" not in r.output, r.output
    (tmp_path / "f").write_text("x")
    r = CliRunner().invoke(app, ["run", "--models-dir", str(tmp_path / "f"), "--out", str(tmp_path / "o"),
                                 "--no-progress"])
    assert r.exit_code == 2 and "is a file, not a folder" in r.output, r.output


def test_the_uint8_hint_keeps_a_float_frame_visible():
    from sourceseek.perception import load_estimator
    from sourceseek.perception.estimators import EstimatorError

    est = load_estimator("yolo")
    frame = np.full(est.input_shape, 0.5)  # a 0..1 float frame
    with pytest.raises(EstimatorError) as ei:
        est.estimate(frame)
    hint = str(ei.value)
    assert "* 255" in hint  # the suggested conversion scales a 0..1 frame instead of blackening it


def test_evaluate_checks_every_background_before_evaluating_any(tmp_path):
    t0 = time.perf_counter()
    r = CliRunner().invoke(app, ["evaluate", "--background", "grassland", "--background", str(tmp_path / "no.png"),
                                 "--frames", "50", "--out", str(tmp_path / "e")])
    assert r.exit_code == 2 and "no such image file" in r.output, r.output
    assert time.perf_counter() - t0 < 10 and not (tmp_path / "e").exists()
