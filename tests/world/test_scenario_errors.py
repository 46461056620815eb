"""Bad scenario input gets a clear error naming the field (issue 2)."""

import math

import pytest

from sourceseek.world.scenario import Scenario, ScenarioError, load_scenario, paper_scenario

EXAMPLE = """
[map]
width = 100
height = 60
[robot]
start = [25, 5]
[obstacle]
center = [50, 30]
radius = 5
[source]
center = [90, 30]
radius = 7
[controller]
a = 0.05
k = 0.05
omega = 80
chi = 1.1
lam = 0.09
[sim]
t_final = 60
dt = 0.001
"""


def load(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_scenario(p)


def edit(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


def test_issue_example_loads_as_the_paper_scene(tmp_path):
    sc = load(tmp_path, EXAMPLE)
    assert sc == paper_scenario()
    assert Scenario.from_dict(__import__("tomllib").loads(sc.to_toml())) == sc


@pytest.mark.parametrize("old,new,field", [
    ("center = [90, 30]", "center = [62, 30]", "source"),                 # diamond touches the source (Assumption 2)
    ("start = [25, 5]", "start = [51, 31]", "robot.start"),              # inside the obstacle
    ("start = [25, 5]", "start = [44, 30]", "robot.start"),              # inside the covering diamond
    ("start = [25, 5]", "start = [120, 5]", "robot.start"),              # outside the map
    ("start = [25, 5]", "start = [25, -1]", "robot.start"),
    ("chi = 1.1", "chi = 1.09", "controller.chi"),                       # chi - lam <= 1
    ("a = 0.05", "a = 0", "controller.a"),
    ("k = 0.05", "k = -0.05", "controller.k"),
    ("omega = 80", "omega = 0", "controller.omega"),
    ("dt = 0.001", "dt = 0", "sim.dt"),
    ("dt = 0.001", "dt = -1e-3", "sim.dt"),
    ("start = [25, 5]", "start = [nan, 5]", "robot.start[0]"),           # NaN anywhere
    ("radius = 5", "radius = nan", "obstacle.radius"),
    ("center = [90, 30]", "center = [90, nan]", "source.center[1]"),
    ("lam = 0.09", "lam = nan", "controller.lam"),
    ("t_final = 60", "t_final = nan", "sim.t_final"),
    ("width = 100", "width = inf", "map.width"),
    ("omega = 80", "omegaa = 80", "controller.omegaa"),                  # typo: unknown key
    ("dt = 0.001", "dt = 0.001\nmax_jumps = 0", "sim.max_jumps"),         # a run that ends at t = 0
])
def test_bad_input_names_the_field(tmp_path, old, new, field):
    with pytest.raises(ScenarioError) as err:
        load(tmp_path, edit(EXAMPLE, old, new))
    assert err.value.field_name == field
    msg = str(err.value)
    assert msg.startswith(field) and "Fix:" in msg


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load(tmp_path, "[map\nwidth = 1")


def test_controller_extra_keys_validated(tmp_path):
    sc = load(tmp_path, edit(EXAMPLE, "lam = 0.09", "lam = 0.09\nrho_b = 0.02\npriority = \"jump\""))
    assert math.isclose(sc.controller.rho_b, 0.02) and sc.controller.priority == "jump"
    for old, new, field in [("lam = 0.09", "lam = 0.09\npriority = \"both\"", "controller.priority"),
                            ("lam = 0.09", "lam = 0.09\nv_max = 0", "controller.v_max"),
                            ("lam = 0.09", "lam = 0.09\nflow_below = -1", "controller.flow_below")]:
        with pytest.raises(ScenarioError) as err:
            load(tmp_path, edit(EXAMPLE, old, new))
        assert err.value.field_name == field


def test_a_camera_between_frames_that_contradicts_the_loop_is_refused_in_python_too():
    # [camera] between_frames sets [loop] between_frames when a TOML file is read; a Scenario built in Python with
    # only the camera's set ran the loop's mode (dead reckoning) silently, and its to_toml() could not be read back
    from sourceseek.loopconfig import LoopConfig
    from sourceseek.world.scenario import CameraSpec

    with pytest.raises(ScenarioError) as err:
        paper_scenario().replace(camera=CameraSpec(between_frames="zoh"))
    assert err.value.field_name == "camera.between_frames" and "loop" in err.value.fix
    sc = paper_scenario().replace(camera=CameraSpec(between_frames="zoh"), loop=LoopConfig.from_preset("paper"))
    assert Scenario.from_dict(__import__("tomllib").loads(sc.to_toml())) == sc


@pytest.mark.parametrize("name", ["o'brien", 'a"b', "back\\slash", "tab\tand\x7fdel", "ünï"])
def test_to_toml_writes_any_string_so_that_it_reads_back(tmp_path, name):
    # to_toml wrote a string as its Python repr with ' turned into ": a background path with an apostrophe or a
    # quote (/home/o'brien/bg.png) came out as "/home/o"brien/bg.png", which no TOML reader takes (the workers of a
    # sweep or a camera-rate study get the scenario as to_toml's text)
    import dataclasses
    import shutil
    import tomllib

    from sourceseek.world.background import background_path

    folder = tmp_path / name
    folder.mkdir()
    shutil.copy(background_path("gravel"), folder / "bg.png")
    sc = paper_scenario()
    sc = sc.replace(world=dataclasses.replace(sc.world, background=str(folder / "bg.png")))
    assert Scenario.from_dict(tomllib.loads(sc.to_toml())) == sc
    assert 'background = "grassland"' in paper_scenario().to_toml()  # plain strings are written as before
