"""The benchmark and its baselines: answers agree; the command's contract. No timed assertions."""
import dataclasses
import importlib.util
import json
import math

import numpy as np
import pytest

from neckopt import baselines, bench, design, kernels, load_config, solve_poses, spring
from neckopt.cli import main
from neckopt.statics import solve_grid
from neckopt.workspace import grid_angles

from conftest import ROOT


def test_numpy_baseline__matches_solve_grid(mech):
    ts, tp = grid_angles(24, 7, mech.theta_p_max)
    ours = solve_grid(mech, ts, tp)
    s0, F1, M, T, l, r = baselines.linear_grid(mech, ts, tp, mech.t0)
    np.testing.assert_allclose(ours.tensions, T.reshape(-1, 4), rtol=1e-11)
    np.testing.assert_allclose(ours.lengths, l.reshape(-1, 4), rtol=1e-12)
    assert ours.residual.max() <= 1e-12 and r.max() <= 1e-9


def test_lean_baseline__matches_solve_grid__with_a_payload_above_o(mech):
    m2 = mech.replace(payload=dataclasses.replace(mech.payload, com_height=(0.03, 0.03)))
    ts, tp = grid_angles(24, 7, m2.theta_p_max)
    ours = solve_grid(m2, ts, tp)
    T = baselines.linear_tensions(m2, ts, tp, m2.t0)
    assert T.shape == (7, 24, 4)
    np.testing.assert_allclose(ours.tensions, T.reshape(-1, 4), rtol=1e-11)


@pytest.mark.parametrize("layout", ["tri120", "hex60"])
def test_layout_variant__is_the_shipped_config__of_the_prototype(mech, layout):
    shipped = load_config(ROOT / "configs" / f"{layout}.yaml")
    ours = bench.layout_variant(mech, layout)
    # The shipped configs add the cables' EA, which forward statics uses and inverse statics not.
    assert dataclasses.replace(ours, name=shipped.name, source=shipped.source,
                               cable_stiffness=shipped.cable_stiffness) == shipped


def test_root_baseline__matches_solve_poses__three_cables(mech):
    tri = bench.layout_variant(mech, "tri120")
    ts, tp = grid_angles(12, 4, tri.theta_p_max)
    TS, TP = np.meshgrid(ts, tp)
    ours = solve_poses(tri, TS.ravel(), TP.ravel())
    T = baselines.general_root_grid(tri, ts, tp, tri.t0)
    assert T.shape == (48, 3) and ours.success.all()
    np.testing.assert_allclose(T, ours.tensions, rtol=1e-9)


def test_slsqp_baseline__matches_min_norm__six_cables(mech):
    hexa = bench.layout_variant(mech, "hex60")
    ts, tp = grid_angles(6, 3, hexa.theta_p_max)
    TS, TP = np.meshgrid(ts, tp)
    ours = solve_poses(hexa, TS.ravel(), TP.ravel(), distribution="min-norm")
    T = baselines.general_minnorm_grid(hexa, ts, tp, hexa.t0)
    assert T.shape == (18, 6) and ours.success.all()
    assert np.abs(T - ours.tensions).max() <= 1e-6 * np.abs(ours.tensions).max()


def test_pose_agreement__fails__where_the_baseline_lost_a_pose(mech):
    tri = bench.layout_variant(mech, "tri120")
    ours = solve_poses(tri, np.radians([0.0, 30.0]), np.radians([10.0, 10.0]))
    agree = bench._poses_agree(1e-6)
    assert agree(ours, ours.tensions.copy())[0]
    lost = ours.tensions.copy()
    lost[1, 0] = np.nan
    ok, detail = agree(ours, lost)
    assert not ok and "baseline 1" in detail
    off = ours.tensions * (1 + 1e-5)
    assert not agree(ours, off)[0]


