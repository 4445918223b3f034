"""Compiled batch kernels: the model's Functions mapped over many poses, jit-compiled with gcc.

Why: a grid of 36,000 poses is cheap arithmetic; CasADi's virtual machine and the numpy <-> DM
conversions would cost more than the arithmetic itself. So the kernels are

* mapped with OpenMP over the batch (both cores), jit-compiled to C once per mechanism and size;
* called through `Function.buffer()` on numpy memory, with no conversion.

The trigonometry of theta_s and theta_p stays out of the inner loop (geometry accepts (cos, sin)
pairs), and s0, F1, M are evaluated once per theta_p (they do not depend on theta_s).
If the C compiler is missing, or NECKOPT_JIT=0, the same Functions run in CasADi's VM.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import sys
import warnings

import casadi as ca
import numpy as np

from . import geometry, spring
from .config import Limits, Mechanism, Payload
from .model import INPLANE, _balance, build_elastica, build_model

#: Keys (distinct theta_p, t0, m, h) per call of the in-plane kernel; batches are padded to it.
CHUNK = 20
_FLAGS = ["-O3", "-march=native", "-fopenmp"]


def jit_enabled() -> bool:
    return os.environ.get("NECKOPT_JIT", "1") != "0"


def _parallel() -> str:
    """OpenMP maps in compiled code; CasADi's own (VM) build has no OpenMP."""
    return "openmp" if jit_enabled() else "serial"


@contextlib.contextmanager
def quiet():
    """Silence CasADi's C++ stdout/stderr: its build has no OpenMP and says so when an OpenMP map
    is built, although the compiled code we generate from that map runs in parallel."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        # CasADi writes through Python's sys.stdout where it can, and through the fds otherwise.
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def parallel_map(f: ca.Function, n: int, name: str = "batch", reduce_in=(), reduce_out=()) -> ca.Function:
    """f mapped over n (OpenMP when compiled), the non-repeated inputs/outputs as CasADi's map."""
    with quiet():
        return f.map(name, _parallel(), n, list(reduce_in), list(reduce_out))


def compile_function(name: str, f: ca.Function) -> ca.Function:
    """f as a jit-compiled MX Function (OpenMP maps run in parallel), or f itself without gcc."""
    args = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    if not jit_enabled():
        return f
    opts = {"jit": True, "compiler": "shell", "jit_cleanup": True,
            "jit_options": {"flags": _FLAGS, "linker_flags": ["-fopenmp"], "verbose": False}}
    try:
        return ca.Function(name, args, f.call(args), f.name_in(), f.name_out(), opts)
    except RuntimeError as err:        # no compiler: stay correct, just slower
        warnings.warn(f"neckopt: jit compilation of {name} failed ({str(err).splitlines()[-1]}); "
                      "using CasADi's virtual machine")
        return f


class Batch:
    """Call a Function on numpy arrays through its buffer (no DM conversion)."""

    def __init__(self, f: ca.Function):
        self.f = f
        self.buffer, self.trigger = f.buffer()
        self.sizes = [f.nnz_out(i) for i in range(f.n_out())]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        keep = [np.ascontiguousarray(a, dtype=float).ravel() for a in args]
        for i, a in enumerate(keep):
            if a.size != self.f.nnz_in(i):
                raise ValueError(f"{self.f.name()}: input {i} has {a.size} values, expected {self.f.nnz_in(i)}")
            self.buffer.set_arg(i, memoryview(a))
        out = [np.empty(n) for n in self.sizes]
        for i, o in enumerate(out):
            self.buffer.set_res(i, memoryview(o))
        self.trigger()
        self._alive = (keep, out)     # the buffer points at these until the next call
        return out


def physics(mech: Mechanism) -> Mechanism:
    """The part of a config the kernels depend on (spring, gravity, t0, collocation); the rest
    (name, radii, payload, limits, bounds) set to fixed values, so variants share compiled code."""
    return dataclasses.replace(mech, name="", base_radius=0.0, platform_radius=0.0,
                               payload=Payload((0.0, 0.0), (0.0, 0.0)), theta_p_max=0.0, limits=Limits(0.0, None),
                               base_radius_bounds=(0.0, 0.0), platform_radius_bounds=(0.0, 0.0), source="")


def _pose_kernel(mech: Mechanism) -> ca.Function:
    """One pose from its in-plane solution: T[4], l[4] and max |six balance components|.

    Inputs: (cos, sin) of theta_s; theta_p with its (cos, sin); s0, F1, M, S, delta; t0, m, h, a, b.
    """
    cs, ss, tp, cp, sp, s0, F1, M, S, delta, t0, m, h, a, b = syms = [
        ca.SX.sym(n) for n in ("cos_s", "sin_s", "theta_p", "cos_p", "sin_p", "s0", "F1", "M", "S",
                               "delta", "t0", "m", "h", "a", "b")]
    V, _ = geometry.cable_vectors((cs, ss), (cp, sp), t0, s0, a, b)
    lengths = geometry.column_norms(V)
    Tprime = S + delta / 2 * geometry.anchor_cosines((cs, ss))
    F2 = spring.compression_load(mech.spring, t0)
    r = _balance((cs, ss), (cp, sp), t0, m, h, a, b, s0, F1, M, Tprime, mech.gravity, F2)
    return ca.Function("pose_kernel", syms, [Tprime * lengths, lengths, ca.mmax(ca.fabs(r))],
                       [s.name() for s in syms], ["T", "l", "r"])


def grid_kernel(mech: Mechanism, ns: int, np_: int) -> Batch:
    return _grid_kernel(physics(mech), ns, np_)


