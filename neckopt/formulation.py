"""Cable tensions as expressions inside an NLP, for either spine model (the simultaneous approach).

The workspace and design problems optimise over poses, payloads or radii with the tensions in
the objective or constraints. With the linear spine the tensions are closed-form expressions.
With the elastica they are not: the in-plane unknowns zeta (s0, F1, M, S, delta and the collocated
profile, ElasticaModel) become NLP variables and the collocated (18) with the in-plane balance
become equality constraints, so IPOPT solves the spring and the optimisation together instead of
nesting a BVP solve in its loop.

Poses are grouped by their in-plane inputs (theta_p, t0, m, h, a, b): one block of zeta per
group, shared by every theta_s of the group (s0, F1 and M do not depend on theta_s).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .config import Mechanism
from .model import SPRING, build_elastica, check_paper_spine, build_model, parametric_function, spring_values


@dataclass(frozen=True)
class TensionBlock:
    """T (4 x K) in terms of the caller's symbols and, for the elastica, the extra variables."""
    T: ca.MX
    variables: ca.MX         # vec of zeta ((n+6) x G), empty for the linear spine
    equations: ca.MX         # = 0 (elastica), empty for the linear spine
    start: ca.Function       # group inputs Q (6 x G, numeric) -> initial values of `variables`


#: A linear-spine NLP may take the mechanism's physics as parameters instead of constants, so that
#: every spring and height of a sweep shares one compiled NLP: the SPRING numbers, then t0.
N_PHYSICS = len(SPRING) + 1


def physics_values(mech: Mechanism, t0: float | None = None) -> list[float]:
    """The N_PHYSICS parameter values of mech (t0 default: the config's)."""
    return [*spring_values(mech.spring), float(mech.t0 if t0 is None else t0)]


def physics_symbols(p) -> tuple:
    """(spring, t0) for tensions() from N_PHYSICS parameter symbols."""
    return p[:N_PHYSICS - 1], p[N_PHYSICS - 1]


def shared(mech: Mechanism) -> Mechanism:
    """mech without its physics (spring None, t0 0) and its name: the cache key of an NLP that
    takes physics_values as parameters (reading mech.spring there fails loudly)."""
    return mech.replace(name="", source="", spring=None, t0=0.0)


def _row(v, n):
    v = ca.MX(v) if not isinstance(v, ca.MX) else v
    return ca.repmat(v, 1, n) if v.numel() == 1 else ca.reshape(v, 1, n)


def tensions(mech: Mechanism, spine: str, ts, tp, m, h, a, b, group_of: np.ndarray | None = None,
             t0: float | None = None, spring=None) -> TensionBlock:
    """Tensions at K poses; tp, m, h per group (1 x G or scalars), ts per pose (1 x K), a, b scalars.

    group_of[k] is the group of pose k (default: one group per pose). `spring`: the linear spine's
    SPRING numbers (model.py) as the caller's symbols, so one NLP serves every spring (mech.spring
    is then not read); default: mech's spring, as constants.
    """
    check_paper_spine(spine, "formulation.tensions")
    if spring is not None and t0 is None:
        raise ValueError("formulation.tensions: a parametric spring needs its t0 too (shared() blanks mech.t0)")
    t0 = mech.t0 if t0 is None else t0
    ts = ca.MX(ts) if not isinstance(ts, ca.MX) else ts
    K = ts.numel()
    group_of = np.arange(K) if group_of is None else np.asarray(group_of, dtype=int)
    G = int(group_of.max()) + 1
    tp_g, m_g, h_g, a_g, b_g = (_row(v, G) for v in (tp, m, h, a, b))   # a, b: the same for all
    Q = ca.vertcat(tp_g, _row(t0, G), m_g, h_g, a_g, b_g)
    if spine == "linear" and spring is not None:
        extra = ca.vertsplit(spring)
        linear_inplane, tensions_fn = (parametric_function(k, mech.gravity) for k in ("linear_inplane", "tensions"))
    else:
        extra = []
        model = build_model(mech)
        linear_inplane, tensions_fn = model.linear_inplane, model.tensions
    if spine == "linear":
        s0, _, _, S, delta, _ = linear_inplane.map(G)(*ca.vertsplit(Q), *extra)
        Z = ca.MX(0, 1)
        eqs = ca.MX(0, 1)
        qn = ca.MX.sym("q", 6, G)
        start = ca.Function("no_start", [qn], [ca.DM(0, 1)])
    else:
        em = build_elastica(mech)
        Zm = ca.MX.sym("zeta", em.n + 6, G)
        Z = ca.vec(Zm)
        eqs = ca.vec(em.equations.map(G)(Zm, Q))
        z = Zm * ca.repmat(ca.DM(em.scale), 1, G)
        s0, S, delta = z[0, :], z[3, :], z[4, :]
        qn = ca.MX.sym("q", 6, G)
        start = ca.Function("zeta_start", [qn], [ca.vec(em.start.map(G)(qn))])
    idx = [int(g) for g in group_of]
    pick = (lambda row: row[:, idx]) if G > 1 else (lambda row: ca.repmat(row, 1, K))
    T, _ = tensions_fn.map(K)(ts, pick(tp_g), t0, pick(s0), pick(S), pick(delta), a, b, *extra)
    return TensionBlock(ca.reshape(T, 4, K), Z, eqs, start)


def group_inputs(mech: Mechanism, tp, m, h, a, b, t0: float | None = None) -> np.ndarray:
    """The numeric Q (6 x G) of groups, for TensionBlock.start."""
    t0 = mech.t0 if t0 is None else t0
    tp = np.atleast_1d(np.asarray(tp, dtype=float))
    G = len(tp)
    return np.vstack([np.broadcast_to(np.asarray(v, dtype=float), (G,)) for v in (tp, t0, m, h, a, b)])