def test_compiled_and_vm_kernels__agree(mech):
    ts, tp = grid_angles(10, 4, mech.theta_p_max)
    sol = np.column_stack(baselines.linear_inplane(mech, tp, mech.t0))
    pp = np.column_stack([tp, np.cos(tp), np.sin(tp), sol[:, :5]])
    F2 = spring.compression_load(mech.spring, mech.t0)
    sc = np.array([mech.t0, 0.05, 0.0, mech.base_radius, mech.platform_radius, F2])
    vm = kernels.VMLoops(*kernels.loop_functions(mech.gravity)).grid(np.cos(ts), np.sin(ts), pp, sc)
    compiled = kernels.pose_loops(mech).grid(np.cos(ts), np.sin(ts), pp, sc)
    np.testing.assert_allclose(vm[0], compiled[0], rtol=1e-13)      # tensions
    np.testing.assert_allclose(vm[1], compiled[1], rtol=1e-13)      # lengths
    # The residuals are round-off (~1e-12 N) either way; FMA contraction changes their last bits.
    assert vm[2].max() <= 1e-11 and compiled[2].max() <= 1e-11
    for worst, r in ((vm[3], vm[2]), (compiled[3], compiled[2])):       # each row's largest residual
        np.testing.assert_array_equal(worst, r.max(axis=1))
    # A row with a number that is not finite has no worst residual: NaN, which no tolerance passes.
    pp_bad = pp.copy()
    pp_bad[2, 3] = np.nan                                                  # s0 of the third row
    residuals = []
    for loops in (kernels.VMLoops(*kernels.loop_functions(mech.gravity)), kernels.pose_loops(mech)):
        _, _, r, worst = loops.grid(np.cos(ts), np.sin(ts), pp_bad, sc)
        assert np.isnan(worst[2]) and np.isfinite(np.delete(worst, 2)).all()
        residuals.append(r)
        # an empty axis is no pose, in C and in CasADi's VM (which has no map over none)
        T, l, r, worst = loops.grid(np.cos(ts[:0]), np.sin(ts[:0]), pp, sc)
        assert T.shape == (len(pp), 0, 4) and r.shape == (len(pp), 0) and (worst == 0).all()
    # the vectorised loop's max keeps fmax's rule (a NaN component is skipped) as CasADi's does
    np.testing.assert_allclose(residuals[1], residuals[0], rtol=1e-6, atol=1e-11, equal_nan=True)
    # Per-pose inputs (design's path): the same poses as rows, the radii varying per pose.
    TS, TP = np.meshgrid(ts, tp)
    k = np.repeat(np.arange(len(tp)), len(ts))
    a = np.linspace(0.03, 0.08, k.size)
    cols = [np.cos(TS.ravel()), np.sin(TS.ravel()), TP.ravel(), np.cos(TP.ravel()), np.sin(TP.ravel()),
            *sol[k, :5].T, np.full(k.size, mech.t0), np.full(k.size, 0.05), np.zeros(k.size), a,
            np.full(k.size, mech.platform_radius), np.full(k.size, F2)]
    vm = kernels.VMLoops(*kernels.loop_functions(mech.gravity)).poses(cols)
    compiled = kernels.pose_loops(mech).poses(cols)
    np.testing.assert_allclose(vm[0], compiled[0], rtol=1e-13)
    np.testing.assert_allclose(vm[1], compiled[1], rtol=1e-13)
    assert len(np.unique(compiled[1][:, 0])) == k.size          # each pose its own radius


def test_linear_grid_in_one_call__equals_the_in_plane_solve_then_the_grid(mech):
    # kernels.linear_grid runs the in-plane closed form and the vectorised pose loop in one C call:
    # the same numbers as the two calls it replaces, on grids with and without the
    # layout's symmetries, with and without the lengths; and CasADi's VM agrees to rounding.
    from neckopt import statics
    m, h = 0.3, 0.02
    vm = kernels.VMLoops(*kernels.loop_functions(mech.gravity))
    q = np.array([mech.t0, m, h, mech.base_radius, mech.platform_radius, *kernels.spring_values(mech.spring)])
    F2 = float(spring.compression_load(mech.spring, mech.t0))
    for ns, offset in ((36, 0.0), (36, 0.1), (13, 0.0), (4, 0.0)):
        ts = 2 * np.pi * np.arange(ns) / ns + offset
        tp = np.radians(np.linspace(0, 30, 7))
        keys = np.column_stack([tp, np.full(7, mech.t0), np.full(7, m), np.full(7, h)])
        sol2, _ = statics._inplane_keys(mech, "linear", keys)
        two = (sol2, *kernels.grid(mech, ts, tp, sol2, mech.t0, m, h))
        one = kernels.linear_grid(mech, ts, tp, mech.t0, m, h)
        for a, b in zip(one, two):                 # (bit for bit here; gcc may contract differently)
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
        assert one[2] is not None and kernels.linear_grid(mech, ts, tp, mech.t0, m, h, lengths=False)[2] is None
        tpc = np.column_stack([tp, np.cos(tp), np.sin(tp)])
        for a, b in zip(vm.linear_grid(np.cos(ts), np.sin(ts), tpc, q, F2, kernels.grid_symmetry(ts)), one):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_simd_loop__translates_casadis_operations_and_refuses_others():
    import casadi as ca
    from neckopt.cache import CompileError
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [ca.fmax(ca.sqrt(x * x + y) / 2 - y, -x) + 2 * y + ca.fabs(x)])
    ops = {f.instruction_id(k) for k in range(f.n_instructions())}
    assert {ca.OP_SQ, ca.OP_SQRT, ca.OP_DIV, ca.OP_FMAX, ca.OP_FABS, ca.OP_NEG, ca.OP_TWICE} <= ops
    src = kernels.simd_loop(f, "f_row", (0,), {0: "out0[k] = $;"})
    assert "#pragma omp simd" in src and "in0[k]" in src and "x1 = in1[0]" in src
    assert "(2.*w" in src and "(-w" in src and "NECKOPT_FMAX(w" in src and "sqrt(w" in src
    with pytest.raises(CompileError, match="not translated"):
        kernels.simd_loop(ca.Function("g", [x], [ca.sin(x)]), "g_row", (0,), {0: "out0[k] = $;"})


