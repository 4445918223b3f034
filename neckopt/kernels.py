"""Compiled batch kernels: the model's Functions over many poses, compiled with the system gcc.

Why: a grid of 36,000 poses is cheap arithmetic; CasADi's virtual machine and the numpy <-> DM
conversions would cost more than the arithmetic itself. So the pose kernel (tensions, lengths,
six-component residual from the in-plane solution) and the in-plane solve of one key (closed
form, or the elastica's Newton) are generated to C by CasADi and called from OpenMP loops written
here, compiled through the disk cache (cache.py) and called through ctypes on numpy memory. Each
call keeps its work memory on its own stack, so one loaded kernel serves any number of threads.

The trigonometry of theta_s and theta_p stays out of the inner loop (geometry accepts (cos, sin)
pairs), and s0, F1, M are evaluated once per theta_p (they do not depend on theta_s). The grid's
pose loop is the pose kernel's CasADi instructions written one statement each into a loop gcc
vectorises across poses (simd_loop: the same operations in the same order, four poses at a time
with AVX2), and on the linear spine the in-plane solve of each row runs in the same C call
(linear_grid). On theta_s
grids that the paper's layout's symmetries map onto themselves (SPEC 4's, NS a multiple of 4) the
kernel evaluates one eighth of the poses and the quarter turn and the mirror give the rest
(grid_symmetry; tests/test_statics.py compares every pose with its direct evaluation).
The spring enters the linear kernels only as inputs (F2; the SPRING numbers), so every spring of
a sweep runs the same compiled code. If the C compiler is missing, or NECKOPT_JIT=0, the same
Functions run in CasADi's VM.
"""
from __future__ import annotations

import ctypes
import dataclasses
import functools
import math
import threading
import warnings

import casadi as ca
import numpy as np

from . import cache, geometry, spring
from .cache import jit_enabled  # noqa: F401  (re-exported: bench reports it)
from .config import Limits, Mechanism, Payload
from .model import INPLANE, SPRING, _balance, build_elastica, check_paper_spine, parametric_function, spring_values

#: Keys (distinct theta_p, t0, m, h) per call of the in-plane map in the VM; batches are padded to it.
CHUNK = 20
FLAGS = ("-O3", "-march=native", "-fopenmp")
#: For the large generated functions (the rod's Newton systems: derivatives through its
#: integration), -O1: gcc's -O3 takes minutes on them for little gain.
LARGE_FLAGS = ("-O1", "-march=native", "-fopenmp")
#: For the vectorised pose loops (simd_loop): without errno, gcc's sqrt is one instruction (the
#: same IEEE result) and vectorises.
SIMD_FLAGS = FLAGS + ("-fno-math-errno",)
#: Poses from which the pose loops run on a thread team (measured: 36,000 grid poses evaluated
#: take 0.57 ms on one thread and 0.35 ms on two; the 4,500 a symmetric grid of them evaluates,
#: 0.23 ms and 0.16 ms warm, but a team woken after a pause costs more than it saves).
POSE_PARALLEL_MIN = 16384

_MEMORY = r"""
#include <stddef.h>
/* Each thread's own work memory and argument pointers for the kernel. */
#define KERNEL_MEMORY casadi_real w[W_SIZE]; casadi_int iw[IW_SIZE + 1]; \
  const casadi_real* arg[N_ARG + ARG_EXTRA]; casadi_real* res[N_RES + RES_EXTRA];
"""


