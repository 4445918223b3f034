"""Optimal radii (a, b) for any layout (SPEC 5): the general model's tensions embedded in the NLPs."""
import json
import math

import casadi as ca
import numpy as np
import pytest

from neckopt import distribution as dist
from neckopt import solve_poses
from neckopt.config import InputError, Limits, Study, load_config
from neckopt.design import (_SCALE, GENERAL_NODES, design, design_files, general_average_value,
                            general_check_grid, general_nodes, general_problem, general_tensions, rotation_order,
                            run_design_study)

from conftest import ROOT

#: An upper tension limit that the unlimited min-average T_sum optimum of tri120 breaks (~38 N).
TRI_LIMITS = Limits(0.0, 33.0)


@pytest.fixture(scope="module")
def tri():
    return load_config(ROOT / "configs/tri120.yaml")


@pytest.fixture(scope="module")
def hex60():
    return load_config(ROOT / "configs/hex60.yaml")


def _tensions(mech, a, b, ts, tp, distribution=None):
    """Tensions (K x N) at the design (a, b) by the public batch solve."""
    sols = solve_poses(mech.replace(base_radius=a, platform_radius=b), ts, tp, distribution=distribution)
    assert (np.asarray(sols.status) == "solved").all()
    return sols.tensions


def _brute(mech, designs, ts, tp):
    """Tensions (D x K x N) at many designs by the solve behind solve_poses (distribution.solve_rows,
    the config's default distribution) with the radii in the poses: one compiled kernel for all."""
    m, h = mech.payload.nominal
    K = len(ts)
    q = np.column_stack([np.tile(ts, len(designs)), np.tile(tp, len(designs)), np.full(K * len(designs), mech.t0),
                         np.full(K * len(designs), m), np.full(K * len(designs), h),
                         np.repeat([d[0] for d in designs], K), np.repeat([d[1] for d in designs], K)])
    rows, ok, _ = dist.solve_rows(mech, "linear", dist.default_distribution(mech), q)
    assert ok.all()
    return rows.field("T").reshape(len(designs), K, -1)


def _designs(mech, n=7):
    """Centres of an n x n partition of the design box: on none of design()'s scans (n x n, 11 x 11)."""
    (a0, a1), (b0, b1) = mech.base_radius_bounds, mech.platform_radius_bounds
    u = (np.arange(n) + 0.5) / n
    return [(a0 + x * (a1 - a0), b0 + y * (b1 - b0)) for x in u for y in u]


def _within(mech, T, tol=1e-6):
    upper = math.inf if mech.limits.tension_max is None else mech.limits.tension_max
    return bool((T >= mech.limits.tension_min - tol).all() and (T <= upper + tol).all())


def test_rotation_order__of_the_shipped_layouts_and_a_broken_one(tri, hex60):
    assert rotation_order(tri) == 3 and rotation_order(hex60) == 6
    assert rotation_order(load_config(ROOT / "configs/gao2012.yaml")) == 4
    assert rotation_order(tri.replace(cable_angles=(math.pi / 2, math.radians(200), math.radians(330)))) == 1
    assert rotation_order(tri.replace(base_radii=(0.05, 0.06, 0.07), base_radius=0.06)) == 1


def test_tri120_average_sum__beats_brute_force_and_keeps_limits_at_every_node(tri):
    mech = tri.replace(limits=TRI_LIMITS)
    res = design(mech, "average", "sum")
    assert res.status == "solved" and res.distribution == "min-norm"
    ts, tp, w = general_nodes(mech, *GENERAL_NODES["sum"])
    T = _tensions(mech, res.a, res.b, ts, tp)
    assert _within(mech, T) and T.max() == pytest.approx(TRI_LIMITS.tension_max, abs=1e-6)   # the limit binds
    assert float(T.sum(axis=1) @ w) == pytest.approx(res.value, rel=1e-9)
    brute = [float(Tb.sum(axis=1) @ w) for Tb in _brute(mech, _designs(mech), ts, tp) if _within(mech, Tb)]
    assert brute and res.value <= min(brute) * (1 + 1e-9)
    # The limit costs something: the unlimited optimum lies outside it.
    free = design(tri, "average", "sum")
    assert free.value < res.value and not _within(mech, _tensions(tri, free.a, free.b, ts, tp))


