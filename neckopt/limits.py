"""The spring's and the cables' own limits at solved poses (issue 14), as margins >= 0 where they hold.

From a pose's solution (its spine loads, offsets and twist) the deformed centreline r(sigma) of
the solution's own spine model is rebuilt, with the internal moment
m(sigma) = M_tip + (p - r(sigma)) x F_tip all along it (SPEC 5: the weightless spine carries the
tip wrench F_tip = F1 e_s + F_perp omega - F2 e_z, M_tip = M omega - M_perp e_s + M_z e_z):

* `linear`: the closed form of (19) in each base plane (SPEC 5), s(t) = C (1 - cos k t) +
  (F1 / F2) (sin(k t) / k - t), C = (M + F2 s0 + F1 t0) / F2, k^2 = F2 / beta;
* `elastica`: (18) integrated from the base (s(0) = s'(0) = 0) with the solved loads;
* `rod`: the Kirchhoff rod integrated by the rod's own RK4 steps (rod.py), refined between its
  nodes by cubic Hermite interpolation.

Each centreline is sampled at SAMPLES + 1 equally spaced points (the rod's at its own RK4 nodes and
between them by Hermite interpolation), and each extreme along it (least distance, largest stress,
least gap) is refined by the parabola through the extreme sample and its neighbours: errors below
1e-7 m and 1e-6 relative at the prototype to 75 deg (tests/test_limits.py measures them against
dense brute-force sampling). The margins, SI:

* clearance (m): min over cables of the distance from the cable's segment to the centreline,
  less the coil's outer radius r + d/2 and `limits.clearance`;
* cable_distance (m): min over pairs of cables of their segments' distance, less
  `limits.cable_diameter`;
* shear_stress (Pa): `spring.max_shear_stress` less the largest Wahl-corrected wire shear stress
  tau = K_w (8 F D + 16 |m_b|) / (pi d^3), D = 2 r, C = D / d, K_w = (4C - 1)/(4C - 4) + 0.615/C
  (Wahl 1963; Budynas & Nisbett, Shigley's Mechanical Engineering Design, sec. 10-2): F the axial
  load, |m_b| the bending moment (about an axis across the spine), whose part along the wire of a
  close-coiled spring is a wire torsion of up to |m_b| on top of the axial load's F D / 2; NaN
  (unchecked) without a stress limit;
* coil_gap (m): min along the spine of the gap between coils on the inside of the bend,
  h0 (lambda - r u_b) - d, with lambda the local compression (t0 / l0; the rod's own stretch) and
  u_b = |m_b| / beta0 the bending curvature per unit free length;
* buckling: F2_cr / F2 - `limits.buckling_margin`, F2_cr = 4 pi^2 beta / t0^2 (spring.critical_load);
  +inf where the spring is not compressed.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import rod, spring as spring_model
from .config import Mechanism

#: Steps along each sampled centreline (see the module docstring for the error this leaves).
SAMPLES = 48
NAMES = ("clearance", "cable_distance", "shear_stress", "coil_gap", "buckling")
#: A margin counts as met down to this fraction of its scale (rounding of the solve, not slack).
RTOL = 1e-9


@dataclass(frozen=True)
class Margins:
    """Per pose (K) the margin of each limit (module docstring), NaN where unsolved or unchecked."""
    clearance: np.ndarray
    cable_distance: np.ndarray
    shear_stress: np.ndarray
    coil_gap: np.ndarray
    buckling: np.ndarray
    stress: np.ndarray          # the largest wire shear stress itself, Pa
    scales: tuple               # per limit, what "small" means for its margin (m, m, Pa, m, 1)

    @functools.cached_property
    def fails(self) -> dict[str, np.ndarray]:
        """name -> bool per pose: the limit is checked and fails (rounding-level margins pass)."""
        out = {}
        for name, scale in zip(NAMES, self.scales):
            v = getattr(self, name)
            with np.errstate(invalid="ignore"):
                out[name] = v < -RTOL * scale
        return out

    @property
    def holds(self) -> np.ndarray:
        """Every checked limit holds (NaN margins: unchecked or no solution, decided elsewhere)."""
        bad = np.zeros(len(self.clearance), dtype=bool)
        for v in self.fails.values():
            bad |= v
        return ~bad

    def binding(self, k: int) -> list[str]:
        return [name for name, v in self.fails.items() if v[k]]

    def record(self, k: int) -> dict:
        """The JSON of pose k: {"margins": {...}, "binding": [...], "wire_shear_stress": tau}."""
        def clean(x):
            x = float(x)
            return None if math.isnan(x) else (x if math.isfinite(x) else None)
        return {"margins": {name: clean(getattr(self, name)[k]) for name in NAMES},
                "binding": self.binding(k), "wire_shear_stress": clean(self.stress[k])}


@dataclass(frozen=True)
class Poses:
    """Solved poses as `margins` reads them (statics.Solutions is one; forward statics builds this)."""
    model: str
    theta_s: np.ndarray
    theta_p: np.ndarray
    t0: np.ndarray
    s0: np.ndarray
    F1: np.ndarray
    F2: np.ndarray
    M: np.ndarray
    s_perp: np.ndarray
    twist: np.ndarray
    F_perp: np.ndarray
    M_perp: np.ndarray
    M_z: np.ndarray

    @property
    def success(self) -> np.ndarray:
        return np.isfinite(self.F2)

    def out_of_plane(self, name: str) -> np.ndarray:
        return getattr(self, name)

    def __len__(self) -> int:
        return len(self.theta_s)


def segment_distance(P0, P1, Q0, Q1):
    """Least distance between segments P0P1 and Q0Q1 (arrays ... x 3, broadcast), m."""
    return segment_closest(P0, P1, Q0, Q1)[0]


def segment_closest(P0, P1, Q0, Q1):
    """(distance, s, t): the least distance between segments P0P1 and Q0Q1 (arrays ... x 3,
    broadcast) and the closest points' parameters, P0 + s (P1 - P0) and Q0 + t (Q1 - Q0).

    The clamped closest-point method (Ericson, Real-Time Collision Detection, sec. 5.1.9).
    """
    d1, d2, r = P1 - P0, Q1 - Q0, P0 - Q0
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-14 * a * e, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = P0 + d1 * s[..., None] - Q0 - d2 * t[..., None]
    return np.sqrt(np.einsum("...i,...i", gap, gap)), s, t


def point_segment_distance(P, A, B):
    """Distance from points P to the segments AB (arrays ... x 3, broadcast), m."""
    AB = B - A
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.einsum("...i,...i", P - A, AB) / np.einsum("...i,...i", AB, AB), 0.0, 1.0)
    gap = P - A - t[..., None] * AB
    return np.sqrt(np.einsum("...i,...i", gap, gap))


def refined_min(f, axis=-1):
    """The least value of samples f of a smooth function at equal steps along `axis`: where the
    least sample is interior, the vertex of the parabola through it and its neighbours (its error
    falls as the step cubed); at an end, that sample."""
    f = np.moveaxis(np.asarray(f, dtype=float), axis, -1)
    f = np.where(np.isnan(f), np.inf, f)
    j0 = np.argmin(f, axis=-1)
    j = np.clip(j0, 1, f.shape[-1] - 2)
    lo, mid, hi = (np.take_along_axis(f, (j + o)[..., None], -1)[..., 0] for o in (-1, 0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):     # inf - inf where a pose is unsolved
        curv = hi - 2 * mid + lo
        vertex = mid - (hi - lo) ** 2 / (8 * curv)
    interior = (j0 == j) & (curv > 0) & np.isfinite(vertex)
    least = np.take_along_axis(f, j0[..., None], -1)[..., 0]
    return np.where(np.isinf(least), np.nan, np.where(interior, vertex, least))


def _frames(theta_s):
    cs, ss = np.cos(theta_s), np.sin(theta_s)
    z = np.zeros_like(cs)
    return (np.stack([cs, ss, z], -1), np.stack([-ss, cs, z], -1), np.stack([z, z, z + 1], -1))


def tip_wrench(sols):
    """F_tip, M_tip, p (K x 3 each, base frame) of solved poses (SPEC 5)."""
    e_s, om, e_z = _frames(np.asarray(sols.theta_s))
    col = lambda v: np.asarray(v, dtype=float)[:, None]
    F = col(sols.F1) * e_s + col(sols.out_of_plane("F_perp")) * om - col(sols.F2) * e_z
    M = col(sols.M) * om - col(sols.out_of_plane("M_perp")) * e_s + col(sols.out_of_plane("M_z")) * e_z
    p = col(sols.s0) * e_s + col(sols.out_of_plane("s_perp")) * om + col(sols.t0) * e_z
    return F, M, p


def _graph_centreline(sols, s, ds, sp, dsp, t):
    """Points and unit tangents (K x S+1 x 3) of the graph s(t) e_s + s_perp(t) omega + t e_z."""
    e_s, om, e_z = _frames(np.asarray(sols.theta_s))
    r = s[..., None] * e_s[:, None] + sp[..., None] * om[:, None] + t[..., None] * e_z[:, None]
    tan = ds[..., None] * e_s[:, None] + dsp[..., None] * om[:, None] + e_z[:, None]
    return r, tan / np.linalg.norm(tan, axis=-1, keepdims=True)


def _linear(mech, sols):
    t0 = np.asarray(sols.t0, dtype=float)[:, None]
    F2 = np.asarray(sols.F2, dtype=float)[:, None]
    beta = spring_model.rigidity(mech.spring, t0)
    t = t0 * np.linspace(0.0, 1.0, SAMPLES + 1)[None, :]
    col = lambda v: np.asarray(v, dtype=float)[:, None]
    s, ds = spring_model.linear_shape(t, col(sols.M), col(sols.F1), col(sols.s0), F2, beta, t0, np)
    sp, dsp = spring_model.linear_shape(t, col(sols.out_of_plane("M_perp")), col(sols.out_of_plane("F_perp")),
                                        col(sols.out_of_plane("s_perp")), F2, beta, t0, np)
    r, tan = _graph_centreline(sols, s, ds, sp, dsp, t)
    return r, tan, np.broadcast_to(t0 / mech.spring.free_length, t.shape)


def _elastica(mech, sols):
    """(18) from the base by RK4 in t, SAMPLES steps (its s'' is smooth on the solved branch)."""
    t0 = np.asarray(sols.t0, dtype=float)
    beta = spring_model.rigidity(mech.spring, t0)
    s0, F1, M, F2 = (np.asarray(v, dtype=float) for v in (sols.s0, sols.F1, sols.M, sols.F2))
    h = t0 / SAMPLES

    def f(t, y):
        m = M + F2 * (s0 - y[0]) + F1 * (t0 - t)
        return np.stack([y[1], m / beta * (1 + y[1] ** 2) ** 1.5])
    y = np.zeros((2, len(t0)))
    ys = [y]
    for j in range(SAMPLES):
        tj = j * h
        k1 = f(tj, y)
        k2 = f(tj + h / 2, y + h / 2 * k1)
        k3 = f(tj + h / 2, y + h / 2 * k2)
        k4 = f(tj + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ys.append(y)
    Y = np.stack(ys, axis=-1)                       # 2 x K x S+1
    t = t0[:, None] * np.linspace(0.0, 1.0, SAMPLES + 1)[None, :]
    zero = np.zeros_like(t)
    r, tan = _graph_centreline(sols, Y[0], Y[1], zero, zero, t)
    return r, tan, np.broadcast_to((t0 / mech.spring.free_length)[:, None], t.shape)


@functools.lru_cache(maxsize=8)
def _rod_states(spring, n: int) -> ca.Function:
    """w = [F_tip; M_tip; p] -> the rod's states (12 x n) at its n step ends."""
    w = ca.SX.sym("w", 9)
    _, _, ys = rod.integrate(spring, n, w[:3], w[3:6], w[6:])
    return ca.Function("rod_states", [w], [ys])


