"""Workspace of the general mechanism (SPEC 5): any layout, the rod, the tension distributions,
the existence criterion `feasible_any` and the layout's symmetry."""
import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

from neckopt import InputError, load_config, solve_poses
from neckopt.cli import main
from neckopt.config import Limits, Payload
from neckopt.general import build_general
from neckopt.workspace import _box_candidates, analyse, grid_angles, layout_symmetries
from neckopt import figures

from conftest import ROOT

GRID = (24, 5)
BOX = Payload((0.05, 1.5), (0.0, 0.15))


def _config(name, **changes):
    return load_config(ROOT / "configs" / f"{name}.yaml").replace(**changes)


@pytest.fixture(scope="module")
def tri():
    # Limits that cut through the workspace of the three cables (tensions ~10-32 N here).
    return _config("tri120", payload=BOX, limits=Limits(9.0, 30.0))


@pytest.fixture(scope="module")
def hex6():
    return _config("hex60", payload=BOX, limits=Limits(4.0, 14.0))


@pytest.fixture(scope="module")
def tri_ws(tri):
    return analyse(tri, GRID)


@pytest.fixture(scope="module")
def hex_ws(hex6):
    return analyse(hex6, GRID)


def _full_grid(ws):
    return ws.nominal.theta_s, ws.nominal.theta_p


@pytest.mark.parametrize("which", ["tri_ws", "hex_ws"])
def test_general_workspace__completes_consistent_counts__tri120_and_hex60(request, which):
    ws = request.getfixturevalue(which)
    s = ws.summary()
    n = ws.nominal
    assert (n.status == "solved").all()
    assert np.nanmax(n.residual) <= 1e-9
    assert ws.low.shape == ws.high.shape == (120, ws.mechanism.n_cables)
    assert s["poses"] == 120 and s["feasible"] == int(ws.feasible.sum())
    assert 0 < s["feasible"] < 120                       # the limits cut through this workspace
    # min-norm applies the limits: its verdict is the existence criterion itself.
    assert s["distribution"] == "min-norm"
    assert np.array_equal(ws.feasible_any, ws.feasible) and s["feasible_any"] == s["feasible"]
    assert s["fraction_any"] == pytest.approx(s["feasible_any"] / 120)
    assert s["certified"] is False and s["verdict"] == "grid only"
    assert "no continuous search or certificate" in s["certificate"]["reason"]
    assert s["confirmed_by_local_search"] is False
    assert s["max_abs_twist"] == pytest.approx(np.nanmax(np.abs(ws.parasitic["twist"][0])))
    assert s["max_abs_s_perp"] > 0 and s["parasitic"]["twist"]["theta_p_deg"] > 0
    json.dumps(s)                                        # serialisable as it stands


@pytest.mark.parametrize("which", ["tri", "hex6"])
def test_general_workspace__symmetry_reduced_grid_equals_a_full_solve(request, which):
    # The grid is solved at the orbit representatives of theta_s and mapped; a direct solve of
    # every pose at the nominal payload must give the same numbers.
    mech = request.getfixturevalue(which)
    ws = analyse(mech, GRID)
    assert ws.symmetry["grid_reduction"]["solved_theta_s"] < GRID[0]
    ts, tp = _full_grid(ws)
    direct = solve_poses(mech, ts, tp)
    np.testing.assert_allclose(ws.nominal.tensions, direct.tensions, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ws.nominal.lengths, direct.lengths, rtol=0, atol=1e-12)
    for name in ("s_perp", "twist", "F_perp", "M_perp", "M_z"):
        np.testing.assert_allclose(ws.nominal.out_of_plane(name), direct.out_of_plane(name), rtol=0, atol=1e-10)
    assert np.array_equal(ws.nominal.feasible, direct.feasible)


@pytest.mark.parametrize("ns,used,solved", [(9, 3, 3), (7, 1, 7)])
def test_general_workspace__grid_not_invariant_under_every_symmetry__uses_the_subgroup(tri, ns, used, solved):
    # 40-degree steps are invariant under the rotations by 120 degrees but not under tri120's
    # mirrors (at 30, 90, 150 degrees); 360/7-degree steps under none but the identity.
    ws = analyse(tri, (ns, 2))
    red = ws.symmetry["grid_reduction"]
    assert (red["symmetries_used"], red["solved_theta_s"], red["of_theta_s"]) == (used, solved, ns)
    ts, tp = _full_grid(ws)
    direct = solve_poses(tri, ts, tp)
    np.testing.assert_allclose(ws.nominal.tensions, direct.tensions, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ws.nominal.out_of_plane("twist"), direct.out_of_plane("twist"), rtol=0, atol=1e-10)


