"""The public API in one place: what the CLI does is one import away."""
from __future__ import annotations

from pathlib import Path

import yaml

import math

from . import spring
from .config import ConfigError, InputError, Mechanism, load_config
from .report import (WORKSPACE_FILES, Progress, check_output_dir, check_output_file, design_record,
                     markdown_table, solution_text, solutions_csv, table, to_json,
                     workspace_failures, workspace_files, workspace_summary, write_atomic, write_files)
from .result import Solution, Solutions
from .statics import METHODS, MODELS, solve, solve_grid, solve_poses, uses_general
from .distribution import DISTRIBUTIONS, check_distribution, default_distribution
from .general import planar_exists
from .design import DesignResult, design, design_files, scan as design_scan, surface as design_surface
from .codesign import CodesignResult, check_options as codesign_check, codesign, space as codesign_space
from .limits import Margins, margins
from .study import run_study
from .workspace import WorkspaceResult, analyse as workspace, layout_symmetries, parse_grid
from .forward import ForwardResult, solve_forward, solve_trajectory, stiffness_map

#: The prototype's config (Gao et al. 2012), shipped inside the package (neckopt/data/) so that a
#: non-editable install has it too; identical to the repository's configs/gao2012.yaml.
PROTOTYPE_CONFIG = str(Path(__file__).resolve().parent / "data" / "gao2012.yaml")

# The benchmark pulls in scipy.optimize and the baselines: imported on first use only, so that
# `import neckopt` stays light.
_LAZY = {"bench_machine": ("bench", "machine"), "bench_markdown": ("bench", "markdown"),
         "bench_run": ("bench", "run")}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        module, attr = _LAZY[name]
        return getattr(importlib.import_module(f".{module}", __package__), attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: The paper prints beta0 = 0.2321 N m^2; its Table 1 with its own formula gives 0.2382.
PAPER_BETA0 = 0.2321

DERIVED_UNITS = {"second_moment_I": "m^4", "beta0": "N m^2", "beta0_paper": "N m^2", "beta": "N m^2",
                 "F2": "N", "payload_weight": "N", "F2_prime": "N", "buckling_parameter_x": "rad",
                 "critical_load": "N", "critical_load_margin": "(F2_cr / F2)", "C0": "N m^2", "C": "N m^2"}


def describe(mech: Mechanism, t0: float | None = None) -> dict:
    """Derived spring quantities at t0 (default: the config's), SI units."""
    t0 = mech.t0 if t0 is None else t0
    F2 = float(spring.compression_load(mech.spring, t0))
    beta = float(spring.rigidity(mech.spring, t0))
    crit = spring.critical_load(mech.spring, t0)
    weight = mech.payload.nominal[0] * mech.gravity
    return {"second_moment_I": mech.spring.second_moment, "beta0": mech.spring.beta0,
            "beta0_paper": PAPER_BETA0, "beta": beta, "F2": F2, "payload_weight": weight,
            "F2_prime": F2 - weight, "buckling_parameter_x": float(spring.buckling_parameter(mech.spring, t0)),
            "critical_load": crit, "critical_load_margin": crit / F2,
            # SPEC 5's torsional rigidity, scaled with the height as beta is: C = C0 t0 / l0.
            "C0": mech.spring.C0, "C": mech.spring.C0 * t0 / mech.spring.free_length}


def layout(mech: Mechanism) -> dict:
    """The cable layout (SPEC 5): anchors in degrees and metres, whether the `planar` tension
    distribution exists (and why not), and the default distribution."""
    # Degrees rounded to 1e-9 as the config prints them, so that 330 reads 330.
    def degrees(angles):
        return [round(math.degrees(a), 9) for a in angles]
    exists, why = planar_exists(mech)
    available = exists
    if exists:
        # Planar solutions can exist where `solve` does not compute them yet: say which.
        try:
            check_distribution(mech, "planar", "linear")
        except InputError as err:
            available, why = False, str(err)
    return {"n_cables": mech.n_cables, "cable_angles_deg": degrees(mech.cable_angles),
            "platform_angles_deg": degrees(mech.platform_angles),
            "base_radii": list(mech.base_radii_all), "platform_radii": list(mech.platform_radii_all),
            "paper_layout": mech.is_paper_layout, "planar_exists": exists, "planar_available": available,
            "planar_reason": why or None, "default_distribution": default_distribution(mech)}


def yaml_text(data: dict) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


__all__ = ["WORKSPACE_FILES", "check_output_dir", "check_output_file", "design_record",
           "workspace_failures", "workspace_summary", "bench_machine", "bench_markdown", "bench_run", "PROTOTYPE_CONFIG", "DesignResult", "design", "CodesignResult", "codesign", "codesign_check", "codesign_space", "Margins", "margins", "design_files", "design_scan", "design_surface", "parse_grid", "run_study", "Progress", "WorkspaceResult", "markdown_table", "table", "workspace", "workspace_files",
           "write_files", "ConfigError", "InputError", "Mechanism", "METHODS", "MODELS", "Solution", "Solutions",
           "describe", "load_config", "solve", "solve_grid", "solve_poses", "solution_text", "solutions_csv",
           "to_json", "write_atomic", "yaml_text", "DERIVED_UNITS", "DISTRIBUTIONS", "check_distribution", "default_distribution",
           "layout", "planar_exists", "uses_general", "layout_symmetries", "ForwardResult", "solve_forward",
           "solve_trajectory", "stiffness_map"]
