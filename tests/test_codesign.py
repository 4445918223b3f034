"""Co-design (issue 14): the spring's formulas, exact derivatives, the optimum against independent
searches, and each limit binding in turn."""
from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import yaml

import neckopt
from conftest import neighbours
from neckopt import codesign, codesign_pose, statics
from neckopt.design import _check_grid, design, minmax_objective
from neckopt.model import build_elastica

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "gao2012_codesign.yaml"


@pytest.fixture(scope="module")
def mech():
    return neckopt.load_config(CONFIG)


@pytest.fixture(scope="module")
def optimum(mech):
    res = codesign.codesign(mech, "minmax", "max")
    assert res.success, res.message
    return res


def _evaluate(mech, values, spring_free=True, model="linear"):
    """An independent evaluation of a design: the production solve on the check grid, the limits
    by limits.margins and the pose-free limits by hand. Returns (T_max, feasible)."""
    at = codesign.mechanism_of(mech, values, spring_free)
    sp = at.spring
    ts, tp = _check_grid(mech)
    s = statics.solve_poses(at, ts, tp, model=model)
    F2 = sp.rate * (sp.free_length - at.t0)
    beta = sp.beta0 * at.t0 / sp.free_length
    index = 2 * sp.coil_radius / sp.wire_diameter
    ok = (s.success.all() and s.feasible.all() and F2 >= mech.min_compression
          and 4 * math.pi ** 2 * beta / at.t0 ** 2 >= mech.limits.buckling_margin * F2
          and mech.spring_index_bounds[0] <= index <= mech.spring_index_bounds[1])
    return float(np.nanmax(s.tensions)), bool(ok)


def test_spring_formulas_at_the_prototype(mech):
    sp = mech.spring
    v = codesign.start_values(mech)
    K, l0, h0, beta0, C0 = codesign.spring_constants(sp, v, True)
    # K = G d^4 / (8 D^3 n) with n = l0 / h0: 0.2 % below the paper's measured 4153 N/m.
    assert K == pytest.approx(81.2e9 * 0.00376 ** 4 / (8 * 0.04546 ** 3 * (0.1016 / 0.0195)), rel=1e-12)
    assert K == pytest.approx(4153, rel=3e-3)
    assert h0 == pytest.approx(sp.pitch) and beta0 == pytest.approx(sp.beta0) and C0 == pytest.approx(sp.C0)


@pytest.mark.parametrize("model", ["linear", "elastica"])
def test_constraint_jacobian_matches_finite_differences(mech, model):
    # Every row's derivatives in the design x and (elastica) the pose's block w, by central
    # differences; the block at the linear start of the pose (not a solution: any point will do).
    sp_ = codesign.space(mech)
    node, block, slot, spine, glob, pairs, init = codesign._slot_functions(mech, sp_, "minmax", "max", model)
    x0 = np.array([codesign.start_values(mech)[n] / codesign.SCALE[n] for n in sp_.free])
    q = np.array([0.3, math.radians(18), 1.0])
    qc = np.r_[q, np.eye(len(codesign_pose.PAIRS))[2], 0.3, 0.7]
    w0 = np.array(init(x0, q, [])).ravel() * 1.01
    assert len(w0) == codesign_pose.block_size(mech, model)
    y0 = np.r_[x0, w0]
    for f, args in ((node, (q, 25.0)), (block, (q,)), (slot, (q, 25.0)), (spine, (q,)), (pairs, (qc,)), (glob, ())):
        has_w = f.n_in() > len(args) + 1

        def call(y):
            ins = [y[:len(x0)], *map(ca.DM, args)] + ([y[len(x0):]] if has_w else [])
            return ca.vertcat(*f.call(ins + [[]] * (f.n_in() - len(ins))))        # no pinned sets here
        n = len(y0) if has_w else len(x0)
        if not sum(f.numel_out(k) for k in range(f.n_out())):
            continue                    # the closed form's block: no rows
        Y = ca.MX.sym("y", len(y0))
        J = np.array(ca.Function("J", [Y], [ca.jacobian(call(Y), Y)])(y0))[:, :n]
        h = 1e-6
        fd = np.column_stack([(np.array(call(ca.DM(y0 + h * e))).ravel() - np.array(call(ca.DM(y0 - h * e))).ravel())
                              / (2 * h) for e in np.eye(len(y0))[:n]])
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(J).max()))