def test_layout_symmetries__the_groups_of_the_shipped_and_broken_layouts(mech):
    kinds = lambda m: sorted(g.kind for g in layout_symmetries(m))          # noqa: E731
    assert kinds(mech) == ["mirror"] * 4 + ["rotation"] * 4
    assert kinds(_config("tri120")) == ["mirror"] * 3 + ["rotation"] * 3
    assert kinds(_config("hex60")) == ["mirror"] * 6 + ["rotation"] * 6
    turned = _config("tri120", platform_angles=tuple(math.radians(a) for a in (95, 215, 335)))
    assert kinds(turned) == ["rotation"] * 3                               # a turned platform has no mirror
    one_radius = _config("tri120", base_radii=(0.06, 0.06, 0.07))
    syms = layout_symmetries(one_radius)
    assert [(g.kind, g.perm) for g in syms] == [("rotation", (0, 1, 2)), ("mirror", (1, 0, 2))]
    assert math.degrees(syms[1].angle) == pytest.approx(150.0)


SYMMETRY_CASES = [
    ("tri120", {}, "linear"),
    ("hex60", {}, "linear"),
    ("tri120", {"platform_angles": tuple(math.radians(a) for a in (95, 215, 335))}, "linear"),
    ("tri120", {"base_radii": (0.06, 0.06, 0.07)}, "linear"),
    ("tri120", {}, "rod"),
]


@pytest.mark.parametrize("name,changes,model", SYMMETRY_CASES)
def test_layout_symmetries__map_solutions_onto_permuted_solutions(name, changes, model):
    # The proof the reduction rests on: for every symmetry g, the pose at g(theta_s) is the pose at
    # theta_s with the cables permuted, and the out-of-plane motion and loads flipped by mirrors.
    mech = _config(name, **changes)
    rng = np.random.default_rng(7)
    k = 4 if model == "rod" else 12
    ts = rng.uniform(0, 2 * np.pi, k)
    tp = rng.uniform(0.02, 0.35, k)
    kw = dict(model=model, mass=0.8, com_height=0.12)         # a heavy head above o: visible twist
    base = solve_poses(mech, ts, tp, **kw)
    assert base.success.all()
    # The flip under mirrors is tested only if the twist stands out of the tolerance (hex60's
    # min-norm solutions twist least: ~6e-7 rad at most here).
    assert np.nanmax(np.abs(base.out_of_plane("twist"))) > 1e-8
    syms = layout_symmetries(mech)
    assert len(syms) > 1
    mapped = solve_poses(mech, np.concatenate([g.theta_s_map(ts) for g in syms]), np.tile(tp, len(syms)), **kw)
    assert mapped.success.all()
    for j, g in enumerate(syms):
        at = slice(j * k, (j + 1) * k)
        np.testing.assert_allclose(mapped.tensions[at][:, list(g.perm)], base.tensions, rtol=0, atol=1e-10)
        np.testing.assert_allclose(mapped.lengths[at][:, list(g.perm)], base.lengths, rtol=0, atol=1e-12)
        for field in ("s0", "F1", "F2", "M"):
            np.testing.assert_allclose(getattr(mapped, field)[at], getattr(base, field), rtol=0, atol=1e-10)
        for field in ("s_perp", "twist", "F_perp", "M_perp", "M_z"):
            np.testing.assert_allclose(mapped.out_of_plane(field)[at], g.sign * base.out_of_plane(field),
                                       rtol=0, atol=1e-10)


def test_payload_set__tri120__box_grid_extremes_against_a_7x7_brute_force(tri, tri_ws):
    ws = tri_ws
    ts, tp = _full_grid(ws)
    n = ws.nominal
    assert np.all(ws.low <= n.tensions + 1e-12) and np.all(n.tensions <= ws.high + 1e-12)
    masses, heights = np.linspace(0.05, 1.5, 7), np.linspace(0.0, 0.15, 7)
    M, H = (a.ravel() for a in np.meshgrid(masses, heights, indexing="ij"))
    brute = solve_poses(tri, np.tile(ts, len(M)), np.tile(tp, len(M)), mass=np.repeat(M, len(ts)),
                        com_height=np.repeat(H, len(ts)))
    assert brute.success.all() and np.nanmax(brute.residual) <= 1e-9
    T = brute.tensions.reshape(len(M), len(ts), 3)
    # The box grid (3 x 3) is a subset of the 7 x 7 sample: exactly its extremes there ...
    box = np.isin(M, masses[::3]) & np.isin(H, heights[::3])
    assert box.sum() == len(_box_candidates(tri)) == 9
    np.testing.assert_allclose(ws.low, T[box].min(axis=0), rtol=0, atol=1e-10)
    np.testing.assert_allclose(ws.high, T[box].max(axis=0), rtol=0, atol=1e-10)
    # ... and, not polished by an NLP, it may only be inside the brute force's range, and close:
    # the tensions are nearly linear in (m, h) on this box.
    assert np.all(T.min(axis=0) <= ws.low + 1e-10) and np.all(ws.high <= T.max(axis=0) + 1e-10)
    np.testing.assert_allclose(ws.low, T.min(axis=0), rtol=1e-3)
    np.testing.assert_allclose(ws.high, T.max(axis=0), rtol=1e-3)
    verdict = np.all((T[box] >= 9.0) & (T[box] <= 30.0), axis=(0, 2))
    assert np.array_equal(ws.feasible, verdict)


