"""Wrench-feasible workspace (SPEC 4; the analysis the paper's Remark 2 leaves undone).

A pose is wrench-feasible when, for every payload (m, h) in the config's payload box, the
equilibrium exists and every tension lies in [tension_min, tension_max].

Per pose and cable the extremes of T_i over the box come from a 3 x 3 box grid evaluated in batch
and polished by IPOPT (one separable NLP for all poses, built once per run). Beyond the grid,
a local IPOPT search over the continuous (theta_s, theta_p, m, h) domain starts from the grid's
worst poses and reports the true extreme tensions.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .config import Limits, Mechanism, Payload
from . import formulation
from .problem import nlp_solver, solver_iterations, solver_status
from .result import Solutions
from .statics import BATCH_METHOD, solve_grid, solve_poses

_QUIET_IPOPT = {"ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 100,
                "ipopt.bound_relax_factor": 0.0}


def parse_grid(text: str) -> tuple[int, int]:
    """'NSxNP' -> (NS, NP); ValueError saying what was expected."""
    try:
        ns, np_ = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError("expected NSxNP, e.g. 72x30") from None
    if ns < 1 or np_ < 1:
        raise ValueError("expected positive counts")
    return ns, np_


def grid_angles(ns: int, np_: int, theta_p_max: float) -> tuple[np.ndarray, np.ndarray]:
    """SPEC 4: theta_s_k = 2 pi k / NS (k < NS), theta_p_j = theta_p_max j / NP (j = 1..NP)."""
    return 2 * np.pi * np.arange(ns) / ns, theta_p_max * np.arange(1, np_ + 1) / np_


@dataclass(frozen=True)
class Extreme:
    """An extreme cable tension and where it occurs."""
    tension: float
    cable: int            # 1..4
    theta_s: float
    theta_p: float
    mass: float
    com_height: float
    source: str           # "grid" or "continuous"

    def to_dict(self) -> dict:
        return {"tension": self.tension, "cable": self.cable, "theta_s": self.theta_s,
                "theta_p": self.theta_p, "theta_s_deg": math.degrees(self.theta_s),
                "theta_p_deg": math.degrees(self.theta_p), "mass": self.mass,
                "com_height": self.com_height, "source": self.source}


@dataclass(frozen=True)
class WorkspaceResult:
    mechanism: Mechanism
    model: str
    theta_s: np.ndarray          # NS
    theta_p: np.ndarray          # NP
    t0: float
    nominal: Solutions           # NS*NP poses, theta_s fastest
    low: np.ndarray              # N x 4: min of T_i over the payload set
    high: np.ndarray             # N x 4: max of T_i over the payload set
    equilibrium: np.ndarray      # N: the equilibrium exists for every payload checked
    grid_min: Extreme
    grid_max: Extreme
    continuous_min: Extreme
    continuous_max: Extreme
    stats: dict = field(default_factory=dict)

    @property
    def feasible(self) -> np.ndarray:
        lim = self.mechanism.limits
        upper = np.inf if lim.tension_max is None else lim.tension_max
        with np.errstate(invalid="ignore"):
            ok = (self.low.min(axis=1) >= lim.tension_min) & (self.high.max(axis=1) <= upper)
        return self.equilibrium & ok

    @property
    def margins(self) -> np.ndarray:
        """N x 4 signed distance of each cable's tension range to the nearer limit, N."""
        lim = self.mechanism.limits
        m = self.low - lim.tension_min
        if lim.tension_max is not None:
            m = np.minimum(m, lim.tension_max - self.high)
        return m

    @property
    def margin(self) -> np.ndarray:
        return np.nanmin(self.margins, axis=1)

    @property
    def limiting_cable(self) -> np.ndarray:
        return np.nanargmin(np.where(np.isnan(self.margins), np.inf, self.margins), axis=1) + 1

    @property
    def certified(self) -> bool:
        """The continuous extremes do not overturn the grid's verdict on the tension limits."""
        lim = self.mechanism.limits
        upper = np.inf if lim.tension_max is None else lim.tension_max
        grid_ok_low = self.grid_min.tension >= lim.tension_min
        grid_ok_high = self.grid_max.tension <= upper
        cont_ok_low = self.continuous_min.tension >= lim.tension_min
        cont_ok_high = self.continuous_max.tension <= upper
        return grid_ok_low == cont_ok_low and grid_ok_high == cont_ok_high

    def summary(self) -> dict:
        feas = self.feasible
        k = int(np.nanargmin(np.where(self.equilibrium, self.margin, -np.inf)))
        worst = {"theta_s": float(self.nominal.theta_s[k]), "theta_p": float(self.nominal.theta_p[k]),
                 "theta_s_deg": math.degrees(self.nominal.theta_s[k]),
                 "theta_p_deg": math.degrees(self.nominal.theta_p[k]),
                 "cable": int(self.limiting_cable[k]), "margin": float(self.margin[k]),
                 "equilibrium": bool(self.equilibrium[k])}
        cables, counts = np.unique(self.limiting_cable[~feas], return_counts=True)
        m = self.mechanism
        return {
            "config": m.name, "config_hash": m.digest, "model": self.model,
            "grid": [len(self.theta_s), len(self.theta_p)],
            "theta_p_max": float(self.theta_p[-1]), "theta_p_max_deg": math.degrees(self.theta_p[-1]),
            "t0": self.t0, "payload": {"mass": list(m.payload.mass), "com_height": list(m.payload.com_height)},
            "limits": {"tension_min": m.limits.tension_min, "tension_max": m.limits.tension_max},
            "poses": int(len(feas)), "feasible": int(feas.sum()), "infeasible": int((~feas).sum()),
            "no_equilibrium": int((~self.equilibrium).sum()),
            "fraction": float(feas.mean()),
            "min_tension": self.grid_min.tension, "max_tension": self.grid_max.tension,
            "min_tension_at": self.grid_min.to_dict(), "max_tension_at": self.grid_max.to_dict(),
            "worst_pose": worst,
            "limiting_cable": int(self.limiting_cable[k]),
            "limiting_cables_of_infeasible": {int(c): int(n) for c, n in zip(cables, counts)},
            "min_margin": float(np.nanmin(self.margin)),
            "continuous": {"min_tension": self.continuous_min.to_dict(),
                           "max_tension": self.continuous_max.to_dict()},
            "continuous_min_tension": self.continuous_min.tension,
            "continuous_max_tension": self.continuous_max.tension,
            "certified": bool(self.certified),
            "verdict": "certified" if self.certified else "grid only",
            "stats": self.stats,
        }


