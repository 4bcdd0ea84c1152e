"""Vehicle configuration: a TOML file (or the built-in default), validated into frozen objects.

Every refusal is a :class:`ConfigError` whose message names the field and the problem in one
line; nothing is generated from a configuration that failed validation.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from sloshgen.errors import InputError
from sloshgen.limits import MAX_NAME, MAX_PENDULUMS

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DEFAULT_CONFIG = Path(__file__).parent / "vehicles" / "upper_stage.toml"
FRAMES = ("inertial", "body")
ATTITUDES = ("dcm", "quaternion")
GRAVITIES = ("none", "uniform", "central")
C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
    "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict",
    "return", "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union",
    "unsigned", "void", "volatile", "while",
}
# CasADi's generated C defines casadi_* helpers and types in the same translation unit
RESERVED_PREFIXES = ("casadi",)


class ConfigError(InputError):
    """A configuration problem, reported as one line naming the field."""


@dataclass(frozen=True)
class Tank:
    """One tank's pendulum analog: bob mass, suspension point (body axes, from p), rod length."""

    name: str
    bob_mass: float
    suspension: tuple[float, float, float]
    length: float
    rest_direction: tuple[float, float, float] = (-1.0, 0.0, 0.0)


@dataclass(frozen=True)
class Vehicle:
    name: str
    frame: str
    attitude: str
    gravity: str
    mu: float
    g: tuple[float, float, float]
    body_mass: float
    body_com: tuple[float, float, float]
    body_inertia: tuple[tuple[float, float, float], ...]  # about the body's own centre of mass
    tanks: tuple[Tank, ...]
    bake: tuple[str, ...] = field(default=())
    source: str = "built-in default"

    @property
    def n(self) -> int:
        return len(self.tanks)


