"""The general model of SPEC 5 (neckopt.solve with any layout, the linear 3D spine and the rod)
against the independent scipy references of tests/reference_general.py, and the model's own
identities: the straight spine, min-norm's KKT conditions, the layouts' symmetries."""
import dataclasses
import math

import numpy as np
import pytest

import neckopt
import reference_general as ref
from conftest import DEG, ROOT, near_critical
from neckopt.api import run_study
from neckopt.config import Payload

GAO, TRI, HEX = (ROOT / "configs" / f"{name}.yaml" for name in ("gao2012", "tri120", "hex60"))
T0 = 0.085
#: Production field -> reference key, and the scale the absolute floor is a 1e-9 part of.
FIELDS = {"s0": ("s0", "length"), "s_perp": ("sperp", "length"), "twist": ("psi", "angle"),
          "F1": ("F1", "force"), "F_perp": ("Fperp", "force"), "F2": ("F2", "force"),
          "M": ("M", "moment"), "M_perp": ("Mperp", "moment"), "M_z": ("Mz", "moment")}
F0 = 4153 * (0.1016 - T0)          # K (l0 - t0) of the prototype spring, N
SCALE = {"length": T0, "angle": 1.0, "force": F0, "moment": F0 * T0}
FLOOR = 1e-9


@pytest.fixture(autouse=True, scope="module")
def _casadi_vm():
    """The CasADi VM: compiling the rod's Newton kernels takes 30 s (three cables) to 380 s (six,
    KKT) per layout, solving these few poses in the VM a fraction of a second each; the compiled
    kernels evaluate the same expressions."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NECKOPT_JIT", "0")
        yield


def pose(ts_deg, tp_deg, t0=T0):
    return {"theta_s": ts_deg * DEG, "theta_p": tp_deg * DEG, "t0": t0}


def assert_matches(sol, expected, rtol, where):
    """Every SPEC 5 field and the tensions within rtol of the reference (floor 1e-9 of the scale)."""
    assert sol.status == "solved", (where, sol.message)
    assert sol.residual <= 1e-9, (where, sol.residual)
    for name, (key, kind) in FIELDS.items():
        got, want = getattr(sol, name), expected[key]
        assert abs(got - want) <= rtol * abs(want) + FLOOR * SCALE[kind], (where, name, got, want)
    np.testing.assert_allclose(sol.tensions, expected["T"], rtol=rtol, atol=FLOOR * F0, err_msg=where)


@pytest.fixture(scope="module")
def tri():
    return neckopt.load_config(TRI), ref.load_mechanism(TRI)


@pytest.fixture(scope="module")
def paper():
    return neckopt.load_config(GAO), ref.load_mechanism(GAO)


def twisted_heavy(mech):
    """Three cables, platform anchors turned 5 deg against the base's, a 1.5 kg head 0.1 m up."""
    return mech.replace(platform_angles=tuple(a + 5 * DEG for a in mech.cable_angles),
                        payload=Payload((1.5, 1.5), (0.1, 0.1)))


# --- held-out poses against the references ---------------------------------------------------------

THETA_S = (0, 37, 90, 200)


@pytest.mark.parametrize("model, solver, rtol, bends", [
    ("linear", ref.solve_linear, 1e-6, (0, 5, 20, 45)),
    ("rod", ref.solve_rod, 1e-5, (0, 5, 20, 45, 75)),
])
def test_tri120__matches_reference__held_out_poses(tri, model, solver, rtol, bends):
    mech, (layout, spring, payload, _) = tri
    grid = [(ts, tp) for ts in THETA_S for tp in bends]
    sols = neckopt.solve_poses(mech, [ts * DEG for ts, _ in grid], [tp * DEG for _, tp in grid], model=model)
    for k, (ts, tp) in enumerate(grid):
        assert_matches(sols[k], solver(layout, spring, pose(ts, tp), payload), rtol, (model, ts, tp))


