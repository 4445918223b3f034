"""The public API in one place: what the CLI does is one import away."""
from __future__ import annotations

from pathlib import Path

import yaml

from . import spring
from .config import ConfigError, InputError, Mechanism, load_config
from .report import (Progress, markdown_table, solution_text, solutions_csv, table, to_json,
                     workspace_files, write_atomic, write_files)
from .result import Solution, Solutions
from .statics import METHODS, MODELS, solve, solve_grid, solve_poses
from .design import DesignResult, design, design_files, scan as design_scan, surface as design_surface
from .study import run_study
from .workspace import WorkspaceResult, analyse as workspace, parse_grid
from .bench import machine as bench_machine, markdown as bench_markdown, run as bench_run

#: The prototype's config, shipped in the package's repository.
PROTOTYPE_CONFIG = str(Path(__file__).resolve().parent.parent / "configs" / "gao2012.yaml")

#: The paper prints beta0 = 0.2321 N m^2; its Table 1 with its own formula gives 0.2382.
PAPER_BETA0 = 0.2321

DERIVED_UNITS = {"second_moment_I": "m^4", "beta0": "N m^2", "beta0_paper": "N m^2", "beta": "N m^2",
                 "F2": "N", "payload_weight": "N", "F2_prime": "N", "buckling_parameter_x": "rad",
                 "critical_load": "N", "critical_load_margin": "(F2_cr / F2)"}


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
            "critical_load": crit, "critical_load_margin": crit / F2}


def yaml_text(data: dict) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


__all__ = ["bench_machine", "bench_markdown", "bench_run", "PROTOTYPE_CONFIG", "DesignResult", "design", "design_files", "design_scan", "design_surface", "parse_grid", "run_study", "Progress", "WorkspaceResult", "markdown_table", "table", "workspace", "workspace_files",
           "write_files", "ConfigError", "InputError", "Mechanism", "METHODS", "MODELS", "Solution", "Solutions",
           "describe", "load_config", "solve", "solve_grid", "solve_poses", "solution_text", "solutions_csv",
           "to_json", "write_atomic", "yaml_text", "DERIVED_UNITS"]
