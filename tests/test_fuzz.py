"""Fuzz the command line: seeded mutations of configs, study files, pose CSVs and flags, each run
through `neckopt.cli.main(argv)` and checked against the contract (README "Command line",
issue 12): exit code 0, 1 or 2 only, and the one a case's input calls for where that is clear;
on 2 exactly one non-empty line (<= 1000 characters) on stderr and nothing on stdout; never a
traceback or a warning; 0 only if every pose succeeded; nothing written outside the output the
case names (and on 2 nothing at all); bounded time. Cases that could exhaust memory or never end
(alias bombs, giant grids, /dev/zero) run in a subprocess under RLIMIT_AS = 2 GiB and a timeout.

The case list is fixed: every mutation is drawn from random.Random(seed) at import. Cases whose
input is accepted and then runs a workspace or a design (seconds each) are all run only with
NECKOPT_FUZZ_HEAVY=1; by default a fixed eleven of them. NECKOPT_FUZZ_SEED=N draws another fixed set.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import os
import re
import resource
import subprocess
import sys
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from random import Random

import pytest
import yaml

from neckopt.cli import main
from neckopt.statics import METHODS, MODELS

from conftest import PROTOTYPE, ROOT

ANY = frozenset({0, 1, 2})
BAD = frozenset({2})
OK = frozenset({0})
#: A pose outside the model's domain: refused as input (2) or reported as not solved (1), never 0.
NOT_OK = frozenset({1, 2})

BUDGET_S = 20.0             # per in-process case (a few seconds at most on an idle machine)
ISOLATED_TIMEOUT_S = 20.0
MEMORY_LIMIT = 2 * 2**30
MAX_MESSAGE = 1000
HEAVY = os.environ.get("NECKOPT_FUZZ_HEAVY") == "1"
#: Another fixed set of mutations (the default 0 is the suite's): NECKOPT_FUZZ_SEED=7 explores anew.
SEED = 1200 + 100 * int(os.environ.get("NECKOPT_FUZZ_SEED", "0"))

BASE_TEXT = PROTOTYPE.read_text()
BASE = yaml.safe_load(BASE_TEXT)
L0 = BASE["spring"]["free_length"]


@dataclass(frozen=True)
class Case:
    """One fuzz case. In argv and file contents '{d}' stands for the case's own folder."""
    name: str
    argv: tuple[str, ...]
    files: tuple[tuple[str, bytes], ...] = ()
    expect: frozenset = ANY
    isolate: bool = False       # subprocess with RLIMIT_AS and a timeout
    heavy: bool = False         # only with NECKOPT_FUZZ_HEAVY=1
    allowed: tuple[str, ...] = ("out",)   # what it may write: paths in its folder starting so
    links: tuple[tuple[str, str], ...] = ()   # symlinks (name, target) made in its folder
    stdin: bytes = b""          # isolated cases only


# --- values a mutation puts where a value was ------------------------------------------------------

VALUES = [
    ("str", "abc"), ("numstr", "'0.06'"), ("list3", "[1, 2, 3]"), ("pair", "[0.01, 0.02]"),
    ("dict", "{x: 1}"), ("null", "null"), ("bool", "true"), ("yes", "yes"), ("no-quoted", "'no'"),
    ("zero", "0"), ("negative", "-1"), ("big", "1.0e+308"), ("negbig", "-1.0e+308"),
    ("denormal", "1.0e-320"), ("hugeint", "1" + "0" * 400), ("nan", ".nan"), ("nan-plain", "nan"),
    ("inf", ".inf"), ("neginf", "-.inf"), ("e400", "1e400"), ("date", "2024-01-01"),
    ("timestamp", "2001-12-14t21:59:43.10-05:00"), ("binary", "!!binary aGVsbG8="),
    ("set", "!!set {a, b}"), ("python-tag", "!!python/object/apply:os.getcwd []"),
    ("bad-alias", "*nosuch"), ("longstr", "x" * 100_000), ("unicode", "'ĥéàd ☃ 名前'"),
    ("surrogate", '"\\ud800"'), ("deep", "[" * 2000 + "]" * 2000), ("emptystr", "''"),
    ("hex", "0x10"), ("underscore", "1_000"), ("octal", "010"), ("sexagesimal", "1:30"),
    ("float", "0.05"), ("int", "16"), ("tilde", "~"),
]

#: The config's leaves and what each accepts (config.py's schema, from the README).
LEAVES = {
    "name": "name", "gravity": "positive",
    **{f"spring.{k}": "positive" for k in BASE["spring"]},
    "geometry.base_radius": "positive", "geometry.platform_radius": "positive",
    "payload.mass": "nonneg-range", "payload.com_height": "number-range", "pose.t0": "positive",
    "workspace.theta_p_max_deg": "bend", "limits.tension_min": "nonneg",
    "limits.tension_max": "optional-positive", "design.base_radius_bounds": "bounds",
    "design.platform_radius_bounds": "bounds", "elastica.nodes": "nodes",
}
REQUIRED = {"spring", "geometry", "payload", "pose", *(f"spring.{k}" for k in BASE["spring"]),
            "geometry.base_radius", "geometry.platform_radius", "payload.mass", "pose.t0"}
_EXPONENT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


@functools.lru_cache(maxsize=None)
def _parsed(snippet: str):
    """The Python value PyYAML makes of a snippet, or a YAMLError/other exception instance."""
    try:
        return yaml.safe_load(f"v: {snippet}\n")["v"]
    except Exception as err:        # noqa: BLE001 -- a snippet YAML itself refuses is a bad value
        return err


def _number(v):
    """A finite float, or None where the schema wants a number and this is not one."""
    if isinstance(v, str) and _EXPONENT.fullmatch(v.strip()):
        v = float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        f = float(v)
    except OverflowError:
        return None
    return f if math.isfinite(f) else None


def rejected(kind: str, snippet: str) -> bool:
    """True when the schema must refuse this value for a leaf of this kind (whatever the rest)."""
    v = _parsed(snippet)
    if isinstance(v, Exception):
        return True
    if kind == "name":
        return not isinstance(v, str) or not v.strip()
    if kind == "optional-positive" and v is None:
        return False
    if kind == "bounds":
        if not isinstance(v, list) or len(v) != 2:
            return True
        lo, hi = (_number(x) for x in v)
        return lo is None or hi is None or lo <= 0 or hi <= 0 or lo > hi
    if kind.endswith("-range") and isinstance(v, list):
        if len(v) != 2:
            return True
        lo, hi = (_number(x) for x in v)
        return lo is None or hi is None or lo > hi or (kind.startswith("nonneg") and lo < 0)
    if kind == "nodes":
        return isinstance(v, bool) or not isinstance(v, int) or not 4 <= v <= 200
    x = _number(v)
    if x is None:
        return True
    return {"positive": x <= 0, "optional-positive": x <= 0, "nonneg": x < 0, "nonneg-range": x < 0,
            "bend": not 0 < x < 90}.get(kind, False)


