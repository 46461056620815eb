"""`sourceseek simulate` end to end (exact positions)."""

import json

from typer.testing import CliRunner

from sourceseek.cli import app


def test_simulate_command_writes_outputs(tmp_path):
    toml = tmp_path / "behind.toml"
    toml.write_text("[robot]\nstart = [10, 30]\n[sim]\nt_final = 40\n")
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["simulate", "--scenario", str(toml), "--out", str(out), "--no-progress"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["reached"] and not s["collided"] and s["jumps"] >= 1
    assert s["start_px"] == [10.0, 30.0]
    for name in ("arc.npz", "arc.csv", "trajectory.png"):
        assert (out / name).stat().st_size > 0
    r2 = CliRunner().invoke(app, ["simulate", "--baseline", "smooth", "--out", str(tmp_path / "b"), "--no-progress"])
    assert r2.exit_code == 0 and json.loads((tmp_path / "b" / "summary.json").read_text())["controller"] == "smooth"


def test_simulate_command_bad_input_names_the_field(tmp_path):
    toml = tmp_path / "bad.toml"
    toml.write_text("[controller]\nchi = 1.05\n")
    r = CliRunner().invoke(app, ["simulate", "--scenario", str(toml), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert "controller.chi" in r.output
