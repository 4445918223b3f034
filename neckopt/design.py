"""Optimal cable placement (paper section 4): choose the anchor radii (a, b).

Workspace W = {theta_s in [0, 2 pi), theta_p in (0, theta_p_max]} at the config's t0 and nominal
payload; measures T_sum = sum T_i and T_max = max T_i; subject to the config's bounds on a, b and
tension_min <= T_i (<= tension_max) (29).

The mechanism is invariant under 90-degree turns and under theta_s -> -theta_s, so W reduces
exactly to theta_s in [0, pi/4]. There T_sum is smooth; T_max is the larger of cables 4 and 1
(the two the bend points between), and for some designs (a = b near the upper bound, large
theta_p) cable 1 overtakes cable 4, so T_max has a kink inside the domain.

* average: Gauss-Legendre in theta_s on [0, pi/4] x Gauss-Legendre in theta_p (spectral for smooth
  integrands; algebraic across T_max's kink), exact derivatives; T_max's average in epigraph form
  (a level per node); SQP (2 variables, T_sum) or IPOPT over (a, b) [with the elastica blocks].
* minmax: epigraph min z s.t. measure(pose_k) <= z over an active set, grown by the exchange
  method (fine grid + continuous local search for the worst pose) until the local search's
  maximum is within 1e-6 relative of z. On the linear spine the maximum at the optimum is then
  proven by interval branch and bound (certify.py); otherwise it is confirmed by local search only.

Everything above is the paper's layout under its planar distribution (SPEC 2). Any other layout,
distribution or the rod takes the general path (SPEC 5, design_general): the general model's
per-pose systems embedded in the same two NLPs, over one period of the layout in theta_s.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import certify, formulation, kernels
from . import distribution as dist
from .config import MEASURES, OBJECTIVES, Limits, Mechanism
from .model import PAPER_SPINES
from .problem import nlp_solver, solver_iterations, solver_status
from .statics import CODE, solve_keys
PAPER_STARTS = ((0.05, 0.06), (0.06, 0.05))
_OPTS = {"ipopt.tol": 1e-10, "ipopt.max_iter": 300, "ipopt.bound_relax_factor": 0.0}
_SCALE = 0.01          # design variables are a / 1 cm, b / 1 cm: order one
EXCHANGE_RTOL = 1e-6
#: Poses within this (rad, in theta_s and theta_p) of a held pose are that pose: the local worst-pose
#: search ends on a held pose only up to its own tolerance.
HELD_ATOL = 1e-9
#: The exchange's verdict where the check's worst poses are all held already: the NLP keeps the
#: measure at or below its level there, the production solve does not, and adding them again would
#: change nothing.
HELD_DISPUTE = ("failed (the check's worst poses are held already: the optimiser's model of them and the "
                "production solve disagree there)")


def is_held(pose, held, atol: float = HELD_ATOL) -> bool:
    """Whether the pose (theta_s, theta_p, ...) is one of `held`, to `atol` in every entry."""
    return any(len(h) == len(pose) and all(abs(u - v) <= atol for u, v in zip(pose, h)) for h in held)


def unheld(poses, held, atol: float = HELD_ATOL) -> list:
    """The poses, in order and once each, that are not in `held` (is_held)."""
    out = []
    for p in poses:
        if not is_held(p, [*held, *out], atol):
            out.append(p)
    return out


@dataclass(frozen=True)
class DesignResult:
    objective: str
    measure: str
    model: str
    a: float
    b: float
    value: float
    start: tuple[float, float]
    start_value: float
    status: str
    iterations: int
    seconds: float
    starts: tuple = ()            # (start, (a, b), value, status, iterations) of every start
    active_poses: tuple = ()      # minmax: the active (theta_s, theta_p) poses
    certified_max: float | None = None   # minmax: the continuous maximum the exchange method found
    exchange_rounds: int = 0
    near_optimal: dict = field(default_factory=dict)
    quadrature: tuple[int, int] = (0, 0)
    scanned: tuple | None = field(default=None, compare=False, repr=False)   # (A, B, G) behind near_optimal
    max_certificate: dict = field(default_factory=dict)   # minmax: the interval bound of the maximum
    distribution: str | None = None   # the general model's (SPEC 5); None: the paper's path (SPEC 2)
    rotation_order: int = 4           # the layout's turns onto itself: theta_s spans 2 pi / this
    #: Issue 14: the limits of the spring and the cables at the design over LIMITS_GRID
    #: (limits.summary, plus the grid); empty where not checked.
    limit_margins: dict = field(default_factory=dict)

    @property
    def max_confirmed_by(self) -> str | None:
        """What stands behind certified_max: a proof, or the local search alone."""
        if self.objective != "minmax":
            return None
        return "interval branch and bound" if self.max_certificate.get("proved") else "local search"

    def to_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "value": self.value, "objective": self.objective,
                "measure": self.measure, "model": self.model, "status": self.status,
                "iterations": self.iterations, "seconds": self.seconds,
                "start": list(self.start), "start_value": self.start_value,
                "starts": [{"start": list(s), "start_value": v0, "a": ab[0], "b": ab[1], "value": v,
                            "status": st, "iterations": it} for s, ab, v, st, it, v0 in self.starts],
                "active_poses": [{"theta_s": p[0], "theta_p": p[1], "theta_s_deg": math.degrees(p[0]),
                                  "theta_p_deg": math.degrees(p[1])} for p in self.active_poses],
                "certified_max": self.certified_max, "max_confirmed_by": self.max_confirmed_by,
                "max_certificate": self.max_certificate, "exchange_rounds": self.exchange_rounds,
                "near_optimal": self.near_optimal, "quadrature": list(self.quadrature),
                # Keys of the general model only, so the paper's records keep their fields.
                **({} if self.distribution is None else {
                    "distribution": self.distribution, "layout_rotation_order": self.rotation_order,
                    "theta_s_period_deg": 360.0 / self.rotation_order}),
                **({"limit_margins": self.limit_margins} if self.limit_margins else {})}


def gauss_legendre(n: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of n-point Gauss-Legendre on [lo, hi], weights normalised to sum 1."""
    x, w = _leggauss(n)
    return lo + (hi - lo) * (x + 1) / 2, w / w.sum()


@functools.lru_cache(maxsize=32)
def _leggauss(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = w.flags.writeable = False
    return x, w


def quadrature(mech: Mechanism, ns: int, np_: int):
    """Tensor nodes (theta_s, theta_p) on the reduced workspace, theta_s fastest, and their weights."""
    s, ws = gauss_legendre(ns, 0.0, math.pi / 4)
    p, wp = gauss_legendre(np_, 0.0, mech.theta_p_max)
    P, S = np.meshgrid(p, s, indexing="ij")
    return S.ravel(), P.ravel(), np.outer(wp, ws).ravel()


def tensions_at(mech: Mechanism, model: str, ts, tp, a, b) -> np.ndarray:
    """T (D x K x 4) at K poses for D designs (a[d], b[d]), compiled and batched; NaN where unsolved.

    The in-plane solve runs once per (design, distinct theta_p).
    """
    ts, tp = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (ts, tp))
    a, b = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (a, b))
    D, K = len(a), len(ts)
    tp_u, inv = np.unique(tp, return_inverse=True)
    P = len(tp_u)
    m, h = mech.payload.nominal
    keys = np.column_stack([np.tile(tp_u, D), np.full(D * P, mech.t0), np.full(D * P, m), np.full(D * P, h),
                            np.repeat(a, P), np.repeat(b, P)])
    sol = _inplane(mech, model, keys)
    kidx = (np.arange(D)[:, None] * P + inv.ravel()[None, :]).ravel()
    T, _, _ = kernels.poses(mech, np.tile(ts, D), np.tile(tp, D), mech.t0, m, h, sol[kidx],
                            np.repeat(a, K), np.repeat(b, K))
    return T.reshape(D, K, 4)


