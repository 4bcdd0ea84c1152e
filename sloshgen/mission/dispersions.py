"""Dispersions of a mission: the ``[montecarlo]`` table, validated, and the sampling of each run.

The ``[montecarlo]`` table of a configuration names the scenario, per-run integrator settings and
the dispersions. Each dispersion perturbs one entry of the raw scenario table, addressed by a
dotted path with indices (``burn.tank.oxidizer.fill``, ``initial.omega[1]``,
``burn.gimbal_deg.value[1][0]``), by an offset drawn from ``normal`` (``sigma``), ``uniform``
(``low``, ``high``) or ``truncnormal`` (``sigma``, ``low``, ``high``: bounds on the offset, so they
must bracket the nominal, offset 0). A ``[[montecarlo.group]]`` draws correlated normal offsets
(``targets``, ``sigma``, ``correlation``), e.g. a dry mass and its inertia. Each perturbed scenario
is validated like any other; a sample that fails validation, or a run whose integration fails, is
recorded with its error.

Reproducibility: run ``i``'s offsets come from ``numpy.random.default_rng([seed, i])`` alone, so
they do not depend on the number of runs, the batching or the workers.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from sloshgen.validate import ConfigError, Key, Table, number

DISTRIBUTIONS = ("normal", "uniform", "truncnormal")
_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*|\[\d+\])*$")


class MonteCarloError(ConfigError):
    pass


@dataclass(frozen=True)
class Dispersion:
    target: str
    distribution: str
    sigma: float = 0.0
    low: float = 0.0
    high: float = 0.0


@dataclass(frozen=True)
class Group:
    targets: tuple[str, ...]
    sigma: tuple[float, ...]
    cholesky: tuple[tuple[float, ...], ...]


# The Monte Carlo tables, as the reference documents them (sloshgen.validate.Table).
MONTECARLO = Table("[montecarlo]", "a dispersion study of one scenario (`sloshgen montecarlo`): per-run "
                   "integrator settings override the scenario's", (
    Key("scenario", "string", "the scenario dispersed", required=True, limits="a [scenario.NAME]"),
    Key("batch", "integer", "runs per task (one engine call)", "", "20", "1 .. 100000"),
    Key("duration", "number", "overrides the scenario's", "s"),
    Key("integrator", "string", "overrides the scenario's", "", "", "dop853 | rk4 | cvodes"),
    Key("step", "number", "overrides the scenario's", "s"),
    Key("output_step", "number", "overrides the scenario's", "s"),
    Key("rtol", "number", "overrides the scenario's", "", "", "(0, 1)"),
    Key("atol", "number", "overrides the scenario's", "", "", "(0, 1)"),
    Key("dispersion", "list of tables", "independent dispersions: [[montecarlo.dispersion]]", "", "[]"),
    Key("group", "list of tables", "correlated dispersions: [[montecarlo.group]]", "", "[]"),
))
DISPERSION = Table("[[montecarlo.dispersion]]", "one dispersed entry: an offset added to a number of the "
                   "scenario table", (
    Key("target", "string", "the entry, as a dotted path with indices (burn.tank.oxidizer.fill, "
        "initial.omega[1], burn.gimbal_deg.t[2])", required=True, limits="a number the scenario sets"),
    Key("distribution", "string", "the offset's distribution", required=True,
        limits="normal | uniform | truncnormal"),
    Key("sigma", "number", "standard deviation (normal, truncnormal)", "target's", "", ">= 0"),
    Key("low", "number", "lower end of the offset (uniform, truncnormal)", "target's", "", "< high"),
    Key("high", "number", "upper end of the offset (uniform, truncnormal)", "target's", "", "> low"),
))
GROUP = Table("[[montecarlo.group]]", "correlated normal offsets of several entries", (
    Key("targets", "list of strings", "the entries (as dispersion.target)", required=True),
    Key("sigma", "list of numbers", "their standard deviations", "targets'", required=True, limits=">= 0"),
    Key("correlation", "matrix", "their correlation matrix", required=True,
        limits="symmetric, unit diagonal, positive semi-definite"),
))


@dataclass(frozen=True)
class MonteCarloStudy:
    """A validated ``[montecarlo]`` table: the scenario, its per-run overrides, what is dispersed."""

    scenario: str
    overrides: dict
    dispersions: tuple[Dispersion, ...]
    groups: tuple[Group, ...]
    batch: int

    @property
    def targets(self) -> list[str]:
        return [d.target for d in self.dispersions] + [t for g in self.groups for t in g.targets]

    def digest(self) -> str:
        text = json.dumps({"scenario": self.scenario, "overrides": self.overrides,
                           "dispersions": [d.__dict__ for d in self.dispersions],
                           "groups": [g.__dict__ for g in self.groups]}, sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _split(path: str) -> list:
    parts = []
    for name, idx in re.findall(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]", path):
        parts.append(name if name else int(idx))
    return parts


def _get(table, path: str):
    cur = table
    for key in _split(path):
        if isinstance(key, int):
            if not isinstance(cur, list) or key >= len(cur):
                raise KeyError(path)
        elif not isinstance(cur, dict) or key not in cur:
            raise KeyError(path)
        cur = cur[key]
    return cur


def copy_table(table):
    """A deep copy of a TOML table (dicts, lists, scalars): copy.deepcopy's memo costs more
    than a Monte Carlo run's integration share."""
    if isinstance(table, dict):
        return {k: copy_table(a) for k, a in table.items()}
    if isinstance(table, list):
        return [copy_table(a) for a in table]
    return table


