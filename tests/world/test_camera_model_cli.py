"""`--degrade` on the commands: the dataset is rendered through the camera model; bad items are
refused up front, naming the item and the flag."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.world.dataset import read_manifest


def test_dataset_with_degrade(tmp_path):
    args = ["dataset", "--n", "4", "-b", "grassland", "--scale", "1", "--seed", "2", "--quiet"]
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "clean"), "--noise", "none"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "harsh"), "--degrade", "harsh,jpeg=50"])
    assert r.exit_code == 0, r.output
    cfg = json.loads((tmp_path / "harsh" / "config.json").read_text())
    assert cfg["degrade"].startswith("motion_blur=8ms") and "jpeg=50" in cfg["degrade"]
    for a, b in zip(read_manifest(tmp_path / "clean"), read_manifest(tmp_path / "harsh")):
        assert a["x_px"] == b["x_px"]  # same positions and labels, only the camera differs
        ia = np.asarray(Image.open(tmp_path / "clean" / a["file"])).astype(float)
        ib = np.asarray(Image.open(tmp_path / "harsh" / b["file"])).astype(float)
        assert np.abs(ib - ia).mean() > 10  # light, haze, glare, noise: a different picture
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "x"), "--degrade", "mild", "--noise", "mild"])
    assert r.exit_code == 2 and "--noise" in r.output


@pytest.mark.parametrize("cmd", [["run", "--detector", "exact", "--no-progress", "--no-animation"],
                                 ["dataset", "--quiet"], ["evaluate"], ["reproduce"]])
def test_bad_degrade_is_refused_naming_the_item(cmd, tmp_path):
    r = CliRunner().invoke(app, [*cmd, "--out", str(tmp_path / "o"), "--degrade", "mild,jpg=30"])
    assert r.exit_code == 2, r.output
    text = r.output.replace("\n", " ")
    assert "degrade.jpg (--degrade)" in text and "did you mean 'jpeg'" in text
    assert not (tmp_path / "o" / "summary.json").exists()
