"""A scenario's flight controller: the ``[scenario.NAME.control]`` table, validated.

A sampled-data attitude law closes the loop around the vehicle (docs/control.md states each part as
equations, with its discretisation and sample timing):

* every ``1 / rate_hz`` seconds the controller samples the true state: the attitude error e (the
  error rotation from the target attitude, a constant or a program of 3-2-1 angles, to the body's,
  as twice the vector part of its quaternion) and the body rates, to which a sensor adds a bias
  and seeded white noise;
* the measured rates pass a cascade of discrete filters (first-order low-pass, second-order
  notch: biquads by Tustin's rule, prewarped at their frequency);
* a PID law per body axis, u = -(kp e + ki integral(e) + kd omega_f), with the integral clamped
  (anti-windup);
* an actuator: saturation, a rate limit, a first-order lag, after an optional one-sample
  computational delay; the command is held between samples (zero-order hold).

It acts on the external moment T_e (a pure couple: reaction wheels, thrusters) or on a burn's
gimbal (pitch from the law's y axis, yaw from its z axis). Everything here is checked before
anything is built; each refusal is one line naming the field.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sloshgen.limits import MAX_STEPS
from sloshgen.validate import ConfigError, Key, Table, choice, number, vector

from .program import Program

#: What a controller can act on.
ACTS_ON = ("moment", "gimbal")
#: Filter kinds on the measured rates.
FILTERS = ("lowpass", "notch")
#: Filters in one cascade.
MAX_FILTERS = 4
#: Seeds are integers a double holds exactly (theta carries them).
MAX_SEED = 2 ** 53

CONTROL = Table("[scenario.NAME.control]", "a sampled-data attitude controller closing the loop (docs/control.md)", (
    Key("rate_hz", "number", "the sample rate; the command is held between samples", "Hz", required=True,
        limits="> 0; with rk4 its period is a whole number of steps"),
    Key("start_s", "number", "the controller acts from this time on: before it the command is 0 and the integral "
        "rests (the filters run); e.g. a hold after a guided manoeuvre", "s", "0", ">= 0"),
    Key("delay", "integer", "computational delay: 1 applies each command one sample late", "samples", "0", "0 | 1"),
    Key("acts_on", "string", "moment: the external moment T_e, body axes (a pure couple); gimbal: the burn's "
        "gimbal, pitch from the law's y axis, yaw from minus its z axis (an engine behind the centre of mass)",
        default="moment", limits="moment | gimbal (with a burn)"),
    Key("law", "string", "pid: the PID law on the attitude error and the filtered rates; state_feedback: "
        "u = -gain (z - reference) on the linear model's coordinates z (docs/control.md)", default="pid",
        limits="pid | state_feedback"),
    Key("states", "list of strings", "state_feedback: the names of z in order, as `sloshgen linearize` names "
        "them without the velocity: theta_x, theta_y, theta_z, omega_x, omega_y, omega_z, then per tank "
        "TANK_defl_y, TANK_defl_z, TANK_rate_y, TANK_rate_z", default="none (law = pid)",
        limits="exactly those, in that order"),
    Key("gain", "3 lists of numbers", "state_feedback: the gain K, one row per body axis, one column per state",
        "N m (gimbal: deg) per unit of z", default="none (law = pid)", limits="3 rows of len(states)"),
    Key("reference", "list of numbers", "state_feedback: z_ref", "z's", "zeros", "len(states)"),
    Key("target_deg", "program of 3", "the target attitude as 3-2-1 angles (yaw, pitch, roll); a constant or a "
        "program table", "deg", "[0, 0, 0]"),
    Key("kp", "3 numbers", "proportional gain per body axis on the attitude error", "N m/rad (gimbal: deg/rad)",
        "[0, 0, 0]", ">= 0"),
    Key("ki", "3 numbers", "integral gain per body axis", "N m/(rad s) (gimbal: deg/(rad s))", "[0, 0, 0]", ">= 0"),
    Key("kd", "3 numbers", "rate gain per body axis, on the filtered measured rates", "N m s/rad (gimbal: deg s/rad)",
        "[0, 0, 0]", ">= 0"),
    Key("integral_limit", "3 numbers", "the clamp of each axis's error integral (anti-windup)", "rad s",
        "none", "> 0"),
    Key("filter", "list of tables", "filters on the measured rates, applied in order: "
        "[[scenario.NAME.control.filter]]", default="[]", limits=f"at most {MAX_FILTERS}"),
    Key("actuator", "table", "saturation, rate limit and lag: [scenario.NAME.control.actuator]", default="ideal"),
    Key("sensor", "table", "rate bias and noise: [scenario.NAME.control.sensor]", default="perfect"),
), example="""[scenario.hold.control]
rate_hz = 20.0
kp = [3000.0, 14000.0, 14000.0]
kd = [6000.0, 28000.0, 28000.0]
""")
FILTER = Table("[[scenario.NAME.control.filter]]", "one discrete filter on the measured body rates (each axis "
               "alike), Tustin's rule prewarped at hz", (
    Key("type", "string", "lowpass: w / (s + w); notch: (s^2 + 2 depth zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)",
        required=True, limits="lowpass | notch"),
    Key("hz", "number", "the corner (lowpass) or centre (notch) frequency w / (2 pi)", "Hz", required=True,
        limits="> 0, below the Nyquist frequency rate_hz / 2"),
    Key("zeta", "number", "the notch's damping ratio (its width)", "", "0.5", "(0, 10]; notch only"),
    Key("depth", "number", "the notch's gain at its centre", "", "0", "[0, 1); notch only"),
), example="""[[scenario.hold.control.filter]]
type = "notch"
hz = 0.45
zeta = 0.5
""")
ACTUATOR = Table("[scenario.NAME.control.actuator]", "the actuator between the law and the vehicle", (
    Key("max", "3 numbers", "saturation of each axis's command", "N m (gimbal: deg)", "none (gimbal: 30 deg)",
        "> 0 (gimbal: at most 30)"),
    Key("rate_max", "3 numbers", "rate limit of each axis's command (per sample: rate_max / rate_hz)",
        "N m/s (gimbal: deg/s)", "none", "> 0"),
    Key("tau", "number", "first-order lag of the output to the held command, solved exactly between samples",
        "s", "0 (none)", ">= 0"),
), example="""[scenario.hold.control.actuator]
max = [50.0, 50.0, 50.0]
rate_max = [200.0, 200.0, 200.0]
tau = 0.05
""")
SENSOR = Table("[scenario.NAME.control.sensor]", "the rate sensor: what the law measures besides the true rates", (
    Key("rate_bias", "3 numbers", "a constant bias of each axis", "rad/s", "[0, 0, 0]"),
    Key("rate_noise", "3 numbers", "the standard deviation of each axis's white noise, one draw per sample",
        "rad/s", "[0, 0, 0]", ">= 0"),
    Key("seed", "integer", "the noise's seed (the same seed, the same noise, in every engine)", "", "0",
        "0 .. 2^53"),
), example="""[scenario.hold.control.sensor]
rate_noise = [1e-5, 1e-5, 1e-5]
seed = 7
""")
GUIDANCE = Table("[scenario.NAME.guidance]", "piecewise-programmed guidance (the paper's section 1): a torque "
                 "study's optimal programme flown on this scenario's vehicle, re-planned from the true state at "
                 "each guidance instant (docs/control.md)", (
    Key("study", "string", "the [study.NAME] whose optimal programme is flown and re-planned", required=True,
        limits="a torque study without a burn"),
    Key("instants", "list of numbers", "the guidance instants: at each the remaining manoeuvre is re-solved from "
        "the simulated true state over its remaining time, warm-started from the programme in force", "s",
        required=True, limits="increasing, inside (0, duration), on the output grid"),
), example="""[scenario.guided.guidance]
study = "slew"
instants = [4.0, 8.0, 12.0]
""")
TABLES = (CONTROL, FILTER, ACTUATOR, SENSOR, GUIDANCE)


@dataclass(frozen=True)
class Guidance:
    """A validated ``[scenario.NAME.guidance]``: the study and the guidance instants [s]."""

    study: str
    instants: tuple[float, ...]


def parse_guidance(x, w: str, duration: float, output_step: float) -> Guidance:
    """Validate ``[scenario.NAME.guidance]`` (``w`` its path) against the scenario's grid."""
    if not isinstance(x, dict):
        raise ConfigError(f"{w}: expected a table")
    GUIDANCE.check(x, w)
    study = x["study"]
    if not isinstance(study, str) or not study:
        raise ConfigError(f"{w}.study: expected the name of a [study.NAME], got {study!r}")
    ts = x["instants"]
    if not isinstance(ts, list) or not ts:
        raise ConfigError(f"{w}.instants: expected a non-empty list of times [s]")
    out: list[float] = []
    for k, a in enumerate(ts):
        t = number(a, f"{w}.instants[{k}]", positive=True)
        if t >= duration:
            raise ConfigError(f"{w}.instants[{k}]: {t:g} s is not before the end of the run ({duration:g} s)")
        if out and t <= out[-1]:
            raise ConfigError(f"{w}.instants[{k}]: {t:g} s does not follow {out[-1]:g} s")
        if abs(t / output_step - round(t / output_step)) > 1e-9 * max(1.0, t / output_step):
            raise ConfigError(f"{w}.instants[{k}]: {t:g} s is not on the output grid (output_step {output_step:g} s)")
        out.append(t)
    return Guidance(study, tuple(out))


