"""Plain numpy/scipy implementations of the benchmark workloads (issue: `neckopt bench`).

What a competent engineer would write without neckopt: the same model (SPEC 2), vectorised with
numpy broadcasting (the full grid with its residual, and a lean closed form of the tensions
alone), shooting with `solve_ivp` + `fsolve` for the elastica, scipy's optimisers with finite
differences for the designs; the general mechanism (SPEC 5, linear spine) pose by pose, its six
balance equations in numpy under `scipy.optimize.root` (three cables) or SLSQP (min-norm). Independent of neckopt's CasADi code on purpose: the
benchmark compares answers as well as times.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate, optimize

from .config import Mechanism

_DIR = np.array([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, -1.0, 0.0]])   # anchor directions (x, y)


def _params(mech: Mechanism, t0: float):
    sp = mech.spring
    F2 = sp.rate * (sp.free_length - t0)
    beta = sp.beta0 * t0 / sp.free_length
    m, h = mech.payload.nominal
    return F2, beta, m, h, mech.gravity


def _geometry(ts, tp, t0, s0, a, b):
    """Cable vectors V (3, ..., 4) and arms R b_i (3, ..., 4); ts, tp, s0 broadcast."""
    c, s = np.cos(ts)[..., None], np.sin(ts)[..., None]
    cp, sp = np.cos(tp)[..., None], np.sin(tp)[..., None]
    vx, vy = b * _DIR[0], b * _DIR[1]
    wv = -s * vx + c * vy                                   # omega . v
    k = (1 - cp) * wv
    # Rodrigues: R v = v cos + (omega x v) sin + omega (omega . v)(1 - cos), omega = (-s, c, 0)
    arm = np.stack(np.broadcast_arrays(vx * cp - s * k, vy * cp + c * k, -(c * vx + s * vy) * sp))
    s0 = np.asarray(s0)[..., None]
    p = np.stack(np.broadcast_arrays(s0 * c, s0 * s, np.full_like(s0 * c, t0)))
    A = np.stack(np.broadcast_arrays(a * _DIR[0], a * _DIR[1], np.zeros(4)))
    return A.reshape(3, *([1] * (arm.ndim - 2)), 4) - arm - p, arm


def _balance(ts, tp, t0, s0, F1, M, Tp, V, arm, F2, m, h, g):
    """The six components of (1)-(2), shape (6, ...), with T'_i = Tp[..., i]."""
    c, s = np.cos(ts), np.sin(ts)
    pull = V * Tp
    force = pull.sum(axis=-1)
    zero = np.zeros(force.shape[1:])
    force = force - np.stack([F1 * c + zero, F1 * s + zero, m * g - F2 + zero])
    mom = np.cross(arm, pull, axis=0).sum(axis=-1)
    cable_couple = M - m * g * h * np.sin(tp)                # the gravity couple is along omega
    mom = mom - np.stack([-cable_couple * s + zero, cable_couple * c + zero, zero])
    return np.concatenate([force, mom])


def _inplane_root(mech: Mechanism, tp: np.ndarray, t0: float):
    """s0, F1, M per theta_p: (21)-(25) with the cancellation-free root."""
    F2, beta, m, h, g = _params(mech, t0)
    a, b = mech.base_radius, mech.platform_radius
    D1, e1, D2, e2 = _end_loads(F2, beta, t0)
    E1, E2 = e1 * np.tan(tp), e2 * np.tan(tp)
    F2p = F2 - m * g
    E2c = E2 - m * g * h * np.sin(tp)
    sp, cp = np.sin(tp), np.cos(tp)
    gap = a - b * cp
    lever = 2 * b * t0 ** 2 * cp - a * b ** 2 * sp ** 2
    A = 2 * b * sp * (F2p + t0 * D1 + D2)
    B = 2 * b * t0 * (F2p * cp + E1 * sp) + 2 * b * E2c * sp + lever * D1 - 2 * t0 * gap * D2
    C = lever * E1 - a * b * sp * gap * F2p - 2 * t0 * gap * E2c
    s0 = -2 * C / (B + np.sign(B) * np.sqrt(np.maximum(B ** 2 - 4 * A * C, 0)))
    return s0, D1 * s0 + E1, D2 * s0 + E2


