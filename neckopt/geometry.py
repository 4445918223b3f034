"""Kinematics of the neck (paper section 2): anchors, Rodrigues rotation, cable vectors.

Pure functions of CasADi expressions (SX, MX or DM alike). Frames and numbering as SPEC 1:
A1 = (0, a, 0), A2 = (-a, 0, 0), A3 = (0, -a, 0), A4 = (a, 0, 0); b_i likewise with radius b.

An angle may be passed as its (cos, sin) pair instead: the compiled grid kernels (kernels.py) take
the trigonometry out of their inner loop that way.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

#: Unit directions of anchors 1..4 (columns), base and platform alike.
DIRECTIONS = np.array([[0.0, -1.0, 0.0, 1.0],
                       [1.0, 0.0, -1.0, 0.0],
                       [0.0, 0.0, 0.0, 0.0]])


def trig(angle):
    """(cos, sin) of an angle, or the pair itself."""
    if isinstance(angle, tuple):
        return angle
    return ca.cos(angle), ca.sin(angle)


def bending_frame(theta_s):
    """(e_s, omega, e_z): bending direction, bending axis omega = (-sin, cos, 0), vertical."""
    c, s = trig(theta_s)
    return ca.vertcat(c, s, 0), ca.vertcat(-s, c, 0), ca.DM([0, 0, 1])


def rotation(theta_s, theta_p):
    """Platform orientation R = exp(hat(omega) theta_p) by Rodrigues' formula (paper section 2)."""
    _, omega, _ = bending_frame(theta_s)
    w = ca.skew(omega)
    c, s = trig(theta_p)
    return ca.DM.eye(3) + s * w + (1 - c) * (w @ w)


def anchor_cosines(theta_s):
    """c_i = e_s . (unit direction of anchor i): how far anchor i lies towards the bend."""
    c, s = trig(theta_s)
    return ca.horzcat(s, -c, -s, c)


def cable_vectors(theta_s, theta_p, t0, s0, a, b):
    """Cable vectors V_i = A_i - (R b_i + p) (3x4) and platform arms R b_i (3x4).

    Cable i's length is |V_i| and its unit direction (down the cable) u_i = V_i / l_i, so a
    tension T_i acts on the platform as T_i u_i = T'_i V_i with T'_i = T_i / l_i.
    """
    e_s, _, _ = bending_frame(theta_s)
    origin = s0 * e_s + ca.vertcat(0, 0, t0)
    arms = rotation(theta_s, theta_p) @ (b * DIRECTIONS)
    return a * DIRECTIONS - arms - ca.repmat(origin, 1, 4), arms


def column_norms(V):
    """Euclidean norm of each column, as a 1x4 row."""
    return ca.sqrt(ca.sum1(V * V))
