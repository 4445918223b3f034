"""Plain numpy/scipy implementations of the benchmark workloads (issue: `neckopt bench`).

What a competent engineer would write without neckopt: the same model (SPEC 2), vectorised with
numpy broadcasting, shooting with `solve_ivp` + `fsolve` for the elastica, scipy's optimisers
with finite differences for the designs. Independent of neckopt's CasADi code on purpose: the
benchmark compares answers as well as times.
"""
from __future__ import annotations

import math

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


def linear_inplane(mech: Mechanism, tp: np.ndarray, t0: float):
    """s0, F1, M, S, delta per theta_p: (21)-(25) with the cancellation-free root."""
    F2, beta, m, h, g = _params(mech, t0)
    a, b = mech.base_radius, mech.platform_radius
    k = math.sqrt(F2 / beta)
    x = k * t0
    cx, sx = math.cos(x), math.sin(x)
    P = np.array([[1 - cx, sx / k - t0 * cx], [k * sx, cx + x * sx - 1]])
    Pinv = np.linalg.inv(P)
    # P (M, F1) + c s0 + d = 0  ->  (M, F1) = D s0 + E
    D = -Pinv @ np.array([-F2 * cx, F2 * k * sx])
    E = -Pinv[:, 1:] * (-F2 * np.tan(tp))                  # 2 x NP
    D2, D1, E2, E1 = D[0], D[1], E[0], E[1]
    F2p = F2 - m * g
    E2c = E2 - m * g * h * np.sin(tp)
    sp, cp = np.sin(tp), np.cos(tp)
    gap = a - b * cp
    lever = 2 * b * t0 ** 2 * cp - a * b ** 2 * sp ** 2
    A = 2 * b * sp * (F2p + t0 * D1 + D2)
    B = 2 * b * t0 * (F2p * cp + E1 * sp) + 2 * b * E2c * sp + lever * D1 - 2 * t0 * gap * D2
    C = lever * E1 - a * b * sp * gap * F2p - 2 * t0 * gap * E2c
    s0 = -2 * C / (B + np.sign(B) * np.sqrt(np.maximum(B ** 2 - 4 * A * C, 0)))
    F1, M = D1 * s0 + E1, D2 * s0 + E2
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
