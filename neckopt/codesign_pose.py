"""One pose of the co-design NLP, symbolic in the design (issue 14): tensions, the pose block's
equations, the cable ends and the limits' rows, for every layout the co-design runs on.

* The paper's layout, linear spine: the closed form (23)-(25), no block (model.parametric).
* The paper's layout, elastica: a block of unknowns, the collocated (18) and the in-plane
  balance (_elastica_block).
* Any other layout, linear spine (SPEC 5, general.py): a block w = zeta = (p_x, p_y, psi, T) held
  to the six balance equations (1')-(2') -- square for three cables -- and for N > 3 the min-norm
  distribution's KKT system [grad f + J^T lambda; g] with a pinned set (distribution.
  pinned_kkt_equations), w = (zeta, lambda): the least sum T_i^2 with the cables the pose's
  `pinned` input names held at their tension limit, which is the production's bounded min-norm
  (distribution.limited_solve) wherever the pinned set is that solution's active set (the
  co-design's exchange takes it from the production, codesign.pinned_sets).
* Any other layout, rod: a block w = zeta = (p_x, p_y, psi, F_x, F_y, F2, M_x, M_y, M_z, T) held
  to general.py's rod equations (the balance and the six tip conditions of rod.py's RK4
  integration, rod.integrate_spring: the spring as inputs) -- square for three cables, for N > 3
  with the min-norm's KKT system and its pinned set as the linear spine's, w = (zeta, lambda);
  started by Newton from the linear block's solution, continued in theta_p; its limits at
  limits.py's points of the rod (the step ends and cubic Hermite points between them), its own
  local compression in the gap.
* The paper's layout, rod: a block w = zeta_p = (s0, F1, F2, M, S, delta) of its planar
  distribution's reduction (distribution._planar_rod, T_i = (S + delta/2 cos(alpha_i - theta_s)) l_i)
  held to the in-plane components of the same rod equations; its limits as the three cables'.
* Any other layout where the planar distribution exists, elastica: a block w = zeta = (s0, F1,
  M, the profile at the nodes, T) held to the planar system's equations (the in-plane balance,
  the collocated (18), the two odd rows; distribution.planar_elastica_equations) -- square for
  four cables, for N > 4 with the KKT system of the least sum T^2 -- and the limits in the
  bending plane, as on the paper's layout.

The spring enters as K, l0, beta0 (and C0: the twist) expressions of the design; the scales of
the equations are the config's (F0 = K (l0 - t0), L0 = t0), fixed numbers, as in general.py.
The limits (neckopt/limits.py's definitions) are rows >= 0 at SAMPLES + 1 points of the
centreline: under the planar distribution (the paper's layout; the elastica elsewhere) in the
bending plane (the bending moment signed, a row per side of the bend), on the general linear
spine in 3D (its graph in both base planes, the bending moment across the tangent as its square,
so every row is smooth).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from . import distribution, general, geometry, limits, model as model_mod, rod, spring as spring_model
from .config import Mechanism
from .statics import uses_general

#: Points of the centreline per pose at which the NLP imposes the spine's limits.
SAMPLES = 64
#: The clearance between the NLP's points, asked for on top of the limit. A bound of the distance's
#: dip between points h apart, h^2 (1/d + kappa) / 8, is 1.5e-5 m at the prototype's bounds (h =
#: t0 / 64 = 1.3 mm, d >= 2 cm, kappa <= 15 /m); the dip met is far smaller (the cables nearly
#: parallel to the spine, the least distance at its ends): the rows and limits.margins' refined
#: minimum agree to 6e-8 m (tests/test_codesign_general.py). Either way the exchange's check by
#: limits.margins decides: a design whose rows hold but whose check fails is not returned.
CLEARANCE_ALLOWANCE = 5e-6
#: Relative allowance for the stress and the coil gap between the points (their profiles are
#: smooth; the rows' extremes and limits.margins' refined ones agree to 2e-5 relative; the
#: check decides, as for the clearance).
STRESS_ALLOWANCE = 1e-4
#: Asked for on top of limits.cable_diameter (m): the rows hold the distance at fixed closest
#: points, which overestimates the segments' distance at the next design by second-order terms.
CABLE_ALLOWANCE = 1e-6
#: Continuation steps in theta_p of a block's start off the paper's layout (Newton from the
#: straight spine).
START_STEPS = 4


def pairs(n: int) -> tuple:
    """The pairs (i, j), i < j, of n cables."""
    return tuple(zip(*(v.tolist() for v in np.triu_indices(n, 1))))


#: The pairs of the paper's four cables.
PAIRS = pairs(4)


@dataclass(frozen=True)
class PoseState:
    """One pose at the design: q = (theta_s, theta_p, t0, m, h, a, b), T (1 x N), the block's
    equations (= 0; none for the closed form), rows >= 0 of the closed form (a real root of (25)),
    the in-plane offset s0 (the elastica's branch row; None on the general linear spine), the cable
    ends (3 x N each) and `spine()`: the spine's limits as rows >= 0."""
    q: object
    T: object
    eqs: object
    disc: object
    s0: object
    base: object
    top: object
    spine: Callable


@functools.lru_cache(maxsize=4)
def _pose_function(gravity: float) -> ca.Function:
    """(pose[7], spring[3] = K, l0, beta0) -> T[1x4], s0, F1, M, S, delta, disc: (23)-(25) symbolic
    in the spring, from model.parametric's closed form."""
    specs = model_mod.parametric(gravity)
    ins, (s0, F1, M, S, delta, disc), _, _ = specs["linear_inplane"]
    spring_syms = ins[len(model_mod.INPLANE):]
    t_ins, (Tl, _), _, _ = specs["tensions"]
    theta_s, s0_, S_, delta_ = t_ins[0], t_ins[3], t_ins[4], t_ins[5]
    pose = [theta_s, *ins[:len(model_mod.INPLANE)]]           # model.POSE's order
    T = ca.substitute(Tl, ca.vertcat(s0_, S_, delta_), ca.vertcat(s0, S, delta))
    return ca.Function("codesign_pose", [ca.vertcat(*pose), ca.vertcat(*spring_syms)],
                       [T, s0, F1, M, S, delta, disc], ["q", "spring"], ["T", "s0", "F1", "M", "S", "delta", "disc"])


@functools.lru_cache(maxsize=4)
def _elastica_block(gravity: float, n: int, F0: float, L0: float) -> tuple[ca.Function, ca.Function]:
    """The elastica's pose block, the spring symbolic: `block` (w, q[7], spring[3]) -> (equations,
    T[1x4], s0, F1, M, s, s' at the SAMPLES + 1 points of [0, t0]) and `start` (q, spring) -> w.

    w = zeta of model.build_elastica (s0, F1, M, S, delta and the profile at the n + 1 Chebyshev
    nodes, z = scale * zeta with the config's F0 = K (l0 - t0) and L0 = t0): its square system,
    the in-plane balance (model.parametric's) and (18) collocated (spring.elastica_residual), over
    F0; the centreline by the nodes' interpolant; started from the linear closed form and its
    profile (20), as the production solve is."""
    scale = ca.DM([0.1 * L0, 0.1 * F0, 0.1 * F0 * L0, F0 / L0, F0 / L0] + [0.1 * L0] * (n + 1))
    w, q, spr = ca.SX.sym("w", n + 6), ca.SX.sym("q", 7), ca.SX.sym("spring", 3)
    z = w * scale
    theta_s, theta_p, t0, m, h, a, b = (q[i] for i in range(7))
    K, l0, beta0 = spr[0], spr[1], spr[2]
    F2, beta = K * (l0 - t0), beta0 * t0 / l0
    s0, F1, M, S, delta, nodes = z[0], z[1], z[2], z[3], z[4], z[5:]
    planar = model_mod.parametric_function("inplane_equations", gravity)(
        theta_p, t0, m, h, a, b, s0, F1, M, S, delta, K, l0, beta0)
    eqs = ca.vertcat(planar[0], planar[1], planar[2] / t0,
                     spring_model.elastica_residual(nodes, M, F1, s0, F2, beta, t0, theta_p, n)) / F0
    T, _ = model_mod.parametric_function("tensions", gravity)(theta_s, theta_p, t0, s0, S, delta, a, b, K, l0, beta0)
    block = ca.Function("codesign_elastica", [w, q, spr], [eqs, T, s0, F1, M, *_sampled(nodes, n, t0)])
    _, s0_l, F1_l, M_l, S_l, delta_l, _ = _pose_function(gravity).call([q, spr])
    profile = spring_model.linear_profile(ca.DM(spring_model.chebyshev_nodes(n)) * t0, M_l, F1_l, s0_l, F2, beta, t0)
    start = ca.Function("codesign_elastica_start", [q, spr],
                        [ca.vertcat(s0_l, F1_l, M_l, S_l, delta_l, profile) / scale])
    return block, start


def _sampled(nodes, n: int, t0):
    """The collocated profile s and its slope ds/dt at the SAMPLES + 1 points of [0, t0] (rows),
    from its values at the n + 1 Chebyshev nodes (the nodes' interpolant)."""
    L = spring_model.interpolation_matrix(n, np.linspace(0.0, 1.0, SAMPLES + 1))
    return (ca.DM(L) @ nodes).T, (ca.DM(L @ spring_model.chebyshev_differentiation(n)) @ nodes).T / t0


def _elastica_args(mech: Mechanism) -> tuple:
    return (mech.gravity, mech.elastica_nodes, float(spring_model.compression_load(mech.spring, mech.t0)), mech.t0)


def general_block(mech: Mechanism, spine: str = "linear") -> tuple[ca.Function, ca.Function, np.ndarray]:
    """A general layout's pose block (module docstring), built once per mechanism physics:
    `block` (w, q[7], spring[4] = K, l0, beta0, C0, pinned) -> (equations, T[1xN], p_x, p_y, psi,
    F_tip, M_tip; the rod's states at its step ends, 12 x rod_nodes),
    `start` (q, spring, pinned) -> w and the bounds of w (general.py's scaled units:
    distribution.BOX). `pinned` = (side[N], bound[N] in N) is the KKT block's active set of the
    tension limits (distribution.pinned_kkt_equations; empty for three cables). The linear
    spine's start: Newton from the straight spine, continued in theta_p; the rod's: Newton from
    the linear block's solution (its offset, twist and tensions, and its loads), continued
    likewise."""
    return _general_block(general.physics(mech), spine)


@functools.lru_cache(maxsize=8)
def _general_block(mech: Mechanism, spine: str):
    layout = general.layout_of(mech)
    N = layout.n
    scale, F0, L0 = general._scales(mech, N, spine)
    nz = len(scale)
    kkt = N > 3
    # The rod's integration is a mapaccum of one step Function: MX keeps it one call (general.py).
    Sym = ca.SX if spine == "linear" else ca.MX
    n_eq = 6 if spine == "linear" else 12
    zeta, lam = Sym.sym("zeta", nz), Sym.sym("lam", n_eq if kkt else 0)
    q, spr = Sym.sym("q", len(general.Q_NAMES)), Sym.sym("spring", 4)
    pinned = Sym.sym("pinned", 2 * N if kkt else 0)
    g, outs = _balance(mech, layout, spine, zeta * ca.DM(scale), q, spr, F0, L0)
    eqs = distribution.pinned_kkt_equations(g, zeta, lam, slice(nz - N, nz), pinned[:N],
                                          pinned[N:] / ca.DM(scale[nz - N:])) if kkt else g
    name = f"codesign_general_{N}" + ("" if spine == "linear" else f"_{spine}")
    outs = [eqs, *outs]
    # w = (zeta, lambda) as one input (MX Functions take whole symbols only).
    inner = ca.Function(f"{name}_parts", [zeta, lam, q, spr, pinned], outs)
    w = Sym.sym("w", nz + lam.numel())
    block = ca.Function(name, [w, q, spr, pinned], inner.call([w[:nz], w[nz:], q, spr, pinned]))
    balance_rows = ca.Function(f"{name}_balance", [zeta, q, spr], [g])

    if spine == "linear":    # the straight spine (general.py's), Newton continued in theta_p
        t0, m, a, b = q[2], q[3], q[5], q[6]
        T0 = general.straight_tensions(layout, spr[0] * (spr[1] - t0), m, mech.gravity, t0, a, b)
        first = ca.Function("straight", [q, spr, pinned], [ca.vertcat(0, 0, 0, T0.T) / ca.DM(scale)])
    else:
        first = _rod_first(mech, N)
    start = _continued_start(name, block, balance_rows, nz, N, first)
    box = np.full(w.numel(), np.inf)
    box[:nz] = distribution.BOX["other"]
    box[:3] = distribution.BOX["offset"], distribution.BOX["offset"], distribution.BOX["twist"]
    return block, start, box


def paper_rod_block(mech: Mechanism) -> tuple[ca.Function, ca.Function, np.ndarray]:
    """The rod's pose block on the paper's layout under its planar distribution
    (distribution._planar_rod, SPEC 2's reduction, the spring symbolic): w = zeta_p = (s0, F1,
    F2, M, S, delta) scaled, the tensions T_i = (S + delta/2 cos(alpha_i - theta_s)) l_i, held to
    the in-plane components of general.py's rod equations (the balance along e_s and e_z and about
    the bending axis, the tip's likewise; the out-of-plane ones vanish by the layout's symmetry),
    square; `block` and `start` as general_block's (the same outputs), the start Newton from the
    linear closed form at theta_p / START_STEPS, continued in theta_p."""
    return _paper_rod_block(general.physics(mech))


@functools.lru_cache(maxsize=4)
def _paper_rod_block(mech: Mechanism):
    layout = general.layout_of(mech)
    scale_g, F0, L0 = general._scales(mech, layout.n, "rod")
    scale = ca.DM(distribution.planar_rod_scale(mech))
    w, q, spr = ca.MX.sym("w", 6), ca.MX.sym("q", len(general.Q_NAMES)), ca.MX.sym("spring", 4)
    g, outs = _balance(mech, layout, "rod", distribution.planar_rod_expand(mech)(w, q) * ca.DM(scale_g), q, spr,
                       F0, L0)
    eqs = ca.vertcat(*distribution.in_plane_rows(g, ca.cos(q[0]), ca.sin(q[0]), "rod"))
    name = "codesign_paper_rod"
    block = ca.Function(name, [w, q, spr], [eqs, *outs])
    K, l0, beta0 = spr[0], spr[1], spr[2]
    q1 = ca.vertcat(q[0], q[1] / START_STEPS, q[2:])
    _, s0, F1, M, S, delta, _ = _pose_function(mech.gravity).call([q1, ca.vertcat(K, l0, beta0)])
    first = ca.Function("paper_rod_first", [q, spr], [ca.vertcat(s0, F1, K * (l0 - q[2]), M, S, delta) / scale])
    start = _continued_start(name, block, ca.Function("balance", [w, q, spr], [eqs]), 6, layout.n, first)
    return block, start, np.full(6, np.inf)


def _balance(mech, layout, spine, z, q, spr, F0, L0):
    """general.py's equations at z (its zeta in SI) and the pose q, the spring (K, l0, beta0, C0)
    symbolic: (g, [T, p_x, p_y, psi, F_tip, M_tip] and the rod's states at its step ends): the six
    balance components (1')-(2') over F0 and F0 L0, and the rod's six tip conditions with their
    scales."""
    theta_s, theta_p, t0, m, h, a, b = ca.vertsplit(q)
    K, l0, beta0, C0 = ca.vertsplit(spr)
    N = layout.n
    px, py, psi = z[0], z[1], z[2]
    p = ca.vertcat(px, py, t0)
    T = general.zeta_tensions(z, N)
    R = general.platform_rotation(theta_s, theta_p, psi)
    if spine == "linear":
        F_tip, M_tip = general.linear_spine_loads(K * (l0 - t0), beta0 * t0 / l0, C0 * t0 / l0,
                                                  theta_s, theta_p, t0, px, py, psi)
    else:
        F_tip, M_tip = ca.vertcat(z[3], z[4], -z[5]), z[6:9]
        r_end, Q_end, states = rod.integrate_spring(mech.rod_nodes, F_tip, M_tip, p, spr)
    r6, _ = general.balance(layout, R, p, T, m, h, mech.gravity, a, b, F_tip, M_tip)
    g = ca.vertcat(r6[:3] / F0, r6[3:] / (F0 * L0))
    if spine == "rod":
        g = ca.vertcat(g, (r_end - p) / (0.01 * L0), rod.vee(R.T @ Q_end) / 0.01)
    return g, [T, px, py, psi, F_tip, M_tip] + ([states] if spine == "rod" else [])


def _with_multipliers(balance_rows: ca.Function, zeta0, q, spr, nw: int, nz: int, N: int):
    """zeta0 and, for a KKT block (nw > nz), the least-squares multipliers of the balance rows
    at zeta0 (J J^T lambda = -J grad f, f = sum T^2 / 2 of zeta's last N entries)."""
    if nw == nz:
        return zeta0
    zs, qs, ss = (balance_rows.mx_in(k) for k in range(3))
    lam = distribution.least_squares_multipliers(balance_rows(zs, qs, ss), zs, slice(nz - N, nz))
    return ca.vertcat(zeta0, ca.Function("multipliers", [zs, qs, ss], [lam])(zeta0, q, spr))


def _newton(name: str, block: ca.Function) -> ca.Function:
    """Newton on a block's equations: (w guess, [q; spring; pinned]) -> w (pinned: a general
    block's)."""
    w, *rest = block.mx_in()
    return ca.rootfinder(f"{name}_newton", "newton", ca.Function("g", [w, ca.vertcat(*rest)], [block(w, *rest)[0]]),
                         {"abstol": 1e-12, "max_iter": 50, "error_on_fail": False})


def _rod_first(mech, N) -> ca.Function:
    """(q, spring) -> zeta of the rod's block from the linear block's solution at theta_p /
    START_STEPS (distribution._rod_start's map: the same offset, twist and tensions, and its
    loads): the first guess of its start, which Newton continues in theta_p (_continued_start) as
    the production's rod is where Newton loses a pose."""
    lin_block, lin_start, _ = _general_block(mech, "linear")
    scale = ca.DM(general._scales(mech, N, "rod")[0])
    q, spr = ca.MX.sym("q", len(general.Q_NAMES)), ca.MX.sym("spring", 4)
    q1 = ca.vertcat(q[0], q[1] / START_STEPS, q[2:])
    pinned = ca.MX.sym("pinned", lin_block.size1_in(3))
    _, T, px, py, psi, F_lin, M_lin = lin_block.call([lin_start.call([q1, spr, pinned])[0], q1, spr, pinned])
    return ca.Function("rod_first", [q, spr, pinned], [ca.vertcat(px, py, psi, F_lin[0], F_lin[1], -F_lin[2], M_lin,
                                                                T.T) / scale])


def _continued_start(name: str, block: ca.Function, balance_rows: ca.Function, nz: int, N: int,
                     first: ca.Function) -> ca.Function:
    """(q, spring[, pinned]) -> w: a block's start, Newton on its equations continued in theta_p in
    START_STEPS steps (a general block's active set `pinned` throughout) from the first guess of
    zeta first(q, spring[, pinned]) (the straight spine's; the rod's, _rod_first), with
    least-squares multipliers of the balance rows (zeta, q, spring) for a KKT block (w longer
    than zeta)."""
    qs, sp, *pinned = block.mx_in()[1:]
    rf = _newton(name, block)
    zs = first(qs, sp, *pinned)
    wk = _with_multipliers(balance_rows, zs, qs, sp, block.size1_in(0), nz, N)
    for k in range(1, START_STEPS + 1):
        wk = rf(wk, ca.vertcat(qs[0], qs[1] * k / START_STEPS, qs[2:], sp, *pinned))
    return ca.Function(f"{name}_start", [qs, sp, *pinned], [wk])


def planar_elastica_block(mech: Mechanism) -> tuple[ca.Function, ca.Function, np.ndarray]:
    """The elastica's pose block on a layout other than the paper's where the planar distribution
    exists (distribution._planar_elastica, the spring symbolic): `block` (w, q[7], spring[3] = K,
    l0, beta0) -> (equations, T[1xN], s0, F1, M, s, s' at the SAMPLES + 1 points of [0, t0]),
    `start` (q, spring) -> w and the bounds of w. w = zeta = (s0, F1, M, s[n+1], T) held to
    distribution.planar_elastica_equations -- square for four cables (the paper's mechanism
    turned), for N >= 5 with the least sum T^2's KKT system (w = (zeta, lambda)), the planar
    distribution's. Its start: Newton from the straight spine, continued in theta_p."""
    return _planar_elastica_block(general.physics(mech))


@functools.lru_cache(maxsize=8)
def _planar_elastica_block(mech: Mechanism):
    n, N = mech.elastica_nodes, mech.n_cables
    scale = distribution.planar_elastica_scale(mech)
    nz = len(scale)
    w0 = ca.SX.sym("w", nz)
    q, spr = ca.SX.sym("q", len(general.Q_NAMES)), ca.SX.sym("spring", 3)
    t0, m, a, b = q[2], q[3], q[5], q[6]
    K, l0, beta0 = ca.vertsplit(spr)
    F2 = K * (l0 - t0)
    g, (s0, F1, M, nodes, T, _, _) = distribution.planar_elastica_equations(mech, w0 * ca.DM(scale), q, F2,
                                                                           beta0 * t0 / l0)
    kkt = N > 4
    w = ca.vertcat(w0, ca.SX.sym("lam", g.numel())) if kkt else w0
    eqs = distribution.kkt_equations(g, w0, w[nz:], slice(nz - N, nz)) if kkt else g
    block = ca.Function(f"codesign_planar_elastica_{N}", [w, q, spr],
                        [eqs, T.T, s0, F1, M, *_sampled(nodes, n, t0)])
    T0 = general.straight_tensions(general.layout_of(mech), F2, m, mech.gravity, t0, a, b)
    straight = ca.Function("straight", [q, spr], [ca.vertcat(ca.DM.zeros(n + 4), T0.T) / ca.DM(scale)])
    start = _continued_start(f"codesign_planar_elastica_{N}", block,
                             ca.Function("balance", [w0, q, spr], [g]), nz, N, straight)
    box = np.full(w.numel(), np.inf)
    box[:nz] = distribution.BOX["other"]
    box[0] = distribution.BOX["offset"]
    return block, start, box


def _layout_block(mech: Mechanism, model: str):
    """(block, start, box) of a block built on general.py: the rod's on the paper's layout; on
    the others the planar elastica's or the general linear spine's or rod's."""
    if model == "rod" and mech.is_paper_layout:
        return paper_rod_block(mech)
    return planar_elastica_block(mech) if model == "elastica" else general_block(mech, model)


def block_size(mech: Mechanism, model: str) -> int:
    """Unknowns of one pose's block in the NLP: none for the paper's closed form, the elastica's
    zeta, the general block's w."""
    if uses_general(mech, model, None):
        return _layout_block(mech, model)[0].size1_in(0)
    return 0 if model == "linear" else mech.elastica_nodes + 6


def state(mech: Mechanism, model: str, v: dict, consts, ts, tp, w, pinned=None) -> PoseState:
    """The pose (theta_s, theta_p) of the design v (consts: spring_constants of v), w its block,
    `pinned` a general block's active set of the tension limits (general_block; pinned_size)."""
    K, l0, h0, beta0, C0 = consts
    t0, a, b = v["t0"], v["base_radius"], v["platform_radius"]
    d, r = v["wire_diameter"], v["coil_radius"]
    q = pose_q(mech, v, ts, tp)
    if uses_general(mech, model, None):
        if model == "elastica":
            return _planar_elastica_state(mech, q, consts, d, r, w)
        return (_rod_state if model == "rod" else _general_state)(mech, q, consts, d, r, w, pinned)
    spr = ca.vertcat(K, l0, beta0)
    if model == "elastica":
        eqs, T, s0, F1, M, s, ds = _elastica_block(*_elastica_args(mech))[0].call([w, q, spr])
        disc = ca.SX(0, 1)
    else:
        T, s0, F1, M, _, _, disc = _pose_function(mech.gravity).call([q, spr])
        t = t0 * ca.DM(np.linspace(0.0, 1.0, SAMPLES + 1)).T
        s, ds = spring_model.linear_shape(t, M, F1, s0, K * (l0 - t0), beta0 * t0 / l0, t0)
        eqs = ca.SX(0, 1)
    base, top = _cable_ends(q, s0, a, b)
    return PoseState(q, T, eqs, disc, s0, base, top,
                     lambda: _spine_limits(mech, q, consts, d, r, s0, F1, M, s, ds, base, top))


def pose_q(mech: Mechanism, v: dict, ts, tp):
    """q = (theta_s, theta_p, t0, m, h, a, b) of the pose (general.Q_NAMES, model.POSE), the payload nominal."""
    m, h = mech.payload.nominal
    return ca.vertcat(ts, tp, v["t0"], m, h, v["base_radius"], v["platform_radius"])


def shared_blocks(mech: Mechanism, model: str) -> bool:
    """Whether a pose's block is one for every theta_s at its theta_p: on the paper's layout the
    elastica's and the rod's unknowns and equations are those of the bending plane (the paper's
    (18) and in-plane balance; distribution._planar_rod's, identical in theta_s by the layout's
    symmetry), only the tensions' expansion T_i(theta_s) depends on it."""
    return mech.is_paper_layout and model in ("elastica", "rod")


def tensions(mech: Mechanism, model: str, v: dict, consts, ts, tp, w):
    """state(...).T without the block's equations (an MX block's call would integrate the rod for
    them too): the paper's rod's by its expansion, a general block's from its zeta, which ends
    with T in general.py's scaled units; the SX states' (the elastica's, the closed form's) are
    pruned to T by the graph itself."""
    if model == "rod" and mech.is_paper_layout:
        return _paper_rod_tensions(general.physics(mech))(w, pose_q(mech, v, ts, tp))
    if uses_general(mech, model, None) and model != "elastica":
        scale = general._scales(general.physics(mech), general.layout_of(mech).n, model)[0]
        return general.zeta_tensions(w[:len(scale)] * ca.DM(scale), general.layout_of(mech).n)
    return state(mech, model, v, consts, ts, tp, w).T


@functools.lru_cache(maxsize=4)
def _paper_rod_tensions(mech: Mechanism) -> ca.Function:
    N = general.layout_of(mech).n
    scale_g = general._scales(mech, N, "rod")[0]
    w, q = ca.MX.sym("w", 6), ca.MX.sym("q", len(general.Q_NAMES))
    z = distribution.planar_rod_expand(mech)(w, q) * ca.DM(scale_g)
    return ca.Function("codesign_paper_rod_tensions", [w, q], [general.zeta_tensions(z, N)])


def _general_state(mech, q, consts, d, r, w, pinned) -> PoseState:
    K, l0, h0, beta0, C0 = consts
    t0 = q[2]
    eqs, T, px, py, psi, F_tip, M_tip = general_block(mech)[0].call([w, q, ca.vertcat(K, l0, beta0, C0), pinned])
    p = ca.vertcat(px, py, t0)
    base, top = _layout_ends(mech, q, psi, p)

    def spine():
        F2, beta = K * (l0 - t0), beta0 * t0 / l0
        t = t0 * ca.DM(np.linspace(0.0, 1.0, SAMPLES + 1)).T
        # The linear spine's graph in each base plane (general.py): (p_x, F_x, M_y), (p_y, F_y, -M_x).
        x, dx = spring_model.linear_shape(t, M_tip[1], F_tip[0], px, F2, beta, t0)
        y, dy = spring_model.linear_shape(t, -M_tip[0], F_tip[1], py, F2, beta, t0)
        pts = ca.vertcat(x, y, t)
        tan = ca.vertcat(dx, dy, ca.DM.ones(1, SAMPLES + 1))
        return _spine_rows_3d(mech, consts, d, r, p, F_tip, M_tip, pts, tan, t0 / l0, base, top)
    return PoseState(q, T, eqs, ca.SX(0, 1), None, base, top, spine)


def _rod_state(mech, q, consts, d, r, w, pinned) -> PoseState:
    """The rod's pose: its block, and its limits at the points limits.py samples (the RK4 step
    ends and cubic Hermite points between them, limits.hermite_matrices), the local compression
    lambda = 1 + F_tip . Q e_z / (K l0) in the coil gap."""
    K, l0, h0, beta0, C0 = consts
    t0 = q[2]
    blk = _layout_block(mech, "rod")[0]
    # The paper's layout's rod block is square (its planar distribution's reduction): no pinned set.
    eqs, T, px, py, psi, F_tip, M_tip, states = blk.call([w, q, ca.vertcat(K, l0, beta0, C0),
                                                          *([pinned] if blk.n_in() > 3 else [])])
    p = ca.vertcat(px, py, t0)
    base, top = _layout_ends(mech, q, psi, p)

    def spine():
        n = mech.rod_nodes
        Y = ca.horzcat(ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3))), states)      # 12 x n+1
        axis = Y[9:12, :]                                                              # Q e_z
        lam = 1 + (F_tip.T @ axis) / (K * l0)
        dr = axis * ca.repmat(lam, 3, 1)
        H0, H1, D0, D1, L = (ca.DM(H) for H in limits.hermite_matrices(n, limits.rod_substeps(n)))
        step = l0 / n
        pts = Y[:3, :] @ H0 + step * (dr @ H1)
        tan = Y[:3, :] @ D0 / step + dr @ D1
        return _spine_rows_3d(mech, consts, d, r, p, F_tip, M_tip, pts, tan, lam @ L, base, top)
    return PoseState(q, T, eqs, ca.MX(0, 1), None, base, top, spine)


