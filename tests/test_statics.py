"""Inverse position + statics: residuals, cross-method agreement, edge cases."""
import math

import numpy as np
import pytest

from conftest import near_critical
from neckopt import solve, solve_poses
from neckopt.model import build_model

DEG = math.pi / 180
BENDS = [0.0, 1e-6, 1e-3, 20 * DEG]
RADII = [0.05, 0.05 + 1e-4, 0.05 - 1e-4, 0.06]   # b = 0.05: a = b, a = b +- 1e-4, the prototype


def _directions():
    rng = np.random.default_rng(1)
    return np.concatenate([np.arange(8) * math.pi / 2, rng.uniform(0, 2 * math.pi, 12)])


@pytest.mark.parametrize("a", RADII)
@pytest.mark.parametrize("theta_p", BENDS)
def test_closed_form_and_ipopt__agree_and_balance__all_poses(mech, a, theta_p):
    m = mech.replace(base_radius=a)
    ts = _directions()
    cf = solve_poses(m, ts, theta_p, method="closed-form")
    ip = solve_poses(m, ts, theta_p, method="ipopt")
    assert set(cf.status) == {"solved"} and set(ip.status) == {"solved"}
    assert cf.residual.max() <= 1e-9 and ip.residual.max() <= 1e-9
    np.testing.assert_allclose(ip.tensions, cf.tensions, rtol=1e-8)
    np.testing.assert_allclose(ip.lengths, cf.lengths, rtol=1e-8)
    scale = np.array([m.t0, 10.0, 1.0])   # s0 ~ 1e-2 m, F1 ~ 10 N, M ~ 1 N m: relative to these
    for name, s in zip(("s0", "F1", "M"), scale):
        np.testing.assert_allclose(getattr(ip, name), getattr(cf, name), rtol=1e-8, atol=1e-10 * s)


def test_sanity_point__matches_spec(mech):
    s = solve(mech, 20 * DEG, 20 * DEG)
    assert s.status == "solved"
    assert s.s0 == pytest.approx(0.0161098, rel=1e-5)
    assert s.F1 == pytest.approx(-10.6753, rel=1e-5)
    assert s.M == pytest.approx(0.566190, rel=1e-5)
    np.testing.assert_allclose(s.tensions, (20.4083, 10.7854, 16.1910, 22.3682), rtol=1e-5)
    np.testing.assert_allclose(s.lengths, (0.080555, 0.105024, 0.093619, 0.069124), rtol=1e-5)


def test_textbook_formulas__agree_where_well_conditioned(mech):
    """(14)-(15) of the paper, in plain numpy, at a pose far from a = b."""
    s = solve(mech, 20 * DEG, 20 * DEG)
    a, b, t0, tp, ts = mech.base_radius, mech.platform_radius, mech.t0, 20 * DEG, 20 * DEG
    F2p = s.F2 - mech.payload.nominal[0] * mech.gravity
    den = t0 * (a - b * math.cos(tp)) - b * s.s0 * math.sin(tp)
    diff13 = math.sin(ts) * (t0 * s.F1 + s.s0 * F2p) / den
    sum13 = (s.F1 * b * math.sin(tp) + F2p * (a - b * math.cos(tp))) / (2 * den)
    Tp = np.array(s.tensions) / np.array(s.lengths)
    assert Tp[0] - Tp[2] == pytest.approx(diff13, rel=1e-9)
    assert Tp[0] + Tp[2] == pytest.approx(sum13, rel=1e-9)
    assert Tp[1] + Tp[3] == pytest.approx(sum13, rel=1e-9)        # (13)


