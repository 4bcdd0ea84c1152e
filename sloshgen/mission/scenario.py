"""Simulation scenarios: ``[scenario.<name>]`` tables of a vehicle configuration, validated.

A scenario says what happens to the vehicle: the time grid, the integrator, the initial state in
physical terms (position, attitude, rates, each pendulum's deflection from its rest direction), the
inputs u(t) as constants or piecewise-linear programs, parameter overrides, drift control, and
optionally a burn: propellant drains from the tanks, so the body's mass properties, each bob's
mass, rod length and suspension point follow the fill level (the paper's variable-mass bodies and
pendulum of variable length, eqs. (3)-(13) and (21)-(27)).

Everything is checked here, before anything is built or run; each refusal is one
:class:`ScenarioError` line naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from sloshgen.codegen.config import Vehicle
from sloshgen.limits import (
    MAX_DAMPING,
    MAX_DISTANCE,
    MAX_KNOTS,
    MAX_LENGTH,
    MAX_MASS,
    MAX_OUTPUT_SAMPLES,
    MAX_RATE,
    MAX_STEPS,
    MIN_LENGTH,
    MIN_MASS,
)
from sloshgen.validate import (
    ConfigError,
    Key,
    Table,
    check_inertia,
    inertia,
    keys,
    number,
    tolerance,
    vector,
    within,
)

from . import control as control_table
from .control import Control, Guidance
from .fill import MAX_MODES, mode_tank, slosh_parameters
from .fill import pendulums as fill_pendulums
from .program import Program

INTEGRATORS = ("dop853", "cvodes", "rk4")

FORCE_INPUTS = ("F_e", "T_e", "R", "T_R")


PROGRAM = ("a list of numbers (constant), or a table {t = [...], value = [[...], ...], interpolation = "
           "\"linear\" | \"hold\"} with strictly increasing times (at most 10^4 knots); linear programs "
           "hold their end values outside the table, held ones switch at each t")

PROGRAM_TABLE = Table("{t = [...], value = [...]}", "a program given as a table (an input of "
                      "[scenario.NAME.inputs], burn.gimbal_deg): values at knots in time", (
    Key("t", "list of numbers", "the knots' times, strictly increasing", "s", required=True,
        limits="at most 10^4 knots; held switches on the rk4 step grid"),
    Key("value", "list of lists", "the value at each knot (3 numbers for a force or moment, 2 gimbal angles)",
        "the input's", required=True, limits="one row per knot"),
    Key("interpolation", "string", "linear between knots (held constant outside the table), or hold: each "
        "value from its knot to the next", "", "linear", "linear | hold"),
), example="""[scenario.switch.burn]
gimbal_deg = { t = [10.0, 10.2, 12.0], value = [[0.0, 0.0], [1.5, 0.0], [0.0, 0.0]], interpolation = "linear" }
""")

# A scenario's tables, as the reference documents them (sloshgen.validate.Table).
SCENARIO = Table("[scenario.NAME]", "what happens to the vehicle: one simulation (`sloshgen simulate "
                 "--scenario NAME`; the first is the default)", (
    Key("description", "string", "a line shown with the results", default='""'),
    Key("duration", "number", "the simulated time", "s", required=True, limits="> 0; at most 10^6 output samples"),
    Key("output_step", "number", "the output interval (divides the duration)", "s", "min(0.01, duration/100)"),
    Key("integrator", "string", "dop853 (adaptive, the C engine), rk4 (fixed step, the C engine) or cvodes "
        "(CasADi's BDF with the generated Jacobian)", default="dop853", limits="dop853 | rk4 | cvodes"),
    Key("rtol", "number", "relative tolerance of dop853 and cvodes", "", "1e-10", "(0, 1)"),
    Key("atol", "number", "absolute tolerance of dop853 and cvodes", "", "1e-10", "(0, 1)"),
    Key("step", "number", "the rk4 step (divides output_step; held switches must lie on its grid)", "s",
        "min(1e-3, output_step)", "> 0; at most 10^8 steps"),
    Key("initial", "table", "the initial state: [scenario.NAME.initial]"),
    Key("inputs", "table", "applied forces and moments: [scenario.NAME.inputs]"),
    Key("parameters", "table", "kernel parameters overriding the vehicle's: [scenario.NAME.parameters]"),
    Key("drift", "table", "drift control of the rod constraints: [scenario.NAME.drift]",
        default="projection (no table given)"),
    Key("burn", "table", "a burn: thrust from drain rates, the fill model: [scenario.NAME.burn]"),
    Key("rod_length", "table", "constant rod lengths overriding the tanks' (not with a burn): "
        "[scenario.NAME.rod_length]"),
    Key("control", "table", "a sampled-data attitude controller closing the loop: [scenario.NAME.control]",
        default="open loop"),
    Key("guidance", "table", "piecewise-programmed guidance: a study's programme re-planned from the true state: "
        "[scenario.NAME.guidance]", default="none"),
))
INITIAL = Table("[scenario.NAME.initial]", "the initial state, placed on the rod constraints", (
    Key("position", "3 numbers", "the position of p, inertial axes", "m",
        "the circular orbit of gravity.orbit_radius (central gravity), else the origin"),
    Key("velocity", "3 numbers", "the velocity of p, inertial axes", "m/s", "that orbit's (else 0)"),
    Key("attitude_deg", "3 numbers", "3-2-1 angles (yaw, pitch, roll) of the body axes", "deg", "[0, 0, 0]"),
    Key("omega", "3 numbers", "the body rates, body axes", "rad/s", "[0, 0, 0]", limits="|omega| <= 100 rad/s"),
    Key("deflection_deg", "table of tank = [angle, azimuth]", "each bob's deflection from its rest "
        "direction and the azimuth of the deflection about it", "deg", "{} (at rest)", "angle in [0, 90)"),
    Key("deflection_rate_deg", "table of tank = [rate]", "each bob's initial angular rate across its rod",
        "deg/s", "{}", "|rate| <= 5730 deg/s (100 rad/s)"),
))
INPUTS = Table("[scenario.NAME.inputs]", "applied forces and moments, each a program of 3 components in "
               "body axes (" + PROGRAM + ")", (
    Key("F_e", "program of 3", "external force (besides gravity)", "N", "[0, 0, 0]"),
    Key("T_e", "program of 3", "external moment about p", "N m", "[0, 0, 0]"),
    Key("R", "program of 3", "reactive force of Meshchersky's equation (8): a thrust (not with a burn)", "N",
        "[0, 0, 0]"),
    Key("T_R", "program of 3", "reactive moment about p (11)", "N m", "[0, 0, 0]"),
    Key("R_point", "program of 3", "where R acts, from p: R_point x R is added to T_R, so the line of action "
        "stays where it is when R changes (a dispersed or programmed thrust; not with a burn, whose thrust "
        "acts at its gimbal point)", "m", "[0, 0, 0]"),
), example="""[scenario.slew.inputs]
R = [2000.0, 0.0, 0.0]
T_e = { t = [0.0, 1.0, 4.0, 5.0], value = [[0, 0, 0], [0, 1500, 0], [0, -1500, 0], [0, 0, 0]], interpolation = "hold" }
""")
PARAMETERS = Table("[scenario.NAME.parameters]", "kernel parameters for this scenario, by the kernel's names "
                   "(each a number or a list of its size; a burn sets the mass properties itself)", (
    Key("m_e", "number", "the body's mass", "kg", "body.mass", "1e-6 .. 1e9"),
    Key("rho_pe", "3 numbers", "the body's centre of mass from p", "m", "body.com", "each within 1e9"),
    Key("J_com", "6 numbers", "the body's inertia about its centre of mass: xx, yy, zz, xy, xz, yz", "kg m^2",
        "body.inertia", "a rigid body's (see body.inertia)"),
    Key("m_TANK", "number", "a bob's mass", "kg", "tank.bob_mass", "1e-6 .. 1e9"),
    Key("rho_pd_TANK", "3 numbers", "a suspension point", "m", "tank.suspension", "each within 1e9"),
    Key("c_TANK", "number", "a bob's damping rate c = 2 zeta omega, taken as given (model.damping = true)", "1/s",
        "the tank's damping_ratio at the specific force of each instant",
        "0 .. 1e3"),
    Key("mu", "number", "the gravitational parameter (gravity = central)", "m^3/s^2", "gravity.mu", ">= 0"),
    Key("g", "3 numbers", "uniform gravity (gravity = uniform)", "m/s^2", "gravity.g"),
))
DRIFT = Table("[scenario.NAME.drift]", "drift control of the twice-differentiated rod constraints; a scenario "
              "without this table is projected, an empty one has none", (
    Key("baumgarte", "2 numbers", "gains (alpha, beta): l-ddot rewritten so that each residual c obeys "
        "c'' + 2 alpha c' + beta^2 c = 0", "1/s", "none", ">= 0"),
    Key("project", "boolean", "project onto |r_da| = l, r_da . r-dot_da = l l-dot and the attitude manifold "
        "after every rk4 step, at every output time for dop853 and cvodes", default="false"),
))
BURN = Table("[scenario.NAME.burn]", "a burn: the thrust from the drain rates, and the body's and each bob's "
             "mass properties from the fill level (NASA SP-106's pendulum analog of a cylindrical tank)", (
    Key("exhaust_velocity", "number", "effective exhaust velocity: thrust = v_e x total drain rate", "m/s",
        required=True, limits="> 0"),
    Key("gimbal_point", "3 numbers", "the engine's gimbal point from p, body axes", "m", "[0, 0, 0]"),
    Key("gimbal_deg", "program of 2", "gimbal angles (pitch towards +z, yaw towards +y); " + PROGRAM, "deg",
        "[0, 0]", "within 30"),
    Key("dry_mass", "number", "the dry mass (without any liquid)", "kg", required=True, limits="> 0"),
    Key("dry_com", "3 numbers", "the dry centre of mass from p", "m", required=True),
    Key("dry_inertia", "3x3 numbers", "the dry inertia about its centre of mass", "kg m^2", required=True,
        limits="a rigid body's (see body.inertia)"),
    Key("tank", "table of tank = {...}", "every tank's fill: [scenario.NAME.burn.tank.TANK]", required=True),
))
BURN_TANK = Table("[scenario.NAME.burn.tank.TANK]", "one draining tank (rest_direction [-1, 0, 0]); at t = 0 "
                  "it must reproduce the vehicle's tank entries and body mass to 1 %; with modes = k its "
                  "lateral modes 2..k hang on the vehicle's tanks TANK_mode2, ..., each checked against "
                  "SP-106's mode at t = 0 in the same way (a tank of the vehicle per mode: the kernels "
                  "have one pendulum per mode)", (
    Key("radius", "number", "the cylinder's radius R", "m", required=True, limits="> 0"),
    Key("density", "number", "the liquid's density", "kg/m^3", required=True, limits="> 0"),
    Key("bottom", "number", "the tank bottom's x from p, body axes", "m", required=True),
    Key("fill", "number", "the fill height at t = 0", "m", required=True, limits="> 0"),
    Key("flow", "number", "the drain rate", "kg/s", required=True, limits=">= 0; the fill stays >= 0.1 R"),
    Key("damping_ratio", "number", "a constant slosh damping ratio (model.damping = true)", "",
        "the tank's damping_ratio", "0 .. < 1; not with viscosity"),
    Key("viscosity", "number", "the liquid's kinematic viscosity: SP-106's smooth-wall damping of the first "
        "mode at each fill level (model.damping = true; higher modes keep their tanks' damping_ratio)",
        "m^2/s", "", "> 0; not with damping_ratio"),
    Key("modes", "integer", "lateral slosh modes, each one pendulum (SP-106 ch. 6, xi = 1.841, 5.331, "
        "8.536): mode 1 is the tank TANK, mode n the vehicle's tank TANK_mode<n>", "", "1", "1 .. 3"),
), example="""[scenario.burn.burn.tank.oxidizer]
radius = 1.0
density = 1141.0
bottom = 2.7886114
fill = 1.0
flow = 4.3
viscosity = 1.7e-7
""")
ROD_LENGTH = Table("[scenario.NAME.rod_length]", "constant rod lengths for this scenario (not with a burn)", (
    Key("TANK", "number", "the tank's rod length", "m", "tank.length", "1e-3 .. 1e3"),
), example="""[scenario.slew.rod_length]
oxidizer = 0.55
""")
#: A scenario's tables in the order the reference lists them.
TABLES = (SCENARIO, INITIAL, INPUTS, PROGRAM_TABLE, PARAMETERS, DRIFT, BURN, BURN_TANK, ROD_LENGTH,
          *control_table.TABLES)


class ScenarioError(ConfigError):
    """A scenario problem, one line naming the field."""


@dataclass(frozen=True)
class TankFill:
    """Geometry and drain rate of one flat-bottomed cylindrical tank (NASA SP-106, ch. 6)."""

    radius: float
    density: float
    bottom: float  # body x station of the tank bottom (the liquid settles towards -x)
    fill: float  # initial liquid height
    flow: float  # drain rate, kg/s
    damping_ratio: float | None = None  # of the slosh mode, given (model.damping)
    viscosity: float | None = None  # kinematic, m^2/s: the damping ratio from SP-106 instead
    modes: int = 1  # lateral slosh modes, each one pendulum (fill.pendulums)


@dataclass(frozen=True)
class Burn:
    exhaust_velocity: float
    gimbal_point: tuple[float, float, float]
    gimbal_deg: Program  # (pitch, yaw) of the thrust direction in body axes
    dry_mass: float
    dry_com: tuple[float, float, float]
    dry_inertia: tuple[tuple[float, ...], ...]
    tanks: dict[str, TankFill]


@dataclass(frozen=True)
class Drift:
    baumgarte: tuple[float, float] | None = None  # (alpha, beta), 1/s
    project: bool = False


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration: float
    output_step: float
    integrator: str
    rtol: float
    atol: float
    step: float
    initial: dict
    inputs: dict[str, Program]
    parameters: dict[str, tuple[float, ...]]
    drift: Drift
    burn: Burn | None = None
    sources: dict = field(default_factory=dict)
    rod_length: dict[str, float] = field(default_factory=dict)  # tank -> constant l [m]
    warnings: tuple[str, ...] = ()  # numbers that look like another unit (:func:`plausibility`)
    control: Control | None = None  # closed loop: the sampled-data controller (:mod:`.control`)
    guidance: Guidance | None = None  # a study's programme re-planned at guidance instants (:mod:`.control`)

    @property
    def n_output(self) -> int:
        return int(round(self.duration / self.output_step))

    def breakpoints(self) -> list[float]:
        """Kinks of the input programs inside (0, duration): adaptive integration restarts there."""
        ts: set[float] = set()
        progs = list(self.inputs.values()) + ([self.burn.gimbal_deg] if self.burn else [])
        for prog in progs:
            ts.update(t for t in prog.breakpoints() if 0.0 < t < self.duration)
        return sorted(ts)


def param_sizes(v: Vehicle) -> dict[str, int]:
    """Name -> size of every kernel parameter of vehicle ``v`` (what ``parameters`` may set)."""
    from sloshgen.codegen.model import layouts

    return {e.name: e.size for e in layouts(v)[2].entries}


def _err(fn):
    def wrapped(*a, **k):
        try:
            return fn(*a, **k)
        except ScenarioError:
            raise
        except ConfigError as exc:  # the shared validators raise ConfigError; keep one class
            raise ScenarioError(str(exc)) from None
    return wrapped


def _program(x, where: str, width: int) -> Program:
    if isinstance(x, list):
        return Program((0.0,), (_row(x, where, width),))
    if not isinstance(x, dict):
        raise ScenarioError(f"{where}: expected a list of {width} numbers or a table {{t = [...], "
                            "value = [[...], ...]}")
    PROGRAM_TABLE.check(x, where)
    interp = x.get("interpolation", "linear")
    if interp not in ("linear", "hold"):
        raise ScenarioError(f"{where}.interpolation: expected linear or hold, got {interp!r}")
    ts, vs = x["t"], x["value"]
    if not isinstance(ts, list) or not ts:
        raise ScenarioError(f"{where}.t: expected a non-empty list of times")
    if len(ts) > MAX_KNOTS:
        raise ScenarioError(f"{where}.t: {len(ts)} knots, at most {MAX_KNOTS} per program (each is an "
                            "expression in the generated scenario functions)")
    if not isinstance(vs, list) or len(vs) != len(ts):
        raise ScenarioError(f"{where}.value: expected {len(ts)} rows (one per time), got "
                            f"{len(vs) if isinstance(vs, list) else vs!r}")
    t = tuple(number(a, f"{where}.t[{k}]") for k, a in enumerate(ts))
    for k in range(1, len(t)):
        if t[k] <= t[k - 1]:
            raise ScenarioError(f"{where}.t: times must increase strictly, but t[{k}] = {t[k]} "
                                f"follows t[{k - 1}] = {t[k - 1]}")
    rows = tuple(_row(r, f"{where}.value[{k}]", width) for k, r in enumerate(vs))
    return Program(t, rows, hold=interp == "hold")


def _row(x, where: str, width: int) -> tuple[float, ...]:
    if not isinstance(x, list) or len(x) != width:
        raise ScenarioError(f"{where}: expected a list of {width} numbers, got {x!r}")
    return tuple(number(a, f"{where}[{k}]") for k, a in enumerate(x))


def _tank_table(x, where: str, tanks: list[str], width: int) -> dict[str, tuple[float, ...]]:
    if not isinstance(x, dict):
        raise ScenarioError(f"{where}: expected a table tank name -> list of {width} numbers")
    for k in x:
        if k not in tanks:
            raise ScenarioError(f"{where}.{k}: unknown tank (the vehicle has {', '.join(tanks)})")
    return {k: _row(v, f"{where}.{k}", width) for k, v in x.items()}


@_err
def parse(name: str, data: dict, v: Vehicle, param_sizes: dict[str, int],
          consistency: bool = True) -> Scenario:
    """Validate one ``[scenario.<name>]`` table against the vehicle and its parameter layout.

    ``consistency=False`` skips the check that a burn's fill model reproduces the vehicle's tank
    entries and body mass at t = 0 (a Monte Carlo sample disperses the fill: the fill model then
    defines the vehicle at t = 0; the kernel takes all of those as inputs, so nothing else changes).
    """
    w = f"scenario.{name}"
    SCENARIO.check(data, w)
    duration, output_step, integrator, rtol, atol, step = _grid(data, w)
    initial = _initial(data.get("initial", {}), f"{w}.initial", [t.name for t in v.tanks])
    inp = data.get("inputs", {})
    INPUTS.check(inp, f"{w}.inputs")
    inputs = {k: _program(x, f"{w}.inputs.{k}", 3) for k, x in inp.items()}
    parameters = _parameters(data.get("parameters", {}), f"{w}.parameters", param_sizes)
    drift = _drift(data["drift"], f"{w}.drift") if "drift" in data else DEFAULT_DRIFT
    burn = _burn(data["burn"], f"{w}.burn", v, duration, consistency) if "burn" in data else None
    for k in ("R", "R_point"):
        if burn and k in inputs:
            raise ScenarioError(f"{w}.inputs.{k}: a burn computes the reactive force (at its gimbal point); "
                                "do not give it too")
    if burn:
        clash = sorted(k for k in parameters
                       if k in ("rho_pe", "J_com") or k.startswith(("m_", "rho_pd_"))
                       or (v.damping and k.startswith("c_")))
        if clash:
            raise ScenarioError(f"{w}.parameters.{clash[0]}: set by the burn's fill model")
    rods = data.get("rod_length", {})
    if not isinstance(rods, dict):
        raise ScenarioError(f"{w}.rod_length: expected a table of tank = length [m]")
    keys(rods, f"{w}.rod_length", {tk.name for tk in v.tanks})
    if rods and burn:
        raise ScenarioError(f"{w}.rod_length: set by the burn's fill model")
    rod_length = {k: within(number(val, f"{w}.rod_length.{k}", positive=True), f"{w}.rod_length.{k}",
                            MIN_LENGTH, MAX_LENGTH, "m") for k, val in rods.items()}
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError(f"{w}.description: expected a string")
    if integrator == "rk4":
        progs = list(inputs.items()) + ([("burn.gimbal_deg", burn.gimbal_deg)] if burn else [])
        for key, prog in progs:
            for tk in prog.t if prog.hold else ():
                if abs(tk / step - round(tk / step)) > 1e-9 * max(1.0, tk / step):
                    raise ScenarioError(f"{w}.{'inputs.' if key in inputs else ''}{key}.t: the switch "
                                        f"at {tk} s is not on the RK4 step grid (step {step})")
    ctl = (control_table.parse(data["control"], f"{w}.control", _program, duration, integrator, step,
                               burn is not None, tuple(t.name for t in v.tanks)) if "control" in data else None)
    guid = None
    if "guidance" in data:
        guid = control_table.parse_guidance(data["guidance"], f"{w}.guidance", duration, output_step)
        for k, why in (("inputs", "the study's flight condition is the truth's"), ("burn", "a torque study has none")):
            if k in data:
                raise ScenarioError(f"{w}.{k}: a guided scenario takes no {k} ({why})")
        if integrator != "dop853":
            raise ScenarioError(f"{w}.integrator: a guided scenario integrates with dop853 (its programme's "
                                f"switches lie anywhere), not {integrator}")
    return Scenario(name=name, description=desc, duration=duration, output_step=output_step,
                    integrator=integrator, rtol=rtol, atol=atol, step=step, initial=initial,
                    inputs=inputs, parameters=parameters, drift=drift, burn=burn,
                    rod_length=rod_length, warnings=plausibility(w, initial, burn), control=ctl, guidance=guid)


#: Standard gravity [m/s^2]: an Isp in seconds times it is an exhaust velocity.
G0 = 9.80665


def plausibility(w: str, initial: dict, burn: Burn | None) -> tuple[str, ...]:
    """One line per number that is valid but looks like another unit: the run goes on, the
    lines are shown and listed in summary.json. An exhaust velocity below 1000 m/s (an Isp in
    seconds?), a body rate above 1 rad/s (deg/s?), deflections all between 0.1 and 1 deg
    (radians?)."""
    out = []
    if burn is not None and burn.exhaust_velocity < 1000.0:
        ve = burn.exhaust_velocity
        out.append(f"{w}.burn.exhaust_velocity: {ve:g} m/s is low for a rocket engine; an Isp in seconds? "
                   f"({ve:g} s x g0 = {ve * G0:.0f} m/s)")
    om = initial.get("omega")
    if om is not None and math.hypot(*om) > 1.0:
        r = math.hypot(*om)
        out.append(f"{w}.initial.omega: |omega| = {r:.3g} rad/s ({math.degrees(r):.0f} deg/s) is fast for a "
                   "spacecraft; omega is in rad/s (deg/s given?)")
    defl = [th for th, _ in initial.get("deflection_deg", {}).values()]
    if defl and all(0.1 <= th < 1.0 for th in defl):
        big = max(defl)
        out.append(f"{w}.initial.deflection_deg: every deflection is under 1 deg (largest {big:g} deg); "
                   f"radians given? ({big:g} rad = {math.degrees(big):.0f} deg)")
    return tuple(out)


def _grid(data: dict, w: str) -> tuple[float, float, str, float, float, float]:
    """Duration, output step, integrator, its tolerances and the RK4 step, checked together."""
    duration = number(data["duration"], f"{w}.duration", positive=True)
    output_step = number(data.get("output_step", min(0.01, duration / 100)), f"{w}.output_step",
                       positive=True)
    if output_step > duration:
        raise ScenarioError(f"{w}.output_step: {output_step} exceeds the duration {duration}")
    if abs(duration / output_step - round(duration / output_step)) > 1e-9 * duration / output_step:
        raise ScenarioError(f"{w}.output_step: must divide the duration {duration}")
    integrator = data.get("integrator", "dop853")
    if integrator not in INTEGRATORS:
        raise ScenarioError(f"{w}.integrator: expected one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    rtol = tolerance(data.get("rtol", 1e-10), f"{w}.rtol")
    atol = tolerance(data.get("atol", 1e-10), f"{w}.atol")
    step = number(data.get("step", min(1e-3, output_step)), f"{w}.step", positive=True)
    if step > output_step:
        raise ScenarioError(f"{w}.step: the RK4 step {step} exceeds output_step {output_step}")
    ratio = output_step / step
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ScenarioError(f"{w}.step: must divide output_step {output_step}")
    samples = round(duration / output_step) + 1
    if samples > MAX_OUTPUT_SAMPLES:
        raise ScenarioError(f"{w}.duration: {duration:g} s at output_step {output_step:g} s gives "
                            f"{samples:.3g} output samples, at most {MAX_OUTPUT_SAMPLES:.3g} "
                            "(shorten the run or raise output_step)")
    if integrator == "rk4" and duration / step > MAX_STEPS:
        raise ScenarioError(f"{w}.duration: {duration:g} s at the RK4 step {step:g} s is "
                            f"{duration / step:.3g} steps, at most {MAX_STEPS:.3g}")
    return duration, output_step, integrator, rtol, atol, step


def _initial(ini, w: str, tanks: list[str]) -> dict[str, Any]:
    """The ``initial`` table: position, velocity, 3-2-1 attitude, rates, each tank's deflection."""
    INITIAL.check(ini, w)
    initial: dict[str, Any] = {}
    for k in ("position", "velocity", "attitude_deg", "omega"):
        if k in ini:
            initial[k] = vector(ini[k], f"{w}.{k}")
    if "omega" in initial and math.hypot(*initial["omega"]) > MAX_RATE:
        raise ScenarioError(f"{w}.omega: |omega| = {math.hypot(*initial['omega']):g} rad/s is outside the stated "
                            f"limits (at most {MAX_RATE:g} rad/s)")
    initial["deflection_deg"] = _tank_table(ini.get("deflection_deg", {}), f"{w}.deflection_deg", tanks, 2)
    for tank, (theta, _) in initial["deflection_deg"].items():
        if not 0.0 <= theta < 90.0:
            raise ScenarioError(f"{w}.deflection_deg.{tank}: deflection {theta} deg outside [0, 90)")
    initial["deflection_rate_deg"] = _tank_table(ini.get("deflection_rate_deg", {}),
                                                 f"{w}.deflection_rate_deg", tanks, 1)
    for tank, (rate,) in initial["deflection_rate_deg"].items():
        if abs(math.radians(rate)) > MAX_RATE:
            raise ScenarioError(f"{w}.deflection_rate_deg.{tank}: {rate:g} deg/s is outside the stated limits "
                                f"(at most {math.degrees(MAX_RATE):.0f} deg/s, {MAX_RATE:g} rad/s)")
    return initial


