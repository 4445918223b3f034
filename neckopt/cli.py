"""The `neckopt` command line: parse, call the API, print. No physics here.

Exit codes: 0 when every requested pose or study succeeded; 1 when one did not (one line naming
the pose and the reason; the records are still printed); 2 for bad input (one line, no
traceback), checked before any computation, output paths included; 130 when interrupted.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import re
import signal
import sys
import threading
from pathlib import Path

#: neckopt.api, imported by main() once its interrupt handler is in place (loading CasADi takes
#: a noticeable time, and a Ctrl-C then must still end as "interrupted"). Nothing above it imports
#: numpy: its OpenBLAS starts a thread, which would take the SIGINT that _import_api holds back.
api = None

#: Largest --poses file read (a pose is ~20 bytes: millions of poses).
MAX_POSES_BYTES = 64 * 2**20

#: The files `design --out` writes (design.design_files), checked before computing.
DESIGN_FILES = ("summary.json", "report.md", "surface.png")

_REASONS = {"no_equilibrium": "no equilibrium for this payload", "buckled": "the spring buckles",
            "singular": "singular cable configuration", "failed": "solver failed"}


class UsageError(Exception):
    """Bad command-line input: one line, exit 2."""


# argparse takes only '-5' and '-.5' for negative numbers; '-1e-300' or '-inf' would be read as an
# unknown option ("expected one argument"). No neckopt option looks like a number, so any
# number-like token is a value.
_NEGATIVE_NUMBER = re.compile(r"^-(?:(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?|inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """Errors as UsageError (one line, exit 2); negative numbers of any spelling are values."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return value


