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
from .result import STATUSES, GridSolutions, Solution, Solutions

MODELS = ("linear", "elastica", "rod")
METHODS = {"linear": ("closed-form", "ipopt"), "elastica": ("ipopt", "newton"), "rod": ("newton",)}
DEFAULT_METHOD = {"linear": "closed-form", "elastica": "ipopt", "rod": "newton"}
#: The batched method of each model, for grids.
BATCH_METHOD = {"linear": "closed-form", "elastica": "newton", "rod": "newton"}

#: A pose is "solved" when its balance residual is below RESIDUAL_RTOL * max(F2 + m g, max |T_i|)
#: (N, N m): relative to the forces that meet in the balance, whose rounding errors it measures.
RESIDUAL_RTOL = 1e-10

#: Near the critical load the end conditions (21)-(22) are singular: their determinant vanishes
#: like delta = 1 - x / (2 pi), and the loads grow like 1 / delta, so the in-plane solve amplifies
#: rounding (relative eps ~ 2.2e-16) by ~1 / delta. Where eps / delta exceeds RESIDUAL_RTOL the
#: numbers cannot hold to the accuracy "solved" promises: the pose is "singular". At the
#: prototype's data, 1 - x/(2 pi) = 5e-7 gives tensions of ~1e6 N that a relative change of the
#: rigidity far below its four printed digits would flip in sign.
BUCKLING_DELTA_MIN = np.finfo(float).eps / RESIDUAL_RTOL

#: A solved pose within this critical load margin (F2_cr / F2 - 1) carries a message saying so:
#: its loads are amplified by ~1 / (margin), e.g. tensions of -77 N at 1 % where 20 N are usual.
BUCKLING_WARN_MARGIN = 1e-2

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


def _extent(x, empty: float) -> tuple[float, float]:
    """(min, max) of a number or an array (`empty` for both where it has no entries); a NaN
    carries through, so no range check passes it."""
    if isinstance(x, (float, int)):
        return float(x), float(x)
    return x.min(initial=empty), x.max(initial=empty)


def check_pose(mech: Mechanism, theta_p: np.ndarray, t0) -> None:
    """Reject poses outside the model's domain (ValueError with the offending value); t0 is an
    array or one float."""
    lo, hi = _extent(theta_p, 0.0)
    if not (lo >= 0 and hi < math.pi / 2):
        theta_p = np.atleast_1d(theta_p)
        bad = ~((theta_p >= 0) & (theta_p < math.pi / 2))
        raise InputError(f"theta_p = {math.degrees(theta_p[bad][0]):g} deg: expected 0 <= theta_p < 90 deg")
    l0 = mech.spring.free_length
    lo, hi = _extent(t0, l0 / 2)
    if not (lo > 0 and hi < l0):
        t0 = np.atleast_1d(t0)
        raise InputError(f"t0 = {t0[~((t0 > 0) & (t0 < l0))][0]:g} m: expected 0 < t0 < free_length = {l0:g} m "
                         "(a compressed spring)")


#: The largest payload weight m g and centre-of-mass height |h| a solve takes (N, m): far beyond
#: any neck, and far enough from overflow that every product of the balance stays finite.
MAX_WEIGHT, MAX_COM_HEIGHT = 1e12, 1e3


def check_payload(mech: Mechanism, mass, com_height) -> None:
    """Reject payloads no balance can be computed with (InputError with the offending value);
    arrays or floats."""
    lo, hi = _extent(mass, 0.0)
    if not (lo >= 0 and hi <= MAX_WEIGHT / mech.gravity):
        mass = np.atleast_1d(mass)
        bad = ~((mass >= 0) & (mass <= MAX_WEIGHT / mech.gravity))
        raise InputError(f"mass = {mass[bad][0]:g} kg: expected 0 <= m with a weight m g below {MAX_WEIGHT:g} N")
    lo, hi = _extent(com_height, 0.0)
    if not (lo >= -MAX_COM_HEIGHT and hi <= MAX_COM_HEIGHT):
        com_height = np.atleast_1d(com_height)
        bad = ~(np.abs(com_height) <= MAX_COM_HEIGHT)
        raise InputError(f"com_height = {com_height[bad][0]:g} m: expected |h| <= {MAX_COM_HEIGHT:g} m")


