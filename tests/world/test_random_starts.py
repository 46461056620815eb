"""random_starts refuses options that would place starts off the map or inside an obstacle, naming the option."""

import math

import numpy as np
import pytest

from sourceseek.errors import ConfigError
from sourceseek.world.sampling import random_starts
from sourceseek.world.scenario import paper_scenario, point_to_diamond_distance_px


@pytest.mark.parametrize("kw,field", [
    (dict(border_px=-5.0), "border_px"),        # starts off the map (x, y < 0)
    (dict(border_px=math.inf), "border_px"),    # an OverflowError from numpy, a traceback in `sourceseek sweep`
    (dict(border_px=30.0), "border_px"),        # no room left on the 100 x 60 map
    (dict(min_gap_px=math.nan), "min_gap_px"),  # every draw passes "< nan": starts inside the obstacle
    (dict(min_gap_px=-50.0), "min_gap_px"),
    (dict(n=0), "n"),
])
def test_bad_options_name_the_option(kw, field):
    kw = {"n": 5, **kw}
    with pytest.raises(ConfigError) as err:
        random_starts(paper_scenario(), kw.pop("n"), **kw)
    assert err.value.field == field and "Fix:" in str(err.value)


def test_a_border_that_fits_keeps_the_starts_inside_it():
    sc = paper_scenario()
    P = random_starts(sc, 50, seed=3, border_px=29.0, min_gap_px=0.0)
    assert np.all((P >= 29.0) & (P <= np.array([71.0, 31.0])))
    assert all(point_to_diamond_distance_px(p, sc.obstacle.center, sc.diamond_radius_px) > 0 for p in P)


def test_a_sweep_spec_with_a_bad_start_border_names_its_key():
    from sourceseek.experiments.sweep_spec import SweepSpecError, build_spec, plan_runs

    for b in (math.inf, 40.0):
        with pytest.raises(SweepSpecError) as err:
            plan_runs(build_spec({"sweep": {"name": "x"}, "axes": {"start": {"random": 3, "border_px": b}}}))
        assert err.value.field == "axes.start.border_px"
