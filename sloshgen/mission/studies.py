"""Optimal-control studies of a mission: the built-in ``slew``, ``slew_robust`` and ``switch``
and their ``[study.<name>]`` overrides, validated (the engine that solves them is
:mod:`sloshgen.ocp`).

Path bound on slosh: ``slosh_max_deg`` (default 5 deg) bounds every pendulum's deflection from
its rest direction at every RK4 step of the transcription. The pendulum analog is a linear,
small-amplitude model of a tank's first lateral mode (Abramson, NASA SP-106, 1966, ch. 4): it
holds while the free-surface wave stays small against the tank radius R. On the built-in tanks
the wall wave grows by about 0.015 R per degree of deflection (the unbounded slew's 13.8 and
17.9 deg came with waves of 0.20 and 0.26 R), so 5 deg is a wave of about 0.07 R.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from sloshgen.limits import MAX_DISTANCE, MAX_FORCE
from sloshgen.validate import ConfigError, Key, Table, choice, keys, number, vector, within

from .dispersions import Dispersion, copy_table, filled_base, parse_dispersions


@dataclass(frozen=True)
class Study:
    """An optimal-control study: the manoeuvre, its control and bounds, the transcription grid."""

    name: str
    description: str
    control: str  # "torque": T_e in body axes [N m] (``axes``); "gimbal": thrust pitch angle [deg]
    # the actuator's: from the mission file (required; the built-in mission states its stage's)
    bound: float | tuple[float, float, float] | None  # one for every axis, or per body axis x, y, z
    rate_bound: float | tuple[float, float, float] | None  # control rate limit [N m/s or deg/s]
    angle_deg: float  # the rotation's angle about ``axis``
    intervals: int
    substeps: int
    free_time: bool
    horizon: float  # fixed horizon, or upper bound on the free time [s]
    start: float  # where on the scenario's timeline the manoeuvre starts [s]
    effort_weight: float
    slosh_deg: float  # terminal deflection tolerance (hard) or scale (soft)
    slosh_rate_deg: float
    terminal: str  # "hard": slosh at rest as constraints; "soft": slosh energy minimised
    coast_after: float  # replay on past the manoeuvre [s]
    base: dict = field(default_factory=dict)  # raw scenario table: the vehicle's flight condition
    slosh_max_deg: float = 5.0  # path bound: every deflection at every RK4 step [deg]
    # robust studies: the ensemble is the nominal plus, per dispersion, the vehicle with that
    # entry offset by -+ ensemble_sigma standard deviations (uniform: its low and high ends);
    # every member must end within the terminal bounds (pointing, rate, slosh) at once
    dispersions: tuple[Dispersion, ...] = ()
    ensemble_sigma: float = 3.0
    pointing_deg: float = 0.1  # terminal attitude error bound of a robust study [deg]
    pointing_rate_deg: float = 0.05  # terminal rate bound of a robust study [deg/s]
    mc_runs: int = 200  # Monte Carlo check of a robust study: runs over the full dispersions
    # "shooting": multiple shooting on RK4 intervals; "radau": Radau IIA collocation of degree
    # ``degree`` on the same grid (sloshgen/ocp/collocation.py), warm-started from the shooting optimum
    transcription: str = "shooting"
    degree: int = 3
    hessian: str = "limited-memory"  # or "exact" (radau: the compiled second derivatives)
    # the torque's axes: "y" (pitch only), "xyz" (the full torque) or "auto" (ocp.setup: "y" for a
    # pitch rotation of a vehicle symmetric about its pitch plane, else "xyz")
    axes: str = "auto"
    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)  # the rotation's axis, body axes at the start
    quaternion: tuple[float, float, float, float] | None = None  # or the target attitude (w, x, y, z)
    # the flight condition of a torque study: the force that settles the propellant [N, body axes]
    # (required), its point of application [m from p, body axes] (None: the vehicle's centre of mass
    # at the start, no moment) and whether gravity acts ("off": free fall, the gradient left out)
    settling_force: tuple[float, float, float] | None = None
    settling_point: tuple[float, float, float] | None = None
    gravity: str = "off"
    max_solve_s: float = 600.0  # IPOPT's wall-clock limit per solve [s]: a stalled solve answers in bounded time
    # not a mission key: the certificate's mesh refinement (sloshgen/ocp/certificate.py), per control
    # interval the factor its RK4 substeps are multiplied by (empty: every interval ``substeps``)
    refinement: tuple[int, ...] = ()

    @property
    def robust(self) -> bool:
        return bool(self.dispersions)

    @property
    def control_axes(self) -> tuple[int, ...]:
        """The body axes the control acts about: one (y) for a gimbal or ``axes = "y"``, else x, y, z."""
        return (1,) if self.control == "gimbal" or self.axes == "y" else (0, 1, 2)

    def _per_axis(self, b) -> tuple[float, ...]:
        if isinstance(b, tuple):
            return tuple(b[i] for i in self.control_axes)
        return (float(b),) * len(self.control_axes)

    @property
    def interval_substeps(self) -> tuple[int, ...]:
        """The RK4 substeps of each control interval: ``substeps`` times its :attr:`refinement`."""
        f = self.refinement or (1,) * self.intervals
        assert len(f) == self.intervals
        return tuple(self.substeps * a for a in f)

    @property
    def control_bounds(self) -> tuple[float, ...]:
        """Each control component's bound (the normalised controls w are in [-1, 1])."""
        return self._per_axis(self.bound)

    @property
    def control_rate_bounds(self) -> tuple[float, ...] | None:
        return None if self.rate_bound is None else self._per_axis(self.rate_bound)

    @property
    def target(self) -> tuple[float, float, float, float]:
        """The target attitude relative to the start, a unit quaternion (w, x, y, z): ``quaternion``,
        or the rotation of ``angle_deg`` about ``axis``."""
        if self.quaternion is not None:
            return self.quaternion
        h = math.radians(self.angle_deg) / 2
        x, y, z = (math.sin(h) * a for a in self.axis)
        return math.cos(h), x, y, z

    @property
    def rotation(self) -> tuple[tuple[float, float, float], float]:
        """The target as (unit axis, angle in rad, 0 .. pi)."""
        if self.quaternion is None:
            sign = 1.0 if self.angle_deg >= 0 else -1.0
            return tuple(sign * a for a in self.axis), math.radians(abs(self.angle_deg))  # type: ignore[return-value]
        w, *v = self.target
        s = math.sqrt(sum(a * a for a in v))
        if s == 0.0:
            return (0.0, 1.0, 0.0), 0.0
        sign = 1.0 if w >= 0 else -1.0  # q and -q are one attitude: the shorter way round
        return tuple(sign * a / s for a in v), 2 * math.atan2(s, abs(w))  # type: ignore[return-value]