def _parameters(par, w: str, param_sizes: dict[str, int]) -> dict[str, tuple]:
    """Kernel parameter overrides, each of its layout's size."""
    if not isinstance(par, dict):
        raise ScenarioError(f"{w}: expected a table")
    parameters = {}
    for k, x in par.items():
        if k not in param_sizes:
            raise ScenarioError(f"{w}.{k}: not a parameter of this model (one of {', '.join(param_sizes)})")
        n = param_sizes[k]
        vals = [x] if n == 1 and not isinstance(x, list) else x
        parameters[k] = _row(vals, f"{w}.{k}", n)
    _check_masses(parameters, w)
    return parameters


#: Drift control of a scenario that gives no ``drift`` table: projection onto the constraints after
#: every RK4 step (at every output time for an adaptive integrator), no Baumgarte terms. Measured on
#: a 400 s tumbling coast: the rod residual stays at 1e-15 of l^2 for RK4 steps of 0.05-0.25 s, where
#: no control lets it reach 4e-6-2e-3 and Baumgarte (5, 5) alone 2e-6-2e-3 (stiff on coarse steps).
#: An empty ``drift = {}`` asks for none.
DEFAULT_DRIFT = Drift(None, True)


def _drift(dr, w: str) -> Drift:
    """Drift control: Baumgarte gains (alpha, beta) and the projection after each step."""
    DRIFT.check(dr, w)
    baum = None
    if "baumgarte" in dr:
        a, b = _row(dr["baumgarte"], f"{w}.baumgarte", 2)
        if a < 0 or b < 0:
            raise ScenarioError(f"{w}.baumgarte: gains (alpha, beta) must not be negative")
        baum = (a, b)
    project = dr.get("project", False)
    if not isinstance(project, bool):
        raise ScenarioError(f"{w}.project: expected true or false, got {project!r}")
    return Drift(baum, project)