def _columns(values) -> list[ca.DM]:
    return [ca.DM(np.atleast_1d(v).astype(float)).T for v in values]


def _rows(dm) -> np.ndarray:
    return np.array(dm, dtype=float)


def _per_pose(dm, n: int) -> np.ndarray:
    """A mapped 1 x 4 output (1 x 4n) as an n x 4 array."""
    return np.array(dm, dtype=float).reshape(n, -1)


def uses_general(mech: Mechanism, model: str, distribution: str | None) -> bool:
    """Whether a solve needs the general model of SPEC 5 (distribution.py): any layout but the
    paper's, the rod, or a distribution other than SPEC 2's planar one."""
    return model == "rod" or not mech.is_paper_layout or distribution not in (None, "planar")


def solve_poses(mech: Mechanism, theta_s, theta_p, t0=None, *, model: str = "linear",
                method: str | None = None, mass=None, com_height=None, distribution: str | None = None,
                progress: Callable[[int, int], None] | None = None) -> Solutions:
    """Solve a batch of poses (radians, metres; arrays broadcast together).

    The paper's layout with the planar distribution (its default) is SPEC 2; any other layout,
    distribution or the rod spine is the general model of SPEC 5 (solved by Newton's method).
    """
    general = uses_general(mech, model, distribution)
    if general:
        resolve_method(model, None)
        if method not in (None, "newton"):
            raise InputError(f"method {method!r}: the general model (SPEC 5; here {mech.name}, model {model}, "
                             f"distribution {distribution or 'default'}) is solved by Newton's method; "
                             "expected newton")
        method = "newton"
    else:
        method = resolve_method(model, method)
    m_nom, h_nom = mech.payload.nominal
    arrays = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in (
        theta_s, theta_p, mech.t0 if t0 is None else t0,
        m_nom if mass is None else mass, h_nom if com_height is None else com_height)))
    ts, tp, t0s, ms, hs = (np.ravel(a).copy() for a in arrays)
    check_pose(mech, tp, t0s)
    check_payload(mech, ms, hs)
    if general:
        from . import distribution as dist
        chosen = dist.check_distribution(mech, distribution, model)
        return dist.solve(mech, model, chosen, ts, tp, t0s, ms, hs)
    if method == "ipopt":
        fields = _solve_ipopt(mech, model, ts, tp, t0s, ms, hs, progress)
    else:
        fields = _solve_inplane(mech, model, ts, tp, t0s, ms, hs)
    return _finish(mech, model, method, ts, tp, t0s, ms, hs, **fields)


def solve(mech: Mechanism, theta_s: float, theta_p: float, t0: float | None = None, *,
          model: str = "linear", method: str | None = None, mass: float | None = None,
          com_height: float | None = None, distribution: str | None = None) -> Solution:
    """Solve one pose (radians, metres). The payload defaults to the config's nominal one."""
    return solve_poses(mech, theta_s, theta_p, t0, model=model, method=method,
                       mass=mass, com_height=com_height, distribution=distribution)[0]


