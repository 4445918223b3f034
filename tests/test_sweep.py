"""Sweeps (neckopt/sweep.py, neckopt sweep): validation before any case, Monte Carlo seeding,
resume, failures, executors giving the same table."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from neckopt import cli, cli_sweep, sweep
from neckopt.config import ConfigError, InputError, mechanism_from_dict, read_yaml

ROOT = Path(__file__).resolve().parents[1]
PROTOTYPE = ROOT / "configs" / "gao2012.yaml"


def _study(tmp_path: Path, body: str, name: str = "study.yaml") -> Path:
    path = tmp_path / name
    path.write_text(f"problem: sweep\nconfig: {PROTOTYPE}\noutput: out\nmodel: linear\n{body}")
    return path


def _cli(argv: list[str]) -> int:
    """`neckopt sweep ...` as cli.main runs a command: bad input is exit 2."""
    parser = cli._Parser(prog="neckopt")
    cli_sweep.add_parser(parser.add_subparsers(dest="command", required=True, parser_class=cli._Parser))
    try:
        return cli_sweep.run(parser.parse_args(["sweep", *argv]))
    except (InputError, cli.UsageError):
        return 2


def _table(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _without_seconds(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


SOLVE_GRID = """compute:
  solve: {poses: [[20, 20], [0, 10]]}
vary:
  grid: {payload.mass: [0.0, 0.05, 0.5], payload.com_height: [0.0, 0.02]}