@pytest.mark.parametrize("model", ["elastica", "rod"])
def test_paper_layout_blocks_do_not_depend_on_theta_s__one_per_theta_p(mech, model, monkeypatch):
    """On the paper's layout a pose's block is the bending plane's: its equations (here off their
    solution) are the same at every theta_s, so the min-average NLP carries one per theta_p of the
    quadrature; only the tensions' expansion depends on theta_s, and the node's (from the block
    alone, codesign_pose.tensions) are the slot's (from its whole state) there."""
    sp_ = codesign.space(mech)
    node, block, _, _, _, _, init = codesign._slot_functions(mech, sp_, "average", "max", model)
    slot = codesign._slot_functions(mech, sp_, "minmax", "max", model)[2]
    assert codesign_pose.shared_blocks(mech, model) and not codesign_pose.shared_blocks(mech, "linear")
    x0 = np.array([codesign.start_values(mech)[n] / codesign.SCALE[n] for n in sp_.free]) * 1.01
    rng = np.random.default_rng(7)
    for tp in (0.05, 0.35):
        w = np.array(init(x0, [0.0, tp, 1.0], [])).ravel() * (1 + 0.05 * rng.normal(size=block.size1_in(2)))
        e0 = np.array(block(x0, [0.0, tp, 1.0], w, [])[1]).ravel()
        assert np.abs(e0).max() > 1e-3                      # off the solution
        tensions = []
        for ts in (0.2, 0.6, 1.3):
            e = np.array(block(x0, [ts, tp, 1.0], w, [])[1]).ravel()
            np.testing.assert_allclose(e, e0, rtol=0, atol=1e-12 * np.abs(e0).max())
            T_node = 10 * np.array(node(x0, [ts, tp, 1.0], 0.0, w)[1]).ravel()
            T_slot = 10 * np.array(slot(x0, [ts, tp, 1.0], 0.0, w, [])[0]).ravel()[:4]
            np.testing.assert_allclose(T_node, T_slot, rtol=1e-12)
            tensions.append(T_node)
        assert np.ptp(tensions, axis=0).max() > 1e-3              # the tensions do depend on theta_s
    monkeypatch.setattr(codesign, "ROD_JIT", False)          # its rows are all this needs
    sizes = [codesign._problem(mech, sp_, "average", "max", 4, 2, 1, 0, model, share).lbg.size
             for share in (None, (0, 0, 1, 1))]
    assert sizes[0] - sizes[1] == 2 * (block.size1_out(0) + block.size1_out(1))


def test_elastica_block__solved__is_the_production_elastica(mech):
    # The NLP's elastica block (the spring symbolic) solved by Newton at the config's own spring
    # gives the production elastica's numbers (model.build_elastica, the spring's numbers
    # substituted), pose by pose.
    from neckopt.model import spring_values
    block, start = codesign_pose._elastica_block(*codesign_pose._elastica_args(mech))
    m, h = mech.payload.nominal
    ts, tp = np.radians([0.0, 30.0, 200.0]), np.radians([5.0, 12.0, 20.0])
    ref = statics.solve_poses(mech, ts, tp, model="elastica")
    production = build_elastica(mech)
    w, q, spr = ca.SX.sym("w", block.size1_in(0)), ca.SX.sym("q", 7), ca.SX.sym("spring", 3)
    rf = ca.rootfinder("rf", "newton", ca.Function("g", [w, ca.vertcat(q, spr)], [block(w, q, spr)[0]]),
                       {"abstol": 1e-14})
    for k in range(len(ts)):
        qk = [ts[k], tp[k], mech.t0, m, h, mech.base_radius, mech.platform_radius]
        sk = spring_values(mech.spring)
        np.testing.assert_allclose(np.array(start(qk, sk)), np.array(production.start(qk[1:])), rtol=1e-12)
        wk = rf(start(qk, sk), ca.vertcat(*qk, *sk))
        _, T, s0, F1, M, _, _ = block(wk, qk, sk)
        assert float(s0) == pytest.approx(ref.s0[k], rel=1e-9) and float(F1) == pytest.approx(ref.F1[k], rel=1e-9)
        assert float(M) == pytest.approx(ref.M[k], rel=1e-9)
        np.testing.assert_allclose(np.array(T).ravel(), ref.tensions[k], rtol=1e-9)


