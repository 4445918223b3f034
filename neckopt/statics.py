"""Combined inverse position and statics (paper section 3): s0, F1, F2, M, cable lengths, tensions.

Methods:
* linear / closed-form: (23)-(25) with the cancellation-free root of (25); tensions from the
  z force and the omega moment (never through the division of (14)-(15)). Batched.
* linear / ipopt and elastica / ipopt: the full-space square system (problem.py), one pose per
  IPOPT call, warm-started along a batch.
* elastica / newton: the theta_s-independent in-plane system with the collocated (18), solved by
  Newton from the linear solution, batched over the distinct (theta_p, t0, payload).
Every pose is checked against all six components of (1)-(2).
"""
from __future__ import annotations

import functools
import math
from typing import Callable

import casadi as ca
import numpy as np

from . import kernels, spring
from .config import InputError, Mechanism
from .model import build_elastica, build_model
from .problem import square_problem
from .result import STATUSES, Solution, Solutions

MODELS = ("linear", "elastica")
METHODS = {"linear": ("closed-form", "ipopt"), "elastica": ("ipopt", "newton")}
DEFAULT_METHOD = {"linear": "closed-form", "elastica": "ipopt"}
#: The batched method of each model, for grids.
BATCH_METHOD = {"linear": "closed-form", "elastica": "newton"}

#: A pose is "solved" when its balance residual is below RESIDUAL_RTOL * (F2 + m g) (N, N m).
RESIDUAL_RTOL = 1e-10

#: An elastica pose is "solved" only if |(18)| between the collocation nodes is below
#: SPINE_RTOL * F2 t0 (N m); at the prototype and 20 deg it is ~1e-10 of that scale.
SPINE_RTOL = 1e-6

#: Fixed-width strings (not objects): grids of 10^5 statuses stay cheap. Batched paths pass
#: int8 codes into STATUSES instead.
STATUS_DTYPE = "<U14"
CODE = {name: np.int8(i) for i, name in enumerate(STATUSES)}
_STATUS_NAMES = np.array(STATUSES, dtype=STATUS_DTYPE)

_IPOPT_STATUS = {"Solve_Succeeded": "solved", "Solved_To_Acceptable_Level": "acceptable",
                 "Infeasible_Problem_Detected": "no_equilibrium"}


def resolve_method(model: str, method: str | None) -> str:
    """The method to use, or ValueError naming what is allowed."""
    if model not in MODELS:
        raise InputError(f"model {model!r}: expected one of {', '.join(MODELS)}")
    method = DEFAULT_METHOD[model] if method is None else method
    if method not in METHODS[model]:
        raise InputError(f"method {method!r} for model {model!r}: expected one of "
                         f"{', '.join(METHODS[model])}" + (" (the elastica has no closed form)"
                                                           if model == "elastica" else ""))
    return method


def check_pose(mech: Mechanism, theta_p: np.ndarray, t0: np.ndarray) -> None:
    """Reject poses outside the model's domain (ValueError with the offending value)."""
    bad = ~((theta_p >= 0) & (theta_p < math.pi / 2))
    if bad.any():
        raise InputError(f"theta_p = {math.degrees(theta_p[bad][0]):g} deg: expected 0 <= theta_p < 90 deg")
    bad = ~((t0 > 0) & (t0 < mech.spring.free_length))
    if bad.any():
        raise InputError(f"t0 = {t0[bad][0]:g} m: expected 0 < t0 < free_length = "
                         f"{mech.spring.free_length:g} m (a compressed spring)")


def _columns(values) -> list[ca.DM]:
    return [ca.DM(np.atleast_1d(v).astype(float)).T for v in values]


def _rows(dm) -> np.ndarray:
    return np.array(dm, dtype=float)


def _per_pose(dm, n: int) -> np.ndarray:
    """A mapped 1 x 4 output (1 x 4n) as an n x 4 array."""
    return np.array(dm, dtype=float).reshape(n, -1)