SLEW = Study(
    name="slew", description="", control="torque", bound=None, rate_bound=None, angle_deg=60.0, intervals=30,
    substeps=2, free_time=True, horizon=30.0, start=0.0, effort_weight=0.1, slosh_deg=0.1,
    slosh_rate_deg=0.1, terminal="hard", coast_after=20.0, base={"duration": 1.0},
)

SWITCH = Study(
    name="switch", description="", control="gimbal", bound=None, rate_bound=None, angle_deg=10.0, intervals=32,
    substeps=2, free_time=False, horizon=8.0, start=10.0, effort_weight=1e-3, slosh_deg=0.1,
    slosh_rate_deg=0.1, terminal="soft", coast_after=15.0, base={},
)

#: The dispersed vehicles of the robust slew of the built-in vehicle: thrust, rod lengths (the fill
#: level), the fuel bob's mass and the dry body's centre of mass; each target's nominal is the
#: vehicle's default value. Another vehicle's come from its own numbers (:func:`default_dispersions`).
ROBUST_DISPERSIONS = (
    Dispersion("inputs.R[0]", "normal", sigma=50.0),  # settling thrust, N (2.5 %)
    Dispersion("rod_length.oxidizer", "normal", sigma=0.015),  # m (2.6 %)
    Dispersion("rod_length.fuel", "normal", sigma=0.012),  # m (2.7 %)
    Dispersion("parameters.m_fuel[0]", "normal", sigma=15.0),  # kg
    Dispersion("parameters.rho_pe[0]", "normal", sigma=0.02),  # m
)