def test_balance_function__matches_numpy_twin(mech):
    """The CasADi balance against a plain numpy transcription of (1)-(2)."""
    model = build_model(mech)
    rng = np.random.default_rng(3)
    for _ in range(5):
        ts, tp, t0, m, h, a, b = rng.uniform([0, 0, 0.07, 0, -0.05, 0.03, 0.03], [6.3, 0.4, 0.1, 1, 0.2, 0.08, 0.08])
        s0, F1, M = rng.uniform([-0.02, -20, -1], [0.02, 20, 1])
        T = rng.uniform(0, 30, 4)
        w = np.array([-math.sin(ts), math.cos(ts), 0.0])
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        R = np.eye(3) + math.sin(tp) * W + (1 - math.cos(tp)) * W @ W
        dirs = np.array([[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0]], float)
        es = np.array([math.cos(ts), math.sin(ts), 0.0])
        p = s0 * es + [0, 0, t0]
        force, moment = np.array([0, 0, -m * mech.gravity]), np.cross(R @ [0, 0, h], [0, 0, -m * mech.gravity])
        for i in range(4):
            rb = R @ (b * dirs[i])
            v = a * dirs[i] - rb - p
            force = force + T[i] * v / np.linalg.norm(v)
            moment = moment + np.cross(rb, T[i] * v / np.linalg.norm(v))
        F2 = mech.spring.rate * (mech.spring.free_length - t0)
        want = np.concatenate([force - (F1 * es - F2 * np.array([0, 0, 1.0])), moment - M * w])
        got = np.array(model.balance(ts, tp, t0, m, h, a, b, s0, F1, M, T)).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_straight_spring__has_no_offset_or_loads(mech):
    for method in ("closed-form", "ipopt"):
        s = solve(mech, 0.7, 0.0, method=method)
        assert s.status == "solved"
        assert abs(s.s0) < 1e-15 and abs(s.F1) < 1e-12 and abs(s.M) < 1e-12
        np.testing.assert_allclose(s.tensions, s.tensions[0], rtol=1e-12)


def test_heavy_head_above_platform__balances_and_methods_agree(mech):
    ts = _directions()
    cf = solve_poses(mech, ts, 15 * DEG, mass=2.0, com_height=0.12)
    ip = solve_poses(mech, ts, 15 * DEG, mass=2.0, com_height=0.12, method="ipopt")
    assert cf.residual.max() <= 1e-9 and ip.residual.max() <= 1e-9
    np.testing.assert_allclose(ip.tensions, cf.tensions, rtol=1e-8)
    # The gravity couple m g h sin(theta_p) must change the answer against the same mass at o.
    at_o = solve_poses(mech, ts, 15 * DEG, mass=2.0, com_height=0.0)
    assert np.max(np.abs(at_o.tensions - cf.tensions)) > 0.1


def test_s0_F1_M__do_not_depend_on_theta_s(mech):
    sols = solve_poses(mech, _directions(), 12 * DEG, method="ipopt")
    for name in ("s0", "F1", "M"):
        v = getattr(sols, name)
        assert np.ptp(v) <= 1e-9 * max(1.0, np.abs(v).max())


def test_spring_past_buckling__is_reported_not_solved(mech):
    weak = mech.replace(spring=mech.spring.__class__(**{**mech.spring.__dict__, "flexural_rigidity": 1e-3}))
    for method in ("closed-form", "ipopt"):
        s = solve(weak, 0.3, 10 * DEG, method=method)
        assert s.status == "buckled" and not s.feasible
        assert all(math.isnan(t) for t in s.tensions)


def test_large_bend__needs_a_pushing_cable_and_is_infeasible(mech):
    s = solve(mech, 0.0, 40 * DEG)
    assert s.status == "solved" and min(s.tensions) < 0 and not s.feasible


def test_bad_pose__raises_input_error(mech):
    from neckopt import InputError
    with pytest.raises(InputError, match="theta_p"):
        solve(mech, 0.0, -0.1)
    with pytest.raises(InputError, match="t0"):
        solve(mech, 0.0, 0.1, t0=0.2)
    with pytest.raises(InputError, match="closed form"):
        solve(mech, 0.0, 0.1, model="elastica", method="closed-form")


def test_far_outside_the_workspace__no_garbage_is_returned(mech):
    # At 80 deg of bend the closed form's remaining root has s0 < 0: not the physical branch
    # (SPEC 2). The elastica's collocation at the default degree does not resolve (18) there
    # (|(18)| between nodes ~0.4 N m): reported, not returned. A finer mesh resolves 70 deg.
    lin = solve(mech, 0.0, math.radians(80))
    assert lin.status == "no_equilibrium" and math.isnan(lin.s0)
    for method in ("newton", "ipopt"):
        ela = solve(mech, 0.0, math.radians(80), model="elastica", method=method)
        assert ela.status == "failed" and math.isnan(ela.tensions[0])
    fine = solve(mech.replace(elastica_nodes=40), 0.0, math.radians(70), model="elastica", method="ipopt")
    assert fine.status == "solved" and fine.s0 > 0 and fine.spine_residual <= 1e-6


