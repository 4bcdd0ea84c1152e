"""The certificate of an optimum: its programme flown by an adaptive integrator, and every
constraint of the study judged on that flight, not on the transcription's own points.

The replay is the simulator's DOP853 at rtol = atol = :data:`RTOL` from t = 0 of the study's
scenario (each robust member's own), its outputs at least :data:`POINTS_PER_INTERVAL` per control
interval and exactly at the end of the manoeuvre. On it the study's records
(:func:`~sloshgen.ocp.constraints.study_constraints`) are evaluated as the NLP wrote them: each
``path`` record at every output of the manoeuvre, each ``terminal`` record at its end; a ``rate``
record holds on the controls themselves (held per interval: exact). The optimum is certified when
no inequality uses more than 1 + :data:`TOLERANCE` of its bound and no equality's rows leave
:data:`TOLERANCE` of the scale its tolerance key stands for (the end attitude: of ``pointing_deg``,
the end rate: of ``pointing_rate_deg``).

Where it is not, :func:`refine` gives the mesh refinement (in the sense of GPOPS-II's or dymos'):
more RK4 substeps in the intervals where a path record is exceeded between the transcription's
points, and, for a terminal record, in the intervals whose local RK4 error (Phi of the interval's
substeps against Phi of twice as many, from the same node) is at least :data:`LOCAL_SHARE` of the
largest, each by the factor its error's order says is enough; the study is then re-solved from the
current optimum (:func:`sloshgen.optimize.certified`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from sloshgen.mission.scenario import param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.simulation.run import run

from .constraints import Constraint, study_constraints
from .nlp import Solution
from .problem import Member, Problem, every_member, member_words, members_of, physical_controls
from .replay import replay_table
from .shooting import interval_function

#: How far past its bound a constraint may be in the replay and the optimum still certified: an
#: inequality at most 1 + TOLERANCE times its bound, an equality's rows within TOLERANCE of its scale.
TOLERANCE = 2e-3
#: The certificate's replay: outputs per control interval (at least) and the integrator's tolerance.
POINTS_PER_INTERVAL = 40
RTOL = 1e-12
#: Refinement: an interval's substeps grow at most to this factor of the study's own.
MAX_FACTOR = 16
#: A terminal record beyond its bound refines the intervals whose local error is at least this
#: share of the largest.
LOCAL_SHARE = 0.25


@dataclass(frozen=True)
class Finding:
    """One record on one member's replay: the largest ``usage`` of its bound (fraction), where
    (``time``, control ``interval``; None at the end or for a rate) and whether it passes."""

    name: str
    key: str
    where: str
    member: str
    usage: float
    allowed: float
    time: float
    interval: int | None
    equality: bool

    @property
    def ok(self) -> bool:
        return self.usage <= self.allowed

    def text(self, study) -> str:
        """The finding in a line; ``study``: the Study (its bound's value is said with its key) or its name."""
        if isinstance(study, str):
            name, value, label = study, None, self.member
        else:
            name, label = study.name, member_words(study, self.member)
            value = getattr(study, self.key, None) if self.key else None
        who = f"member {label}: " if self.member != "nominal" else ""
        at = f"t = {self.time:.4g} s" + (f", interval {self.interval}" if self.interval is not None else "")
        key = f"study.{name}.{self.key}" if self.key else "its bound"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            key += f" = {value:g}"
        if self.equality:
            return f"{who}{self.name} off by {self.usage:.3g} x {key} ({at})"
        return f"{who}{self.name} at {self.usage:.4g} x {key} ({at})"

    def to_json(self) -> dict:
        return {"constraint": self.name, "key": self.key, "where": self.where, "member": self.member,
                "usage": self.usage, "allowed": self.allowed, "t_s": self.time, "interval": self.interval,
                "ok": self.ok}


@dataclass(frozen=True)
class Certificate:
    """Every record's worst :class:`Finding` on every member's replay, and how the replay ran."""

    findings: tuple[Finding, ...]
    points_per_interval: int
    members: int
    # per control interval where a path record exceeds 1 + TOLERANCE on any member's replay, the
    # largest usage there: where the mesh is to be refined (:func:`refine`)
    path_excess: dict[int, float] = field(default_factory=dict)

    @property
    def certified(self) -> bool:
        return all(f.ok for f in self.findings)

    @property
    def violations(self) -> list[Finding]:
        """The findings beyond what is allowed, the largest excess first."""
        return sorted((f for f in self.findings if not f.ok), key=lambda f: -(f.usage - f.allowed))

    def to_json(self) -> dict:
        return {"certified": self.certified, "tolerance": TOLERANCE, "integrator": f"dop853, rtol = atol = {RTOL:g}",
                "points_per_interval": self.points_per_interval, "members": self.members,
                "findings": [f.to_json() for f in self.findings]}


def dense_table(s: Problem, sol: Solution, base: dict | None = None) -> tuple[str, dict]:
    """The certificate's replay of ``sol``: DOP853 at :data:`RTOL` from t = 0 to the end of the
    manoeuvre, its last output there, at least :data:`POINTS_PER_INTERVAL` outputs per interval."""
    st = s.study
    name, raw = replay_table(s, sol, "dop853", base)
    end = st.start + sol.T
    n = int(math.ceil(end / (sol.T / (st.intervals * POINTS_PER_INTERVAL)) - 1e-9))
    raw.update({"duration": end, "output_step": end / n, "step": end / n, "rtol": RTOL, "atol": RTOL})
    return name + "_certificate", raw


def _numeric(c: Constraint, nx: int, nth: int) -> ca.Function:
    x, t, th = ca.MX.sym("x", nx), ca.MX.sym("t"), ca.MX.sym("theta", nth)
    return ca.Function("record", [x, t, th], [c.expr(x, t, th)])


def control_jumps(st, sol: Solution) -> np.ndarray:
    """Jump / interval length of each control component, from rest, between intervals and back to
    rest: (intervals + 1, components); what a ``rate`` record bounds."""
    c = physical_controls(st, sol.w)
    z = np.zeros((1, c.shape[1]))
    return np.diff(np.vstack([z, c, z]), axis=0) / (sol.T / st.intervals)


def _interval(st, T: float, t: float) -> int:
    """The control interval holding time ``t`` (its end point in the interval that ends there)."""
    return min(st.intervals - 1, max(0, int(math.floor((t - st.start) / (T / st.intervals) - 1e-9))))


def _fly(s: Problem, sol: Solution, mb: Member):
    name, raw = dense_table(s, sol, mb.raw)
    r = run(s.vehicle, parse_scenario(name, raw, s.vehicle, param_sizes(s.vehicle)), kernels=s.kernels)
    t, x = r.trajectory.t, r.trajectory.x
    end = s.study.start + sol.T
    assert abs(t[-1] - end) <= 1e-9 * max(1.0, end), (t[-1], end)
    during = t >= s.study.start - 1e-9
    return t[during], x[during]


def _path_values(c: Constraint, fn: ca.Function, t: np.ndarray, x: np.ndarray, theta) -> np.ndarray:
    """(rows, points): a path record along a replay."""
    return np.array(fn.map(t.size)(x.T, t[None, :], ca.repmat(ca.DM(theta), 1, t.size))).reshape(len(c.lo), -1)


def certify(s: Problem, sol: Solution) -> Certificate:
    """The optimum ``sol`` judged on its replay by every record of the study (module docstring):
    per member the worst point of each path row (each tank) and each terminal record; every member
    of a robust ensemble, whether the NLP carried it or not (:attr:`Problem.active`)."""
    st = s.study
    records = study_constraints(s)
    members = every_member(s)
    nx, nth = s.model.layout_x.size, s.functions.theta.size
    fns = {id(c): _numeric(c, nx, nth) for c in records if c.where != "rate"}
    found: list[Finding] = []
    for c in records:
        if c.where == "rate":  # the jumps of the held controls themselves: exact
            u = c.usage(control_jumps(st, sol).T)
            k = int(np.argmax(u))
            found.append(Finding(c.name, c.key, c.where, "all", float(u[k]), 1 + TOLERANCE,
                                 st.start + k * sol.T / st.intervals, min(k, st.intervals - 1), False))
    points = 0
    excess: dict[int, float] = {}
    for mb in members:
        t, x = _fly(s, sol, mb)
        points = t.size
        th = ca.DM(mb.theta)
        for c in records:
            if c.where == "path":
                vals = _path_values(c, fns[id(c)], t, x, mb.theta)
                whole = c.usage(vals)
                for jj in np.nonzero(whole > 1 + TOLERANCE)[0]:
                    at = _interval(st, sol.T, float(t[jj]))
                    excess[at] = max(excess.get(at, 0.0), float(whole[jj]))
                for i, (row, key, _) in enumerate(c.row_names()):
                    u = c.usage(_only_row(vals, i))
                    j = int(np.argmax(u))
                    found.append(Finding(row, key, c.where, mb.label, float(u[j]), 1 + TOLERANCE, float(t[j]),
                                         _interval(st, sol.T, float(t[j])), False))
            elif c.where == "terminal":
                end_use = float(c.usage(np.array(fns[id(c)](x[-1], t[-1], th)).reshape(-1, 1))[0])
                found.append(Finding(c.name, c.tolerance_key if c.equality else c.key, c.where, mb.label, end_use,
                                     TOLERANCE if c.equality else 1 + TOLERANCE, float(t[-1]), None, c.equality))
    return Certificate(tuple(found), int(points // st.intervals), len(members), excess)


def _only_row(vals: np.ndarray, i: int) -> np.ndarray:
    """``vals`` with every row but ``i`` zero: one row's usage by the record's own rule."""
    out = np.zeros_like(vals)
    out[i] = vals[i]
    return out


def _factor(excess: float, order: int) -> int:
    """The power of 2 by which to divide a step whose error ``excess`` (in units of TOLERANCE / 2)
    falls as the step to ``order``: at least 2."""
    return max(2, 2 ** math.ceil(math.log2(max(1.0, excess) ** (1.0 / order))))


def local_errors(s: Problem, sol: Solution, members: list[Member]) -> np.ndarray:
    """Per control interval, the largest over the members of the local RK4 error of the interval's
    substeps: |Phi_M(x_k) - Phi_2M(x_k)| per state over its scale, from the optimum's own nodes."""
    st = s.study
    N, T = st.intervals, sol.T
    nodes = sol.members if sol.members is not None else sol.x[None]
    scale = np.maximum(1.0, np.max(np.abs(nodes), axis=(0, 1)))
    w = np.asarray(sol.w).reshape(N, -1)
    err = np.zeros(N)
    for i, mb in enumerate(members):
        for k, M in enumerate(st.interval_substeps):
            t0 = st.start + k * T / N
            a = np.array(interval_function(s, M)(t0, T / (N * M), nodes[i, k], w[k], mb.theta)[0]).ravel()
            b = np.array(interval_function(s, 2 * M)(t0, T / (N * 2 * M), nodes[i, k], w[k], mb.theta)[0]).ravel()
            err[k] = max(err[k], float(np.max(np.abs(a - b) / scale)))
    return err


def refine(s: Problem, sol: Solution, cert: Certificate) -> tuple[int, ...] | None:
    """The refined mesh (:attr:`~sloshgen.mission.studies.Study.refinement`) that the violations of
    ``cert`` call for, or None where no interval can be refined further. Each factor aims at half
    the tolerance in one step: a peak of a path record between the transcription's points exceeds
    the bound it meets at them by O(h^2) (the curvature over the gap), so an interval whose worst
    use is 1 + e is divided by sqrt(e / (TOLERANCE / 2)); RK4's error at the end is O(h^4), so the
    intervals carrying the largest local errors (at least :data:`LOCAL_SHARE` of the largest) are
    divided by the fourth root of the terminal excess over TOLERANCE / 2. Powers of two, at most
    :data:`MAX_FACTOR` times the study's substeps."""
    st = s.study
    N = st.intervals
    factors = list(st.refinement or (1,) * N)
    bad = cert.violations
    members = members_of(s)
    want: dict[int, int] = {}
    if any(f.where == "path" for f in bad):
        for k, u in cert.path_excess.items():
            want[k] = _factor((u - 1) / (TOLERANCE / 2), 2)
    ends = [f for f in bad if f.where == "terminal"]
    if ends:
        need = max(f.usage / (TOLERANCE / 2) if f.equality else (f.usage - 1) / (TOLERANCE / 2) for f in ends)
        e = local_errors(s, sol, members)
        for k in range(N):
            if e[k] >= LOCAL_SHARE * float(np.max(e)):
                want[k] = max(want.get(k, 1), _factor(need, 4))
    grown = False
    for k, f in want.items():
        new = min(MAX_FACTOR, factors[k] * f)
        grown |= new > factors[k]
        factors[k] = new
    return tuple(factors) if grown else None


def refined(s: Problem, factors: tuple[int, ...]) -> Problem:
    """The problem on the refined mesh ``factors``."""
    return replace(s, study=replace(s.study, refinement=factors))