def grid_tensions(mech: Mechanism, model: str, ts1, tp1, a: float, b: float) -> np.ndarray:
    """T (NP*NS x 4, theta_s fastest) on the tensor grid ts1 x tp1 for one design; NaN where unsolved."""
    m, h = mech.payload.nominal
    n = len(tp1)
    keys = np.column_stack([tp1, np.full(n, mech.t0), np.full(n, m), np.full(n, h), np.full(n, a), np.full(n, b)])
    sol = _inplane(mech, model, keys)
    T = kernels.grid(mech, ts1, tp1, sol, mech.t0, m, h, a, b, lengths=False)[0]
    return T.reshape(-1, 4)


#: Equation residual (N) up to which the design's elastica in-plane solves are accepted.
KEY_TOL = 1e-8


def _inplane(mech, model, keys):
    """statics.solve_keys with NaN where a key is not solved (its tensions become NaN)."""
    sol, status = solve_keys(mech, model, keys, tol=KEY_TOL)
    sol[status != CODE["solved"], :5] = np.nan
    return sol


def measure_of(T: np.ndarray, measure: str) -> np.ndarray:
    """The true measure of numeric tensions (... x 4): the sum, or the max over all four cables."""
    return T.sum(axis=-1) if measure == "sum" else T.max(axis=-1)


def _limits(mech, T):
    """Rows of tension-limit constraints on T (4 x N) with their bounds."""
    lo = np.full(T.numel(), mech.limits.tension_min)
    hi = np.full(T.numel(), np.inf if mech.limits.tension_max is None else mech.limits.tension_max)
    return ca.vec(T), lo, hi


def _limit_violation(mech, T: np.ndarray, tol=1e-9) -> np.ndarray:
    """How far each pose's tensions (... x 4) fall outside the limits (0 where inside), N."""
    v = np.maximum(mech.limits.tension_min - T.min(axis=-1), 0.0)
    if mech.limits.tension_max is not None:
        v = np.maximum(v, T.max(axis=-1) - mech.limits.tension_max)
    v = np.where(np.isnan(v), np.inf, v)
    return np.where(v > tol, v, 0.0)


def _nlp(name: str, nlp: dict, kind: str = "ipopt", jit: bool = True) -> ca.Function:
    return nlp_solver(name, nlp, kind, _OPTS, jit)


@dataclass(frozen=True)
class AverageProblem:
    solver: ca.Function
    objective: ca.Function        # the NLP's f of all its variables (scaled a, b first) and p
    start: ca.Function            # zeta start of the elastica blocks, from Q
    nodes: tuple                  # (ts, tp, w) of the quadrature
    n_extra: int                  # elastica variables after (a, b)
    n_levels: int                 # T_max: one level u_k >= T_ik per node, after the elastica's
    lbg: np.ndarray
    ubg: np.ndarray


def average_problem(mech: Mechanism, measure: str, model: str = "linear", nodes: tuple = (16, 16),
                    limits: bool = False) -> AverageProblem:
    """The min-average NLP over (a, b) [and the elastica blocks], built and compiled once (on the
    linear spine once for every spring and t0: p = formulation.physics_values, _physics_p).

    T_max = max_i T_i is not smooth: cable 1 overtakes cable 4 on part of the reduced domain for
    some designs. So its average is taken exactly in epigraph form, one level u_k >= T_ik per node.
    Without `limits` only the radii are bounded; design_average checks the tension limits at every
    node afterwards and re-solves with them as constraints if any is violated.
    """
    key = _nlp_key(mech, model)
    return _average_nlp(key.replace(limits=mech.limits) if limits else key, measure, model, tuple(nodes), limits)


@functools.lru_cache(maxsize=16)
def _average_nlp(mech, measure, model, nodes, limits) -> AverageProblem:
    ts, tp, w = quadrature(mech, *nodes)
    p_nodes = tp[::nodes[0]]
    x = ca.MX.sym("x", 2)
    P = ca.MX.sym("p", formulation.N_PHYSICS if model == "linear" else 0)
    a, b = x[0] * _SCALE, x[1] * _SCALE
    m, h = mech.payload.nominal
    spring, t0 = _physics(P, model)
    blk = formulation.tensions(mech, model, ca.DM(ts).T, ca.DM(p_nodes).T, m, h, a, b,
                               np.repeat(np.arange(nodes[1]), nodes[0]), t0=t0, spring=spring)
    g, lbg, ubg = [blk.equations], [np.zeros(blk.equations.numel())], [np.zeros(blk.equations.numel())]
    if measure == "sum":
        u = ca.MX(0, 1)
        f = ca.dot(ca.DM(w), ca.sum1(blk.T).T)
    else:
        u = ca.MX.sym("u", len(w))
        f = ca.dot(ca.DM(w), u)
        g.append(ca.vec(blk.T - ca.repmat(u.T, 4, 1)))
        lbg.append(np.full(4 * len(w), -np.inf))
        ubg.append(np.zeros(4 * len(w)))
    if limits:
        con, lo, hi = _limits(mech, blk.T)
        g.append(con)
        lbg.append(lo)
        ubg.append(hi)
    # Two variables and box bounds only (linear spine, T_sum, limits checked after): the SQP's case.
    kind = "sqp" if model == "linear" and measure == "sum" and not limits else "ipopt"
    X = ca.vertcat(x, blk.variables, u)
    solver = _nlp(f"design_average_{model}_{measure}", {"x": X, "p": P, "f": f, "g": ca.vertcat(*g)}, kind)
    return AverageProblem(solver, ca.Function("g_average", [X, P], [f]), blk.start, (ts, tp, w),
                          blk.variables.numel(), u.numel(), np.concatenate(lbg), np.concatenate(ubg))


def average_value(mech: Mechanism, measure: str, model: str, a, b, nodes=(16, 16)) -> np.ndarray:
    """g_ave at designs (a[d], b[d]), evaluated in batch (the same quadrature as the NLP)."""
    ts, tp, w = quadrature(mech, *nodes)
    T = tensions_at(mech, model, ts, tp, a, b)
    return measure_of(T, measure) @ w


def average_objective(mech: Mechanism, measure: str, model: str = "linear", nodes=(16, 16)):
    """g_ave(a, b) as a function of [a, b] (metres)."""
    return lambda ab: float(average_value(mech, measure, model, [ab[0]], [ab[1]], nodes)[0])


def _bounds(mech):
    lo = np.array([mech.base_radius_bounds[0], mech.platform_radius_bounds[0]]) / _SCALE
    hi = np.array([mech.base_radius_bounds[1], mech.platform_radius_bounds[1]]) / _SCALE
    return lo, hi




def _solve_average(mech, measure, model, nodes, start, limits, T_start=None):
    """One IPOPT/SQP solve from a design `start` (with its node tensions T_start) or a previous x."""
    prob = average_problem(mech, measure, model, tuple(nodes), limits)
    m, h = mech.payload.nominal
    lbx, ubx = _bounds(mech)
    ts, tp, _ = prob.nodes
    if len(start) == 2:       # a design: the elastica blocks start from the linear model
        Q = formulation.group_inputs(mech, tp[::nodes[0]], m, h, start[0], start[1])
        levels = measure_of(T_start, "max") if prob.n_levels else np.zeros(0)
        x0 = np.concatenate([np.array(start) / _SCALE, np.array(prob.start(Q)).ravel(), levels])
    else:                     # a previous solution
        x0 = np.asarray(start)
    free = np.full(prob.n_extra + prob.n_levels, np.inf)
    sol = prob.solver(x0=x0, p=_physics_p(mech, model), lbx=np.concatenate([lbx, -free]),
                      ubx=np.concatenate([ubx, free]), lbg=prob.lbg, ubg=prob.ubg)
    return np.array(sol["x"]).ravel(), float(sol["f"]), prob.solver


