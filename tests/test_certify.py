"""Interval enclosures of SX Functions and the branch and bound that proves bounds with them."""
import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from neckopt import solve_poses
from neckopt.certify import (certify_linear, certify_measure_max, enclose, linear_function, mean_value, prove,
                             _jacobian)

DEG = math.pi / 180


def _every_op():
    """A Function using every operation with an interval version (3 inputs, 12 outputs)."""
    x = ca.SX.sym("x", 3)
    a, b, c = x[0], x[1], x[2]
    out = [a + b, a - c, a * b * c, a / (2 + ca.sin(b)), -a, ca.sqrt(ca.fabs(a) + b ** 2), ca.sin(3 * a) * ca.cos(b),
           ca.tan(c), ca.fmax(a, b) - ca.fmin(b, c), ca.sign(a - b) * c, a ** 3 - (b ** 2 + 1) ** 1.5 + ca.exp(c / 4),
           ca.log(1 + a ** 2) + 1 / (c + 3.5)]
    return ca.Function("every_op", [x], [ca.vertcat(*out)])


def _random_boxes(rng, n, lo, hi):
    a, b = rng.uniform(lo, hi, (2, n, len(lo)))
    return np.minimum(a, b), np.maximum(a, b)


def test_enclosure__contains_10k_samples__random_boxes():
    f = _every_op()
    rng = np.random.default_rng(12)
    b_lo, b_hi = _random_boxes(rng, 200, [-3, -3, -3], [3, 3, 3])
    e_lo, e_hi, _ = enclose(f, b_lo, b_hi)
    u = rng.uniform(size=(200, 50, 3))
    pts = b_lo[:, None] + u * (b_hi - b_lo)[:, None]           # 10^4 points, 50 per box
    vals = np.array(f.map(10_000)(pts.reshape(-1, 3).T)).T.reshape(200, 50, -1)
    assert np.all(np.isfinite(vals))
    assert np.all((vals >= e_lo[:, None]) & (vals <= e_hi[:, None]))
    # and the enclosures are not vacuous for the smooth operations
    assert np.isfinite(e_lo[:, [0, 1, 2, 4, 6, 8]]).all()


def test_enclosure__contains_10k_samples__linear_closed_form(mech):
    f = linear_function(mech, mech.t0)
    rng = np.random.default_rng(5)
    b_lo, b_hi = _random_boxes(rng, 100, [0, 1e-6, 0, 0], [2 * math.pi, 25 * DEG, 2.0, 0.2])
    e_lo, e_hi = mean_value(f, _jacobian(f), b_lo, b_hi)[:2]
    pts = b_lo[:, None] + rng.uniform(size=(100, 100, 4)) * (b_hi - b_lo)[:, None]
    vals = np.array(f.map(10_000)(pts.reshape(-1, 4).T)).T.reshape(100, 100, -1)
    assert np.all((vals >= e_lo[:, None]) & (vals <= e_hi[:, None]))


def test_enclosure__outward_rounding__contains_the_exact_rational_value():
    x = ca.SX.sym("x", 3)
    f = ca.Function("rational", [x], [ca.vertcat(x[0] + x[1], x[0] * x[1] - x[2], x[0] / x[2], (x[0] - x[1]) ** 2)])
    p = np.array([[0.1, 0.2, 0.3]])
    lo, hi, _ = enclose(f, p, p)
    a, b, c = (Fraction(v) for v in p[0])
    exact = [a + b, a * b - c, a / c, (a - b) ** 2]
    for k, v in enumerate(exact):
        assert Fraction(lo[0, k]) <= v <= Fraction(hi[0, k])
        assert lo[0, k] < hi[0, k]                   # rounded outwards, not to nearest
    # 0.1 + 0.2 rounds to nearest above the exact sum: the lower bound must be the double below
    assert Fraction(float(p[0, 0] + p[0, 1])) > exact[0] > Fraction(lo[0, 0])


def test_enclosure__periodic_extrema_inside_the_box():
    x = ca.SX.sym("x")
    f = ca.Function("trig", [x], [ca.vertcat(ca.sin(x), ca.cos(x))])
    lo, hi, _ = enclose(f, np.array([[1.0], [3.0], [-0.1]]), np.array([[2.0], [3.3], [0.1]]))
    assert hi[0, 0] == 1.0 and lo[0, 0] <= math.sin(1.0)          # pi/2 inside [1, 2]
    assert hi[2, 1] == 1.0 and lo[1, 1] == -1.0                      # 0 in [-0.1, 0.1]; pi in [3, 3.3]
    assert hi[1, 0] <= math.sin(3.0) * (1 + 1e-12) and lo[1, 0] <= math.sin(3.3)


def test_prove__known_extremes__within_their_margin():
    x = ca.SX.sym("x", 2)
    f = ca.Function("bowl", [x], [1 - (x[0] - 0.3) ** 2 - 2 * (x[1] - 0.1) ** 2])
    p = prove(f, [-1, -1], [1, 1], [-np.inf], [1.001], [0], rtol=1e-8)
    assert p.proved and p.counterexample is None
    assert 1.0 <= p.upper <= 1.0 + 1e-7                             # max 1 at (0.3, 0.1)
    exact_min = 1 - 1.3 ** 2 - 2 * 1.1 ** 2                         # at the corner (-1, -1)
    assert p.lower <= exact_min <= p.lower + 1e-7


