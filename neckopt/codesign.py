"""Co-design (issue 14): the anchors' radii and the spring chosen together, within the limits.

Design variables: a, b and any of the spring's wire diameter d, coil radius r, active coils n,
free length l0 and the height t0 that the config's `design:` section bounds (`<name>_bounds`).
The spring follows from them by the standard formulas (Budynas & Nisbett, Shigley's Mechanical
Engineering Design, sec. 10-2, 10-3), with D = 2 r:

    K = G d^4 / (8 D^3 n),   h0 = l0 / n,   beta0 = 2 E G I h0 / (pi r (E + 2G)),
    C0 = E I h0 / (2 pi r),  I = pi d^4 / 64,

unless only t0 (with the radii) is free: then the config's spring is kept as it is. The config's
own n is l0 / h0 (5.21 coils at the prototype, whose formula rate 4144 N/m is 0.2 % below the
4153 N/m the paper measured).

The objective is the paper's (T_sum or T_max; min-max over the workspace or its average over the
same Gauss-Legendre quadrature as design.py) with the linear spine in closed form (model.closed_form,
the spring's constants symbolic, so IPOPT has exact derivatives) or the elastica (each pose of the
NLP a block of unknowns, the collocated (18) and the in-plane balance as its equations, the spring
symbolic; started from the linear co-design's optimum), on the paper's layout with the planar
distribution; on any other layout the general linear spine of SPEC 5, each pose a block held to
the balance (1')-(2') and, for N > 3, the min-norm distribution's KKT system, or the elastica
where the planar distribution exists (distribution.PlanarSystem's equations, for N > 4 their
least sum T^2's KKT system), or the rod (its unknowns held to the balance and the RK4 tip
conditions; for N > 3 with the min-norm's KKT system, its min-max started from its min-average,
_base) -- the design quadrature and check grid design.py's general ones, over
one period of the layout. The rod also runs on the paper's layout, each pose a block of its
planar distribution's reduction (codesign_pose.paper_rod_block). On the paper's layout the
elastica's and the rod's blocks do not depend on theta_s: the min-average holds one per theta_p
of its quadrature (codesign_pose.shared_blocks). The rod's min-max and the elastica's
min-average of T_max on more than four cables run in two stages (LEXICOGRAPHIC). The poses'
physics is codesign_pose.py's. Every limit of neckopt/limits.py is a constraint at the poses in
the active set: tensions in [tension_min, tension_max]; the clearance
at codesign_pose.SAMPLES + 1 points of the centreline per cable (the points' distance to the
segment, with CLEARANCE_ALLOWANCE for the curve between them); the Wahl-corrected stress and the
gap between coils on both sides of the bend (in 3D: the bending moment's magnitude) at the same
points (with STRESS_ALLOWANCE); the buckling margin; the spring index D / d within
`design.spring_index_bounds`. The active set is found by the exchange method: after each solve the
design is checked with the production solve and limits.margins on design.py's check grid, and the
worst poses (the largest tension, each failing limit) join the set, until the grid agrees with
the NLP; a worst pose held already (design.is_held) that the production still finds above the
NLP's value or outside a limit ends the co-design failed, naming it. A KKT block (the min-norm
on more than three cables) holds its pose's pinned set, the cables the production's bounded
min-norm keeps at a tension limit there at the current design (pinned_sets): so its tensions are
the production's also where the limits bind, and the grid agrees only once every held pose's
pinned set is the production's at the NLP's design. The cable-cable distance is
a semi-infinite constraint too: where the check grid finds two cables closer than
`limits.cable_diameter`, the closest pair at its closest pose joins the set with the closest
points' parameters (s, t), and the NLP holds |P_i(s) - P_j(t)| >= cable_diameter +
CABLE_ALLOWANCE there, the points fixed. At fixed points the distance is an upper bound of the
segments' (smooth in the design, where the closest points' clamps and the parallel cables of the
straight spine are not), tight to second order in the design's step, so the rounds converge as
the poses' do. The min-max is the continuous maximum (design.py's local search between the
check grid's poses; here higher than the grid's by a few 1e-6 relative). Ties -- the tensions
see the spring only through F2 and beta, so a family of springs is equally good -- are broken by
the least wire volume (TIE_BREAK).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import limits
from .codesign_pose import (CABLE_ALLOWANCE, CLEARANCE_ALLOWANCE, STRESS_ALLOWANCE, block_box, block_size, cable_pair,
                            init_block, pairs, pinned_size, pose_q, shared_blocks, state, tensions)
from .config import MEASURES, SPRING_VARIABLES, InputError, Mechanism, Spring
from .design import is_held, unheld
from .problem import nlp_solver, nlp_variant, solver_iterations, solver_status
from .result import json_float
from .statics import BRANCH_TOL, uses_general

VARIABLES = ("base_radius", "platform_radius") + SPRING_VARIABLES
#: Each variable over its scale is of order one in the NLP.
SCALE = {"base_radius": 0.01, "platform_radius": 0.01, "wire_diameter": 0.001, "coil_radius": 0.01,
         "active_coils": 1.0, "free_length": 0.01, "t0": 0.01}
#: Weight (N) of the tie-break by the spring's wire volume (relative to the config's).
TIE_BREAK = 1e-6
#: Poses the NLP holds for its tensions (the min-max epigraph and the tension limits) and for the
#: spine's limits at every point (built once with this many slots).
CAPACITY = 24
SPINE_SLOTS = 6
#: Poses at which the NLP holds the cable-cable distance (rows at the check's closest points).
CABLE_SLOTS = 6
#: A cable whose production tension is this close to a tension limit (N) is pinned at it by its
#: pose's KKT block (pinned_sets): limited_solve meets its limits to ~1e-11 N.
PINNED_TOL = 1e-7
#: The NLPs run in CasADi's VM: compiling them (gcc on a large generated Hessian) took over 10
#: minutes, against ~15 s for the whole co-design in the VM.
JIT = False
#: The rod's NLP is compiled (through the disk cache): its MX graph generates compact C (a loop
#: over the RK4 steps' derivative Functions), ~100 s to build once, and its Hessian then costs
#: 0.07 s against the VM's 0.8 s (tri120, 30 slots), a round's hundreds of IPOPT iterations.
ROD_JIT = True
OBJECTIVES = ("minmax", "average")
#: The spines the co-design's NLP carries: the linear on every layout, the elastica where the
#: planar distribution exists, the rod on every layout (check_options).
MODELS = ("linear", "elastica", "rod")
#: The rod's min-max: IPOPT's adaptive barrier (with the monotone one the warm and the cold starts
#: of the exchange's 2nd round ran to 500 iterations through restoration phases at tri120 and the
#: prototype, where the rod's worst pose moves from the largest bend to a small one).
_ROD_MINMAX = {"ipopt.mu_strategy": "adaptive"}
#: The rod's min-max: the weights (objective, wire volume) of its two stages. Its optimum set is
#: flat -- the straight pose's bound (min_compression - m g) / N is set by F2 and a = b alone, and
#: many springs attain it -- and with the tie-break's 1e-6 N as the only curvature along it IPOPT
#: wandered (tri120: the bound by ~130 iterations, then its 500). So the exchange settles T_max
#: without the tie-break, then runs on with the least wire volume as the objective and the level
#: capped at that value + TIE_BREAK (the tie-break's own allowance), each stage's design checked;
#: the level keeps a small weight there, so that it stays the largest held tension (the value).
#: The elastica's min-average of T_max on more than four cables likewise (lexicographic): with the
#: tie-break IPOPT crawled (hex60_codesign: its 500 iterations, the dual infeasibility stuck at
#: 5e-3 with the adaptive barrier and with mu_init 0.1 alike), without it the same NLP solved
#: (~300 iterations); its second stage caps the objective (the levels' quadrature) by a row.
#: The linear spine's one stage, where IPOPT fails it, runs again in two (_codesign): its optimum
#: set is as flat (hex60_codesign with tension_min = 5 N, min-max T_max: at mu = 1e-5 the one stage
#: stood at its optimum, 1.7e-5 from feasible; the barrier's drop to 1e-11 lost it and its 500
#: iterations ran out; at tension_min = 0, 2 and 8 N it solved, and the two stages at 5 N).
LEXICOGRAPHIC = ((1.0, 0.0), (1e-3, 1.0))
#: How the message of an exchange that IPOPT failed begins (the rescue's test).
IPOPT_FAILED = "IPOPT: "
#: The straight spine (theta_s, theta_p), held by the rod's min-max from its first round: bending
#: relieves the rod's compression (its ends t0 apart, its arc longer), so its worst pose can be the
#: straight one, which the check grid (theta_p > 0) leaves out.
STRAIGHT = (0.0, 0.0)
#: The spine's limits the spine slots hold (the cables' distance has slots of its own).
SPINE_LIMITS = ("clearance", "shear_stress", "coil_gap")
_WARM = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6, "ipopt.warm_start_bound_push": 1e-9,
         "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.warm_start_slack_bound_push": 1e-9}
#: Off the paper's layout IPOPT starts with a small barrier: from mu = 0.1 its central path left
#: the start's basin for another local minimum (hex60's min-max T_sum: 69.528 N for 69.488 N;
#: tri120's average T_sum: 68.809 N for 68.804 N).
_GENERAL = {"ipopt.mu_init": 1e-5}
_IPOPT = {"ipopt.tol": 1e-10, "ipopt.max_iter": 500, "ipopt.bound_relax_factor": 0.0,
          "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "expand": True}


@dataclass(frozen=True)
class Space:
    """The free variables with their bounds, and the values of the fixed ones (SI)."""
    free: tuple                 # names, in VARIABLES order
    lower: tuple
    upper: tuple
    fixed: tuple                # ((name, value), ...)
    spring_free: bool           # d, r, n or l0 free: the spring follows the formulas

    def values(self, x) -> dict:
        return {**dict(self.fixed), **{n: float(v) for n, v in zip(self.free, x)}}


def space(mech: Mechanism) -> Space:
    """The co-design variables of a config (InputError where the config cannot be co-designed)."""
    sp = mech.spring
    start = start_values(mech)
    bounds = {"base_radius": mech.base_radius_bounds, "platform_radius": mech.platform_radius_bounds,
              **{name: (lo, hi) for name, lo, hi in mech.spring_bounds}}
    spring_free = any(n in bounds for n in ("wire_diameter", "coil_radius", "active_coils", "free_length"))
    if spring_free and (sp.flexural_rigidity is not None or sp.torsional_rigidity is not None):
        raise InputError(f"{mech.source}: spring.flexural_rigidity / torsional_rigidity fix beta0 and C0: "
                         "expected neither when the design chooses the spring's wire, coils or length")
    free = tuple(n for n in VARIABLES if n in bounds)
    return Space(free, tuple(bounds[n][0] for n in free), tuple(bounds[n][1] for n in free),
                 tuple((n, v) for n, v in start.items() if n not in bounds), spring_free)


def start_values(mech: Mechanism) -> dict:
    """The config's design as co-design variables (n = l0 / h0)."""
    sp = mech.spring
    return {"base_radius": mech.base_radius, "platform_radius": mech.platform_radius,
            "wire_diameter": sp.wire_diameter, "coil_radius": sp.coil_radius,
            "active_coils": sp.free_length / sp.pitch, "free_length": sp.free_length, "t0": mech.t0}