"""


# --- validation before any case runs ------------------------------------------------------------

@pytest.mark.parametrize("body, expected", [
    (SOLVE_GRID.replace("payload.mass", "payload.mas"), "did you mean 'payload.mass'"),
    (SOLVE_GRID.replace("solve:", "solv:"), "unknown key 'compute.solv'"),
    (SOLVE_GRID.replace("[0.0, 0.05, 0.5]", "[0.0, 0.05, -0.5]"), "case 5 (payload.mass = -0.5"),
    (SOLVE_GRID.replace("grid:", "grid: {}\n  cases:"), "expected exactly one of"),
    ("compute: {workspace: {grid: 10x0}}\nvary: {cases: [{spring.rate: 3000}]}\n", "compute.workspace.grid"),
    ("compute: {workspace: {at: design}}\nvary: {cases: [{spring.rate: 3000}]}\n", "expected compute.design"),
    ("compute: {design: {objective: minmax}}\nvary: {cases: [{spring.rate: 3000}]}\n", "compute.design.measure"),
    ("compute: {solve: {poses: [[1, 2]]}}\nvary: {cases: [{pose.t0: 0.09}, {pose.t0: 0.2}]}\n",
     "case 2 (pose.t0 = 0.2)"),
    ("compute: {solve: {poses: [[1, 2]]}}\nvary: {cases: [{spring: 3000}]}\n", "names a section"),
    ("compute: {solve: {poses: [[1, 2]]}}\nvary:\n  monte_carlo: {samples: 10, seed: 1, tolerances: "
     "{spring.rate: {uniform: [0.1, -0.1]}}}\n", "lo < hi"),
    ("compute: {solve: {poses: [[1, 2]]}}\nvary:\n  monte_carlo: {samples: 10, seed: 1, tolerances: "
     "{spring.flexural_rigidity: {normal: 0.01}}}\n", "expected a number to perturb"),
    ("compute: {solve: {poses: [[1, 2]]}}\nlimits: {workspace_fraction: {min: 1}}\n"
     "vary: {cases: [{spring.rate: 3000}]}\n", "not a numeric output of this sweep"),
    ("compute: {solve: {poses: [[1, 2]]}}\nexecutor: threads\nvary: {cases: [{spring.rate: 3000}]}\n",
     "executor = 'threads'"),
])
def test_sweep__bad_study__exits_2_before_any_case_runs(tmp_path, monkeypatch, capsys, body, expected):
    ran = []
    monkeypatch.setattr(sweep, "run_case", lambda *a: ran.append(a))
    path = _study(tmp_path, body)
    with pytest.raises(ConfigError) as err:
        sweep.run_sweep(path, executor="serial", quiet=True)
    assert expected in str(err.value) and "\n" not in str(err.value)
    assert _cli([str(path), "--executor", "serial", "--quiet"]) == 2
    assert ran == [] and not (tmp_path / "out").exists()


def test_sweep__bad_flag__exits_2(tmp_path):
    path = _study(tmp_path, SOLVE_GRID)
    assert _cli([str(path), "--workers", "0"]) == 2
    assert _cli([str(path), "--executor", "serial", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert not (tmp_path / "out").exists()


def test_sweep__cases_csv_of_another_study__refused_and_kept(tmp_path):
    path = _study(tmp_path, SOLVE_GRID)
    (tmp_path / "out").mkdir()
    other = tmp_path / "out" / "cases.csv"
    other.write_text("case,spring.rate,status\n1,3000,ok\n")
    with pytest.raises(InputError, match="not this study's"):
        sweep.run_sweep(path, executor="serial", quiet=True)
    assert other.read_text() == "case,spring.rate,status\n1,3000,ok\n"


# --- running -------------------------------------------------------------------------------------

def test_sweep__grid__one_row_per_case_with_inputs_and_outputs(tmp_path, capsys):
    path = _study(tmp_path, SOLVE_GRID)
    assert _cli([str(path), "--executor", "serial", "--json", "--quiet"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == {"cases": 6, "failed": 0, "output": str((tmp_path / "out").resolve())}
    rows = _table(tmp_path / "out" / "cases.csv")
    assert [int(r["case"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    assert [(float(r["payload.mass"]), float(r["payload.com_height"])) for r in rows] == [
        (m, h) for m in (0.0, 0.05, 0.5) for h in (0.0, 0.02)]
    base = read_yaml(PROTOTYPE)
    for r in rows:
        base["payload"] = {"mass": float(r["payload.mass"]), "com_height": float(r["payload.com_height"])}
        mech = mechanism_from_dict(base, "x")
        outputs, _ = sweep._solve_outputs(mech, ((20, 20), (0, 10)), "linear")
        assert r["config_hash"] == mech.digest
        assert float(r["solve_T_max"]) == outputs["solve_T_max"]
        assert r["status"] == "ok" and r["solve_status"] == "solved" and r["meets_limits"] == "true"
    # the payload's weight takes over part of the cables' pull against the compressed spring
    assert float(rows[4]["solve_T_max"]) < float(rows[2]["solve_T_max"]) < float(rows[0]["solve_T_max"])
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Best cases" in report and "Pareto" not in report      # no workspace: no front


def test_sweep__failed_case__recorded_and_others_run(tmp_path, monkeypatch, capsys):
    real = sweep._solve_outputs

    def flaky(mech, poses, model):
        if mech.payload.mass[0] == 0.5:
            raise RuntimeError("solver exploded\nsecond line")
        return real(mech, poses, model)
    monkeypatch.setattr(sweep, "_solve_outputs", flaky)
    path = _study(tmp_path, SOLVE_GRID)
    assert _cli([str(path), "--executor", "serial", "--quiet"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == ["neckopt sweep: case 5: solve: RuntimeError: solver exploded",
                   "neckopt sweep: case 6: solve: RuntimeError: solver exploded"]
    rows = _table(tmp_path / "out" / "cases.csv")
    assert [r["status"] for r in rows] == ["ok"] * 4 + ["failed"] * 2
    assert rows[4]["solve_T_max"] == "" and rows[4]["meets_limits"] == ""
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["failed"] == 2 and [f["case"] for f in summary["failed_cases"]] == [5, 6]


def test_sweep__resume__runs_only_the_missing_cases(tmp_path, monkeypatch):
    path = _study(tmp_path, SOLVE_GRID)
    sweep.run_sweep(path, executor="serial", quiet=True)
    table = tmp_path / "out" / "cases.csv"
    full = _table(table)
    lines = table.read_text().splitlines(keepends=True)
    table.write_text("".join(lines[:3]))                 # header + cases 1 and 2: as if killed
    ran = []
    real = sweep.run_case
    monkeypatch.setattr(sweep, "run_case", lambda case, *a: ran.append(case.id) or real(case, *a))
    out = sweep.run_sweep(path, executor="serial", quiet=True)
    assert ran == [3, 4, 5, 6] and (out.ran, out.skipped, out.cases) == (4, 2, 6)
    assert _without_seconds(_table(table)) == _without_seconds(full)
    ran.clear()
    assert sweep.run_sweep(path, executor="serial", quiet=True).ran == 0 and ran == []


def test_sweep__resume__torn_last_row_runs_again(tmp_path, monkeypatch):
    path = _study(tmp_path, SOLVE_GRID)
    sweep.run_sweep(path, executor="serial", quiet=True)
    table = tmp_path / "out" / "cases.csv"
    full = _table(table)
    text = table.read_text()
    cut = text.index("\n4,")
    table.write_text(text[:cut + 12])                    # cases 1-3 whole, case 4 killed mid-write
    ran = []
    real = sweep.run_case
    monkeypatch.setattr(sweep, "run_case", lambda case, *a: ran.append(case.id) or real(case, *a))
    sweep.run_sweep(path, executor="serial", quiet=True)
    assert ran == [4, 5, 6] and _without_seconds(_table(table)) == _without_seconds(full)


def test_sweep__interrupted__table_intact_and_rerun_completes(tmp_path, monkeypatch):
    path = _study(tmp_path, SOLVE_GRID)
    real = sweep.run_case

    def interrupt_at_4(case, *a):
        if case.id == 4:
            raise KeyboardInterrupt
        return real(case, *a)
    monkeypatch.setattr(sweep, "run_case", interrupt_at_4)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(path, executor="serial", quiet=True)
    table = tmp_path / "out" / "cases.csv"
    assert [r["case"] for r in _table(table)] == ["1", "2", "3"]
    monkeypatch.setattr(sweep, "run_case", real)
    out = sweep.run_sweep(path, executor="serial", quiet=True)
    assert (out.ran, out.skipped) == (3, 3) and [r["case"] for r in _table(table)] == ["1", "2", "3", "4", "5", "6"]


WORKSPACE_CASES = """compute:
  solve: {poses: [[20, 20]]}
  workspace: {grid: 8x3}
