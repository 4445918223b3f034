"""Rigorous bounds of CasADi SX Functions over boxes: interval arithmetic and branch and bound.

`enclose` walks an SX Function's algorithm (its instruction list) with interval versions of the
operations, vectorised over many boxes with numpy. Every result is rounded outwards (np.nextafter
for the IEEE operations, which are correctly rounded; a few ulps for the library functions sin,
cos, tan, exp, log, pow, which are not), so the enclosure holds in exact real arithmetic of the
Function as written, floating-point constants included.

`prove` is a branch and bound over a box domain: each box is bounded by the better of the natural
interval extension and the mean-value form (the centre value plus the interval gradient times the
half-widths); boxes that do not yet meet the requirements are bisected, and the centre of every box
is evaluated, so a violated requirement is found as a point (a counterexample), not only suspected.

`certify_linear` applies it to the linear spine's closed form (model.py): the tensions, the
discriminant of (25) and s0 of the physical branch over (theta_s, theta_p, m, h).
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

# Library functions (sin, cos, tan, exp, log, pow) are not correctly rounded: glibc is within
# 1 ulp, numpy's SIMD (SVML) loops within 4; widen their results by twice that.
_LIB_ULPS = 8
# Beyond this |argument| the periodic functions are bounded by their range only (argument
# reduction and the period counting below are then not trusted).
_BIG = 1e6


# One ulp outwards, without np.nextafter (a scalar loop, 3x slower): |x| 2^-52 is exact and at
# least the spacing of the floats just below |x|, so x - |x| 2^-52 rounds to at most
# nextafter(x, -inf) (rounding is monotone); 5e-324 covers zero and the subnormals. An infinite
# bound on the wrong side becomes NaN (inf - inf), which enclose() widens to the whole line.
_ULP = 2.0 ** -52


def _down(x):
    return x - np.abs(x) * _ULP - 5e-324


def _up(x):
    return x + np.abs(x) * _ULP + 5e-324


def _down_lib(x):
    return x - _LIB_ULPS * np.abs(np.spacing(x)) - 5e-324


def _up_lib(x):
    return x + _LIB_ULPS * np.abs(np.spacing(x)) + 5e-324


def _nan_to_wide(lo, hi):
    """NaN bounds (inf - inf, 0 * inf) become the whole line: still an enclosure."""
    return np.where(np.isnan(lo), -np.inf, lo), np.where(np.isnan(hi), np.inf, hi)


def _corners(al, ah, bl, bh, op):
    """min and max of op over the four corners. A NaN corner (0 * inf, inf / inf) makes the
    bound NaN (np.minimum propagates it), which enclose() widens to the whole line at the end."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        p1, p2, p3, p4 = op(al, bl), op(al, bh), op(ah, bl), op(ah, bh)
    return np.minimum(np.minimum(p1, p2), np.minimum(p3, p4)), np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))


def _contains_point(lo, hi, offset, period):
    """Whether [lo, hi] may contain offset + k period for an integer k (conservative: yes when close)."""
    with np.errstate(invalid="ignore"):
        k1 = np.floor((hi - offset) / period + 1e-9)
        k0 = np.ceil((lo - offset) / period - 1e-9)
    return ~(k1 < k0)


def _periodic(lo, hi, fn, max_at, min_at):
    """Enclosure of sin or cos: the endpoint values, widened, and +-1 where an extremum is inside."""
    with np.errstate(invalid="ignore"):
        fl, fh = fn(lo), fn(hi)
    out_lo = _down_lib(np.minimum(fl, fh))
    out_hi = _up_lib(np.maximum(fl, fh))
    whole = ~((hi - lo) < 2 * math.pi) | ~(np.abs(lo) < _BIG) | ~(np.abs(hi) < _BIG)
    out_hi = np.where(whole | _contains_point(lo, hi, max_at, 2 * math.pi), 1.0, out_hi)
    out_lo = np.where(whole | _contains_point(lo, hi, min_at, 2 * math.pi), -1.0, out_lo)
    return np.maximum(out_lo, -1.0), np.minimum(out_hi, 1.0)