def test_tri120_minmax_max__beats_brute_force_and_holds_over_the_full_circle(tri):
    mech = tri.replace(limits=TRI_LIMITS)
    res = design(mech, "minmax", "max")
    assert res.status == "solved" and res.max_confirmed_by == "local search"
    assert res.certified_max <= res.value * (1 + 1e-6)
    cts, ctp = general_check_grid(mech)
    assert _within(mech, _tensions(mech, res.a, res.b, cts, ctp))
    # The check grid spans one period (120 deg); a finer grid over the whole circle, off the check
    # grid, finds no larger T_max at the optimum, and no design of the brute-force grid does better.
    TS, TP = np.meshgrid(np.linspace(0, 2 * np.pi, 181), mech.theta_p_max * np.linspace(0.05, 1, 20))
    T = _tensions(mech, res.a, res.b, TS.ravel(), TP.ravel())
    assert T.max() <= res.value * (1 + 1e-6)
    brute = _brute(mech, _designs(mech, 5), TS.ravel(), TP.ravel())
    assert res.value <= min(Tb.max() for Tb in brute if _within(mech, Tb)) * (1 + 1e-9)


@pytest.mark.parametrize("irregular", [False, True])
def test_general_quadrature__converged_against_a_fine_rule(tri, irregular):
    # T_sum is smooth: 8 x 8 nodes to 1e-9. T_max has kinks (the largest tension changes cable):
    # the default nodes within 2e-4 of a 512 x 24 rule. The irregular layout has no symmetry
    # (one period = the full circle).
    mech = tri.replace(cable_angles=(math.pi / 2, math.radians(200), math.radians(330))) if irregular else tri
    for measure, rtol in (("sum", 1e-9), ("max", 2e-4)):
        for a, b in ((0.06, 0.05), (0.03, 0.03)):
            fine = general_average_value(mech, measure, "linear", "square", [a], [b], nodes=(512, 24))[0]
            assert general_average_value(mech, measure, "linear", "square", [a], [b])[0] == pytest.approx(fine, rel=rtol)


@pytest.mark.parametrize("config,kind", [("tri120", "square"), ("hex60", "kkt")])
def test_average_gradient__matches_finite_differences(config, kind):
    # The reduced gradient of the NLP (its objective through the embedded equations, by the
    # implicit function theorem) against central differences of Newton's solves at the nodes.
    mech = load_config(ROOT / f"configs/{config}.yaml")
    ts, tp, w = general_nodes(mech, *GENERAL_NODES["sum"])
    K = len(ts)
    prob = general_problem(mech, "linear", kind, "average", "sum", K)
    ab = np.array([0.055, 0.045])
    _, W = general_tensions(mech, "linear", kind, ts, tp, [ab[0]], [ab[1]])
    x = ca.MX.sym("x", 2 + W.size)
    p = np.concatenate([ts, tp, w, np.ones(K)])
    f, g = prob.fg(x, p)
    eq = g[:K * prob.nw]
    fx, Jx = ca.Function("d", [x], [ca.gradient(f, x), ca.jacobian(eq, x)])(np.r_[ab / _SCALE, W.ravel()])
    fx, Jx = np.array(fx).ravel(), np.array(Jx)
    dW = -np.linalg.solve(Jx[:, 2:], Jx[:, :2])
    exact = (fx[:2] + fx[2:] @ dW) / _SCALE
    h = 1e-6
    fd = [(general_average_value(mech, "sum", "linear", kind, [(ab + h * e)[0]], [(ab + h * e)[1]])[0]
           - general_average_value(mech, "sum", "linear", kind, [(ab - h * e)[0]], [(ab - h * e)[1]])[0]) / (2 * h)
          for e in np.eye(2)]
    np.testing.assert_allclose(exact, fd, rtol=1e-5)