def _end_loads(F2, beta, t0):
    """(D1, e1, D2, e2) of the linear column's end conditions (21)-(22): F1 = D1 s0 + e1 s'(t0),
    M = D2 s0 + e2 s'(t0)."""
    k = math.sqrt(F2 / beta)
    x = k * t0
    cx, sx = math.cos(x), math.sin(x)
    P = np.array([[1 - cx, sx / k - t0 * cx], [k * sx, cx + x * sx - 1]])
    Pinv = np.linalg.inv(P)
    # P (M, F1) + c s0 + d s'(t0) = 0  ->  (M, F1) = D s0 + e s'(t0)
    D = -Pinv @ np.array([-F2 * cx, F2 * k * sx])
    e = Pinv[:, 1] * F2
    return D[1], e[1], D[0], e[0]


def linear_inplane(mech: Mechanism, tp: np.ndarray, t0: float):
    """s0, F1, M, S, delta per theta_p: (21)-(25) with the cancellation-free root."""
    s0, F1, M = _inplane_root(mech, tp, t0)
    S, delta = _cable_split(mech, tp, t0, s0, F1, M)
    return s0, F1, M, S, delta


def _cable_split(mech, tp, t0, s0, F1, M):
    """(S, delta) of T'_i = S + delta c_i / 2 from the z force and the omega moment (at theta_s = 0)."""
    F2, _, m, h, g = _params(mech, t0)
    ts = np.zeros_like(tp)
    V, arm = _geometry(ts, tp, t0, s0, mech.base_radius, mech.platform_radius)
    cos_i = _DIR[0]                                          # c_i at theta_s = 0
    zero = np.zeros_like(tp)
    r0 = _balance(ts, tp, t0, s0, F1, M, zero[..., None] + 0 * cos_i, V, arm, F2, m, h, g)
    rS = _balance(ts, tp, t0, s0, F1, M, 1 + 0 * cos_i + zero[..., None], V, arm, F2, m, h, g) - r0
    rd = _balance(ts, tp, t0, s0, F1, M, cos_i / 2 + zero[..., None], V, arm, F2, m, h, g) - r0
    rows = [2, 4]                                           # z force, y (= omega) moment
    J = np.stack([np.stack([rS[r], rd[r]], -1) for r in rows], -2)
    Sd = np.linalg.solve(J, -np.stack([r0[r] for r in rows], -1)[..., None])[..., 0]
    return Sd[..., 0], Sd[..., 1]


def grid_tensions(mech, ts, tp, t0, s0, F1, M, S, delta):
    """T, l (NP, NS, 4) and the balance residual (NP, NS) on the tensor grid ts x tp."""
    F2, _, m, h, g = _params(mech, t0)
    TS, TP = ts[None, :], tp[:, None]
    V, arm = _geometry(TS, TP, t0, s0[:, None], mech.base_radius, mech.platform_radius)
    l = np.sqrt((V * V).sum(axis=0))
    cos_i = np.stack([np.sin(TS), -np.cos(TS), -np.sin(TS), np.cos(TS)], -1)
    Tp = S[:, None, None] + delta[:, None, None] / 2 * cos_i
    r = _balance(TS, TP, t0, s0[:, None], F1[:, None], M[:, None], Tp, V, arm, F2, m, h, g)
    return Tp * l, l, np.abs(r).max(axis=0)


def linear_grid(mech: Mechanism, ts, tp, t0):
    """The linear model on the grid: (s0, F1, M) per theta_p, T, l, residual per pose."""
    s0, F1, M, S, delta = linear_inplane(mech, tp, t0)
    T, l, r = grid_tensions(mech, ts, tp, t0, s0, F1, M, S, delta)
    return s0, F1, M, T, l, r


