"""The mission layer: a vehicle and what happens to it, from one TOML file, validated once.

A mission file holds the vehicle's tables (``[model]``, ``[gravity]``, ``[body]``, ``[[tank]]``,
``[codegen]``: :mod:`sloshgen.codegen.config`, which knows nothing else) and the mission's own:
``[scenario.<name>]`` (:mod:`.scenario`, with the fill model of :mod:`.fill`), ``[study.<name>]``
overrides of the optimal-control studies (:mod:`.studies`) and ``[montecarlo]`` dispersions
(:mod:`.dispersions`). :func:`load` validates all of it into a :class:`Mission` before any
command computes anything; the engines (simulation, optimal control, Monte Carlo) take the typed
objects and never read TOML.

The built-in mission is the built-in vehicle (``codegen/vehicles/upper_stage.toml``) with the
scenarios, studies and dispersions of ``sloshgen/mission/upper_stage.toml``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

from sloshgen import validate
from sloshgen.codegen import config
from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import default_values
from sloshgen.escape import shown
from sloshgen.validate import keys

from . import conditions, dispersions, studies, tanks
from .dispersions import MonteCarloStudy
from .scenario import Scenario, ScenarioError, param_sizes, parse

BUILTIN_MISSION = Path(__file__).parent / "upper_stage.toml"
MISSION_TABLES = ("scenario", "study", "montecarlo", "condition")


def builtin_text() -> str:
    """The built-in mission as one file's text: the vehicle's tables, then the mission's."""
    return (config.DEFAULT_CONFIG.read_text(encoding="utf-8") + "\n"
            + BUILTIN_MISSION.read_text(encoding="utf-8"))


@dataclass(frozen=True)
class Mission:
    """A validated mission: the vehicle, its scenarios (raw tables kept for overrides and
    dispersions), the ``[study.*]`` overrides and the ``[montecarlo]`` table."""

    vehicle: Vehicle
    scenarios: dict[str, Scenario]
    tables: dict  # the mission tables as read (validated): scenario, study, montecarlo
    source: str

    @property
    def default_scenario(self) -> str:
        """The first scenario of the file: what ``simulate`` runs without ``--scenario``."""
        if not self.scenarios:
            raise ScenarioError("scenario: the configuration defines no [scenario.<name>] table")
        return next(iter(self.scenarios))

    def scenario_table(self, name: str) -> dict:
        """A copy of the raw ``[scenario.<name>]`` table (what overrides and dispersions edit)."""
        return copy.deepcopy(self.tables.get("scenario", {})[name])

    def scenario(self, name: str | None = None, **overrides) -> Scenario:
        """Scenario ``name`` (default: the first), with command-line ``overrides`` (duration,
        integrator, ...) applied and validated; a refusal names the option beside the field."""
        name = name or self.default_scenario
        if name not in self.scenarios:
            raise ScenarioError(f"--scenario: no scenario {shown(name)} (the configuration has "
                                f"{', '.join(self.scenarios) or 'none'})")
        given = {k: val for k, val in overrides.items() if val is not None}
        if not given:
            return self.scenarios[name]
        raw = dict(self.scenario_table(name), **given)
        try:
            return parse(name, raw, self.vehicle, param_sizes(self.vehicle))
        except ScenarioError as exc:
            for k in given:
                if str(exc).startswith(f"scenario.{name}.{k}:"):
                    raise ScenarioError(f"{exc} (from --{k})") from None
            raise

    def study(self, name: str) -> studies.Study:
        """The optimal-control study ``name`` with this mission's ``[study.<name>]`` overrides."""
        return studies.study_from_config(name, self.tables, default_values(self.vehicle), _gravity(self.vehicle))

    def condition(self, name: str | None = None) -> conditions.Condition:
        """The condition of flight ``name`` (default: the first) for ``sloshgen linearize``."""
        table = self.tables.get("condition", {})
        if not table:
            raise conditions.ConditionError("condition: the configuration defines no "
                                            "[condition.<name>] table")
        name = name or next(iter(table))
        if name not in table:
            raise conditions.ConditionError(f"--condition: no condition {shown(name)} (the configuration "
                                            f"has {', '.join(table)})")
        return conditions.parse(name, table[name], self.scenarios)

    def dispersions(self) -> MonteCarloStudy:
        """The ``[montecarlo]`` study (refused in one line when the file has none)."""
        return dispersions.parse(self.tables, self.tables.get("scenario", {}), default_values(self.vehicle))

    def nominal_table(self, study: MonteCarloStudy) -> dict:
        """The raw scenario table a Monte Carlo study disperses: its scenario, its overrides."""
        return dispersions.filled_base(dict(self.scenario_table(study.scenario), **study.overrides), study.targets,
                                       default_values(self.vehicle))

    def with_frame(self, frame: str | None) -> Mission:
        """The mission with the vehicle's equations in ``frame`` (``--frame``), revalidated."""
        if frame is None or frame == self.vehicle.frame:
            return self
        return _validated(config.with_overrides(self.vehicle, frame=frame), self.tables, self.source)