def _check_masses(parameters: dict, where: str) -> None:
    """Kernel parameters where they have a meaning: masses positive and within limits, damping
    rates and mu not negative, inertias those of a rigid body, positions within limits."""
    for k, vals in parameters.items():
        if k == "m_e" or k.startswith("m_"):
            if vals[0] <= 0:
                raise ScenarioError(f"{where}.{k}: a mass must be positive, got {vals[0]}")
            within(vals[0], f"{where}.{k}", MIN_MASS, MAX_MASS, "kg")
        elif k.startswith("c_"):
            if vals[0] < 0:
                raise ScenarioError(f"{where}.{k}: a damping rate must not be negative, got {vals[0]}")
            within(vals[0], f"{where}.{k}", 0.0, MAX_DAMPING, "1/s")
        elif k == "mu":
            if vals[0] < 0:
                raise ScenarioError(f"{where}.mu: the gravitational parameter must not be negative, got {vals[0]}")
        elif k == "J_com":
            j = vals  # (xx, yy, zz, xy, xz, yz), the kernel's layout
            check_inertia(((j[0], j[3], j[4]), (j[3], j[1], j[5]), (j[4], j[5], j[2])), f"{where}.J_com")
        elif k == "rho_pe" or k.startswith("rho_pd_"):
            for i, a in enumerate(vals):
                within(a, f"{where}.{k}[{i}]", -MAX_DISTANCE, MAX_DISTANCE, "m")