@pytest.mark.parametrize("model, solver, rtol, bends", [
    ("linear", ref.solve_linear, 1e-6, (0, 20, 45)),
    ("rod", ref.solve_rod, 1e-5, (0, 20, 45, 75)),
])
def test_twisted_three_cables__matches_reference__heavy_head(tri, model, solver, rtol, bends):
    mech = twisted_heavy(tri[0])
    _, spring, payload, _ = tri[1]
    layout = ref.make_layout(0.06, 0.05, (90, 210, 330), (95, 215, 335))
    payload = dict(payload, m=1.5, h=0.1)
    for ts in (37, 200):
        for tp in bends:
            sol = neckopt.solve(mech, ts * DEG, tp * DEG, model=model)
            assert_matches(sol, solver(layout, spring, pose(ts, tp), payload), rtol, (model, ts, tp))


def test_paper_layout_min_norm__matches_reference__linear(paper):
    mech, (layout, spring, payload, _) = paper
    for ts, tp in ((20, 20), (37, 5), (0, 20), (200, 45), (90, 10)):
        sol = neckopt.solve(mech, ts * DEG, tp * DEG, model="linear", distribution="min-norm")
        assert sol.distribution == "min-norm"
        assert_matches(sol, ref.solve_linear_minnorm(layout, spring, pose(ts, tp), payload), 1e-6, (ts, tp))


def test_paper_layout_min_norm__matches_reference__rod(paper):
    mech, (layout, spring, payload, _) = paper
    for ts, tp in ((20, 20), (37, 5)):
        sol = neckopt.solve(mech, ts * DEG, tp * DEG, model="rod", distribution="min-norm")
        expected = ref.solve_rod_minnorm(layout, spring, pose(ts, tp), payload)
        assert expected["success"]
        assert_matches(sol, expected, 1e-5, (ts, tp))


def test_hex60_min_norm__matches_reference__linear():
    mech = neckopt.load_config(HEX)
    layout, spring, payload, _ = ref.load_mechanism(HEX)
    for ts, tp in ((20, 20), (37, 5), (0, 0), (200, 45), (90, 30)):
        sol = neckopt.solve(mech, ts * DEG, tp * DEG)          # min-norm: hex60's default
        assert sol.distribution == "min-norm"
        assert_matches(sol, ref.solve_linear_minnorm(layout, spring, pose(ts, tp), payload), 1e-6, (ts, tp))


def test_hex60_rod__large_bends_towards_a_cable__stay_on_the_physical_branch():
    # Bent towards a cable (theta_s = 90, 30 deg) at 74-75 deg, Newton from the default start finds
    # a far root (offset > t0) of hex60's rod; the continuation in theta_p must give the branch of
    # the smaller bends. Checked against the reference's own min-norm rod from
    # neckopt's 72 deg (its default start, the linear min-norm, loses the branch there too). No
    # distribution keeps these tensions in [0, inf): the limit is lowered so that the min-norm is
    # the plain least sum T^2 on both sides (the rod's limited NLP takes ~2 s a pose in the VM).
    mech = neckopt.load_config(HEX)
    mech = mech.replace(limits=dataclasses.replace(mech.limits, tension_min=-1e3))
    layout, spring, payload, _ = ref.load_mechanism(HEX)
    ts = np.array([90, 90, 90, 90, 30])
    tp = np.array([60, 72, 74, 75, 75])
    sols = neckopt.solve_poses(mech, ts * DEG, tp * DEG, model="rod")
    assert (sols.status == "solved").all() and (sols.residual <= 1e-9).all(), sols.messages
    assert (np.diff(sols.s0[:4]) > 0).all() and (sols.s0 < mech.t0).all()
    np.testing.assert_allclose(sols[4].tensions, np.roll(sols[3].tensions, -1), rtol=1e-9)  # 60 deg turn
    # In the batch the lost poses continue from the nearest smaller bend solved; alone, from the
    # straight spine: the same root.
    alone = neckopt.solve(mech, 90 * DEG, 75 * DEG, model="rod")
    np.testing.assert_allclose(alone.tensions, sols[3].tensions, rtol=1e-10)
    at72 = sols[1]
    guess = [at72.F1, at72.F_perp, at72.F2, at72.M, at72.M_perp, at72.M_z, at72.s0, at72.s_perp, at72.twist,
             *at72.tensions]
    expected = ref.solve_rod_minnorm(layout, spring, pose(90, 75), payload, tension_min=-np.inf, guess=guess)
    assert expected["success"]
    assert_matches(sols[3], expected, 1e-5, 75)