def _num(x, where: str, positive=False, nonneg=False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ConfigError(f"{where}: must be finite, got {x}")
    if positive and x <= 0:
        raise ConfigError(f"{where}: must be positive, got {x}")
    if nonneg and x < 0:
        raise ConfigError(f"{where}: must not be negative, got {x}")
    return x


def _vec(x, where: str) -> tuple[float, float, float]:
    if not isinstance(x, list) or len(x) != 3:
        raise ConfigError(f"{where}: expected a list of 3 numbers, got {x!r}")
    return tuple(_num(v, f"{where}[{k}]") for k, v in enumerate(x))


def _choice(x, where: str, options) -> str:
    if x not in options:
        raise ConfigError(f"{where}: expected one of {', '.join(options)}, got {x!r}")
    return x


def _ident(x, where: str) -> str:
    if not isinstance(x, str) or not C_IDENT.match(x):
        raise ConfigError(f"{where}: {x!r} is not a usable C identifier "
                          "(letters, digits, underscore; not starting with a digit)")
    if len(x) > MAX_NAME:
        raise ConfigError(f"{where}: {x!r} is {len(x)} characters long, at most {MAX_NAME}")
    if x.lower() in C_KEYWORDS:
        raise ConfigError(f"{where}: {x!r} is a C keyword")
    if x.lower().startswith(RESERVED_PREFIXES):
        raise ConfigError(f"{where}: {x!r} is reserved (CasADi's generated C uses the prefix "
                          f"'casadi')")
    return x


def _keys(table: dict, where: str, allowed: set[str], required: set[str] = frozenset()) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key")
    missing = sorted(set(required) - set(table))
    if missing:
        raise ConfigError(f"{where}.{missing[0]}: missing")


def _inertia(x, where: str):
    if not isinstance(x, list) or len(x) != 3 or any(not isinstance(r, list) or len(r) != 3 for r in x):
        raise ConfigError(f"{where}: expected a 3x3 list of lists")
    J = tuple(tuple(_num(v, f"{where}[{i}][{j}]") for j, v in enumerate(r)) for i, r in enumerate(x))
    for i in range(3):
        for j in range(i):
            if abs(J[i][j] - J[j][i]) > 1e-9 * max(1.0, abs(J[i][j])):
                raise ConfigError(f"{where}: not symmetric ([{i}][{j}] != [{j}][{i}])")
    # positive definite: leading principal minors (Sylvester)
    m1 = J[0][0]
    m2 = J[0][0] * J[1][1] - J[0][1] ** 2
    m3 = (J[0][0] * (J[1][1] * J[2][2] - J[1][2] ** 2) - J[0][1] * (J[0][1] * J[2][2] - J[1][2] * J[0][2])
          + J[0][2] * (J[0][1] * J[1][2] - J[1][1] * J[0][2]))
    if m1 <= 0 or m2 <= 0 or m3 <= 0:
        raise ConfigError(f"{where}: not positive definite")
    return J


PARAM_NAMES = {"body.mass", "body.com", "body.inertia", "gravity.mu", "gravity.g"}


def parse(data: dict, source: str) -> Vehicle:
    _keys(data, "config", {"model", "gravity", "body", "tank", "codegen", "scenario", "study",
                          "montecarlo"},
          {"model", "body", "tank"})
    model = data["model"]
    _keys(model, "model", {"name", "frame", "attitude", "gravity"}, {"name"})
    name = _ident(model["name"], "model.name")
    frame = _choice(model.get("frame", "body"), "model.frame", FRAMES)
    attitude = _choice(model.get("attitude", "dcm"), "model.attitude", ATTITUDES)
    gravity = _choice(model.get("gravity", "uniform"), "model.gravity", GRAVITIES)
    grav = data.get("gravity", {})
    _keys(grav, "gravity", {"mu", "g"})
    mu = _num(grav.get("mu", 3.986004418e14), "gravity.mu", positive=True)
    g = _vec(grav.get("g", [0.0, 0.0, -9.80665]), "gravity.g")
    body = data["body"]
    _keys(body, "body", {"mass", "com", "inertia"}, {"mass", "com", "inertia"})
    mass = _num(body["mass"], "body.mass", positive=True)
    com = _vec(body["com"], "body.com")
    J = _inertia(body["inertia"], "body.inertia")
    tanks_raw = data["tank"]
    if not isinstance(tanks_raw, list) or not tanks_raw:
        raise ConfigError("tank: expected at least one [[tank]] table")
    if len(tanks_raw) > MAX_PENDULUMS:
        raise ConfigError(f"tank: {len(tanks_raw)} [[tank]] tables, at most {MAX_PENDULUMS} "
                          "pendulums per model")
    tanks = []
    names = set()
    for k, t in enumerate(tanks_raw):
        where = f"tank[{k}]"
        _keys(t, where, {"name", "bob_mass", "suspension", "length", "rest_direction"},
              {"name", "bob_mass", "suspension", "length"})
        tname = _ident(t["name"], f"{where}.name")
        if tname in names:
            raise ConfigError(f"{where}.name: duplicate tank name {tname!r}")
        names.add(tname)
        rest = _vec(t.get("rest_direction", [-1.0, 0.0, 0.0]), f"{where}.rest_direction")
        norm = math.sqrt(sum(v * v for v in rest))
        if norm < 1e-12:
            raise ConfigError(f"{where}.rest_direction: must not be the zero vector (degenerate rod)")
        tanks.append(Tank(
            name=tname,
            bob_mass=_num(t["bob_mass"], f"{where}.bob_mass", positive=True),
            suspension=_vec(t["suspension"], f"{where}.suspension"),
            length=_num(t["length"], f"{where}.length", positive=True),
            rest_direction=tuple(v / norm for v in rest),
        ))
    cg = data.get("codegen", {})
    _keys(cg, "codegen", {"bake"})
    bake = cg.get("bake", [])
    if not isinstance(bake, list):
        raise ConfigError("codegen.bake: expected a list of parameter names")
    for b in bake:
        if b not in PARAM_NAMES:
            raise ConfigError(f"codegen.bake: unknown parameter {b!r} "
                              f"(one of {', '.join(sorted(PARAM_NAMES))})")
    return Vehicle(name=name, frame=frame, attitude=attitude, gravity=gravity, mu=mu, g=g,
                   body_mass=mass, body_com=com, body_inertia=J, tanks=tuple(tanks),
                   bake=tuple(sorted(set(bake))), source=source)


def load(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle; ``None`` gives the built-in default."""
    return load_with_data(path)[0]


def load_with_data(path: str | Path | None = None) -> tuple[Vehicle, dict]:
    """The vehicle and the raw TOML tables (for the parts other tools validate: scenarios)."""
    p = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"--config: file {p} not found") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--config: cannot read {p}: {type(exc).__name__}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--config: malformed TOML in {p.name}: {exc}") from None
    return parse(data, "built-in default" if path is None else p.name), data


def with_overrides(v: Vehicle, pendulums: int | None = None, frame: str | None = None) -> Vehicle:
    """Apply command-line overrides; more pendulums than tanks repeat the tanks in order."""
    if frame is not None:
        v = replace(v, frame=_choice(frame, "--frame", FRAMES))
    if pendulums is not None:
        if pendulums < 1 or pendulums > MAX_PENDULUMS:
            raise ConfigError(f"--pendulums: expected 1..{MAX_PENDULUMS}, got {pendulums}")
        tanks = [replace(v.tanks[k % v.n], name=f"{v.tanks[k % v.n].name}_{k // v.n}"
                         if k >= v.n else v.tanks[k % v.n].name) for k in range(pendulums)]
        seen: dict[str, int] = {}
        for k, t in enumerate(tanks):
            if t.name in seen:
                raise ConfigError(f"--pendulums: repeating tank[{k % v.n}] as {t.name!r} clashes with "
                                  f"tank[{seen[t.name]}].name {t.name!r}; rename that tank")
            if len(t.name) > MAX_NAME:
                raise ConfigError(f"--pendulums: repeated tank name {t.name!r} exceeds {MAX_NAME} "
                                  "characters")
            seen[t.name] = k
        v = replace(v, tanks=tuple(tanks))
    return v
