"""A batched sweep of random starts with exact positions (issue 2)."""

import numpy as np
import pytest

from sourceseek.experiments.sweep import random_starts, sweep_starts
from sourceseek.world.scenario import paper_scenario, point_to_diamond_distance_px


@pytest.mark.slow
def test_random_sweep_reaches_and_never_collides():
    sc = paper_scenario()
    starts = random_starts(sc, 240, seed=2026)
    gap = [point_to_diamond_distance_px(p, sc.obstacle.center, sc.diamond_radius_px) for p in starts]
    assert min(gap) >= 10.0
    assert np.min(np.hypot(*(starts - np.array(sc.source.center)).T)) >= sc.source.radius + 10.0
    res = sweep_starts(sc, starts, workers=2)
    failures = res.failures()
    assert not res.collided.any(), failures
    assert res.reach_fraction >= 0.99, failures
    assert np.all(res.min_clearance_px > 0)
    assert np.all(res.time_to_source_s[res.reached] <= 60.0)
    assert res.robot_steps > 0 and res.summary()["starts"] == 240
    # every failure (if any) carries a cause
    assert all(f["cause"] and f["cause"] != "reached" for f in failures)