def design_average(mech, measure, model="linear", starts=PAPER_STARTS, nodes=(16, 16)) -> DesignResult:
    t = time.perf_counter()
    ts, tp, w = quadrature(mech, *nodes)
    axes = ts[:nodes[0]], tp[::nodes[0]]
    runs = []
    for start in starts:
        T_start = grid_tensions(mech, model, *axes, *start)
        x, value, solver = _solve_average(mech, measure, model, nodes, start, False, T_start)
        iters, status = solver_iterations(solver), solver_status(solver)
        ab = x[:2] * _SCALE
        if _limit_violation(mech, grid_tensions(mech, model, *axes, *ab)).any():
            x, value, solver = _solve_average(mech, measure, model, nodes, x, limits=True)
            iters, status = iters + solver_iterations(solver), solver_status(solver)
            ab = x[:2] * _SCALE
        v0 = float(measure_of(T_start, measure) @ w)
        runs.append((tuple(start), (float(ab[0]), float(ab[1])), value, status, iters, v0))
    best = min((r for r in runs if r[3] in ("solved", "acceptable")), key=lambda r: r[2], default=runs[0])
    return DesignResult("average", measure, model, best[1][0], best[1][1], best[2], best[0], best[5],
                        best[3], best[4], round(time.perf_counter() - t, 3), tuple(runs),
                        quadrature=tuple(nodes))


# --- min-max: epigraph + exchange ----------------------------------------------------------------

#: Active poses the epigraph NLP holds (it is built once with this many slots, unused ones off).
CAPACITY = 16


def _check_axes(mech, ns=46, np_=40):
    return np.linspace(0, math.pi / 4, ns), mech.theta_p_max * np.arange(1, np_ + 1) / np_


def _check_grid(mech):
    """The check grid's poses, theta_s fastest (the order of grid_tensions)."""
    s, p = _check_axes(mech)
    P, S = np.meshgrid(p, s, indexing="ij")
    return S.ravel(), P.ravel()


def measure_values(mech, measure, model, ts, tp, a, b) -> np.ndarray:
    """The true measure (max over all four cables for T_max) at numeric poses and design."""
    return measure_of(tensions_at(mech, model, ts, tp, [a], [b])[0], measure)


def _pose_start(mech, model, blk, tp, a, b):
    if model == "linear":
        return np.zeros(0)
    m, h = mech.payload.nominal
    return np.array(blk.start(formulation.group_inputs(mech, tp, m, h, a, b))).ravel()


def _nlp_key(mech: Mechanism, model: str) -> Mechanism:
    """What the design NLPs depend on. On the linear spine the spring's numbers and t0 are
    parameters (the last of p: formulation.physics_values), so every spring and height share one
    compiled NLP (a sweep over a catalogue compiles nothing per spring); radii, bounds and limits
    are their inputs."""
    if model != "linear":          # the elastica's collocation is built for its whole config
        return mech
    return formulation.shared(mech.replace(base_radius=0.0, platform_radius=0.0, limits=Limits(0.0, None),
                                           base_radius_bounds=(0.0, 0.0), platform_radius_bounds=(0.0, 0.0),
                                           spring_bounds=()))


def _physics_p(mech: Mechanism, model: str) -> list[float]:
    """The values of _nlp_key's parameters for mech (none for the elastica)."""
    return formulation.physics_values(mech) if model == "linear" else []


def _physics(p, model):
    """(spring, t0) for formulation.tensions from the tail of p (None, None: mech's own)."""
    return formulation.physics_symbols(p[-formulation.N_PHYSICS:]) if model == "linear" else (None, None)


def _worst_pose_problem(mech, model):
    return _worst_pose_nlp(_nlp_key(mech, model), model)


@functools.lru_cache(maxsize=16)
def _worst_pose_nlp(mech, model):
    """max w . T over one pose (theta_s, theta_p) at fixed (a, b): p = (a, b, w1..w4[, physics]).

    Returns the solver, the tension block and T(x, p): all four tensions at a solution x.
    """
    z = ca.MX.sym("z", 2)
    p = ca.MX.sym("p", 6 + (formulation.N_PHYSICS if model == "linear" else 0))
    m, h = mech.payload.nominal
    spring, t0 = _physics(p, model)
    blk = formulation.tensions(mech, model, z[0], z[1], m, h, p[0], p[1], t0=t0, spring=spring)
    x = ca.vertcat(z, blk.variables)
    # Two variables on the linear spine: the SQP's case. With the elastica's collocation block
    # (equality constrained) CasADi's SQP is not reliable; IPOPT is. Compiling the elastica's
    # version takes ~11 s once (its Hessian; then the disk cache serves it) and halves a min-max
    # elastica design (6 s in CasADi's VM, 3 s compiled, measured).
    solver = _nlp(f"worst_pose_{model}", {"x": x, "p": p, "f": -(ca.dot(blk.T, p[2:6])), "g": blk.equations},
                  "sqp" if model == "linear" else "ipopt")
    return solver, blk, ca.Function("worst_pose_T", [x, p], [blk.T])


def _continuous_max(mech, measure, model, a, b, ts, tp, T_grid, starts=2):
    """The largest measure near the `starts` worst grid poses (local SQP within a grid cell).

    T_grid (K x 4) are the tensions at the grid poses (ts, tp); returns (value, theta_s, theta_p).
    """
    solver, blk, tensions_fn = _worst_pose_problem(mech, model)
    values = measure_of(T_grid, measure)
    best = (float(np.nanmax(values)), float(ts[np.nanargmax(values)]), float(tp[np.nanargmax(values)]))
    dts, dtp = math.pi / 4 / 45, mech.theta_p_max / 40
    n_extra = blk.variables.numel()
    picked = []
    for k in np.argsort(-np.where(np.isnan(values), -np.inf, values)):
        if len(picked) == starts:
            break
        # A start within a grid cell of a better one climbs the same local maximum.
        if any(abs(ts[k] - ts[j]) <= dts * 1.01 and abs(tp[k] - tp[j]) <= dtp * 1.01 for j in picked):
            continue
        picked.append(k)
        w = np.ones(4) if measure == "sum" else np.eye(4)[int(np.nanargmax(T_grid[k]))]
        p = [a, b, *w, *_physics_p(mech, model)]
        x0 = np.concatenate([[ts[k], tp[k]], _pose_start(mech, model, blk, tp[k], a, b)])
        sol = solver(x0=x0, p=p,
                     lbx=np.concatenate([[max(ts[k] - dts, 0.0), max(tp[k] - dtp, 1e-6)], np.full(n_extra, -np.inf)]),
                     ubx=np.concatenate([[min(ts[k] + dts, math.pi / 4), min(tp[k] + dtp, mech.theta_p_max)],
                                         np.full(n_extra, np.inf)]),
                     lbg=0, ubg=0)
        if solver_status(solver) not in ("solved", "acceptable"):
            continue
        x = np.array(sol["x"]).ravel()
        # The linear tensions are explicit in the pose; the elastica's are re-solved by Newton at
        # the found pose, so a loosely converged collocation block cannot report a false maximum.
        v = float(measure_of(np.array(tensions_fn(x, p)).ravel(), measure)) if model == "linear" else \
            float(measure_values(mech, measure, model, [x[0]], [x[1]], a, b)[0])
        if v > best[0]:
            best = (v, float(x[0]), float(x[1]))
    return best


def _epigraph_problem(mech, measure, model, kind, K):
    return _epigraph_nlp(_nlp_key(mech, model), measure, model, kind, K)


@functools.lru_cache(maxsize=32)
def _epigraph_nlp(mech, measure, model, kind, K):
    """min z over (a, b, z) s.t. measure(pose_k) <= z and the limits at K pose slots.

    p = (theta_s[K], theta_p[K][, physics]); a slot is switched off by unbounding its rows (lbg, ubg).
    """
    x = ca.MX.sym("x", 3)
    p = ca.MX.sym("p", 2 * K + (formulation.N_PHYSICS if model == "linear" else 0))
    a, b, z = x[0] * _SCALE, x[1] * _SCALE, x[2]
    m, h = mech.payload.nominal
    spring, t0 = _physics(p, model)
    blk = formulation.tensions(mech, model, p[:K].T, p[K:2 * K].T, m, h, a, b, t0=t0, spring=spring)
    epi = ca.vec(ca.sum1(blk.T) - z) if measure == "sum" else ca.vec(blk.T - z)
    g = ca.vertcat(blk.equations, epi, ca.vec(blk.T))
    solver = _nlp(f"design_minmax_{kind}_{K}", {"x": ca.vertcat(x, blk.variables), "p": p, "f": z, "g": g}, kind)
    return solver, blk, blk.equations.numel(), epi.numel() // K


