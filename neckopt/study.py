"""Running study files (problems/*.yaml): each writes its folder under results/."""
from __future__ import annotations

import math
from pathlib import Path

from .config import ConfigError, Study, load_config, load_study
from .report import Progress, write_files, workspace_files
from .workspace import analyse, parse_grid


def _grid(study: Study) -> tuple[int, int]:
    text = study.setting("grid", "72x30")
    try:
        return parse_grid(text)
    except ValueError as err:
        raise ConfigError(f"{study.source}: settings.grid = {text!r}: {err}") from None


def run_study(path: str | Path, quiet: bool = False) -> list[Path]:
    """Run one study file (a suite runs each of its studies); returns the folders written."""
    study = load_study(path)
    if study.problem == "suite":
        folders: list[Path] = []
        for sub in study.studies:
            folders += run_study(sub, quiet)
        return folders
    mech = load_config(study.config)
    if study.problem == "workspace":
        tp = study.setting("theta_p_max_deg")
        ws = analyse(mech, _grid(study), model=study.model, t0=study.setting("t0"),
                     theta_p_max=None if tp is None else math.radians(tp),
                     progress=Progress(f"workspace {mech.name}", quiet))
        write_files(study.output, workspace_files(ws))
        return [study.output]
    if study.problem == "validation":
        from . import validation
        v = validation.run(mech, with_designs=bool(study.setting("designs", True)))
        write_files(study.output, validation.files(v, mech))
        return [study.output]
    from .design import run_design_study
    return run_design_study(study, mech, quiet)