def _box_candidates(mech: Mechanism) -> np.ndarray:
    """Payload points checked in batch: the box's 3 x 3 grid (corners, edge midpoints, centre)."""
    (m0, m1), (h0, h1) = mech.payload.mass, mech.payload.com_height
    ms = np.unique([m0, (m0 + m1) / 2, m1])
    hs = np.unique([h0, (h0 + h1) / 2, h1])
    return np.array([(m, h) for m in ms for h in hs])


def _payload_nlp(mech, spine, ts, tp, t0, sense, start):
    """min (sense=+1) or max (-1) of each T_i over the payload box, every pose at once.

    The objective is separable, so one NLP with 2 variables per (pose, cable) is the same as
    one small NLP each; start[k, i] = (m, h) is the best box-grid point for that pair. With the
    elastica each pair also carries its in-plane block, constrained by the collocated (18).
    """
    n = len(ts)
    K = 4 * n
    solver, blk = _payload_problem(_geometry_only(mech), spine, K, float(t0))
    rep = np.repeat(np.arange(n), 4)
    (m0, m1), (h0, h1) = mech.payload.mass, mech.payload.com_height
    n_extra = blk.variables.numel()
    xy = start.reshape(K, 2)
    zeta0 = np.array(blk.start(formulation.group_inputs(mech, tp[rep], xy[:, 0], xy[:, 1], mech.base_radius,
                                                        mech.platform_radius, t0))).ravel()
    sol = solver(x0=np.concatenate([xy.ravel(), zeta0]), p=np.concatenate([ts[rep], tp[rep], [sense]]),
                 lbx=np.concatenate([np.tile([m0, h0], K), np.full(n_extra, -np.inf)]),
                 ubx=np.concatenate([np.tile([m1, h1], K), np.full(n_extra, np.inf)]), lbg=0, ubg=0)
    xs = np.array(sol["x"]).ravel()[:2 * K].reshape(K, 2)
    return xs.reshape(n, 4, 2), solver_status(solver), solver_iterations(solver)


def _geometry_only(mech: Mechanism) -> Mechanism:
    """The config without what the payload NLP takes at call time (payload box, limits, name)."""
    return mech.replace(name="", source="", limits=Limits(0.0, None), payload=Payload((0.0, 0.0), (0.0, 0.0)))