def linear_tensions(mech: Mechanism, ts, tp, t0):
    """Only the tensions T (NP, NS, 4) of the linear model on the grid ts x tp: the lean closed form.

    s0 from the cancellation-free root of (25); S and delta from the z force and the omega moment
    at theta_s = 0, a 2 x 2 system solved by Cramer's rule; per pose only the lengths. In the
    bending frame (e_s, omega, e_z) cable i has V_i = (c_i (a - b cos) - s0, (a - b) w_i,
    b c_i sin - t0) with c_i, w_i = cos, sin(alpha_i - theta_s).
    """
    F2, _, m, h, g = _params(mech, t0)
    a, b = mech.base_radius, mech.platform_radius
    s0, _, M = _inplane_root(mech, tp, t0)
    sp, cp = np.sin(tp), np.cos(tp)
    # With c = (0, -1, 0, 1) at theta_s = 0 (sum c = sum c^3 = 0, sum c^2 = 2):
    #   z force:       -4 t0 S + b sin delta                 = m g - F2
    #   omega moment:  -2 a b sin S + b (s0 sin + t0 cos) delta = M - m g h sin
    r1, r2 = m * g - F2, M - m * g * h * sp
    a21, a22 = -2 * a * b * sp, b * (s0 * sp + t0 * cp)
    det = -4 * t0 * a22 - b * sp * a21
    S = (r1 * a22 - b * sp * r2) / det
    delta = (-4 * t0 * r2 - a21 * r1) / det
    c = np.stack([np.sin(ts), -np.cos(ts), -np.sin(ts), np.cos(ts)], -1)         # (NS, 4)
    w = np.stack([np.cos(ts), np.sin(ts), -np.cos(ts), -np.sin(ts)], -1)
    col = (slice(None), None, None)
    vx = (a - b * cp)[col] * c - s0[col]
    vz = (b * sp)[col] * c - t0
    vy2 = ((a - b) * w) ** 2
    return (S[col] + delta[col] / 2 * c) * np.sqrt(vx * vx + vy2 + vz * vz)


# --- the general mechanism (SPEC 5), linear spine, pose by pose -------------------------------

@dataclass(frozen=True)
class _Spine:
    """What every pose of _LinearPose shares: the linear spine's constants and the layout."""
    F2: float
    t0: float
    weight: float
    h: float
    D1: float
    e1: float
    D2: float
    e2: float
    torsion: float            # C / t0 = C0 / l0
    A: np.ndarray             # base anchors, 3 x N
    b: np.ndarray             # platform radii, N
    gamma: np.ndarray         # platform angles, N

    @classmethod
    def of(cls, mech: Mechanism, t0: float) -> "_Spine":
        F2, beta, m, h, g = _params(mech, t0)
        return cls(F2, t0, m * g, h, *_end_loads(F2, beta, t0), mech.spring.C0 / mech.spring.free_length,
                   mech.base_anchors(), np.array(mech.platform_radii_all), np.array(mech.platform_angles))


class _LinearPose:
    """The six balance components (1')-(2') of one pose (theta_s, theta_p) of any layout with the
    linear spine, in x = (p_x / t0, p_y / t0, psi, T / F2) (forces over F2, moments over F2 t0).

    SPEC 5 in the bending frame: (s0, F1, M) obey the paper's end conditions with the top slope
    tan(theta_p), (s_perp, F_perp, M_perp) the same with slope 0, and the torsion
    M_z cos(theta_p) - M_perp sin(theta_p) = C psi / t0 with C = C0 t0 / l0; so the loads are
    explicit in x and the unknowns are the offset, the twist and the N tensions.
    """

    def __init__(self, spine: _Spine, theta_s: float, theta_p: float):
        self.s = spine
        tan_p = math.tan(theta_p)
        self.E1, self.E2 = spine.e1 * tan_p, spine.e2 * tan_p
        self.sp, self.cp = math.sin(theta_p), math.cos(theta_p)
        cs, ss = math.cos(theta_s), math.sin(theta_s)
        self.e_s, self.omega = np.array([cs, ss, 0.0]), np.array([-ss, cs, 0.0])
        # Rodrigues about omega by theta_p: R v = v cos + (omega x v) sin + omega (omega . v)(1 - cos)
        W = np.array([[0.0, 0.0, cs], [0.0, 0.0, ss], [-cs, -ss, 0.0]])
        R = np.eye(3) * self.cp + W * self.sp + np.outer(self.omega, self.omega) * (1 - self.cp)
        self.R2 = R[:, :2]
        # The weight and its couple (R h e_z) x (0, 0, -m g), with F2's e_z part of F_tip
        self.offset = np.r_[0.0, 0.0, spine.F2 - spine.weight,
                            np.cross(spine.h * R[:, 2], [0.0, 0.0, -spine.weight])]

    def residual(self, x):
        s = self.s
        px, py, psi = x[0] * s.t0, x[1] * s.t0, x[2]
        T = x[3:] * s.F2
        s0, s_perp = px * self.e_s[0] + py * self.e_s[1], px * self.omega[0] + py * self.omega[1]
        F1, M = s.D1 * s0 + self.E1, s.D2 * s0 + self.E2
        F_perp, M_perp = s.D1 * s_perp, s.D2 * s_perp
        M_z = (s.torsion * psi + M_perp * self.sp) / self.cp
        F_xy = F1 * self.e_s + F_perp * self.omega          # F_tip = F_xy - F2 e_z
        M_xy = M * self.omega - M_perp * self.e_s            # M_tip = M_xy + M_z e_z
        angle = s.gamma + psi
        rx, ry, rz = self.R2 @ (s.b * np.array([np.cos(angle), np.sin(angle)]))
        vx, vy, vz = s.A[0] - rx - px, s.A[1] - ry - py, -rz - s.t0
        f = T / np.sqrt(vx * vx + vy * vy + vz * vz)
        fx, fy, fz = vx * f, vy * f, vz * f
        g = np.array([fx.sum() - F_xy[0], fy.sum() - F_xy[1], fz.sum(),
                      (ry * fz - rz * fy).sum() - M_xy[0], (rz * fx - rx * fz).sum() - M_xy[1],
                      (rx * fy - ry * fx).sum() - M_z]) + self.offset
        g[:3] /= s.F2
        g[3:] /= s.F2 * s.t0
        return g

    def straight_start(self):
        """Straight spine, no offset or twist, the compression shared equally by the cables."""
        n = len(self.s.b)
        return np.r_[0.0, 0.0, 0.0, np.full(n, (1 - self.s.weight / self.s.F2) / n)]