def _spine_rows_3d(mech, consts, d, r, p, F_tip, M_tip, pts, tan, lam, base, top):
    """The limits' rows >= 0 along a 3D centreline (points and tangents 3 x S, the local
    compression lambda): the clearance at the points, the stress and coil gap from the internal
    moment m = M_tip + (p - r) x F_tip across the tangent (as its square) and the axial load."""
    S = pts.size2()
    arm = ca.repmat(p, 1, S) - pts
    F = ca.repmat(F_tip, 1, S)
    moment = ca.repmat(M_tip, 1, S) + ca.vertcat(arm[1, :] * F[2, :] - arm[2, :] * F[1, :],
                                                 arm[2, :] * F[0, :] - arm[0, :] * F[2, :],
                                                 arm[0, :] * F[1, :] - arm[1, :] * F[0, :])
    tt = ca.sum1(tan * tan)
    bend2 = ca.sum1(moment * moment) - ca.sum1(moment * tan) ** 2 / tt       # |m_b|^2
    axial = -ca.sum1(F * tan) / ca.sqrt(tt)
    rows = [_clearance_rows(mech, d, r, pts, base, top)]
    M_ref = float(spring_model.compression_load(mech.spring, mech.t0)) * mech.t0
    rows += _bending_rows(mech, consts, d, r, lam, axial, bend2, M_ref)
    return ca.vertcat(*rows)


