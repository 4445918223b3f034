"""Optimal cable placement: gradients, brute force, limits, study files."""
import json

import casadi as ca
import numpy as np
import pytest

from neckopt import solve_poses
from neckopt.cli import main
from neckopt.config import Limits
from neckopt.design import (average_objective, average_problem, average_value, design, minmax_objective,
                            quadrature, tensions_at)

from conftest import ROOT


def test_average_gradient__matches_finite_differences(mech):
    # The NLP's exact gradient (in its scaled variables a/1 cm, b/1 cm) against central
    # differences of the batched objective evaluation.
    g = average_objective(mech, "sum")
    from neckopt.formulation import physics_values
    f = average_problem(mech, "sum").objective
    x = ca.MX.sym("x", 2)
    p = np.array([0.055, 0.045])
    exact = np.array(ca.Function("grad", [x], [ca.gradient(f(x, physics_values(mech)), x)])(p / 0.01)).ravel() / 0.01
    h = 1e-6
    fd = [(g(p + h * e) - g(p - h * e)) / (2 * h) for e in np.eye(2)]
    np.testing.assert_allclose(exact, fd, rtol=1e-5)


@pytest.mark.parametrize("measure", ["sum", "max"])
def test_average_quadrature__converged_and_matches_full_circle(mech, measure):
    coarse = float(average_objective(mech, measure, nodes=(8, 8))([0.06, 0.05]))
    fine = float(average_objective(mech, measure, nodes=(24, 24))([0.06, 0.05]))
    assert coarse == pytest.approx(fine, rel=1e-9)
    # The symmetry reduction: the full circle by the periodic trapezoid rule gives the same average.
    _, tp, w = quadrature(mech, 1, 24)
    ts = 2 * np.pi * np.arange(240) / 240
    TS, TP = np.meshgrid(ts, tp, indexing="ij")
    T = solve_poses(mech.replace(base_radius=0.06, platform_radius=0.05), TS.ravel(), TP.ravel()).tensions
    v = (T.sum(1) if measure == "sum" else T.max(1)).reshape(TS.shape).mean(axis=0)
    assert float(v @ (w / w.sum())) == pytest.approx(fine, rel=1e-5)   # max has kinks: O(h^2) in theta_s


def _independent_grid(mech, objective, measure, n=13):
    """g(a, b) at the centres of an n x n partition of the design box: none of these points is
    on the scans design() takes its start from (6 x 6, 11 x 11) or reports (41 x 41)."""
    (a0, a1), (b0, b1) = mech.base_radius_bounds, mech.platform_radius_bounds
    u = (np.arange(n) + 0.5) / n
    A, B = np.meshgrid(a0 + u * (a1 - a0), b0 + u * (b1 - b0), indexing="ij")
    if objective == "average":
        return average_value(mech, measure, "linear", A.ravel(), B.ravel())
    return np.array([minmax_objective(mech, measure, "linear", a, b) for a, b in zip(A.ravel(), B.ravel())])


@pytest.mark.parametrize("objective,measure", [("average", "sum"), ("average", "max"),
                                               ("minmax", "sum"), ("minmax", "max")])
def test_optimum__beats_an_independent_brute_force_grid(mech, objective, measure):
    res = design(mech, objective, measure)
    assert res.status == "solved"
    G = _independent_grid(mech, objective, measure)
    assert res.value <= G.min() * (1 + 1e-9)
    lo, hi = mech.base_radius_bounds
    assert lo - 1e-12 <= res.a <= hi + 1e-12 and lo - 1e-12 <= res.b <= hi + 1e-12
    if objective == "minmax":
        # The exchange method's z is the local search's continuous maximum at its optimum, and the
        # interval branch and bound proves the maximum is no larger (to EXCHANGE_RTOL).
        assert res.certified_max <= res.value * (1 + 1e-6)
        assert minmax_objective(mech, measure, "linear", res.a, res.b) == pytest.approx(res.value, rel=1e-6)
        cert = res.to_dict()["max_certificate"]
        assert res.to_dict()["max_confirmed_by"] == "interval branch and bound" and cert["proved"]
        assert res.certified_max <= cert["upper_bound"] <= res.value * (1 + 1e-6)


def test_minmax_elastica__max_confirmed_by_local_search_only(mech):
    from neckopt.design import _max_certificate
    cert = _max_certificate(mech, "max", "elastica", 0.06, 0.05, 25.0)
    assert not cert["proved"] and "elastica" in cert["reason"]


def test_optimum__respects_tension_limits_at_every_checked_pose(mech):
    limited = mech.replace(limits=Limits(12.0, None))
    res = design(limited, "minmax", "sum")
    assert res.status == "solved"
    ts, tp = np.meshgrid(np.linspace(0, 2 * np.pi, 73), np.linspace(0.01, mech.theta_p_max, 20))
    T = solve_poses(limited.replace(base_radius=res.a, platform_radius=res.b), ts.ravel(), tp.ravel()).tensions
    assert T.min() >= 12.0 - 1e-6
    free = design(mech, "minmax", "sum")
    assert res.value >= free.value - 1e-9        # a constraint never helps


