"""Sweeps: one base config, many variants, one table (`neckopt sweep`, `problem: sweep`).

A sweep study (config.SweepSpec) names a base config, what to compute per case (poses, the
workspace summary, the design optimum) and how the cases vary (a grid, a list, a CSV catalogue
or Monte Carlo tolerances). :func:`plan` builds every case's config from the raw YAML and
validates it like a config file before anything runs; :func:`run_sweep` runs the cases not yet
in the output's ``cases.csv`` (serially, on local processes or on Dask), rewriting the table
atomically after each case, then writes ``report.md``, ``summary.json`` and the figures.
"""
from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import (MAX_SWEEP_CASES, SWEEP_OUTPUTS, ConfigError, InputError, Mechanism, Study, SweepSpec,
                     check_config_key, load_study, mechanism_from_dict, parse_yaml, read_yaml)

#: Every column each computation adds to cases.csv, numeric ones (config.SWEEP_OUTPUTS) first.
OUTPUT_COLUMNS = {
    "solve": SWEEP_OUTPUTS["solve"] + ("solve_feasible", "solve_status"),
    "workspace": SWEEP_OUTPUTS["workspace"] + ("workspace_limiting_cable", "workspace_verdict"),
    "design": SWEEP_OUTPUTS["design"] + ("design_status",),
}
CASE_COLUMNS = ("config_hash", "status", "reason", "seconds", "meets_limits")
SWEEP_FILES = ("cases.csv", "report.md", "summary.json", "pareto.png", "histograms.png")
#: Largest catalogue read (a row is ~100 bytes: far more rows than MAX_SWEEP_CASES).
MAX_CATALOGUE_BYTES = 16 * 2**20
PERCENTILES = (5, 25, 50, 75, 95)


@dataclass(frozen=True)
class Case:
    """One variant: its id, the varied keys as applied, catalogue notes, its validated config."""
    id: int
    values: tuple            # ((config key, value), ...)
    info: tuple              # ((catalogue column, text), ...)
    mechanism: Mechanism


@dataclass(frozen=True)
class CaseResult:
    """What one case gave: `ok` or `failed` (with the reasons), its time and its outputs."""
    case: int
    status: str
    reason: str
    seconds: float
    outputs: tuple           # ((column, value), ...)


@dataclass(frozen=True)
class Plan:
    """A checked sweep: every case built and validated, the table's header, the output folder."""
    study: Study
    output: Path
    keys: tuple[str, ...]            # varied config keys (columns)
    info: tuple[str, ...]            # catalogue info columns
    cases: tuple[Case, ...]

    @property
    def spec(self) -> SweepSpec:
        return self.study.sweep

    @property
    def header(self) -> tuple[str, ...]:
        outputs = tuple(c for name in OUTPUT_COLUMNS if name in self.computes for c in OUTPUT_COLUMNS[name])
        return ("case",) + self.info + self.keys + CASE_COLUMNS + outputs

    @property
    def computes(self) -> tuple[str, ...]:
        s = self.spec
        return tuple(n for n, on in (("solve", s.solve), ("workspace", s.workspace), ("design", s.design)) if on)


@dataclass(frozen=True)
class SweepOutcome:
    """The end of a run: the folder, counts, the failed cases' reasons, cases that did not run."""
    output: Path
    cases: int
    failed: int
    ran: int
    skipped: int
    failures: tuple          # ((case, reason), ...)
    lost: tuple = ()         # ((case, reason), ...): an executor lost them; a re-run retries them
    executor: str = "serial"
    seconds: float = 0.0


# --- planning ------------------------------------------------------------------------------------

def _thaw(v: Any) -> Any:
    return [_thaw(x) for x in v] if isinstance(v, (list, tuple)) else v


def _apply(raw: dict, key: str, value: Any, where: str) -> None:
    node = raw
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{where}: {key}: the base config's '{part}' is not a mapping")
    node[parts[-1]] = _thaw(value)


def _resolved(mech: Mechanism, key: str, where: str) -> float:
    """The nominal value of a Monte Carlo key in the validated base config (SI units)."""
    node: Any = mech.as_dict()
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise ConfigError(f"{where}: vary.monte_carlo.tolerances.{key}: the base config's value is "
                          f"{json.dumps(node)}: expected a number to perturb")
    return float(node)