@functools.lru_cache(maxsize=64)
def _grid_kernel(mech: Mechanism, ns: int, np_: int) -> Batch:
    """T, l (4 per pose) and the balance residual on an ns x np_ tensor grid, theta_s fastest.

    Inputs: cos_s, sin_s [ns]; theta_p, cos_p, sin_p, s0, F1, M, S, delta [np_]; t0, m, h, a, b.
    """
    k = _pose_kernel(mech)
    inner = k.map("grid_row", "serial", ns, list(range(2, 15)), [])
    outer = parallel_map(inner, np_, "grid", [0, 1, 10, 11, 12, 13, 14])
    return Batch(compile_function(f"grid_{ns}x{np_}", outer))


def pose_kernel(mech: Mechanism, chunk: int) -> Batch:
    return _pose_batch(physics(mech), chunk)


@functools.lru_cache(maxsize=16)
def _pose_batch(mech: Mechanism, chunk: int) -> Batch:
    """The pose kernel over `chunk` arbitrary poses (every input per pose)."""
    k = _pose_kernel(mech)
    return Batch(compile_function(f"poses_{chunk}", parallel_map(k, chunk, "poses")))


def _inplane_outputs(mech: Mechanism, spine: str) -> ca.Function:
    """q[6] -> (s0, F1, M, S, delta, equation residual, spine residual) for one key."""
    q = ca.MX.sym("q", len(INPLANE))
    args = ca.vertsplit(q)
    if spine == "linear":
        model = build_model(mech)
        s0, F1, M, S, delta, disc = model.linear_inplane(*args)
        ends = ca.fabs(model.linear_spine(args[0], args[1], s0, F1, M))
        spine_r = ca.fmax(ends[0], ends[1] * args[1])
        eq = disc                      # < 0: no real root of (25), no equilibrium
    else:
        em = build_elastica(mech)
        s0, F1, M, S, delta, s, eq = em.inplane(*args)
        spine_r = em.offnode(args[0], args[1], s0, F1, M, s)
    return ca.Function(f"inplane_{spine}", [q], [ca.vertcat(s0, F1, M, S, delta, eq, spine_r)])


def inplane_kernel(mech: Mechanism, spine: str) -> Batch:
    return _inplane_batch(physics(mech), spine)


@functools.lru_cache(maxsize=16)
def _inplane_batch(mech: Mechanism, spine: str) -> Batch:
    """_inplane_outputs over CHUNK keys (6 x CHUNK in, 7 x CHUNK out), in parallel."""
    f = parallel_map(_inplane_outputs(mech, spine), CHUNK, "inplane")
    return Batch(compile_function(f"inplane_{spine}_{CHUNK}", f))


def inplane(mech: Mechanism, spine: str, keys: np.ndarray) -> np.ndarray:
    """keys (K x 6: theta_p, t0, m, h, a, b) -> K x 7 (s0, F1, M, S, delta, eq, spine residual)."""
    kernel = inplane_kernel(mech, spine)
    K = len(keys)
    out = np.empty((K, 7))
    for lo in range(0, K, CHUNK):
        block = keys[lo:lo + CHUNK]
        padded = np.vstack([block, np.repeat(block[-1:], CHUNK - len(block), axis=0)])
        out[lo:lo + CHUNK] = kernel(padded)[0].reshape(CHUNK, 7)[:len(block)]
    return out


def grid(mech: Mechanism, theta_s: np.ndarray, theta_p: np.ndarray, sol: np.ndarray,
         t0: float, m: float, h: float, a: float | None = None, b: float | None = None):
    """T, l (NP, NS, 4) and residual (NP, NS) from in-plane solutions sol (NP x >= 5)."""
    ns, np_ = len(theta_s), len(theta_p)
    a = mech.base_radius if a is None else a
    b = mech.platform_radius if b is None else b
    T, l, r = grid_kernel(mech, ns, np_)(
        np.cos(theta_s), np.sin(theta_s), theta_p, np.cos(theta_p), np.sin(theta_p),
        *sol[:, :5].T, t0, m, h, a, b)
    return T.reshape(np_, ns, 4), l.reshape(np_, ns, 4), r.reshape(np_, ns)


#: Batch sizes of the compiled pose kernel: small batches (searches, checks) use the small one.
POSE_CHUNKS = (64, 4096)


def poses(mech: Mechanism, theta_s, theta_p, t0, m, h, sol: np.ndarray, a=None, b=None):
    """T, l (N x 4) and residual (N) at arbitrary poses from per-pose in-plane solutions sol.

    a, b default to the mechanism's radii; arrays give each pose its own design.
    """
    n = len(theta_s)
    chunk = POSE_CHUNKS[0] if n <= POSE_CHUNKS[0] else POSE_CHUNKS[1]
    kernel = pose_kernel(mech, chunk)
    a = mech.base_radius if a is None else a
    b = mech.platform_radius if b is None else b
    cols = [np.cos(theta_s), np.sin(theta_s), theta_p, np.cos(theta_p), np.sin(theta_p),
            *sol[:, :5].T, *(np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in (t0, m, h, a, b))]
    T, l, r = np.empty((n, 4)), np.empty((n, 4)), np.empty(n)
    for lo in range(0, n, chunk):
        hi = min(lo + chunk, n)
        block = [np.resize(c[lo:hi], chunk) for c in cols]
        To, lo_, ro = kernel(*block)
        T[lo:hi], l[lo:hi], r[lo:hi] = (To.reshape(chunk, 4)[:hi - lo], lo_.reshape(chunk, 4)[:hi - lo],
                                        ro[:hi - lo])
    return T, l, r