def test_optimum_meets_every_limit_and_beats_the_config(mech, optimum):
    value, ok = _evaluate(mech, optimum.variables)
    assert ok
    # The NLP's level is the continuous maximum (the search between the grid's poses added the
    # poses above the grid's maximum), so the grid's maximum is at most it and a few 1e-6 below.
    assert optimum.value * (1 - 1e-5) <= value <= optimum.value * (1 + 1e-9)
    assert optimum.continuous_value == pytest.approx(optimum.value, rel=1e-7)
    # The config as it is (its measured rate 4153 N/m: the formula's 4144 N/m is below the preload).
    config_value, config_ok = _evaluate(mech, codesign.start_values(mech), spring_free=False)
    assert config_ok and optimum.value < config_value
    assert optimum.limits["binding_limits"] == []
    assert "min_compression" in optimum.active_constraints


def test_progress_notes_each_round__on_a_terminal_only(mech, optimum):
    """codesign's progress: a line after each round of the exchange, the last with the result's
    round and value; report.Progress.note (the CLI's) writes it to a terminal only."""
    import io
    from neckopt.report import Progress
    lines = []
    res = codesign.codesign(mech, "minmax", "max", progress=lines.append)
    assert res.value == optimum.value and len(lines) == res.rounds
    assert re.fullmatch(rf"minmax T_max, linear: round {res.rounds}, (solved|acceptable), {res.value:.6f} N, "
                        r"\d+ poses held, \d+ s", lines[-1]), lines[-1]
    tty, pipe = io.StringIO(), io.StringIO()
    tty.isatty = lambda: True
    for stream in (tty, pipe):
        Progress("co-design gao2012", stream=stream).note(lines[0])
    assert tty.getvalue() == f"co-design gao2012: {lines[0]}\n" and pipe.getvalue() == ""


def test_no_feasible_neighbour_is_better(mech, optimum):
    """An independent local search: random feasible perturbations of the optimum (within the
    bounds) never beat it by more than the NLP's tolerance."""
    rng = np.random.default_rng(11)
    sp_ = codesign.space(mech)
    best = optimum.value
    tried = 0
    for v in neighbours(mech, sp_, optimum.variables, rng, 30):
        value, ok = _evaluate(mech, v)
        if ok:
            tried += 1
            # the same measure as the optimum's: the grid's maximum refined between its poses
            at = codesign.mechanism_of(mech, v, True)
            assert minmax_objective(at, "max", "linear", at.base_radius, at.platform_radius) >= best * (1 - 1e-6)
    assert tried >= 10


@pytest.mark.parametrize("measure", ["max", "sum"])
def test_average_codesign__the_quadrature_of_the_production_solve__and_a_scan_finds_no_better(mech, measure):
    """The min-average co-design with the wire diameter free (the radii held at the config's): its
    value is the 16 x 16 quadrature of the production solve at the design, the design meets every
    limit, and a scan of the wire diameter by the production evaluation finds no better feasible one."""
    from neckopt.design import measure_of, quadrature
    a, b = mech.base_radius, mech.platform_radius
    one = mech.replace(spring_bounds=(("wire_diameter", 0.0030, 0.0045),), base_radius_bounds=(a, a),
                       platform_radius_bounds=(b, b))
    res = codesign.codesign(one, "average", measure)
    assert res.success, res.message
    qs, qp, w = quadrature(one, 16, 16)

    def average(di):
        v = {**codesign.start_values(one), "wire_diameter": float(di)}
        at = codesign.mechanism_of(one, v, True)
        return float(measure_of(statics.solve_poses(at, qs, qp).tensions, measure) @ w), _evaluate(one, v)[1]
    value, ok = average(res.variables["wire_diameter"])
    assert ok and value == pytest.approx(res.value, rel=1e-9)
    d = np.linspace(0.0030, 0.0045, 31)
    scan = np.array([v if ok else np.inf for v, ok in map(average, d)])
    k = int(np.argmin(scan))
    assert np.isfinite(scan[k]) and res.value <= scan[k] * (1 + 1e-9)
    assert abs(res.variables["wire_diameter"] - d[k]) <= (d[1] - d[0]) * 1.01