def _epigraph(mech, measure, model, active, x0, z0):
    """Solve the epigraph over the active poses from (a, b)/_SCALE = x0 and level z0."""
    if len(active) > CAPACITY:
        raise RuntimeError(f"min-max exchange: more than {CAPACITY} active poses")
    # The SQP is fast on the linear spine's three variables; IPOPT takes the elastica's blocks and
    # whatever the SQP fails on (it also diagnoses infeasible limits reliably).
    kinds = ("sqp", "ipopt") if model == "linear" else ("ipopt",)
    for kind in kinds:
        sol, solver = _epigraph_solve(mech, measure, model, kind, active, x0, z0)
        if solver_status(solver) in ("solved", "acceptable"):
            break
    return sol, solver


def _epigraph_solve(mech, measure, model, kind, active, x0, z0):
    n = len(active)
    # A switched-off slot's rows stay in the SQP's QPs, whose cost grows with the cube of their
    # rows (problem.SQP_DEFAULTS): ~15 ms a solve at 16 slots, 0.1-0.7 ms at 2-8. So the linear
    # spine's slots come in powers of two, one NLP (~2 s to compile) each; the elastica's NLP
    # (IPOPT, ~30 s to compile) is built once, at CAPACITY.
    K = min(1 << (n - 1).bit_length(), CAPACITY) if model == "linear" else CAPACITY
    solver, blk, n_eq, per_slot = _epigraph_problem(mech, measure, model, kind, K)
    slots = list(active) + [active[0]] * (K - n)
    ts, tp = (np.array(v) for v in zip(*slots))
    on_epi = np.repeat(np.arange(K) < n, per_slot)
    on_lim = np.repeat(np.arange(K) < n, 4)
    upper = np.inf if mech.limits.tension_max is None else mech.limits.tension_max
    lbg = np.concatenate([np.zeros(n_eq), np.full(per_slot * K, -np.inf),
                          np.where(on_lim, mech.limits.tension_min, -np.inf)])
    ubg = np.concatenate([np.zeros(n_eq), np.where(on_epi, 0.0, np.inf), np.where(on_lim, upper, np.inf)])
    lbx, ubx = _bounds(mech)
    n_extra = blk.variables.numel()
    zeta0 = _pose_start(mech, model, blk, tp, *(np.asarray(x0[:2]) * _SCALE))
    sol = solver(x0=np.concatenate([x0[:2], [z0], zeta0]), p=np.concatenate([ts, tp, _physics_p(mech, model)]),
                 lbx=np.concatenate([lbx, [-np.inf], np.full(n_extra, -np.inf)]),
                 ubx=np.concatenate([ubx, [np.inf], np.full(n_extra, np.inf)]), lbg=lbg, ubg=ubg)
    return sol, solver


def design_minmax(mech, measure, model="linear", starts=PAPER_STARTS, max_rounds=20,
                  prove_max=False) -> DesignResult:
    """Min-max design by the exchange method; with `prove_max` (design() sets it) the maximum at the
    optimum is then proven by interval branch and bound (~1 s; the benchmark times the method alone)."""
    t = time.perf_counter()
    axes = _check_axes(mech)
    cts, ctp = _check_grid(mech)
    runs, details = [], []
    for start in starts:
        active = [(0.0, mech.theta_p_max), (math.pi / 4, mech.theta_p_max)]
        x0 = np.array([*start]) / _SCALE
        z0 = float(np.nanmax(measure_of(grid_tensions(mech, model, *axes, *start), measure)))
        iters, rounds, status = 0, 0, "failed"
        ab, z, worst = tuple(start), z0, (np.nan,)
        checked = (None,)
        for rounds in range(1, max_rounds + 1):
            sol, solver = _epigraph(mech, measure, model, active, x0, z)
            iters += solver_iterations(solver)
            status = solver_status(solver)
            x = np.array(sol["x"]).ravel()
            ab, z = (x[0] * _SCALE, x[1] * _SCALE), float(x[2])
            if ab != checked[0]:     # the same design (often a corner of the box) is checked once
                T = grid_tensions(mech, model, *axes, *ab)
                checked = (ab, measure_of(T, measure), _continuous_max(mech, measure, model, *ab, cts, ctp, T),
                           _limit_violation(mech, T))
            _, vals, worst, violation = checked
            if status not in ("solved", "acceptable") or (
                    worst[0] <= z * (1 + EXCHANGE_RTOL) and not violation.any()):
                break
            new = [(float(cts[k]), float(ctp[k])) for k in np.argsort(-vals)[:2]] + [(worst[1], worst[2])]
            new += [(float(cts[k]), float(ctp[k])) for k in np.argsort(-violation)[:2] if violation[k] > 0]
            fresh = unheld(new, active)
            if not fresh:
                status = HELD_DISPUTE
                break
            active += fresh
            x0 = x[:2]
        else:
            status = f"failed (the exchange did not settle in {max_rounds} rounds)"
        runs.append((tuple(start), (float(ab[0]), float(ab[1])), z, status, iters, z0))
        details.append((tuple(active), worst[0], rounds, z0))
    i = min(range(len(runs)), key=lambda k: runs[k][2] if runs[k][3] in ("solved", "acceptable") else np.inf)
    best, (active, cmax, rounds, z0) = runs[i], details[i]
    seconds = round(time.perf_counter() - t, 3)
    if not prove_max:
        cert = {"proved": False, "reason": "not attempted"}
    elif best[3] not in ("solved", "acceptable"):
        cert = {"proved": False, "reason": f"the epigraph was not solved ({best[3]})"}
    else:
        cert = _max_certificate(mech, measure, model, *best[1], best[2])
    return DesignResult("minmax", measure, model, best[1][0], best[1][1], best[2], best[0], z0, best[3],
                        best[4], seconds, tuple(runs), active, cmax, rounds, max_certificate=cert)


def _max_certificate(mech, measure, model, a, b, z) -> dict:
    """Prove the measure's maximum over the continuous workspace at the design (a, b) is within
    EXCHANGE_RTOL of the epigraph level z (linear spine; interval branch and bound)."""
    if model != "linear" or not getattr(mech, "is_paper_layout", True):
        what = f"the {model}" if model != "linear" else "a layout other than the paper's (SPEC 5)"
        return {"proved": False, "reason": f"no certificate for {what}: its tensions have no closed form"}
    proof = certify.certify_measure_max(mech.replace(base_radius=a, platform_radius=b), measure,
                                        (certify.theta_p_floor(mech.theta_p_max), mech.theta_p_max))
    within = proof.proved and proof.upper <= z * (1 + EXCHANGE_RTOL)
    reason = proof.reason or ("" if within else f"proven bound {proof.upper:.10g} N above z (1 + {EXCHANGE_RTOL:g})")
    return {"proved": bool(within), "upper_bound": proof.upper, "best_point": proof.best_high,
            "boxes": proof.boxes, "seconds": proof.seconds, "reason": reason}


def minmax_objective(mech, measure, model, a, b) -> float:
    """g_max(a, b) on the check grid refined by the continuous search."""
    cts, ctp = _check_grid(mech)
    T = grid_tensions(mech, model, *_check_axes(mech), a, b)
    return _continuous_max(mech, measure, model, a, b, cts, ctp, T)[0]


def scan(mech, objective, measure, model="linear", n=11):
    """g(a, b) on an n x n grid of the design box: (A, B, G) (the paper's path: linear, elastica)."""
    if model not in PAPER_SPINES:
        from .config import InputError
        raise InputError(f"model {model!r}: the scan maps the paper's path ({', '.join(PAPER_SPINES)}); the "
                         f"{model}'s designs take the general one (design.design)")
    A, B = np.meshgrid(np.linspace(*mech.base_radius_bounds, n), np.linspace(*mech.platform_radius_bounds, n),
                       indexing="ij")
    if objective == "average":
        G = average_value(mech, measure, model, A.ravel(), B.ravel()).reshape(A.shape)
    else:
        G = np.array([minmax_objective(mech, measure, model, a, b)
                      for a, b in zip(A.ravel(), B.ravel())]).reshape(A.shape)
    return A, B, G


