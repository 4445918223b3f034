"""Inverse statics of the general mechanism (SPEC 5) over batches of poses, with the tension
distribution of redundant layouts.

For each pose q = (theta_s, theta_p, t0, m, h, a, b) the unknowns zeta of general.py meet the
balance (1')-(2') and the spine's conditions:

* N = 3: a square system, solved by Newton's method;
* N > 3, ``min-norm``: least sum T_i^2 subject to the equations, first without the tension
  limits by Newton's method on the KKT system [grad f + J^T lambda; g] = 0; where that solution
  leaves [tension_min, tension_max], again with the limits, as an elastic NLP (IPOPT) whose slack
  is zero exactly where some distribution within the limits exists (an exact penalty);
* ``centered``: the largest smallest margin to the limits (an epigraph NLP), then the least
  sum T_i^2 among the distributions that keep it;
* ``planar``: F_perp = M_perp = M_z = 0. On the paper's layout that is SPEC 2 (statics.py: the
  closed form, (12)-(13)) for the linear and elastica spines; for the rod the same in-plane
  reduction, T_i / l_i = S + (delta/2) c_i, with F2 among the unknowns (solved here). On the
  other layouts where it exists (equally spaced, N >= 4; linear, rod and elastica, whose
  collocated (18) takes the place of the end conditions): the PlanarSystem --
  the in-plane equations and two rows on the odd harmonics of T_i / l_i, which replace the three
  out-of-plane components (of rank two) -- square for four cables (the paper's (13) turned with
  the layout), the least sum T_i^2 by Newton on its KKT system for five or more.

Newton's method runs compiled over blocks of poses (kernels.py); a pose it does not converge at,
or converges to a far root at (off_branch), is continued in theta_p from the nearest smaller bend
the batch solved at its theta_s, else from the straight spine. NLPs run on blocks of BLOCK poses at once
(separable, so one IPOPT call is the same as BLOCK small ones).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import cache, general, kernels, spring
from .config import DISTRIBUTIONS, InputError, Mechanism
from .general import REPORT, build_general

#: Poses per NLP block.
BLOCK = 16

#: Newton's stopping test and the convergence test of its result: max abs of the scaled
#: equations (order-one units: F0 = K (l0 - t0) ~ 69 N, t0).
NEWTON_TOL = 1e-13
CONVERGED_TOL = 1e-11

#: Steps of the continuation in theta_p for poses Newton loses from its first guess.
CONTINUATION_STEPS = 24

#: Penalty of the elastic NLP per unit of scaled limit violation: larger than any multiplier of
#: the tension limits seen (order one in scaled units), so the penalty is exact.
ELASTIC_WEIGHT = 1e3

#: Bounds of the NLPs' unknowns in scaled units: offsets within t0, the twist within 90 deg,
#: loads and tensions within 100 times their scales. The balance has other, far-away roots
#: (the platform turned by whole turns); these keep an NLP near the physical one.
BOX = {"offset": 10.0, "twist": 0.5 * math.pi / 0.1, "other": 100.0}


def default_distribution(mech: Mechanism) -> str:
    """`planar` on the paper's layout (SPEC 2 exactly), `min-norm` elsewhere."""
    return "planar" if mech.is_paper_layout else "min-norm"


def check_distribution(mech: Mechanism, distribution: str | None, spine: str) -> str:
    """The distribution to use, or InputError saying why the asked one cannot be."""
    if spine == "elastica" and distribution in (None, "planar") and not mech.is_paper_layout:
        ok, why = general.planar_exists(mech)
        if not ok:
            raise InputError(f"model 'elastica' on {mech.name}: the paper's planar graph form needs a layout "
                             f"where the planar distribution exists ({why}); use model 'rod' or 'linear'")
        distribution = "planar"
    distribution = default_distribution(mech) if distribution is None else distribution
    if distribution not in DISTRIBUTIONS:
        raise InputError(f"distribution {distribution!r}: expected one of {', '.join(DISTRIBUTIONS)}")
    if distribution == "planar":
        ok, why = general.planar_exists(mech)
        if not ok:
            raise InputError(f"distribution 'planar' does not exist for {mech.name}: {why}; "
                             "use min-norm or centered")
    if distribution == "centered" and mech.limits.tension_max is None:
        raise InputError(f"distribution 'centered' on {mech.name}: needs limits.tension_max "
                         "(the margin is measured to both limits)")
    if spine == "elastica" and distribution != "planar":
        raise InputError(f"model 'elastica' is the paper's planar graph form: it takes distribution "
                         f"'planar' only (got {distribution!r}); use model 'rod' for 3D bending")
    return distribution


def _kind(n: int, distribution: str) -> str:
    """The Newton system of a distribution on n cables: the general model's ('square' for three
    cables, else 'kkt'), or the planar system's ('planar_square' for four, else 'planar_kkt')."""
    if distribution == "planar":
        return "planar_square" if n == 4 else "planar_kkt"
    return "square" if n == 3 else "kkt"


def _is_planar(kind: str) -> bool:
    return kind.startswith("planar_")


def _model(mech: Mechanism, spine: str, kind: str):
    """The equations a kind of Newton system solves: the GeneralModel, or the PlanarSystem."""
    return planar_system(mech, spine) if _is_planar(kind) else build_general(mech, spine)


def _kkt(gm, zeta, lam, q):
    return kkt_equations(gm.residual(zeta, q), zeta, lam, gm.t_slice)


def kkt_equations(g, zeta, lam, t_slice):
    """[grad (f + lambda^T g); g] of the min-norm f = sum (T / T_scale)^2 / 2, T = zeta[t_slice]."""
    f = 0.5 * ca.sumsqr(zeta[t_slice])
    return ca.vertcat(ca.gradient(f + ca.dot(lam, g), zeta), g)


def pinned_kkt_equations(g, zeta, lam, t_slice, side, bound):
    """kkt_equations with an active set of the tension limits: the cables side_i = -1 (+1) pinned
    at their lower (upper) limit bound_i (scaled as T), their stationarity rows replaced by T_i =
    bound_i; side = 0 is kkt_equations. Its solution is the least sum (T / T_scale)^2 / 2 within
    tmin <= T <= tmax (limited_solve's) where `side` is that problem's active set."""
    stat = ca.gradient(0.5 * ca.sumsqr(zeta[t_slice]) + ca.dot(lam, g), zeta)
    pinned = side ** 2
    rows_T = (1 - pinned) * stat[t_slice] + pinned * (zeta[t_slice] - bound)
    return ca.vertcat(stat[:t_slice.start], rows_T, stat[t_slice.stop:zeta.numel()], g)