def test_elastica_codesign__judged_by_the_production_elastica(mech, optimum, paper_elastica_optimum):
    """The co-design with the elastica (a collocated block per pose in the NLP): the production
    elastica on the check grid finds its value and every limit met, and the linear co-design's
    optimum, judged by the elastica, is no better."""
    res = paper_elastica_optimum
    assert res.model == "elastica" and res.to_dict()["model"] == "elastica"
    value, ok = _evaluate(mech, res.variables, model="elastica")
    assert ok and res.value * (1 - 1e-5) <= value <= res.value * (1 + 1e-9)
    assert res.continuous_value == pytest.approx(res.value, rel=1e-7)
    lin_value, lin_ok = _evaluate(mech, optimum.variables, model="elastica")
    assert lin_ok and lin_value >= res.value * (1 - 1e-7)


def test_elastica_codesign__where_the_production_rejects_a_held_pose__fails_with_its_reason(tmp_path, monkeypatch):
    """A coil radius of 8.1 mm and l0 >= 101.6 mm hold the spring at F2_cr / F2 ~ 2.01, where the
    collocated (18) (16 nodes) no longer resolves the profile at the larger bends: the production
    elastica rejects those poses by its residual between the nodes, which the NLP's blocks do not
    hold. The co-design ends failed, naming a rejected pose and the production's reason -- not
    solved with unsolved check poses, nor after its rounds ran out; and the production indeed
    rejects poses at its design while the buckling limit holds there."""
    monkeypatch.setenv("NECKOPT_JIT", "0")      # a new spring each round: the VM beats compiling
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["design"].update(coil_radius_bounds=[0.0081, 0.0081], free_length_bounds=[0.1016, 0.2])
    path = tmp_path / "near_buckling.yaml"
    path.write_text(yaml.safe_dump(cfg))
    near = neckopt.load_config(path)
    res = codesign.codesign(near, "minmax", "max", model="elastica")
    assert res.status == "failed" and not res.success
    assert "unsolved at the NLP's design" in res.message and "collocation unresolved" in res.message
    at = codesign.mechanism_of(near, res.variables, True)
    sp = at.spring
    F2 = sp.rate * (sp.free_length - at.t0)
    assert 2.0 <= 4 * math.pi ** 2 * sp.beta0 / (sp.free_length * at.t0) / F2 < 2.1
    s = statics.solve_poses(at, *_check_grid(at), model="elastica")
    lost = np.flatnonzero(~s.success)
    assert len(lost) and all("collocation unresolved" in s.messages[k] for k in lost)
    assert f"{len(lost)} of the check grid's {len(s.success)} poses" in res.message


def test_elastica_average_codesign__the_production_elastica_quadrature(mech):
    """The min-average co-design under the elastica (256 quadrature nodes, a block of the NLP per
    theta_p, shared by its 16 theta_s nodes): its value is the 16 x 16 quadrature of the production elastica at the design, its blocks
    stay on the physical branch, every limit holds, and the linear min-average optimum judged by
    the elastica's quadrature is no better."""
    from neckopt.design import measure_of, quadrature
    res = codesign.codesign(mech, "average", "max", model="elastica")
    assert res.success, res.message
    qs, qp, w = quadrature(mech, 16, 16)

    def average(values):
        s = statics.solve_poses(codesign.mechanism_of(mech, values, True), qs, qp, model="elastica")
        assert s.success.all() and (s.s0 >= 0).all()
        return float(measure_of(s.tensions, "max") @ w)
    assert average(res.variables) == pytest.approx(res.value, rel=1e-8)
    assert _evaluate(mech, res.variables, model="elastica")[1]
    lin = codesign.codesign(mech, "average", "max")
    assert lin.success and average(lin.variables) >= res.value * (1 - 1e-8)


