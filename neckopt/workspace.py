"""Wrench-feasible workspace (SPEC 4; the analysis the paper's Remark 2 leaves undone).

A pose is wrench-feasible when, for every payload (m, h) in the config's payload box, the
equilibrium exists and every tension lies in [tension_min, tension_max].

Per pose and cable the extremes of T_i over the box come from a 3 x 3 box grid evaluated in batch
and polished by IPOPT (one separable NLP for all poses, built once per run). Beyond the grid,
a local search over the continuous (theta_s, theta_p, m, h) domain starts from the grid's worst
poses; on the linear spine an interval branch and bound (certify.py) proves the grid's verdict on
the tension limits over the whole continuous domain, or finds a point that overturns it.

Any other layout, the rod, or a distribution other than the paper's planar one (SPEC 5) is the
general path: every pose of the grid at every point of the 3 x 3 box grid is solved in one batched
solve_poses call (the extremes over the payload set are those of the box grid, not polished by an
NLP), on the orbit representatives of the layout's symmetry (layout_symmetries) when the grid's
theta_s set is invariant under it; there is no continuous search and no certificate. Both paths
report `feasible_any` beside `feasible`: some tension distribution within the limits exists for
every payload of the box grid (SPEC 5's existence criterion: witnessed by the chosen distribution
where it keeps the limits, elsewhere decided by min-norm with the limits).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .config import Limits, Mechanism, Payload
from . import certify, formulation, limits
from .distribution import check_distribution
from .problem import nlp_solver, solver_iterations, solver_status
from .result import Solutions
from .statics import BATCH_METHOD, solve_grid, solve_poses, uses_general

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
    cable: int            # 1..N; 0 where there is no extreme (no pose has an equilibrium)
    theta_s: float
    theta_p: float
    mass: float
    com_height: float
    source: str           # "grid", "continuous" (local search) or "branch and bound" (a counterexample)

    def to_dict(self) -> dict:
        return {"tension": self.tension, "cable": self.cable or None, "theta_s": self.theta_s,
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
    low: np.ndarray              # poses x cables: min of T_i over the payload set
    high: np.ndarray             # poses x cables: max of T_i over the payload set
    equilibrium: np.ndarray      # N: the equilibrium exists for every payload checked
    grid_min: Extreme
    grid_max: Extreme
    continuous_min: Extreme
    continuous_max: Extreme
    stats: dict = field(default_factory=dict)
    certificate: dict = field(default_factory=dict)   # see _certificate
    distribution: str = "planar"
    #: N: some distribution keeps every tension within the limits at every payload of the box grid
    #: (SPEC 5's existence criterion); None where it cannot be decided (the planar-only elastica).
    feasible_any: np.ndarray | None = None
    feasible_any_reason: str = ""
    #: name -> (N signed values of the largest |s_perp| or |twist| over the payload set, N x 2 payload).
    parasitic: dict = field(default_factory=dict)
    symmetry: dict = field(default_factory=dict)
    #: Whether the continuous local search ran (the paper's planar path only).
    searched: bool = True
    #: Issue 14: per pose the least margin of each limit over the payload points solved
    #: (limits.Margins); None where not computed.
    limit_margins: object = None

    @property
    def feasible(self) -> np.ndarray:
        """The tensions stay in their limits over the payload set and every limit of the spring
        and the cables holds at the payload points solved."""
        lim = self.mechanism.limits
        upper = np.inf if lim.tension_max is None else lim.tension_max
        with np.errstate(invalid="ignore"):
            ok = (self.low.min(axis=1) >= lim.tension_min) & (self.high.max(axis=1) <= upper)
        if self.limit_margins is not None:
            ok &= self.limit_margins.holds
        return self.equilibrium & ok

    @property
    def margins(self) -> np.ndarray:
        """poses x cables: signed distance of each tension range to the nearer limit, N."""
        lim = self.mechanism.limits
        m = self.low - lim.tension_min
        if lim.tension_max is not None:
            m = np.minimum(m, lim.tension_max - self.high)
        return m

    @property
    def margin(self) -> np.ndarray:
        """Per pose the least margin of its cables, NaN where no equilibrium was found."""
        m = self.margins
        least = np.where(np.isnan(m), np.inf, m).min(axis=1)
        return np.where(np.isnan(m).all(axis=1), np.nan, least)

    @property
    def limiting_cable(self) -> np.ndarray:
        """Per pose the cable (1..N) with the least margin; 0 where no equilibrium was found."""
        m = self.margins
        cable = np.argmin(np.where(np.isnan(m), np.inf, m), axis=1) + 1
        return np.where(np.isnan(m).all(axis=1), 0, cable)

    @property
    def confirmed_by_local_search(self) -> bool:
        """The local search's continuous extremes do not overturn the grid's verdict on the limits
        (a search from a few grid poses, not a proof). False where no search ran."""
        if not self.searched:
            return False
        lim = self.mechanism.limits
        upper = np.inf if lim.tension_max is None else lim.tension_max
        grid_ok_low = self.grid_min.tension >= lim.tension_min
        grid_ok_high = self.grid_max.tension <= upper
        cont_ok_low = self.continuous_min.tension >= lim.tension_min
        cont_ok_high = self.continuous_max.tension <= upper
        return grid_ok_low == cont_ok_low and grid_ok_high == cont_ok_high

    @property
    def certified(self) -> bool:
        """The grid's verdict on the tension limits (and on the equilibrium) is proven for the whole
        continuous domain by interval branch and bound (linear spine only)."""
        return bool(self.certificate.get("proved", False))

    @property
    def verdict(self) -> str:
        if not self.equilibrium.any():
            return "no pose has an equilibrium"
        if not self.searched:
            return "grid only"
        if self.certified:
            return "certified"
        if self.certificate.get("counterexample") is not None or not self.confirmed_by_local_search:
            return "grid only"
        return "grid + local search"

    def summary(self) -> dict:
        feas = self.feasible
        any_eq = bool(self.equilibrium.any())
        margin = self.margin
        # The worst pose: one without equilibrium if there is any, else the least margin.
        k = int(np.argmin(np.where(self.equilibrium, np.where(np.isnan(margin), np.inf, margin), -np.inf)))
        cable = int(self.limiting_cable[k]) or None          # None: no equilibrium, no limiting cable
        worst = {"theta_s": float(self.nominal.theta_s[k]), "theta_p": float(self.nominal.theta_p[k]),
                 "theta_s_deg": math.degrees(self.nominal.theta_s[k]),
                 "theta_p_deg": math.degrees(self.nominal.theta_p[k]),
                 "cable": cable, "margin": float(margin[k]), "equilibrium": bool(self.equilibrium[k])}
        lim_cables = self.limiting_cable[~feas & self.equilibrium]
        cables, counts = np.unique(lim_cables, return_counts=True)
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
            "limiting_cable": cable,
            "limiting_cables_of_infeasible": {int(c): int(n) for c, n in zip(cables, counts)},
            "min_margin": float(np.min(margin, where=~np.isnan(margin), initial=np.inf)) if any_eq else float("nan"),
            "continuous": {"min_tension": self.continuous_min.to_dict(),
                           "max_tension": self.continuous_max.to_dict()},
            "continuous_min_tension": self.continuous_min.tension,
            "continuous_max_tension": self.continuous_max.tension,
            "certified": self.certified,
            "certificate": self.certificate,
            "confirmed_by_local_search": bool(self.confirmed_by_local_search) if any_eq else False,
            "verdict": self.verdict,
            "stats": self.stats,
            "distribution": self.distribution,
            "feasible_any": None if self.feasible_any is None else int(self.feasible_any.sum()),
            "fraction_any": None if self.feasible_any is None else float(self.feasible_any.mean()),
            "feasible_any_reason": self.feasible_any_reason or None,
            **self._parasitic_summary(),
            "symmetry": self.symmetry,
            **({} if self.limit_margins is None else limits.summary(self.limit_margins, self.equilibrium)),
        }

    def _parasitic_summary(self) -> dict:
        """The largest |s_perp| and |twist| over the grid and the payload set, and where."""
        out = {}
        for name, (values, at) in self.parasitic.items():
            mag = np.abs(values)
            if np.isnan(mag).all():
                out[name] = None
                continue
            k = int(np.nanargmax(mag))
            out[name] = {"value": float(values[k]), "abs": float(mag[k]), "theta_s": float(self.nominal.theta_s[k]),
                         "theta_p": float(self.nominal.theta_p[k]),
                         "theta_s_deg": math.degrees(self.nominal.theta_s[k]),
                         "theta_p_deg": math.degrees(self.nominal.theta_p[k]),
                         "mass": float(at[k, 0]), "com_height": float(at[k, 1])}
        return {"max_abs_s_perp": None if out.get("s_perp") is None else out["s_perp"]["abs"],
                "max_abs_twist": None if out.get("twist") is None else out["twist"]["abs"],
                "parasitic": out}


def _box_candidates(mech: Mechanism) -> np.ndarray:
    """Payload points checked in batch: the box's 3 x 3 grid (corners, edge midpoints, centre),
    the nominal payload (each range's lower end) first."""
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
    solver, blk = _payload_problem(_nlp_key(mech, spine), spine, K, _nlp_t0(spine, t0))
    rep = np.repeat(np.arange(n), 4)
    (m0, m1), (h0, h1) = mech.payload.mass, mech.payload.com_height
    n_extra = blk.variables.numel()
    xy = start.reshape(K, 2)
    zeta0 = np.array(blk.start(formulation.group_inputs(mech, tp[rep], xy[:, 0], xy[:, 1], mech.base_radius,
                                                        mech.platform_radius, t0))).ravel()
    sol = solver(x0=np.concatenate([xy.ravel(), zeta0]),
                 p=np.concatenate([ts[rep], tp[rep], [sense], _physics_p(mech, spine, t0)]),
                 lbx=np.concatenate([np.tile([m0, h0], K), np.full(n_extra, -np.inf)]),
                 ubx=np.concatenate([np.tile([m1, h1], K), np.full(n_extra, np.inf)]), lbg=0, ubg=0)
    xs = np.array(sol["x"]).ravel()[:2 * K].reshape(K, 2)
    return xs.reshape(n, 4, 2), solver_status(solver), solver_iterations(solver)


def _nlp_key(mech: Mechanism, spine: str) -> Mechanism:
    """What the workspace's NLPs depend on: not the payload box, limits or name (call-time
    bounds); on the linear spine not the spring, t0 or radii either (parameters: _physics_p), so
    every spring, height and design of a sweep shares them."""
    key = mech.replace(name="", source="", limits=Limits(0.0, None), payload=Payload((0.0, 0.0), (0.0, 0.0)))
    return formulation.shared(key).replace(base_radius=0.0, platform_radius=0.0) if spine == "linear" else key


def _nlp_t0(spine: str, t0: float) -> float:
    """The t0 an NLP is built with: a parameter on the linear spine (0: unused), baked otherwise."""
    return 0.0 if spine == "linear" else float(t0)


#: The linear NLPs' parameters after their own: formulation.physics_values, then a, b.
N_LINEAR = formulation.N_PHYSICS + 2


def _physics_p(mech: Mechanism, spine: str, t0: float) -> list[float]:
    return [*formulation.physics_values(mech, t0), mech.base_radius, mech.platform_radius] if spine == "linear" else []


def _physics(mech: Mechanism, spine: str, t0: float, q):
    """(spring, t0, a, b) for formulation.tensions: from the parameters q (linear) or mech's own."""
    if spine != "linear":
        return None, t0, mech.base_radius, mech.platform_radius
    spring, t0_sym = formulation.physics_symbols(q[:formulation.N_PHYSICS])
    return spring, t0_sym, q[formulation.N_PHYSICS], q[formulation.N_PHYSICS + 1]


@functools.lru_cache(maxsize=8)
def _payload_problem(mech: Mechanism, spine: str, K: int, t0: float):
    """The payload-extremes NLP for K (pose, cable) pairs, built and compiled once per size:
    p = (theta_s[K], theta_p[K], sense[, physics, a, b]); pair k optimises cable k mod 4."""
    x = ca.MX.sym("x", 2, K)
    n_phys = N_LINEAR if spine == "linear" else 0
    p = ca.MX.sym("p", 2 * K + 1 + n_phys)
    spring, t0, a, b = _physics(mech, spine, t0, p[2 * K + 1:])
    blk = formulation.tensions(mech, spine, p[:K].T, p[K:2 * K].T, x[0, :], x[1, :], a, b, t0=t0, spring=spring)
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
    """Local search for an extreme tension over z = (theta_s, theta_p, m, h); p = (w[, physics,
    a, b]), w picks the cable."""
    z = ca.MX.sym("z", 4)
    p = ca.MX.sym("p", 4 + (N_LINEAR if spine == "linear" else 0))
    w = p[:4]
    spring, t0, a, b = _physics(mech, spine, t0, p[4:])
    blk = formulation.tensions(mech, spine, z[0], z[1], z[2], z[3], a, b, t0=t0, spring=spring)
    x = ca.vertcat(z, blk.variables)
    solver = nlp_solver("continuous_extreme", {"x": x, "p": p, "f": sense * ca.dot(blk.T, w),
                                               "g": blk.equations}, "sqp" if spine == "linear" else "ipopt",
                        _QUIET_IPOPT, jit=spine == "linear")
    return solver, blk


def analyse(mech: Mechanism, grid: tuple[int, int] = (72, 30), *, theta_p_max: float | None = None,
            t0: float | None = None, model: str = "linear", distribution: str | None = None,
            progress=None) -> WorkspaceResult:
    """Wrench-feasibility of the grid and the extremes over the payload set.

    Parameters
    ----------
    mech : the mechanism; its payload box and tension limits define feasibility.
    grid : (NS, NP), SPEC 4's grid.
    theta_p_max, t0 : rad, m (default: the config's).
    model : "linear", "elastica" or "rod".
    distribution : None (the layout's default), "planar", "min-norm" or "centered" (SPEC 5).
        The paper's layout with the planar distribution (linear or elastica) is SPEC 4's path with
        the payload NLP, continuous search and certificate; anything else is the general path
        (module docstring). InputError where the distribution cannot be used.
    """
    theta_p_max = mech.theta_p_max if theta_p_max is None else theta_p_max
    t0 = mech.t0 if t0 is None else t0
    if uses_general(mech, model, distribution):
        return _analyse_general(mech, grid, theta_p_max, t0, model, distribution, progress)
    ws = _analyse_paper(mech, grid, theta_p_max, t0, model, progress)
    if model == "elastica":
        symmetries = layout_symmetries(mech)
        return dataclasses.replace(ws, symmetry={"group": [g.to_dict() for g in symmetries],
                                                 "order": len(symmetries), "grid_reduction": None},
                                   feasible_any_reason=ELASTICA_ANY)
    ts_1d, tp_1d = grid_angles(grid[0], grid[1], theta_p_max)
    t_any = time.perf_counter()
    cands = _box_candidates(mech)
    plan = _plan(mech, ts_1d, tp_1d, cands)
    feasible_any = plan.feasible_any(mech, t0, model, plan.solve(mech, t0, model, "planar"))
    feasible_any = feasible_any.reshape(len(cands), -1).all(axis=0)
    stats = {**ws.stats, "feasible_any_seconds": round(time.perf_counter() - t_any, 3)}
    # The planar grid itself is solved in full (closed form or Newton per theta_p): the reduction
    # is that of the solves behind feasible_any.
    symmetry = {**plan.record, "grid_reduction": {**plan.record["grid_reduction"], "applies_to": "feasible_any"}}
    return dataclasses.replace(ws, feasible_any=feasible_any, symmetry=symmetry, stats=stats,
                               feasible_any_reason="the planar distribution where it keeps the limits, "
                                                   "elsewhere min-norm with the tension limits, at each point "
                                                   "of the payload box grid")


def _analyse_paper(mech, grid, theta_p_max, t0, model, progress) -> WorkspaceResult:
    """SPEC 4 on the paper's layout with the planar distribution."""
    t_start = time.perf_counter()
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
        margins = nominal.margins
    else:
        Ts, ok, batches = [], np.ones(len(ts), bool), []
        for m, h in cands:
            s = solve_grid(mech, ts_1d, tp_1d, t0, model=model, mass=m, com_height=h)
            Ts.append(s.tensions)
            ok &= s.success
            batches.append(s.margins)
        margins = limits.worst(batches, len(ts))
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
    cert, cont_min, cont_max = _certificate(mech, model, t0, theta_p_max, equilibrium, grid_min, grid_max,
                                            cont_min, cont_max)
    stage()
    stats = {"seconds": round(time.perf_counter() - t_start, 3), "method": method,
             "continuous_ipopt_status": sorted(set(st_cmin + st_cmax)), **payload_stats}
    zeros = np.where(nominal.success, 0.0, np.nan)          # Assumption 1: no out-of-plane motion
    parasitic = {k: (zeros, np.broadcast_to(cands[0], (len(ts), 2))) for k in PARASITIC}
    return WorkspaceResult(mech, model, ts_1d, tp_1d, t0, nominal, low, high, equilibrium,
                           grid_min, grid_max, cont_min, cont_max, stats, cert, parasitic=parasitic,
                           limit_margins=margins)


#: The parasitic motion the workspace summary reports (largest magnitude and where).
PARASITIC = ("s_perp", "twist")


def _analyse_general(mech, grid, theta_p_max, t0, model, distribution, progress) -> WorkspaceResult:
    """The general path (module docstring): every (pose, payload point) in one batched solve."""
    t_start = time.perf_counter()
    chosen = check_distribution(mech, distribution, model)
    stage = _stage(progress, 3)
    ts_1d, tp_1d = grid_angles(grid[0], grid[1], theta_p_max)
    cands = _box_candidates(mech)
    C, K, N = len(cands), len(ts_1d) * len(tp_1d), mech.n_cables
    # One solve of every (payload point, pose). The box grid's first point is the nominal payload
    # (each range's lower end).
    plan = _plan(mech, ts_1d, tp_1d, cands)
    reduced = plan.solve(mech, t0, model, chosen)
    cand = plan.expand(reduced)
    nominal = _take(cand, np.arange(K))
    stage()
    T = cand.tensions.reshape(C, K, N)
    equilibrium = cand.success.reshape(C, K).all(axis=0)
    with np.errstate(invalid="ignore"):
        lo_i = np.argmin(np.where(np.isnan(T), np.inf, T), axis=0)          # K x N
        hi_i = np.argmax(np.where(np.isnan(T), -np.inf, T), axis=0)
    low = np.where(equilibrium[:, None], np.take_along_axis(T, lo_i[None], 0)[0], np.nan)
    high = np.where(equilibrium[:, None], np.take_along_axis(T, hi_i[None], 0)[0], np.nan)
    low_at, high_at = cands[lo_i], cands[hi_i]
    ts, tp = nominal.theta_s, nominal.theta_p
    grid_min = _grid_extreme(low, low_at, ts, tp, np.nanargmin, "grid")
    grid_max = _grid_extreme(high, high_at, ts, tp, np.nanargmax, "grid")
    parasitic = {}
    for name in PARASITIC:
        V = cand.out_of_plane(name).reshape(C, K)
        j = np.argmax(np.where(np.isnan(V), -1.0, np.abs(V)), axis=0)
        parasitic[name] = (V[j, np.arange(K)], cands[j])
    stage()
    if model == "elastica":
        feasible_any, how = None, ELASTICA_ANY
    elif N > 3 and chosen != "min-norm":
        feasible_any = plan.feasible_any(mech, t0, model, reduced).reshape(C, K).all(axis=0)
        how = ("the chosen distribution where it keeps the limits, elsewhere min-norm with the tension limits, "
               "at each point of the payload box grid")
    else:
        feasible_any = cand.feasible.reshape(C, K).all(axis=0)
        how = ("three cables: the distribution is unique" if N == 3 else
               "min-norm applies the tension limits: its verdict is the existence criterion")
    stage()
    reason = (f"no continuous search or certificate for the general model (SPEC 5: {N} cables, model {model}, "
              f"distribution {chosen}): the verdict rests on the grid and the payload box grid")
    cert = {**_no_certificate(mech, theta_p_max), "reason": reason}
    stats = {"seconds": round(time.perf_counter() - t_start, 3), "method": "newton", "distribution": chosen,
             "payload_points": int(C), "payload_extremes": "3 x 3 box grid, not polished by an NLP",
             "solved_poses": len(reduced)}
    return WorkspaceResult(mech, model, ts_1d, tp_1d, t0, nominal, low, high, equilibrium, grid_min, grid_max,
                           grid_min, grid_max, stats, cert, distribution=chosen, feasible_any=feasible_any,
                           feasible_any_reason=how, parasitic=parasitic, symmetry=plan.record, searched=False,
                           limit_margins=limits.worst([cand.margins], K))


#: Why a workspace under the elastica decides no feasible_any (the spine is planar only).
ELASTICA_ANY = "the elastica is planar: no other distribution to compare (use the linear spine or the rod)"


def _no_certificate(mech, theta_p_max) -> dict:
    domain = {"theta_s": [0.0, 2 * math.pi], "theta_p": [certify.theta_p_floor(theta_p_max), theta_p_max],
              "mass": list(mech.payload.mass), "com_height": list(mech.payload.com_height)}
    return {"proved": False, "boxes": 0, "margin_lower": None, "margin_upper": None, "lower_bound": None,
            "upper_bound": None, "seconds": 0.0, "domain": domain, "counterexample": None}


# --- the layout's symmetry ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Symmetry:
    """An isometry of the layout about the spine's axis that maps the base anchors and the platform
    anchors onto themselves, cable i's onto cable perm[i]'s (0-based).

    A pose solved at theta_s is the pose at `theta_s_map(theta_s)` with the tensions and lengths
    permuted (T'[perm[i]] = T[i]); under a mirror s_perp, twist, F_perp, M_perp and M_z change sign.
    """
    kind: str               # "rotation" (by `angle`) or "mirror" (about the line at `angle`)
    angle: float            # rad
    perm: tuple[int, ...]

    def theta_s_map(self, theta_s):
        mapped = theta_s + self.angle if self.kind == "rotation" else 2 * self.angle - theta_s
        return np.mod(mapped, 2 * np.pi)

    @property
    def sign(self) -> float:
        """The factor of the out-of-plane quantities."""
        return 1.0 if self.kind == "rotation" else -1.0

    def to_dict(self) -> dict:
        return {"kind": self.kind, "angle_deg": round(math.degrees(self.angle), 9),
                "cables": [i + 1 for i in self.perm]}


def _matrix(kind: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if kind == "rotation":
        return np.array([[c, -s], [s, c]])
    c2, s2 = math.cos(2 * angle), math.sin(2 * angle)
    return np.array([[c2, s2], [s2, -c2]])


def _matching(X: np.ndarray, Y: np.ndarray, tol: float) -> tuple[int, ...] | None:
    """perm with X[:, i] = Y[:, perm[i]] to tol, or None."""
    d = np.linalg.norm(X[:, :, None] - Y[:, None, :], axis=0)
    perm = d.argmin(axis=1)
    ok = (d[np.arange(X.shape[1]), perm] <= tol).all() and len(set(perm.tolist())) == X.shape[1]
    return tuple(int(j) for j in perm) if ok else None


def layout_symmetries(mech: Mechanism, tol: float = 1e-9) -> tuple[Symmetry, ...]:
    """The layout's symmetry group (the identity first): rotations by the angles between base
    anchors and mirrors about the lines that bisect them (or run through one), kept where the same
    cable permutation maps the base anchors onto themselves and the platform anchors onto
    themselves (positions to tol times the largest radius). Gravity, the payload on the axis and
    the round spring are invariant under all of them."""
    A, B = mech.base_anchors()[:2], mech.platform_anchors()[:2]
    scale = tol * max(np.abs(A).max(), np.abs(B).max())
    angles = np.arctan2(A[1], A[0])
    out = []
    for kind, candidates in (("rotation", np.mod(angles - angles[0], 2 * np.pi)),
                             ("mirror", np.mod((angles + angles[0]) / 2, np.pi))):
        for angle in candidates:
            M = _matrix(kind, float(angle))
            perm = _matching(M @ A, A, scale)
            if perm is not None and _matching(M @ B, B, scale) == perm:
                out.append(Symmetry(kind, float(angle), perm))
    return tuple(out)


def _grid_orbits(symmetries, ns: int):
    """Orbits of the theta_s grid 2 pi k / NS under the symmetries that map the grid onto itself:
    (representative index per k, the symmetry that carries it to k, the symmetries used)."""
    def index(g, k):
        x = g.theta_s_map(2 * np.pi * k / ns) * ns / (2 * np.pi)
        return int(round(x)) % ns if abs(x - round(x)) < 1e-6 else None
    used = [g for g in symmetries if index(g, 0) is not None]
    rep, via = np.full(ns, -1), [None] * ns
    for k in range(ns):
        if rep[k] >= 0:
            continue
        for g in used:                        # the identity first: k represents itself
            kk = index(g, k)
            if rep[kk] < 0:
                rep[kk], via[kk] = k, g
    return rep, via, used


@dataclass(frozen=True)
class _Plan:
    """Every payload point (P) x the grid (theta_s fastest, then theta_p; P*K full poses), to be
    solved at the theta_s orbit representatives only (`theta_s`, `theta_p`, `mass`, `com_height`:
    the reduced poses) and mapped back by the layout's symmetry (`expand`)."""
    theta_s: np.ndarray
    theta_p: np.ndarray
    mass: np.ndarray
    com_height: np.ndarray
    rows: np.ndarray            # P*K: the reduced pose of each full pose
    perm: np.ndarray            # P*K x N: T_full[:, j] = T_reduced[rows, perm[:, j]]
    sign: np.ndarray            # P*K: -1 where a mirror maps it (out-of-plane quantities)
    full_theta_s: np.ndarray    # P*K
    record: dict                # the summary's `symmetry`

    def solve(self, mech, t0, model, distribution, where=None) -> Solutions:
        """solve_poses at the reduced poses (or the subset `where` of them)."""
        at = slice(None) if where is None else where
        return solve_poses(mech, self.theta_s[at], self.theta_p[at], t0, model=model, mass=self.mass[at],
                           com_height=self.com_height[at], distribution=distribution)

    def expand(self, sols: Solutions) -> Solutions:
        return _take(sols, self.rows, self.perm, self.sign, self.full_theta_s)

    def feasible_any(self, mech, t0, model, first: Solutions) -> np.ndarray:
        """P*K: some distribution keeps the tensions in the limits. Where `first` (solved at the
        reduced poses by any distribution) does, that is its proof; elsewhere min-norm with the
        limits decides."""
        ok = first.feasible.copy()
        need = np.flatnonzero(~ok)
        if len(need):
            ok[need] = self.solve(mech, t0, model, "min-norm", need).feasible
        return ok[self.rows]


def _plan(mech, ts_1d, tp_1d, payloads) -> _Plan:
    ns, npp, P = len(ts_1d), len(tp_1d), len(payloads)
    symmetries = layout_symmetries(mech)
    rep, via, used = _grid_orbits(symmetries, ns)
    reps = np.unique(rep)
    nr = len(reps)
    n_r = nr * npp
    # Full pose (p, j, k) comes from reduced pose (p, j, position of rep[k]) through via[k].
    pos = np.searchsorted(reps, rep)
    p, j, k = (a.ravel() for a in np.meshgrid(np.arange(P), np.arange(npp), np.arange(ns), indexing="ij"))
    inverse = np.array([np.argsort(g.perm) for g in via])
    sign = np.array([g.sign for g in via])
    record = {"group": [g.to_dict() for g in symmetries], "order": len(symmetries),
              "grid_reduction": {"symmetries_used": len(used), "solved_theta_s": int(nr), "of_theta_s": int(ns),
                                 "applies_to": "every solve"}}
    return _Plan(np.tile(ts_1d[reps], npp * P), np.tile(np.repeat(tp_1d, nr), P),
                 np.repeat(payloads[:, 0], n_r), np.repeat(payloads[:, 1], n_r),
                 (p * npp + j) * nr + pos[k], inverse[k], sign[k], np.tile(ts_1d, P * npp), record)


def _take(sols: Solutions, rows, perm=None, sign=None, theta_s=None) -> Solutions:
    """The poses `rows` of sols; with a symmetry map: cables permuted (perm: K x N, T[:, j] from
    column perm[:, j]), out-of-plane quantities times sign, theta_s replaced."""
    rows = np.asarray(rows)
    changes = {}
    for f in dataclasses.fields(Solutions):
        v = getattr(sols, f.name)
        if isinstance(v, np.ndarray):
            v = v[rows]
            if perm is not None and v.ndim == 2:
                v = np.take_along_axis(v, perm, axis=1)
            if sign is not None and f.name in OUT_OF_PLANE:
                v = v * sign
            changes[f.name] = v
    changes["messages"] = tuple(sols.messages[i] for i in rows) if sols.messages else ()
    if theta_s is not None:
        changes["theta_s"] = np.asarray(theta_s, dtype=float)
    return dataclasses.replace(sols, **changes)


#: Solutions' out-of-plane fields (SPEC 5), odd under a mirror.
OUT_OF_PLANE = ("s_perp", "twist", "F_perp", "M_perp", "M_z")


def _certificate(mech, model, t0, theta_p_max, equilibrium, grid_min, grid_max, cont_min, cont_max):
    """Prove the grid's verdict over theta_s in [0, 2 pi], theta_p in [theta_p_floor, theta_p_max] and
    the payload box: each tension limit the grid respects holds everywhere, and if every grid pose
    has an equilibrium so does every point (disc of (25) >= 0, s0 >= 0). A limit the grid violates
    is witnessed by its grid pose. A counterexample of the branch and bound replaces the local
    search's extreme when it is worse. Returns (certificate dict, continuous min, continuous max)."""
    lim = mech.limits
    cert = _no_certificate(mech, theta_p_max)
    domain = cert["domain"]
    if model != "linear":
        # The interval tool bounds the closed form (23)-(25) of the paper's layout only; the
        # elastica's tensions come from a collocated BVP solved by Newton or inside NLPs.
        return {**cert, "reason": f"no certificate for the {model}: its tensions have no closed form"}, cont_min, cont_max
    if not equilibrium.any():
        return {**cert, "reason": "no pose of the grid has an equilibrium"}, cont_min, cont_max
    need_low = bool(grid_min.tension >= lim.tension_min)
    need_high = lim.tension_max is not None and bool(grid_max.tension <= lim.tension_max)
    proof = certify.certify_linear(mech, t0, tuple(domain["theta_p"]),
                                   tension_min=lim.tension_min if need_low else None,
                                   tension_max=lim.tension_max if need_high else None,
                                   equilibrium=bool(equilibrium.all()))
    cert.update(proved=proof.proved, boxes=proof.boxes, seconds=proof.seconds, reason=proof.reason,
                lower_bound=proof.lower, upper_bound=proof.upper,
                margin_lower=proof.lower - lim.tension_min,
                margin_upper=None if lim.tension_max is None else lim.tension_max - proof.upper)
    if proof.counterexample is not None:
        (ts_, tp_, m_, h_), i, value = proof.counterexample
        cert["counterexample"] = {"theta_s": ts_, "theta_p": tp_, "mass": m_, "com_height": h_,
                                  "output": ["T1", "T2", "T3", "T4", "disc", "s0"][i], "value": value}
        if i < 4:
            found = Extreme(value, i + 1, ts_, tp_, m_, h_, "branch and bound")
            if value < cont_min.tension:
                cont_min = found
            if value > cont_max.tension:
                cont_max = found
    return cert, cont_min, cont_max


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
    if np.isnan(values).all():            # no pose has an equilibrium: no extreme to name
        return Extreme(math.nan, 0, math.nan, math.nan, math.nan, math.nan, source)
    k, i = np.unravel_index(pick(values), values.shape)
    return Extreme(float(values[k, i]), int(i) + 1, float(ts[k]), float(tp[k]),
                   float(at[k, i, 0]), float(at[k, i, 1]), source)


def _continuous(mech, model, t0, values, at, ts, tp, dts, dtp, tp_max, sense, grid_best, starts=4):
    """Local IPOPT from the `starts` worst grid poses, within one grid cell of each."""
    solver, blk = _continuous_solver(_nlp_key(mech, model), model, _nlp_t0(model, t0), sense)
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
        # The floor keeps the bound below tp[k] even for a theta_p_max under 1e-6 rad.
        lbx = [ts[k] - dts, max(tp[k] - dtp, certify.theta_p_floor(tp_max)), m0, h0]
        ubx = [ts[k] + dts, min(tp[k] + dtp, tp_max), m1, h1]
        zeta0 = np.array(blk.start(formulation.group_inputs(mech, tp[k], at[k, i, 0], at[k, i, 1], mech.base_radius,
                                                            mech.platform_radius, t0))).ravel()
        sol = solver(x0=np.concatenate([[ts[k], tp[k], at[k, i, 0], at[k, i, 1]], zeta0]),
                     p=np.concatenate([weights, _physics_p(mech, model, t0)]),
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