def _layout_ends(mech, q, psi, p):
    """Base and platform anchors (3 x N each) of a general layout at the pose q with the twist psi
    and the platform's origin p."""
    layout = general.layout_of(mech)
    V, _, _ = general.cables(layout, general.platform_rotation(q[0], q[1], psi), p, q[5], q[6])
    base = q[5] * ca.DM(layout.arrays()[0])
    return base, base - V                            # the platform anchors R b_i + p


def _planar_elastica_state(mech, q, consts, d, r, w) -> PoseState:
    K, l0, _, beta0, _ = consts
    eqs, T, s0, F1, M, s, ds = planar_elastica_block(mech)[0].call([w, q, ca.vertcat(K, l0, beta0)])
    base, top = _layout_ends(mech, q, 0, ca.vertcat(s0 * ca.cos(q[0]), s0 * ca.sin(q[0]), q[2]))
    return PoseState(q, T, eqs, ca.SX(0, 1), s0, base, top,
                     lambda: _spine_limits(mech, q, consts, d, r, s0, F1, M, s, ds, base, top))


def _clearance_rows(mech, d, r, pts, base, top):
    """Per cable and point: the squared distance from the point to the cable's segment over the
    clearance asked for (r + d/2 + limits.clearance + CLEARANCE_ALLOWANCE) squared, less one."""
    need = r + d / 2 + mech.limits.clearance + CLEARANCE_ALLOWANCE
    n_pts = pts.size2()
    rows = []
    for i in range(base.size2()):
        A = base[:, i]
        AB = top[:, i] - A
        rel = pts - ca.repmat(A, 1, n_pts)
        u = ca.fmin(ca.fmax((AB.T @ rel) / ca.dot(AB, AB), 0), 1)
        gap = rel - AB @ u
        rows.append((ca.sum1(gap * gap) / need ** 2 - 1).T)            # >= 0 at every point
    return ca.vertcat(*rows)