@pytest.mark.parametrize("measure", ["max", "sum"])
def test_elastica_nlp__every_pose_block_holds_the_physical_branch(mech, measure):
    # A row s0 / t0 + BRANCH_TOL >= 0 per elastica block, at the objective nodes (both measures)
    # and in the slots; the linear closed form's NLP has none (its root is on the branch).
    sp_ = codesign.space(mech)
    node, block, slot, spine, _, _, init = codesign._slot_functions(mech, sp_, "average", measure, "elastica")
    assert node.size1_out(1) == (4 if measure == "max" else 0) and block.size1_out(0) == 1
    lin_block = codesign._slot_functions(mech, sp_, "average", measure, "linear")[1]
    assert lin_block.size1_out(0) == 0
    x = [mech.base_radius / 0.01, mech.platform_radius / 0.01, *(codesign.start_values(mech)[n] / codesign.SCALE[n]
                                                                  for n in sp_.free[2:])]
    q = [0.3, 0.2, 1.0]
    w = init(x, q, [])
    s0 = float(w[0]) * 0.1 * mech.t0                       # the block's scaling of s0
    assert float(block(x, q, w, [])[0]) == pytest.approx(-(s0 / mech.t0 + codesign.BRANCH_TOL), rel=1e-12)
    assert float(slot(x, q, 0.0, w, [])[1][-1]) == pytest.approx(s0 / mech.t0 + codesign.BRANCH_TOL, rel=1e-12)
    sizes = [codesign._problem(mech, sp_, "average", measure, n, 2, 1, 0, "elastica").lbg.size for n in (2, 3)]
    assert sizes[1] - sizes[0] == node.size1_out(1) + 1 + codesign_pose.block_size(mech, "elastica")


def test_anchors_only_matches_the_radii_design(mech):
    """With the config's spring the co-design is design.py's min-max over (a, b): two codes agree
    (both take the maximum over the check grid's 46 x 40 poses refined by the local search between
    them; the continuous worst pose is 3e-6 relative above the grid's here)."""
    anchors = codesign.codesign(mech.replace(spring_bounds=()), "minmax", "max")
    plain = neckopt.load_config(ROOT / "configs" / "gao2012.yaml")
    ref = design(plain, "minmax", "max")
    assert anchors.success
    # each stops its exchange within its own tolerance of the continuous maximum: design.py's
    # EXCHANGE_RTOL (1e-6), the co-design's 1e-7
    assert abs(anchors.value - ref.value) <= 1.1e-6 * ref.value
    assert anchors.continuous_value > anchors.grid_value * (1 + 1e-6)
    assert anchors.variables["base_radius"] == pytest.approx(ref.a, abs=1e-6)
    assert anchors.variables["platform_radius"] == pytest.approx(ref.b, abs=1e-6)


def test_one_variable_optimum_by_brute_force(mech):
    """Only the wire diameter free: a scan of the production evaluation finds the same optimum."""
    one = mech.replace(spring_bounds=(("wire_diameter", 0.0030, 0.0045),))
    res = codesign.codesign(one, "minmax", "max")
    assert res.success, res.message
    d = np.linspace(0.0030, 0.0045, 31)
    scan = []
    for di in d:
        v = {**codesign.start_values(mech), "wire_diameter": float(di)}
        value, ok = _evaluate(one, v)
        scan.append(value if ok else np.inf)
    k = int(np.argmin(scan))
    assert np.isfinite(scan[k])
    assert res.value <= scan[k] * (1 + 1e-7)                 # no scanned design is better
    assert abs(res.variables["wire_diameter"] - d[k]) <= (d[1] - d[0]) * 1.01