def _solve_inplane(mech, model, ts, tp, t0s, ms, hs) -> dict:
    """Batched paths: in-plane unknowns once per distinct (theta_p, t0, m, h), tensions per pose."""
    keys, inverse = np.unique(np.column_stack([tp, t0s, ms, hs]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    sol, status_u = _inplane_keys(mech, model, keys)
    T, l, residual = kernels.poses(mech, ts, tp, t0s, ms, hs, sol[inverse])
    n = len(ts)
    return dict(s0=sol[inverse, 0], F1=sol[inverse, 1], M=sol[inverse, 2], T=T, l=l,
                status=status_u[inverse], spine_residual=sol[inverse, 6], iterations=np.zeros(n, dtype=int),
                messages=("",) * n, residual=residual, inplane_residual=sol[inverse, 5])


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
    if model == "linear":
        return sol, linear_status(sol)
    status = np.full(len(q), CODE["solved"], dtype=np.int8)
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


def linear_status(sol: np.ndarray) -> np.ndarray:
    """The int8 status of linear in-plane solves (kernels.inplane's rows): no_equilibrium where
    (25) has no real root (its discriminant, column 5, < 0)."""
    return np.where(sol[:, 5] < 0, np.int8(CODE["no_equilibrium"]), np.int8(CODE["solved"]))


@functools.lru_cache(maxsize=8)
def _continuation_rootfinder(mech):
    return ca.rootfinder("elastica_continuation", "newton", build_elastica(mech).equations,
                         {"abstol": 1e-13, "max_iter": 50, "error_on_fail": False})


def solve_grid(mech: Mechanism, theta_s, theta_p, t0: float | None = None, *, model: str = "linear",
               mass: float | None = None, com_height: float | None = None,
               distribution: str | None = None) -> Solutions:
    """The tensor grid theta_s x theta_p (radians; theta_s fastest in the result), batched.

    On the paper's layout (planar) s0, F1 and M are solved once per theta_p; the tensions and the
    six-component residual of every pose come from one compiled kernel. Other layouts, the rod and
    other distributions take the general model's batched solve (solve_poses).
    """
    resolve_method(model, None)
    if uses_general(mech, model, distribution):
        ts1, tp1 = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (theta_s, theta_p))
        TP, TS = np.meshgrid(tp1, ts1, indexing="ij")
        return solve_poses(mech, TS.ravel(), TP.ravel(), t0, model=model, mass=mass, com_height=com_height,
                           distribution=distribution)
    m_nom, h_nom = mech.payload.nominal
    t0 = mech.t0 if t0 is None else float(t0)
    m = m_nom if mass is None else float(mass)
    h = h_nom if com_height is None else float(com_height)
    ts1, tp1 = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (theta_s, theta_p))
    check_pose(mech, tp1, t0)
    check_payload(mech, m, h)
    if model == "linear":
        sol, T, _, residual, worst = kernels.linear_grid(mech, ts1, tp1, t0, m, h, lengths=False)
        status_p = linear_status(sol)
    else:
        keys = np.column_stack([tp1, np.full(len(tp1), t0), np.full(len(tp1), m), np.full(len(tp1), h)])
        sol, status_p = _inplane_keys(mech, model, keys)
        T, _, residual, worst = kernels.grid(mech, ts1, tp1, sol, t0, m, h, lengths=False)
    return _finish_grid(mech, model, ts1, tp1, t0, m, h, sol, status_p, T, residual, worst)


def _grid_lengths(mech, ts1, tp1, sol, t0, m, h, dead_p) -> np.ndarray:
    """A grid's lengths (K x 4; NaN on the dead theta_p rows): the grid's kernel run again, so
    the same numbers as its tensions and residual came with."""
    l = kernels.grid(mech, ts1, tp1, sol, t0, m, h)[1].reshape(-1, 4)
    return np.where(np.repeat(dead_p, len(ts1))[:, None], np.nan, l) if dead_p.any() else l