#: ~400 bytes of YAML whose last item expands to 9**10 leaves if anything walks it.
ALIAS_BOMB = "[" + ", ".join(
    [f"&a0 [{', '.join(['lol'] * 9)}]"] + [f"&a{k} [{', '.join([f'*a{k - 1}'] * 9)}]" for k in range(1, 10)]) + "]"


# --- config mutations ------------------------------------------------------------------------------

def _leaf_line(text: str, path: str) -> tuple[int, re.Match]:
    key = path.split(".")[-1]
    lines = text.split("\n")
    for i, line in enumerate(lines):
        m = re.match(rf"^(\s*){re.escape(key)}:(\s*)([^#\n]*?)(\s*#.*)?$", line)
        if m and (("." in path) == bool(m.group(1))):
            return i, m
    raise KeyError(path)


def replace_value(text: str, path: str, snippet: str) -> str:
    lines = text.split("\n")
    i, m = _leaf_line(text, path)
    lines[i] = f"{m.group(1)}{path.split('.')[-1]}: {snippet}{m.group(4) or ''}"
    return "\n".join(lines)


def _typo(rng: Random, key: str) -> str:
    variants = [key + "s", key.upper(), key[:-1], key.replace("_", "-"), key + "_", "_" + key,
                key.capitalize(), key[::-1]]
    return rng.choice([v for v in variants if v != key] or [key + "x"])


def _dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)


def _config_mutation(rng: Random) -> tuple[str, bytes, frozenset]:
    """(label, file bytes, allowed exit codes of `config` on it)."""
    kind = rng.choices(["value", "delete", "rename", "unknown", "section", "duplicate", "truncate",
                        "bytes", "flip", "encoding", "shape", "alias"],
                       weights=[40, 8, 6, 4, 5, 5, 8, 3, 5, 4, 6, 2])[0]
    data = copy.deepcopy(BASE)
    if kind == "value":
        path = rng.choice(list(LEAVES))
        label, snippet = rng.choice(VALUES)
        text = replace_value(BASE_TEXT, path, snippet)
        return f"value-{path}={label}", text.encode(), BAD if rejected(LEAVES[path], snippet) else frozenset({0, 2})
    if kind == "delete":
        path = rng.choice(list(LEAVES) + ["spring", "geometry", "payload", "pose", "workspace", "limits",
                                           "design", "elastica", "gravity"])
        parts = path.split(".")
        del (data[parts[0]] if len(parts) == 2 else data)[parts[-1]]
        return f"delete-{path}", _dump(data).encode(), BAD if path in REQUIRED else OK
    if kind == "rename":
        path = rng.choice(list(LEAVES) + list(data))
        parts = path.split(".")
        holder = data[parts[0]] if len(parts) == 2 else data
        holder[_typo(rng, parts[-1])] = holder.pop(parts[-1])
        return f"rename-{path}", _dump(data).encode(), BAD
    if kind == "unknown":
        section = rng.choice([None, "spring", "geometry", "payload", "limits"])
        (data if section is None else data[section])[rng.choice(["colour", "Rate", "extra", "t_0"])] = 1
        return f"unknown-key-in-{section}", _dump(data).encode(), BAD
    if kind == "section":
        section = rng.choice(list(data)[2:])
        label, value = rng.choice([("scalar", 5), ("list", [1, 2]), ("null", None), ("string", "x")])
        data[section] = value
        optional_null = value is None and section not in REQUIRED
        return f"section-{section}={label}", _dump(data).encode(), frozenset({0, 2}) if optional_null else BAD
    if kind == "duplicate":
        path = rng.choice(list(LEAVES))
        lines = BASE_TEXT.split("\n")
        j, m = _leaf_line(BASE_TEXT, path)
        lines.insert(j + 1, f"{m.group(1)}{path.split('.')[-1]}: {m.group(3)}")
        if rng.random() < 0.3:
            lines.append("spring:\n  rate: 1000")
            path += "+section"
        return f"duplicate-{path}", "\n".join(lines).encode(), BAD
    if kind == "truncate":
        k = rng.randrange(len(BASE_TEXT.encode()))
        return f"truncate-at-{k}", BASE_TEXT.encode()[:k], frozenset({0, 2})
    if kind == "bytes":
        n = rng.choice([1, 7, 100, 2000])
        return f"random-bytes-{n}", rng.randbytes(n), BAD
    if kind == "flip":
        raw = bytearray(BASE_TEXT.encode())
        for _ in range(rng.randint(1, 5)):
            raw[rng.randrange(len(raw))] = rng.randrange(256)
        return "byte-flips", bytes(raw), frozenset({0, 2})
    if kind == "encoding":
        label, raw = rng.choice([
            ("utf-16", BASE_TEXT.encode("utf-16")), ("utf-32", BASE_TEXT.encode("utf-32")),
            ("utf-8-bom", BASE_TEXT.encode("utf-8-sig")), ("latin-1-comment", (BASE_TEXT + "# caf\xe9\n").encode("latin-1")),
            ("crlf", BASE_TEXT.replace("\n", "\r\n").encode()), ("nul", BASE_TEXT.encode() + b"\x00")])
        return f"encoding-{label}", raw, OK if label == "crlf" else frozenset({0, 2})
    if kind == "shape":
        label, text = rng.choice([
            ("empty", ""), ("comment-only", "# nothing\n"), ("two-documents", BASE_TEXT + "\n---\nname: x\n"),
            ("top-list", "- 1\n- 2\n"), ("top-scalar", "42\n"), ("tabs", BASE_TEXT.replace("  free_length", "\tfree_length")),
            ("int-key", BASE_TEXT + "1: 2\n"), ("null-key", BASE_TEXT + "null: 2\n"),
            ("complex-key", BASE_TEXT + "? [a, b]\n: 1\n"), ("document-end", "...\n"),
            ("merge-key", BASE_TEXT.replace("geometry:\n", "geometry:\n  <<: {base_radius: 0.07}\n"))])
        # A merge key is YAML 1.1, not an error; here the explicit key overrides what it merges.
        return f"shape-{label}", text.encode(), frozenset({0, 2}) if label == "merge-key" else BAD
    # An anchor and an alias: the platform radius is the base radius. Valid YAML; a config may
    # still refuse aliases outright (the cheap defence against alias bombs).
    text = replace_value(replace_value(BASE_TEXT, "geometry.base_radius", "&r 0.06"), "geometry.platform_radius", "*r")
    return "alias", text.encode(), frozenset({0, 2})