vary:
  cases: [{limits.tension_min: 0.0}, {limits.tension_min: 12.0}, {payload.mass: [0.0, 0.5]}]
"""


def test_sweep__executors__identical_tables(tmp_path):
    path = _study(tmp_path, WORKSPACE_CASES)
    tables = {}
    for name, kw in (("serial", {}), ("processes", {"workers": 2})):
        out = sweep.run_sweep(path, tmp_path / name, executor=name, quiet=True, **kw)
        assert out.executor == name and out.failed == 0
        tables[name] = _without_seconds(_table(tmp_path / name / "cases.csv"))
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        out = sweep.run_sweep(path, tmp_path / "dask", scheduler=cluster.scheduler_address, quiet=True)
    assert out.executor == "dask"
    tables["dask"] = _without_seconds(_table(tmp_path / "dask" / "cases.csv"))
    assert tables["processes"] == tables["serial"] and tables["dask"] == tables["serial"]
    rows = tables["serial"]
    # a tension floor of 12 N cuts the workspace; the payload range is a set the workspace checks
    assert float(rows[0]["workspace_fraction"]) == 1.0 and float(rows[1]["workspace_fraction"]) < 1.0
    assert rows[1]["meets_limits"] == "false" and rows[2]["payload.mass"] == "[0.0, 0.5]"
    assert (tmp_path / "serial" / "pareto.png").read_bytes()[:4] == b"\x89PNG"


def test_sweep__dask_missing__one_line_error(tmp_path, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "distributed", None)
    path = _study(tmp_path, SOLVE_GRID)
    with pytest.raises(InputError, match=r"pip install 'neckopt\[dask\]'"):
        sweep.run_sweep(path, executor="dask", quiet=True)
    assert not (tmp_path / "out").exists()


# --- Monte Carlo ---------------------------------------------------------------------------------

MONTE_CARLO = """compute:
  solve: {poses: [[20, 20], [0, 10]]}
limits: {solve_T_max: {max: 22.45}}
vary:
  monte_carlo:
    samples: 40
    seed: SEED
    tolerances:
      geometry.base_radius: {normal: 0.0005}
      spring.rate: {uniform: [-0.05, 0.05], relative: true}
