"""The constraints of a study, each declared once as a record (:class:`Constraint`): its name, the
study key that bounds it, where it holds (``path``: every point a transcription names and every
point of the certificate's replay; ``terminal``: the end of the manoeuvre; ``rate``: the control's
jumps), its expression and bounds. The NLP (:mod:`~sloshgen.ocp.nlp`) places the records of
:func:`study_constraints` on its transcription, a failed solve names them, the elastic problem
relaxes them, and the certificate (:mod:`~sloshgen.ocp.certificate`) evaluates the same expressions on
an independent replay. Adding a study constraint is one record here and its line in
docs/optimize.md.

The deflections are those of :mod:`sloshgen.codegen.slosh` (one definition, shared with the
simulator, the Monte Carlo metrics and the FMU): the lateral offset of r_da from the rest
direction (|lateral| = l sin(deflection)) and r-dot_da across the rod.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.dynamics import offsets

from .problem import Problem, quat_conj_mul, slosh_terms, target_quaternion

#: Where a constraint holds.
WHERE = ("path", "terminal", "rate")


@dataclass(frozen=True)
class Constraint:
    """One constraint of a study: ``lo <= expr(...) <= hi`` row by row.

    ``expr`` takes (x, t, theta) for ``path`` and ``terminal`` records (a state of the model, its
    time, the scenario numbers of the member) and the control's rate (physical units per second,
    one row per component) for a ``rate`` record. ``power`` is 2 where each row is a squared ratio
    to its bound (smooth where a norm is not; the factor a relaxation needs is its square root).
    ``rows`` names each row (default: ``name``). An equality (``lo == hi``) carries the ``scale``
    of a row that its ``tolerance_key`` stands for: the certificate accepts a replay whose rows
    stay within :data:`~sloshgen.ocp.certificate.TOLERANCE` of that scale."""

    name: str
    key: str  # the study key bounding it ("" where none does)
    where: str
    expr: Callable[..., Any]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    power: int = 1
    rows: tuple[str, ...] = ()
    scale: float = 0.0
    tolerance_key: str = ""

    def __post_init__(self) -> None:
        assert self.where in WHERE, self.where
        assert len(self.lo) == len(self.hi)

    @property
    def equality(self) -> bool:
        return all(a == b for a, b in zip(self.lo, self.hi))

    def row_names(self) -> list[tuple[str, str, int]]:
        """Per row (what, study key, power): what a failed solve and the elastic problem report."""
        names = self.rows or (self.name,) * len(self.lo)
        return [(r, self.key, self.power) for r in names]

    def usage(self, values: np.ndarray) -> np.ndarray:
        """The fraction of its bound each column of ``values`` (rows, points) uses: the largest over
        the rows of value / bound (the root of a squared ratio); for an equality |value| / scale."""
        v = np.asarray(values, dtype=float).reshape(len(self.lo), -1)
        if self.equality:
            return np.max(np.abs(v), axis=0) / self.scale
        out = np.zeros(v.shape[1])
        for i, (lo, hi) in enumerate(zip(self.lo, self.hi)):
            if math.isfinite(hi) and hi > 0:
                out = np.maximum(out, np.maximum(v[i], 0.0) / hi)
            if math.isfinite(lo) and lo < 0:
                out = np.maximum(out, np.maximum(-v[i], 0.0) / -lo)
        return out ** (1.0 / self.power)


def study_constraints(s: Problem) -> list[Constraint]:
    """Every constraint of the study, in the NLP's order within its kind: the control's rate
    bound, the slosh path bound, then the end conditions of the study's ``terminal`` mode ("hard":
    at the target at rest, each deflection and its rate within a box; "bounds": the attitude
    error, the rate and every tank within the robust bounds; "soft": none, a cost instead:
    :func:`terminal_cost`)."""
    return rate_bound(s) + slosh_path(s) + end_conditions(s)


def rate_bound(s: Problem) -> list[Constraint]:
    """The control's rate (its jump between neighbouring intervals, from rest and back to rest, over
    the interval's length) within ``rate_bound``."""
    rates = s.study.control_rate_bounds
    if rates is None:
        return []
    return [Constraint("the control's rate", "rate_bound", "rate", lambda r: r, tuple(-r for r in rates),
                       tuple(rates))]