@pytest.mark.parametrize("name", ["clearance", "shear_stress", "buckling", "coil_gap", "cable_distance"])
def test_each_limit_sets_an_optimum(mech, optimum, name):
    """Tighten one limit past the free optimum's margin: the new optimum sits on it."""
    lim = mech.limits
    tight = {"clearance": mech.replace(limits=dataclasses.replace(lim, clearance=0.02)),
             "shear_stress": mech.replace(spring=dataclasses.replace(mech.spring, max_shear_stress=2.2e8)),
             "buckling": mech.replace(limits=dataclasses.replace(lim, buckling_margin=4.5)),
             # Neighbouring cables 41.7 mm apart at the free optimum's a = b = 30 mm.
             "cable_distance": mech.replace(limits=dataclasses.replace(lim, cable_diameter=0.045)),
             # A thick wire and many coils: the coils on the inside of the bend close up.
             "coil_gap": mech.replace(spring_bounds=(("wire_diameter", 0.0055, 0.006), ("coil_radius", 0.01, 0.03),
                                                     ("active_coils", 12.0, 15.0), ("free_length", 0.086, 0.2)))}[name]
    res = codesign.codesign(tight, "minmax", "max")
    assert res.success, res.message
    assert res.value > optimum.value
    assert name in res.active_constraints
    least = res.limits["min_limit_margins"][name]
    assert least >= 0                                   # met on the smooth centreline
    value, ok = _evaluate(tight, res.variables)
    assert ok and res.value * (1 - 1e-5) <= value <= res.value * (1 + 1e-9)     # the grid's max: see above
    assert res.continuous_value == pytest.approx(res.value, rel=1e-7)


def _brute_pair_distance(at, sols, k, n=801):
    """The least distance between two cables at pose k of sols, by n points along every cable
    (independent of limits.segment_distance's closest points), refined by a golden search."""
    from neckopt.limits import anchors, tip_wrench
    A, B = anchors(at, sols, tip_wrench(sols)[2])
    u = np.linspace(0.0, 1.0, n)
    pts = A[k][:, None, :] + u[None, :, None] * (B[k] - A[k])[:, None, :]        # N x n x 3
    best = np.inf
    for i in range(4):
        for j in range(i + 1, 4):
            d = np.linalg.norm(pts[i][:, None, :] - pts[j][None, :, :], axis=-1)
            best = min(best, float(d.min()))
    return best


def test_cable_distance_sets_the_optimum_and_holds_by_brute_force(mech):
    """The cable-cable distance is a constraint: at the optimum under a 45 mm cable diameter the
    neighbouring cables' least distance over the check grid is the diameter (to the allowance),
    by dense sampling of the segments, and shrinking the anchors by 0.1 % breaks it."""
    fat = mech.replace(limits=dataclasses.replace(mech.limits, cable_diameter=0.045))
    res = codesign.codesign(fat, "minmax", "max")
    assert res.success, res.message
    assert "cable_distance" in res.active_constraints
    at = codesign.mechanism_of(fat, res.variables, True)
    ts, tp = _check_grid(fat)
    sols = statics.solve_poses(at, ts, tp)
    margin = sols.margins.cable_distance
    k = int(np.nanargmin(margin))
    brute = _brute_pair_distance(at, sols, k)
    # the sampled distance is an upper bound of the segments' (by at most the step squared)
    assert 0.045 <= brute <= 0.045 + 3 * codesign_pose.CABLE_ALLOWANCE
    assert abs((margin[k] + 0.045) - brute) <= 1e-7
    smaller = at.replace(base_radius=at.base_radius * 0.999, platform_radius=at.platform_radius * 0.999)
    assert np.nanmin(statics.solve_poses(smaller, ts, tp).margins.cable_distance) < 0
    # the cuts the NLP held (a co-design under the elastica starts with them): one pair each
    assert res.cable_cuts and all(len(c) == 4 + len(codesign_pose.PAIRS) and sum(c[2:-2]) == 1 for c in res.cable_cuts)


def test_cables_no_design_keeps_apart_are_a_failed_codesign(mech):
    """Cables thicker than any design within the radii's bounds keeps apart (neighbours < 12 cm):
    no result is returned as solved, and the message names the limit."""
    one = mech.replace(spring_bounds=(("wire_diameter", 0.0030, 0.0045),))
    fat = one.replace(limits=dataclasses.replace(one.limits, cable_diameter=0.2))
    res = codesign.codesign(fat, "minmax", "max")
    assert not res.success and res.status.startswith("failed")
    assert "limits.cable_diameter" in res.message and "200 mm" in res.message


