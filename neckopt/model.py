"""The symbolic model of one mechanism: every casadi.Function, built once and owned here.

Inputs shared by the Functions (all SI, angles in radians):
    theta_s, theta_p, t0   pose;  m, h   payload mass and its height above o;  a, b   radii.

Structure used throughout: with (12)-(13), T'_i = T_i / l_i = S + (delta / 2) c_i where
c_i = e_s . (direction of anchor i) (SPEC 2). The in-plane unknowns (s0, F1, M, S, delta) then
do not depend on theta_s; only the cable lengths, hence the tensions T_i = T'_i l_i, do.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from . import geometry, spring
from .config import Mechanism

POSE = ("theta_s", "theta_p", "t0", "m", "h", "a", "b")
INPLANE = ("theta_p", "t0", "m", "h", "a", "b")
#: The spines of the paper's in-plane path (SPEC 2): every other takes the general one (SPEC 5).
PAPER_SPINES = ("linear", "elastica")


def check_paper_spine(spine: str, where: str) -> None:
    """ValueError unless `spine` is one of PAPER_SPINES: the in-plane path solves any other as
    the elastica."""
    if spine not in PAPER_SPINES:
        raise ValueError(f"{where}: the paper's in-plane path has no spine {spine!r}")


def _balance(theta_s, theta_p, t0, m, h, a, b, s0, F1, M, Tprime, gravity, F2):
    """Residual of the platform balance (1)-(2) in vector form, 6x1 (N; N m).

    (1)  sum T_i u_i + (0, 0, -m g) - (F1 e_s - F2 e_z)
    (2)  sum (R b_i) x T_i u_i + (R h e_z) x (0, 0, -m g) - M omega
    with T_i u_i = T'_i V_i (geometry.cable_vectors).
    """
    V, arms = geometry.cable_vectors(theta_s, theta_p, t0, s0, a, b)
    e_s, omega, e_z = geometry.bending_frame(theta_s)
    weight = ca.vertcat(0, 0, -m * gravity)
    pulls = V * ca.repmat(Tprime, 3, 1)
    force = ca.sum2(pulls) + weight - (F1 * e_s - F2 * e_z)
    couple = sum(ca.cross(arms[:, i], pulls[:, i]) for i in range(4))
    head = geometry.rotation(theta_s, theta_p) @ ca.vertcat(0, 0, h)
    moment = couple + ca.cross(head, weight) - M * omega
    return ca.vertcat(force, moment)


@dataclass(frozen=True)
class Model:
    """Named casadi.Functions of one spring and gravity (see the module docstring for the inputs)."""
    gravity: float
    balance: ca.Function         # (pose..., s0, F1, M, T[4]) -> r[6]
    cables: ca.Function          # (theta_s, theta_p, t0, s0, a, b) -> l[4]
    tensions: ca.Function        # (theta_s, theta_p, t0, s0, S, delta, a, b) -> T[4], l[4]
    inplane_equations: ca.Function  # (inplane..., s0, F1, M, S, delta) -> [force e_s, force z, moment omega]
    linear_inplane: ca.Function  # (inplane...) -> s0, F1, M, S, delta, disc
    linear_spine: ca.Function    # (theta_p, t0, s0, F1, M) -> (21)-(22) residuals


def _symbols(names):
    return [ca.SX.sym(n) for n in names]


@dataclass(frozen=True)
class ClosedForm:
    """The symbols and expressions of the linear model's closed form (23)-(25) for one spring.

    `spring` is a config.Spring or any object with `rate`, `free_length` and `beta0` (numbers,
    or CasADi symbols when the spring is a design variable: codesign.py).
    """
    pose: list                  # SX symbols of POSE
    unknowns: list              # s0, F1, M, S, delta
    T: ca.SX                    # 1 x 4 tension symbols of the balance
    F2: ca.SX
    beta: ca.SX
    lengths: ca.SX              # 1 x 4 cable lengths at (pose, s0)
    Tprime: ca.SX               # (12)-(13): S + (delta / 2) c_i
    planar: ca.SX               # in-plane balance (theta_s = 0)
    solution: tuple             # (s0, F1, M, S, delta, disc) of the closed form


def closed_form(sp, gravity: float) -> ClosedForm:
    """(23)-(25) with the cancellation-free root of (25), and (12)-(13)'s S, delta (SPEC 2)."""
    g = gravity
    theta_s, theta_p, t0, m, h, a, b = pose = _symbols(POSE)
    s0, F1, M, S, delta = unknowns = _symbols(("s0", "F1", "M", "S", "delta"))
    T = ca.SX.sym("T", 1, 4)
    F2 = spring.compression_load(sp, t0)
    beta = spring.rigidity(sp, t0)
    V, _ = geometry.cable_vectors(theta_s, theta_p, t0, s0, a, b)
    lengths = geometry.column_norms(V)
    Tprime = S + delta / 2 * geometry.anchor_cosines(theta_s)

    # In-plane balance: components of (1) along e_s and e_z and of (2) along omega, with the
    # (12)-(13) tensions. They do not depend on theta_s, so evaluate them at theta_s = 0.
    e_s, omega, e_z = geometry.bending_frame(theta_s)
    r_pl = _balance(*pose, s0, F1, M, Tprime, g, F2)
    planar = ca.vertcat(ca.dot(r_pl[:3], e_s), ca.dot(r_pl[:3], e_z), ca.dot(r_pl[3:], omega))
    planar = ca.substitute(planar, theta_s, 0)

    # Linear model, closed form. (23)-(24) give F1, M affine in s0; (16) becomes (25).
    D1, E1, D2, E2 = spring.linear_loads(F2, beta, t0, theta_p)
    F2p = F2 - m * g
    E2c = E2 - m * g * h * ca.sin(theta_p)   # (16) sees the cable couple M - m g h sin(theta_p)
    sp_, cp = ca.sin(theta_p), ca.cos(theta_p)
    gap = a - b * cp
    lever = 2 * b * t0 ** 2 * cp - a * b ** 2 * sp_ ** 2
    A = 2 * b * sp_ * (F2p + t0 * D1 + D2)
    B = 2 * b * t0 * (F2p * cp + E1 * sp_) + 2 * b * E2c * sp_ + lever * D1 - 2 * t0 * gap * D2
    C = lever * E1 - a * b * sp_ * gap * F2p - 2 * t0 * gap * E2c
    disc = B ** 2 - 4 * A * C
    # The root that tends to -C/B as A -> 0, without cancellation (SPEC 2, numerical trap).
    s0_cf = -2 * C / (B + ca.sign(B) * ca.sqrt(ca.fmax(disc, 0)))
    F1_cf = D1 * s0_cf + E1
    M_cf = D2 * s0_cf + E2
    # S, delta from the z force and the omega moment: the well-conditioned pair (the e_s force
    # carries the small factor t0 (a - b cos theta_p) - b s0 sin theta_p of (14)-(15)).
    pair = planar[1:]
    J = ca.jacobian(pair, ca.vertcat(S, delta))
    rest = ca.substitute(pair, ca.vertcat(S, delta), ca.DM.zeros(2))
    Sd = -ca.solve(J, rest)
    Sd = ca.substitute(Sd, ca.vertcat(s0, F1, M), ca.vertcat(s0_cf, F1_cf, M_cf))
    return ClosedForm(pose, unknowns, T, F2, beta, lengths, Tprime, planar,
                      (s0_cf, F1_cf, M_cf, Sd[0], Sd[1], disc))


