"""Mechanism configs: YAML -> validated, frozen dataclasses.

This is the only module that reads YAML. Every rejected value raises :class:`ConfigError`
with one line naming the file, the key, the value and what was expected. SI units inside.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import yaml

#: Default degree of the elastica's Chebyshev collocation: (18) is resolved to the accuracy of a
#: 1e-10 shooting reference from degree 14 on (results/elastica/mesh_convergence.md).
ELASTICA_NODES = 16


class InputError(ValueError):
    """Input that cannot be used (a pose, a flag, a file); the message is one line."""


class ConfigError(InputError):
    """A config (or study file) value that cannot be used; the message is one line."""


@dataclass(frozen=True)
class Spring:
    free_length: float      # l0, m
    pitch: float            # h0, m
    shear_modulus: float    # G, Pa
    youngs_modulus: float   # E, Pa
    coil_radius: float      # r, m
    wire_diameter: float    # d, m
    rate: float             # K, N/m
    flexural_rigidity: float | None = None  # beta0 override, N m^2

    @property
    def second_moment(self) -> float:
        """I = pi d^4 / 64 of the wire section, m^4."""
        return math.pi * self.wire_diameter ** 4 / 64.0

    @property
    def beta0(self) -> float:
        """Uncompressed flexural rigidity beta0 = 2 E G I h0 / (pi r (E + 2G)) (Timoshenko), N m^2."""
        if self.flexural_rigidity is not None:
            return self.flexural_rigidity
        E, G = self.youngs_modulus, self.shear_modulus
        return 2 * E * G * self.second_moment * self.pitch / (math.pi * self.coil_radius * (E + 2 * G))


@dataclass(frozen=True)
class Payload:
    """Payload set: mass (kg) and centre-of-mass height above o (m), each a closed interval."""
    mass: tuple[float, float]
    com_height: tuple[float, float]

    @property
    def nominal(self) -> tuple[float, float]:
        """The payload `solve` uses: each range's lower end (the scalar when not a range)."""
        return self.mass[0], self.com_height[0]

    @property
    def is_set(self) -> bool:
        return self.mass[0] != self.mass[1] or self.com_height[0] != self.com_height[1]


@dataclass(frozen=True)
class Limits:
    tension_min: float = 0.0
    tension_max: float | None = None

    def admits(self, tension: float) -> bool:
        upper = math.inf if self.tension_max is None else self.tension_max
        return self.tension_min <= tension <= upper


@dataclass(frozen=True)
class Mechanism:
    name: str
    gravity: float
    spring: Spring
    base_radius: float          # a, m
    platform_radius: float      # b, m
    payload: Payload
    t0: float                   # m
    theta_p_max: float          # rad
    limits: Limits
    base_radius_bounds: tuple[float, float]
    platform_radius_bounds: tuple[float, float]
    elastica_nodes: int = ELASTICA_NODES
    source: str = "<memory>"

    def replace(self, **changes: Any) -> "Mechanism":
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """The resolved config in the YAML layout (SI units)."""
        s = self.spring
        return {
            "name": self.name,
            "gravity": self.gravity,
            "spring": {"free_length": s.free_length, "pitch": s.pitch, "shear_modulus": s.shear_modulus,
                       "youngs_modulus": s.youngs_modulus, "coil_radius": s.coil_radius,
                       "wire_diameter": s.wire_diameter, "rate": s.rate,
                       "flexural_rigidity": s.flexural_rigidity},
            "geometry": {"base_radius": self.base_radius, "platform_radius": self.platform_radius},
            "payload": {"mass": _range_out(self.payload.mass),
                        "com_height": _range_out(self.payload.com_height)},
            "pose": {"t0": self.t0},
            "workspace": {"theta_p_max_deg": math.degrees(self.theta_p_max)},
            "limits": {"tension_min": self.limits.tension_min, "tension_max": self.limits.tension_max},
            "design": {"base_radius_bounds": list(self.base_radius_bounds),
                       "platform_radius_bounds": list(self.platform_radius_bounds)},
            "elastica": {"nodes": self.elastica_nodes},
        }

    @property
    def digest(self) -> str:
        """SHA-256 (first 12 hex digits) of the resolved config: provenance for reports."""
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def _range_out(r: tuple[float, float]) -> float | list[float]:
    return r[0] if r[0] == r[1] else [r[0], r[1]]


# ---------------------------------------------------------------------------------------------
# Validation. A schema is {key: (checker, required)}; a checker turns a raw YAML value into a
# clean one or raises _Bad(expected), which the walker turns into a one-line ConfigError.

class _Bad(Exception):
    pass