@dataclass(frozen=True)
class Filter:
    kind: str  # lowpass | notch
    hz: float
    zeta: float = 0.5
    depth: float = 0.0


@dataclass(frozen=True)
class Control:
    """A validated ``[scenario.NAME.control]``: every number is read by the engines from theta
    (:func:`sloshgen.dynamics.theta.map_numbers`); ``delay``, ``acts_on``, the filters' kinds and
    whether there is a lag are the scenario shape's."""

    rate_hz: float
    delay: int
    acts_on: str
    target_deg: Program  # 3-2-1 angles
    kp: tuple[float, float, float]
    ki: tuple[float, float, float]
    kd: tuple[float, float, float]
    integral_limit: tuple[float, float, float]
    filters: tuple[Filter, ...]
    max: tuple[float, float, float]
    rate_max: tuple[float, float, float]
    tau: float
    rate_bias: tuple[float, float, float]
    rate_noise: tuple[float, float, float]
    seed: float
    lag: bool  # tau > 0: the shape's (the actuator's output follows exp(-(t - t_k) / tau))
    law: str = "pid"
    states: tuple[str, ...] = ()  # state_feedback: the names of z
    gain: tuple[tuple[float, ...], ...] = ()  # state_feedback: K, 3 rows of len(states)
    reference: tuple[float, ...] = ()  # state_feedback: z_ref
    #: The sample interval's held values, which the engines write into theta at every sample:
    #: the applied command (3), the actuator's output at the sample (3), the sample's time.
    held: tuple[float, ...] = (0.0,) * 7
    start_s: float = 0.0  # the controller acts from this time on

    @property
    def period(self) -> float:
        """The sample period [s]."""
        return 1.0 / self.rate_hz


