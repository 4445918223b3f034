"""Layouts compared on one spring: the paper's Remark 1 ("what would three cables do?").

For each config and spine model: the wrench-feasible fraction of the workspace grid under each
set of tension limits (by the config's default distribution, and for redundant layouts by the
existence criterion of SPEC 5 -- some distribution within the limits, found by the min-norm
NLP with the limits), the extreme tensions, the parasitic twist and out-of-plane offset, and
the min-max T_max design of the anchor radii. The grid is SPEC 4's; the payload is the
config's nominal one.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .config import Limits, Mechanism
from .result import Solutions
from .statics import solve_poses
from .workspace import grid_angles


@dataclass(frozen=True)
class Case:
    """One config under one spine model on the grid."""
    config: str
    cables: int
    model: str
    distribution: str
    solutions: Solutions
    any_within: dict            # (lo, hi) -> per-pose bool: some distribution within the limits
    seconds: float

    def within(self, lo: float, hi: float) -> np.ndarray:
        """Per pose: solved and every tension of the chosen distribution in [lo, hi]."""
        T = self.solutions.tensions
        with np.errstate(invalid="ignore"):
            return self.solutions.success & np.all((T >= lo) & (T <= hi), axis=1)

    def extreme(self, name: str) -> tuple[float, float, float]:
        """max |value| over the solved poses and where (theta_s, theta_p in degrees)."""
        v = np.abs(self.solutions.out_of_plane(name))
        v = np.where(self.solutions.success, v, -np.inf)
        k = int(np.argmax(v))
        return float(v[k]), math.degrees(self.solutions.theta_s[k]), math.degrees(self.solutions.theta_p[k])


@dataclass(frozen=True)
class Comparison:
    grid: tuple[int, int]
    theta_p_max: float
    limit_sets: tuple
    cases: tuple
    designs: tuple = field(default=())      # (config, model, DesignResult or error text)


def compare(mechs: list[Mechanism], models=("linear", "rod"), limit_sets=((0.0, 20.0), (2.0, 25.0)),
            grid=(72, 30), designs: bool = True, progress=None) -> Comparison:
    """Solve every (config, model) on the grid; designs are the min-max T_max placements."""
    ts1, tp1 = grid_angles(grid[0], grid[1], mechs[0].theta_p_max)
    TP, TS = np.meshgrid(tp1, ts1, indexing="ij")
    ts, tp = TS.ravel(), TP.ravel()
    cases, results = [], []
    total = len(mechs) * len(models) * (2 if designs else 1)
    done = 0
    for mech in mechs:
        for model in models:
            t = time.perf_counter()
            sols = solve_poses(mech, ts, tp, model=model)
            any_within = {}
            for lo, hi in limit_sets:
                if mech.n_cables > 3:
                    limited = mech.replace(limits=Limits(lo, hi))
                    any_within[(lo, hi)] = solve_poses(limited, ts, tp, model=model,
                                                       distribution="min-norm").feasible
                else:      # three cables: the tensions are unique
                    any_within[(lo, hi)] = None
            cases.append(Case(mech.name, mech.n_cables, model, sols.distribution, sols, any_within,
                              time.perf_counter() - t))
            done += 1
            if progress:
                progress(done, total)
    if designs:
        from .design import design
        for mech in mechs:
            for model in models:
                # The study designs the rod on a redundant layout under min-norm (its shipped results).
                dist = "min-norm" if model == "rod" and mech.n_cables > 3 else None
                try:
                    results.append((mech.name, model, design(mech, "minmax", "max", model, dist)))
                except Exception as err:     # noqa: BLE001  (reported in the study, never hidden)
                    results.append((mech.name, model, f"{type(err).__name__}: {err}"))
                done += 1
                if progress:
                    progress(done, total)
    return Comparison(tuple(grid), float(tp1[-1]), tuple(tuple(ls) for ls in limit_sets), tuple(cases),
                      tuple(results))


def _fraction(mask: np.ndarray) -> float:
    return float(np.mean(mask))


def table_rows(c: Comparison) -> list[dict]:
    """One row per (config, model, limit set): counts, fractions, extremes."""
    rows = []
    for case in c.cases:
        sols = case.solutions
        T = np.where(sols.success[:, None], sols.tensions, np.nan)
        twist, tw_s, tw_p = case.extreme("twist")
        sperp, sp_s, sp_p = case.extreme("s_perp")
        for lo, hi in c.limit_sets:
            own = case.within(lo, hi)
            anyw = case.any_within[(lo, hi)]
            rows.append({
                "config": case.config, "cables": case.cables, "model": case.model,
                "distribution": case.distribution, "tension_min": lo, "tension_max": hi,
                "poses": len(own), "solved": int(sols.success.sum()), "feasible": int(own.sum()),
                "fraction": _fraction(own),
                "feasible_any": int(own.sum() if anyw is None else anyw.sum()),
                "fraction_any": _fraction(own if anyw is None else anyw),
                "min_tension": float(np.nanmin(T)), "max_tension": float(np.nanmax(T)),
                "max_twist_deg": math.degrees(twist), "max_twist_at": [tw_s, tw_p],
                "max_s_perp_mm": 1e3 * sperp, "max_s_perp_at": [sp_s, sp_p],
                "F2_at_max_bend": float(np.nanmean(sols.F2[sols.theta_p == sols.theta_p.max()])),
                "seconds": case.seconds,
            })
    return rows


def design_rows(c: Comparison) -> list[dict]:
    rows = []
    for name, model, res in c.designs:
        if isinstance(res, str):
            rows.append({"config": name, "model": model, "status": "failed", "message": res})
        else:
            rows.append({"config": name, "model": model, "distribution": getattr(res, "distribution", None) or "planar",
                         "status": res.status, "a": res.a, "b": res.b, "value": res.value, "seconds": res.seconds})
    return rows


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def verdict(c: Comparison) -> list[str]:
    """A short written verdict, every number from the table."""
    rows = table_rows(c)
    by = {(r["config"], r["model"], r["tension_min"], r["tension_max"]): r for r in rows}
    names = list(dict.fromkeys(r["config"] for r in rows))
    models = list(dict.fromkeys(r["model"] for r in rows))
    out = []
    for lo, hi in c.limit_sets:
        for model in models:
            parts = [f"{n} ({by[(n, model, lo, hi)]['cables']} cables) {_pct(by[(n, model, lo, hi)]['fraction'])}"
                     for n in names if (n, model, lo, hi) in by]
            out.append(f"Limits [{lo:g}, {hi:g}] N, {model} spine: feasible " + ", ".join(parts) + ".")
    if "linear" in models and "rod" in models:
        for n in names:
            lin, rod = by.get((n, "linear", *c.limit_sets[0])), by.get((n, "rod", *c.limit_sets[0]))
            if lin and rod:
                drop = 1 - rod["F2_at_max_bend"] / lin["F2_at_max_bend"]
                out.append(
                    f"{n}: at {math.degrees(c.theta_p_max):g} deg of bend the rod's compression is "
                    f"{_pct(drop)} below the linear model's ({rod['F2_at_max_bend']:.1f} N against "
                    f"{lin['F2_at_max_bend']:.1f} N), so its tensions are lower: largest tension "
                    f"{rod['max_tension']:.2f} N against {lin['max_tension']:.2f} N, smallest "
                    f"{rod['min_tension']:.2f} N against {lin['min_tension']:.2f} N; the verdicts move by "
                    + ", ".join(f"[{lo:g}, {hi:g}] N: {_pct(by[(n, 'linear', lo, hi)]['fraction'])} -> "
                                f"{_pct(by[(n, 'rod', lo, hi)]['fraction'])}" for lo, hi in c.limit_sets) + ".")
    for r in rows:
        if r["cables"] > 3 and r["distribution"] == "planar" and r["feasible_any"] != r["feasible"]:
            out.append(f"{r['config']} ({r['model']}), limits [{r['tension_min']:g}, {r['tension_max']:g}] N: "
                       f"the planar distribution holds {r['feasible']} of {r['poses']} poses; some distribution "
                       f"within the limits exists at {r['feasible_any']} ({r['feasible_any'] / max(r['feasible'], 1):.2f} "
                       "times as many) -- the motor commands choose the distribution (forward statics).")
    return out


TABLE_COLUMNS = ("config", "cables", "model", "distribution", "tension_min", "tension_max", "poses", "solved",
                 "feasible", "fraction", "feasible_any", "fraction_any", "min_tension", "max_tension",
                 "max_twist_deg", "max_s_perp_mm", "F2_at_max_bend", "seconds")
DESIGN_COLUMNS = ("config", "model", "distribution", "status", "a", "b", "value", "seconds", "message")


def files(c: Comparison, title: str = "Layouts compared") -> dict[str, bytes | str]:
    """report.md, cases.csv, designs.csv, summary.json and one parasitic-motion map per case."""
    from . import figures
    from .report import csv_text, markdown_table, to_json
    rows, drows = table_rows(c), design_rows(c)

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else str(v)
    out: dict[str, bytes | str] = {
        "cases.csv": csv_text(TABLE_COLUMNS, ([r[k] for k in TABLE_COLUMNS] for r in rows)),
        "designs.csv": csv_text(DESIGN_COLUMNS, ([r.get(k, "") for k in DESIGN_COLUMNS] for r in drows)),
        "summary.json": to_json({"grid": list(c.grid), "theta_p_max": c.theta_p_max,
                                 "limit_sets": [list(x) for x in c.limit_sets], "cases": rows, "designs": drows,
                                 "verdict": verdict(c)}),
    }
    ns, np_ = c.grid
    text = [f"# {title}", "",
            f"Grid {ns} x {np_} (SPEC 4: theta_s over the full circle, theta_p to "
            f"{math.degrees(c.theta_p_max):g} deg), the configs' nominal payload and t0. `feasible`: the "
            "config's default distribution (planar on the paper's layout, the unique tensions of three "
            "cables) keeps every tension within the limits; `feasible_any` (redundant layouts): some "
            "distribution does (SPEC 5's existence criterion, by the min-norm NLP with the limits -- a local "
            "solve per pose, not a proof).", "", "## Verdict", ""]
    text += [f"- {v}" for v in verdict(c)]
    text += ["", "## Workspace", "", markdown_table(
        ["config", "N", "model", "limits [N]", "feasible", "fraction", "feasible_any", "fraction_any",
         "T min [N]", "T max [N]", "max |twist| [deg]", "max |s_perp| [mm]"],
        [[r["config"], r["cables"], r["model"], f"[{r['tension_min']:g}, {r['tension_max']:g}]",
          f"{r['feasible']} / {r['poses']}", f"{r['fraction']:.4f}", r["feasible_any"], f"{r['fraction_any']:.4f}",
          fmt(r["min_tension"]), fmt(r["max_tension"]), fmt(r["max_twist_deg"]), fmt(r["max_s_perp_mm"])]
         for r in rows])]
    if drows:
        text += ["", "## Min-max T_max designs of (a, b)", "", markdown_table(
            ["config", "model", "distribution", "status", "a* [m]", "b* [m]", "max T [N]", "seconds"],
            [[r["config"], r["model"], r.get("distribution", ""), r["status"], fmt(r.get("a", "")),
              fmt(r.get("b", "")), fmt(r.get("value", "")), fmt(r.get("seconds", ""))] for r in drows])]
        failed = [r for r in drows if r["status"] == "failed"]
        text += [f"\n{r['config']} ({r['model']}): {r['message']}" for r in failed]
    text += ["", "## Figures", ""]
    ts1, tp1 = grid_angles(ns, np_, c.theta_p_max)
    for case in c.cases:
        name = f"parasitic_{case.config}_{case.model}.png"
        shape = (np_, ns)
        out[name] = figures.parasitic_maps(ts1, tp1, case.solutions.out_of_plane("s_perp").reshape(shape),
                                           case.solutions.out_of_plane("twist").reshape(shape),
                                           f"{case.config}, {case.model} spine: out-of-plane offset and twist")
        text.append(f"![{case.config} {case.model}]({name})")
    out["report.md"] = "\n".join(text) + "\n"
    return out