def config_cases(n: int = 130, seed: int = SEED + 1) -> list[Case]:
    rng = Random(seed)
    cases = []
    for i in range(n):
        label, raw, expect = _config_mutation(rng)
        cmd = rng.choices(["config", "config-json", "solve", "solve-json", "workspace"], weights=[45, 20, 15, 12, 8])[0]
        argv = {"config": ("config", "{d}/c.yaml"), "config-json": ("config", "{d}/c.yaml", "--json"),
                "solve": ("solve", "{d}/c.yaml", "--theta-s", "20", "--theta-p", "10"),
                "solve-json": ("solve", "{d}/c.yaml", "--theta-s", "200", "--theta-p", "15", "--json"),
                "workspace": ("workspace", "{d}/c.yaml", "--grid", "4x2", "--quiet", "--out", "{d}/out")}[cmd]
        if not cmd.startswith("config") and expect != BAD:
            expect = ANY
        cases.append(Case(f"config-{i:03d}-{cmd}-{label}", argv, (("c.yaml", raw),), expect))
    # Names that are paths: with several configs the workspace writes one folder per name.
    for j, name in enumerate(["../escape", "{d}/abs-escape", "..", "a/../../escape2", ".", "out", ""]):
        text = replace_value(BASE_TEXT, "name", json.dumps(name))
        other = replace_value(BASE_TEXT, "name", "other")
        cases.append(Case(f"config-name-path-{j}", ("workspace", "{d}/c.yaml", "{d}/o.yaml", "--grid", "3x1",
                                                     "--quiet", "--out", "{d}/out"),
                          (("c.yaml", text.encode()), ("o.yaml", other.encode())), ANY))
    return cases


def isolated_config_cases() -> list[Case]:
    cases = [Case(f"isolated-config-alias-bomb-{path}", ("config", "{d}/c.yaml"),
                  (("c.yaml", replace_value(BASE_TEXT, path, ALIAS_BOMB).encode()),), BAD, isolate=True)
             for path in ("gravity", "name", "payload.mass", "spring.rate")]
    cases.append(Case("isolated-config-alias-bomb-unknown-key", ("config", "{d}/c.yaml"),
                      (("c.yaml", (BASE_TEXT + f"bomb: {ALIAS_BOMB}\n").encode()),), BAD, isolate=True))
    cases.append(Case("isolated-config-1MB-digits", ("config", "{d}/c.yaml"),
                      (("c.yaml", replace_value(BASE_TEXT, "spring.rate", "9" * 2**20).encode()),), BAD, isolate=True))
    cases.append(Case("isolated-config-1MB-float", ("solve", "{d}/c.yaml", "--theta-s", "1", "--theta-p", "1"),
                      (("c.yaml", replace_value(BASE_TEXT, "spring.rate", "4153." + "0" * 2**20).encode()),), ANY,
                      isolate=True))
    cases.append(Case("isolated-config-deep-50000", ("config", "{d}/c.yaml"),
                      (("c.yaml", replace_value(BASE_TEXT, "gravity", "[" * 50_000 + "]" * 50_000).encode()),), BAD,
                      isolate=True))
    for dev in ("/dev/zero", "/dev/urandom"):
        cases.append(Case(f"isolated-config-{dev[5:]}", ("config", dev), (), BAD, isolate=True))
        cases.append(Case(f"isolated-poses-{dev[5:]}", ("solve", str(PROTOTYPE), "--poses", dev), (), BAD, isolate=True))
    cases.append(Case("isolated-config-stdin", ("config", "-"), (), OK, isolate=True, stdin=BASE_TEXT.encode()))
    cases.append(Case("isolated-config-stdin-bomb", ("config", "-"), (), BAD, isolate=True,
                      stdin=replace_value(BASE_TEXT, "gravity", ALIAS_BOMB).encode()))
    cases.append(Case("isolated-config-stdin-empty", ("config", "-"), (), BAD, isolate=True))
    cases.append(Case("isolated-config-1e6-leaves", ("config", "{d}/c.yaml"),
                      (("c.yaml", replace_value(BASE_TEXT, "gravity", "[" + "1," * 10**6 + "1]").encode()),), BAD,
                      isolate=True))
    return cases


# --- study files -----------------------------------------------------------------------------------

def _study(problem: str, settings: dict | None, **top) -> dict:
    data = {"problem": problem, "description": "fuzz", "config": "gao.yaml", "output": "out"}
    if problem == "workspace":
        data["model"] = "linear"
    data.update(top)
    if settings is not None:
        data["settings"] = settings
    return data


STUDY_KEYS = {       # settings key -> what it accepts
    "workspace": {"grid": "grid", "theta_p_max_deg": "bend", "t0": "positive"},
    "design": {"objective": "objective", "measure": "measure", "start": "start", "surface_grid": "count"},
}
#: Values a setting of this kind may not take in-process: accepted, they size an allocation.
_SIZING = {"big", "hugeint", "underscore", "sexagesimal"}


def _setting_rejected(kind: str, snippet: str) -> bool:
    v = _parsed(snippet)
    if isinstance(v, Exception):
        return True
    if kind == "grid":
        return not (isinstance(v, str) and re.fullmatch(r"\s*\d+\s*[xX]\s*\d+\s*", v)
                    and all(int(n) >= 1 for n in re.findall(r"\d+", v)))
    if kind == "objective":
        return v not in ("average", "minmax")
    if kind == "measure":
        return v not in ("sum", "max")
    if kind == "start":
        return not (isinstance(v, list) and len(v) == 2 and all(_number(x) is not None for x in v))
    if kind == "count":
        return isinstance(v, bool) or not isinstance(v, int) or v < 1
    return rejected(kind, snippet)


def _study_text(data: dict, path: tuple[str, ...] | None = None, snippet: str | None = None) -> str:
    """The study as YAML, with the value at `path` replaced by a raw YAML snippet."""
    marker = "__FUZZ_VALUE__"
    if path is not None:
        holder = data
        for p in path[:-1]:
            holder = holder[p]
        holder[path[-1]] = marker
    text = yaml.safe_dump(data, sort_keys=False)
    return text.replace(f"'{marker}'", snippet).replace(marker, snippet) if path is not None else text


