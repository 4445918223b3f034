"""The elastica spine (18): collocation accuracy, agreement with the linear model, cross-method."""
import math

import numpy as np
import pytest

from neckopt import solve, solve_poses
from neckopt.model import build_elastica

DEG = math.pi / 180


def test_newton_and_ipopt__agree(mech):
    ts = np.array([0.0, 0.4, math.pi / 2, 3.0])
    nw = solve_poses(mech, ts, 18 * DEG, model="elastica", method="newton")
    ip = solve_poses(mech, ts, 18 * DEG, model="elastica", method="ipopt")
    assert set(nw.status) == {"solved"} == set(ip.status)
    assert max(nw.residual.max(), ip.residual.max()) <= 1e-9
    np.testing.assert_allclose(ip.tensions, nw.tensions, rtol=1e-8)
    np.testing.assert_allclose(ip.s0, nw.s0, rtol=1e-8)


def test_collocation__satisfies_18_between_nodes(mech):
    s = solve(mech, 0.3, 20 * DEG, model="elastica")
    # spine_residual is |(18)| at the midpoints between nodes, N m; the moments are ~0.5 N m.
    assert s.spine_residual <= 1e-8


def test_mesh_refinement__converges_spectrally(mech):
    ref = build_elastica(mech, 40).inplane(20 * DEG, mech.t0, 0.05, 0.0, 0.06, 0.05)
    errors = []
    for n in (6, 8, 10, 12):
        out = build_elastica(mech, n).inplane(20 * DEG, mech.t0, 0.05, 0.0, 0.06, 0.05)
        errors.append(abs(float(out[0]) - float(ref[0])) / float(ref[0]))
    assert all(b < a / 5 for a, b in zip(errors, errors[1:]))    # faster than any fixed order here
    assert errors[-1] < 1e-7


def test_elastica__approaches_linear_as_bend_vanishes(mech):
    diffs = []
    for tp in (8 * DEG, 4 * DEG, 2 * DEG, 1 * DEG):
        lin = solve(mech, 0.3, tp)
        ela = solve(mech, 0.3, tp, model="elastica", method="newton")
        diffs.append(abs(ela.s0 - lin.s0) / lin.s0)
    ratios = [a / b for a, b in zip(diffs, diffs[1:])]
    assert all(r == pytest.approx(4.0, rel=0.05) for r in ratios)      # relative difference O(theta_p^2)


def test_elastica_at_20_deg__differs_from_linear_as_expected(mech):
    lin, ela = solve(mech, 0.3, 20 * DEG), solve(mech, 0.3, 20 * DEG, model="elastica")
    assert (lin.s0 - ela.s0) / lin.s0 == pytest.approx(0.029, abs=0.005)
    assert (lin.M - ela.M) / lin.M == pytest.approx(0.084, abs=0.01)