def rod_substeps(n: int) -> int:
    """Hermite points per RK4 step of an n-step rod: at least SAMPLES steps along the spine."""
    return max(1, -(-SAMPLES // n))


@functools.lru_cache(maxsize=8)
def hermite_matrices(n: int, q: int) -> tuple[np.ndarray, ...]:
    """(H0, H1, D0, D1, L), each (n + 1) x (n q + 1): the cubic Hermite interpolant of a curve
    known with its slope at n + 1 nodes a step h apart, at q points per step (and the last
    node): points r H0 + h r' H1, slopes r H0' / h + r' D1 (D0 = H0'), a linear interpolant L
    (rows: the nodes; the curve's components in columns of r, r')."""
    u = np.linspace(0.0, 1.0, q + 1)[:-1]
    weights = [(2 * u ** 3 - 3 * u ** 2 + 1, -2 * u ** 3 + 3 * u ** 2),        # r at either node
               (u ** 3 - 2 * u ** 2 + u, u ** 3 - u ** 2),                       # h r' at either node
               (6 * u ** 2 - 6 * u, -6 * u ** 2 + 6 * u),                         # slopes (over h)
               (3 * u ** 2 - 4 * u + 1, 3 * u ** 2 - 2 * u),
               (1 - u, u)]
    out = []
    for k, (left, right) in enumerate(weights):
        H = np.zeros((n + 1, n * q + 1))
        for j in range(n):
            H[j, j * q:(j + 1) * q] += left
            H[j + 1, j * q:(j + 1) * q] += right
        H[n, n * q] = 1.0 if k in (0, 3, 4) else 0.0           # the last node: r, r', lambda
        out.append(H)
    return tuple(out)


def _rod(mech, sols, F, M, p):
    n = mech.rod_nodes
    sp = mech.spring
    K = len(F)
    W = np.hstack([F, M, p]).T
    ys = np.array(_rod_states(sp, n).map(K)(W)).reshape(12, K, n)      # columns: pose-major
    y0 = np.concatenate([np.zeros(3), np.eye(3).ravel(order="F")])
    ys = np.concatenate([np.broadcast_to(y0[:, None, None], (12, K, 1)), ys], axis=2)
    r = np.moveaxis(ys[:3], 0, -1)                   # K x n+1 x 3
    axis = np.moveaxis(ys[9:12], 0, -1)              # Q e_z: the third column of vec(Q)
    lam = 1 + np.einsum("ki,kji->kj", F, axis) / (sp.rate * sp.free_length)
    dr = lam[..., None] * axis                       # dr/dsigma
    # Cubic Hermite between the nodes (sigma step l0/n).
    h = sp.free_length / n
    H0, H1, D0, D1, L = hermite_matrices(n, rod_substeps(n))
    along = lambda X, H: np.einsum("kni,nm->kmi", X, H)
    pts = along(r, H0) + h * along(dr, H1)
    d_all = along(r, D0) / h + along(dr, D1)
    return pts, d_all / np.linalg.norm(d_all, axis=-1, keepdims=True), lam @ L


def centreline(mech: Mechanism, sols, wrench=None):
    """Points r, unit tangents and the local compression lambda along each pose's spine.

    Returns (K x S x 3, K x S x 3, K x S) for the model of `sols`; NaN rows where unsolved.
    `wrench`: tip_wrench(sols) where the caller has it already (the rod integrates from it).
    """
    if sols.model == "rod":
        F, M, p = tip_wrench(sols) if wrench is None else wrench
        return _rod(mech, sols, np.nan_to_num(F), np.nan_to_num(M), np.nan_to_num(p))
    return (_elastica if sols.model == "elastica" else _linear)(mech, sols)


def anchors(mech: Mechanism, sols, p) -> tuple[np.ndarray, np.ndarray]:
    """Base and platform anchors of each pose's cables in the base frame (K x N x 3 each); p
    (K x 3) is each platform's origin (tip_wrench)."""
    A = mech.base_anchors().T
    B = mech.platform_anchors().T
    K = len(sols)
    R_fn = _rotation_function()
    ts, tp = np.asarray(sols.theta_s, dtype=float), np.asarray(sols.theta_p, dtype=float)
    psi = np.nan_to_num(np.asarray(sols.out_of_plane("twist"), dtype=float))
    R = np.array(R_fn.map(K)(ts, tp, psi)).reshape(3, K, 3).transpose(1, 0, 2)   # K x 3 x 3
    top = np.einsum("kij,nj->kni", R, B) + p[:, None, :]
    return np.broadcast_to(A[None], top.shape), top


@functools.lru_cache(maxsize=1)
def _rotation_function() -> ca.Function:
    """The model's own R = Rot(omega, theta_p) Rot(e_z, psi) (SPEC 5), as a Function to map."""
    from .general import platform_rotation
    ts, tp, psi = (ca.SX.sym(n) for n in ("ts", "tp", "psi"))
    return ca.Function("platform_rotation", [ts, tp, psi], [platform_rotation(ts, tp, psi)])


def wahl_factor(index):
    """K_w = (4C - 1) / (4C - 4) + 0.615 / C of the spring index C = D / d."""
    return (4 * index - 1) / (4 * index - 4) + 0.615 / index


def shear_stress(sp, axial, bending):
    """Largest wire shear stress, Pa, under the axial load (N) and bending moment (N m) (docstring)."""
    D, d = 2 * sp.coil_radius, sp.wire_diameter
    return wahl_factor(D / d) * (8 * np.abs(axial) * D + 16 * np.abs(bending)) / (math.pi * d ** 3)


def margins(mech: Mechanism, sols) -> Margins:
    """The limits' margins at every pose of `sols` (a statics.Solutions of `mech`)."""
    # Unsolved poses carry NaN through every step (and come out NaN): no warnings for them.
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return _margins(mech, sols)


def _margins(mech: Mechanism, sols) -> Margins:
    sp, lim = mech.spring, mech.limits
    scales = (sp.coil_radius, sp.coil_radius, sp.max_shear_stress or 1.0, sp.pitch, 1.0)
    if not len(sols):                  # CasADi has no map over no poses
        return Margins(*[np.zeros(0)] * 6, scales)
    ok = np.asarray(sols.success)
    F, M, p = wrench = tip_wrench(sols)
    r, tan, lam = centreline(mech, sols, wrench)
    # Internal moment and axial load along the spine; the bending part is across the tangent.
    m = M[:, None, :] + np.cross(p[:, None, :] - r, F[:, None, :])
    m_b = m - np.einsum("ksi,ksi->ks", m, tan)[..., None] * tan
    bend = np.linalg.norm(m_b, axis=-1)
    axial = -np.einsum("ki,ksi->ks", F, tan)
    tau = -refined_min(-shear_stress(sp, axial, bend))
    gap = refined_min(sp.pitch * (lam - sp.coil_radius * bend / sp.beta0) - sp.wire_diameter)

    A, B = anchors(mech, sols, p)                               # K x N x 3
    dist = refined_min(point_segment_distance(r[:, None], A[:, :, None], B[:, :, None]))   # K x N
    clearance = dist.min(axis=1) - (sp.coil_radius + sp.wire_diameter / 2) - lim.clearance
    n = A.shape[1]
    i, j = np.triu_indices(n, 1)
    pair = segment_distance(A[:, i], B[:, i], A[:, j], B[:, j]).min(axis=1) - lim.cable_diameter

    t0 = np.asarray(sols.t0, dtype=float)
    F2 = np.asarray(sols.F2, dtype=float)
    crit = 4 * math.pi ** 2 * spring_model.rigidity(sp, t0) / t0 ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        buck = np.where(F2 > 0, crit / F2 - lim.buckling_margin, np.inf)
    stress_margin = (np.full_like(tau, np.nan) if sp.max_shear_stress is None else sp.max_shear_stress - tau)
    nan = lambda v: np.where(ok, v, np.nan)
    return Margins(nan(clearance), nan(pair), nan(stress_margin), nan(gap), nan(buck), nan(tau), scales)


def worst(batches, n: int) -> Margins:
    """Per pose the least margin (and the largest stress) over Margins of the same n poses, each
    of length P * n (P payload points, pose fastest): NaN only where no batch has a number."""
    def stack(name):
        return np.vstack([np.asarray(getattr(m, name)).reshape(-1, n) for m in batches])
    least = [np.fmin.reduce(stack(name), axis=0) for name in NAMES]
    return Margins(*least, np.fmax.reduce(stack("stress"), axis=0), batches[0].scales)


def summary(m: Margins, equilibrium: np.ndarray) -> dict:
    """Counts of poses (with an equilibrium) failing each limit, and each limit's least margin."""
    fails = m.fails
    least = {}
    for name in NAMES:
        v = np.asarray(getattr(m, name))[equilibrium]
        v = v[~np.isnan(v)]
        least[name] = float(v.min()) if len(v) and np.isfinite(v.min()) else None
    return {"limit_failures": {name: int((fails[name] & equilibrium).sum()) for name in NAMES},
            "min_limit_margins": least,
            "binding_limits": [name for name in NAMES if (fails[name] & equilibrium).any()]}
