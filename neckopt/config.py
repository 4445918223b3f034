"""Mechanism configs: YAML -> validated, frozen dataclasses.

This is the only module that reads YAML. Every rejected value raises :class:`ConfigError`
with one line naming the file, the key, the value and what was expected. SI units inside.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

#: Default degree of the elastica's Chebyshev collocation: (18) is resolved to the accuracy of a
#: 1e-10 shooting reference from degree 14 on (results/elastica/mesh_convergence.md).
ELASTICA_NODES = 16
#: Default number of nodes of the rod model's discretisation (SPEC 5, key rod.nodes).
ROD_NODES = 40
#: The spring's co-design variables (issue 14), in the order of the `design:` keys `<name>_bounds`.
SPRING_VARIABLES = ("wire_diameter", "coil_radius", "active_coils", "free_length", "t0")
#: The paper's cable directions A1..A4 (Fig. 2): +y, -x, -y, +x.
PAPER_CABLE_ANGLES_DEG = (90.0, 180.0, 270.0, 0.0)
PAPER_CABLE_ANGLES = tuple(math.radians(d) for d in PAPER_CABLE_ANGLES_DEG)
#: Largest config or study file read, bytes: 40 times the prototype's config, small enough that
#: the pure-Python YAML parser (~100 kB/s on dense mappings) refuses any file within a second or
#: so, and /dev/zero costs one bounded read.
MAX_FILE_BYTES = 1 << 16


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
    torsional_rigidity: float | None = None  # C0 override, N m^2
    max_shear_stress: float | None = None    # allowed Wahl-corrected wire shear stress, Pa (None: unchecked)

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

    @property
    def C0(self) -> float:
        """Uncompressed torsional rigidity about the coil axis, C0 = E I h0 / (2 pi r), N m^2.

        A coil twisted about its axis bends its wire (SPEC 5); `torsional_rigidity` overrides it.
        """
        if self.torsional_rigidity is not None:
            return self.torsional_rigidity
        return self.youngs_modulus * self.second_moment * self.pitch / (2 * math.pi * self.coil_radius)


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
    #: Issue 14's limits on the spring and the cables (neckopt/limits.py): the least gap between a
    #: cable and the coil's outer surface (m), the cables' diameter (the least distance between two
    #: cables' axes, m) and the least F2_cr / F2.
    clearance: float = 0.0
    cable_diameter: float = 0.0
    buckling_margin: float = 1.0

    def admits(self, tension: float) -> bool:
        upper = math.inf if self.tension_max is None else self.tension_max
        return self.tension_min <= tension <= upper


@dataclass(frozen=True)
class Mechanism:
    """A validated mechanism, SI units, angles in radians.

    The cable layout (SPEC 5): cable i runs from the base anchor A_i = a_i (cos alpha_i, sin alpha_i, 0)
    to the platform anchor b_i (cos gamma_i, sin gamma_i, 0), alpha = `cable_angles`, gamma =
    `platform_angles` (None: the same as `cable_angles`). `base_radii` / `platform_radii` are the
    per-cable radii when they differ (None: every cable uses `base_radius` / `platform_radius`;
    when given, those scalars hold their mean). The defaults are the paper's layout.
    """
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
    cable_angles: tuple[float, ...] = PAPER_CABLE_ANGLES      # alpha_i, rad
    platform_angles: tuple[float, ...] | None = None          # gamma_i, rad
    base_radii: tuple[float, ...] | None = None               # a_i, m
    platform_radii: tuple[float, ...] | None = None           # b_i, m
    rod_nodes: int = ROD_NODES
    cable_stiffness: float | None = None                      # EA, N; None = inextensible
    drum_radii: tuple[float, ...] | None = None               # r_i, m (actuation: motor angles)
    zero_lengths: tuple[float, ...] | None = None             # L_i at motor angle 0, m
    #: Issue 14's co-design: ((name, lo, hi), ...) for the spring's variables the design may
    #: choose (codesign.SPRING_VARIABLES), and the allowed spring index D / d.
    spring_bounds: tuple = ()
    spring_index_bounds: tuple[float, float] = (4.0, 16.0)
    #: The least preload F2 = K (l0 - t0) a co-designed spring must give, N (the head held up).
    min_compression: float = 0.0

    def __post_init__(self) -> None:
        # Tuples of floats whatever sequence was passed, so the config stays hashable.
        def floats(v):
            return None if v is None else tuple(float(x) for x in v)
        object.__setattr__(self, "cable_angles", floats(self.cable_angles))
        object.__setattr__(self, "platform_angles", floats(self.platform_angles) or self.cable_angles)
        object.__setattr__(self, "base_radii", floats(self.base_radii))
        object.__setattr__(self, "platform_radii", floats(self.platform_radii))
        object.__setattr__(self, "drum_radii", floats(self.drum_radii))
        object.__setattr__(self, "zero_lengths", floats(self.zero_lengths))

    def replace(self, **changes: Any) -> "Mechanism":
        return dataclasses.replace(self, **changes)

    def with_radii(self, a: float, b: float, **changes: Any) -> "Mechanism":
        """The config with the anchor radius scales a, b (a per-cable radius list scales with its
        mean, as designs move it) and any other `changes`."""
        scaled = lambda radii, new, old: None if radii is None else tuple(r * new / old for r in radii)
        return self.replace(base_radius=a, platform_radius=b, base_radii=scaled(self.base_radii, a, self.base_radius),
                            platform_radii=scaled(self.platform_radii, b, self.platform_radius), **changes)

    @property
    def n_cables(self) -> int:
        return len(self.cable_angles)

    @property
    def base_radii_all(self) -> tuple[float, ...]:
        """a_i for every cable, m."""
        return self.base_radii if self.base_radii is not None else (self.base_radius,) * self.n_cables

    @property
    def platform_radii_all(self) -> tuple[float, ...]:
        """b_i for every cable, m."""
        return (self.platform_radii if self.platform_radii is not None
                else (self.platform_radius,) * self.n_cables)

    @functools.cached_property
    def is_paper_layout(self) -> bool:
        """Four cables at the paper's angles (to 1e-12 rad), platform angles = base angles, one radius each
        (worked out once per config: every solve asks)."""
        return (self.n_cables == 4 and _same_angles(self.cable_angles, PAPER_CABLE_ANGLES)
                and _same_angles(self.platform_angles, self.cable_angles)
                and self.base_radii is None and self.platform_radii is None)

    def base_anchors(self) -> np.ndarray:
        """A_i in the base frame as the columns of a 3 x N array, m."""
        return _anchors(self.base_radii_all, self.cable_angles)

    def platform_anchors(self) -> np.ndarray:
        """b_i in the platform frame as the columns of a 3 x N array, m."""
        return _anchors(self.platform_radii_all, self.platform_angles)

    def as_dict(self) -> dict:
        """The resolved config in the YAML layout (SI units).

        Keys added for general layouts appear only when they differ from their defaults, so the
        digest of a config that does not use them is the one it always had.
        """
        s = self.spring
        spring = {"free_length": s.free_length, "pitch": s.pitch, "shear_modulus": s.shear_modulus,
                  "youngs_modulus": s.youngs_modulus, "coil_radius": s.coil_radius,
                  "wire_diameter": s.wire_diameter, "rate": s.rate, "flexural_rigidity": s.flexural_rigidity}
        if s.torsional_rigidity is not None:
            spring["torsional_rigidity"] = s.torsional_rigidity
        if s.max_shear_stress is not None:
            spring["max_shear_stress"] = s.max_shear_stress
        geometry = {"base_radius": self.base_radius if self.base_radii is None else list(self.base_radii),
                    "platform_radius": (self.platform_radius if self.platform_radii is None
                                        else list(self.platform_radii))}
        if self.cable_angles != PAPER_CABLE_ANGLES:
            geometry["cable_angles_deg"] = _degrees_out(self.cable_angles)
        if self.platform_angles != self.cable_angles:
            geometry["platform_angles_deg"] = _degrees_out(self.platform_angles)
        out = {
            "name": self.name,
            "gravity": self.gravity,
            "spring": spring,
            "geometry": geometry,
            "payload": {"mass": _range_out(self.payload.mass),
                        "com_height": _range_out(self.payload.com_height)},
            "pose": {"t0": self.t0},
            "workspace": {"theta_p_max_deg": math.degrees(self.theta_p_max)},
            "limits": self._limits_dict(),
            "design": {"base_radius_bounds": list(self.base_radius_bounds),
                       "platform_radius_bounds": list(self.platform_radius_bounds),
                       **{f"{name}_bounds": [lo, hi] for name, lo, hi in self.spring_bounds},
                       **({} if self.spring_index_bounds == (4.0, 16.0) else
                          {"spring_index_bounds": list(self.spring_index_bounds)}),
                       **({"min_compression": self.min_compression} if self.min_compression else {})},
            "elastica": {"nodes": self.elastica_nodes},
        }
        if self.rod_nodes != ROD_NODES:
            out["rod"] = {"nodes": self.rod_nodes}
        if self.cable_stiffness is not None:
            out["cables"] = {"stiffness": self.cable_stiffness}
        if self.drum_radii is not None:
            out["actuation"] = {"drum_radius": list(self.drum_radii), "zero_angle_length": list(self.zero_lengths)}
        return out

    def _limits_dict(self) -> dict:
        lim, default = self.limits, Limits()
        out = {"tension_min": lim.tension_min, "tension_max": lim.tension_max}
        for key in ("clearance", "cable_diameter", "buckling_margin"):
            if getattr(lim, key) != getattr(default, key):
                out[key] = getattr(lim, key)
        return out

    @property
    def digest(self) -> str:
        """SHA-256 (first 12 hex digits) of the resolved config: provenance for reports."""
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def _same_angles(u: tuple[float, ...], v: tuple[float, ...]) -> bool:
    return len(u) == len(v) and all(abs(math.remainder(x - y, 2 * math.pi)) <= 1e-12 for x, y in zip(u, v))


def _anchors(radii: tuple[float, ...], angles: tuple[float, ...]) -> np.ndarray:
    r, a = np.asarray(radii, dtype=float), np.asarray(angles, dtype=float)
    return np.vstack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)])


def _degrees_out(angles: tuple[float, ...]) -> list[float]:
    # Rounded to 1e-9 degree so that a whole-degree input reads back as written (radians and
    # back is not exact: 209.99999999999997) and the printed config reloads to the same angles.
    return [round(math.degrees(a), 9) for a in angles]


def _range_out(r: tuple[float, float]) -> float | list[float]:
    return r[0] if r[0] == r[1] else [r[0], r[1]]


# ---------------------------------------------------------------------------------------------
# Validation. A schema is {key: (checker, required)}; a checker turns a raw YAML value into a
# clean one or raises _Bad(expected), which the walker turns into a one-line ConfigError.

class _Bad(Exception):
    pass


#: Most cables a layout may have (the anchor checks are pairwise).
MAX_CABLES = 64


def _number(raw: Any) -> float:
    # PyYAML (YAML 1.1) reads 81.2e9 - no sign in the exponent - as a string; accept it. The
    # length bound keeps the regular expression's backtracking away from megabyte strings.
    if (isinstance(raw, str) and len(raw) <= 100
            and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", raw.strip())):
        raw = float(raw)
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise _Bad("a finite number")
    try:
        value = float(raw)          # an int beyond float range overflows here
    except OverflowError:
        raise _Bad("a finite number") from None
    if not math.isfinite(value):
        raise _Bad("a finite number")
    return value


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


def _pair(unit: str) -> Callable[[Any], tuple[float, float]]:
    positive = _positive(unit)

    def check(raw: Any) -> tuple[float, float]:
        if not isinstance(raw, (list, tuple)) or len(raw) != 2:
            raise _Bad(f"a [first, second] pair of positive numbers ({unit})")
        try:
            return positive(raw[0]), positive(raw[1])
        except _Bad:
            raise _Bad(f"a [first, second] pair of positive numbers ({unit})") from None
    return check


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


def _text(raw: Any, max_len: int = 200) -> str:
    # Printable: no surrogates (they cannot be written to a file) and no control characters.
    if not isinstance(raw, str) or not raw.strip() or len(raw) > max_len or not raw.isprintable():
        raise _Bad(f"printable text (a non-empty string of at most {max_len} characters)")
    return raw


def _integer(lo: int, hi: int) -> Callable[[Any], int]:
    def check(raw: Any) -> int:
        if isinstance(raw, bool) or not isinstance(raw, int) or not lo <= raw <= hi:
            raise _Bad(f"an integer in [{lo}, {hi}]")
        return raw
    return check


#: The smallest largest bend of a workspace, degrees: below it the workspace is the straight
#: spring (and the certificate's boxes shrink to nothing).
MIN_BEND_DEG = 1e-6


def _bend_deg(raw: Any) -> float:
    value = _positive("degrees")(raw)
    if not MIN_BEND_DEG <= value < 90:
        raise _Bad(f"a bend in [{MIN_BEND_DEG:g}, 90) degrees")
    return value


def _angles(raw: Any) -> tuple[float, ...]:
    expected = f"a list of 3 to {MAX_CABLES} finite angles, one per cable (degrees)"
    if not isinstance(raw, (list, tuple)) or not 3 <= len(raw) <= MAX_CABLES:
        raise _Bad(expected)
    try:
        return tuple(_number(x) for x in raw)
    except _Bad:
        raise _Bad(expected) from None


def _radii(raw: Any) -> float | tuple[float, ...]:
    expected = "a positive number, or a list of one positive number per cable (m)"
    positive = _positive("m")
    try:
        if not isinstance(raw, (list, tuple)):
            return positive(raw)
        if not 3 <= len(raw) <= MAX_CABLES:
            raise _Bad(expected)
        return tuple(positive(x) for x in raw)
    except _Bad:
        raise _Bad(expected) from None


_SCHEMA: dict[str, Any] = {
    "name": (_text, False),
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
        "torsional_rigidity": (_optional(_positive("N m^2")), False),
        "max_shear_stress": (_optional(_positive("Pa")), False),
    }, True),
    "geometry": ({
        "base_radius": (_radii, True),
        "platform_radius": (_radii, True),
        "cable_angles_deg": (_angles, False),
        "platform_angles_deg": (_angles, False),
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
        "clearance": (_nonnegative("m"), False),
        "cable_diameter": (_nonnegative("m"), False),
        "buckling_margin": (_positive("F2_cr / F2"), False),
    }, False),
    "design": ({
        "base_radius_bounds": (_bounds("m"), False),
        "platform_radius_bounds": (_bounds("m"), False),
        # Co-design (issue 14): the spring's variables the design may choose, within bounds.
        "wire_diameter_bounds": (_bounds("m"), False),
        "coil_radius_bounds": (_bounds("m"), False),
        "active_coils_bounds": (_bounds("coils"), False),
        "free_length_bounds": (_bounds("m"), False),
        "t0_bounds": (_bounds("m"), False),
        "spring_index_bounds": (_bounds("D / d"), False),
        "min_compression": (_nonnegative("N"), False),
    }, False),
    "elastica": ({"nodes": (_integer(4, 200), False)}, False),
    "rod": ({"nodes": (_integer(4, 400), False)}, False),
    "cables": ({"stiffness": (_optional(_positive("N")), False)}, False),
    "actuation": ({"drum_radius": (_radii, True), "zero_angle_length": (_radii, True)}, False),
}


def _fmt(value: Any, limit: int = 60) -> str:
    """A value as the messages show it (JSON-like, strings quoted), cut at about `limit` characters.

    It walks the value with a budget instead of serialising it, so a huge or deeply nested value
    costs no more than its first `limit` characters, and any type YAML can produce is shown.
    """
    parts: list[str] = []
    size = 0

    def put(text: str) -> None:
        nonlocal size
        parts.append(text)
        size += len(text)

    def items(seq, open_: str, close: str, show) -> None:
        put(open_)
        for i, x in enumerate(seq):
            if size > limit:
                return
            if i:
                put(", ")
            show(x)
        put(close)

    def show(v: Any) -> None:
        if size > limit:
            return
        if isinstance(v, str):
            put(repr(v[:limit + 1]))
        elif v is None or isinstance(v, (bool, float)):
            put(json.dumps(v))
        elif isinstance(v, int):
            # str() of a huge int is slow (and refused beyond 4300 digits)
            digits = int(v.bit_length() * 0.30103) + 1
            put(json.dumps(v) if v.bit_length() <= 128 else f"<integer of ~{digits} digits>")
        elif isinstance(v, (list, tuple)):
            items(v, "[", "]", show)
        elif isinstance(v, dict):
            items(v.items(), "{", "}", lambda kv: (show(kv[0]), put(": "), show(kv[1])))
        elif isinstance(v, (set, frozenset)):
            items(v, "{", "}", show)
        elif isinstance(v, (bytes, bytearray)):
            put(f"<binary: {bytes(v[:limit])!r}>")
        else:                               # dates, timestamps, _Opaque
            put(str(v)[:limit + 1])

    show(value)
    text = "".join(parts)
    return text if len(text) <= limit else text[:limit] + "..."


def _key(key: Any) -> str:
    return str(key)[:60] if isinstance(key, (str, int, float, bool)) else _fmt(key)


def _walk(raw: Any, schema: dict, where: str, prefix: str) -> dict:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'top level'} = {_fmt(raw)}: expected a mapping")
    for key in raw:
        if key not in schema:
            close = difflib.get_close_matches(_key(key), list(schema), n=1)
            hint = f"; did you mean '{prefix}{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: unknown key '{prefix}{_key(key)}'{hint} "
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


def _layout(geometry: dict, written: dict, where: str) -> dict:
    """The cable layout's Mechanism fields, after the checks that involve several keys
    (`geometry` checked, `written` as in the file, for the messages)."""
    base_deg = geometry.get("cable_angles_deg", PAPER_CABLE_ANGLES_DEG)
    plat_deg = geometry.get("platform_angles_deg", base_deg)
    n = len(base_deg)
    out = {}
    for key, value in (("platform_angles_deg", plat_deg), ("base_radius", geometry["base_radius"]),
                       ("platform_radius", geometry["platform_radius"])):
        if isinstance(value, tuple) and len(value) != n:
            raise ConfigError(f"{where}: geometry.{key} = {_fmt(written[key])}: expected {n} values, one per cable "
                              f"(geometry.cable_angles_deg has {n})")
    for key, side in (("base_radius", "base"), ("platform_radius", "platform")):
        value = geometry[key]
        radii = value if isinstance(value, tuple) else (value,) * n
        out[key] = sum(radii) / n if isinstance(value, tuple) else value
        out[f"{side}_radii"] = value if isinstance(value, tuple) else None
        # the platform's angles are the base's unless written
        angles_key = "platform_angles_deg" if side == "platform" and "platform_angles_deg" in written \
            else "cable_angles_deg"
        angles = base_deg if side == "base" else plat_deg
        xy = _anchors(radii, tuple(math.radians(d) for d in angles))[:2]
        for i in range(n):
            for j in range(i):
                if math.dist(xy[:, i], xy[:, j]) < 1e-9:
                    shown = _fmt(written.get(angles_key, angles))
                    raise ConfigError(f"{where}: geometry.{angles_key} = {shown}: cables {j + 1} and {i + 1} "
                                      f"share a {side} anchor (closer than 1e-9 m with geometry.{key}); "
                                      f"expected distinct anchors")
    # The cables can only pull: if every base anchor lies in one closed half-plane, nothing
    # holds the spine bending away from them. Equivalent: some gap between consecutive
    # directions is 180 degrees or more.
    ordered = sorted(d % 360.0 for d in base_deg)
    gap = max([b - a for a, b in zip(ordered, ordered[1:])] + [ordered[0] + 360.0 - ordered[-1]])
    if gap >= 180.0 - 1e-9:
        shown = _fmt(written.get("cable_angles_deg", base_deg))
        raise ConfigError(f"{where}: geometry.cable_angles_deg = {shown}: expected no gap of 180 degrees or "
                          f"more between neighbouring cables (largest {gap:.6g}): the cables can only pull, "
                          f"so they cannot hold the spine bending away from them")
    out["cable_angles"] = tuple(math.radians(d) for d in base_deg)
    out["platform_angles"] = tuple(math.radians(d) for d in plat_deg)
    return out


def _actuation(actuation: dict | None, written: dict | None, n: int, where: str) -> dict:
    """drum_radii and zero_lengths (N each; a scalar is shared) from the `actuation:` section."""
    if actuation is None:
        return {}
    out = {}
    for key, attr in (("drum_radius", "drum_radii"), ("zero_angle_length", "zero_lengths")):
        value = actuation[key]
        if isinstance(value, tuple) and len(value) != n:
            raise ConfigError(f"{where}: actuation.{key} = {_fmt(written[key])}: expected {n} values, one per "
                              f"cable, or one shared value")
        out[attr] = value if isinstance(value, tuple) else (value,) * n
    return out


def _check_derived(mech: Mechanism, where: str) -> None:
    """Every derived quantity the commands use is finite (and the spring's positive): extreme values
    that are each valid can still underflow or overflow together."""
    from . import spring        # here: spring.py imports this module

    s, t0 = mech.spring, mech.t0
    raw = mech.as_dict()

    def given(*keys: str) -> tuple:
        return tuple((k, raw[k.split(".")[0]][k.split(".")[1]]) for k in keys)

    f2_keys = given("spring.rate", "spring.free_length", "pose.t0")
    beta0_keys = (given("spring.flexural_rigidity") if s.flexural_rigidity is not None else
                  given("spring.youngs_modulus", "spring.shear_modulus", "spring.wire_diameter",
                        "spring.pitch", "spring.coil_radius"))
    c0_keys = (given("spring.torsional_rigidity") if s.torsional_rigidity is not None else
               given("spring.youngs_modulus", "spring.wire_diameter", "spring.pitch", "spring.coil_radius"))
    # Ratios name their checked parts (F2's keys and beta0) rather than every key, to stay one line.
    ratio_parts = f2_keys + (("beta0", s.beta0),)
    quantities = (
        ("second moment I", lambda: s.second_moment, given("spring.wire_diameter")),
        ("beta0", lambda: s.beta0, beta0_keys),
        ("C0", lambda: s.C0, c0_keys),
        ("F2", lambda: spring.compression_load(s, t0), f2_keys),
        ("beta", lambda: spring.rigidity(s, t0), (("beta0", s.beta0),) + given("pose.t0", "spring.free_length")),
        ("buckling parameter x", lambda: spring.buckling_parameter(s, t0), ratio_parts),
        ("critical load / F2", lambda: spring.critical_load(s, t0) / spring.compression_load(s, t0), ratio_parts),
    )
    for label, compute, parts in quantities:
        try:
            value = float(compute())
        except (ArithmeticError, ValueError, TypeError):   # 1/0, overflow, a complex root
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            named = ", ".join(f"{k} = {v:.4g}" for k, v in parts)
            raise ConfigError(f"{where}: derived {label} = {value:.3g} from {named}: expected a finite "
                              f"positive value")
    weight = mech.payload.mass[1] * mech.gravity
    if not math.isfinite(weight):
        raise ConfigError(f"{where}: derived payload weight m g = {weight:.3g} from payload.mass = "
                          f"{_fmt(raw['payload']['mass'])}, gravity = {_fmt(mech.gravity)}: expected a finite value")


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
        name=c.get("name", Path(where).stem.strip("<>")),
        gravity=c.get("gravity", 9.81),
        spring=Spring(**sp),
        payload=Payload(mass=c["payload"]["mass"], com_height=c["payload"].get("com_height", (0.0, 0.0))),
        t0=t0,
        theta_p_max=math.radians(c.get("workspace", {}).get("theta_p_max_deg", 20.0)),
        limits=Limits(tmin, tmax, **{k: limits[k] for k in ("clearance", "cable_diameter", "buckling_margin")
                                     if k in limits}),
        base_radius_bounds=design.get("base_radius_bounds", (0.03, 0.08)),
        platform_radius_bounds=design.get("platform_radius_bounds", (0.03, 0.08)),
        spring_bounds=tuple((name, *design[f"{name}_bounds"]) for name in SPRING_VARIABLES
                            if f"{name}_bounds" in design),
        spring_index_bounds=design.get("spring_index_bounds", (4.0, 16.0)),
        min_compression=design.get("min_compression", 0.0),
        elastica_nodes=c.get("elastica", {}).get("nodes", ELASTICA_NODES),
        rod_nodes=c.get("rod", {}).get("nodes", ROD_NODES),
        cable_stiffness=c.get("cables", {}).get("stiffness"),
        **_actuation(c.get("actuation"), raw.get("actuation"), len(c["geometry"].get("cable_angles_deg",
                                                                                     PAPER_CABLE_ANGLES_DEG)), where),
        source=where,
        **_layout(c["geometry"], raw["geometry"], where),
    )
    _check_derived(mech, where)
    return mech


# --- reading YAML ----------------------------------------------------------------------------

#: Deepest nesting of YAML collections accepted (configs use 3); PyYAML's composer recurses.
MAX_DEPTH = 32
#: Longest integer literal read (10**400 has 401 characters, beyond float range already);
#: int() of a long decimal string is slow.
MAX_INT_CHARS = 1000


class _Refused(yaml.MarkedYAMLError):
    """A YAML construct configs do not accept."""


class _Opaque:
    """A value YAML can write but no config key takes (a foreign tag, a huge integer): it reaches
    the checkers, which refuse it with the key named."""

    def __init__(self, text: str):
        self.text = text

    def __str__(self) -> str:
        return self.text


class _Loader(yaml.SafeLoader):
    """SafeLoader without aliases (a few hundred bytes of them expand to gigabytes), with bounded
    nesting, refusing duplicate keys, and turning foreign tags and huge integers into values the
    checkers refuse."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            raise _Refused(None, None, "YAML aliases (*name) are not accepted in configs: write the value out",
                           self.peek_event().start_mark)
        if self._depth >= MAX_DEPTH:
            raise _Refused(None, None, f"nesting deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                except TypeError:           # unhashable: the base class reports it
                    continue
                if duplicate:
                    raise _Refused(None, None, f"duplicate key {_fmt(key)}", key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep)

    def construct_yaml_int(self, node):
        if len(node.value) > MAX_INT_CHARS:
            return _Opaque(f"<integer of {len(node.value)} characters>")
        return super().construct_yaml_int(node)

    def construct_foreign(self, node):
        return _Opaque(f"<value tagged {node.tag.replace('tag:yaml.org,2002:', '!!')[:60]}>")


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)
_Loader.add_constructor(None, _Loader.construct_foreign)


