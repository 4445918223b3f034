"""Wrench-feasible workspace: brute-force agreement, monotonicity, reports, CLI."""
import csv
import io
import json
import math

import numpy as np
import pytest

from neckopt import solve_poses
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


def test_nominal_only__extremes_are_the_nominal_tensions(mech):
    ws = analyse(mech, GRID)
    assert np.array_equal(ws.low, ws.nominal.tensions)
    assert ws.feasible.all() and ws.certified
    assert ws.continuous_min.tension <= ws.grid_min.tension + 1e-12


def test_raising_tension_min__never_adds_feasible_poses(boxed):
    counts = [analyse(boxed.replace(limits=Limits(tmin, None)), GRID).feasible.sum()
              for tmin in (0.0, 8.0, 11.0, 13.0, 16.0)]
    assert all(a >= b for a, b in zip(counts, counts[1:])) and counts[0] > counts[-1]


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
