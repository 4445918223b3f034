"""Plain numpy/scipy forward statics (SPEC 6) for the `forward_trajectory` benchmark.

What a competent engineer would write without neckopt: the linear spine's forward equations with
every cable taut and rigid (l_i = L_i), in numpy, solved by `scipy.optimize.root` (MINPACK hybrd,
finite differences) once per command, each started from the previous answer (from a straight
spine where that fails). Independent of
neckopt's CasADi code on purpose: the benchmark compares the poses as well as the times. It does
not look for slack cables (the workload's path keeps all four taut).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from .baselines import _end_loads
from .config import Mechanism

#: A command counts as solved where the scaled equations hold to this.
COMMAND_TOL = 1e-11


class _Forward:
    """x = (tau_x, tau_y, t0 / t_ref, p_x / t_ref, p_y / t_ref, psi, T / F_ref): the tilt vector
    theta_p (cos, sin)(theta_s), height, offset, twist and tensions; g = six balance components
    (over F_ref, F_ref t_ref) and l_i - L_i (over t_ref)."""

    def __init__(self, mech: Mechanism):
        sp = mech.spring
        self.sp, self.g = sp, mech.gravity
        self.m, self.h = mech.payload.nominal
        self.t_ref = mech.t0
        self.F_ref = sp.rate * (sp.free_length - mech.t0)
        self.A = mech.base_anchors()
        self.B = mech.platform_anchors()

    def pose(self, x):
        tx, ty = x[0], x[1]
        tp = math.hypot(tx, ty)
        ts = math.atan2(ty, tx) if tp > 0 else 0.0
        return ts, tp, x[2] * self.t_ref, x[3] * self.t_ref, x[4] * self.t_ref, x[5]

    def residual(self, x, L):
        ts, tp, t0, px, py, psi = self.pose(x)
        T = x[6:] * self.F_ref
        sp = self.sp
        if not 0 < t0 < sp.free_length:
            # outside the linear column's domain: a large residual makes hybrd shrink its step
            return np.full(len(x), 1e6)
        F2 = sp.rate * (sp.free_length - t0)
        beta = sp.beta0 * t0 / sp.free_length
        D1, e1, D2, e2 = _end_loads(F2, beta, t0)
        cs, ss = math.cos(ts), math.sin(ts)
        slope_x, slope_y = math.tan(tp) * cs, math.tan(tp) * ss
        Fx, My = D1 * px + e1 * slope_x, D2 * px + e2 * slope_x
        Fy, Mx = D1 * py + e1 * slope_y, -(D2 * py + e2 * slope_y)
        K = np.array([[0.0, 0.0, cs], [0.0, 0.0, ss], [-cs, -ss, 0.0]])     # [omega]x
        Rb = np.eye(3) + math.sin(tp) * K + (1 - math.cos(tp)) * (K @ K)
        c, s = math.cos(psi), math.sin(psi)
        R = Rb @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        n = Rb[:, 2]
        Mz = (sp.C0 / sp.free_length * psi - Mx * n[0] - My * n[1]) / n[2]
        arms = R @ self.B
        p = np.array([px, py, t0])
        V = self.A - arms - p[:, None]
        l = np.sqrt((V * V).sum(axis=0))
        pulls = V * (T / l)
        weight = np.array([0.0, 0.0, -self.m * self.g])
        force = pulls.sum(axis=1) + weight - np.array([Fx, Fy, -F2])
        moment = np.cross(arms.T, pulls.T).sum(axis=0) + np.cross(self.h * R[:, 2], weight) - np.array([Mx, My, Mz])
        return np.r_[force / self.F_ref, moment / (self.F_ref * self.t_ref), (l - L) / self.t_ref]

    def start(self, L):
        d2 = ((self.A - self.B)[:2] ** 2).sum(axis=0)
        t0 = math.sqrt(max(float(np.mean(L ** 2 - d2)), (0.5 * self.t_ref) ** 2))
        F2 = self.sp.rate * (self.sp.free_length - t0)
        n = len(L)
        return np.r_[0.0, 0.0, t0 / self.t_ref, 0.0, 0.0, 0.0,
                     np.full(n, (F2 - self.m * self.g) / n / self.F_ref)]


def forward_trajectory(mech: Mechanism, lengths: np.ndarray) -> np.ndarray:
    """K commands (K x N) -> K x 6 poses (theta_s, theta_p, t0, p_x, p_y, psi) and K x N tensions;
    NaN rows where root did not solve the command."""
    f = _Forward(mech)
    poses = np.full((len(lengths), 6), np.nan)
    tensions = np.full(lengths.shape, np.nan)
    x = None
    for k, L in enumerate(lengths):
        for x0 in ([] if x is None else [x]) + [f.start(L)]:     # warm, then cold
            sol = optimize.root(f.residual, x0, args=(L,), method="hybr", options={"xtol": 1e-13})
            if np.abs(sol.fun).max() <= COMMAND_TOL:
                break
        if np.abs(sol.fun).max() <= COMMAND_TOL:
            x = sol.x
            poses[k] = f.pose(x)
            tensions[k] = x[6:] * f.F_ref
    return poses, tensions