def _pose_grid(mech: Mechanism, ts, tp, t0, solve_one, warm: bool):
    """solve_one(pose, x0) -> x (NaN where it failed) at every pose of ts x tp (theta_s fastest);
    tensions (NP * NS, N). warm: each pose starts from the previous solved one (a row's first from
    the first of the row before), else from the straight-spine guess."""
    spine = _Spine.of(mech, t0)
    T = np.empty((len(tp), len(ts), mech.n_cables))
    row_start = None
    for j, theta_p in enumerate(tp):
        x = row_start
        for k, theta_s in enumerate(ts):
            pose = _LinearPose(spine, theta_s, theta_p)
            found = solve_one(pose, pose.straight_start() if x is None else x)
            T[j, k] = found[3:] * spine.F2
            if warm and np.isfinite(found).all():
                x = found
                if k == 0:
                    row_start = x
    return T.reshape(-1, mech.n_cables)


#: A pose counts as solved where the scaled balance holds to this (F2 ~ 69 N: ~1e-10 N).
POSE_TOL = 1e-12


def general_root_grid(mech: Mechanism, ts, tp, t0):
    """N = 3 (square): `scipy.optimize.root` (MINPACK hybrd, finite differences) per pose."""
    def solve_one(pose, x0):
        sol = optimize.root(pose.residual, x0, method="hybr", options={"xtol": 1e-12})
        # hybrd reports "not making good progress" when it reaches the solution to round-off
        # before its step test: the residual decides.
        return sol.x if np.abs(sol.fun).max() <= POSE_TOL else np.full_like(x0, np.nan)
    return _pose_grid(mech, ts, tp, t0, solve_one, warm=True)


def general_minnorm_grid(mech: Mechanism, ts, tp, t0):
    """N > 3: least sum T^2 subject to the six equations and T >= tension_min, SLSQP per pose.

    Each pose starts from the straight-spine guess: started from its neighbour, SLSQP's stopping
    test (the objective changes by less than ftol) fires while the tensions are still ~1e-6
    (relative) off -- measured on hex60, where sum T^2 hardly changes with theta_s.
    """
    lower = mech.limits.tension_min

    def solve_one(pose, x0):
        bounds = [(None, None)] * 3 + [(lower / pose.s.F2, None)] * mech.n_cables
        sol = optimize.minimize(lambda x: x[3:] @ x[3:], x0, jac=lambda x: np.r_[0.0, 0.0, 0.0, 2 * x[3:]],
                                method="SLSQP", bounds=bounds, constraints=[{"type": "eq", "fun": pose.residual}],
                                options={"ftol": 1e-12, "maxiter": 200})
        return sol.x if sol.success and np.abs(pose.residual(sol.x)).max() <= POSE_TOL else np.full_like(x0, np.nan)
    return _pose_grid(mech, ts, tp, t0, solve_one, warm=False)