def study_cases(n: int = 50, seed: int = SEED + 2) -> list[Case]:
    rng = Random(seed)
    gao = ("gao.yaml", BASE_TEXT.encode())
    cases = []
    for i in range(n):
        allowed = ("out",)
        kind = rng.choices(["setting", "top", "delete", "unknown", "duplicate", "truncate", "bytes"],
                           weights=[45, 20, 8, 5, 5, 8, 3])[0]
        problem = rng.choices(["workspace", "design"], weights=[3, 1])[0]
        data = _study("workspace", {"grid": "4x2"}) if problem == "workspace" else \
            _study("design", {"objective": "minmax", "measure": "max", "surface_grid": 3})
        if kind == "setting":
            key = rng.choice(list(STUDY_KEYS[problem]))
            label, snippet = rng.choice([v for v in VALUES if v[0] not in _SIZING])
            text = _study_text(data, ("settings", key), snippet)
            expect = BAD if _setting_rejected(STUDY_KEYS[problem][key], snippet) else ANY
            name = f"{problem}-settings.{key}={label}"
        elif kind == "top":
            key = rng.choice(["problem", "model", "config", "output", "settings"])
            paths = [("missing-file", "nosuch.yaml"), ("directory", "."), ("itself", "study.yaml"),
                     ("at-a-file", "gao.yaml"), ("under-a-file", "gao.yaml/sub")]
            label, snippet = rng.choice(VALUES + paths * (key in ("config", "output")))
            text = _study_text(data, (key,), snippet)
            v = _parsed(snippet)
            if key == "problem":
                expect = ANY if v == problem else BAD
            elif key == "model":
                expect = ANY if v in ("linear", "elastica", None) else BAD
            elif key == "settings":
                expect = ANY if v is None else BAD
            elif key == "config":
                expect = ANY if label == "at-a-file" else BAD   # gao.yaml is the only config there
            elif not isinstance(v, str) or label in ("at-a-file", "itself", "under-a-file", "emptystr"):
                expect = BAD
            else:       # a new folder the study names, or the study's own folder
                expect, allowed = ANY, ("" if label == "directory" else str(v),)
            name = f"{problem}-{key}={label}"
        elif kind == "delete":
            key = rng.choice(["problem", "config", "output", "settings", "description"])
            del data[key]
            text = _study_text(data)
            expect = BAD if key in ("problem", "config", "output") else ANY
            name = f"{problem}-delete-{key}"
        elif kind == "unknown":
            where = rng.choice(["top", "settings"])
            (data if where == "top" else data["settings"])["colour"] = "red"
            text, expect, name = _study_text(data), BAD, f"{problem}-unknown-in-{where}"
        elif kind == "duplicate":
            text = _study_text(data) + rng.choice(["problem: workspace\n", "output: out2\n", "config: gao.yaml\n"])
            expect, name = BAD, f"{problem}-duplicate-key"
        elif kind == "truncate":
            raw = _study_text(data).encode()
            k = rng.randrange(len(raw))
            text, expect, name = raw[:k].decode(errors="replace"), ANY, f"{problem}-truncate-at-{k}"
        else:
            text, expect, name = rng.randbytes(200).decode("latin-1"), BAD, f"{problem}-random-bytes"
        files = (gao, ("study.yaml", text.encode("utf-8", "surrogatepass")))
        cases.append(Case(f"study-{i:03d}-{name}", ("run", "{d}/study.yaml", "--quiet"), files, expect,
                          allowed=allowed))
    good = _study_text(_study("workspace", {"grid": "4x2"}))
    bad = _study_text(_study("workspace", {"grid": "4x2", "t0": "abc"}, output="out-bad"))
    suites = [
        ("itself", {"problem": "suite", "studies": ["study.yaml"]}, BAD),
        ("missing", {"problem": "suite", "studies": ["ws.yaml", "nosuch.yaml"]}, BAD),
        ("empty", {"problem": "suite", "studies": []}, BAD),
        ("string", {"problem": "suite", "studies": "ws.yaml"}, BAD),
        ("ints", {"problem": "suite", "studies": [1, 2]}, BAD),
        ("good-then-bad", {"problem": "suite", "studies": ["ws.yaml", "bad.yaml"]}, BAD),
        ("mutual", {"problem": "suite", "studies": ["loop.yaml"]}, BAD),
        ("valid", {"problem": "suite", "studies": ["ws.yaml"]}, OK),
    ]
    loop = _study_text({"problem": "suite", "studies": ["study.yaml"]})
    for label, data, expect in suites:
        files = (gao, ("ws.yaml", good.encode()), ("bad.yaml", bad.encode()), ("loop.yaml", loop.encode()),
                 ("study.yaml", _study_text(data).encode()))
        cases.append(Case(f"study-suite-{label}", ("run", "{d}/study.yaml", "--quiet"), files, expect))
    cases.append(Case("study-workspace-valid", ("run", "{d}/study.yaml"), (gao, ("study.yaml", good.encode())), OK))
    return cases


def isolated_study_cases() -> list[Case]:
    gao = ("gao.yaml", BASE_TEXT.encode())
    cases = []
    for label, problem, key, snippet in [
            ("grid-1e6x1e6", "workspace", "grid", "1000000x1000000"), ("grid-5000-digits", "workspace", "grid", "9" * 5000 + "x1"),
            ("grid-bomb", "workspace", "grid", ALIAS_BOMB), ("theta-p-max-1e-300", "workspace", "theta_p_max_deg", "1.0e-300"),
            ("surface-grid-100000", "design", "surface_grid", "100000"), ("surface-grid-1e308", "design", "surface_grid", "1.0e+308"),
            ("surface-grid-hugeint", "design", "surface_grid", "1" + "0" * 400)]:
        settings = {"grid": "4x2"} if problem == "workspace" else {"objective": "minmax", "measure": "max"}
        text = _study_text(_study(problem, settings), ("settings", key), snippet)
        expect = ANY if label == "theta-p-max-1e-300" else BAD
        cases.append(Case(f"isolated-study-{label}", ("run", "{d}/study.yaml", "--quiet"),
                          (gao, ("study.yaml", text.encode())), expect, isolate=True))
    # A validation study that is accepted runs for minutes: only refusals are tried, under a timeout.
    for label, snippet in [("no-quoted", "'no'"), ("int", "5"), ("list", "[true]"), ("string", "maybe")]:
        text = _study_text(_study("validation", {"designs": True}), ("settings", "designs"), snippet)
        cases.append(Case(f"isolated-study-validation-designs={label}", ("run", "{d}/study.yaml", "--quiet"),
                          (gao, ("study.yaml", text.encode())), BAD, isolate=True))
    return cases


# --- pose CSVs -------------------------------------------------------------------------------------

def _rows(rng: Random, n: int, t0: bool) -> list[list[str]]:
    return [[f"{rng.uniform(0, 360):.6g}", f"{rng.uniform(0.5, 20):.6g}"] + ([f"{rng.uniform(0.08, 0.09):.5g}"] if t0 else [])
            for _ in range(n)]