def _sq(lo, hi):
    with np.errstate(over="ignore"):
        l2, h2 = lo * lo, hi * hi
    out_lo = np.where(lo >= 0, _down(l2), np.where(hi <= 0, _down(h2), 0.0))
    out_hi = _up(np.maximum(l2, h2))
    return np.maximum(out_lo, 0.0), out_hi


def _div(al, ah, bl, bh):
    lo, hi = _corners(al, ah, bl, bh, np.divide)
    zero = (bl <= 0) & (bh >= 0)
    return np.where(zero, -np.inf, _down(lo)), np.where(zero, np.inf, _up(hi))


def _pow(al, ah, bl, bh):
    """x^y. A constant integer exponent on any base; otherwise a positive base (corners of a
    function monotone in each argument there)."""
    integer = (bl == bh) & (np.floor(bl) == bl) & (np.abs(bl) < 2 ** 31)
    with np.errstate(all="ignore"):
        pl, ph = np.power(al, bl), np.power(ah, bl)
        # An even power is smallest at 0 when the base straddles it; an odd one is monotone.
        even_across = integer & (np.mod(bl, 2) == 0) & (al <= 0) & (ah >= 0)
        lo_i = np.where(even_across, 0.0, np.minimum(pl, ph))
        hi_i = np.maximum(pl, ph)
        # A negative integer exponent with zero in the base: unbounded.
        pole = integer & (bl < 0) & (al <= 0) & (ah >= 0)
        c = np.stack([np.power(al, bl), np.power(al, bh), np.power(ah, bl), np.power(ah, bh)])
    lo_r, hi_r = _nan_to_wide(c.min(axis=0), c.max(axis=0))
    positive = al > 0
    lo = np.where(integer, lo_i, np.where(positive, lo_r, -np.inf))
    hi = np.where(integer, hi_i, np.where(positive, hi_r, np.inf))
    lo, hi = np.where(pole, -np.inf, lo), np.where(pole, np.inf, hi)
    return _nan_to_wide(_down_lib(lo), _up_lib(hi))


def _compare(al, ah, bl, bh, strict):
    """Interval of the 0/1 value of a < b (strict) or a <= b."""
    sure = (ah < bl) if strict else (ah <= bl)
    never = (al >= bh) if strict else (al > bh)
    return np.where(sure, 1.0, 0.0), np.where(never, 0.0, 1.0)


def _unary_table():
    return {
        ca.OP_NEG: lambda l, h: (-h, -l),
        ca.OP_TWICE: lambda l, h: (2 * l, 2 * h),
        ca.OP_SQ: _sq,
        ca.OP_SQRT: lambda l, h: (np.maximum(_down(np.sqrt(np.maximum(l, 0.0))), 0.0), _up(np.sqrt(h))),
        ca.OP_SIN: lambda l, h: _periodic(l, h, np.sin, math.pi / 2, -math.pi / 2),
        ca.OP_COS: lambda l, h: _periodic(l, h, np.cos, 0.0, math.pi),
        ca.OP_TAN: _tan,
        ca.OP_FABS: lambda l, h: (np.where(l >= 0, l, np.where(h <= 0, -h, 0.0)),
                                  np.where(l >= 0, h, np.where(h <= 0, -l, np.maximum(-l, h)))),
        ca.OP_SIGN: lambda l, h: (np.sign(l), np.sign(h)),
        ca.OP_EXP: lambda l, h: (np.maximum(_down_lib(np.exp(l)), 0.0), _up_lib(np.exp(h))),
        ca.OP_LOG: lambda l, h: (np.where(l > 0, _down_lib(np.log(np.maximum(l, 1e-323))), -np.inf),
                                 _up_lib(np.log(h))),
        ca.OP_INV: lambda l, h: _div(np.ones_like(l), np.ones_like(h), l, h),
        ca.OP_ASSIGN: lambda l, h: (l, h),
    }


