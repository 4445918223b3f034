"""Co-design of layouts other than the paper's (issue 14): the general linear spine's pose blocks
(three cables square, six under the min-norm KKT) against the production solve and limits.py,
exact derivatives, and the optima against design.py's general design and an independent search."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import neckopt
from conftest import (ROOT, bending_from_rows, codesign_config, design_x, judged, layout_angles, neighbours,
                      slot_jacobians_match_differences, spine_rows_3d)
from neckopt import codesign, codesign_pose, limits, statics
from neckopt.config import InputError
from neckopt.design import (design, general_check_grid, general_kind, general_minmax_value, general_tensions,
                            limits_at)


LAYOUTS = ("tri120", "hex60")


def _codesign_config(tmp_path_factory, layout: str, geometry=None, **limits_):
    """configs/gao2012_codesign.yaml (spring, limits, bounds) on the layout of configs/<layout>.yaml
    (or on `geometry`'s keys)."""
    return codesign_config(tmp_path_factory, f"{layout}_codesign",
                           geometry or {"cable_angles_deg": layout_angles(layout)}, **limits_)


@pytest.fixture(scope="module", params=LAYOUTS)
def mech(request, tmp_path_factory):
    return _codesign_config(tmp_path_factory, request.param)


@pytest.fixture(scope="module")
def tri(tmp_path_factory):
    """The shipped configs/tri120_codesign.yaml: gao2012_codesign.yaml on tri120's layout."""
    shipped = neckopt.load_config(ROOT / "configs" / "tri120_codesign.yaml")
    assert shipped.replace(name="", source="") == _codesign_config(tmp_path_factory, "tri120").replace(name="", source="")
    return shipped


@pytest.fixture(scope="module")
def tri_optimum(tri):
    res = codesign.codesign(tri, "minmax", "max")
    assert res.success, res.message
    return res


#: The shipped six-cable co-design config.
HEX = neckopt.load_config(ROOT / "configs" / "hex60_codesign.yaml")


POSES = ((0.7, math.radians(18)), (2.0, math.radians(12)), (4.1, math.radians(20)))


def test_block__solved__is_the_production_solve_and_its_limits(mech):
    """At the config's design (its spring by the formulas), each pose's block started by Newton
    solves its equations; its tensions are the production solve's (three cables: the unique
    ones; six: the min-norm, whose limits do not bind here), and the margins its rows imply are
    limits.margins' (an independent numpy construction of the 3D centreline, refined between
    its samples): clearance to the rows' spacing error, stress and coil gap to 1e-4 relative."""
    _block_against_production(mech)


def test_block_on_a_skewed_four_cable_layout_with_radius_lists(tmp_path_factory):
    """The same on four cables at uneven angles, the platform anchors turned 20 deg against the
    base's (a twist of degrees) and a radius per base anchor (scaled by their mean)."""
    skew = _codesign_config(tmp_path_factory, "skew4", geometry={
        "cable_angles_deg": [80, 170, 260, 350], "platform_angles_deg": [100, 190, 280, 10],
        "base_radius": [0.06, 0.055, 0.06, 0.065]})
    assert not skew.is_paper_layout and skew.n_cables == 4
    twist = _block_against_production(skew)
    assert np.abs(twist).max() > math.radians(1)


def _block_against_production(mech):
    """The block test's checks at POSES; returns the production twist there."""
    sp_, x0 = design_x(mech)
    node, _, slot, spine, glob, pairs, init = codesign._slot_functions(mech, sp_, "minmax", "max")
    values = sp_.values(x0 * np.array([codesign.SCALE[n] for n in sp_.free]))
    at = codesign.mechanism_of(mech, values, True)
    sp, lim = at.spring, mech.limits
    ts, tp = (np.array(v) for v in zip(*POSES))
    sols = statics.solve_poses(at, ts, tp)
    assert sols.success.all() and sols.feasible.all()
    marg = sols.margins
    block = codesign_pose.general_block(mech)[0]
    K, l0, h0, beta0, C0 = codesign.spring_constants(sp, values, False)
    S = codesign_pose.SAMPLES + 1
    M_ref = float(mech.spring.rate * (mech.spring.free_length - mech.t0)) * mech.t0
    free = np.zeros(block.size1_in(3))              # no cable pinned at a limit: within them here
    for k, (s_, p_) in enumerate(POSES):
        w = np.array(init(x0, [s_, p_, 1.0], free)).ravel()
        q7 = [s_, p_, at.t0, *mech.payload.nominal, at.base_radius, at.platform_radius]
        eqs, T = (np.array(v).ravel() for v in block(w, q7, [K, l0, beta0, C0], free)[:2])
        assert np.abs(eqs).max() < 1e-10
        np.testing.assert_allclose(T, sols.tensions[k], rtol=1e-9)
        rows = np.array(spine(x0, [s_, p_, 1.0], w, free)[0]).ravel()
        n = at.n_cables
        clearance, tau, gap_rows = spine_rows_3d(rows, n, S, sp, lim, M_ref)
        assert clearance == pytest.approx(marg.clearance[k], abs=3e-6)
        assert sp.max_shear_stress - tau == pytest.approx(marg.shear_stress[k], rel=1e-4)
        # the coil gap's bound is one row: the linear spine's compression is uniform along it
        assert len(rows) == (n + 3) * S + 1
        bend = bending_from_rows(gap_rows[0], gap_rows[1:], M_ref)
        gap = h0 * (at.t0 / l0 - sp.coil_radius * bend / beta0) - sp.wire_diameter
        assert gap.min() == pytest.approx(marg.coil_gap[k], rel=1e-4)
    return sols.out_of_plane("twist")


def test_pinned_block_is_the_bounded_min_norm(tmp_path_factory):
    """hex60's limits tightened (tension_min 9 N, tension_max 15 N) so that they bind from 15 deg
    of bend: where the production's bounded min-norm (distribution.limited_solve) pins cables at a
    limit, the KKT block with those pinned sets (codesign.pinned_sets) solved from its start
    holds the same tensions, so does an independent bounded least sum T^2 (scipy's SLSQP on
    general.py's residual), and the pinned cables' multipliers have the sign of an optimum."""
    from scipy.optimize import minimize
    import casadi as ca
    from neckopt import general
    hexa = _codesign_config(tmp_path_factory, "hex60", tension_min=9.0, tension_max=15.0)
    sp_, x0 = design_x(hexa)
    init = codesign._slot_functions(hexa, sp_, "minmax", "max")[6]
    block = codesign_pose.general_block(hexa)[0]
    values = sp_.values(x0 * np.array([codesign.SCALE[n] for n in sp_.free]))
    at = codesign.mechanism_of(hexa, values, True)
    K, l0, _, beta0, C0 = codesign.spring_constants(at.spring, values, False)
    ts, tp = np.linspace(0.0, math.pi / 3, 5), np.full(5, math.radians(16))
    sols = statics.solve_poses(at, ts, tp)
    assert sols.success.all() and sols.feasible.all()
    pinned = codesign.pinned_sets(at, "linear", np.array([ts, tp]), block.size1_in(3))
    side, n = pinned[:6], at.n_cables
    assert (side < 0).any() and (side > 0).any()       # both limits bind here
    gm = general.build_general(at, "linear")
    Z, Q = ca.SX.sym("z", gm.nz), ca.SX.sym("q", 7)
    g = ca.Function("g", [Z, Q], [gm.residual(Z, Q), ca.jacobian(gm.residual(Z, Q), Z)])
    ts_ = gm.tension_scale()
    for k in range(len(ts)):
        q7 = [ts[k], tp[k], at.t0, *hexa.payload.nominal, at.base_radius, at.platform_radius]
        w = np.array(init(x0, [ts[k], tp[k], 1.0], pinned[:, k])).ravel()
        eqs, T = (np.array(v).ravel() for v in block(w, q7, [K, l0, beta0, C0], pinned[:, k])[:2])
        assert np.abs(eqs).max() < 1e-10
        np.testing.assert_allclose(T, sols.tensions[k], rtol=0, atol=1e-7)
        np.testing.assert_array_equal(T[side[:, k] < 0], 9.0)
        np.testing.assert_array_equal(T[side[:, k] > 0], 15.0)
        ref = minimize(lambda z: 0.5 * np.sum(z[gm.t_slice] ** 2), w[:gm.nz],
                       jac=lambda z: np.r_[np.zeros(gm.nz - n), z[gm.t_slice]], method="SLSQP",
                       bounds=[(None, None)] * (gm.nz - n) + [(9.0 / ts_, 15.0 / ts_)] * n,
                       constraints={"type": "eq", "fun": lambda z: np.array(g(z, q7)[0]).ravel(),
                                    "jac": lambda z: np.array(g(z, q7)[1])},
                       options={"ftol": 1e-15, "maxiter": 500})
        assert ref.success, ref.message
        np.testing.assert_allclose(ref.x[gm.t_slice] * ts_, T, rtol=0, atol=1e-6)
        # nu = (grad f + J^T lambda)_T at the block's solution: >= 0 at tension_min, <= 0 at tension_max
        lam = w[gm.nz:]
        stat = w[gm.t_slice] + (np.array(g(w[:gm.nz], q7)[1]).T @ lam)[gm.t_slice]
        assert (stat[side[:, k] < 0] > 0).all() and (stat[side[:, k] > 0] < 0).all()


def test_constraint_jacobian_matches_finite_differences(mech):
    """Every row's derivatives in the design x and the block w by central differences (the block
    perturbed off its solution: any point will do)."""
    sp_, x0 = design_x(mech, 1.02)
    fns = codesign._slot_functions(mech, sp_, "minmax", "max")
    init = fns[6]
    q = np.array([0.9, math.radians(17), 1.0])
    n_pairs = len(codesign_pose.pairs(mech.n_cables))
    qc = np.r_[q, np.eye(n_pairs)[1], 0.3, 0.7]
    n = mech.n_cables
    # A KKT block's second cable pinned at 1.5 N (the rows' derivatives with a pinned set; any
    # point will do for them too).
    pinned = np.r_[-np.eye(n)[1], 1.5 * np.eye(n)[1]] if n > 3 else np.zeros(0)
    w0 = np.array(init(x0, q, pinned)).ravel() * 1.01
    assert len(w0) == codesign_pose.block_size(mech, "linear") == 3 + n + (6 if n > 3 else 0)
    slot_jacobians_match_differences(fns, x0, w0, q, qc, pinned)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("objective", ["minmax", "average"])
def test_anchors_only_is_the_general_radii_design(layout, objective):
    """With the config's spring and no spring limit, the co-design is design.py's general design
    over (a, b) -- its own NLP over the Newton systems, from its own starts: the two codes agree,
    also from the config's start alone (the co-design's second start is design.py's answer).
    min-max T_sum has its optimum inside the box in a, the average T_max at the box's corner."""
    mech = neckopt.load_config(ROOT / "configs" / f"{layout}.yaml")
    measure = "sum" if objective == "minmax" else "max"
    ref = design(mech, objective, measure)
    lo, hi = mech.base_radius_bounds
    if objective == "minmax":
        assert lo + 1e-3 < ref.a < hi - 1e-3
    else:
        assert ref.a == pytest.approx(hi) and ref.b == pytest.approx(mech.platform_radius_bounds[1])
    for res in (codesign.codesign(mech, objective, measure),
                codesign._codesign(mech, objective, measure, 20, "linear", codesign.start_values(mech))):
        assert res.success, res.message
        assert res.value == pytest.approx(ref.value, rel=1e-6)
        assert res.variables["base_radius"] == pytest.approx(ref.a, abs=2e-6)
        assert res.variables["platform_radius"] == pytest.approx(ref.b, abs=2e-6)


def _minmax_max(at) -> float:
    """design.py's general min-max of T_max at the design `at` (its check grid and local search)."""
    kind = general_kind(at, "linear", None)[1]
    return general_minmax_value(at, "max", "linear", kind, at.base_radius, at.platform_radius)


def _feasible(mech, values):
    """An independent evaluation: the production solve on the general check grid, the limits by
    limits.margins, the pose-free limits by hand, the min-max by design.py's general search."""
    at = codesign.mechanism_of(mech, values, True)
    sp = at.spring
    ts, tp = general_check_grid(at)
    s = statics.solve_poses(at, ts, tp)
    F2 = sp.rate * (sp.free_length - at.t0)
    index = 2 * sp.coil_radius / sp.wire_diameter
    ok = (s.success.all() and s.feasible.all() and F2 >= mech.min_compression
          and 4 * math.pi ** 2 * sp.beta0 * at.t0 / sp.free_length / at.t0 ** 2 >= mech.limits.buckling_margin * F2
          and mech.spring_index_bounds[0] <= index <= mech.spring_index_bounds[1])
    return at, bool(ok)


def test_codesign_meets_every_limit__and_no_feasible_neighbour_is_better(tri, tri_optimum):
    """Three cables, spring and anchors free: the optimum meets every limit on the whole
    workspace (limits_at) and the check grid; random feasible perturbations (within the bounds)
    are no better by design.py's general min-max (grid and local search)."""
    opt = tri_optimum
    at, ok = _feasible(tri, opt.variables)
    assert ok
    assert opt.limits["binding_limits"] == []
    assert {"shear_stress", "min_compression"} <= set(opt.active_constraints)
    assert _minmax_max(at) == pytest.approx(opt.value, rel=1e-7)
    rng = np.random.default_rng(5)
    sp_ = codesign.space(tri)
    tried = 0
    for v in neighbours(tri, sp_, opt.variables, rng, 16):
        at, ok = _feasible(tri, v)
        if ok:
            tried += 1
            assert _minmax_max(at) >= opt.value * (1 - 1e-6)
    assert tried >= 4


def test_average_codesign_is_the_production_quadrature(tri):
    """Three cables, spring and anchors free, the average T_max (a block and a level at each of
    256 nodes): the NLP's value is the production's quadrature at its design, every limit holds."""
    from neckopt.design import general_average_value
    res = codesign.codesign(tri, "average", "max")
    assert res.success, res.message
    at = codesign.mechanism_of(tri, res.variables, True)
    kind = general_kind(at, "linear", None)[1]
    value = float(general_average_value(at, "max", "linear", kind, [at.base_radius], [at.platform_radius])[0])
    assert res.value == pytest.approx(value, rel=1e-9)
    assert res.limits["binding_limits"] == []


def test_six_cable_average_pins_cables_at_their_limit__the_production_s_value():
    """configs/hex60_codesign.yaml's min-average T_sum (linear spine, min-norm; from the config's
    design): at its optimum the production's distribution holds cables at tension_min at some of
    the quadrature's nodes (the least-norm tensions there would be negative), which the NLP's KKT
    blocks hold pinned (codesign.pinned_sets): its value is the production's quadrature at its
    design (1e-9), every limit holds, and random feasible neighbours judged by the production are
    no better."""
    res = codesign._codesign(HEX, "average", "sum", 20, "linear", codesign.start_values(HEX))
    assert res.success, res.message
    value, ok = judged(HEX, res.variables, "sum", "linear")
    assert ok and res.value == pytest.approx(value, rel=1e-9)
    assert res.limits["binding_limits"] == []
    at = codesign.mechanism_of(HEX, res.variables, True)
    s = statics.solve_poses(at, *codesign.nodes(HEX, "sum")[:2])
    pinned = np.isclose(s.tensions.min(axis=1), HEX.limits.tension_min, atol=1e-7)
    assert pinned.sum() >= 4
    free, _ = general_tensions(at, "linear", general_kind(at, "linear", None)[1], s.theta_s, s.theta_p,
                               [at.base_radius], [at.platform_radius])
    assert (free[0][pinned].min(axis=1) < HEX.limits.tension_min - 1e-6).all()     # Newton's, unbounded
    rng = np.random.default_rng(3)
    tried = 0
    for v in neighbours(HEX, codesign.space(HEX), res.variables, rng, 8):
        nv, ok = judged(HEX, v, "sum", "linear")
        if ok and math.isfinite(nv):
            tried += 1
            assert nv >= res.value * (1 - 1e-9)
    assert tried >= 4


def test_clearance_sets_the_three_cable_optimum(tmp_path_factory, tri_optimum):
    """A clearance the free optimum misses (20 mm more than its 1 mm leaves free): the co-design
    meets it at its bound (production margins) and pays for it in T_max."""
    free = tri_optimum.limits["min_limit_margins"]["clearance"]
    assert 0.005 < free < 0.019                        # the 1 mm limit, not 20 mm, holds there
    wide = _codesign_config(tmp_path_factory, "tri120", clearance=0.02)
    res = codesign.codesign(wide, "minmax", "max")
    assert res.success, res.message
    assert "clearance" in res.active_constraints
    at = codesign.mechanism_of(wide, res.variables, True)
    m = statics.solve_poses(at, *general_check_grid(at)).margins
    assert -1e-9 <= np.nanmin(m.clearance) <= 2e-5
    assert limits_at(at, "linear", None, at.base_radius, at.platform_radius)["binding_limits"] == []
    assert res.value > tri_optimum.value


def test_cable_distance_sets_the_six_cable_optimum(tmp_path_factory):
    """Six cables whose neighbours must keep 35 mm apart (with 60 deg between them, anchors at the
    30 mm bound leave about 30 mm): the co-design holds the closest pair's distance at its bound,
    by a brute-force sampling of the segments at the check grid's closest pose."""
    apart = _codesign_config(tmp_path_factory, "hex60", cable_diameter=0.035)
    res = codesign.codesign(apart, "minmax", "max")
    assert res.success, res.message
    assert "cable_distance" in res.active_constraints
    assert res.cable_cuts and all(len(c) == 4 + 15 and sum(c[2:-2]) == 1 for c in res.cable_cuts)
    at = codesign.mechanism_of(apart, res.variables, True)
    sols = statics.solve_poses(at, *general_check_grid(at))
    k = int(np.nanargmin(sols.margins.cable_distance))
    base, top = limits.anchors(at, sols, limits.tip_wrench(sols)[2])
    u = np.linspace(0.0, 1.0, 801)
    pts = base[k][:, None, :] + u[None, :, None] * (top[k] - base[k])[:, None, :]        # N x 801 x 3
    brute = min(np.linalg.norm(pts[i][:, None] - pts[j][None], axis=-1).min() for i, j in codesign_pose.pairs(6))
    assert 0.035 - 1e-7 <= brute <= 0.035 + 3 * codesign_pose.CABLE_ALLOWANCE + 1e-6


def test_other_spines_on_general_layouts_are_refused(mech):
    """The elastica (the planar graph form) where the planar distribution does not exist -- three
    cables; on six it runs (tests/test_codesign_planar.py); the rod everywhere (its min-max on six:
    tests/test_codesign_rod_six.py); an unknown spine, objective or measure everywhere, each one
    line before any computation."""
    if mech.n_cables == 3:
        with pytest.raises(InputError, match="planar distribution, which does not exist"):
            codesign.codesign(mech, "minmax", "max", model="elastica")
    else:
        codesign.check_options(mech, "elastica", None)
    for objective in (None, *codesign.OBJECTIVES):
        codesign.check_options(mech, "rod", None, objective, "max")
    with pytest.raises(InputError, match="spines"):
        codesign.codesign(mech, "minmax", "max", model="shooting")
    with pytest.raises(InputError, match="objective 'worst': expected one of minmax, average"):
        codesign.check_options(mech, "rod", None, "worst")
    with pytest.raises(InputError, match="measure 'mean': expected one of sum, max"):
        codesign.codesign(mech, "minmax", "mean", model="rod")
    with pytest.raises(InputError, match="objective None: expected one of minmax, average"):
        codesign.codesign(mech, None, "max")


def test_cli_codesigns_a_general_layout_under_its_own_distribution(capsys, tri_optimum):
    """`neckopt design` on configs/tri120_codesign.yaml: min-norm (the layout's default) runs and
    gives the API's optimum; planar, which that layout has not, is one line and exit 2."""
    import json
    from conftest import run
    config = ROOT / "configs" / "tri120_codesign.yaml"
    code, out, err = run(capsys, "design", config, "--objective", "minmax", "--measure", "max",
                         "--distribution", "min-norm", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["success"] and d["value"] == pytest.approx(tri_optimum.value, rel=1e-9)
    code, out, err = run(capsys, "design", config, "--objective", "minmax", "--measure", "max",
                         "--distribution", "planar")
    assert code == 2 and "min-norm" in err and len(err.strip().splitlines()) == 1


def test_a_failed_one_stage_is_run_again_in_two_stages(tmp_path_factory):
    """Six cables with tension_min = 5 N: IPOPT loses the one-stage NLP on its flat set of optimal
    springs (its 500 iterations, LEXICOGRAPHIC's note), and the co-design runs again in two stages.
    The answer is the tension_min = 0 optimum's: the lower limit's set of designs is within the
    other's, and that optimum's least tension (the production solve on the check grid) is above
    5 N, so it is in both -- the two optima agree to the tie-break's allowance."""
    free = codesign.codesign(_codesign_config(tmp_path_factory, "hex60"), "minmax", "max")
    mech = _codesign_config(tmp_path_factory, "hex60", tension_min=5.0)
    res = codesign.codesign(mech, "minmax", "max")
    assert free.success and res.success, (free.message, res.message)
    assert "in two stages, LEXICOGRAPHIC: the one stage failed, IPOPT: " in res.message
    for r in (free, res):
        at = codesign.mechanism_of(mech, r.variables, True)
        sols = statics.solve_poses(at, *general_check_grid(at))
        assert np.nanmin(sols.tensions) > 5.0 + 1.0
        assert limits_at(at, "linear", None, at.base_radius, at.platform_radius)["binding_limits"] == []
        assert _minmax_max(at) == pytest.approx(r.value, rel=1e-8)
    assert free.value - 1e-8 <= res.value <= free.value + codesign.TIE_BREAK + 1e-8


@dataclasses.dataclass(frozen=True)
class _Run:
    message: str
    iterations: int = 10
    seconds: float = 1.0


@pytest.mark.parametrize("model, first, rescued", [
    ("linear", "IPOPT: failed (Maximum_Iterations_Exceeded) in round 3", True),
    ("linear", "the exchange method did not settle in 20 rounds", False),
    ("elastica", "IPOPT: failed (Maximum_Iterations_Exceeded) in round 1", False)])
def test_only_the_linear_spines_ipopt_failure_is_run_again(monkeypatch, mech, model, first, rescued):
    """The rescue of a failed one stage: the linear spine's IPOPT failures only (a dispute or an
    unsettled exchange would fail again; the other spines' NLPs cost minutes), its iterations and
    seconds added, the first failure named."""
    calls = []

    def exchange(mech_, objective, measure, max_rounds, model_, start, two_stage, start_from=None, progress=None):
        calls.append(two_stage)
        return _Run("solved in two" if two_stage else first)
    monkeypatch.setattr(codesign, "_exchange", exchange)
    res = codesign._codesign(mech, "minmax", "max", 20, model, codesign.start_values(mech))
    assert calls == ([False, True] if rescued else [False])
    if rescued:
        assert res == _Run(f"solved in two (in two stages, LEXICOGRAPHIC: the one stage failed, {first})", 20, 2.0)
    else:
        assert res == _Run(first)


def test_the_rescues_two_stage_average_caps_the_one_stages_value(mech):
    """The rescue's min-average (its NLP with the cap row, _Problem.cap_row, otherwise only the
    elastica's): from the config's start, its first stage is the one stage's average of T_max
    (to 1e-8 N), its second within TIE_BREAK of it, at no more wire volume than the one stage's
    tie-broken design."""
    start = codesign.start_values(mech)
    one = codesign._exchange(mech, "average", "max", 20, "linear", start, False)
    two = codesign._exchange(mech, "average", "max", 20, "linear", start, True)
    assert one.success and two.success, (one.message, two.message)
    first = float(two.message.split("(rounds 1-")[1].split(": ")[1].split(" N)")[0])
    assert first == pytest.approx(one.value, abs=1e-8)
    assert one.value - 1e-8 <= two.value <= one.value + codesign.TIE_BREAK + 1e-8
    assert codesign._wire_volume(two.variables) <= codesign._wire_volume(one.variables) * (1 + 1e-9)
    assert codesign._check(mech, codesign.space(mech), two.variables, "average", "max", "linear")[3] == pytest.approx(
        two.value, rel=1e-9)