#: The spring's numbers the paper's model depends on (through F2 (17) and beta): K, l0, beta0.
SPRING = ("rate", "free_length", "beta0")


def spring_values(sp) -> list[float]:
    """The SPRING numbers of a config.Spring."""
    return [float(sp.rate), float(sp.free_length), float(sp.beta0)]


@functools.lru_cache(maxsize=4)
def parametric(g: float) -> dict:
    """The Model's Functions with the spring symbolic: name -> (inputs, outputs, input names,
    output names), SX, the SPRING symbols last among the inputs. Built once per gravity; a
    spring's Model substitutes its numbers (bit-identical to building it with them, ~20x faster)."""
    spring_syms = _symbols(SPRING)
    cf = closed_form(SimpleNamespace(**dict(zip(SPRING, spring_syms))), g)
    theta_s, theta_p, t0, m, h, a, b = pose = cf.pose
    s0, F1, M, S, delta = unknowns = cf.unknowns
    T, lengths = cf.T, cf.lengths
    inplane_args = [theta_p, t0, m, h, a, b]
    P, c, d = spring.linear_end_conditions(cf.F2, cf.beta, t0, theta_p)
    ends = P @ ca.vertcat(M, F1) + c * s0 + d
    specs = {
        "balance": ([*pose, s0, F1, M, T], [_balance(*pose, s0, F1, M, T / lengths, g, cf.F2)],
                    [*POSE, "s0", "F1", "M", "T"], ["r"]),
        "cables": ([theta_s, theta_p, t0, s0, a, b], [lengths], ["theta_s", "theta_p", "t0", "s0", "a", "b"], ["l"]),
        "tensions": ([theta_s, theta_p, t0, s0, S, delta, a, b], [cf.Tprime * lengths, lengths],
                     ["theta_s", "theta_p", "t0", "s0", "S", "delta", "a", "b"], ["T", "l"]),
        "inplane_equations": ([*inplane_args, *unknowns], [cf.planar], [*INPLANE, "s0", "F1", "M", "S", "delta"],
                              ["r"]),
        "linear_inplane": (inplane_args, list(cf.solution), list(INPLANE), ["s0", "F1", "M", "S", "delta", "disc"]),
        "linear_spine": ([theta_p, t0, s0, F1, M], [ends], ["theta_p", "t0", "s0", "F1", "M"], ["r"]),
    }
    return {k: (ins + spring_syms, outs, names + list(SPRING), out_names)
            for k, (ins, outs, names, out_names) in specs.items()}