def _csv(header: list[str], rows: list[list[str]], eol: str = "\n") -> str:
    return eol.join([",".join(header)] + [",".join(r) for r in rows]) + eol


def csv_cases(n: int = 55, seed: int = SEED + 3) -> list[Case]:
    rng = Random(seed)
    cases = []
    for i in range(n):
        t0 = rng.random() < 0.3
        header = ["theta_s_deg", "theta_p_deg"] + (["t0"] if t0 else [])
        rows = _rows(rng, rng.randint(1, 6), t0)
        kind = rng.choice(["valid", "bom", "crlf", "spaces", "quoted", "blank-lines", "dup-column", "extra-field",
                           "missing-field", "unknown-column", "missing-column", "upper-header", "empty", "header-only",
                           "bad-cell", "domain", "straight", "semicolon", "comment", "nul", "latin-1", "utf-16",
                           "random-bytes", "truncate", "long-line", "many-rows", "t0-domain"])
        expect, text = OK, None
        if kind == "valid":
            pass
        elif kind == "bom":
            text = "\ufeff" + _csv(header, rows)
        elif kind == "crlf":
            text = _csv(header, rows, "\r\n")
        elif kind == "spaces":
            text = _csv([f" {h} " for h in header], rows)
        elif kind == "quoted":
            text = _csv(header, [[f'"{v}"' for v in r] for r in rows])
        elif kind == "blank-lines":
            text = _csv(header, rows) + "\n\n"
        elif kind == "dup-column":
            header, rows, expect = header + [header[1]], [r + [r[1]] for r in rows], BAD
        elif kind == "extra-field":
            rows[rng.randrange(len(rows))].append("7")
            expect = BAD
        elif kind == "missing-field":
            rows[rng.randrange(len(rows))].pop()
            expect = BAD
        elif kind == "unknown-column":
            header, rows, expect = header + ["mass"], [r + ["0.1"] for r in rows], BAD
        elif kind == "missing-column":
            header, rows, expect = header[:1], [r[:1] for r in rows], BAD
        elif kind == "upper-header":
            header, expect = [h.upper() for h in header], BAD
        elif kind == "empty":
            text, expect = "", BAD
        elif kind == "header-only":
            text, expect = _csv(header, []), BAD
        elif kind == "bad-cell":
            r = rng.randrange(len(rows))
            rows[r][rng.randrange(len(rows[r]))] = rng.choice(["abc", "", "nan", "inf", "-inf", "1e400", "0x10", "1,5", "NaN"])
            expect = BAD
        elif kind == "domain":
            rows[rng.randrange(len(rows))][1] = rng.choice(["90", "180", "-20", "1e308", "-1e-300", "89.9999999"])
            expect = NOT_OK if any(not 0 <= float(r[1]) < 90 for r in rows) else ANY
        elif kind == "straight":
            rows[rng.randrange(len(rows))][1] = rng.choice(["0", "1e-300", "-0", "5e-324"])
        elif kind == "semicolon":
            text, expect = _csv(header, rows).replace(",", ";"), BAD
        elif kind == "comment":
            text, expect = "# poses\n" + _csv(header, rows), BAD
        elif kind == "nul":
            text, expect = _csv(header, rows).replace(",", ",\x00", 1), BAD
        elif kind == "latin-1":
            raw = _csv(header, rows).encode() + b"1\xe9,2\n"
            cases.append(Case(f"csv-{i:03d}-{kind}", _csv_argv(rng), (("poses.csv", raw),), BAD))
            continue
        elif kind == "utf-16":
            cases.append(Case(f"csv-{i:03d}-{kind}", _csv_argv(rng), (("poses.csv", _csv(header, rows).encode("utf-16")),),
                              frozenset({0, 2})))
            continue
        elif kind == "random-bytes":
            cases.append(Case(f"csv-{i:03d}-{kind}", _csv_argv(rng), (("poses.csv", rng.randbytes(300)),), BAD))
            continue
        elif kind == "truncate":
            full = _csv(header, rows)
            text, expect = full[:rng.randrange(len(full))], ANY
        elif kind == "long-line":
            text, expect = _csv(header, rows) + "1" * 2**20 + ",2\n", BAD
        elif kind == "many-rows":
            rows = _rows(rng, 5000, t0)
        elif kind == "t0-domain":
            header = ["theta_s_deg", "theta_p_deg", "t0"]
            rows = [r[:2] + [rng.choice(["0", "-0.01", "0.2", str(L0), "1e308"])] for r in rows]
            expect = NOT_OK
        text = _csv(header, rows) if text is None else text
        argv = _csv_argv(rng) if kind != "many-rows" else ("solve", str(PROTOTYPE), "--poses", "{d}/poses.csv")
        cases.append(Case(f"csv-{i:03d}-{kind}", argv, (("poses.csv", text.encode()),), expect))
    good = ("poses.csv", _csv(["theta_s_deg", "theta_p_deg"], [["20", "20"], ["45", "10"]]).encode())
    for label, out, expect, extra in [
            ("into-missing-folder", "{d}/nodir/out.csv", frozenset({0, 2}), ()), ("at-a-folder", "{d}", BAD, ()),
            ("under-a-file", "{d}/poses.csv/x.csv", BAD, ()), ("over-the-input", "{d}/poses.csv", ANY, ()),
            ("existing", "{d}/out.csv", OK, (("out.csv", b"old\n"),))]:
        cases.append(Case(f"csv-out-{label}", ("solve", str(PROTOTYPE), "--poses", "{d}/poses.csv", "--out", out),
                          (good,) + extra, expect, allowed={"over-the-input": ("poses.csv",),
                                                            "into-missing-folder": ("nodir",)}.get(label, ("out",))))
    # --out at a symlink: replace the link or refuse, never write through it onto its target.
    cases.append(Case("csv-out-symlink", ("solve", str(PROTOTYPE), "--poses", "{d}/poses.csv", "--out", "{d}/out.csv"),
                      (good, ("victim.txt", b"keep me\n")), frozenset({0, 2}), links=(("out.csv", "victim.txt"),)))
    cases.append(Case("csv-out-dangling-symlink", ("solve", str(PROTOTYPE), "--poses", "{d}/poses.csv", "--out",
                                                   "{d}/out.csv"), (good,), frozenset({0, 2}),
                      links=(("out.csv", "elsewhere/new.txt"),)))
    # A stiff spring compressed near its buckling load (F2 t0 ~ 4 pi^2 beta0 / l0 at t0 = l0 / 2):
    # whatever is reported solved must hold the balance.
    poses = _csv(["theta_s_deg", "theta_p_deg"], [["20", "1"], ["20", "10"], ["45", "20"], ["0", "0"]])
    for rate in ("30000", "35000", "35800", "36500", "40000"):
        text = replace_value(replace_value(BASE_TEXT, "spring.rate", rate), "pose.t0", "0.0508")
        for method in ("closed-form", "ipopt"):
            cases.append(Case(f"csv-near-buckling-rate={rate}-{method}",
                              ("solve", "{d}/c.yaml", "--poses", "{d}/poses.csv", "--json", "--method", method),
                              (("c.yaml", text.encode()), ("poses.csv", poses.encode())), ANY))
    for label, path in [("missing", "{d}/nosuch.csv"), ("folder", "{d}"), ("dev-null", "/dev/null")]:
        cases.append(Case(f"csv-path-{label}", ("solve", str(PROTOTYPE), "--poses", path), (), BAD))
    return cases