SLEW_ROBUST = replace(
    SLEW, name="slew_robust", slosh_deg=0.5, slosh_rate_deg=0.5, dispersions=ROBUST_DISPERSIONS,
    terminal="bounds", pointing_deg=1.0, pointing_rate_deg=0.05)
# Why 1 deg of pointing: one open-loop torque programme cannot bring vehicles of different
# inertia to the same attitude (the angle is the torque's double integral over J); the bob mass
# and centre-of-mass dispersions spread J_yy by about 1 %, 0.6 deg of the 60 deg. The rate can be
# held tight (zero net impulse stops every member), and the slosh is what the programme shapes.


def describe(st: Study) -> str:
    """The study in one line, from its own numbers."""
    def amount(b, unit):
        return (f"{b:g} {unit}" if not isinstance(b, tuple) else
                "(" + ", ".join(f"{c:g}" for c in b) + f") {unit}")
    axis, angle = st.rotation
    turn = (f"{math.degrees(angle):.4g} deg about [{', '.join(f'{c:.3g}' for c in axis)}]")
    if st.control == "gimbal":
        return (f"thrust-direction program switch during the burn: a {st.angle_deg:g} deg pitch change by "
                f"gimballing (|delta| <= {amount(st.bound, 'deg')}, its rate at most {amount(st.rate_bound, 'deg/s')}) "
                f"in {st.horizon:g} s, minimising the "
                "slosh left at the end and the terminal attitude and rate error")
    f = st.settling_force or (0.0, 0.0, 0.0)
    force = math.sqrt(sum(c * c for c in f))
    settle = (f"under a {force:g} N settling force" if force > 0 else "without a settling force")
    text = (f"{turn} slew {settle}, gravity {st.gravity}, with {amount(st.bound, 'N m')} of torque "
            f"(its rate at most {amount(st.rate_bound, 'N m/s')}): minimum time plus effort, ")
    if st.robust:
        n = len(st.dispersions)
        return text + (f"such that every member of an ensemble of {1 + 2 * n} vehicles (the nominal, and each of "
                       f"{n} dispersions alone at -{st.ensemble_sigma:g} and +{st.ensemble_sigma:g} sigma) "
                       f"ends within {st.pointing_deg:g} deg and "
                       f"{st.pointing_rate_deg:g} deg/s of the target with slosh below {st.slosh_deg:g} deg "
                       f"and {st.slosh_rate_deg:g} deg/s")
    return text + f"ending at rest with the propellant at rest, slosh within {st.slosh_max_deg:g} deg throughout"


