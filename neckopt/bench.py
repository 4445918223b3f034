"""`neckopt bench`: neckopt against plain numpy/scipy baselines (baselines.py), same process.

Each workload runs neckopt once untimed (it builds and compiles its Functions then; that one-time
cost is reported apart), then `reps` times interleaved: neckopt, the baseline and, where there is
one, a second, leaner baseline. The medians, their ratios baseline/neckopt and whether both gave
the same answer (to the stated tolerance; the baselines' answers are those of their first timed
run) are reported. A cProfile of one neckopt run per workload names what dominates it.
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

from . import baselines, baselines_forward, design, forward, kernels
from .config import InputError, Mechanism
from .statics import solve_grid, solve_poses
from .workspace import grid_angles

PAPER_START = (0.05, 0.06)

#: The layouts of the general workloads (configs/tri120.yaml, configs/hex60.yaml), put on the
#: benchmarked config's spring, radii, payload and limits.
LAYOUTS_DEG = {"tri120": (90, 210, 330), "hex60": (90, 150, 210, 270, 330, 30)}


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


def _lean_agree(tol):
    def agree(ours, T):
        d_T = _rel(ours.tensions, T.reshape(ours.tensions.shape))
        return bool(d_T <= tol), f"lean baseline: max rel diff of the tensions {d_T:.1e} (tol {tol:g})"
    return agree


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


def workloads(mech: Mechanism, quick: bool = False) -> list[Workload]:
    """The workloads on mech, which must have the paper's layout (InputError otherwise)."""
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
    return [
        Workload("linear_grid", f"{ns}x{np_} grid, linear model (SPEC 4 grid, prototype; lean baseline: "
                 "the tensions only, closed form, no residual)",
                 lambda: solve_grid(mech, ts, tp, t0),
                 lambda: baselines.linear_grid(mech, ts, tp, t0), _grid_agree(1e-9), reps, ">= 2x",
                 lambda: baselines.linear_tensions(mech, ts, tp, t0), _lean_agree(1e-9), ">= 2x"),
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


def run(mech: Mechanism, quick: bool = False, progress=None) -> list[Timing]:
    out = []
    for w in workloads(mech, quick):
        build, ours = _timed(w.neckopt)
        tn, tb, tl = [], [], []
        theirs = lean = None
        for _ in range(w.reps):
            tn.append(_timed(w.neckopt)[0])
            dt, answer = _timed(w.baseline)
            tb.append(dt)
            theirs = answer if theirs is None else theirs
            if w.lean is not None:
                dt, answer = _timed(w.lean)
                tl.append(dt)
                lean = answer if lean is None else lean
        ok, detail = w.agree(ours, theirs)
        if w.lean is not None:
            lean_ok, lean_detail = w.lean_agree(ours, lean)
            ok, detail = ok and lean_ok, f"{detail}; {lean_detail}"
        timing = Timing(w.name, statistics.median(tn), statistics.median(tb), ok, detail, build, w.reps, w.target,
                        _profile(w.neckopt), statistics.median(tl) if tl else None, w.lean_target, w.what)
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
             "Medians of interleaved repetitions in one process; ratio = baseline / neckopt, lean ratio = "
             "lean baseline / neckopt (linear_grid: a numpy closed form that returns the tensions alone, "
             "no lengths, statuses or residual). `first run` is neckopt's first, untimed call, which builds "
             "and compiles its Functions (once per process). The machine may be shared: ratios vary between "
             "runs.", "",
             table(timings), "", "## What each workload is and how the answers compare", ""]
    for t in timings:
        lines += [f"* **{t.name}** ({t.what}; {t.reps} reps): {t.detail}."]
    lines += ["", "## Where neckopt's time goes", "",
              "cProfile of one neckopt run per workload, share of the run's self time (compiled code counts "
              "where Python calls it). `kernels.py:grid` is the compiled pose loop (tensions, lengths, "
              "six-component residual of every pose); `kernels.py:__call__` the compiled in-plane solves "
              "(closed form or the elastica's Newton, once per distinct bend) or, in tri_grid and hex_minnorm_grid, "
              "the compiled Newton of the general model over every pose (distribution.py); `Function_call` a CasADi "
              "NLP solver (IPOPT or the SQP with its compiled derivatives); `_finish` and `solve_grid` the "
              "numpy bookkeeping of statuses and NaN masks for every pose.", ""]
    for t in timings:
        lines += [f"* **{t.name}**: " + "; ".join(f"`{p['function']}` {100 * p['share']:.0f} %" for p in t.profile)]
    return "\n".join(lines) + "\n"