def test_near_the_critical_load__singular_or_warned_as_on_the_paper_path(paper, tri):
    # The general linear spine carries the paper's column in each base plane: its loads grow like
    # 1 / delta near the critical load as the paper path's do (statics.near_buckling). Just below
    # it a pose is singular, within 1 % it is solved with a word on it -- on three cables and on
    # the paper's layout under min-norm, with the paper path's own messages there. (Within 1 % the
    # linear column's offset exceeds t0 at most bends: such poses are off the general path's
    # physical branch, so the solved case is the one pose below where it is not.)
    for excess, status, ts, tp in ((1e-7, "singular", [0.0, 35.0, 100.0], [10.0, 20.0, 5.0]),
                                   (1e-3, "solved", [35.0], [20.0])):
        ts, tp = np.radians(ts), np.radians(tp)
        planar = neckopt.solve_poses(near_critical(paper[0], excess), ts, tp)
        general = neckopt.solve_poses(near_critical(paper[0], excess), ts, tp, distribution="min-norm")
        three = neckopt.solve_poses(near_critical(tri[0], excess), ts, tp)
        for s in (planar, general, three):
            assert list(s.status) == [status] * len(ts), (s.status, s.messages)
            assert all(m.startswith("near the buckling limit (x = ") for m in s.messages)
            assert np.isnan(s.tensions).all() == (status == "singular")
        assert all(g.startswith(m) for g, m in zip(general.messages, planar.messages))   # + Newton's word
    assert np.nanmax(three.residual) <= 1e-9 * np.nanmax(np.abs(three.tensions))
    # A pose's own message (here: no distribution keeps T >= 200 N) stays behind the warning.
    strict = near_critical(paper[0], 1e-3).replace(limits=dataclasses.replace(paper[0].limits, tension_min=200.0))
    one = neckopt.solve(strict, 1.0, 20 * DEG, distribution="min-norm")
    assert one.status == "solved" and one.message.startswith("near the buckling limit")
    assert "no tension distribution within the limits" in one.message


def test_continuation__from_the_straight_spine_at_theta_p_zero(tri):
    # A lost straight pose has no bend to continue along: one Newton solve from the straight start.
    from neckopt import distribution as dist, general
    mech = general.physics(tri[0])
    q = np.array([0.3, 0.0, 0.085, 0.05, 0.0, 0.06, 0.05])
    row = dist._continue(mech, "linear", "square", q)
    assert dist._converged(row[None])[0]


def test_paper_layout_planar_rod__matches_reference__5_to_75_deg(paper):
    mech, (layout, spring, payload, _) = paper
    bends = np.arange(5, 80, 5)
    sols = neckopt.solve_poses(mech, 20 * DEG, bends * DEG, model="rod")
    for k, tp in enumerate(bends):
        assert sols[k].distribution == "planar"
        assert_matches(sols[k], ref.solve_rod_planar(layout, spring, pose(20, tp), payload), 1e-5, tp)


def test_paper_layout_planar__spec_sanity_numbers__default_solve(paper):
    sol = neckopt.solve(paper[0], 20 * DEG, 20 * DEG)
    assert (sol.model, sol.distribution) == ("linear", "planar")
    assert round(sol.s0, 7) == 0.0161098
    assert round(sol.F1, 4) == -10.6753
    assert round(sol.M, 6) == 0.566190
    np.testing.assert_array_equal(np.round(sol.tensions, 4), [20.4083, 10.7854, 16.1910, 22.3682])
    np.testing.assert_array_equal(np.round(sol.lengths, 6), [0.080555, 0.105024, 0.093619, 0.069124])
    assert sol.s_perp == sol.twist == sol.F_perp == sol.M_perp == sol.M_z == 0.0
    assert sol.residual <= 1e-12