def test_cli_design_runs_the_codesign_and_refuses_bad_input(tmp_path):
    out = subprocess.run([sys.executable, "-m", "neckopt", "design", str(CONFIG), "--objective", "minmax",
                          "--measure", "max", "--json"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["success"] and set(d["variables"]) == set(codesign.VARIABLES)
    assert d["spring"]["rate_from"] == "formula" and d["limit_margins"]["binding_limits"] == []
    assert d["model"] == "linear"
    raw = yaml.safe_load(CONFIG.read_text())
    raw["spring"]["flexural_rigidity"] = 0.2321
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    out = subprocess.run([sys.executable, "-m", "neckopt", "design", str(bad), "--objective", "minmax",
                          "--measure", "max"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 2 and "flexural_rigidity" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    tri = ROOT / "configs" / "tri120_codesign.yaml"        # the elastica: where the planar distribution exists
    out = subprocess.run([sys.executable, "-m", "neckopt", "design", str(tri), "--objective", "minmax",
                          "--measure", "max", "--model", "elastica"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 2 and "planar distribution" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    raw = yaml.safe_load(CONFIG.read_text())
    raw["design"]["wire_diameter_bounds"] = [0.004, 0.002]
    bad.write_text(yaml.safe_dump(raw))
    out = subprocess.run([sys.executable, "-m", "neckopt", "config", str(bad)], capture_output=True, text=True)
    assert out.returncode == 2 and "design.wire_diameter_bounds" in out.stderr


def test_config_keys_round_trip_and_leave_other_digests(mech):
    again = neckopt.load_config(CONFIG)
    assert again.digest == mech.digest and again.spring_bounds == mech.spring_bounds
    assert dict((n, (lo, hi)) for n, lo, hi in mech.spring_bounds)["active_coils"] == (3, 15)
    assert mech.min_compression == 68.9 and mech.spring.max_shear_stress == 5e8


def test_worst_poses__a_held_pose_above_the_level_or_outside_the_limits_is_a_dispute(mech):
    """_worst_poses adds what is not held and names a held pose where the production puts the
    measure above the NLP's value or the held tensions outside the limits."""
    from types import SimpleNamespace
    ts, tp = np.array([0.0, 0.5, 1.0]), np.array([0.3, 0.3, 0.3])
    sols = SimpleNamespace(theta_s=ts, theta_p=tp, success=np.ones(3, bool))
    T = np.full((3, 4), 10.0)
    meas = np.array([10.0, 12.0, 10.0])
    new, dispute = codesign._worst_poses(mech, sols, meas, T, "minmax", [], 11.0)
    assert new == [(0.5, 0.3)] and dispute == ""
    new, dispute = codesign._worst_poses(mech, sols, meas, T, "minmax", [(0.5 + 1e-10, 0.3)], 11.0)
    assert new == [] and "theta_s 28.6479 deg, theta_p 17.1887 deg is held already" in dispute
    assert "12 N there, above the NLP's 11 N" in dispute
    assert codesign._worst_poses(mech, sols, meas, T, "minmax", [(0.5, 0.3)], 12.0) == ([], "")
    low = T.copy()
    low[2, 1] = mech.limits.tension_min - 0.5
    new, dispute = codesign._worst_poses(mech, sols, meas, low, "average", [(1.0, 0.3)], 12.0)
    assert new == [] and "theta_s 57.2958 deg" in dispute and "0.5 N outside the tension limits" in dispute


@pytest.mark.parametrize("where", ["continuous", "spine"])
def test_codesign__a_held_pose_the_production_disputes__fails_naming_it(mech, monkeypatch, where):
    """Should the production's local search put a held pose above the NLP's value, or a spine
    limit fail where its worst poses are all held, the co-design fails at once with the reason --
    not "agree", and not after its rounds ran out."""
    held = (0.0, mech.theta_p_max)
    if where == "continuous":
        monkeypatch.setattr(codesign, "_continuous_worst", lambda *a, **k: (1e3, *held))
    else:
        monkeypatch.setattr(codesign, "_spine_worst", lambda sols, active: ([], True))
    res = codesign.codesign(mech, "minmax", "max")
    assert res.status == "failed" and not res.success and res.rounds < 20
    if where == "continuous":
        assert "the continuous search's worst pose theta_s 0 deg, theta_p 20 deg is held already" in res.message
        assert "1000 N there" in res.message
    else:
        assert "the spine's limits fail on the check grid with their worst poses held" in res.message