def solve_poses(mech: Mechanism, theta_s, theta_p, t0=None, *, model: str = "linear",
                method: str | None = None, mass=None, com_height=None,
                progress: Callable[[int, int], None] | None = None) -> Solutions:
    """Solve a batch of poses (radians, metres; arrays broadcast together)."""
    method = resolve_method(model, method)
    m_nom, h_nom = mech.payload.nominal
    arrays = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in (
        theta_s, theta_p, mech.t0 if t0 is None else t0,
        m_nom if mass is None else mass, h_nom if com_height is None else com_height)))
    ts, tp, t0s, ms, hs = (np.ravel(a).copy() for a in arrays)
    check_pose(mech, tp, t0s)
    if method == "ipopt":
        fields = _solve_ipopt(mech, model, ts, tp, t0s, ms, hs, progress)
    else:
        fields = _solve_inplane(mech, model, ts, tp, t0s, ms, hs)
    return _finish(mech, model, method, ts, tp, t0s, ms, hs, **fields)


def solve(mech: Mechanism, theta_s: float, theta_p: float, t0: float | None = None, *,
          model: str = "linear", method: str | None = None, mass: float | None = None,
          com_height: float | None = None) -> Solution:
    """Solve one pose (radians, metres). The payload defaults to the config's nominal one."""
    return solve_poses(mech, theta_s, theta_p, t0, model=model, method=method,
                       mass=mass, com_height=com_height)[0]


