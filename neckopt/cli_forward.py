"""`neckopt forward`: commanded cable lengths (or motor angles) -> pose, tensions, slack (SPEC 6).

Exit codes as the rest of the command line: 0 solved (an all-slack answer included, reported in
its status), 1 a command without an equilibrium (the reason on stderr), 2 bad input (one line).
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import re
import sys

import numpy as np

from . import forward
from .config import InputError

_NEGATIVE_LIST = re.compile(r"^-(?:\d|\.\d|inf|nan)[\w.+\-,]*$", re.IGNORECASE)
SCALARS = ("t0", "s0", "s_perp", "F1", "F_perp", "F2", "M", "M_perp", "M_z")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `forward` command to an argparse subparsers object."""
    f = subparsers.add_parser("forward", help="forward statics: cable lengths -> pose, tensions, slack cables")
    # "--wrench -1,0,0,0,0,0": a list of numbers led by a minus sign is a value, not an option
    f._negative_number_matcher = _NEGATIVE_LIST
    f.add_argument("config")
    given = f.add_mutually_exclusive_group(required=True)
    given.add_argument("--lengths", help="commanded lengths L1,...,LN, m (anchor to anchor)")
    given.add_argument("--motor-angles", help="motor angles DEG,... (needs the config's actuation: section)")
    given.add_argument("--lengths-csv", help="CSV of commands, one row of N lengths (m) each, solved in order")
    f.add_argument("--out", help="with --lengths-csv: write the CSV here instead of stdout")
    f.add_argument("--model", choices=forward.SPINES, default="linear")
    f.add_argument("--mass", help="payload mass, kg (default: config nominal)")
    f.add_argument("--com-height", help="payload centre of mass above o, m")
    f.add_argument("--wrench", help="FX,FY,FZ,MX,MY,MZ on the platform at o, base frame (N, N m)")
    f.add_argument("--json", action="store_true")
    return f


def _numbers(text: str, what: str, count: int | None = None) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(f"{what} {text!r}: expected comma-separated numbers") from None
    if count is not None and len(values) != count:
        raise InputError(f"{what} {text!r}: {len(values)} values given, expected {count}")
    if not np.isfinite(values).all():
        raise InputError(f"{what} {text!r}: expected finite numbers")
    return values


def _scalar(text: str | None, what: str) -> float | None:
    return None if text is None else float(_numbers(text, what, 1)[0])


def _read_csv(path: str, n: int) -> np.ndarray:
    """Rows of n lengths; a first line that is not numbers is a header."""
    try:
        with open(path, newline="") as fh:
            lines = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read the commands ({getattr(err, 'strerror', None) or err})") from None
    rows = []
    for k, line in enumerate(lines, start=1):
        if not line or all(not c.strip() for c in line):
            continue
        try:
            values = [float(c) for c in line]
        except ValueError:
            if k == 1:
                continue
            raise InputError(f"{path}: line {k} = {','.join(line)[:60]!r}: expected {n} numbers (m)") from None
        if len(values) != n or not all(math.isfinite(v) and v > 0 for v in values):
            raise InputError(f"{path}: line {k}: expected {n} finite positive lengths (m), one per cable")
        rows.append(values)
    if not rows:
        raise InputError(f"{path}: no commands (expected rows of {n} lengths, m)")
    return np.array(rows)


def _csv(results) -> str:
    n = len(results[0].tensions)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["theta_s_deg", "theta_p_deg", *SCALARS[:3], "twist_deg", *SCALARS[3:],
                *(f"T{i + 1}" for i in range(n)), *(f"l{i + 1}" for i in range(n)),
                *(f"slack{i + 1}" for i in range(n)), "residual", "conditioning", "stable", "status"])
    for r in results:
        w.writerow([repr(math.degrees(r.theta_s)), repr(math.degrees(r.theta_p)),
                    *(repr(getattr(r, k)) for k in SCALARS[:3]), repr(math.degrees(r.twist)),
                    *(repr(getattr(r, k)) for k in SCALARS[3:]), *map(repr, r.tensions), *map(repr, r.lengths),
                    *(int(s) for s in r.slack), repr(r.residual), repr(r.conditioning), int(r.stable), r.status])
    return buf.getvalue()


def _text(r) -> str:
    head = f"status: {r.status}" + (f" ({r.message})" if r.message and r.success else "")
    if not r.success:
        return head + "\n"         # the reason goes to stderr
    lines = [head,
             f"theta_s = {math.degrees(r.theta_s):.6g} deg, theta_p = {math.degrees(r.theta_p):.6g} deg, "
             f"t0 = {r.t0:.6g} m, twist = {math.degrees(r.twist):.3g} deg",
             f"s0 = {r.s0:.6g} m, s_perp = {r.s_perp:.3g} m",
             "tensions (N): " + ", ".join(f"{t:.6g}" for t in r.tensions),
             "slack: " + ", ".join(str(i + 1) for i, s in enumerate(r.slack) if s) if any(r.slack) else "slack: none",
             f"residual = {r.residual:.3g} N, conditioning = {r.conditioning:.4g} N/m, stable = {r.stable}"]
    return "\n".join(lines) + "\n"


def run(args) -> int:
    """Run `neckopt forward`; returns the exit code."""
    try:
        return _run(args)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


def _run(args) -> int:
    from .api import check_output_file, load_config, to_json, write_atomic
    mech = load_config(args.config)
    n = mech.n_cables
    forward.check_forward(mech, args.model)
    mass, com_height = _scalar(args.mass, "--mass"), _scalar(args.com_height, "--com-height")
    if mass is not None and mass < 0:
        raise InputError(f"--mass {args.mass!r}: expected a mass >= 0 kg")
    wrench = None if args.wrench is None else _numbers(args.wrench, "--wrench", 6)
    if args.out and not args.lengths_csv:
        raise InputError("neckopt forward: --out goes with --lengths-csv (a single command prints to stdout)")
    if args.lengths_csv:
        rows = _read_csv(args.lengths_csv, n)
        if args.out:
            check_output_file(args.out)
    elif args.motor_angles is not None:
        rows = forward.motor_lengths(mech, np.radians(_numbers(args.motor_angles, "--motor-angles", n)))[None]
    else:
        rows = forward.check_lengths(mech, _numbers(args.lengths, "--lengths"), "--lengths")[None]
    results = forward.solve_trajectory(mech, rows, model=args.model, mass=mass, com_height=com_height,
                                       wrench=wrench)
    if args.lengths_csv:
        text = to_json([r.to_dict() for r in results]) if args.json else _csv(results)
        if args.out:
            write_atomic(args.out, text)
        else:
            print(text, end="")
    else:
        print(to_json(results[0].to_dict()) if args.json else _text(results[0]), end="")
    bad = [k for k, r in enumerate(results) if not r.success]
    if bad:
        k = bad[0]
        where = f"{len(bad)} of {len(results)} command(s) not solved, first row {k + 1}: " if args.lengths_csv else ""
        print(f"neckopt forward: {where}{results[k].status}: {results[k].message}", file=sys.stderr)
        return 1
    return 0