def feedback_states(tanks) -> tuple[str, ...]:
    """The coordinates z of a state-feedback law: the linear model's states without the velocity of p."""
    names = ["theta_x", "theta_y", "theta_z", "omega_x", "omega_y", "omega_z"]
    for t in tanks:
        names += [f"{t}_defl_y", f"{t}_defl_z", f"{t}_rate_y", f"{t}_rate_z"]
    return tuple(names)


def parse(x, w: str, program: Callable, duration: float, integrator: str, step: float,
          has_burn: bool, tanks: tuple[str, ...] = ()) -> Control:
    """Validate ``[scenario.NAME.control]`` (``w`` its path); ``program(x, where, width)`` parses a
    program table (the scenario's own parser)."""
    if not isinstance(x, dict):
        raise ConfigError(f"{w}: expected a table")
    CONTROL.check(x, w)
    if integrator == "cvodes":
        raise ConfigError(f"{w.rsplit('.', 1)[0]}.integrator: a closed-loop scenario integrates with rk4 or dop853 "
                          "(restarting at every sample), not cvodes")
    rate = number(x["rate_hz"], f"{w}.rate_hz", positive=True)
    if duration * rate > MAX_STEPS:
        raise ConfigError(f"{w}.rate_hz: {rate:g} Hz over {duration:g} s is {duration * rate:.3g} samples, at most "
                          f"{MAX_STEPS:.3g}")
    if integrator == "rk4":
        per = 1.0 / (rate * step)
        if per < 1.0 - 1e-9 or abs(per - round(per)) > 1e-9 * per:
            raise ConfigError(f"{w}.rate_hz: the sample period {1.0 / rate:g} s is not a whole number of RK4 steps "
                              f"(step {step:g} s)")
    start = number(x.get("start_s", 0.0), f"{w}.start_s", nonneg=True)
    delay = x.get("delay", 0)
    if isinstance(delay, bool) or not isinstance(delay, int) or delay not in (0, 1):
        raise ConfigError(f"{w}.delay: expected 0 or 1 (samples), got {delay!r}")
    acts_on = choice(x.get("acts_on", "moment"), f"{w}.acts_on", ACTS_ON)
    if acts_on == "gimbal" and not has_burn:
        raise ConfigError(f"{w}.acts_on: gimbal needs a burn ([scenario.NAME.burn]) to steer")
    target = program(x.get("target_deg", [0.0, 0.0, 0.0]), f"{w}.target_deg", 3)
    law = choice(x.get("law", "pid"), f"{w}.law", ("pid", "state_feedback"))
    states, gain, reference = _feedback(x, w, law, tanks, acts_on)
    gains = {k: vector(x.get(k, [0.0, 0.0, 0.0]), f"{w}.{k}", nonneg=True) for k in ("kp", "ki", "kd")}
    if acts_on == "gimbal":
        for k, g in gains.items():
            if g[0] != 0.0:
                raise ConfigError(f"{w}.{k}[0]: a gimbal has no roll authority; the roll gain must be 0")
    inf = (math.inf, math.inf, math.inf)
    ilim = vector(x["integral_limit"], f"{w}.integral_limit", positive=True) if "integral_limit" in x else inf
    filters = _filters(x.get("filter", []), f"{w}.filter", rate)
    act = x.get("actuator", {})
    if not isinstance(act, dict):
        raise ConfigError(f"{w}.actuator: expected a table")
    ACTUATOR.check(act, f"{w}.actuator")
    mx = vector(act["max"], f"{w}.actuator.max", positive=True) if "max" in act else inf
    if acts_on == "gimbal" and "max" not in act:
        mx = (30.0, 30.0, 30.0)
    if acts_on == "gimbal" and any(a > 30.0 for a in mx):
        raise ConfigError(f"{w}.actuator.max: a gimbal command stays within 30 deg")
    rmax = vector(act["rate_max"], f"{w}.actuator.rate_max", positive=True) if "rate_max" in act else inf
    tau = number(act.get("tau", 0.0), f"{w}.actuator.tau", nonneg=True)
    sen = x.get("sensor", {})
    if not isinstance(sen, dict):
        raise ConfigError(f"{w}.sensor: expected a table")
    SENSOR.check(sen, f"{w}.sensor")
    bias = vector(sen.get("rate_bias", [0.0, 0.0, 0.0]), f"{w}.sensor.rate_bias")
    noise = vector(sen.get("rate_noise", [0.0, 0.0, 0.0]), f"{w}.sensor.rate_noise", nonneg=True)
    seed = sen.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{w}.sensor.seed: expected an integer in 0 .. 2^53, got {seed!r}")
    return Control(rate, delay, acts_on, target, gains["kp"], gains["ki"], gains["kd"], ilim, filters, mx, rmax,
                   tau, bias, noise, float(seed), tau > 0.0, law=law, states=states, gain=gain, reference=reference,
                   start_s=start)