def _number(raw: Any) -> float:
    # PyYAML (YAML 1.1) reads 81.2e9 - no sign in the exponent - as a string; accept it.
    if isinstance(raw, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", raw.strip()):
        raw = float(raw)
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        raise _Bad("a finite number")
    return float(raw)


def _positive(unit: str) -> Callable[[Any], float]:
    def check(raw: Any) -> float:
        try:
            value = _number(raw)
        except _Bad:
            raise _Bad(f"a positive number ({unit})") from None
        if value <= 0:
            raise _Bad(f"a positive number ({unit})")
        return value
    return check


def _nonnegative(unit: str) -> Callable[[Any], float]:
    def check(raw: Any) -> float:
        try:
            value = _number(raw)
        except _Bad:
            raise _Bad(f"a number >= 0 ({unit})") from None
        if value < 0:
            raise _Bad(f"a number >= 0 ({unit})")
        return value
    return check


def _optional(check: Callable[[Any], float]) -> Callable[[Any], float | None]:
    def wrapped(raw: Any) -> float | None:
        return None if raw is None else check(raw)
    return wrapped


def _scalar_or_range(check: Callable[[Any], float], unit: str) -> Callable[[Any], tuple[float, float]]:
    def wrapped(raw: Any) -> tuple[float, float]:
        if isinstance(raw, (list, tuple)):
            if len(raw) != 2:
                raise _Bad(f"a number or a [min, max] pair ({unit})")
            lo, hi = check(raw[0]), check(raw[1])
            if lo > hi:
                raise _Bad(f"a [min, max] range with min <= max ({unit})")
            return lo, hi
        value = check(raw)
        return value, value
    return wrapped


def _bounds(unit: str) -> Callable[[Any], tuple[float, float]]:
    positive = _positive(unit)

    def check(raw: Any) -> tuple[float, float]:
        if not isinstance(raw, (list, tuple)) or len(raw) != 2:
            raise _Bad(f"a [min, max] pair of positive numbers ({unit})")
        lo, hi = positive(raw[0]), positive(raw[1])
        if lo > hi:
            raise _Bad(f"a [min, max] range with min <= max ({unit})")
        return lo, hi
    return check


def _name(raw: Any) -> str:
    if not isinstance(raw, str) or not raw.strip():
        raise _Bad("a non-empty string")
    return raw


def _nodes(raw: Any) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int) or not 4 <= raw <= 200:
        raise _Bad("an integer in [4, 200]")
    return raw


def _bend_deg(raw: Any) -> float:
    value = _positive("degrees")(raw)
    if value >= 90:
        raise _Bad("a bend in (0, 90) degrees")
    return value


_SCHEMA: dict[str, Any] = {
    "name": (_name, False),
    "gravity": (_positive("m/s^2"), False),
    "spring": ({
        "free_length": (_positive("m"), True),
        "pitch": (_positive("m"), True),
        "shear_modulus": (_positive("Pa"), True),
        "youngs_modulus": (_positive("Pa"), True),
        "coil_radius": (_positive("m"), True),
        "wire_diameter": (_positive("m"), True),
        "rate": (_positive("N/m"), True),
        "flexural_rigidity": (_optional(_positive("N m^2")), False),
    }, True),
    "geometry": ({
        "base_radius": (_positive("m"), True),
        "platform_radius": (_positive("m"), True),
    }, True),
    "payload": ({
        "mass": (_scalar_or_range(_nonnegative("kg"), "kg"), True),
        "com_height": (_scalar_or_range(_number, "m"), False),
    }, True),
    "pose": ({"t0": (_positive("m"), True)}, True),
    "workspace": ({"theta_p_max_deg": (_bend_deg, False)}, False),
    "limits": ({
        "tension_min": (_nonnegative("N"), False),
        "tension_max": (_optional(_positive("N")), False),
    }, False),
    "design": ({
        "base_radius_bounds": (_bounds("m"), False),
        "platform_radius_bounds": (_bounds("m"), False),
    }, False),
    "elastica": ({"nodes": (_nodes, False)}, False),
}


def _fmt(value: Any) -> str:
    return json.dumps(value) if not isinstance(value, str) else repr(value)


def _walk(raw: Any, schema: dict, where: str, prefix: str) -> dict:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'top level'} = {_fmt(raw)}: expected a mapping")
    for key in raw:
        if key not in schema:
            close = difflib.get_close_matches(str(key), list(schema), n=1)
            hint = f"; did you mean '{prefix}{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: unknown key '{prefix}{key}'{hint} "
                              f"(known: {', '.join(schema)})")
    out = {}
    for key, (check, required) in schema.items():
        if key not in raw:
            if required:
                raise ConfigError(f"{where}: missing key '{prefix}{key}'")
            continue
        if isinstance(check, dict):
            out[key] = _walk(raw[key], check, where, f"{prefix}{key}.")
        else:
            try:
                out[key] = check(raw[key])
            except _Bad as bad:
                raise ConfigError(f"{where}: {prefix}{key} = {_fmt(raw[key])}: expected {bad}") from None
    return out


