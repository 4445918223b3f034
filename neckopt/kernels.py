"""Compiled batch kernels: the model's Functions over many poses, compiled with the system gcc.

Why: a grid of 36,000 poses is cheap arithmetic; CasADi's virtual machine and the numpy <-> DM
conversions would cost more than the arithmetic itself. So

* the pose kernel (tensions, lengths, six-component residual from the in-plane solution) is
  generated to C by CasADi and called from OpenMP loops written here (PoseLoops), through ctypes
  on numpy memory;
* the in-plane solves (closed form, or the elastica's Newton) are a CasADi map over CHUNK bends,
  jit-compiled (OpenMP for the elastica) and called through `Function.buffer()` (Batch).

The trigonometry of theta_s and theta_p stays out of the inner loop (geometry accepts (cos, sin)
pairs), and s0, F1, M are evaluated once per theta_p (they do not depend on theta_s).
If the C compiler is missing, or NECKOPT_JIT=0, the same Functions run in CasADi's VM.
"""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import functools
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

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


def parallel_map(f: ca.Function, n: int) -> ca.Function:
    """f mapped over n, with OpenMP when compiled."""
    with quiet():
        return f.map(n, _parallel())


def compile_function(name: str, f: ca.Function) -> ca.Function:
    """f as a jit-compiled MX Function (OpenMP maps run in parallel), or f itself without gcc."""
    if not jit_enabled():
        return f
    args = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    opts = {"jit": True, "compiler": "shell", "jit_cleanup": True,
            "jit_name": "neckopt_jit",
            "jit_options": {"flags": _FLAGS, "linker_flags": ["-fopenmp"], "verbose": False,
                            "directory": tempfile.gettempdir() + os.sep}}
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


_LOOPS = r"""
#include <stddef.h>
#define N_ARG 15
#define N_RES 3
/* Below this many poses a thread team costs more than it saves. */
#define PARALLEL_MIN 4096
/* Each thread's own work memory and argument pointers for the kernel. */
#define KERNEL_MEMORY casadi_real w[W_SIZE]; casadi_int iw[IW_SIZE + 1]; \
  const casadi_real* arg[N_ARG + ARG_EXTRA]; casadi_real* res[N_RES + RES_EXTRA];

/* theta_s (cos, sin) varies along k, the theta_p inputs (8 of them) along j; the five scalars
   (t0, m, h, a, b) are fixed. Outputs: T[4], l[4], r per pose, theta_s fastest. */
void neckopt_grid(long long ns, long long np, const double* cs, const double* ss, const double* pp,
                  const double* sc, double* T, double* l, double* r) {
  long long j;
  #pragma omp parallel for schedule(static) if (ns * np >= PARALLEL_MIN)
  for (j = 0; j < np; ++j) {
    KERNEL_MEMORY
    long long k, i;
    for (i = 0; i < 8; ++i) arg[2 + i] = pp + 8 * j + i;
    for (i = 0; i < 5; ++i) arg[10 + i] = sc + i;
    for (k = 0; k < ns; ++k) {
      long long n = j * ns + k;
      arg[0] = cs + k; arg[1] = ss + k;
      res[0] = T + 4 * n; res[1] = l + 4 * n; res[2] = r + n;
      KERNEL(arg, res, iw, w, 0);
    }
  }
}

/* Arbitrary poses: every input given per pose (columns of `in`, n x 15, row-major). */
void neckopt_poses(long long n, const double* in, double* T, double* l, double* r) {
  long long k;
  #pragma omp parallel for schedule(static) if (n >= PARALLEL_MIN)
  for (k = 0; k < n; ++k) {
    KERNEL_MEMORY
    long long i;
    for (i = 0; i < N_ARG; ++i) arg[i] = in + N_ARG * k + i;
    res[0] = T + 4 * k; res[1] = l + 4 * k; res[2] = r + k;
    KERNEL(arg, res, iw, w, 0);
  }
}
"""


