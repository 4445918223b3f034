"""The general mechanism of SPEC 5: N cables in any layout on a spine that bends in 3D and twists.

This lifts the paper's Assumption 1. The pose (theta_s, theta_p, t0) is prescribed; the platform's
parasitic motion -- the offset p_xy = s0 e_s + s_perp omega of o and the twist psi about its own
axis -- is solved with the spine loads and the N tensions:

    R = Rot(omega, theta_p) Rot(e_z, psi),   p = (p_x, p_y, t0),
    (1')  sum T_i u_i + (0, 0, -m g)                        = F_tip = (F_x, F_y, -F2)
    (2')  sum (R b_i) x T_i u_i + (R h e_z) x (0, 0, -m g)  = M_tip = (M_x, M_y, M_z)

The offset and the loads are unknowns in base x/y components, so the straight spine (theta_p = 0,
where theta_s means nothing) is a regular point; they are reported in the bending frame
(s0, s_perp; F1, F_perp; M about omega, M_perp about -e_s) as SPEC 5 names them.

Spines:

* ``linear``: each base plane carries the paper's linear column (19)-(22): (p_x, F_x, M_y) with
  the top slope tan(theta_p) cos(theta_s), (p_y, F_y, -M_x) with tan(theta_p) sin(theta_s);
  torsion M_tip . (R e_z) = C psi / t0 with C = C0 t0 / l0; F2 = K (l0 - t0). The loads are
  explicit in (p_x, p_y, psi), which leaves the six balance components in (p_x, p_y, psi, T):
  z has 3 + N entries, g six.
* ``rod``: the extensible Kirchhoff rod of SPEC 5 in its free arc length sigma in [0, l0],
  integrated by the classical Runge-Kutta rule in `rod_nodes` steps (rod.py); F2 is an unknown.
  z = (p_x, p_y, psi, F_x, F_y, F2, M_x, M_y, M_z, T): 9 + N entries, g = six balance components
  and six tip conditions (r(l0) = p, Q(l0) = R).

N = 3 is square in both. Larger N leaves N - 3 degrees of redundancy, resolved by a tension
distribution (distribution.py). Unknowns and equations are scaled to order one (`scale`,
`g_scale`).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import geometry, rod, spring
from .config import Limits, Mechanism, Payload

#: Inputs q of every Function here: the pose, the payload and the radii scales.
Q_NAMES = ("theta_s", "theta_p", "t0", "m", "h", "a", "b")
SPINES = ("linear", "rod")

@dataclass(frozen=True)
class Layout:
    """Anchor directions of N cables at unit radius scale: A_i = a * base[i], b_i = b * platform[i].

    `base` and `platform` are N tuples of (x, y, 0); the radii a, b of a config scale them (a
    per-cable radius list enters as its ratio to the list's mean).
    """
    base: tuple
    platform: tuple

    @property
    def n(self) -> int:
        return len(self.base)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(3 x N, 3 x N) numpy arrays of the unit-scale anchors."""
        return np.array(self.base, dtype=float).T, np.array(self.platform, dtype=float).T


def _ratios(radii, mean: float) -> tuple[float, ...] | None:
    return None if radii is None else tuple(float(r) / mean for r in radii)


def physics(mech: Mechanism) -> Mechanism:
    """The part of a config the general Functions depend on: the spring, gravity, t0 (scales), the
    angles and the radius ratios, the discretisations. Radii (a, b enter every Function as
    inputs), payload, limits and names are set to fixed values, so variants share built and
    compiled code (a design or a sweep over radii builds nothing new)."""
    return mech.replace(name="", source="", base_radius=1.0, platform_radius=1.0,
                        base_radii=_ratios(mech.base_radii, mech.base_radius),
                        platform_radii=_ratios(mech.platform_radii, mech.platform_radius),
                        payload=Payload((0.0, 0.0), (0.0, 0.0)), limits=Limits(0.0, None), theta_p_max=0.0,
                        base_radius_bounds=(0.0, 0.0), platform_radius_bounds=(0.0, 0.0),
                        spring_bounds=())


def layout_of(mech: Mechanism) -> Layout:
    """The layout of a config at unit radius scale (SPEC 5: angles, and radii as ratios to their
    mean -- exactly 1 with one radius each)."""
    unit = physics(mech)
    base, plat = unit.base_anchors(), unit.platform_anchors()
    return Layout(tuple(map(tuple, base.T)), tuple(map(tuple, plat.T)))


def planar_exists(mech: Mechanism) -> tuple[bool, str]:
    """Whether the `planar` distribution exists for the layout (SPEC 5), and why not.

    Planar solutions (F_perp = M_perp = M_z = 0) exist for equal base and platform angles with one
    radius each and N >= 4 equally spaced cables: with T_i / l_i = S + (delta/2) cos(alpha_i -
    theta_s) the out-of-plane balance sums harmonics of order <= 3 of the anchor angles, which
    vanish for N >= 4 equally spaced angles.
    """
    alpha = np.array(mech.cable_angles, dtype=float)
    gamma = np.array(mech.platform_angles, dtype=float)
    n = len(alpha)
    if n < 4:
        return False, f"{n} cables cannot hold a bend without out-of-plane loads or twist (needs >= 4)"
    if mech.base_radii is not None or mech.platform_radii is not None:
        return False, "per-cable radii break the layout's symmetry"
    if not np.allclose(np.exp(1j * alpha), np.exp(1j * gamma), atol=1e-12):
        return False, "the platform anchors are turned against the base anchors"
    k = np.arange(1, 4)
    harmonics = np.abs(np.exp(1j * np.outer(k, alpha)).sum(axis=1))
    if harmonics.max() > 1e-9:
        return False, "the cable angles are not equally spaced"
    return True, ""


def rot_z(psi):
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def platform_rotation(theta_s, theta_p, psi):
    """R = Rot(omega, theta_p) Rot(e_z, psi) (SPEC 5)."""
    return geometry.rotation(theta_s, theta_p) @ rot_z(psi)


def cables(layout: Layout, R, p, a, b):
    """Cable vectors V_i = A_i - (R b_i + p) (3 x N), lengths (1 x N) and arms R b_i (3 x N)."""
    base, plat = layout.arrays()
    arms = R @ (b * ca.DM(plat))
    V = a * ca.DM(base) - arms - ca.repmat(p, 1, layout.n)
    return V, geometry.column_norms(V), arms


def balance(layout: Layout, R, p, T, m, h, gravity, a, b, F_tip, M_tip):
    """(1')-(2'): residual of the platform's force and moment balance, 6 x 1 (N; N m)."""
    V, l, arms = cables(layout, R, p, a, b)
    pulls = V * ca.repmat(T / l, 3, 1)
    weight = ca.vertcat(0, 0, -m * gravity)
    force = ca.sum2(pulls) + weight - F_tip
    couple = sum(ca.cross(arms[:, i], pulls[:, i]) for i in range(layout.n))
    moment = couple + ca.cross(R @ ca.vertcat(0, 0, h), weight) - M_tip
    return ca.vertcat(force, moment), l


def linear_loads(mech: Mechanism, theta_s, theta_p, t0, px, py, psi):
    """F_tip, M_tip of the linear spine for the offset (px, py) and twist psi (module docstring)."""
    sp = mech.spring
    return linear_spine_loads(spring.compression_load(sp, t0), spring.rigidity(sp, t0), sp.C0 * t0 / sp.free_length,
                              theta_s, theta_p, t0, px, py, psi)


def linear_spine_loads(F2, beta, C, theta_s, theta_p, t0, px, py, psi):
    """F_tip, M_tip of the linear spine of compression F2, rigidity beta and torsional rigidity C
    (numbers or expressions: the co-design's spring is symbolic), (19)-(22) in each base plane."""
    tan_p = ca.tan(theta_p)
    cs, ss = ca.cos(theta_s), ca.sin(theta_s)
    D1, e1, D2, e2 = spring.linear_loads_slope(F2, beta, t0)
    Fx, My = D1 * px + e1 * tan_p * cs, D2 * px + e2 * tan_p * cs
    Fy, Mx = D1 * py + e1 * tan_p * ss, -(D2 * py + e2 * tan_p * ss)
    n = geometry.rotation(theta_s, theta_p) @ ca.DM([0, 0, 1])      # the platform axis R e_z
    Mz = (C * psi / t0 - Mx * n[0] - My * n[1]) / n[2]
    return ca.vertcat(Fx, Fy, -F2), ca.vertcat(Mx, My, Mz)


def frame_components(theta_s, F_tip, M_tip, px, py):
    """(s0, s_perp, F1, F_perp, F2, M, M_perp, M_z) from base components (SPEC 5 names)."""
    cs, ss = ca.cos(theta_s), ca.sin(theta_s)
    return (px * cs + py * ss, -px * ss + py * cs, F_tip[0] * cs + F_tip[1] * ss,
            -F_tip[0] * ss + F_tip[1] * cs, -F_tip[2], -M_tip[0] * ss + M_tip[1] * cs,
            -(M_tip[0] * cs + M_tip[1] * ss), M_tip[2])


def straight_tensions(layout: Layout, F2, m, gravity, t0, a, b):
    """Tensions (1 x N) of a straight-spine start: equal shares of F2 - m g along the vertical."""
    V0, l0s, _ = cables(layout, ca.DM.eye(3), ca.vertcat(0, 0, t0), a, b)
    return (F2 - m * gravity) / layout.n * l0s / ca.fmax(-V0[2, :], 1e-3 * t0)


REPORT = ("s0", "s_perp", "twist", "F1", "F_perp", "F2", "M", "M_perp", "M_z", "T", "l", "r", "spine_r")


@dataclass(frozen=True)
class GeneralModel:
    """The Functions of one mechanism with one spine; z = scale * zeta, g scaled by g_scale.

    residual(zeta[nz], q[7]) -> g[ng] (scaled); report(zeta, q) -> REPORT; start(q) -> zeta of a
    straight-spine guess (linear) -- the rod is started from the linear solution by the caller.
    """
    spine: str
    n: int                   # cables
    nz: int
    ng: int
    t_slice: slice           # the tensions in z
    scale: np.ndarray
    residual: ca.Function
    report: ca.Function
    start: ca.Function
    loads: ca.Function       # (zeta, q) -> F_tip, M_tip in base components
    layout: Layout

    @property
    def sym(self):
        """The symbol type of the Functions (MX for the rod, see build_general)."""
        return ca.SX.sym if self.spine == "linear" else ca.MX.sym

    def tension_scale(self) -> float:
        return float(self.scale[self.t_slice][0])


def _scales(mech: Mechanism, n: int, spine: str):
    F0 = float(spring.compression_load(mech.spring, mech.t0))
    L0 = mech.t0
    lead = [0.1 * L0, 0.1 * L0, 0.1]
    if spine == "rod":
        lead += [0.1 * F0, 0.1 * F0, F0, 0.1 * F0 * L0, 0.1 * F0 * L0, 0.1 * F0 * L0]
    return np.array(lead + [F0 / n] * n), F0, L0


def zeta_tensions(z, N: int):
    """T (1 x N) of zeta z in SI (its last N entries, the tensions)."""
    return z[z.numel() - N:].T


def build_general(mech: Mechanism, spine: str) -> GeneralModel:
    """The general Functions of a mechanism's physics (see `physics`) and a spine, built once."""
    return _build_general(physics(mech), spine)


@functools.lru_cache(maxsize=32)
def _build_general(mech: Mechanism, spine: str) -> GeneralModel:
    if spine not in SPINES:
        raise ValueError(f"spine {spine!r}: expected one of {SPINES}")
    layout = layout_of(mech)
    N = layout.n
    scale, F0, L0 = _scales(mech, N, spine)
    nz = len(scale)
    # The rod's integration is a mapaccum of one step Function: MX keeps it one call, where SX
    # would inline every step (and code generation of the Newton Jacobians would take minutes).
    Sym = ca.SX if spine == "linear" else ca.MX
    zeta = Sym.sym("zeta", nz)
    q = Sym.sym("q", len(Q_NAMES))
    theta_s, theta_p, t0, m, h, a, b = ca.vertsplit(q)
    z = zeta * ca.DM(scale)
    px, py, psi = z[0], z[1], z[2]
    T = zeta_tensions(z, N)
    R = platform_rotation(theta_s, theta_p, psi)
    p = ca.vertcat(px, py, t0)
    if spine == "linear":
        F_tip, M_tip = linear_loads(mech, theta_s, theta_p, t0, px, py, psi)
        tip = Sym(0, 1)
    else:
        F_tip, M_tip = z[3:6], z[6:9]
        F_tip = ca.vertcat(F_tip[0], F_tip[1], -F_tip[2])
        tip = rod.tip_conditions(mech.spring, mech.rod_nodes,
                                 F_tip, M_tip, p, R)
    r6, lengths = balance(layout, R, p, T, m, h, mech.gravity, a, b, F_tip, M_tip)
    g_bal = ca.vertcat(r6[:3] / F0, r6[3:] / (F0 * L0))
    # Tip conditions: position in units of 0.01 t0 ~ 1 mm, orientation in units of 0.01 rad.
    g = ca.vertcat(g_bal, tip[:3] / (0.01 * L0), tip[3:] / 0.01) if spine == "rod" else g_bal
    residual = ca.Function(f"general_{spine}_residual", [zeta, q], [g], ["zeta", "q"], ["g"])

    parts = frame_components(theta_s, F_tip, M_tip, px, py)
    balance_r = ca.mmax(ca.fabs(r6))
    if spine == "rod":
        # The tip conditions as loads: a position error times the compression, an angle error
        # times the bending stiffness per length (N m, like the elastica's spine residual).
        spine_r = ca.fmax(ca.mmax(ca.fabs(tip[:3])) * ca.fabs(F_tip[2]),
                          ca.mmax(ca.fabs(tip[3:])) * mech.spring.beta0 / mech.spring.free_length)
    else:
        spine_r = Sym(0)
    report = ca.Function(f"general_{spine}_report", [zeta, q],
                         [*parts[:2], psi, *parts[2:], T, lengths, balance_r, spine_r],
                         ["zeta", "q"], list(REPORT))

    # A straight-spine start: no offset or twist; the tensions carry F2 - m g vertically.
    F2 = spring.compression_load(mech.spring, t0)
    T0 = straight_tensions(layout, F2, m, mech.gravity, t0, a, b)
    lead = [0, 0, 0] if spine == "linear" else [0, 0, 0, 0, 0, F2, 0, 0, 0]
    z0 = ca.vertcat(*lead, T0.T) / ca.DM(scale)
    start = ca.Function(f"general_{spine}_start", [q], [z0], ["q"], ["zeta"])
    loads = ca.Function(f"general_{spine}_loads", [zeta, q], [F_tip, M_tip], ["zeta", "q"], ["F_tip", "M_tip"])
    return GeneralModel(spine, N, nz, int(g.numel()), slice(nz - N, nz), scale, residual, report, start,
                        loads, layout)