def _tan(lo, hi):
    pole = _contains_point(lo, hi, math.pi / 2, math.pi) | ~((hi - lo) < math.pi) | ~(np.abs(lo) < _BIG) \
        | ~(np.abs(hi) < _BIG)
    with np.errstate(invalid="ignore"):
        tl, th = _down_lib(np.tan(lo)), _up_lib(np.tan(hi))
    return np.where(pole, -np.inf, tl), np.where(pole, np.inf, th)


def _mul(al, ah, bl, bh):
    lo, hi = _corners(al, ah, bl, bh, np.multiply)
    return _down(lo), _up(hi)


def _binary_table():
    return {
        ca.OP_ADD: lambda al, ah, bl, bh: (_down(al + bl), _up(ah + bh)),
        ca.OP_SUB: lambda al, ah, bl, bh: (_down(al - bh), _up(ah - bl)),
        ca.OP_MUL: _mul,
        ca.OP_DIV: _div,
        ca.OP_FMAX: lambda al, ah, bl, bh: (np.maximum(al, bl), np.maximum(ah, bh)),
        ca.OP_FMIN: lambda al, ah, bl, bh: (np.minimum(al, bl), np.minimum(ah, bh)),
        ca.OP_POW: _pow,
        ca.OP_CONSTPOW: _pow,
        ca.OP_LT: lambda al, ah, bl, bh: _compare(al, ah, bl, bh, True),
        ca.OP_LE: lambda al, ah, bl, bh: _compare(al, ah, bl, bh, False),
    }


_UNARY, _BINARY = _unary_table(), _binary_table()

#: Operations with a jump: the mean-value form does not hold on a box where the jump may lie.
_JUMPS = (ca.OP_SIGN, ca.OP_LT, ca.OP_LE)

_OP_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}


@functools.lru_cache(maxsize=64)
def _program(f: ca.Function):
    """The instruction list of an SX Function as plain tuples (read once per Function)."""
    if not f.is_a("SXFunction"):
        raise TypeError(f"{f.name()}: interval evaluation needs an SX Function (call expand())")
    prog = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        const = f.instruction_constant(k) if op == ca.OP_CONST else None
        fn = _UNARY.get(op) or _BINARY.get(op)
        if op not in (ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT) and fn is None:
            raise NotImplementedError(f"{f.name()}: no interval version of {_OP_NAMES.get(op, op)}")
        prog.append((op, fn, op in _UNARY, op in _JUMPS, tuple(f.instruction_input(k)),
                     tuple(f.instruction_output(k)), const))
    offsets = np.concatenate([[0], np.cumsum([f.nnz_out(i) for i in range(f.n_out())])])
    in_offsets = np.concatenate([[0], np.cumsum([f.nnz_in(i) for i in range(f.n_in())])])
    return tuple(prog), f.sz_w(), offsets, in_offsets


def enclose(f: ca.Function, lo: np.ndarray, hi: np.ndarray):
    """Interval enclosure of an SX Function over boxes.

    Parameters
    ----------
    f : casadi.Function
        An SX Function; its inputs' nonzeros, concatenated, are the box's coordinates.
    lo, hi : ndarray, B x n
        The boxes (B of them), n = total nonzeros of the inputs.

    Returns
    -------
    out_lo, out_hi : ndarray, B x m
        Bounds of every output nonzero (outputs concatenated), valid in exact arithmetic.
    smooth : ndarray of bool, B
        False where a discontinuous operation (sign, comparisons) may jump inside the box.
    """
    prog, n_work, offsets, in_offsets = _program(f)
    lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
    B = lo.shape[0]
    wl, wh = [None] * n_work, [None] * n_work
    out_lo, out_hi = np.empty((B, offsets[-1])), np.empty((B, offsets[-1]))
    smooth = np.ones(B, bool)
    # inf - inf in the outward rounding gives NaN (widened below); the largest floats round out to inf
    with np.errstate(invalid="ignore", over="ignore"):
        _walk(prog, lo, hi, wl, wh, out_lo, out_hi, smooth, offsets, in_offsets, B)
    # NaN propagates through every operation above (or widens it to its whole range): a NaN
    # bound, from inf - inf or 0 * inf anywhere upstream, means no information.
    out_lo, out_hi = _nan_to_wide(out_lo, out_hi)
    return out_lo, out_hi, smooth