def near_optimal_region(A, B, G, value, rtol=1e-4) -> dict:
    """The part of a scanned design box within rtol of the optimum value."""
    inside = G <= value * (1 + rtol)
    if not inside.any():
        return {"rtol": rtol, "points": 0}
    return {"rtol": rtol, "points": int(inside.sum()), "of": int(G.size),
            "a_range": [float(A[inside].min()), float(A[inside].max())],
            "b_range": [float(B[inside].min()), float(B[inside].max())]}


# --- any layout (SPEC 5): the general model's tensions embedded per pose ---------------------------
#
# Every quadrature node or active pose carries its own block w of the general model's unknowns --
# zeta for three cables (the square system), (zeta, lambda) for the min-norm distribution (its KKT
# system: grad (sum T^2 / 2 + lambda^T g) = 0, g = 0) -- and that system is an equality
# constraint of the NLP, so the NLP's tensions are exactly the unique or the min-norm ones while
# IPOPT moves (a, b). The radii a, b scale the layout's unit anchors, so with per-cable radius
# lists a design scales both lists (a and b are their means).

#: Nodes (theta_s per period, theta_p) of the general average per measure: T_sum is smooth (8 x 8
#: is converged to ~1e-10), T_max has kinks where the largest tension changes cable, so the
#: trapezoid rule converges as h^2 there (32 nodes: ~1e-4 relative, tests/test_design_general.py).
GENERAL_NODES = {"sum": (8, 8), "max": (32, 8)}
#: The check grid of the general min-max (theta_s per period, theta_p).
GENERAL_CHECK = (36, 10)


def rotation_order(mech: Mechanism) -> int:
    """The largest k such that turning every cable by 2 pi / k maps the layout onto itself.

    T_sum and T_max are symmetric in the cables and the spring is isotropic, so both measures
    have the period 2 pi / k in theta_s.
    """
    n = mech.n_cables
    cab = np.column_stack([np.exp(1j * np.array(mech.cable_angles)), np.exp(1j * np.array(mech.platform_angles))])
    radii = np.column_stack([mech.base_radii_all, mech.platform_radii_all])
    for k in range(n, 1, -1):
        if n % k:
            continue
        turned = cab * np.exp(2j * math.pi / k)
        same = (np.abs(turned[:, None, :] - cab[None, :, :]).max(axis=2) < 1e-9) & \
               (np.abs(radii[:, None, :] - radii[None, :, :]).max(axis=2) <= 1e-12 * radii.max())
        if same.any(axis=1).all():
            return k
    return 1


def general_nodes(mech: Mechanism, ns: int, np_: int):
    """Nodes (theta_s, theta_p, w) of the general average, theta_s fastest.

    theta_s: the periodic trapezoid rule on one period 2 pi / k of the layout (spectral for a
    smooth periodic integrand; Gauss-Legendre would be no better there and would put two nodes
    where the ends of the period meet); theta_p: Gauss-Legendre on [0, theta_p_max].
    """
    s = 2 * math.pi / rotation_order(mech) * np.arange(ns) / ns
    p, wp = gauss_legendre(np_, 0.0, mech.theta_p_max)
    P, S = np.meshgrid(p, s, indexing="ij")
    return S.ravel(), P.ravel(), np.outer(wp, np.full(ns, 1.0 / ns)).ravel()


def general_check_grid(mech: Mechanism, ns: int = GENERAL_CHECK[0], np_: int = GENERAL_CHECK[1]):
    """The min-max check grid over one period in theta_s and (0, theta_p_max], theta_s fastest."""
    s = 2 * math.pi / rotation_order(mech) * np.arange(ns) / ns
    p = mech.theta_p_max * np.arange(1, np_ + 1) / np_
    P, S = np.meshgrid(p, s, indexing="ij")
    return S.ravel(), P.ravel()


def general_kind(mech: Mechanism, model: str, distribution: str | None) -> tuple[str, str]:
    """(distribution, system kind) of a general design, or InputError saying why there is none."""
    from .config import InputError
    chosen = dist.check_distribution(mech, distribution, model)
    if chosen == "centered" and mech.n_cables > 3:
        raise InputError(f"design of {mech.name} with distribution 'centered': a redundant layout is designed "
                         "under min-norm or planar only (their tensions are a Newton system the NLP embeds)")
    return chosen, dist._kind(mech.n_cables, "min-norm" if chosen == "centered" else chosen)


def _pose_q(mech, ts, tp, a, b):
    m, h = mech.payload.nominal
    n = len(ts)
    return np.column_stack([ts, tp, np.full(n, mech.t0), np.full(n, m), np.full(n, h),
                            np.broadcast_to(a, n), np.broadcast_to(b, n)])


def general_tensions(mech: Mechanism, model: str, kind: str, ts, tp, a, b):
    """T (D x K x N) at K poses for D designs by Newton (distribution.newton_rows), NaN where
    unsolved, and the solved blocks w (D*K x nw) that start the NLPs."""
    ts, tp = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (ts, tp))
    a, b = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (a, b))
    D, K = len(a), len(ts)
    q = _pose_q(mech, np.tile(ts, D), np.tile(tp, D), np.repeat(a, K), np.repeat(b, K))
    rows, ok = dist.newton_rows(mech, model, kind, q)
    T = rows.field("T").copy()
    T[~ok | dist.off_branch(rows, q[:, 2])] = np.nan
    # the blocks of the kind's Newton system (a planar zeta reduced, a KKT's multipliers added)
    W = np.array(dist.row_start(mech, model, kind).map(len(q))(rows.zeta.T, q.T)).T
    return T.reshape(D, K, -1), W


@dataclass(frozen=True)
class GeneralProblem:
    """A built general_problem and the layout of its variables x = (a, b [/ _SCALE], levels, blocks)."""
    solver: object
    nw: int               # unknowns per pose block
    n: int                # cables
    n_levels: int         # epigraph levels after (a, b): K (average T_max), 1 (min-max), or 0
    epi_per_slot: int     # epigraph rows per pose block
    K: int
    box: np.ndarray       # bounds of one block (scaled; the multipliers are free)
    fg: ca.Function       # (x, p) -> (f, g) of the NLP


@functools.lru_cache(maxsize=16)
def general_problem(mech: Mechanism, model: str, kind: str, objective: str, measure: str, K: int):
    """The design NLP over (a, b) with K pose blocks; p = (theta_s[K], theta_p[K], w[K], on[K]).

    objective 'average': f = sum_k w_k measure_k (T_max in epigraph form, a level per node);
    'minmax': f = z with measure_k <= z. The tension limits hold at every slot; a slot with
    on_k = 0 (min-max's unused ones) has its epigraph and limit rows switched off by its bounds.
    """
    F, gm = dist.newton_system(mech, model, kind)
    # MX around the per-pose system's map: one block and a loop, built in a fraction of the time
    # that K inlined SX copies (and their Hessian) take, which a single design does not win back.
    Sym = ca.MX
    nw = gm.nz + (gm.ng if kind.endswith("kkt") else 0)
    ab = Sym.sym("ab", 2)
    n_levels = {"average": K if measure == "max" else 0, "minmax": 1}[objective]
    u = Sym.sym("u", n_levels)
    W = Sym.sym("W", nw, K)
    p = Sym.sym("p", 4 * K)
    ts, tp, wk = p[:K].T, p[K:2 * K].T, p[2 * K:3 * K]
    m, h = mech.payload.nominal
    ones = ca.DM.ones(1, K)
    Q = ca.vertcat(ts, tp, mech.t0 * ones, m * ones, h * ones, ab[0] * _SCALE * ones, ab[1] * _SCALE * ones)
    eqs = ca.vec(F.map(K)(W, Q))
    T = W[gm.t_slice, :] * gm.tension_scale()          # N x K, newtons
    if objective == "average":
        if measure == "sum":
            f, epi = ca.dot(wk, ca.sum1(T).T), Sym(0, 1)
        else:
            f, epi = ca.dot(wk, u), ca.vec(ca.repmat(u.T, gm.n, 1) - T)
    else:
        f = u[0]
        epi = ca.vec(u[0] - ca.sum1(T)) if measure == "sum" else ca.vec(u[0] - T)
    x = ca.vertcat(ab, u, ca.vec(W))
    g = ca.vertcat(eqs, epi, ca.vec(T))
    name = f"design_general_{mech.n_cables}_{model}_{kind}_{objective}_{measure}_{K}"
    # In the VM: compiling the Hessian of the embedded blocks (the KKT system's third derivatives
    # for min-norm) takes 5-30 s, a whole design in the VM 1-4 s.
    solver = _nlp(name, {"x": x, "p": p, "f": f, "g": g}, "ipopt", jit=False)
    box = np.full(nw, np.inf)
    box[:gm.nz] = dist.BOX["other"]
    if kind.startswith("planar_"):
        box[0] = dist.BOX["offset"]                     # s0 (the planar zeta's first entry)
    else:
        box[:3] = dist.BOX["offset"], dist.BOX["offset"], dist.BOX["twist"]
    return GeneralProblem(solver, nw, gm.n, n_levels, epi.numel() // K, K, box,
                          ca.Function(f"{name}_fg", [x, p], [f, g]))