def test_design_cli__json_fields(capsys):
    assert main(["design", str(ROOT / "configs/gao2012.yaml"), "--objective", "minmax", "--measure", "max",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("a", "b", "value", "objective", "measure", "status", "iterations"):
        assert key in d
    assert d["a"] == pytest.approx(d["b"], abs=1e-6)       # this optimum lies on a = b


def test_study_file__round_trip(tmp_path, capsys):
    study = tmp_path / "study.yaml"
    study.write_text(f"problem: design\nconfig: {ROOT / 'configs/gao2012.yaml'}\noutput: out\n"
                     "settings: {objective: minmax, measure: sum, start: [0.05, 0.06], surface_grid: 3}\n")
    assert main(["run", str(study)]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["objective"] == "minmax" and summary["starts"][0]["start"] == [0.05, 0.06]
    assert (tmp_path / "out" / "surface.png").exists() and "paper beside ours" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.parametrize("text,expect", [
    ("problem: desing\n", "problem = 'desing'"),
    ("problem: design\nconfig: x.yaml\noutput: o\nsettings: {objectiv: average}\n", "settings.objectiv"),
    ("problem: design\noutput: o\n", "missing key 'config'"),
])
def test_bad_study_file__exits_2(tmp_path, capsys, text, expect):
    study = tmp_path / "s.yaml"
    study.write_text(text)
    assert main(["run", str(study)]) == 2
    err = capsys.readouterr().err
    assert expect in err and err.count("\n") == 1


def test_unreachable_tension_floor__reported_infeasible(mech):
    res = design(mech.replace(limits=Limits(15.0, None)), "minmax", "sum")
    assert res.status.startswith("failed") and "Infeasible" in res.status


def test_average_T_max_across_the_kink__converged_to_1e_6(mech):
    # At a = b = 0.08 cable 1 overtakes cable 4 inside the reduced domain: max(T1, T4) has a kink,
    # the rule converges algebraically, and 16 x 16 must still be within 1e-6 of a fine rule.
    value = {n: average_value(mech, "max", "linear", [0.08], [0.08], (n, n))[0] for n in (16, 64)}
    assert value[16] == pytest.approx(value[64], rel=1e-6)
    T = tensions_at(mech, "linear", *quadrature(mech, 16, 16)[:2], [0.08], [0.08])[0]
    assert (T[:, 0] > T[:, 3] + 1e-3).any()          # the kink is really there


def test_minmax_nlps__one_compiled_set_for_every_spring_and_height(mech):
    # The linear min-max NLPs take the spring's numbers and t0 as parameters: another spring and
    # height build and compile nothing, and the optimum is that mechanism's (its epigraph level is
    # the largest tension the production solve finds at the check grid, at the optimum's radii).
    import dataclasses
    from neckopt import cache, design as design_mod
    from neckopt.statics import solve_grid
    design_mod.design_minmax(mech, "max")
    other = mech.replace(spring=dataclasses.replace(mech.spring, rate=3500.0, free_length=0.1), t0=0.0855)
    built = design_mod._epigraph_nlp.cache_info().currsize, design_mod._worst_pose_nlp.cache_info().currsize
    before = cache.compiles()
    res = design_mod.design_minmax(other, "max")
    assert cache.compiles() == before
    assert (design_mod._epigraph_nlp.cache_info().currsize, design_mod._worst_pose_nlp.cache_info().currsize) == built
    assert res.status == "solved"
    cts, ctp = design_mod._check_axes(other)
    grid = solve_grid(other.replace(base_radius=res.a, platform_radius=res.b), cts, ctp)
    assert grid.success.all()
    assert abs(np.nanmax(grid.tensions) - res.value) <= 1e-6 * res.value
    assert abs(res.value - design_mod.design_minmax(mech, "max").value) > 0.1   # another mechanism's answer


@pytest.mark.parametrize("general", [False, True], ids=["paper", "general"])
def test_minmax__a_worst_pose_held_already__fails_instead_of_solving(mech, monkeypatch, general):
    """Where the local search's worst pose is one the epigraph holds already yet above its level
    (the epigraph's model and the production solve disagreeing there), the exchange cannot go on:
    every start fails with that reason, none is returned solved, and the value is not taken."""
    from neckopt import design as dz
    held = (0.0, mech.theta_p_max)
    if general:
        monkeypatch.setattr(dz, "_general_worst", lambda *a, **k: (1e3, *held))
        runs, _ = dz.general_design_minmax(mech, "max", "linear", dz.general_kind(mech, "linear", None)[1],
                                           [(0.05, 0.06)])
        statuses = [r[3] for r in runs]
    else:
        monkeypatch.setattr(dz, "_continuous_max", lambda *a, **k: (1e3, *held))
        res = design(mech, "minmax", "max")
        assert res.status == dz.HELD_DISPUTE
        statuses = [r[3] for r in res.starts]
    assert statuses and all(s == dz.HELD_DISPUTE for s in statuses)


def test_held_poses__matched_within_the_tolerance_in_order_once():
    from neckopt.design import HELD_ATOL, is_held, unheld
    held = [(0.1, 0.2)]
    assert is_held((0.1 + HELD_ATOL / 2, 0.2 - HELD_ATOL / 2), held)
    assert not is_held((0.1 + 2 * HELD_ATOL, 0.2), held)
    assert unheld([(0.3, 0.2), (0.1, 0.2), (0.3, 0.2 + 1e-12), (0.0, 0.0)], held) == [(0.3, 0.2), (0.0, 0.0)]


def test_minmax__an_exchange_out_of_rounds_is_failed_not_solved(mech):
    """One round does not settle the paper's min-max T_max (its optimum needs two): the level of
    that round lies below the true min-max, so the result must not be called solved."""
    from neckopt.design import design_minmax
    short, full = design_minmax(mech, "max", max_rounds=1), design_minmax(mech, "max")
    assert full.status == "solved" and full.exchange_rounds == 2
    assert short.status == "failed (the exchange did not settle in 1 rounds)"
    assert short.value < full.value * (1 - 1e-4)          # what "solved" would have claimed