def _finish_grid(mech, model, ts1, tp1, t0, m, h, sol, status_p, T, residual, worst) -> Solutions:
    """_finish for the tensor grid: T, residual (NP, NS, ...) per pose, the rest per theta_p
    (worst: each row's largest residual, NaN where a number of the row is not finite).

    Where every pose balances within the base tolerance (the usual case) the verdicts are those of
    the theta_p rows (buckling, branch and in-plane status do not depend on theta_s), taken once
    per row, and the result is a GridSolutions (its row numbers and lengths laid out per pose on
    first use); otherwise every pose is judged (the per-pose tolerance and messages of _finish).
    What a grid shares is not copied per pose: t0, m, h, F2 and the iterations are read-only views.
    """
    ns, np_ = len(ts1), len(tp1)
    n = ns * np_
    per_p = (lambda v: np.repeat(v, ns))      # noqa: E731  (the in-plane numbers belong to theta_p)
    shared = functools.partial(shared_view, n=n)
    method = BATCH_METHOD[model]
    # only the messages of poses the in-plane solve lost quote its residual
    lost = bool(status_p.any())                 # a code other than solved (0)
    F2 = float(spring.compression_load(mech.spring, t0))
    tol = RESIDUAL_RTOL * max(1.0, F2 + m * mech.gravity)            # _load_scale of one t0 and mass
    if n == 0 or not (worst <= tol).all():
        l = _grid_lengths(mech, ts1, tp1, sol, t0, m, h, np.zeros(np_, dtype=bool))
        return _finish(mech, model, method, np.tile(ts1, np_), per_p(tp1), shared(t0), shared(m), shared(h),
                       s0=per_p(sol[:, 0]), F1=per_p(sol[:, 1]), M=per_p(sol[:, 2]), T=T.reshape(n, 4), l=l,
                       spine_residual=per_p(sol[:, 6]), residual=residual.ravel(), status=per_p(status_p),
                       iterations=shared(0, dtype=int), messages=(),
                       inplane_residual=per_p(sol[:, 5]) if lost else None)
    # Every row solved (code 0), balanced (worst <= tol: its tensions are finite too), on the
    # physical branch and away from the critical load: none of _verdicts' rules would change a
    # code or say a word, and a grid skips its ~30 array operations (the usual workspace grid).
    regular = (model == "linear" and not lost and far_from_buckling(mech.spring, t0)
               and (sol[:, 0] >= -BRANCH_TOL * t0).all())
    code_p, messages_p = (status_p, ()) if regular else _verdicts(
        mech, model, tp1, np.array([t0]), np.array([m]), sol[:, 0], T[:, 0], worst, status_p, sol[:, 6], (),
        sol[:, 5] if lost else None)
    messages = () if not any(messages_p) else tuple(np.repeat(np.array(messages_p, dtype=object), ns))
    dead = code_p > CODE["acceptable"]
    rows = np.empty((np_, 5))
    rows[:, 0], rows[:, 1:4], rows[:, 4] = tp1, sol[:, :3], sol[:, 6]
    T = T.reshape(n, 4)
    if dead.any():
        rows[dead, 1:4] = np.nan                   # _assemble's NaN numbers of poses not a success
        T = np.where(per_p(dead)[:, None], np.nan, T)
    status = _STATUS_NAMES[code_p]
    status = shared(status[0], dtype=status.dtype) if (code_p == code_p[0]).all() else per_p(status)
    t0s, ms, hs, F2s = shared_views((t0, m, h, F2), n)
    return GridSolutions.of_rows(
        ts1, rows, functools.partial(_grid_lengths, mech, ts1, tp1, sol, t0, m, h, dead),
        model=model, method=method, limits=mech.limits, t0=t0s, mass=ms, com_height=hs,
        F2=F2s, tensions=T, residual=residual.ravel(), status=status, iterations=shared(0, dtype=int),
        messages=messages, s_perp=None, twist=None, F_perp=None, M_perp=None, M_z=None, distribution="planar",
        mechanism=mech)


def shared_view(v, n: int, dtype=float) -> np.ndarray:
    """v as a read-only array of n equal entries, not copied (what a grid's poses share)."""
    return shared_views((v,), n, dtype)[0]


def shared_views(values, n: int, dtype=float) -> list[np.ndarray]:
    """shared_view of each value, over one read-only buffer (its views are read-only too)."""
    base = np.array(values, dtype=dtype)
    base.flags.writeable = False
    return [np.ndarray((n,), base.dtype, base, offset=i * base.itemsize, strides=(0,)) for i in range(len(base))]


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
            # Near the buckling limit the square system has far roots (s0 of metres) that IPOPT
            # can reach from the neutral start: the closed form's solution is the last resort.
            candidates = ([] if previous is None else [previous]) + [neutral, lambda k=k: _closed_form_start(
                mech, ts[k], tp[k], t0s[k], ms[k], hs[k])]
        for j, x0 in enumerate(candidates):
            x0 = x0() if callable(x0) else x0
            sol = prob.solver(x0=x0 / prob.scale, p=p, lbg=0, ubg=0)
            stats = prob.solver.stats()
            iters[k] += stats["iter_count"]
            ret = stats["return_status"]
            status[k] = _IPOPT_STATUS.get(ret, "failed")
            s0_k = float(np.array(sol["x"]).ravel()[0] * prob.scale[0])
            # The closed form's start leads to its own (the physical) root: no bound on s0 there.
            far = s0_k > t0s[k] and j < len(candidates) - 1
            if status[k] in ("solved", "acceptable") and on_branch(s0_k, tp[k], t0s[k]) and not far:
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


