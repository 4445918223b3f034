"""Typed, frozen results of the inverse position + statics problem.

Every solution carries its status and the max abs residual of the six components of the
platform balance (1)-(2); numbers of a pose whose status is not a success are NaN.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .config import Limits

#: Statuses. "solved": converged, residual within tolerance. "acceptable": IPOPT stopped at its
#: acceptable level (kept apart from "solved"). The others carry no numbers.
SUCCESS = ("solved", "acceptable")
STATUSES = SUCCESS + ("no_equilibrium", "buckled", "singular", "failed")


def json_float(x: float) -> float | None:
    """A number for JSON: None where it is missing or not finite (NaN: not computed)."""
    return None if x is None or not math.isfinite(x) else float(x)


@dataclass(frozen=True)
class Solution:
    """One pose: inputs, spring loads, cable lengths and tensions, and how well they hold."""
    model: str
    method: str
    theta_s: float
    theta_p: float
    t0: float
    mass: float
    com_height: float
    s0: float
    F1: float
    F2: float
    M: float
    tensions: tuple[float, ...]     # N of them (4 on the paper's layout)
    lengths: tuple[float, ...]
    residual: float          # max abs of the six balance components (N, N m)
    spine_residual: float    # buckling end conditions / collocation residual off the nodes (N m)
    status: str
    iterations: int
    feasible: bool
    message: str = ""
    # SPEC 5: the parasitic motion and loads out of the bending plane (zero under Assumption 1).
    s_perp: float = 0.0
    twist: float = 0.0
    F_perp: float = 0.0
    M_perp: float = 0.0
    M_z: float = 0.0
    distribution: str = "planar"
    #: Issue 14's limits at the pose: {"margins": {...}, "binding": [...], "wire_shear_stress": Pa}
    #: (limits.Margins.record); None where no mechanism was attached to the batch.
    limits: dict | None = None
    #: The motor commands L_i = l_i / (1 + T_i / EA) that give `lengths` under `tensions` with
    #: `cables.stiffness` EA (SPEC 6); None with rigid cables, whose commands are the lengths.
    commanded: tuple[float, ...] | None = None

    @property
    def success(self) -> bool:
        return self.status in SUCCESS

    def to_dict(self) -> dict:
        """The SPEC 4 JSON record (radians; `_deg` copies; NaN as null)."""
        return {
            "model": self.model, "method": self.method,
            "theta_s": self.theta_s, "theta_p": self.theta_p, "t0": self.t0,
            "theta_s_deg": math.degrees(self.theta_s), "theta_p_deg": math.degrees(self.theta_p),
            "mass": self.mass, "com_height": self.com_height,
            "s0": json_float(self.s0), "F1": json_float(self.F1), "F2": json_float(self.F2), "M": json_float(self.M),
            "s_perp": json_float(self.s_perp), "twist": json_float(self.twist), "F_perp": json_float(self.F_perp),
            "M_perp": json_float(self.M_perp), "M_z": json_float(self.M_z),
            "tensions": [json_float(t) for t in self.tensions],
            "lengths": [json_float(v) for v in self.lengths],
            **({} if self.commanded is None else {"commanded": [json_float(v) for v in self.commanded]}),
            "residual": json_float(self.residual), "spine_residual": json_float(self.spine_residual),
            "feasible": bool(self.feasible), "status": self.status, "success": self.success,
            "distribution": self.distribution,
            "iterations": int(self.iterations), "message": self.message,
            **(self.limits or {}),
        }


@dataclass(frozen=True)
class Solutions:
    """A batch of poses as arrays (K poses; tensions and lengths K x N for N cables).

    s_perp, twist, F_perp, M_perp, M_z are None where the model has none (Assumption 1): zero.
    messages holds one string per pose ("" where there is none to give), or is () for none at all.
    """
    model: str
    method: str
    limits: Limits
    theta_s: np.ndarray
    theta_p: np.ndarray
    t0: np.ndarray
    mass: np.ndarray
    com_height: np.ndarray
    s0: np.ndarray
    F1: np.ndarray
    F2: np.ndarray
    M: np.ndarray
    tensions: np.ndarray
    lengths: np.ndarray
    residual: np.ndarray
    spine_residual: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    messages: tuple[str, ...] = field(default=())
    s_perp: np.ndarray | None = None
    twist: np.ndarray | None = None
    F_perp: np.ndarray | None = None
    M_perp: np.ndarray | None = None
    M_z: np.ndarray | None = None
    distribution: str = "planar"
    #: The config the batch was solved for: the limits' margins are computed from it on demand.
    mechanism: object = field(default=None, repr=False, compare=False)

    @functools.cached_property
    def margins(self):
        """limits.Margins of every pose (None without a mechanism), computed once on first use."""
        if self.mechanism is None:
            return None
        from .limits import margins
        return margins(self.mechanism, self)

    @functools.cached_property
    def commanded(self) -> np.ndarray | None:
        """K x N motor commands l_i / (1 + T_i / EA) with the mechanism's `cables.stiffness` EA
        (forward.commanded_lengths); None with rigid cables or without a mechanism."""
        if self.mechanism is None or self.mechanism.cable_stiffness is None:
            return None
        from .forward import commanded_lengths
        return commanded_lengths(self.mechanism, self.lengths, self.tensions)

    def out_of_plane(self, name: str) -> np.ndarray:
        """s_perp, twist, F_perp, M_perp or M_z per pose (zeros under Assumption 1)."""
        v = getattr(self, name)
        return np.where(self.success, 0.0, np.nan) if v is None else v

    def __len__(self) -> int:
        return len(self.theta_s)

    @property
    def success(self) -> np.ndarray:
        return (self.status == SUCCESS[0]) | (self.status == SUCCESS[1])

    @property
    def tensions_feasible(self) -> np.ndarray:
        """Equilibrium found and every tension in [tension_min, tension_max]."""
        upper = np.inf if self.limits.tension_max is None else self.limits.tension_max
        with np.errstate(invalid="ignore"):
            inside = np.all((self.tensions >= self.limits.tension_min) & (self.tensions <= upper), axis=1)
        return self.success & inside

    @property
    def feasible(self) -> np.ndarray:
        """tensions_feasible, and every limit of the spring and the cables holds (issue 14)."""
        ok = self.tensions_feasible
        return ok if self.margins is None else ok & self.margins.holds

    def __getitem__(self, i: int) -> Solution:
        return Solution(
            self.model, self.method, float(self.theta_s[i]), float(self.theta_p[i]), float(self.t0[i]),
            float(self.mass[i]), float(self.com_height[i]), float(self.s0[i]), float(self.F1[i]),
            float(self.F2[i]), float(self.M[i]), tuple(map(float, self.tensions[i])),
            tuple(map(float, self.lengths[i])), float(self.residual[i]), float(self.spine_residual[i]),
            str(self.status[i]), int(self.iterations[i]), bool(self.feasible[i]),
            self.messages[i] if self.messages else "",
            *(float(self.out_of_plane(k)[i]) for k in ("s_perp", "twist", "F_perp", "M_perp", "M_z")),
            self.distribution, None if self.margins is None else self.margins.record(i),
            commanded=None if self.commanded is None else tuple(map(float, self.commanded[i])))

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def _row_field(column: int) -> functools.cached_property:
    """A GridSolutions field laid out per pose from its theta_p rows on first use."""
    return functools.cached_property(lambda self: np.repeat(self._rows[:, column], len(self._theta_s1)))


class GridSolutions(Solutions):
    """Solutions of a tensor grid theta_s x theta_p (theta_s fastest) whose poses were judged per
    theta_p row: theta_s, the row numbers (theta_p, s0, F1, M, spine_residual) and the lengths are
    laid out per pose on first use, and are then the same arrays a Solutions holds.

    A grid's caller (a workspace, a design's check) mostly reads the tensions and the verdicts;
    laying out seven more per-pose arrays up front costs more than the grid's kernel: fresh
    memory is page-faulted in (~2.3 us a page on the benchmark's VM), 0.29 MB a field at 36,000
    poses. `GridSolutions(...)` with every field (dataclasses.replace) is an eager one.
    """

    @classmethod
    def of_rows(cls, theta_s: np.ndarray, rows: np.ndarray, lengths, **fields) -> "GridSolutions":
        """rows (NP x 5): theta_p, s0, F1, M, spine_residual per theta_p; lengths: a callable
        returning the K x N lengths (picklable: a functools.partial of a module function)."""
        obj = cls.__new__(cls)
        for name, value in {**fields, "_theta_s1": theta_s, "_rows": rows, "_lengths": lengths}.items():
            object.__setattr__(obj, name, value)
        return obj

    def __len__(self) -> int:
        return len(self.tensions)

    @functools.cached_property
    def theta_s(self) -> np.ndarray:
        return np.tile(self._theta_s1, len(self._rows))

    theta_p, s0, F1, M, spine_residual = (_row_field(c) for c in range(5))

    @functools.cached_property
    def lengths(self) -> np.ndarray:
        return self._lengths()