def add_offset(table, path: str, offset: float) -> None:
    """Add ``offset`` to the number at ``path`` of the raw scenario ``table`` (in place)."""
    parts = _split(path)
    cur = table
    for key in parts[:-1]:
        cur = cur[key]
    cur[parts[-1]] = float(cur[parts[-1]]) + float(offset)


def parse(data: dict, scenarios: dict, defaults: dict | None = None) -> MonteCarloStudy:
    """Validate the ``[montecarlo]`` table against the scenario it disperses; ``defaults`` (the
    vehicle's default values) fill the kernel parameters, inputs and rod lengths a dispersion
    targets that the scenario does not set (:func:`filled_base`)."""
    w = "montecarlo"
    mc = data.get(w)
    if mc is None:
        raise MonteCarloError("montecarlo: the configuration has no [montecarlo] table")
    try:
        MONTECARLO.check(mc, w)
        name = mc["scenario"]
        if name not in scenarios:
            raise MonteCarloError(f"{w}.scenario: no scenario {name!r} (the configuration has "
                                  f"{', '.join(scenarios)})")
        batch = mc.get("batch", 20)
        if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 100000:
            raise MonteCarloError(f"{w}.batch: expected a positive integer, got {batch!r}")
        overrides = {k: mc[k] for k in ("duration", "integrator", "step", "output_step", "rtol", "atol")
                     if k in mc}
        base = dict(scenarios[name], **overrides)
        if defaults is not None:
            targets = [d.get("target") for d in mc.get("dispersion", []) if isinstance(d, dict)]
            for g in mc.get("group", []):
                listed = g.get("targets") if isinstance(g, dict) else None
                targets += listed if isinstance(listed, list) else []
            targets = [t for t in targets if isinstance(t, str)]
            base = filled_base(base, targets, defaults)
        disp = list(parse_dispersions(mc.get("dispersion", []), f"{w}.dispersion", base))
        groups = []
        for k, g in enumerate(mc.get("group", [])):
            where = f"{w}.group[{k}]"
            GROUP.check(g, where)
            ts = g["targets"]
            if not isinstance(ts, list) or len(ts) < 2:
                raise MonteCarloError(f"{where}.targets: expected a list of at least 2 targets")
            ts = tuple(_target(t, f"{where}.targets[{i}]", base) for i, t in enumerate(ts))
            n = len(ts)
            sig = g["sigma"]
            if not isinstance(sig, list) or len(sig) != n:
                raise MonteCarloError(f"{where}.sigma: expected {n} numbers")
            sig = tuple(number(a, f"{where}.sigma[{i}]") for i, a in enumerate(sig))
            if any(a < 0 for a in sig):
                raise MonteCarloError(f"{where}.sigma: a standard deviation must not be negative")
            corr = g["correlation"]
            if (not isinstance(corr, list) or len(corr) != n
                    or any(not isinstance(r, list) or len(r) != n for r in corr)):
                raise MonteCarloError(f"{where}.correlation: expected a {n}x{n} matrix")
            R = np.array([[number(a, f"{where}.correlation[{i}][{j}]") for j, a in enumerate(r)]
                          for i, r in enumerate(corr)])
            if not np.allclose(R, R.T) or not np.allclose(np.diag(R), 1.0) or np.max(np.abs(R)) > 1:
                raise MonteCarloError(f"{where}.correlation: must be symmetric with unit diagonal")
            try:
                L = np.linalg.cholesky(R)
            except np.linalg.LinAlgError:
                raise MonteCarloError(f"{where}.correlation: not positive definite") from None
            groups.append(Group(ts, sig, tuple(tuple(r) for r in L)))
        seen = set()
        for t in [d.target for d in disp] + [t for g in groups for t in g.targets]:
            if t in seen:
                raise MonteCarloError(f"{w}: target {t} is dispersed twice")
            seen.add(t)
    except MonteCarloError:
        raise
    except ConfigError as exc:
        raise MonteCarloError(str(exc)) from None
    return MonteCarloStudy(name, overrides, tuple(disp), tuple(groups), batch)


