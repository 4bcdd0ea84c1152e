"""The validators every configuration table goes through, and their one error class.

Each check names the field (``tank[1].length``, ``scenario.burn.duration``) and the problem in one
line. They are shared by the vehicle (``sloshgen.codegen.config``) and the mission layer
(scenarios, studies, dispersions), so every table is refused in the same words.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import InputError
from .escape import shown
from .limits import MAX_INERTIA, MAX_NAME

C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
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


def number(x, where: str, positive=False, nonneg=False) -> float:
    """A finite number (optionally positive or non-negative); booleans are not numbers."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {shown(x)}")
    try:
        x = float(x)
    except OverflowError:  # an integer literal beyond the float range
        raise ConfigError(f"{where}: must be finite, got an integer of {len(str(abs(x)))} digits") from None
    if not math.isfinite(x):
        raise ConfigError(f"{where}: must be finite, got {x}")
    if positive and x <= 0:
        raise ConfigError(f"{where}: must be positive, got {x}")
    if nonneg and x < 0:
        raise ConfigError(f"{where}: must not be negative, got {x}")
    return x


def within(x: float, where: str, lo: float, hi: float, unit: str) -> float:
    """``x`` in [lo, hi] (the stated limits of a physical magnitude, :mod:`sloshgen.limits`)."""
    if not lo <= x <= hi:
        side = f"at least {lo:g} {unit}" if x < lo else f"at most {hi:g} {unit}"
        raise ConfigError(f"{where}: {x:g} {unit} is outside the stated limits ({side})")
    return x


def tolerance(x, where: str) -> float:
    """An integrator tolerance: a number in (0, 1)."""
    x = number(x, where)
    if not 0.0 < x < 1.0:
        raise ConfigError(f"{where}: a tolerance must be in (0, 1), got {x:g}")
    return x


def vector(x, where: str, positive=False, nonneg=False) -> tuple[float, float, float]:
    """A list of three finite numbers (each optionally positive or non-negative, as :func:`number`)."""
    if not isinstance(x, list) or len(x) != 3:
        raise ConfigError(f"{where}: expected a list of 3 numbers, got {shown(x)}")
    a, b, c = (number(v, f"{where}[{k}]", positive=positive, nonneg=nonneg) for k, v in enumerate(x))
    return a, b, c


def choice(x, where: str, options) -> str:
    """One of ``options``."""
    if x not in options:
        raise ConfigError(f"{where}: expected one of {', '.join(options)}, got {shown(x)}")
    return x


#: The one rule for a name from a mission file (scenario, condition, study, model, tank): ASCII
#: letters, digits, underscore and hyphen, starting with a letter or underscore, at most
#: limits.MAX_NAME characters. Names that become C identifiers (model, tank) take no hyphen.
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")
NAME_RULE = (f"letters, digits, underscore and hyphen, starting with a letter or underscore, at most "
             f"{MAX_NAME} characters")


def name(x, where: str) -> str:
    """A mission name (:data:`NAME`): it is echoed in messages, becomes part of output
    directory names and appears in comments of generated files (each through its escaping
    function, :mod:`sloshgen.escape`)."""
    if not isinstance(x, str):
        raise ConfigError(f"{where}: expected a name, got {type(x).__name__}")
    if len(x) > MAX_NAME or not NAME.fullmatch(x):
        raise ConfigError(f"{where}: {shown(x)} is not a usable name ({NAME_RULE})")
    return x


def identifier(x, where: str) -> str:
    """A name that becomes C identifiers and file names: not a keyword, not CasADi's prefix."""
    if not isinstance(x, str) or not C_IDENT.fullmatch(x):
        raise ConfigError(f"{where}: {shown(x)} is not a usable C identifier "
                          "(letters, digits, underscore; not starting with a digit)")
    if len(x) > MAX_NAME:
        raise ConfigError(f"{where}: {shown(x)} is {len(x)} characters long, at most {MAX_NAME}")
    if x.lower() in C_KEYWORDS:
        raise ConfigError(f"{where}: {x!r} is a C keyword")
    if x.lower().startswith(RESERVED_PREFIXES):
        raise ConfigError(f"{where}: {x!r} is reserved (CasADi's generated C uses the prefix "
                          f"'casadi')")
    return x


def keys(table: dict, where: str, allowed: set[str], required: frozenset[str] | set[str] = frozenset()) -> None:
    """``table`` is a table with no key outside ``allowed`` and every key of ``required``."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        import difflib

        near = difflib.get_close_matches(str(unknown[0]), sorted(allowed), n=1, cutoff=0.75)
        key = str(unknown[0])
        key = key if NAME.fullmatch(key) and len(key) <= MAX_NAME else shown(key)
        raise ConfigError(f"{where}.{key}: unknown key" + (f" (did you mean {near[0]}?)" if near else ""))
    missing = sorted(set(required) - set(table))
    if missing:
        raise ConfigError(f"{where}.{missing[0]}: missing")


def inertia(x, where: str) -> tuple[tuple[float, ...], ...]:
    """A symmetric positive definite 3x3 matrix given as a list of rows."""
    if not isinstance(x, list) or len(x) != 3 or any(not isinstance(r, list) or len(r) != 3 for r in x):
        raise ConfigError(f"{where}: expected a 3x3 list of lists")
    J = tuple(tuple(number(v, f"{where}[{i}][{j}]") for j, v in enumerate(r)) for i, r in enumerate(x))
    check_inertia(J, where)
    return J


def check_inertia(J, where: str) -> None:
    """An inertia matrix (about a centre of mass) a rigid body can have: symmetric, entries within
    limits.MAX_INERTIA, positive definite, and its principal moments obeying the triangle
    inequality (each at most the sum of the other two: a body's mass is where it is)."""
    big = max(abs(v) for r in J for v in r)
    if big > MAX_INERTIA:
        raise ConfigError(f"{where}: an entry of {big:g} kg m^2 is outside the stated limits (at most "
                          f"{MAX_INERTIA:g} kg m^2)")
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
    import numpy as np

    a, b, c = sorted(np.linalg.eigvalsh(np.array(J, dtype=float)))
    if c > (a + b) * (1 + 1e-9):
        raise ConfigError(f"{where}: principal moments {a:.6g}, {b:.6g}, {c:.6g} kg m^2 violate the triangle "
                          f"inequality ({c:.6g} > {a:.6g} + {b:.6g}): no rigid body has them")


# ----------------------------------------------------------------------------------------------
# The tables a configuration holds, as data: the validators take their key sets from these, and
# the reference page (docs/mission.md) and `sloshgen init`'s template are rendered from them, so
# what is accepted and what is documented cannot drift apart.
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Key:
    """One key of a configuration table: its TOML ``kind``, ``unit``, ``default`` (empty when it
    is ``required``), ``limits`` and ``meaning``, as the reference states them."""

    name: str
    kind: str
    meaning: str
    unit: str = ""
    default: str = ""
    limits: str = ""
    required: bool = False


@dataclass(frozen=True)
class Table:
    """A configuration table: its TOML header (``[model]``, ``[[tank]]``, ``[scenario.NAME]``), what
    it is, and its keys."""

    header: str
    meaning: str
    keys: tuple[Key, ...]
    example: str = ""  # TOML, where the built-in mission has no instance of the table

    def names(self) -> set[str]:
        return {k.name for k in self.keys}

    def required(self) -> set[str]:
        return {k.name for k in self.keys if k.required}

    def check(self, table, where: str, extra: frozenset[str] = frozenset()) -> None:
        """:func:`keys` with this table's key sets (``extra``: keys another table documents)."""
        keys(table, where, self.names() | set(extra), self.required())