# --- the straight spine ---------------------------------------------------------------------------

@pytest.mark.parametrize("config, distribution", [(GAO, None), (GAO, "min-norm"), (TRI, None), (HEX, None)])
@pytest.mark.parametrize("model", ["linear", "rod"])
def test_straight_spine__regular_and_symmetric__symmetric_layouts(config, distribution, model):
    mech = neckopt.load_config(config)
    sols = neckopt.solve_poses(mech, np.array([0, 37, 90, 200]) * DEG, 0.0, model=model,
                               distribution=distribution)
    for sol in sols:
        assert sol.status == "solved" and sol.residual <= 1e-9, sol.message
        assert max(abs(sol.s0), abs(sol.s_perp), abs(sol.twist)) <= 1e-12
        assert sol.F2 == pytest.approx(mech.spring.rate * (mech.spring.free_length - T0), rel=1e-12)
        np.testing.assert_allclose(sol.tensions, np.mean(sol.tensions), rtol=1e-12)


@pytest.mark.parametrize("model", ["linear", "rod"])
def test_straight_spine__regular_and_twisted__twisted_layout(tri, model):
    """The turned platform anchors twist even the straight spine; the 120 deg symmetry keeps the
    offset at zero and the tensions equal."""
    sols = neckopt.solve_poses(twisted_heavy(tri[0]), np.array([0, 90, 200]) * DEG, 0.0, model=model)
    _, spring, payload, _ = tri[1]
    layout = ref.make_layout(0.06, 0.05, (90, 210, 330), (95, 215, 335))
    expected = (ref.solve_linear if model == "linear" else ref.solve_rod)(
        layout, spring, pose(0, 0), dict(payload, m=1.5, h=0.1))
    for sol in sols:
        assert sol.status == "solved" and sol.residual <= 1e-9
        assert max(abs(sol.s0), abs(sol.s_perp)) <= 1e-12
        assert sol.twist == pytest.approx(expected["psi"], rel=1e-6) and abs(sol.twist) > 0.01
        np.testing.assert_allclose(sol.tensions, np.mean(sol.tensions), rtol=1e-12)


# --- min-norm's KKT conditions, checked in numpy --------------------------------------------------