def test_existence_criterion__centered_distribution_hex60__feasible_within_feasible_any(hex6):
    ws = analyse(hex6, (12, 3), distribution="centered")
    s = ws.summary()
    assert s["distribution"] == "centered" and "elsewhere min-norm with the tension limits" in s["feasible_any_reason"]
    assert np.all(ws.feasible <= ws.feasible_any)
    # Centered keeps every tension in the limits wherever that is possible at all.
    assert np.array_equal(ws.feasible, ws.feasible_any)
    assert np.nanmax(ws.nominal.residual) <= 1e-9


@pytest.fixture(scope="module")
def paper20(mech):
    return analyse(mech.replace(limits=Limits(0.0, 20.0)), (72, 30))


def test_remark1__paper_layout_tension_max_20__planar_count_and_a_larger_true_workspace(paper20):
    # The numbers: the planar distribution allows 1152 of the 2160 poses with
    # tension_max 20 N; some distribution within [0, 20] N exists on at least those.
    ws = paper20
    s = ws.summary()
    assert s["poses"] == 2160 and s["feasible"] == 1152 and s["distribution"] == "planar"
    assert np.all(ws.feasible <= ws.feasible_any)
    assert s["feasible_any"] > s["feasible"]
    # Each pose counted by the existence criterion has a min-norm solution inside [0, 20] N.
    extra = ws.feasible_any & ~ws.feasible
    check = solve_poses(ws.mechanism, ws.nominal.theta_s[extra], ws.nominal.theta_p[extra], distribution="min-norm")
    assert check.feasible.all() and np.nanmax(check.residual) <= 1e-9
    assert np.nanmax(check.tensions) <= 20.0


def test_remark1__existence_criterion_agrees_with_scipy_slsqp_on_its_boundary(paper20):
    # An independent optimiser (scipy's SLSQP) on the same equations (SPEC 5's linear spine):
    # the least violation t of the limits, min t s.t. balance, -t <= T_i <= 20 + t, at every pose
    # next to the boundary of feasible_any in theta_p. Some distribution exists iff t <= 0.
    ws = paper20
    mech = ws.mechanism
    fa = ws.feasible_any.reshape(30, 72)
    change = fa[:-1] != fa[1:]
    edge = np.zeros_like(fa)
    edge[:-1] |= change
    edge[1:] |= change
    idx = np.flatnonzero(edge.ravel())
    assert len(idx) > 50
    gm = build_general(mech, "linear")
    z, q = ca.SX.sym("z", gm.nz), ca.SX.sym("q", 7)
    g = gm.residual(z, q)
    F = ca.Function("balance", [z, q], [g, ca.jacobian(g, z)])
    scale = gm.tension_scale()
    sel = np.zeros((2 * mech.n_cables, gm.nz + 1))
    sel[:, gm.t_slice] = np.vstack([np.eye(mech.n_cables), -np.eye(mech.n_cables)])
    sel[:, -1] = 1.0
    ceiling = np.r_[np.zeros(4), np.full(4, 20.0 / scale)]     # T_i + t >= 0, 20 + t - T_i >= 0 (scaled)
    start = solve_poses(mech, ws.nominal.theta_s[idx], ws.nominal.theta_p[idx], distribution="min-norm")
    for n, k in enumerate(idx):
        ts = ws.nominal.theta_s[k]
        qk = [ts, ws.nominal.theta_p[k], mech.t0, 0.05, 0.0, mech.base_radius, mech.platform_radius]
        s0, sp = start.s0[n], start.s_perp[n]
        x0 = np.r_[(s0 * np.cos(ts) - sp * np.sin(ts)) / gm.scale[0], (s0 * np.sin(ts) + sp * np.cos(ts)) / gm.scale[1],
                   start.twist[n] / gm.scale[2], start.tensions[n] / scale, 0.0]
        x0[-1] = max(0.0, x0[gm.t_slice].max() - 20.0 / scale, -x0[gm.t_slice].min()) + 0.01
        res = minimize(lambda x: x[-1], x0, jac=lambda x: np.r_[np.zeros(gm.nz), 1.0], method="SLSQP",
                       constraints=[{"type": "eq", "fun": lambda x: np.array(F(x[:-1], qk)[0]).ravel(),
                                     "jac": lambda x: np.c_[np.array(F(x[:-1], qk)[1]), np.zeros(6)]},
                                    {"type": "ineq", "fun": lambda x: sel @ x + ceiling, "jac": lambda x: sel}],
                       options={"ftol": 1e-13, "maxiter": 200})
        assert res.success
        violation = res.x[-1] * scale                      # N
        assert (violation <= 1e-6) == ws.feasible_any[k], (k, violation)
        assert abs(violation) > 1e-3                       # no pose on the fence: the verdict is clear


