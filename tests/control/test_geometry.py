"""Covering, barrier, fields, localisation functions."""

import math

import numpy as np
import pytest

from sourceseek.control import (Covering, GaussianPlume, HybridESParams, HybridSourceSeeker, QuadraticField,
                                SmoothSourceSeeker, barrier, barrier_scalar)

COV = Covering.around_disc((50.0, 30.0), 5.0)  # pixels: the formulas are scale-free


def grid(n=401):
    X, Y = np.meshgrid(np.linspace(0, 100, n), np.linspace(0, 60, n))
    rng = np.random.default_rng(0)
    P = rng.uniform([0, 0], [100, 60], size=(20000, 2))
    return np.concatenate([X.ravel(), P[:, 0]]), np.concatenate([Y.ravel(), P[:, 1]])


def test_O1_union_O2_is_exactly_the_complement_of_the_diamond():
    X, Y = grid()
    union = COV.in_O(1, X, Y) | COV.in_O(2, X, Y)
    outside = np.abs(X - 50) + np.abs(Y - 30) > COV.radius
    np.testing.assert_array_equal(union, outside)
    # points on the edges and the vertices belong to the diamond, not to O_1 or O_2
    V = COV.vertices()
    assert not np.any(COV.in_O(1, V[:, 0], V[:, 1]) | COV.in_O(2, V[:, 0], V[:, 1]))
    # the printed half-planes with "+ x0" would not cover the plane minus the diamond
    x0, y0, r = 50.0, 30.0, COV.radius
    typo_1 = (Y < (X - x0) + y0 - r) | (Y < -(X + x0) + y0 - r)
    typo_2 = (Y > (X + x0) + y0 + r) | (Y > -(X - x0) + y0 + r)
    assert np.any((typo_1 | typo_2) != outside)


def test_image_y_down_and_membership_of_the_papers_start():
    # (25, 5) is above the obstacle in the image (small y): only in O_1
    assert COV.in_O(1, 25, 5) and not COV.in_O(2, 25, 5)
    assert COV.in_O(2, 25, 55) and not COV.in_O(1, 25, 55)
    # the source region centre is in both
    assert COV.in_O(1, 90, 30) and COV.in_O(2, 90, 30)


def test_sqdist_to_complement_positive_exactly_on_O_q_and_matches_brute_force():
    X, Y = grid(121)
    for q in (1, 2):
        s = COV.sqdist_to_complement(q, X, Y)
        np.testing.assert_array_equal(s > 0, COV.in_O(q, X, Y))
        f = COV.scalar_sqdist_to_complement()
        idx = np.random.default_rng(q).choice(X.size, 300, replace=False)
        np.testing.assert_allclose([f(q, X[i], Y[i]) for i in idx], s[idx], rtol=1e-12, atol=1e-12)
    # brute force: distance to a dense sampling of the cone K_1 boundary
    apex = np.array([50.0, 30.0 - COV.radius])
    ts = np.linspace(0, 200, 200001)
    bnd = np.concatenate([apex + np.outer(ts, [1, 1]), apex + np.outer(ts, [-1, 1])])
    for p in [(20.0, 5.0), (80.0, 10.0), (90.0, 30.0), (10.0, 40.0)]:
        brute = np.min(np.sum((bnd - p) ** 2, axis=1))
        assert COV.sqdist_to_complement(1, *p) == pytest.approx(brute, rel=1e-6, abs=1e-6)


def test_sqdist_to_diamond():
    assert COV.sqdist_to_diamond(50, 30) == 0.0
    r = COV.radius
    assert COV.sqdist_to_diamond(50 + r + 3, 30) == pytest.approx(9.0)
    # along the outward normal of an edge
    e = np.array([50 + r / 2, 30 + r / 2]) + 2.0 * np.array([1, 1]) / math.sqrt(2)
    assert COV.sqdist_to_diamond(*e) == pytest.approx(4.0)
    f = COV.scalar_sqdist_to_diamond()
    X, Y = grid(41)
    np.testing.assert_allclose([f(x, y) for x, y in zip(X[:500], Y[:500])], COV.sqdist_to_diamond(X[:500], Y[:500]))


def test_barrier_shape():
    rho = 0.01
    s = np.array([1e-6, 1e-3, 5e-3, 0.0099, 0.01, 0.5])
    b = barrier(s, rho)
    assert np.all(b[:4] > 0) and np.all(b[4:] == 0)
    assert np.all(np.diff(b[:5]) < 0)  # decreasing towards the cut-off
    assert barrier(0.0, rho) == math.inf and barrier_scalar(-1.0, rho) == math.inf
    assert barrier_scalar(2e-3, rho) == pytest.approx((2e-3 - rho) ** 2 * math.log(1 / 2e-3))
    # C^1 at the cut-off: the slope vanishes
    h = 1e-7
    assert abs(barrier_scalar(rho - h, rho) - barrier_scalar(rho - 2 * h, rho)) / h < 1e-5
    # rho > 1: stays non-negative on (0, rho)
    assert np.all(barrier(np.linspace(0.01, 1.99, 50), 2.0) >= 0)


def test_fields_have_maximum_zero_at_the_source():
    for f in (QuadraticField((0.9, 0.3)), GaussianPlume((0.9, 0.3), 0.4)):
        assert f.value(0.9, 0.3) == pytest.approx(0.0)
        X, Y = np.random.default_rng(1).uniform(0, 1, (2, 1000))
        assert np.all(f.values(X, Y) <= 0)
        c = f.scalar_cost()
        np.testing.assert_allclose([c(x, y) for x, y in zip(X, Y)], -f.values(X, Y))


def test_localisation_functions_positive_and_infinite_outside_O_q():
    cov = Covering.around_disc((0.5, 0.3), 0.05, 0.01)
    sk = HybridSourceSeeker(HybridESParams(), cov, QuadraticField((0.9, 0.3)))
    X, Y = np.random.default_rng(2).uniform([0, 0], [1, 0.6], (5000, 2)).T
    for q in (1, 2):
        V = sk.V(q, X, Y, saturate=False)
        inside = cov.in_O(q, X, Y)
        assert np.all(V[inside] >= sk.params.v_floor) and np.all(np.isinf(V[~inside]))
        assert np.all(sk.V(q, X, Y) <= sk.params.v_max)
    # the source is the minimiser far from the covering: V = v_floor there
    assert float(sk.V(1, 0.9, 0.3)) == pytest.approx(sk.params.v_floor)
    # q0 from membership
    assert sk.initial_mode(0.25, 0.05) == 1 and sk.initial_mode(0.25, 0.55) == 2
    with pytest.raises(ValueError, match="diamond"):
        sk.initial_mode(0.5, 0.3)
    sm = SmoothSourceSeeker(HybridESParams(), cov, QuadraticField((0.9, 0.3)))
    assert sm.initial_mode(0.25, 0.05) == 0
    assert np.isinf(sm.V(0, 0.5, 0.3, saturate=False))


def test_params_validation():
    with pytest.raises(ValueError, match="chi - lam"):
        HybridESParams(chi=1.05, lam=0.09)
    for name in ("a", "k", "omega"):
        with pytest.raises(ValueError, match=name):
            HybridESParams(**{name: 0.0})
    with pytest.raises(ValueError, match="priority"):
        HybridESParams(priority="both")