def _gravity(v: Vehicle) -> tuple[str, set[str]]:
    """The vehicle's gravity model and its kernel parameters: what a study's gravity switch needs."""
    return v.gravity, set(param_sizes(v))


def _validated(v: Vehicle, tables: dict, source: str) -> Mission:
    raw = tables.get("scenario", {})
    if not isinstance(raw, dict) or any(not isinstance(t, dict) for t in raw.values()):
        raise ScenarioError("scenario: expected tables [scenario.<name>]")
    for name in raw:  # every name checked against the one rule before any is echoed or used
        validate.name(name, "scenario")
    sizes = param_sizes(v)
    scenarios = {name: parse(name, dict(table), v, sizes) for name, table in raw.items()}
    named = tables.get("study", {})
    keys(named, "study", set(studies.STUDIES))
    for name in named:
        studies.study_from_config(name, tables, default_values(v), _gravity(v))
    m = Mission(v, scenarios, tables, source)
    named = tables.get("condition", {})
    if not isinstance(named, dict):
        raise conditions.ConditionError("condition: expected tables [condition.<name>]")
    for name in named:
        validate.name(name, "condition")
    for name, table in named.items():
        conditions.parse(name, table, scenarios)
    if "montecarlo" in tables:
        st = m.dispersions()
        parse(st.scenario, m.nominal_table(st), v, sizes)  # the nominal run must be valid
    return m


def load(path: str | Path | None = None) -> Mission:
    """Read and validate a mission file; ``None`` gives the built-in mission."""
    if path is None:
        data = {**config.read_toml(config.DEFAULT_CONFIG), **config.read_toml(BUILTIN_MISSION)}
        source = "built-in default"
    else:
        data = config.read_toml(path)
        source = Path(path).name
    tables = {k: val for k, val in data.items() if k in MISSION_TABLES}
    return _validated(_vehicle(data, source), tables, source)


def read_tables(path: str | Path | None = None) -> dict:
    """The tables of a mission (or vehicle) file as read; ``None``: the built-in vehicle's."""
    return config.read_toml(config.DEFAULT_CONFIG if path is None else path)


def tank_report(path: str | Path | None = None) -> tanks.TankReport:
    """``sloshgen tanks``: each tank of the file at ``path`` (default: the built-in vehicle) as the
    model sees it, and the body (:func:`sloshgen.mission.tanks.report`)."""
    return tanks.report(read_tables(path), vehicle_of(path))


def vehicle_of(path: str | Path | None = None) -> Vehicle:
    """Only the vehicle of a mission (or vehicle) file: what ``generate`` needs."""
    if path is None:
        return config.load()
    return _vehicle(config.read_toml(path), Path(path).name)


def _vehicle(data: dict, source: str) -> Vehicle:
    """The vehicle of a mission file's tables; a table neither layer knows is refused."""
    keys(data, "config", set(config.VEHICLE_TABLES) | set(MISSION_TABLES))
    data, _ = tanks.converted(data)
    return config.parse({k: val for k, val in data.items() if k in config.VEHICLE_TABLES}, source)


__all__ = ["Mission", "load", "vehicle_of", "builtin_text", "BUILTIN_MISSION"]