def _rot(axis, angle):
    k = np.asarray(axis, dtype=float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _column_ends(s_end, F, M, slope, F2, beta):
    """The linear column's two end conditions (SPEC 2, (19)-(22)) from its closed-form solution."""
    k = math.sqrt(F2 / beta)
    c, sk = math.cos(k * T0), math.sin(k * T0) / k
    lead = F2 * s_end + M + F * T0
    return [M + F * sk - lead * c, lead * sk / beta + F * (c - 1) / F2 - slope]


def linear_equations(mech, ts, tp, x):
    """The 11 equations of the linear spine (SPEC 5) in x = (s0, s_perp, psi, F1, F_perp, M,
    M_perp, M_z, T_1..T_N): the six balance components (1')-(2'), two end conditions per plane,
    the torsion."""
    s0, sp, psi, F1, Fp, M, Mp, Mz = x[:8]
    T = x[8:]
    spring, m, h, g = mech.spring, *mech.payload.nominal, mech.gravity
    es, om, ez = np.array([math.cos(ts), math.sin(ts), 0]), np.array([-math.sin(ts), math.cos(ts), 0]), np.eye(3)[2]
    R = _rot(om, tp) @ _rot(ez, psi)
    p = s0 * es + sp * om + T0 * ez
    arms = mech.platform_anchors().T @ R.T
    V = mech.base_anchors().T - arms - p
    pulls = T[:, None] * V / np.linalg.norm(V, axis=1)[:, None]
    weight = np.array([0, 0, -m * g])
    F2 = spring.rate * (spring.free_length - T0)
    force = pulls.sum(axis=0) + weight - (F1 * es + Fp * om - F2 * ez)
    moment = np.cross(arms, pulls).sum(axis=0) + np.cross(R @ (h * ez), weight) - (M * om - Mp * es + Mz * ez)
    beta, C = spring.beta0 * T0 / spring.free_length, spring.C0 * T0 / spring.free_length
    return np.r_[force, moment, _column_ends(s0, F1, M, math.tan(tp), F2, beta),
                 _column_ends(sp, Fp, Mp, 0.0, F2, beta), Mz * math.cos(tp) - Mp * math.sin(tp) - C * psi / T0]


def kkt_gap(mech, ts, tp, sol):
    """Relative distance of grad (sum T^2 / 2) = (0, T) from the row space of the equations'
    Jacobian (central differences), and the largest equation residual."""
    x = np.r_[sol.s0, sol.s_perp, sol.twist, sol.F1, sol.F_perp, sol.M, sol.M_perp, sol.M_z, sol.tensions]
    steps = np.r_[[1e-7] * 3, [1e-5] * 5, [1e-5] * (len(x) - 8)]
    J = np.column_stack([(linear_equations(mech, ts, tp, x + d) - linear_equations(mech, ts, tp, x - d)) / (2 * d[j])
                         for j, d in enumerate(np.diag(steps))])
    grad = np.r_[np.zeros(8), x[8:]]
    lam = np.linalg.lstsq(J.T, grad, rcond=None)[0]
    return np.linalg.norm(J.T @ lam - grad) / np.linalg.norm(grad), np.abs(linear_equations(mech, ts, tp, x)).max()


@pytest.mark.parametrize("config", [GAO, HEX])
def test_min_norm__kkt_conditions_hold__checked_in_numpy(config):
    mech = neckopt.load_config(config)
    for ts, tp in ((20, 20), (37, 5), (200, 15)):
        sol = neckopt.solve(mech, ts * DEG, tp * DEG, distribution="min-norm")
        gap, equations = kkt_gap(mech, ts * DEG, tp * DEG, sol)
        assert equations <= 1e-9
        assert gap <= 1e-6, (ts, tp, gap)


def test_min_norm__kkt_check_rejects_other_distribution__paper_planar(paper):
    """The planar solution meets the same equations but is not the least sum T^2: the check sees it."""
    sol = neckopt.solve(paper[0], 20 * DEG, 20 * DEG, distribution="planar")
    gap, equations = kkt_gap(paper[0], 20 * DEG, 20 * DEG, sol)
    assert equations <= 1e-9
    assert gap > 1e-3


# --- symmetries of the three-cable layout ---------------------------------------------------------

FLIPPED = ("s_perp", "twist", "F_perp", "M_perp", "M_z")
KEPT = ("s0", "F1", "F2", "M")


@pytest.mark.parametrize("model", ["linear", "rod"])
def test_tri120__mirror_flips_out_of_plane__theta_s_to_180_minus(tri, model):
    # x -> -x keeps cable 1 (90 deg) and swaps cables 2 (210) and 3 (330).
    ts = np.array([20, 37, 200, 301]) * DEG
    a = neckopt.solve_poses(tri[0], ts, 20 * DEG, model=model)
    b = neckopt.solve_poses(tri[0], math.pi - ts, 20 * DEG, model=model)
    for name in KEPT:
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-9)
    for name in FLIPPED:
        assert np.all(np.abs(getattr(a, name)) > 1e-8)
        np.testing.assert_allclose(getattr(b, name), -getattr(a, name), rtol=1e-8)
    np.testing.assert_allclose(b.tensions, a.tensions[:, [0, 2, 1]], rtol=1e-9)