def _mass(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a mass >= 0 kg")
    return value


def _grid(text: str) -> tuple[int, int]:
    try:
        return api.parse_grid(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--grid {text!r}: {err}") from None


def _add_distribution(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--distribution", choices=api.DISTRIBUTIONS,
                        help="tension distribution of a redundant layout (SPEC 5; default: planar on the "
                             "paper's layout and for the elastica, min-norm elsewhere)")


def _parser() -> argparse.ArgumentParser:
    from . import __version__
    p = _Parser(prog="neckopt", description="Design tool for cable-driven necks with a spring spine.")
    p.add_argument("--version", action="version", version=f"neckopt {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("solve", help="inverse position + statics of one pose or a batch")
    s.add_argument("config")
    s.add_argument("--theta-s", type=_number, help="bending direction, deg")
    s.add_argument("--theta-p", type=_number, help="bending amplitude, deg")
    s.add_argument("--t0", type=_number, help="height of the platform origin, m (default: config)")
    s.add_argument("--model", choices=api.MODELS, default="linear")
    s.add_argument("--method", choices=("closed-form", "ipopt", "newton"),
                   help="default: closed-form (linear), ipopt (elastica); newton for the general model "
                        "(rod, a non-paper layout or a non-planar distribution)")
    _add_distribution(s)
    s.add_argument("--mass", type=_mass, help="payload mass, kg (default: config nominal)")
    s.add_argument("--com-height", type=_number, help="payload centre of mass above o, m")
    s.add_argument("--poses", help="CSV with columns theta_s_deg, theta_p_deg[, t0]")
    s.add_argument("--out", help="with --poses: write the CSV here instead of stdout")
    s.add_argument("--json", action="store_true")

    w = sub.add_parser("workspace", help="wrench-feasible workspace of one or more configs")
    w.add_argument("configs", nargs="+", metavar="CONFIG")
    w.add_argument("--grid", type=_grid, default=(72, 30), help="NSxNP (default 72x30)")
    w.add_argument("--theta-p-max", type=_number, help="largest bend, deg (default: config)")
    w.add_argument("--t0", type=_number, help="m (default: config)")
    w.add_argument("--model", choices=api.MODELS, default="linear")
    _add_distribution(w)
    w.add_argument("--json", action="store_true")
    w.add_argument("--out", help="write report.md, poses.csv, summary.json and figures here")
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.add_argument("--stiffness", action="store_true",
                   help="also the forward compliance over the grid (linear or rod spine): stiffness.csv, "
                        "stiffness.png and the summary's 'stiffness' key")

    d = sub.add_parser("design", help="optimal anchor radii (a, b)")
    d.add_argument("config")
    d.add_argument("--objective", choices=("average", "minmax"), required=True)
    d.add_argument("--measure", choices=("sum", "max"), required=True)
    d.add_argument("--model", choices=api.MODELS, default="linear")
    _add_distribution(d)
    d.add_argument("--json", action="store_true")
    d.add_argument("--out", help="write report.md, summary.json and surface.png here")

    r = sub.add_parser("run", help="run a study file from problems/")
    r.add_argument("study")
    r.add_argument("--quiet", action="store_true", help="no progress bar")

    b = sub.add_parser("bench", help="time neckopt against plain numpy/scipy baselines")
    b.add_argument("config", nargs="?", default=None,
                   help="default: the prototype (configs/gao2012.yaml, shipped in the package)")
    b.add_argument("--quick", action="store_true", help="a smoke run on small workloads (~35 s with a warm compile cache)")
    b.add_argument("--json", action="store_true")
    b.add_argument("--out", help="write the markdown table (machine, profile) here; default: none")

    c = sub.add_parser("config", help="print the resolved config and derived spring quantities")
    c.add_argument("config", help="a YAML file, or - for standard input")
    c.add_argument("--json", action="store_true")
    from . import cli_forward, cli_sweep
    cli_sweep.add_parser(sub)
    cli_forward.add_parser(sub)
    k = sub.add_parser("cache", help="the on-disk cache of compiled code: info or clear")
    k.add_argument("action", choices=("info", "clear"))
    k.add_argument("--json", action="store_true")
    return p


def _read_text(path: str) -> str:
    """The whole of a text file, read boundedly and decoded as UTF-8 (a leading BOM is dropped)."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_POSES_BYTES + 1)
    except OSError as err:
        raise UsageError(f"{path}: cannot read: {err.strerror}") from None
    if len(data) > MAX_POSES_BYTES:
        raise UsageError(f"{path}: larger than {MAX_POSES_BYTES // 2**20} MiB; expected a CSV of poses")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise UsageError(f"{path}: byte {err.start}: not UTF-8 text; expected a UTF-8 CSV") from None


def _read_poses(path: str) -> tuple[list[float], list[float], list[float] | None, list[int]]:
    """theta_s_deg, theta_p_deg[, t0] columns and each pose's line; errors name the file, line
    and column."""
    reader = csv.reader(io.StringIO(_read_text(path), newline=""), strict=True)
    try:
        header = next((row for row in reader if row), [])
        header = [h.strip() for h in header]
        for need in ("theta_s_deg", "theta_p_deg"):
            if need not in header:
                raise UsageError(f"{path}: missing column '{need}' (have: {', '.join(header) or 'none'}); "
                                 "expected columns theta_s_deg, theta_p_deg[, t0]")
        unknown = set(header) - {"theta_s_deg", "theta_p_deg", "t0"}
        if unknown:
            raise UsageError(f"{path}: unknown column '{sorted(unknown)[0]}'; "
                             "expected theta_s_deg, theta_p_deg[, t0]")
        seen = set()
        for h in header:
            if h in seen:
                raise UsageError(f"{path}: line {reader.line_num}: column '{h}' appears twice")
            seen.add(h)
        cols: dict[str, list[float]] = {h: [] for h in header}
        where: list[int] = []
        for row in reader:
            line = reader.line_num
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            if len(row) != len(header):
                raise UsageError(f"{path}: line {line}: {len(row)} fields; expected {len(header)} "
                                 f"({', '.join(header)})")
            for h, raw in zip(header, row):
                raw = raw.strip()
                try:
                    value = float(raw)
                except ValueError:
                    raise UsageError(f"{path}: line {line}, column {h} = {raw!r}: expected a number") from None
                if not math.isfinite(value):
                    raise UsageError(f"{path}: line {line}, column {h} = {raw!r}: expected a finite number")
                cols[h].append(value)
            where.append(line)
    except csv.Error as err:
        raise UsageError(f"{path}: line {reader.line_num}: {err}") from None
    if not where:
        raise UsageError(f"{path}: no poses (expected at least one data row)")
    return cols["theta_s_deg"], cols["theta_p_deg"], cols.get("t0"), where


def _reason(status: str, message: str) -> str:
    return message or _REASONS.get(status, status)


def _cmd_solve(args) -> int:
    mech = api.load_config(args.config)
    if args.poses is None:
        if args.theta_s is None or args.theta_p is None:
            raise UsageError("neckopt solve: give --theta-s DEG and --theta-p DEG, or --poses FILE.csv")
        if args.out:
            raise UsageError("neckopt solve: --out goes with --poses (a single pose prints to stdout)")
        sol = api.solve(mech, math.radians(args.theta_s), math.radians(args.theta_p), args.t0,
                        model=args.model, method=args.method, mass=args.mass, com_height=args.com_height,
                        distribution=args.distribution)
        general = api.uses_general(mech, args.model, args.distribution)
        print(api.to_json(sol.to_dict()) if args.json else api.solution_text(sol, general), end="")
        if not sol.success:
            print(f"neckopt solve: pose theta_s={args.theta_s:g} deg, theta_p={args.theta_p:g} deg: "
                  f"{sol.status}: {_reason(sol.status, sol.message)}", file=sys.stderr)
            return 1
        return 0
    if args.theta_s is not None or args.theta_p is not None:
        raise UsageError("neckopt solve: give either --poses or --theta-s/--theta-p, not both")
    ts, tp, t0, lines = _read_poses(args.poses)
    if args.out:
        api.check_output_file(args.out)
    if t0 is None:
        t0 = args.t0
    sols = api.solve_poses(mech, [math.radians(v) for v in ts], [math.radians(v) for v in tp], t0,
                           model=args.model, method=args.method, mass=args.mass,
                           com_height=args.com_height, distribution=args.distribution)
    if args.json:
        text = api.to_json([s.to_dict() for s in sols])
    else:
        text = api.solutions_csv(sols)
    if args.out:
        api.write_atomic(args.out, text)
    else:
        print(text, end="")
    bad = [i for i, ok in enumerate(sols.success) if not ok]
    if bad:
        i = bad[0]
        message = sols.messages[i] if sols.messages else ""
        print(f"neckopt solve: {len(bad)} of {len(sols)} pose(s) not solved, first at line {lines[i]} of "
              f"{args.poses} (theta_s={ts[i]:g} deg, theta_p={tp[i]:g} deg): "
              f"{sols.status[i]}: {_reason(str(sols.status[i]), message)}", file=sys.stderr)
        return 1
    return 0


def _folder_name(mech) -> str:
    """A config name used as a subfolder of --out: a plain name, never a path."""
    name = mech.name
    # "/" and "\\" are the separators of POSIX and Windows; a leading "." covers "..", "." and hidden.
    if not name or name.startswith(".") or "/" in name or "\\" in name or "\0" in name:
        raise UsageError(f"{mech.source}: name = {name!r}: expected a plain folder name for --out with "
                         "several configs (no path separators, no leading '.')")
    return name


def _g(x) -> str:
    """A table cell: n/a where there is no number (no pose with an equilibrium)."""
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"


def _cmd_workspace(args) -> int:
    from .config import MIN_BEND_DEG
    if args.theta_p_max is not None and not MIN_BEND_DEG <= args.theta_p_max < 90:
        raise UsageError(f"--theta-p-max {args.theta_p_max:g}: expected a bend in [{MIN_BEND_DEG:g}, 90) deg")
    mechs = [api.load_config(c) for c in args.configs]      # all inputs checked before any work
    for mech in mechs:
        api.check_distribution(mech, args.distribution, args.model)
    if args.stiffness:
        from . import forward
        from .report import STIFFNESS_FILES, stiffness_files
        for mech in mechs:
            forward.check_forward(mech, args.model)     # rigid layouts singular at every pose, elastica
    files = api.WORKSPACE_FILES + (STIFFNESS_FILES if args.stiffness else ())
    general = any(api.uses_general(m, args.model, args.distribution) for m in mechs)
    folders = []
    if args.out:
        if len(mechs) == 1:
            folders = [api.check_output_dir(args.out, files)]
        else:
            names = [_folder_name(m) for m in mechs]
            if len(set(names)) < len(names):
                raise UsageError(f"--out with several configs needs distinct config names (have {', '.join(names)})")
            api.check_output_dir(args.out, ("comparison.md",))
            folders = [api.check_output_dir(Path(args.out) / n, files) for n in names]
    results = [api.workspace(mech, args.grid, model=args.model, t0=args.t0, distribution=args.distribution,
                             theta_p_max=None if args.theta_p_max is None else math.radians(args.theta_p_max),
                             progress=api.Progress(f"workspace {mech.name}", quiet=args.quiet))
               for mech in mechs]
    maps = [forward.stiffness_at(ws.mechanism, ws.nominal, api.Progress(f"stiffness {ws.mechanism.name}", args.quiet))
            if args.stiffness else None for ws in results]
    summaries = [api.workspace_summary(r) if sm is None else {**api.workspace_summary(r), "stiffness": sm.summary()}
                 for r, sm in zip(results, maps)]
    header = ["config", "poses", "feasible", "fraction", "min T [N]", "max T [N]", "cont. min T", "cont. max T",
              "limiting cable", "verdict"]
    rows = [[s["config"], s["poses"], s["feasible"], f"{s['fraction']:.4f}", _g(s["min_tension"]),
             _g(s["max_tension"]), _g(s["continuous_min_tension"]), _g(s["continuous_max_tension"]),
             "n/a" if s["limiting_cable"] is None else s["limiting_cable"], s["verdict"]] for s in summaries]
    if general:     # the paper's planar path prints as it always has
        header[3:3] = ["distribution", "feasible any"]
        for row, s in zip(rows, summaries):
            row[3:3] = [s["distribution"], "n/a" if s["feasible_any"] is None else s["feasible_any"]]
    # Written only once every config is computed: a failure leaves --out as it was.
    for ws, sm, folder in zip(results, maps, folders):
        api.write_files(folder, {**api.workspace_files(ws), **({} if sm is None else stiffness_files(ws, sm))})
    if args.out and len(mechs) > 1:
        api.write_atomic(Path(args.out) / "comparison.md", "# Workspace comparison\n\n" + api.markdown_table(header, rows))
    if args.json:
        print(api.to_json(summaries[0] if len(summaries) == 1 else summaries), end="")
    else:
        print(api.table(header, rows), end="")
        for s in summaries if args.stiffness else ():
            st, t, r = s["stiffness"], s["stiffness"]["softest_translation"], s["stiffness"]["softest_rotation"]
            print(f"stiffness {s['config']}: {st['solved']} of {st['poses']} poses solved, {st['stable']} stable"
                  + ("" if t is None else
                     f"; softest translation {t['compliance']:.4g} m/N (θs = {t['theta_s_deg']:.4g}°, θp = "
                     f"{t['theta_p_deg']:.4g}°), softest rotation {r['compliance']:.4g} rad/(N m) (θs = "
                     f"{r['theta_s_deg']:.4g}°, θp = {r['theta_p_deg']:.4g}°)"))
    code = 0
    for ws, s in zip(results, summaries):
        if not s["success"]:
            k = int(api.workspace_failures(ws)[0])
            n = ws.nominal
            message = n.messages[k] if n.messages else ""
            print(f"neckopt workspace: {s['config']}: {s['failed_poses']} of {s['poses']} pose(s) failed, first at "
                  f"theta_s={math.degrees(n.theta_s[k]):g} deg, theta_p={math.degrees(n.theta_p[k]):g} deg: "
                  f"failed: {_reason('failed', message)}", file=sys.stderr)
            code = 1
    return code


def _cmd_design(args) -> int:
    mech = api.load_config(args.config)
    if mech.spring_bounds:
        return _cmd_codesign(args, mech)
    if args.out:
        api.check_output_dir(args.out, DESIGN_FILES)
    res = api.design(mech, args.objective, args.measure, args.model, args.distribution)
    if args.out:
        api.write_files(args.out, api.design_files(res, mech, api.design_surface(res, mech)))
    record = api.design_record(res)
    if args.json:
        print(api.to_json(record), end="")
    else:
        print(f"{args.objective} T_{args.measure}: a* = {res.a:.6f} m, b* = {res.b:.6f} m, "
              f"value {res.value:.6f} N ({res.status}, {res.iterations} iterations, {res.seconds:.2f} s)")
    if not record["success"]:
        print(f"neckopt design: {args.objective}/{args.measure} on {args.config}: {res.status}", file=sys.stderr)
        return 1
    return 0


def _cmd_codesign(args, mech) -> int:
    """`design` on a config whose `design:` bounds spring variables: the co-design (issue 14)."""
    try:
        api.codesign_check(mech, args.model, args.distribution, args.objective, args.measure)
    except api.InputError as err:
        raise api.InputError(f"{args.config}: design.*_bounds of the spring (co-design): {err}") from None
    api.codesign_space(mech)
    if args.out:
        api.check_output_dir(args.out, ("codesign.json",))
    res = api.codesign(mech, args.objective, args.measure, model=args.model or "linear",
                       progress=api.Progress(f"co-design {mech.name}").note)
    record = res.to_dict()
    if args.out:
        api.write_files(args.out, {"codesign.json": api.to_json(record)})
    if args.json:
        print(api.to_json(record), end="")
    else:
        v, sp = res.variables, res.spring
        spine = "" if res.model == "linear" else f", {res.model}"
        print(f"co-design {args.objective} T_{args.measure}{spine}: value {res.value:.6f} N ({res.status}, "
              f"{res.rounds} rounds, {res.iterations} iterations, {res.seconds:.2f} s)\n"
              f"  a = {v['base_radius']:.6f} m, b = {v['platform_radius']:.6f} m, t0 = {v['t0']:.6f} m\n"
              f"  spring d = {v['wire_diameter'] * 1e3:.4f} mm, r = {v['coil_radius'] * 1e3:.4f} mm, "
              f"n = {v['active_coils']:.4f}, l0 = {v['free_length'] * 1e3:.4f} mm: K = {sp['rate']:.2f} N/m, "
              f"beta0 = {sp['beta0']:.5f} N m^2, D/d = {sp['index']:.3f}\n"
              f"  at their bounds: {', '.join(res.active_constraints) or 'none'}")
    if not res.success:
        print(f"neckopt design: co-design {args.objective}/{args.measure} on {args.config}: {res.status}: "
              f"{res.message}", file=sys.stderr)
        return 1
    return 0


def _cmd_run(args) -> int:
    failures: list[str] = []
    for folder in api.run_study(args.study, quiet=args.quiet, failures=failures):
        print(f"wrote {folder}")
    if failures:
        more = f" (and {len(failures) - 1} more)" if len(failures) > 1 else ""
        print(f"neckopt run: {failures[0]}{more}", file=sys.stderr)
        return 1
    return 0


def _cmd_bench(args) -> int:
    mech = api.load_config(args.config or api.PROTOTYPE_CONFIG)
    if args.out:
        api.check_output_file(args.out)

    def show(t):
        if not args.json:
            print(f"{t.name:20s} neckopt {t.neckopt_s * 1e3:9.2f} ms  baseline {t.baseline_s * 1e3:10.1f} ms  "
                  f"ratio {t.ratio:8.1f}x  (target {t.target})  agree {'yes' if t.agree else 'NO'}", flush=True)
    timings = api.bench_run(mech, args.quick, show)
    info = api.bench_machine()
    if args.out:
        api.write_atomic(args.out, api.bench_markdown(timings, info, args.quick))
    if args.json:
        print(api.to_json({"machine": info, "workloads": [t.to_dict() for t in timings]}), end="")
    elif args.out:
        print(f"wrote {args.out}")
    return 0 if all(t.agree for t in timings) else 1


def _cmd_config(args) -> int:
    mech = api.load_config(args.config)
    info = api.describe(mech)
    lay = api.layout(mech)
    if args.json:
        print(api.to_json({"config": mech.as_dict(), "derived": info, "hash": mech.digest, "layout": lay}),
              end="")
        return 0
    print(f"# {mech.name}  ({mech.source}, config hash {mech.digest})")
    print(api.yaml_text(mech.as_dict()), end="")
    print("# derived")
    units = api.DERIVED_UNITS
    for k, v in info.items():
        print(f"{k:28s} {v:.6g} {units.get(k, '')}".rstrip())
    print("# layout")
    print(f"{'cables':28s} {lay['n_cables']}" + (" (the paper's layout)" if lay["paper_layout"] else ""))
    print(api.table(["cable", "base angle [deg]", "platform angle [deg]", "base radius [m]", "platform radius [m]"],
                    [[i + 1, f"{al:.6g}", f"{ga:.6g}", f"{a:.6g}", f"{b:.6g}"] for i, (al, ga, a, b) in
                     enumerate(zip(lay["cable_angles_deg"], lay["platform_angles_deg"], lay["base_radii"],
                                   lay["platform_radii"]))]), end="")
    planar = ("exists" if lay["planar_available"] else
              f"exists but is not available: {lay['planar_reason']}" if lay["planar_exists"] else
              f"does not exist: {lay['planar_reason']}")
    print(f"{'planar distribution':28s} {planar}")
    print(f"{'default distribution':28s} {lay['default_distribution']}")
    return 0


def _cmd_sweep(args) -> int:
    from . import cli_sweep
    return cli_sweep.run(args)


def _cmd_cache(args) -> int:
    from . import cache
    if args.action == "clear":
        out = {"path": str(cache.directory()), "removed": cache.clear()}
        print(api.to_json(out) if args.json else f"removed {out['removed']} compiled libraries from {out['path']}",
              end="" if args.json else "\n")
        return 0
    info = cache.info()
    if args.json:
        print(api.to_json(info), end="")
    else:
        print(f"{info['path']}: {info['entries']} compiled libraries, {info['bytes'] / 1e6:.1f} MB")
        for kind, n in info["kinds"].items():
            print(f"  {kind:32s} {n}")
    return 0


def _cmd_forward(args) -> int:
    from . import cli_forward
    return cli_forward.run(args)


COMMANDS = {"solve": _cmd_solve, "workspace": _cmd_workspace, "run": _cmd_run, "design": _cmd_design,
            "bench": _cmd_bench, "config": _cmd_config, "sweep": _cmd_sweep, "forward": _cmd_forward,
            "cache": _cmd_cache}


class _InterruptWatch:
    """Notes a SIGINT (then raises KeyboardInterrupt as Python's default handler does).

    CasADi can swallow the KeyboardInterrupt (IPOPT's User_Requested_Stop, a "Compilation failed"
    RuntimeError when Ctrl-C also killed the compiler): whatever ends the command after a SIGINT
    is reported as an interrupt. Installed only from the main thread, restored on exit.
    """

    def __init__(self):
        self.hit = False
        self._previous = None

    def _handler(self, signum, frame):
        self.hit = True
        raise KeyboardInterrupt

    def __enter__(self):
        # A SIGINT ignored by whoever started us (a background job of a script) stays ignored.
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN):
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def _interrupted() -> int:
    print("interrupted", file=sys.stderr)
    return 130


def _exit_code(err: Exception, interrupted: bool) -> int | None:
    """The exit code for an error that ended a command, or None for an internal error (a bug:
    it keeps its traceback)."""
    if interrupted:
        return _interrupted()
    if isinstance(err, (UsageError,) if api is None else (UsageError, api.InputError)):
        print(f"error: {err}", file=sys.stderr)
        return 2
    if isinstance(err, RuntimeError) and ("KeyboardInterrupt" in str(err) or "interrupt" in str(err).lower()):
        return _interrupted()
    if isinstance(err, OSError):        # the environment (disk full, a file vanished), not input
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        return 1
    return None


def _import_api() -> None:
    """Import the API (and CasADi behind it) with SIGINT held back: a Ctrl-C that lands inside the
    extension modules' initialisation was seen to kill the process outright; held, it is delivered
    once the import is done and ends the command as "interrupted". The threads the import starts
    (OpenBLAS's) inherit the held mask, so the SIGINT cannot reach the process through them."""
    global api
    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        from . import api
    finally:
        if main_thread:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (see the module docstring)."""
    with _InterruptWatch() as watch:
        try:
            _import_api()
            try:
                args = _parser().parse_args(argv)
            except SystemExit as done:          # --help, --version
                return int(done.code or 0)
            code = COMMANDS[args.command](args)
            return _interrupted() if watch.hit else code
        except KeyboardInterrupt:
            return _interrupted()
        except Exception as err:
            code = _exit_code(err, watch.hit)
            if code is None:
                raise
            return code


def entry() -> None:
    """The console script (and `python -m neckopt`): main(), then exit with its code.

    A Ctrl-C that arrives after the command has ended (while the interpreter shuts down) changes
    nothing: without this handler Python would die of it with a traceback-less SIGINT status.
    """
    running = [True]

    def late(signum, frame):
        if running[0]:
            raise KeyboardInterrupt
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, late)
    try:
        code = main()
        running[0] = False
    except KeyboardInterrupt:
        running[0] = False
        code = _interrupted()
    sys.exit(code)


if __name__ == "__main__":
    entry()