class PoseLoops:
    """The pose kernel generated to C by CasADi, called in OpenMP loops written here, compiled with
    gcc and called through ctypes on numpy memory: no copies of the per-theta_p inputs (which
    CasADi's map with non-repeated inputs makes) and no per-pose Python."""

    def __init__(self, kernel: ca.Function):
        d = tempfile.mkdtemp(prefix="neckopt_")
        name = "neckopt_pose"
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(ca.Function(name, kernel.sx_in(), kernel.call(kernel.sx_in())))
        cg.generate(d + os.sep)
        src = Path(d) / f"{name}.c"
        defs = (f"#define KERNEL {name}\n#define W_SIZE {max(kernel.sz_w(), 1)}\n#define IW_SIZE {kernel.sz_iw()}\n"
                f"#define ARG_EXTRA {kernel.sz_arg()}\n#define RES_EXTRA {kernel.sz_res()}\n")
        src.write_text(src.read_text() + defs + _LOOPS)
        lib = Path(d) / f"{name}.so"
        subprocess.run(["gcc", *_FLAGS, "-shared", "-fPIC", str(src), "-o", str(lib)], check=True,
                       capture_output=True)
        self.lib = ctypes.CDLL(str(lib))
        ptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        self.lib.neckopt_grid.argtypes = [ctypes.c_longlong, ctypes.c_longlong] + [ptr] * 7
        self.lib.neckopt_poses.argtypes = [ctypes.c_longlong] + [ptr] * 4
        shutil.rmtree(d, ignore_errors=True)     # the library stays mapped

    def grid(self, cs, ss, pp, sc):
        ns, np_ = len(cs), len(pp)
        T, l, r = np.empty((np_, ns, 4)), np.empty((np_, ns, 4)), np.empty((np_, ns))
        self.lib.neckopt_grid(ns, np_, *(np.ascontiguousarray(v, dtype=float) for v in (cs, ss, pp, sc)), T, l, r)
        return T, l, r

    def poses(self, columns):
        inp = np.ascontiguousarray(np.column_stack(columns), dtype=float)
        n = len(inp)
        T, l, r = np.empty((n, 4)), np.empty((n, 4)), np.empty(n)
        self.lib.neckopt_poses(n, inp, T, l, r)
        return T, l, r


class VMLoops:
    """The same interface in CasADi's virtual machine (no C compiler, or NECKOPT_JIT=0)."""

    def __init__(self, kernel: ca.Function):
        self.kernel = kernel

    def grid(self, cs, ss, pp, sc):
        ns, np_ = len(cs), len(pp)
        cols = [np.tile(cs, np_), np.tile(ss, np_)] + [np.repeat(pp[:, i], ns) for i in range(8)] + \
            [np.full(ns * np_, v) for v in sc]
        T, l, r = self.poses(cols)
        return T.reshape(np_, ns, 4), l.reshape(np_, ns, 4), r.reshape(np_, ns)

    def poses(self, columns):
        n = len(columns[0])
        out = self.kernel.map(n)(*(ca.DM(np.asarray(c, dtype=float)).T for c in columns))
        return np.array(out[0]).reshape(n, 4), np.array(out[1]).reshape(n, 4), np.array(out[2]).ravel()


def pose_loops(mech: Mechanism):
    return _pose_loops(physics(mech))


@functools.lru_cache(maxsize=16)
def _pose_loops(mech: Mechanism):
    kernel = _pose_kernel(mech)
    if jit_enabled():
        try:
            return PoseLoops(kernel)
        except (OSError, subprocess.CalledProcessError) as err:
            warnings.warn(f"neckopt: compiling the pose kernel failed ({err}); using CasADi's virtual machine")
    return VMLoops(kernel)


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
    # The closed form takes microseconds: a thread team would cost more than it saves.
    f = _inplane_outputs(mech, spine).map(CHUNK, "serial") if spine == "linear" else \
        parallel_map(_inplane_outputs(mech, spine), CHUNK)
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
    a = mech.base_radius if a is None else a
    b = mech.platform_radius if b is None else b
    pp = np.column_stack([theta_p, np.cos(theta_p), np.sin(theta_p), sol[:, :5]])
    return pose_loops(mech).grid(np.cos(theta_s), np.sin(theta_s), pp, np.array([t0, m, h, a, b], dtype=float))


def poses(mech: Mechanism, theta_s, theta_p, t0, m, h, sol: np.ndarray, a=None, b=None):
    """T, l (N x 4) and residual (N) at arbitrary poses from per-pose in-plane solutions sol.

    a, b default to the mechanism's radii; arrays give each pose its own design.
    """
    n = len(theta_s)
    a = mech.base_radius if a is None else a
    b = mech.platform_radius if b is None else b
    cols = [np.cos(theta_s), np.sin(theta_s), theta_p, np.cos(theta_p), np.sin(theta_p),
            *sol[:, :5].T, *(np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in (t0, m, h, a, b))]
    return pose_loops(mech).poses(cols)