# --- elastica by shooting --------------------------------------------------------------------

def _shoot(M, F1, s0, F2, beta, t0, rtol=1e-10):
    """Integrate (18) from the clamped base; return s(t0) - s0 and s'(t0)."""
    def rhs(t, y):
        return [y[1], (M + F2 * (s0 - y[0]) + F1 * (t0 - t)) * (1 + y[1] ** 2) ** 1.5 / beta]
    sol = integrate.solve_ivp(rhs, (0, t0), [0.0, 0.0], method="DOP853", rtol=rtol, atol=rtol * 1e-2)
    return sol.y[0, -1] - s0, sol.y[1, -1]


def elastica_inplane(mech: Mechanism, tp: np.ndarray, t0: float, start=None, rtol=1e-10):
    """s0, F1, M, S, delta per theta_p: fsolve on shooting + the in-plane balance, from the linear model."""
    F2, beta, m, h, g = _params(mech, t0)
    lin = np.column_stack(linear_inplane(mech, tp, t0) if start is None else start)
    out = np.empty_like(lin)
    scale = np.array([0.1 * t0, 0.1 * F2, 0.1 * F2 * t0, F2 / t0, F2 / t0])
    for j, theta_p in enumerate(tp):
        def equations(z):
            s0, F1, M, S, delta = z * scale
            end, slope = _shoot(M, F1, s0, F2, beta, t0, rtol)
            V, arm = _geometry(np.zeros(1), np.array([theta_p]), t0, np.array([s0]),
                               mech.base_radius, mech.platform_radius)
            Tp = S + delta / 2 * _DIR[0]
            r = _balance(0.0, theta_p, t0, s0, F1, M, Tp, V, arm, F2, m, h, g)[:, 0]
            return [end / (0.1 * t0), slope - math.tan(theta_p), r[0] / F2, r[2] / F2, r[4] / (F2 * t0)]
        z, _, ier, msg = optimize.fsolve(equations, lin[j] / scale, xtol=1e-12, full_output=True)
        out[j] = z * scale if ier == 1 else np.nan
    return tuple(out.T)


def elastica_grid(mech: Mechanism, ts, tp, t0):
    s0, F1, M, S, delta = elastica_inplane(mech, tp, t0)
    T, l, r = grid_tensions(mech, ts, tp, t0, s0, F1, M, S, delta)
    return s0, F1, M, T, l, r


# --- designs -----------------------------------------------------------------------------------

def _with_radii(mech, a, b):
    return mech.replace(base_radius=float(a), platform_radius=float(b))


def average_objective(mech, ab, ts, tp, w, measure, inplane=linear_inplane):
    """Weighted mean of T_sum or T_max over quadrature nodes on the grid ts x tp (weights NP x NS)."""
    m2 = _with_radii(mech, *ab)
    T, _, _ = grid_tensions(m2, ts, tp, mech.t0, *inplane(m2, tp, mech.t0))
    value = T.sum(axis=-1) if measure == "sum" else T.max(axis=-1)
    return float((w * value).sum())


def design_average(mech, measure, ts, tp, w, start, inplane=linear_inplane):
    """L-BFGS-B with finite-difference gradients on the numpy objective, within the design box."""
    bounds = [mech.base_radius_bounds, mech.platform_radius_bounds]
    res = optimize.minimize(lambda x: average_objective(mech, x / 100, ts, tp, w, measure, inplane),
                            np.array(start) * 100, method="L-BFGS-B", bounds=[(lo * 100, hi * 100) for lo, hi in bounds],
                            options={"ftol": 1e-12, "gtol": 1e-9})
    return res.x / 100, res.fun, res


def design_minmax(mech, measure, ts, tp, start):
    """Nelder-Mead on the grid maximum of the measure, within the design box."""
    bounds = [mech.base_radius_bounds, mech.platform_radius_bounds]

    def worst(x):
        m2 = _with_radii(mech, *(x / 100))
        T, _, _ = grid_tensions(m2, ts, tp, mech.t0, *linear_inplane(m2, tp, mech.t0))
        return float((T.sum(axis=-1) if measure == "sum" else T.max(axis=-1)).max())
    res = optimize.minimize(worst, np.array(start) * 100, method="Nelder-Mead",
                            bounds=[(lo * 100, hi * 100) for lo, hi in bounds],
                            options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 2000})
    return res.x / 100, res.fun, res