def mechanism_from_dict(raw: Any, where: str = "<dict>") -> Mechanism:
    """Validate a config mapping (the YAML layout) and freeze it."""
    c = _walk(raw, _SCHEMA, where, "")
    sp = c["spring"]
    if sp["wire_diameter"] >= 2 * sp["coil_radius"]:
        raise ConfigError(f"{where}: spring.wire_diameter = {sp['wire_diameter']}: expected less than "
                          f"the coil diameter 2*coil_radius = {2 * sp['coil_radius']} (m)")
    t0 = c["pose"]["t0"]
    if t0 >= sp["free_length"]:
        raise ConfigError(f"{where}: pose.t0 = {t0}: expected less than spring.free_length = "
                          f"{sp['free_length']} (m): the spring must be compressed")
    limits = c.get("limits", {})
    tmin, tmax = limits.get("tension_min", 0.0), limits.get("tension_max")
    if tmax is not None and tmax <= tmin:
        raise ConfigError(f"{where}: limits.tension_max = {tmax}: expected greater than "
                          f"limits.tension_min = {tmin} (N)")
    design = c.get("design", {})
    mech = Mechanism(
        name=c.get("name", Path(where).stem),
        gravity=c.get("gravity", 9.81),
        spring=Spring(**sp),
        base_radius=c["geometry"]["base_radius"],
        platform_radius=c["geometry"]["platform_radius"],
        payload=Payload(mass=c["payload"]["mass"], com_height=c["payload"].get("com_height", (0.0, 0.0))),
        t0=t0,
        theta_p_max=math.radians(c.get("workspace", {}).get("theta_p_max_deg", 20.0)),
        limits=Limits(tmin, tmax),
        base_radius_bounds=design.get("base_radius_bounds", (0.03, 0.08)),
        platform_radius_bounds=design.get("platform_radius_bounds", (0.03, 0.08)),
        elastica_nodes=c.get("elastica", {}).get("nodes", ELASTICA_NODES),
        source=where,
    )
    return mech


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file, turning I/O and syntax errors into a one-line ConfigError."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}: YAML syntax error{at}: {problem}") from None


def load_config(path: str | Path) -> Mechanism:
    """Read and validate a mechanism config (see configs/gao2012.yaml)."""
    return mechanism_from_dict(read_yaml(path), str(path))


# --- study files (problems/*.yaml) --------------------------------------------------------------

PROBLEMS = ("workspace", "design", "validation", "suite")


@dataclass(frozen=True)
class Study:
    """A study: which problem, on which config, with which settings, written where."""
    source: Path
    problem: str
    config: Path | None
    output: Path | None
    model: str
    settings: tuple            # sorted (key, value) pairs
    studies: tuple[Path, ...] = ()

    def setting(self, key: str, default: Any = None) -> Any:
        return dict(self.settings).get(key, default)


_STUDY_SETTINGS = {
    "workspace": {"grid", "theta_p_max_deg", "t0"},
    "design": {"objective", "measure", "start", "starts", "surface_grid"},
    "validation": {"designs"},
    "suite": set(),
}


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; paths inside are relative to the file."""
    path = Path(path)
    raw = read_yaml(path)
    where = str(path)
    known = ("problem", "config", "output", "model", "settings", "studies", "description")
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: top level = {_fmt(raw)}: expected a mapping")
    for key in raw:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: unknown key '{key}'{hint} (known: {', '.join(known)})")
    problem = raw.get("problem")
    if problem not in PROBLEMS:
        raise ConfigError(f"{where}: problem = {_fmt(problem)}: expected one of {', '.join(PROBLEMS)}")
    model = raw.get("model", "linear")
    if model not in ("linear", "elastica"):
        raise ConfigError(f"{where}: model = {_fmt(model)}: expected linear or elastica")
    base = path.parent

    def rel(key: str) -> Path | None:
        value = raw.get(key)
        if value is None:
            return None
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {key} = {_fmt(value)}: expected a path (relative to the study file)")
        return (base / value).resolve()

    settings = raw.get("settings", {}) or {}
    if not isinstance(settings, dict):
        raise ConfigError(f"{where}: settings = {_fmt(settings)}: expected a mapping")
    allowed = _STUDY_SETTINGS[problem]
    for key in settings:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown key 'settings.{key}' for problem {problem} "
                              f"(known: {', '.join(sorted(allowed)) or 'none'})")
    studies = raw.get("studies", []) or []
    if problem == "suite":
        if not isinstance(studies, list) or not studies or not all(isinstance(s, str) for s in studies):
            raise ConfigError(f"{where}: studies = {_fmt(studies)}: expected a list of study file paths")
    else:
        for key in ("config", "output"):
            if raw.get(key) is None:
                raise ConfigError(f"{where}: missing key '{key}'")
    return Study(path.resolve(), problem, rel("config"), rel("output"), model,
                 tuple(sorted((k, _freeze(v)) for k, v in settings.items())),
                 tuple((base / s).resolve() for s in studies))


def _freeze(v: Any) -> Any:
    return tuple(_freeze(x) for x in v) if isinstance(v, list) else v
