"""The three spine models compared (SPEC 5): `linear`, `elastica` and `rod` on one layout over a
sweep of bends, written as results/spines/ (study problem `spines`).

The rod is the reference: an extensible Kirchhoff rod in the free arc length whose compression
comes out of the solve, where the linear column and the graph-form elastica take it from the
height (F2 = K (l0 - t0)). Beside the loads, the page gives each profile's centreline length
(the arc length of the graph s(t) over [0, t0]) to show how far the elastica's height-based
load lets its centreline grow past the free length.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import spring
from .config import Mechanism
from .report import markdown_table
from .result import Solutions
from .statics import solve_poses

MODELS = ("linear", "elastica", "rod")
#: The spine's quantities compared with the rod (with each cable's tension, T1 ... TN: `quantities`),
#: and the thresholds of the verdict (relative).
SPINE_QUANTITIES = ("F2", "s0", "F1", "M")
THRESHOLDS = (0.01, 0.05, 0.10)
#: The files of results/spines/.
FILES = ("report.md", "comparison.csv", "spines.png")
#: Bends (deg) of the out-of-plane check on the three-cable variant of the layout.
OUT_OF_PLANE_BENDS_DEG = (2.0, 5.0, 10.0, 20.0)
#: Gauss-Legendre points of the centreline-length quadrature (the profiles are smooth).
QUADRATURE_POINTS = 64


@dataclass(frozen=True)
class SpineComparison:
    """The sweep: theta_p (radians) at one theta_s and t0; each model's Solutions and centreline
    length (m, NaN where the profile is not available), and the three-cable out-of-plane check."""
    mech: Mechanism
    theta_s: float
    t0: float
    theta_p: np.ndarray
    linear: Solutions
    elastica: Solutions
    rod: Solutions
    linear_length: np.ndarray
    elastica_length: np.ndarray
    out_of_plane: tuple        # rows (theta_p, s_perp linear, s_perp rod, twist linear, twist rod)
    refined: Solutions | None = None        # the elastica at refine_nodes, at the bends it failed
    refined_length: np.ndarray | None = None
    refine_nodes: int | None = None

    def solutions(self, model: str) -> Solutions:
        return getattr(self, model)

    @property
    def quantities(self) -> tuple[str, ...]:
        """F2, s0, F1, M and T1 ... TN for the layout's N cables."""
        return SPINE_QUANTITIES + tuple(f"T{i + 1}" for i in range(self.mech.n_cables))

    def value(self, model: str, name: str) -> np.ndarray:
        sol = self.solutions(model)
        if name.startswith("T"):
            return sol.tensions[:, int(name[1:]) - 1]
        return np.asarray(getattr(sol, name), dtype=float)


def _gauss(t0: float) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(QUADRATURE_POINTS)
    return 0.5 * t0 * (x + 1), 0.5 * t0 * w


def linear_length(mech: Mechanism, sol: Solutions) -> np.ndarray:
    """Arc length of the linear model's profile (20) over [0, t0], m (NaN where unsolved)."""
    out = np.full(len(sol.s0), np.nan)
    for k in range(len(out)):
        t0, s0, F1, M = sol.t0[k], sol.s0[k], sol.F1[k], sol.M[k]
        if not np.isfinite(s0):
            continue
        F2 = float(spring.compression_load(mech.spring, t0))
        kk = math.sqrt(F2 / float(spring.rigidity(mech.spring, t0)))
        K0 = M + F2 * s0 + F1 * t0
        t, w = _gauss(t0)
        slope = K0 * kk / F2 * np.sin(kk * t) + F1 / F2 * (np.cos(kk * t) - 1)
        out[k] = w @ np.sqrt(1 + slope ** 2)
    return out


