"""Conditions of flight for linear analysis: ``[condition.<name>]`` tables, validated.

A condition freezes a scenario at one time: the fill model's mass properties, rod lengths and
suspension points, the thrust and the damping at that time, with the drain itself (l-dot, l-ddot,
the suspension point's motion) set to zero. ``sloshgen linearize`` linearises the model there.

    [condition.ignition]
    scenario = "burn"
    time = 0.0
    description = "..."
"""

from __future__ import annotations

from dataclasses import dataclass

from sloshgen.limits import MAX_DISTANCE
from sloshgen.validate import ConfigError, Key, Table, number, vector, within

#: A condition's table, as the reference documents it (sloshgen.validate.Table).
CONDITION = Table("[condition.NAME]", "a condition of flight for `sloshgen linearize --condition NAME` (the "
                  "first is the default): a scenario frozen at one time, the drain itself set to zero", (
    Key("scenario", "string", "the scenario frozen", required=True, limits="a [scenario.NAME]"),
    Key("time", "number", "the time it is frozen at", "s", "0", "0 .. the scenario's duration"),
    Key("description", "string", "a line shown with the results", default='""'),
    Key("position", "3 numbers", "the position of p, inertial axes: where gravity and its gradient are taken",
        "m", "the scenario's initial.position (else the nominal orbit's)", "|r| >= 1 m with central gravity"),
    Key("attitude_deg", "3 numbers", "3-2-1 angles (yaw, pitch, roll) of the body axes: the direction of "
        "gravity and of its gradient in them", "deg", "the scenario's initial.attitude_deg"),
))


class ConditionError(ConfigError):
    """A condition problem, one line naming the field."""


@dataclass(frozen=True)
class Condition:
    name: str
    scenario: str
    time: float
    description: str = ""
    position: tuple[float, float, float] | None = None  # of p, inertial axes [m]; None: the scenario's
    attitude_deg: tuple[float, float, float] | None = None  # 3-2-1 [deg]; None: the scenario's


def parse(name: str, data, scenarios: dict) -> Condition:
    """Validate ``[condition.<name>]`` against the mission's (validated) scenarios."""
    w = f"condition.{name}"
    if not isinstance(data, dict):
        raise ConditionError(f"{w}: expected a table")
    try:
        CONDITION.check(data, w)
        sc = data["scenario"]
        if sc not in scenarios:
            raise ConditionError(f"{w}.scenario: no scenario {sc!r} (the configuration has "
                                 f"{', '.join(scenarios) or 'none'})")
        t = number(data.get("time", 0.0), f"{w}.time", nonneg=True)
        pos = vector(data["position"], f"{w}.position") if "position" in data else None
        att = vector(data["attitude_deg"], f"{w}.attitude_deg") if "attitude_deg" in data else None
    except ConditionError:
        raise
    except ConfigError as exc:
        raise ConditionError(str(exc)) from None
    if t > scenarios[sc].duration:
        raise ConditionError(f"{w}.time: {t} s is after the end of scenario {sc} "
                             f"({scenarios[sc].duration} s)")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ConditionError(f"{w}.description: expected a string")
    if pos is not None:
        for i, c in enumerate(pos):
            within(c, f"{w}.position[{i}]", -MAX_DISTANCE, MAX_DISTANCE, "m")
        if sum(c * c for c in pos) < 1.0:
            raise ConditionError(f"{w}.position: p at the centre of the body (|r| < 1 m): gravity is singular there")
    return Condition(name, sc, t, desc, pos, att)