def _burn(b, w: str, v: Vehicle, duration: float, consistency: bool = True) -> Burn:
    BURN.check(b, w)
    ve = number(b["exhaust_velocity"], f"{w}.exhaust_velocity", positive=True)
    gp = vector(b.get("gimbal_point", [0.0, 0.0, 0.0]), f"{w}.gimbal_point")
    gimbal = _program(b.get("gimbal_deg", [0.0, 0.0]), f"{w}.gimbal_deg", 2)
    for k, row in enumerate(gimbal.value):
        if any(abs(a) >= 30.0 for a in row):
            raise ScenarioError(f"{w}.gimbal_deg.value[{k}]: gimbal angles must stay within 30 deg")
    dry = number(b["dry_mass"], f"{w}.dry_mass", positive=True)
    com = vector(b["dry_com"], f"{w}.dry_com")
    J = inertia(b["dry_inertia"], f"{w}.dry_inertia")
    tt = b["tank"]
    if not isinstance(tt, dict):
        raise ScenarioError(f"{w}.tank: expected a table per tank")
    names = [t.name for t in v.tanks]
    for k in tt:
        if k not in names:
            raise ScenarioError(f"{w}.tank.{k}: unknown tank (the vehicle has {', '.join(names)})")
    modes = {}
    for k, x in tt.items():
        if not isinstance(x, dict):
            raise ScenarioError(f"{w}.tank.{k}: expected a table")
        n = x.get("modes", 1)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_MODES:
            raise ScenarioError(f"{w}.tank.{k}.modes: expected an integer 1 .. {MAX_MODES}, got {n!r}")
        modes[k] = n
    # the vehicle's tanks that carry the higher modes of a burn tank (fill.mode_tank)
    mode_of = {mode_tank(k, j): (k, j) for k, n in modes.items() for j in range(2, n + 1)}
    for tank, (k, j) in mode_of.items():
        if tank not in names:
            raise ScenarioError(f"{w}.tank.{k}.modes: mode {j} needs the vehicle tank {tank!r} (a [[tank]] "
                                f"entry: its bob, rod and hinge are SP-106's mode {j} at t = 0)")
        if tank in tt:
            raise ScenarioError(f"{w}.tank.{tank}: carries mode {j} of tank {k} (its modes), "
                                "it has no table of its own")
    missing = [k for k in names if k not in tt and k not in mode_of]
    if missing:
        raise ScenarioError(f"{w}.tank.{missing[0]}: missing (every tank drains in a burn)")
    tanks = {}
    for t in v.tanks:
        if t.name in mode_of:
            continue
        tw = f"{w}.tank.{t.name}"
        x = tt[t.name]
        BURN_TANK.check(x, tw)
        damp = {k: number(x[k], f"{tw}.{k}", positive=k == "viscosity", nonneg=k == "damping_ratio")
                for k in ("damping_ratio", "viscosity") if k in x}
        if damp and not v.damping:
            raise ScenarioError(f"{tw}.{next(iter(damp))}: needs model.damping = true (the kernels "
                                "then carry a damping parameter per tank)")
        if len(damp) == 2:
            raise ScenarioError(f"{tw}.viscosity: give damping_ratio or viscosity (SP-106's "
                                "smooth-wall damping from it), not both")
        if damp.get("damping_ratio", 0.0) >= 1.0:
            raise ScenarioError(f"{tw}.damping_ratio: {damp['damping_ratio']} is not below 1 "
                                "(critical damping)")
        tf = TankFill(radius=number(x["radius"], f"{tw}.radius", positive=True),
                      density=number(x["density"], f"{tw}.density", positive=True),
                      bottom=number(x["bottom"], f"{tw}.bottom"),
                      fill=number(x["fill"], f"{tw}.fill", positive=True),
                      flow=number(x["flow"], f"{tw}.flow", nonneg=True), modes=modes[t.name], **damp)
        h_end = tf.fill - tf.flow * duration / (tf.density * math.pi * tf.radius ** 2)
        if h_end < 0.1 * tf.radius:
            raise ScenarioError(f"{tw}.flow: the tank drains to a fill height of {h_end:.3g} m "
                                f"before t = {duration} s (the pendulum analog needs h >= 0.1 R)")
        tanks[t.name] = tf
    by_name = {t.name: t for t in v.tanks}
    for tank, (owner, j) in sorted(fill_pendulums(tanks).items(), key=lambda kv: names.index(kv[0])):
        t, tf, tw = by_name[tank], tanks[owner], f"{w}.tank.{owner}"
        if t.rest_direction != (-1.0, 0.0, 0.0):
            raise ScenarioError(f"{tw}: a draining tank needs rest_direction [-1, 0, 0] (liquid "
                                f"settled by thrust along +x), tank {t.name} has {list(t.rest_direction)}")
        # the vehicle's tank entries describe the same tank (mode) at t = 0: they must agree
        sp = slosh_parameters(tf, tf.fill, j)
        # the entries that set each: the fill (with radius and density) the bob and the rod, the
        # bottom (with the fill) the hinge
        mode = "" if j == 1 else f" (mode {j})"
        first = by_name[owner]  # a higher mode hangs in the same tank: its hinge has the tank's y, z
        for entry, what, have, want in (("fill", "bob_mass", t.bob_mass, sp["m1"]),
                                        ("fill", "length", t.length, sp["l"]),
                                        ("bottom", "suspension x", t.suspension[0], sp["hinge"]),
                                        ("modes", "suspension y", t.suspension[1], first.suspension[1]),
                                        ("modes", "suspension z", t.suspension[2], first.suspension[2])):
            if consistency and abs(have - want) > 0.01 * max(abs(want), t.length):
                raise ScenarioError(f"{tw}.{entry}: gives {what} {want:.4g} at t = 0{mode}, but the vehicle's "
                                    f"tank {t.name} has {have:.4g} (inconsistent by more than 1%; a vehicle of "
                                    "your own: adapt or remove the burn scenarios, docs/mission.md)")
    burn = Burn(ve, gp, gimbal, dry, com, J, tanks)
    from .fill import body_properties

    bp = body_properties(burn, 0.0, {tk.name: tk.suspension[1:] for tk in v.tanks})
    m_body = float(bp["m_e"])
    if m_body <= 0:
        raise ScenarioError(f"{w}.dry_mass: the body mass at t = 0 is {m_body:.5g} kg")
    if consistency and abs(m_body - v.body_mass) > 0.01 * v.body_mass:
        raise ScenarioError(f"{w}.dry_mass: dry mass plus the non-sloshing liquid is {m_body:.5g} kg "
                            f"at t = 0, but body.mass is {v.body_mass:.5g} (inconsistent masses)")
    if consistency:  # the burn's body at t = 0 is [body]: the same centre of mass and inertia to 1 %
        c0 = [float(a) for a in bp["rho_pe"]]
        scale = max(1.0, max(abs(a) for a in v.body_com))
        if max(abs(a - b) for a, b in zip(c0, v.body_com)) > 0.01 * scale:
            raise ScenarioError(f"{w}.dry_com: the dry stage plus the non-sloshing liquid has its centre of mass at "
                                f"[{', '.join(f'{a:.4g}' for a in c0)}] m at t = 0, but body.com is "
                                f"{list(v.body_com)} (inconsistent by more than 1 % of {scale:g} m)")
        jv = [float(a) for a in bp["J_com"]]  # xx, yy, zz, xy, xz, yz
        J = v.body_inertia
        have = [J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2]]
        big = max(abs(a) for a in have)
        k = max(range(6), key=lambda i: abs(jv[i] - have[i]))
        if abs(jv[k] - have[k]) > 0.01 * big:
            entry = ("xx", "yy", "zz", "xy", "xz", "yz")[k]
            raise ScenarioError(f"{w}.dry_inertia: the dry stage plus the non-sloshing liquid has J_{entry} = "
                                f"{jv[k]:.5g} kg m^2 at t = 0, but body.inertia has {have[k]:.5g} (inconsistent by "
                                f"more than 1 % of {big:.5g})")
    return burn