# A study's table, as the reference documents it (sloshgen.validate.Table): the keys that override
# the built-in study of that name; the last five only for a robust study (slew_robust).
STUDY_TABLE = Table("[study.NAME]", "overrides of a built-in optimal-control study (`sloshgen optimize NAME`: "
                    "slew, slew_robust, switch)", (
    Key("bound", "number or list of 3", "the actuator's bound: the torque's about each body axis (one for all, "
        "or x, y, z) or the gimbal's pitch (switch)", "N m | deg", required=True, limits="> 0"),
    Key("rate_bound", "number or list of 3", "the actuator's rate bound (one for all axes, or x, y, z), between "
        "intervals and from and to rest", "N m/s | deg/s", required=True, limits="> 0"),
    Key("settling_force", "list of 3", "the force that settles the propellant during the manoeuvre, body axes "
        "(torque studies): the bobs' restoring force and damping come from it; slew_robust takes [study.slew]'s "
        "bound, rate_bound and settling_force where it gives none", "N", required=True,
        limits="[0, 0, 0] for none (the slosh then has no restoring force)"),
    Key("settling_point", "list of 3", "where the settling force acts, from p in body axes (torque studies)", "m",
        "the vehicle's centre of mass at the start (no moment)", "each within 1e9"),
    Key("gravity", "string", "the vehicle's gravity during the manoeuvre: off (free fall, the gradient left out) "
        "or on (the vehicle's gravity model at its nominal orbit; torque studies)", "", "off", "off | on"),
    Key("axes", "string", "the torque's axes: pitch only, the full torque, or auto: y for a pitch rotation of a "
        "vehicle symmetric about its x-z plane, else xyz (torque studies)", "", "auto", "auto | y | xyz"),
    Key("angle_deg", "number", "the rotation to reach, about `axis`", "deg", "60 | 10", "0 < |angle| < 180"),
    Key("axis", "list of 3", "the rotation's axis, body axes at the start (normalised)", "", "[0, 1, 0]",
        "not zero"),
    Key("quaternion", "list of 4", "the target attitude relative to the start (w, x, y, z; normalised), "
        "instead of `axis` and `angle_deg`", "", "-", "not zero, not the identity"),
    Key("intervals", "integer", "control intervals of the transcription", "", "30 | 32", "1 .. 400"),
    Key("substeps", "integer", "RK4 steps per shooting interval", "", "2", "1 .. 400"),
    Key("horizon", "number", "the horizon (fixed time) or its upper bound (free time)", "s", "30 | 8", "> 0"),
    Key("effort_weight", "number", "weight of the control effort in the cost", "", "0.1 | 0.001", ">= 0"),
    Key("slosh_deg", "number", "terminal bound (or weight scale) of each deflection: hard, on each component of "
        "the bob's lateral offset / l (so the angle within 1.41 times it); bounds, on the angle", "deg", "0.1",
        "> 0"),
    Key("slosh_rate_deg", "number", "terminal bound (or weight scale) of each deflection rate, as slosh_deg",
        "deg/s", "0.1", "> 0"),
    Key("coast_after", "number", "the replay's coast after the manoeuvre", "s", "20 | 15", ">= 0"),
    Key("slosh_max_deg", "number", "the path bound on every deflection, at every RK4 step", "deg", "5",
        "0 .. < 90"),
    Key("transcription", "string", "multiple shooting, or Radau IIA collocation (a nominal study)", "",
        "shooting", "shooting | radau"),
    Key("degree", "integer", "the collocation degree", "", "3", "1 .. 9"),
    Key("hessian", "string", "L-BFGS, or the exact Hessian from compiled second derivatives (radau)", "",
        "limited-memory", "limited-memory | exact"),
    Key("dispersion", "list of tables", "the ensemble's dispersions, as [[montecarlo.dispersion]] (robust)", "",
        "the built-in vehicle's: thrust, rod lengths, the fuel bob's mass, the centre of mass; another "
        "vehicle's from its own numbers: thrust 2.5 %, each rod length and bob mass 2.6 %, the centre of "
        "mass 0.02 m"),
    Key("ensemble_sigma", "number", "members at -k and +k standard deviations (robust)", "", "3", "> 0"),
    Key("pointing_deg", "number", "every member's terminal attitude error bound (robust)", "deg", "1", "> 0"),
    Key("pointing_rate_deg", "number", "every member's terminal rate bound (robust)", "deg/s", "0.05", "> 0"),
    Key("mc_runs", "integer", "dispersed replays of the Monte Carlo check (robust)", "", "200", "1 .. 100000"),
    Key("max_solve_s", "number", "IPOPT's wall-clock limit per solve (its best feasible iterate is written, as "
        "feasible, where it stops there)", "s", "600", "> 0"),
), example="""[study.slew]
angle_deg = 45.0
intervals = 40
transcription = "radau"
""")
ROBUST_ONLY = {"dispersion", "ensemble_sigma", "pointing_deg", "pointing_rate_deg", "mc_runs"}
TORQUE_ONLY = {"settling_force", "settling_point", "gravity", "axes"}


