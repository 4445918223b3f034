"""The `neckopt` command line: parse, call the API, print. No physics here.

Exit codes: 0 success, 1 solver failure, 2 bad input (one line, no traceback).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from . import api
from .config import InputError


class UsageError(Exception):
    """Bad command-line input: one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def _grid(text: str) -> tuple[int, int]:
    try:
        return api.parse_grid(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--grid {text!r}: {err}") from None


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="neckopt", description="Design tool for cable-driven necks with a spring spine.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("solve", help="inverse position + statics of one pose or a batch")
    s.add_argument("config")
    s.add_argument("--theta-s", type=float, help="bending direction, deg")
    s.add_argument("--theta-p", type=float, help="bending amplitude, deg")
    s.add_argument("--t0", type=float, help="height of the platform origin, m (default: config)")
    s.add_argument("--model", choices=api.MODELS, default="linear")
    s.add_argument("--method", choices=("closed-form", "ipopt", "newton"),
                   help="default: closed-form (linear), ipopt (elastica)")
    s.add_argument("--mass", type=float, help="payload mass, kg (default: config nominal)")
    s.add_argument("--com-height", type=float, help="payload centre of mass above o, m")
    s.add_argument("--poses", help="CSV with columns theta_s_deg, theta_p_deg[, t0]")
    s.add_argument("--out", help="with --poses: write the CSV here instead of stdout")
    s.add_argument("--json", action="store_true")

    w = sub.add_parser("workspace", help="wrench-feasible workspace of one or more configs")
    w.add_argument("configs", nargs="+", metavar="CONFIG")
    w.add_argument("--grid", type=_grid, default=(72, 30), help="NSxNP (default 72x30)")
    w.add_argument("--theta-p-max", type=float, help="largest bend, deg (default: config)")
    w.add_argument("--t0", type=float, help="m (default: config)")
    w.add_argument("--model", choices=api.MODELS, default="linear")
    w.add_argument("--json", action="store_true")
    w.add_argument("--out", help="write report.md, poses.csv, summary.json and figures here")
    w.add_argument("--quiet", action="store_true", help="no progress bar")

    d = sub.add_parser("design", help="optimal anchor radii (a, b)")
    d.add_argument("config")
    d.add_argument("--objective", choices=("average", "minmax"), required=True)
    d.add_argument("--measure", choices=("sum", "max"), required=True)
    d.add_argument("--model", choices=api.MODELS, default="linear")
    d.add_argument("--json", action="store_true")
    d.add_argument("--out", help="write report.md, summary.json and surface.png here")

    r = sub.add_parser("run", help="run a study file from problems/")
    r.add_argument("study")
    r.add_argument("--quiet", action="store_true", help="no progress bar")

    b = sub.add_parser("bench", help="time neckopt against plain numpy/scipy baselines")
    b.add_argument("config", nargs="?", default=None, help="default: the prototype (configs/gao2012.yaml)")
    b.add_argument("--quick", action="store_true", help="a seconds-long smoke run (small workloads)")
    b.add_argument("--json", action="store_true")
    b.add_argument("--out", help="markdown table here (default: results/benchmarks.md for a full run, "
                                 "none for --quick)")

    c = sub.add_parser("config", help="print the resolved config and derived spring quantities")
    c.add_argument("config")
    c.add_argument("--json", action="store_true")
    return p


def _read_poses(path: str) -> tuple[list[float], list[float], list[float] | None]:
    """theta_s_deg, theta_p_deg[, t0] columns; errors name the file, line and column."""
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise UsageError(f"{path}: cannot read: {err.strerror}") from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip() for h in (reader.fieldnames or [])]
    reader.fieldnames = header
    for need in ("theta_s_deg", "theta_p_deg"):
        if need not in header:
            raise UsageError(f"{path}: missing column '{need}' (have: {', '.join(header) or 'none'}); "
                             "expected columns theta_s_deg, theta_p_deg[, t0]")
    unknown = set(header) - {"theta_s_deg", "theta_p_deg", "t0"}
    if unknown:
        raise UsageError(f"{path}: unknown column '{sorted(unknown)[0]}'; expected theta_s_deg, theta_p_deg[, t0]")
    cols: dict[str, list[float]] = {h: [] for h in header}
    for line, row in enumerate(reader, start=2):
        for h in header:
            raw = (row.get(h) or "").strip()
            try:
                value = float(raw)
            except ValueError:
                raise UsageError(f"{path}: line {line}, column {h} = {raw!r}: expected a number") from None
            if not math.isfinite(value):
                raise UsageError(f"{path}: line {line}, column {h} = {raw!r}: expected a finite number")
            cols[h].append(value)
    if not cols["theta_s_deg"]:
        raise UsageError(f"{path}: no poses (expected at least one data row)")
    return cols["theta_s_deg"], cols["theta_p_deg"], cols.get("t0")