"""


def test_sweep__monte_carlo__seeded_and_reproducible(tmp_path):
    one = sweep.plan(_study(tmp_path, MONTE_CARLO.replace("SEED", "7"), "a.yaml"))
    again = sweep.plan(_study(tmp_path, MONTE_CARLO.replace("SEED", "7"), "b.yaml"))
    other = sweep.plan(_study(tmp_path, MONTE_CARLO.replace("SEED", "8"), "c.yaml"))
    values = [c.values for c in one.cases]
    assert values == [c.values for c in again.cases] and values != [c.values for c in other.cases]
    assert one.cases[0].id == 0 and one.cases[0].values == (("geometry.base_radius", 0.06), ("spring.rate", 4153.0))
    a = np.array([dict(c.values)["geometry.base_radius"] for c in one.cases[1:]])
    k = np.array([dict(c.values)["spring.rate"] for c in one.cases[1:]])
    assert len(a) == 40 and abs(a.mean() - 0.06) < 4 * 0.0005 / math.sqrt(40) and 0.0002 < a.std() < 0.001
    assert np.all((k >= 4153 * 0.95) & (k <= 4153 * 1.05)) and k.std() > 0
    assert all(c.mechanism.base_radius == dict(c.values)["geometry.base_radius"] for c in one.cases)


def test_sweep__monte_carlo__report_gives_percentiles_and_probability(tmp_path, monkeypatch):
    # Every sample is a new spring rate: CasADi's VM is faster than compiling each (README, Sweeps).
    monkeypatch.setenv("NECKOPT_JIT", "0")
    path = _study(tmp_path, MONTE_CARLO.replace("SEED", "7"))
    out = sweep.run_sweep(path, executor="serial", quiet=True)
    rows = _table(tmp_path / "out" / "cases.csv")
    assert out.cases == 41 and out.failed == 0
    t_max = np.array([float(r["solve_T_max"]) for r in rows[1:]])
    meets = [r["meets_limits"] == "true" for r in rows[1:]]
    assert meets == list(t_max <= 22.45) and 0 < sum(meets) < 40     # the limit splits the samples
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["monte_carlo"]
    assert summary["probability_meets_limits"] == sum(meets) / 40
    lo, hi = summary["probability_interval_95"]
    assert lo < sum(meets) / 40 < hi
    assert summary["outputs"]["solve_T_max"]["p50"] == pytest.approx(float(np.percentile(t_max, 50)), rel=1e-12)
    assert (tmp_path / "out" / "histograms.png").read_bytes()[:4] == b"\x89PNG"
    assert "Probability that the design still meets its limits" in (tmp_path / "out" / "report.md").read_text()


# --- catalogues and shipped studies --------------------------------------------------------------

def test_sweep__catalogue__rows_are_cases_and_info_is_copied(tmp_path):
    csv_path = tmp_path / "springs.csv"
    csv_path.write_text("# a comment line\npart,spring.rate,pose.t0\nA,3000,\nB,5000,0.09\n")
    body = (f"compute: {{solve: {{poses: [[20, 20]]}}}}\nvary:\n  catalogue: {{file: {csv_path}, info: [part]}}\n")
    p = sweep.plan(_study(tmp_path, body))
    assert p.header[:4] == ("case", "part", "spring.rate", "pose.t0")
    assert [(c.info, c.values) for c in p.cases] == [
        ((("part", "A"),), (("spring.rate", 3000),)),
        ((("part", "B"),), (("spring.rate", 5000), ("pose.t0", 0.09)))]
    assert p.cases[0].mechanism.t0 == 0.085 and p.cases[1].mechanism.t0 == 0.09
    csv_path.write_text("part,spring.rat\nA,3000\n")
    with pytest.raises(ConfigError, match="did you mean 'spring.rate'"):
        sweep.plan(_study(tmp_path, body))


def test_sweep__pareto__keeps_the_non_dominated_points():
    pts = [(1.0, 20.0, 1), (1.0, 22.0, 2), (0.9, 18.0, 3), (0.8, 19.0, 4), (0.9, 18.0, 5)]
    assert sweep.pareto(pts) == [(0.9, 18.0, 3), (0.9, 18.0, 5), (1.0, 20.0, 1)]


def test_sweep__shipped_spring_catalogue__consistent_stock_springs():
    p = sweep.plan(ROOT / "problems" / "sweep_springs.yaml")
    assert len(p.cases) >= 20
    from neckopt.api import describe
    for case in p.cases:
        s, info = case.mechanism.spring, dict(case.info)
        n = float(info["active_coils"])
        rate = s.shear_modulus * s.wire_diameter ** 4 / (8 * (2 * s.coil_radius) ** 3 * n)
        assert s.rate == pytest.approx(rate, rel=5e-3)          # K = G d^4 / (8 D^3 n), rounded
        assert s.free_length == pytest.approx(n * s.pitch + 2 * s.wire_diameter, rel=0.02)
        assert case.mechanism.t0 < s.free_length and describe(case.mechanism)["critical_load_margin"] > 1


def test_sweep__shipped_tolerance_study__plans_the_papers_optimum():
    p = sweep.plan(ROOT / "problems" / "tolerances.yaml")
    nominal = p.cases[0].mechanism
    assert (nominal.base_radius, nominal.platform_radius) == (0.03418, 0.03)
    assert len(p.cases) == 201 and p.spec.seed == 7


def test_sweep__design_case__keeps_a_radius_list_in_its_ratios():
    """A designed case's mechanism (its workspace stage runs on it) keeps a per-cable radius list
    in its ratios, scaled to the design's radii (the design moves the lists' means)."""
    from neckopt import load_config
    tri = load_config(ROOT / "configs" / "tri120.yaml")
    lists = tri.replace(base_radii=(0.055, 0.06, 0.065))          # mean 0.06 m, the config's a
    out, why, at = sweep._design_outputs(lists, "minmax", "max", "linear")
    assert at is not None, why
    assert at.base_radius == out["design_a"] and at.platform_radius == out["design_b"]
    np.testing.assert_allclose(np.array(at.base_radii) / at.base_radius, np.array(lists.base_radii) / 0.06,
                               rtol=1e-12)
    assert at.platform_radii is None
