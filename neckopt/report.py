"""Writing results: atomic files, CSV rows of solutions, readable tables."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .result import Solution, Solutions

POSE_COLUMNS = (["theta_s_deg", "theta_p_deg", "theta_s", "theta_p", "t0", "mass", "com_height",
                 "s0", "F1", "F2", "M"] + [f"T{i}" for i in range(1, 5)] + [f"l{i}" for i in range(1, 5)]
                + ["residual", "spine_residual", "feasible", "status", "iterations"])


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write a file so that readers see the old content or the new, never half of it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def to_json(obj) -> str:
    """JSON with NaN/inf as null (strict JSON readers reject NaN)."""
    return json.dumps(_jsonable(obj), indent=2) + "\n"


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def pose_rows(sols: Solutions) -> Iterable[list]:
    feasible = sols.feasible
    for i in range(len(sols)):
        yield ([_num(math.degrees(sols.theta_s[i])), _num(math.degrees(sols.theta_p[i])),
                _num(sols.theta_s[i]), _num(sols.theta_p[i]), _num(sols.t0[i]), _num(sols.mass[i]),
                _num(sols.com_height[i]), _num(sols.s0[i]), _num(sols.F1[i]), _num(sols.F2[i]),
                _num(sols.M[i])] + [_num(v) for v in sols.tensions[i]] + [_num(v) for v in sols.lengths[i]]
               + [_num(sols.residual[i]), _num(sols.spine_residual[i]), str(bool(feasible[i])).lower(),
                  str(sols.status[i]), str(int(sols.iterations[i]))])


def csv_text(header: Sequence[str], rows: Iterable[Sequence]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def solutions_csv(sols: Solutions) -> str:
    return csv_text(POSE_COLUMNS, pose_rows(sols))


def table(header: Sequence[str], rows: Iterable[Sequence], align: str | None = None) -> str:
    """A plain-text table with aligned columns."""
    rows = [[str(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines) + "\n"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def solution_text(s: Solution) -> str:
    """A readable summary of one pose."""
    def f(x, spec=".6g"):
        return "n/a" if not math.isfinite(x) else format(x, spec)
    lines = [
        f"pose      theta_s = {math.degrees(s.theta_s):g} deg, theta_p = {math.degrees(s.theta_p):g} deg, "
        f"t0 = {s.t0:g} m;  payload m = {s.mass:g} kg at h = {s.com_height:g} m",
        f"model     {s.model} ({s.method});  status {s.status}"
        + (f" after {s.iterations} iterations" if s.iterations else "") + (f"  [{s.message}]" if s.message else ""),
        f"spring    s0 = {f(s.s0)} m, F1 = {f(s.F1)} N, F2 = {f(s.F2)} N, M = {f(s.M)} N m",
        table(["cable", "tension [N]", "length [m]"],
              [[i + 1, f(s.tensions[i]), f(s.lengths[i])] for i in range(4)]).rstrip(),
        f"residual  {s.residual:.2e} (max abs of the six balance components, N / N m); "
        f"spine {s.spine_residual:.2e} N m",
        f"feasible  {'yes' if s.feasible else 'no'}",
    ]
    return "\n".join(lines) + "\n"


class Progress:
    """A one-line progress bar on stderr; silent when stderr is not a terminal or when quiet."""

    def __init__(self, label: str, quiet: bool = False, stream=None):
        import sys
        self.stream = sys.stderr if stream is None else stream
        self.enabled = not quiet and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.label = label

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(width * done / max(total, 1))
        end = "\n" if done >= total else ""
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}{end}")
        self.stream.flush()


WORKSPACE_COLUMNS = (["theta_s_deg", "theta_p_deg", "theta_s", "theta_p", "s0", "F1", "M"]
                     + [f"T{i}" for i in range(1, 5)] + [f"l{i}" for i in range(1, 5)]
                     + [f"T{i}_min" for i in range(1, 5)] + [f"T{i}_max" for i in range(1, 5)]
                     + ["residual", "status", "equilibrium", "feasible", "limiting_cable", "margin"])


def workspace_csv(ws) -> str:
    n = ws.nominal
    feas, lim, margin = ws.feasible, ws.limiting_cable, ws.margin
    rows = ([_num(math.degrees(n.theta_s[k])), _num(math.degrees(n.theta_p[k])), _num(n.theta_s[k]),
             _num(n.theta_p[k]), _num(n.s0[k]), _num(n.F1[k]), _num(n.M[k])]
            + [_num(v) for v in n.tensions[k]] + [_num(v) for v in n.lengths[k]]
            + [_num(v) for v in ws.low[k]] + [_num(v) for v in ws.high[k]]
            + [_num(n.residual[k]), str(n.status[k]), str(bool(ws.equilibrium[k])).lower(),
               str(bool(feas[k])).lower(), str(int(lim[k])), _num(margin[k])]
            for k in range(len(n)))
    return csv_text(WORKSPACE_COLUMNS, rows)


def workspace_files(ws) -> dict[str, bytes | str]:
    """Every file of a workspace report, by name (written together by write_files)."""
    from . import figures
    s = ws.summary()
    ns, np_ = len(ws.theta_s), len(ws.theta_p)
    grid = lambda a: a.reshape(np_, ns, *a.shape[1:])     # noqa: E731  (theta_p rows, theta_s columns)
    name = ws.mechanism.name
    T, L = grid(ws.nominal.tensions), grid(ws.nominal.lengths)
    j = int(np.argmin(np.abs(ws.theta_p - math.radians(20)))) if ws.theta_p[-1] >= math.radians(20) else np_ - 1
    files: dict[str, bytes | str] = {
        "summary.json": to_json(s),
        "poses.csv": workspace_csv(ws),
        "feasibility.png": figures.polar_margin(ws.theta_s, ws.theta_p, grid(ws.margin), grid(ws.feasible),
                                                f"{name}: margin over the payload set ({ws.model})"),
        "cables.png": figures.cable_surfaces(ws.theta_s, ws.theta_p, T, L,
                                             f"{name}: cable lengths and tensions, nominal payload (Fig. 6)"),
        "cables_fixed_bend.png": figures.cable_curves(ws.theta_s, T[j], L[j], ws.theta_p[j],
                                                      f"{name}: nominal payload (Fig. 7)"),
        "tension_measures.png": figures.sum_max_maps(ws.theta_s, ws.theta_p, T,
                                                     f"{name}: T_sum and T_max, nominal payload (Fig. 8)"),
    }
    files["report.md"] = workspace_markdown(ws, s)
    return files


def _fmt(x, spec=".6g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def workspace_markdown(ws, s: dict) -> str:
    from . import __version__
    m = ws.mechanism
    lim = m.limits
    cmin, cmax = s["continuous"]["min_tension"], s["continuous"]["max_tension"]
    rows = [
        ["poses (grid)", f"{s['poses']} = {s['grid'][0]} x {s['grid'][1]}"],
        ["feasible", f"{s['feasible']} ({100 * s['fraction']:.2f} %)"],
        ["no equilibrium for some payload", s["no_equilibrium"]],
        ["min tension (grid)", f"{_fmt(s['min_tension'])} N, cable {s['min_tension_at']['cable']} at "
                               f"θs = {s['min_tension_at']['theta_s_deg']:.2f}°, θp = {s['min_tension_at']['theta_p_deg']:.2f}°"],
        ["max tension (grid)", f"{_fmt(s['max_tension'])} N, cable {s['max_tension_at']['cable']} at "
                               f"θs = {s['max_tension_at']['theta_s_deg']:.2f}°, θp = {s['max_tension_at']['theta_p_deg']:.2f}°"],
        ["min tension (continuous)", f"{_fmt(cmin['tension'])} N, cable {cmin['cable']} at θs = "
                                     f"{cmin['theta_s_deg']:.3f}°, θp = {cmin['theta_p_deg']:.3f}°, m = {cmin['mass']:.4g} kg, h = {cmin['com_height']:.4g} m"],
        ["max tension (continuous)", f"{_fmt(cmax['tension'])} N, cable {cmax['cable']} at θs = "
                                     f"{cmax['theta_s_deg']:.3f}°, θp = {cmax['theta_p_deg']:.3f}°, m = {cmax['mass']:.4g} kg, h = {cmax['com_height']:.4g} m"],
        ["verdict", f"**{s['verdict']}**" + ("" if s["certified"] else
                                               " (the continuous extremes cross a limit the grid respects)")],
        ["worst pose", f"θs = {s['worst_pose']['theta_s_deg']:.2f}°, θp = {s['worst_pose']['theta_p_deg']:.2f}°, "
                       f"cable {s['worst_pose']['cable']}, margin {_fmt(s['worst_pose']['margin'])} N"],
        ["limiting cables of infeasible poses", ", ".join(f"cable {c}: {n}" for c, n in
                                                       s["limiting_cables_of_infeasible"].items()) or "none"],
    ]
    st = s["stats"]
    text = [f"# Workspace report: {m.name}", "",
            f"Model **{ws.model}** ({st['method']}), t0 = {ws.t0:g} m, θp ∈ (0, {s['theta_p_max_deg']:g}°], "
            f"payload set m ∈ [{m.payload.mass[0]:g}, {m.payload.mass[1]:g}] kg, "
            f"h ∈ [{m.payload.com_height[0]:g}, {m.payload.com_height[1]:g}] m, "
            f"tension limits [{lim.tension_min:g}, {'∞' if lim.tension_max is None else format(lim.tension_max, 'g')}] N.",
            "", "A pose is feasible when, for every payload in the set, the equilibrium exists and every "
            "tension is within the limits. The extremes over the payload set come from a 3 × 3 box grid "
            "polished by IPOPT; the continuous extremes from a local IPOPT search over (θs, θp, m, h) "
            "started at the grid's worst poses.", "",
            markdown_table(["quantity", "value"], rows), "",
            "## Figures", "",
            "![feasibility](feasibility.png)", "",
            "Margin to the nearer tension limit (green: inside, red: outside; hatched: infeasible).", "",
            "![cables](cables.png)", "", "![cables at a fixed bend](cables_fixed_bend.png)", "",
            "![T_sum and T_max](tension_measures.png)", "",
            "## Solver statistics", "", "```", to_json(st).strip(), "```", "",
            "## Provenance", "",
            f"neckopt {__version__}; config `{m.source}`, hash `{m.digest}`. Resolved config:", "",
            "```yaml", _yaml(m.as_dict()).strip(), "```", ""]
    return "\n".join(text)


def _yaml(data) -> str:
    import yaml
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def write_files(out_dir: str | Path, files: dict[str, bytes | str]) -> list[Path]:
    """Write a report's files, each atomically; the folder is created as needed."""
    out = Path(out_dir)
    written = []
    for name, data in files.items():
        write_atomic(out / name, data)
        written.append(out / name)
    return written