def _bending_rows(mech, consts, d, r, lam, axial, bend2, M_ref):
    """The stress and coil-gap limits as bounds on the bending moment |m_b| (3D spine): each
    limit allows |m_b| <= B (B from the axial load for the stress, from the local compression
    lambda for the gap), held as B >= 0 and B^2 - |m_b|^2 >= 0 (smooth where |m_b| crosses
    zero), over M_ref."""
    sp = mech.spring
    K, l0, h0, beta0, _ = consts
    D = 2 * r
    rows = []
    # The axial load signed (limits.shear_stress takes |F|), as on the paper's layout's rows: under
    # the preload it is a compression; where it were not, the rows would allow more stress than
    # limits.py counts, and the exchange's check by limits.margins would refuse the design.
    if sp.max_shear_stress is not None:
        allowed = ((1 - STRESS_ALLOWANCE) * sp.max_shear_stress * math.pi * d ** 3 / limits.wahl_factor(D / d)
                   - 8 * axial * D) / 16
        rows += [(allowed / M_ref).T, ((allowed ** 2 - bend2) / M_ref ** 2).T]
    allowed = beta0 * (lam - d / h0 - STRESS_ALLOWANCE) / r
    rows += [(allowed / M_ref).T, ((allowed ** 2 - bend2) / M_ref ** 2).T]
    return rows


