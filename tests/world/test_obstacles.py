"""Several obstacles in the scenario: [[obstacle]] tables, scene checks that name the obstacle, rendering (issue 12)."""

from pathlib import Path

import numpy as np
import pytest

from sourceseek.world import Camera
from sourceseek.world.render import OBSTACLE_OPACITY, OBSTACLE_RGB
from sourceseek.world.sampling import free_map_positions, is_free
from sourceseek.world.scenario import DiscSpec, Scenario, ScenarioError, load_scenario, paper_scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

THREE = """
[robot]
start = [25, 5]
[[obstacle]]
center = [35, 18]
radius = 5
[[obstacle]]
center = [50, 45]
radius = 5
[[obstacle]]
center = [65, 28]
radius = 4
[source]
center = [90, 30]
radius = 7
"""


def load(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_scenario(p)


def test_obstacle_tables_load_round_trip_and_single_table_is_unchanged(tmp_path):
    sc = load(tmp_path, THREE)
    assert sc.n_obstacles == 3 and sc.obstacles[2].center == (65.0, 28.0) and sc.obstacles[2].radius == 4.0
    assert sc.obstacle == sc.obstacles[0]
    assert sc == load_scenario(EXAMPLES / "three_obstacles.toml")
    text = sc.to_toml()
    assert text.count("[[obstacle]]") == 3
    assert load(tmp_path, text) == sc
    paper = paper_scenario()
    assert "[obstacle]\n" in paper.to_toml() and "[[obstacle]]" not in paper.to_toml()
    assert isinstance(paper.to_dict()["obstacle"], dict)          # dataset configs of one-obstacle scenes unchanged
    one = load(tmp_path, "[[obstacle]]\ncenter = [50, 30]\nradius = 5\n")
    assert one == paper
    assert paper.replace(obstacle=DiscSpec((40.0, 30.0), 4.0)).obstacles == (DiscSpec((40.0, 30.0), 4.0),)


@pytest.mark.parametrize("old,new,field,fix", [
    ("center = [50, 45]", "center = [40, 25]", "obstacle[1].center", "further apart"),   # coverings overlap
    ("center = [65, 28]", "center = [120, 28]", "obstacle[2].center", "inside the map"),  # off the map
    ("center = [65, 28]", "center = [80, 30]", "obstacle[2].center", "source"),          # covering reaches the source
    ("radius = 4", "radiuss = 4", "obstacle[2].radiuss", "keys"),                         # typo
    ("radius = 4", "radius = -4", "obstacle[2].radius", "positive"),
    ("start = [25, 5]", "start = [50, 38]", "robot.start", "obstacle[1]"),                # inside a covering
])
def test_bad_obstacles_name_the_obstacle_and_the_fix(tmp_path, old, new, field, fix):
    assert old in THREE
    with pytest.raises(ScenarioError) as err:
        load(tmp_path, THREE.replace(old, new, 1))
    assert err.value.field_name == field
    assert fix in err.value.fix or fix in err.value.problem
    assert str(err.value).startswith(field) and "Fix:" in str(err.value)


def test_start_inside_a_covering_names_that_obstacle():
    sc = load_scenario(EXAMPLES / "three_obstacles.toml")
    with pytest.raises(ScenarioError, match=r"covering diamond of obstacle\[2\]") as err:
        sc.validate_start((65.0, 33.0))
    assert err.value.field_name == "robot.start"
    with pytest.raises(ScenarioError, match="missing"):
        Scenario.from_dict({"obstacle": [{"center": [30, 30]}, {"center": [60, 10], "radius": 3}]})


def test_guarantee_report_flags_a_source_behind_an_obstacle():
    assert load_scenario(EXAMPLES / "three_obstacles.toml").guarantee_report()["met"]
    assert paper_scenario().guarantee_report()["met"]
    below = paper_scenario().replace(obstacles=(DiscSpec((50.0, 30.0), 5.0), DiscSpec((90.0, 10.0), 3.0)))
    rep = below.guarantee_report()           # the source (90, 30) is straight below obstacle[1]: in its cone K_1
    assert not rep["met"] and rep["source_not_beside"] == ["obstacle[1]"]


def test_renderer_and_sampling_see_every_obstacle():
    sc = load_scenario(EXAMPLES / "three_obstacles.toml")
    cam = Camera(sc, background="grassland", scale=2)
    bare = Camera(sc.replace(obstacles=(DiscSpec((5.0, 55.0), 1.0),)), background="grassland", scale=2)
    for o in sc.obstacles:
        i, j = int(o.center[1] * 2), int(o.center[0] * 2)
        want = OBSTACLE_OPACITY * np.asarray(OBSTACLE_RGB) + (1 - OBSTACLE_OPACITY) * bare.static_layer[i, j]
        assert np.abs(cam.static_layer[i, j] - want).max() <= 2          # the rock is drawn there
        assert np.abs(cam.static_layer[i, j].astype(int) - bare.static_layer[i, j]).max() > 10
    pts = np.array([o.center for o in sc.obstacles] + [(10.0, 50.0)])
    assert is_free(sc, pts).tolist() == [False, False, False, True]
    P = free_map_positions(sc, 500, np.random.default_rng(0))
    assert sc.clearance_px(P).min() > 0


def test_dataset_export_of_a_three_obstacle_scene(tmp_path):
    from sourceseek.world.dataset import export_dataset, read_manifest

    sc = load_scenario(EXAMPLES / "three_obstacles.toml")
    export_dataset(tmp_path / "ds", n=12, backgrounds=["grassland"], scenario=sc, seed=3, progress=False,
                   trajectory_fraction=0.5)
    rows = read_manifest(tmp_path / "ds")
    P = np.array([(r["x_px"], r["y_px"]) for r in rows])
    assert len(rows) == 12 and is_free(sc, P).all()           # no robot on any rock, trajectory points included
    cfg = __import__("json").loads((tmp_path / "ds" / "config.json").read_text())
    assert [o["center"] for o in cfg["scene"]["obstacle"]] == [list(o.center) for o in sc.obstacles]


def test_figures_draw_every_obstacle_with_its_covering():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    from sourceseek.closedloop.simulate import draw_obstacles

    sc = load_scenario(EXAMPLES / "three_obstacles.toml")
    fig, ax = plt.subplots()
    draw_obstacles(ax, sc)
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    diamonds = [p for p in ax.patches if isinstance(p, Polygon)]
    assert [tuple(c.center) for c in circles] == [o.center for o in sc.obstacles]
    for i, d in enumerate(diamonds):   # each diamond has the L1 radius of its own obstacle's covering
        xy = d.get_xy()[:4]
        assert np.abs(xy - np.asarray(sc.obstacles[i].center)).sum(axis=1) == pytest.approx([sc.covering_radius_px(i)] * 4)
    assert len(diamonds) == 3 and [t.get_text() for t in ax.texts] == ["0", "1", "2"]
    plt.close(fig)
