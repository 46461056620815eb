"""The shipped sweep specs (examples/sweeps/) load, are listed in their README, and cover the headline matrix:
1,000 random starts and 200 random scenes, hybrid perception, clean and "mild" camera, robust and paper loop."""

from __future__ import annotations

from pathlib import Path

import pytest

from sourceseek.experiments.sweep_spec import load_spec

SWEEPS = Path(__file__).resolve().parents[2] / "examples" / "sweeps"
SPECS = sorted(SWEEPS.glob("*.toml"))


@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
def test_every_example_spec_loads_and_is_listed(path):
    spec = load_spec(path)
    assert spec.name == path.stem
    assert f"`{path.name}`" in (SWEEPS / "README.md").read_text()


@pytest.mark.parametrize("kind, n", [("starts-1000", 1000), ("scenes-200", 200)])
@pytest.mark.parametrize("camera", ["clean", "degraded"])
@pytest.mark.parametrize("loop", ["robust", "paper"])
def test_the_headline_sweeps_are_shipped(kind, n, camera, loop):
    name = f"{kind}-{camera}" + ("-paper" if loop == "paper" else "")
    spec = load_spec(SWEEPS / f"{name}.toml")
    axes = {a.name: a for a in spec.axes}
    assert set(axes) == ({"start"} if kind.startswith("starts") else {"scene", "start"})
    assert (axes["start"].random if kind.startswith("starts") else axes["scene"].random) == n
    assert spec.fast.get("fast") is True
    assert spec.options["detector"] == "hybrid" and spec.options["camera_rate_hz"] == 50
    assert spec.options.get("loop", "robust") == loop
    assert spec.scenario.degrade.preset == ("mild" if camera == "degraded" else "clean")
    twin = load_spec(SWEEPS / f"{kind}-{camera}.toml")  # the paper loop's spec draws the robust one's runs
    assert spec.seed == twin.seed and spec.axes == twin.axes