def _read_catalogue(path: Path, info: tuple[str, ...]) -> tuple[tuple[str, ...], list[tuple[int, dict]]]:
    """(config-key columns, [(line number, {column: cell})]); lines starting with '#' are comments."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CATALOGUE_BYTES + 1)
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: cannot read the catalogue: {getattr(err, 'strerror', None) or err}") from None
    if len(data) > MAX_CATALOGUE_BYTES:
        raise ConfigError(f"{path}: larger than {MAX_CATALOGUE_BYTES} bytes: expected a catalogue CSV")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text: byte 0x{data[err.start]:02x} at offset {err.start}") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip() and not line.startswith("#")]
    if not lines:
        raise ConfigError(f"{path}: no header row: expected a CSV whose header names config keys")
    rows = list(csv.reader([line for _, line in lines]))
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header) or "" in header:
        raise ConfigError(f"{path}: header {json.dumps(header)[:120]}: expected distinct, non-empty column names")
    for column in info:
        if column not in header:
            raise ConfigError(f"{path}: info column '{column}' is not in the header {json.dumps(header)[:120]}")
    keys = tuple(check_config_key(h, str(path), "column") for h in header if h not in info)
    if len(rows) - 1 > MAX_SWEEP_CASES:
        raise ConfigError(f"{path}: {len(rows) - 1} rows: expected at most {MAX_SWEEP_CASES}")
    out = []
    for (n, _), row in zip(lines[1:], rows[1:]):
        if len(row) != len(header):
            raise ConfigError(f"{path}: line {n}: {len(row)} fields: expected {len(header)}, one per column")
        out.append((n, dict(zip(header, (cell.strip() for cell in row)))))
    if not out:
        raise ConfigError(f"{path}: no rows: expected one row per variant")
    return keys, out


def _variants(study: Study, base: Mechanism) -> tuple[tuple[str, ...], tuple[str, ...], list]:
    """(varied keys, info columns, [(values, info)]) in case order; case ids count from 1 (a Monte
    Carlo's nominal is case 0)."""
    spec, where = study.sweep, str(study.source)
    if spec.vary == "grid":
        keys = tuple(k for k, _ in spec.grid)
        combos = itertools.product(*(v for _, v in spec.grid))
        return keys, (), [(tuple(zip(keys, c)), ()) for c in combos]
    if spec.vary == "cases":
        keys = tuple(dict.fromkeys(k for case in spec.cases for k, _ in case))
        return keys, (), [(case, ()) for case in spec.cases]
    if spec.vary == "catalogue":
        keys, rows = _read_catalogue(spec.catalogue, spec.catalogue_info)
        variants = []
        for n, row in rows:
            values = tuple((k, parse_yaml(row[k], f"{spec.catalogue}: line {n}: {k}")) for k in keys if row[k] != "")
            variants.append((values, tuple((c, row[c]) for c in spec.catalogue_info)))
        return keys, spec.catalogue_info, variants
    rng = np.random.default_rng(spec.seed)
    keys = tuple(t.key for t in spec.tolerances)
    columns = []
    for t in spec.tolerances:
        nominal = _resolved(base, t.key, where)
        offsets = (rng.normal(0.0, t.params[0], spec.samples) if t.distribution == "normal"
                   else rng.uniform(t.params[0], t.params[1], spec.samples))
        columns.append(nominal * (1.0 + offsets) if t.relative else nominal + offsets)
    nominal_case = tuple((k, _resolved(base, k, where)) for k in keys)
    samples = [tuple(zip(keys, (float(c[i]) for c in columns))) for i in range(spec.samples)]
    return keys, (), [(nominal_case, ())] + [(s, ()) for s in samples]


def plan(study: str | Path | Study, out: str | Path | None = None) -> Plan:
    """Load a sweep study and build and validate every case's config; nothing runs.

    Raises
    ------
    ConfigError
        One line naming the study (or catalogue), the case, the key and the value.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    where = str(study.source)
    if study.problem != "sweep" or study.sweep is None:
        raise ConfigError(f"{where}: problem = '{study.problem}': expected problem: sweep")
    raw = read_yaml(study.config)
    if not isinstance(raw, dict):
        raise ConfigError(f"{study.config}: top level: expected a mapping (a config)")
    for key, value in study.sweep.set:
        _apply(raw, key, value, f"{where}: set")
    try:
        base = mechanism_from_dict(copy.deepcopy(raw), str(study.config))
    except ConfigError as err:
        raise ConfigError(f"{where}: the base config (with set): {err}") from None
    keys, info, variants = _variants(study, base)
    first = 0 if study.sweep.vary == "monte_carlo" else 1
    cases = []
    for i, (values, notes) in enumerate(variants, first):
        variant = copy.deepcopy(raw)
        for key, value in values:
            _apply(variant, key, value, f"{where}: case {i}")
        try:
            mech = mechanism_from_dict(variant, str(study.config))
        except ConfigError as err:
            shown = ", ".join(f"{k} = {_cell(v)}" for k, v in values)[:200]
            raise ConfigError(f"{where}: case {i} ({shown}): {err}") from None
        cases.append(Case(i, tuple(values), notes, mech))
    return Plan(study, Path(out).resolve() if out is not None else study.output, keys, info, tuple(cases))


# --- running one case ----------------------------------------------------------------------------

def _finite(x: Any) -> Any:
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _solve_outputs(mech: Mechanism, poses, model: str) -> tuple[dict, list[str]]:
    from . import api
    sols = [api.solve(mech, math.radians(ts), math.radians(tp), model=model) for ts, tp in poses]
    bad = [(p, s) for p, s in zip(poses, sols) if not s.success]
    out = {"solve_feasible": all(s.feasible for s in sols) and not bad,
           "solve_status": bad[0][1].status if bad else "solved"}
    reasons = [f"solve at ({ts:g}, {tp:g}) deg: {s.status}" + (f": {s.message}" if s.message else "")
               for (ts, tp), s in bad if s.status in ("singular", "failed")]
    if not bad:     # statistics only over every pose: a pose without equilibrium has no tensions
        out.update(solve_T_max=max(max(s.tensions) for s in sols), solve_T_min=min(min(s.tensions) for s in sols),
                   solve_T_sum_max=max(sum(s.tensions) for s in sols),
                   solve_residual=max(s.residual for s in sols))
    return out, reasons


def _workspace_outputs(mech: Mechanism, grid: str, model: str) -> tuple[dict, list[str]]:
    from . import api
    ws = api.workspace(mech, api.parse_grid(grid), model=model)
    s = ws.summary()
    failed = len(api.workspace_failures(ws))
    out = {"workspace_fraction": s["fraction"], "workspace_feasible": s["feasible"], "workspace_poses": s["poses"],
           "workspace_no_equilibrium": s["no_equilibrium"], "workspace_min_tension": s["min_tension"],
           "workspace_max_tension": s["max_tension"],
           "workspace_continuous_max_tension": s["continuous_max_tension"],
           "workspace_min_margin": s["min_margin"], "workspace_limiting_cable": s["limiting_cable"],
           "workspace_verdict": s["verdict"]}
    return out, [f"workspace: {failed} of {s['poses']} grid pose(s) failed"] if failed else []


def _design_outputs(mech: Mechanism, objective: str, measure: str, model: str):
    from . import api
    res = api.design(mech, objective, measure, model)
    out = {"design_a": res.a, "design_b": res.b, "design_value": res.value, "design_iterations": res.iterations,
           "design_status": res.status}
    ok = api.design_record(res)["success"]
    at = mech.with_radii(res.a, res.b)
    return out, ([] if ok else [f"design {objective}/{measure}: {res.status}"]), (at if ok else None)


def run_case(case: Case, spec: SweepSpec, model: str) -> CaseResult:
    """Compute one case; a failure is recorded with its reason, never raised (but Ctrl-C is)."""
    start = time.perf_counter()
    outputs: dict = {}
    reasons: list[str] = []
    designed = None

    def stage(name: str, compute) -> None:
        try:
            out, why = compute()
        except Exception as err:        # one case's failure must not stop the sweep
            lines = str(err).strip().splitlines() or [""]
            reasons.append(f"{name}: {type(err).__name__}: {lines[0][:200]}")
            return
        outputs.update(out)
        reasons.extend(why)

    def at(where: str) -> Mechanism | None:
        return case.mechanism if where == "config" else designed

    if spec.design:
        def run_design():
            nonlocal designed
            out, why, designed = _design_outputs(case.mechanism, *spec.design, model)
            return out, why
        stage("design", run_design)
    for name, wanted, where, compute in (
            ("solve", spec.solve, spec.solve_at, lambda m: _solve_outputs(m, spec.solve, model)),
            ("workspace", spec.workspace, spec.workspace_at, lambda m: _workspace_outputs(m, spec.workspace, model))):
        if not wanted:
            continue
        mech = at(where)
        if mech is None:
            reasons.append(f"{name}: not computed (it is at the design, which failed)")
            continue
        stage(name, lambda m=mech, c=compute: c(m))
    return CaseResult(case.id, "failed" if reasons else "ok", "; ".join(reasons),
                      time.perf_counter() - start, tuple((k, _finite(v)) for k, v in outputs.items()))


# --- the table -----------------------------------------------------------------------------------

def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (list, tuple)):
        return json.dumps(_thaw(v))
    # one line per row: resume tells a torn last row by its missing newline
    return str(v).replace("\r", " ").replace("\n", " ")


def _meets(spec: SweepSpec, result: CaseResult) -> bool | None:
    """A case meets its limits: it succeeded, every pose and every workspace grid pose is
    wrench-feasible (the config's tension limits) and every study limit holds."""
    if result.status != "ok":
        return None
    out = dict(result.outputs)
    if spec.solve and not out.get("solve_feasible"):
        return False
    if spec.workspace and out.get("workspace_fraction") != 1.0:
        return False
    for name, lo, hi in spec.limits:
        v = out.get(name)
        if v is None or (lo is not None and v < lo) or (hi is not None and v > hi):
            return False
    return True


def _row(p: Plan, case: Case, result: CaseResult) -> list[str]:
    values = dict(case.values)
    out = dict(result.outputs)
    cells = {"case": case.id, **dict(case.info), **{k: values.get(k) for k in p.keys},
             "config_hash": case.mechanism.digest, "status": result.status, "reason": result.reason,
             "seconds": round(result.seconds, 4), "meets_limits": _meets(p.spec, result), **out}
    return [_cell(cells.get(c)) for c in p.header]


def _csv(rows) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def _append(path: Path, text: str) -> None:
    """Append whole rows with one write (O_APPEND), so the table on disk always ends with whole
    rows (bar a torn last line after a kill inside the write, which resume drops)."""
    data = text.encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0))
    try:
        if os.write(fd, data) != len(data):
            raise OSError(f"{path}: short write (disk full?)")
    finally:
        os.close(fd)