def _solve_inplane(mech, model, ts, tp, t0s, ms, hs) -> dict:
    """Batched paths: in-plane unknowns once per distinct (theta_p, t0, m, h), tensions per pose."""
    keys, inverse = np.unique(np.column_stack([tp, t0s, ms, hs]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    sol, status_u = _inplane_keys(mech, model, keys)
    T, l, residual = kernels.poses(mech, ts, tp, t0s, ms, hs, sol[inverse])
    n = len(ts)
    return dict(s0=sol[inverse, 0], F1=sol[inverse, 1], M=sol[inverse, 2], T=T, l=l,
                status=status_u[inverse], spine_residual=sol[inverse, 6], iterations=np.zeros(n, dtype=int),
                messages=("",) * n, residual=residual)


def _inplane_keys(mech, model, keys):
    """Compiled in-plane solve of keys (K x 4: theta_p, t0, m, h) at the config's radii."""
    q = np.column_stack([keys, np.full(len(keys), mech.base_radius), np.full(len(keys), mech.platform_radius)])
    return solve_keys(mech, model, q)


def solve_keys(mech, model, q, tol=None):
    """In-plane solves of q (K x 6: theta_p, t0, m, h, a, b): K x 7 (s0, F1, M, S, delta, equation
    residual, spine residual) and an int8 status per key.

    The elastica's Newton is accepted where its equation residual is within `tol` (N; default
    100 RESIDUAL_RTOL (F2 + m g)) and s0 is on the physical branch; elsewhere it is continued in theta_p.
    """
    sol = kernels.inplane(mech, model, q)
    status = np.full(len(q), CODE["solved"], dtype=np.int8)
    if model == "linear":
        status[sol[:, 5] < 0] = CODE["no_equilibrium"]
        return sol, status
    tol = RESIDUAL_RTOL * 100 * _load_scale(mech, q[:, 1], q[:, 2]) if tol is None else tol

    def lost():
        return ~(sol[:, 5] <= tol) | ((sol[:, 0] < 0) & (q[:, 0] > 0))
    for k in np.flatnonzero(lost()):
        sol[k] = _continuation(mech, q[k])
    status[lost()] = CODE["failed"]
    return sol, status


#: Steps of the continuation in theta_p for elastica solves that Newton from the linear guess loses.
CONTINUATION_STEPS = 16


def _continuation(mech, q):
    """The elastica in-plane solve at q by continuation in theta_p from the straight spring, each
    Newton solve started from the previous one (where the linear model is no longer a good guess)."""
    em = build_elastica(mech)
    rf = _continuation_rootfinder(mech)
    zeta = np.array(em.start(np.r_[0.0, q[1:]])).ravel()
    for theta_p in np.linspace(0.0, q[0], CONTINUATION_STEPS + 1)[1:]:
        zeta = np.array(rf(zeta, np.r_[theta_p, q[1:]])).ravel()
    z = zeta * em.scale
    r = float(np.abs(np.array(em.equations(zeta, q))).max()) * float(spring.compression_load(mech.spring, mech.t0))
    off = float(em.offnode(q[0], q[1], z[0], z[1], z[2], z[5:]))
    return np.r_[z[:5], r, off]


@functools.lru_cache(maxsize=8)
def _continuation_rootfinder(mech):
    return ca.rootfinder("elastica_continuation", "newton", build_elastica(mech).equations,
                         {"abstol": 1e-13, "max_iter": 50, "error_on_fail": False})


def solve_grid(mech: Mechanism, theta_s, theta_p, t0: float | None = None, *, model: str = "linear",
               mass: float | None = None, com_height: float | None = None) -> Solutions:
    """The tensor grid theta_s x theta_p (radians; theta_s fastest in the result), batched.

    s0, F1 and M are solved once per theta_p; the tensions and the six-component residual of every
    pose come from one compiled kernel.
    """
    resolve_method(model, None)
    m_nom, h_nom = mech.payload.nominal
    t0 = mech.t0 if t0 is None else float(t0)
    m = m_nom if mass is None else float(mass)
    h = h_nom if com_height is None else float(com_height)
    ts1, tp1 = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (theta_s, theta_p))
    check_pose(mech, tp1, np.array([t0]))
    keys = np.column_stack([tp1, np.full(len(tp1), t0), np.full(len(tp1), m), np.full(len(tp1), h)])
    sol, status_p = _inplane_keys(mech, model, keys)
    T, l, residual = kernels.grid(mech, ts1, tp1, sol, t0, m, h)
    ns, np_ = len(ts1), len(tp1)
    rep = np.repeat(np.arange(np_), ns)
    n = ns * np_
    ts, tp = np.tile(ts1, np_), tp1[rep]
    return _finish(mech, model, BATCH_METHOD[model], ts, tp, np.full(n, t0), np.full(n, m), np.full(n, h),
                   s0=sol[rep, 0], F1=sol[rep, 1], M=sol[rep, 2], T=T.reshape(n, 4), l=l.reshape(n, 4),
                   status=status_p[rep], spine_residual=sol[rep, 6], iterations=np.zeros(n, dtype=int),
                   messages=("",) * n, residual=residual.ravel())


def _load_scale(mech, t0, mass):
    return np.maximum(1.0, spring.compression_load(mech.spring, t0) + np.asarray(mass) * mech.gravity)


def _solve_ipopt(mech, model, ts, tp, t0s, ms, hs, progress) -> dict:
    """One IPOPT call per pose; each starts from the previous converged pose."""
    prob = square_problem(mech, model)
    a, b = mech.base_radius, mech.platform_radius
    n = len(ts)
    X = np.full((n, 7 + prob.n_extra), np.nan)
    status = np.full(n, "failed", dtype=STATUS_DTYPE)
    iters = np.zeros(n, dtype=int)
    messages = []
    if model == "elastica":
        # The elastica starts from the linear model's solution and profile (20).
        lin = _solve_inplane(mech, "linear", ts, tp, t0s, ms, hs)
        profile = _rows(build_elastica(mech).guess.map(n)(*_columns([tp, t0s, ms, hs]), a, b)).T
        starts = np.column_stack([lin["s0"], lin["F1"], lin["M"], lin["T"], profile])
    previous = None
    for k in range(n):
        p = [ts[k], tp[k], t0s[k], ms[k], hs[k], a, b]
        if model == "elastica":
            candidates = [starts[k]]
        else:
            neutral = prob.initial_guess(mech, t0s[k], ms[k])
            candidates = [neutral] if previous is None else [previous, neutral]
        for x0 in candidates:
            sol = prob.solver(x0=x0 / prob.scale, p=p, lbg=0, ubg=0)
            stats = prob.solver.stats()
            iters[k] += stats["iter_count"]
            ret = stats["return_status"]
            status[k] = _IPOPT_STATUS.get(ret, "failed")
            if status[k] in ("solved", "acceptable"):
                break
        messages.append("" if status[k] == "solved" else f"IPOPT: {ret}")
        if status[k] in ("solved", "acceptable"):
            X[k] = np.array(sol["x"]).ravel() * prob.scale
            previous = X[k]
        if progress is not None:
            progress(k + 1, n)
    base = build_model(mech)
    l = _per_pose(base.cables.map(n)(*_columns([ts, tp, t0s, X[:, 0]]), a, b), n)
    if model == "linear":
        r = np.abs(_rows(base.linear_spine.map(n)(*_columns([tp, t0s, X[:, 0], X[:, 1], X[:, 2]]))))
        spine_r = np.maximum(r[0], r[1] * t0s)
    else:
        em = build_elastica(mech)
        spine_r = _rows(em.offnode.map(n)(*_columns([tp, t0s, X[:, 0], X[:, 1], X[:, 2]]),
                                          ca.DM(X[:, 7:].T))).ravel()
    return dict(s0=X[:, 0], F1=X[:, 1], M=X[:, 2], T=X[:, 3:7], l=l, status=status,
                spine_residual=spine_r, iterations=iters, messages=tuple(messages))


def _finish(mech, model, method, ts, tp, t0s, ms, hs, *, s0, F1, M, T, l, status, spine_residual,
            iterations, messages, residual=None) -> Solutions:
    """Residual of all six balance components; poses that fail it, or failed, carry NaN.

    `residual` is the kernels' six-component residual where the batched paths computed it already.
    """
    if residual is None:
        n = len(ts)
        r = _rows(build_model(mech).balance.map(n)(*_columns([ts, tp, t0s, ms, hs]), mech.base_radius,
                                                   mech.platform_radius, *_columns([s0, F1, M]),
                                                   ca.DM(np.reshape(T, (1, -1)))))
        residual = np.max(np.abs(r), axis=0)
    code = np.asarray(status) if np.asarray(status).dtype == np.int8 else \
        np.array([CODE[str(v)] for v in status], dtype=np.int8)
    # Grids share one t0 and payload: evaluate the spring quantities once, not per pose.
    same = bool(len(t0s) and (t0s == t0s[0]).all() and (ms == ms[0]).all())
    t0_eval, m_eval = (t0s[:1], ms[:1]) if same else (t0s, ms)
    code = np.where(spring.buckling_parameter(mech.spring, t0_eval) >= 2 * math.pi, CODE["buckled"], code)
    tol = RESIDUAL_RTOL * _load_scale(mech, t0_eval, m_eval)
    bad_numbers = ~np.isfinite(residual)
    if not np.isfinite(T).all():        # the per-pose check is slow on 10^5 rows: only when needed
        bad_numbers |= ~np.isfinite(T).all(axis=1)
    code[(code == CODE["solved"]) & (bad_numbers | (residual > tol))] = CODE["singular"]
    if model == "elastica":
        # A collocation that does not resolve (18) between its nodes is not a solution of (18):
        # raise elastica.nodes (seen only for bends far outside the workspace).
        F2t0 = np.asarray(spring.compression_load(mech.spring, t0_eval), dtype=float) * t0_eval
        unresolved = ~(np.asarray(spine_residual, dtype=float) <= SPINE_RTOL * F2t0)
        code[unresolved & (code <= CODE["acceptable"])] = CODE["failed"]
    # The physical branch has s0 >= 0 for theta_p > 0 (SPEC 2); far outside the workspace (theta_p
    # near 80 deg at the prototype) the roots left are not it.
    off_branch = (np.asarray(s0, dtype=float) < 0) & (tp > 0) & (code <= CODE["acceptable"])
    code[off_branch] = CODE["no_equilibrium"] if model == "linear" else CODE["failed"]
    dead = code > CODE["acceptable"]
    status = np.full(len(code), STATUSES[code[0]], dtype=STATUS_DTYPE) if len(code) and (code == code[0]).all() \
        else _STATUS_NAMES[code]
    F2 = np.broadcast_to(np.asarray(spring.compression_load(mech.spring, t0_eval), dtype=float), t0s.shape).copy()
    s0, F1, M, T, l = (np.asarray(v, dtype=float) for v in (s0, F1, M, T, l))
    if dead.any():
        s0, F1, M, T, l = (np.where(dead if v.ndim == 1 else dead[:, None], np.nan, v)
                           for v in (s0, F1, M, T, l))
    return Solutions(model, method, mech.limits, ts, tp, t0s, ms, hs, s0, F1, F2, M, T, l,
                     residual, np.asarray(spine_residual, dtype=float), status,
                     np.asarray(iterations, dtype=int), tuple(messages))
