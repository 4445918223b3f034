"""Wrench-feasible workspace: brute-force agreement, monotonicity, reports, CLI."""
import csv
import io
import json
import math
import warnings

import numpy as np
import pytest

from neckopt import baselines, solve_poses
from neckopt.cli import main
from neckopt.config import Limits, Payload
from neckopt.workspace import analyse

from conftest import PROTOTYPE

GRID = (12, 5)


@pytest.fixture(scope="module")
def boxed(mech):
    return mech.replace(payload=Payload((0.05, 1.5), (0.0, 0.15)), limits=Limits(12.0, 24.0))


@pytest.fixture(scope="module")
def boxed_ws(boxed):
    return analyse(boxed, GRID)


def test_payload_extremes__match_brute_force_over_the_box(boxed, boxed_ws):
    ws = boxed_ws
    ts, tp = ws.nominal.theta_s, ws.nominal.theta_p
    brute = np.array([solve_poses(boxed, ts, tp, mass=m, com_height=h).tensions
                      for m in np.linspace(0.05, 1.5, 11) for h in np.linspace(0.0, 0.15, 11)])
    # IPOPT can only be as low as the true minimum, and no brute-force point may beat it.
    assert np.all(ws.low <= brute.min(axis=0) + 1e-9)
    assert np.all(ws.high >= brute.max(axis=0) - 1e-9)
    np.testing.assert_allclose(ws.low, brute.min(axis=0), rtol=1e-3)
    np.testing.assert_allclose(ws.high, brute.max(axis=0), rtol=1e-3)
    verdict = np.all((brute >= 12.0) & (brute <= 24.0), axis=(0, 2))
    assert 0 < ws.feasible.sum() < len(ws.feasible)      # the limits cut through this workspace
    assert np.array_equal(ws.feasible, verdict)


def test_nominal_only__extremes_match_an_independent_numpy_solve(mech):
    # A scalar payload: the extremes over the set are the tensions at that payload, here checked
    # against the plain-numpy closed form of the benchmark baselines (no CasADi involved).
    ws = analyse(mech, GRID)
    _, _, _, T, _, _ = baselines.linear_grid(mech, ws.theta_s, ws.theta_p, mech.t0)
    np.testing.assert_allclose(ws.low, T.reshape(-1, 4), rtol=1e-9)
    np.testing.assert_allclose(ws.high, T.reshape(-1, 4), rtol=1e-9)
    assert ws.feasible.all() and ws.certified
    assert ws.continuous_min.tension <= ws.grid_min.tension + 1e-12


def _numpy_feasible(mech, ws, n=11):
    """Feasibility of ws's grid from the numpy baseline over an n x n sample of the payload box."""
    lim = mech.limits
    upper = np.inf if lim.tension_max is None else lim.tension_max
    ok = np.ones(len(ws.feasible), bool)
    for m in np.linspace(*mech.payload.mass, n):
        for h in np.linspace(*mech.payload.com_height, n):
            one = mech.replace(payload=Payload((m, m), (h, h)))
            _, _, _, T, _, _ = baselines.linear_grid(one, ws.theta_s, ws.theta_p, mech.t0)
            T = T.reshape(-1, 4)
            ok &= np.all((T >= lim.tension_min) & (T <= upper), axis=1)
    return ok


@pytest.mark.parametrize("tmin", [0.0, 8.0, 11.0, 13.0])
def test_feasibility_counts__match_an_independent_numpy_evaluation(boxed, tmin):
    # The payload-set extremes (box grid + IPOPT) decide feasibility; a brute-force sample of the
    # box through the numpy closed form must give the same poses.
    limited = boxed.replace(limits=Limits(tmin, None))
    ws = analyse(limited, GRID)
    assert np.array_equal(ws.feasible, _numpy_feasible(limited, ws))


def test_wider_payload_set__never_adds_feasible_poses(mech):
    lim = Limits(11.0, 23.0)
    counts = [analyse(mech.replace(payload=Payload((0.05, m1), (0.0, h1)), limits=lim), GRID).feasible.sum()
              for m1, h1 in ((0.05, 0.0), (0.5, 0.05), (1.5, 0.1), (3.0, 0.2))]
    assert all(a >= b for a, b in zip(counts, counts[1:])) and counts[0] > counts[-1]