def multipliers(gm, zeta, q):
    """Least-squares multipliers at zeta of a model's KKT system (least_squares_multipliers)."""
    z = gm.sym("z", gm.nz)
    p = gm.sym("p", len(general.Q_NAMES))
    return ca.Function("multipliers", [z, p], [least_squares_multipliers(gm.residual(z, p), z, gm.t_slice)])(zeta, q)


def least_squares_multipliers(g, zeta, t_slice):
    """lambda of kkt_equations that best meets its stationarity at zeta: J J^T lambda = -J grad f
    (J = dg/dzeta, f = sum (T / T_scale)^2 / 2, T = zeta[t_slice])."""
    J = ca.jacobian(g, zeta)
    grad = ca.gradient(0.5 * ca.sumsqr(zeta[t_slice]), zeta)
    return -ca.solve(J @ J.T + 1e-12 * ca.DM.eye(g.numel()), J @ grad)


def newton_system(mech: Mechanism, spine: str, kind: str):
    """(F(w, q), model) of the Newton system of one pose; w = zeta, or (zeta, lambda) for the KKT
    (kind 'square' or 'kkt'; 'planar_' before either: the PlanarSystem's), built once per
    mechanism physics."""
    return _newton_system(general.physics(mech), spine, kind)


@functools.lru_cache(maxsize=32)
def _newton_system(mech: Mechanism, spine: str, kind: str):
    gm = _model(mech, spine, kind)
    zeta = gm.sym("zeta", gm.nz)
    q = gm.sym("q", len(general.Q_NAMES))
    if kind.endswith("square"):
        return ca.Function(f"newton_{spine}_{kind}", [zeta, q], [gm.residual(zeta, q)], ["w", "q"], ["F"]), gm
    lam = gm.sym("lam", gm.ng)
    kkt = ca.Function("kkt", [zeta, lam, q], [_kkt(gm, zeta, lam, q)])
    w = gm.sym("w", gm.nz + gm.ng)
    return ca.Function(f"newton_{spine}_{kind}", [w, q], [kkt(w[:gm.nz], w[gm.nz:], q)], ["w", "q"], ["F"]), gm


def _rod_start(mech: Mechanism, lin, zeta_lin, q):
    """The rod's zeta from a linear-spine solution: same offset, twist and tensions; its loads."""
    rm = build_general(mech, "rod")
    z = zeta_lin * ca.DM(lin.scale)
    F_tip, M_tip = lin.loads(zeta_lin, q)
    zr = ca.vertcat(z[:3], F_tip[0], F_tip[1], -F_tip[2], M_tip, z[lin.t_slice])
    return zr / ca.DM(rm.scale)


def _start(mech: Mechanism, spine: str, kind: str, q):
    """w0 of the Newton system: the straight-spine guess (linear), or the linear solution (rod,
    elastica)."""
    F, gm = _newton_system(mech, "linear", kind)
    kkt = kind.endswith("kkt")
    w0 = gm.start(q)
    if kkt:
        w0 = ca.vertcat(w0, multipliers(gm, w0, q))
    if spine == "linear":
        return w0
    rf = ca.rootfinder("newton_linear_start", "fast_newton", F, {"abstol": NEWTON_TOL, "max_iter": 30, "error_on_fail": False})
    zeta_lin = rf(w0, q)[:gm.nz]
    if spine == "elastica":
        zeta_el = _elastica_start(mech, zeta_lin, q)
        return ca.vertcat(zeta_el, multipliers(_model(mech, spine, kind), zeta_el, q)) if kkt else zeta_el
    if _is_planar(kind):
        zeta_rod = planar_system(mech, "rod").reduce(_rod_start(mech, build_general(mech, "linear"),
                                                                gm.expand(zeta_lin, q), q), q)
    else:
        zeta_rod = _rod_start(mech, gm, zeta_lin, q)
    if kkt:
        zeta_rod = ca.vertcat(zeta_rod, multipliers(_model(mech, "rod", kind), zeta_rod, q))
    return zeta_rod


def _outputs(gm, zeta, q):
    """One row per pose: zeta, the REPORT quantities, the scaled equation residual."""
    rep = gm.report(zeta, q)
    return ca.vertcat(zeta, *rep[:9], rep[9].T, rep[10].T, rep[11], rep[12],
                      ca.mmax(ca.fabs(gm.residual(zeta, q))))


def _kind_outputs(mech: Mechanism, spine: str, kind: str, zeta, q):
    """_outputs of the general model at the solution zeta of a kind's system (a planar one expanded;
    the elastica's, which has no general model, its own)."""
    if spine == "elastica":
        return _outputs(planar_system(mech, spine), zeta, q)
    if _is_planar(kind):
        zeta = planar_system(mech, spine).expand(zeta, q)
    return _outputs(build_general(mech, spine), zeta, q)


@functools.lru_cache(maxsize=32)
def newton_kernel(mech: Mechanism, spine: str, kind: str):
    """q (K x 7) -> K rows of _outputs, by Newton from _start; compiled."""
    F, gm = _newton_system(mech, spine, kind)
    q = ca.MX.sym("q", len(general.Q_NAMES))
    rf = ca.rootfinder(f"rf_{spine}_{kind}", "fast_newton", F, {"abstol": NEWTON_TOL, "max_iter": 40, "error_on_fail": False})
    w = rf(_start(mech, spine, kind, q), q)
    one = ca.Function(f"general_{spine}_{kind}", [q], [_kind_outputs(mech, spine, kind, w[:gm.nz], q)])
    return _row_kernel(f"general_{spine}_{kind}", one, large=spine != "linear")


def _row_kernel(name: str, f: ca.Function, large: bool = False):
    """f (one vector in, one out) over the rows of a matrix: compiled C loops, or the VM."""
    if cache.jit_enabled():
        try:
            return kernels.MapLoop(name, f, 2, kernels.LARGE_FLAGS if large else kernels.FLAGS)
        except cache.CompileError as err:
            cache.fallback(name, err)
    return kernels.VMMap(f)


