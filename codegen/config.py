"""Vehicle configuration: a TOML file (or the built-in default), validated into frozen objects.

Every refusal is a :class:`ConfigError` whose message names the field and the problem in one
line; nothing is generated from a configuration that failed validation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from sloshgen.limits import (
    MAX_CONFIG_BYTES,
    MAX_DISTANCE,
    MAX_LENGTH,
    MAX_MASS,
    MAX_NAME,
    MAX_PENDULUMS,
    MIN_LENGTH,
    MIN_MASS,
)
from sloshgen.validate import (
    ConfigError,
    Key,
    Table,
    choice,
    identifier,
    inertia,
    keys,
    number,
    vector,
    within,
)

__all__ = ["ConfigError", "Tank", "Vehicle", "parse", "load", "with_overrides", "DEFAULT_CONFIG"]

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DEFAULT_CONFIG = Path(__file__).parent / "vehicles" / "upper_stage.toml"
FRAMES = ("inertial", "body")
ATTITUDES = ("dcm", "quaternion")
GRAVITIES = ("none", "uniform", "central")
#: The tables of a vehicle; a mission file adds its own (scenarios, studies, dispersions), which
#: the mission layer takes off before the vehicle is parsed here.
VEHICLE_TABLES = ("model", "gravity", "body", "tank", "codegen")


@dataclass(frozen=True)
class Tank:
    """One tank's pendulum analog: bob mass, suspension point (body axes, from p), rod length."""

    name: str
    bob_mass: float
    suspension: tuple[float, float, float]
    length: float
    rest_direction: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    damping_ratio: float = 0.0  # of the slosh mode (model.damping; an extension beyond the paper)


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
    body_inertia: tuple[tuple[float, ...], ...]  # about the body's own centre of mass
    tanks: tuple[Tank, ...]
    bake: tuple[str, ...] = field(default=())
    source: str = "built-in default"
    damping: bool = False  # slosh damping on the bobs (c_<tank> parameters): beyond the paper
    orbit_radius: float | None = None  # the nominal circular orbit (central gravity), m

    def nominal_orbit(self) -> tuple[list[float], list[float]]:
        """Inertial position and velocity of p where a scenario that gives none starts: on the
        circular orbit of ``orbit_radius`` (p on the inertial z axis, moving along x) about a
        central body; at rest at the origin under uniform gravity or none."""
        if self.gravity != "central" or self.orbit_radius is None:
            return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        r = self.orbit_radius
        return [0.0, 0.0, r], [math.sqrt(self.mu / r), 0.0, 0.0]

    @property
    def n(self) -> int:
        return len(self.tanks)


