"""Writing results: atomic files, CSV rows of solutions, readable tables."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import secrets
import stat
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .config import InputError
from .result import SUCCESS, Solution, Solutions

#: The parasitic motion and loads of SPEC 5 (zero under the paper's Assumption 1).
OUT_OF_PLANE = ("s_perp", "twist", "F_perp", "M_perp", "M_z")


def pose_columns(n: int) -> list[str]:
    """The batch CSV's columns for n cables: the paper's columns first, in their places (T1..Tn,
    l1..ln), then SPEC 5's out-of-plane quantities and the tension distribution."""
    return (["theta_s_deg", "theta_p_deg", "theta_s", "theta_p", "t0", "mass", "com_height",
             "s0", "F1", "F2", "M"] + [f"T{i}" for i in range(1, n + 1)] + [f"l{i}" for i in range(1, n + 1)]
            + ["residual", "spine_residual", "feasible", "status", "iterations"]
            + list(OUT_OF_PLANE) + ["distribution"])


#: The columns on the paper's four-cable layout.
POSE_COLUMNS = pose_columns(4)


def _refuse_target(path: Path) -> None:
    """Refuse to replace a symlink or anything but a regular file (a device, a folder, a FIFO)."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror}") from None
    if stat.S_ISLNK(st.st_mode):
        raise InputError(f"{path}: is a symbolic link; expected a regular file or a new name")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: is not a regular file ({_kind(st.st_mode)}); expected a regular file or a new name")


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


def check_output_dir(path: str | Path, files: Iterable[str] = ()) -> Path:
    """Check, before any computation, that a report folder can be created or written.

    Parameters
    ----------
    path : the folder (existing or to be created).
    files : names of files to be written in it; each must be new or a regular file.

    Raises
    ------
    InputError
        One line naming the path and what is wrong.
    """
    path = Path(path)
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            what = "a regular file" if path.is_file() else _kind(os.lstat(path).st_mode)
            raise InputError(f"{path}: is {what}; expected a folder (or a new name)")
        if not os.access(path, os.W_OK | os.X_OK):
            raise InputError(f"{path}: folder is not writable")
        for name in files:
            _refuse_target(path / name)
        return path
    parent = path.parent
    while not (parent.exists() or parent.is_symlink()):
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{path}: cannot create the folder: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot create the folder: {parent} is not writable")
    return path


def check_output_file(path: str | Path) -> Path:
    """Check, before any computation, that a file can be written atomically at path.

    Raises
    ------
    InputError
        When path is a symlink, a device, a folder or anything but a regular file, or its
        folder cannot be created or written.
    """
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise InputError(f"{path}: expected a file name")
    _refuse_target(path)
    check_output_dir(path.parent)
    return path


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write a file so that readers see the old content or the new, never half of it.

    The file gets mode 0o666 minus the umask, like any new file; a symlink or a non-regular
    file at path is refused (InputError), never replaced. The temporary file is removed on
    any error.
    """
    path = Path(path)
    _refuse_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode() if isinstance(data, str) else data
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            # os.open applies the umask to 0o666 (mkstemp would give 0o600).
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
        except FileExistsError:
            continue
        break
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
        _refuse_target(path)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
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


def _with_success(record: dict, success: bool) -> dict:
    """The record with `success` right after `status` (statuses read the same across commands)."""
    out = {}
    for k, v in record.items():
        out[k] = v
        if k == "status":
            out["success"] = bool(success)
    out.setdefault("success", bool(success))
    return out


def design_record(res) -> dict:
    """The JSON record of a design result: DesignResult.to_dict() plus `success`."""
    return _with_success(res.to_dict(), res.status in SUCCESS)


def workspace_failures(ws) -> np.ndarray:
    """Indices of the grid poses whose solve failed (a numerical failure, not a physical answer)."""
    return np.flatnonzero(np.asarray(ws.nominal.status) == "failed")