STUDIES = {"slew": SLEW, "slew_robust": SLEW_ROBUST, "switch": SWITCH}
TRANSCRIPTIONS = ("shooting", "radau")
HESSIANS = ("limited-memory", "exact")


def study_from_config(name: str, data: dict, defaults: dict, gravity: tuple[str, set[str]]) -> Study:
    """The built-in study, with overrides from a ``[study.<name>]`` table of the configuration
    (``data``: the mission file's tables); ``defaults`` (the vehicle's default values) fill the
    entries a robust study disperses (:func:`filled_base`) and place the settling force;
    ``gravity`` is the vehicle's gravity model and its kernel parameters (what ``gravity = "off"``
    sets to zero)."""
    if name not in STUDIES:
        raise ConfigError(f"study: unknown study {name!r} (one of {', '.join(STUDIES)})")
    st = STUDIES[name]
    if name == "switch":
        sc = data.get("scenario", {}).get("switch")
        if not isinstance(sc, dict) or "burn" not in sc:
            raise ConfigError("study.switch: needs the configuration's [scenario.switch] burn")
        burn = {k: val for k, val in sc["burn"].items() if k != "gimbal_deg"}
        st = replace(st, base={"duration": 1.0, "burn": burn})
    studies = data.get("study", {})
    keys(studies, "study", set(STUDIES))
    table = studies.get(name, {})
    where = f"study.{name}"
    keys(table, where, STUDY_TABLE.names() - (set() if st.robust else ROBUST_ONLY)
         - (set() if st.control == "torque" else TORQUE_ONLY - {"axes"}))
    # the actuator and the flight condition are the vehicle's: no built-in number stands in; the
    # robust slew flies the slew's vehicle, so it takes [study.slew]'s where it gives none
    needed = ("bound", "rate_bound") + (("settling_force",) if st.control == "torque" else ())
    if st.robust:
        table = {**{k: studies["slew"][k] for k in needed if k in studies.get("slew", {})}, **table}
    kw: dict = {}
    for k, val in table.items():
        if k in ("transcription", "hessian"):
            choices = TRANSCRIPTIONS if k == "transcription" else HESSIANS
            if val not in choices:
                raise ConfigError(f"{where}.{k}: expected one of {', '.join(choices)}, got {val!r}")
            kw[k] = val
        elif k in ("intervals", "substeps", "mc_runs", "degree"):
            top = {"mc_runs": 100000, "degree": 9}.get(k, 400)
            if isinstance(val, bool) or not isinstance(val, int) or not 1 <= val <= top:
                raise ConfigError(f"{where}.{k}: expected an integer in 1..{top}, got {val!r}")
            kw[k] = val
        elif k == "dispersion":
            kw[k] = val  # checked against the filled base table below
        elif k in ("bound", "rate_bound"):
            kw[k] = _bound(val, f"{where}.{k}", st.control)
        elif k == "axes":
            if st.control != "torque":
                raise ConfigError(f"{where}.axes: only a torque study has axes (this one gimbals the thrust)")
            kw[k] = choice(val, f"{where}.axes", ("auto", "y", "xyz"))
        elif k == "axis":
            a = vector(val, f"{where}.axis")
            n = math.sqrt(sum(c * c for c in a))
            if n < 1e-12:
                raise ConfigError(f"{where}.axis: expected a non-zero vector, got {val!r}")
            kw[k] = tuple(c / n for c in a)
        elif k == "quaternion":
            kw[k] = _quaternion(val, f"{where}.quaternion")
        elif k in ("settling_force", "settling_point"):
            kw[k] = vector(val, f"{where}.{k}")
            for i, c in enumerate(kw[k]):
                within(c, f"{where}.{k}[{i}]", -(MAX_FORCE if k == "settling_force" else MAX_DISTANCE),
                       MAX_FORCE if k == "settling_force" else MAX_DISTANCE, "N" if k == "settling_force" else "m")
        elif k == "gravity":
            kw[k] = choice(val, f"{where}.gravity", ("off", "on"))
        elif k == "slosh_max_deg":
            kw[k] = number(val, f"{where}.{k}", positive=True)
            if kw[k] >= 90:
                raise ConfigError(f"{where}.slosh_max_deg: expected a deflection below 90 deg, got {val}")
        elif k == "angle_deg":
            kw[k] = number(val, f"{where}.{k}")
            if not 0 < abs(kw[k]) < 180:
                raise ConfigError(f"{where}.angle_deg: expected 0 < |angle| < 180, got {val}")
        else:
            kw[k] = number(val, f"{where}.{k}", positive=k != "coast_after", nonneg=True)
    items = kw.pop("dispersion", None)
    for k in needed:
        if k not in kw:
            what = {"bound": "the actuator's bound (N m about each axis, or the gimbal's deg)",
                    "rate_bound": "the actuator's rate bound (N m/s, or deg/s)",
                    "settling_force": "the force settling the propellant, N in body axes ([0, 0, 0] for none)"}[k]
            raise ConfigError(f"{where}.{k}: required for this vehicle: {what}")
    if "quaternion" in kw and ({"angle_deg", "axis"} & set(kw)):
        raise ConfigError(f"{where}.quaternion: give the target as a quaternion or as axis and angle_deg, not both")
    st = replace(st, **kw)
    if st.control == "torque":
        st = replace(st, base=flight_condition(st, defaults, gravity, where))
    if st.hessian == "exact" and st.transcription != "radau":
        raise ConfigError(f"{where}.hessian: \"exact\" needs transcription = \"radau\" (the compiled "
                          "shooting intervals carry first derivatives only)")
    if st.transcription == "radau" and st.robust:
        raise ConfigError(f"{where}.transcription: \"radau\" is for a nominal study (a robust study "
                          "solves its ensemble by shooting)")
    if st.robust:
        if st.control != "torque":
            raise ConfigError(f"{where}: a robust study needs torque control")
        if items is None:
            items = [asdict(d) for d in default_dispersions(st, defaults)]
        if not isinstance(items, list) or not items:
            raise ConfigError(f"{where}.dispersion: expected a non-empty list of tables")
        targets = [d.get("target") for d in items if isinstance(d, dict)]
        base = filled_base(st.base, [t for t in targets if isinstance(t, str)], defaults)
        st = replace(st, base=base, dispersions=parse_dispersions(items, f"{where}.dispersion", base))
    return replace(st, description=describe(st))