# The vehicle's tables, as the reference documents them (sloshgen.validate.Table).
MODEL = Table("[model]", "the kernel's name and form", (
    Key("name", "string", "the model's name: C identifiers, file and directory names", required=True,
        limits="a C identifier, at most 48 characters, not a C keyword, not starting with casadi"),
    Key("frame", "string", "the axes of the equations: system (2) in body axes or system (1) in inertial axes",
        default="body", limits="body | inertial"),
    Key("attitude", "string", "the attitude states: direction cosines (9) or a quaternion (4)", default="dcm",
        limits="dcm | quaternion"),
    Key("gravity", "string", "the gravity model: none, uniform g, or central -mu r / |r|^3", default="uniform",
        limits="none | uniform | central"),
    Key("damping", "boolean", "slosh damping on the bobs (one c_<tank> kernel parameter per tank; beyond "
        "the paper)", default="false"),
))
GRAVITY = Table("[gravity]", "the gravity model's constants", (
    Key("mu", "number", "the central body's gravitational parameter (gravity = central)", "m^3/s^2",
        "3.986004418e14 (Earth)", "> 0, at most 1e22"),
    Key("g", "3 numbers", "the uniform gravity vector in inertial axes (gravity = uniform)", "m/s^2",
        "[0, 0, -9.80665]"),
    Key("orbit_radius", "number", "the radius of the nominal circular orbit about the central body, where a "
        "scenario without initial.position starts (gravity = central)", "m", "none (gravity = central needs it)",
        limits="required with gravity = central; 1 .. 1e13"),
))
BODY = Table("[body]", "the rigid body without its sloshing liquid (the bobs), about its point p", (
    Key("mass", "number", "the body's mass", "kg", required=True, limits="1e-6 .. 1e9"),
    Key("com", "3 numbers", "the body's centre of mass from p, body axes", "m", required=True,
        limits="each within 1e9"),
    Key("inertia", "3x3 numbers", "the body's inertia about its own centre of mass, body axes", "kg m^2",
        required=True, limits="symmetric, positive definite, principal moments obeying the triangle "
        "inequality, entries up to 1e18"),
))
TANK = Table("[[tank]]", "one pendulum analog of a tank's sloshing liquid (one table per pendulum)", (
    Key("name", "string", "the tank's name: C identifiers and output columns", required=True,
        limits="a C identifier, unique, at most 48 characters"),
    Key("bob_mass", "number", "the sloshing mass (the bob)", "kg", required=True, limits="1e-6 .. 1e9"),
    Key("suspension", "3 numbers", "the suspension point d from p, body axes", "m", required=True,
        limits="each within 1e9"),
    Key("length", "number", "the rod length l", "m", required=True, limits="1e-3 .. 1e3"),
    Key("rest_direction", "3 numbers", "the direction the bob hangs in at rest, body axes (normalised)", "",
        "[-1, 0, 0] (thrust along +x)", "not zero"),
    Key("damping_ratio", "number", "the slosh damping ratio zeta (model.damping = true)", "", "0", "0 .. < 1"),
))
CODEGEN = Table("[codegen]", "options of the generated C", (
    Key("bake", "list of strings", "parameters folded into the C as constants instead of kernel inputs", "",
        "[]", "body.mass, body.com, body.inertia, gravity.mu, gravity.g"),
), example="""[codegen]
bake = ["gravity.mu"]
""")
#: The vehicle's tables in the order the reference lists them.
TABLES = (MODEL, GRAVITY, BODY, TANK, CODEGEN)


PARAM_NAMES = {"body.mass", "body.com", "body.inertia", "gravity.mu", "gravity.g"}


def parse(data: dict, source: str) -> Vehicle:
    """Validate the vehicle tables ``data`` (``source`` names them in generated preambles)."""
    keys(data, "config", set(VEHICLE_TABLES), {"model", "body", "tank"})
    model = data["model"]
    MODEL.check(model, "model")
    name = identifier(model["name"], "model.name")
    frame = choice(model.get("frame", "body"), "model.frame", FRAMES)
    attitude = choice(model.get("attitude", "dcm"), "model.attitude", ATTITUDES)
    gravity = choice(model.get("gravity", "uniform"), "model.gravity", GRAVITIES)
    damping = model.get("damping", False)
    if not isinstance(damping, bool):
        raise ConfigError(f"model.damping: expected true or false, got {damping!r}")
    grav = data.get("gravity", {})
    GRAVITY.check(grav, "gravity")
    mu = number(grav.get("mu", 3.986004418e14), "gravity.mu", positive=True)
    within(mu, "gravity.mu", 0.0, 1e22, "m^3/s^2")  # Jupiter's is 1.3e17
    g = vector(grav.get("g", [0.0, 0.0, -9.80665]), "gravity.g")
    orbit = None
    if gravity == "central" and "orbit_radius" not in grav:
        raise ConfigError("gravity.orbit_radius: required with model.gravity = \"central\" (the radius "
                          "of the nominal circular orbit, m, where a scenario without initial.position starts)")
    if "orbit_radius" in grav:  # like mu, kept but unused by the other gravity models
        orbit = within(number(grav["orbit_radius"], "gravity.orbit_radius", positive=True),
                       "gravity.orbit_radius", 1.0, 1e13, "m")
    body = data["body"]
    BODY.check(body, "body")
    mass = within(number(body["mass"], "body.mass", positive=True), "body.mass", MIN_MASS, MAX_MASS, "kg")
    com = distance(vector(body["com"], "body.com"), "body.com")
    J = inertia(body["inertia"], "body.inertia")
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
        TANK.check(t, where)
        tname = identifier(t["name"], f"{where}.name")
        if tname in names:
            raise ConfigError(f"{where}.name: duplicate tank name {tname!r}")
        names.add(tname)
        try:
            tanks.append(_tank(t, where, tname, damping))
        except ConfigError as e:  # the index says where in the file, the name which tank
            raise ConfigError(f"{e} (tank {tname!r})") from None
    cg = data.get("codegen", {})
    CODEGEN.check(cg, "codegen")
    bake = cg.get("bake", [])
    if not isinstance(bake, list):
        raise ConfigError("codegen.bake: expected a list of parameter names")
    for b in bake:
        if b not in PARAM_NAMES:
            raise ConfigError(f"codegen.bake: unknown parameter {b!r} "
                              f"(one of {', '.join(sorted(PARAM_NAMES))})")
    return Vehicle(name=name, frame=frame, attitude=attitude, gravity=gravity, mu=mu, g=g,
                   body_mass=mass, body_com=com, body_inertia=J, tanks=tuple(tanks),
                   bake=tuple(sorted(set(bake))), source=source, damping=damping,
                   orbit_radius=orbit)


