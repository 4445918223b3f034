"""Validation of the elastica model (eq. 18) against an independent solution and the linear model.

* mesh convergence: the collocated in-plane solution at several resolutions against a scipy
  shooting solution of (18) (baselines.py, DOP853 at rtol 1e-12), with the observed order;
* small bends: the elastica's difference from the linear model as theta_p -> 0 (expected O(theta_p^2)
  relative: the nonlinearity (1 + s'^2)^(3/2) - 1 ~ (3/2) s'^2);
* the linear model's error over the workspace: s0, M and each tension against the elastica;
* what changes for the designs and the workspace verdicts when the spine is the elastica.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import baselines, design, figures, kernels
from .config import Limits, Mechanism
from .report import markdown_table, to_json
from .statics import solve_grid, solve_poses
from .workspace import analyse, grid_angles

MESH = (4, 6, 8, 10, 12, 14, 16, 20, 24, 32)
MESH_POSES_DEG = (5.0, 10.0, 20.0)
SMALL_ANGLES_DEG = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
SHOOTING_RTOL = 1e-12


def _rel(x, ref):
    return np.abs(np.asarray(x) - np.asarray(ref)) / np.abs(np.asarray(ref))


def mesh_convergence(mech: Mechanism, mesh=MESH, poses_deg=MESH_POSES_DEG) -> dict:
    """Max relative error of s0, F1, M and the tensions (theta_s = 20 deg) per resolution."""
    tp = np.radians(poses_deg)
    ref = baselines.elastica_inplane(mech, tp, mech.t0, rtol=SHOOTING_RTOL)
    ts = np.full(len(tp), math.radians(20.0))
    T_ref, _, _ = baselines.grid_tensions(mech, ts[:1], tp, mech.t0, *ref)
    rows = []
    for n in mesh:
        # The raw collocated solution at every resolution (solve_poses would withhold the coarse
        # ones, whose |(18)| between nodes exceeds its tolerance, and report them as failed).
        m_n = mech.replace(elastica_nodes=n)
        q = np.column_stack([tp, np.full(len(tp), mech.t0), *(np.full(len(tp), v) for v in mech.payload.nominal),
                             np.full(len(tp), mech.base_radius), np.full(len(tp), mech.platform_radius)])
        sol = kernels.inplane(m_n, "elastica", q)
        T, _, _ = kernels.poses(m_n, ts, tp, mech.t0, *mech.payload.nominal, sol)
        status = solve_poses(m_n, ts, tp, model="elastica", method="newton").status
        err = {"s0": _rel(sol[:, 0], ref[0]).max(), "F1": _rel(sol[:, 1], ref[1]).max(),
               "M": _rel(sol[:, 2], ref[2]).max(), "tensions": _rel(T, T_ref[:, 0, :]).max(),
               "offnode_residual": float(np.nanmax(sol[:, 6])), "status": sorted(set(map(str, status)))}
        rows.append({"nodes": n, **{k: float(v) if not isinstance(v, list) else v for k, v in err.items()}})
    for prev, row in zip(rows, rows[1:]):
        e0, e1 = prev["s0"], row["s0"]
        row["order_algebraic"] = float(math.log(e0 / e1) / math.log(row["nodes"] / prev["nodes"])) \
            if e1 > 0 and e0 > 0 else None
        row["rate_per_node"] = float(math.log(e0 / e1) / (row["nodes"] - prev["nodes"])) if e1 > 0 and e0 > 0 else None
    return {"poses_deg": list(poses_deg), "reference": f"scipy solve_ivp DOP853 shooting, rtol {SHOOTING_RTOL:g}",
            "rows": rows}


def small_angles(mech: Mechanism, angles_deg=SMALL_ANGLES_DEG) -> dict:
    """Relative difference elastica - linear of s0, M and T4 (theta_s = 0) as theta_p -> 0, with slopes."""
    tp = np.radians(angles_deg)
    lin = solve_poses(mech, 0 * tp, tp)
    ela = solve_poses(mech, 0 * tp, tp, model="elastica", method="newton")
    d = {"s0": _rel(ela.s0, lin.s0), "M": _rel(ela.M, lin.M), "T4": _rel(ela.tensions[:, 3], lin.tensions[:, 3])}
    slopes = {k: float(np.polyfit(np.log(tp[:5]), np.log(v[:5]), 1)[0]) for k, v in d.items()}
    ratio = {k: (v / tp ** 2).tolist() for k, v in d.items()}
    return {"theta_p_deg": list(angles_deg), "relative_difference": {k: v.tolist() for k, v in d.items()},
            "difference_over_theta_p_squared": ratio, "log_slope_small_angles": slopes}


def linear_error_map(mech: Mechanism, grid=(72, 40)) -> dict:
    """The linear model's relative error against the elastica over the workspace grid."""
    ts, tp = grid_angles(*grid, mech.theta_p_max)
    lin = solve_grid(mech, ts, tp)
    ela = solve_grid(mech, ts, tp, model="elastica")
    shape = (len(tp), len(ts))
    err_T = ((lin.tensions - ela.tensions) / ela.tensions).reshape(*shape, 4)
    per_tp = {"theta_p": tp, "s0": ((lin.s0 - ela.s0) / ela.s0)[::len(ts)],
              "M": ((lin.M - ela.M) / ela.M)[::len(ts)],
              "F1": ((lin.F1 - ela.F1) / ela.F1)[::len(ts)]}
    for i in range(4):
        per_tp[f"T{i + 1}_max_abs"] = np.abs(err_T[:, :, i]).max(axis=1)
    return {"theta_s": ts, "theta_p": tp, "tension_error": err_T, "per_theta_p": per_tp,
            "all_success": bool(lin.success.all() and ela.success.all())}