def slosh_path(s: Problem) -> list[Constraint]:
    """Every deflection within ``slosh_max_deg``: |lateral offset|^2 / (l sin theta_max)^2 <= 1, one
    row per tank."""
    lim = math.sin(math.radians(s.study.slosh_max_deg)) ** 2
    x, t = ca.MX.sym("x", s.model.layout_x.size), ca.MX.sym("t")
    th = ca.MX.sym("theta", s.functions.theta.size)
    terms = slosh_terms(s, x, t, th)
    # one SX function per point: one call node in the NLP's graph instead of a few dozen MX nodes
    # (a third of the constraint Jacobian's time in CasADi's virtual machine)
    f = ca.Function("slosh_path", [x, t, th], [ca.vertcat(*[ca.sumsqr(lat) / (l ** 2 * lim)
                                                             for tk, lat, rd, l, mb in terms])]).expand()
    n = len(terms)
    return [Constraint("the deflection during the manoeuvre", "slosh_max_deg", "path", f, (-math.inf,) * n,
                       (1.0,) * n, power=2,
                       rows=tuple(f"tank {tk.name}: deflection during the manoeuvre" for tk, *_ in terms))]


def end_conditions(s: Problem) -> list[Constraint]:
    """The records that hold at the end of the manoeuvre for the study's ``terminal`` mode."""
    st = s.study
    ox = offsets(s.model.layout_x)
    qT = target_quaternion(st)
    oq, ow = ox["q"][0], ox["omega"][0]

    def attitude(xN, tN, th):  # the vector part of the error rotation: sin(angle / 2) times its axis
        return quat_conj_mul(ca.DM(qT), xN[oq:oq + 4])[1:4]

    def rate(xN, tN, th):
        return xN[ow:ow + 3]

    pos = math.sin(math.radians(st.slosh_deg))
    rrate = math.radians(st.slosh_rate_deg)

    def per_tank(pick):
        def f(xN, tN, th):
            return ca.vertcat(*[pick(lat, rd, l) for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th)])
        return f

    tanks = [tk.name for tk in s.vehicle.tanks]
    n = len(tanks)
    if st.terminal == "hard":
        return [
            Constraint("the end attitude", "angle_deg", "terminal", attitude, (0.0,) * 3, (0.0,) * 3,
                       rows=tuple(f"the end attitude ({a})" for a in "xyz"),
                       scale=math.sin(math.radians(st.pointing_deg) / 2), tolerance_key="pointing_deg"),
            Constraint("the end rate", "", "terminal", rate, (0.0,) * 3, (0.0,) * 3,
                       rows=tuple(f"the end rate ({a})" for a in "xyz"),
                       scale=math.radians(st.pointing_rate_deg), tolerance_key="pointing_rate_deg"),
            *[c for i, tk in enumerate(tanks) for c in (
                Constraint(f"tank {tk}: deflection at the end", "slosh_deg", "terminal",
                           _row(per_tank(lambda lat, rd, l: lat / l), i, 3), (-pos,) * 3, (pos,) * 3),
                Constraint(f"tank {tk}: deflection rate at the end", "slosh_rate_deg", "terminal",
                           _row(per_tank(lambda lat, rd, l: rd / l), i, 3), (-rrate,) * 3, (rrate,) * 3))],
        ]
    if st.terminal == "bounds":  # squared norms (smooth) over the squared bound, so IPOPT's absolute
        point = math.sin(math.radians(st.pointing_deg) / 2) ** 2  # tolerance is relative
        out = [Constraint("the attitude error at the end", "pointing_deg", "terminal",
                          lambda xN, tN, th: ca.sumsqr(attitude(xN, tN, th)) / point, (-math.inf,), (1.0,), power=2),
               Constraint("the rate at the end", "pointing_rate_deg", "terminal",
                          lambda xN, tN, th: ca.sumsqr(rate(xN, tN, th)) / math.radians(st.pointing_rate_deg) ** 2,
                          (-math.inf,), (1.0,), power=2)]
        for i, tk in enumerate(tanks):
            out += [Constraint(f"tank {tk}: deflection at the end", "slosh_deg", "terminal",
                               _row(per_tank(lambda lat, rd, l: ca.sumsqr(lat) / (l * pos) ** 2), i, 1),
                               (-math.inf,), (1.0,), power=2),
                    Constraint(f"tank {tk}: deflection rate at the end", "slosh_rate_deg", "terminal",
                               _row(per_tank(lambda lat, rd, l: ca.sumsqr(rd) / (l * rrate) ** 2), i, 1),
                               (-math.inf,), (1.0,), power=2)]
        assert len(out) == 2 + 2 * n
        return out
    return []


