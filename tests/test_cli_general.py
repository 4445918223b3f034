"""The command line on SPEC 5's general mechanisms (any layout, the rod, tension distributions)
end to end through main(argv)."""
import csv
import io
import json
import math
import re

import numpy as np
import pytest

from neckopt import load_config, solve_poses
from neckopt.report import pose_columns, workspace_columns, workspace_csv
from neckopt.workspace import Extreme, WorkspaceResult

from conftest import PROTOTYPE, ROOT, run

PAPER = str(PROTOTYPE)
TRI = str(ROOT / "configs" / "tri120.yaml")
HEX = str(ROOT / "configs" / "hex60.yaml")
POSE = ("--theta-s", "20", "--theta-p", "20")
OUT_OF_PLANE = ("s_perp", "twist", "F_perp", "M_perp", "M_z")



@pytest.fixture
def hex_limited(tmp_path):
    """hex60 with tension_max = 40 N (the centered distribution needs an upper limit)."""
    text = (ROOT / "configs" / "hex60.yaml").read_text()
    old = "tension_max: null"
    assert old in text
    path = tmp_path / "hex60_limited.yaml"
    path.write_text(text.replace(old, "tension_max: 40"))
    return str(path)


def test_solve_json__tri120_three_tensions_and_out_of_plane_fields(capsys):
    code, out, err = run(capsys, "solve", TRI, *POSE, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["status"] == "solved" and d["success"] is True and d["residual"] <= 1e-9
    assert len(d["tensions"]) == len(d["lengths"]) == 3
    assert d["distribution"] == "min-norm" and d["method"] == "newton"
    for key in OUT_OF_PLANE:
        assert isinstance(d[key], float)
    # three cables cannot hold the bend in its plane: the spine moves out of it and twists
    assert d["s_perp"] != 0 and d["twist"] != 0 and d["M_z"] != 0


def test_solve_text__tri120_three_rows_and_a_3d_spine_line(capsys):
    code, out, err = run(capsys, "solve", TRI, *POSE)
    assert code == 0, err
    rows = re.findall(r"^\s+(\d+)\s+\S+\s+\S+$", out, re.MULTILINE)
    assert rows == ["1", "2", "3"]
    assert "distribution min-norm" in out
    assert re.search(r"^3D spine  s_perp = \S+ m, twist = \S+ rad \(\S+ deg\), F_perp = \S+ N, M_perp = \S+ N m, "
                     r"M_z = \S+ N m$", out, re.MULTILINE)


@pytest.mark.parametrize("distribution", ["min-norm", "centered"])
def test_solve_json__hex60_each_distribution_balanced_within_limits(capsys, hex_limited, distribution):
    code, out, err = run(capsys, "solve", hex_limited, *POSE, "--distribution", distribution, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["distribution"] == distribution and d["status"] == "solved" and d["residual"] <= 1e-9
    T = np.array(d["tensions"])
    assert T.shape == (6,) and d["feasible"] is True and T.min() >= 0 and T.max() <= 40


def test_solve_json__hex60_centered_has_a_larger_least_margin_than_min_norm(capsys, hex_limited):
    tensions = {}
    for distribution in ("min-norm", "centered"):
        code, out, err = run(capsys, "solve", hex_limited, *POSE, "--distribution", distribution, "--json")
        assert code == 0, err
        tensions[distribution] = np.array(json.loads(out)["tensions"])
    margin = {k: np.minimum(T, 40 - T).min() for k, T in tensions.items()}
    norm = {k: float(T @ T) for k, T in tensions.items()}
    assert margin["centered"] > margin["min-norm"] + 1e-6
    assert norm["min-norm"] < norm["centered"]


def test_solve__hex60_default_distribution_is_min_norm(capsys):
    code, out, err = run(capsys, "solve", HEX, *POSE, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["distribution"] == "min-norm" and len(d["tensions"]) == 6 and d["residual"] <= 1e-9


def test_solve_planar__tri120_exits_2_with_the_reason(capsys):
    code, out, err = run(capsys, "solve", TRI, *POSE, "--distribution", "planar")
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "planar" in err and "3 cables" in err and "tri120" in err


def test_solve_centered__without_tension_max_exits_2(capsys):
    code, out, err = run(capsys, "solve", HEX, *POSE, "--distribution", "centered")
    assert code == 2 and out == "" and err.count("\n") == 1 and "tension_max" in err


@pytest.mark.parametrize("config", [PAPER, TRI])
def test_solve_elastica_min_norm__exits_2_one_line(capsys, config):
    code, out, err = run(capsys, "solve", config, *POSE, "--model", "elastica", "--distribution", "min-norm")
    assert code == 2 and out == "" and err.count("\n") == 1 and "elastica" in err


def test_solve_general__method_other_than_newton_exits_2(capsys):
    code, _, err = run(capsys, "solve", TRI, *POSE, "--method", "closed-form")
    assert code == 2 and err.count("\n") == 1 and "newton" in err


def test_solve_distribution__unknown_name_exits_2(capsys):
    code, _, err = run(capsys, "solve", HEX, *POSE, "--distribution", "even")
    assert code == 2 and err.count("\n") == 1 and "invalid choice" in err


def test_solve_rod__paper_layout_at_20_20_matches_the_shooting_reference(capsys):
    code, out, err = run(capsys, "solve", PAPER, *POSE, "--model", "rod", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["model"] == "rod" and d["status"] == "solved" and d["residual"] <= 1e-9
    # an independent shooting solution of SPEC 5's rod (scipy)
    assert d["tensions"] == pytest.approx([18.22995, 8.81556, 14.07111, 20.24071], rel=1e-5)


def _readme_example(name: str) -> str:
    readme = (ROOT / "README.md").read_text()
    return readme.split(f"$ neckopt solve configs/{name}.yaml --theta-s 20 --theta-p 20\n", 1)[1].split("```", 1)[0]


def test_solve_text__tri120_output_as_in_the_readme(capsys):
    code, out, err = run(capsys, "solve", TRI, *POSE)
    assert code == 0, err
    noise = re.compile(r"^residual .*$", re.MULTILINE)     # rounding noise, see below
    assert noise.sub("", out) == noise.sub("", _readme_example("tri120"))


def test_solve_text__paper_default_output_as_in_the_readme(capsys):
    code, out, err = run(capsys, "solve", PAPER, *POSE)
    assert code == 0, err
    block = _readme_example("gao2012")
    # the residuals are rounding noise (1e-15) that moves with the floating-point evaluation order
    noise = re.compile(r"^residual .*$", re.MULTILINE)
    assert noise.sub("", out) == noise.sub("", block)
    assert re.match(r"residual  \d\.\d\de-1\d \(max abs of the six balance components, N / N m\); "
                    r"spine \d\.\d\de-1\d N m$", noise.search(out).group(0))
    assert "3D spine" not in out and "distribution" not in out


def test_solve_text__paper_planar_asked_for_prints_as_the_default(capsys):
    _, default, _ = run(capsys, "solve", PAPER, *POSE)
    code, planar, err = run(capsys, "solve", PAPER, *POSE, "--distribution", "planar")
    assert code == 0, err
    assert planar == default


def test_solve_json__paper_min_norm_is_general_and_balanced(capsys):
    code, out, err = run(capsys, "solve", PAPER, *POSE, "--distribution", "min-norm", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["distribution"] == "min-norm" and d["method"] == "newton" and d["residual"] <= 1e-9
    _, planar, _ = run(capsys, "solve", PAPER, *POSE, "--json")
    p = json.loads(planar)
    # the least-norm distribution of the four cables has a smaller sum of squares than (13)'s
    assert sum(t * t for t in d["tensions"]) < sum(t * t for t in p["tensions"])


def test_solve_poses_csv__tri120_columns_for_three_cables_new_ones_last(capsys, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("theta_s_deg,theta_p_deg\n0,5\n20,20\n200,15\n")
    out_file = tmp_path / "out.csv"
    code, _, err = run(capsys, "solve", TRI, "--poses", str(poses), "--out", str(out_file))
    assert code == 0, err
    reader = csv.DictReader(io.StringIO(out_file.read_text()))
    rows = list(reader)
    assert reader.fieldnames == pose_columns(3)
    assert "T4" not in reader.fieldnames and reader.fieldnames[-6:] == [*OUT_OF_PLANE, "distribution"]
    assert len(rows) == 3 and all(r["status"] == "solved" and float(r["residual"]) <= 1e-9 for r in rows)
    assert all(r["distribution"] == "min-norm" for r in rows)
    code, single, _ = run(capsys, "solve", TRI, *POSE, "--json")
    d = json.loads(single)
    assert [float(rows[1][f"T{i}"]) for i in (1, 2, 3)] == pytest.approx(d["tensions"], rel=1e-12)
    assert float(rows[1]["twist"]) == pytest.approx(d["twist"], rel=1e-12)


def test_solve_poses_csv__paper_columns_keep_their_positions(capsys, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("theta_s_deg,theta_p_deg\n20,20\n")
    code, out, err = run(capsys, "solve", PAPER, "--poses", str(poses))
    assert code == 0, err
    header = out.splitlines()[0].split(",")
    paper = ["theta_s_deg", "theta_p_deg", "theta_s", "theta_p", "t0", "mass", "com_height", "s0", "F1", "F2", "M",
             "T1", "T2", "T3", "T4", "l1", "l2", "l3", "l4", "residual", "spine_residual", "feasible", "status",
             "iterations"]
    assert header[:len(paper)] == paper and header[len(paper):] == [*OUT_OF_PLANE, "distribution"]
    row = next(csv.DictReader(io.StringIO(out)))
    assert float(row["T1"]) == pytest.approx(20.4083, rel=1e-5)
    assert row["distribution"] == "planar" and all(float(row[k]) == 0 for k in OUT_OF_PLANE)


def test_solve_poses_json__hex60_distribution_per_record(capsys, tmp_path, hex_limited):
    poses = tmp_path / "poses.csv"
    poses.write_text("theta_s_deg,theta_p_deg\n0,10\n45,20\n")
    code, out, err = run(capsys, "solve", hex_limited, "--poses", str(poses), "--distribution", "centered", "--json")
    assert code == 0, err
    records = json.loads(out)
    assert [len(r["tensions"]) for r in records] == [6, 6]
    assert all(r["distribution"] == "centered" and r["residual"] <= 1e-9 for r in records)


def test_solve_poses_planar__tri120_exits_2_and_keeps_the_output(capsys, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("theta_s_deg,theta_p_deg\n20,20\n")
    out_file = tmp_path / "out.csv"
    out_file.write_text("keep me")
    code, _, err = run(capsys, "solve", TRI, "--poses", str(poses), "--out", str(out_file), "--distribution", "planar")
    assert code == 2 and err.count("\n") == 1 and "3 cables" in err
    assert out_file.read_text() == "keep me"


@pytest.mark.parametrize("config,n,angles,planar,default", [
    (PAPER, 4, [90, 180, 270, 0], True, "planar"),
    (TRI, 3, [90, 210, 330], False, "min-norm"),
    (HEX, 6, [90, 150, 210, 270, 330, 30], True, "min-norm"),
])
def test_config_json__layout_and_torsional_rigidity(capsys, config, n, angles, planar, default):
    code, out, err = run(capsys, "config", config, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert {"config", "derived", "hash"} <= set(d)
    lay = d["layout"]
    assert lay["n_cables"] == n and lay["cable_angles_deg"] == angles == lay["platform_angles_deg"]
    assert lay["base_radii"] == [0.06] * n and lay["platform_radii"] == [0.05] * n
    assert lay["planar_exists"] is planar and lay["default_distribution"] == default
    assert (lay["planar_reason"] is None) is lay["planar_available"]
    m = load_config(config)
    assert d["derived"]["C0"] == m.spring.C0 > 0
    assert d["derived"]["C"] == pytest.approx(m.spring.C0 * m.t0 / m.spring.free_length, rel=1e-15)


def test_config_text__tri120_says_why_planar_does_not_exist(capsys):
    code, out, err = run(capsys, "config", TRI)
    assert code == 0, err
    assert re.search(r"^C0 +0\.263\d+ N m\^2$", out, re.MULTILINE)
    assert re.search(r"^cables +3$", out, re.MULTILINE)
    assert re.search(r"^ +3 +330 +330 +0\.06 +0\.05$", out, re.MULTILINE)
    assert re.search(r"^planar distribution +does not exist: 3 cables", out, re.MULTILINE)
    assert re.search(r"^default distribution +min-norm$", out, re.MULTILINE)


def test_config_text__paper_planar_exists_and_is_default(capsys):
    code, out, err = run(capsys, "config", PAPER)
    assert code == 0, err
    assert re.search(r"^cables +4 \(the paper's layout\)$", out, re.MULTILINE)
    assert re.search(r"^planar distribution +exists$", out, re.MULTILINE)
    assert re.search(r"^default distribution +planar$", out, re.MULTILINE)


def test_workspace_csv__any_cable_count_from_the_tensions_shape():
    mech = load_config(TRI)
    ts, tp = np.meshgrid(np.radians([0.0, 120.0, 250.0]), np.radians([5.0, 15.0]))
    sols = solve_poses(mech, ts.ravel(), tp.ravel())
    T = sols.tensions
    none = Extreme(math.nan, 0, 0.0, 0.0, 0.0, 0.0, "grid")
    ws = WorkspaceResult(mech, "linear", np.radians([0.0, 120.0, 250.0]), np.radians([5.0, 15.0]), mech.t0,
                         sols, T, T, sols.success, none, none, none, none)
    reader = csv.DictReader(io.StringIO(workspace_csv(ws)))
    rows = list(reader)
    assert reader.fieldnames == workspace_columns(3) and "T3_max" in reader.fieldnames and "T4" not in reader.fieldnames
    assert len(rows) == 6
    assert [float(rows[4][f"T{i}"]) for i in (1, 2, 3)] == pytest.approx(T[4], rel=1e-15)
    assert float(rows[4]["s_perp"]) == pytest.approx(sols.s_perp[4], rel=1e-15) and sols.s_perp[4] != 0
    assert float(rows[4]["margin"]) == pytest.approx(T[4].min(), rel=1e-15)


def test_solve_json__three_cables_centered_same_tensions_as_min_norm(capsys, tmp_path):
    path = tmp_path / "tri120_limited.yaml"
    path.write_text((ROOT / "configs" / "tri120.yaml").read_text().replace("tension_max: null", "tension_max: 40"))
    tensions = {}
    for distribution in ("min-norm", "centered"):
        code, out, err = run(capsys, "solve", str(path), *POSE, "--distribution", distribution, "--json")
        assert code == 0, err
        d = json.loads(out)
        assert d["distribution"] == distribution and d["residual"] <= 1e-9
        tensions[distribution] = d["tensions"]
    # N = 3 is square: the distribution has nothing to choose
    assert tensions["centered"] == pytest.approx(tensions["min-norm"], rel=1e-9)


def test_workspace_text__general_layouts_add_distribution_and_feasible_any_columns(capsys):
    code, out, err = run(capsys, "workspace", TRI, HEX, "--grid", "4x2", "--quiet")
    assert code == 0, err
    header, _, *rows = out.splitlines()
    assert header.split()[:6] == ["config", "poses", "feasible", "distribution", "feasible", "any"]
    assert [r.split()[:4] for r in rows] == [["tri120", "8", "8", "min-norm"], ["hex60", "8", "8", "min-norm"]]


def test_workspace_text__paper_planar_table_as_before(capsys):
    code, out, err = run(capsys, "workspace", PAPER, "--grid", "4x2", "--quiet")
    assert code == 0, err
    assert out.splitlines()[0].split() == ["config", "poses", "feasible", "fraction", "min", "T", "[N]", "max", "T",
                                           "[N]", "cont.", "min", "T", "cont.", "max", "T", "limiting", "cable",
                                           "verdict"]


def test_workspace_bad_distribution__second_config_refused_before_any_work(capsys, tmp_path):
    out_dir = tmp_path / "out"
    # the paper's config is fine under the elastica; tri120's default min-norm is not
    code, out, err = run(capsys, "workspace", PAPER, TRI, "--grid", "4x2", "--model", "elastica", "--quiet",
                         "--out", str(out_dir))
    assert code == 2 and out == "" and err.count("\n") == 1 and "elastica" in err
    assert not out_dir.exists()


def test_workspace_out__three_cables_poses_csv_generic(capsys, tmp_path):
    out_dir = tmp_path / "ws"
    code, _, err = run(capsys, "workspace", TRI, "--grid", "4x2", "--quiet", "--out", str(out_dir), "--json")
    assert code == 0, err
    reader = csv.DictReader(io.StringIO((out_dir / "poses.csv").read_text()))
    rows = list(reader)
    assert reader.fieldnames == workspace_columns(3) and len(rows) == 8
    assert all(r["feasible_any"] in ("true", "false") for r in rows)
    report = (out_dir / "report.md").read_text()
    assert "with the min-norm distribution" in report and "feasible with some distribution" in report
    assert "no continuous search or certificate" in report and "polished by IPOPT" not in report