def design_changes(mech: Mechanism) -> list[dict]:
    """The four design optima (objective x measure) under both spine models."""
    rows = []
    for objective in design.OBJECTIVES:
        for measure in design.MEASURES:
            res = {m: design.design(mech, objective, measure, m) for m in ("linear", "elastica")}
            rows.append({"objective": objective, "measure": measure,
                         **{f"{m}_{k}": getattr(r, k) for m, r in res.items()
                            for k in ("a", "b", "value", "status", "seconds")}})
    return rows


def workspace_changes(mech: Mechanism, grid=(72, 30)) -> list[dict]:
    """Workspace verdicts of the prototype, and of it with tension limits that bind, per model."""
    cases = [("prototype", mech),
             ("tension limits [2, 21] N", mech.replace(limits=Limits(2.0, 21.0)))]
    rows = []
    for label, m in cases:
        for model in ("linear", "elastica"):
            s = analyse(m, grid, model=model).summary()
            rows.append({"case": label, "model": model, "fraction": s["fraction"], "feasible": s["feasible"],
                         "poses": s["poses"], "min_tension": s["continuous_min_tension"],
                         "max_tension": s["continuous_max_tension"], "verdict": s["verdict"]})
    return rows


@dataclass(frozen=True)
class Validation:
    mesh: dict
    small: dict
    error_map: dict
    designs: list
    workspaces: list


def run(mech: Mechanism, with_designs: bool = True) -> Validation:
    return Validation(mesh_convergence(mech), small_angles(mech), linear_error_map(mech),
                      design_changes(mech) if with_designs else [], workspace_changes(mech) if with_designs else [])