def _load(functions: dict, path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    for name, argtypes in functions.items():
        try:
            getattr(lib, name).argtypes = argtypes
        except AttributeError as err:       # a library that is not what its name says
            raise OSError(f"{path}: no {name}") from err
    return lib


#: CasADi's code-generation options and the macros the loops use: part of every kernel's key.
_CODEGEN = {"with_header": False}
_DEFS = ("#define KERNEL {name}\n#define N_ARG {n_in}\n#define N_RES {n_out}\n#define W_SIZE {sz_w}\n"
         "#define IW_SIZE {sz_iw}\n#define ARG_EXTRA {sz_arg}\n#define RES_EXTRA {sz_res}\n"
         "#define PARALLEL_MIN {parallel_min}\n")


#: A second Function in the same C (the linear in-plane solve beside the pose kernel): INPLANE
#: of one vector input of INPLANE_N_IN values, with its own work memory.
_INPLANE_DEFS = ("#define INPLANE {name}\n#define INPLANE_N_IN {nnz_in}\n#define INPLANE_MEMORY "
                 "casadi_real in_w[{sz_w}]; casadi_int in_iw[{sz_iw} + 1]; "
                 "const casadi_real* in_arg[{n_in} + {sz_arg}]; casadi_real* in_res[{n_out} + {sz_res}];\n")


def _compiled(kind: str, f: ca.Function, loops: str, parallel_min: int, functions: dict,
              flags: tuple = FLAGS, inplane: ca.Function | None = None) -> ctypes.CDLL:
    """f generated to C by CasADi with `loops` calling it (as KERNEL), and `inplane` beside it
    (as INPLANE, _INPLANE_DEFS), compiled through the cache.

    The loops run in parallel from `parallel_min` items on: below that a thread team costs more
    than it saves. The cache key is f serialised (with the templates and options the C is made
    of), so a warm cache loads the library without generating the C, which for a rootfinder
    means its derivatives' code.
    """
    def source() -> str:
        cg = ca.CodeGenerator(f"{f.name()}.c", _CODEGEN)
        cg.add(f)
        defs = _DEFS.format(name=f.name(), n_in=f.n_in(), n_out=f.n_out(), sz_w=max(f.sz_w(), 1),
                            sz_iw=f.sz_iw(), sz_arg=f.sz_arg(), sz_res=f.sz_res(), parallel_min=parallel_min)
        if inplane is not None:
            cg.add(inplane)
            defs += _INPLANE_DEFS.format(name=inplane.name(), nnz_in=inplane.nnz_in(0), n_in=inplane.n_in(),
                                         n_out=inplane.n_out(), sz_w=max(inplane.sz_w(), 1),
                                         sz_iw=inplane.sz_iw(), sz_arg=inplane.sz_arg(), sz_res=inplane.sz_res())
        return cg.dump() + defs + _MEMORY + loops
    spec = "\0".join([f.serialize(), repr(sorted(_CODEGEN.items())), _DEFS, str(parallel_min), _MEMORY, loops]
                     + ([] if inplane is None else [inplane.serialize(), _INPLANE_DEFS]))
    return cache.library_keyed(kind, spec, source, flags, functools.partial(_load, functions))


_PTR = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


class _OptionalPtr:
    """A _PTR argument that may be None (NULL: CasADi's generated code skips a NULL output)."""
    @classmethod
    def from_param(cls, v):
        return None if v is None else _PTR.from_param(v)


def physics(mech: Mechanism) -> Mechanism:
    """The part of a config the kernels depend on (spring, gravity, t0, collocation); the rest
    (name, radii, payload, limits, bounds) set to fixed values, so variants share compiled code."""
    return dataclasses.replace(mech, name="", base_radius=0.0, platform_radius=0.0,
                               payload=Payload((0.0, 0.0), (0.0, 0.0)), theta_p_max=0.0, limits=Limits(0.0, None),
                               base_radius_bounds=(0.0, 0.0), platform_radius_bounds=(0.0, 0.0),
                               spring_bounds=(), source="")


def _pose_kernel(gravity: float) -> ca.Function:
    """One pose from its in-plane solution: T[4], l[4] and max |six balance components|.

    Inputs: (cos, sin) of theta_s; theta_p with its (cos, sin); s0, F1, M, S, delta; t0, m, h, a, b;
    the spring's compression F2 (17) at t0. The spring enters only through F2, so one compiled
    kernel serves every spring (a sweep over springs loads it once).
    """
    cs, ss, tp, cp, sp, s0, F1, M, S, delta, t0, m, h, a, b, F2 = syms = [
        ca.SX.sym(n) for n in ("cos_s", "sin_s", "theta_p", "cos_p", "sin_p", "s0", "F1", "M", "S",
                               "delta", "t0", "m", "h", "a", "b", "F2")]
    V, _ = geometry.cable_vectors((cs, ss), (cp, sp), t0, s0, a, b)
    lengths = geometry.column_norms(V)
    Tprime = S + delta / 2 * geometry.anchor_cosines((cs, ss))
    r = _balance((cs, ss), (cp, sp), t0, m, h, a, b, s0, F1, M, Tprime, gravity, F2)
    return ca.Function("pose_kernel", syms, [Tprime * lengths, lengths, ca.mmax(ca.fabs(r))],
                       [s.name() for s in syms], ["T", "l", "r"])


_POSE_LOOPS = r"""
#include <math.h>

/* What the caller checks of a theta_p row: its largest residual, or NaN when a residual or a
   tension of the row is not finite. */
static double row_worst(double worst, const double* T, double r) {
  int i, finite = isfinite(r);
  for (i = 0; i < 4; ++i) finite = finite && isfinite(T[i]);
  if (!finite || isnan(worst)) return NAN;
  return r > worst ? r : worst;
}

/* A row whose in-plane numbers are not finite has no worst residual either: the residual's max
   abs skips NaN (CasADi's fmax). */
static double row_inputs_worst(double worst, const double* pp) {
  int i;
  for (i = 0; i < 8; ++i) if (!isfinite(pp[i])) return NAN;
  return worst;
}

#define POSE_INPUTS(cs, ss, pp, sc) cs, ss, pp, pp + 1, pp + 2, pp + 3, pp + 4, pp + 5, pp + 6, pp + 7, \
  sc, sc + 1, sc + 2, sc + 3, sc + 4, sc + 5

/* Poses k < n of one theta_p row: theta_s (cos, sin) varies along k, the row's 8 inputs pp and
   the six scalars sc (t0, m, h, a, b, F2) are fixed; T[4], l[4] (unless NULL), r from the row's
   start, by the vectorised kernel (pose_row_l, pose_row: simd_loop). */
static void pose_row_any(long long n, const double* cs, const double* ss, const double* pp, const double* sc,
                         double* T, double* l, double* r) {
  if (l) pose_row_l(n, POSE_INPUTS(cs, ss, pp, sc), T, l, r);
  else pose_row(n, POSE_INPUTS(cs, ss, pp, sc), T, r);
}

/* The ns poses of a row; returns the row's worst (row_worst, row_inputs_worst). */
static double full_row(long long ns, const double* cs, const double* ss, const double* pp, const double* sc,
                       double* T, double* l, double* r) {
  long long k;
  double w_j = 0;
  pose_row_any(ns, cs, ss, pp, sc, T, l, r);
  for (k = 0; k < ns; ++k) w_j = row_worst(w_j, T + 4 * k, r[k]);
  return row_inputs_worst(w_j, pp);
}

/* The same row over 4 nq angles theta_s that a quarter turn maps onto themselves (theta_s[k + nq]
   = theta_s[k] + pi/2): the kernel runs on the first nq, and the paper's layout, invariant under a
   quarter turn about z, gives the rest. At theta_s + t pi/2 cable (i + t) mod 4 takes cable i's
   tension and length; the six residual components turn with the pose (x, y -> -y, x), so their
   max abs is the same. With `mirror` (theta_s[0] = 0 and theta_s[nq - k] = pi/2 - theta_s[k]) the
   layout's mirror image in the 45 deg plane, which reverses the cables' order, gives the second
   half of the first quarter too (k > nq / 2; the residual's components change sign, not size).
   `cs`, `ss` hold the first nq angles; a row's worst is that of the poses evaluated, which the
   others copy. */
static double quarter_row(long long nq, const double* cs, const double* ss, const double* pp, const double* sc,
                          double* T, double* l, double* r, long long mirror) {
  long long k, i, t, n_eval = mirror && nq / 2 + 1 < nq ? nq / 2 + 1 : nq;
  double w_j = 0;
  pose_row_any(n_eval, cs, ss, pp, sc, T, l, r);
  for (k = 0; k < nq; ++k) {
    if (k >= n_eval) {
      long long src = nq - k;
      for (i = 0; i < 4; ++i) T[4 * k + i] = T[4 * src + 3 - i];
      if (l) for (i = 0; i < 4; ++i) l[4 * k + i] = l[4 * src + 3 - i];
      r[k] = r[src];
    } else {
      w_j = row_worst(w_j, T + 4 * k, r[k]);
    }
    for (t = 1; t < 4; ++t) {
      long long m = k + t * nq;
      for (i = 0; i < 4; ++i) T[4 * m + (i + t) % 4] = T[4 * k + i];
      if (l) for (i = 0; i < 4; ++i) l[4 * m + (i + t) % 4] = l[4 * k + i];
      r[m] = r[k];
    }
  }
  return row_inputs_worst(w_j, pp);
}

/* One row with the grid's symmetry (grid_symmetry: 0 none, 1 the quarter turn, 2 with the mirror). */
static double grid_row(long long ns, const double* cs, const double* ss, const double* pp, const double* sc,
                       double* T, double* l, double* r, long long symmetry) {
  return symmetry ? quarter_row(ns / 4, cs, ss, pp, sc, T, l, r, symmetry == 2) : full_row(ns, cs, ss, pp, sc, T, l, r);
}

/* Poses the kernel evaluates on a grid with `symmetry` (one in 4 or 8 of them with symmetry): the
   vectorised kernel takes ~15 ns a pose, so a thread team, whose start after a pause costs
   ~0.1 ms, pays only on large grids. */
static long long evaluated(long long ns, long long np, long long symmetry) {
  return ns * np / (symmetry == 2 ? 8 : symmetry == 1 ? 4 : 1);
}

/* The grid: the theta_p inputs (8 of them) of row j at pp + 8 j. Outputs T[4], l[4], r per pose,
   theta_s fastest, and each row's worst. symmetry (grid_symmetry): 0 none; 1 the quarter turn (the
   kernel runs on the first ns / 4 angles of cs, ss); 2 with the mirror. */
void neckopt_grid(long long ns, long long np, const double* cs, const double* ss, const double* pp,
                  const double* sc, double* T, double* l, double* r, double* worst, long long symmetry) {
  long long j;
  #pragma omp parallel for schedule(static) if (evaluated(ns, np, symmetry) >= PARALLEL_MIN)
  for (j = 0; j < np; ++j) {
    long long n = j * ns;
    worst[j] = grid_row(ns, cs, ss, pp + 8 * j, sc, T + 4 * n, l ? l + 4 * n : 0, r + n, symmetry);
  }
}

/* The linear spine's grid in one call: each row's in-plane closed form (INPLANE: key = theta_p
   and q, 7 numbers into sol + 7 j), then its poses as neckopt_grid's. tpc: (theta_p, cos, sin)
   per row; q: t0, m, h, a, b and the spring's numbers (the in-plane key after theta_p); F2. */
void neckopt_linear_grid(long long ns, long long np, const double* cs, const double* ss, const double* tpc,
                         const double* q, double F2, double* sol, double* T, double* l, double* r,
                         double* worst, long long symmetry) {
  long long j;
  #pragma omp parallel for schedule(static) if (evaluated(ns, np, symmetry) >= PARALLEL_MIN)
  for (j = 0; j < np; ++j) {
    INPLANE_MEMORY
    long long i, n = j * ns;
    double key[INPLANE_N_IN], pp[8], sc[6];
    key[0] = tpc[3 * j];
    for (i = 1; i < INPLANE_N_IN; ++i) key[i] = q[i - 1];
    in_arg[0] = key; in_res[0] = sol + 7 * j;
    INPLANE(in_arg, in_res, in_iw, in_w, 0);
    for (i = 0; i < 3; ++i) pp[i] = tpc[3 * j + i];
    for (i = 0; i < 5; ++i) pp[3 + i] = sol[7 * j + i];
    for (i = 0; i < 5; ++i) sc[i] = q[i];
    sc[5] = F2;
    worst[j] = grid_row(ns, cs, ss, pp, sc, T + 4 * n, l ? l + 4 * n : 0, r + n, symmetry);
  }
}

/* Arbitrary poses: every input given per pose (`in` is 16 x n, row-major: one input per row), by
   CasADi's function pose by pose, ~5x the vectorised loop's time a pose: a thread team pays from
   fewer poses on. */
#define POSES_PARALLEL_MIN 4096
void neckopt_poses(long long n, const double* in, double* T, double* l, double* r) {
  long long k;
  #pragma omp parallel for schedule(static) if (n >= POSES_PARALLEL_MIN)
  for (k = 0; k < n; ++k) {
    KERNEL_MEMORY
    long long i;
    for (i = 0; i < N_ARG; ++i) arg[i] = in + n * i + k;
    res[0] = T + 4 * k; res[1] = l + 4 * k; res[2] = r + k;
    KERNEL(arg, res, iw, w, 0);
  }
}
"""


#: C of CasADi's scalar operations, as its own code generation writes them (casadi_sq is x*x,
#: casadi_fmax is C99's fmax: NECKOPT_FMAX keeps fmax's NaN rule in a form gcc vectorises).
_C_OPS = {ca.OP_ADD: "({0}+{1})", ca.OP_SUB: "({0}-{1})", ca.OP_MUL: "({0}*{1})", ca.OP_DIV: "({0}/{1})",
          ca.OP_NEG: "(-{0})", ca.OP_SQ: "({0}*{0})", ca.OP_TWICE: "(2.*{0})", ca.OP_SQRT: "sqrt({0})",
          ca.OP_FABS: "fabs({0})", ca.OP_FMAX: "NECKOPT_FMAX({0},{1})", ca.OP_ASSIGN: "{0}"}
_SIMD_PRELUDE = "#define NECKOPT_FMAX(x, y) (((x) > (y) || (y) != (y)) ? (x) : (y))\n"


def simd_loop(f: ca.Function, name: str, per_item: tuple, stores: dict) -> str:
    """A C loop over items k that gcc vectorises (`omp simd`): f's instructions, one statement
    each and in CasADi's order, inlined in the loop body.

    f is an SX Function of scalar inputs; `per_item` the inputs that vary along k (read as
    `in{i}[k]`), the others fixed (`in{i}[0]`); `stores` maps an output to a C format of where
    nonzero {j} of item k goes (outputs not in it are not stored). The function is
    `static void name(long long n, const double* in0, ..., double* out{o} ...)` over the outputs
    in `stores`. Raises CompileError on an operation it does not translate.
    """
    ins = ", ".join(f"const double* restrict in{i}" for i in range(f.n_in()))
    outs = ", ".join(f"double* restrict out{o}" for o in sorted(stores))
    fixed = "".join(f"  const double x{i} = in{i}[0];\n" for i in range(f.n_in()) if i not in per_item)
    body = []
    for k in range(f.n_instructions()):
        op, arg, out = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            src = f"in{arg[0]}[k]" if arg[0] in per_item else f"x{arg[0]}"
            if f.nnz_in(arg[0]) != 1:
                raise cache.CompileError(f"simd_loop({f.name()}): input {arg[0]} is not a scalar")
            body.append(f"w{out[0]} = {src};")
        elif op == ca.OP_OUTPUT:
            if out[0] in stores:
                body.append(stores[out[0]].format(j=out[1]).replace("$", f"w{arg[0]}"))
        elif op == ca.OP_CONST:
            c = f.instruction_constant(k)
            if not math.isfinite(c):
                raise cache.CompileError(f"simd_loop({f.name()}): constant {c}")
            body.append(f"w{out[0]} = {float(c).hex()};")
        elif op in _C_OPS:
            body.append(f"w{out[0]} = " + _C_OPS[op].format(*(f"w{a}" for a in arg)) + ";")
        else:
            raise cache.CompileError(f"simd_loop({f.name()}): operation {op} not translated")
    work = ", ".join(f"w{i}" for i in range(max(f.sz_w(), 1)))
    return (f"static void {name}(long long n, {ins}, {outs}) {{\n{fixed}  long long k;\n"
            f"  #pragma omp simd\n  for (k = 0; k < n; ++k) {{\n    double {work};\n    "
            + "\n    ".join(body) + "\n  }\n}\n")


def call_loop(f: ca.Function, name: str, per_item: tuple, outs: tuple) -> str:
    """simd_loop's function (same name and arguments: the outputs `outs`, each item's values
    contiguous) calling f's generated C (KERNEL) item by item: where simd_loop cannot translate f."""
    ins = ", ".join(f"const double* in{i}" for i in range(f.n_in()))
    args = "".join(f"    arg[{i}] = in{i}" + (" + k" if i in per_item else "") + ";\n" for i in range(f.n_in()))
    res = "".join(f"    res[{o}] = " + (f"out{o} + {f.nnz_out(o)} * k" if o in outs else "0") + ";\n"
                  for o in range(f.n_out()))
    return (f"static void {name}(long long n, {ins}, " + ", ".join(f"double* out{o}" for o in outs)
            + ") {\n  KERNEL_MEMORY\n  long long k;\n  for (k = 0; k < n; ++k) {\n" + args + res
            + "    KERNEL(arg, res, iw, w, 0);\n  }\n}\n")


class PoseLoops:
    """The pose kernel in C loops: no copies of the per-theta_p inputs (which CasADi's map with
    non-repeated inputs makes) and no per-pose Python; beside it the linear spine's in-plane
    solve, so a linear grid is one call (linear_grid)."""

    def __init__(self, kernel: ca.Function, inplane: ca.Function):
        grid = [ctypes.c_longlong, ctypes.c_longlong] + [_PTR] * 4 + [_PTR, _OptionalPtr, _PTR, _PTR, ctypes.c_longlong]
        rows = (("pose_row_l", (0, 1, 2)), ("pose_row", (0, 2)))
        try:
            loops = _SIMD_PRELUDE + "".join(
                simd_loop(kernel, name, (0, 1), {o: f"out{o}[4 * k + {{j}}] = $;" if o < 2 else "out2[k] = $;"
                                                 for o in outs}) for name, outs in rows)
        except cache.CompileError as err:
            # CasADi's own C, pose by pose: slower, still compiled
            warnings.warn(f"neckopt: {err}; the pose loops call the kernel pose by pose", RuntimeWarning, stacklevel=2)
            loops = "".join(call_loop(kernel, name, (0, 1), outs) for name, outs in rows)
        loops += _POSE_LOOPS
        self.lib = _compiled("pose", kernel, loops, POSE_PARALLEL_MIN, {
            "neckopt_grid": grid,
            "neckopt_linear_grid": [ctypes.c_longlong, ctypes.c_longlong] + [_PTR] * 4 + [ctypes.c_double, _PTR]
            + grid[6:],
            "neckopt_poses": [ctypes.c_longlong] + [_PTR] * 4}, SIMD_FLAGS, inplane=inplane)

    def grid(self, cs, ss, pp, sc, symmetry: int = 0, lengths: bool = True):
        """symmetry (see grid_symmetry): 1, the 4 nq angles of cs, ss are closed under the quarter
        turn (only their first nq are evaluated); 2, also under the mirror of the first quarter.

        Returns T, l (NP, NS, 4; None without `lengths`), r (NP, NS) and each theta_p row's worst:
        its largest r, NaN where a residual or a tension of the row, or one of its inputs pp, is
        not finite (CasADi's max abs skips NaN)."""
        ns, np_ = len(cs), len(pp)
        T, l, r, worst = _grid_outputs(ns, np_, lengths)
        args = [np.ascontiguousarray(v, dtype=float) for v in (cs, ss, pp, sc)]
        self.lib.neckopt_grid(ns, np_, *args, T, l, r, worst, symmetry)
        return T, l, r, worst

    def linear_grid(self, cs, ss, tpc, q, F2, symmetry: int = 0, lengths: bool = True):
        """The linear spine's in-plane solve of each row (tpc: theta_p, cos, sin per row; q: the key
        after theta_p, INPLANE[1:] and the SPRING numbers) and its poses (grid) in one call:
        sol (NP x 7, as inplane), T, l, r, worst."""
        ns, np_ = len(cs), len(tpc)
        T, l, r, worst = _grid_outputs(ns, np_, lengths)
        sol = np.empty((np_, 7))
        # (the inputs are linear_grid's own contiguous arrays; the argument types check that)
        self.lib.neckopt_linear_grid(ns, np_, cs, ss, tpc, q, F2, sol, T, l, r, worst, symmetry)
        return sol, T, l, r, worst

    def poses(self, columns):
        # One input per row: each row is one contiguous copy (column_stack's strided writes cost
        # as much as the kernel itself), and a scalar input is a fill.
        n = len(columns[0])
        inp = np.empty((len(columns), n))
        for row, c in zip(inp, columns):
            row[:] = c
        T, l, r = np.empty((n, 4)), np.empty((n, 4)), np.empty(n)
        self.lib.neckopt_poses(n, inp, T, l, r)
        return T, l, r


def _grid_outputs(ns: int, np_: int, lengths: bool):
    """Fresh T, l (None without `lengths`), r and worst of an NP x NS grid."""
    return (np.empty((np_, ns, 4)), np.empty((np_, ns, 4)) if lengths else None, np.empty((np_, ns)),
            np.empty(np_))


class VMLoops:
    """The same interface in CasADi's virtual machine (no C compiler, or NECKOPT_JIT=0)."""

    def __init__(self, kernel: ca.Function, inplane: ca.Function):
        self.kernel = kernel
        self.inplane = VMMap(inplane)

    def grid(self, cs, ss, pp, sc, symmetry: int = 0, lengths: bool = True):
        ns, np_ = len(cs), len(pp)
        cols = [np.tile(cs, np_), np.tile(ss, np_)] + [np.repeat(pp[:, i], ns) for i in range(8)] + \
            [np.full(ns * np_, v) for v in sc]
        T, l, r = self.poses(cols)
        T, l, r = T.reshape(np_, ns, 4), l.reshape(np_, ns, 4), r.reshape(np_, ns)
        finite = np.isfinite(r).all(axis=1) & np.isfinite(T).all(axis=(1, 2)) & np.isfinite(pp).all(axis=1)
        worst = np.where(finite, r.max(axis=1, initial=0.0), np.nan)
        return T, l if lengths else None, r, worst

    def linear_grid(self, cs, ss, tpc, q, F2, symmetry: int = 0, lengths: bool = True):
        tpc = np.asarray(tpc, dtype=float).reshape(-1, 3)
        sol = self.inplane(np.column_stack([tpc[:, 0], np.broadcast_to(q, (len(tpc), len(q)))]))
        pp = np.column_stack([tpc, sol[:, :5]])
        return (sol, *self.grid(cs, ss, pp, np.r_[q[:5], F2], symmetry, lengths))

    def poses(self, columns):
        n = len(columns[0])
        if n == 0:                       # CasADi has no map over no items
            return np.empty((0, 4)), np.empty((0, 4)), np.empty(0)
        out = self.kernel.map(n)(*(ca.DM(np.asarray(c, dtype=float)).T for c in columns))
        return np.array(out[0]).reshape(n, 4), np.array(out[1]).reshape(n, 4), np.array(out[2]).ravel()


_MAP_LOOP = r"""
/* One input of n_in values and one output of n_out values per item, over n items. */
void neckopt_map(long long n, const double* in, double* out, long long n_in, long long n_out) {
  long long k;
  #pragma omp parallel for schedule(static) if (n >= PARALLEL_MIN)
  for (k = 0; k < n; ++k) {
    KERNEL_MEMORY
    arg[0] = in + n_in * k; res[0] = out + n_out * k;
    KERNEL(arg, res, iw, w, 0);
  }
}
"""


class MapLoop:
    """A Function of one vector input and one vector output over the rows of a matrix, in C."""

    def __init__(self, kind: str, f: ca.Function, parallel_min: int, flags: tuple = FLAGS):
        self.n_in, self.n_out = f.nnz_in(0), f.nnz_out(0)
        self.lib = _compiled(kind, f, _MAP_LOOP, parallel_min, {
            "neckopt_map": [ctypes.c_longlong, _PTR, _PTR, ctypes.c_longlong, ctypes.c_longlong]}, flags)

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        rows = np.ascontiguousarray(rows, dtype=float)
        out = np.empty((len(rows), self.n_out))
        self.lib.neckopt_map(len(rows), rows, out, self.n_in, self.n_out)
        return out


class Batch:
    """Call a Function on numpy arrays through its buffer (no DM conversion). A buffer holds the
    pointers of the call in progress, so each thread gets its own (and its own CasADi memory)."""

    def __init__(self, f: ca.Function):
        self.f = f
        self.sizes = [f.nnz_out(i) for i in range(f.n_out())]
        self._local = threading.local()

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        local = self._local
        if not hasattr(local, "buffer"):
            local.buffer, local.trigger = self.f.buffer()
        keep = [np.ascontiguousarray(a, dtype=float).ravel() for a in args]
        for i, a in enumerate(keep):
            if a.size != self.f.nnz_in(i):
                raise ValueError(f"{self.f.name()}: input {i} has {a.size} values, expected {self.f.nnz_in(i)}")
            local.buffer.set_arg(i, memoryview(a))
        out = [np.empty(n) for n in self.sizes]
        for i, o in enumerate(out):
            local.buffer.set_res(i, memoryview(o))
        local.trigger()
        return out


class VMMap:
    """MapLoop's interface in CasADi's VM: a serial map over CHUNK rows, the last block padded."""

    def __init__(self, f: ca.Function):
        self.batch = Batch(f.map(CHUNK, "serial"))
        self.n_out = f.nnz_out(0)

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        out = np.empty((len(rows), self.n_out))
        for lo in range(0, len(rows), CHUNK):
            block = rows[lo:lo + CHUNK]
            padded = np.vstack([block, np.repeat(block[-1:], CHUNK - len(block), axis=0)])
            out[lo:lo + CHUNK] = self.batch(padded)[0].reshape(CHUNK, self.n_out)[:len(block)]
        return out


def pose_loops(mech: Mechanism):
    return _pose_loops(float(mech.gravity))


@functools.lru_cache(maxsize=16)
def _pose_loops(gravity: float):
    functions = loop_functions(gravity)
    if jit_enabled():
        try:
            return PoseLoops(*functions)
        except cache.CompileError as err:
            cache.fallback("the pose kernel", err)
    return VMLoops(*functions)


def loop_functions(gravity: float) -> tuple[ca.Function, ca.Function]:
    """The pose kernel and the linear in-plane solve the pose loops are made of."""
    return _pose_kernel(gravity), _inplane_outputs(gravity, "linear")


def _inplane_outputs(key, spine: str) -> ca.Function:
    """q -> (s0, F1, M, S, delta, equation residual, spine residual) for one key.

    linear: q[9] = (theta_p, t0, m, h, a, b) and the SPRING numbers (key: gravity), one kernel for
    every spring; elastica: q[6] (key: the physics, whose spring its collocation is built with).
    """
    check_paper_spine(spine, "kernels.inplane")
    if spine == "linear":
        linear_inplane = parametric_function("linear_inplane", key)
        q = ca.MX.sym("q", linear_inplane.n_in())
        args = ca.vertsplit(q)
        spring_args = args[len(INPLANE):]
        s0, F1, M, S, delta, disc = linear_inplane(*args)
        ends = ca.fabs(parametric_function("linear_spine", key)(args[0], args[1], s0, F1, M, *spring_args))
        spine_r = ca.fmax(ends[0], ends[1] * args[1])
        eq = disc                      # < 0: no real root of (25), no equilibrium
    else:
        q = ca.MX.sym("q", len(INPLANE))
        args = ca.vertsplit(q)
        em = build_elastica(key)
        s0, F1, M, S, delta, s, eq = em.inplane(*args)
        spine_r = em.offnode(args[0], args[1], s0, F1, M, s)
    return ca.Function(f"inplane_{spine}", [q], [ca.vertcat(s0, F1, M, S, delta, eq, spine_r)])


def inplane_kernel(mech: Mechanism, spine: str):
    """The in-plane solve of K keys (K x 6, and the SPRING numbers for the linear spine -> K x 7),
    compiled or in the VM."""
    return _inplane_kernel(float(mech.gravity) if spine == "linear" else physics(mech), spine)


@functools.lru_cache(maxsize=16)
def _inplane_kernel(key, spine: str):
    f = _inplane_outputs(key, spine)
    if jit_enabled():
        try:
            # The closed form takes microseconds: a thread team would cost more than it saves.
            return MapLoop(f"inplane_{spine}", f, 1 << 40 if spine == "linear" else 4)
        except cache.CompileError as err:
            cache.fallback(f"the {spine} in-plane solve", err)
    return VMMap(f)


def inplane(mech: Mechanism, spine: str, keys: np.ndarray) -> np.ndarray:
    """keys (K x 6: theta_p, t0, m, h, a, b) -> K x 7 (s0, F1, M, S, delta, eq, spine residual)."""
    keys = np.asarray(keys, dtype=float).reshape(-1, len(INPLANE))
    if spine == "linear":
        keys = np.column_stack([keys, np.broadcast_to(spring_values(mech.spring), (len(keys), len(SPRING)))])
    return inplane_kernel(mech, spine)(keys)


def grid(mech: Mechanism, theta_s: np.ndarray, theta_p: np.ndarray, sol: np.ndarray,
         t0: float, m: float, h: float, a: float | None = None, b: float | None = None, lengths: bool = True):
    """T, l (NP, NS, 4; None without `lengths`), residual (NP, NS) and each row's worst
    (PoseLoops.grid) from in-plane solutions sol (NP x >= 5)."""
    a = mech.base_radius if a is None else a
    b = mech.platform_radius if b is None else b
    pp = np.column_stack([theta_p, np.cos(theta_p), np.sin(theta_p), sol[:, :5]])
    F2 = spring.compression_load(mech.spring, t0)
    return pose_loops(mech).grid(np.cos(theta_s), np.sin(theta_s), pp, np.array([t0, m, h, a, b, F2], dtype=float),
                                 grid_symmetry(theta_s), lengths)


def linear_grid(mech: Mechanism, theta_s: np.ndarray, theta_p: np.ndarray, t0: float, m: float, h: float,
                lengths: bool = True):
    """The linear spine's grid at the config's radii: inplane's sol (NP x 7) of each theta_p and
    grid's T, l, residual and worst from it, in one compiled call (the same numbers as the two, to
    the compiler's contraction of products and sums)."""
    tp, ts = np.asarray(theta_p, dtype=float), np.asarray(theta_s, dtype=float)
    tpc = np.empty((len(tp), 3))
    tpc[:, 0], tpc[:, 1], tpc[:, 2] = tp, np.cos(tp), np.sin(tp)
    q = np.array([t0, m, h, mech.base_radius, mech.platform_radius, *spring_values(mech.spring)], dtype=float)
    return pose_loops(mech).linear_grid(np.cos(ts), np.sin(ts), tpc, q, float(spring.compression_load(mech.spring, t0)),
                                        grid_symmetry(ts), lengths)


#: How close the grid's angles must be to their images under the layout's symmetries for the
#: grid to count as closed under them (rad; 2 pi k / NS rounds to ~1e-15).
SYMMETRY_TOL = 1e-12
_QUARTERS = np.pi / 2 * np.arange(4)[:, None]


def grid_symmetry(theta_s: np.ndarray) -> int:
    """Which of the paper's layout's symmetries map the theta_s grid onto itself: 0 none; 1 the
    quarter turn (4 blocks of nq with theta_s[k + t nq] = theta_s[k] + t pi/2); 2 that and the
    mirror in the 45 deg plane (theta_s[0] = 0, theta_s[nq - k] = pi/2 - theta_s[k]), as SPEC 4's
    grids with NS a multiple of 4. To SYMMETRY_TOL."""
    ts = np.asarray(theta_s, dtype=float)
    ns = len(ts)
    if ns < 4 or ns % 4:
        return 0
    blocks = ts.reshape(4, ns // 4)
    dev = blocks - blocks[0]
    dev -= _QUARTERS
    if not np.abs(dev, out=dev).max() <= SYMMETRY_TOL:          # NaN fails too
        return 0
    first = blocks[0]
    if not abs(first[0]) <= SYMMETRY_TOL:
        return 1
    dev = first[1:] + first[:0:-1]
    dev -= np.pi / 2
    return 2 if len(dev) == 0 or np.abs(dev, out=dev).max() <= SYMMETRY_TOL else 1


def poses(mech: Mechanism, theta_s, theta_p, t0, m, h, sol: np.ndarray, a=None, b=None):
    """T, l (N x 4) and residual (N) at arbitrary poses from per-pose in-plane solutions sol.

    a, b default to the mechanism's radii; arrays give each pose its own design.
    """
    n = len(theta_s)
    a = mech.base_radius if a is None else a
    b = mech.platform_radius if b is None else b
    F2 = spring.compression_load(mech.spring, np.asarray(t0, dtype=float))
    cols = [np.cos(theta_s), np.sin(theta_s), theta_p, np.cos(theta_p), np.sin(theta_p),
            *sol[:, :5].T, *(np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in (t0, m, h, a, b, F2))]
    return pose_loops(mech).poses(cols)