@functools.lru_cache(maxsize=32)
def _continuation_rootfinder(mech: Mechanism, spine: str, kind: str):
    F, gm = _newton_system(mech, spine, kind)
    return ca.rootfinder(f"continue_{spine}_{kind}", "newton", F,
                         {"abstol": NEWTON_TOL, "max_iter": 60, "error_on_fail": False}), gm


@functools.lru_cache(maxsize=32)
def _row_function(mech: Mechanism, spine: str, kind: str = "kkt"):
    """(zeta of the kind's system, q) -> the row of _outputs (every non-planar kind: the general zeta)."""
    gm = _model(mech, spine, kind)
    zeta = gm.sym("zeta", gm.nz)
    q = gm.sym("q", len(general.Q_NAMES))
    return ca.Function("general_row", [zeta, q], [_kind_outputs(mech, spine, kind, zeta, q)])


@functools.lru_cache(maxsize=32)
def _start_function(mech: Mechanism, spine: str, kind: str):
    q = ca.MX.sym("q", len(general.Q_NAMES))
    return ca.Function("general_start", [q], [_start(mech, spine, kind, q)])


def _continue(mech: Mechanism, spine: str, kind: str, q: np.ndarray, near=None) -> np.ndarray:
    """Newton continued in theta_p (for the poses the batch lost) in steps of theta_p /
    CONTINUATION_STEPS: from `near` = (theta_p, row of _outputs) of a solved pose of the same
    theta_s, height, payload and radii at a smaller bend, else from the straight spine."""
    rf, gm = _continuation_rootfinder(mech, spine, kind)
    if near is None:
        frm, w = 0.0, np.array(_start_function(mech, spine, kind)(np.r_[q[0], 0.0, q[2:]])).ravel()
    else:
        frm, w = near[0], np.array(_row_start(mech, spine, kind)(near[1], np.r_[q[0], near[0], q[2:]])).ravel()
    steps = max(1, int(math.ceil((q[1] - frm) / q[1] * CONTINUATION_STEPS - 1e-9))) if q[1] > 0 else 1
    for theta_p in np.linspace(frm, q[1], steps + 1)[1:]:
        w = np.array(rf(w, np.r_[q[0], theta_p, q[2:]])).ravel()
    return np.array(_row_function(mech, spine, kind)(w[:gm.nz], q)).ravel()


def row_start(mech: Mechanism, spine: str, kind: str) -> ca.Function:
    """_row_start of a mechanism's physics (design's NLP blocks start from it)."""
    return _row_start(general.physics(mech), spine, kind)


@functools.lru_cache(maxsize=32)
def _row_start(mech: Mechanism, spine: str, kind: str) -> ca.Function:
    """(row of _outputs, q) -> w of the kind's Newton system at that solution (its zeta reduced
    from the general one for a planar kind, the KKT's multipliers by least squares)."""
    row_model, sys_model = _row_model(mech, spine), _model(mech, spine, kind)
    row = row_model.sym("row", row_model.nz)
    q = row_model.sym("q", len(general.Q_NAMES))
    zeta = sys_model.reduce(row, q) if _is_planar(kind) and spine != "elastica" else row
    w = ca.vertcat(zeta, multipliers(sys_model, zeta, q)) if kind.endswith("kkt") else zeta
    return ca.Function("row_start", [row, q], [w])


def _nearest_solved(q: np.ndarray, solved: np.ndarray, k: int):
    """The solved pose of q[k]'s theta_s, height, payload and radii with the largest smaller bend."""
    same = solved & (q[:, 1] < q[k, 1]) & (q[:, [0, 2, 3, 4, 5, 6]] == q[k, [0, 2, 3, 4, 5, 6]]).all(axis=1)
    return None if not same.any() else int(np.flatnonzero(same)[np.argmax(q[same, 1])])


@dataclass(frozen=True)
class Rows:
    """Solved poses as columns (K rows): zeta, the REPORT fields, the scaled equation residual."""
    n: int
    nz: int
    data: np.ndarray

    def field(self, name: str) -> np.ndarray:
        i = REPORT.index(name)
        if i < 9:
            return self.data[:, self.nz + i]
        base = self.nz + 9
        if name == "T":
            return self.data[:, base:base + self.n]
        if name == "l":
            return self.data[:, base + self.n:base + 2 * self.n]
        return self.data[:, base + 2 * self.n + (i - 11)]

    @property
    def equations(self) -> np.ndarray:
        return self.data[:, -1]

    @property
    def zeta(self) -> np.ndarray:
        return self.data[:, :self.nz]


def _converged(data: np.ndarray) -> np.ndarray:
    """Rows whose numbers are finite and whose scaled equations (last column) are solved. (CasADi's
    mmax of a NaN is -inf, so finiteness is checked on the whole row.)"""
    return np.isfinite(data).all(axis=1) & (data[:, -1] <= CONVERGED_TOL)


def newton_rows(mech: Mechanism, spine: str, kind: str, q: np.ndarray) -> tuple[Rows, np.ndarray]:
    """Solve K poses q (K x 7) by Newton; (rows, converged mask)."""
    mech = general.physics(mech)
    gm = _row_model(mech, spine)
    data = newton_kernel(mech, spine, kind)(q)
    # A far root (off_branch) is as lost as no root: the path in theta_p leads to the physical one
    # (hex60's rod at 74-75 deg of bend towards a cable). It starts from the nearest smaller bend
    # the batch solved (a workspace grid's lost poses are its largest bends), else from straight.
    lost = lambda d, t0s: ~_converged(d) | off_branch(Rows(gm.n, gm.nz, d), t0s)    # noqa: E731
    solved = ~lost(data, q[:, 2])
    for k in sorted(np.flatnonzero(~solved), key=lambda i: q[i, 1]):       # smaller bends first
        j = _nearest_solved(q, solved, k)
        if j is not None:
            data[k] = _continue(mech, spine, kind, q[k], (q[j, 1], data[j, :gm.nz]))
        if j is None or lost(data[k:k + 1], q[k:k + 1, 2])[0]:
            data[k] = _continue(mech, spine, kind, q[k])
        solved[k] = not lost(data[k:k + 1], q[k:k + 1, 2])[0]
    ok = _converged(data)
    return Rows(gm.n, gm.nz, data), ok


