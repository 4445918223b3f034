"""The benchmark and its baselines: answers agree; the command's contract. No timed assertions."""
import json

import numpy as np
import pytest

from neckopt import baselines, kernels
from neckopt.cli import main
from neckopt.statics import solve_grid
from neckopt.workspace import grid_angles


def test_numpy_baseline__matches_solve_grid(mech):
    ts, tp = grid_angles(24, 7, mech.theta_p_max)
    ours = solve_grid(mech, ts, tp)
    s0, F1, M, T, l, r = baselines.linear_grid(mech, ts, tp, mech.t0)
    np.testing.assert_allclose(ours.tensions, T.reshape(-1, 4), rtol=1e-11)
    np.testing.assert_allclose(ours.lengths, l.reshape(-1, 4), rtol=1e-12)
    assert ours.residual.max() <= 1e-12 and r.max() <= 1e-9


def test_compiled_and_vm_kernels__agree(mech):
    ts, tp = grid_angles(10, 4, mech.theta_p_max)
    sol = np.column_stack(baselines.linear_inplane(mech, tp, mech.t0))
    pp = np.column_stack([tp, np.cos(tp), np.sin(tp), sol[:, :5]])
    sc = np.array([mech.t0, 0.05, 0.0, mech.base_radius, mech.platform_radius])
    vm = kernels.VMLoops(kernels._pose_kernel(mech)).grid(np.cos(ts), np.sin(ts), pp, sc)
    compiled = kernels.pose_loops(mech).grid(np.cos(ts), np.sin(ts), pp, sc)
    np.testing.assert_allclose(vm[0], compiled[0], rtol=1e-13)      # tensions
    np.testing.assert_allclose(vm[1], compiled[1], rtol=1e-13)      # lengths
    # The residuals are round-off (~1e-12 N) either way; FMA contraction changes their last bits.
    assert vm[2].max() <= 1e-11 and compiled[2].max() <= 1e-11


def test_bench_quick__json_contract(tmp_path, capsys):
    out = tmp_path / "bench.md"
    code = main(["bench", "--quick", "--json", "--out", str(out)])
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"machine", "workloads"}
    names = [w["name"] for w in d["workloads"]]
    assert names == ["linear_grid", "elastica_grid", "design_average_sum", "design_minmax_max", "design_elastica"]
    for w in d["workloads"]:
        assert {"name", "neckopt_s", "baseline_s", "ratio", "agree"} <= set(w)
        assert w["neckopt_s"] > 0 and w["baseline_s"] > 0
        assert w["ratio"] == pytest.approx(w["baseline_s"] / w["neckopt_s"])
        assert w["agree"], w["detail"]
    assert code == 0
    assert "| linear_grid" in out.read_text()
