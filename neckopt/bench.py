"""`neckopt bench`: neckopt against plain numpy/scipy baselines (baselines.py), same process.

Each workload runs neckopt once untimed (it builds and compiles its Functions then; that one-time
cost is reported apart), then `reps` times interleaved: the baseline, neckopt and, where there is
one, a second, leaner baseline after the baseline once more (untimed), so that neckopt and the lean
baseline each follow the same numpy workload: a run's time depends on the caches and on whether
its fresh memory is already mapped, which the call before it leaves. The medians, their ratios
baseline/neckopt and whether both gave the same answer (to the stated tolerance; the baselines'
answers are those of their first timed run) are reported. A cProfile of one neckopt run per
workload names what dominates it.
"""
from __future__ import annotations

import cProfile
import dataclasses
import io
import math
import os
import platform
import pstats
import statistics
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
import scipy

from . import baselines, baselines_forward, cache, design, forward, kernels, sweep
from .config import InputError, Mechanism, SweepSpec
from .statics import solve_grid, solve_poses
from .workspace import grid_angles

PAPER_START = (0.05, 0.06)

#: The layouts of the general workloads (configs/tri120.yaml, configs/hex60.yaml), put on the
#: benchmarked config's spring, radii, payload and limits.
LAYOUTS_DEG = {"tri120": (90, 210, 330), "hex60": (90, 150, 210, 270, 330, 30)}

#: sweep_100: the range of its springs' rates (N/m), its designs (100; --quick: 2), the workers of
#: its parallel runs and how many of its cases measure the per-case overhead.
SWEEP_RATES = (3000.0, 6000.0)
SWEEP_CASES = 100
SWEEP_WORKERS = 2
SWEEP_SAMPLE = 8


@dataclass
class Workload:
    name: str
    what: str
    neckopt: Callable[[], object]
    baseline: Callable[[], object]
    agree: Callable[[object, object], tuple[bool, str]]
    reps: int = 5
    target: str = ""
    lean: Callable[[], object] | None = None                        # a second, leaner baseline
    lean_agree: Callable[[object, object], tuple[bool, str]] | None = None
    lean_target: str = ""
    profile: bool = True            # False where neckopt's time is spent in other processes
    #: (neckopt's answer, the baseline's) -> (extra numbers, their description, whether they agree)
    extra: Callable[[object, object], tuple[dict, str, bool]] | None = None


@dataclass(frozen=True)
class Timing:
    name: str
    neckopt_s: float
    baseline_s: float
    agree: bool
    detail: str
    build_s: float
    reps: int
    target: str
    profile: list = field(default_factory=list)
    lean_baseline_s: float | None = None
    lean_target: str = ""
    what: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ratio(self) -> float:
        return self.baseline_s / self.neckopt_s

    @property
    def lean_ratio(self) -> float | None:
        return None if self.lean_baseline_s is None else self.lean_baseline_s / self.neckopt_s

    def to_dict(self) -> dict:
        return {"name": self.name, "neckopt_s": self.neckopt_s, "baseline_s": self.baseline_s,
                "ratio": self.ratio, "lean_baseline_s": self.lean_baseline_s, "lean_ratio": self.lean_ratio,
                "agree": self.agree, "detail": self.detail, "neckopt_build_s": self.build_s, "reps": self.reps,
                "target": self.target, "lean_target": self.lean_target or None, "what": self.what,
                "profile": self.profile, "extra": self.extra}


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "casadi": ca.__version__, "jit": kernels.jit_enabled()}


def _rel(x, y) -> float:
    return float(np.nanmax(np.abs(np.asarray(x) - np.asarray(y))) / np.nanmax(np.abs(np.asarray(y))))