def _row_model(mech: Mechanism, spine: str):
    """The model whose zeta leads a row of _outputs: the general one, the elastica's planar system."""
    return planar_system(mech, spine) if spine == "elastica" else build_general(mech, spine)


def off_branch(rows: Rows, t0s: np.ndarray) -> np.ndarray:
    """Poses on one of the balance's far roots (the platform turned by whole turns, the top swung
    past the base): the physical one keeps the twist within 90 deg and the offset within the height."""
    with np.errstate(invalid="ignore"):
        return (np.abs(rows.field("twist")) > math.pi / 2) | (np.hypot(rows.field("s0"), rows.field("s_perp")) > t0s)


# --- NLPs with the tension limits -----------------------------------------------------------------

@functools.lru_cache(maxsize=16)
def _limited_nlp(mech: Mechanism, spine: str, stage: str):
    """An NLP over BLOCK poses; p = (q[7 x BLOCK], tmin, tmax, level[BLOCK]) scaled.

    stage 'elastic':  min sum f_k + W sum s_k,  tmin - s_k <= T <= tmax + s_k, s_k >= 0
    stage 'margin':   max sum t_k,              tmin + t_k <= T <= tmax - t_k
    stage 'keep':     min sum f_k,              tmin + level_k <= T <= tmax - level_k
    with f = sum (T / T_scale)^2 / 2 and every pose's equations as constraints.
    """
    gm = build_general(mech, spine)
    Z = ca.MX.sym("Z", gm.nz, BLOCK)
    extra = ca.MX.sym("e", 1, BLOCK)
    P = ca.MX.sym("P", len(general.Q_NAMES), BLOCK)
    lim = ca.MX.sym("lim", 2)
    level = ca.MX.sym("level", 1, BLOCK)
    eqs = ca.vec(gm.residual.map(BLOCK)(Z, P))
    T = Z[gm.t_slice, :]
    f = 0.5 * ca.sumsqr(T)
    ones = ca.DM.ones(gm.n, 1)
    if stage == "elastic":
        obj = f + ELASTIC_WEIGHT * ca.sum2(extra)
        low, high = T - lim[0] + ones @ extra, lim[1] + ones @ extra - T
    elif stage == "margin":
        obj = -ca.sum2(extra)
        low, high = T - lim[0] - ones @ extra, lim[1] - ones @ extra - T
    else:
        obj = f
        low, high = T - lim[0] - ones @ level, lim[1] - ones @ level - T
    g = ca.vertcat(eqs, ca.vec(low), ca.vec(high))
    x = ca.vertcat(ca.vec(Z), ca.vec(extra))
    p = ca.vertcat(ca.vec(P), lim, ca.vec(level))
    from .problem import nlp_solver
    solver = nlp_solver(f"limited_{spine}_{stage}", {"x": x, "p": p, "f": obj, "g": g}, "ipopt",
                        {"ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.max_iter": 300,
                         "ipopt.mu_strategy": "adaptive"},
                        # Compiling the rod's NLP (second derivatives through its integration)
                        # takes ~50 s: more than its solves take in the VM on a workspace grid.
                        jit=spine == "linear")
    return solver, gm


def limited_solve(mech: Mechanism, spine: str, stage: str, q: np.ndarray, zeta0: np.ndarray,
                  level: np.ndarray | None = None):
    """Run _limited_nlp over the poses q (K x 7) from zeta0 (K x nz): (zeta, extra, ok per block)."""
    solver, gm = _limited_nlp(general.physics(mech), spine, stage)
    ts = gm.tension_scale()
    tmin = mech.limits.tension_min / ts
    tmax = math.inf if mech.limits.tension_max is None else mech.limits.tension_max / ts
    K = len(q)
    zeta = np.empty((K, gm.nz))
    extra = np.empty(K)
    ok = np.zeros(K, dtype=bool)
    level = np.zeros(K) if level is None else level / ts
    box = np.full(gm.nz, BOX["other"])
    box[:3] = BOX["offset"], BOX["offset"], BOX["twist"]
    for lo in range(0, K, BLOCK):
        idx = np.arange(lo, min(lo + BLOCK, K))
        pad = np.r_[idx, np.full(BLOCK - len(idx), idx[-1])]
        x0 = np.r_[np.clip(zeta0[pad], -box, box).ravel(), np.zeros(BLOCK)]
        n_g = gm.ng * BLOCK
        sol = solver(x0=x0, p=np.r_[q[pad].ravel(), tmin, tmax if math.isfinite(tmax) else 1e20, level[pad]],
                     lbx=np.r_[np.tile(-box, BLOCK), np.zeros(BLOCK) if stage == "elastic"
                               else np.full(BLOCK, -BOX["other"])],
                     ubx=np.r_[np.tile(box, BLOCK), np.full(BLOCK, BOX["other"])],
                     lbg=np.r_[np.zeros(n_g), np.zeros(2 * gm.n * BLOCK)],
                     ubg=np.r_[np.zeros(n_g), np.full(2 * gm.n * BLOCK, np.inf)])
        x = np.array(sol["x"]).ravel()
        zeta[idx] = x[:gm.nz * BLOCK].reshape(BLOCK, gm.nz)[:len(idx)]
        extra[idx] = x[gm.nz * BLOCK:][:len(idx)] * ts
        ok[idx] = solver.stats()["return_status"] == "Solve_Succeeded"
    return zeta, extra, ok


# --- planar on the paper's layout with the rod -----------------------------------------------------

PLANAR_Q = ("theta_p", "t0", "m", "h", "a", "b")


