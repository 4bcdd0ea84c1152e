"""The FMU's rules as data: the FMI calling sequences it follows and the checks of its parameters.

**Calling sequences.** :data:`CALLABLE` lists, per FMI version and function, the states of the
standard's state machine a call is allowed in (FMI 2.0 sections 3.2.3 and 4.2.4, FMI 3.0 section
2.3 with 3.2 and 4.2). The interfaces' templates turn each entry into a mask and guard every
function with it: a call out of order returns an error with a log line naming the function and
the state. This FMU's states: ``instantiated``, ``initialization``, ``event`` and ``continuous``
(Model Exchange), ``step`` (Co-Simulation: FMI 2's stepComplete, FMI 3's Step Mode),
``terminated`` and ``error`` (after any call that returned an error: only getting values,
reset and free remain). It offers no configuration mode, no FMU state and no event mode in
Co-Simulation.

**Parameters.** :func:`checks` makes, from the scenario's numbers (theta), one record per rule the
mission file applies to them (``sloshgen/validate.py``, ``sloshgen/mission/scenario.py``, with
the limits of ``sloshgen/limits.py``): ranges of masses, positions, damping rates and rod lengths,
strictly increasing knot times, rigid-body inertias (symmetric, within limits, positive definite,
the triangle inequality). The core checks them all when initialisation ends; a test holds the C
verdicts to the mission file's on the same numbers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from sloshgen.escape import c_string
from sloshgen.limits import MAX_DAMPING, MAX_DISTANCE, MAX_INERTIA, MAX_LENGTH, MAX_MASS, MIN_LENGTH, MIN_MASS

STATES = ("instantiated", "initialization", "event", "continuous", "step", "terminated", "error")
_ALL = frozenset(STATES)
_GET = frozenset({"initialization", "event", "continuous", "step", "terminated", "error"})
_SET = frozenset({"instantiated", "initialization", "event", "continuous", "step"})
_MODEL = frozenset({"initialization", "event", "continuous", "terminated", "error"})

#: version -> function -> the states it may be called in
CALLABLE: dict[str, dict[str, frozenset[str]]] = {
    "2": {
        "fmi2SetDebugLogging": _ALL, "fmi2Reset": _ALL,
        "fmi2SetupExperiment": frozenset({"instantiated"}),
        "fmi2EnterInitializationMode": frozenset({"instantiated"}),
        "fmi2ExitInitializationMode": frozenset({"initialization"}),
        "fmi2Terminate": frozenset({"event", "continuous", "step"}),
        "fmi2GetReal": _GET, "fmi2GetInteger": _GET, "fmi2GetBoolean": _GET, "fmi2GetString": _GET,
        "fmi2SetReal": _SET, "fmi2SetInteger": _SET - {"continuous"}, "fmi2SetBoolean": _SET - {"continuous"},
        "fmi2SetString": _SET - {"continuous"},
        "fmi2EnterEventMode": frozenset({"event", "continuous"}),
        "fmi2NewDiscreteStates": frozenset({"event"}),
        "fmi2EnterContinuousTimeMode": frozenset({"event"}),
        "fmi2CompletedIntegratorStep": frozenset({"continuous"}),
        "fmi2SetTime": frozenset({"event", "continuous"}),
        "fmi2SetContinuousStates": frozenset({"continuous"}),
        "fmi2GetDerivatives": frozenset({"event", "continuous", "terminated", "error"}),
        "fmi2GetEventIndicators": _MODEL, "fmi2GetContinuousStates": _MODEL,
        "fmi2GetNominalsOfContinuousStates": frozenset({"instantiated", "event", "continuous", "terminated", "error"}),
        "fmi2DoStep": frozenset({"step"}),
        "fmi2GetStatus": frozenset({"step", "terminated"}), "fmi2GetRealStatus": frozenset({"step", "terminated"}),
        "fmi2GetIntegerStatus": frozenset({"step", "terminated"}),
        "fmi2GetBooleanStatus": frozenset({"step", "terminated"}),
        "fmi2GetStringStatus": frozenset({"step", "terminated"}),
    },
    "3": {
        "fmi3SetDebugLogging": _ALL, "fmi3Reset": _ALL,
        "fmi3EnterInitializationMode": frozenset({"instantiated"}),
        "fmi3ExitInitializationMode": frozenset({"initialization"}),
        "fmi3EnterEventMode": frozenset({"continuous"}),
        "fmi3Terminate": frozenset({"event", "continuous", "step"}),
        "fmi3GetFloat64": _GET, "fmi3SetFloat64": _SET,
        "fmi3UpdateDiscreteStates": frozenset({"event"}),
        "fmi3EnterContinuousTimeMode": frozenset({"event"}),
        "fmi3CompletedIntegratorStep": frozenset({"continuous"}),
        "fmi3SetTime": frozenset({"event", "continuous"}),
        "fmi3SetContinuousStates": frozenset({"continuous"}),
        "fmi3GetContinuousStateDerivatives": _MODEL, "fmi3GetEventIndicators": _MODEL,
        "fmi3GetContinuousStates": _MODEL, "fmi3GetNominalsOfContinuousStates": _MODEL,
        "fmi3GetNumberOfEventIndicators": _ALL, "fmi3GetNumberOfContinuousStates": _ALL,
        "fmi3EnterStepMode": frozenset(),  # only from Co-Simulation's event mode, which this FMU does not offer
        "fmi3DoStep": frozenset({"step"}),
    },
}


def state_enum() -> list[dict]:
    """The states as C enumerators (one bit each) with their names, for the core's template."""
    return [{"name": f"S_{s.upper()}", "bit": 1 << k, "label": s} for k, s in enumerate(STATES)]


