"""The slosh quantities of a pendulum, defined once for every command: the deflection of its rod
from the rest direction and the rate of that deflection, from r_da (the bob from its suspension
point d) and r-dot_da (its velocity relative to d), both in body axes.

* deflection: the angle between r_da and the rest direction n, atan2(|n x r_da|, n . r_da) (well
  conditioned at 0 and at 90 deg, unlike acos);
* across the rod: r-dot_da less its part along the rod, r-dot_da - (r_da . r-dot_da / |r_da|^2) r_da,
  the motion that swings the rod (what the slosh damping opposes, :mod:`sloshgen.codegen.model`);
  the part along it is the rod's own change, l-dot (eq. (22): r_da . r-dot_da = l l-dot);
* deflection rate: |across| / |r_da|, the angular rate of the rod's direction [rad/s]; with a
  draining tank (l-dot != 0) it is not |r-dot_da| / l.

Each function takes numpy arrays (rows of 3-vectors) or CasADi column vectors alike: the
simulator, Monte Carlo, the replays and the optimal-control constraints call the same definition.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _symbolic(a) -> bool:
    return isinstance(a, (ca.SX, ca.MX, ca.DM))


def _dot(a, b):
    return ca.dot(a, b) if _symbolic(a) or _symbolic(b) else np.sum(np.asarray(a) * np.asarray(b), axis=-1)


def _norm(a):
    return ca.norm_2(a) if _symbolic(a) else np.linalg.norm(a, axis=-1)


def _col(s, a):
    """A scalar per row times a vector per row."""
    return s * a if _symbolic(a) or _symbolic(s) else np.asarray(s)[..., None] * np.asarray(a)


def lateral(r_da, n):
    """The part of r_da across the rest direction n (a unit vector): the bob's lateral offset [m];
    its norm is l sin(deflection)."""
    nn = n if _symbolic(r_da) else np.asarray(n, dtype=float)
    return r_da - _col(_dot(r_da, nn), nn if _symbolic(r_da) else np.broadcast_to(nn, np.shape(r_da)))


def across(r_da, rd_da):
    """The part of r-dot_da across the rod [m/s] (module docstring)."""
    return rd_da - _col(_dot(r_da, rd_da) / _dot(r_da, r_da), r_da)


def across_on_rod(r_da, rd_da, l, dl):
    """:func:`across` where the rod constraint holds (eq. (22), r_da . r-dot_da = l l-dot):
    r-dot_da - (l-dot / l) r_da. Equal to it on the constraint manifold; used where the state is a
    decision variable (the optimal control's nodes), since it is affine in r-dot_da (with l-dot = 0
    it is r-dot_da itself) and keeps the constraint's Jacobian as well conditioned as the state's."""
    return rd_da - _col(dl / l, r_da)


def deflection(r_da, n):
    """The rod's angle from the rest direction n [rad]."""
    if _symbolic(r_da):
        nd = n if _symbolic(n) else ca.DM(list(n))
        return ca.atan2(ca.norm_2(ca.cross(nd, r_da)), ca.dot(r_da, nd))
    r = np.asarray(r_da, dtype=float)
    nn = np.broadcast_to(np.asarray(n, dtype=float), r.shape)
    return np.arctan2(np.linalg.norm(np.cross(nn, r), axis=-1), np.sum(nn * r, axis=-1))


def deflection_rate(r_da, rd_da):
    """The angular rate of the rod's direction, |across| / |r_da| [rad/s]."""
    return _norm(across(r_da, rd_da)) / _norm(r_da)


def transverse_basis(n):
    """(e1, e2), the axes across a unit direction n in which a pendulum's small deflection is
    measured: e1 from body y with its part along n removed (from body z where |n_y| >= 0.9),
    normalised, and e2 = e1 x n. The coordinates of the linear model's tanks
    (:mod:`sloshgen.linearize`) and of a state-feedback controller's (docs/control.md). numpy or
    CasADi (then the switch is an ``if_else``)."""
    if _symbolic(n):
        ref = ca.if_else(ca.fabs(n[1]) < 0.9, ca.vertcat(0, 1, 0), ca.vertcat(0, 0, 1))
        e1 = ref - ca.dot(ref, n) * n
        e1 = e1 / ca.norm_2(e1)
        return e1, ca.cross(e1, n)
    n = np.asarray(n, dtype=float)
    ref = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - ref.dot(n) * n
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(e1, n)