def _spine_limits(mech, q, consts, d, r, s0, F1, M, s, ds, base, top):
    """The limits at one pose in its bending plane (the paper's layout; the planar elastica on the
    others) as constraint rows g >= 0 (m, Pa / scale, m):
    clearance at the points, stress and coil gap on both sides, in the limits.py definitions
    (module docstring); s, ds: the centreline and its slope at the SAMPLES + 1 points of [0, t0]."""
    sp = mech.spring
    K, l0, h0, beta0, _ = consts
    theta_s, t0 = q[0], q[2]
    F2 = K * (l0 - t0)
    t = t0 * ca.DM(np.linspace(0.0, 1.0, SAMPLES + 1)).T
    moment = M + F2 * (s0 - s) + F1 * (t0 - t)
    axial = (F2 - F1 * ds) / ca.sqrt(1 + ds ** 2)
    e_s, _, _ = geometry.bending_frame(theta_s)
    pts = ca.vertcat(e_s[0] * s, e_s[1] * s, t)                        # 3 x S+1
    rows = [_clearance_rows(mech, d, r, pts, base, top)]
    D = 2 * r
    wahl = limits.wahl_factor(D / d)
    lam = t0 / l0
    for sign in (1, -1):
        if sp.max_shear_stress is not None:
            tau = wahl * (8 * axial * D + 16 * sign * moment) / (math.pi * d ** 3)
            rows.append((1 - STRESS_ALLOWANCE - tau / sp.max_shear_stress).T)
        coil = h0 * (lam - r * sign * moment / beta0) - d
        rows.append((coil - STRESS_ALLOWANCE * h0).T / h0)
    return ca.vertcat(*rows)