def _cmd_solve(args) -> int:
    mech = api.load_config(args.config)
    if args.poses is None:
        if args.theta_s is None or args.theta_p is None:
            raise UsageError("neckopt solve: give --theta-s DEG and --theta-p DEG, or --poses FILE.csv")
        if args.out:
            raise UsageError("neckopt solve: --out goes with --poses (a single pose prints to stdout)")
        sol = api.solve(mech, math.radians(args.theta_s), math.radians(args.theta_p), args.t0,
                        model=args.model, method=args.method, mass=args.mass, com_height=args.com_height)
        print(api.to_json(sol.to_dict()) if args.json else api.solution_text(sol), end="")
        if sol.status == "failed":
            print(f"neckopt solve: pose theta_s={args.theta_s:g} deg, theta_p={args.theta_p:g} deg: "
                  f"solver failed ({sol.message})", file=sys.stderr)
            return 1
        return 0
    if args.theta_s is not None or args.theta_p is not None:
        raise UsageError("neckopt solve: give either --poses or --theta-s/--theta-p, not both")
    ts, tp, t0 = _read_poses(args.poses)
    if t0 is None:
        t0 = args.t0
    sols = api.solve_poses(mech, [math.radians(v) for v in ts], [math.radians(v) for v in tp], t0,
                           model=args.model, method=args.method, mass=args.mass,
                           com_height=args.com_height)
    if args.json:
        text = api.to_json([s.to_dict() for s in sols])
    else:
        text = api.solutions_csv(sols)
    if args.out:
        api.write_atomic(args.out, text)
    else:
        print(text, end="")
    failed = [i for i, st in enumerate(sols.status) if st == "failed"]
    if failed:
        i = failed[0]
        print(f"neckopt solve: {len(failed)} pose(s) failed, first at row {i + 2} of {args.poses} "
              f"(theta_s={ts[i]:g} deg, theta_p={tp[i]:g} deg): {sols.messages[i]}", file=sys.stderr)
        return 1
    return 0


def _cmd_workspace(args) -> int:
    if args.theta_p_max is not None and not 0 < args.theta_p_max < 90:
        raise UsageError(f"--theta-p-max {args.theta_p_max:g}: expected a bend in (0, 90) deg")
    mechs = [api.load_config(c) for c in args.configs]      # all inputs checked before any work
    names = [m.name for m in mechs]
    if args.out and len(set(names)) < len(names):
        raise UsageError(f"--out with several configs needs distinct config names (have {', '.join(names)})")
    results = []
    for mech in mechs:
        ws = api.workspace(mech, args.grid, model=args.model, t0=args.t0,
                           theta_p_max=None if args.theta_p_max is None else math.radians(args.theta_p_max),
                           progress=api.Progress(f"workspace {mech.name}", quiet=args.quiet))
        results.append(ws)
        if args.out:
            folder = Path(args.out) if len(mechs) == 1 else Path(args.out) / mech.name
            api.write_files(folder, api.workspace_files(ws))
    summaries = [r.summary() for r in results]
    header = ["config", "poses", "feasible", "fraction", "min T [N]", "max T [N]", "cont. min T", "cont. max T",
              "limiting cable", "verdict"]
    rows = [[s["config"], s["poses"], s["feasible"], f"{s['fraction']:.4f}", f"{s['min_tension']:.6g}",
             f"{s['max_tension']:.6g}", f"{s['continuous_min_tension']:.6g}",
             f"{s['continuous_max_tension']:.6g}", s["limiting_cable"], s["verdict"]] for s in summaries]
    if args.out and len(mechs) > 1:
        api.write_atomic(Path(args.out) / "comparison.md", "# Workspace comparison\n\n" + api.markdown_table(header, rows))
    if args.json:
        print(api.to_json(summaries[0] if len(summaries) == 1 else summaries), end="")
    else:
        print(api.table(header, rows), end="")
    return 0


def _cmd_design(args) -> int:
    mech = api.load_config(args.config)
    res = api.design(mech, args.objective, args.measure, args.model)
    if args.out:
        api.write_files(args.out, api.design_files(res, mech, api.design_surface(res, mech)))
    if args.json:
        print(api.to_json(res.to_dict()), end="")
    else:
        print(f"{args.objective} T_{args.measure}: a* = {res.a:.6f} m, b* = {res.b:.6f} m, "
              f"value {res.value:.6f} N ({res.status}, {res.iterations} iterations, {res.seconds:.2f} s)")
    if res.status not in ("solved", "acceptable"):
        print(f"neckopt design: {args.objective}/{args.measure} on {args.config}: {res.status}", file=sys.stderr)
        return 1
    return 0


def _cmd_run(args) -> int:
    for folder in api.run_study(args.study, quiet=args.quiet):
        print(f"wrote {folder}")
    return 0


def _cmd_bench(args) -> int:
    mech = api.load_config(args.config or api.PROTOTYPE_CONFIG)
    out = args.out or (None if args.quick else "results/benchmarks.md")

    def show(t):
        if not args.json:
            print(f"{t.name:20s} neckopt {t.neckopt_s * 1e3:9.2f} ms  baseline {t.baseline_s * 1e3:10.1f} ms  "
                  f"ratio {t.ratio:8.1f}x  (target {t.target})  agree {'yes' if t.agree else 'NO'}", flush=True)
    timings = api.bench_run(mech, args.quick, show)
    info = api.bench_machine()
    if out:
        api.write_atomic(out, api.bench_markdown(timings, info, args.quick))
    if args.json:
        print(api.to_json({"machine": info, "workloads": [t.to_dict() for t in timings]}), end="")
    elif out:
        print(f"wrote {out}")
    return 0 if all(t.agree for t in timings) else 1


def _cmd_config(args) -> int:
    mech = api.load_config(args.config)
    info = api.describe(mech)
    if args.json:
        print(api.to_json({"config": mech.as_dict(), "derived": info, "hash": mech.digest}), end="")
        return 0
    print(f"# {mech.name}  ({mech.source}, config hash {mech.digest})")
    print(api.yaml_text(mech.as_dict()), end="")
    print("# derived")
    units = api.DERIVED_UNITS
    for k, v in info.items():
        print(f"{k:28s} {v:.6g} {units.get(k, '')}".rstrip())
    return 0


COMMANDS = {"solve": _cmd_solve, "workspace": _cmd_workspace, "run": _cmd_run, "design": _cmd_design,
            "bench": _cmd_bench, "config": _cmd_config}


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except (UsageError, InputError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