def masks(version: str) -> list[dict]:
    """``ALLOWED_<function>`` masks of one version's interface, in a stable order."""
    return [{"function": f, "mask": " | ".join(f"S_{s.upper()}" for s in STATES if s in allowed) or "0"}
            for f, allowed in sorted(CALLABLE[version].items())]


# ---------------------------------------------------------------------------------------------
# The parameters' rules
# ---------------------------------------------------------------------------------------------

KINDS = ("CK_RANGE", "CK_INCREASING", "CK_INERTIA33", "CK_INERTIA6")


@dataclass(frozen=True)
class Check:
    """One rule on theta entries ``first`` .. ``first + n - 1`` (the field ``what``)."""

    kind: str
    first: int
    n: int
    what: str
    lo: float = 0.0
    hi: float = 0.0


# (pattern on a theta name's field, lo, hi): the ranges the mission file states (limits.py)
_RANGES = (
    (r"burn\.dry_mass|parameters\.m_[A-Za-z0-9_]+", MIN_MASS, MAX_MASS),
    (r"burn\.dry_com|burn\.gimbal_point|parameters\.rho_pe|parameters\.rho_pd_[A-Za-z0-9_]+",
     -MAX_DISTANCE, MAX_DISTANCE),
    (r"parameters\.c_[A-Za-z0-9_]+", 0.0, MAX_DAMPING),
    (r"rod_length\.[A-Za-z0-9_]+", MIN_LENGTH, MAX_LENGTH),
)


def _groups(names: list[str]) -> dict[str, list[int]]:
    """Theta indices by field: ``burn.dry_inertia[1][2]`` and ``parameters.J_com[4]`` belong to
    ``burn.dry_inertia`` and ``parameters.J_com``, ``burn.gimbal_deg.t[3]`` to ``burn.gimbal_deg.t``."""
    out: dict[str, list[int]] = {}
    for k, n in enumerate(names):
        out.setdefault(re.sub(r"(\[\d+\])+$", "", n), []).append(k)
    return out


def checks(names: list[str]) -> list[Check]:
    """The parameter rules of a scenario whose numbers are named ``names`` (theta's order)."""
    out = []
    for field, idx in _groups(names).items():
        if idx != list(range(idx[0], idx[0] + len(idx))):
            raise RuntimeError(f"theta entries of {field} are not contiguous")  # the layout's invariant
        first, n = idx[0], len(idx)
        if field.endswith(".t") and n >= 2:
            out.append(Check("CK_INCREASING", first, n, field))
        elif field.endswith("dry_inertia") and n == 9:
            out.append(Check("CK_INERTIA33", first, n, field, hi=MAX_INERTIA))
        elif field == "parameters.J_com" and n == 6:
            out.append(Check("CK_INERTIA6", first, n, field, hi=MAX_INERTIA))
        else:
            for pattern, lo, hi in _RANGES:
                if re.fullmatch(pattern, field):
                    out.append(Check("CK_RANGE", first, n, field, lo, hi))
                    break
    return out


def c_records(cs: list[Check]) -> str:
    """The records as a C initialiser list (at least one element: C needs one)."""
    rows = [f"{{ {c.kind}, {c.first}, {c.n}, {c.lo!r}, {c.hi!r}, {c_string(c.what)} }}" for c in cs]
    return ", ".join(rows) or '{ CK_RANGE, 0, 0, 0.0, 0.0, "" }'