def _cable_ends(q, s0, a, b):
    """Base and platform anchors (3 x 4 each) of the paper's layout at the pose q = (theta_s,
    theta_p, t0, ...) with the offset s0 (the platform's origin s0 e_s + t0 e_z, no twist)."""
    e_s, _, _ = geometry.bending_frame(q[0])
    arms = geometry.rotation(q[0], q[1]) @ (b * geometry.DIRECTIONS)
    return a * ca.DM(geometry.DIRECTIONS), arms + ca.repmat(s0 * e_s + ca.vertcat(0, 0, q[2]), 1, 4)


def cable_pair(mech: Mechanism, st: PoseState, pair, params):
    """The cable-cable distance of one pair at one pose as a row >= 0: the squared distance between
    P_i(s) and P_j(t), params = (s, t) the closest points' parameters the check grid found, less
    (cable_diameter + CABLE_ALLOWANCE)^2, over the config's a^2; pair (one-hot over pairs(N))
    picks (i, j)."""
    n = st.base.size2()
    i, j = (ca.DM(np.eye(n)[list(v)].T) @ pair for v in zip(*pairs(n)))      # one-hot over the cables
    P = st.base @ i + params[0] * (st.top - st.base) @ i
    Q = st.base @ j + params[1] * (st.top - st.base) @ j
    need = mech.limits.cable_diameter + CABLE_ALLOWANCE
    return (ca.sumsqr(P - Q) - need ** 2) / mech.base_radius ** 2