#: s0 may fall below zero by this fraction of t0 at the straight spring (the solvers' accuracy).
BRANCH_TOL = 1e-12


def on_branch(s0, theta_p, t0):
    """The physical branch (SPEC 2): s0 >= 0 for theta_p > 0, to BRANCH_TOL t0."""
    s0, theta_p, t0 = (np.asarray(v, dtype=float) for v in (s0, theta_p, t0))
    return (s0 >= -BRANCH_TOL * t0) | (theta_p == 0)            # NaN compares False, quietly


def _closed_form_start(mech, theta_s, theta_p, t0, m, h):
    """x = (s0, F1, M, T1..T4) of the linear closed form at one pose (an IPOPT start)."""
    f = _solve_inplane(mech, "linear", *(np.array([v], dtype=float) for v in (theta_s, theta_p, t0, m, h)))
    return np.r_[f["s0"], f["F1"], f["M"], f["T"].ravel()]


def _finish(mech, model, method, ts, tp, t0s, ms, hs, *, s0, F1, M, T, l, status, spine_residual,
            iterations, messages, residual=None, inplane_residual=None) -> Solutions:
    """Residual of all six balance components; poses that fail it, or failed, carry NaN.

    `residual` is the kernels' six-component residual where the batched paths computed it already;
    `inplane_residual` their in-plane column (the discriminant of (25) on the linear spine, Newton's
    equation residual on the elastica), which the messages of unsolved poses quote.
    """
    if residual is None:
        n = len(ts)
        r = _rows(build_model(mech).balance.map(n)(*_columns([ts, tp, t0s, ms, hs]), mech.base_radius,
                                                   mech.platform_radius, *_columns([s0, F1, M]),
                                                   ca.DM(np.reshape(T, (1, -1)))))
        residual = np.max(np.abs(r), axis=0)
    code, messages = _verdicts(mech, model, tp, t0s, ms, s0, T, residual, status, spine_residual, messages,
                               inplane_residual)
    return _assemble(mech, model, method, ts, tp, t0s, ms, hs, s0=s0, F1=F1, M=M, T=T, l=l, residual=residual,
                     spine_residual=spine_residual, code=code, iterations=iterations, messages=messages)


def _verdicts(mech, model, tp, t0s, ms, s0, T, residual, status, spine_residual, messages,
              inplane_residual) -> tuple[np.ndarray, tuple]:
    """The int8 status code of every pose and the messages of those not solved (see _finish).

    t0s and ms are per pose, or of length one: shared by every pose (a grid's)."""
    code = np.array(status, dtype=np.int8) if np.asarray(status).dtype == np.int8 else \
        np.array([CODE[str(v)] for v in status], dtype=np.int8)          # a copy: the caller's is kept
    code_in = code.copy()
    # Grids share one t0 and payload: evaluate the spring quantities once, not per pose (as numpy
    # scalars: a grid's verdicts cost a few array operations, not dozens).
    same = len(t0s) == len(ms) == 1 or bool(len(t0s) and (t0s == t0s[0]).all() and (ms == ms[0]).all())
    t0_eval, m_eval = (t0s[0], ms[0]) if same else (t0s, ms)
    x = spring.buckling_parameter(mech.spring, t0_eval)
    buckled = x >= 2 * math.pi
    near, warn_near = near_buckling(x)
    if np.any(buckled | near):
        code = np.where(buckled, np.int8(CODE["buckled"]), code)
        code[near & (code <= CODE["acceptable"])] = CODE["singular"]
    tol = RESIDUAL_RTOL * _load_scale(mech, t0_eval, m_eval)
    s0 = np.asarray(s0, dtype=float)
    T_finite = None if np.isfinite(T).all() else np.isfinite(T).all(axis=1)   # per pose only when needed
    balanced = residual <= tol                                                # NaN is not
    if T_finite is not None:
        balanced &= T_finite
    unbalanced = ~balanced & (code == CODE["solved"])
    if unbalanced.any():
        over = unbalanced & (residual > tol)
        if over.any():                  # the tensions' size raises the scale only where they exceed F2 + m g
            tol = np.broadcast_to(tol, code.shape).copy()
            tol[over] = RESIDUAL_RTOL * np.maximum(tol[over] / RESIDUAL_RTOL,
                                                   np.abs(np.asarray(T, dtype=float)[over]).max(axis=1))
            unbalanced &= ~(residual <= tol) if T_finite is None else ~(residual <= tol) | ~T_finite
        code[unbalanced] = CODE["singular"]
    unresolved = np.zeros(len(code), bool)
    if model == "elastica":
        # A collocation that does not resolve (18) between its nodes is not a solution of (18):
        # raise elastica.nodes (seen only for bends far outside the workspace).
        F2t0 = np.asarray(spring.compression_load(mech.spring, t0_eval), dtype=float) * t0_eval
        unresolved = ~(np.asarray(spine_residual, dtype=float) <= SPINE_RTOL * F2t0) & (code <= CODE["acceptable"])
        code[unresolved] = CODE["failed"]
    # The physical branch has s0 >= 0 for theta_p > 0 (SPEC 2); far outside the workspace (theta_p
    # near 80 deg at the prototype) the roots left are not it. A NaN s0 is neither.
    off_branch = (s0 < -BRANCH_TOL * t0s) & np.isfinite(s0) & (tp != 0) & (code <= CODE["acceptable"])
    code[off_branch] = CODE["no_equilibrium"] if model == "linear" else CODE["failed"]
    warn = (code <= CODE["acceptable"]) & warn_near
    messages = _messages(mech, model, code, code_in, messages, tp, t0s, ms, s0, residual, tol,
                         spine_residual, inplane_residual, x, unbalanced, unresolved, off_branch, warn)
    return code, messages