def formula_rate(G, d, r, n):
    """K = G d^4 / (8 D^3 n), D = 2 r (N/m)."""
    return G * d ** 4 / (8 * (2 * r) ** 3 * n)


def spring_constants(sp: Spring, v: dict, spring_free: bool):
    """(K, l0, pitch, beta0, C0) of the design v (numbers or CasADi expressions)."""
    if not spring_free:
        return sp.rate, sp.free_length, sp.pitch, sp.beta0, sp.C0
    d, r, n, l0 = v["wire_diameter"], v["coil_radius"], v["active_coils"], v["free_length"]
    E, G = sp.youngs_modulus, sp.shear_modulus
    I = math.pi * d ** 4 / 64
    h0 = l0 / n
    return (formula_rate(G, d, r, n), l0, h0, 2 * E * G * I * h0 / (math.pi * r * (E + 2 * G)),
            E * I * h0 / (2 * math.pi * r))


def mechanism_of(mech: Mechanism, v: dict, spring_free: bool) -> Mechanism:
    """The config with the design v: its radii, t0 and (spring_free) the formulas' spring."""
    sp = mech.spring
    if spring_free:
        K, l0, h0, _, _ = spring_constants(sp, v, True)
        sp = dataclasses.replace(sp, free_length=l0, pitch=h0, coil_radius=v["coil_radius"],
                                 wire_diameter=v["wire_diameter"], rate=K)
    return mech.with_radii(v["base_radius"], v["platform_radius"], t0=v["t0"], spring=sp, spring_bounds=())


def _wire_volume(v):
    """The spring's wire volume, pi^2 d^2 r n / 2 (m^3; the active coils)."""
    return math.pi ** 2 * v["wire_diameter"] ** 2 * v["coil_radius"] * v["active_coils"] / 2


@dataclass(frozen=True)
class _Problem:
    solver: object
    warm: object                # the same NLP, started from a given primal-dual point
    n_x: int
    lbg: np.ndarray
    ubg: np.ndarray
    n_levels: int
    switched: tuple             # (first row, rows per slot, slots, family) of the slot-switched rows
    cap_row: int | None = None  # the objective's row (a lexicographic min-average), else None

    def bounds(self, on: dict) -> tuple[np.ndarray, np.ndarray]:
        """lbg, ubg with the rows of the off slots free (on: family -> 0/1 per slot). Their rows
        are zero; held as 0 >= 0 they would be degenerate constraints (IPOPT's multipliers of
        such rows grew to 1e10 on the general layouts' NLPs, and its tolerances with them)."""
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        for start, rows, k, family in self.switched:
            off = np.repeat(np.asarray(on[family]) == 0, rows)
            lbg[start:start + rows * k][off] = -np.inf
            ubg[start:start + rows * k][off] = np.inf
        return lbg, ubg


def _design_expressions(mech: Mechanism, sp_: Space, x):
    """Design values (SI) and the spring's constants as expressions of the scaled variables x."""
    v = {**dict(sp_.fixed), **{n: x[i] * SCALE[n] for i, n in enumerate(sp_.free)}}
    return v, spring_constants(mech.spring, v, sp_.spring_free)


@functools.lru_cache(maxsize=8)
def _slot_functions(mech: Mechanism, sp_: Space, objective: str, measure: str, model: str = "linear"):
    """SX Functions (MX for the rod) of one pose, mapped over the NLP's poses, each with the
    pose's block w (the elastica's, the general layout's or the rod's unknowns,
    codesign_pose.state; empty for the paper's linear closed form) and, but for `node`, the
    block's active set of the tension limits `pinned` (codesign_pose.pinned_size; empty but for the
    general KKT blocks) as last inputs and, but for `node`, its equations (= 0) as last output:
    `node` (x, q = (theta_s, theta_p, weight), u, w) -> (objective term, rows <= 0: T_max's
    epigraph), from the tensions alone; `block` (x, q, w, pinned) -> (rows <= 0: the elastica's
    physical branch, equations): an objective node's block (one per theta_p where
    codesign_pose.shared_blocks); `slot` (x, q = (theta_s, theta_p, on), z, w, pinned) -> (rows <=
    0, rows >= 0): the min-max epigraph, the tension limits, the equilibrium (the elastica's
    branch); `spine` (x, q, w, pinned) -> rows >= 0: the spine's limits at every point; `pairs` (x,
    q = (theta_s, theta_p, on, pair one-hot, s, t), w, pinned) -> row >= 0: a pair's distance at its
    closest points (s, t); `glob` (x): pose-free limits; `init` (x, q, pinned) -> w: a block's start
    (the linear solution and profile; Newton for the general block)."""
    nv = len(sp_.free)
    # The rod's blocks are MX (its integration one mapaccum call, codesign_pose): so are its slots.
    Sym = ca.MX if model == "rod" else ca.SX
    x = Sym.sym("x", nv)
    q = Sym.sym("q", 3)
    w = Sym.sym("w", block_size(mech, model))
    pinned = Sym.sym("pinned", pinned_size(mech, model))
    v, consts = _design_expressions(mech, sp_, x)
    K, l0, h0, beta0, _ = consts
    lim = mech.limits
    F2 = K * (l0 - v["t0"])
    F2_ref = mech.spring.rate * (mech.spring.free_length - mech.t0)
    u = Sym.sym("u")
    st = state(mech, model, v, consts, q[0], q[1], w, pinned)
    T, eqs, disc = st.T, st.eqs, st.disc
    # The elastica's block holds the production's physical branch, s0 >= -BRANCH_TOL t0
    # (statics.on_branch; the closed form's root is on it by construction): as rows <= 0.
    branch = (-(st.s0 / v["t0"] + BRANCH_TOL)) if model == "elastica" else Sym(0, 1)
    measure_T = ca.sum2(T) if measure == "sum" else None
    T_node = tensions(mech, model, v, consts, q[0], q[1], w)
    node = ca.Function("node", [x, q, u, w], [q[2] * ca.sum2(T_node), Sym(0, 1)] if measure == "sum" else
                       [q[2] * u, (T_node.T - u) / 10.0])
    block = ca.Function("block", [x, q, w, pinned], [branch, eqs])
    z = Sym.sym("z")
    upper = [((measure_T - z) if measure == "sum" else (T.T - z)) / 10.0] if objective == "minmax" else []
    if lim.tension_max is not None:
        upper.append((T.T - lim.tension_max) / 10.0)
    on = q[2]
    up = on * ca.vertcat(*upper) if upper else Sym(0, 1)
    lower = ca.vertcat((T.T - lim.tension_min) / 10.0, disc / (F2_ref * mech.platform_radius * mech.t0) ** 2, -branch)
    slot = ca.Function("slot", [x, q, z, w, pinned], [up, on * lower, eqs])
    spine = ca.Function("spine", [x, q, w, pinned], [on * ca.vertcat(st.spine(), -branch), eqs])
    n_pairs = len(pairs(mech.n_cables))
    qc = Sym.sym("qc", 5 + n_pairs)
    st_c = state(mech, model, v, consts, qc[0], qc[1], w, pinned)
    pair_rows = ca.Function("pairs", [x, qc, w, pinned],
                            [qc[2] * cable_pair(mech, st_c, qc[3:3 + n_pairs], qc[3 + n_pairs:]), st_c.eqs])
    # Pose-free limits: the buckling margin, the spring index, a compressed spring. (With the rod,
    # limits.margins takes each pose's own F2, below K (l0 - t0) where the cables bend it: the row
    # at K (l0 - t0) asks for more, and the check holds a fortiori.)
    crit = 4 * math.pi ** 2 * beta0 / (l0 * v["t0"])
    # Scaled by the config's compression, not F2 itself (whose zero at l0 = t0 would blow up the row).
    glob = ca.Function("glob", [x], [ca.vertcat((crit - lim.buckling_margin * F2) / F2_ref,
                                                 2 * v["coil_radius"] / v["wire_diameter"], (l0 - v["t0"]) / l0,
                                                 (F2 - mech.min_compression) / F2_ref)])
    # The start in MX: the general block's is a Newton rootfinder.
    xm, qm, hm = ca.MX.sym("x", nv), ca.MX.sym("q", 3), ca.MX.sym("pinned", pinned.numel())
    vm, consts_m = _design_expressions(mech, sp_, xm)
    init = ca.Function("init", [xm, qm, hm], [init_block(mech, model, pose_q(mech, vm, qm[0], qm[1]), consts_m, hm)])
    return node, block, slot, spine, glob, pair_rows, init