def _row(f, i: int, size: int):
    """The rows of tank ``i`` (``size`` each) of a per-tank stack ``f``."""
    return lambda xN, tN, th: f(xN, tN, th)[i * size:(i + 1) * size]


def terminal_cost(s: Problem):
    """``cost(xN, tN, theta)`` of a "soft" study (terminal error and slosh energy), else None."""
    st = s.study
    if st.terminal != "soft":
        return None
    ox = offsets(s.model.layout_x)
    qT = target_quaternion(st)
    oq, ow = ox["q"][0], ox["omega"][0]

    def cost(xN, tN, th):
        err = quat_conj_mul(ca.DM(qT), xN[oq:oq + 4])[1:4]
        J = 0
        for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
            J = J + (ca.sumsqr(lat / l) / math.radians(st.slosh_deg) ** 2
                     + ca.sumsqr(rd / l) / math.radians(st.slosh_rate_deg) ** 2)
        # attitude in units of 0.005 deg, rate in 0.01 deg/s: terminal error dominates slosh
        return J + ca.sumsqr(err) / math.radians(0.005) ** 2 + ca.sumsqr(xN[ow:ow + 3]) / math.radians(0.01) ** 2
    return cost


def bounding_keys(s: Problem) -> list[str]:
    """The study keys that bound its constraints (what to loosen when IPOPT finds none feasible),
    and the horizon."""
    keys = ["bound"]  # the controls' own bounds, variable bounds of the NLP
    for c in study_constraints(s):
        if c.key and c.key not in keys and not c.equality:
            keys.append(c.key)
    keys.append("horizon")
    if s.study.robust:
        keys.append("ensemble_sigma")
    return keys


def terminal_measures(s: Problem, shape) -> ca.Function:
    """(x, t, theta) -> [attitude error (deg), rate (deg/s), then per tank deflection (deg) and
    r-dot_da across the rod / l (deg/s)]: the quantities a robust study bounds at the end, for
    the numbers theta of scenario shape ``shape``."""
    m = s.model
    ox = offsets(m.layout_x)
    x = ca.MX.sym("x", m.layout_x.size)
    t = ca.MX.sym("t")
    th = ca.MX.sym("theta", len(shape.theta_names))
    qT = target_quaternion(s.study)
    e = quat_conj_mul(ca.DM(qT), x[ox["q"][0]:ox["q"][0] + 4])
    d = 180 / math.pi
    out = [2 * d * ca.asin(ca.fmin(1, ca.norm_2(e[1:4]))), d * ca.norm_2(x[ox["omega"][0]:ox["omega"][0] + 3])]
    for tk, lat, rd, l, mb in slosh_terms(s, x, t, th, shape):
        out += [d * ca.asin(ca.fmin(1, ca.norm_2(lat) / l)), d * ca.norm_2(rd) / l]
    return ca.Function("terminal_measures", [x, t, th], [ca.vertcat(*out)])
