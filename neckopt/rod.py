"""The spine as an extensible Kirchhoff rod (SPEC 5, spine model `rod`), as CasADi expressions.

In the free arc length sigma in [0, l0], with the centreline r, the section frame Q and the body
curvature-twist u:

    r' = lambda Q e_z,   Q' = Q [u]x,   Q diag(beta0, beta0, C0) u = m(sigma),
    m(sigma) = M_tip + (p - r(sigma)) x F_tip,   lambda = 1 + F_tip . (Q e_z) / (K l0),

from r(0) = 0, Q(0) = I. The internal force is F_tip all along (the rod's weight is neglected, as
in the paper); its axial part compresses the coil through the spring rate K, so a straight spring
gives back t0 = lambda l0, F2 = K (l0 - t0) and the compressed rigidity beta0 lambda = beta0 t0/l0.

Integrated by the classical fourth-order Runge-Kutta rule in n equal steps (the rule's error
falls as n^-4; tests/test_rod.py measures it against scipy's DOP853): the whole integration is
one expression of the step Function, so the NLPs see exact derivatives of the discrete rod and
its conditions sit inside them as constraints, like the elastica's collocation.
"""
from __future__ import annotations

import functools

import casadi as ca

from .config import Spring

def _rhs(stiffness, F_tip, M_tip, p, r, Q):
    """(r', Q') at (r, Q); stiffness = (K l0, [beta0; beta0; C0]), numbers or expressions."""
    axial, rigidities = stiffness
    m = M_tip + ca.cross(p - r, F_tip)
    u = (Q.T @ m) / rigidities
    axis = Q[:, 2]
    lam = 1 + ca.dot(F_tip, axis) / axial
    return lam * axis, Q @ ca.skew(u)


def _step(y, F_tip, M_tip, p, stiffness, h):
    """The classical Runge-Kutta step of length h from y = [r; vec Q]."""
    def f(y_):
        dr, dQ = _rhs(stiffness, F_tip, M_tip, p, y_[:3], ca.reshape(y_[3:], 3, 3))
        return ca.vertcat(dr, ca.vec(dQ))
    k1 = f(y)
    k2 = f(y + h / 2 * k1)
    k3 = f(y + h / 2 * k2)
    k4 = f(y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@functools.lru_cache(maxsize=32)
def step_function(spring: Spring, n: int) -> ca.Function:
    """One Runge-Kutta step of length l0 / n: (y = [r; vec Q], w = [F_tip; M_tip; p]) -> y."""
    y = ca.SX.sym("y", 12)
    w = ca.SX.sym("w", 9)
    stiffness = (spring.rate * spring.free_length, ca.DM([spring.beta0, spring.beta0, spring.C0]))
    return ca.Function("rod_step", [y, w], [_step(y, w[:3], w[3:6], w[6:], stiffness, spring.free_length / n)],
                       ["y", "w"], ["y_next"])


@functools.lru_cache(maxsize=8)
def spring_step_function(n: int) -> ca.Function:
    """step_function with the spring as inputs (the co-design's): (y, w = [F_tip; M_tip; p; K;
    l0; beta0; C0]) -> y, the step l0 / n."""
    y = ca.SX.sym("y", 12)
    w = ca.SX.sym("w", 13)
    K, l0, beta0, C0 = ca.vertsplit(w[9:])
    return ca.Function("rod_spring_step", [y, w],
                       [_step(y, w[:3], w[3:6], w[6:9], (K * l0, ca.vertcat(beta0, beta0, C0)), l0 / n)],
                       ["y", "w"], ["y_next"])


def _accumulated(step: ca.Function, n: int, w):
    y0 = ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3)))
    ys = step.mapaccum(n)(y0, ca.repmat(w, 1, n))
    end = ys[:, -1]
    return end[:3], ca.reshape(end[3:], 3, 3), ys


def integrate(spring: Spring, n: int, F_tip, M_tip, p):
    """(r, Q) at sigma = l0 and the states at the n step ends (12 x n), from r(0) = 0, Q(0) = I.

    One step Function accumulated n times: the expression (and the generated code) holds one
    step, not n copies of it.
    """
    return _accumulated(step_function(spring, n), n, ca.vertcat(F_tip, M_tip, p))


def integrate_spring(n: int, F_tip, M_tip, p, spring):
    """integrate with the spring = (K, l0, beta0, C0) as expressions (the co-design's)."""
    return _accumulated(spring_step_function(n), n, ca.vertcat(F_tip, M_tip, p, spring))


def vee(S):
    """The axial vector of the skew part of S."""
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


def tip_conditions(spring: Spring, n: int, F_tip, M_tip, p, R):
    """r(l0) - p (m) and the rotation error vee(R^T Q(l0)) (rad): 6 x 1, zero at a solution."""
    r, Q, _ = integrate(spring, n, F_tip, M_tip, p)
    return ca.vertcat(r - p, vee(R.T @ Q))