@functools.lru_cache(maxsize=16)
def parametric_function(name: str, g: float) -> ca.Function:
    """One of the Model's Functions with the SPRING numbers as its last inputs (one compiled
    kernel for every spring: kernels.py)."""
    ins, outs, names, out_names = parametric(g)[name]
    return ca.Function(name, ins, outs, names, out_names)


def build_model(mech: Mechanism) -> Model:
    """The mechanism's Functions, built once per spring and gravity (all they depend on: radii,
    payload and pose are their inputs), so variants of a config share them."""
    return _build_model(mech.spring, mech.gravity)


@functools.lru_cache(maxsize=32)
def _build_model(sp, g: float) -> Model:
    specs = parametric(g)
    n_spring = len(SPRING)
    spring_syms = next(iter(specs.values()))[0][-n_spring:]
    names = list(Model.__dataclass_fields__)[1:]
    flat = [e for k in names for e in specs[k][1]]
    flat = ca.substitute(flat, spring_syms, [ca.SX(v) for v in spring_values(sp)])
    functions, at = [], 0
    for k in names:
        ins, outs, in_names, out_names = specs[k]
        functions.append(ca.Function(k, ins[:-n_spring], flat[at:at + len(outs)], in_names[:-n_spring], out_names))
        at += len(outs)
    return Model(g, *functions)


@dataclass(frozen=True)
class ElasticaModel:
    """Chebyshev collocation of the elastica (18) with n + 1 nodes, and its in-plane system.

    The in-plane unknowns z = (s0, F1, M, S, delta, s[n+1]) are scaled: z = scale * zeta with
    zeta of order one. `equations` is the square system in zeta (three balance components and the
    collocated (18)); simultaneous NLPs use it as constraints, `inplane` solves it by Newton.
    """
    n: int
    spine: ca.Function        # (theta_p, t0, s0, F1, M, s[n+1]) -> collocation residual[n+3]
    offnode: ca.Function      # (theta_p, t0, s0, F1, M, s[n+1]) -> max |(18)| off the nodes
    equations: ca.Function    # (zeta[n+6], q[6]) -> scaled residual[n+6]
    start: ca.Function        # (q[6]) -> zeta of the linear model's solution and profile (20)
    scale: np.ndarray         # z = scale * zeta
    inplane: ca.Function      # (inplane...) -> s0, F1, M, S, delta, s[n+1], r (max abs residual)
    guess: ca.Function        # (inplane...) -> s[n+1] of the linear model's profile (20)