@functools.lru_cache(maxsize=8)
def _planar_rod(mech: Mechanism):
    """The rod's in-plane system on the paper's layout (SPEC 2's reduction with F2 unknown).

    zeta_p = (s0, F1, F2, M, S, delta) scaled; at theta_s = 0 the tensions T_i = (S + delta/2 c_i)
    l_i with c_i = cos(alpha_i) keep the out-of-plane balance at zero by the layout's symmetry,
    and the equations -- force along x and z, moment about y, the tip's x, z and rotation about y
    -- do not depend on theta_s. Returns (equations, start, expand): expand(zeta_p, q) is the
    general rod's zeta at the pose q (any theta_s).
    """
    rm = build_general(mech, "rod")
    scale = planar_rod_scale(mech)
    zp = ca.MX.sym("zeta_p", 6)
    q6 = ca.MX.sym("q6", 6)

    def full(zp_, q7):
        s0, F1, F2, M, S, delta = ca.vertsplit(zp_ * ca.DM(scale))
        theta_s = q7[0]
        cs, ss = ca.cos(theta_s), ca.sin(theta_s)
        alpha = np.array(mech.cable_angles)
        c = ca.cos(ca.DM(alpha).T - theta_s)
        R = general.platform_rotation(theta_s, q7[1], 0)
        p = ca.vertcat(s0 * cs, s0 * ss, q7[2])
        _, l, _ = general.cables(rm.layout, R, p, q7[5], q7[6])
        T = (S + delta / 2 * c) * l
        z = ca.vertcat(s0 * cs, s0 * ss, 0, F1 * cs, F1 * ss, F2, -M * ss, M * cs, 0, T.T)
        return z / ca.DM(rm.scale)
    q7 = ca.vertcat(0, q6)
    g = rm.residual(full(zp, q7), q7)
    eqs = ca.vertcat(g[0], g[2], g[4], g[6], g[8], g[10])
    equations = ca.Function("planar_rod_equations", [zp, q6], [eqs])
    from .model import build_model
    lin = build_model(mech).linear_inplane(*ca.vertsplit(q6))
    F2 = spring.compression_load(mech.spring, q6[1])
    start = ca.Function("planar_rod_start", [q6],
                        [ca.vertcat(lin[0], lin[1], F2, lin[2], lin[3], lin[4]) / ca.DM(scale)])
    qq = ca.MX.sym("q", 7)
    expand = ca.Function("planar_rod_expand", [zp, qq], [full(zp, qq)])
    return equations, start, expand


def planar_rod_expand(mech: Mechanism) -> ca.Function:
    """(zeta_p, q[7]) -> the general rod's zeta (scaled) of the paper's layout's planar rod."""
    return _planar_rod(general.physics(mech))[2]


def planar_rod_scale(mech: Mechanism) -> np.ndarray:
    """z = scale * zeta_p of the paper's layout's planar rod (_planar_rod), in the config's F0, L0 = t0."""
    F0, L0 = float(spring.compression_load(mech.spring, mech.t0)), mech.t0
    return np.array([0.1 * L0, 0.1 * F0, F0, 0.1 * F0 * L0, F0 / L0, F0 / L0])


@functools.lru_cache(maxsize=8)
def _planar_rod_kernel(mech: Mechanism):
    equations, start, _ = _planar_rod(mech)
    q6 = ca.MX.sym("q6", 6)
    rf = ca.rootfinder("planar_rod_rf", "fast_newton", equations, {"abstol": NEWTON_TOL, "max_iter": 40, "error_on_fail": False})
    z = rf(start(q6), q6)
    one = ca.Function("planar_rod", [q6], [ca.vertcat(z, ca.mmax(ca.fabs(equations(z, q6))))])
    return _row_kernel("planar_rod", one, large=True)


@functools.lru_cache(maxsize=8)
def _planar_rod_continuation(mech: Mechanism):
    equations, start, _ = _planar_rod(mech)
    return ca.rootfinder("planar_rod_continue", "newton", equations,
                         {"abstol": NEWTON_TOL, "max_iter": 60, "error_on_fail": False}), start


@functools.lru_cache(maxsize=8)
def _planar_rod_rows(mech: Mechanism):
    _, _, expand = _planar_rod(mech)
    rm = build_general(mech, "rod")
    zp = ca.MX.sym("zeta_p", 6)
    q = ca.MX.sym("q", 7)
    return ca.Function("planar_rod_rows", [zp, q], [_outputs(rm, expand(zp, q), q)])


def planar_rod_rows(mech: Mechanism, q: np.ndarray) -> tuple[Rows, np.ndarray]:
    """The rod with the planar distribution on the paper's layout at poses q (K x 7)."""
    mech = general.physics(mech)
    keys, inverse = np.unique(q[:, 1:], axis=0, return_inverse=True)
    inverse = inverse.ravel()
    sol = _planar_rod_kernel(mech)(keys)
    lost = ~_converged(sol)
    if lost.any():
        rf, start = _planar_rod_continuation(mech)
        equations = _planar_rod(mech)[0]
        for k in np.flatnonzero(lost):
            z = np.array(start(np.r_[0.0, keys[k, 1:]])).ravel()
            for theta_p in np.linspace(0.0, keys[k, 0], CONTINUATION_STEPS + 1)[1:]:
                z = np.array(rf(z, np.r_[theta_p, keys[k, 1:]])).ravel()
            sol[k] = np.r_[z, np.abs(np.array(equations(z, keys[k]))).max()]
    rm = build_general(mech, "rod")
    f = _planar_rod_rows(mech).map(len(q))
    data = np.array(f(sol[inverse, :6].T, q.T)).T
    ok = _converged(sol)[inverse] & _converged(data)
    return Rows(rm.n, rm.nz, data), ok


# --- planar on the other layouts where it exists ---------------------------------------------------

