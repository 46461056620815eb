"""`sourceseek dataset` / `sourceseek backgrounds`, and position sampling."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.world import ScenarioError, is_free, paper_scenario, random_trajectories, sample_positions
from sourceseek.world.dataset import read_manifest

SC = paper_scenario()


def test_cli_dataset_and_errors(tmp_path):
    r = CliRunner().invoke(app, ["dataset", "--out", str(tmp_path / "d"), "--n", "12", "-b", "ocean1,desert",
                                 "--occlusion", "--occlusion-count", "2", "--seed", "5", "--scale", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    rows = read_manifest(tmp_path / "d")
    assert len(rows) == 12 and {x["background"] for x in rows} == {"ocean1", "desert"}
    assert all(x["scale"] == 1 and x["occlusion_count"] == 2 for x in rows)
    for args, msg in ((["--n", "0"], "positive integer"), (["-b", "nowhere"], "unknown background"),
                      (["--occlusion", "--occlusion-radius", "-2"], "occlusion.radius_px")):
        r = CliRunner().invoke(app, ["dataset", "--out", str(tmp_path / "e"), "--quiet", *args])
        assert r.exit_code == 2 and msg in r.output.replace("\n", " "), r.output


def test_cli_dataset_names_trajectory_points_it_cannot_read(tmp_path):
    # a CSV with a header line (or a file that is not .npy) printed numpy's own message alone ("could not convert
    # string 'x' to float64 at row 0, column 1."), naming neither the option nor what to write
    (tmp_path / "track.csv").write_text("x,y\n30,20\n")
    (tmp_path / "track.npy").write_text("not an array")
    for f in ("track.csv", "track.npy"):
        r = CliRunner().invoke(app, ["dataset", "--out", str(tmp_path / "e"), "--quiet", "--n", "4",
                                     "--trajectory-points", str(tmp_path / f)])
        out = " ".join(r.output.split())
        assert r.exit_code == 2 and "--trajectory-points" in out and "without a header" in out, r.output
    assert not (tmp_path / "e").exists()


def test_cli_backgrounds_lists_names():
    r = CliRunner().invoke(app, ["backgrounds"])
    assert r.exit_code == 0
    for name in ("grassland", "cracked_land", "ocean1", "ocean2"):
        assert name in r.output


def test_sample_positions_free_and_trajectory_mix():
    pos, kinds = sample_positions(SC, 400, seed=1, trajectory_fraction=0.25)
    assert pos.shape == (400, 2) and (kinds == "trajectory").sum() == 100
    assert np.all(is_free(SC, pos))
    again, _ = sample_positions(SC, 400, seed=1, trajectory_fraction=0.25)
    assert np.array_equal(pos, again)
    free = pos[kinds == "free"]
    # uniform over the free map: both halves of the map are visited about equally
    assert 0.35 < np.mean(free[:, 0] < 50) < 0.65


def test_random_trajectories_head_for_the_source():
    pts = random_trajectories(SC, 2000, np.random.default_rng(2))
    assert np.all(is_free(SC, pts))
    d = np.hypot(pts[:, 0] - 90, pts[:, 1] - 30)
    # denser near the source than a uniform draw would be
    uniform = np.random.default_rng(0).uniform([0, 0], [100, 60], (20000, 2))
    du = np.hypot(uniform[:, 0] - 90, uniform[:, 1] - 30)
    assert np.mean(d < 15) > 2 * np.mean(du < 15)


def test_user_trajectory_points_and_errors():
    track = np.column_stack([np.linspace(10, 80, 50), np.full(50, 12.0)])
    pos, kinds = sample_positions(SC, 50, seed=0, trajectory_fraction=1.0, trajectory_points=track)
    assert np.all(kinds == "trajectory") and np.all(pos[:, 1] == 12.0)
    with pytest.raises(ScenarioError, match="trajectory_points"):
        sample_positions(SC, 5, trajectory_fraction=1.0, trajectory_points=np.array([[500.0, 500.0]]))
    with pytest.raises(ScenarioError, match="n:"):
        sample_positions(SC, 0)


@pytest.mark.parametrize("fraction", [True, False, "0.3", None, float("nan")])
def test_sample_positions_refuses_a_trajectory_fraction_that_is_no_number(fraction):
    """True was taken as 1 (every position from trajectories), False as 0; a text or None was a traceback."""
    with pytest.raises(ScenarioError) as e:
        sample_positions(SC, 10, trajectory_fraction=fraction)
    assert e.value.field == "trajectory_fraction"


def test_trajectory_points_that_would_not_be_used_are_refused():
    """With trajectory_fraction 0 the points were ignored without a word (and a bad array was not checked)."""
    track = np.column_stack([np.linspace(10, 80, 50), np.full(50, 12.0)])
    with pytest.raises(ScenarioError, match="trajectory_fraction 0") as e:
        sample_positions(SC, 20, trajectory_fraction=0.0, trajectory_points=track)
    assert e.value.field == "trajectory_points"
    with pytest.raises(ScenarioError, match=r"\(N, 2\)"):  # checked even when rounding leaves no trajectory position
        sample_positions(SC, 1, trajectory_fraction=0.3, trajectory_points=np.zeros(3))
    pos, kinds = sample_positions(SC, 1, trajectory_fraction=0.3, trajectory_points=track)  # round(0.3) = 0
    assert list(kinds) == ["free"]
