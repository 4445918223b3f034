"""The `planar` distribution on equally spaced layouts other than the paper's (SPEC 5): five and
six cables (the least sum T^2 among the planar solutions) and a turned four-cable layout (the
paper's (13), i.e. the paper's mechanism turned), against independent scipy solutions written
here from SPEC 5's equations with tests/reference_general.py's balance, spine and rod."""
import json
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

import neckopt
import reference_general as ref
from conftest import DEG, PROTOTYPE, ROOT, run

HEX = ROOT / "configs" / "hex60.yaml"
TRI = ROOT / "configs" / "tri120.yaml"
PENTA = (90, 162, 234, 306, 18)              # five cables 72 deg apart, cable 1 on +y
T0 = 0.085
F0 = 4153 * (0.1016 - T0)                    # K (l0 - t0), N
OUT_OF_PLANE = ("s_perp", "twist", "F_perp", "M_perp", "M_z")


@pytest.fixture(autouse=True, scope="module")
def _casadi_vm():
    """The CasADi VM for the Python-level solves (a handful of poses; compiling the rod's KKT
    system takes minutes). The command-line tests below compile as the CLI does."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NECKOPT_JIT", "0")
        yield


def layout_of(angles):
    """(neckopt Mechanism, reference (layout, spring, payload)) of hex60's spring and radii with
    the cable angles `angles` (degrees; the platform's the same)."""
    rad = tuple(a * DEG for a in angles)
    mech = neckopt.load_config(HEX).replace(cable_angles=rad, platform_angles=rad)
    layout, spring, payload, _ = ref.load_mechanism(HEX, cable_angles_deg=list(angles))
    return mech, (layout, spring, payload)


def pose(ts_deg, tp_deg):
    return {"theta_s": ts_deg * DEG, "theta_p": tp_deg * DEG, "t0": T0}


def balance_of(sol, layout, payload, ts_deg, tp_deg):
    """The six components of (1')-(2') at the reported solution, by the reference's balance."""
    Ftip, Mtip = ref.tip_wrench(ts_deg * DEG, sol.F1, sol.F_perp, sol.F2, sol.M, sol.M_perp, sol.M_z)
    return ref.balance_residual(layout, payload, pose(ts_deg, tp_deg), sol.s0, sol.s_perp, sol.twist,
                                np.array(sol.tensions), Ftip, Mtip)


# --- independent least-norm references -------------------------------------------------------------

def ref_linear_planar(layout, spring, pose_, payload):
    """min sum T^2 over (s0, F1, M, T) meeting the 8 planar equations of the linear spine (six
    balance components with s_perp = psi = F_perp = M_perp = M_z = 0, two end conditions): a
    feasible point by least squares, an independent subset of the (rank-deficient) equations
    chosen there by pivoted QR, then SLSQP and a KKT polish."""
    res = lambda z: ref._planar_linear_residual(z, layout, spring, pose_, payload)
    x0 = np.zeros(3 + layout["N"])
    J = ref._cstep_jac(res, x0)
    x0[1:] = np.linalg.lstsq(J[:, 1:], -res(x0), rcond=None)[0]
    return _least_norm_planar(res, x0, 1e-12)


def _least_norm_planar(res, x0, tol):
    """min sum T^2 over (s0, F1, M, T) with res = 0, from x0 (see ref_linear_planar)."""
    n = len(x0) - 3
    scale = np.array([1e-2, 10, 0.5] + [10.0] * n)
    feas = least_squares(res, x0, jac=lambda z: ref._cstep_jac(res, z), method="trf", x_scale=scale,
                         xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    rows = ref._independent_rows(ref._cstep_jac(res, feas))
    x, info = ref._min_norm(lambda z: res(z)[rows], feas, np.arange(3, 3 + n), -np.inf, None, scale)
    assert info["kkt_residual"] < 1e-9 and np.abs(res(x)).max() < tol
    return {"s0": x[0], "F1": x[1], "M": x[2], "T": x[3:], "rows": rows}


def ref_elastica_planar(layout, spring, pose_, payload):
    """The elastica's (18): min sum T^2 over (s0, F1, M, T) meeting the six balance components
    and its two top conditions by DOP853 shooting from the base, started from the linear spine's
    planar solution; the same subset-and-KKT route as ref_linear_planar."""
    res = lambda z: ref._planar_elastica_residual(z, layout, spring, pose_, payload)
    lin = ref_linear_planar(layout, spring, pose_, payload)
    return _least_norm_planar(res, np.r_[lin["s0"], lin["F1"], lin["M"], lin["T"]], 1e-11)


def ref_rod_planar(layout, spring, pose_, payload):
    """The rod's: min sum T^2 over (F1, F2, M, s0, T) meeting the 12 rod equations (balance, tip
    position and orientation by DOP853 shooting) with the out-of-plane unknowns zero; started
    from the linear spine's planar solution."""
    n = layout["N"]
    names = ref._ROD_PLANAR
    lin = ref_linear_planar(layout, spring, pose_, payload)
    lin["F2"] = ref.linear_constants(spring, pose_["t0"])[2]
    jac = ref._rod_jac_factory(names, layout, spring, pose_, payload, False)
    scale = ref._rod_scale(names, n)
    feas, _, _, ok = ref._gauss_newton(jac, ref._rod_guess_from_linear(lin, names), scale)
    assert ok
    rows = ref._independent_rows(jac(feas)[1])
    sub = lambda z: tuple(v[rows] for v in jac(z))
    x, info = ref._min_norm(lambda z: sub(z)[0], feas, np.arange(4, 4 + n), -np.inf, None, scale, jac=sub)
    # stationarity to 1e-9 of the objective's gradient 2 T (the shooting's derivatives set it)
    assert info["kkt_residual"] < 1e-9 * 2 * np.abs(x[4:]).max() and np.abs(jac(x)[0]).max() < 1e-10
    return dict(zip(names, x[:4]), T=x[4:])


# --- the rank: why two odd rows replace three out-of-plane ones ------------------------------------

@pytest.mark.parametrize("angles", [PENTA, (90, 150, 210, 270, 330, 30), (0, 45, 90, 135, 180, 225, 270, 315)])
@pytest.mark.parametrize("ts, tp, s0", [(20, 15, 0.012), (37, 45, 0.03), (0, 0, 0.0), (90, 5, -0.004)])
def test_out_of_plane_balance__rank_two__zero_exactly_when_the_odd_harmonics_are(angles, ts, tp, s0):
    """SPEC 5's out-of-plane components (force along omega, moments about e_s and e_z) with
    s_perp = psi = 0 and no out-of-plane loads, as a linear map of T at any s0: of rank two on an
    equally spaced layout of N >= 5, and zero for every T whose T' = T / l has no sin(alpha -
    theta_s) and sin 2(alpha - theta_s) harmonics (the PlanarSystem's two rows)."""
    _, (layout, spring, payload) = layout_of(angles)
    n = len(angles)
    p = pose(ts, tp)
    e_s = np.array([math.cos(ts * DEG), math.sin(ts * DEG), 0.0])
    omega = np.array([-e_s[1], e_s[0], 0.0])
    R, pos = ref.platform_transform(p, s0, 0.0, 0.0)
    lengths = ref.cables(layout, R, pos)[1]

    def out_of_plane(T):
        # no payload, no spine loads: the cables' part of the balance only
        r = ref.balance_residual(layout, dict(payload, m=0.0), p, s0, 0.0, 0.0, T, np.zeros(3), np.zeros(3))
        return np.array([r[:3] @ omega, r[3:] @ e_s, r[5]])
    A = np.column_stack([out_of_plane(e) for e in np.eye(n)])
    sv = np.linalg.svd(A, compute_uv=False)
    # rank two when bent (one straight: sin 2 is not seen there, and by the symmetry about the
    # axis the least-norm tensions are all equal, so it has none either)
    assert sv[2] <= 1e-13 * sv[0] and bool(sv[1] >= 1e-3 * sv[0]) == (tp > 0), sv
    alpha = np.radians(angles) - ts * DEG
    odd = np.vstack([np.sin(alpha), np.sin(2 * alpha)]) / lengths          # rows acting on T
    rng = np.random.default_rng(len(angles) + ts)
    T = rng.uniform(5, 20, n)
    T -= odd.T @ np.linalg.solve(odd @ odd.T, odd @ T)
    assert np.abs(odd @ T).max() < 1e-12
    assert np.abs(out_of_plane(T)).max() <= 1e-13 * F0 * T0
    # ... and the first harmonic is seen: 1 N of it is not balanced out of the plane
    assert np.abs(out_of_plane(T + np.sin(alpha))).max() > 1e-3 * T0


# --- balance, zero out-of-plane loads, least sum T^2 ----------------------------------------------

BENDS = ((20, 15), (0, 20), (37, 5), (200, 45), (90, 30))


@pytest.mark.parametrize("angles", [(90, 150, 210, 270, 330, 30), PENTA])
def test_linear__balanced_planar_and_the_least_sum_of_squares(angles):
    mech, (layout, spring, payload) = layout_of(angles)
    ts, tp = (np.array(v, dtype=float) for v in zip(*BENDS))
    sols = neckopt.solve_poses(mech, ts * DEG, tp * DEG, distribution="planar")
    for k, (s, p) in enumerate(BENDS):
        sol = sols[k]
        assert sol.status == "solved" and sol.distribution == "planar", (p, sol.message)
        assert sol.residual <= 1e-9 and np.abs(balance_of(sol, layout, payload, s, p)).max() <= 1e-9
        # zero as the distribution imposes; the reference's balance above holds with them
        assert all(getattr(sol, k) == 0 for k in OUT_OF_PLANE)
        want = ref_linear_planar(layout, spring, pose(s, p), payload)
        np.testing.assert_allclose(sol.tensions, want["T"], rtol=1e-9, atol=1e-9, err_msg=str((s, p)))
        assert sol.s0 == pytest.approx(want["s0"], rel=1e-9, abs=1e-12)
        assert (sol.F1, sol.M) == pytest.approx((want["F1"], want["M"]), rel=1e-9, abs=1e-9)
    # the straight spine: equal tensions carry F2 - m g, l / t0 each
    straight = neckopt.solve(mech, 18 * DEG, 0.0, distribution="planar")
    assert straight.status == "solved" and abs(straight.s0) <= 1e-15
    share = (straight.F2 - payload["m"] * payload["g"]) / len(angles) * math.hypot(0.06 - 0.05, T0) / T0
    np.testing.assert_allclose(straight.tensions, share, rtol=1e-12)


@pytest.mark.parametrize("angles", [(90, 150, 210, 270, 330, 30), PENTA])
def test_linear__below_another_planar_distribution_and_min_norm_below_it(angles):
    """The chosen planar solution has a smaller sum T^2 than another planar one -- the ansatz
    T_i = (S + (delta/2) cos(alpha_i - theta_s)) l_i of planar_exists, solved by the reference's
    planar equations -- and min-norm, without the planar restriction, a smaller one still; equal
    where theta_s is a mirror of the layout (there the least-norm solution is planar by symmetry)."""
    mech, (layout, spring, payload) = layout_of(angles)
    for ts, tp in ((20, 15), (200, 45)):
        p = pose(ts, tp)
        c = np.cos(np.radians(angles) - ts * DEG)

        def ansatz(y):          # y = (s0, F1, M, S, delta)
            R, pos = ref.platform_transform(p, y[0], 0.0, 0.0)
            T = (y[3] + y[4] / 2 * c) * ref.cables(layout, R, pos)[1]
            return ref._planar_linear_residual(np.r_[y[:3], T], layout, spring, p, payload), T
        y = least_squares(lambda y: ansatz(y)[0], np.array([0.01, 0, 0, 200, 0]), method="lm",
                          x_scale=np.array([1e-2, 10, 0.5, 100, 100]), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        r, T_ansatz = ansatz(y)
        assert np.abs(r).max() <= 1e-9
        sol = neckopt.solve(mech, ts * DEG, tp * DEG, distribution="planar")
        mn = neckopt.solve(mech, ts * DEG, tp * DEG, distribution="min-norm")
        assert np.sum(np.square(mn.tensions)) < np.sum(np.square(sol.tensions)) < np.sum(T_ansatz ** 2) - 1e-6
    mirror = neckopt.solve(mech, 90 * DEG, 20 * DEG, distribution="planar")
    mn = neckopt.solve(mech, 90 * DEG, 20 * DEG, distribution="min-norm")
    np.testing.assert_allclose(mirror.tensions, mn.tensions, rtol=1e-10)


@pytest.mark.parametrize("angles, bends", [((90, 150, 210, 270, 330, 30), ((20, 20), (37, 45))),
                                           (PENTA, ((20, 20),))])
def test_rod__balanced_planar_and_the_least_sum_of_squares(angles, bends):
    mech, (layout, spring, payload) = layout_of(angles)
    ts, tp = (np.array(v, dtype=float) for v in zip(*bends))
    sols = neckopt.solve_poses(mech, ts * DEG, tp * DEG, model="rod", distribution="planar")
    for k, (s, p) in enumerate(bends):
        sol = sols[k]
        assert sol.status == "solved" and sol.distribution == "planar", (p, sol.message)
        assert sol.residual <= 1e-9 and np.abs(balance_of(sol, layout, payload, s, p)).max() <= 1e-9
        assert sol.spine_residual <= 1e-9
        # zero as the distribution imposes; the reference's balance above holds with them
        assert all(getattr(sol, k) == 0 for k in OUT_OF_PLANE)
        want = ref_rod_planar(layout, spring, pose(s, p), payload)
        np.testing.assert_allclose(sol.tensions, want["T"], rtol=1e-5, atol=1e-9 * F0, err_msg=str((s, p)))
        for name in ("s0", "F1", "F2", "M"):
            assert getattr(sol, name) == pytest.approx(want[name], rel=1e-5), (s, p, name)


def test_turned_four_cables__the_paper_mechanism_turned():
    """Four cables 90 deg apart turned by 25 deg: planar is the paper's (13) there, so every pose
    gives the paper layout's tensions at theta_s - 25 deg (SPEC 2's closed form), also where
    theta_s meets a cable (where (13) chooses among the planar solutions)."""
    paper = neckopt.load_config(PROTOTYPE)
    turned = paper.replace(cable_angles=tuple(a + 25 * DEG for a in paper.cable_angles),
                           platform_angles=tuple(a + 25 * DEG for a in paper.cable_angles))
    assert not turned.is_paper_layout
    ts = np.array([0, 20, 37, 90, 200, 270]) * DEG
    tp = np.array([20, 20, 5, 10, 45, 0.01]) * DEG
    got = neckopt.solve_poses(turned, ts + 25 * DEG, tp, distribution="planar")
    want = neckopt.solve_poses(paper, ts, tp)
    assert (got.distribution, want.method) == ("planar", "closed-form")
    assert (got.status == "solved").all() and (got.residual <= 1e-9).all()
    np.testing.assert_allclose(got.tensions, want.tensions, rtol=1e-9)
    np.testing.assert_allclose(got.s0, want.s0, rtol=1e-9, atol=1e-15)


# --- the elastica where planar exists (SPEC 5) ----------------------------------------------------

@pytest.mark.parametrize("angles, poses", [((90, 150, 210, 270, 330, 30), [(20, 20), (37, 5), (90, 45), (200, 30)]),
                                           (PENTA, [(20, 20), (90, 45)])])
def test_elastica_planar__matches_the_shooting_reference(angles, poses):
    """Six and five cables under the graph-form elastica (18) (collocated, default nodes) against
    DOP853 shooting of (18) with the least sum T^2 (ref_elastica_planar): 4e-9 relative at 45 deg
    (the collocation's own error), 1e-12 below."""
    mech, (layout, spring, payload) = layout_of(angles)
    ts, tp = (np.array(v, dtype=float) * DEG for v in zip(*poses))
    sols = neckopt.solve_poses(mech, ts, tp, model="elastica")
    assert (sols.distribution, sols.method) == ("planar", "newton")
    for k, (s, p) in enumerate(poses):
        sol = sols[k]
        assert sol.status == "solved" and sol.residual <= 1e-9 and sol.spine_residual <= 1e-6 * F0 * T0, sol.message
        assert all(getattr(sol, name) == 0 for name in OUT_OF_PLANE)
        want = ref_elastica_planar(layout, spring, pose(s, p), payload)
        np.testing.assert_allclose(sol.tensions, want["T"], rtol=1e-7, err_msg=str((s, p)))
        for name in ("s0", "F1", "M"):
            assert getattr(sol, name) == pytest.approx(want[name], rel=1e-7), (s, p, name)
        assert np.abs(balance_of(sol, layout, payload, s, p)).max() <= 1e-9


def test_elastica_planar__turned_four_cables__the_paper_elastica_turned():
    """The planar system's elastica on four cables turned by 10 deg is the paper layout's
    elastica (its own in-plane Newton, statics.py) at theta_s - 10 deg, pose by pose, down to the
    verdict where the collocation no longer resolves (18) (55 deg at the default nodes)."""
    paper = neckopt.load_config(PROTOTYPE)
    turned = paper.replace(cable_angles=tuple(a + 10 * DEG for a in paper.cable_angles),
                           platform_angles=tuple(a + 10 * DEG for a in paper.cable_angles))
    ts = np.array([0, 20, 37, 90, 200, 200]) * DEG
    tp = np.array([0, 20, 10, 45, 30, 55]) * DEG
    got = neckopt.solve_poses(turned, ts + 10 * DEG, tp, model="elastica")
    want = neckopt.solve_poses(paper, ts, tp, model="elastica")
    np.testing.assert_array_equal(got.status, want.status)
    assert list(got.status).count("failed") == 1 and "collocation unresolved" in got.messages[-1]
    ok = want.status == "solved"
    np.testing.assert_allclose(got.tensions[ok], want.tensions[ok], rtol=1e-11)
    np.testing.assert_allclose(got.s0[ok], want.s0[ok], rtol=1e-11, atol=1e-16)
    # |(18)| between the nodes of two Newton solutions of the same collocation: equal to the
    # equations' convergence test (1e-11 of F0 t0 ~ 6e-11 N m)
    np.testing.assert_allclose(got.spine_residual, want.spine_residual, rtol=0, atol=1e-11 * F0 * T0)


def test_elastica_planar__straight_spine_regular__hex60():
    """theta_p = 0 on six cables: no offset or in-plane loads, equal tensions carrying F2 - m g."""
    mech = neckopt.load_config(HEX)
    sols = neckopt.solve_poses(mech, np.array([0, 37, 90]) * DEG, 0.0, model="elastica")
    assert (sols.status == "solved").all() and (sols.residual <= 1e-9).all()
    assert np.abs(sols.s0).max() <= 1e-15 and np.abs(sols.F1).max() <= 1e-12 and np.abs(sols.M).max() <= 1e-12
    T = sols.tensions
    np.testing.assert_allclose(T, T[0, 0], rtol=1e-12)
    vertical = np.sum(T[0] * T0 / sols.lengths[0])
    assert vertical == pytest.approx(F0 - mech.payload.nominal[0] * mech.gravity, rel=1e-12)


def test_elastica_planar__min_max_design_on_hex60():
    """The general design embeds the planar elastica's KKT blocks: its min-max T_max is the
    largest tension over the workspace at its design (no grid pose above it, the densest within
    1e-4) and below the linear spine's, as on the paper's layout."""
    from neckopt.design import design
    from neckopt.statics import solve_grid
    from neckopt.workspace import grid_angles
    mech = neckopt.load_config(HEX)
    res = design(mech, "minmax", "max", "elastica")
    assert res.status == "solved" and res.distribution == "planar"
    ts, tp = grid_angles(72, 10, mech.theta_p_max)
    grid = solve_grid(mech.replace(base_radius=res.a, platform_radius=res.b), ts, tp, model="elastica")
    assert (grid.status == "solved").all()
    assert grid.tensions.max() <= res.value * (1 + 1e-9) and res.value <= grid.tensions.max() * (1 + 1e-4)
    assert res.value < design(mech, "minmax", "max", "linear", "planar").value


# --- the command line ------------------------------------------------------------------------------


@pytest.fixture
def jit(monkeypatch):
    """The command line as a user runs it: compiled kernels."""
    monkeypatch.setenv("NECKOPT_JIT", "1")


def test_cli_solve_json__hex60_planar(capsys, jit):
    code, out, err = run(capsys, "solve", HEX, "--theta-s", "20", "--theta-p", "15", "--distribution", "planar",
                         "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["distribution"] == "planar" and d["status"] == "solved" and d["residual"] <= 1e-9
    assert d["method"] == "newton" and len(d["tensions"]) == 6 and all(d[k] == 0 for k in OUT_OF_PLANE)
    layout, spring, payload, _ = ref.load_mechanism(HEX)
    want = ref_linear_planar(layout, spring, pose(20, 15), payload)
    np.testing.assert_allclose(d["tensions"], want["T"], rtol=1e-9)


def test_cli_solve_json__hex60_elastica_planar__and_where_planar_does_not_exist_exit_2(capsys):
    # (CasADi's VM, as the rest of this file: compiling the elastica's KKT kernel takes ~30 s once)
    code, out, err = run(capsys, "solve", HEX, "--theta-s", "20", "--theta-p", "15", "--model", "elastica", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert (d["model"], d["distribution"], d["status"]) == ("elastica", "planar", "solved")
    assert d["residual"] <= 1e-9 and len(d["tensions"]) == 6 and all(d[k] == 0 for k in OUT_OF_PLANE)
    layout, spring, payload, _ = ref.load_mechanism(HEX)
    np.testing.assert_allclose(d["tensions"], ref_elastica_planar(layout, spring, pose(20, 15), payload)["T"],
                               rtol=1e-7)
    for args in (("--distribution", "min-norm"), ()):
        config = HEX if args else TRI
        code, out, err = run(capsys, "solve", config, "--theta-s", "20", "--theta-p", "15", "--model", "elastica",
                             *args)
        assert code == 2 and out == "" and err.count("\n") == 1
        assert ("planar' only" if args else "needs a layout where the planar distribution exists") in err


@pytest.mark.parametrize("config, turn, reason", [(TRI, 0, "3 cables"), (TRI, 5, "3 cables"),
                                                  (HEX, 5, "turned")])
def test_cli_solve__planar_where_it_does_not_exist_exits_2(capsys, tmp_path, config, turn, reason):
    text = config.read_text()
    if turn:
        key = "  base_radius:"
        assert key in text
        angles = [90, 210, 330] if config == TRI else [90, 150, 210, 270, 330, 30]
        text = text.replace(key, f"  platform_angles_deg: {[a + turn for a in angles]}\n{key}", 1)
    path = tmp_path / "variant.yaml"
    path.write_text(text)
    code, out, err = run(capsys, "solve", path, "--theta-s", "20", "--theta-p", "15", "--distribution", "planar",
                         "--json")
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "planar" in err and "does not exist" in err and reason in err


def test_cli_workspace_json__hex60_planar_counts_as_direct_solves(capsys, jit):
    code, out, err = run(capsys, "workspace", HEX, "--grid", "12x4", "--distribution", "planar", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["distribution"] == "planar" and d["poses"] == 48 and d["no_equilibrium"] == 0
    # the same grid solved pose by pose, without the layout's symmetry
    mech = neckopt.load_config(HEX)
    ts, tp = np.meshgrid(2 * math.pi * np.arange(12) / 12, mech.theta_p_max * np.arange(1, 5) / 4)
    sols = neckopt.solve_poses(mech, ts.ravel(), tp.ravel(), distribution="planar")
    assert (sols.status == "solved").all() and (sols.residual <= 1e-9).all()
    assert d["feasible"] == int(sols.feasible.sum())
    assert d["min_tension"] == pytest.approx(np.min(sols.tensions), rel=1e-9)
    assert d["max_tension"] == pytest.approx(np.max(sols.tensions), rel=1e-9)
