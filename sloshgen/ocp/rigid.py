"""The rigid-body (frozen propellant) model of a study and its optimum: the comparison every
slosh-aware optimum is measured against, and its warm start. The bobs are frozen at rest at
their rod length, so the vehicle is one rigid body of the same mass, centre of mass and inertia;
the same grid, cost and bounds, by shooting (:mod:`sloshgen.ocp.shooting`) with an exact Hessian.
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np

from sloshgen.dynamics import offsets, thrust_body
from sloshgen.rk4 import rk4_step

from . import nlp
from .problem import Member, Problem, quat_conj_mul, target_quaternion
from .shooting import Shooting


def rigid_properties(s: Problem, t):
    """Mass, centre of mass and inertia about it of the vehicle with the bobs frozen at rest."""
    v = s.vehicle
    m = s.model
    u, p = s.functions.inputs(t, ca.DM(s.x0), t)
    op = offsets(m.layout_p)
    M = p[op["m_e"][0]]
    rc = p[op["rho_pe"][0]: op["rho_pe"][0] + 3]
    Jv = p[op["J_com"][0]: op["J_com"][0] + 6]
    J = ca.vertcat(ca.horzcat(Jv[0], Jv[3], Jv[4]), ca.horzcat(Jv[3], Jv[1], Jv[5]),
                   ca.horzcat(Jv[4], Jv[5], Jv[2]))
    parts = [(M, rc, J)]
    ou = offsets(m.layout_u)
    for tk in v.tanks:
        mb = p[op[f"m_{tk.name}"][0]]
        pd = p[op[f"rho_pd_{tk.name}"][0]: op[f"rho_pd_{tk.name}"][0] + 3]
        l = u[ou[f"l_{tk.name}"][0]]
        parts.append((mb, pd + l * ca.DM(list(tk.rest_direction)), ca.MX.zeros(3, 3)))
    Mt = sum(a[0] for a in parts)
    com = sum(a[0] * a[1] for a in parts) / Mt
    Jt = ca.MX.zeros(3, 3)
    for mass, pos, Ji in parts:
        d = pos - com
        Jt = Jt + Ji + mass * (ca.dot(d, d) * ca.MX.eye(3) - ca.mtimes(d, d.T))
    return Mt, com, Jt, u


def rigid_torque(s: Problem, w, t, com, u):
    """Body-axes moment about the centre of mass produced by the normalised control w."""
    st = s.study
    if st.control == "torque":
        return ca.vertcat(0, st.bound * w, 0)
    b = s.scenario.burn
    assert b is not None
    Rb = thrust_body(b, w * math.radians(st.bound))
    return ca.cross(ca.DM(list(b.gimbal_point)) - com, Rb)


def solve_rigid(s: Problem, abrupt: bool = False) -> nlp.Solution:
    """The manoeuvre for the rigid body (propellant frozen at rest), same grid, cost and bounds;
    ``abrupt``: minimum time without rate limit and with a token effort weight (bang-bang)."""
    st = s.study
    if abrupt:
        st = replace(st, free_time=True, rate_bound=None, effort_weight=1e-4)
        s = replace(s, study=st)
    Msub = st.substeps
    q = ca.MX.sym("q", 4)
    w_b = ca.MX.sym("w", 3)
    c = ca.MX.sym("c")
    t = ca.MX.sym("t")
    Mt, com, J, u = rigid_properties(s, t)
    tau = rigid_torque(s, c, t, com, u)
    wd = ca.solve(J, tau - ca.cross(w_b, ca.mtimes(J, w_b)))
    qd = 0.5 * ca.vertcat(-ca.dot(q[1:4], w_b), q[0] * w_b + ca.cross(q[1:4], w_b))
    f = ca.Function("rigid", [t, ca.vertcat(q, w_b), c], [ca.vertcat(qd, wd)])
    X = ca.MX.sym("X", 7)
    t0, h = ca.MX.sym("t0"), ca.MX.sym("h")
    xx = X
    for j in range(Msub):
        xx = rk4_step(lambda tt, y: f(tt, y, c), t0 + j * h, xx, h)
    Phi = ca.Function("Phi_rigid", [t0, h, X, c, ca.MX.sym("theta", 0)], [xx, ca.MX.zeros(7, 0)])
    x0 = np.array([1.0, 0, 0, 0, 0, 0, 0])
    qT = target_quaternion(st.angle_deg)
    T_guess = st.horizon if not st.free_time else min(st.horizon, _rigid_time_guess(s))
    end = nlp.Conditions(lambda xN, tN, th: ca.vertcat(quat_conj_mul(ca.DM(qT), xN[0:4])[1:4], xN[4:7]))
    return nlp.solve(st, Shooting(Phi, Msub), [Member("nominal", np.zeros(0), x0)], end, T_guess, np.ones(7),
                     opts=nlp.Options(exact_hessian=True))


def _rigid_time_guess(s: Problem) -> float:
    """Bang-bang time of the rigid slew: 2 sqrt(theta J / T_max)."""
    st = s.study
    Mt, com, J, u = rigid_properties(s, ca.DM(st.start))
    Jyy = float(ca.evalf(J[1, 1]))
    return 2 * math.sqrt(math.radians(abs(st.angle_deg)) * Jyy / st.bound)