def parse_dispersions(items, where: str, base: dict) -> tuple[Dispersion, ...]:
    """The ``dispersion`` entries of a table (``[[montecarlo.dispersion]]``, or a robust study's),
    each validated against the scenario table ``base`` it offsets."""
    if not isinstance(items, list):
        raise MonteCarloError(f"{where}: expected a list of tables ([[...dispersion]])")
    disp = []
    for k, d in enumerate(items):
        at = f"{where}[{k}]"
        if not isinstance(d, dict):
            raise MonteCarloError(f"{at}: expected a table")
        DISPERSION.check(d, at)
        target = _target(d["target"], f"{at}.target", base)
        dist = d["distribution"]
        if dist not in DISTRIBUTIONS:
            raise MonteCarloError(f"{at}.distribution: expected one of {', '.join(DISTRIBUTIONS)}, "
                                  f"got {dist!r}")
        sigma = low = high = 0.0
        if dist in ("normal", "truncnormal"):
            if "sigma" not in d:
                raise MonteCarloError(f"{at}.sigma: missing")
            sigma = number(d["sigma"], f"{at}.sigma")
            if sigma < 0:
                raise MonteCarloError(f"{at}.sigma: a standard deviation must not be negative, "
                                      f"got {sigma}")
        if dist in ("uniform", "truncnormal"):
            for b in ("low", "high"):
                if b not in d:
                    raise MonteCarloError(f"{at}.{b}: missing")
            low, high = number(d["low"], f"{at}.low"), number(d["high"], f"{at}.high")
            if low >= high:
                raise MonteCarloError(f"{at}.low: must be below high ({low} >= {high})")
            if dist == "truncnormal" and not low <= 0.0 <= high:
                raise MonteCarloError(f"{at}: bounds [{low}, {high}] on the offset exclude the "
                                      "mean (offset 0, the nominal value)")
        disp.append(Dispersion(target, dist, sigma, low, high))
    return tuple(disp)

#: Scenario entries every run of a study shares: the time grid and the integrator's settings.
GRID = ("duration", "output_step", "step", "rtol", "atol")


def _target(path, where: str, base: dict) -> str:
    if not isinstance(path, str) or not _PATH.match(path):
        raise MonteCarloError(f"{where}: {path!r} is not a path like burn.tank.fuel.fill or initial.omega[1]")
    try:
        val = _get(base, path)
    except KeyError:
        raise MonteCarloError(f"{where}: unknown parameter {path!r} (not in the scenario table)") from None
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise MonteCarloError(f"{where}: {path!r} is not a number in the scenario table")
    if path in GRID:
        raise MonteCarloError(f"{where}: {path!r} sets the integration grid, the same for every run "
                              "(one engine call integrates a batch); set it in [montecarlo]")
    return path


