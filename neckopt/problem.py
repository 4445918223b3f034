"""The full-space square system of SPEC 2 as an IPOPT problem, built once per mechanism.

Unknowns x = (s0, F1, M, T1..T4[, s at the collocation nodes]); parameters p = the pose
(theta_s, theta_p, t0, m, h, a, b). Equations (all scaled to newtons, then by F2):
force along e_s, force along e_z and moment along omega of (1)-(2); the spine's end conditions,
(21)-(22) or the collocated elastica (18); and (12)-(13) with T'_i = T_i / l_i. The system is
regular at every pose, theta_s = k pi / 2 included.
"""
from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import cache, geometry, spring
from .config import Mechanism
from .model import POSE, build_elastica, build_model

#: IPOPT defaults; user options are merged over these in one place (`merge_options`).
IPOPT_DEFAULTS = {
    "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
    "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.max_iter": 200,
}


#: CasADi's SQP with its own active-set QP solver (qrqp) for the small NLPs: a few variables, as
#: in the worst-pose searches, the linear min-max epigraph and the bounds-only average design.
#: IPOPT's fixed cost per iteration (~0.3 ms) dominates such problems. The Hessian is the exact
#: one, eigenvalue-clipped where it is not positive definite. qrqp refactors its KKT matrix at
#: each active-set change, and where every row involves the same few variables (the epigraph's
#: a, b, z) the factor is dense: an epigraph solve spends ~15 ms in its QPs at 128 rows, 0.2 ms
#: at 32, so callers keep switched-off rows few (design._epigraph_solve). (qpOASES prints its
#: licence banner on stdout whenever it allocates memory, printLevel 'none' or not, which only a
#: process-wide redirection could hide; HiGHS was seen to cycle on a degenerate QP and its
#: multipliers leave the SQP's convergence test unmet; so do proxqp's and piqp's solutions, and
#: piqp warns on stderr of unbounded rows.)
SQP_DEFAULTS = {
    "qpsol": "qrqp", "convexify_strategy": "eigen-clip", "max_iter": 100,
    "tol_pr": 1e-10, "tol_du": 1e-10, "min_step_size": 1e-14,
    "print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    "error_on_fail": False,
}

#: Flags of compiled NLP Functions: their Hessians are large, -O1 compiles them in a fraction of
#: -O3's time for nearly the same speed.
NLP_FLAGS = ("-O1",)


class Solver:
    """An nlpsol Function that threads may share. CasADi's `stats()` reads the memory slot of the
    last call, which another thread's call may reuse, so a call and its stats are taken under
    one lock (calls of the same solver run one at a time) and the stats are kept per thread."""

    def __init__(self, function: ca.Function):
        self.function = function
        self._lock = threading.Lock()
        self._local = threading.local()

    def __call__(self, **kwargs) -> dict:
        with self._lock:
            try:
                return self.function(**kwargs)
            finally:
                try:
                    self._local.stats = self.function.stats()
                except RuntimeError as err:
                    self._local.stats = err

    def stats(self) -> dict:
        """The stats of this thread's last call (RuntimeError where CasADi had none)."""
        st = getattr(self._local, "stats", None)
        if st is None:
            raise RuntimeError(f"{self.function.name()}: not called in this thread")
        if isinstance(st, RuntimeError):
            raise st
        return st


def nlp_source(solver: ca.Function) -> str:
    """C of an nlpsol's oracle and every Function it built from it (gradients, Jacobians, Hessian),
    named as `nlpsol(name, plugin, library)` looks them up."""
    cg = ca.CodeGenerator("nlp.c", {})
    cg.add(solver.oracle())
    for name in solver.get_function():
        cg.add(solver.get_function(name))
    return cg.dump()


def nlp_solver(name: str, nlp: dict, kind: str = "ipopt", ipopt_options: dict | None = None,
               jit: bool = True) -> Solver:
    """An NLP solver, 'ipopt' or 'sqp' (the small problems), its Functions compiled if `jit`
    (worth it for solvers built once and called often) through the disk cache, else (or without
    a compiler) in CasADi's VM."""
    opts = merge_options(ipopt_options) if kind == "ipopt" else dict(SQP_DEFAULTS)
    plugin = "ipopt" if kind == "ipopt" else "sqpmethod"
    built = []

    def symbolic():
        if not built:
            built.append(ca.nlpsol(name, plugin, nlp, opts))
        return built[0]
    if jit and cache.jit_enabled():
        # Keyed by the problem as stated (its serialised expressions, the plugin, the options):
        # a warm cache loads the library without building the derivatives the C is made of.
        spec = "\0".join([name, plugin, repr(sorted(opts.items())), _nlp_spec(nlp)])
        try:
            return Solver(cache.library_keyed("nlp", spec, lambda: nlp_source(symbolic()), NLP_FLAGS,
                                              lambda path: ca.nlpsol(name, plugin, str(path), opts)))
        except cache.CompileError as err:
            cache.fallback(f"NLP {name}", err)
    return Solver(symbolic())