def _assemble(mech, model, method, ts, tp, t0s, ms, hs, *, s0, F1, M, T, l, residual, spine_residual, code,
              iterations, messages) -> Solutions:
    """The Solutions of judged poses: NaN numbers where a pose is not a success."""
    same = bool(len(t0s) and (t0s == t0s[0]).all())
    t0_eval = t0s[:1] if same else t0s
    dead = code > CODE["acceptable"]
    # One status for the whole batch (a grid inside the workspace): a read-only view, not n strings.
    status = np.broadcast_to(_STATUS_NAMES[code[:1]], code.shape) if len(code) and (code == code[0]).all() \
        else _STATUS_NAMES[code]
    F2 = np.broadcast_to(np.asarray(spring.compression_load(mech.spring, t0_eval), dtype=float), t0s.shape)
    F2 = F2 if same else F2.copy()
    s0, F1, M, T, l = (np.asarray(v, dtype=float) for v in (s0, F1, M, T, l))
    if dead.any():
        s0, F1, M, T, l = (np.where(dead if v.ndim == 1 else dead[:, None], np.nan, v)
                           for v in (s0, F1, M, T, l))
    return Solutions(model, method, mech.limits, ts, tp, t0s, ms, hs, s0, F1, F2, M, T, l,
                     residual, np.asarray(spine_residual, dtype=float), status,
                     np.asarray(iterations, dtype=int), tuple(messages), mechanism=mech)


#: Why a pose within BUCKLING_DELTA_MIN of the critical load is `singular`.
ILL_CONDITIONED = "the end conditions (21)-(22) are too ill-conditioned for the numbers to hold"


def near_buckling_message(x: float) -> str:
    """What a pose near the critical load says (x = sqrt(F2 / beta) t0)."""
    return f"near the buckling limit (x = {x:.9g}, critical load margin F2_cr / F2 = {(2 * math.pi / x) ** 2:.9g})"


@functools.lru_cache(maxsize=64)
def far_from_buckling(sp, t0: float) -> bool:
    """Whether poses at t0 are neither buckled, singular nor warned of the critical load (the rules
    of _verdicts that x = sqrt(F2 / beta) t0 alone decides), for a config.Spring sp."""
    x = spring.buckling_parameter(sp, np.float64(t0))
    near, warn = near_buckling(x)
    return not (x >= 2 * math.pi or near or warn)


