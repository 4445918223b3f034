"""`neckopt sweep STUDY.yaml`: the command-line front end of neckopt.sweep (no physics here).

Exit codes as the other commands: 0 when every case succeeded; 1 when some case failed or was
not run (a summary line per case on stderr; the table and report are still written); 2 for bad
input (one line), checked before any case runs.
"""
from __future__ import annotations

import argparse
import json
import sys

EXECUTORS = ("serial", "processes", "dask")
#: Failed cases listed on stderr (all of them are in report.md and summary.json).
SHOWN_FAILURES = 20


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if not 1 <= value <= 4096:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number of workers in [1, 4096]")
    return value


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `sweep` subcommand to the `neckopt` parser's subparsers."""
    p = subparsers.add_parser("sweep", help="run a study over many variants of a config (grid, list, "
                                            "catalogue, Monte Carlo)")
    p.add_argument("study", help="a sweep study file (problem: sweep)")
    p.add_argument("--out", help="output folder (default: the study's output)")
    p.add_argument("--workers", type=_workers, help="worker processes (default: the cores)")
    p.add_argument("--executor", choices=EXECUTORS,
                   help="default: the study's executor, else processes (serial for one case or worker)")
    p.add_argument("--scheduler", help="a Dask scheduler address, tcp://HOST:PORT (implies --executor dask)")
    p.add_argument("--json", action="store_true", help='print {"cases", "failed", "output"}')
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def run(args) -> int:
    """Run `neckopt sweep`; returns the exit code."""
    from .sweep import run_sweep
    outcome = run_sweep(args.study, args.out, executor=args.executor, workers=args.workers,
                        scheduler=args.scheduler, quiet=args.quiet)
    if args.json:
        print(json.dumps({"cases": outcome.cases, "failed": outcome.failed, "output": str(outcome.output)}))
    else:
        print(f"wrote {outcome.output} ({outcome.cases} cases, {outcome.failed} failed; {outcome.ran} ran, "
              f"{outcome.skipped} kept from an earlier run)")
    problems = [(c, r) for c, r in outcome.failures] + [(c, f"not run: {r}") for c, r in outcome.lost]
    for case, reason in problems[:SHOWN_FAILURES]:
        print(f"neckopt sweep: case {case}: {reason}", file=sys.stderr)
    if len(problems) > SHOWN_FAILURES:
        print(f"neckopt sweep: ... and {len(problems) - SHOWN_FAILURES} more (see {outcome.output}/report.md)",
              file=sys.stderr)
    return 1 if problems else 0