def pinned_size(mech: Mechanism, model: str) -> int:
    """Entries of a pose's active set of the tension limits (general_block's `pinned`): 2N for the
    general KKT blocks, else none."""
    if uses_general(mech, model, None):
        blk = _layout_block(mech, model)[0]
        return blk.size1_in(3) if blk.n_in() > 3 else 0
    return 0


def init_block(mech: Mechanism, model: str, q, consts, pinned=None):
    """A block's start at the pose q (7) of the design (consts), a general block's with its active
    set `pinned`: none for the closed form."""
    K, l0, _, beta0, C0 = consts
    if uses_general(mech, model, None):
        spr = ca.vertcat(K, l0, beta0) if model == "elastica" else ca.vertcat(K, l0, beta0, C0)
        start = _layout_block(mech, model)[1]
        return start.call([q, spr, *([pinned] if start.n_in() > 2 else [])])[0]
    if model == "elastica":
        return _elastica_block(*_elastica_args(mech))[1].call([q, ca.vertcat(K, l0, beta0)])[0]
    return type(q)(0, 1)


def block_box(mech: Mechanism, model: str) -> np.ndarray:
    """Bounds |w| <= box of one block (scaled units; inf where free)."""
    if uses_general(mech, model, None):
        return _layout_block(mech, model)[2]
    return np.full(block_size(mech, model), np.inf)
