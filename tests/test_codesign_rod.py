"""Co-design with the rod on a layout other than the paper's (issue 14): the rod's pose blocks with
the spring symbolic against the production rod and limits.py, exact derivatives, the optimum
judged by the production rod and an independent search, and the paper's layout refused."""
from __future__ import annotations

import math

import numpy as np
import pytest

import neckopt
from conftest import (ROOT, bending_from_rows, design_x, neighbours, slot_jacobians_match_differences,
                      spine_rows_3d)
from neckopt import api, codesign, codesign_pose, limits, statics
from neckopt.config import InputError
from neckopt.design import general_average_value, general_check_grid, general_kind

#: Kept at the config's value where a test scales the design (free_length: t0 < l0 must hold).
KEPT = ("active_coils", "free_length")
POSES = ((0.7, math.radians(18)), (2.0, math.radians(12)), (4.1, math.radians(20)))


@pytest.fixture(scope="module")
def tri():
    return neckopt.load_config(ROOT / "configs" / "tri120_codesign.yaml")


@pytest.fixture(scope="module")
def tri_rod_optimum(tri):
    """The min-average T_max co-design under the rod (the general quadrature's 32 x 8 nodes)."""
    res = codesign.codesign(tri, "average", "max", model="rod")
    assert res.success, res.message
    return res


@pytest.mark.parametrize("scale", [1.0, 0.8])
def test_block__solved__is_the_production_rod_and_its_limits(tri, scale):
    """At the config's design and at a smaller one (radii, wire and coil radius x 0.8: another
    spring by the formulas), each pose's rod block started from the linear block's solution
    solves its equations; its tensions, offset, twist and tip wrench are the production rod's
    (general.py's residual, the spring as numbers), and the margins its rows imply are
    limits.margins' (the same Hermite points, refined between them): clearance to 3 um, stress and
    coil gap (the rod's own local compression) to 1e-4 relative."""
    sp_, x0 = design_x(tri, scale, kept=KEPT)
    node, slot, spine, glob, pairs, init = codesign._slot_functions(tri, sp_, "minmax", "max", "rod")
    values = sp_.values(x0 * np.array([codesign.SCALE[n] for n in sp_.free]))
    at = codesign.mechanism_of(tri, values, True)
    sp, lim = at.spring, tri.limits
    ts, tp = (np.array(v) for v in zip(*POSES))
    sols = statics.solve_poses(at, ts, tp, model="rod")
    assert sols.success.all()
    marg = sols.margins
    F, M, p = limits.tip_wrench(sols)
    block = codesign_pose.general_block(tri, "rod")[0]
    K, l0, h0, beta0, C0 = codesign.spring_constants(sp, values, False)
    n = at.n_cables
    S = tri.rod_nodes * limits.rod_substeps(tri.rod_nodes) + 1
    M_ref = float(tri.spring.rate * (tri.spring.free_length - tri.t0)) * tri.t0
    for k, (s_, p_) in enumerate(POSES):
        w = np.array(init(x0, [s_, p_, 1.0])).ravel()
        q7 = [s_, p_, at.t0, *tri.payload.nominal, at.base_radius, at.platform_radius]
        eqs, T, px, py, psi, F_tip, M_tip, _ = (np.array(v).ravel() for v in block(w, q7, [K, l0, beta0, C0]))
        assert np.abs(eqs).max() < 1e-10
        np.testing.assert_allclose(T, sols.tensions[k], rtol=1e-9)
        np.testing.assert_allclose([px[0], py[0]], p[k, :2], rtol=1e-8, atol=1e-12)
        assert psi[0] == pytest.approx(sols.out_of_plane("twist")[k], rel=1e-8, abs=1e-12)
        np.testing.assert_allclose(F_tip, F[k], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(M_tip, M[k], rtol=1e-8, atol=1e-11)
        rows = np.array(spine(x0, [s_, p_, 1.0], w)[0]).ravel()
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


def test_constraint_jacobian_matches_finite_differences(tri):
    """Every row's derivatives in the design x and the rod block w by central differences (the
    block perturbed off its solution: any point will do)."""
    sp_, x0 = design_x(tri, 1.02, kept=KEPT)
    fns = codesign._slot_functions(tri, sp_, "minmax", "max", "rod")
    q = np.array([0.9, math.radians(17), 1.0])
    qc = np.r_[q, np.eye(3)[1], 0.3, 0.7]
    w0 = np.array(fns[5](x0, q)).ravel() * 1.01
    assert len(w0) == codesign_pose.block_size(tri, "rod") == 9 + 3
    slot_jacobians_match_differences(fns, x0, w0, q, qc)


def _judged(mech, values):
    """An independent evaluation by the production rod: the general check grid solved, the limits
    by limits.margins, the pose-free limits by hand, the average T_max by Newton at the general
    quadrature's nodes (design.general_average_value). Returns (value, feasible)."""
    at = codesign.mechanism_of(mech, values, True)
    sp = at.spring
    s = statics.solve_poses(at, *general_check_grid(at), model="rod")
    F2 = sp.rate * (sp.free_length - at.t0)
    index = 2 * sp.coil_radius / sp.wire_diameter
    ok = (s.success.all() and s.feasible.all() and F2 >= mech.min_compression * (1 - 1e-9)
          and 4 * math.pi ** 2 * sp.beta0 / (sp.free_length * at.t0) >= mech.limits.buckling_margin * F2
          and mech.spring_index_bounds[0] <= index <= mech.spring_index_bounds[1])
    kind = general_kind(at, "rod", None)[1]
    return float(general_average_value(at, "max", "rod", kind, [at.base_radius], [at.platform_radius])[0]), bool(ok)


def test_three_cable_rod_codesign__judged_by_the_production_rod__no_feasible_neighbour_better(
        tri, tri_rod_optimum):
    """Three cables, spring and anchors free, the min-average T_max under the rod: the optimum
    meets every limit on the check grid, its value is the production rod's quadrature at its
    design (1e-9), the linear co-design's design judged by the rod is no better, and random
    feasible neighbours (within the bounds) are no better."""
    res = tri_rod_optimum
    assert res.model == "rod" and res.objective == "average"
    value, ok = _judged(tri, res.variables)
    assert ok and value == pytest.approx(res.value, rel=1e-9)
    assert res.limits["binding_limits"] == []
    linear = codesign.codesign(tri, "average", "max")
    assert linear.success
    assert _judged(tri, linear.variables)[0] >= res.value * (1 - 1e-9)
    rng = np.random.default_rng(11)
    tried = 0
    for v in neighbours(tri, codesign.space(tri), res.variables, rng, 8):
        value, ok = _judged(tri, v)
        if ok:
            tried += 1
            assert value >= res.value * (1 - 1e-9)
    assert tried >= 3


def test_rod_on_the_paper_layout__and_its_min_max__are_refused(tri):
    """The paper's layout runs under the planar distribution, whose rod block with the spring
    symbolic is not built; the rod's min-max did not converge (codesign.ROD_MINMAX): one line
    before any computation, by the API and the CLI's check."""
    paper = neckopt.load_config(ROOT / "configs" / "gao2012_codesign.yaml")
    with pytest.raises(InputError, match="model 'rod' on the paper's layout.*not built"):
        codesign.codesign(paper, "average", "max", model="rod")
    with pytest.raises(InputError, match="not built"):
        api.codesign_check(paper, "rod", None)
    for measure in ("max", "sum"):
        with pytest.raises(InputError, match="'minmax' with model 'rod': not offered.*use objective 'average'"):
            codesign.codesign(tri, "minmax", measure, model="rod")
    api.codesign_check(tri, "rod", None, "average", "sum")