@functools.lru_cache(maxsize=8)
def _payload_problem(mech: Mechanism, spine: str, K: int, t0: float):
    """The payload-extremes NLP for K (pose, cable) pairs, built and compiled once per size:
    p = (theta_s[K], theta_p[K], sense); pair k optimises cable k mod 4."""
    x = ca.MX.sym("x", 2, K)
    p = ca.MX.sym("p", 2 * K + 1)
    blk = formulation.tensions(mech, spine, p[:K].T, p[K:2 * K].T, x[0, :], x[1, :],
                               mech.base_radius, mech.platform_radius, t0=t0)
    pick = np.zeros((4, K))
    pick[np.arange(K) % 4, np.arange(K)] = 1.0
    obj = p[2 * K] * ca.dot(ca.DM(pick), blk.T)
    # Compiled for the linear spine (fast evaluation of 10^4 pairs); the elastica's Hessian takes
    # longer to compile than to evaluate in the VM for the grids it is used on.
    solver = nlp_solver("payload_extremes", {"x": ca.vertcat(ca.vec(x), blk.variables), "p": p, "f": obj,
                                             "g": blk.equations}, "ipopt", _QUIET_IPOPT, jit=spine == "linear")
    return solver, blk


@functools.lru_cache(maxsize=16)
def _continuous_solver(mech: Mechanism, spine: str, t0: float, sense: float):
    """Local search for an extreme tension over z = (theta_s, theta_p, m, h); p = w picks the cable."""
    z = ca.MX.sym("z", 4)
    w = ca.MX.sym("w", 4)
    blk = formulation.tensions(mech, spine, z[0], z[1], z[2], z[3], mech.base_radius, mech.platform_radius, t0=t0)
    x = ca.vertcat(z, blk.variables)
    solver = nlp_solver("continuous_extreme", {"x": x, "p": w, "f": sense * ca.dot(blk.T, w),
                                               "g": blk.equations}, "sqp" if spine == "linear" else "ipopt",
                        _QUIET_IPOPT, jit=spine == "linear")
    return solver, blk


def analyse(mech: Mechanism, grid: tuple[int, int] = (72, 30), *, theta_p_max: float | None = None,
            t0: float | None = None, model: str = "linear", progress=None) -> WorkspaceResult:
    """Wrench-feasibility of the grid, extremes over the payload set, continuous worst cases."""
    t_start = time.perf_counter()
    theta_p_max = mech.theta_p_max if theta_p_max is None else theta_p_max
    t0 = mech.t0 if t0 is None else t0
    method = BATCH_METHOD[model]
    ts_1d, tp_1d = grid_angles(grid[0], grid[1], theta_p_max)
    TP, TS = np.meshgrid(tp_1d, ts_1d, indexing="ij")
    ts, tp = TS.ravel(), TP.ravel()
    nominal = solve_grid(mech, ts_1d, tp_1d, t0, model=model)
    stage = _stage(progress, 3)

    cands = _box_candidates(mech)
    if len(cands) == 1:
        low = high = nominal.tensions
        equilibrium = nominal.success
        low_at = high_at = np.broadcast_to(cands[0], (len(ts), 4, 2))
        payload_stats = {"payload_points": 1}
    else:
        Ts, ok = [], np.ones(len(ts), bool)
        for m, h in cands:
            s = solve_grid(mech, ts_1d, tp_1d, t0, model=model, mass=m, com_height=h)
            Ts.append(s.tensions)
            ok &= s.success
        Ts = np.array(Ts)                                   # C x N x 4
        equilibrium = ok
        filled = np.where(np.isnan(Ts), 0.0, Ts)
        lo_i, hi_i = filled.argmin(axis=0), filled.argmax(axis=0)
        start_lo, start_hi = cands[lo_i], cands[hi_i]       # N x 4 x 2
        low_at, st_lo, it_lo = _payload_nlp(mech, model, ts, tp, t0, +1.0, start_lo)
        high_at, st_hi, it_hi = _payload_nlp(mech, model, ts, tp, t0, -1.0, start_hi)
        low = _tension_at(mech, model, ts, tp, t0, low_at)
        high = _tension_at(mech, model, ts, tp, t0, high_at)
        # IPOPT must not do worse than the box grid it started from.
        low = np.minimum(low, Ts.min(axis=0))
        high = np.maximum(high, Ts.max(axis=0))
        payload_stats = {"payload_points": int(len(cands)), "ipopt_min_status": st_lo,
                         "ipopt_min_iterations": int(it_lo), "ipopt_max_status": st_hi,
                         "ipopt_max_iterations": int(it_hi)}
    stage()

    low = np.where(equilibrium[:, None], low, np.nan)
    high = np.where(equilibrium[:, None], high, np.nan)
    grid_min = _grid_extreme(low, low_at, ts, tp, np.nanargmin, "grid")
    grid_max = _grid_extreme(high, high_at, ts, tp, np.nanargmax, "grid")
    stage()
    dts, dtp = 2 * np.pi / grid[0], theta_p_max / grid[1]
    cont_min, st_cmin = _continuous(mech, model, t0, low, low_at, ts, tp, dts, dtp, theta_p_max, +1.0, grid_min)
    cont_max, st_cmax = _continuous(mech, model, t0, high, high_at, ts, tp, dts, dtp, theta_p_max, -1.0, grid_max)
    stage()
    stats = {"seconds": round(time.perf_counter() - t_start, 3), "method": method,
             "continuous_ipopt_status": sorted(set(st_cmin + st_cmax)), **payload_stats}
    return WorkspaceResult(mech, model, ts_1d, tp_1d, t0, nominal, low, high, equilibrium,
                           grid_min, grid_max, cont_min, cont_max, stats)