def test_pose_loops__kernel_simd_loop_cannot_translate__compiled_pose_by_pose__same_numbers(mech, tmp_path,
                                                                                           monkeypatch):
    # A kernel simd_loop refuses (a future CasADi's operation) still runs compiled: CasADi's own C
    # pose by pose, with a warning, and the same numbers.
    from neckopt.cache import CompileError

    def refuse(f, *args):
        raise CompileError(f"simd_loop({f.name()}): operation 99 not translated")
    monkeypatch.setenv("NECKOPT_CACHE", str(tmp_path))
    monkeypatch.setattr(kernels, "simd_loop", refuse)
    with pytest.warns(RuntimeWarning, match="pose by pose"):
        loops = kernels.PoseLoops(*kernels.loop_functions(mech.gravity))
    ts, tp = grid_angles(36, 5, mech.theta_p_max)
    tpc = np.column_stack([tp, np.cos(tp), np.sin(tp)])
    q = np.array([mech.t0, 0.3, 0.02, mech.base_radius, mech.platform_radius, *kernels.spring_values(mech.spring)])
    F2 = float(spring.compression_load(mech.spring, mech.t0))
    for symmetry in (0, 2):
        got = loops.linear_grid(np.cos(ts), np.sin(ts), tpc, q, F2, symmetry)
        want = kernels.pose_loops(mech).linear_grid(np.cos(ts), np.sin(ts), tpc, q, F2, symmetry)
        for a, b in zip(got, want):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12)


def test_bench_quick__json_contract(tmp_path, capsys):
    out = tmp_path / "bench.md"
    code = main(["bench", "--quick", "--json", "--out", str(out)])
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"machine", "workloads"}
    names = [w["name"] for w in d["workloads"]]
    assert names == ["linear_grid", "elastica_grid", "design_average_sum", "design_minmax_max", "design_elastica",
                     "tri_grid", "hex_minnorm_grid", "forward_trajectory", "sweep_100"]
    for w in d["workloads"]:
        assert {"name", "neckopt_s", "baseline_s", "ratio", "lean_baseline_s", "lean_ratio", "agree"} <= set(w)
        assert w["neckopt_s"] > 0 and w["baseline_s"] > 0
        assert w["ratio"] == pytest.approx(w["baseline_s"] / w["neckopt_s"])
        assert w["agree"], w["detail"]
    lean = [w for w in d["workloads"] if w["lean_baseline_s"] is not None]
    assert [w["name"] for w in lean] == ["linear_grid"]
    assert lean[0]["lean_ratio"] == pytest.approx(lean[0]["lean_baseline_s"] / lean[0]["neckopt_s"])
    assert "lean baseline" in lean[0]["detail"]
    # --quick sweeps 2 springs; the overhead is measured on a warm cache: no compiler runs. It is
    # a difference of two timings (a first run less the median of three repeats): with one case
    # its sign is the solve's noise, so only its bookkeeping is checked here.
    sw = d["workloads"][-1]
    assert sw["extra"]["cases"] == 2 and sw["extra"]["overhead_compiles"] == 0
    assert sw["extra"]["overhead_cases"] == 1 and 0 < sw["extra"]["solve_s"]
    assert math.isfinite(sw["extra"]["overhead_s"]) and sw["extra"]["overhead_s"] <= sw["extra"]["overhead_max_s"]
    assert math.isfinite(sw["extra"]["worker_first_s"])
    assert (sw["extra"]["dask_s"] is None) == (importlib.util.find_spec("distributed") is None)
    assert code == 0
    text = out.read_text()
    assert "| linear_grid" in text and "| tri_grid" in text and "| hex_minnorm_grid" in text



def test_sweep_cases__springs_vary__serial_sweep_equals_direct_design(mech):
    # Rates 3000 and 6000 N/m, as --quick's two cases: one compile of each spring per test session.
    cases = bench.sweep_cases(mech, 3)
    assert [c.mechanism.spring.rate for c in cases] == [3000.0, 4500.0, 6000.0]
    assert [c.values for c in cases] == [(("spring.rate", k),) for k in (3000.0, 4500.0, 6000.0)]
    assert all(dataclasses.replace(c.mechanism, spring=mech.spring) == mech for c in cases)   # only the rate varies
    serial = bench._sweep("serial", cases[::2], 1)
    direct = design.design(cases[2].mechanism, "minmax", "max")
    out = dict(serial[1].outputs)
    assert (out["design_a"], out["design_b"], out["design_value"]) == (direct.a, direct.b, direct.value)
    assert dict(serial[0].outputs)["design_value"] < out["design_value"]   # a softer spring: less tension
    ok, detail = bench._sweep_agree(serial, serial)
    assert ok and "2 of 2" in detail
    nudged = tuple((k, np.nextafter(v, np.inf) if k == "design_value" else v) for k, v in serial[1].outputs)
    assert not bench._sweep_agree([serial[0], dataclasses.replace(serial[1], outputs=nudged)], serial)[0]


def test_bench__exits_2_before_computing__on_a_layout_that_is_not_the_paper_s(tmp_path, capsys):
    out = tmp_path / "bench.md"
    code = main(["bench", str(ROOT / "configs" / "tri120.yaml"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "tri120.yaml" in err and "four-cable layout" in err
    assert not out.exists()