def workspace_summary(ws) -> dict:
    """WorkspaceResult.summary() plus `status` ("solved", or "failed" when a grid pose's solve
    failed) and `success`."""
    s = ws.summary()
    failed = workspace_failures(ws)
    status = "failed" if len(failed) else "solved"
    s = {**s, "status": status, "failed_poses": int(len(failed))}
    return _with_success(s, status in SUCCESS)


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def pose_rows(sols: Solutions) -> Iterable[list]:
    """The rows of solutions_csv, in the order of pose_columns."""
    feasible = sols.feasible
    parasitic = [sols.out_of_plane(k) for k in OUT_OF_PLANE]
    for i in range(len(sols)):
        yield ([_num(math.degrees(sols.theta_s[i])), _num(math.degrees(sols.theta_p[i])),
                _num(sols.theta_s[i]), _num(sols.theta_p[i]), _num(sols.t0[i]), _num(sols.mass[i]),
                _num(sols.com_height[i]), _num(sols.s0[i]), _num(sols.F1[i]), _num(sols.F2[i]),
                _num(sols.M[i])] + [_num(v) for v in sols.tensions[i]] + [_num(v) for v in sols.lengths[i]]
               + [_num(sols.residual[i]), _num(sols.spine_residual[i]), str(bool(feasible[i])).lower(),
                  str(sols.status[i]), str(int(sols.iterations[i]))]
               + [_num(v[i]) for v in parasitic] + [sols.distribution])