def test_paper_default_workspace__unchanged_with_the_new_fields(mech):
    s = analyse(mech, (72, 30)).summary()
    assert (s["poses"], s["feasible"], s["verdict"], s["limiting_cable"]) == (2160, 2160, "certified", 2)
    assert f"{s['min_tension']:.6g}" == "10.1509" and f"{s['max_tension']:.6g}" == "22.4764"
    assert s["distribution"] == "planar" and s["feasible_any"] == 2160 and s["fraction_any"] == 1.0
    assert s["max_abs_s_perp"] == 0.0 and s["max_abs_twist"] == 0.0
    assert s["symmetry"]["order"] == 8


def test_elastica__planar_only__feasible_any_not_decided(mech):
    s = analyse(mech, (6, 3), model="elastica").summary()
    assert s["feasible_any"] is None and "planar" in s["feasible_any_reason"]


def test_elastica_on_hex60__planar__feasible_any_not_decided_where_planar_fails():
    # A tension limit that planar breaks at the larger bends: no other distribution exists for the
    # elastica, so feasible_any is not decided (not a crash in a min-norm it does not have).
    mech = _config("hex60")
    mech = mech.replace(limits=Limits(0.0, 14.0))
    ws = analyse(mech, (12, 3), model="elastica")
    s = ws.summary()
    assert s["distribution"] == "planar" and s["feasible_any"] is None and "planar" in s["feasible_any_reason"]
    assert 0 < s["feasible"] < s["poses"] and s["no_equilibrium"] == 0
    direct = solve_poses(mech, ws.nominal.theta_s, ws.nominal.theta_p, model="elastica")
    np.testing.assert_allclose(ws.nominal.tensions, direct.tensions, rtol=1e-12)


@pytest.mark.parametrize("model,distribution,expect", [
    ("linear", "planar", "planar"), ("elastica", None, "elastica"), ("linear", "centered", "tension_max")])
def test_general_workspace__distribution_that_cannot_be_used__input_error(model, distribution, expect):
    with pytest.raises(InputError, match=expect):
        analyse(_config("tri120"), (6, 2), model=model, distribution=distribution)


def test_general_workspace__rod_through_the_cli(tmp_path, capsys):
    out = tmp_path / "rod"
    assert main(["workspace", str(ROOT / "configs" / "tri120.yaml"), "--model", "rod", "--grid", "6x2",
                 "--json", "--quiet", "--out", str(out)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["model"] == "rod" and s["poses"] == 12 and s["verdict"] == "grid only"
    assert s["feasible_any"] == s["feasible"]
    assert json.loads((out / "summary.json").read_text())["max_abs_twist"] == s["max_abs_twist"]
    for png in ("feasibility.png", "cables.png", "cables_fixed_bend.png", "tension_measures.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figures__six_cables_and_the_parasitic_map(hex_ws):
    ns, np_ = GRID
    T = hex_ws.nominal.tensions.reshape(np_, ns, 6)
    L = hex_ws.nominal.lengths.reshape(np_, ns, 6)
    for png in (figures.cable_surfaces(hex_ws.theta_s, hex_ws.theta_p, T, L, "hex60"),
                figures.cable_curves(hex_ws.theta_s, T[-1], L[-1], hex_ws.theta_p[-1], "hex60"),
                figures.sum_max_maps(hex_ws.theta_s, hex_ws.theta_p, T, "hex60"),
                figures.parasitic_maps(hex_ws.theta_s, hex_ws.theta_p,
                                       hex_ws.nominal.out_of_plane("s_perp").reshape(np_, ns),
                                       hex_ws.nominal.out_of_plane("twist").reshape(np_, ns), "hex60")):
        assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_grid_angles_unchanged_by_the_general_path():
    ts, tp = grid_angles(4, 2, math.radians(10))
    np.testing.assert_allclose(np.degrees(ts), [0, 90, 180, 270])
    np.testing.assert_allclose(np.degrees(tp), [5, 10])