def flight_condition(st: Study, defaults: dict, gravity: tuple[str, set[str]], where: str) -> dict:
    """A torque study's base scenario table from its flight condition: the settling force as the
    reactive force R acting at ``R_point`` (``settling_point``, by default the vehicle's centre of
    mass with the bobs hanging: no moment), so that a dispersion of its magnitude keeps its line of
    action (a moment fixed at the nominal force's, T_R = point x R, turned a dispersed member of a
    vehicle whose centre of mass is off the force's axis), and gravity off (mu or g zero) or on."""
    base = copy_table(st.base)
    F = list(st.settling_force or (0.0, 0.0, 0.0))
    point = st.settling_point
    if point is None:
        point = centre_of_mass(defaults)
    inputs = base.setdefault("inputs", {})
    inputs["R"] = F
    if any(point):  # at its point: a dispersed settling force keeps its line of action
        inputs["R_point"] = list(point)
    if st.gravity == "off" and gravity[0] != "none":
        key = "mu" if gravity[0] == "central" else "g"
        if key not in gravity[1]:
            raise ConfigError(f"{where}.gravity: \"off\" needs the kernel parameter {key} (remove gravity.{key} "
                              "from codegen.bake), or give gravity = \"on\"")
        base.setdefault("parameters", {})[key] = 0.0 if key == "mu" else [0.0, 0.0, 0.0]
    return base