def _walk(prog, lo, hi, wl, wh, out_lo, out_hi, smooth, offsets, in_offsets, B):
    """enclose()'s pass over the instructions, writing out_lo, out_hi and smooth."""
    for op, fn, unary, jump, ins, outs, const in prog:
        if op == ca.OP_CONST:
            wl[outs[0]] = wh[outs[0]] = np.full(B, const)
        elif op == ca.OP_INPUT:
            j = in_offsets[ins[0]] + ins[1]
            wl[outs[0]], wh[outs[0]] = lo[:, j], hi[:, j]
        elif op == ca.OP_OUTPUT:
            j = offsets[outs[0]] + outs[1]
            out_lo[:, j], out_hi[:, j] = wl[ins[0]], wh[ins[0]]
        elif unary:
            al, ah = wl[ins[0]], wh[ins[0]]
            wl[outs[0]], wh[outs[0]] = fn(al, ah)
            if jump:
                smooth &= ~((al <= 0) & (ah >= 0))
        else:
            rl, rh = fn(wl[ins[0]], wh[ins[0]], wl[ins[1]], wh[ins[1]])
            wl[outs[0]], wh[outs[0]] = rl, rh
            if jump:
                smooth &= ~((rl == 0) & (rh == 1))


def mean_value(f: ca.Function, jac: ca.Function, lo, hi):
    """The better of the natural and the mean-value enclosures of f (one vector input) over boxes.

    jac is the SX Function of df/dx (m x n, dense). The mean-value form f(c) + J(box) (box - c) is
    used only where f has no jump inside the box. Returns (out_lo, out_hi, J_lo, J_hi), J as B x m x n.
    """
    lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
    nat_lo, nat_hi, smooth = enclose(f, lo, hi)
    c = np.clip(0.5 * (lo + hi), lo, hi)              # the midpoint, rounded inside the box
    c_lo, c_hi, _ = enclose(f, c, c)
    J_lo, J_hi, _ = enclose(jac, lo, hi)
    m, n = f.nnz_out(), lo.shape[1]
    J_lo, J_hi = J_lo.reshape(-1, n, m).transpose(0, 2, 1), J_hi.reshape(-1, n, m).transpose(0, 2, 1)
    out_lo, out_hi = _mean_value_form(nat_lo, nat_hi, smooth, c_lo, c_hi, J_lo, J_hi, lo, hi, c)
    return out_lo, out_hi, J_lo, J_hi


def _mean_value_form(nat_lo, nat_hi, smooth, c_lo, c_hi, J_lo, J_hi, lo, hi, c):
    """f(c) + sum_j J_j (x_j - c_j), intersected with the natural enclosure (both hold)."""
    d_lo, d_hi = _down(lo - c), _up(hi - c)
    mv_lo, mv_hi = c_lo.copy(), c_hi.copy()
    for j in range(lo.shape[1]):
        pl, ph = _nan_to_wide(*_corners(J_lo[:, :, j], J_hi[:, :, j], d_lo[:, None, j], d_hi[:, None, j],
                                        np.multiply))
        flat = (d_lo[:, j] == 0) & (d_hi[:, j] == 0)   # a degenerate coordinate adds nothing
        pl = np.where(flat[:, None], 0.0, _down(pl))
        ph = np.where(flat[:, None], 0.0, _up(ph))
        mv_lo, mv_hi = _nan_to_wide(_down(mv_lo + pl), _up(mv_hi + ph))
    mv_lo = np.where(smooth[:, None], mv_lo, -np.inf)
    mv_hi = np.where(smooth[:, None], mv_hi, np.inf)
    return np.maximum(nat_lo, mv_lo), np.minimum(nat_hi, mv_hi)


