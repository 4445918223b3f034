"""Independent numpy/scipy references for the general model of SPEC §5.

Written without reading or importing any part of ``neckopt`` so that tests can cross-check the
production code against a second derivation. Everything is SI, angles in radians.

Conventions (SPEC §1, §5): base anchors A_i = a_i (cos α_i, sin α_i, 0), platform anchors
b_i = b_i (cos γ_i, sin γ_i, 0); e_s = (cos θs, sin θs, 0), ω = (−sin θs, cos θs, 0);
R = Rot(ω, θp) Rot(e_z, ψ), p = s0 e_s + s⊥ ω + t0 e_z; V_i = A_i − (R b_i + p), u_i = V_i/|V_i|.
Balance (1')–(2'):

    Σ T_i u_i + (0, 0, −m g)                       = F1 e_s + F⊥ ω − F2 e_z
    Σ (R b_i) × T_i u_i + (R h e_z) × (0, 0, −m g) = M ω − M⊥ e_s + M_z e_z

Spines: ``linear`` (the paper's column, its end conditions derived here from the closed-form
solution of the linear ODE, cross-checked by shooting with solve_ivp) and ``rod`` (extensible
Kirchhoff rod in the free arc length, solved by shooting with DOP853).

All residual functions are written so that they accept complex arguments: Jacobians are taken by
the complex step (exact to rounding), which keeps the Newton solves quadratic.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from scipy.integrate import solve_ivp
from scipy.linalg import qr
from scipy.optimize import least_squares, minimize, root

GRAVITY = 9.81
PAPER_ANGLES_DEG = (90.0, 180.0, 270.0, 0.0)
_CSTEP = 1e-30


# --------------------------------------------------------------------------- configuration

def load_mechanism(path, **geometry_overrides):
    """Read a mechanism YAML with ``yaml.safe_load``; return (layout, spring, payload, limits).

    ``geometry_overrides`` replace keys of the ``geometry`` block (e.g. ``cable_angles_deg``).
    A payload range takes its upper end (the references solve one payload at a time).
    """
    cfg = yaml.safe_load(Path(path).read_text())
    geo = dict(cfg["geometry"])
    geo.update(geometry_overrides)
    layout = make_layout(geo["base_radius"], geo["platform_radius"],
                         geo.get("cable_angles_deg", PAPER_ANGLES_DEG),
                         geo.get("platform_angles_deg"))
    sp = cfg["spring"]
    spring = make_spring(sp["free_length"], sp["pitch"], sp["shear_modulus"], sp["youngs_modulus"],
                         sp["coil_radius"], sp["wire_diameter"], sp["rate"],
                         sp.get("flexural_rigidity"), sp.get("torsional_rigidity"))
    pay = cfg["payload"]
    mass = pay["mass"][-1] if isinstance(pay["mass"], list) else pay["mass"]
    hgt = pay.get("com_height", 0.0)
    hgt = hgt[-1] if isinstance(hgt, list) else hgt
    payload = {"m": float(mass), "h": float(hgt), "g": float(cfg.get("gravity", GRAVITY))}
    lim = cfg.get("limits", {}) or {}
    limits = {"tension_min": float(lim.get("tension_min", 0.0) or 0.0),
              "tension_max": None if lim.get("tension_max") is None else float(lim["tension_max"])}
    return layout, spring, payload, limits


def make_layout(base_radius, platform_radius, cable_angles_deg=PAPER_ANGLES_DEG,
                platform_angles_deg=None):
    """Anchors A (N, 3) in the base frame and b (N, 3) in the platform frame."""
    alpha = np.radians(np.asarray(cable_angles_deg, dtype=float))
    gamma = alpha if platform_angles_deg is None else np.radians(
        np.asarray(platform_angles_deg, dtype=float))
    n = alpha.size
    a = np.broadcast_to(np.asarray(base_radius, dtype=float), (n,))
    b = np.broadcast_to(np.asarray(platform_radius, dtype=float), (n,))
    A = np.stack([a * np.cos(alpha), a * np.sin(alpha), np.zeros(n)], axis=1)
    B = np.stack([b * np.cos(gamma), b * np.sin(gamma), np.zeros(n)], axis=1)
    paper = (n == 4 and np.allclose(np.degrees(alpha) % 360, np.array(PAPER_ANGLES_DEG) % 360)
             and np.allclose(alpha, gamma) and np.ptp(a) == 0 and np.ptp(b) == 0)
    return {"A": A, "B": B, "N": n, "paper": bool(paper)}


def make_spring(l0, h0, G, E, r, d, K, beta0=None, C0=None):
    """Spring constants: I = π d⁴/64, β0 = 2 E G I h0 / (π r (E + 2G)), C0 = E I h0 / (2π r)."""
    # YAML 1.1 reads "81.2e9" (no sign in the exponent) as a string, hence the float() calls.
    l0, h0, G, E, r, d, K = (float(v) for v in (l0, h0, G, E, r, d, K))
    inertia = math.pi * d ** 4 / 64
    if beta0 is None:
        beta0 = 2 * E * G * inertia * h0 / (math.pi * r * (E + 2 * G))
    if C0 is None:
        C0 = E * inertia * h0 / (2 * math.pi * r)
    return {"l0": float(l0), "K": float(K), "beta0": float(beta0), "C0": float(C0)}


# --------------------------------------------------------------------------- geometry

def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=np.result_type(v, float))


def rodrigues(axis, angle):
    """Rotation by ``angle`` about the unit ``axis``."""
    k = np.asarray(axis)
    c, s = np.cos(angle), np.sin(angle)
    return c * np.eye(3) + s * _skew(k) + (1 - c) * np.outer(k, k)


def frame(theta_s):
    """(e_s, ω, e_z) of the bending direction θs."""
    return (np.array([math.cos(theta_s), math.sin(theta_s), 0.0]),
            np.array([-math.sin(theta_s), math.cos(theta_s), 0.0]),
            np.array([0.0, 0.0, 1.0]))


def platform_transform(pose, s0, sperp, psi):
    """R = Rot(ω, θp) Rot(e_z, ψ), p = s0 e_s + s⊥ ω + t0 e_z."""
    es, om, ez = frame(pose["theta_s"])
    R = rodrigues(om, pose["theta_p"]) @ rodrigues(ez, psi)
    p = s0 * es + sperp * om + pose["t0"] * ez
    return R, p


def cables(layout, R, p):
    """Cable vectors V (N, 3), lengths l (N,), directions u (N, 3), platform lever arms R b_i."""
    Rb = layout["B"] @ R.T
    V = layout["A"] - (Rb + p)
    ln = np.sqrt(np.sum(V * V, axis=1))  # no abs: stays complex-step safe
    return V, ln, V / ln[:, None], Rb


def balance_residual(layout, payload, pose, s0, sperp, psi, T, Ftip, Mtip):
    """The six components of (1')–(2'), left minus right side, in the base frame."""
    R, p = platform_transform(pose, s0, sperp, psi)
    _, _, u, Rb = cables(layout, R, p)
    W = np.array([0.0, 0.0, -payload["m"] * payload["g"]])
    Tu = T[:, None] * u
    force = Tu.sum(axis=0) + W - Ftip
    lever = R @ np.array([0.0, 0.0, payload["h"]])
    moment = np.cross(Rb, Tu).sum(axis=0) + np.cross(lever, W) - Mtip
    return np.concatenate([force, moment])


def tip_wrench(theta_s, F1, Fperp, F2, M, Mperp, Mz):
    """F_tip = F1 e_s + F⊥ ω − F2 e_z, M_tip = M ω − M⊥ e_s + M_z e_z."""
    es, om, ez = frame(theta_s)
    return F1 * es + Fperp * om - F2 * ez, M * om - Mperp * es + Mz * ez


def _cstep_jac(fun, x):
    x = np.asarray(x, dtype=float)
    cols = []
    for j in range(x.size):
        xc = x.astype(complex)
        xc[j] += 1j * _CSTEP
        cols.append(np.imag(fun(xc)) / _CSTEP)
    return np.array(cols).T


# --------------------------------------------------------------------------- linear spine

def linear_constants(spring, t0):
    """β = β0 t0/l0, C = C0 t0/l0, F2 = K (l0 − t0)."""
    scale = t0 / spring["l0"]
    return spring["beta0"] * scale, spring["C0"] * scale, spring["K"] * (spring["l0"] - t0)


def linear_end_conditions(s_end, F, M, slope, t0, F2, beta):
    """End conditions of β s'' = M + F2 (s_end − s) + F (t0 − t), s(0) = s'(0) = 0.

    Derived from s(t) = A cos kt + B sin kt + s_p(t), k² = F2/β, s_p = s_end + (M + F (t0 − t))/F2:
    s(0) = 0 gives A = −(s_end + (M + F t0)/F2), s'(0) = 0 gives B k = F/F2. Multiplying by F2,
    s(t0) = s_end:   M + F sin(kt0)/k − (F2 s_end + M + F t0) cos kt0 = 0,
    s'(t0) = slope:  (F2 s_end + M + F t0) sin(kt0)/(k β) + F (cos kt0 − 1)/F2 − slope = 0.
    Returns those two residuals. The complex k keeps the formulas valid for F2 < 0.
    """
    k = np.sqrt(complex(F2 / beta))
    c = np.cos(k * t0).real
    sk = (np.sin(k * t0) / k).real
    lead = F2 * s_end + M + F * t0
    return np.array([M + F * sk - lead * c,
                     lead * sk / beta + F * (c - 1.0) / F2 - slope])


def linear_end_conditions_shooting(s_end, F, M, slope, t0, F2, beta):
    """Same residuals as :func:`linear_end_conditions`, by integrating the ODE with solve_ivp.

    Scaled like the closed form: (F2 (s(t0) − s_end), s'(t0) − slope).
    """
    def rhs(t, y):
        return [y[1], (M + F2 * (s_end - y[0]) + F * (t0 - t)) / beta]
    sol = solve_ivp(rhs, (0.0, t0), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-14)
    s_t0, ds_t0 = sol.y[:, -1]
    return np.array([F2 * (s_t0 - s_end), ds_t0 - slope])


def solve_linear_bvp_shooting(F, slope, t0, F2, beta):
    """Solve the column as a BVP by shooting: given F and slope, return (s_end, M) with the ends met.

    The end conditions are affine in (s_end, M), so two unit shots give the exact Newton step.
    """
    def res(z):
        return linear_end_conditions_shooting(z[0], F, z[1], slope, t0, F2, beta)
    z0 = np.zeros(2)
    r0 = res(z0)
    J = np.array([res(np.array([1e-2, 0.0])) - r0, res(np.array([0.0, 1e-1])) - r0]).T
    J[:, 0] /= 1e-2
    J[:, 1] /= 1e-1
    return np.linalg.solve(J, -r0)


_LIN_NAMES = ("s0", "sperp", "psi", "F1", "Fperp", "M", "Mperp", "Mz")


def _linear_residual(x, layout, spring, pose, payload):
    """11 residuals of the linear spine: 6 balance, 2 in-plane, 2 out-of-plane, 1 torsion."""
    s0, sperp, psi, F1, Fperp, M, Mperp, Mz = x[:8]
    T = x[8:]
    t0, thp = pose["t0"], pose["theta_p"]
    beta, C, F2 = linear_constants(spring, t0)
    Ftip, Mtip = tip_wrench(pose["theta_s"], F1, Fperp, F2, M, Mperp, Mz)
    bal = balance_residual(layout, payload, pose, s0, sperp, psi, T, Ftip, Mtip)
    inplane = linear_end_conditions(s0, F1, M, math.tan(thp), t0, F2, beta)
    outplane = linear_end_conditions(sperp, Fperp, Mperp, 0.0, t0, F2, beta)
    torsion = Mz * math.cos(thp) - Mperp * math.sin(thp) - C * psi / t0
    return np.concatenate([bal, inplane, outplane, [torsion]])


def _linear_start(layout, spring, pose, payload):
    """Start at the straight geometry: F2 from Hooke, tensions and tip wrench by least squares."""
    n = layout["N"]
    x = np.zeros(8 + n)
    r0 = _linear_residual(x, layout, spring, pose, payload)
    J = _cstep_jac(lambda z: _linear_residual(z, layout, spring, pose, payload), x)
    cols = list(range(3, 8 + n))  # linear unknowns; geometry kept straight
    x[cols] = np.linalg.lstsq(J[:, cols], -r0, rcond=None)[0]
    return x


def _pack(x, names, pose, layout, extra):
    out = {name: float(x[i]) for i, name in enumerate(names)}
    n = layout["N"]
    out["T"] = np.asarray(x[len(names):len(names) + n], dtype=float)
    R, p = platform_transform(pose, out["s0"], out.get("sperp", 0.0), out.get("psi", 0.0))
    out["l"] = cables(layout, R, p)[1].real
    out.update(extra)
    return out


def _linear_result(x, layout, spring, pose, payload):
    res = _linear_residual(x, layout, spring, pose, payload)
    F2 = linear_constants(spring, pose["t0"])[2]
    return _pack(x, _LIN_NAMES, pose, layout,
                 {"F2": F2, "residual": float(np.max(np.abs(res[:6]))),
                  "spine_residual": float(np.max(np.abs(res[6:])))})


def solve_linear(layout, spring, pose, payload):
    """Linear spine, N = 3: the square system of 11 equations by scipy.optimize.root."""
    if layout["N"] != 3:
        raise ValueError("solve_linear is the square case N = 3; use solve_linear_minnorm")
    fun = lambda z: _linear_residual(z, layout, spring, pose, payload)
    sol = root(fun, _linear_start(layout, spring, pose, payload), jac=lambda z: _cstep_jac(fun, z),
               method="hybr", options={"xtol": 1e-14})
    out = _linear_result(sol.x, layout, spring, pose, payload)
    out["success"] = bool(sol.success)
    return out


def _kkt_polish(jac, x, t_index, tmin, tmax, lower_active, upper_active):
    """Newton on the KKT system of min Σ T² s.t. cons(x) = 0 with the given active bounds fixed.

    Returns x, the equality multipliers λ (∇f = Jᵀ λ + μ) and the bound multipliers μ, so that
    μ_i ≥ 0 on active lower bounds and ≤ 0 on active upper ones at a KKT point.
    """
    x = np.array(x, dtype=float)
    fixed = np.zeros(x.size, dtype=bool)
    for i in lower_active:
        fixed[t_index[i]] = True
        x[t_index[i]] = tmin
    for i in upper_active:
        fixed[t_index[i]] = True
        x[t_index[i]] = tmax
    free = np.flatnonzero(~fixed)

    def grad_f(z):
        g = np.zeros(z.size)
        g[t_index] = 2 * z[t_index]
        return g

    def kkt(w):
        z = x.copy()
        z[free] = w[:free.size]
        lam = w[free.size:]
        c, J = jac(z)
        return np.concatenate([(grad_f(z) - J.T @ lam)[free], c])

    J0 = jac(x)[1]
    lam0 = np.linalg.lstsq(J0.T[free], grad_f(x)[free], rcond=None)[0]
    sol = root(kkt, np.concatenate([x[free], lam0]), method="hybr", options={"xtol": 1e-14})
    x[free] = sol.x[:free.size]
    lam = sol.x[free.size:]
    mu = grad_f(x) - jac(x)[1].T @ lam
    return x, lam, mu, float(np.max(np.abs(kkt(sol.x))))


def _min_norm(cons, x0, t_index, tmin, tmax, scale, jac=None):
    """min Σ T² s.t. cons(x) = 0, tmin ≤ T ≤ tmax: SLSQP on scaled variables, then KKT polish.

    ``jac(x)`` returns (cons(x), its Jacobian); the complex step of ``cons`` by default.
    """
    if jac is None:
        jac = lambda z: (cons(z), _cstep_jac(cons, z))
    bounds = [(None, None)] * x0.size
    for i in t_index:
        bounds[i] = (tmin / scale[i], None if tmax is None else tmax / scale[i])
    f = lambda y: float(np.sum((y[t_index] * scale[t_index]) ** 2))
    df = lambda y: np.where(np.isin(np.arange(y.size), t_index), 2 * y * scale ** 2, 0.0)
    c = lambda y: jac(y * scale)[0]
    dc = lambda y: jac(y * scale)[1] * scale
    sol = minimize(f, x0 / scale, jac=df, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "eq", "fun": c, "jac": dc}],
                   options={"ftol": 1e-14, "maxiter": 500})
    x = sol.x * scale
    T = x[t_index]
    lower = [i for i in range(t_index.size) if T[i] - tmin < 1e-6]
    upper = [] if tmax is None else [i for i in range(t_index.size) if tmax - T[i] < 1e-6]
    x, lam, mu, kkt_res = _kkt_polish(jac, x, t_index, tmin, tmax, lower, upper)
    return x, {"multipliers": lam, "bound_multipliers": mu[t_index], "active_lower": lower,
               "active_upper": upper, "kkt_residual": kkt_res, "slsqp_success": bool(sol.success)}


def solve_linear_minnorm(layout, spring, pose, payload, tension_min=0.0, tension_max=None):
    """Linear spine, N > 3: least Σ T_i² subject to the 11 equations and the tension limits."""
    n = layout["N"]
    cons = lambda z: _linear_residual(z, layout, spring, pose, payload)
    x0 = _linear_start(layout, spring, pose, payload)
    x0[8:] = np.maximum(x0[8:], tension_min + 1.0)
    scale = np.array([1e-2, 1e-2, 1e-2, 10, 10, 0.5, 0.5, 0.5] + [10.0] * n)
    x, info = _min_norm(cons, x0, np.arange(8, 8 + n), tension_min, tension_max, scale)
    out = _linear_result(x, layout, spring, pose, payload)
    out.update(info)
    return out


def _paper13(T, ln):
    """The paper's (13): T'_1 + T'_3 − T'_2 − T'_4 with T'_i = T_i / l_i."""
    Tp = T / ln
    return Tp[0] + Tp[2] - Tp[1] - Tp[3]


def _planar_residual(x, layout, spring, pose, payload, end_conditions):
    """Balance (6) with F⊥ = M⊥ = M_z = 0, s⊥ = ψ = 0, and the spine's two in-plane end
    conditions end_conditions(s0, F1, M, tan θp, t0, F2, β)."""
    s0, F1, M = x[:3]
    T = x[3:]
    t0 = pose["t0"]
    beta, _, F2 = linear_constants(spring, t0)
    Ftip, Mtip = tip_wrench(pose["theta_s"], F1, 0.0, F2, M, 0.0, 0.0)
    bal = balance_residual(layout, payload, pose, s0, 0.0, 0.0, T, Ftip, Mtip)
    return np.concatenate([bal, end_conditions(s0, F1, M, math.tan(pose["theta_p"]), t0, F2, beta)])


def _planar_linear_residual(x, layout, spring, pose, payload):
    """_planar_residual with the linear model's end conditions."""
    return _planar_residual(x, layout, spring, pose, payload, linear_end_conditions)


def _independent_rows(J, tol=1e-9):
    """Row indices of J that are linearly independent (QR with column pivoting on Jᵀ)."""
    Js = J / np.maximum(np.linalg.norm(J, axis=1, keepdims=True), 1e-300)
    _, Rq, piv = qr(Js.T, pivoting=True)
    d = np.abs(np.diag(Rq))
    return np.sort(piv[:int(np.sum(d > tol * d[0]))])


def _planar_solve(residual, x0, layout, pose, t_index, names, tie_break, scale):
    """Planar distribution: the paper's (13) on its layout, else the least Σ T² over the family."""
    if tie_break == "auto":
        tie_break = "paper13" if layout["paper"] else "min-norm"

    def lengths(z):
        s0 = z[names.index("s0")]
        R, p = platform_transform(pose, s0, 0.0, 0.0)
        return cables(layout, R, p)[1]

    if tie_break == "paper13":
        if layout["N"] != 4:
            raise ValueError("the paper's (13) is a four-cable rule")
        full = lambda z: np.concatenate([residual(z), [_paper13(z[t_index], lengths(z))]])
        sol = least_squares(full, x0, jac=lambda z: _cstep_jac(full, z), method="lm",
                            x_scale=scale, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        x, info = sol.x, {"tie_break": "paper13"}
    else:
        # The planar equations are rank deficient by construction; keep an independent subset
        # (chosen at a point on the family) for the constrained minimisation.
        feas = least_squares(residual, x0, jac=lambda z: _cstep_jac(residual, z), method="lm",
                             x_scale=scale, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        rows = _independent_rows(_cstep_jac(residual, feas))
        cons = lambda z: residual(z)[rows]
        # The tie-break ignores the tension limits (SPEC §5), hence unbounded tensions.
        x, info = _min_norm(cons, feas, t_index, -np.inf, None, scale)
        info["tie_break"] = "min-norm"
        info["rows_kept"] = rows
    return x, info


def solve_linear_planar(layout, spring, pose, payload, tie_break="auto"):
    """Linear spine, planar distribution: F⊥ = M⊥ = M_z = 0, s⊥ = ψ = 0.

    ``tie_break`` 'auto' is the paper's (13) on the paper's layout and the least Σ T² elsewhere.
    Where no planar solution exists (three cables, a turned platform) the returned ``residual``
    stays large: check it.
    """
    n = layout["N"]
    res = lambda z: _planar_linear_residual(z, layout, spring, pose, payload)
    x0 = np.zeros(3 + n)
    J = _cstep_jac(res, x0)
    x0[1:] = np.linalg.lstsq(J[:, 1:], -res(x0), rcond=None)[0]
    scale = np.array([1e-2, 10, 0.5] + [10.0] * n)
    x, info = _planar_solve(res, x0, layout, pose, np.arange(3, 3 + n), ["s0", "F1", "M"],
                            tie_break, scale)
    r = res(x)
    out = _pack(x, ("s0", "F1", "M"), pose, layout,
                {"sperp": 0.0, "psi": 0.0, "Fperp": 0.0, "Mperp": 0.0, "Mz": 0.0,
                 "F2": linear_constants(spring, pose["t0"])[2],
                 "residual": float(np.max(np.abs(r[:6]))),
                 "spine_residual": float(np.max(np.abs(r[6:])))})
    out.update(info)
    return out


# --------------------------------------------------------------------------- elastica spine

def elastica_shoot(s0, F1, M, t0, F2, beta):
    """The paper's graph-form elastica (18), beta s'' / (1 + s'^2)^(3/2) = M + F2 (s0 - s) +
    F1 (t0 - t), integrated from the base (s = s' = 0) to t0 by DOP853: s(t0), s'(t0).
    Real or complex arguments (complex steps give exact derivatives of the discrete solution)."""
    def rhs(t, y):
        s, ds = y
        return [ds, (M + F2 * (s0 - s) + F1 * (t0 - t)) * (1 + ds * ds) ** 1.5 / beta]
    dtype = np.result_type(s0, F1, M, float)
    sol = solve_ivp(rhs, (0.0, t0), np.zeros(2, dtype=dtype), method="DOP853", rtol=1e-13, atol=1e-15)
    if not sol.success:
        raise RuntimeError(f"elastica integration failed: {sol.message}")
    return sol.y[0, -1], sol.y[1, -1]


def elastica_end_conditions(s_end, F, M, slope, t0, F2, beta):
    """The elastica's two top conditions s(t0) = s_end, s'(t0) = slope by shooting (N m)."""
    s_top, ds = elastica_shoot(s_end, F, M, t0, F2, beta)
    return np.array([(s_top - s_end) * F2, (ds - slope) * F2 * t0])


def _planar_elastica_residual(x, layout, spring, pose, payload):
    """_planar_residual with the elastica's top conditions."""
    return _planar_residual(x, layout, spring, pose, payload, elastica_end_conditions)


# --------------------------------------------------------------------------- rod spine

def _rod_rhs(spring, F, Mtip, p):
    """Right-hand side of the rod for k columns at once (F, Mtip, p of shape (3, k))."""
    bend = np.array([1 / spring["beta0"], 1 / spring["beta0"], 1 / spring["C0"]])[:, None]
    KL = spring["K"] * spring["l0"]

    def rhs(_, y):
        k = F.shape[1]
        r = y[:3 * k].reshape(3, k)
        Q = y[3 * k:].reshape(3, 3, k)
        m = Mtip + np.cross(p - r, F, axis=0)
        u = bend * np.einsum("jik,jk->ik", Q, m)        # Qᵀ m in the body frame
        d3 = Q[:, 2, :]
        lam = 1 + np.sum(F * d3, axis=0) / KL
        zero = np.zeros_like(u[0])
        U = np.array([[zero, -u[2], u[1]], [u[2], zero, -u[0]], [-u[1], u[0], zero]])
        dQ = np.einsum("ijk,jlk->ilk", Q, U)
        return np.concatenate([(lam * d3).ravel(), dQ.ravel()])
    return rhs


def rod_shoot(spring, F, Mtip, p):
    """Integrate r' = λ Q e_z, Q' = Q [u]× over σ ∈ [0, l0] from r = 0, Q = I (DOP853).

    F, Mtip, p: shape (3,) or (3, k), real or complex (columns share the step sequence, so a
    complex-step column gives the exact derivative of the discrete solution). Returns r(l0),
    Q(l0) with the same trailing shape.
    """
    single = np.ndim(F) == 1
    F, Mtip, p = (np.asarray(v).reshape(3, -1) for v in (F, Mtip, p))
    k = F.shape[1]
    dtype = np.result_type(F, Mtip, p, float)
    y0 = np.concatenate([np.zeros(3 * k), np.repeat(np.eye(3)[:, :, None], k, axis=2).ravel()])
    sol = solve_ivp(_rod_rhs(spring, F, Mtip, p), (0.0, spring["l0"]), y0.astype(dtype),
                    method="DOP853", rtol=1e-12, atol=1e-14)
    if not sol.success:
        raise RuntimeError(f"rod integration failed: {sol.message}")
    y = sol.y[:, -1]
    r, Q = y[:3 * k].reshape(3, k), y[3 * k:].reshape(3, 3, k)
    return (r[:, 0], Q[:, :, 0]) if single else (r, Q)


def _vee_skew(Mx):
    return 0.5 * np.array([Mx[2, 1] - Mx[1, 2], Mx[0, 2] - Mx[2, 0], Mx[1, 0] - Mx[0, 1]])


_ROD_NAMES = ("F1", "Fperp", "F2", "M", "Mperp", "Mz", "s0", "sperp", "psi")
_ROD_PLANAR = ("F1", "F2", "M", "s0")


def _rod_full(x, names):
    """Expand a reduced unknown vector to the nine rod unknowns (missing ones are zero)."""
    vals = dict(zip(names, x[:len(names)]))
    return [vals.get(n, 0.0) for n in _ROD_NAMES], x[len(names):]


def _rod_residuals(X, names, layout, spring, pose, payload, paper13):
    """Residuals for the columns of X (n, k): balance 6, r(l0) − p 3, vee skew(Rᵀ Q(l0)) 3, [(13)]."""
    k = X.shape[1]
    pieces = [_rod_full(X[:, j], names) for j in range(k)]
    Fs, Ms, ps, Rs, bal, extra = [], [], [], [], [], []
    for (F1, Fperp, F2, M, Mperp, Mz, s0, sperp, psi), T in pieces:
        Ftip, Mtip = tip_wrench(pose["theta_s"], F1, Fperp, F2, M, Mperp, Mz)
        R, p = platform_transform(pose, s0, sperp, psi)
        Fs.append(Ftip), Ms.append(Mtip), ps.append(p), Rs.append(R)
        bal.append(balance_residual(layout, payload, pose, s0, sperp, psi, T, Ftip, Mtip))
        if paper13:
            extra.append([_paper13(T, cables(layout, R, p)[1])])
    r_end, Q_end = rod_shoot(spring, np.array(Fs).T, np.array(Ms).T, np.array(ps).T)
    out = []
    for j in range(k):
        rows = [bal[j], r_end[:, j] - ps[j], _vee_skew(Rs[j].T @ Q_end[:, :, j])]
        if paper13:
            rows.append(extra[j])
        out.append(np.concatenate(rows))
    return np.array(out).T


def _rod_jac_factory(names, layout, spring, pose, payload, paper13):
    def jac(x):
        x = np.asarray(x, dtype=float)
        X = x[:, None] + 1j * _CSTEP * np.eye(x.size)
        Rc = _rod_residuals(X, names, layout, spring, pose, payload, paper13)
        return Rc[:, 0].real, Rc.imag / _CSTEP
    return jac


def _gauss_newton(jac, x0, scale, tol=1e-13, maxiter=40):
    """Gauss–Newton with backtracking; square or consistent overdetermined systems."""
    x = np.array(x0, dtype=float)
    r, J = jac(x)
    for it in range(maxiter):
        step = np.linalg.lstsq(J * scale, -r, rcond=None)[0] * scale
        t = 1.0
        while True:
            xn = x + t * step
            try:
                rn, Jn = jac(xn)
            except RuntimeError:
                rn = None
            if rn is not None and np.linalg.norm(rn) < (1 - 1e-4 * t) * np.linalg.norm(r) + 1e-15:
                break
            t *= 0.5
            if t < 1e-6:
                return x, r, it, False
        x, r, J = xn, rn, Jn
        if np.max(np.abs(t * step / scale)) < tol:
            return x, r, it + 1, True
    return x, r, maxiter, False


def _rod_scale(names, n):
    size = {"F1": 10, "Fperp": 10, "F2": 10, "M": 0.5, "Mperp": 0.5, "Mz": 0.5,
            "s0": 1e-2, "sperp": 1e-2, "psi": 1e-2}
    return np.array([size[nm] for nm in names] + [10.0] * n, dtype=float)


def _rod_guess_from_linear(lin, names):
    vals = {nm: lin.get(nm, 0.0) for nm in _ROD_NAMES}
    vals["F2"] = lin["F2"]
    return np.array([vals[nm] for nm in names] + list(lin["T"]))


def _rod_result(x, names, layout, spring, pose, payload, paper13, jac, info):
    r = jac(x)[0]
    (F1, Fperp, F2, M, Mperp, Mz, s0, sperp, psi), T = _rod_full(x, names)
    R, p = platform_transform(pose, s0, sperp, psi)
    Ftip = tip_wrench(pose["theta_s"], F1, Fperp, F2, M, Mperp, Mz)[0]
    axial = Ftip @ (R @ np.array([0.0, 0.0, 1.0]))  # Q(l0) = R at the solution
    out = dict(zip(_ROD_NAMES, map(float, (F1, Fperp, F2, M, Mperp, Mz, s0, sperp, psi))))
    out.update({"T": np.asarray(T, dtype=float), "l": cables(layout, R, p)[1],
                "residual": float(np.max(np.abs(r[:6]))),
                "rod_residual": float(np.max(np.abs(r[6:12]))),
                "lambda_tip": float(1 + axial / (spring["K"] * spring["l0"]))})
    if paper13:
        out["paper13_residual"] = float(abs(r[12]))
    out.update(info)
    return out


def _rod_continuation(names, layout, spring, pose, payload, paper13, guess, linear_solver,
                      max_step_deg=10.0):
    """Newton at θp, reached by continuation from a small bend where the linear model is close."""
    scale = _rod_scale(names, layout["N"])
    if guess is not None:
        stages, x = [pose], np.asarray(guess, dtype=float)
    else:
        nst = max(1, math.ceil(math.degrees(pose["theta_p"]) / max_step_deg))
        stages = [dict(pose, theta_p=pose["theta_p"] * (j + 1) / nst) for j in range(nst)]
        x = _rod_guess_from_linear(linear_solver(stages[0]), names)
    ok = True
    for st in stages:
        jac = _rod_jac_factory(names, layout, spring, st, payload, paper13)
        x, _, it, ok = _gauss_newton(jac, x, scale)
        if not ok:
            break
    return x, jac, {"success": ok, "newton_iterations": it}


def solve_rod(layout, spring, pose, payload, guess=None):
    """Rod spine, N = 3: 12 unknowns (tip wrench, s0, s⊥, ψ, T) against 6 balance + 6 end conditions."""
    if layout["N"] != 3:
        raise ValueError("solve_rod is the square case N = 3")
    x, jac, info = _rod_continuation(_ROD_NAMES, layout, spring, pose, payload, False, guess,
                                     lambda st: solve_linear(layout, spring, st, payload))
    return _rod_result(x, _ROD_NAMES, layout, spring, pose, payload, False, jac, info)


def solve_rod_planar(layout, spring, pose, payload, guess=None):
    """Rod spine, planar distribution on the paper's layout: s⊥ = ψ = F⊥ = M⊥ = M_z = 0 and (13)."""
    if not layout["paper"]:
        raise ValueError("solve_rod_planar implements the paper's (13) tie-break: paper layout only")
    x, jac, info = _rod_continuation(_ROD_PLANAR, layout, spring, pose, payload, True, guess,
                                     lambda st: solve_linear_planar(layout, spring, st, payload))
    return _rod_result(x, _ROD_PLANAR, layout, spring, pose, payload, True, jac, info)


def solve_rod_minnorm(layout, spring, pose, payload, tension_min=0.0, tension_max=None, guess=None):
    """Rod spine, N > 3: least Σ T² subject to the 12 rod equations and the tension limits.

    Starts from the planar rod solution on the paper's layout (else from the linear min-norm).
    """
    n = layout["N"]
    if guess is None:
        if layout["paper"]:
            pl = solve_rod_planar(layout, spring, pose, payload)
            guess = np.array([pl[nm] for nm in _ROD_NAMES] + list(pl["T"]))
        else:
            guess = _rod_guess_from_linear(
                solve_linear_minnorm(layout, spring, pose, payload, tension_min, tension_max),
                _ROD_NAMES)
    guess = np.array(guess, dtype=float)
    guess[9:] = np.maximum(guess[9:], tension_min)
    jac_raw = _rod_jac_factory(_ROD_NAMES, layout, spring, pose, payload, False)
    cache = {}

    def jac(z):
        key = np.asarray(z, dtype=float).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = jac_raw(z)
        return cache[key]

    x, info = _min_norm(lambda z: jac(z)[0], guess, np.arange(9, 9 + n), tension_min, tension_max,
                        _rod_scale(_ROD_NAMES, n), jac=jac)
    info["success"] = info["kkt_residual"] < 1e-8
    return _rod_result(x, _ROD_NAMES, layout, spring, pose, payload, False, jac, info)