def elastica_length(mech: Mechanism, sol: Solutions) -> np.ndarray:
    """Arc length of the elastica's centreline over [0, t0], m (NaN where unsolved).

    The profile is integrated from the base, s(0) = s'(0) = 0, under the solved end loads:
    beta s'' / (1 + s'^2)^(3/2) = M + F2 (s0 - s) + F1 (t0 - t) (eq. 18), with the arc length as
    a fourth state. Its top, s(t0) = s0 and s'(t0) = tan(theta_p), checks the solve; a profile that
    misses it by more than 1e-6 (m, and in slope) is not used.
    """
    from scipy.integrate import solve_ivp
    out = np.full(len(sol.s0), np.nan)
    for k in range(len(out)):
        if sol.status[k] != "solved":
            continue
        t0, s0, F1, M, F2 = sol.t0[k], sol.s0[k], sol.F1[k], sol.M[k], sol.F2[k]
        beta = float(spring.rigidity(mech.spring, t0))

        def rhs(t, y):
            return [y[1], (M + F2 * (s0 - y[0]) + F1 * (t0 - t)) * (1 + y[1] ** 2) ** 1.5 / beta,
                    math.sqrt(1 + y[1] ** 2)]
        ivp = solve_ivp(rhs, (0.0, t0), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-13)
        s_top, slope_top, length = ivp.y[:, -1]
        if ivp.success and abs(s_top - s0) <= 1e-6 and abs(slope_top - math.tan(sol.theta_p[k])) <= 1e-6:
            out[k] = length
    return out


def compare(mech: Mechanism, theta_s: float, theta_p, t0: float | None = None,
            refine_nodes: int | None = None) -> SpineComparison:
    """Solve the three models at (theta_s, theta_p[j], t0) (radians, m) on the config's layout.

    The elastica is solved by Newton with the config's `elastica.nodes` and its failures are
    reported as they come (status and message); with `refine_nodes`, the bends it failed at are
    solved again with that many nodes and reported apart.
    """
    t0 = mech.t0 if t0 is None else t0
    tp = np.asarray(theta_p, dtype=float)
    # One distribution for the three: the elastica's (planar) -- off the paper's layout linear and
    # rod would default to min-norm and the gaps would mix the spine with the distribution.
    sols = {model: solve_poses(mech, theta_s, tp, t0, model=model, distribution="planar",
                               method="newton" if model == "elastica" else None) for model in MODELS}
    three = mech.replace(cable_angles=tuple(math.radians(a) for a in (90, 210, 330)),
                         platform_angles=tuple(math.radians(a) for a in (90, 210, 330)),
                         base_radii=None, platform_radii=None)
    bends = np.radians(OUT_OF_PLANE_BENDS_DEG)
    lin3 = solve_poses(three, theta_s, bends, t0, model="linear")
    rod3 = solve_poses(three, theta_s, bends, t0, model="rod")
    oop = tuple(zip(bends, lin3.s_perp, rod3.s_perp, lin3.twist, rod3.twist))
    refined = refined_length = None
    failed = sols["elastica"].status != "solved"
    if refine_nodes is not None and failed.any():
        fine = mech.replace(elastica_nodes=refine_nodes)
        refined = solve_poses(fine, theta_s, tp[failed], t0, model="elastica", method="newton")
        refined_length = elastica_length(fine, refined)
    return SpineComparison(mech, theta_s, t0, tp, sols["linear"], sols["elastica"], sols["rod"],
                           linear_length(mech, sols["linear"]), elastica_length(mech, sols["elastica"]), oop,
                           refined, refined_length, refine_nodes)