def _feedback(x: dict, w: str, law: str, tanks: tuple[str, ...], acts_on: str):
    """A state-feedback law's states, gain and reference, checked against the vehicle's tanks."""
    if law == "pid":
        for k in ("states", "gain", "reference"):
            if k in x:
                raise ConfigError(f"{w}.{k}: only a state_feedback law takes {k} (law = \"pid\")")
        return (), (), ()
    for k in ("kp", "ki", "kd", "integral_limit"):
        if k in x:
            raise ConfigError(f"{w}.{k}: a state_feedback law has no {k} (its gain is `gain`)")
    want = feedback_states(tanks)
    got = x.get("states")
    if got is None:
        raise ConfigError(f"{w}.states: missing (a state_feedback law names its coordinates: {', '.join(want)})")
    if not isinstance(got, list):
        raise ConfigError(f"{w}.states: expected the list {', '.join(want)}")
    for j in range(max(len(got), len(want))):
        have, need = (got[j] if j < len(got) else None), (want[j] if j < len(want) else None)
        if have != need:
            what = (f"expected {need!r}, got {have!r}" if have is not None and need is not None
                    else f"missing {need!r}" if need is not None else f"{have!r} is one too many")
            raise ConfigError(f"{w}.states[{j}]: {what} (the linear model's coordinates without the velocity, "
                              f"{len(want)} in all)")
    K = x.get("gain")
    if not isinstance(K, list) or len(K) != 3:
        raise ConfigError(f"{w}.gain: expected 3 rows (body axes x, y, z) of {len(want)} numbers")
    rows = []
    for i, row in enumerate(K):
        if not isinstance(row, list) or len(row) != len(want):
            raise ConfigError(f"{w}.gain[{i}]: expected {len(want)} numbers (one per state), got {row!r}")
        rows.append(tuple(number(a, f"{w}.gain[{i}][{k}]") for k, a in enumerate(row)))
    if acts_on == "gimbal" and any(a != 0.0 for a in rows[0]):
        raise ConfigError(f"{w}.gain[0]: a gimbal has no roll authority; the roll row must be 0")
    ref = x.get("reference", [0.0] * len(want))
    if not isinstance(ref, list) or len(ref) != len(want):
        raise ConfigError(f"{w}.reference: expected {len(want)} numbers (one per state)")
    return want, tuple(rows), tuple(number(a, f"{w}.reference[{k}]") for k, a in enumerate(ref))


