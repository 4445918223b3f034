"""Co-design with the elastica on layouts other than the paper's where the planar distribution
exists (issue 14): the planar elastica's pose blocks with the spring symbolic against the
production planar elastica and limits.py, exact derivatives, the optima judged by the production
elastica and an independent search, and the paper's mechanism turned against the paper's path."""
from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

import neckopt
from conftest import (ROOT, codesign_config, design_x, layout_angles, neighbours,
                      slot_jacobians_match_differences)
from neckopt import api, codesign, codesign_pose, statics
from neckopt.config import InputError
from neckopt.design import general_check_grid, general_kind, general_minmax_value

CONFIG = ROOT / "configs" / "gao2012_codesign.yaml"
POSES = ((0.7, math.radians(18)), (2.0, math.radians(12)), (4.1, math.radians(20)))
#: The paper's layout turned by this much (degrees): the same mechanism, on the general path.
TURN = 30.0


@pytest.fixture(autouse=True, scope="module")
def _casadi_vm():
    """The CasADi VM: every design the co-design checks has a spring of its own, and compiling the
    planar elastica's Newton kernels for each takes longer than the VM's whole check."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NECKOPT_JIT", "0")
        yield


@pytest.fixture(scope="module")
def hexa(tmp_path_factory):
    """The shipped configs/hex60_codesign.yaml: gao2012_codesign.yaml on hex60's layout."""
    shipped = neckopt.load_config(ROOT / "configs" / "hex60_codesign.yaml")
    made = codesign_config(tmp_path_factory, "hex60_codesign", {"cable_angles_deg": layout_angles("hex60")})
    assert shipped.replace(source="") == made.replace(source="")
    return shipped


@pytest.fixture(scope="module")
def turned(tmp_path_factory):
    mech = codesign_config(tmp_path_factory, "turned4_codesign",
                           {"cable_angles_deg": [90 + TURN, 180 + TURN, 270 + TURN, TURN]})
    assert not mech.is_paper_layout
    return mech