def nlp_variant(solver: Solver, name: str, ipopt_options: dict | None = None) -> Solver:
    """The IPOPT NLP of `solver` (built in the VM) under other options, with the derivative
    Functions `solver` generated passed in: generating them is most of a large NLP's build."""
    f = solver.function
    derivatives = {k: f.get_function(v) for k, v in (("hess_lag", "nlp_hess_l"), ("jac_g", "nlp_jac_g"),
                                                     ("grad_f", "nlp_grad_f"))}
    return Solver(ca.nlpsol(name, "ipopt", f.oracle(), {**merge_options(ipopt_options), **derivatives}))


def _nlp_spec(nlp: dict) -> str:
    """The NLP's expressions serialised (deterministic for the same expressions, ~1 ms)."""
    x = nlp["x"]
    empty = type(x)(0, 1)
    inputs = [x] + ([nlp["p"]] if "p" in nlp else [])
    return ca.Function("nlp_spec", inputs, [nlp.get("f", empty), nlp.get("g", empty)]).serialize()


def solver_status(solver: Solver) -> str:
    """'solved', 'acceptable' or 'failed (<the solver's return status>)' of the last call."""
    try:
        st = solver.stats()
    except RuntimeError as err:      # CasADi's SQP can leave no return status after a QP failure
        return f"failed ({str(err).splitlines()[-1]})"
    ret = st.get("return_status", "")
    if ret == "Solved_To_Acceptable_Level":
        return "acceptable"
    if ret == "Solve_Succeeded" or st.get("success"):
        return "solved"
    return f"failed ({ret})"


def solver_iterations(solver: Solver) -> int:
    try:
        return int(solver.stats().get("iter_count", 0))
    except RuntimeError:
        return 0


def merge_options(user: dict | None = None, defaults: dict | None = None) -> dict:
    """Defaults overlaid by the user's options (a new dict; neither input is changed)."""
    merged = dict(IPOPT_DEFAULTS if defaults is None else defaults)
    merged.update(user or {})
    return merged


@dataclass(frozen=True)
class SquareProblem:
    """A built IPOPT solver for the square system of one spine model."""
    spine: str
    solver: Solver
    scale: np.ndarray       # x = scale * x_scaled
    n_extra: int            # collocation unknowns after the 7 statics unknowns
    options: tuple          # the merged solver options, as sorted (key, value) pairs

    def initial_guess(self, mech: Mechanism, t0: float, mass: float) -> np.ndarray:
        """A neutral start: straight spring, the spring load shared equally by the cables."""
        F2p = float(spring.compression_load(mech.spring, t0)) - mass * mech.gravity
        x = np.zeros(7 + self.n_extra)
        x[3:7] = F2p / 4
        return x


@functools.lru_cache(maxsize=32)
def square_problem(mech: Mechanism, spine: str = "linear", options: tuple = ()) -> SquareProblem:
    """Build the IPOPT solver of the square system; `options` are (key, value) overrides."""
    model = build_model(mech)
    p = ca.SX.sym("p", len(POSE))
    theta_s, theta_p, t0 = p[0], p[1], p[2]
    F0, L0 = float(spring.compression_load(mech.spring, mech.t0)), mech.t0
    n_extra = 0 if spine == "linear" else build_elastica(mech).n + 1
    scale = np.array([0.1 * L0, 0.1 * F0, 0.1 * F0 * L0] + [F0 / 4] * 4 + [0.1 * L0] * n_extra)
    xs = ca.SX.sym("x", 7 + n_extra)
    x = xs * ca.DM(scale)
    s0, F1, M, T = x[0], x[1], x[2], x[3:7].T
    r = model.balance(*ca.vertsplit(p), s0, F1, M, T)
    e_s, omega, e_z = geometry.bending_frame(theta_s)
    planar = ca.vertcat(ca.dot(r[:3], e_s), ca.dot(r[:3], e_z), ca.dot(r[3:], omega) / t0)
    if spine == "linear":
        ends = model.linear_spine(theta_p, t0, s0, F1, M)
        ends = ca.vertcat(ends[0] / t0, ends[1])
    else:
        ends = build_elastica(mech).spine(theta_p, t0, s0, F1, M, x[7:])
    Tp = T / model.cables(theta_s, theta_p, t0, s0, p[5], p[6])
    c12 = ((Tp[0] - Tp[2]) * ca.cos(theta_s) + (Tp[1] - Tp[3]) * ca.sin(theta_s)) * t0
    c13 = (Tp[0] + Tp[2] - Tp[1] - Tp[3]) * t0
    g = ca.vertcat(planar, ends, c12, c13) / F0
    opts = merge_options(dict(options))
    solver = Solver(ca.nlpsol(f"square_{spine}", "ipopt", {"x": xs, "p": p, "f": 0, "g": g}, opts))
    return SquareProblem(spine, solver, scale, n_extra, tuple(sorted(opts.items())))