def _grid_agree(tol):
    def agree(ours, theirs):
        T = ours.tensions.reshape(-1, 4)
        d_T = _rel(T, theirs[3].reshape(-1, 4))
        d_s0 = _rel(ours.s0, np.repeat(theirs[0], len(ours.s0) // len(theirs[0])))
        ok = bool(ours.success.all() and d_T <= tol and d_s0 <= tol and np.nanmax(ours.residual) <= 1e-9)
        return ok, f"max rel diff: tensions {d_T:.1e}, s0 {d_s0:.1e} (tol {tol:g}); max residual {np.nanmax(ours.residual):.1e} N"
    return agree


def _lean_agree(tol):
    def agree(ours, T):
        d_T = _rel(ours.tensions, T.reshape(ours.tensions.shape))
        return bool(d_T <= tol), f"lean baseline: max rel diff of the tensions {d_T:.1e} (tol {tol:g})"
    return agree


def _every_field_extra(mech, ts, tp, t0, reps):
    """linear_grid's time with every per-pose field read (statics' grid lays theta_s, theta_p, s0,
    F1, M, the spine residual and the lengths out on first use), in the same interleaved protocol,
    against the lean baseline: what a caller who reads them all waits for."""
    def read_all():
        sols = solve_grid(mech, ts, tp, t0)
        return [getattr(sols, name) for name in ("theta_s", "theta_p", "s0", "F1", "M", "spine_residual", "lengths")]

    def extra(ours, theirs):
        full, lean = [], []
        for _ in range(reps):
            for timed, run in ((full, read_all), (lean, lambda: baselines.linear_tensions(mech, ts, tp, t0))):
                baselines.linear_grid(mech, ts, tp, t0)          # each after the same numpy run (see run)
                timed.append(_timed(run)[0])
        f, le = statistics.median(full), statistics.median(lean)
        return ({"every_field_s": f, "every_field_lean_ratio": le / f},
                f"with every per-pose field read as well (lengths, theta_s, theta_p, s0, F1, M, spine residual) "
                f"{f * 1e3:.2f} ms, lean ratio {le / f:.2f}x", True)
    return extra


def _poses_agree(tol):
    """General workloads: every pose solved, balanced to 1e-9 N, tensions as the baseline's (NaN
    where its solver failed, which fails the check)."""
    def agree(ours, T):
        failed = int(np.isnan(T).any(axis=1).sum())
        d_T = _rel(ours.tensions, T)
        ok = bool(ours.success.all() and failed == 0 and d_T <= tol and np.nanmax(ours.residual) <= 1e-9)
        return ok, (f"max rel diff: tensions {d_T:.1e} (tol {tol:g}); max residual {np.nanmax(ours.residual):.1e} N; "
                    f"poses unsolved: neckopt {int((~ours.success).sum())}, baseline {failed}")
    return agree


def layout_variant(mech: Mechanism, layout: str) -> Mechanism:
    """mech with the cables of LAYOUTS_DEG[layout] (one radius each, platform angles = base angles)."""
    return mech.replace(name=f"{mech.name} ({layout})", cable_angles=tuple(map(math.radians, LAYOUTS_DEG[layout])),
                        platform_angles=None, base_radii=None, platform_radii=None)


def _poses(mech: Mechanism, ts, tp, distribution=None):
    TS, TP = np.meshgrid(ts, tp)
    return solve_poses(mech, TS.ravel(), TP.ravel(), distribution=distribution)


def _design_agree(value_rtol, ab_tol):
    def agree(ours, theirs):
        (a, b), value = theirs[0], theirs[1]
        dv = abs(ours.value - value) / abs(value)
        dab = max(abs(ours.a - a), abs(ours.b - b))
        ok = bool(ours.status in ("solved", "acceptable") and dv <= value_rtol and dab <= ab_tol)
        return ok, (f"neckopt ({ours.a:.5f}, {ours.b:.5f}) {ours.value:.6f} N vs baseline ({a:.5f}, {b:.5f}) "
                    f"{value:.6f} N: value rel diff {dv:.1e} (tol {value_rtol:g}), (a, b) diff {dab:.1e} m (tol {ab_tol:g})")
    return agree


#: sweep_100's cases compute what `neckopt sweep` computes for `design: {objective: minmax,
#: measure: max}` (api.design: the scan, the exchange from three starts, the certificate).
SWEEP_SPEC = SweepSpec(solve=None, solve_at="config", workspace=None, workspace_at="config",
                       design=("minmax", "max"), vary="cases")


def sweep_cases(mech: Mechanism, n: int) -> list[sweep.Case]:
    """sweep_100's cases: mech with n spring rates evenly spaced over SWEEP_RATES (N/m)."""
    rates = [float(k) for k in np.linspace(*SWEEP_RATES, n)]
    return [sweep.Case(i, (("spring.rate", k),), (), mech.replace(spring=dataclasses.replace(mech.spring, rate=k)))
            for i, k in enumerate(rates, 1)]


def _sweep(executor: str, cases: list, workers: int) -> list:
    """The sweep's CaseResults of `cases` on one of its executors, in case order."""
    out = {}
    runner = sweep.CaseRunner(SWEEP_SPEC, "linear")
    for case, result, err in sweep.EXECUTORS[executor](runner, cases, workers, None):
        if err is not None:
            raise RuntimeError(f"sweep_100: case {case.id} lost on {executor}: {type(err).__name__}: {err}")
        out[case.id] = result
    return [out[c.id] for c in cases]


def _sweep_agree(ours, theirs):
    """Processes (ours) and serial (theirs): the same outputs to the bit, every case ok."""
    same = sum(o.outputs == t.outputs and o.status == t.status for o, t in zip(ours, theirs))
    ok = sum(o.status == "ok" for o in ours)
    values = [dict(o.outputs).get("design_value", math.nan) for o in ours]
    return bool(same == len(ours) == len(theirs) and ok == len(ours)), (
        f"processes and serial give the same outputs in {same} of {len(ours)} cases; {ok} ok; "
        f"T_max* {min(values):.4f}-{max(values):.4f} N")


def _sweep_extra(cases: list, workers: int):
    """Per-case overhead with a warm cache and Dask beside the processes (see `workloads`)."""
    def extra(ours, theirs):
        runner = sweep.CaseRunner(SWEEP_SPEC, "linear")
        sample = cases[::max(1, len(cases) // SWEEP_SAMPLE)][:SWEEP_SAMPLE + 1]
        before, over, solve = cache.compiles(), [], []

        def solve_only(case):          # the median of three repeats: the solve itself (the faster
            return statistics.median(runner(case).seconds for _ in range(3))   # one would bias it)
        # A worker's first case: nothing of neckopt in memory (its libraries loaded from the disk
        # cache, which the sweep filled). The later cases' springs are then new to the process.
        cache.clear_caches()
        worker_first = runner(sample[0]).seconds - solve_only(sample[0])
        for case in sample[1:]:
            # Each later case in the same worker: its spring is new physics (its model built, its
            # spring's NLPs loaded from the disk cache) minus the same case again.
            first = runner(case).seconds
            solve.append(solve_only(case))
            over.append(first - solve[-1])
        compiled = cache.compiles() - before
        fields = {"cases": len(cases), "workers": workers, "overhead_s": statistics.median(over),
                  "overhead_max_s": max(over), "overhead_cases": len(over), "overhead_compiles": compiled,
                  "worker_first_s": worker_first, "solve_s": statistics.median(solve)}
        text = (f"per-case overhead with a warm cache (a new spring's first run in a worker that ran another "
                f"case, minus its solve, {len(over)} cases): median {1e3 * fields['overhead_s']:.0f} ms, max "
                f"{1e3 * max(over):.0f} ms (target < 50 ms); a worker's first case "
                f"{1e3 * worker_first:.0f} ms more (once per process); {compiled} compiler runs; the solve "
                f"itself {1e3 * fields['solve_s']:.0f} ms")
        ok = compiled == 0
        try:
            import distributed  # noqa: F401
        except ImportError:
            return {**fields, "dask_s": None}, text + "; Dask: not measured ('distributed' is not installed)", ok
        t = time.perf_counter()
        on_dask = _sweep("dask", cases, workers)
        fields["dask_s"] = time.perf_counter() - t
        same = sum(d.outputs == o.outputs for d, o in zip(on_dask, ours))
        return fields, text + (f"; Dask (a LocalCluster of {workers} single-thread workers, its start included) "
                               f"{fields['dask_s']:.2f} s, the same outputs in {same} of {len(ours)} cases"), \
            ok and same == len(ours)
    return extra


def workloads(mech: Mechanism, quick: bool = False, n_cases: int | None = None) -> list[Workload]:
    """The workloads on mech, which must have the paper's layout (InputError otherwise).

    sweep_100 runs `n_cases` min-max designs (default SWEEP_CASES, --quick 2), each with its
    own spring rate over SWEEP_RATES, through the sweep's executors: processes on SWEEP_WORKERS
    workers (neckopt) against serial (the baseline). Its first run fills the disk cache.
    """
    if not mech.is_paper_layout:
        raise InputError(f"{mech.source}: geometry: the benchmark needs the paper's four-cable layout "
                         f"(cable_angles_deg [90, 180, 270, 0], one radius each; got {mech.n_cables} cables); "
                         "it puts the tri120 and hex60 layouts on that config itself")
    ns, np_ = (36, 10) if quick else (360, 100)
    ts, tp = grid_angles(ns, np_, mech.theta_p_max)
    t0 = mech.t0
    nodes = (4, 4) if quick else (16, 16)
    qts, qtp, qw = design.quadrature(mech, *nodes)
    s1, p1 = qts[:nodes[0]], qtp[::nodes[0]]
    W = qw.reshape(nodes[1], nodes[0])
    mm_ts = np.radians(np.arange(361) if not quick else np.arange(0, 361, 5))
    mm_tp = np.radians(np.linspace(0, math.degrees(mech.theta_p_max), 41 if not quick else 11))
    reps = 3 if quick else 5
    tri, hexa = layout_variant(mech, "tri120"), layout_variant(mech, "hex60")
    ts3, tp3 = grid_angles(*((24, 5) if quick else (ns, np_)), tri.theta_p_max)
    hs, hp = (12, 3) if quick else (72, 30)
    hts, htp = grid_angles(hs, hp, hexa.theta_p_max)
    fw_n = 100 if quick else 1000
    _, fw_lengths = forward.trajectory_commands(mech, fw_n)
    n_sweep = (2 if quick else SWEEP_CASES) if n_cases is None else n_cases
    cases = sweep_cases(mech, n_sweep)
    return [
        Workload("linear_grid", f"{ns}x{np_} grid, linear model (SPEC 4 grid, prototype: tensions, residual and "
                 "verdict of every pose, the per-pose lengths and row numbers laid out on first use; lean "
                 "baseline: the tensions only, closed form, no residual)",
                 lambda: solve_grid(mech, ts, tp, t0),
                 lambda: baselines.linear_grid(mech, ts, tp, t0), _grid_agree(1e-9), reps, ">= 2x",
                 lambda: baselines.linear_tensions(mech, ts, tp, t0), _lean_agree(1e-9), ">= 2x",
                 extra=_every_field_extra(mech, ts, tp, t0, reps)),
        Workload("elastica_grid", f"{ns}x{np_} grid, elastica (baseline: solve_ivp shooting + fsolve per theta_p)",
                 lambda: solve_grid(mech, ts, tp, t0, model="elastica"),
                 lambda: baselines.elastica_grid(mech, ts, tp, t0), _grid_agree(1e-6), reps, ">= 200x"),
        Workload("design_average_sum", f"min-average T_sum, linear, from {PAPER_START}, {nodes[0]}x{nodes[1]} nodes "
                 "(baseline: L-BFGS-B, finite differences)",
                 lambda: design.design_average(mech, "sum", starts=(PAPER_START,), nodes=nodes),
                 lambda: baselines.design_average(mech, "sum", s1, p1, W, PAPER_START),
                 _design_agree(1e-6, 1e-3), reps, ">= 5x"),
        Workload("design_minmax_max", f"min-max T_max, linear, from {PAPER_START} (baseline: Nelder-Mead on the "
                 f"{len(mm_ts)}x{len(mm_tp)} grid maximum)",
                 lambda: design.design_minmax(mech, "max", starts=(PAPER_START,)),
                 lambda: baselines.design_minmax(mech, "max", mm_ts, mm_tp, PAPER_START),
                 _design_agree(1e-4, 1e-3), reps, ">= 20x and < 0.3 s"),
        Workload("design_elastica", f"min-average T_max, elastica, from {PAPER_START}, {nodes[0]}x{nodes[1]} nodes "
                 "(baseline: shooting objective in L-BFGS-B)",
                 lambda: design.design_average(mech, "max", "elastica", starts=(PAPER_START,), nodes=nodes),
                 lambda: baselines.design_average(mech, "max", s1, p1, W, PAPER_START, baselines.elastica_inplane),
                 _design_agree(1e-6, 1e-3), 1 if quick else 3, "< 5 s and >= 20x"),
        Workload("tri_grid", f"{len(ts3)}x{len(tp3)} grid, three cables (tri120 layout), linear spine, SPEC 5 "
                 "(baseline: scipy.optimize.root per pose, warm-started)",
                 lambda: _poses(tri, ts3, tp3),
                 lambda: baselines.general_root_grid(tri, ts3, tp3, t0), _poses_agree(1e-6), 3, ">= 100x"),
        Workload("hex_minnorm_grid", f"{hs}x{hp} grid, six cables (hex60 layout), linear spine, min-norm "
                 "(baseline: SLSQP per pose, ftol 1e-12)",
                 lambda: _poses(hexa, hts, htp, "min-norm"),
                 lambda: baselines.general_minnorm_grid(hexa, hts, htp, t0), _poses_agree(1e-6), 3, ">= 50x"),
        Workload("forward_trajectory", f"{fw_n} commands along a smooth path, forward statics, linear spine, "
                 "warm-started (baseline: scipy root (hybrd) per command on numpy equations)",
                 lambda: forward.solve_trajectory(mech, fw_lengths),
                 lambda: baselines_forward.forward_trajectory(mech, fw_lengths), forward.trajectory_agree(1e-9),
                 reps, ">= 20x and >= 1000 commands/s"),
        Workload("sweep_100", f"{n_sweep} min-max T_max designs (a sweep's `design: minmax/max` case, linear), "
                 f"spring rate {SWEEP_RATES[0]:g}-{SWEEP_RATES[1]:g} N/m, through the sweep's executors: "
                 f"processes on {SWEEP_WORKERS} workers (baseline: serial)",
                 lambda: _sweep("processes", cases, SWEEP_WORKERS), lambda: _sweep("serial", cases, 1),
                 _sweep_agree, 1, ">= 1.7x; overhead < 50 ms/case", profile=False,
                 extra=_sweep_extra(cases, SWEEP_WORKERS)),
    ]


def _profile(fn, top=4) -> list:
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    total = sum(v[2] for v in stats.stats.values())
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    return [{"function": f"{os.path.basename(k[0])}:{k[1]}({k[2]})", "share": round(v[2] / total, 3)}
            for k, v in rows]


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def run(mech: Mechanism, quick: bool = False, progress=None, only: tuple[str, ...] | None = None,
        n_cases: int | None = None) -> list[Timing]:
    """Time the workloads (`only` those named; sweep_100 with `n_cases`), see `workloads`."""
    out = []
    for w in workloads(mech, quick, n_cases):
        if only is not None and w.name not in only:
            continue
        build, ours = _timed(w.neckopt)
        tn, tb, tl = [], [], []
        theirs = lean = None
        for _ in range(w.reps):
            # neckopt and the lean baseline each run right after the baseline, so both find the
            # caches and the memory allocator in the state one numpy workload leaves them
            dt, answer = _timed(w.baseline)
            tb.append(dt)
            theirs = answer if theirs is None else theirs
            tn.append(_timed(w.neckopt)[0])
            if w.lean is not None:
                w.baseline()
                dt, answer = _timed(w.lean)
                tl.append(dt)
                lean = answer if lean is None else lean
        ok, detail = w.agree(ours, theirs)
        if w.lean is not None:
            lean_ok, lean_detail = w.lean_agree(ours, lean)
            ok, detail = ok and lean_ok, f"{detail}; {lean_detail}"
        extra = {}
        if w.extra is not None:
            extra, extra_detail, extra_ok = w.extra(ours, theirs)
            ok, detail = ok and extra_ok, f"{detail}; {extra_detail}"
        timing = Timing(w.name, statistics.median(tn), statistics.median(tb), ok, detail, build, w.reps, w.target,
                        _profile(w.neckopt) if w.profile else [], statistics.median(tl) if tl else None,
                        w.lean_target, w.what, extra)
        out.append(timing)
        if progress is not None:
            progress(timing)
    return out


def table(timings: list[Timing]) -> str:
    from .report import markdown_table
    rows = [[t.name, f"{t.neckopt_s * 1e3:.2f}", f"{t.baseline_s * 1e3:.1f}", f"{t.ratio:.1f}x",
             "" if t.lean_ratio is None else f"{t.lean_baseline_s * 1e3:.2f}",
             "" if t.lean_ratio is None else f"{t.lean_ratio:.2f}x",
             t.target + (f"; lean {t.lean_target}" if t.lean_target else ""),
             "yes" if t.agree else "NO", f"{t.build_s:.1f}"] for t in timings]
    return markdown_table(["workload", "neckopt [ms]", "baseline [ms]", "ratio", "lean baseline [ms]", "lean ratio",
                           "target", "agree", "first run [s]"], rows)


def markdown(timings: list[Timing], info: dict, quick: bool) -> str:
    lines = ["# Benchmarks: neckopt against plain numpy/scipy", "",
             f"`neckopt bench{' --quick' if quick else ''}` on {info['processor']}, {info['cpus']} cores, "
             f"{info['platform']}; Python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, "
             f"CasADi {info['casadi']}, jit {'on' if info['jit'] else 'off'}.", "",
             "Medians of interleaved repetitions in one process (baseline, neckopt; where there is a lean "
             "baseline, the baseline again untimed and the lean one: both follow the same numpy run); "
             "ratio = baseline / neckopt, lean ratio = "
             "lean baseline / neckopt (linear_grid: a numpy closed form that returns the tensions alone, "
             "no lengths, statuses or residual). `first run` is neckopt's first, untimed call, which builds "
             "and compiles its Functions (once per process). The machine may be shared: ratios vary between "
             "runs.", "",
             table(timings), "", "## What each workload is and how the answers compare", ""]
    for t in timings:
        lines += [f"* **{t.name}** ({t.what}; {t.reps} reps): {t.detail}."]
    lines += ["", "## Where neckopt's time goes", "",
              "cProfile of one neckopt run per workload, share of the run's self time (compiled code counts "
              "where Python calls it). `kernels.py:grid` is the compiled pose loop (tensions and "
              "six-component residual of every pose; the lengths where they are asked for), and "
              "`kernels.py:linear_grid` the linear spine's in-plane solve and pose loop in one call; "
              "`kernels.py:__call__` the compiled in-plane solves "
              "(closed form or the elastica's Newton, once per distinct bend) or, in tri_grid and hex_minnorm_grid, "
              "the compiled Newton of the general model over every pose (distribution.py); `Function_call` a CasADi "
              "NLP solver (IPOPT or the SQP with its compiled derivatives); `_finish` and `solve_grid` the "
              "numpy bookkeeping of statuses and NaN masks for every pose.", ""]
    for t in timings:
        lines += [f"* **{t.name}**: " + ("; ".join(f"`{p['function']}` {100 * p['share']:.0f} %" for p in t.profile)
                                         or "not profiled (its time is spent in worker processes)")]
    return "\n".join(lines) + "\n"