def test_prove__violated_limit__gives_a_counterexample():
    x = ca.SX.sym("x", 2)
    f = ca.Function("bowl", [x], [1 - (x[0] - 0.3) ** 2 - 2 * (x[1] - 0.1) ** 2])
    p = prove(f, [-1, -1], [1, 1], [-np.inf], [0.99], [0])
    assert not p.proved and p.counterexample is not None
    point, output, value = p.counterexample
    assert output == 0 and value > 0.99 and float(f(point)) == pytest.approx(value, abs=1e-15)
    assert "counterexample" in p.reason


def test_prove__budget_spent__not_proved_but_bounds_still_hold():
    # x (1 - x) has its max 1/4 at 1/2; its natural enclosure is loose (x appears twice), and a
    # limit 1e-15 above the max takes far more than 50 boxes to prove.
    x = ca.SX.sym("x", 1)
    f = ca.Function("hump", [x], [x[0] * (1 - x[0])])
    p = prove(f, [0], [1], [-np.inf], [0.25 + 1e-15], [0], max_boxes=50)
    assert not p.proved and "budget" in p.reason and p.counterexample is None
    assert p.upper >= 0.25 and p.lower <= 0.0


def test_certify_linear__prototype__proven_and_bracketing_a_dense_sample(mech):
    tp_max = 20 * DEG
    p = certify_linear(mech, mech.t0, (1e-6, tp_max), tension_min=0.0)
    assert p.proved
    ts, tp = np.meshgrid(np.linspace(0, 2 * math.pi, 721), np.linspace(1e-6, tp_max, 81))
    T = solve_poses(mech, ts.ravel(), tp.ravel()).tensions
    assert p.lower <= T.min() <= p.lower + 1e-5 and p.upper - 1e-5 <= T.max() <= p.upper


def test_certify_linear__floor_between_grid_and_true_minimum__counterexample(mech):
    # The true minimum is 10.1509 N: a floor of 10.2 N is violated somewhere, and the branch and
    # bound must name a point where an independent solve confirms it.
    p = certify_linear(mech, mech.t0, (1e-6, 20 * DEG), tension_min=10.2)
    assert not p.proved
    (ts, tp, m, h), i, value = p.counterexample
    s = solve_poses(mech, ts, tp, mass=m, com_height=h, method="ipopt")
    assert value < 10.2 and s.tensions[0, i] == pytest.approx(value, rel=1e-8)


def test_certify_measure_max__bounds_the_grid_maximum(mech):
    p = certify_measure_max(mech, "max", (1e-6, 20 * DEG))
    ts, tp = np.meshgrid(np.linspace(0, 2 * math.pi, 361), np.linspace(1e-6, 20 * DEG, 41))
    T = solve_poses(mech, ts.ravel(), tp.ravel()).tensions
    assert p.proved and T.max() <= p.upper <= T.max() * (1 + 1e-6)


def test_clear_cache__rebuilds_the_same_enclosure(mech):
    from neckopt.certify import clear_cache
    f = linear_function(mech, mech.t0)
    box = np.array([[0.1, 0.1, 0.05, 0.0]]), np.array([[0.2, 0.2, 0.05, 0.0]])
    before = enclose(f, *box)[:2]
    clear_cache()
    g = linear_function(mech, mech.t0)
    assert g is not f
    np.testing.assert_array_equal(enclose(g, *box)[0], before[0])


def test_outward_rounding__at_least_one_ulp_and_at_most_three__every_magnitude():
    # The cheap rounding must never be tighter than np.nextafter (the proof rests on it), and stays
    # within three ulps of x. Zeros, subnormals, the largest floats and infinities included.
    from neckopt.certify import _down, _up
    rng = np.random.default_rng(3)
    x = rng.normal(size=20000) * 10.0 ** rng.integers(-320, 308, 20000)
    tiny = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-310, -2.2250738585072014e-308, 2.2250738585072014e-308])
    x = np.concatenate([x, tiny, [np.finfo(float).max, -np.finfo(float).max, 1.0, -1.0, 2.0 ** -1022]])
    with np.errstate(over="ignore"):          # the largest floats round out to infinity
        down, up = _down(x), _up(x)

    def step(v, to, k):
        for _ in range(k):
            v = np.nextafter(v, to)
        return v
    with np.errstate(over="ignore"):
        assert np.all(down <= step(x, -np.inf, 1)) and np.all(up >= step(x, np.inf, 1))
        assert np.all(down >= step(x, -np.inf, 3)) and np.all(up <= step(x, np.inf, 3))
    with np.errstate(invalid="ignore"):
        # the infinite bound on the wrong side: no information (NaN, widened by enclose)
        assert np.isnan(_down(np.inf)) and _down(-np.inf) == -np.inf
        assert np.isnan(_up(-np.inf)) and _up(np.inf) == np.inf