def _stage(progress, total):
    count = [0]

    def step():
        count[0] += 1
        if progress is not None:
            progress(count[0], total)
    return step


def _tension_at(mech, model, ts, tp, t0, at):
    """T_i at payload at[k, i] for each pose k and cable i (N x 4)."""
    n = len(ts)
    out = np.empty((n, 4))
    for i in range(4):
        s = solve_poses(mech, ts, tp, t0, model=model,
                        method=BATCH_METHOD[model],
                        mass=at[:, i, 0], com_height=at[:, i, 1])
        out[:, i] = np.where(s.success, s.tensions[:, i], np.nan)
    return out


def _grid_extreme(values, at, ts, tp, pick, source) -> Extreme:
    k, i = np.unravel_index(pick(values), values.shape)
    return Extreme(float(values[k, i]), int(i) + 1, float(ts[k]), float(tp[k]),
                   float(at[k, i, 0]), float(at[k, i, 1]), source)


def _continuous(mech, model, t0, values, at, ts, tp, dts, dtp, tp_max, sense, grid_best, starts=4):
    """Local IPOPT from the `starts` worst grid poses, within one grid cell of each."""
    solver, blk = _continuous_solver(_geometry_only(mech), model, float(t0), sense)
    n_extra = blk.variables.numel()
    flat = np.where(np.isnan(values), np.inf if sense > 0 else -np.inf, values).ravel()
    order = np.argsort(sense * flat)[:starts]
    (m0, m1), (h0, h1) = mech.payload.mass, mech.payload.com_height
    best, statuses = grid_best, []
    for idx in order:
        k, i = divmod(int(idx), 4)
        if not np.isfinite(flat[idx]):
            continue
        weights = np.eye(4)[i]
        lbx = [ts[k] - dts, max(tp[k] - dtp, 1e-6), m0, h0]
        ubx = [ts[k] + dts, min(tp[k] + dtp, tp_max), m1, h1]
        zeta0 = np.array(blk.start(formulation.group_inputs(mech, tp[k], at[k, i, 0], at[k, i, 1], mech.base_radius,
                                                            mech.platform_radius, t0))).ravel()
        sol = solver(x0=np.concatenate([[ts[k], tp[k], at[k, i, 0], at[k, i, 1]], zeta0]), p=weights,
                     lbx=np.concatenate([lbx, np.full(n_extra, -np.inf)]),
                     ubx=np.concatenate([ubx, np.full(n_extra, np.inf)]), lbg=0, ubg=0)
        status = solver_status(solver)
        statuses.append(status)
        if status not in ("solved", "acceptable"):
            continue
        zs = np.array(sol["x"]).ravel()[:4]
        check = solve_poses(mech, zs[0] % (2 * np.pi), zs[1], t0, model=model,
                            method=BATCH_METHOD[model],
                            mass=zs[2], com_height=zs[3])[0]
        if not check.success:
            continue
        value = check.tensions[i]
        if sense * value < sense * best.tension:
            best = Extreme(float(value), i + 1, float(zs[0] % (2 * np.pi)), float(zs[1]),
                           float(zs[2]), float(zs[3]), "continuous")
    return best, statuses