@pytest.mark.parametrize("model", ["linear", "rod"])
def test_tri120__turn_permutes_tensions__theta_s_plus_120(tri, model):
    ts = np.array([0, 37, 200]) * DEG
    a = neckopt.solve_poses(tri[0], ts, 30 * DEG, model=model)
    b = neckopt.solve_poses(tri[0], ts + 120 * DEG, 30 * DEG, model=model)
    for name in KEPT + FLIPPED:
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-8, atol=1e-14)
    # Turning the pose by 120 deg hands cable i's role to cable i + 1.
    np.testing.assert_allclose(b.tensions, np.roll(a.tensions, 1, axis=1), rtol=1e-9)


# --- the spine comparison study (results/spines/) --------------------------------------------------

def _spine_study(tmp_path, settings: str):
    path = tmp_path / "spines.yaml"
    path.write_text(f"problem: spines\nconfig: {GAO}\noutput: out\nsettings:\n{settings}")
    return path


def test_spine_study__writes_report_and_csv__small_angle_set(tmp_path):
    study = _spine_study(tmp_path, "  theta_s_deg: 20\n  theta_p_max_deg: 15\n  steps: 3\n  t0: 0.085\n")
    assert run_study(study, quiet=True) == [tmp_path / "out"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["comparison.csv", "report.md", "spines.png"]
    assert "## Verdict" in (tmp_path / "out" / "report.md").read_text()
    lines = (tmp_path / "out" / "comparison.csv").read_text().splitlines()
    header, rows = lines[0].split(","), [dict(zip(lines[0].split(","), ln.split(","))) for ln in lines[1:]]
    assert header[:3] == ["theta_p_deg", "model", "status"] and len(rows) == 9
    mech = neckopt.load_config(GAO)
    for row in rows:
        tp = float(row["theta_p_deg"]) * DEG
        assert float(row["theta_p_deg"]) in (5, 10, 15) and row["status"] == "solved"
        sol = neckopt.solve(mech, 20 * DEG, tp, model=row["model"],
                            method="newton" if row["model"] == "elastica" else None)
        np.testing.assert_allclose([float(row[k]) for k in ("F2", "s0", "F1", "M", "T1", "T2", "T3", "T4")],
                                   [sol.F2, sol.s0, sol.F1, sol.M, *sol.tensions], rtol=1e-12)
        if row["model"] != "rod":
            # A graph whose slope runs from 0 to tan(theta_p) is longer than t0, shorter than t0 / cos.
            assert T0 < float(row["centreline_length"]) < T0 / math.cos(tp)


def test_spine_study__six_cables__a_column_per_cable(tmp_path):
    # The study's quantities are the layout's: T1 ... T6 on hex60 (it used to write T1 ... T4 alone).
    path = tmp_path / "spines.yaml"
    path.write_text(f"problem: spines\nconfig: {ROOT / 'configs' / 'hex60.yaml'}\noutput: out\nsettings:\n"
                    "  theta_s_deg: 20\n  theta_p_max_deg: 10\n  steps: 2\n  t0: 0.085\n")
    run_study(path, quiet=True)
    lines = (tmp_path / "out" / "comparison.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[3:-1] == ["F2", "s0", "F1", "M"] + [f"T{i}" for i in range(1, 7)] and len(lines) == 7
    hexa = neckopt.load_config(ROOT / "configs" / "hex60.yaml")
    for row in (dict(zip(header, ln.split(","))) for ln in lines[1:]):
        sol = neckopt.solve(hexa, 20 * DEG, float(row["theta_p_deg"]) * DEG, model=row["model"],
                            distribution="planar", method="newton" if row["model"] == "elastica" else None)
        np.testing.assert_allclose([float(row[f"T{i}"]) for i in range(1, 7)], sol.tensions, rtol=1e-12)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "T1–T6" in report and "| T6 [N] | L [m] |" in report


def test_spine_study__bad_setting_refused__before_computing(tmp_path):
    study = _spine_study(tmp_path, "  steps: 0\n")
    with pytest.raises(neckopt.ConfigError, match=r"settings\.steps.*integer in \[1, 180\]"):
        run_study(study, quiet=True)
    assert not (tmp_path / "out").exists()