def _general_solve(mech, prob: GeneralProblem, ts, tp, wk, on, x0):
    """One IPOPT solve of a general_problem; returns (x, f, status, iterations)."""
    K = prob.K
    upper = np.inf if mech.limits.tension_max is None else mech.limits.tension_max
    on_rows = np.repeat(on > 0, prob.n)
    epi_on = np.repeat(on > 0, prob.epi_per_slot)
    lbg = np.concatenate([np.zeros(K * prob.nw), np.where(epi_on, 0.0, -np.inf),
                          np.where(on_rows, mech.limits.tension_min, -np.inf)])
    ubg = np.concatenate([np.zeros(K * prob.nw), np.full(len(epi_on), np.inf), np.where(on_rows, upper, np.inf)])
    lbx, ubx = _bounds(mech)
    free = np.full(prob.n_levels, np.inf)
    box = np.tile(prob.box, K)
    sol = prob.solver(x0=x0, p=np.concatenate([ts, tp, wk, on]), lbx=np.concatenate([lbx, -free, -box]),
                      ubx=np.concatenate([ubx, free, box]), lbg=lbg, ubg=ubg)
    return np.array(sol["x"]).ravel(), float(sol["f"]), solver_status(prob.solver), solver_iterations(prob.solver)


def _general_x0(prob, ab, levels, w):
    return np.concatenate([np.asarray(ab) / _SCALE, levels, np.clip(w, -prob.box, prob.box).ravel()])


def general_average_value(mech, measure, model, kind, a, b, nodes=None) -> np.ndarray:
    """g_ave at designs (a[d], b[d]) by Newton at the quadrature nodes (default GENERAL_NODES[measure];
    NaN where a node is unsolved)."""
    ts, tp, w = general_nodes(mech, *(GENERAL_NODES[measure] if nodes is None else nodes))
    T, _ = general_tensions(mech, model, kind, ts, tp, a, b)
    return measure_of(T, measure) @ w


def general_design_average(mech, measure, model, kind, starts, nodes=None) -> list:
    """Runs (start, (a, b), value, status, iterations, start value) of the general average."""
    nodes = GENERAL_NODES[measure] if nodes is None else nodes
    ts, tp, w = general_nodes(mech, *nodes)
    K = len(ts)
    prob = general_problem(mech, model, kind, "average", measure, K)
    runs = []
    for start in starts:
        T, W = general_tensions(mech, model, kind, ts, tp, [start[0]], [start[1]])
        v0 = float(measure_of(T[0], measure) @ w)
        if not np.isfinite(v0):
            runs.append((tuple(start), tuple(start), v0, "failed (a node is unsolved at the start)", 0, v0))
            continue
        levels = T[0].max(axis=1) if prob.n_levels else np.zeros(0)
        x, value, status, iters = _general_solve(mech, prob, ts, tp, w, np.ones(K),
                                                 _general_x0(prob, start, levels, W))
        ab = (float(x[0] * _SCALE), float(x[1] * _SCALE))
        status = _newton_agrees(mech, measure, model, kind, ab, value, status, nodes)
        runs.append((tuple(start), ab, value, status, iters, v0))
    return runs


def _newton_agrees(mech, measure, model, kind, ab, value, status, nodes) -> str:
    """The NLP's status, or a failure where Newton's tensions at its design disagree with its value
    (the embedded blocks must be the unique or min-norm tensions, not another root)."""
    if status not in ("solved", "acceptable"):
        return status
    check = float(general_average_value(mech, measure, model, kind, [ab[0]], [ab[1]], nodes)[0])
    if not abs(check - value) <= 1e-7 * abs(value):
        return f"failed (Newton's value {check:.10g} N at the NLP's design differs from its {value:.10g} N)"
    return status


@functools.lru_cache(maxsize=16)
def _general_worst_pose(mech, model, kind):
    """max c . T over one pose (theta_s, theta_p) and its block at fixed (a, b): p = (a, b, c[N])."""
    F, gm = dist.newton_system(mech, model, kind)
    Sym = ca.SX if model == "linear" else ca.MX
    nw = gm.nz + (gm.ng if kind.endswith("kkt") else 0)
    x = Sym.sym("x", 2 + nw)
    p = Sym.sym("p", 2 + gm.n)
    m, h = mech.payload.nominal
    q = ca.vertcat(x[0], x[1], mech.t0, m, h, p[0], p[1])
    T = x[2 + gm.t_slice.start:2 + gm.t_slice.stop] * gm.tension_scale()
    return nlp_solver(f"design_worst_{mech.n_cables}_{model}_{kind}", {"x": x, "p": p, "f": -ca.dot(T, p[2:]),
                      "g": F(x[2:], q)}, "ipopt", _OPTS, jit=False), nw


def _general_worst(mech, measure, model, kind, a, b, cts, ctp, T, W, cell, starts=2):
    """The largest measure near the `starts` worst check poses: a local IPOPT search within a
    check cell, its value re-solved by Newton at the found pose. Returns (value, theta_s, theta_p)."""
    solver, nw = _general_worst_pose(mech, model, kind)
    values = measure_of(T, measure)
    k0 = int(np.nanargmax(values))
    best = (float(values[k0]), float(cts[k0]), float(ctp[k0]))
    dts, dtp = cell
    for k in np.argsort(-np.where(np.isnan(values), -np.inf, values))[:starts]:
        c = np.ones(T.shape[1]) if measure == "sum" else np.eye(T.shape[1])[int(np.nanargmax(T[k]))]
        sol = solver(x0=np.r_[cts[k], ctp[k], W[k]], p=np.r_[a, b, c],
                     lbx=np.r_[cts[k] - dts, max(ctp[k] - dtp, 1e-6), np.full(nw, -np.inf)],
                     ubx=np.r_[cts[k] + dts, min(ctp[k] + dtp, mech.theta_p_max), np.full(nw, np.inf)],
                     lbg=0, ubg=0)
        if solver_status(solver) not in ("solved", "acceptable"):
            continue
        x = np.array(sol["x"]).ravel()
        Tn, _ = general_tensions(mech, model, kind, [x[0]], [x[1]], [a], [b])
        v = float(measure_of(Tn[0, 0], measure))
        if v > best[0]:
            best = (v, float(x[0]), float(x[1]))
    return best


def general_minmax_value(mech, measure, model, kind, a, b) -> float:
    """g_max(a, b): the check grid refined by the local search."""
    cts, ctp = general_check_grid(mech)
    T, W = general_tensions(mech, model, kind, cts, ctp, [a], [b])
    return _general_worst(mech, measure, model, kind, a, b, cts, ctp, T[0], W, _cell(mech))[0]


def _cell(mech):
    ns, np_ = GENERAL_CHECK
    return 2 * math.pi / rotation_order(mech) / ns, mech.theta_p_max / np_


