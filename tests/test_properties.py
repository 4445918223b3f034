"""Property tests of the statics (Hypothesis, derandomized): random poses, layouts and payloads.

The balance residual is recomputed here in plain numpy from SPEC 1-2 (anchors, Rodrigues, the
vector balance (1)-(2)), never through neckopt's own balance Function, so a wrong sign or a
wrong anchor in the package cannot hide behind the same mistake in the check.
"""
import dataclasses
import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

import neckopt  # noqa: E402

from conftest import PROTOTYPE  # noqa: E402

DEG = math.pi / 180
MECH = neckopt.load_config(PROTOTYPE)
(A_LO, A_HI), (B_LO, B_HI) = MECH.base_radius_bounds, MECH.platform_radius_bounds

#: The residual bound the issue asks for (N, N m); the package's own acceptance is 1e-10 (F2 + m g).
RESIDUAL_MAX = 1e-9

PROPERTY = settings(derandomize=True, deadline=None, max_examples=40, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

radius_a = st.floats(A_LO, A_HI)
radius_b = st.floats(B_LO, B_HI)
theta_s = st.floats(0.0, 2 * math.pi, exclude_max=True)
theta_p = st.floats(0.0, 20 * DEG, exclude_min=True)
mass = st.floats(0.0, 0.5)
com_height = st.floats(0.0, 0.1)
poses = st.lists(st.tuples(theta_s, theta_p, mass, com_height), min_size=1, max_size=6)

#: Anchor directions 1..4 of SPEC 1 (columns): A1 = (0, a, 0), A2 = (-a, 0, 0), A3, A4 = (a, 0, 0).
DIRECTIONS = np.array([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])

#: A turn of theta_s by +90 deg carries anchor i onto anchor i + 1 (mod 4): cable 1 then pulls as
#: cable 4 did, cable 2 as cable 1, ...; theta_s -> -theta_s mirrors y: cables 1 and 3 swap.
QUARTER_TURN = 1            # T(theta_s + 90 deg) = np.roll(T(theta_s), QUARTER_TURN)
MIRROR = [2, 1, 0, 3]       # T(-theta_s) = T(theta_s)[MIRROR]


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def balance_residual(mech, ts, tp, t0, m, h, s0, F1, M, T):
    """Max abs of the six components of (1)-(2), and the cable lengths, from SPEC 1-2 in numpy."""
    e_s = np.array([math.cos(ts), math.sin(ts), 0.0])
    omega = np.array([-math.sin(ts), math.cos(ts), 0.0])
    e_z = np.array([0.0, 0.0, 1.0])
    W = _skew(omega)
    R = np.eye(3) + math.sin(tp) * W + (1 - math.cos(tp)) * W @ W
    p = s0 * e_s + t0 * e_z
    arms = R @ (mech.platform_radius * DIRECTIONS)
    V = mech.base_radius * DIRECTIONS - arms - p[:, None]
    lengths = np.linalg.norm(V, axis=0)
    pulls = V / lengths * np.asarray(T)
    weight = np.array([0.0, 0.0, -m * mech.gravity])
    F2 = mech.spring.rate * (mech.spring.free_length - t0)
    force = pulls.sum(axis=1) + weight - (F1 * e_s - F2 * e_z)
    moment = np.cross(arms.T, pulls.T).sum(axis=0) + np.cross(R @ (h * e_z), weight) - M * omega
    return float(np.abs(np.r_[force, moment]).max()), lengths


def _batch(mech, drawn, model, method):
    ts, tp, m, h = (np.array(c) for c in zip(*drawn))
    return neckopt.solve_poses(mech, ts, tp, model=model, method=method, mass=m, com_height=h)


@pytest.mark.parametrize("model,method", [("linear", "closed-form"), ("linear", "ipopt"),
                                          ("elastica", "newton"), ("elastica", "ipopt")])
@PROPERTY
@given(a=radius_a, b=radius_b, drawn=poses)
def test_balance__residual_below_1e_9__random_poses_layouts_payloads(model, method, a, b, drawn):
    mech = MECH.replace(base_radius=a, platform_radius=b)
    sols = _batch(mech, drawn, model, method)
    for k, sol in enumerate(sols):
        assert sol.status == "solved", (k, sol.status, sol.message)
        assert sol.residual <= RESIDUAL_MAX, (k, sol.residual)
        mine, lengths = balance_residual(mech, sol.theta_s, sol.theta_p, sol.t0, sol.mass, sol.com_height,
                                         sol.s0, sol.F1, sol.M, sol.tensions)
        assert mine <= RESIDUAL_MAX, (k, mine)
        np.testing.assert_allclose(sol.lengths, lengths, rtol=1e-12)
        assert sol.F2 == pytest.approx(mech.spring.rate * (mech.spring.free_length - sol.t0), rel=1e-14)


@pytest.mark.parametrize("method,rtol", [("closed-form", 1e-10), ("ipopt", 1e-8)])
@PROPERTY
@given(a=radius_a, b=radius_b, ts=theta_s, tp=theta_p, m=mass, h=com_height)
def test_symmetry__quarter_turns_roll_and_mirror_swaps_tensions__paper_layout(method, rtol, a, b, ts, tp, m, h):
    mech = MECH.replace(base_radius=a, platform_radius=b)
    turns = ts + np.arange(4) * math.pi / 2
    sols = neckopt.solve_poses(mech, np.r_[turns, -ts], tp, model="linear", method=method, mass=m, com_height=h)
    assert list(sols.status) == ["solved"] * 5, list(sols.status)
    T = sols.tensions
    for k in range(1, 4):
        np.testing.assert_allclose(T[k], np.roll(T[k - 1], QUARTER_TURN), rtol=rtol)
    np.testing.assert_allclose(T[4], T[0][MIRROR], rtol=rtol)
    # The in-plane loads do not depend on theta_s (IPOPT solves each direction from scratch).
    for name in ("s0", "F1", "M"):
        values = getattr(sols, name)
        np.testing.assert_allclose(values, values[0], rtol=rtol, atol=_ipopt_floor(mech, name))


def _ipopt_floor(mech, name):
    """IPOPT stops at 1e-12 on equations scaled by F2 (problem.py): near a straight spring, where
    s0, F1 and M vanish with theta_p, that absolute accuracy, not the relative one, is what is left.
    Towards the critical load the system's least singular value falls as (F2_cr - F2) / F2_cr, so
    an equation residual moves the solution by F2_cr / (F2_cr - F2) times as much (1.07 at the
    prototype; 11 at K = 32586 N/m, t0 = l0 / 2, where IPOPT's s0 is 2e-13 m off at 0.006 deg)."""
    F2 = mech.spring.rate * (mech.spring.free_length - mech.t0)
    critical = neckopt.spring.critical_load(mech.spring, mech.t0)
    return 1e-12 * critical / (critical - F2) * {"s0": mech.t0, "F1": F2, "M": F2 * mech.t0}[name]


@PROPERTY
@given(a=radius_a, b=radius_b, drawn=poses)
def test_closed_form__equals_ipopt_to_1e_8__random_poses_layouts_payloads(a, b, drawn):
    mech = MECH.replace(base_radius=a, platform_radius=b)
    cf = _batch(mech, drawn, "linear", "closed-form")
    ip = _batch(mech, drawn, "linear", "ipopt")
    assert list(cf.status) == ["solved"] * len(cf), list(cf.status)
    assert list(ip.status) == ["solved"] * len(ip), (list(ip.status), ip.messages)
    np.testing.assert_allclose(ip.tensions, cf.tensions, rtol=1e-8)
    np.testing.assert_allclose(ip.lengths, cf.lengths, rtol=1e-8)
    for name in ("s0", "F1", "M"):
        np.testing.assert_allclose(getattr(ip, name), getattr(cf, name), rtol=1e-8,
                                   atol=_ipopt_floor(mech, name), err_msg=name)


#: The elastica's curvature is the linear one times (1 + s'^2)^(-3/2) = 1 - 3/2 s'^2 + ..., with
#: |s'| <= tan(theta_p) along the spring: the two models part at second order in the bend.
SECOND_ORDER = 1.5


@PROPERTY
@given(a=radius_a, b=radius_b, tp=theta_p, m=mass, h=com_height)
def test_elastica__tends_to_linear_at_second_order__small_bends(a, b, tp, m, h):
    mech = MECH.replace(base_radius=a, platform_radius=b)
    args = dict(mass=m, com_height=h)
    el = neckopt.solve_poses(mech, 0.3, [tp, tp / 2], model="elastica", method="newton", **args)
    lin = neckopt.solve_poses(mech, 0.3, [tp, tp / 2], model="linear", **args)
    assert list(el.status) == list(lin.status) == ["solved"] * 2
    bound = SECOND_ORDER * math.tan(tp) ** 2 + 1e-12
    for name in ("s0", "F1", "M"):
        el_v, lin_v = getattr(el, name), getattr(lin, name)
        assert np.all(np.abs(el_v - lin_v) <= bound * np.abs(lin_v) + _ipopt_floor(mech, name)), name
    assert np.all(np.abs(el.tensions - lin.tensions) <= bound * np.abs(lin.tensions))
    if tp >= 1 * DEG:       # well above round-off: halving the bend quarters the gap
        gap = np.abs(el.s0 - lin.s0) / lin.s0
        assert 3.5 <= gap[0] / gap[1] <= 4.5, gap


#: A stiff spring at t0 = l0 / 2 whose load F2 = K (l0 - t0) comes within 0.2 % of the critical
#: load 4 pi^2 beta / t0^2 at K = 35800 N/m (the prototype's 4153 N/m is far from it).
NEAR_BUCKLING_T0 = 0.0508


@PROPERTY
@given(rate=st.floats(30000.0, 35800.0), drawn=poses)
def test_closed_form__equals_ipopt_where_both_succeed__near_the_buckling_limit(rate, drawn):
    mech = MECH.replace(spring=dataclasses.replace(MECH.spring, rate=rate), t0=NEAR_BUCKLING_T0)
    cf = _batch(mech, drawn, "linear", "closed-form")
    ip = _batch(mech, drawn, "linear", "ipopt")
    both = cf.success & ip.success
    np.testing.assert_allclose(ip.s0[both], cf.s0[both], rtol=1e-8, atol=_ipopt_floor(mech, "s0"))
    np.testing.assert_allclose(ip.tensions[both], cf.tensions[both], rtol=1e-8)


# --- general layouts (SPEC 5) -------------------------------------------------------------------

def _layout_angles(draw_gaps):
    """Cable angles from positive gaps that close the circle, none of 180 deg or more (a layout
    the cables can hold in every bending direction, as config validation requires)."""
    gaps = np.asarray(draw_gaps, dtype=float)
    gaps = 2 * math.pi * gaps / gaps.sum()
    return tuple(np.cumsum(gaps) - gaps[0])


@st.composite
def general_layouts(draw):
    n = draw(st.integers(3, 6))
    gaps = draw(st.lists(st.floats(0.5, 1.5), min_size=n, max_size=n))
    alpha = _layout_angles(gaps)
    if max(np.diff(np.r_[alpha, alpha[0] + 2 * math.pi])) >= 0.95 * math.pi:
        alpha = tuple(2 * math.pi * np.arange(n) / n)
    turn = draw(st.floats(-10 * DEG, 10 * DEG))
    a, b = draw(radius_a), draw(radius_b)
    return MECH.replace(cable_angles=alpha, platform_angles=tuple(x + turn for x in alpha),
                        base_radius=a, platform_radius=b)


def general_balance_residual(mech, ts, tp, t0, m, h, sol):
    """(1')-(2') of SPEC 5 in numpy from a returned Solution: max abs of the six components."""
    e_s = np.array([math.cos(ts), math.sin(ts), 0.0])
    omega = np.array([-math.sin(ts), math.cos(ts), 0.0])
    e_z = np.array([0.0, 0.0, 1.0])
    W = _skew(omega)
    c, s = math.cos(sol.twist), math.sin(sol.twist)
    R = (np.eye(3) + math.sin(tp) * W + (1 - math.cos(tp)) * W @ W) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p = sol.s0 * e_s + sol.s_perp * omega + t0 * e_z
    alpha, gamma = np.array(mech.cable_angles), np.array(mech.platform_angles)
    A = mech.base_radius * np.vstack([np.cos(alpha), np.sin(alpha), 0 * alpha])
    arms = R @ (mech.platform_radius * np.vstack([np.cos(gamma), np.sin(gamma), 0 * gamma]))
    V = A - arms - p[:, None]
    pulls = V / np.linalg.norm(V, axis=0) * np.asarray(sol.tensions)
    weight = np.array([0.0, 0.0, -m * mech.gravity])
    force = pulls.sum(axis=1) + weight - (sol.F1 * e_s + sol.F_perp * omega - sol.F2 * e_z)
    moment = (np.cross(arms.T, pulls.T).sum(axis=0) + np.cross(R @ (h * e_z), weight)
              - (sol.M * omega - sol.M_perp * e_s + sol.M_z * e_z))
    return float(np.abs(np.r_[force, moment]).max())


@settings(PROPERTY, max_examples=15)     # each layout compiles its own Newton kernel
@given(mech=general_layouts(), pose=st.tuples(theta_s, theta_p, mass, com_height))
def test_general_layouts__balance_residual_below_1e_9__recomputed_in_numpy(mech, pose):
    ts, tp, m, h = pose
    sol = neckopt.solve(mech, ts, tp, mass=m, com_height=h)
    assert sol.status == "solved", sol.message
    assert sol.residual <= RESIDUAL_MAX
    assert general_balance_residual(mech, ts, tp, mech.t0, m, h, sol) <= RESIDUAL_MAX
    assert len(sol.tensions) == mech.n_cables