def test_near_buckling_limit__ill_conditioned_poses_are_singular_with_a_message(mech):
    # 1 - x/(2 pi) = 5e-8: the closed form gives tensions of ~1e7 N, which a change of the
    # rigidity far below its printed digits would flip; not "solved".
    s = solve(near_critical(mech, 1e-7), 0.35, 20 * DEG)
    assert s.status == "singular" and math.isnan(s.tensions[0])
    assert "near the buckling limit (x = 6.28318" in s.message and "critical load margin" in s.message


def test_near_buckling_limit__huge_tensions_never_solved_without_comment(mech):
    from neckopt.statics import BUCKLING_DELTA_MIN, RESIDUAL_RTOL
    from neckopt import spring
    ts = _directions()[::4]
    for k in range(1, 13):
        near = near_critical(mech, 10.0 ** -k)
        delta = 1 - spring.buckling_parameter(near.spring, near.t0) / (2 * math.pi)
        for method in ("closed-form", "ipopt"):
            sols = solve_poses(near, ts, 20 * DEG, method=method)
            solved = sols.status == "solved"
            assert not (solved.any() and delta < BUCKLING_DELTA_MIN)
            big = solved & (np.abs(sols.tensions).max(axis=1) > 2 * (sols.F2 + near.payload.nominal[0] * near.gravity))
            assert all("near the buckling limit" in sols.messages[i] for i in np.flatnonzero(big))
            # a solved pose balances relative to the forces that meet in it
            scale = np.maximum(sols.F2, np.abs(sols.tensions).max(axis=1))
            assert np.all(sols.residual[solved] <= RESIDUAL_RTOL * scale[solved])
    # and where they are solved by both methods, the huge tensions agree: they are the model's answer
    near = near_critical(mech, 1e-4)
    cf, ip = (solve(near, 0.35, 20 * DEG, method=m) for m in ("closed-form", "ipopt"))
    assert cf.status == ip.status == "solved" and min(cf.tensions) < -1e3
    np.testing.assert_allclose(ip.tensions, cf.tensions, rtol=1e-6)


def test_unsolved_statuses__every_one_carries_its_reason(mech):
    from neckopt.statics import solve_grid
    weak = mech.replace(spring=mech.spring.__class__(**{**mech.spring.__dict__, "flexural_rigidity": 1e-3}))
    cases = [
        (solve(mech, 0.3, 20 * DEG, mass=50.0), "no_equilibrium", "no real root of (25)"),
        (solve(mech, 0.0, math.radians(80)), "no_equilibrium", "off the physical branch: s0 = -"),
        (solve(weak, 0.3, 10 * DEG), "buckled", ">= 2 pi"),
        (solve(weak, 0.3, 10 * DEG, method="ipopt"), "buckled", "critical load"),
        (solve(mech, 0.0, math.radians(80), model="elastica", method="newton"), "failed", "|(18)| between the nodes"),
        (solve(mech, 0.0, math.radians(80), model="elastica", method="ipopt"), "failed", "raise elastica.nodes"),
    ]
    for sol, status, reason in cases:
        assert sol.status == status and reason in sol.message, (sol.status, sol.message)
    # the batched grid path fills its messages too (it used to return empty strings)
    grid = solve_grid(mech, [0.0, 1.0], [0.1, 0.2], mass=50.0)
    assert len(grid.messages) == 4
    assert all(m.startswith(("no real root of (25)", "off the physical branch")) for m in grid.messages)
    assert all(m == "" for m in solve_grid(mech, [0.0, 1.0], [0.1, 0.2]).messages)


def test_grid_symmetry__detected_only_where_the_grid_is_closed_under_it():
    from neckopt.kernels import grid_symmetry
    from neckopt.workspace import grid_angles
    for ns in (4, 8, 12, 36, 360):
        assert grid_symmetry(grid_angles(ns, 1, 0.3)[0]) == 2
    turned = 2 * np.pi * np.arange(36) / 36 + 0.1          # closed under the quarter turn, not the mirror
    assert grid_symmetry(turned) == 1
    assert grid_symmetry(2 * np.pi * np.arange(10) / 10) == 0       # no quarter turn in 36 deg steps
    bumped = grid_angles(36, 1, 0.3)[0].copy()
    bumped[20] += 1e-9
    assert grid_symmetry(bumped) == 0
    assert grid_symmetry(np.array([0.0, 0.5, np.pi, 1.5 * np.pi])) == 0


