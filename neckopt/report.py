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