def test_hex60_average_sum__min_norm_beats_brute_force_and_period_is_exact(hex60):
    res = design(hex60, "average", "sum")
    assert res.status == "solved" and res.distribution == "min-norm" and res.rotation_order == 6
    ts, tp, w = general_nodes(hex60, *GENERAL_NODES["sum"])
    brute = _brute(hex60, _designs(hex60), ts, tp).sum(axis=2) @ w
    assert res.value <= brute.min() * (1 + 1e-9)
    # One 60-degree period of trapezoid nodes gives the full circle's average (72 nodes).
    T = _tensions(hex60, res.a, res.b, ts, tp, "min-norm")
    s = 2 * np.pi * np.arange(72) / 72
    P, S = np.meshgrid(tp[::GENERAL_NODES["sum"][0]], s, indexing="ij")
    full = _tensions(hex60, res.a, res.b, S.ravel(), P.ravel(), "min-norm").sum(axis=1).reshape(P.shape).mean(axis=1)
    wp = w.reshape(GENERAL_NODES["sum"][1], -1).sum(axis=1)
    assert float(full @ wp) == pytest.approx(float(T.sum(axis=1) @ w), rel=1e-10)
    # The embedded tensions are the min-norm ones: the value is Newton's at the optimum.
    assert float(T.sum(axis=1) @ w) == pytest.approx(res.value, rel=1e-9)


def test_paper_layout__default_path_unchanged():
    mech = load_config(ROOT / "configs/gao2012.yaml")
    res = design(mech, "average", "sum")
    record = json.load(open(ROOT / "results/design_average_sum_start1/summary.json"))
    assert res.distribution is None and "distribution" not in res.to_dict()
    assert set(record) - {"success"} <= set(res.to_dict())
    assert res.value == pytest.approx(record["value"], rel=1e-10)
    assert (res.a, res.b) == pytest.approx((record["a"], record["b"]), abs=1e-6)


@pytest.mark.parametrize("objective, measure", [("average", "sum"), ("minmax", "max")])
def test_turned_four_cables__planar_design_is_the_papers(objective, measure):
    """The paper's layout turned by 25 deg under `planar` (the paper's (13) turned, its NLP blocks the
    planar system's square Newton system) has the paper's optimum: the designs average and maximise
    over the whole circle of theta_s. Under min-norm the min-max optimum is another one."""
    paper = load_config(ROOT / "configs/gao2012.yaml")
    turned = paper.replace(cable_angles=tuple(a + math.radians(25) for a in paper.cable_angles),
                           platform_angles=tuple(a + math.radians(25) for a in paper.cable_angles))
    want = design(paper, objective, measure)
    got = design(turned, objective, measure, distribution="planar")
    assert got.status == "solved" and got.distribution == "planar"
    assert got.value == pytest.approx(want.value, rel=1e-9)
    assert (got.a, got.b) == pytest.approx((want.a, want.b), abs=1e-6)
    if objective == "minmax":
        other = design(turned, objective, measure, distribution="min-norm")
        assert other.status == "solved" and other.value > got.value * 1.05


def test_turned_four_cables__planar_min_max_sum__within_the_exchange_tolerance():
    """Min-max T_sum has a flat valley: the general exchange stops when its local search's maximum
    at the design is within 1e-6 of the NLP's level, so the value may sit that far below the
    continuous maximum (here 9e-7), which certified_max reports, equal to the paper path's."""
    paper = load_config(ROOT / "configs/gao2012.yaml")
    turned = paper.replace(cable_angles=tuple(a + math.radians(25) for a in paper.cable_angles),
                           platform_angles=tuple(a + math.radians(25) for a in paper.cable_angles))
    want = design(paper, "minmax", "sum")
    got = design(turned, "minmax", "sum", distribution="planar")
    assert got.status == "solved" and got.value <= got.certified_max <= got.value * (1 + 1e-6)
    assert got.certified_max == pytest.approx(want.value, rel=1e-9)


def test_design_general__centered_distribution_refused(hex60):
    with pytest.raises(InputError, match="min-norm"):
        design(hex60.replace(limits=Limits(0.0, 30.0)), "average", "sum", distribution="centered")


def test_design_study__failure_reported_and_summary_has_success(tri, tmp_path):
    mech = tri.replace(limits=Limits(40.0, None))       # three tensions >= 40 N cannot carry ~69 N
    study = Study(tmp_path / "s.yaml", "design", ROOT / "configs/tri120.yaml", tmp_path / "out", "linear",
                  (("measure", "sum"), ("objective", "minmax"), ("surface_grid", 6)))
    failures = []
    run_design_study(study, mech, quiet=True, failures=failures)
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    assert summary["success"] is False and summary["status"] != "solved"
    assert len(failures) == 1 and "minmax/sum" in failures[0]
    files = design_files(design(tri, "average", "sum"), tri)
    assert json.loads(files["summary.json"])["success"] is True