@functools.lru_cache(maxsize=64)
def _jacobian(f: ca.Function) -> ca.Function:
    """The dense SX Jacobian Function of a one-input SX Function."""
    x = ca.SX.sym("x", f.nnz_in())
    return ca.Function(f"{f.name()}_jacobian", [x], [ca.densify(ca.jacobian(f(x), x))])


@dataclass(frozen=True)
class Proof:
    """The outcome of `prove`: requirements proven, or a counterexample, or the budget spent.

    lower/upper are proven bounds (exact arithmetic) of the objective outputs' min and max over the
    whole domain, whether or not the requirements were proven; `best_low`/`best_high` are the
    smallest and largest objective values seen at points (a gap of upper - best_high remains).
    """
    proved: bool
    boxes: int
    lower: float
    upper: float
    best_low: float
    best_high: float
    seconds: float
    counterexample: tuple | None = None    # (point, output index, value) violating a requirement
    reason: str = ""


def prove(f: ca.Function, lo, hi, req_lo, req_hi, objective, *, rtol=1e-6, max_boxes=200_000,
          max_seconds=30.0, tighten_boxes=20_000, tighten=("low", "high"), batch=4096) -> Proof:
    """Prove req_lo <= f(x) <= req_hi for every x in the box [lo, hi], by branch and bound.

    First the boxes that do not meet the requirements are bisected until every box does (proved),
    a box centre violates one (counterexample) or the budget is spent. Then, within
    `tighten_boxes` more, the boxes whose bound on the objective is more than rtol from the best
    point value are refined, which only tightens the reported bounds.

    Parameters
    ----------
    f : casadi.Function
        SX Function of one dense vector input of length n, outputs concatenated (m values).
    lo, hi : array, n
        The domain; a coordinate with lo == hi is held fixed.
    req_lo, req_hi : array, m
        The requirement on each output (-inf / inf for none).
    objective : sequence of int
        Outputs whose min and max over the domain are bounded (Proof.lower, Proof.upper).
    tighten : which of the objective's bounds ("low", "high") phase 2 refines.
    max_boxes, max_seconds : budget of the proof
        Boxes evaluated, wall time; when spent, proved is False with the reason.
    """
    t_start = time.perf_counter()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    req_lo, req_hi = np.asarray(req_lo, float), np.asarray(req_hi, float)
    obj = np.asarray(objective, int)
    jac = _jacobian(f)
    n, m = len(lo), f.nnz_out()
    scale = np.where(hi > lo, hi - lo, 1.0)
    best = [np.inf, -np.inf]
    count = [0]

    def evaluate(b_lo, b_hi):
        """Enclosures of a batch and of three points per box; a point proven to violate a
        requirement ends the search (a counterexample, itself rigorous).

        The points: each box's centre and the two corners the objective's gradient points to (up
        and down), so extremes on the domain's faces are approached as fast as interior ones."""
        count[0] += len(b_lo)
        B = len(b_lo)
        J_lo, J_hi, _ = enclose(jac, b_lo, b_hi)
        J_lo, J_hi = (v.reshape(B, n, m).transpose(0, 2, 1) for v in (J_lo, J_hi))
        centre = np.clip(0.5 * (b_lo + b_hi), b_lo, b_hi)
        rows = np.arange(B)
        # The outputs whose bounds matter most here: the objective's, by the natural enclosure.
        nat_lo, nat_hi, smooth = enclose(f, b_lo, b_hi)
        up_k, down_k = obj[np.argmax(nat_hi[:, obj], axis=1)], obj[np.argmin(nat_lo[:, obj], axis=1)]
        corners = []
        for k, sign in ((up_k, 1.0), (down_k, -1.0)):
            gl, gh = sign * J_lo[rows, k], sign * J_hi[rows, k]
            corners.append(np.where(np.minimum(gl, gh) > 0, b_hi, np.where(np.maximum(gl, gh) < 0, b_lo, centre)))
        pts = np.concatenate([centre, *corners])
        p_lo, p_hi, _ = enclose(f, pts, pts)
        e_lo, e_hi = _mean_value_form(nat_lo, nat_hi, smooth, p_lo[:B], p_hi[:B], J_lo, J_hi, b_lo, b_hi, centre)
        bad = (p_lo > req_hi) | (p_hi < req_lo)
        # Points where the objective provably reaches at least / at most these values.
        best[0] = min(best[0], float(p_hi[:, obj].min()))
        best[1] = max(best[1], float(p_lo[:, obj].max()))
        if bad.any():
            k, i = np.argwhere(bad)[0]
            value = float(np.array(f(pts[k])).ravel()[i])
            return e_lo, e_hi, J_lo, J_hi, (tuple(map(float, pts[k])), int(i), value)
        return e_lo, e_hi, J_lo, J_hi, None

    def bisect(b_lo, b_hi, e_lo, e_hi, J_lo, J_hi, relevant):
        # Along the side that moves the relevant outputs most, relative to their enclosure's width:
        # |J| times the box's width (else the widest side).
        Jmag = np.maximum(np.abs(J_lo), np.abs(J_hi))
        width = b_hi - b_lo
        with np.errstate(invalid="ignore", divide="ignore"):
            weight = np.where(relevant & np.isfinite(e_hi - e_lo), 1.0 / (e_hi - e_lo + 1e-300), 0.0)
            effect = np.max(np.where(np.isfinite(Jmag), Jmag, 1e300) * weight[:, :, None] * width[:, None, :], axis=1)
        effect = np.where(np.isfinite(effect).all(axis=1, keepdims=True) & (effect.max(axis=1, keepdims=True) > 0),
                          effect, width / scale)
        j = np.argmax(np.where(width > 0, effect, -1.0), axis=1)
        rows = np.arange(len(j))
        mid = 0.5 * (b_lo[rows, j] + b_hi[rows, j])
        left_hi, right_lo = b_hi.copy(), b_lo.copy()
        left_hi[rows, j] = mid
        right_lo[rows, j] = mid
        return np.concatenate([b_lo, right_lo]), np.concatenate([left_hi, b_hi])

    def result(proved, leaves, reason="", counterexample=None):
        lows = [float(e[:, obj].min()) for e, _ in leaves if len(e)]
        highs = [float(e[:, obj].max()) for _, e in leaves if len(e)]
        return Proof(proved, count[0], min(lows, default=np.nan), max(highs, default=np.nan), best[0], best[1],
                     round(time.perf_counter() - t_start, 3), counterexample, reason)

    # Phase 1: the requirements. Leaves keep their enclosures (lo, hi of every output).
    leaves, met_boxes = [], []
    open_lo, open_hi = lo[None, :], hi[None, :]
    while len(open_lo):
        if count[0] >= max_boxes or time.perf_counter() - t_start > max_seconds:
            # Open boxes still bound the extremes (rigorous, only looser): enclose them once more.
            for k in range(0, len(open_lo), batch):
                e_lo, e_hi, _, _ = mean_value(f, jac, open_lo[k:k + batch], open_hi[k:k + batch])
                leaves.append((e_lo, e_hi))
            return result(False, leaves, f"budget spent ({count[0]} boxes, {len(open_lo)} not proven)")
        b_lo, b_hi, open_lo, open_hi = open_lo[:batch], open_hi[:batch], open_lo[batch:], open_hi[batch:]
        e_lo, e_hi, J_lo, J_hi, bad = evaluate(b_lo, b_hi)
        if bad is not None:
            point_, i, value = bad
            return result(False, [], f"counterexample: output {i} = {value:.10g} at {list(point_)}", bad)
        met = np.all((e_lo >= req_lo) & (e_hi <= req_hi), axis=1)
        leaves.append((e_lo[met], e_hi[met]))
        met_boxes.append((b_lo[met], b_hi[met], e_lo[met], e_hi[met]))
        if (~met).any():
            u = ~met
            unmet = (e_lo[u] < req_lo) | (e_hi[u] > req_hi)
            s_lo, s_hi = bisect(b_lo[u], b_hi[u], e_lo[u], e_hi[u], J_lo[u], J_hi[u], unmet)
            open_lo, open_hi = np.concatenate([open_lo, s_lo]), np.concatenate([open_hi, s_hi])

    # Phase 2: tighten the objective's bounds (the proof stands whatever happens here).
    b_lo, b_hi, e_lo, e_hi = (np.concatenate(v) for v in zip(*met_boxes))
    is_objective = np.isin(np.arange(e_lo.shape[1]), obj)[None, :]
    spent = 0
    while True:
        tol_low, tol_high = rtol * max(1.0, abs(best[0])), rtol * max(1.0, abs(best[1]))
        gap_low = best[0] - e_lo[:, obj].min(axis=1) if "low" in tighten else np.full(len(e_lo), -np.inf)
        gap_high = e_hi[:, obj].max(axis=1) - best[1] if "high" in tighten else np.full(len(e_lo), -np.inf)
        loose = (gap_low > tol_low) | (gap_high > tol_high)
        if not loose.any() or spent >= tighten_boxes or time.perf_counter() - t_start > max_seconds:
            break
        # The loosest boxes first, a batch at a time.
        gap = np.maximum(gap_low, gap_high)
        pick = np.sort(np.flatnonzero(loose)[np.argsort(-gap[loose])][:batch // 2])
        keep = np.ones(len(b_lo), bool)
        keep[pick] = False
        J_lo, J_hi, _ = enclose(jac, b_lo[pick], b_hi[pick])
        J_lo, J_hi = (v.reshape(len(pick), n, m).transpose(0, 2, 1) for v in (J_lo, J_hi))
        s_lo, s_hi, parent = b_lo[pick], b_hi[pick], pick
        # Few loose boxes: split each several times at once (the batch's cost is mostly fixed).
        while True:
            rel = np.searchsorted(pick, parent) if len(parent) != len(pick) else np.arange(len(pick))
            s_lo, s_hi = bisect(s_lo, s_hi, e_lo[parent], e_hi[parent], J_lo[rel], J_hi[rel], is_objective)
            parent = np.concatenate([parent, parent])
            if 2 * len(s_lo) > batch:
                break
        n_lo, n_hi, _, _, bad = evaluate(s_lo, s_hi)
        spent += len(s_lo)
        if bad is not None:       # cannot happen for a proven requirement; kept as a guard
            raise AssertionError(f"a proven box holds a counterexample {bad}")
        # Each piece's enclosure is intersected with its parent's (both hold).
        n_lo, n_hi = np.maximum(n_lo, e_lo[parent]), np.minimum(n_hi, e_hi[parent])
        b_lo, b_hi = np.concatenate([b_lo[keep], s_lo]), np.concatenate([b_hi[keep], s_hi])
        e_lo, e_hi = np.concatenate([e_lo[keep], n_lo]), np.concatenate([e_hi[keep], n_hi])
    return result(True, [(e_lo, e_hi)])


# --- the linear spine's closed form ------------------------------------------------------------

#: Outputs of linear_function: T1..T4, the discriminant of (25), s0, T_sum.
TENSIONS, DISC, S0, TSUM = slice(0, 4), 4, 5, 6


@functools.lru_cache(maxsize=16)
def linear_function(mech, t0: float) -> ca.Function:
    """(theta_s, theta_p, m, h) -> (T1..T4, disc, s0, T_sum): the closed form of model.py as one SX
    Function at the config's radii and the given t0 (its constants folded in)."""
    from .model import build_model
    model = build_model(mech)
    z = ca.SX.sym("z", 4)
    a, b = mech.base_radius, mech.platform_radius
    s0, _, _, S, delta, disc = model.linear_inplane(z[1], t0, z[2], z[3], a, b)
    T, _ = model.tensions(z[0], z[1], t0, s0, S, delta, a, b)
    return ca.Function("linear_closed_form", [z], [ca.vertcat(T.T, disc, s0, ca.sum2(T))])


def clear_cache() -> None:
    """Forget the instruction lists, Jacobians and closed-form Functions built so far."""
    for cached in (_program, _jacobian, linear_function):
        cached.cache_clear()


def theta_p_floor(theta_p_max: float) -> float:
    """The smallest bend of the certified domains: 1e-6 rad (or half of a smaller theta_p_max). At
    theta_p = 0 the spring is straight and s0 = 0 exactly, which no enclosure can show to be >= 0."""
    return min(1e-6, theta_p_max / 2)


#: Budget of the workspace certificate (boxes evaluated, seconds).
CERTIFY_BOXES = 200_000
CERTIFY_SECONDS = 30.0


def _requirements(tension_min, tension_max, equilibrium):
    req_lo, req_hi = np.full(7, -np.inf), np.full(7, np.inf)
    if tension_min is not None:
        req_lo[TENSIONS] = tension_min
    if tension_max is not None:
        req_hi[TENSIONS] = tension_max
    if equilibrium:
        req_lo[DISC] = req_lo[S0] = 0.0
    return req_lo, req_hi


def certify_linear(mech, t0: float, theta_p_range: tuple[float, float], *, tension_min=None,
                   tension_max=None, equilibrium=True, rtol=1e-6, max_boxes=CERTIFY_BOXES,
                   max_seconds=CERTIFY_SECONDS) -> Proof:
    """Prove, on the linear spine, tension_min <= T_i <= tension_max (each side if given) and, with
    `equilibrium`, that the equilibrium exists (disc >= 0, s0 >= 0 on the physical branch) for every
    theta_s in [0, 2 pi], theta_p in theta_p_range and payload (m, h) in the config's payload box.
    Proof.lower / upper bound min_i T_i and max_i T_i there."""
    (m0, m1), (h0, h1) = mech.payload.mass, mech.payload.com_height
    req_lo, req_hi = _requirements(tension_min, tension_max, equilibrium)
    return prove(linear_function(mech, float(t0)), [0.0, theta_p_range[0], m0, h0],
                 [2 * math.pi, theta_p_range[1], m1, h1], req_lo, req_hi, range(4), rtol=rtol,
                 max_boxes=max_boxes, max_seconds=max_seconds)


def certify_measure_max(mech, measure: str, theta_p_range: tuple[float, float], *, rtol=1e-7,
                        max_boxes=CERTIFY_BOXES, max_seconds=CERTIFY_SECONDS,
                        tighten_boxes=100_000) -> Proof:
    """A proven upper bound (Proof.upper) of T_sum or T_max = max_i T_i over the workspace at the
    config's radii, t0 and nominal payload (linear spine), with the equilibrium proven to exist.

    The domain is theta_s in [0, pi/4], theta_p in theta_p_range: the mechanism is invariant under
    90-degree turns and theta_s -> -theta_s (which permute the cables, leaving T_sum and T_max
    unchanged), so that covers the circle, as it does for the design (design.py).
    """
    m, h = mech.payload.nominal
    req_lo, req_hi = _requirements(None, None, True)
    return prove(linear_function(mech, float(mech.t0)), [0.0, theta_p_range[0], m, h],
                 [math.pi / 4, theta_p_range[1], m, h], req_lo, req_hi,
                 [TSUM] if measure == "sum" else range(4), rtol=rtol, tighten=("high",),
                 max_boxes=max_boxes, max_seconds=max_seconds, tighten_boxes=tighten_boxes)