def _csv_argv(rng: Random) -> tuple[str, ...]:
    argv = ["solve", str(PROTOTYPE), "--poses", "{d}/poses.csv"]
    argv += rng.choice([[], ["--json"], ["--out", "{d}/out.csv"], ["--method", "ipopt"], ["--json", "--mass", "0.2"],
                        ["--model", "elastica", "--method", "newton"]])
    return tuple(argv)


# --- command lines ---------------------------------------------------------------------------------

NUMBERS = ["20", "0", "-1", "-20", "1e308", "-1e308", "1e400", "nan", "inf", "-inf", "1e-300", "-1e-300", "abc",
           "", "0x10", "1_0", " 5", "89.99", "90", "360", "720", "1e6", "-0", "5e-7", "0.085", "0.05", "-1e-3", "1e-7"]
GRIDS = ["6x3", "4x2", "1x1", "3x1", "2x2", "6X3", " 4x2", "0x3", "-1x2", "6x", "x3", "6x3x1", "abc", "1.5x2", "", "3x0"]
FLAGS = {
    "solve": {"--theta-s": NUMBERS, "--theta-p": NUMBERS, "--t0": NUMBERS, "--model": ["linear", "elastica", "rod", ""],
              "--method": ["closed-form", "ipopt", "newton", "exact"], "--mass": NUMBERS, "--com-height": NUMBERS,
              "--json": None},
    "workspace": {"--grid": GRIDS, "--theta-p-max": NUMBERS, "--t0": NUMBERS, "--model": ["linear", "elastica", "x"],
                  "--json": None, "--out": ["{d}/out", "{d}/c.yaml", "{d}/c.yaml/sub"],
                  "--quiet": None},
    "design": {"--objective": ["average", "minmax", "mean"], "--measure": ["sum", "max", "min"],
               "--model": ["linear", "elastica", "x"], "--json": None, "--out": ["{d}/out", "{d}/c.yaml"]},
    "config": {"--json": None},
    "run": {"--quiet": None},
}
NUMERIC = {"--theta-s", "--theta-p", "--t0", "--mass", "--com-height", "--theta-p-max"}
CHOICES = {"--model": MODELS, "--method": tuple({m for ms in METHODS.values() for m in ms}),
           "--objective": ("average", "minmax"), "--measure": ("sum", "max")}


def _float(text: str):
    try:
        return float(text)
    except ValueError:
        return None


def _flags_expect(command: str, given: list[tuple[str, str | None]], broken: bool) -> frozenset:
    """BAD when the command line is certainly wrong (whatever the rest), else ANY."""
    if broken:
        return BAD
    last = {}
    for flag, value in given:
        if flag in NUMERIC and _float(value) is None:
            return BAD                          # argparse converts every occurrence
        if flag == "--grid" and not re.fullmatch(r"\s*[1-9]\d*\s*[xX]\s*[1-9]\d*\s*", value):
            return BAD
        if flag in CHOICES and value not in CHOICES[flag]:
            return BAD
        last[flag] = value
    num = {k: _float(v) for k, v in last.items() if k in NUMERIC}
    if any(not math.isfinite(v) for v in num.values()):
        return BAD
    if num.get("--mass", 0) < 0 or not 0 < num.get("--theta-p-max", 1) < 90:
        return BAD
    if "--t0" in num and not 0 < num["--t0"] < L0:
        return BAD
    model, method = last.get("--model", "linear"), last.get("--method")
    if method is not None and method not in METHODS[model]:
        return BAD
    if command == "solve":
        if "--theta-s" not in num or "--theta-p" not in num:
            return BAD
        if not 0 <= num["--theta-p"] < 90:
            return NOT_OK
    if command == "design" and ("--objective" not in last or "--measure" not in last):
        return BAD
    if command in ("workspace", "design") and last.get("--out") not in (None, "{d}/out"):
        return BAD
    return ANY


def flag_cases(n: int = 100, seed: int = SEED + 4) -> list[Case]:
    rng = Random(seed)
    gao = ("c.yaml", BASE_TEXT.encode())
    small = ("study.yaml", _study_text(_study("workspace", {"grid": "2x1"})).encode())
    cases = []
    for i in range(n):
        command = rng.choices(list(FLAGS), weights=[50, 22, 10, 8, 10])[0]
        positional = {"solve": ["{d}/c.yaml"], "workspace": ["{d}/c.yaml"] * rng.choice([1, 1, 2]),
                      "design": ["{d}/c.yaml"], "config": ["{d}/c.yaml"], "run": ["{d}/study.yaml"]}[command]
        given: list[tuple[str, str | None]] = []
        if command == "solve" and rng.random() < 0.7:
            given += [("--theta-s", rng.choice(NUMBERS[:12])), ("--theta-p", rng.choice(["20", "10", "0", "19.99"]))]
        if command == "design":
            given += [("--objective", rng.choice(FLAGS["design"]["--objective"])),
                      ("--measure", rng.choice(FLAGS["design"]["--measure"]))]
        for _ in range(rng.randint(0, 4)):
            flag = rng.choice(list(FLAGS[command]))
            values = FLAGS[command][flag]
            given.append((flag, None if values is None else rng.choice(values)))
        if given and rng.random() < 0.15:
            given.append(rng.choice(given))                         # a repeated flag
        broken = False
        argv = [command, *positional]
        for flag, value in given:
            argv += [flag] if value is None else [flag, value]
        r = rng.random()
        valued = [f for f, v in FLAGS[command].items() if v is not None]
        if r < 0.07 and valued:
            argv.append(rng.choice(valued))                         # a value missing at the end
            broken = True
        elif r < 0.12:
            argv.insert(rng.randint(1, len(argv)), rng.choice(["--bogus", "-x", "--grid=", "--json=1", "--version=2"]))
            broken = True
        elif r < 0.15:
            argv.remove(positional[0])
            broken = not (command == "workspace" and len(positional) > 1)
        if command == "workspace" and not any(f == "--grid" for f, _ in given):
            argv += ["--grid", "3x2"]
        expect = _flags_expect(command, [(f, v) for f, v in given if v is not None], broken)
        cases.append(Case(f"flags-{i:03d}-{command}", tuple(argv), (gao, small), expect))
    cases += [Case("flags-version", ("--version",), (), OK), Case("flags-none", (), (), BAD),
              Case("flags-unknown-command", ("frobnicate",), (), BAD),
              Case("flags-config-stdin-missing", ("config",), (), BAD)]
    return cases


