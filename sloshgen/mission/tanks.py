"""Tanks by their geometry: a ``[[tank]]`` given as an upright cylinder (radius, fill height,
liquid density, bottom station, lateral position) instead of its pendulum analog, converted by
the fill model the burns use (:mod:`sloshgen.mission.fill`, NASA SP-106 ch. 6, first lateral mode):

* bob mass   m_1 = m 2 R tanh(xi h / R) / (xi (xi^2 - 1) h),  m = rho pi R^2 h, xi = 1.841
* rod length l   = R / (xi tanh(xi h / R))
* hinge      a rod length above the bob, which sits h_1 = h / 2 - (2 R / xi) tanh(xi h / (2 R))
             above the liquid's centre of mass (the tank's axis at its lateral position)
* the rest of the liquid, m_0 = m - m_1, moves with the tank: placed so the liquid keeps its
  centre of mass, with the inertia of a frozen cylinder, and added to the body, whose ``[body]``
  table is then the dry structure (the body without any geometry tank's liquid).

The liquid settles towards -x (thrust along +x): the rest direction is (-1, 0, 0).
``sloshgen tanks`` prints the analogs and the body they give (:func:`report`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from types import SimpleNamespace

from sloshgen.limits import MAX_DISTANCE, MAX_LENGTH, MIN_LENGTH
from sloshgen.validate import ConfigError, Key, Table, number, vector, within

from . import fill

#: A tank given by its geometry, as the reference documents it.
GEOMETRY_TANK = Table("[[tank]] by geometry", "a tank given as an upright cylinder instead of its pendulum analog "
                      "(bob_mass, length, suspension): SP-106's first lateral mode computed from it, the "
                      "non-sloshing liquid added to [body] (then the dry structure); `sloshgen tanks` prints both", (
    Key("name", "string", "the tank's name", required=True, limits="a C identifier"),
    Key("radius", "number", "the cylinder's inner radius R", "m", required=True, limits="1e-3 .. 1e3"),
    Key("fill", "number", "the liquid's height h above the tank bottom", "m", "fill_fraction x height",
        "1e-3 .. 1e3; or fill_fraction"),
    Key("fill_fraction", "number", "the fraction of the cylinder's height the liquid fills (with height)", "",
        "-", "(0, 1]; not with fill"),
    Key("height", "number", "the cylinder's inner height (with fill_fraction; and fill at most it)", "m", "-",
        "1e-3 .. 1e3"),
    Key("density", "number", "the liquid's density rho", "kg/m^3", required=True, limits="1 .. 25000"),
    Key("bottom", "number", "the body x station of the tank bottom, from p", "m", required=True,
        limits="within 1e9"),
    Key("lateral", "2 numbers", "the tank axis's body y and z", "m", "[0, 0]", "each within 1e9"),
    Key("damping_ratio", "number", "the slosh damping ratio zeta (model.damping = true)", "", "0", "0 .. < 1"),
), example="""[[tank]]
name = "oxidizer"
radius = 1.0
fill = 1.0
density = 1141.0
bottom = 2.7886114
""")
GEOMETRY_KEYS = {"radius", "fill", "fill_fraction", "height", "density", "bottom", "lateral"}
ANALOG_KEYS = {"bob_mass", "length", "suspension", "rest_direction"}


@dataclass(frozen=True)
class TankAnalog:
    """One tank's pendulum analog and its non-sloshing liquid, as computed or as given."""

    name: str
    given: str  # "geometry" or "analog"
    bob_mass: float
    length: float
    suspension: tuple[float, float, float]
    liquid_mass: float | None = None  # all of the tank's liquid (geometry)
    fixed_mass: float | None = None  # m_0, moving with the tank (geometry)
    fixed_x: float | None = None  # its body x station


def _geometry(t: dict, where: str) -> SimpleNamespace:
    GEOMETRY_TANK.check(t, where)
    R = within(number(t["radius"], f"{where}.radius", positive=True), f"{where}.radius", MIN_LENGTH, MAX_LENGTH, "m")
    H = (within(number(t["height"], f"{where}.height", positive=True), f"{where}.height", MIN_LENGTH, MAX_LENGTH,
                "m") if "height" in t else None)
    if "fill" in t and "fill_fraction" in t:
        raise ConfigError(f"{where}.fill_fraction: give the fill as a height (fill) or as a fraction, not both")
    if "fill_fraction" in t:
        if H is None:
            raise ConfigError(f"{where}.fill_fraction: needs the tank's height (height, m)")
        frac = number(t["fill_fraction"], f"{where}.fill_fraction", positive=True)
        if frac > 1.0:
            raise ConfigError(f"{where}.fill_fraction: {frac:g} is more than full (at most 1)")
        h = within(frac * H, f"{where}.fill_fraction", MIN_LENGTH, MAX_LENGTH, "m")
    elif "fill" in t:
        h = within(number(t["fill"], f"{where}.fill", positive=True), f"{where}.fill", MIN_LENGTH, MAX_LENGTH, "m")
        if H is not None and h > H:
            raise ConfigError(f"{where}.fill: {h:g} m of liquid in a tank {H:g} m high")
    else:
        raise ConfigError(f"{where}.fill: required: the liquid's height (m), or fill_fraction with height")
    rho = within(number(t["density"], f"{where}.density", positive=True), f"{where}.density", 1.0, 25000.0,
                 "kg/m^3")
    bottom = within(number(t["bottom"], f"{where}.bottom"), f"{where}.bottom", -MAX_DISTANCE, MAX_DISTANCE, "m")
    lat = t.get("lateral", [0.0, 0.0])
    if not isinstance(lat, list) or len(lat) != 2:
        raise ConfigError(f"{where}.lateral: expected 2 numbers (body y, z), got {lat!r}")
    y, z = (within(number(c, f"{where}.lateral[{i}]"), f"{where}.lateral[{i}]", -MAX_DISTANCE, MAX_DISTANCE, "m")
            for i, c in enumerate(lat))
    return SimpleNamespace(radius=R, fill=h, density=rho, bottom=bottom, flow=0.0, modes=1, lateral=(y, z))


