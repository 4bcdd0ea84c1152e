"""Optimal-control studies of a mission: the built-in ``slew`` and ``switch`` and their
``[study.<name>]`` overrides, validated (the engine that solves them is :mod:`sloshgen.ocp`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from sloshgen.validate import ConfigError, keys, number


@dataclass(frozen=True)
class Study:
    """An optimal-control study: the manoeuvre, its control and bounds, the transcription grid."""

    name: str
    description: str
    control: str  # "torque": T_e about body y [N m]; "gimbal": thrust pitch angle [deg]
    bound: float
    rate_bound: float | None  # gimbal rate limit [deg/s]
    angle_deg: float  # commanded pitch change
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


SLEW = Study(
    name="slew", description="60 deg pitch slew under a 2 kN settling thrust with 1.5 kN m of "
    "torque: minimum time plus effort, ending at rest with the propellant at rest",
    control="torque", bound=1500.0, rate_bound=None, angle_deg=60.0, intervals=30, substeps=2,
    free_time=True, horizon=30.0, start=0.0, effort_weight=0.1, slosh_deg=0.1,
    slosh_rate_deg=0.1, terminal="hard", coast_after=20.0,
    base={"duration": 1.0, "inputs": {"R": [2000.0, 0.0, 0.0]}, "parameters": {"mu": 0.0}},
)

SWITCH = Study(
    name="switch", description="thrust-direction program switch during the burn: a 10 deg pitch "
    "change by gimballing (|delta| <= 2 deg, 4 deg/s) in 8 s, minimising the slosh left at the end "
    "and the terminal attitude and rate error",
    control="gimbal", bound=2.0, rate_bound=4.0, angle_deg=10.0, intervals=32, substeps=2,
    free_time=False, horizon=8.0, start=10.0, effort_weight=1e-3, slosh_deg=0.1,
    slosh_rate_deg=0.1, terminal="soft", coast_after=15.0, base={},
)

STUDIES = {"slew": SLEW, "switch": SWITCH}


def study_from_config(name: str, data: dict) -> Study:
    """The built-in study, with overrides from a ``[study.<name>]`` table of the configuration
    (``data``: the mission file's tables)."""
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
    allowed = {"bound", "rate_bound", "angle_deg", "intervals", "substeps", "horizon",
               "effort_weight", "slosh_deg", "slosh_rate_deg", "coast_after"}
    keys(table, where, allowed)
    kw: dict[str, float] = {}
    for k, val in table.items():
        if k in ("intervals", "substeps"):
            if isinstance(val, bool) or not isinstance(val, int) or not 1 <= val <= 400:
                raise ConfigError(f"{where}.{k}: expected an integer in 1..400, got {val!r}")
            kw[k] = val
        elif k == "angle_deg":
            kw[k] = number(val, f"{where}.{k}")
            if not 0 < abs(kw[k]) < 180:
                raise ConfigError(f"{where}.angle_deg: expected 0 < |angle| < 180, got {val}")
        else:
            kw[k] = number(val, f"{where}.{k}", positive=k != "coast_after", nonneg=True)
    return replace(st, **kw)  # type: ignore[arg-type]  # keys checked against Study's fields above