def gaps(c: SpineComparison, model: str) -> dict[str, np.ndarray]:
    """|x_model / x_rod - 1| per quantity and bend (NaN where either is unsolved)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return {q: np.abs(c.value(model, q) / c.value("rod", q) - 1) for q in c.quantities}


def departures(c: SpineComparison, model: str) -> list[tuple[float, float | None, str]]:
    """For each threshold: the first bend (deg) where some quantity leaves the rod by more, and
    which quantity; None where no solved bend does."""
    g = gaps(c, model)
    out = []
    for thr in THRESHOLDS:
        first = None
        for j in range(len(c.theta_p)):
            over = [q for q in c.quantities if g[q][j] > thr]
            if over:
                first = (math.degrees(c.theta_p[j]), ", ".join(over))
                break
        out.append((thr, None, "") if first is None else (thr, *first))
    return out


def _f(v: float, fmt: str) -> str:
    return "—" if not np.isfinite(v) else format(v, fmt)


def csv_header(c: SpineComparison) -> tuple[str, ...]:
    return ("theta_p_deg", "model", "status", *c.quantities, "centreline_length")


def _rows(c: SpineComparison) -> list[list]:
    rows = []
    for j, tp in enumerate(c.theta_p):
        for model in MODELS:
            sol = c.solutions(model)
            length = {"linear": c.linear_length[j], "elastica": c.elastica_length[j]}.get(model, math.nan)
            rows.append([math.degrees(tp), model, str(sol.status[j])]
                        + [c.value(model, q)[j] for q in c.quantities] + [length])
    return rows


def _refined_rows(c: SpineComparison) -> list[list]:
    if c.refined is None:
        return []
    r = c.refined
    return [[math.degrees(r.theta_p[j]), f"elastica_n{c.refine_nodes}", str(r.status[j]), r.F2[j], r.s0[j],
             r.F1[j], r.M[j], *r.tensions[j], c.refined_length[j]] for j in range(len(r.theta_p))]


def csv_text(c: SpineComparison) -> str:
    lines = [",".join(csv_header(c))]
    for r in _rows(c) + _refined_rows(c):
        lines.append(",".join([f"{r[0]:.6g}", r[1], r[2]] + [repr(float(v)) for v in r[3:]]))
    return "\n".join(lines) + "\n"


def figure(c: SpineComparison) -> bytes:
    """F2 and the tensions against theta_p, one line style per model."""
    from .figures import _figure, _png      # matplotlib loads only when a figure is drawn
    fig = _figure(figsize=(10, 4.2))
    ax_f, ax_t = fig.subplots(1, 2)
    deg = np.degrees(c.theta_p)
    styles = {"linear": "--", "elastica": ":", "rod": "-"}
    for model in MODELS:
        ax_f.plot(deg, c.value(model, "F2"), styles[model], marker=".", label=model)
        for i in range(c.mech.n_cables):
            ax_t.plot(deg, c.value(model, f"T{i + 1}"), styles[model], color=f"C{i}",
                      label=f"T{i + 1} {model}" if model == "rod" else None)
    ax_f.axhline(0, color="0.6", lw=0.8)
    ax_t.axhline(0, color="0.6", lw=0.8)
    ax_f.set(xlabel="θp [deg]", ylabel="F2 (spine compression) [N]", title="compression")
    ax_t.set(xlabel="θp [deg]", ylabel="tension [N]",
             title="tensions (— rod, -- linear, ·· elastica)")
    ax_f.legend()
    ax_t.legend(fontsize=8)
    fig.suptitle(f"{c.mech.name}: spine models at θs = {math.degrees(c.theta_s):g}°, t0 = {c.t0:g} m")
    return _png(fig)


def _sign_changes(c: SpineComparison) -> str:
    """Where the rod's quantities change sign between neighbouring bends, as text ('' if nowhere)."""
    deg = np.degrees(c.theta_p)
    out = []
    for q in c.quantities:
        v = c.value("rod", q)
        for j in np.flatnonzero(v[:-1] * v[1:] < 0):
            out.append(f"{q} between {deg[j]:g}° and {deg[j + 1]:g}°")
    return ", ".join(out)