def csv_text(header: Sequence[str], rows: Iterable[Sequence]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def solutions_csv(sols: Solutions) -> str:
    """One CSV row per pose (pose_columns; the cable count from the tensions' shape)."""
    return csv_text(pose_columns(np.shape(sols.tensions)[1]), pose_rows(sols))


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


def is_general(s: Solution) -> bool:
    """Whether a solution comes from SPEC 5's general model, judged from the solution alone: the
    rod, a non-planar distribution or a cable count other than the paper's four."""
    return s.model == "rod" or s.distribution != "planar" or len(s.tensions) != 4


def solution_text(s: Solution, general: bool | None = None) -> str:
    """A readable summary of one pose.

    Parameters
    ----------
    s : the solution.
    general : whether it was solved by SPEC 5's general model (statics.uses_general); None
        judges from the solution (is_general). The general model adds the distribution and a
        line of the out-of-plane motion and loads; the paper's planar path prints as it always has.
    """
    def f(x, spec=".6g"):
        return "n/a" if not math.isfinite(x) else format(x, spec)
    general = is_general(s) if general is None else general
    lines = [
        f"pose      theta_s = {math.degrees(s.theta_s):g} deg, theta_p = {math.degrees(s.theta_p):g} deg, "
        f"t0 = {s.t0:g} m;  payload m = {s.mass:g} kg at h = {s.com_height:g} m",
        f"model     {s.model} ({s.method})" + (f", distribution {s.distribution}" if general else "")
        + f";  status {s.status}"
        + (f" after {s.iterations} iterations" if s.iterations else "") + (f"  [{s.message}]" if s.message else ""),
        f"spring    s0 = {f(s.s0)} m, F1 = {f(s.F1)} N, F2 = {f(s.F2)} N, M = {f(s.M)} N m",
    ]
    if general:
        # + 0.0 turns the -0.0 of an exactly planar solution into 0.
        lines.append(f"3D spine  s_perp = {f(s.s_perp + 0.0)} m, twist = {f(s.twist + 0.0)} rad ({f(math.degrees(s.twist) + 0.0, '.3g')} deg), "
                     f"F_perp = {f(s.F_perp + 0.0)} N, M_perp = {f(s.M_perp + 0.0)} N m, M_z = {f(s.M_z + 0.0)} N m")
    lines += [
        table(["cable", "tension [N]", "length [m]"],
              [[i + 1, f(t), f(v)] for i, (t, v) in enumerate(zip(s.tensions, s.lengths))]).rstrip(),
        f"residual  {s.residual:.2e} (max abs of the six balance components, N / N m); "
        f"spine {s.spine_residual:.2e} N m",
        f"feasible  {'yes' if s.feasible else 'no'}",
    ]
    if s.limits is not None:
        margins = s.limits["margins"]
        shown = ", ".join(f"{name} {margins[name] * LIMIT_UNITS[name][1]:.4g}"
                          + (f" {LIMIT_UNITS[name][0]}" if LIMIT_UNITS[name][0] else "")
                          for name in margins if margins[name] is not None)
        tau = s.limits["wire_shear_stress"]
        lines.append(f"limits    margins: {shown}" + ("" if tau is None else f"; wire shear stress {tau / 1e6:.4g} MPa")
                     + (f";  FAILS: {', '.join(s.limits['binding'])}" if s.limits["binding"] else ""))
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

    def note(self, text: str) -> None:
        """A line of its own, for runs whose length is not known ahead (the co-design's rounds)."""
        if self.enabled:
            self.stream.write(f"{self.label}: {text}\n")
            self.stream.flush()


def workspace_columns(n: int) -> list[str]:
    """poses.csv's columns for n cables: the paper's first, in their places, then SPEC 5's
    out-of-plane quantities of the nominal payload."""
    cables = range(1, n + 1)
    return (["theta_s_deg", "theta_p_deg", "theta_s", "theta_p", "s0", "F1", "M"]
            + [f"T{i}" for i in cables] + [f"l{i}" for i in cables]
            + [f"T{i}_min" for i in cables] + [f"T{i}_max" for i in cables]
            + ["residual", "status", "equilibrium", "feasible", "limiting_cable", "margin"] + list(OUT_OF_PLANE)
            + ["feasible_any"])


#: The columns on the paper's four-cable layout.
WORKSPACE_COLUMNS = workspace_columns(4)


def workspace_csv(ws) -> str:
    """poses.csv of a workspace report (the cable count from the tensions' shape)."""
    n = ws.nominal
    feas, lim, margin = ws.feasible, ws.limiting_cable, ws.margin
    parasitic = [n.out_of_plane(k) for k in OUT_OF_PLANE]
    # Empty where the existence criterion was not decided (the planar-only elastica).
    any_ = [""] * len(n) if ws.feasible_any is None else [str(bool(v)).lower() for v in ws.feasible_any]
    rows = ([_num(math.degrees(n.theta_s[k])), _num(math.degrees(n.theta_p[k])), _num(n.theta_s[k]),
             _num(n.theta_p[k]), _num(n.s0[k]), _num(n.F1[k]), _num(n.M[k])]
            + [_num(v) for v in n.tensions[k]] + [_num(v) for v in n.lengths[k]]
            + [_num(v) for v in ws.low[k]] + [_num(v) for v in ws.high[k]]
            + [_num(n.residual[k]), str(n.status[k]), str(bool(ws.equilibrium[k])).lower(),
               str(bool(feas[k])).lower(), str(int(lim[k])), _num(margin[k])]
            + [_num(v[k]) for v in parasitic] + [any_[k]]
            for k in range(len(n)))
    return csv_text(workspace_columns(np.shape(n.tensions)[1]), rows)


#: The files of a workspace report (workspace_files), so that their paths can be checked first.
WORKSPACE_FILES = ("summary.json", "poses.csv", "feasibility.png", "cables.png", "cables_fixed_bend.png",
                   "tension_measures.png", "report.md")


def workspace_files(ws) -> dict[str, bytes | str]:
    """Every file of a workspace report, by name (written together by write_files)."""
    from . import figures
    s = workspace_summary(ws)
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
    if not ws.searched:      # the general model: the out-of-plane motion Assumption 1 sets to zero
        files["parasitic.png"] = figures.parasitic_maps(
            ws.theta_s, ws.theta_p, grid(ws.parasitic["s_perp"][0]), grid(ws.parasitic["twist"][0]),
            f"{name}: largest |s_perp| and |twist| over the payload set ({ws.model})")
    files["report.md"] = workspace_markdown(ws, s)
    return files


def _fmt(x, spec=".6g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


#: Units of the limits' margins (issue 14) in reports.
LIMIT_UNITS = {"clearance": ("mm", 1e3), "cable_distance": ("mm", 1e3), "shear_stress": ("MPa", 1e-6),
               "coil_gap": ("mm", 1e3), "buckling": ("", 1.0)}


def limits_text(s: dict) -> str:
    """One line of a limits summary (limits.summary): the least margin of each limit checked and
    the poses failing it."""
    parts = []
    for name, least in s["min_limit_margins"].items():
        if least is None:
            continue
        unit, k = LIMIT_UNITS[name]
        fails = s["limit_failures"][name]
        parts.append(f"{name} ≥ {least * k:.4g}{(' ' + unit) if unit else ''}"
                     + (f" (**{fails} poses fail**)" if fails else ""))
    return "; ".join(parts) + (f"; binding: {', '.join(s['binding_limits'])}" if s["binding_limits"]
                               else "; none binds")


def workspace_markdown(ws, s: dict) -> str:
    from . import __version__
    m = ws.mechanism
    lim = m.limits
    cmin, cmax = s["continuous"]["min_tension"], s["continuous"]["max_tension"]
    rows = [
        ["poses (grid)", f"{s['poses']} = {s['grid'][0]} x {s['grid'][1]}"],
        ["feasible", f"{s['feasible']} ({100 * s['fraction']:.2f} %) with the {s['distribution']} distribution"],
        ["feasible with some distribution (feasible_any)",
         "not decided" + (f" ({s['feasible_any_reason']})" if s["feasible_any_reason"] else "")
         if s["feasible_any"] is None else
         f"{s['feasible_any']} ({100 * s['fraction_any']:.2f} %)"
         + (f"; {s['feasible_any_reason']}" if s["feasible_any_reason"] else "")],
        ["no equilibrium for some payload", s["no_equilibrium"]],
        ["min tension (grid)", f"{_fmt(s['min_tension'])} N, cable {s['min_tension_at']['cable']} at "
                               f"θs = {s['min_tension_at']['theta_s_deg']:.2f}°, θp = {s['min_tension_at']['theta_p_deg']:.2f}°"],
        ["max tension (grid)", f"{_fmt(s['max_tension'])} N, cable {s['max_tension_at']['cable']} at "
                               f"θs = {s['max_tension_at']['theta_s_deg']:.2f}°, θp = {s['max_tension_at']['theta_p_deg']:.2f}°"],
        ["min tension (continuous)", f"{_fmt(cmin['tension'])} N, cable {cmin['cable']} at θs = "
                                     f"{cmin['theta_s_deg']:.3f}°, θp = {cmin['theta_p_deg']:.3f}°, m = {cmin['mass']:.4g} kg, h = {cmin['com_height']:.4g} m"],
        ["max tension (continuous)", f"{_fmt(cmax['tension'])} N, cable {cmax['cable']} at θs = "
                                     f"{cmax['theta_s_deg']:.3f}°, θp = {cmax['theta_p_deg']:.3f}°, m = {cmax['mass']:.4g} kg, h = {cmax['com_height']:.4g} m"],
        ["verdict", f"**{s['verdict']}**" + ("" if s["certified"] or not ws.searched else
                                               " (the continuous extremes cross a limit the grid respects)")],
        ["worst pose", f"θs = {s['worst_pose']['theta_s_deg']:.2f}°, θp = {s['worst_pose']['theta_p_deg']:.2f}°, "
                       f"cable {s['worst_pose']['cable']}, margin {_fmt(s['worst_pose']['margin'])} N"],
        ["limiting cables of infeasible poses", ", ".join(f"cable {c}: {n}" for c, n in
                                                       s["limiting_cables_of_infeasible"].items()) or "none"],
        *([["limits of the spring and the cables", limits_text(s)]] if "limit_failures" in s else []),
    ]
    st = s["stats"]
    text = [f"# Workspace report: {m.name}", "",
            f"Model **{ws.model}** ({st['method']}), t0 = {ws.t0:g} m, θp ∈ (0, {s['theta_p_max_deg']:g}°], "
            f"payload set m ∈ [{m.payload.mass[0]:g}, {m.payload.mass[1]:g}] kg, "
            f"h ∈ [{m.payload.com_height[0]:g}, {m.payload.com_height[1]:g}] m, "
            f"tension limits [{lim.tension_min:g}, {'∞' if lim.tension_max is None else format(lim.tension_max, 'g')}] N.",
            "", "A pose is feasible when, for every payload in the set, the equilibrium exists and every "
            "tension is within the limits. " + (
                "The extremes over the payload set come from a 3 × 3 box grid polished by IPOPT; the "
                "continuous extremes from a local IPOPT search over (θs, θp, m, h) started at the grid's "
                "worst poses." if ws.searched else
                "The extremes over the payload set come from its 3 × 3 box grid (not polished, no "
                "continuous search or certificate on SPEC 5's general model): the verdict rests on the "
                "grids."), "",
            markdown_table(["quantity", "value"], rows), "",
            "## Figures", "",
            "![feasibility](feasibility.png)", "",
            "Margin to the nearer tension limit (green: inside, red: outside; hatched: infeasible).", "",
            "![cables](cables.png)", "", "![cables at a fixed bend](cables_fixed_bend.png)", "",
            "![T_sum and T_max](tension_measures.png)", "",
            *(() if ws.searched else ("![out-of-plane offset and twist](parasitic.png)", "")),
            "## Solver statistics", "", "```", to_json(st).strip(), "```", "",
            "## Provenance", "",
            f"neckopt {__version__}; config `{m.source}`, hash `{m.digest}`. Resolved config:", "",
            "```yaml", _yaml(m.as_dict()).strip(), "```", ""]
    return "\n".join(text)


#: The files `neckopt workspace --stiffness` adds to a workspace report (stiffness_files).
STIFFNESS_FILES = ("stiffness.csv", "stiffness.png")
STIFFNESS_COLUMNS = ["theta_s_deg", "theta_p_deg", "theta_s", "theta_p", "translation", "translation_x",
                     "translation_y", "translation_z", "translation_ratio", "rotation", "rotation_x", "rotation_y",
                     "rotation_z", "rotation_ratio", "conditioning", "stable", "status"]


def stiffness_files(ws, sm) -> dict[str, bytes | str]:
    """The stiffness map `sm` over the grid of the workspace `ws` (forward.stiffness_at(ws.mechanism,
    ws.nominal)): stiffness.csv, stiffness.png, and summary.json and report.md with its summary
    (under "stiffness") to replace workspace_files' own.

    stiffness.csv per pose: the softest translational compliance (m/N) and its direction, the
    softest rotational compliance (rad/(N m)) and its axis (base components), each with the second
    largest eigenvalue over it, the conditioning (N/m), the stability verdict and the status.
    """
    from . import figures
    rows = ([_num(math.degrees(sm.theta_s[k])), _num(math.degrees(sm.theta_p[k])), _num(sm.theta_s[k]),
             _num(sm.theta_p[k]), _num(sm.translation[k]), *map(_num, sm.translation_dir[k]),
             _num(sm.translation_ratio[k]), _num(sm.rotation[k]), *map(_num, sm.rotation_axis[k]),
             _num(sm.rotation_ratio[k]), _num(sm.conditioning[k]), str(bool(sm.stable[k])).lower(), sm.status[k]]
            for k in range(len(sm.status)))
    ns, np_ = len(ws.theta_s), len(ws.theta_p)
    grid = lambda a: a.reshape(np_, ns, *a.shape[1:])     # noqa: E731  (theta_p rows, theta_s columns)
    # The tilt plane, x = theta_p cos theta_s, y = theta_p sin theta_s (deg): base x and y, so that a
    # direction's horizontal part is drawn as it points.
    TS, TP = np.meshgrid(np.append(ws.theta_s, ws.theta_s[0] + 2 * math.pi), np.degrees(ws.theta_p))
    X, Y = TP * np.cos(TS), TP * np.sin(TS)
    closed = lambda a: np.concatenate([a, a[:, :1]], axis=1)     # noqa: E731
    fig = figures._figure(figsize=(12.5, 5.4), layout="constrained")
    step_s, step_p = max(1, ns // 24), max(1, np_ // 8)
    for n, (value, vec, ratio, scale, label) in enumerate((
            (sm.translation, sm.translation_dir, sm.translation_ratio, 1e3, "softest translation [mm/N]"),
            (sm.rotation, sm.rotation_axis, sm.rotation_ratio, 1.0, "softest rotation [rad/(N m)]"))):
        ax = fig.add_subplot(1, 2, n + 1)
        Z = closed(grid(value * scale))
        mesh = ax.pcolormesh(X, Y, np.ma.masked_invalid(Z), shading="gouraud", cmap="viridis")
        fig.colorbar(mesh, ax=ax, shrink=0.85, label=label)
        # ticks: the direction's horizontal part times (1 - second / largest eigenvalue), so an
        # isotropic block (no preferred direction) shows none
        weight = np.clip(1 - np.nan_to_num(grid(ratio)), 0, 1)[::step_p, ::step_s]
        V = grid(vec)[::step_p, ::step_s]
        ax.quiver(X[:, :ns][::step_p, ::step_s], Y[:, :ns][::step_p, ::step_s],
                  V[..., 0] * weight, V[..., 1] * weight, pivot="middle", headwidth=1, headlength=0,
                  headaxislength=0, minlength=0, scale=30, width=0.004, color="white")
        ax.set_aspect("equal")
        ax.set(xlabel="θp cos θs [deg]", ylabel="θp sin θs [deg]",
               title=label.split(" [")[0] + ", its direction's horizontal part (ticks)")
    unsolved = int((~sm.solved).sum())
    fig.suptitle(f"{ws.mechanism.name}: compliance at o, commands held ({sm.model}, t0 = {sm.t0:g} m"
                 + (f"; {unsolved} pose(s) without an answer, blank" if unsolved else "") + ")")
    s = {**workspace_summary(ws), "stiffness": sm.summary()}
    st = s["stiffness"]
    lines = ["", "## Stiffness (forward statics, `--stiffness`)", "",
             "The compliance at o of the forward equilibrium at each grid pose's commands (the nominal "
             "payload, the commands held): colour the softest direction's compliance, ticks its "
             "horizontal part scaled by 1 − (second / largest eigenvalue), so that no tick means no "
             "preferred direction. Per pose: `stiffness.csv`.", "", "![stiffness](stiffness.png)", ""]
    if st["softest_translation"] is not None:
        t, r = st["softest_translation"], st["softest_rotation"]
        lines += [markdown_table(["quantity", "value"], [
            ["poses solved / stable", f"{st['solved']} / {st['stable']} of {st['poses']}"],
            ["softest translation", f"{t['compliance']:.4g} m/N at θs = {t['theta_s_deg']:.2f}°, θp = "
                                    f"{t['theta_p_deg']:.2f}°, along ({', '.join(f'{v:.3f}' for v in t['direction'])})"],
            ["softest translation over the grid", f"{st['translation_range'][0]:.4g} – {st['translation_range'][1]:.4g} m/N"],
            ["softest rotation", f"{r['compliance']:.4g} rad/(N m) at θs = {r['theta_s_deg']:.2f}°, θp = "
                                 f"{r['theta_p_deg']:.2f}°, about ({', '.join(f'{v:.3f}' for v in r['axis'])})"],
            ["softest rotation over the grid", f"{st['rotation_range'][0]:.4g} – {st['rotation_range'][1]:.4g} rad/(N m)"],
            ["largest conditioning, max dT_i/dL_j", f"{st['max_conditioning']['value']:.4g} N/m"]]), ""]
    else:
        lines += ["No grid pose has a forward answer: " + ", ".join(f"{n} {k}" for k, n in st["statuses"].items())
                  + ".", ""]
    return {"summary.json": to_json(s), "stiffness.csv": csv_text(STIFFNESS_COLUMNS, rows),
            "stiffness.png": figures._png(fig), "report.md": workspace_markdown(ws, s) + "\n".join(lines)}


def _yaml(data) -> str:
    import yaml
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def write_files(out_dir: str | Path, files: dict[str, bytes | str]) -> list[Path]:
    """Write a report's files, each atomically; the folder is created as needed."""
    out = Path(out_dir)
    for name in files:          # refuse before writing any, so no report is left half-replaced
        _refuse_target(out / name)
    written = []
    for name, data in files.items():
        write_atomic(out / name, data)
        written.append(out / name)
    return written
