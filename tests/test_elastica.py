"""The elastica spine (18): collocation accuracy, agreement with the linear model, cross-method."""
import json
import math

import numpy as np
import pytest

from neckopt import solve, solve_poses
from neckopt.design import average_value, design_average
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


@pytest.mark.parametrize("ts_deg,tp_deg", [(33.0, 17.0), (101.0, 7.5), (250.0, 19.0)])
def test_solve_json__matches_independent_shooting(capsys, ts_deg, tp_deg):
    # Held-out poses against scipy's DOP853 shooting of (18) at rtol 1e-12 (baselines.py).
    from neckopt import baselines, load_config
    from neckopt.cli import main
    from conftest import PROTOTYPE
    assert main(["solve", str(PROTOTYPE), "--theta-s", str(ts_deg), "--theta-p", str(tp_deg),
                 "--model", "elastica", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    mech = load_config(PROTOTYPE)
    s0, F1, M, S, delta = baselines.elastica_inplane(mech, np.array([tp_deg * DEG]), mech.t0, rtol=1e-12)
    T, _, _ = baselines.grid_tensions(mech, np.array([ts_deg * DEG]), np.array([tp_deg * DEG]), mech.t0,
                                      s0, F1, M, S, delta)
    for key, ref in (("s0", s0[0]), ("F1", F1[0]), ("M", M[0])):
        assert d[key] == pytest.approx(ref, rel=1e-8)
    np.testing.assert_allclose(d["tensions"], T[0, 0], rtol=1e-8)
    assert d["residual"] <= 1e-9


def test_simultaneous_design__optimum_is_the_nested_objective_minimum(mech):
    # The simultaneous NLP (spring collocated inside) must give the value that the batched Newton
    # solves give at its optimum, and no neighbouring design may do better.
    nodes = (6, 6)
    res = design_average(mech, "sum", "elastica", starts=((0.05, 0.06),), nodes=nodes)
    assert res.status == "solved"
    assert average_value(mech, "sum", "elastica", [res.a], [res.b], nodes)[0] == pytest.approx(res.value, rel=1e-9)
    lo, hi = mech.base_radius_bounds
    for da, db in ((1e-3, 0), (-1e-3, 0), (0, 1e-3), (0, -1e-3)):
        a, b = min(max(res.a + da, lo), hi), min(max(res.b + db, lo), hi)
        assert average_value(mech, "sum", "elastica", [a], [b], nodes)[0] >= res.value * (1 - 1e-12)


def test_validation__observed_orders(mech):
    from neckopt import validation
    mesh = validation.mesh_convergence(mech, mesh=(6, 8, 10, 12), poses_deg=(15.0,))
    errors = [r["s0"] for r in mesh["rows"]]
    assert all(b < a / 5 for a, b in zip(errors, errors[1:]))
    small = validation.small_angles(mech)
    assert small["log_slope_small_angles"]["s0"] == pytest.approx(2.0, abs=0.05)
    assert small["log_slope_small_angles"]["M"] == pytest.approx(2.0, abs=0.05)