def near_buckling(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(singular, warn) per pose from x = sqrt(F2 / beta) t0: below the critical load by less than
    BUCKLING_DELTA_MIN (relative in x: the linear spine's loads grow like 1 / delta, and rounding
    with them), and within BUCKLING_WARN_MARGIN of it (F2_cr / F2 - 1)."""
    delta = 1 - x / (2 * math.pi)
    with np.errstate(divide="ignore"):
        return (delta > 0) & (delta < BUCKLING_DELTA_MIN), (2 * math.pi / x) ** 2 - 1 < BUCKLING_WARN_MARGIN


def collocation_message(spine_residual: float, F2t0: float, nodes: int) -> str:
    """Why an elastica pose whose collocation does not resolve (18) between its nodes is failed."""
    return (f"collocation unresolved: |(18)| between the nodes = {spine_residual:.3g} N m > "
            f"{SPINE_RTOL * F2t0:.3g} N m (raise elastica.nodes, now {nodes})")


def s0_branch_message(s0: float, theta_p: float) -> str:
    """Why a pose with s0 < 0 at a bend (on_branch) is not the physical solution."""
    return f"off the physical branch: s0 = {s0:.6g} m < 0 at theta_p = {math.degrees(theta_p):.6g} deg"


def _messages(mech, model, code, code_in, messages, tp, t0s, ms, s0, residual, tol, spine_residual,
              inplane_residual, x, unbalanced, unresolved, off_branch, warn) -> tuple:
    """Why each pose is not solved (and a word on solved ones near the buckling limit); the
    messages the solver gave are kept where _finish did not change the status."""
    explain = np.flatnonzero((code > CODE["acceptable"]) | warn)
    if not len(explain):
        return tuple(messages)
    out = list(messages) if len(messages) == len(code) else [""] * len(code)
    at = (lambda v, k: v if np.ndim(v) == 0 else v[0] if len(v) == 1 else v[k])  # noqa: E731  (shared on grids)

    def collocation(k):
        t0k = float(at(t0s, k))
        F2t0 = float(spring.compression_load(mech.spring, t0k)) * t0k
        return collocation_message(float(spine_residual[k]), F2t0, mech.elastica_nodes)
    for k in explain:
        xk, t0k = float(at(x, k)), float(at(t0s, k))
        near = near_buckling_message(xk)
        c = code[k]
        if c == CODE["buckled"]:
            why = (f"x = sqrt(F2 / beta) t0 = {xk:.9g} >= 2 pi: F2 = {float(spring.compression_load(mech.spring, t0k)):.6g}"
                   f" N reaches the critical load {spring.critical_load(mech.spring, t0k):.6g} N")
        elif c == CODE["singular"] and not unbalanced[k]:
            why = f"{near}: {ILL_CONDITIONED}"
        elif c == CODE["singular"]:
            why = (f"balance residual {residual[k]:.3g} > {float(at(tol, k)):.3g} "
                   f"(RESIDUAL_RTOL x max(F2 + m g, max |T_i|))") + (f", {near}" if warn[k] else "")
        elif off_branch[k]:
            why = s0_branch_message(s0[k], tp[k])
        elif unresolved[k]:
            why = collocation(k)
        elif c == code_in[k] and out[k]:
            continue                                   # the solver's own message (IPOPT status)
        elif c == CODE["no_equilibrium"] and model == "linear" and inplane_residual is not None:
            why = f"no real root of (25): discriminant {float(inplane_residual[k]):.6g} < 0"
        elif c == CODE["failed"] and model == "elastica" and inplane_residual is not None:
            key_tol = RESIDUAL_RTOL * 100 * float(_load_scale(mech, t0k, at(ms, k)))
            F2t0 = float(spring.compression_load(mech.spring, t0k)) * t0k
            if not float(inplane_residual[k]) <= key_tol:
                why = (f"Newton lost the branch, also after continuation in theta_p from the straight spring: "
                       f"in-plane equation residual {float(inplane_residual[k]):.3g} N > {key_tol:.3g} N")
            elif not float(spine_residual[k]) <= SPINE_RTOL * F2t0:
                why = collocation(k)
            else:
                why = s0_branch_message(s0[k], tp[k])
        elif warn[k]:
            why = near
        else:
            why = out[k] or STATUSES[c]
        out[k] = why
    return tuple(out)