def general_design_minmax(mech, measure, model, kind, starts, max_rounds=20):
    """Runs and details (active poses, local-search maximum, rounds) of the general min-max."""
    cts, ctp = general_check_grid(mech)
    period = 2 * math.pi / rotation_order(mech)
    prob = general_problem(mech, model, kind, "minmax", measure, CAPACITY)
    runs, details = [], []
    for start in starts:
        active = [(0.0, mech.theta_p_max), (period / 2, mech.theta_p_max)]
        T, W = general_tensions(mech, model, kind, cts, ctp, [start[0]], [start[1]])
        z0 = float(np.nanmax(measure_of(T[0], measure)))
        ab, z, worst, rounds, status, iters = tuple(start), z0, (np.nan, 0.0, 0.0), 0, "failed", 0
        for rounds in range(1, max_rounds + 1):
            if len(active) > CAPACITY:
                status = f"failed (more than {CAPACITY} active poses)"
                break
            slots = active + [active[0]] * (CAPACITY - len(active))
            ats, atp = (np.array(v) for v in zip(*slots))
            Ta, Wa = general_tensions(mech, model, kind, ats, atp, [ab[0]], [ab[1]])
            if not np.isfinite(Ta).all():
                status = "failed (an active pose is unsolved)"
                break
            on = (np.arange(CAPACITY) < len(active)).astype(float)
            level = max(z, float(np.max(measure_of(Ta[0], measure))))
            x, z, status, it = _general_solve(mech, prob, ats, atp, np.zeros(CAPACITY), on,
                                              _general_x0(prob, ab, [level], Wa))
            iters += it
            if status not in ("solved", "acceptable"):
                break
            ab = (float(x[0] * _SCALE), float(x[1] * _SCALE))
            T, W = general_tensions(mech, model, kind, cts, ctp, [ab[0]], [ab[1]])
            vals, violation = measure_of(T[0], measure), _limit_violation(mech, T[0])
            worst = _general_worst(mech, measure, model, kind, *ab, cts, ctp, T[0], W, _cell(mech))
            if worst[0] <= z * (1 + EXCHANGE_RTOL) and not violation.any():
                break
            new = [(float(cts[k]), float(ctp[k])) for k in np.argsort(-vals)[:2]] + [(worst[1] % period, worst[2])]
            new += [(float(cts[k]), float(ctp[k])) for k in np.argsort(-violation)[:2] if violation[k] > 0]
            fresh = unheld(new, active)
            if not fresh:
                status = HELD_DISPUTE
                break
            active += fresh
        else:
            status = f"failed (the exchange did not settle in {max_rounds} rounds)"
        runs.append((tuple(start), ab, z, status, iters, z0))
        details.append((tuple(active), worst[0], rounds))
    return runs, details


def general_scan(mech, objective, measure, model, kind, n):
    """g(a, b) on an n x n grid of the design box (A, B, G) for the general model."""
    A, B = np.meshgrid(np.linspace(*mech.base_radius_bounds, n), np.linspace(*mech.platform_radius_bounds, n),
                       indexing="ij")
    if objective == "average":
        G = general_average_value(mech, measure, model, kind, A.ravel(), B.ravel())
    else:
        G = np.array([general_minmax_value(mech, measure, model, kind, a, b) for a, b in zip(A.ravel(), B.ravel())])
    return A, B, G.reshape(A.shape)


def design_general(mech, objective, measure, model, distribution, starts, scan_points) -> DesignResult:
    """design() for any layout (SPEC 5); see the section comment above."""
    t = time.perf_counter()
    chosen, kind = general_kind(mech, model, distribution)
    A, B, G = general_scan(mech, objective, measure, model, kind, scan_points)
    k = np.unravel_index(np.nanargmin(np.where(np.isnan(G), np.inf, G)), G.shape)
    all_starts = tuple(starts) + ((float(A[k]), float(B[k])),)
    if objective == "average":
        runs = general_design_average(mech, measure, model, kind, all_starts)
        details = [((), None, 0)] * len(runs)
    else:
        runs, details = general_design_minmax(mech, measure, model, kind, all_starts)
    good = [i for i, r in enumerate(runs) if r[3] in ("solved", "acceptable")]
    i = min(good, key=lambda j: runs[j][2]) if good else 0
    best, (active, cmax, rounds) = runs[i], details[i]
    cert = {} if objective == "average" else {
        "proved": False, "reason": "no certificate for the general model (SPEC 5): its tensions have no closed form"}
    return DesignResult(objective, measure, model, best[1][0], best[1][1], best[2], best[0], best[5], best[3],
                        best[4], round(time.perf_counter() - t, 3), tuple(runs), active, cmax, rounds,
                        near_optimal_region(A, B, G, best[2]) if good else {},
                        GENERAL_NODES[measure] if objective == "average" else GENERAL_CHECK, (A, B, G), cert,
                        distribution=chosen, rotation_order=rotation_order(mech))


def design(mech: Mechanism, objective: str, measure: str, model: str = "linear",
           distribution: str | None = None, starts=PAPER_STARTS, scan_points: int = 11) -> DesignResult:
    """Optimal (a, b) for an objective ('average'|'minmax') and measure ('sum'|'max').

    The paper's layout under its planar distribution takes the paper's path (SPEC 2, the
    module docstring); any other layout, distribution or the rod the general one (SPEC 5,
    design_general), where with per-cable radius lists a and b scale both lists (their means).
    """
    from .config import InputError
    from .statics import uses_general
    if objective not in OBJECTIVES:
        raise InputError(f"objective {objective!r}: expected one of {', '.join(OBJECTIVES)}")
    if measure not in MEASURES:
        raise InputError(f"measure {measure!r}: expected one of {', '.join(MEASURES)}")
    if uses_general(mech, model, distribution):
        res = design_general(mech, objective, measure, model, distribution, starts,
                             scan_points if objective == "average" else 6)
        return _with_limits(res, limits_at(mech, model, distribution, res.a, res.b))
    # Some objectives are flat along long valleys: add the best point of a coarse scan as a start.
    A, B, G = scan(mech, objective, measure, model, scan_points if objective == "average" else 6)
    k = np.unravel_index(np.argmin(G), G.shape)
    all_starts = tuple(starts) + ((float(A[k]), float(B[k])),)
    if objective == "average":
        res = design_average(mech, measure, model, all_starts)
    else:
        res = design_minmax(mech, measure, model, all_starts, prove_max=True)
    if objective == "average":
        A, B, G = scan(mech, objective, measure, model, 41)
    region = near_optimal_region(A, B, G, res.value)
    return _with_limits(dataclasses.replace(res, near_optimal=region, scanned=(A, B, G)),
                        limits_at(mech, model, distribution, res.a, res.b))


def _with_limits(res: DesignResult, margins: dict) -> DesignResult:
    """The result with its limits; a solved design that breaks a limit of the spring or the cables
    (which the radii-only design does not constrain) is reported as such, not as solved."""
    failing = margins.get("binding_limits") or []
    status = res.status
    if failing and status in ("solved", "acceptable"):
        status = (f"limits fail at the optimum: {', '.join(failing)} (the radii-only design constrains the "
                  "tensions only; bound a spring variable in design: to co-design under every limit)")
    return dataclasses.replace(res, limit_margins=margins, status=status)


#: (NS, NP) of the grid over the whole workspace (theta_s in [0, 2 pi)) on which a design's limits
#: of the spring and the cables are reported, at the nominal payload.
LIMITS_GRID = (36, 10)


def limits_at(mech: Mechanism, model: str, distribution: str | None, a: float, b: float) -> dict:
    """limits.summary at the design (a, b) over LIMITS_GRID (issue 14); {} where a is not finite."""
    from . import limits
    from .statics import solve_grid
    from .workspace import grid_angles
    if not (math.isfinite(a) and math.isfinite(b)):
        return {}
    at = mech.with_radii(a, b)
    ts, tp = grid_angles(*LIMITS_GRID, mech.theta_p_max)
    sols = solve_grid(at, ts, tp, model=model, distribution=distribution)
    return {**limits.summary(sols.margins, sols.success), "grid": list(LIMITS_GRID),
            "payload": "nominal"}


#: Points per side of the objective surface drawn in reports.
SURFACE_POINTS = {"average": 41, "minmax": 11}


def surface(res: DesignResult, mech: Mechanism, n: int | None = None):
    """The (A, B, G) surface of a result's objective, reusing the scan `design` already made."""
    n = SURFACE_POINTS[res.objective] if n is None else n
    if res.scanned is not None and res.scanned[0].shape == (n, n):
        return res.scanned
    if res.distribution is not None:
        return general_scan(mech, res.objective, res.measure, res.model,
                            general_kind(mech, res.model, res.distribution)[1], n)
    return scan(mech, res.objective, res.measure, res.model, n)