_NORMAL = NormalDist()


def _cdf(x: float) -> float:
    return 0.5 * math.erfc(-x * math.sqrt(0.5))


def truncated_normal_ppf(q: float, a: float, b: float) -> float:
    """The q-quantile of the standard normal truncated to [a, b]: Phi^-1(Phi(a) + q (Phi(b) - Phi(a))),
    taken on the side of the lower tail (mirrored for a >= 0), as ``scipy.stats.truncnorm`` does, so
    a uniform draw q gives scipy's sample to round-off without importing scipy.stats (1.4 s of a
    Monte Carlo command, in every worker)."""
    if a < 0:
        lo, hi, sign, q = _cdf(a), _cdf(b), 1.0, q
    else:
        lo, hi, sign, q = _cdf(-b), _cdf(-a), -1.0, 1.0 - q
    p = min(max(lo + q * (hi - lo), 5e-324), 1.0 - 2.0 ** -53)  # inv_cdf refuses 0 and 1
    return min(max(sign * _NORMAL.inv_cdf(p), a), b)


def sample(study: MonteCarloStudy, seed: int, index: int) -> dict[str, float]:
    """Offsets of run ``index``: a function of (seed, index) only. A truncated normal is one uniform
    draw through :func:`truncated_normal_ppf` (scipy's ``truncnorm.rvs`` draws the same way)."""
    rng = np.random.default_rng([seed, index])
    out = {}
    for d in study.dispersions:
        if d.distribution == "normal":
            out[d.target] = float(d.sigma * rng.standard_normal())
        elif d.distribution == "uniform":
            out[d.target] = float(rng.uniform(d.low, d.high))
        else:
            if d.sigma == 0:
                out[d.target] = 0.0
            else:
                q = float(rng.uniform())
                out[d.target] = d.sigma * truncated_normal_ppf(q, d.low / d.sigma, d.high / d.sigma)
    for g in study.groups:
        z = rng.standard_normal(len(g.targets))
        y = np.array(g.cholesky) @ z
        for t, s, val in zip(g.targets, g.sigma, y):
            out[t] = float(s * val)
    return out


#: Base-table entries a study (Monte Carlo, robust) may disperse without setting them: filled with the vehicle's
#: default values by :func:`filled_base` before the targets are checked.
_FILLED = ("inputs.", "parameters.", "rod_length.")


def filled_base(base: dict, targets, defaults: dict) -> dict:
    """``base`` with every ``inputs.*``, ``parameters.*`` and ``rod_length.*`` entry named in
    ``targets`` present where the base does not set it, so a dispersion may offset it: a force or
    moment at the scenario's own default (zero), a parameter or rod length at the vehicle's
    (``defaults``: :func:`sloshgen.codegen.model.default_values`)."""
    out = copy_table(base)
    for t in targets:
        if not t.startswith(_FILLED):
            continue
        group, rest = t.split(".", 1)
        name = rest.split("[", 1)[0]
        if group == "rod_length":
            if f"l_{name}" in defaults["u"] and name not in out.get(group, {}):
                out.setdefault(group, {})[name] = float(defaults["u"][f"l_{name}"][0])
            continue
        if group == "inputs":  # an unset force is zero (not the kernels' nominal test point)
            if name in defaults["u"] and name not in out.get(group, {}):
                out.setdefault(group, {})[name] = [0.0] * len(defaults["u"][name])
            continue
        pool = defaults["p"]
        if name.startswith("c_") and name in pool and name not in out.get(group, {}):
            raise MonteCarloError(f"{t}: the scenario does not set this damping rate (it follows the tank's "
                                  "damping_ratio at each instant's specific force); disperse the damping ratio "
                                  f"(a burn's tank table), or set parameters.{name} in the scenario to disperse "
                                  "a rate")
        if name in pool and name not in out.get(group, {}):
            out.setdefault(group, {})[name] = [float(a) for a in pool[name]]
    return out