def _computes(case: Case) -> bool:
    """A case that, if its input is accepted, runs a workspace analysis or a design (seconds)."""
    return case.expect != BAD and bool(case.argv) and case.argv[0] in ("workspace", "run", "design")


def _quota(cases: list[Case], keep: int = 7) -> list[Case]:
    """All but `keep` (evenly spread) of the computing cases are heavy, and the names that try to
    escape --out: the default run stays fast."""
    always = {f"config-name-path-{j}" for j in range(4)}
    computing = [i for i, c in enumerate(cases) if _computes(c)]
    others = [i for i in computing if cases[i].name not in always]
    kept = set(others[::max(1, len(others) // keep)][:keep]) | {i for i in computing if cases[i].name in always}
    return [dataclasses.replace(c, heavy=True) if i in computing and i not in kept else c
            for i, c in enumerate(cases)]


CASES = _quota(config_cases() + study_cases() + csv_cases() + flag_cases())
def found_cases() -> list[Case]:
    """Mutations other seeds found (NECKOPT_FUZZ_SEED=1..3), kept in every run."""
    gao = ("c.yaml", BASE_TEXT.encode())
    return [
        Case("found-elastica-newton-bend-near-90", ("solve", "{d}/c.yaml", "--theta-s", "20", "--theta-p", "89.9999999",
                                                    "--model", "elastica", "--method", "newton"), (gao,), ANY),
        Case("found-mass-1e308", ("solve", "{d}/c.yaml", "--theta-s", "20", "--theta-p", "20", "--mass", "1e308"),
             (gao,), NOT_OK),
        Case("found-mass-1e308-elastica", ("solve", "{d}/c.yaml", "--theta-s", "-20", "--theta-p", "20", "--model",
                                           "elastica", "--t0", "0.05", "--mass", "1e308"), (gao,), NOT_OK),
    ]


def slow_found_cases() -> list[Case]:
    """Found by other seeds; each took 20-50 s: in a subprocess, heavy."""
    big = replace_value(BASE_TEXT, "geometry.base_radius", "1:30")      # YAML 1.1 base 60: 90 m
    tiny = _study_text(_study("workspace", {"grid": "4x2", "theta_p_max_deg": "__TINY__"})).replace("__TINY__", "1.0e-320")
    return [Case("found-workspace-base-radius-90m", ("workspace", "{d}/c.yaml", "--grid", "4x2", "--quiet"),
                 (("c.yaml", big.encode()),), ANY, isolate=True, heavy=True),
            Case("found-study-theta-p-max-1e-320", ("run", "{d}/study.yaml", "--quiet"),
                 (("gao.yaml", BASE_TEXT.encode()), ("study.yaml", tiny.encode())), ANY, isolate=True, heavy=True)]


CASES += found_cases()
ISOLATED = isolated_config_cases() + isolated_study_cases() + slow_found_cases()


# --- running and checking --------------------------------------------------------------------------

def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for p in folder.rglob("*"):
        try:
            st = p.lstat()
        except OSError:
            continue
        kind = st.st_mode & 0o170000
        out[p.relative_to(folder).as_posix()] = (st.st_size, st.st_mtime_ns, st.st_mode & 0o777 if kind == 0o100000
                                                 else 0o044)
    return out


def _repo_state() -> dict:
    state = {name: sorted(_snapshot(ROOT / name).items()) for name in ("results", "configs", "problems")}
    state["top"] = sorted(p.name for p in ROOT.iterdir() if not p.name.startswith((".", "__")))
    state["cwd"] = sorted(p.name for p in Path.cwd().iterdir() if not p.name.startswith((".", "__")))
    return state


@pytest.fixture(scope="module", autouse=True)
def repo_untouched():
    """No case may write in the repository (results/, configs/, problems/, new top-level files)."""
    before = _repo_state()
    yield
    after = _repo_state()
    changed = {k: sorted({str(x[0] if isinstance(x, tuple) else x) for x in set(after[k]) ^ set(before[k])})[:5]
               for k in before if after[k] != before[k]}
    assert not changed, f"written in the repository or the working directory while the fuzz ran: {changed}"


def _prepare(case: Case, tmp_path: Path) -> tuple[Path, list[str]]:
    d = tmp_path / "case"
    d.mkdir()
    for name, raw in case.files:
        (d / name).write_bytes(raw.replace(b"{d}", str(d).encode()))
    for name, target in case.links:
        (d / name).symlink_to(target)
    return d, [a.replace("{d}", str(d)) for a in case.argv]


def _records(argv: list[str], out: str) -> list[dict] | None:
    """The pose records `solve --json` printed, or None."""
    if not argv or argv[0] != "solve" or "--out" in argv or "--json" not in argv:
        return None
    try:
        data = json.loads(out)
    except ValueError:
        return [{"status": "<unparseable JSON>"}]
    return [r for r in (data if isinstance(data, list) else [data]) if isinstance(r, dict)]


def _statuses(argv: list[str], out: str) -> list[str] | None:
    """The pose statuses `solve` printed (JSON, CSV or text), or None where it printed none."""
    if not argv or argv[0] != "solve" or "--out" in argv:
        return None
    if "--json" in argv:
        return [r.get("status") for r in _records(argv, out)]
    if "--poses" in argv:
        lines = out.splitlines()
        if not lines or "status" not in lines[0].split(","):
            return None
        k = lines[0].split(",").index("status")
        return [ln.split(",")[k] for ln in lines[1:] if ln]
    found = re.findall(r"status (\w+)", out)
    return found or None


def _umask() -> int:
    """The process umask, read without setting it (Linux); 0o022 where /proc does not say."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    return 0o022


_UMASK = _umask()


def _holds(record: dict) -> bool:
    """A 'solved' record balances: finite numbers, residual within 1e-9 of the loads it balances (the
    spring's F2 or the cables' total pull, whichever is larger: a payload weighs on both)."""
    try:
        numbers = [record["residual"], record["s0"], record["F1"], record["M"], *record["tensions"]]
        load = max(1.0, abs(record["F2"]), sum(abs(t) for t in record["tensions"]))
        return all(math.isfinite(x) for x in numbers) and record["residual"] <= 1e-9 * load
    except (KeyError, TypeError):
        return False


def check(case: Case, argv: list[str], rc, out: str, err: str, elapsed: float, before: dict, after: dict,
          caught: list[str] = ()) -> list[str]:
    problems = []
    if rc not in (0, 1, 2):
        problems.append(f"exit code {rc!r}")
    elif rc not in case.expect:
        problems.append(f"exit {rc}, expected {sorted(case.expect)}")
    if "Traceback" in err:
        problems.append("traceback on stderr")
    if rc == 2:
        lines = err.split("\n")
        if lines and lines[-1] == "":
            lines.pop()
        if len(lines) != 1 or not lines[0].strip():
            problems.append(f"stderr has {len(lines)} lines, expected one")
        elif len(lines[0]) > MAX_MESSAGE:
            problems.append(f"message of {len(lines[0])} characters")
        if out:
            problems.append("stdout not empty on exit 2")
        flag = re.search(r"argument (--[\w-]+): expected one argument", err)
        if flag and flag.group(1) in argv:
            values = [argv[i + 1] if i + 1 < len(argv) else None for i, a in enumerate(argv) if a == flag.group(1)]
            if all(v is not None and _float(v) is not None for v in values):
                problems.append(f"the number after {flag.group(1)} read as an option")
        if after != before:
            problems.append(f"files changed on exit 2: {sorted(set(after.items()) ^ set(before.items()))[:3]}")
    if rc == 1 and not err.strip():
        problems.append("exit 1 with nothing on stderr")
    if "CasADi" in err or re.search(r"^Function \w+ \(0x", err, re.M):
        problems.append("CasADi's own output on stderr")
    if re.search(r"\b\w*Warning\b", err) or caught:
        problems.append(f"a warning: {(list(caught) or [err])[0][:200]}")
    statuses = _statuses(argv, out) if rc in (0, 1) else None
    if statuses is not None:
        if rc == 0 and any(s not in ("solved", "acceptable") for s in statuses):
            problems.append(f"exit 0 with statuses {sorted(set(statuses))}")
        if rc == 1 and all(s in ("solved", "acceptable") for s in statuses):
            problems.append("exit 1 although every pose is solved")
    changed = set(after) - set(before) | {p for p in after if p in before and after[p] != before[p]}
    written = [p for p in changed if not p.startswith(case.allowed)]
    if written:
        problems.append(f"wrote outside its output: {sorted(written)[:3]}")
    private = [p for p in changed if p.startswith(case.allowed) and after[p][2] & ~_UMASK & 0o044 != 0o044 & ~_UMASK]
    if private:
        problems.append(f"created without the umask's read bits: {sorted(private)[:3]} "
                        f"(mode {oct(after[private[0]][2])}, umask {oct(_UMASK)})")
    for r in _records(argv, out) or () if rc in (0, 1) else ():
        if r.get("status") == "solved" and not _holds(r):
            problems.append(f"'solved' with residual {r.get('residual')} (F2 {r.get('F2')} N, "
                            f"tensions {r.get('tensions')})")
            break
    if elapsed > (ISOLATED_TIMEOUT_S if case.isolate else BUDGET_S):
        problems.append(f"took {elapsed:.1f} s")
    return problems


def _report(case: Case, argv: list[str], rc, err: str, problems: list[str]) -> str:
    shown = [a if len(a) < 80 else a[:60] + f"...({len(a)} chars)" for a in argv]
    return (f"{case.name}: {'; '.join(problems)}\n  argv: {shown}\n  exit: {rc}\n"
            f"  stderr: {err[:600]!r}{'...' if len(err) > 600 else ''}")


def _neckopt_frame(tb) -> str:
    frames = traceback.extract_tb(tb)
    ours = [f for f in frames if "neckopt" in f.filename and "tests" not in f.filename] or frames
    f = ours[-1]
    return f"{Path(f.filename).name}:{f.lineno} in {f.name}"


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name) for c in CASES])
def test_fuzz__exit_code_and_one_line_message__mutated_input(case, tmp_path, capsys, monkeypatch):
    if case.heavy and not HEAVY:
        pytest.skip("runs a workspace or a design: set NECKOPT_FUZZ_HEAVY=1")
    # The compiled kernels cost a second or two of gcc per mechanism; the VM computes the same.
    monkeypatch.setenv("NECKOPT_JIT", "0")
    d, argv = _prepare(case, tmp_path)
    before = _snapshot(d)
    t = time.perf_counter()
    escaped = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rc = main(argv)
        except SystemExit as exc:                   # argparse's --version / --help
            rc = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
        except BaseException as exc:                # noqa: BLE001 -- any escape is the finding
            escaped = (f"{case.name}: uncaught {type(exc).__name__}: {str(exc)[:300]} "
                       f"at {_neckopt_frame(exc.__traceback__)}\n  argv: {argv[:8]}")
    if escaped:
        pytest.fail(escaped, pytrace=False)
    elapsed = time.perf_counter() - t
    out, err = capsys.readouterr()
    shown = [f"{w.category.__name__}: {w.message}" for w in caught
             if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning))]
    problems = check(case, argv, rc, out, err, elapsed, before, _snapshot(d), shown)
    if problems:
        pytest.fail(_report(case, argv, rc, err, problems), pytrace=False)


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name) for c in ISOLATED])
def test_fuzz__bounded_memory_and_time__hostile_input(case, tmp_path):
    if case.heavy and not HEAVY:
        pytest.skip("tens of seconds today: set NECKOPT_FUZZ_HEAVY=1")
    d, argv = _prepare(case, tmp_path)
    before = _snapshot(d)
    code = "import sys; from neckopt.cli import main; sys.exit(main(sys.argv[1:]))"
    t = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", code, *argv], cwd=d, capture_output=True,
                              timeout=ISOLATED_TIMEOUT_S, preexec_fn=_limit_memory, input=case.stdin,
                              env={**os.environ, "NECKOPT_JIT": "0"})
    except subprocess.TimeoutExpired:
        proc = None
    if proc is None:
        pytest.fail(f"{case.name}: no answer within {ISOLATED_TIMEOUT_S:g} s\n  argv: {argv[:6]}", pytrace=False)
    elapsed = time.perf_counter() - t
    out, err = (proc.stdout.decode(errors="replace"), proc.stderr.decode(errors="replace"))
    problems = check(case, argv, proc.returncode, out, err, elapsed, before, _snapshot(d))
    if problems:
        pytest.fail(_report(case, argv, proc.returncode, err[-2000:] if "Traceback" in err else err, problems),
                    pytrace=False)