def centre_of_mass(defaults: dict) -> tuple[float, float, float]:
    """The vehicle's centre of mass from p (body axes) with the bobs hanging at their rest
    positions, from its default values (:func:`sloshgen.codegen.model.default_values`)."""
    p, x = defaults["p"], defaults["x"]
    tanks = [k[2:] for k in defaults["u"] if k.startswith("l_")]
    m_e = p["m_e"][0]
    total = m_e + sum(p[f"m_{t}"][0] for t in tanks)
    first = [m_e * c for c in p["rho_pe"]]
    for t in tanks:
        first = [a + p[f"m_{t}"][0] * b for a, b in zip(first, x[f"r_{t}"])]
    return tuple(a / total for a in first)


def _bound(val, where: str, control: str) -> float | tuple[float, float, float]:
    """A control bound: one positive number, or (torque) one per body axis x, y, z."""
    if isinstance(val, list):
        if control != "torque":
            raise ConfigError(f"{where}: the gimbal has one axis: expected a number, got {val!r}")
        a = vector(val, where)
        for i, c in enumerate(a):
            number(c, f"{where}[{i}]", positive=True)
        return a
    return number(val, where, positive=True)


def _quaternion(val, where: str) -> tuple[float, float, float, float]:
    """A target attitude: four numbers (w, x, y, z), normalised; not the identity."""
    if not isinstance(val, list) or len(val) != 4:
        raise ConfigError(f"{where}: expected a list of 4 numbers (w, x, y, z), got {val!r}")
    q = [number(c, f"{where}[{i}]") for i, c in enumerate(val)]
    n = math.sqrt(sum(c * c for c in q))
    if n < 1e-12:
        raise ConfigError(f"{where}: expected a non-zero quaternion, got {val!r}")
    q = [c / n for c in q]
    if math.sqrt(sum(c * c for c in q[1:])) < 1e-9:
        raise ConfigError(f"{where}: {val!r} is no rotation (the identity): nothing to slew")
    return q[0], q[1], q[2], q[3]


def default_dispersions(st: Study, defaults: dict) -> tuple[Dispersion, ...]:
    """The ensemble of a robust study that gives no ``dispersion`` list, for the vehicle of
    ``defaults`` (:func:`sloshgen.codegen.model.default_values`): the built-in study's list where
    the vehicle has the built-in tanks; for any other vehicle the same kinds of uncertainty from its
    own numbers: the settling thrust (2.5 %), each tank's rod length and bob mass (2.6 %) and the
    centre of mass along the axis (0.02 m)."""
    tanks = [k[2:] for k in defaults["u"] if k.startswith("l_")]
    named = {d.target.split(".")[1].split("[")[0].removeprefix("m_") for d in st.dispersions
             if d.target.startswith(("rod_length.", "parameters.m_"))}
    if named == set(tanks):
        return st.dispersions
    thrust = float(st.base.get("inputs", {}).get("R", [0.0])[0]) if isinstance(st.base.get("inputs", {}).get("R"),
                                                                             list) else 0.0
    out = [Dispersion("inputs.R[0]", "normal", sigma=0.025 * abs(thrust))] if thrust else []
    for t in tanks:
        out.append(Dispersion(f"rod_length.{t}", "normal", sigma=0.026 * float(defaults["u"][f"l_{t}"][0])))
    for t in tanks:
        if f"m_{t}" in defaults["p"]:
            out.append(Dispersion(f"parameters.m_{t}[0]", "normal", sigma=0.026 * float(defaults["p"][f"m_{t}"][0])))
    if "rho_pe" in defaults["p"]:
        out.append(Dispersion("parameters.rho_pe[0]", "normal", sigma=0.02))
    return tuple(out)