def _lenient(construct: Callable) -> Callable:
    """A scalar constructor that turns text not fitting its type (`!!float abc`, `!!bool maybe`,
    a plain `0x_` or `._`, which PyYAML resolves as numbers and then fails on) into an _Opaque."""
    def wrapped(loader, node):
        try:
            return construct(loader, node)
        except (ValueError, KeyError, AttributeError, TypeError):
            tag = node.tag.replace("tag:yaml.org,2002:", "!!")
            return _Opaque(f"<{_fmt(node.value, 30)} as {tag}>")
    return wrapped


for _tag in ("int", "float", "bool", "timestamp"):
    _Loader.add_constructor(f"tag:yaml.org,2002:{_tag}",
                            _lenient(_Loader.yaml_constructors[f"tag:yaml.org,2002:{_tag}"]))


def parse_yaml(text: str, where: str) -> Any:
    """Parse YAML text (at most MAX_FILE_BYTES characters) into plain values; errors are one line."""
    if len(text) > MAX_FILE_BYTES:
        raise ConfigError(f"{where}: larger than {MAX_FILE_BYTES} bytes: expected a config or study file")
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.reader.ReaderError as err:
        hint = " (UTF-16?)" if err.character == 0 else ""
        raise ConfigError(f"{where}: not YAML text{hint}: character #x{err.character:04x} "
                          f"at position {err.position}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = (getattr(err, "problem", None) or "invalid YAML")[:120]
        kind = "refused" if isinstance(err, _Refused) else "YAML syntax error"
        raise ConfigError(f"{where}: {kind}{at}: {problem}") from None
    except RecursionError:              # a guard; nesting is bounded above
        raise ConfigError(f"{where}: nested too deeply") from None


def _decode(data: bytes | str, where: str) -> str:
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{where}: larger than {MAX_FILE_BYTES} bytes: expected a config or study file")
    if isinstance(data, str):
        return data
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        hint = " (UTF-16?)" if data[:2] in (b"\xff\xfe", b"\xfe\xff") or b"\x00" in data else ""
        raise ConfigError(f"{where}: not UTF-8 text{hint}: byte 0x{data[err.start]:02x} "
                          f"at offset {err.start}") from None


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file (UTF-8, at most MAX_FILE_BYTES), errors as a one-line ConfigError."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)       # bounded: /dev/zero costs 64 KiB
    except (OSError, ValueError) as err:           # ValueError: a NUL in the path
        raise ConfigError(f"{path}: cannot read: {getattr(err, 'strerror', None) or err}") from None
    return parse_yaml(_decode(data, str(path)), str(path))


def load_config_text(text: str, where: str = "<text>") -> Mechanism:
    """Validate a config given as YAML text; `where` names it in messages (and is the default name)."""
    return mechanism_from_dict(parse_yaml(text, where), where)


def load_config(path: str | Path) -> Mechanism:
    """Read and validate a mechanism config (see configs/gao2012.yaml); "-" reads standard input."""
    if str(path) == "-":
        stream = getattr(sys.stdin, "buffer", sys.stdin)
        if stream is None:
            raise ConfigError("<stdin>: cannot read: no standard input")
        return load_config_text(_decode(stream.read(MAX_FILE_BYTES + 1), "<stdin>"), "<stdin>")
    return mechanism_from_dict(read_yaml(path), str(path))


# --- study files (problems/*.yaml) --------------------------------------------------------------

PROBLEMS = ("workspace", "design", "validation", "suite", "sweep", "layouts", "spines", "codesign")
#: Spine models a study may name (SPEC 5).
STUDY_MODELS = ("linear", "elastica", "rod")
#: The design study's objectives and measures (the names design.py implements).
OBJECTIVES = ("average", "minmax")
MEASURES = ("sum", "max")
#: Tension distributions of redundant layouts (SPEC 5; distribution.py implements them).
DISTRIBUTIONS = ("planar", "min-norm", "centered")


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
    sweep: "SweepSpec | None" = None     # problem: sweep (load_study checks it)

    def setting(self, key: str, default: Any = None) -> Any:
        return dict(self.settings).get(key, default)


def _grid(raw: Any) -> str:
    expected = "NSxNP with each count in [1, 2000] and NS*NP <= 2000000, e.g. 72x30"
    m = re.fullmatch(r"\s*(\d{1,7})\s*[xX]\s*(\d{1,7})\s*", raw) if isinstance(raw, str) else None
    if m is None:
        raise _Bad(expected)
    ns, np_ = int(m[1]), int(m[2])
    if not (1 <= ns <= 2000 and 1 <= np_ <= 2000 and ns * np_ <= 2_000_000):
        raise _Bad(expected)
    return f"{ns}x{np_}"


def _choice(options: tuple[str, ...]) -> Callable[[Any], str]:
    def check(raw: Any) -> str:
        if raw not in options or not isinstance(raw, str):
            raise _Bad(" or ".join(options))
        return raw
    return check


def _boolean(raw: Any) -> bool:
    if not isinstance(raw, bool):
        raise _Bad("true or false (a YAML boolean, not a string)")
    return raw


def _list_of(raw: Any, item: Callable[[Any], Any], what: str, lo: int, hi: int) -> tuple:
    expected = f"a list of {lo} to {hi} {what}"
    if not isinstance(raw, list) or not lo <= len(raw) <= hi:
        raise _Bad(expected)
    try:
        return tuple(item(x) for x in raw)
    except _Bad:
        raise _Bad(expected) from None


def _limit_pair(raw: Any) -> tuple[float, float]:
    if not isinstance(raw, list) or len(raw) != 2:
        raise _Bad("a [tension_min, tension_max] pair")
    lo, hi = _nonnegative("N")(raw[0]), _positive("N")(raw[1])
    if not lo < hi:
        raise _Bad("tension_min < tension_max")
    return lo, hi


def _starts(raw: Any) -> tuple[tuple[float, float], ...]:
    pair = _pair("m")
    expected = "a list of 1 to 100 [a, b] pairs of positive numbers (m)"
    if not isinstance(raw, list) or not 1 <= len(raw) <= 100:
        raise _Bad(expected)
    try:
        return tuple(pair(x) for x in raw)
    except _Bad:
        raise _Bad(expected) from None


_STUDY_SETTINGS: dict[str, dict] = {
    "workspace": {"grid": (_grid, False), "theta_p_max_deg": (_bend_deg, False), "t0": (_positive("m"), False),
                  "distribution": (_choice(DISTRIBUTIONS), False), "stiffness": (_boolean, False)},
    "design": {"objective": (_choice(OBJECTIVES), True), "measure": (_choice(MEASURES), True),
               "start": (_pair("m"), False), "starts": (_starts, False), "surface_grid": (_integer(2, 201), False),
               "distribution": (_choice(DISTRIBUTIONS), False)},
    "validation": {"designs": (_boolean, False)},
    "spines": {"theta_s_deg": (_number, False), "theta_p_max_deg": (_bend_deg, False),
               "steps": (_integer(1, 180), False), "t0": (_positive("m"), False),
               "elastica_refine_nodes": (_integer(4, 200), False)},
    "suite": {},
    "sweep": {},
    "codesign": {"objective": (_choice(OBJECTIVES), False), "measure": (_choice(MEASURES), False)},
    "layouts": {"configs": (lambda raw: _list_of(raw, lambda v: _text(v, 1000), "config paths", 1, 20), True),
                "models": (lambda raw: _list_of(raw, _choice(("linear", "rod")), "spine models (linear, rod)", 1, 2),
                           False),
                "limits": (lambda raw: _list_of(raw, _limit_pair, "[tension_min, tension_max] pairs (N)", 1, 8),
                           False),
                "grid": (_grid, False), "designs": (_boolean, False)},
}


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; paths inside are relative to the file.

    A suite's studies are loaded (and so validated) too, recursively; a suite that includes
    itself, directly or through others, is refused naming the cycle.
    """
    return _load_study(Path(path), (), set())


def _load_study(path: Path, chain: tuple[Path, ...], checked: set) -> Study:
    raw = read_yaml(path)
    where = str(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: top level = {_fmt(raw)}: expected a mapping")
    known = ("problem", "config", "output", "model", "settings", "studies", "description") + (
        SWEEP_KEYS if raw.get("problem") == "sweep" else ())
    for key in raw:
        if key not in known:
            close = difflib.get_close_matches(_key(key), known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: unknown key '{_key(key)}'{hint} (known: {', '.join(known)})")
    problem = raw.get("problem")
    if not isinstance(problem, str) or problem not in PROBLEMS:
        raise ConfigError(f"{where}: problem = {_fmt(problem)}: expected one of {', '.join(PROBLEMS)}")
    model = raw.get("model", "linear")
    if not isinstance(model, str) or model not in STUDY_MODELS:
        raise ConfigError(f"{where}: model = {_fmt(model)}: expected {', '.join(STUDY_MODELS[:-1])} "
                          f"or {STUDY_MODELS[-1]}")
    base = path.parent

    def rel(key: str, value: Any) -> Path | None:
        if value is None:
            return None
        try:
            return (base / _text(value, 1000)).resolve()
        except _Bad:
            raise ConfigError(f"{where}: {key} = {_fmt(value)}: expected a path "
                              f"(relative to the study file)") from None

    if problem != "suite":
        for key in ("config", "output"):
            if raw.get(key) is None:
                raise ConfigError(f"{where}: missing key '{key}'")
    settings = raw.get("settings", {}) or {}
    if not isinstance(settings, dict):
        raise ConfigError(f"{where}: settings = {_fmt(settings)}: expected a mapping")
    schema = _STUDY_SETTINGS[problem]
    for key in settings:
        if key not in schema:
            raise ConfigError(f"{where}: unknown key 'settings.{_key(key)}' for problem {problem} "
                              f"(known: {', '.join(sorted(schema)) or 'none'})")
    clean = _walk(settings, schema, where, "settings.")
    studies = (raw.get("studies") or []) if problem == "suite" else []
    if problem == "suite" and (not isinstance(studies, list) or not studies
                               or not all(isinstance(s, str) for s in studies)):
        raise ConfigError(f"{where}: studies = {_fmt(studies)}: expected a list of study file paths")
    subs = tuple(rel("studies", s) for s in studies)
    study = Study(path.resolve(), problem, rel("config", raw.get("config")), rel("output", raw.get("output")),
                  model, tuple(sorted((k, _freeze(v)) for k, v in clean.items())), subs,
                  _sweep_spec(raw, where, base) if problem == "sweep" else None)
    cycle_from = chain + (study.source,)
    for text, sub in zip(studies, subs):
        if sub in cycle_from:
            cycle = cycle_from[cycle_from.index(sub):] + (sub,)
            raise ConfigError(f"{where}: studies = {_fmt(text)}: a cycle of suites "
                              f"({' -> '.join(p.name for p in cycle)}); expected each study once")
        if sub in checked:
            continue
        if not sub.is_file():
            raise ConfigError(f"{where}: studies = {_fmt(text)}: no such study file ({sub})")
        _load_study(sub, cycle_from, checked)
        checked.add(sub)
    return study


def _freeze(v: Any) -> Any:
    return tuple(_freeze(x) for x in v) if isinstance(v, (list, tuple)) else v


# --- sweep studies (problem: sweep) --------------------------------------------------------------

#: Top-level keys a sweep study has beside those of every study.
SWEEP_KEYS = ("compute", "vary", "set", "limits", "executor", "scheduler")
SWEEP_VARY = ("grid", "cases", "catalogue", "monte_carlo")
SWEEP_EXECUTORS = ("serial", "processes", "dask")
#: The numeric output columns of each computation of a sweep (neckopt/sweep.py fills them;
#: `limits` may name any of them).
SWEEP_OUTPUTS = {
    "solve": ("solve_T_max", "solve_T_min", "solve_T_sum_max", "solve_residual"),
    "workspace": ("workspace_fraction", "workspace_feasible", "workspace_poses", "workspace_no_equilibrium",
                  "workspace_min_tension", "workspace_max_tension", "workspace_continuous_max_tension",
                  "workspace_min_margin"),
    "design": ("design_a", "design_b", "design_value", "design_iterations"),
}
#: Most cases one sweep may plan (each is validated as a config before any runs).
MAX_SWEEP_CASES = 100_000


@dataclass(frozen=True)
class Tolerance:
    """A Monte Carlo tolerance of one config key: value = nominal + offset, or nominal * (1 + offset)
    when relative; the offset is normal(0, sd) or uniform(lo, hi)."""
    key: str
    distribution: str              # "normal" or "uniform"
    params: tuple[float, ...]      # (sd,) or (lo, hi)
    relative: bool = False


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep study computes per case and how its cases vary (values frozen to tuples)."""
    solve: tuple[tuple[float, float], ...] | None      # poses (theta_s_deg, theta_p_deg)
    solve_at: str
    workspace: str | None                               # grid NSxNP
    workspace_at: str
    design: tuple[str, str] | None                      # (objective, measure)
    vary: str                                           # one of SWEEP_VARY
    grid: tuple = ()                                    # ((key, (values...)), ...)
    cases: tuple = ()                                   # (((key, value), ...), ...)
    catalogue: Path | None = None
    catalogue_info: tuple[str, ...] = ()                # catalogue columns copied, not applied
    samples: int = 0
    seed: int = 0
    tolerances: tuple[Tolerance, ...] = ()
    set: tuple = ()                                     # ((key, value), ...) applied to the base config
    limits: tuple = ()                                  # ((output, lo, hi), ...), None = no bound
    executor: str | None = None
    scheduler: str | None = None


def check_config_key(key: Any, where: str, label: str) -> str:
    """A dotted config key naming one value (`spring.rate`), checked against the config schema."""
    if not isinstance(key, str) or not key:
        raise ConfigError(f"{where}: {label} key {_fmt(key)}: expected a dotted config key such as spring.rate")
    schema: Any = _SCHEMA
    parts = key.split(".")
    for i, part in enumerate(parts):
        known = list(schema) if isinstance(schema, dict) else []
        if part not in known:
            prefix = ".".join(parts[:i])
            options = [f"{prefix}.{k}" if prefix else k for k in known]
            close = difflib.get_close_matches(key, options, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: {label} key '{_key(key)}': not a config key{hint}")
        schema = schema[part][0]
    if isinstance(schema, dict):
        raise ConfigError(f"{where}: {label} key '{_key(key)}': names a section; expected a key inside it "
                          f"(one of {', '.join(f'{key}.{k}' for k in schema)})")
    return key


def _sweep_pose(raw: Any) -> tuple[float, float]:
    if not isinstance(raw, (list, tuple)) or len(raw) != 2:
        raise _Bad("")
    return _number(raw[0]), _number(raw[1])


def _sweep_mapping(raw: Any, where: str, label: str, keys: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: {label} = {_fmt(raw)}: expected a mapping")
    for key in raw:
        if key not in keys:
            close = difflib.get_close_matches(_key(key), keys, n=1)
            hint = f"; did you mean '{label}.{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: unknown key '{label}.{_key(key)}'{hint} (known: {', '.join(keys)})")
    for key in required:
        if key not in raw:
            raise ConfigError(f"{where}: missing key '{label}.{key}'")
    return raw


def _sweep_at(raw: dict, where: str, label: str, has_design: bool) -> str:
    at = raw.get("at", "config")
    if at not in ("config", "design"):
        raise ConfigError(f"{where}: {label}.at = {_fmt(at)}: expected config (the case's radii) or design "
                          f"(the case's optimum)")
    if at == "design" and not has_design:
        raise ConfigError(f"{where}: {label}.at = 'design': expected compute.design as well")
    return at


def _sweep_tolerance(key: str, raw: Any, where: str) -> Tolerance:
    label = f"vary.monte_carlo.tolerances.{key}"
    spec = _sweep_mapping(raw, where, label, ("normal", "uniform", "relative"))
    kinds = [k for k in ("normal", "uniform") if k in spec]
    if len(kinds) != 1:
        raise ConfigError(f"{where}: {label} = {_fmt(raw)}: expected exactly one of normal: SD or "
                          f"uniform: [LO, HI] (offsets from the nominal value)")
    relative = spec.get("relative", False)
    if not isinstance(relative, bool):
        raise ConfigError(f"{where}: {label}.relative = {_fmt(relative)}: expected true or false")
    value = spec[kinds[0]]
    try:
        if kinds[0] == "normal":
            params: tuple[float, ...] = (_positive("standard deviation")(value),)
        else:
            if not isinstance(value, (list, tuple)) or len(value) != 2:
                raise _Bad("")
            params = (_number(value[0]), _number(value[1]))
            if params[0] >= params[1]:
                raise _Bad("")
    except _Bad:
        expected = ("a positive standard deviation" if kinds[0] == "normal"
                    else "a [lo, hi] pair of finite offsets with lo < hi")
        raise ConfigError(f"{where}: {label}.{kinds[0]} = {_fmt(value)}: expected {expected}") from None
    return Tolerance(key, kinds[0], params, relative)


def _sweep_spec(raw: dict, where: str, base: Path) -> SweepSpec:
    """Check a sweep study's compute, vary, set, limits and executor keys (the cases' configs are
    built and checked by neckopt.sweep.plan, before any case runs)."""
    compute = _sweep_mapping(raw.get("compute"), where, "compute", tuple(SWEEP_OUTPUTS))
    if not compute:
        raise ConfigError(f"{where}: compute = {_fmt(raw.get('compute'))}: expected a mapping with any of "
                          f"{', '.join(SWEEP_OUTPUTS)}")
    has_design = "design" in compute
    solve = workspace = design = None
    solve_at = workspace_at = "config"
    if "solve" in compute:
        c = _sweep_mapping(compute["solve"], where, "compute.solve", ("poses", "at"), ("poses",))
        poses = c["poses"]
        try:
            if not isinstance(poses, list) or not 1 <= len(poses) <= 1000:
                raise _Bad("")
            solve = tuple(_sweep_pose(p) for p in poses)
        except _Bad:
            raise ConfigError(f"{where}: compute.solve.poses = {_fmt(poses)}: expected a list of 1 to 1000 "
                              f"[theta_s_deg, theta_p_deg] pairs of finite numbers") from None
        solve_at = _sweep_at(c, where, "compute.solve", has_design)
    if "workspace" in compute:
        c = _sweep_mapping(compute["workspace"], where, "compute.workspace", ("grid", "at"))
        try:
            workspace = _grid(c.get("grid", "72x30"))
        except _Bad as bad:
            raise ConfigError(f"{where}: compute.workspace.grid = {_fmt(c.get('grid'))}: expected {bad}") from None
        workspace_at = _sweep_at(c, where, "compute.workspace", has_design)
    if has_design:
        c = _walk(compute["design"] if compute["design"] is not None else {},
                  {"objective": (_choice(OBJECTIVES), True), "measure": (_choice(MEASURES), True)},
                  where, "compute.design.")
        design = (c["objective"], c["measure"])

    vary = _sweep_mapping(raw.get("vary"), where, "vary", SWEEP_VARY)
    if len(vary) != 1:
        raise ConfigError(f"{where}: vary = {_fmt(raw.get('vary'))}: expected exactly one of "
                          f"{', '.join(SWEEP_VARY)}")
    kind, body = next(iter(vary.items()))
    fields: dict[str, Any] = {}
    if kind == "grid":
        if not isinstance(body, dict) or not body:
            raise ConfigError(f"{where}: vary.grid = {_fmt(body)}: expected a mapping of config keys to "
                              f"lists of values")
        count = 1
        for key, values in body.items():
            check_config_key(key, where, "vary.grid")
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{where}: vary.grid.{key} = {_fmt(values)}: expected a non-empty list of values")
            count *= len(values)
            if count > MAX_SWEEP_CASES:
                raise ConfigError(f"{where}: vary.grid: more than {MAX_SWEEP_CASES} cases: expected fewer")
        fields["grid"] = tuple((k, _freeze(v)) for k, v in body.items())
    elif kind == "cases":
        if not isinstance(body, list) or not 1 <= len(body) <= MAX_SWEEP_CASES:
            raise ConfigError(f"{where}: vary.cases = {_fmt(body)}: expected a list of 1 to {MAX_SWEEP_CASES} "
                              f"mappings of config keys to values")
        cases = []
        for i, case in enumerate(body):
            if not isinstance(case, dict) or not case:
                raise ConfigError(f"{where}: vary.cases[{i}] = {_fmt(case)}: expected a non-empty mapping of "
                                  f"config keys to values")
            cases.append(tuple((check_config_key(k, where, f"vary.cases[{i}]"), _freeze(v)) for k, v in case.items()))
        fields["cases"] = tuple(cases)
    elif kind == "catalogue":
        spec = {"file": body} if isinstance(body, str) else _sweep_mapping(body, where, "vary.catalogue",
                                                                           ("file", "info"), ("file",))
        try:
            fields["catalogue"] = (base / _text(spec["file"], 1000)).resolve()
        except _Bad:
            raise ConfigError(f"{where}: vary.catalogue = {_fmt(body)}: expected a CSV path (relative to the "
                              f"study file) or {{file: PATH, info: [COLUMN, ...]}}") from None
        info = spec.get("info", [])
        if not isinstance(info, list) or not all(isinstance(c, str) and c for c in info):
            raise ConfigError(f"{where}: vary.catalogue.info = {_fmt(info)}: expected a list of column names "
                              f"(copied to cases.csv, not applied to the config)")
        fields["catalogue_info"] = tuple(info)
    else:
        mc = _sweep_mapping(body, where, "vary.monte_carlo", ("samples", "seed", "tolerances"),
                            ("samples", "seed", "tolerances"))
        for key, check in (("samples", _integer(1, MAX_SWEEP_CASES)), ("seed", _integer(0, 2**63 - 1))):
            try:
                fields[key] = check(mc[key])
            except _Bad as bad:
                raise ConfigError(f"{where}: vary.monte_carlo.{key} = {_fmt(mc[key])}: expected {bad}") from None
        tol = mc["tolerances"]
        if not isinstance(tol, dict) or not tol:
            raise ConfigError(f"{where}: vary.monte_carlo.tolerances = {_fmt(tol)}: expected a mapping of config "
                              f"keys to {{normal: SD}} or {{uniform: [LO, HI]}}")
        fields["tolerances"] = tuple(_sweep_tolerance(check_config_key(k, where, "vary.monte_carlo.tolerances"),
                                                      v, where) for k, v in tol.items())

    overrides = raw.get("set") or {}
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: set = {_fmt(overrides)}: expected a mapping of config keys to values")
    fields["set"] = tuple((check_config_key(k, where, "set"), _freeze(v)) for k, v in overrides.items())

    outputs = tuple(c for name in compute for c in SWEEP_OUTPUTS[name])
    limits = raw.get("limits") or {}
    if not isinstance(limits, dict):
        raise ConfigError(f"{where}: limits = {_fmt(limits)}: expected a mapping of output columns to "
                          f"{{min: X, max: Y}}")
    clean_limits = []
    for name, bound in limits.items():
        if name not in outputs:
            close = difflib.get_close_matches(_key(name), outputs, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: limits key '{_key(name)}': not a numeric output of this sweep{hint} "
                              f"(known: {', '.join(outputs)})")
        b = _walk(bound, {"min": (_number, False), "max": (_number, False)}, where, f"limits.{name}.")
        if not b or b.get("min", -math.inf) > b.get("max", math.inf):
            raise ConfigError(f"{where}: limits.{name} = {_fmt(bound)}: expected min and/or max with min <= max")
        clean_limits.append((name, b.get("min"), b.get("max")))
    fields["limits"] = tuple(clean_limits)

    executor, scheduler = raw.get("executor"), raw.get("scheduler")
    if executor is not None and (not isinstance(executor, str) or executor not in SWEEP_EXECUTORS):
        raise ConfigError(f"{where}: executor = {_fmt(executor)}: expected {', '.join(SWEEP_EXECUTORS)}")
    if scheduler is not None:
        if not isinstance(scheduler, str) or not re.fullmatch(r"[a-z]+://\S+", scheduler):
            raise ConfigError(f"{where}: scheduler = {_fmt(scheduler)}: expected a Dask scheduler address "
                              f"such as tcp://HOST:PORT")
        if executor not in (None, "dask"):
            raise ConfigError(f"{where}: scheduler = {_fmt(scheduler)}: expected executor: dask (or no executor)")
    return SweepSpec(solve, solve_at, workspace, workspace_at, design, kind, executor=executor,
                     scheduler=scheduler, **fields)