@functools.lru_cache(maxsize=32)
def build_elastica(mech: Mechanism, n: int | None = None) -> ElasticaModel:
    """Build the elastica Functions once per (mechanism, resolution)."""
    n = mech.elastica_nodes if n is None else n
    model = build_model(mech)
    theta_p, t0, m, h, a, b = q = _symbols(INPLANE)
    s0, F1, M = _symbols(("s0", "F1", "M"))
    s = ca.SX.sym("s", n + 1)
    F2 = spring.compression_load(mech.spring, t0)
    beta = spring.rigidity(mech.spring, t0)
    spine_args = [theta_p, t0, s0, F1, M, s]
    spine_names = ["theta_p", "t0", "s0", "F1", "M", "s"]
    residual = spring.elastica_residual(s, M, F1, s0, F2, beta, t0, theta_p, n)
    spine = ca.Function("elastica_spine", spine_args, [residual], spine_names, ["r"])
    offnode = ca.Function("elastica_offnode", spine_args,
                          [spring.elastica_offnode_residual(s, M, F1, s0, F2, beta, t0, n)],
                          spine_names, ["r"])

    # In-plane system: (s0, F1, M, S, delta, s) from three balance components and (18).
    F0, L0 = float(spring.compression_load(mech.spring, mech.t0)), mech.t0
    scale = np.array([0.1 * L0, 0.1 * F0, 0.1 * F0 * L0, F0 / L0, F0 / L0] + [0.1 * L0] * (n + 1))
    zeta = ca.SX.sym("zeta", n + 6)
    z = zeta * ca.DM(scale)
    qv = ca.vertcat(*q)
    planar = model.inplane_equations(*q, z[0], z[1], z[2], z[3], z[4])
    eqs = ca.vertcat(planar[0], planar[1], planar[2] / t0, spine(theta_p, t0, z[0], z[1], z[2], z[5:])) / F0
    equations = ca.Function("elastica_equations", [zeta, qv], [eqs], ["zeta", "q"], ["r"])

    # Initial guess: the linear model's closed form and its profile (20) at the nodes.
    lin = model.linear_inplane(*q)
    t_nodes = ca.DM(spring.chebyshev_nodes(n)) * t0
    profile = spring.linear_profile(t_nodes, lin[2], lin[1], lin[0], F2, beta, t0)
    start = ca.Function("elastica_start", [qv], [ca.vertcat(*lin[:5], profile) / ca.DM(scale)],
                        ["q"], ["zeta"])
    profile_fn = ca.Function("elastica_guess", q, [profile], list(INPLANE), ["s"])

    # fast_newton: plain Newton steps, code-generated (kernels.py compiles it); a failed solve
    # shows in the residual output r, which statics checks.
    rf = ca.rootfinder("elastica_rf", "fast_newton", equations,
                       {"abstol": 1e-13, "max_iter": 50, "error_on_fail": False})
    Q = ca.MX.sym("q", len(INPLANE))
    zsol = rf(start(Q), Q)
    r = ca.mmax(ca.fabs(equations(zsol, Q))) * F0
    zsol = zsol * ca.DM(scale)
    out = [zsol[0], zsol[1], zsol[2], zsol[3], zsol[4], zsol[5:], r]
    inplane = _inplane_function(Q, out)
    return ElasticaModel(n, spine, offnode, equations, start, scale, inplane, profile_fn)


def _inplane_function(Q, out) -> ca.Function:
    """Wrap q (a 6-vector) -> outputs as a Function of the six named scalars."""
    qs = [ca.MX.sym(n_) for n_ in INPLANE]
    f = ca.Function("elastica_inplane_q", [Q], out)
    return ca.Function("elastica_inplane", qs, f(ca.vertcat(*qs)), list(INPLANE),
                       ["s0", "F1", "M", "S", "delta", "s", "r"])