@pytest.fixture(scope="module")
def hex_optimum(hexa, tmp_path_factory):
    """The six-cable elastica co-design as the command line runs it (`neckopt design
    configs/hex60_codesign.yaml --model elastica --out DIR`): its codesign.json."""
    from neckopt.cli import main
    out = tmp_path_factory.mktemp("hex60_codesign") / "out"
    assert main(["design", str(ROOT / "configs" / "hex60_codesign.yaml"), "--objective", "minmax",
                 "--measure", "max", "--model", "elastica", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["codesign.json"]
    res = json.loads((out / "codesign.json").read_text())
    assert res["success"], res["message"]
    return res


@pytest.mark.parametrize("which", ["hexa", "turned"])
def test_block__solved__is_the_production_planar_elastica_and_its_limits(which, request):
    """At the config's design (its spring by the formulas), each pose's block started by Newton
    solves its equations; its tensions, offset and loads are the production planar elastica's (six
    cables: the least sum T^2; four: the square system), and the margins its rows imply are
    limits.margins' (the production centreline from the nodes, refined between its samples)."""
    mech = request.getfixturevalue(which)
    sp_, x0 = design_x(mech)
    node, _, slot, spine, glob, pairs, init = codesign._slot_functions(mech, sp_, "minmax", "max", "elastica")
    values = sp_.values(x0 * np.array([codesign.SCALE[n] for n in sp_.free]))
    at = codesign.mechanism_of(mech, values, True)
    sp, lim = at.spring, mech.limits
    ts, tp = (np.array(v) for v in zip(*POSES))
    sols = statics.solve_poses(at, ts, tp, model="elastica")
    assert sols.success.all() and sols.feasible.all()
    marg = sols.margins
    block = codesign_pose.planar_elastica_block(mech)[0]
    K, l0, h0, beta0, _ = codesign.spring_constants(sp, values, False)
    S, n = codesign_pose.SAMPLES + 1, at.n_cables
    for k, (s_, p_) in enumerate(POSES):
        w = np.array(init(x0, [s_, p_, 1.0], [])).ravel()
        q7 = [s_, p_, at.t0, *mech.payload.nominal, at.base_radius, at.platform_radius]
        eqs, T, s0, F1, M = (np.array(v).ravel() for v in block(w, q7, [K, l0, beta0])[:5])
        assert np.abs(eqs).max() < 1e-10
        np.testing.assert_allclose(T, sols.tensions[k], rtol=1e-9)
        assert s0[0] == pytest.approx(sols.s0[k], rel=1e-9)
        assert F1[0] == pytest.approx(sols.F1[k], rel=1e-9) and M[0] == pytest.approx(sols.M[k], rel=1e-9)
        rows = np.array(spine(x0, [s_, p_, 1.0], w, [])[0]).ravel()
        assert len(rows) == n * S + 4 * S + 1               # clearance; stress and gap per side; branch
        need = sp.coil_radius + sp.wire_diameter / 2 + lim.clearance + codesign_pose.CLEARANCE_ALLOWANCE
        clearance = need * np.sqrt(rows[:n * S].min() + 1) - need + codesign_pose.CLEARANCE_ALLOWANCE
        assert clearance == pytest.approx(marg.clearance[k], abs=3e-6)
        side = rows[n * S:(n + 4) * S].reshape(2, 2, S)   # (sign, (stress, gap), point)
        tau = (1 - codesign_pose.STRESS_ALLOWANCE - side[:, 0]) * sp.max_shear_stress
        assert sp.max_shear_stress - tau.max() == pytest.approx(marg.shear_stress[k], rel=1e-4)
        assert ((side[:, 1] + codesign_pose.STRESS_ALLOWANCE) * h0).min() == pytest.approx(marg.coil_gap[k], rel=1e-4)


def test_turned_four_cables_block__the_paper_block_turned(turned, tmp_path_factory):
    """The paper's layout turned by TURN: the general planar elastica block at theta_s is the
    paper's elastica block at theta_s - TURN (same offset, loads and tensions), an independent
    code path (model.parametric's in-plane balance, not general.balance)."""
    paper = neckopt.load_config(CONFIG)
    sp = paper.spring
    spr = [sp.rate, sp.free_length, sp.beta0]
    gen_block, gen_start, _ = codesign_pose.planar_elastica_block(turned)
    pap_block, pap_start = codesign_pose._elastica_block(*codesign_pose._elastica_args(paper))
    w, p = ca.SX.sym("w", pap_block.size1_in(0)), ca.SX.sym("p", 10)
    rf = ca.rootfinder("rf", "newton", ca.Function("g", [w, p], [pap_block(w, p[:7], p[7:])[0]]), {"abstol": 1e-14})
    for s_, p_ in POSES:
        q_gen = [s_, p_, paper.t0, *paper.payload.nominal, paper.base_radius, paper.platform_radius]
        q_pap = [s_ - math.radians(TURN), *q_gen[1:]]
        eg, Tg, s0g, F1g, Mg = (np.array(v).ravel() for v in gen_block(gen_start(q_gen, spr), q_gen, spr)[:5])
        wp = rf(pap_start(q_pap, spr), ca.vertcat(*q_pap, *spr))
        ep, Tp, s0p, F1p, Mp = (np.array(v).ravel() for v in pap_block(wp, q_pap, spr)[:5])
        assert np.abs(eg).max() < 1e-10 and np.abs(ep).max() < 1e-10
        np.testing.assert_allclose([s0g[0], F1g[0], Mg[0]], [s0p[0], F1p[0], Mp[0]], rtol=1e-9)
        np.testing.assert_allclose(Tg, Tp, rtol=1e-9)



def test_constraint_jacobian_matches_finite_differences(hexa):
    """Every row's derivatives in the design x and the block w (zeta and the KKT multipliers) by
    central differences (the block perturbed off its solution: any point will do)."""
    sp_, x0 = design_x(hexa)
    x0 = x0 * 1.02
    fns = codesign._slot_functions(hexa, sp_, "minmax", "max", "elastica")
    init = fns[6]
    q = np.array([0.9, math.radians(17), 1.0])
    n_pairs = len(codesign_pose.pairs(hexa.n_cables))
    qc = np.r_[q, np.eye(n_pairs)[1], 0.3, 0.7]
    w0 = np.array(init(x0, q, [])).ravel() * 1.01
    nz = hexa.elastica_nodes + 4 + hexa.n_cables
    assert len(w0) == codesign_pose.block_size(hexa, "elastica") == nz + hexa.elastica_nodes + 8
    slot_jacobians_match_differences(fns, x0, w0, q, qc)


def _judged(mech, values):
    """An independent evaluation by the production planar elastica: the general check grid solved,
    the limits by limits.margins, the pose-free limits by hand, the min-max by design.py's general
    search (grid and local search). Returns (value, feasible)."""
    at = codesign.mechanism_of(mech, values, True)
    kind = general_kind(at, "elastica", None)[1]
    return (general_minmax_value(at, "max", "elastica", kind, at.base_radius, at.platform_radius),
            _feasible(mech, at))


def _feasible(mech, at) -> bool:
    """_judged's feasibility of the designed mechanism `at`."""
    sp = at.spring
    s = statics.solve_poses(at, *general_check_grid(at), model="elastica")
    F2 = sp.rate * (sp.free_length - at.t0)
    index = 2 * sp.coil_radius / sp.wire_diameter
    ok = (s.success.all() and s.feasible.all() and (s.s0 >= 0).all() and F2 >= mech.min_compression
          and 4 * math.pi ** 2 * sp.beta0 / (sp.free_length * at.t0) >= mech.limits.buckling_margin * F2
          and mech.spring_index_bounds[0] <= index <= mech.spring_index_bounds[1])
    return bool(ok)


def test_six_cable_codesign__judged_by_the_production_elastica__no_feasible_neighbour_better(hexa, hex_optimum):
    """Six cables, spring and anchors free, min-max T_max under the planar elastica (by the
    command line, hex_optimum): the optimum meets every limit (check grid and the whole
    workspace), its value is the production elastica's min-max, and random feasible neighbours
    (within the bounds) are no better."""
    opt = hex_optimum
    assert opt["model"] == "elastica"
    value, ok = _judged(hexa, opt["variables"])
    assert ok and value == pytest.approx(opt["value"], rel=1e-7)
    assert opt["limit_margins"]["binding_limits"] == []
    assert "shear_stress" in opt["binding"]
    rng = np.random.default_rng(7)
    tried = 0
    for v in neighbours(hexa, codesign.space(hexa), opt["variables"], rng, 12):
        value, ok = _judged(hexa, v)
        if ok:
            tried += 1
            assert value >= opt["value"] * (1 - 1e-6)
    assert tried >= 4


def test_six_cable_average_tsum__the_production_planar_elastica_quadrature(hexa):
    """The min-average T_sum under the planar elastica on six cables (a KKT block at each of the
    general quadrature's nodes): its value is the production planar elastica's quadrature at its
    design (Newton at the nodes), and the design meets every limit by the production's check."""
    from neckopt.design import general_average_value
    res = codesign.codesign(hexa, "average", "sum", model="elastica")
    assert res.success, res.message
    at = codesign.mechanism_of(hexa, res.variables, True)
    kind = general_kind(at, "elastica", None)[1]
    assert kind == "planar_kkt"
    value = float(general_average_value(at, "sum", "elastica", kind, [at.base_radius], [at.platform_radius])[0])
    assert res.value == pytest.approx(value, rel=1e-9)
    assert _judged(hexa, res.variables)[1]
    assert res.limits["binding_limits"] == []


def test_six_cable_average_tmax__two_stages__the_production_quadrature__no_feasible_neighbour_better(hexa):
    """The min-average T_max under the planar elastica on six cables (a KKT block and a level at
    each quadrature node), lexicographic (codesign.LEXICOGRAPHIC): its first stage's value, then
    the least wire volume within TIE_BREAK of it. The value is the production planar elastica's
    quadrature at the design (Newton at the nodes) and within TIE_BREAK of the first stage's; the
    design meets every limit by the production's check; the linear co-design's optimum judged by
    the elastica's quadrature and random feasible neighbours are no better than the first stage."""
    import re
    from neckopt.design import general_average_value
    linear = []            # the linear co-design the elastica's starts from, kept

    def keep(*args, **kwargs):
        linear.append(codesign_linear(*args, **kwargs))
        return linear[-1]
    codesign_linear = codesign.codesign
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(codesign, "codesign", keep)
        res = codesign_linear(hexa, "average", "max", model="elastica")
    assert res.success, res.message
    assert [r.model for r in linear] == ["linear"]
    first = re.search(r"\(rounds 1-\d+(?:, IPOPT acceptable)?: ([0-9.]+) N\); then rounds? [0-9-]+: the least wire "
                      r"volume with the average of T_max within 1e-06 N of it", res.message)
    assert first, res.message
    first = float(first.group(1))

    def average(values):
        at = codesign.mechanism_of(hexa, values, True)
        kind = general_kind(at, "elastica", None)[1]
        assert kind == "planar_kkt"
        return float(general_average_value(at, "max", "elastica", kind, [at.base_radius], [at.platform_radius])[0]), at
    value, at = average(res.variables)
    assert res.value == pytest.approx(value, rel=1e-9)
    assert first - 1e-8 <= value <= first + codesign.TIE_BREAK + 1e-8
    assert _feasible(hexa, at) and res.limits["binding_limits"] == []
    assert linear[0].success and average(linear[0].variables)[0] >= first * (1 - 1e-7)
    rng = np.random.default_rng(11)
    tried = 0
    for v in neighbours(hexa, codesign.space(hexa), res.variables, rng, 6):
        value, at = average(v)
        if _feasible(hexa, at):
            tried += 1
            assert value >= first * (1 - 1e-7)
    assert tried >= 3


def test_turned_four_cables__the_paper_elastica_codesign(turned, paper_elastica_optimum):
    """The paper's mechanism turned by TURN, co-designed on the general path (its planar
    elastica block, check grid and worst-pose search over one period) has the paper's elastica
    co-design's optimum (closed-form starts, the paper's reduced workspace and its own blocks)."""
    paper = paper_elastica_optimum
    res = codesign.codesign(turned, "minmax", "max", model="elastica")
    assert res.success, res.message
    assert res.value == pytest.approx(paper.value, rel=1e-6)
    for name in ("base_radius", "platform_radius", "wire_diameter", "free_length"):
        assert res.variables[name] == pytest.approx(paper.variables[name], rel=1e-4), name
    assert set(res.active_constraints) == set(paper.active_constraints)


def test_layouts_without_planar__and_other_distributions__are_refused(tmp_path_factory, hexa):
    """The elastica is the planar graph form: a three-cable layout (no planar distribution) is
    refused with the reason, as is min-norm with the elastica; the CLI's check
    (api.codesign_check) says the same before any computation."""
    tri = codesign_config(tmp_path_factory, "tri120_codesign", {"cable_angles_deg": layout_angles("tri120")})
    with pytest.raises(InputError, match="planar distribution, which does not exist there.*use model 'linear'$"):
        codesign.codesign(tri, "minmax", "max", model="elastica")
    with pytest.raises(InputError, match="planar distribution only"):
        api.codesign_check(hexa, "elastica", "min-norm")
    api.codesign_check(hexa, "elastica", None, "average", "max")
    api.codesign_check(hexa, "elastica", None, "average", "sum")
    api.codesign_check(hexa, "elastica", "planar")
    api.codesign_check(hexa, "elastica", None)