#: The paper's Tables 2 (average) and 3 (min-max): (start value, (a*, b*), stop value, steps).
PAPER_TABLES = {
    ("average", "sum", (0.05, 0.06)): (70.0967, (0.0333, 0.03), 69.2773, 5),
    ("average", "sum", (0.06, 0.05)): (70.0967, (0.0333, 0.03), 69.2773, 7),
    ("average", "max", (0.05, 0.06)): (17.5242, (0.0333, 0.03), 17.3193, 7),
    ("average", "max", (0.06, 0.05)): (17.3932, (0.0333, 0.03), 17.3193, 6),
    ("minmax", "sum", (0.05, 0.06)): (72.6832, (0.0392, 0.03), 70.8045, 7),
    ("minmax", "sum", (0.06, 0.05)): (71.0266, (0.0392, 0.03), 70.8045, 7),
    ("minmax", "max", (0.05, 0.06)): (25.6046, (0.08, 0.0747), 23.2142, 9),
    ("minmax", "max", (0.06, 0.05)): (25.0912, (0.08, 0.0747), 23.2142, 9),
}

DIFFERENCES = """\
Why our numbers differ from the paper's (SPEC 3, checked independently):

* **beta0.** The paper prints beta0 = 0.2321 N m^2; its own Table 1 with its own formula gives
  0.2382 N m^2, which neckopt uses (a config may override it with `spring.flexural_rigidity`).
* **The tables do not follow from the paper's own equations.** Our tensions satisfy all six balance
  components to ~1e-14 N; at the start points they give an average T_sum of about 69.2-69.4 N
  where the paper prints 70.0967 for both starts, and an average T_max of about 19.8 N where it
  prints 17.5242 = 70.0967 / 4 (a hint that the original code divided T_sum by four instead of
  taking the largest tension). The paper's average-T_max optimum (0.0333, 0.03) is its
  average-T_sum optimum again, consistent with that bug.
* **Flat objectives.** Min-average T_sum varies by about 0.01 % along a long valley close to the
  diagonal a = b, from about (0.031, 0.030) to (0.080, 0.079) m (see the near-optimal region and
  the surface figure): a local method stops at either end depending on its start, which is why
  neckopt adds the best point of a coarse scan of the box to the starts.
* **Quadrature and the max.** We integrate exactly-reduced (90-degree and mirror symmetry) smooth
  integrands by Gauss-Legendre (converged to ~1e-15) and confirm min-max values by a continuous
  local search (and, on the linear spine, prove them by interval branch and bound), where the
  paper used adaptive Simpson and a discrete grid.
* **g.** We use g = 9.81 m/s^2; the paper does not state it.
"""


def design_files(res: DesignResult, mech: Mechanism, surface=None) -> dict:
    """summary.json, report.md and (with a scanned surface) surface.png of a design result."""
    from . import figures
    from .report import design_record, markdown_table, to_json
    files = {"summary.json": to_json(design_record(res))}
    name = f"{'min-average' if res.objective == 'average' else 'min-max'} T_{res.measure}"
    rows = [[f"({s[0]:g}, {s[1]:g})", f"{v0:.6f}", f"({ab[0]:.5f}, {ab[1]:.5f})", f"{v:.6f}", st, it]
            for s, ab, v, st, it, v0 in res.starts]
    how = "" if res.distribution is None else f", {res.distribution} distribution"
    text = [f"# Design: {name} ({res.model} model{how}), {mech.name}", "",
            f"Optimum **a\\* = {res.a:.6f} m, b\\* = {res.b:.6f} m**, value **{res.value:.6f} N** "
            f"(status {res.status}, {res.iterations} IPOPT iterations, {res.seconds:.2f} s).", ""]
    if res.objective == "minmax":
        cert = res.max_certificate
        proof = (f" Proven by interval branch and bound: the maximum over the continuous workspace is at most "
                 f"{cert['upper_bound']:.8f} N ({cert['boxes']} boxes)." if cert.get("proved") else
                 f" No proof of it ({cert.get('reason', '')}).")
        text += [f"Maximum over the continuous workspace, confirmed by local search: {res.certified_max:.8f} N after "
                 f"{res.exchange_rounds} exchange round(s).{proof} Active poses (θs, θp) in degrees: "
                 + ", ".join(f"({math.degrees(p[0]):.2f}, {math.degrees(p[1]):.2f})" for p in res.active_poses), ""]
    elif res.distribution is None:
        text += [f"Quadrature: {res.quadrature[0]} x {res.quadrature[1]} Gauss–Legendre nodes on the "
                 "symmetry-reduced workspace θs ∈ [0, π/4], θp ∈ [0, θp_max].", ""]
    else:
        text += [f"Quadrature: {res.quadrature[0]} trapezoid nodes on θs ∈ [0, {360 / res.rotation_order:g}°) "
                 f"(the layout turns onto itself by that angle) x {res.quadrature[1]} Gauss–Legendre nodes "
                 "on θp ∈ [0, θp_max].", ""]
    if res.distribution is not None and (mech.base_radii is not None or mech.platform_radii is not None):
        text += ["The config's per-cable radii are scaled together: a and b are the means of the lists.", ""]
    reg = res.near_optimal
    if reg.get("points"):
        text += [f"Designs within {100 * reg['rtol']:.2g} % of the optimum on the scanned grid: "
                 f"{reg['points']} of {reg['of']}, a ∈ [{reg['a_range'][0]:.4f}, {reg['a_range'][1]:.4f}] m, "
                 f"b ∈ [{reg['b_range'][0]:.4f}, {reg['b_range'][1]:.4f}] m.", ""]
    text += ["## Starts", "", markdown_table(["start (a, b) [m]", "start value [N]", "final (a, b) [m]",
                                              "stop value [N]", "status", "iterations"], rows), ""]
    paper = [(k[2], v) for k, v in PAPER_TABLES.items() if k[:2] == (res.objective, res.measure)]
    if paper and res.model == "linear" and res.distribution is None:
        prow = []
        for start, (v0, ab, v, steps) in paper:
            ours = next((r for r in res.starts if np.allclose(r[0], start)), None)
            if ours is not None:
                prow.append([f"({start[0]:g}, {start[1]:g})", f"{v0:g} / {ours[5]:.4f}",
                             f"({ab[0]:g}, {ab[1]:g}) / ({ours[1][0]:.4f}, {ours[1][1]:.4f})",
                             f"{v:g} / {ours[2]:.4f}", f"{steps} / {ours[4]}"])
        if prow:
            text += ["## The paper beside ours (paper / neckopt)", "",
                     markdown_table(["start", "start value", "final (a*, b*)", "stop value", "steps"], prow), "",
                     DIFFERENCES, ""]
    if surface is not None:
        A, B, G = surface
        files["surface.png"] = figures.objective_surface(A, B, G, (res.a, res.b), f"{name}: g(a, b)",
                                                         f"g [N] ({name})")
        text += ["![objective surface](surface.png)", ""]
    text += [f"Config `{mech.source}`, hash `{mech.digest}`.", ""]
    files["report.md"] = "\n".join(text)
    return files


def run_design_study(study, mech: Mechanism, quiet: bool = False, failures: list[str] | None = None) -> list:
    """Run a design study (objective and measure validated by load_study) and write its folder;
    a design that did not succeed is still written, and a one-line reason goes to `failures`."""
    from .report import write_files
    from .result import SUCCESS
    objective, measure = study.setting("objective"), study.setting("measure")
    start, listed = study.setting("start"), study.setting("starts")
    starts = tuple(map(tuple, listed)) if listed is not None else (
        (tuple(start),) if start is not None else PAPER_STARTS)
    res = design(mech, objective, measure, study.model, study.setting("distribution"), starts=starts)
    n = study.setting("surface_grid")
    write_files(study.output, design_files(res, mech, surface(res, mech, None if n is None else int(n))))
    if failures is not None and res.status not in SUCCESS:
        failures.append(f"{study.source}: design {objective}/{measure}: {res.status}")
    return [study.output]
