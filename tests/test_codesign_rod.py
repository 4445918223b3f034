"""Co-design with the rod (issue 14), on three cables, on the paper's layout under its planar
distribution and (the blocks) on six: the rod's pose blocks with the spring symbolic against the
production rod and limits.py, exact derivatives, the optimum judged by the production rod and an
independent search, and what is not offered refused (the six-cable co-designs:
test_codesign_rod_six.py)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import neckopt
from conftest import (ROOT, bending_from_rows, design_x, judged, neighbours, rod_min_max_meets_the_straight_bound,
                      slot_jacobians_match_differences, spine_rows_3d)
from neckopt import api, codesign, codesign_pose, formulation, limits, statics
from neckopt.config import InputError

#: Kept at the config's value where a test scales the design (free_length: t0 < l0 must hold).
KEPT = ("active_coils", "free_length")
POSES = ((0.7, math.radians(18)), (2.0, math.radians(12)), (4.1, math.radians(20)))


@pytest.fixture(scope="module")
def tri():
    return neckopt.load_config(ROOT / "configs" / "tri120_codesign.yaml")


@pytest.fixture(scope="module")
def paper():
    return neckopt.load_config(ROOT / "configs" / "gao2012_codesign.yaml")


@pytest.fixture(scope="module")
def tri_rod_optimum(tri):
    """The min-average T_max co-design under the rod (the general quadrature's 32 x 8 nodes)."""
    res = codesign.codesign(tri, "average", "max", model="rod")
    assert res.success, res.message
    return res


@pytest.fixture(scope="module")
def paper_rod_optimum(paper):
    """The prototype's min-average T_max co-design under the rod (the 16 x 16 quadrature)."""
    res = codesign.codesign(paper, "average", "max", model="rod")
    assert res.success, res.message
    return res


def _rod_block(mech):
    return (codesign_pose.paper_rod_block(mech) if mech.is_paper_layout else codesign_pose.general_block(mech, "rod"))[0]


@pytest.mark.parametrize("layout", ["tri", "paper", "hex6"])
@pytest.mark.parametrize("scale", [1.0, 0.8])
def test_block__solved__is_the_production_rod_and_its_limits(request, layout, scale):
    """At the config's design and at a smaller one (radii, wire and coil radius x 0.8: another
    spring by the formulas), each pose's rod block (three cables: the general rod's; the paper's
    layout: its planar distribution's reduction) started from the linear solution solves its
    equations; its tensions, offset, twist and tip wrench are the production rod's (general.py's
    residual, the spring as numbers; on the paper's layout distribution._planar_rod's), and the
    margins its rows imply are limits.margins' (the same Hermite points, refined between them):
    clearance to 3 um, stress and coil gap (the rod's own local compression) to 1e-4 relative."""
    tri = request.getfixturevalue(layout)
    sp_, x0 = design_x(tri, scale, kept=KEPT)
    node, _, slot, spine, glob, pairs, init = codesign._slot_functions(tri, sp_, "minmax", "max", "rod")
    values = sp_.values(x0 * np.array([codesign.SCALE[n] for n in sp_.free]))
    at = codesign.mechanism_of(tri, values, True)
    sp, lim = at.spring, tri.limits
    ts, tp = (np.array(v) for v in zip(*POSES))
    sols = statics.solve_poses(at, ts, tp, model="rod")
    assert sols.success.all()
    marg = sols.margins
    F, M, p = limits.tip_wrench(sols)
    block = _rod_block(tri)
    K, l0, h0, beta0, C0 = codesign.spring_constants(sp, values, False)
    n = at.n_cables
    S = tri.rod_nodes * limits.rod_substeps(tri.rod_nodes) + 1
    M_ref = float(tri.spring.rate * (tri.spring.free_length - tri.t0)) * tri.t0
    free = np.zeros(init.size1_in(2))              # no cable pinned at a limit: within them here
    for k, (s_, p_) in enumerate(POSES):
        w = np.array(init(x0, [s_, p_, 1.0], free)).ravel()
        q7 = [s_, p_, at.t0, *tri.payload.nominal, at.base_radius, at.platform_radius]
        eqs, T, px, py, psi, F_tip, M_tip, _ = (np.array(v).ravel() for v in
                                                block(w, q7, [K, l0, beta0, C0], *([free] if block.n_in() > 3 else [])))
        assert np.abs(eqs).max() < 1e-10
        np.testing.assert_allclose(T, sols.tensions[k], rtol=1e-9)
        np.testing.assert_allclose([px[0], py[0]], p[k, :2], rtol=1e-8, atol=1e-12)
        assert psi[0] == pytest.approx(sols.out_of_plane("twist")[k], rel=1e-8, abs=1e-12)
        np.testing.assert_allclose(F_tip, F[k], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(M_tip, M[k], rtol=1e-8, atol=1e-11)
        rows = np.array(spine(x0, [s_, p_, 1.0], w, free)[0]).ravel()
        assert len(rows) == (n + 4) * S
        clearance, tau, gap_rows = spine_rows_3d(rows, n, S, sp, lim, M_ref)
        assert clearance == pytest.approx(marg.clearance[k], abs=3e-6)
        assert sp.max_shear_stress - tau == pytest.approx(marg.shear_stress[k], rel=1e-4)
        bound, square = gap_rows[:S], gap_rows[S:]
        bend = bending_from_rows(bound, square, M_ref)
        # the bound B = beta0 (lambda - d / h0 - allowance) / r gives back the local compression
        lam = bound * M_ref * sp.coil_radius / beta0 + sp.wire_diameter / h0 + codesign_pose.STRESS_ALLOWANCE
        assert np.ptp(lam) > 1e-5                      # the rod's compression varies along it
        gap = h0 * (lam - sp.coil_radius * bend / beta0) - sp.wire_diameter
        assert gap.min() == pytest.approx(marg.coil_gap[k], rel=1e-4)


@pytest.mark.parametrize("layout", ["tri", "paper"])
def test_node_tensions_from_the_block_alone_are_the_slot_s(request, layout):
    """The objective node takes its tensions from the block's unknowns alone (codesign_pose.tensions:
    no rod integration), the slots from the whole state (the block's call): the same numbers, here
    off the block's solution."""
    mech = request.getfixturevalue(layout)
    sp_, x0 = design_x(mech, 1.02, kept=KEPT)
    node, _, slot, _, _, _, init = codesign._slot_functions(mech, sp_, "minmax", "max", "rod")
    rng = np.random.default_rng(5)
    for ts, tp in POSES:
        q = np.array([ts, tp, 1.0])
        w = np.array(init(x0, q, [])).ravel() * (1 + 0.05 * rng.normal(size=node.size1_in(3)))
        T_node = 10 * np.array(node(x0, q, 0.0, w)[1]).ravel()
        T_slot = 10 * np.array(slot(x0, q, 0.0, w, [])[0]).ravel()[:mech.n_cables]
        np.testing.assert_allclose(T_node, T_slot, rtol=1e-12, atol=1e-12 * np.abs(T_slot).max())


@pytest.mark.parametrize("layout, size, n_pairs", [("tri", 9 + 3, 3), ("paper", 6, 6), ("hex6", 9 + 6 + 12, 15)])
def test_constraint_jacobian_matches_finite_differences(request, layout, size, n_pairs):
    """Every row's derivatives in the design x and the rod block w by central differences (the
    block perturbed off its solution: any point will do)."""
    mech = request.getfixturevalue(layout)
    sp_, x0 = design_x(mech, 1.02, kept=KEPT)
    fns = codesign._slot_functions(mech, sp_, "minmax", "max", "rod")
    q = np.array([0.9, math.radians(17), 1.0])
    qc = np.r_[q, np.eye(n_pairs)[1], 0.3, 0.7]
    # A KKT block's second cable pinned at 1.5 N (the rows' derivatives with a pinned set).
    n = mech.n_cables
    pinned = np.r_[-np.eye(n)[1], 1.5 * np.eye(n)[1]] if fns[6].size1_in(2) else np.zeros(0)
    w0 = np.array(fns[6](x0, q, pinned)).ravel() * 1.01
    assert len(w0) == codesign_pose.block_size(mech, "rod") == size
    slot_jacobians_match_differences(fns, x0, w0, q, qc, pinned)


@pytest.mark.parametrize("layout", ["tri", "paper"])
def test_rod_codesign__judged_by_the_production_rod__no_feasible_neighbour_better(request, layout):
    """Spring and anchors free, the min-average T_max under the rod (three cables; the paper's
    layout under its planar distribution): the optimum meets every limit on the check grid, its
    value is the production rod's quadrature at its design (1e-9), the linear co-design's design
    judged by the rod is no better, and random feasible neighbours (within the bounds) are no
    better."""
    tri, res = request.getfixturevalue(layout), request.getfixturevalue(f"{layout}_rod_optimum")
    assert res.model == "rod" and res.objective == "average"
    value, ok = judged(tri, res.variables)
    assert ok and value == pytest.approx(res.value, rel=1e-9)
    assert res.limits["binding_limits"] == []
    linear = codesign.codesign(tri, "average", "max")
    assert linear.success
    assert judged(tri, linear.variables)[0] >= res.value * (1 - 1e-9)
    rng = np.random.default_rng(11)
    tried = 0
    for v in neighbours(tri, codesign.space(tri), res.variables, rng, 8):
        value, ok = judged(tri, v)
        if ok:
            tried += 1
            assert value >= res.value * (1 - 1e-9)
    assert tried >= 3


@pytest.mark.parametrize("layout, measure", [("tri", "max"), ("paper", "max"), ("paper", "sum")])
def test_rod_min_max__set_by_the_straight_spring__meets_its_lower_bound(request, layout, measure):
    """Under the rod, bending relieves the spring's compression: at these co-designs the worst pose
    is near the straight spring, and the rod's min-max meets its lower bound by hand there
    (conftest.rod_min_max_meets_the_straight_bound; at the straight pose the symmetric layouts'
    tensions are equal; six cables: test_codesign_rod_six.py)."""
    mech = request.getfixturevalue(layout)
    rod_min_max_meets_the_straight_bound(mech, codesign.codesign(mech, "minmax", measure, model="rod"), measure)


def test_the_rod_s_min_max_starts_from_its_min_average_where_its_blocks_are_kkt(hex6, tri, paper, monkeypatch):
    """codesign._base: the elastica's and the rod's NLPs start from the linear co-design of the
    same objective and measure, but the rod's min-max on the general KKT blocks (six cables) from
    the rod's min-average of the same measure (the linear's optimum is not feasible under the rod
    there: test_codesign_rod_six.py). A start that did not succeed, or of another co-design
    space, is refused in one line."""
    calls = []
    monkeypatch.setattr(codesign, "codesign", lambda mech, objective, measure, rounds, model="linear", progress=None:
                        calls.append((mech.name, objective, measure, model)))
    for mech in (hex6, tri, paper):
        for objective in codesign.OBJECTIVES:
            codesign._base(mech, objective, "sum", 20, "rod")
        codesign._base(mech, "minmax", "max", 20, "elastica")
    assert calls == [("hex60_codesign", "average", "sum", "rod"), ("hex60_codesign", "average", "sum", "linear"),
                     ("hex60_codesign", "minmax", "max", "linear")] + [
                        (m.name, o, meas, "linear") for m in (tri, paper)
                        for o, meas in (("minmax", "sum"), ("average", "sum"), ("minmax", "max"))]
    monkeypatch.undo()
    failed = codesign.CodesignResult("minmax", "max", {}, codesign.space(tri).free, math.nan, math.nan, {},
                                     "failed", "", 0, 0, 0.0)
    with pytest.raises(InputError, match="start_from: expected a successful co-design of tri120_codesign"):
        codesign.codesign(tri, "minmax", "max", model="rod", start_from=failed)
    with pytest.raises(InputError, match="with the free variables"):
        codesign.codesign(tri, "minmax", "max", start_from=dataclasses.replace(failed, status="solved", free=()))


def test_the_paper_path_s_scan_refuses_the_rod(paper):
    """design.scan maps the paper's closed-form and elastica path; given the rod it solved the
    elastica silently (formulation.tensions' fallthrough, now a ValueError): one line instead."""
    with pytest.raises(InputError, match="model 'rod': the scan maps the paper's path"):
        api.design_scan(paper, "average", "max", "rod", 3)
    with pytest.raises(ValueError, match="no spine 'rod'"):
        formulation.tensions(paper, "rod", [0.1], [0.2], 0.05, 0.0, 0.06, 0.05)