@dataclass(frozen=True)
class PlanarSystem:
    """The planar distribution's equations (SPEC 5: F_perp = M_perp = M_z = 0, s_perp = psi = 0)
    on an equally spaced layout with one radius each, other than the paper's.

    With T'_i = T_i / l_i, a cable's wrench per unit T' is a trigonometric polynomial of degree
    <= 2 in its angle alpha_i (A_i and b_i are linear in (cos, sin) of it, the moment bilinear).
    About the bending plane the in-plane components (along e_s and e_z, the moment about omega)
    see the even harmonics of T' in alpha_i - theta_s, the out-of-plane ones the odd ones,
    h1 = sum T'_i sin(alpha_i - theta_s) and h2 = sum T'_i sin 2(alpha_i - theta_s), and
    nothing else (N >= 5: no aliasing up to order 2). Three out-of-plane components in two
    unknowns: they are of rank two (the lines of the cables lie in a linear complex), so the six
    planar equations are of rank five, and the out-of-plane part is exactly h1 = h2 = 0 -- two
    rows decided from the layout instead of three of rank two. (Straight, the rank is one: h2 is
    not seen, and the least-norm tensions, equal by the symmetry about the axis, have none. At
    a = b and s0 = t0 tan(theta_p / 2) it is one too; h1 = h2 = 0 is the branch continuous in
    a and b.) With four cables order 2 aliases to the alternating sum sum T'_i cos 2(alpha_i -
    alpha_1), which enters both halves; setting it to zero is the paper's (13) (h1 = 0 is its
    (12)), so a turned four-cable layout is the paper's mechanism turned.

    zeta = (s0, T) (linear) or (s0, F1, F2, M, T) (rod), scaled as the general model's;
    residual (zeta, q) -> the three in-plane balance components (and the rod's three in-plane tip
    conditions) and the two odd rows: 5 (8) equations in N + 1 (N + 4) unknowns, square for
    N = 4, the least sum T^2 (distribution.py's KKT) for N >= 5. expand / reduce map zeta to the
    general model's zeta and back. The elastica, which has no general model, has its own
    `report` (see _planar_elastica) and neither expand nor reduce.
    """
    spine: str
    n: int
    nz: int
    ng: int
    t_slice: slice
    residual: ca.Function
    start: ca.Function | None
    expand: ca.Function | None
    reduce: ca.Function | None
    scale: np.ndarray               # z = scale * zeta
    report: ca.Function | None = None

    @property
    def sym(self):
        return ca.MX.sym if self.spine == "rod" else ca.SX.sym

    def tension_scale(self) -> float:
        return float(self.scale[self.t_slice][0])


#: The general model's entries the planar system keeps (scaled alike): s0 (and F1, F2, M).
_PLANAR_LEAD = {"linear": [0], "rod": [0, 3, 5, 7]}


def planar_system(mech: Mechanism, spine: str) -> PlanarSystem:
    """The PlanarSystem of a layout where `planar` exists (general.planar_exists), built once."""
    return _planar_system(general.physics(mech), spine)


@functools.lru_cache(maxsize=16)
def _planar_system(mech: Mechanism, spine: str) -> PlanarSystem:
    if spine == "elastica":
        return _planar_elastica(mech)
    gm = build_general(mech, spine)
    N, lead = gm.n, _PLANAR_LEAD[spine]
    scale = np.r_[gm.scale[lead], gm.scale[gm.t_slice]]
    nz = len(lead) + N
    Sym = ca.SX if spine == "linear" else ca.MX
    zeta, q = Sym.sym("zeta", nz), Sym.sym("q", len(general.Q_NAMES))
    cs, ss = ca.cos(q[0]), ca.sin(q[0])
    z = zeta * ca.DM(scale)
    s0, T = z[0], z[len(lead):]
    if spine == "linear":
        full = ca.vertcat(s0 * cs, s0 * ss, 0, T)
    else:
        F1, F2, M = z[1], z[2], z[3]
        full = ca.vertcat(s0 * cs, s0 * ss, 0, F1 * cs, F1 * ss, F2, -M * ss, M * cs, 0, T)
    full = full / ca.DM(gm.scale)
    g = gm.residual(full, q)
    rows = in_plane_rows(g, cs, ss, spine)
    R = general.platform_rotation(q[0], q[1], 0)
    _, lengths, _ = general.cables(gm.layout, R, ca.vertcat(s0 * cs, s0 * ss, q[2]), q[5], q[6])
    g_p = ca.vertcat(*rows, _odd_rows(mech, T.T, lengths, q[0]))
    residual = ca.Function(f"planar_{spine}_residual", [zeta, q], [g_p], ["zeta", "q"], ["g"])
    expand = ca.Function(f"planar_{spine}_expand", [zeta, q], [full], ["zeta", "q"], ["zeta_general"])
    zg = Sym.sym("zeta_general", gm.nz)
    w = zg * ca.DM(gm.scale)
    red = [w[0] * cs + w[1] * ss]
    if spine == "rod":
        red += [w[3] * cs + w[4] * ss, w[5], -w[6] * ss + w[7] * cs]
    reduce = ca.Function(f"planar_{spine}_reduce", [zg, q], [ca.vertcat(*red, w[gm.t_slice]) / ca.DM(scale)])
    start = ca.Function(f"planar_{spine}_start", [q], [reduce(gm.start(q), q)])
    return PlanarSystem(spine, N, nz, int(g_p.numel()), slice(len(lead), nz), residual, start, expand, reduce,
                        scale)


def in_plane_rows(g, cs, ss, spine: str) -> list:
    """The in-plane components of general.py's residual g in the bending plane of theta_s (cs,
    ss its cosine and sine): along e_s, along e_z, about the bending axis omega (and the rod's
    tip conditions likewise)."""
    rows = [cs * g[0] + ss * g[1], g[2], -ss * g[3] + cs * g[4]]
    if spine == "rod":
        rows += [cs * g[6] + ss * g[7], g[8], -ss * g[9] + cs * g[10]]
    return rows


def _odd_rows(mech: Mechanism, T, lengths, theta_s):
    """The planar system's two rows on the odd harmonics of T_i / l_i (PlanarSystem), scaled."""
    F0, L0 = float(spring.compression_load(mech.spring, mech.t0)), mech.t0
    Tp = T / lengths * (L0 / F0)
    alpha = ca.DM(np.array(mech.cable_angles)).T
    second = ca.cos(2 * (alpha - mech.cable_angles[0])) if len(mech.cable_angles) == 4 else ca.sin(2 * (alpha - theta_s))
    return ca.vertcat(ca.dot(Tp, ca.sin(alpha - theta_s)), ca.dot(Tp, second))


