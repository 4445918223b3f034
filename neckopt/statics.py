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

import math
from typing import Callable

import casadi as ca
import numpy as np

from . import spring
from .config import InputError, Mechanism
from .model import build_elastica, build_model
from .problem import square_problem
from .result import Solution, Solutions

MODELS = ("linear", "elastica")
METHODS = {"linear": ("closed-form", "ipopt"), "elastica": ("ipopt", "newton")}
DEFAULT_METHOD = {"linear": "closed-form", "elastica": "ipopt"}
#: The batched method of each model, for grids.
BATCH_METHOD = {"linear": "closed-form", "elastica": "newton"}

#: A pose is "solved" when its balance residual is below RESIDUAL_RTOL * (F2 + m g) (N, N m).
RESIDUAL_RTOL = 1e-10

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
    base = build_model(mech)
    a, b = mech.base_radius, mech.platform_radius
    keys, inverse = np.unique(np.column_stack([tp, t0s, ms, hs]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    q = _columns(keys.T) + [ca.DM(a), ca.DM(b)]
    n_u, n = len(keys), len(ts)
    status_u = np.full(n_u, "solved", dtype=object)
    if model == "linear":
        s0, F1, M, S, delta, disc = (_rows(v).ravel() for v in base.linear_inplane.map(n_u)(*q))
        status_u[disc < 0] = "no_equilibrium"
        spine_r = np.abs(_rows(base.linear_spine.map(n_u)(q[0], q[1], s0, F1, M)))
        spine_r = np.maximum(spine_r[0], spine_r[1] * keys[:, 1])
    else:
        em = build_elastica(mech)
        out = em.inplane.map(n_u)(*q)
        s0, F1, M, S, delta = (_rows(v).ravel() for v in out[:5])
        r_eq = _rows(out[6]).ravel()
        status_u[~(r_eq <= RESIDUAL_RTOL * 100 * _load_scale(mech, keys[:, 1], keys[:, 2]))] = "failed"
        spine_r = _rows(em.offnode.map(n_u)(q[0], q[1], s0, F1, M, out[5])).ravel()
    T, l = (_per_pose(v, n) for v in base.tensions.map(n)(
        *_columns([ts, tp, t0s, s0[inverse], S[inverse], delta[inverse]]), a, b))
    return dict(s0=s0[inverse], F1=F1[inverse], M=M[inverse], T=T, l=l, status=status_u[inverse],
                spine_residual=spine_r[inverse], iterations=np.zeros(n, dtype=int),
                messages=("",) * n)


def _load_scale(mech, t0, mass):
    return np.maximum(1.0, spring.compression_load(mech.spring, t0) + np.asarray(mass) * mech.gravity)


def _solve_ipopt(mech, model, ts, tp, t0s, ms, hs, progress) -> dict:
    """One IPOPT call per pose; each starts from the previous converged pose."""
    prob = square_problem(mech, model)
    a, b = mech.base_radius, mech.platform_radius
    n = len(ts)
    X = np.full((n, 7 + prob.n_extra), np.nan)
    status = np.empty(n, dtype=object)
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
            iterations, messages) -> Solutions:
    """Residual of all six balance components; poses that fail it, or failed, carry NaN."""
    base = build_model(mech)
    n = len(ts)
    r = _rows(base.balance.map(n)(*_columns([ts, tp, t0s, ms, hs]), mech.base_radius,
                                  mech.platform_radius, *_columns([s0, F1, M]),
                                  ca.DM(np.reshape(T, (1, -1)))))
    residual = np.max(np.abs(r), axis=0)
    status = np.array(status, dtype=object)
    status[spring.buckling_parameter(mech.spring, t0s) >= 2 * math.pi] = "buckled"
    tol = RESIDUAL_RTOL * _load_scale(mech, t0s, ms)
    bad_numbers = ~np.isfinite(residual) | ~np.all(np.isfinite(T), axis=1)
    status[(status == "solved") & (bad_numbers | (residual > tol))] = "singular"
    dead = ~np.isin(status, ("solved", "acceptable"))
    F2 = np.asarray(spring.compression_load(mech.spring, t0s), dtype=float)
    s0, F1, M, T, l = (np.array(v, dtype=float) for v in (s0, F1, M, T, l))
    for v in (s0, F1, M, T, l):
        v[dead] = np.nan
    status = status.astype(str)
    return Solutions(model, method, mech.limits, ts, tp, t0s, ms, hs, s0, F1, F2, M, T, l,
                     residual, np.asarray(spine_residual, dtype=float), status,
                     np.asarray(iterations, dtype=int), tuple(messages))