def lexicographic(mech: Mechanism, objective: str, measure: str, model: str) -> bool:
    """Whether the co-design runs in two stages (LEXICOGRAPHIC): the rod's min-max, the elastica's
    min-average of T_max on more than four cables (its KKT blocks)."""
    return (model == "rod" and objective == "minmax") or (
        model == "elastica" and objective == "average" and measure == "max" and mech.n_cables > 4)


@functools.lru_cache(maxsize=8)
def _problem(mech: Mechanism, sp_: Space, objective: str, measure: str, n_obj: int, n_con: int,
             n_spine: int, n_cable: int, model: str = "linear", share: tuple | None = None,
             capped: bool = False) -> _Problem:
    """The co-design NLP. x = (scaled free variables, levels, blocks): z (min-max) or u_k >= T_ik
    per objective node (average of T_max), then each pose's block (the elastica's unknowns, held
    to its equations; none on the linear spine), slot by slot in the order of p -- the objective
    nodes' by `share` (node k's block is column share[k]; None: a block per node). p = (theta_s,
    theta_p, weight) of the n_obj objective nodes, then (theta_s, theta_p, on) of the n_con
    constraint slots, where the tension limits and (min-max) the epigraph hold, then of the n_spine
    slots where the spine's limits hold at every point (a row per point makes them costly: they
    hold only where the check grid finds a spine limit at its worst), then (theta_s, theta_p, on,
    pair[6], s, t) of the n_cable slots of the cable-cable distance, then the weights c of the
    objective and of the wire volume; a slot with on = 0 is switched off (its block still solves
    its pose). A `capped` min-average's last row is its objective, whose upper bound caps it in the
    second stage of a lexicographic co-design (_Problem.cap_row). The blocks' active sets of the
    tension limits (`pinned`, a column per block: the objective nodes', the constraint, spine and
    cable slots') follow the slots in p, before c."""
    node, block, slot, spine, glob, pair_rows, _ = _slot_functions(mech, sp_, objective, measure, model)
    nw, nh = block_size(mech, model), pinned_size(mech, model)
    own = share is None or tuple(share) == tuple(range(n_obj))        # a block per node
    share = tuple(range(n_obj)) if share is None else tuple(share)
    n_blk = len(set(share))
    lead = [share.index(j) for j in range(n_blk)]
    x = ca.MX.sym("x", len(sp_.free))
    n_pose = 3 * (n_obj + n_con + n_spine)
    n_qc = pair_rows.size1_in(1)
    P = ca.MX.sym("p", n_pose + n_qc * n_cable)
    H = [ca.MX.sym(f"pinned{i}", nh, k) for i, k in enumerate((n_blk, n_con, n_spine, n_cable))]
    c = ca.MX.sym("c", 2)               # the objective's and the wire volume's weights (_codesign)
    n_levels = 1 if objective == "minmax" else (n_obj if measure == "max" else 0)
    z = ca.MX.sym("z", n_levels)
    W = [ca.MX.sym(f"w{i}", nw, k) for i, k in enumerate((n_blk, n_con, n_spine, n_cable))]
    g, lbg, ubg, switched = [], [], [], []

    def add(expr, lo, hi, family=None):
        """Rows (a column per slot of `family`, whose off slots the bounds free: their rows are 0)."""
        if family is not None:
            switched.append((sum(int(e.numel()) for e in g), expr.size1(), expr.size2(), family))
        g.append(ca.vec(expr))
        lbg.append(np.full(expr.numel(), lo, dtype=float) if np.ndim(lo) == 0 else np.tile(lo, expr.numel() // len(lo)))
        ubg.append(np.full(expr.numel(), hi, dtype=float) if np.ndim(hi) == 0 else np.tile(hi, expr.numel() // len(hi)))
    if objective == "minmax":
        f = z
    else:
        qo = ca.reshape(P[:3 * n_obj], n_obj, 3).T
        uo = z.T if measure == "max" else ca.MX.zeros(1, n_obj)
        terms, rows = node.map(n_obj)(ca.repmat(x, 1, n_obj), qo, uo, W[0] if own else W[0][:, list(share)])
        f = ca.sum2(terms)
        if rows.numel():                # the epigraph of T_max
            add(rows, -np.inf, 0.0)
        branch, eqs = block.map(n_blk)(ca.repmat(x, 1, n_blk), qo[:, lead], W[0], H[0])
        if branch.numel():              # the elastica's branch
            add(branch, -np.inf, 0.0)
        add(eqs, 0.0, 0.0)
    qc = ca.reshape(P[3 * n_obj:3 * (n_obj + n_con)], n_con, 3).T
    qsp = ca.reshape(P[3 * (n_obj + n_con):n_pose], n_spine, 3).T
    rows, eqs = spine.map(n_spine)(ca.repmat(x, 1, n_spine), qsp, W[2], H[2])
    add(rows, 0.0, np.inf, "spine")
    add(eqs, 0.0, 0.0)
    if n_cable:
        qca = ca.reshape(P[n_pose:], n_qc, n_cable)
        rows, eqs = pair_rows.map(n_cable)(ca.repmat(x, 1, n_cable), qca, W[3], H[3])
        add(rows, 0.0, np.inf, "cable")
        add(eqs, 0.0, 0.0)
    zc = ca.repmat(z if objective == "minmax" else ca.MX(0), 1, n_con)
    up, low, eqs = slot.map(n_con)(ca.repmat(x, 1, n_con), qc, zc, W[1], H[1])
    if up.numel():
        add(up, -np.inf, 0.0, "tension")
    add(low, 0.0, np.inf, "tension")
    add(eqs, 0.0, 0.0)
    lo_c, hi_c = mech.spring_index_bounds
    add(glob(x), np.array([0.0, lo_c, 1e-3, 0.0]), np.array([np.inf, hi_c, 1.0, np.inf]))
    if capped:
        add(f, -np.inf, np.inf)
    X = ca.vertcat(x, z, *(ca.vec(Wi) for Wi in W))
    # Ties (the tensions depend on the spring only through F2 and beta: a family of springs is
    # equally good) are broken by the least spring wire volume, weighted (c = (1, TIE_BREAK)) so
    # as to move the objective by at most ~TIE_BREAK N: a unique optimum, which IPOPT finds far
    # more reliably; the lexicographic co-designs change c between their stages (LEXICOGRAPHIC).
    v, _ = _design_expressions(mech, sp_, x)
    f = c[0] * f + c[1] * _wire_volume(v) / _wire_volume(start_values(mech))
    nlp = {"x": X, "p": ca.vertcat(P, *(ca.vec(Hi) for Hi in H), c), "f": f, "g": ca.vertcat(*g)}
    name = (f"codesign_{objective}_{measure}_{n_obj}_{n_con}_{n_spine}_{n_cable}"
            + ("" if model == "linear" else f"_{model}") + ("" if own else f"_shared{n_blk}")
            + ("_capped" if capped else ""))
    opts = {**_IPOPT, **({} if mech.is_paper_layout else _GENERAL),
            # The rod's Hessian stays a graph of its step's calls: expanded, each slot would inline
            # the RK4 integration's second derivatives (codesign_pose).
            **({"expand": False} if model == "rod" else {}),
            **(_ROD_MINMAX if model == "rod" and objective == "minmax" else {})}
    solver = nlp_solver(name, nlp, "ipopt", opts, jit=ROD_JIT if model == "rod" else JIT)
    warm = nlp_variant(solver, name + "_warm", {**opts, **_WARM})
    lbg, ubg = np.concatenate(lbg), np.concatenate(ubg)
    return _Problem(solver, warm, X.numel(), lbg, ubg, n_levels, tuple(switched), len(ubg) - 1 if capped else None)


@dataclass(frozen=True)
class CodesignResult:
    """The co-designed mechanism and how it was found (SI)."""
    objective: str
    measure: str
    variables: dict              # every co-design variable at the optimum (free and fixed)
    free: tuple
    value: float                 # the objective (N)
    grid_value: float            # the objective on the check grid (N): the exchange method's check
    spring: dict                 # K, pitch, beta0, C0, index D/d of the designed spring
    status: str
    message: str
    iterations: int
    rounds: int
    seconds: float
    active_poses: tuple = ()
    limits: dict = field(default_factory=dict)      # design.limits_at of the designed mechanism
    active_constraints: tuple = ()                  # the limits at their bound at the optimum
    start: dict = field(default_factory=dict)
    #: min-max: the largest measure the continuous worst-pose search found at the design (N)
    continuous_value: float = math.nan
    model: str = "linear"                           # the spine model of the NLP and of the checks
    #: the cable-distance cuts the NLP held: (theta_s, theta_p, pair one-hot, s, t) each
    cable_cuts: tuple = ()

    @property
    def success(self) -> bool:
        return self.status in ("solved", "acceptable")

    def to_dict(self) -> dict:
        return {"objective": self.objective, "measure": self.measure, "model": self.model, "value": self.value,
                "grid_value": self.grid_value, "continuous_value": json_float(self.continuous_value),
                "variables": self.variables, "free": list(self.free),
                "spring": self.spring, "status": self.status, "success": self.success,
                "message": self.message, "iterations": self.iterations, "rounds": self.rounds,
                "seconds": self.seconds,
                "active_poses": [{"theta_s_deg": math.degrees(a), "theta_p_deg": math.degrees(b)}
                                 for a, b in self.active_poses],
                "limit_margins": self.limits, "binding": list(self.active_constraints), "start": self.start,
                "a": self.variables["base_radius"], "b": self.variables["platform_radius"]}


def _check(mech, sp_, values, objective, measure, model="linear"):
    """The design on design.py's check grid by the production solve: T, the limits, the grid value
    (and for the min-average the production's solutions at its nodes, else None)."""
    from .design import measure_of
    from .statics import solve_poses
    at = mechanism_of(mech, values, sp_.spring_free)
    ts, tp = check_grid(mech)
    sols = solve_poses(at, ts, tp, model=model)
    meas = measure_of(sols.tensions, measure)
    if objective == "average":
        qs, qp, w = nodes(mech, measure)
        qsol = solve_poses(at, qs, qp, model=model)
        value = float(measure_of(qsol.tensions, measure) @ w)
    else:
        qsol = None
        value = float(np.nanmax(meas)) if sols.success.all() else math.inf
    return at, sols, meas, value, qsol


def check_grid(mech: Mechanism):
    """design.py's check grid: the paper's reduced workspace, or one period of a general layout."""
    from .design import _check_grid, general_check_grid
    return _check_grid(mech) if mech.is_paper_layout else general_check_grid(mech)


def nodes(mech: Mechanism, measure: str):
    """(theta_s, theta_p, weights) of the average: design.py's quadrature of the layout."""
    from .design import GENERAL_NODES, general_nodes, quadrature
    return quadrature(mech, 16, 16) if mech.is_paper_layout else general_nodes(mech, *GENERAL_NODES[measure])


def check_text(mech: Mechanism) -> str:
    """The check grid in words (reports)."""
    from .design import GENERAL_CHECK, _check_axes
    if mech.is_paper_layout:
        s, p = _check_axes(mech)
        return f"{len(s)} x {len(p)} poses of the reduced workspace"
    return f"{GENERAL_CHECK[0]} x {GENERAL_CHECK[1]} poses over one period of the layout"


def _pose(sols, k):
    return float(sols.theta_s[k]), float(sols.theta_p[k])


def _worst_poses(mech, sols, meas, T, objective, active, value):
    """(poses, dispute): the check-grid poses to add to the tension slots -- the largest measure
    (min-max), the worst tension-limit violation of the production's tensions T (which the blocks
    hold: under min-norm on a redundant layout the KKT blocks' with their pinned sets), a pose
    without equilibrium -- and why the exchange cannot go on where one of the first two is held
    already (the NLP keeps it within its level and limits there; the production does not), else ''."""
    add, why = [], {}
    lim = mech.limits
    if objective == "minmax":
        k = int(np.nanargmax(np.where(sols.success, meas, np.inf)))
        if not sols.success[k] or meas[k] > value * (1 + 1e-7) + 1e-9:
            add.append(k)
            why[k] = f"{meas[k]:.9g} N there, above the NLP's {value:.9g} N"
    # An unsolved pose's row is all NaN: no violation to count (its pose is added below).
    viol = np.maximum(lim.tension_min - np.where(np.isnan(T), np.inf, T).min(axis=1),
                      -np.inf if lim.tension_max is None else np.where(np.isnan(T), -np.inf, T).max(axis=1)
                      - lim.tension_max)
    if (viol > 1e-7).any():
        k = int(np.argmax(viol))
        add.append(k)
        why.setdefault(k, f"its held tensions {viol[k]:.3g} N outside the tension limits there")
    if (~sols.success).any():
        add.append(int(np.flatnonzero(~sols.success)[0]))
    held = [k for k in dict.fromkeys(add) if is_held(_pose(sols, k), active)]
    dispute = next((_dispute("the check", *_pose(sols, k), why[k]) for k in held if k in why), "")
    return unheld([_pose(sols, k) for k in add], active), dispute


def _dispute(who: str, theta_s: float, theta_p: float, why: str) -> str:
    """Why the exchange cannot go on: `who`'s worst pose is held already, yet `why` there."""
    return (f"{who}'s worst pose theta_s {math.degrees(theta_s):.6g} deg, theta_p {math.degrees(theta_p):.6g} deg "
            f"is held already, with {why}: the NLP's block and the production solve disagree there")


def _lost_pose(sols, active) -> str:
    """Why the exchange cannot go on where the production solve leaves a check pose unsolved that
    the NLP holds already (its block solves it: e.g. the elastica's collocation, whose residual
    between the nodes only the production checks), else ''. The first unsolved pose is the one
    _worst_poses adds; once held, adding it again would change nothing."""
    lost = np.flatnonzero(~sols.success)
    if not len(lost) or not is_held(_pose(sols, lost[0]), active):
        return ""
    k = int(lost[0])
    why = sols.messages[k] if sols.messages and sols.messages[k] else str(sols.status[k])
    return (f"the production solve leaves {len(lost)} of the check grid's {len(sols.success)} poses unsolved at "
            f"the NLP's design, which its blocks solve (theta_s {math.degrees(sols.theta_s[k]):.4g} deg, theta_p "
            f"{math.degrees(sols.theta_p[k]):.4g} deg: {why})")


def _continuous_worst(at: Mechanism, measure: str, sols, model: str) -> tuple[float, float, float]:
    """(value, theta_s, theta_p): the largest measure near the check grid's worst poses, by the
    production worst-pose search (design._continuous_max, the paper's closed form and elastica) or,
    off it, design._general_worst (a local search within a cell of design.py's general check grid
    on Newton's unbounded distribution, from the two worst poses of the production's, `sols`),
    whose pose the production then solves: where its bounded min-norm holds a cable at a limit,
    Newton's measure is not the production's, and the value is always the production's."""
    from .design import _cell, _continuous_max, _general_worst, general_kind, general_tensions, measure_of
    from .statics import solve_poses
    if not uses_general(at, model, None):
        return _continuous_max(at, measure, model, at.base_radius, at.platform_radius, sols.theta_s,
                               sols.theta_p, sols.tensions)
    a, b = at.base_radius, at.platform_radius
    kind = general_kind(at, model, None)[1]
    grid = np.where(sols.success, measure_of(sols.tensions, measure), -np.inf)
    worst = np.argsort(-grid)[:2]
    best = (float(grid[worst[0]]), float(sols.theta_s[worst[0]]), float(sols.theta_p[worst[0]]))
    ts, tp = sols.theta_s[worst], sols.theta_p[worst]
    T, W = general_tensions(at, model, kind, ts, tp, [a], [b])
    if np.isnan(measure_of(T[0], measure)).all():
        return best                  # Newton solved neither pose: no start for the search
    _, s_, p_ = _general_worst(at, measure, model, kind, a, b, ts, tp, T[0], W, _cell(at))
    if (s_, p_) != best[1:]:
        found = solve_poses(at, [s_], [p_], model=model)
        value = float(measure_of(found.tensions, measure)[0])
        if found.success[0] and value > best[0]:
            best = (value, s_, p_)
    return best


def _spine_worst(sols, active):
    """The check grid's worst pose of each spine limit (clearance, stress, coil gap) not yet held,
    and whether any of them fails."""
    m = sols.margins
    fails = m.fails
    new, failing = [], False
    for name in SPINE_LIMITS:
        v = getattr(m, name)
        if np.isnan(v).all():
            continue
        k = int(np.nanargmin(v))
        failing |= bool(fails[name].any())
        new.append(_pose(sols, k))
    return unheld(new, active), failing


def _cable_worst(at: Mechanism, sols, held):
    """Where the check grid's cables come closer than limits.cable_diameter: the closest pair at
    its closest pose with the closest points, (theta_s, theta_p, pair[6] one-hot, s, t), for a
    cable slot ([] where none, or where that cut is held already), and whether the distance
    fails. One pair a slot: the layout's symmetric pairs would add equal rows (their multipliers
    are not unique, and IPOPT's grow without bound); so would a cut held twice."""
    m = sols.margins
    if not m.fails["cable_distance"].any():
        return [], False
    k = int(np.nanargmin(m.cable_distance))
    base, top = limits.anchors(at, sols, limits.tip_wrench(sols)[2])
    cable_pairs = pairs(at.n_cables)
    i, j = (np.array(v) for v in zip(*cable_pairs))
    dist, s, t = limits.segment_closest(base[k, i], top[k, i], base[k, j], top[k, j])
    c = int(np.argmin(dist))
    cut = (*_pose(sols, k), *np.eye(len(cable_pairs))[c], s[c], t[c])
    return ([] if is_held(cut, held) else [cut]), True


def _binding(mech, sp_, values, sols, tol=1e-6):
    """Which limits and bounds are at their bound at the optimum (relative tol)."""
    out = []
    m = sols.margins
    sp = mechanism_of(mech, values, sp_.spring_free).spring
    for name, scale in (("clearance", sp.coil_radius), ("coil_gap", sp.pitch)):
        if np.nanmin(getattr(m, name)) <= tol * scale + (CLEARANCE_ALLOWANCE if name == "clearance" else
                                                         STRESS_ALLOWANCE * sp.pitch):
            out.append(name)
    if sp.max_shear_stress is not None and np.nanmin(m.shear_stress) <= 2 * STRESS_ALLOWANCE * sp.max_shear_stress:
        out.append("shear_stress")
    if mech.limits.cable_diameter and np.nanmin(m.cable_distance) <= 2 * CABLE_ALLOWANCE:
        out.append("cable_distance")
    if np.nanmin(m.buckling) <= tol * mech.limits.buckling_margin:
        out.append("buckling")
    F2 = sp.rate * (sp.free_length - values["t0"])
    if mech.min_compression and F2 <= mech.min_compression * (1 + tol):
        out.append("min_compression")
    lim = mech.limits
    T = sols.tensions
    if np.nanmin(T) <= lim.tension_min + 1e-6:
        out.append("tension_min")
    if lim.tension_max is not None and np.nanmax(T) >= lim.tension_max - 1e-6:
        out.append("tension_max")
    index = 2 * values["coil_radius"] / values["wire_diameter"]
    for bound, name in zip(mech.spring_index_bounds, ("spring_index_min", "spring_index_max")):
        if abs(index - bound) <= tol * bound:
            out.append(name)
    for n, lo, hi in zip(sp_.free, sp_.lower, sp_.upper):
        if abs(values[n] - lo) <= tol * lo:
            out.append(f"{n}_min")
        elif abs(values[n] - hi) <= tol * hi:
            out.append(f"{n}_max")
    return tuple(out)


class _Blocks:
    """The pose blocks of the NLP's slots (nw x k per family of slots: objective nodes, tension,
    spine-limit and cable-distance slots), in the NLP's x after the design and the levels, and
    their active sets of the tension limits (nh x k: codesign_pose.pinned_size)."""

    def __init__(self, init: ca.Function, nw: int, sizes: tuple, box: np.ndarray):
        self.init, self.nw, self.box = init, nw, box
        self.W = [np.zeros((nw, k)) for k in sizes]
        self.poses = [np.full((2, k), np.nan) for k in sizes]
        self.pinned = [np.zeros((init.size1_in(2), k)) for k in sizes]
        self.total = nw * sum(sizes)

    def pack(self, head: np.ndarray, poses, pinned) -> np.ndarray:
        """head (the design and the levels) and the blocks; a slot whose pose (2 x k per family)
        or active set (pinned, nh x k per family) changed gets the start of `init` at the design in
        head."""
        xd = head[:self.init.size1_in(0)]
        for W, seen, now, was, pin in zip(self.W, self.poses, poses, self.pinned, pinned):
            new = ~np.all(now == seen, axis=0) | ~np.all(pin == was, axis=0)
            if self.nw and new.any():
                q = np.vstack([now[:, new], np.zeros(int(new.sum()))])
                # within the blocks' bounds (a start Newton lost is IPOPT's to mend, not its to reject)
                start = np.nan_to_num(np.array(self.init.map(int(new.sum()))(xd, q, pin[:, new])))
                W[:, new] = np.clip(start, -self.box[:, None], self.box[:, None])
            seen[:] = now
            was[:] = pin
        return np.concatenate([head] + [W.T.ravel() for W in self.W])

    def unpack(self, tail: np.ndarray) -> None:
        at = 0
        for W in self.W:
            W[:] = tail[at:at + W.size].reshape(W.shape[1], self.nw).T
            at += W.size


def pinned_sets(at: Mechanism, model: str, poses: np.ndarray, nh: int) -> np.ndarray:
    """The production's active set of the tension limits at the poses (2 x k: theta_s, theta_p)
    of the designed mechanism `at`, as codesign_pose.general_block's `pinned` (nh = 2N x k: side,
    bound): side -1 (+1) where the cable's tension is at tension_min (tension_max) within
    PINNED_TOL, else 0 -- every cable at a pose the production leaves unsolved or without a
    distribution within the limits (its least-norm tensions, which the NLP's rows then move within
    them: pinned at a limit they could leave the balance no solution); none for nh = 0."""
    if nh == 0 or poses.shape[1] == 0:
        return np.zeros((nh, poses.shape[1]))
    from .statics import solve_poses
    return pinned_sets_of(at, solve_poses(at, poses[0], poses[1], model=model))


def pinned_sets_of(at: Mechanism, sols) -> np.ndarray:
    """pinned_sets from the production's solutions `sols` of the designed mechanism `at`."""
    lim = at.limits
    high = math.inf if lim.tension_max is None else lim.tension_max
    within = sols.success & np.all((sols.tensions >= lim.tension_min - PINNED_TOL)
                                   & (sols.tensions <= high + PINNED_TOL), axis=1)
    T = np.where(within[:, None], sols.tensions, np.nan)
    lo = T <= lim.tension_min + PINNED_TOL
    hi = np.zeros_like(lo) if lim.tension_max is None else T >= lim.tension_max - PINNED_TOL
    side = hi.astype(float) - lo
    bound = np.where(lo, lim.tension_min, np.where(hi, high, 0.0))
    return np.vstack([side.T, bound.T])


def _known(objective, measure, optional: bool = False) -> None:
    """InputError unless the objective and the measure are known (or None, where `optional`)."""
    for name, value, known in (("objective", objective, OBJECTIVES), ("measure", measure, MEASURES)):
        if value not in known and not (optional and value is None):
            raise InputError(f"{name} {value!r}: expected one of {', '.join(known)}")


def check_options(mech: Mechanism, model: str | None, distribution: str | None, objective: str | None = None,
                  measure: str | None = None) -> None:
    """InputError unless the co-design can run the spine `model` under `distribution` (None: the
    layout's default) on this layout, `objective` and `measure` (None: codesign's defaults) being
    known: the linear spine and the rod everywhere under the layout's default distribution (the
    paper's planar one, SPEC 2; min-norm elsewhere, its blocks with their pinned sets,
    pinned_sets); the elastica under the planar distribution, on the paper's layout and on the
    others where planar exists (general.planar_exists)."""
    from .distribution import default_distribution
    from .general import planar_exists
    _known(objective, measure, optional=True)
    model = model or "linear"
    if model not in MODELS:
        raise InputError(f"model {model!r}: the co-design runs on the spines {', '.join(MODELS)}")
    if model == "elastica":
        # The elastica is the planar graph form: it runs under the planar distribution, where that exists.
        ok, why = planar_exists(mech)
        if not ok:
            raise InputError(f"model 'elastica': the co-design of {mech.name} under the elastica needs the planar "
                             f"distribution, which does not exist there ({why}); use model 'linear'")
        if distribution not in (None, "planar"):
            raise InputError(f"distribution {distribution!r}: the elastica's co-design runs under the planar "
                             "distribution only")
        return
    own = default_distribution(mech)
    if distribution not in (None, own):
        raise InputError(f"distribution {distribution!r}: the co-design of {mech.name} runs under its layout's "
                         f"default distribution, {own!r}")


def codesign(mech: Mechanism, objective: str = "minmax", measure: str = "max",
             max_rounds: int = 20, model: str = "linear", start_from: CodesignResult | None = None,
             progress=None) -> CodesignResult:
    """The optimal radii and spring of a config's co-design space (module docstring).

    Parameters
    ----------
    mech : the config; `design:` bounds the free variables.
    objective : "minmax" (largest over the workspace) or "average" (over the quadrature).
    measure : "max" (T_max) or "sum" (T_sum).
    model : the spine, "linear" (the closed form; the general linear spine off the paper's layout)
        or "elastica" (each pose of the NLP carries the collocated (18) as a block of unknowns and
        equations, the spring symbolic, under the planar distribution: the paper's layout and the
        others where planar exists; its min-average of T_max on more than four cables in two
        stages, LEXICOGRAPHIC), or "rod" (each pose a block of the rod's unknowns held to its
        balance and RK4 tip conditions, the spring symbolic; on more than three cables off the
        paper's layout with the min-norm's KKT system, on the paper's layout under its planar
        distribution; its min-max in two stages, LEXICOGRAPHIC). Both start from a co-design
        of the linear spine or the rod (_base), whose IPOPT iterations the result includes, not
        its rounds or seconds.
    start_from : a successful co-design of this config (any spine, objective, measure) to start
        from -- its design, held poses and cable cuts -- in place of the config's design and
        _base's co-design (one start, also for the linear spine off the paper's layout).
    progress : called with a line of text after each round of the exchange (its co-design, its
        round, the NLP's value, the poses held), the starting co-design's rounds included.
    The linear spine runs in one stage (the tie-break along) and, where IPOPT fails it, again in
    two (LEXICOGRAPHIC), the message naming the first failure.
    The NLP starts from the config's own design (clipped to the bounds); off the paper's layout
    (the linear spine) also from the radii of design.py's general design at the config's spring (the general
    objectives have several local minima in (a, b): hex60's min-max T_sum 69.528 N at the config's
    start, 69.488 N at the other), and the better optimum is returned.
    """
    from .design import design
    _known(objective, measure)
    check_options(mech, model, None, objective, measure)
    if start_from is not None:
        if not start_from.success or start_from.free != space(mech).free:
            raise InputError(f"start_from: expected a successful co-design of {mech.name} with the free variables "
                             f"{', '.join(space(mech).free)} (got {start_from.status}, "
                             f"{', '.join(start_from.free)})")
        return _codesign(mech, objective, measure, max_rounds, model, start_from.variables, start_from, progress)
    if mech.is_paper_layout or model != "linear":
        # The elastica's starts from the linear co-design's optimum, which took the better start.
        return _codesign(mech, objective, measure, max_rounds, model, start_values(mech), progress=progress)
    t_start = time.perf_counter()
    runs = [_codesign(mech, objective, measure, max_rounds, model, start_values(mech), progress=progress)]
    radii = design(mech.replace(spring_bounds=()), objective, measure)
    if radii.status in ("solved", "acceptable"):
        runs.append(_codesign(mech, objective, measure, max_rounds, model,
                              {**start_values(mech), "base_radius": radii.a, "platform_radius": radii.b},
                              progress=progress))
    best = min((r for r in runs if r.success), key=lambda r: r.value, default=runs[0])
    return dataclasses.replace(best, iterations=sum(r.iterations for r in runs),
                               seconds=round(time.perf_counter() - t_start, 3),
                               message=f"{best.message} (the better of {len(runs)} starts: the config's design"
                                       + (", the general radii design's (a, b))" if len(runs) > 1 else ")"))


def _base(mech: Mechanism, objective: str, measure: str, max_rounds: int, model: str, progress=None) -> tuple:
    """The co-design the NLP of the elastica or the rod starts from, and its name: the linear
    co-design of the same objective and measure (fast, its optimum close) -- but for the rod's
    min-max on the general KKT blocks (pinned_size: more than three cables off the paper's layout)
    the rod's min-average of the same measure. From the linear's optimum there, where the rod's
    min-norm tensions fall below zero (hex60_codesign: its spring, compressed 1 mm at t0, loses
    that as the rod's arc lengthens), IPOPT failed the rod's min-max with the limited-memory
    Hessian (Restoration_Failed, T_max) and had not ended after 22 min with the exact one; from
    the min-average's (T_sum, the rod in 10 steps) it took three rounds, ~11 min."""
    if model == "rod" and objective == "minmax" and pinned_size(mech, model):
        return codesign(mech, "average", measure, max_rounds, model, progress=progress), "the rod's min-average"
    return codesign(mech, objective, measure, max_rounds, progress=progress), "the linear co-design"


def _codesign(mech: Mechanism, objective: str, measure: str, max_rounds: int, model: str,
              start: dict, start_from: CodesignResult | None = None, progress=None) -> CodesignResult:
    """codesign from the design `start` (co-design variables; clipped to the bounds) or from the
    co-design `start_from`: in two stages where lexicographic, else in one -- and on the linear
    spine, where IPOPT fails that one stage, again in two (LEXICOGRAPHIC's note)."""
    two = lexicographic(mech, objective, measure, model)
    res = _exchange(mech, objective, measure, max_rounds, model, start, two, start_from, progress)
    if two or model != "linear" or not res.message.startswith(IPOPT_FAILED):
        return res
    again = _exchange(mech, objective, measure, max_rounds, model, start, True, start_from, progress)
    return dataclasses.replace(again, iterations=res.iterations + again.iterations,
                               seconds=round(res.seconds + again.seconds, 3),
                               message=f"{again.message} (in two stages, LEXICOGRAPHIC: the one stage failed, "
                                       f"{res.message})")


def _exchange(mech: Mechanism, objective: str, measure: str, max_rounds: int, model: str, start: dict,
              two_stage: bool, start_from: CodesignResult | None = None, progress=None) -> CodesignResult:
    """The exchange method from `start` or the co-design `start_from`, in two stages
    (LEXICOGRAPHIC) or one (c = (1, TIE_BREAK))."""
    from .design import rotation_order
    t_start = time.perf_counter()
    sp_ = space(mech)
    # The ends and the middle of the reduced workspace in theta_s (one period of a general layout).
    period = math.pi / 2 if mech.is_paper_layout else 2 * math.pi / rotation_order(mech)
    active = [(f * period, mech.theta_p_max) for f in (0.0, 0.5, 0.25)]
    first, begun, iterations, cable_active = start, "", 0, []
    base = start_from
    if base is None and model != "linear":
        # A block of unknowns per pose: the NLP starts from a faster co-design's design and active poses.
        base, what = _base(mech, objective, measure, max_rounds, model, progress)
        iterations = base.iterations
        if not base.success:
            begun = f" (from the config's design: {what} to start from {base.status})"
    if base is not None and base.success:
        first = base.variables
        active = list(dict.fromkeys([*active, *base.active_poses]))[:CAPACITY]
        cable_active = list(base.cable_cuts)
    if model == "rod" and objective == "minmax":
        active = list(dict.fromkeys([STRAIGHT, *active]))[:CAPACITY]
    x0 = np.array([min(max(first[n], lo), hi) / SCALE[n] for n, lo, hi in zip(sp_.free, sp_.lower, sp_.upper)])
    lbx = np.array(sp_.lower) / np.array([SCALE[n] for n in sp_.free])
    ubx = np.array(sp_.upper) / np.array([SCALE[n] for n in sp_.free])
    if objective == "minmax":
        qs = qp = weights = np.zeros(0)
    else:
        qs, qp, weights = nodes(mech, measure)
    # A block per objective node, or per theta_p where the blocks do not depend on theta_s.
    _, lead, share = np.unique(qp if shared_blocks(mech, model) else np.arange(len(qp)), return_index=True,
                               return_inverse=True)
    n_cable = CABLE_SLOTS if mech.limits.cable_diameter else 0
    n_pairs = len(pairs(mech.n_cables))
    box = block_box(mech, model)
    prob = _problem(mech, sp_, objective, measure, len(qs), CAPACITY, SPINE_SLOTS, n_cable, model,
                    tuple(int(j) for j in share), two_stage and objective == "average")
    rounds, status, message = 0, "failed", ""
    levels = np.full(prob.n_levels, 10.0 * float(mech.spring.rate * (mech.spring.free_length - mech.t0)))
    blocks = _Blocks(_slot_functions(mech, sp_, objective, measure, model)[6], block_size(mech, model),
                     (len(lead), CAPACITY, SPINE_SLOTS, n_cable), box)
    x = np.concatenate([x0, levels])
    value = grid_value = continuous_value = math.nan
    scale = np.array([SCALE[n] for n in sp_.free])
    values = sp_.values(x0 * scale)
    spine_active, _ = _spine_worst(_check(mech, sp_, values, objective, measure, model)[1], [])
    lam, seen = None, -math.inf
    nh = pinned_size(mech, model)
    # Each pose's active set of the tension limits at the current design: (theta_s, theta_p) ->
    # its pinned column (pinned_sets), emptied when the design moves.
    pinned_at: dict = {}

    def pinned_of(design: Mechanism, families, on):
        """The pinned sets (nh x k per family) of the slots that are on, at `design`."""
        need = list(dict.fromkeys(pose for poses, o in zip(families, on) for pose, k in zip(map(tuple, poses.T), o)
                                  if k and pose not in pinned_at))
        if need:
            pinned_at.update(zip(need, pinned_sets(design, model, np.array(need).T, nh).T))
        return [np.column_stack([pinned_at[pose] if k else np.zeros(nh) for pose, k in zip(map(tuple, poses.T), o)])
                if poses.shape[1] else np.zeros((nh, 0)) for poses, o in zip(families, on)]
    # Two stages where lexicographic: the objective, then the least wire volume with the objective
    # capped at that value + TIE_BREAK (the min-max's level by its bound, the min-average by its
    # row); elsewhere the tie-break rides along.
    stages = list(LEXICOGRAPHIC) if two_stage else [(1.0, TIE_BREAK)]
    weight, cap, settled = stages.pop(0), math.inf, None

    def slots(poses, n):
        pad = poses + [poses[0] if poses else (0.0, 0.0)] * (n - len(poses))
        return np.concatenate([[s for s, _ in pad], [t for _, t in pad], [1.0] * len(poses) + [0.0] * (n - len(poses))])

    def cable_slots(n):
        on = [(s, t, 1.0, *st) for s, t, *st in cable_active]
        return np.array(on + [(0.0,) * (5 + n_pairs)] * (n - len(on))).ravel()
    for rounds in range(1, max_rounds + 1):
        over = [f"{len(held)} {what} poses (it holds {n})" for held, n, what in
                ((active, CAPACITY, "tension"), (spine_active, SPINE_SLOTS, "spine-limit"),
                 (cable_active, n_cable, "cable-distance (limits.cable_diameter)")) if len(held) > n]
        if over:
            status, message = "failed", f"the active set outgrew the NLP: {', '.join(over)}"
            break
        con, spi, cab = slots(active, CAPACITY), slots(spine_active, SPINE_SLOTS), cable_slots(n_cable)
        families = (np.array([qs[lead], qp[lead]]), con.reshape(3, -1)[:2], spi.reshape(3, -1)[:2],
                    cab.reshape(-1, 5 + n_pairs).T[:2])
        on = (np.ones(len(lead)), con[2 * CAPACITY:], spi[2 * SPINE_SLOTS:], cab.reshape(-1, 5 + n_pairs)[:, 2])
        pinned = pinned_of(mechanism_of(mech, values, sp_.spring_free), families, on)
        p = np.concatenate([qs, qp, weights, con, spi, cab, *(h.T.ravel() for h in pinned), weight])
        # Each slot's block starts from the linear solution where its pose or its pinned set is
        # new, else where the last solve left it.
        x = blocks.pack(x[:len(x0) + prob.n_levels], families, pinned)
        if model == "rod" and objective == "minmax":
            # The level starts at the largest measure the check found, not below it: the rod's
            # worst pose can move far (from the largest bend to a small one: 6.9 N at the
            # prototype), and IPOPT's warm start from rows that far violated failed.
            x[len(x0)] = min(max(x[len(x0)], seen), cap)
        free = np.r_[np.full(prob.n_levels, np.inf), np.tile(box, blocks.total // max(len(box), 1))]
        high = np.r_[np.full(prob.n_levels, cap if objective == "minmax" else np.inf), free[prob.n_levels:]]
        # Later rounds start from the previous round's primal-dual point (a new slot's rows
        # start with zero multipliers): IPOPT's default restart from mu = 0.1 can wander off. Where
        # the warm start fails, a cold start from the previous design decides.
        lbg, ubg = prob.bounds({"tension": con[2 * CAPACITY:], "spine": spi[2 * SPINE_SLOTS:],
                                "cable": cab.reshape(-1, 5 + n_pairs)[:, 2]})
        if prob.cap_row is not None:
            ubg[prob.cap_row] = cap
        bounds = dict(p=p, lbx=np.r_[lbx, -free], ubx=np.r_[ubx, high], lbg=lbg, ubg=ubg)
        tries = [(prob.warm, {"lam_x0": lam[0], "lam_g0": lam[1]})] if lam is not None else []
        for solver, warm in tries + [(prob.solver, {})]:
            sol = solver(x0=x, **bounds, **warm)
            status = solver_status(solver)
            iterations += solver_iterations(solver)
            if status in ("solved", "acceptable"):
                break
        lam = (np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel())
        x = np.array(sol["x"]).ravel()
        blocks.unpack(x[len(x0) + prob.n_levels:])
        values = sp_.values(x[:len(x0)] * scale)
        pinned_at.clear()
        value = (float(sol["f"]) - weight[1] * _wire_volume(values) / _wire_volume(start_values(mech))) / weight[0]
        if progress is not None:
            progress(f"{objective} T_{measure}, {model}: round {rounds}, {status}, {value:.6f} N, "
                     f"{len(active) + len(spine_active) + len(cable_active)} poses held, "
                     f"{time.perf_counter() - t_start:.0f} s")
        if status not in ("solved", "acceptable"):
            message = f"{IPOPT_FAILED}{status} in round {rounds}" + (
                f" (with the cables held {mech.limits.cable_diameter * 1e3:g} mm apart, limits.cable_diameter, "
                f"at {len(cable_active)} poses)" if cable_active else "")
            break
        at, sols, meas, grid_value, node_sols = _check(mech, sp_, values, objective, measure, model)
        if nh:
            # The check's poses (most held poses are the grid's; the min-average's nodes) have
            # their pinned sets at this design from its solutions: pinned_of solves only the rest.
            for solved in (sols, node_sols):
                if solved is not None:
                    pinned_at.update(zip(zip(solved.theta_s, solved.theta_p), pinned_sets_of(at, solved).T))
        # The blocks held the production's distribution where their pinned sets are still its
        # active sets at the new design: else the NLP runs again with the new ones.
        repinned = any((a != b).any() for a, b in zip(pinned_of(at, families, on), pinned))
        lost = _lost_pose(sols, active)
        if lost:
            status, message = "failed", f"{lost} (round {rounds})"
            break
        new, dispute = _worst_poses(mech, sols, meas, sols.tensions, objective, active, value)
        seen = float(np.nanmax(np.where(sols.success, meas, -np.inf)))
        if objective == "minmax" and not new and not dispute:
            # Between the grid's poses: design.py's local worst-pose search at the design.
            continuous = _continuous_worst(at, measure, sols, model)
            continuous_value = continuous[0]
            if continuous[0] > value * (1 + 1e-7) + 1e-9:
                if is_held(continuous[1:], active):
                    dispute = _dispute("the continuous search", *continuous[1:],
                                       f"{continuous[0]:.9g} N there, above the NLP's {value:.9g} N")
                else:
                    new.append(continuous[1:])
                    seen = max(seen, continuous[0])
        new_spine, failing = _spine_worst(sols, spine_active)
        new_cable, cable_failing = _cable_worst(at, sols, cable_active)
        if failing and not (new or new_spine or new_cable):
            fails = sols.margins.fails
            dispute = dispute or ("the spine's limits fail on the check grid with their worst poses held by the NLP ("
                                  + ", ".join(n for n in SPINE_LIMITS if fails[n].any()) + ")")
        if dispute:
            status, message = "failed", f"{dispute} (round {rounds})"
            break
        if cable_failing and not new_cable:
            status, message = "failed", (f"the cables still come closer than limits.cable_diameter = "
                                         f"{mech.limits.cable_diameter * 1e3:g} mm on the check grid with its closest "
                                         f"points held by the NLP (round {rounds})")
            break
        if not new and not failing and not cable_failing and not repinned:
            message = ("the check grid and the continuous search agree with the NLP" if objective == "minmax"
                       else "the check grid agrees with the NLP")
            if stages and rounds == max_rounds:
                message += f" (its least-wire-volume stage not run: the {max_rounds} rounds are spent)"
            if not stages or rounds == max_rounds:
                break
            settled = (values, value, grid_value, continuous_value, sols, list(active), list(spine_active),
                       list(cable_active), status, message, rounds)
            weight, cap = stages.pop(0), value + TIE_BREAK
            continue
        active.extend(new)
        spine_active.extend(new_spine if failing else [])
        cable_active.extend(new_cable)
    else:
        status, message = "failed", f"the exchange method did not settle in {max_rounds} rounds"
    if settled is not None:
        first_value, first_status, first_rounds = settled[1], settled[8], settled[-1]
        if status in ("solved", "acceptable"):
            later = f"round {rounds}" if rounds == first_rounds + 1 else f"rounds {first_rounds + 1}-{rounds}"
            within = (f"T_{measure} within {TIE_BREAK:g} N of it at the held poses" if objective == "minmax" else
                      f"the average of T_{measure} within {TIE_BREAK:g} N of it")
            # Its last solve's status where IPOPT stopped at its acceptable tolerance (1e-6, not _IPOPT's tol).
            how = "" if first_status == "solved" else f", IPOPT {first_status}"
            message += (f" (rounds 1-{first_rounds}{how}: {first_value:.9f} N); then {later}: the least wire volume "
                        "with " + within)
        else:
            # The second stage failed: the first stage's optimum, checked, stands.
            why = message
            (values, value, grid_value, continuous_value, sols, active, spine_active, cable_active, status,
             message, _) = settled
            what = f"T_{measure}" if objective == "minmax" else f"average of T_{measure}"
            message += f" (rounds 1-{first_rounds}; the least wire volume at that {what} not reached: {why})"
    message += begun
    from .design import limits_at
    at = mechanism_of(mech, values, sp_.spring_free)
    K, l0, h0, beta0, C0 = spring_constants(at.spring, values, False)
    # A solved result ended on the check of these values: its check grid says what binds.
    solved = status in ("solved", "acceptable")
    return CodesignResult(
        objective, measure, values, sp_.free, value, grid_value,
        {"rate": K, "pitch": h0, "free_length": l0, "beta0": beta0, "C0": C0,
         "index": 2 * values["coil_radius"] / values["wire_diameter"],
         "solid_height": values["active_coils"] * values["wire_diameter"],
         "rate_from": "formula" if sp_.spring_free else "config"},
        status, message, iterations, rounds, round(time.perf_counter() - t_start, 3),
        tuple(dict.fromkeys([*active, *spine_active, *((c[0], c[1]) for c in cable_active)])),
        limits_at(at, model, None, at.base_radius, at.platform_radius),
        _binding(mech, sp_, values, sols) if solved else (), start, continuous_value, model,
        tuple(tuple(c) for c in cable_active))


# --- the co-design study: the config's design, the anchors-only optimum, the co-design --------

#: The grid (NS x NP over the whole workspace) on which the study maps each design's margins.
MAP_GRID = (72, 20)
FILES = ("summary.json", "report.md", "margins.png", "designs.csv")


@dataclass(frozen=True)
class Comparison:
    mechanism: Mechanism
    objective: str
    measure: str
    config_value: float                 # the config's own design on the check grid
    config_limits: dict
    anchors: CodesignResult             # a, b (and t0 if bounded) with the config's spring
    codesign: CodesignResult            # every variable the config bounds


def compare(mech: Mechanism, objective: str = "minmax", measure: str = "max") -> Comparison:
    """The config's design against the anchors-only optimum and the co-design (same limits)."""
    from .design import limits_at
    as_is = dataclasses.replace(space(mech), spring_free=False)      # the config's own spring
    value = _check(mech, as_is, start_values(mech), objective, measure)[3]
    anchors = codesign(mech.replace(spring_bounds=tuple(b for b in mech.spring_bounds if b[0] == "t0")),
                       objective, measure)
    return Comparison(mech, objective, measure, value, limits_at(mech, "linear", None, mech.base_radius,
                                                                 mech.platform_radius), anchors, codesign(mech, objective, measure))


def _designs(c: Comparison):
    full = mechanism_of(c.mechanism, c.codesign.variables, space(c.mechanism).spring_free)
    anchors = mechanism_of(c.mechanism, c.anchors.variables, False)
    return [("config", c.mechanism, c.config_value, c.config_limits),
            ("anchors only", anchors, c.anchors.value, c.anchors.limits),
            ("co-design", full, c.codesign.value, c.codesign.limits)]


def _row(name, m: Mechanism, value, lim):
    sp = m.spring
    return [name, f"{m.base_radius * 1e3:.2f}", f"{m.platform_radius * 1e3:.2f}", f"{sp.wire_diameter * 1e3:.3f}",
            f"{sp.coil_radius * 1e3:.2f}", f"{sp.free_length / sp.pitch:.2f}", f"{sp.free_length * 1e3:.2f}",
            f"{m.t0 * 1e3:.2f}", f"{sp.rate:.0f}", f"{sp.rate * (sp.free_length - m.t0):.2f}", f"{sp.beta0:.4f}",
            f"{value:.4f}"] + [_margin_text(lim, n) for n in ("clearance", "shear_stress", "coil_gap", "buckling")]


def _margin_text(lim, name):
    v = lim.get("min_limit_margins", {}).get(name)
    if v is None:
        return "n/a"
    from .report import LIMIT_UNITS
    unit, k = LIMIT_UNITS[name]
    return f"{v * k:.3g}" + (f" {unit}" if unit else "")


HEADER = ["design", "a [mm]", "b [mm]", "d [mm]", "r [mm]", "n", "l0 [mm]", "t0 [mm]", "K [N/m]", "F2 [N]",
          "beta0 [N m^2]", "value [N]", "clearance", "stress margin", "coil gap", "F2_cr/F2 - margin"]


def files(c: Comparison) -> dict[str, str | bytes]:
    from .report import csv_text, markdown_table, to_json
    rows = [_row(*d) for d in _designs(c)]
    m = c.mechanism
    lim = m.limits
    summary = {"objective": c.objective, "measure": c.measure, "config": m.name, "config_hash": m.digest,
               "config_value": c.config_value, "config_limits": c.config_limits,
               "anchors": c.anchors.to_dict(), "codesign": c.codesign.to_dict()}
    text = [f"# Co-design: {m.name}, {c.objective} T_{c.measure}", "",
            f"Limits: tensions in [{lim.tension_min:g}, {'∞' if lim.tension_max is None else format(lim.tension_max, 'g')}] N, "
            f"clearance ≥ {lim.clearance * 1e3:g} mm, wire shear stress ≤ "
            f"{'unchecked' if m.spring.max_shear_stress is None else format(m.spring.max_shear_stress / 1e6, 'g') + ' MPa'}, "
            f"F2_cr / F2 ≥ {lim.buckling_margin:g}, spring index D/d in {list(m.spring_index_bounds)}, "
            f"preload F2 ≥ {m.min_compression:g} N. Free variables of the co-design: "
            f"{', '.join(c.codesign.free)} (bounds in the config).", "",
            markdown_table(HEADER, rows), "",
            "Margins are the least over the 36 x 10 workspace grid (SI: ≥ 0 where the limit holds; "
            "the buckling column is F2_cr / F2 less the required margin). `value` is the objective on "
            f"design.py's check grid ({check_text(m)}) for the config, and the NLP's "
            "for the optima: the maximum over the check grid refined by design.py's local search between "
            f"its poses (anchors only: grid {c.anchors.grid_value:.7g} N, continuous "
            f"{c.anchors.continuous_value:.7g} N; co-design: grid {c.codesign.grid_value:.7g} N, continuous "
            f"{c.codesign.continuous_value:.7g} N).", "",
            "## What binds", ""]
    for label, res in (("anchors only", c.anchors), ("co-design", c.codesign)):
        text.append(f"- **{label}**: {res.status} in {res.rounds} exchange rounds ({res.iterations} IPOPT "
                    f"iterations, {res.seconds:.1f} s); at their bounds: "
                    f"{', '.join(res.active_constraints) or 'none'}.")
    text += ["", "The linear model's tensions depend on the spring only through its preload F2 = K (l0 - t0) "
             "and rigidity beta = beta0 t0 / l0 ((17), (19)-(25)): every wire, coil radius, coil count and free "
             "length with the co-design's F2 and beta0 that keeps the limits is as good. The co-design above "
             "is the one the tie-break picks (the least wire volume near IPOPT's path); the other limits' margins "
             "tell how far it can move.",
             "", "![margins over the workspace](margins.png)", "",
             "Each design's margins over the workspace (rows: clearance, coil gap, wire shear stress "
             "against its limit; θs around, θp outwards).", ""]
    return {"summary.json": to_json(summary), "report.md": "\n".join(text),
            "designs.csv": csv_text(HEADER, rows), "margins.png": margins_figure(c)}


def margins_figure(c: Comparison) -> bytes:
    from .figures import _closed, _figure, _png
    from .statics import solve_grid
    from .workspace import grid_angles
    designs = _designs(c)
    ts, tp = grid_angles(*MAP_GRID, c.mechanism.theta_p_max)
    fig = _figure(figsize=(4 * len(designs), 10.5))
    quantities = (("clearance", 1e3, "clearance margin [mm]"), ("coil_gap", 1e3, "coil gap margin [mm]"),
                  ("stress", 1e-6, "wire shear stress [MPa]"))
    for j, (name, m, _, _) in enumerate(designs):
        sols = solve_grid(m, ts, tp)
        for i, (q, k, label) in enumerate(quantities):
            ax = fig.add_subplot(len(quantities), len(designs), i * len(designs) + j + 1, projection="polar")
            Z = np.asarray(getattr(sols.margins, q)).reshape(len(tp), len(ts)) * k
            T, Zc = _closed(ts, Z)
            mesh = ax.pcolormesh(T, np.degrees(tp), Zc, shading="auto", cmap="viridis")
            fig.colorbar(mesh, ax=ax, shrink=0.7, label=label)
            ax.set_title(f"{name}: {label.split(' [')[0]}", fontsize=9)
            ax.set_yticklabels([])
    return _png(fig)
