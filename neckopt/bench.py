"""`neckopt bench`: neckopt against plain numpy/scipy baselines (baselines.py), same process.

Each workload runs once untimed on both sides (neckopt builds and compiles its Functions then;
that one-time cost is reported apart), then `reps` times interleaved, neckopt then baseline.
The medians, their ratio baseline/neckopt and whether both gave the same answer (to the stated
tolerance) are reported. A cProfile of one neckopt run per workload names what dominates it.
"""
from __future__ import annotations

import cProfile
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

from . import baselines, design, kernels
from .config import Mechanism
from .statics import solve_grid
from .workspace import grid_angles

PAPER_START = (0.05, 0.06)


@dataclass
class Workload:
    name: str
    what: str
    neckopt: Callable[[], object]
    baseline: Callable[[], object]
    agree: Callable[[object, object], tuple[bool, str]]
    reps: int = 5
    target: str = ""


@dataclass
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

    @property
    def ratio(self) -> float:
        return self.baseline_s / self.neckopt_s

    def to_dict(self) -> dict:
        return {"name": self.name, "neckopt_s": self.neckopt_s, "baseline_s": self.baseline_s,
                "ratio": self.ratio, "agree": self.agree, "detail": self.detail,
                "neckopt_build_s": self.build_s, "reps": self.reps, "target": self.target,
                "profile": self.profile}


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


def _design_agree(value_rtol, ab_tol):
    def agree(ours, theirs):
        (a, b), value = theirs[0], theirs[1]
        dv = abs(ours.value - value) / abs(value)
        dab = max(abs(ours.a - a), abs(ours.b - b))
        ok = bool(ours.status in ("solved", "acceptable") and dv <= value_rtol and dab <= ab_tol)
        return ok, (f"neckopt ({ours.a:.5f}, {ours.b:.5f}) {ours.value:.6f} N vs baseline ({a:.5f}, {b:.5f}) "
                    f"{value:.6f} N: value rel diff {dv:.1e} (tol {value_rtol:g}), (a, b) diff {dab:.1e} m (tol {ab_tol:g})")
    return agree


def workloads(mech: Mechanism, quick: bool = False) -> list[Workload]:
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
    return [
        Workload("linear_grid", f"{ns}x{np_} grid, linear model (SPEC 4 grid, prototype)",
                 lambda: solve_grid(mech, ts, tp, t0),
                 lambda: baselines.linear_grid(mech, ts, tp, t0), _grid_agree(1e-9), reps, ">= 2x"),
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


def run(mech: Mechanism, quick: bool = False, progress=None) -> list[Timing]:
    out = []
    for w in workloads(mech, quick):
        t = time.perf_counter()
        ours = w.neckopt()
        build = time.perf_counter() - t
        theirs = w.baseline()
        ok, detail = w.agree(ours, theirs)
        tn, tb = [], []
        for _ in range(w.reps):
            t = time.perf_counter()
            w.neckopt()
            tn.append(time.perf_counter() - t)
            t = time.perf_counter()
            w.baseline()
            tb.append(time.perf_counter() - t)
        timing = Timing(w.name, statistics.median(tn), statistics.median(tb), ok, detail, build, w.reps, w.target,
                        _profile(w.neckopt))
        out.append(timing)
        if progress is not None:
            progress(timing)
    return out


def table(timings: list[Timing]) -> str:
    from .report import markdown_table
    rows = [[t.name, f"{t.neckopt_s * 1e3:.2f}", f"{t.baseline_s * 1e3:.1f}", f"{t.ratio:.1f}x", t.target,
             "yes" if t.agree else "NO", f"{t.build_s:.1f}"] for t in timings]
    return markdown_table(["workload", "neckopt [ms]", "baseline [ms]", "ratio", "target", "agree",
                           "first run [s]"], rows)


def markdown(timings: list[Timing], info: dict, quick: bool) -> str:
    lines = ["# Benchmarks: neckopt against plain numpy/scipy", "",
             f"`neckopt bench{' --quick' if quick else ''}` on {info['processor']}, {info['cpus']} cores, "
             f"{info['platform']}; Python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, "
             f"CasADi {info['casadi']}, jit {'on' if info['jit'] else 'off'}.", "",
             "Medians of interleaved repetitions in one process; ratio = baseline / neckopt. `first run` is "
             "neckopt's first, untimed call, which builds and compiles its Functions (once per process).", "",
             table(timings), "", "## What each workload is and how the answers compare", ""]
    for t in timings:
        lines += [f"* **{t.name}** ({t.reps} reps): {t.detail}."]
    lines += ["", "## Where neckopt's time goes", "",
              "cProfile of one neckopt run per workload, share of the run's self time (compiled code counts "
              "where Python calls it). `kernels.py:grid` is the compiled pose loop (tensions, lengths, "
              "six-component residual of every pose); `kernels.py:__call__` the compiled in-plane solves "
              "(closed form or the elastica's Newton, once per distinct bend); `Function_call` a CasADi "
              "NLP solver (IPOPT or the SQP with its compiled derivatives); `_finish` and `solve_grid` the "
              "numpy bookkeeping of statuses and NaN masks for every pose.", ""]
    for t in timings:
        lines += [f"* **{t.name}**: " + "; ".join(f"`{p['function']}` {100 * p['share']:.0f} %" for p in t.profile)]
    return "\n".join(lines) + "\n"