def _planar_elastica(mech: Mechanism) -> PlanarSystem:
    """The planar system with the paper's graph-form elastica (18) as the spine, collocated as on
    the paper's layout (model.build_elastica, mech.elastica_nodes = n): zeta = (s0, F1, M,
    s[n+1], T) scaled (planar_elastica_scale); planar_elastica_equations at the config's spring.
    Its report's spine residual is |(18)| between the nodes."""
    n = mech.elastica_nodes
    scale = planar_elastica_scale(mech)
    nz = len(scale)
    zeta, q = ca.SX.sym("zeta", nz), ca.SX.sym("q", len(general.Q_NAMES))
    t0 = q[2]
    F2, beta = spring.compression_load(mech.spring, t0), spring.rigidity(mech.spring, t0)
    g, (s0, F1, M, s, T, lengths, r6) = planar_elastica_equations(mech, zeta * ca.DM(scale), q, F2, beta)
    residual = ca.Function("planar_elastica_residual", [zeta, q], [g], ["zeta", "q"], ["g"])
    zero = ca.SX(0)
    report = ca.Function("planar_elastica_report", [zeta, q],
                         [s0, zero, zero, F1, zero, F2, M, zero, zero, T.T, lengths, ca.mmax(ca.fabs(r6)),
                          spring.elastica_offnode_residual(s, M, F1, s0, F2, beta, t0, n)],
                         ["zeta", "q"], list(REPORT))
    return PlanarSystem("elastica", mech.n_cables, nz, int(g.numel()), slice(n + 4, nz), residual,
                        None, None, None, scale, report)


def planar_elastica_scale(mech: Mechanism) -> np.ndarray:
    """z = scale * zeta of the planar elastica: (s0, F1, M, s[n+1], T) in the config's F0, L0 = t0."""
    F0, L0 = float(spring.compression_load(mech.spring, mech.t0)), mech.t0
    return np.r_[0.1 * L0, 0.1 * F0, 0.1 * F0 * L0, np.full(mech.elastica_nodes + 1, 0.1 * L0),
                 np.full(mech.n_cables, F0 / mech.n_cables)]


def planar_elastica_equations(mech: Mechanism, z, q, F2, beta):
    """The planar elastica's equations at z = (s0, F1, M, s[n+1], T) (SI) and the pose q, the
    spring's compression F2 and rigidity beta given (numbers, or the co-design's expressions):
    the in-plane balance (1')-(2') with F_tip = F1 e_s - F2 e_z, M_tip = M omega, the n + 3
    collocation and end rows of (18), the two odd rows -- n + 8 equations, scaled by the config's
    F0 = K (l0 - t0) and L0 = t0 -- and (s0, F1, M, s, T, lengths, the six balance components)."""
    layout = general.layout_of(mech)
    n = mech.elastica_nodes
    F0, L0 = float(spring.compression_load(mech.spring, mech.t0)), mech.t0
    theta_s, theta_p, t0, m, h, a, b = ca.vertsplit(q)
    s0, F1, M, s, T = z[0], z[1], z[2], z[3:n + 4], z[n + 4:]
    cs, ss = ca.cos(theta_s), ca.sin(theta_s)
    F_tip, M_tip = ca.vertcat(F1 * cs, F1 * ss, -F2), ca.vertcat(-M * ss, M * cs, 0)
    R = general.platform_rotation(theta_s, theta_p, 0)
    r6, lengths = general.balance(layout, R, ca.vertcat(s0 * cs, s0 * ss, t0), T.T, m, h, mech.gravity, a, b,
                                  F_tip, M_tip)
    inplane = ca.vertcat((cs * r6[0] + ss * r6[1]) / F0, r6[2] / F0, (-ss * r6[3] + cs * r6[4]) / (F0 * L0))
    spine_rows = spring.elastica_residual(s, M, F1, s0, F2, beta, t0, theta_p, n) / (F0 * L0)
    g = ca.vertcat(inplane, spine_rows, _odd_rows(mech, T.T, lengths, theta_s))
    return g, (s0, F1, M, s, T, lengths, r6)


def _elastica_start(mech: Mechanism, zeta_lin, q):
    """The planar elastica's zeta from the planar linear solution zeta_lin: its s0, loads and
    tensions, and its profile (20) at the collocation nodes."""
    el, lin = planar_system(mech, "elastica"), planar_system(mech, "linear")
    z = zeta_lin * ca.DM(lin.scale)
    F_tip, M_tip = build_general(mech, "linear").loads(lin.expand(zeta_lin, q), q)
    cs, ss, t0 = ca.cos(q[0]), ca.sin(q[0]), q[2]
    s0, F1, M = z[0], F_tip[0] * cs + F_tip[1] * ss, -M_tip[0] * ss + M_tip[1] * cs
    nodes = ca.DM(spring.chebyshev_nodes(mech.elastica_nodes)) * t0
    profile = spring.linear_profile(nodes, M, F1, s0, spring.compression_load(mech.spring, t0),
                                    spring.rigidity(mech.spring, t0), t0)
    return ca.vertcat(s0, F1, M, profile, z[1:]) / ca.DM(el.scale)


# --- the general solve ------------------------------------------------------------------------------

#: The out-of-plane quantities the planar distribution sets to zero (SPEC 5).
PLANAR_ZEROS = ("s_perp", "twist", "F_perp", "M_perp", "M_z")

#: A distribution within the limits exists where the elastic NLP's slack is below this (N).
SLACK_TOL = 1e-7


