"""One logic mode per obstacle (control.multi): with one obstacle it is the paper's controller (issue 12)."""

import numpy as np
import pytest

from sourceseek.closedloop.simulate import build_controller, outward_mu_angle, scene_events, simulate
from sourceseek.control import Covering, HybridESParams, HybridSourceSeeker, QuadraticField
from sourceseek.control.multi import build_multi, build_multi_batch
from sourceseek.hybrid import solve, solve_batch
from sourceseek.units import px_to_units
from sourceseek.world.scenario import load_scenario, paper_scenario
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PAPER = paper_scenario()


def test_multi_code_path_with_one_obstacle_is_the_single_obstacle_controller():
    """The generic M-mode loop, forced on one covering, follows the same arc as the paper's code
    (from (10, 30), where the mode switches 51 times)."""
    start = (10.0, 30.0)
    sk = build_controller(PAPER)
    x0 = sk.build(None, dt=1e-3).initial_state(px_to_units(start), mu_angle=outward_mu_angle(PAPER, start))
    kw = dict(t_span=(0.0, 40.0), dt=1e-3, j_max=10_000, priority="flow", events=scene_events(PAPER), zeno_rate=None)
    ref = solve(sk.build(None, dt=1e-3).system, x0, **kw)
    gen = solve(build_multi(sk, None, dt=1e-3).system, x0, **kw)
    assert ref.event == gen.event == "reached"
    assert gen.n_jumps == ref.n_jumps
    assert gen.event_times["reached"] == pytest.approx(ref.event_times["reached"], abs=2e-3)
    assert np.allclose(gen.x_final[:2], ref.x_final[:2], atol=1e-3)
    # the batched paths, over the first 4 s (the 51 switches happen between 1.4 s and 3.5 s)
    X0 = np.atleast_2d(x0)
    bkw = dict(t_span=(0.0, 4.0), dt=1e-3, j_max=10_000, priority="flow", events=scene_events(PAPER, batched=True))
    b_ref = solve_batch(sk.build_batch().system, X0, **bkw)
    b_gen = solve_batch(build_multi_batch(sk).system, X0, **bkw)
    assert b_ref.j_final[0] > 0 and b_gen.j_final[0] == b_ref.j_final[0]
    assert np.allclose(b_gen.x_final[0, :2], b_ref.x_final[0, :2], atol=1e-6)


def test_barrier_terms_add_and_each_obstacle_has_its_own_mode():
    c1, c2 = Covering((0.3, 0.3), 0.08), Covering((0.6, 0.3), 0.08)
    p = HybridESParams()
    sk = HybridSourceSeeker(p, [c1, c2], QuadraticField((0.9, 0.3)))
    one1 = HybridSourceSeeker(p, c1, QuadraticField((0.9, 0.3)))
    one2 = HybridSourceSeeker(p, c2, QuadraticField((0.9, 0.3)))
    cost = float(QuadraticField((0.9, 0.3)).cost(0.45, 0.21))
    for q in [(1, 1), (1, 2), (2, 1), (2, 2)]:
        v = float(sk.V(q, 0.45, 0.21, saturate=False))
        b1 = float(one1.V(q[0], 0.45, 0.21, saturate=False)) - cost - p.v_floor
        b2 = float(one2.V(q[1], 0.45, 0.21, saturate=False)) - cost - p.v_floor
        assert v == pytest.approx(cost + b1 + b2 + p.v_floor)
    # below obstacle 0 (in its cone K_1) only q_0 = 2 is finite; obstacle 1 is unconstrained there
    assert np.isinf(sk.V((1, 1), 0.3, 0.5, saturate=False)) and np.isfinite(sk.V((2, 1), 0.3, 0.5, saturate=False))
    assert sk.initial_mode(0.1, 0.55) == (2, 1) and sk.initial_mode(0.3, 0.1) == (1, 1)
    with pytest.raises(ValueError, match="obstacle 1"):
        sk.initial_mode(0.6, 0.3)


def test_jump_flips_only_the_obstacle_whose_barrier_is_active():
    sc = load_scenario(EXAMPLES / "obstacles_on_the_line.toml")
    res = simulate(sc, start_px=(5.0, 30.0))
    assert res.reached and not res.collided
    per = res.jumps_per_obstacle
    assert sum(per) == res.jumps and per[0] > 0          # it switched around obstacle 0 ...
    m = res.modes
    far = res.scenario.clearance_px(res.position_px) > 0   # ... and q_1 changed only near obstacle 1
    d1 = np.hypot(*(res.position_px - np.asarray(sc.obstacles[1].center)).T)
    flips1 = np.flatnonzero(np.diff(m[:, 1])) + 1
    assert far.all() and (d1[flips1] < sc.obstacles[1].radius + 20).all()