def report_text(c: SpineComparison) -> str:
    mech = c.mech
    deg = np.degrees(c.theta_p)
    nq = len(c.quantities)
    changes = _sign_changes(c)
    rows = [[f"{r[0]:g}", r[1], r[2]] + [_f(v, ".4f") for v in r[3:3 + nq]] + [_f(r[3 + nq], ".5f")]
            for r in _rows(c)]
    units = ["F2 [N]", "s0 [m]", "F1 [N]", "M [N m]"] + [f"{q} [N]" for q in c.quantities[len(SPINE_QUANTITIES):]]
    g_lin, g_el = gaps(c, "linear"), gaps(c, "elastica")
    gap_rows = []
    for j in range(len(deg)):
        cells = []
        for g in (g_lin, g_el):
            worst = max(c.quantities, key=lambda q: -1 if not np.isfinite(g[q][j]) else g[q][j])
            cells += ["—" if not np.isfinite(g[worst][j]) else f"{100 * g[worst][j]:.2f} % ({worst})"]
        gap_rows.append([f"{deg[j]:g}", *cells, _f(c.rod.F2[j], ".3f")])
    verdict = []
    for model in ("linear", "elastica"):
        parts = [f"> {100 * thr:g} % from {first:g}° ({which})" if first is not None
                 else f"within {100 * thr:g} % at every solved bend" for thr, first, which in departures(c, model)]
        verdict.append(f"- `{model}`: " + "; ".join(parts) + ".")
    notes = []
    for model in MODELS:
        sol = c.solutions(model)
        lost = np.flatnonzero(sol.status != "solved")
        if len(lost):
            notes.append(f"`{model}` does not solve at θp = {', '.join(f'{deg[j]:g}' for j in lost)}° "
                         f"(status {', '.join(sorted(set(map(str, sol.status[lost]))))}; at {deg[lost[0]]:g}°: "
                         f"{(sol.messages[lost[0]] if sol.messages else '') or sol.status[lost[0]]}).")
    el_note = "\n".join(f"- {n}" for n in notes) if notes else "Every model solves at every bend."
    if c.refined is not None:
        fine = [[f"{r[0]:g}", r[2]] + [_f(v, ".4f") for v in r[3:3 + nq]] + [_f(r[3 + nq], ".5f")]
                for r in _refined_rows(c)]
        el_note += "\n\n" + "\n".join([
            f"The same bends with `elastica.nodes` = {c.refine_nodes} (not part of the verdict above):", "",
            markdown_table(["θp [deg]", "status", *units, "L [m]"], fine)])
    oop_rows = [[f"{math.degrees(tp):g}", f"{sl:.4e}", f"{sr:.4e}", f"{sl / sr:.3f}", f"{wl:.4e}", f"{wr:.4e}",
                 f"{wl / wr:.3f}"] for tp, sl, sr, wl, wr in c.out_of_plane]
    return "\n".join([
        f"# Spine models compared: linear, elastica, rod ({mech.name})", "",
        f"Config `{Path(mech.source).name}`, hash `{mech.digest}`; θs = {math.degrees(c.theta_s):g}°, t0 = {c.t0:g} m, "
        f"the config's payload; the rod in {mech.rod_nodes} Runge–Kutta steps, the elastica with "
        f"{mech.elastica_nodes} collocation nodes. Generated by `neckopt run problems/spine_comparison.yaml`.", "",
        "The `rod` (SPEC 5) is the reference: its compression F2 is solved, where `linear` (the paper's "
        "(19)–(22)) and `elastica` (the paper's graph form (18)) take F2 = K (l0 − t0) from the height. "
        "`L` is the centreline's arc length over [0, t0] (graph form, from the model's own profile; "
        f"free length l0 = {mech.spring.free_length:g} m); the rod's free arc length is l0 by construction.", "",
        "## Verdict", "",
        f"First bend at which some compared quantity (F2, s0, F1, M, T1–T{mech.n_cables}) differs from the rod's by more "
        "than 1 %, 5 %, 10 % (relative to the rod's value):", "",
        *verdict, "",
        el_note, "",
        "## Largest relative difference from the rod", "",
        markdown_table(["θp [deg]", "linear", "elastica", "rod F2 [N]"], gap_rows), "",
        "Near a zero of the rod's value the relative difference of that quantity is large by construction"
        + (f" (the rod's {changes})." if changes else "."), "",
        "## All models", "",
        markdown_table(["θp [deg]", "model", "status", *units, "L [m]"], rows), "",
        "## Out-of-plane motion: the same mechanism with three cables at 90°, 210°, 330°", "",
        "The paper's layout under `planar` has s⊥ = ψ = 0 in every model, so the linear model's "
        "out-of-plane offset and twist are checked on the three-cable variant (same spring, radii, "
        f"payload, t0; = configs/tri120.yaml) at θs = {math.degrees(c.theta_s):g}°:", "",
        markdown_table(["θp [deg]", "s⊥ linear [m]", "s⊥ rod [m]", "ratio", "ψ linear [rad]", "ψ rod [rad]",
                        "ratio"], oop_rows), "",
        "Files: `comparison.csv` (every number above, full precision), `spines.png` (F2 and the tensions "
        "against θp).", ""])


def files(c: SpineComparison) -> dict[str, str | bytes]:
    return {"report.md": report_text(c), "comparison.csv": csv_text(c), "spines.png": figure(c)}

