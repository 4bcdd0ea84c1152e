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

from sloshgen.validate import ConfigError, Key, Table, number

#: A condition's table, as the reference documents it (sloshgen.validate.Table).
CONDITION = Table("[condition.NAME]", "a condition of flight for `sloshgen linearize --condition NAME` (the "
                  "first is the default): a scenario frozen at one time, the drain itself set to zero", (
    Key("scenario", "string", "the scenario frozen", required=True, limits="a [scenario.NAME]"),
    Key("time", "number", "the time it is frozen at", "s", "0", "0 .. the scenario's duration"),
    Key("description", "string", "a line shown with the results", default='""'),
))


class ConditionError(ConfigError):
    """A condition problem, one line naming the field."""


@dataclass(frozen=True)
class Condition:
    name: str
    scenario: str
    time: float
    description: str = ""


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
    return Condition(name, sc, t, desc)
