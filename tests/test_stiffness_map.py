"""Forward statics over the workspace (issue 11): the stiffness map (`workspace --stiffness`, the
study setting), and the commanded lengths the inverse reports under `cables.stiffness`."""
from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

import neckopt
from neckopt import api, forward, report

from conftest import PROTOTYPE, ROOT, run
from test_forward import rigid_config

TRI = str(ROOT / "configs" / "tri120.yaml")


@pytest.fixture(scope="module")
def tri():
    return api.load_config(TRI)


@pytest.fixture(scope="module")
def paper():
    return api.load_config(PROTOTYPE)



# --- the inverse's commanded lengths -------------------------------------------------------------

@pytest.mark.parametrize("model", ["linear", "rod"])
def test_solve__commanded_returns_the_pose__forward_round_trip_tri120_ea(tri, model):
    sol = neckopt.solve(tri, math.radians(20), math.radians(15), None, model=model)
    assert sol.success and tri.cable_stiffness == 8.64e4
    l, T, L = (np.array(v) for v in (sol.lengths, sol.tensions, sol.commanded))
    # SPEC 6's taut cable, T = EA (l - L) / L, evaluated on the reported numbers
    assert np.abs(tri.cable_stiffness * (l - L) / L - T).max() <= 1e-9 * T.max()
    fw = forward.solve_forward(tri, L, model=model)
    assert fw.status == "solved" and not any(fw.slack)
    for k in ("theta_p", "t0", "s0", "s_perp", "twist"):
        assert abs(getattr(fw, k) - getattr(sol, k)) <= 1e-9, k
    assert abs(math.remainder(fw.theta_s - sol.theta_s, 2 * math.pi)) <= 1e-9
    assert np.abs(np.array(fw.tensions) - T).max() <= 1e-7 * T.max()


def test_solve_json__commanded_beside_lengths__only_with_ea(capsys):
    pose = ("--theta-s", "20", "--theta-p", "15", "--json")
    code, out, _ = run(capsys, "solve", TRI, *pose)
    keys = list(json.loads(out))
    assert code == 0 and keys[keys.index("lengths") + 1] == "commanded"
    code, out, _ = run(capsys, "solve", PROTOTYPE, *pose)
    assert code == 0 and "commanded" not in json.loads(out)


def test_solutions__commanded_per_pose__rigid_none(tri):
    ts, tp = np.radians([0.0, 100.0, 250.0]), np.radians([5.0, 12.0, 20.0])
    sols = api.solve_poses(tri, ts, tp)
    assert sols.commanded.shape == (3, 3)
    assert [s.commanded for s in sols] == [tuple(row) for row in sols.commanded.tolist()]
    assert (sols.commanded < sols.lengths).all()            # every cable pulls, so it stretched
    rigid = api.solve_poses(tri.replace(cable_stiffness=None), ts, tp)
    assert rigid.commanded is None and rigid[0].commanded is None
    assert np.array_equal(rigid.lengths, sols.lengths)      # EA changes the commands, not the pose


# --- the map --------------------------------------------------------------------------------------

def test_stiffness_map__quarter_turn_symmetric__paper_layout(paper):
    """The paper's layout is symmetric under a quarter turn (cable i -> i + 1): the map at
    theta_s + 90 deg is the map at theta_s with its directions turned by 90 deg."""
    ts = np.radians(np.tile([10.0, 37.0], 2) + np.repeat([0.0, 90.0], 2))
    tp = np.radians([8.0, 17.0, 8.0, 17.0])
    sm = forward.stiffness_map(paper, ts, tp)
    assert sm.solved.all() and sm.stable.all()
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for k in (0, 1):
        for value, vec in ((sm.translation, sm.translation_dir), (sm.rotation, sm.rotation_axis)):
            assert abs(value[k + 2] - value[k]) <= 1e-9 * value[k]
            assert abs(abs(vec[k + 2] @ (quarter @ vec[k])) - 1) <= 1e-9
    assert ((0 <= sm.translation_ratio) & (sm.translation_ratio <= 1)).all()
    for vec in (sm.translation_dir, sm.rotation_axis):
        assert np.allclose(np.linalg.norm(vec, axis=1), 1, rtol=0, atol=1e-12)
        assert (vec[np.arange(4), np.argmax(np.abs(vec), axis=1)] > 0).all()


def test_stiffness_map__reports_negative_tension__pose_cables_cannot_hold(paper):
    """At theta_p = 40 deg toward cable 1 the planar distribution needs T2 < 0: no command holds
    that pose (the forward answer would be another pose, cable 2 slack)."""
    sm = forward.stiffness_map(paper, np.radians([0.0, 45.0]), np.radians([40.0, 40.0]))
    assert sm.status == ("negative_tension", "solved")
    assert np.isnan(sm.translation[0]) and np.isnan(sm.conditioning[0]) and not sm.stable[0]
    assert sm.summary()["solved"] == 1 and sm.summary()["statuses"] == {"negative_tension": 1, "solved": 1}


# --- neckopt workspace --stiffness ----------------------------------------------------------------