def _existing(p: Plan) -> dict[int, list[str]]:
    """Rows of a previous run of the same study in the output's cases.csv (resume), checked."""
    path = p.output / "cases.csv"
    if not path.is_file():
        return {}
    with open(path, newline="", encoding="utf-8") as f:
        text = f.read()
    # A row is appended by one write; a run killed inside it leaves a last line without its
    # newline, which is dropped here (that case runs again).
    rows = list(csv.reader(io.StringIO(text[:text.rfind("\n") + 1])))
    if not rows:
        return {}
    if tuple(rows[0]) != p.header:
        raise InputError(f"{path}: its columns are not this study's: expected the cases.csv of the same "
                         f"sweep to resume (remove it, or choose another --out)")
    digests = {c.id: c.mechanism.digest for c in p.cases}
    hash_col = p.header.index("config_hash")
    done = {}
    for n, row in enumerate(rows[1:], 2):
        try:
            case = int(row[0])
        except (ValueError, IndexError):
            raise InputError(f"{path}: line {n}: not a row of this sweep (case {row[:1]})") from None
        if len(row) != len(p.header) or digests.get(case) != row[hash_col]:
            raise InputError(f"{path}: line {n}: case {case} is not this study's case {case} (config hash "
                             f"differs): expected the cases.csv of the same sweep to resume")
        done[case] = row
    return done


