"""The batched controller (``ExtremumSeeker.build_batch``: flow step, both sets) equals its reference, the code
it replaced (tests/control/batch_reference.py), to the last bit: positions and estimates after a step, the sets, the
saturation counts; with exact positions and sampled measurements (dead reckoning, ZOH, odometry error), near the
obstacle (barrier, inside the forbidden set), with far-field saturation, flow_below, both modes, the smooth
baseline and a non-quadratic field."""

import numpy as np
import pytest

from sourceseek.control import (CallbackMeasurement, Covering, GaussianPlume, HybridESParams, HybridSourceSeeker,
                                LoopConfig, QuadraticField, SmoothSourceSeeker)

from batch_reference import reference_build_batch  # tests/control, on sys.path under pytest's default import mode

COV = Covering.around_disc((0.5, 0.3), 0.05, 0.01)


def _meas(kind):
    if kind is None:
        return None
    loop = {"dr": LoopConfig(), "zoh": LoopConfig(preset="paper", between_frames="zoh", gate_px=None),
            "odo": LoopConfig(odometry_scale=1.03, odometry_heading_error_deg=2.0)}[kind]
    return CallbackMeasurement(lambda p, t, k: p, rate_hz=50.0, loop=loop)


def _states(n, sampled, rng):
    """Random states: positions spread over the map and packed near the covering (barrier active, some inside
    the forbidden set), both modes, unit dithers, estimates near the positions."""
    far = np.column_stack([rng.uniform(0.0, 1.0, n // 2), rng.uniform(0.0, 0.6, n // 2)])
    near = np.array(COV.center) + rng.uniform(-0.09, 0.09, (n - n // 2, 2))
    P = np.vstack([far, near])
    ang = rng.uniform(0, 2 * np.pi, n)
    q = rng.integers(1, 3, n).astype(float)
    cols = [P[:, 0], P[:, 1], np.cos(ang), np.sin(ang), q]
    if sampled:
        E = P + rng.normal(0, 0.004, P.shape)
        cols += [E[:, 0], E[:, 1]]
    return np.asfortranarray(np.column_stack(cols))


CASES = [
    ("hybrid", {}, "quad", None),
    ("hybrid", {}, "quad", "dr"),
    ("hybrid", {}, "quad", "zoh"),
    ("hybrid", {}, "quad", "odo"),
    ("hybrid", {"v_max": 0.08}, "quad", "dr"),  # far-field saturation on part of the map
    ("hybrid", {"flow_below": 0.01, "priority": "jump"}, "quad", "dr"),
    ("hybrid", {}, "plume", "dr"),
    ("hybrid", {}, "quad_scaled", None),
    ("smooth", {}, "quad", "dr"),
    ("smooth", {"v_max": 0.08}, "quad", None),
]


@pytest.mark.parametrize("cls,params,field,meas", CASES)
@pytest.mark.parametrize("per_copy", [False, True])
def test_batched_step_and_sets_equal_the_reference(cls, params, field, meas, per_copy):
    fld = {"quad": QuadraticField((0.9, 0.3)), "quad_scaled": QuadraticField((0.9, 0.3), scale=2.5),
           "plume": GaussianPlume((0.9, 0.3), 0.3)}[field]
    Seeker = HybridSourceSeeker if cls == "hybrid" else SmoothSourceSeeker
    rng = np.random.default_rng(7)
    n = 96
    hp = HybridESParams(**params)
    new = Seeker(hp, COV, fld).build_batch(_meas(meas), per_copy_stats=n if per_copy else None)
    ref = reference_build_batch(Seeker(hp, COV, fld), _meas(meas), per_copy_stats=n if per_copy else None)
    sampled = meas is not None
    X = _states(n, sampled, rng)
    j = np.zeros(n, dtype=np.int64)
    near_set = False
    for step in range(40):
        got, want = new.system.sets(X, 0.0, j), ref.system.sets(X, 0.0, j)
        assert len(got) == len(want)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
        aux_new = got[2] if len(got) > 2 else None
        aux_ref = want[2] if len(want) > 2 else None
        for h in (1e-3, 3.7e-4):  # the grid step and a shortened last step
            Yn = new.system.flow_step(X, 0.0, j, h, None if aux_new is None else aux_new.copy())
            Yr = ref.system.flow_step(X, 0.0, j, h, None if aux_ref is None else aux_ref.copy())
            np.testing.assert_array_equal(Yn, Yr)
            Yn = new.system.flow_step(X, 0.0, j, h)  # without the sets' V (the solver's first step)
            Yr = ref.system.flow_step(X, 0.0, j, h)
            np.testing.assert_array_equal(Yn, Yr)
        np.testing.assert_array_equal(new.stats.v_saturated, ref.stats.v_saturated)
        near_set |= bool((COV.sqdist_to_complement(1, X[:, 0], X[:, 1]) < hp.rho_b).any())
        X = np.asfortranarray(Yn)
        X[::7, 4] = 3.0 - X[::7, 4]  # some mode switches
        if sampled:
            X[::5, 5:7] = X[::5, 0:2]  # some estimates refreshed (frames)
    assert near_set  # the barrier branch ran
    if params.get("v_max"):
        assert np.sum(new.stats.v_saturated) > 0


def test_a_row_subset_in_c_order_steps_as_the_full_batch():
    """solve_batch hands the step C-ordered row subsets: same values as those rows of the full batch."""
    sk = HybridSourceSeeker(HybridESParams(), COV, QuadraticField((0.9, 0.3)))
    b = sk.build_batch(_meas("dr"))
    X = _states(64, True, np.random.default_rng(3))
    rows = np.arange(0, 64, 3)
    full = b.system.flow_step(X, 0.0, None, 1e-3)
    sub = b.system.flow_step(np.ascontiguousarray(X[rows]), 0.0, None, 1e-3)
    np.testing.assert_array_equal(sub, full[rows])