def distance(v: tuple[float, float, float], where: str) -> tuple[float, float, float]:
    """A position within limits.MAX_DISTANCE of the reference point in every component."""
    for k, a in enumerate(v):
        within(a, f"{where}[{k}]", -MAX_DISTANCE, MAX_DISTANCE, "m")
    return v


def read_toml(path: str | Path) -> dict:
    """The tables of a TOML file; an unreadable, oversized or malformed file is one ``--config`` line."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"--config: {p.name} is {size / 2 ** 20:.1f} MiB, at most "
                              f"{MAX_CONFIG_BYTES / 2 ** 20:g} MiB (a mission file is text of a few kB)")
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"--config: file {p} not found") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--config: cannot read {p}: {type(exc).__name__}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--config: malformed TOML in {p.name}: {exc}") from None
    except RecursionError:
        raise ConfigError(f"--config: {p.name} nests arrays or tables too deeply to read") from None


def load(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle file; ``None`` gives the built-in vehicle.

    A file that also holds scenarios, studies or dispersions is a mission file: read it with
    :func:`sloshgen.mission.load`, which hands the vehicle tables to :func:`parse`.
    """
    data = read_toml(path if path is not None else DEFAULT_CONFIG)
    return parse(data, "built-in default" if path is None else Path(path).name)


def with_overrides(v: Vehicle, pendulums: int | None = None, frame: str | None = None) -> Vehicle:
    """Apply command-line overrides; more pendulums than tanks repeat the tanks in order."""
    if frame is not None:
        v = replace(v, frame=choice(frame, "--frame", FRAMES))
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


def _tank(t: dict, where: str, tname: str, damping: bool) -> Tank:
    """One ``[[tank]]`` table (its name already read and checked)."""
    rest = vector(t.get("rest_direction", [-1.0, 0.0, 0.0]), f"{where}.rest_direction")
    norm = math.sqrt(sum(v * v for v in rest))
    if norm < 1e-12:
        raise ConfigError(f"{where}.rest_direction: must not be the zero vector (degenerate rod)")
    zeta = number(t.get("damping_ratio", 0.0), f"{where}.damping_ratio", nonneg=True)
    if zeta >= 1.0:
        raise ConfigError(f"{where}.damping_ratio: {zeta} is not below 1 (critical damping); "
                          "slosh damping ratios are a few per cent at most")
    if zeta > 0 and not damping:
        raise ConfigError(f"{where}.damping_ratio: needs model.damping = true (the kernels "
                          "then carry a damping parameter per tank)")
    return Tank(
        name=tname,
        bob_mass=within(number(t["bob_mass"], f"{where}.bob_mass", positive=True), f"{where}.bob_mass",
                        MIN_MASS, MAX_MASS, "kg"),
        suspension=distance(vector(t["suspension"], f"{where}.suspension"), f"{where}.suspension"),
        length=within(number(t["length"], f"{where}.length", positive=True), f"{where}.length",
                      MIN_LENGTH, MAX_LENGTH, "m"),
        rest_direction=(rest[0] / norm, rest[1] / norm, rest[2] / norm),
        damping_ratio=zeta,
    )