def test_continuous_search__finds_extremes_between_grid_points(mech):
    ws = analyse(mech, (7, 4))                   # coarse in theta_s: the grid misses the worst direction
    fine = analyse(mech, (360, 4))
    assert ws.continuous_min.tension <= ws.grid_min.tension
    assert ws.continuous_min.tension == pytest.approx(fine.grid_min.tension, rel=1e-6)
    assert ws.continuous_max.tension == pytest.approx(fine.grid_max.tension, rel=1e-6)


def test_workspace_cli__report_files_parse(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["workspace", str(PROTOTYPE), "--grid", "12x5", "--json", "--out", str(out), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("poses", "feasible", "fraction", "min_tension", "max_tension", "worst_pose", "continuous",
                "limiting_cable", "certified"):
        assert key in summary
    assert summary["poses"] == 60 and isinstance(summary["feasible"], int)
    assert json.loads((out / "summary.json").read_text())["poses"] == 60
    rows = list(csv.DictReader(io.StringIO((out / "poses.csv").read_text())))
    assert len(rows) == 60 and float(rows[-1]["theta_p_deg"]) == pytest.approx(20.0)
    assert "# Workspace report" in (out / "report.md").read_text()
    for png in ("feasibility.png", "cables.png", "cables_fixed_bend.png", "tension_measures.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_workspace_cli__several_configs_one_table(tmp_path, capsys, write_config):
    other = write_config("name: gao2012", "name: wide", name="wide.yaml")
    assert main(["workspace", str(PROTOTYPE), str(other), "--grid", "6x3", "--json", "--quiet"]) == 0
    summaries = json.loads(capsys.readouterr().out)
    assert [s["config"] for s in summaries] == ["gao2012", "wide"]


@pytest.mark.parametrize("argv,expect", [
    (["--grid", "12by5"], "--grid"),
    (["--grid", "0x5"], "positive"),
    (["--theta-p-max", "120"], "--theta-p-max"),
])
def test_workspace_cli__bad_input_exits_2(capsys, argv, expect):
    assert main(["workspace", str(PROTOTYPE), *argv]) == 2
    err = capsys.readouterr().err
    assert expect in err and err.count("\n") == 1


def test_grid_convention__spec(mech):
    ws = analyse(mech, (4, 2), theta_p_max=math.radians(10))
    np.testing.assert_allclose(np.degrees(ws.theta_s), [0, 90, 180, 270])
    np.testing.assert_allclose(np.degrees(ws.theta_p), [5, 10])


def test_elastica_payload_extremes__simultaneous_nlp_matches_brute_force(boxed):
    # The payload NLP carries a collocation block per (pose, cable): its extremes must be those of
    # brute-force Newton solves over the box, and the continuous search must not do worse.
    ws = analyse(boxed, (6, 3), model="elastica")
    ts, tp = ws.nominal.theta_s, ws.nominal.theta_p
    brute = np.array([solve_poses(boxed, ts, tp, model="elastica", method="newton", mass=m, com_height=h).tensions
                      for m in np.linspace(0.05, 1.5, 7) for h in np.linspace(0.0, 0.15, 7)])
    assert np.all(ws.low <= brute.min(axis=0) + 1e-9) and np.all(ws.high >= brute.max(axis=0) - 1e-9)
    np.testing.assert_allclose(ws.low, brute.min(axis=0), rtol=2e-3)
    np.testing.assert_allclose(ws.high, brute.max(axis=0), rtol=2e-3)
    assert ws.continuous_max.tension >= ws.grid_max.tension - 1e-12
    assert ws.stats["ipopt_min_status"] == "solved" and ws.stats["ipopt_max_status"] == "solved"


def test_workspace_cli__no_pose_has_an_equilibrium__completes(tmp_path, capsys, write_config):
    # A 50 kg head: m g exceeds the spring's compression F2 = 68.9 N, so no pose balances.
    heavy = write_config("mass: 0.05 ", "mass: 50 ", name="heavy.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")           # no numpy warnings (All-NaN slice, ...)
        assert main(["workspace", str(heavy), "--grid", "8x3", "--json", "--out", str(tmp_path / "o"),
                     "--quiet"]) == 0
    out = capsys.readouterr()
    s = json.loads(out.out)
    assert s["poses"] == 24 and s["feasible"] == 0 and s["no_equilibrium"] == 24
    assert s["min_tension"] is None and s["limiting_cable"] is None
    assert s["worst_pose"]["cable"] is None and s["worst_pose"]["equilibrium"] is False
    assert s["verdict"] == "no pose has an equilibrium" and s["certified"] is False
    assert "Warning" not in out.err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["feasible"] == 0


def test_workspace_cli__theta_p_max_below_1e_6_rad__solves(capsys):
    assert main(["workspace", str(PROTOTYPE), "--grid", "8x3", "--theta-p-max", "1e-5", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["poses"] == 24 and s["feasible"] == 24
    assert s["theta_p_max_deg"] == pytest.approx(1e-5)
    lo, hi = s["certificate"]["domain"]["theta_p"]
    assert 0 < lo < hi == pytest.approx(math.radians(1e-5))
    assert s["continuous"]["min_tension"]["theta_p"] >= lo


def test_certified__a_proof_with_its_margins(mech):
    ws = analyse(mech, GRID)
    s = ws.summary()
    c = s["certificate"]
    assert s["certified"] and s["verdict"] == "certified" and c["proved"] and c["boxes"] > 0
    # The proven lower bound lies below every tension the grid and the local search found, and
    # within 1e-5 N of the local search's minimum; the margin is its distance to the floor.
    assert c["lower_bound"] <= s["continuous_min_tension"] <= c["lower_bound"] + 1e-5
    assert c["margin_lower"] == pytest.approx(c["lower_bound"] - mech.limits.tension_min)
    assert c["upper_bound"] >= s["continuous_max_tension"] and c["margin_upper"] is None
    assert s["confirmed_by_local_search"] is True


def test_certified__ceiling_the_grid_misses__counterexample_not_certificate(mech):
    # At a = b = 0.08 m the largest tension lies at theta_s ~ 129.5 deg, between the directions
    # of a 4 x 4 grid: a ceiling between the grid's maximum and the true one passes the grid but
    # not the proof, which must name a violating point that an independent solve confirms.
    wide = mech.replace(base_radius=0.08, platform_radius=0.08)
    coarse = analyse(wide, (4, 4))
    ceiling = 0.5 * (coarse.grid_max.tension + 20.3935)         # true max 20.39353 (720 x 40 grid)
    assert coarse.grid_max.tension < ceiling < 20.3935
    ws = analyse(wide.replace(limits=Limits(0.0, ceiling)), (4, 4))
    s = ws.summary()
    assert ws.feasible.all()                                   # the grid sees no violation
    assert not s["certified"] and s["verdict"] == "grid only"
    ce = s["certificate"]["counterexample"]
    assert ce["value"] > ceiling and s["continuous_max_tension"] >= ce["value"]
    check = solve_poses(wide, ce["theta_s"], ce["theta_p"], mass=ce["mass"], com_height=ce["com_height"],
                        method="ipopt")
    assert check.tensions.max() > ceiling


def test_certified__elastica__says_why_not(mech):
    s = analyse(mech, (6, 3), model="elastica").summary()
    assert s["certified"] is False and "no certificate for the elastica" in s["certificate"]["reason"]
    assert s["confirmed_by_local_search"] is True and s["verdict"] == "grid + local search"


def test_payload_nlps__one_compiled_set_for_every_spring_height_and_design(boxed, boxed_ws):
    # The linear workspace NLPs take the spring, t0 and the radii as parameters: another
    # mechanism builds none of them, and its payload extremes are its own (brute force). (Its
    # `feasible_any` still builds the general model's code for the new spring: general.py.)
    import dataclasses
    from neckopt import workspace
    other = boxed.replace(spring=dataclasses.replace(boxed.spring, rate=3600.0, free_length=0.1),
                          t0=0.0857, base_radius=0.041, platform_radius=0.036)
    built = workspace._payload_problem.cache_info().currsize, workspace._continuous_solver.cache_info().currsize
    ws = analyse(other, GRID)
    assert (workspace._payload_problem.cache_info().currsize,
            workspace._continuous_solver.cache_info().currsize) == built
    ts, tp = ws.nominal.theta_s, ws.nominal.theta_p
    brute = np.array([solve_poses(other, ts, tp, mass=m, com_height=h).tensions
                      for m in np.linspace(0.05, 1.5, 11) for h in np.linspace(0.0, 0.15, 11)])
    assert np.all(ws.low <= brute.min(axis=0) + 1e-9) and np.all(ws.high >= brute.max(axis=0) - 1e-9)
    np.testing.assert_allclose(ws.high, brute.max(axis=0), rtol=1e-3)
    assert np.abs(ws.high - boxed_ws.high).max() > 0.1          # another mechanism's answer
    best = ws.continuous_max
    at = solve_poses(other, [best.theta_s], [best.theta_p], mass=best.mass, com_height=best.com_height)
    assert at.tensions[0, best.cable - 1] == pytest.approx(best.tension, rel=1e-9)