def _rows_at(mech: Mechanism, spine: str, zeta: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.array(_row_function(general.physics(mech), spine).map(len(q))(zeta.T, q.T)).T


def _outside(mech: Mechanism, T: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    upper = np.inf if mech.limits.tension_max is None else mech.limits.tension_max
    with np.errstate(invalid="ignore"):
        return ((T < mech.limits.tension_min - tol) | (T > upper + tol)).any(axis=1)


def solve_rows(mech: Mechanism, spine: str, distribution: str, q: np.ndarray):
    """Rows (see Rows), converged mask and a message per pose, for poses q (K x 7)."""
    messages = [""] * len(q)
    if distribution == "planar" and mech.is_paper_layout:
        rows, ok = planar_rod_rows(mech, q)
        return rows, ok, messages
    kind = _kind(mech.n_cables, distribution)
    rows, ok = newton_rows(mech, spine, kind, q)
    if kind != "kkt":
        return rows, ok, messages
    data = rows.data.copy()
    if distribution == "min-norm":
        redo = np.flatnonzero(ok & _outside(mech, rows.field("T")))
        if len(redo):
            zeta, slack, solved = limited_solve(mech, spine, "elastic", q[redo], rows.zeta[redo])
            within = solved & (slack <= SLACK_TOL)
            if within.any():
                data[redo[within]] = _rows_at(mech, spine, zeta[within], q[redo[within]])
            for k, s in zip(redo[~within], slack[~within]):
                messages[k] = (f"no tension distribution within the limits (least violation {s:.3g} N): "
                               "the least sum T^2 without them")
    else:   # centered
        idx = np.flatnonzero(ok)
        if len(idx):
            zeta, level, solved = limited_solve(mech, spine, "margin", q[idx], rows.zeta[idx])
            zeta2, _, solved2 = limited_solve(mech, spine, "keep", q[idx], zeta, level - 1e-9 * (1 + np.abs(level)))
            good = solved & solved2
            data[idx[good]] = _rows_at(mech, spine, zeta2[good], q[idx[good]])
            for k in idx[~good]:
                messages[k] = "the centered distribution's NLP did not converge: least sum T^2 shown"
                ok[k] = False
    return Rows(rows.n, rows.nz, data), ok & _converged(data), messages


def solve(mech: Mechanism, spine: str, distribution: str, ts, tp, t0s, ms, hs):
    """The general inverse statics of K poses (arrays of K): a Solutions with method 'newton'.

    A pose is `solved` when Newton (or the NLP with the limits) converged and the six balance
    components hold to RESIDUAL_RTOL (F2 + m g); `buckled` (linear spine, elastica) past the
    critical compression, `singular` just below it (statics.near_buckling; a solved pose within
    1 % of it says so); `failed`, with the reason, otherwise. Unsolved poses carry NaN.
    """
    from .result import Solutions
    from .statics import (ILL_CONDITIONED, RESIDUAL_RTOL, SPINE_RTOL, STATUS_DTYPE, collocation_message,
                          near_buckling, near_buckling_message, on_branch, s0_branch_message)
    n = len(ts)
    a, b = mech.base_radius, mech.platform_radius
    q = np.column_stack([ts, tp, t0s, ms, hs, np.full(n, a), np.full(n, b)])
    rows, ok, messages = solve_rows(mech, spine, distribution, q)
    F2 = rows.field("F2")
    residual = rows.field("r")
    scale = np.maximum(1.0, np.abs(np.nan_to_num(F2)) + ms * mech.gravity)
    status = np.full(n, "solved", dtype=STATUS_DTYPE)
    with np.errstate(invalid="ignore"):
        bad = ~ok | ~(residual <= RESIDUAL_RTOL * scale)
    newton_failed = bad & np.array([not m for m in messages], dtype=bool)     # no other reason given
    for k in np.flatnonzero(bad):
        status[k] = "failed"
        if newton_failed[k]:
            messages[k] = (f"Newton did not converge, also continued in theta_p from the straight spine "
                           f"(scaled equations {rows.equations[k]:.3g}, balance residual {residual[k]:.3g})")
    if spine in ("linear", "elastica"):
        x = np.asarray(spring.buckling_parameter(mech.spring, t0s), dtype=float)
        for k in np.flatnonzero(x >= 2 * math.pi):
            status[k] = "buckled"
            messages[k] = f"the compression exceeds the critical load (x = {x[k]:.4g} >= 2 pi)"
        # As statics._verdicts on the paper's layout: the column's loads grow like 1 / delta, so
        # just below the critical load a solved pose, or one whose Newton or balance misses its
        # tolerance (the ill-conditioning's symptom), is singular; a distribution that failed for
        # another reason (its limits, its NLP) keeps its verdict. The pose's own message, if any,
        # follows the word on buckling.
        near, warn = near_buckling(x)
        for k in np.flatnonzero((near & ((status == "solved") | newton_failed)) | (warn & (status == "solved"))):
            word = near_buckling_message(x[k]) + (f": {ILL_CONDITIONED}" if near[k] else "")
            messages[k] = word + (f"; {messages[k]}" if messages[k] else "")
            status[k] = "singular" if near[k] else status[k]
    if spine == "elastica":
        # As on the paper's layout (statics._verdicts): a collocation that does not resolve (18)
        # between its nodes is not a solution of (18), and s0 >= 0 for theta_p > 0.
        F2t0 = np.asarray(spring.compression_load(mech.spring, t0s), dtype=float) * t0s
        spine_r, s0 = rows.field("spine_r"), rows.field("s0")
        for k in np.flatnonzero(~(spine_r <= SPINE_RTOL * F2t0) & (status == "solved")):
            status[k] = "failed"
            messages[k] = collocation_message(spine_r[k], F2t0[k], mech.elastica_nodes)
        for k in np.flatnonzero(~on_branch(s0, tp, t0s) & (status == "solved")):
            status[k] = "failed"
            messages[k] = s0_branch_message(s0[k], tp[k])
    for k in np.flatnonzero(off_branch(rows, t0s) & (status == "solved")):
        status[k] = "failed"
        messages[k] = (f"off the physical branch: twist {rows.field('twist')[k]:.4g} rad, offset "
                       f"{np.hypot(rows.field('s0')[k], rows.field('s_perp')[k]):.4g} m (expected |twist| < 90 deg "
                       f"and an offset below t0 = {t0s[k]:.4g} m)")
    dead = status != "solved"

    def col(name):
        v = rows.field(name).astype(float).copy()
        if distribution == "planar" and name in PLANAR_ZEROS:
            # imposed by the distribution (the balance residual above is of the solution that
            # meets them): zero, not the rounding of s0 (cos, sin) turned back into the frame
            v[:] = 0.0
        v[dead] = np.nan
        return v
    T, l = col("T"), col("l")
    return Solutions(spine, "newton", mech.limits, ts, tp, t0s, ms, hs, col("s0"), col("F1"),
                     np.where(dead, np.nan, F2), col("M"), T, l, residual, rows.field("spine_r"), status,
                     np.zeros(n, dtype=int), tuple(messages), s_perp=col("s_perp"), twist=col("twist"),
                     F_perp=col("F_perp"), M_perp=col("M_perp"), M_z=col("M_z"), distribution=distribution,
                     mechanism=mech)