def _filters(x, w: str, rate: float) -> tuple[Filter, ...]:
    if not isinstance(x, list):
        raise ConfigError(f"{w}: expected a list of tables [[...filter]]")
    if len(x) > MAX_FILTERS:
        raise ConfigError(f"{w}: {len(x)} filters, at most {MAX_FILTERS}")
    out = []
    for k, f in enumerate(x):
        where = f"{w}[{k}]"
        if not isinstance(f, dict):
            raise ConfigError(f"{where}: expected a table {{type = ..., hz = ...}}")
        FILTER.check(f, where)
        kind = choice(f["type"], f"{where}.type", FILTERS)
        hz = number(f["hz"], f"{where}.hz", positive=True)
        if hz >= rate / 2:
            raise ConfigError(f"{where}.hz: {hz:g} Hz is not below the Nyquist frequency {rate / 2:g} Hz")
        if kind == "lowpass":
            for extra in ("zeta", "depth"):
                if extra in f:
                    raise ConfigError(f"{where}.{extra}: a lowpass filter has no {extra}")
            out.append(Filter(kind, hz))
            continue
        zeta = number(f.get("zeta", 0.5), f"{where}.zeta", positive=True)
        if zeta > 10.0:
            raise ConfigError(f"{where}.zeta: {zeta:g} is outside (0, 10]")
        depth = number(f.get("depth", 0.0), f"{where}.depth", nonneg=True)
        if depth >= 1.0:
            raise ConfigError(f"{where}.depth: {depth:g} is not below 1 (a notch attenuates)")
        out.append(Filter(kind, hz, zeta, depth))
    return tuple(out)