@pytest.mark.parametrize("symmetry", [1, 2])
def test_symmetric_grid_kernel__equals_every_pose_evaluated(mech, symmetry):
    # The quarter turn and the mirror give each pose's tensions, lengths and residual from the pose
    # they map it to. An inconsistent payload (the in-plane solution of another mass and height)
    # makes the residuals O(1e-3) N, so a wrong cable numbering or sign would show.
    from neckopt import baselines, kernels
    from neckopt import spring as spring_mod
    ns = 36
    ts = 2 * np.pi * np.arange(ns) / ns + (0.0 if symmetry == 2 else 0.1)
    tp = np.radians(np.linspace(2, 20, 7))
    sol = np.column_stack(baselines.linear_inplane(mech, tp, mech.t0))
    pp = np.column_stack([tp, np.cos(tp), np.sin(tp), sol[:, :5]])
    sc = np.array([mech.t0, 0.3, 0.02, 0.041, 0.033, spring_mod.compression_load(mech.spring, mech.t0)])
    loops = kernels.pose_loops(mech)
    direct = loops.grid(np.cos(ts), np.sin(ts), pp, sc)
    mapped = loops.grid(np.cos(ts), np.sin(ts), pp, sc, symmetry)
    assert direct[2].min() > 1e-4
    for d, m in zip(direct, mapped):
        np.testing.assert_allclose(m, d, rtol=1e-12)


def test_grid_kernel__row_with_in_plane_numbers_not_finite__has_no_worst_residual(mech):
    # CasADi's max abs skips NaN entries: a row whose F1 alone is NaN would balance to rounding.
    from neckopt import baselines, kernels
    ts = 2 * np.pi * np.arange(8) / 8
    tp = np.radians([5.0, 10.0, 15.0])
    sol = np.column_stack(baselines.linear_inplane(mech, tp, mech.t0))
    sol[1, 1] = np.nan
    worst = kernels.grid(mech, ts, tp, sol, mech.t0, *mech.payload.nominal)[3]
    assert np.isnan(worst[1]) and (worst[[0, 2]] <= 1e-9).all()