def test_workspace_stiffness__files_and_summary__tri120(capsys, tmp_path, tri):
    code, plain, _ = run(capsys, "workspace", TRI, "--grid", "8x3", "--json")
    assert code == 0
    code, out, err = run(capsys, "workspace", TRI, "--grid", "8x3", "--json", "--stiffness", "--out", tmp_path / "w")
    assert code == 0, err
    before, after = json.loads(plain), json.loads(out)
    assert list(after) == list(before) + ["stiffness"]
    assert {k: v for k, v in after.items() if k not in ("stats", "stiffness")} == \
        {k: v for k, v in before.items() if k != "stats"}
    st = after["stiffness"]
    assert st["poses"] == st["solved"] == st["stable"] == 24 and st["model"] == "linear"
    assert json.loads((tmp_path / "w" / "summary.json").read_text())["stiffness"] == st
    assert (tmp_path / "w" / "stiffness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "stiffness.png" in (tmp_path / "w" / "report.md").read_text()
    rows = list(csv.DictReader(io.StringIO((tmp_path / "w" / "stiffness.csv").read_text())))
    assert len(rows) == 24 and list(rows[0]) == report.STIFFNESS_COLUMNS
    # one pose against an independent chain: inverse, commanded lengths, forward, eigen-decomposition
    row = rows[13]
    ts, tp = float(row["theta_s"]), float(row["theta_p"])
    inv = neckopt.solve(tri, ts, tp, None)
    C = np.array(forward.solve_forward(tri, forward.commanded_lengths(tri, inv.lengths, inv.tensions)).compliance)
    for block, key in ((slice(0, 3), "translation"), (slice(3, 6), "rotation")):
        ev, V = np.linalg.eigh(0.5 * (C + C.T)[block, block])
        assert abs(float(row[key]) - ev[-1]) <= 1e-9 * ev[-1]
        assert abs(float(row[f"{key}_ratio"]) - ev[-2] / ev[-1]) <= 1e-6
        direction = np.array([float(row[f"{key}_{c}"]) for c in "xyz"])
        assert abs(abs(direction @ V[:, -1]) - 1) <= 1e-9
    soft = max(rows, key=lambda r: float(r["translation"]))
    assert st["softest_translation"]["compliance"] == float(soft["translation"])
    assert st["translation_range"] == [min(float(r["translation"]) for r in rows), float(soft["translation"])]


def test_workspace_stiffness__exit_2_before_computing__rigid_hex60_and_elastica(capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = run(capsys, "workspace", rigid_config(tmp_path, "hex60"), "--grid", "4x2", "--stiffness",
                       "--out", out)
    assert code == 2 and err.count("\n") == 1 and "cables.stiffness" in err and "rank 5" in err
    code, _, err = run(capsys, "workspace", PROTOTYPE, "--grid", "4x2", "--stiffness", "--model", "elastica",
                       "--out", out)
    assert code == 2 and err.count("\n") == 1 and "forward statics takes one of linear, rod" in err
    assert not out.exists()


def test_workspace__no_forward_work__without_the_flag(capsys, tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the stiffness map ran without --stiffness")
    monkeypatch.setattr(forward, "stiffness_at", refuse)
    monkeypatch.setattr(forward, "build_forward", refuse)
    code, out, _ = run(capsys, "workspace", TRI, "--grid", "4x2", "--json", "--out", tmp_path / "w")
    assert code == 0 and "stiffness" not in json.loads(out)
    assert not any((tmp_path / "w" / f).exists() for f in report.STIFFNESS_FILES)


def _study(tmp_path, config: str, stiffness) -> str:
    path = tmp_path / "study.yaml"
    path.write_text(f"problem: workspace\nconfig: {config}\noutput: {tmp_path / 'out'}\nmodel: linear\n"
                    f"settings:\n  grid: 6x2\n  stiffness: {stiffness}\n")
    return str(path)


def test_study__stiffness_setting__writes_the_map(capsys, tmp_path):
    code, _, err = run(capsys, "run", _study(tmp_path, TRI, "true"), "--quiet")
    assert code == 0, err
    rows = (tmp_path / "out" / "stiffness.csv").read_text().splitlines()
    assert len(rows) == 13
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["stiffness"]["solved"] == 12


@pytest.mark.parametrize("config,value,match", [(TRI, '"yes"', "settings.stiffness"),
                                                (None, "true", "cables.stiffness")])
def test_study__stiffness_setting__exit_2_before_computing(capsys, tmp_path, config, value, match):
    config = config or rigid_config(tmp_path, "hex60")
    code, _, err = run(capsys, "run", _study(tmp_path, config, value), "--quiet")
    assert code == 2 and err.count("\n") == 1 and match in err
    assert not (tmp_path / "out").exists()


def test_stiffness_files__complete_without_warnings__no_pose_has_an_equilibrium(paper):
    """A 50 kg head overloads the spring: no grid pose has an inverse answer, so none is mapped."""
    import warnings
    from neckopt.config import Payload
    heavy = paper.replace(payload=Payload(mass=(50.0, 50.0), com_height=(0.0, 0.0)))
    ws = api.workspace(heavy, (8, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sm = forward.stiffness_at(heavy, ws.nominal)
        files = report.stiffness_files(ws, sm)
    s = sm.summary()
    assert s["solved"] == 0 and s["statuses"] == {"no_equilibrium": 24} and s["softest_translation"] is None
    assert "No grid pose has a forward answer: 24 no_equilibrium." in files["report.md"]
    assert len(files["stiffness.csv"].splitlines()) == 25
