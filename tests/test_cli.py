"""The command line end to end through main(argv)."""
import csv
import io
import json

import pytest


from conftest import PROTOTYPE, run

CFG = str(PROTOTYPE)



@pytest.mark.parametrize("method", ["closed-form", "ipopt"])
def test_solve_json__spec_fields(capsys, method):
    code, out, _ = run(capsys, "solve", CFG, "--theta-s", "20", "--theta-p", "20", "--method", method, "--json")
    assert code == 0
    d = json.loads(out)
    for key in ("model", "method", "theta_s", "theta_p", "t0", "s0", "F1", "F2", "M", "tensions",
                "lengths", "residual", "feasible", "status"):
        assert key in d
    assert d["method"] == method and d["status"] == "solved" and d["residual"] <= 1e-9
    assert d["tensions"][0] == pytest.approx(20.4083, rel=1e-5)
    assert d["theta_s"] == pytest.approx(0.3490658503988659)


def test_solve_table__readable(capsys):
    code, out, _ = run(capsys, "solve", CFG, "--theta-s", "20", "--theta-p", "20")
    assert code == 0 and "tension [N]" in out and "residual" in out


def test_solve_poses_csv__one_row_per_pose(capsys, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("theta_s_deg,theta_p_deg,t0\n0,0,0.085\n90,10,0.08\n20,20,0.085\n")
    out_file = tmp_path / "out.csv"
    code, _, _ = run(capsys, "solve", CFG, "--poses", str(poses), "--out", str(out_file))
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out_file.read_text())))
    assert len(rows) == 3 and rows[1]["t0"] == "0.08"
    assert float(rows[2]["T1"]) == pytest.approx(20.4083, rel=1e-5)
    assert all(float(r["residual"]) <= 1e-9 for r in rows)


@pytest.mark.parametrize("text,expect", [
    ("theta_s_deg,theta_p_deg\n0,abc\n", "line 2, column theta_p_deg = 'abc'"),
    ("theta_s_deg\n0\n", "missing column 'theta_p_deg'"),
    ("theta_s_deg,theta_p_deg,foo\n0,1,2\n", "unknown column 'foo'"),
    ("theta_s_deg,theta_p_deg\n0,-5\n", "theta_p = -5 deg"),
])
def test_solve_poses_bad_csv__exits_2(capsys, tmp_path, text, expect):
    poses = tmp_path / "poses.csv"
    poses.write_text(text)
    out_file = tmp_path / "out.csv"
    out_file.write_text("keep me")
    code, _, err = run(capsys, "solve", CFG, "--poses", str(poses), "--out", str(out_file))
    assert code == 2 and expect in err and err.count("\n") == 1
    assert out_file.read_text() == "keep me"     # nothing already written is lost


@pytest.mark.parametrize("argv,expect", [
    (["solve", CFG, "--theta-s", "20"], "--theta-p"),
    (["solve", CFG, "--theta-s", "x", "--theta-p", "1"], "invalid float value"),
    (["solve", CFG, "--theta-s", "0", "--theta-p", "1", "--model", "elastica", "--method", "closed-form"],
     "no closed form"),
    (["solve", CFG, "--theta-s", "0", "--theta-p", "1", "--t0", "0.5"], "t0 = 0.5"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_cli_input__exits_2_one_line(capsys, argv, expect):
    code, _, err = run(capsys, *argv)
    assert code == 2 and expect in err and err.count("\n") == 1


def test_config_command__prints_derived(capsys):
    code, out, _ = run(capsys, "config", CFG, "--json")
    d = json.loads(out)
    assert code == 0 and d["derived"]["critical_load_margin"] > 1
    assert d["derived"]["beta0"] == pytest.approx(0.2382, abs=5e-5)


def test_elastica_solve__json(capsys):
    code, out, _ = run(capsys, "solve", CFG, "--theta-s", "20", "--theta-p", "20", "--model", "elastica", "--json")
    d = json.loads(out)
    assert code == 0 and d["model"] == "elastica" and d["residual"] <= 1e-9
