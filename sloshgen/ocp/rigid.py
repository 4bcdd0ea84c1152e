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
from .constraints import Constraint, rate_bound
from .problem import Member, Problem, quat_conj_mul, target_quaternion
from .shooting import Shooting


def rigid_properties(s: Problem, t):
    """Mass, centre of mass and inertia about it of the vehicle with the bobs frozen at rest, of
    the type of ``t`` (a number, SX or MX)."""
    S = ca.MX if isinstance(t, ca.MX) else ca.SX if isinstance(t, ca.SX) else ca.DM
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
        parts.append((mb, pd + l * ca.DM(list(tk.rest_direction)), S.zeros(3, 3)))
    Mt = sum(a[0] for a in parts)
    com = sum(a[0] * a[1] for a in parts) / Mt
    Jt = S.zeros(3, 3)
    for mass, pos, Ji in parts:
        d = pos - com
        Jt = Jt + Ji + mass * (ca.dot(d, d) * S.eye(3) - ca.mtimes(d, d.T))
    return Mt, com, Jt, u


def rigid_torque(s: Problem, w, t, com, u):
    """Body-axes moment about the centre of mass produced by the normalised control w."""
    st = s.study
    if st.control == "torque":
        tau = [0, 0, 0]
        for j, (axis, bound) in enumerate(zip(st.control_axes, st.control_bounds)):
            tau[axis] = bound * w[j]
        return ca.vertcat(*tau)
    b = s.scenario.burn
    assert b is not None
    Rb = thrust_body(b, w * math.radians(st.control_bounds[0]))
    return ca.cross(ca.DM(list(b.gimbal_point)) - com, Rb)


def solve_rigid(s: Problem, abrupt: bool = False) -> nlp.Solution:
    """The manoeuvre for the rigid body (propellant frozen at rest), same grid, cost and bounds;
    ``abrupt``: minimum time without rate limit and with a token effort weight (bang-bang)."""
    st = s.study
    if abrupt:
        st = replace(st, free_time=True, rate_bound=None, effort_weight=1e-4)
        s = replace(s, study=st)
    Msub = st.substeps
    # SX: the exact Hessian of a few dozen scalar operations per step, where the MX graph's 3 x 3
    # linear solve kept CasADi's virtual machine at 23 ms per IPOPT iteration (2.1 s of the
    # built-in slew's 4.7 s)
    q = ca.SX.sym("q", 4)
    w_b = ca.SX.sym("w", 3)
    c = ca.SX.sym("c", len(st.control_axes))
    t = ca.SX.sym("t")
    Mt, com, J, u = rigid_properties(s, t)
    tau = rigid_torque(s, c, t, com, u)
    wd = ca.solve(J, tau - ca.cross(w_b, ca.mtimes(J, w_b)))
    qd = 0.5 * ca.vertcat(-ca.dot(q[1:4], w_b), q[0] * w_b + ca.cross(q[1:4], w_b))
    f = ca.Function("rigid", [t, ca.vertcat(q, w_b), c], [ca.vertcat(qd, wd)])
    X = ca.SX.sym("X", 7)
    t0, h = ca.SX.sym("t0"), ca.SX.sym("h")
    xx = X
    for j in range(Msub):
        xx = rk4_step(lambda tt, y: f(tt, y, c), t0 + j * h, xx, h)
    Phi = ca.Function("Phi_rigid", [t0, h, X, c, ca.SX.sym("theta", 0)], [xx, ca.SX.zeros(7, 0)])
    x0 = np.array([1.0, 0, 0, 0, 0, 0, 0])
    qT = target_quaternion(st)
    T_guess = st.horizon if not st.free_time else min(st.horizon, _rigid_time_guess(s))
    end = nlp.Conditions((*rate_bound(s), Constraint(
        "the end attitude and rate", "", "terminal",
        lambda xN, tN, th: ca.vertcat(quat_conj_mul(ca.DM(qT), xN[0:4])[1:4], xN[4:7]), (0.0,) * 6, (0.0,) * 6)))
    return nlp.solve(st, Shooting(Phi, Msub), [Member("nominal", np.zeros(0), x0)], end, T_guess, np.ones(7),
                     opts=nlp.Options(exact_hessian=True))


def _rigid_time_guess(s: Problem) -> float:
    """Bang-bang time of the rigid rotation by theta about the unit axis a: 2 sqrt(theta J_a / T_a)
    with J_a = a' J a the vehicle's own inertia about the axis and T_a the largest torque along
    it within the per-axis bounds. A torque study's (the gimbal's studies have a fixed horizon)."""
    st = s.study
    if st.control != "torque":
        return st.horizon
    Mt, com, J, u = rigid_properties(s, ca.DM(st.start))
    a, theta = st.rotation
    Ja = float(ca.evalf(ca.mtimes([ca.DM(a).T, J, ca.DM(a)])))
    Ta = min(b / abs(a[i]) for i, b in zip(st.control_axes, st.control_bounds) if abs(a[i]) > 1e-12)
    return 2 * math.sqrt(theta * Ja / Ta)


def slosh_periods(s: Problem) -> list[float]:
    """Each pendulum's period 2 pi sqrt(l / a) at the manoeuvre's start under the thrust's
    acceleration a = |R| / m (inf without thrust: nothing restores a bob)."""
    m = s.model
    Mt, com, J, u = rigid_properties(s, ca.DM(s.study.start))
    ou = offsets(m.layout_u)
    oR = ou["R"][0]
    a = float(ca.norm_2(ca.evalf(u[oR:oR + 3]))) / float(ca.evalf(Mt))
    out = []
    for tk in s.vehicle.tanks:
        l = float(ca.evalf(u[ou[f"l_{tk.name}"][0]]))
        out.append(2 * math.pi * math.sqrt(l / a) if a > 0 else math.inf)
    return out


def gentle_start(s: Problem, rigid: nlp.Solution) -> nlp.Solution:
    """The warm start of a free-time torque study, from the vehicle's own numbers: the rigid
    optimum (``rigid``) of a manoeuvre slow against the slosh, lasting at least two periods of the
    slowest pendulum (:func:`slosh_periods`), its torque and rate bounds scaled by (T / T_slow)^2.
    The rigid optimum itself swings the bobs far past the path bound (to 90 deg on a stage with a
    short rod off the axis, where IPOPT's restoration then fails); from the slow one the slew's
    NLP converges in half the iterations. ``rigid`` itself where it is slow enough already, and
    for a gimbal or fixed-time study."""
    st = s.study
    finite = [p for p in slosh_periods(s) if math.isfinite(p)]
    if st.control != "torque" or not st.free_time or not finite:
        return rigid
    T_slow = min(st.horizon, 2 * max(finite))
    if rigid.T >= T_slow:
        return rigid
    f = (rigid.T / T_slow) ** 2

    def scaled(b):
        return None if b is None else (tuple(f * a for a in b) if isinstance(b, tuple) else f * b)
    slow = solve_rigid(replace(s, study=replace(st, bound=scaled(st.bound), rate_bound=scaled(st.rate_bound))))
    if not slow.stats.get("success", False):
        return rigid
    return replace(slow, w=np.asarray(slow.w) * f)