def files(v: Validation, mech: Mechanism) -> dict:
    """report.md, validation.json, linear_error.csv and the figures."""
    mesh_rows = [[r["nodes"], f"{r['s0']:.2e}", f"{r['F1']:.2e}", f"{r['M']:.2e}", f"{r['tensions']:.2e}",
                  f"{r['offnode_residual']:.1e}", "" if r.get("order_algebraic") is None else f"{r['order_algebraic']:.1f}",
                  "" if r.get("rate_per_node") is None else f"{r['rate_per_node']:.2f}", ", ".join(r["status"])]
                 for r in v.mesh["rows"]]
    sm = v.small
    small_rows = [[f"{a:g}"] + [f"{sm['relative_difference'][k][i]:.3e}" for k in ("s0", "M", "T4")]
                  + [f"{sm['difference_over_theta_p_squared']['M'][i]:.4f}"]
                  for i, a in enumerate(sm["theta_p_deg"])]
    em = v.error_map["per_theta_p"]
    idx = np.unique(np.linspace(0, len(em["theta_p"]) - 1, 8).round().astype(int))
    err_rows = [[f"{math.degrees(em['theta_p'][j]):.2f}", f"{100 * em['s0'][j]:+.3f}", f"{100 * em['F1'][j]:+.3f}",
                 f"{100 * em['M'][j]:+.3f}"] + [f"{100 * em[f'T{i}_max_abs'][j]:.3f}" for i in range(1, 5)]
                for j in idx]
    text = [f"# Elastica (eq. 18) validation, {mech.name}", "",
            "The collocated elastica against an independent shooting solution, against the linear model "
            "as the bend vanishes, and the linear model's error over the workspace. "
            f"Config `{mech.source}`, hash `{mech.digest}`.", "",
            "## Convergence under mesh refinement", "",
            f"Max relative error over θp ∈ {v.mesh['poses_deg']} deg (θs = 20°) against {v.mesh['reference']}; "
            "`order` is the algebraic order log(e_k/e_k+1)/log(n_k+1/n_k), `rate` the exponential rate "
            "-d ln e / dn: the order grows with n and the rate stays roughly constant — spectral "
            "(exponential) convergence — until the reference's own accuracy (~1e-11) is reached.", "",
            markdown_table(["nodes", "s0", "F1", "M", "tensions", "max abs (18) off nodes [N m]", "order", "rate",
                            "status"], mesh_rows), "",
            "`status` is what `solve` reports at that resolution: a pose is solved only where |(18)| between "
            "the nodes is ≤ 1e-6 · F2 t0 N·m.", "",
            "## Elastica → linear as θp → 0", "",
            "Relative difference elastica − linear (θs = 0). Its log–log slope over the five smallest "
            "angles: " + ", ".join(f"{k} {s:.2f}" for k, s in sm["log_slope_small_angles"].items())
            + ". Expected: 2 for s0 and M (their relative difference is O(θp²): the nonlinearity "
              "(1 + s'²)^(3/2) − 1 ≈ (3/2) s'² with s' = O(θp)); 3 for a tension (the O(θp³) change of "
              "s0, F1, M moves a tension of order one by O(θp³)). The last column, the relative "
              "difference in M over θp² (rad), tends to a constant.", "",
            markdown_table(["θp [deg]", "s0", "M", "T4", "ΔM/M / θp²"], small_rows), "",
            "## The linear model's error over the workspace", "",
            "(linear − elastica) / elastica in %, per θp (s0, F1, M do not depend on θs) and the largest "
            "|error| over θs of each tension. Full map: `linear_error.csv`, `linear_error.png`.", "",
            markdown_table(["θp [deg]", "s0 %", "F1 %", "M %", "T1 %", "T2 %", "T3 %", "T4 %"], err_rows), "",
            "![linear model error](linear_error.png)", ""]
    if v.designs:
        d_rows = [[r["objective"], r["measure"], f"({r['linear_a']:.5f}, {r['linear_b']:.5f})",
                   f"{r['linear_value']:.6f}", f"({r['elastica_a']:.5f}, {r['elastica_b']:.5f})",
                   f"{r['elastica_value']:.6f}", f"{100 * (r['elastica_value'] / r['linear_value'] - 1):+.3f}",
                   f"{r['linear_status']} / {r['elastica_status']}"] for r in v.designs]
        w_rows = [[r["case"], r["model"], f"{r['feasible']} / {r['poses']}", f"{r['fraction']:.4f}",
                   f"{r['min_tension']:.4f}", f"{r['max_tension']:.4f}", r["verdict"]] for r in v.workspaces]
        text += ["## Design optima under the two spine models", "",
                 markdown_table(["objective", "measure", "linear (a*, b*) [m]", "linear value [N]",
                                 "elastica (a*, b*) [m]", "elastica value [N]", "change %", "status"], d_rows), "",
                 "## Workspace verdicts under the two spine models", "",
                 "The prototype (limits [0, ∞)) and the prototype with tension limits [2, 21] N, 72 × 30 grid "
                 "with the continuous search; min/max are the continuous extremes. Verdict *certified*: the "
                 "grid's verdict proven over the continuous domain by interval branch and bound (linear spine "
                 "only); *grid + local search*: not proven, the local search found nothing that overturns it "
                 "(the elastica's tensions come from a collocated BVP, which the interval tool does not bound); "
                 "*grid only*: a continuous point crosses a limit the grid respects.", "",
                 markdown_table(["case", "model", "feasible poses", "fraction", "min T [N]", "max T [N]", "verdict"],
                                w_rows), ""]
    ts, tp, E = v.error_map["theta_s"], v.error_map["theta_p"], v.error_map["tension_error"]
    csv_lines = ["theta_s,theta_p,theta_s_deg,theta_p_deg,s0_err,F1_err,M_err,T1_err,T2_err,T3_err,T4_err"]
    for j, p in enumerate(tp):
        for k, s in enumerate(ts):
            csv_lines.append(f"{s:.12g},{p:.12g},{math.degrees(s):.6g},{math.degrees(p):.6g},"
                             f"{em['s0'][j]:.6e},{em['F1'][j]:.6e},{em['M'][j]:.6e},"
                             + ",".join(f"{E[j, k, i]:.6e}" for i in range(4)))
    summary = {"mesh_convergence": v.mesh, "small_angles": v.small, "designs": v.designs, "workspaces": v.workspaces,
               "linear_error_per_theta_p": {k: np.asarray(val).tolist() for k, val in em.items()}}
    return {"report.md": "\n".join(text), "validation.json": to_json(summary),
            "linear_error.csv": "\n".join(csv_lines) + "\n",
            "linear_error.png": figures.error_maps(ts, tp, E, em)}