def test_solve_grid__verdicts_and_messages_match_the_per_pose_path(mech):
    # Rows past the physical branch (80 deg), near buckling and a heavy payload with no root of (25):
    # the grid judges each theta_p row once, solve_poses every pose; they must agree pose by pose.
    from neckopt.statics import solve_grid
    from neckopt.workspace import grid_angles
    ts = grid_angles(16, 1, 0.1)[0]
    cases = [(mech, np.radians([5, 20, 60, 80, 85]), {}), (mech, np.radians([10, 20]), {"mass": 50.0}),
             (near_critical(mech, 1e-7), np.radians([10, 20]), {}), (near_critical(mech, 1e-3), np.radians([20]), {})]
    for m, tp, kw in cases:
        grid = solve_grid(m.replace(theta_p_max=math.radians(89)), ts, tp, **kw)
        TP, TS = np.meshgrid(tp, ts, indexing="ij")
        each = solve_poses(m.replace(theta_p_max=math.radians(89)), TS.ravel(), TP.ravel(), **kw)
        assert list(grid.status) == list(each.status)
        assert grid.messages == each.messages or (not any(grid.messages) and not any(each.messages))
        np.testing.assert_allclose(grid.tensions, each.tensions, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(np.isnan(grid.s0), np.isnan(each.s0))
    assert {"no_equilibrium", "solved"} <= set(solve_grid(mech.replace(theta_p_max=math.radians(89)), ts,
                                                          np.radians([20, 85])).status)
    for empty in (solve_grid(mech, [], np.radians([5, 10])), solve_grid(mech, ts, [])):   # no pose: no crash
        assert len(empty) == 0 and empty.tensions.shape == (0, 4)


def test_solve_grid__regular_rows_skip_the_verdicts__which_would_change_nothing(mech, monkeypatch):
    # A grid whose rows are all solved, balanced, on the branch and away from the critical load
    # skips statics._verdicts; called on the same rows, _verdicts keeps every code and says nothing.
    from neckopt import kernels, statics
    from neckopt.workspace import grid_angles
    ts, tp = grid_angles(16, 9, mech.theta_p_max)
    m, h = mech.payload.nominal
    sol, T, _, _, worst = kernels.linear_grid(mech, ts, tp, mech.t0, m, h)
    code, messages = statics._verdicts(mech, "linear", tp, np.array([mech.t0]), np.array([m]), sol[:, 0], T[:, 0],
                                       worst, statics.linear_status(sol), sol[:, 6], (), None)
    assert not code.any() and messages == ()
    def judged(*args):
        raise AssertionError("judged")
    monkeypatch.setattr(statics, "_verdicts", judged)
    assert (statics.solve_grid(mech, ts, tp).status == "solved").all()
    with pytest.raises(AssertionError, match="judged"):          # near the critical load they are judged
        statics.solve_grid(near_critical(mech, 1e-3), ts, tp)


def test_grid_solutions__lazy_fields_are_the_per_pose_numbers_and_behave_as_fields(mech):
    # A grid judged per theta_p row lays theta_s, the row numbers and the lengths out per pose on
    # first use (result.GridSolutions): they must be the per-pose path's numbers, pose by pose,
    # computed once, and survive pickling (before first use) and dataclasses.replace.
    import dataclasses
    import pickle
    from neckopt.result import GridSolutions
    from neckopt.statics import solve_grid
    ts, tp = np.radians(np.arange(0, 360, 15.0)), np.radians([0.0, 5.0, 12.0, 20.0])
    TP, TS = np.meshgrid(tp, ts, indexing="ij")
    soft = mech.replace(spring=dataclasses.replace(mech.spring, rate=2e5))       # buckled rows: NaN numbers
    for m, status in ((mech, "solved"), (soft, "buckled")):
        grid = solve_grid(m, ts, tp)
        fresh = pickle.loads(pickle.dumps(solve_grid(m, ts, tp)))
        each = solve_poses(m, TS.ravel(), TP.ravel())
        assert isinstance(grid, GridSolutions) and len(grid) == len(fresh) == TS.size
        assert set(grid.status) == {status} and list(grid.status) == list(each.status)
        for g in (grid, fresh):
            np.testing.assert_array_equal(g.theta_s, TS.ravel())
            np.testing.assert_array_equal(g.theta_p, TP.ravel())
            for name in ("s0", "F1", "M", "spine_residual", "tensions", "lengths"):
                np.testing.assert_allclose(getattr(g, name), getattr(each, name), rtol=1e-12, atol=1e-15,
                                           err_msg=name)
        assert grid.lengths is grid.lengths and grid.s0 is grid.s0                  # laid out once
    eager = dataclasses.replace(grid, residual=grid.residual + 1.0)
    assert "_rows" not in vars(eager)
    np.testing.assert_array_equal(eager.lengths, grid.lengths)
    np.testing.assert_array_equal(eager.residual, grid.residual + 1.0)


def test_model_by_substitution__bit_identical_to_building_it_with_the_spring(mech):
    # build_model substitutes the spring's numbers into one symbolic model; the closed form
    # built with the numbers directly (what build_model did before) must give the same bits.
    import dataclasses
    import casadi as ca
    from neckopt import model
    rng = np.random.default_rng(5)
    for rate in (mech.spring.rate, 3777.7):
        sp = dataclasses.replace(mech.spring, rate=rate)
        built = model._build_model(sp, mech.gravity)
        cf = model.closed_form(sp, mech.gravity)
        theta_s, theta_p, t0, m, h, a, b = cf.pose
        s0, F1, M, S, delta = cf.unknowns
        direct = {"linear_inplane": ca.Function("d", [theta_p, t0, m, h, a, b], list(cf.solution)),
                  "tensions": ca.Function("d", [theta_s, theta_p, t0, s0, S, delta, a, b],
                                          [cf.Tprime * cf.lengths, cf.lengths])}
        for name, ref in direct.items():
            f = getattr(built, name)
            args = [rng.uniform(0.01, 0.3, (1, 200)) for _ in range(f.n_in())]
            for x, y in zip(f.map(200)(*args), ref.map(200)(*args)):
                np.testing.assert_array_equal(np.array(x), np.array(y))