# --- executors -----------------------------------------------------------------------------------

def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _dask():
    try:
        import distributed
    except ImportError:
        raise InputError("executor dask: the 'distributed' package is not installed: "
                         "pip install 'neckopt[dask]'") from None
    return distributed


@dataclass(frozen=True)
class CaseRunner:
    """run_case with the study's spec and model bound: the picklable task the executors map."""
    spec: SweepSpec
    model: str

    def __call__(self, case: Case) -> CaseResult:
        return run_case(case, self.spec, self.model)


# An executor maps a picklable `fn` over `todo` and yields (item, fn(item), None) as items end,
# or (item, None, the exception) for an item it lost.

def _serial(fn, todo, workers, scheduler):
    for case in todo:
        yield case, fn(case), None


def _processes(fn, todo, workers, scheduler):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    # forkserver/spawn: a fork of a process that has loaded CasADi and OpenMP is not safe.
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=multiprocessing.get_context(method))
    try:
        futures = {pool.submit(fn, case): case for case in todo}
        for fut in as_completed(futures):
            err = fut.exception()
            yield futures[fut], (None if err else fut.result()), err
    except BaseException:
        # Interrupted (Ctrl-C) or the consumer failed: stop the workers now rather than wait for
        # the cases in flight (their rows would be discarded anyway; a re-run resumes).
        _terminate(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _terminate(pool) -> None:
    if hasattr(pool, "terminate_workers"):          # Python >= 3.14
        pool.terminate_workers()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()


def _on_dask(fn, todo, workers, scheduler):
    distributed = _dask()
    cluster = None
    if scheduler is None:
        cluster = distributed.LocalCluster(n_workers=min(workers, len(todo)), threads_per_worker=1,
                                           dashboard_address=None)
    client = distributed.Client(scheduler or cluster)
    try:
        futures = client.map(fn, todo, pure=False)
        cases = {fut.key: case for fut, case in zip(futures, todo)}
        for fut in distributed.as_completed(futures):
            err = fut.exception()
            yield cases[fut.key], (None if err else fut.result()), err
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


EXECUTORS = {"serial": _serial, "processes": _processes, "dask": _on_dask}


class _Progress:
    """Cases done, rate and ETA on stderr: a redrawn line on a terminal, else a line every 10 s."""

    def __init__(self, total: int, kept: int, quiet: bool, stream=None):
        self.stream = sys.stderr if stream is None else stream
        self.quiet, self.kept = quiet, kept
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.total, self.start, self.last = total, time.perf_counter(), -math.inf

    def __call__(self, done: int, failed: int) -> None:
        if self.quiet or self.total == 0:
            return
        now = time.perf_counter()
        final = done >= self.total
        if not (self.tty or final or now - self.last >= 10.0):
            return
        self.last = now
        rate = done / max(now - self.start, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else math.inf
        text = (f"sweep: {done}/{self.total} cases, {rate:.2f} cases/s, "
                f"ETA {'-' if not math.isfinite(eta) else f'{eta:.0f} s'}" + (f", {failed} failed" if failed else "")
                + (f" ({self.kept} kept from an earlier run)" if self.kept else ""))
        self.stream.write(("\r" + text + ("\n" if final else "")) if self.tty else text + "\n")
        self.stream.flush()


def resolve_executor(p: Plan, executor: str | None, scheduler: str | None, workers: int | None,
                     todo: int) -> tuple[str, str | None, int]:
    """(executor, scheduler, workers): the flags, else the study's keys, else local processes on
    every core (serial for a single case or worker)."""
    scheduler = scheduler or p.spec.scheduler
    executor = executor or ("dask" if scheduler else p.spec.executor)
    if scheduler and executor != "dask":
        raise InputError(f"--scheduler {scheduler}: expected --executor dask (a scheduler is Dask's)")
    workers = default_workers() if workers is None else workers
    if executor is None:
        executor = "processes" if workers > 1 and todo > 1 else "serial"
    if executor == "dask":
        _dask()
    return executor, scheduler, workers


def run_sweep(study: str | Path | Study, out: str | Path | None = None, *, executor: str | None = None,
              workers: int | None = None, scheduler: str | None = None, quiet: bool = False,
              stream=None) -> SweepOutcome:
    """Run a sweep study; cases already in the output's cases.csv are kept, not run again.

    Every case's config, the output folder, a previous cases.csv and the executor are checked
    before any case runs (InputError, one line). Each case's row is appended to cases.csv as it
    ends (one write), so an interrupted run loses at most the cases in flight; the table is
    rewritten atomically in case order at the start and the end.
    """
    from .report import check_output_dir, write_atomic, write_files
    t_start = time.perf_counter()
    p = plan(study, out)
    check_output_dir(p.output, SWEEP_FILES)
    rows = _existing(p)
    todo = [c for c in p.cases if c.id not in rows]
    name, scheduler, workers = resolve_executor(p, executor, scheduler, workers, len(todo))
    progress = _Progress(len(todo), len(p.cases) - len(todo), quiet, stream)
    lost, done, failed = [], 0, 0
    table_path = p.output / "cases.csv"
    if todo:
        write_atomic(table_path, _csv([p.header, *(rows[k] for k in sorted(rows))]))
        for case, result, err in EXECUTORS[name](CaseRunner(p.spec, p.study.model), todo, workers, scheduler):
            done += 1
            if err is not None:         # the executor lost the case (a worker died): retried on re-run
                lost.append((case.id, f"{type(err).__name__}: {str(err).strip()[:200]}"))
            else:
                failed += result.status != "ok"
                rows[case.id] = _row(p, case, result)
                _append(table_path, _csv([rows[case.id]]))
            progress(done, failed)
        write_atomic(table_path, _csv([p.header, *(rows[k] for k in sorted(rows))]))    # in case order
    table = [dict(zip(p.header, rows[k])) for k in sorted(rows)]
    failures = tuple((int(r["case"]), r["reason"]) for r in table if r["status"] != "ok")
    outcome = SweepOutcome(p.output, len(table), len(failures), len(todo) - len(lost), len(p.cases) - len(todo),
                           failures, tuple(sorted(lost)), name, round(time.perf_counter() - t_start, 3))
    write_files(p.output, report_files(p, table, outcome))
    return outcome


# --- the report ----------------------------------------------------------------------------------

def _float(text: str) -> float:
    try:
        return float(text) if text not in ("", "true", "false") else (1.0 if text == "true" else
                                                                      0.0 if text == "false" else math.nan)
    except ValueError:
        return math.nan


def _numeric(p: Plan) -> tuple[str, ...]:
    return tuple(c for name in p.computes for c in SWEEP_OUTPUTS[name])


def _rank_key(p: Plan):
    """Best first: the cases meeting their limits, then the least design value, largest tension
    of the workspace or of the poses (whichever the sweep computes, in that order)."""
    column = ("design_value" if p.spec.design else "workspace_max_tension" if p.spec.workspace else "solve_T_max")

    def key(row: dict):
        v = _float(row[column])
        return (row["meets_limits"] != "true", math.isnan(v), v, int(row["case"]))
    return column, key


def pareto(points: list[tuple[float, float, int]]) -> list[tuple[float, float, int]]:
    """The non-dominated (fraction, tension, case) points: larger fraction and smaller tension are
    better; sorted by fraction."""
    front = [a for a in points
             if not any(b[0] >= a[0] and b[1] <= a[1] and (b[0] > a[0] or b[1] < a[1]) for b in points)]
    return sorted(front)


def _pareto_png(p: Plan, table: list[dict]) -> tuple[bytes | None, list]:
    from .figures import _figure, _png
    pts = [(_float(r["workspace_fraction"]), _float(r["workspace_max_tension"]), int(r["case"]))
           for r in table if r["status"] == "ok"]
    pts = [q for q in pts if math.isfinite(q[0]) and math.isfinite(q[1])]
    if not pts:
        return None, []
    front = pareto(pts)
    fig = _figure(figsize=(6.4, 4.4))
    ax = fig.add_subplot(1, 1, 1)
    ax.scatter([q[0] for q in pts], [q[1] for q in pts], s=14, color="0.6", label="cases")
    ax.plot([q[0] for q in front], [q[1] for q in front], "o-", color="tab:red", ms=5, label="Pareto front")
    if len(front) <= 20:
        for f, t, c in front:
            ax.annotate(str(c), (f, t), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("feasible fraction of the workspace grid")
    ax.set_ylabel("largest tension over the grid [N]")
    ax.set_title(f"{p.study.source.stem}: largest tension vs feasible fraction")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig), front


def _histograms_png(columns: list[tuple[str, np.ndarray, float]]) -> bytes:
    from .figures import _figure, _png
    n = len(columns)
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = _figure(figsize=(4.2 * ncols, 3.2 * nrows))
    for i, (name, values, nominal) in enumerate(columns):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        ax.hist(values, bins=min(30, max(5, len(values) // 8)), color="tab:blue", alpha=0.8)
        if math.isfinite(nominal):
            ax.axvline(nominal, color="tab:red", lw=1.2, label="nominal")
            ax.legend(fontsize=7)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _png(fig)


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion k/n (95 % by default)."""
    if n == 0:
        return math.nan, math.nan
    phat = k / n
    den = 1 + z * z / n
    mid = (phat + z * z / (2 * n)) / den
    half = z * math.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def _g(text: str) -> str:
    v = _float(text)
    return text if math.isnan(v) and text else (f"{v:.6g}" if text not in ("true", "false") else text)


def _monte_carlo(p: Plan, table: list[dict]) -> tuple[list[str], dict, bytes | None]:
    samples = [r for r in table if int(r["case"]) >= 1]
    nominal = next((r for r in table if r["case"] == "0"), None)
    ok = [r for r in samples if r["status"] == "ok"]
    meets = sum(r["meets_limits"] == "true" for r in samples)
    lo, hi = wilson(meets, len(samples))
    stats, columns = {}, []
    lines = ["## Monte Carlo", "",
             f"{len(samples)} samples (seed {p.spec.seed}), {len(ok)} ok; case 0 is the nominal design. "
             "Tolerances (offsets from the nominal value):", ""]
    for t in p.spec.tolerances:
        what = (f"normal, sd {t.params[0]:g}" if t.distribution == "normal"
                else f"uniform on [{t.params[0]:g}, {t.params[1]:g}]")
        lines.append(f"* `{t.key}`: {what}{' relative (value = nominal * (1 + offset))' if t.relative else ''}")
    lines += ["", f"**Probability that the design still meets its limits: {meets / max(len(samples), 1):.3f}** "
              f"({meets} of {len(samples)} samples; 95 % Wilson interval [{lo:.3f}, {hi:.3f}]; a failed sample "
              "counts as not meeting them). Limits: every pose and workspace grid pose wrench-feasible under "
              "the config's tension limits" + "".join(f", {n} in [{'-inf' if a is None else f'{a:g}'}, "
                                                       f"{'inf' if b is None else f'{b:g}'}]"
                                                       for n, a, b in p.spec.limits) + ".", "",
              "| output | nominal | mean | std | " + " | ".join(f"p{q}" for q in PERCENTILES) + " | min | max |",
              "|---|" + "---|" * (5 + len(PERCENTILES))]
    for name in _numeric(p):
        v = np.array([_float(r[name]) for r in ok])
        v = v[np.isfinite(v)]
        nom = _float(nominal[name]) if nominal else math.nan
        if not len(v):
            continue
        q = np.percentile(v, PERCENTILES)
        stats[name] = {"nominal": None if math.isnan(nom) else nom, "mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                       **{f"p{k}": float(x) for k, x in zip(PERCENTILES, q)}, "min": float(v.min()), "max": float(v.max())}
        lines.append(f"| `{name}` | {nom:.6g} | " + " | ".join(f"{stats[name][k]:.6g}" for k in
                                                              ["mean", "std"] + [f"p{k}" for k in PERCENTILES] +
                                                              ["min", "max"]) + " |")
        if v.max() > v.min():
            columns.append((name, v, nom))
    lines += ["", "![histograms](histograms.png)" if columns else "(no output varies: no histograms)", ""]
    summary = {"samples": len(samples), "meets_limits": meets,
               "probability_meets_limits": meets / len(samples) if samples else None,
               "probability_interval_95": [lo, hi] if samples else None, "outputs": stats}
    return lines, summary, (_histograms_png(columns) if columns else None)


def report_files(p: Plan, table: list[dict], outcome: SweepOutcome) -> dict[str, bytes | str]:
    """report.md, summary.json and the figures of a sweep's table (rows as written in cases.csv)."""
    s = p.spec
    base = p.cases[0].mechanism if p.cases else None
    ok = [r for r in table if r["status"] == "ok"]
    lines = [f"# Sweep {p.study.source.name}", "",
             f"* base config: `{p.study.config}`" + (f" (`set`: {', '.join(f'{k} = {_cell(v)}' for k, v in s.set)})"
                                                    if s.set else ""),
             f"* model: {p.study.model}; computes: {', '.join(p.computes)}"
             + (f" (design {s.design[0]}/{s.design[1]})" if s.design else "")
             + (f"; workspace grid {s.workspace} at the {s.workspace_at}" if s.workspace else "")
             + (f"; {len(s.solve)} pose(s) at the {s.solve_at}" if s.solve else ""),
             f"* varies: {s.vary} over {', '.join(f'`{k}`' for k in p.keys)}",
             f"* cases: {len(table)} ({len(ok)} ok, {len(table) - len(ok)} failed"
             + (f", {len(outcome.lost)} not run" if outcome.lost else "") + f"); this run: {outcome.ran} ran on "
             f"{outcome.executor}, {outcome.skipped} kept from an earlier run, {outcome.seconds:.1f} s",
             f"* case seconds: total {sum(_float(r['seconds']) for r in table):.1f} s" if table else "", ""]
    column, key = _rank_key(p)
    best = sorted(table, key=key)[:10]
    shown = ["case", *p.info, *p.keys, "meets_limits", *(c for c in _numeric(p) if c in (
        "design_a", "design_b", "design_value", "workspace_fraction", "workspace_max_tension", "solve_T_max"))]
    lines += [f"## Best cases (by `{column}`, those meeting their limits first)", "",
              "| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(_g(r[c]) for c in shown) + " |" for r in best]
    files: dict[str, bytes | str] = {}
    summary: dict[str, Any] = {"study": str(p.study.source), "output": str(p.output), "cases": len(table),
                               "ok": len(ok), "failed": len(table) - len(ok),
                               "failed_cases": [{"case": c, "reason": r} for c, r in outcome.failures],
                               "not_run": [{"case": c, "reason": r} for c, r in outcome.lost],
                               "base_config_hash": base.digest if base else None, "executor": outcome.executor,
                               "seconds": outcome.seconds}
    if s.workspace:
        png, front = _pareto_png(p, table)
        lines += ["", "## Pareto front: largest tension against feasible fraction", ""]
        if png is None:
            lines.append("(no case with a workspace summary)")
        else:
            files["pareto.png"] = png
            lines += ["Non-dominated cases (no other case has a larger feasible fraction and a smaller largest "
                      "tension):", "", "| case | workspace_fraction | workspace_max_tension [N] |", "|---|---|---|"]
            lines += [f"| {c} | {f:.6g} | {t:.6g} |" for f, t, c in front]
            lines += ["", "![Pareto front](pareto.png)"]
            summary["pareto_cases"] = [c for _, _, c in front]
    if s.vary == "monte_carlo":
        mc_lines, mc, png = _monte_carlo(p, table)
        lines += [""] + mc_lines
        summary["monte_carlo"] = mc
        if png is not None:
            files["histograms.png"] = png
    if outcome.failures or outcome.lost:
        lines += ["", "## Failed cases", "", "| case | reason |", "|---|---|"]
        lines += [f"| {c} | {r.replace('|', '/')} |" for c, r in outcome.failures]
        lines += [f"| {c} | not run: {r.replace('|', '/')} (a re-run retries it) |" for c, r in outcome.lost]
    lines += ["", "Columns of `cases.csv`: see the README, *Sweeps and tolerance studies*.", ""]
    files["report.md"] = "\n".join(lines)
    files["summary.json"] = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    return files