def is_geometry(t) -> bool:
    """Whether a ``[[tank]]`` table gives the tank by its geometry."""
    return isinstance(t, dict) and bool(GEOMETRY_KEYS & set(t))


def converted(data: dict) -> tuple[dict, list[TankAnalog]]:
    """The mission file's tables with every tank given by geometry replaced by its analog and its
    non-sloshing liquid added to ``[body]``; and each tank's analog. Tables without a geometry
    tank come back as they are."""
    raw = data.get("tank")
    if not isinstance(raw, list) or not any(is_geometry(t) for t in raw):
        return data, []
    out = copy.deepcopy(data)
    geo: dict[str, SimpleNamespace] = {}
    analogs = []
    for k, t in enumerate(raw):
        where = f"tank[{k}]"
        if not is_geometry(t):
            continue
        both = sorted(ANALOG_KEYS & set(t))
        if both:
            raise ConfigError(f"{where}.{both[0]}: give the tank's analog (bob_mass, length, suspension) or its "
                              "geometry (radius, fill, density, bottom), not both")
        name = t.get("name")
        tf = _geometry(t, where)
        sp = fill.slosh_parameters(tf, tf.fill)
        y, z = tf.lateral
        table = {"name": name, "bob_mass": sp["m1"], "length": sp["l"], "suspension": [sp["hinge"], y, z],
                 "rest_direction": [-1.0, 0.0, 0.0]}
        if "damping_ratio" in t:
            table["damping_ratio"] = t["damping_ratio"]
        out["tank"][k] = table
        geo[str(name)] = tf
        analogs.append(TankAnalog(str(name), "geometry", sp["m1"], sp["l"], (sp["hinge"], y, z), sp["m_liq"],
                                  sp["m0"], sp["x0"]))
    body = out.get("body")
    if not isinstance(body, dict) or not {"mass", "com", "inertia"} <= set(body):
        raise ConfigError("body: a tank given by geometry needs the dry structure's mass, com and inertia")
    dry = SimpleNamespace(dry_mass=number(body["mass"], "body.mass", positive=True),
                          dry_com=vector(body["com"], "body.com"), dry_inertia=body["inertia"], tanks=geo)
    bp = fill.body_properties(dry, 0.0, {n: tf.lateral for n, tf in geo.items()})
    J = bp["J_com"]
    out["body"] = dict(body, mass=bp["m_e"], com=list(bp["rho_pe"]),
                       inertia=[[J[0], J[3], J[4]], [J[3], J[1], J[5]], [J[4], J[5], J[2]]])
    return out, analogs


@dataclass(frozen=True)
class TankReport:
    """What ``sloshgen tanks`` prints: each tank's analog and the body they give."""

    vehicle: str
    tanks: list[TankAnalog]
    body: tuple[float, tuple[float, float, float], tuple[tuple[float, ...], ...]]

    def text(self) -> str:
        lines = [f"{self.vehicle}: each tank's pendulum analog (SP-106, first lateral mode)",
                 f"  {'tank':<16} {'given as':<9} {'bob [kg]':>10} {'rod [m]':>9} {'hinge from p [m]':>28} "
                 f"{'liquid [kg]':>11} {'fixed [kg]':>10} {'at x [m]':>9}"]
        for t in self.tanks:
            hinge = "(" + ", ".join(f"{c:.4f}" for c in t.suspension) + ")"
            extra = (f"{t.liquid_mass:>11.2f} {t.fixed_mass:>10.2f} {t.fixed_x:>9.4f}" if t.given == "geometry"
                     else f"{'-':>11} {'-':>10} {'-':>9}")
            lines.append(f"  {t.name:<16} {t.given:<9} {t.bob_mass:>10.3f} {t.length:>9.5f} {hinge:>28} {extra}")
        m, com, J = self.body
        lines.append(f"  body (structure and the liquid that does not slosh): {m:.3f} kg, centre of mass ("
                     + ", ".join(f"{c:.5f}" for c in com) + ") m, inertia about it ["
                     + "; ".join(", ".join(f"{c:.2f}" for c in row) for row in J) + "] kg m^2")
        return "\n".join(lines)


def report(data: dict, v) -> TankReport:
    """Each tank of the mission file's tables ``data`` (its vehicle ``v``) as the model sees it:
    computed from its geometry or as given, and the body."""
    _, analogs = converted(data)
    computed = {a.name: a for a in analogs}
    tanks = [computed.get(t.name, TankAnalog(t.name, "analog", t.bob_mass, t.length, t.suspension))
             for t in v.tanks]
    return TankReport(v.name, tanks, (v.body_mass, v.body_com, v.body_inertia))
