"""Optimal control on the generated kernels: direct multiple shooting with RK4, IPOPT.

The dynamics are the verified model, in one of four interchangeable forms (``kernel=``):

* ``compiled`` (the default): each shooting interval and its Jacobian as generated C
  (:mod:`sloshgen.interval`: the RK4 substeps with their forward sensitivities), one
  ``casadi.external`` call per interval;
* ``external``: the compiled C kernel, ``casadi.external`` with its generated ``jac_``/``fwd1_``/
  ``adj1_`` derivatives, called from an MX graph (the interval's Jacobian by CasADi's MX AD);
* ``sx``: the same model as CasADi SX expressions, the whole NLP expanded to SX;
* ``mx``: the SX ODE function called from an MX graph (CasADi's VM, no expansion).

Transcription (the study's ``transcription``): direct multiple shooting by default. Each of
``intervals`` control intervals integrates the model with ``substeps`` classical RK4 steps, the
same scheme as ``sloshgen simulate``'s rk4 and the C driver, so a solution is replayed exactly by
those and, to RK4 accuracy, by DOP853. Multiple shooting is the default: the node states stay on
the model's trajectory, so the rigid programme is a good start, and the NLP is a quarter of the
size. ``radau``: Radau IIA collocation of degree ``degree`` on the same grid
(:mod:`sloshgen.collocation`), the second transcription, which checks that an optimum is not the
transcription's; it starts from the shooting optimum.

Scaling: every node state is ``x = s * z`` with ``s`` the largest magnitude of that component along
the warm start (at least its natural scale: 1 for quaternions and rates, 1 m or 1 m/s for
position and velocity), controls are normalised by their bounds, time by the rigid solution's.
Hessian (the study's ``hessian``): L-BFGS (``limited-memory``) for every kernel form; the
compiled shooting intervals carry first derivatives only. Collocation offers ``exact``, from the
compiled second derivatives of the right-hand side.

Warm start: the rigid-body (frozen propellant) optimum of the same manoeuvre, solved first with
exact Hessian, replayed on the slosh model node by node.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model

from .errors import RunError
from .kernels import Kernels
from .kernels import prepare as kernels_prepare
from .mission.scenario import Scenario, param_sizes
from .mission.scenario import parse as parse_scenario
from .mission.studies import Study
from .rk4 import rk4_step
from .simulate import ScenarioFunctions, _offsets, initial_state, scenario_functions, thrust_body
from .validate import ConfigError

KERNELS = ("compiled", "external", "sx", "mx")


def study_vehicle(v: Vehicle) -> Vehicle:
    """Body axes and a quaternion: 4 attitude states instead of 9, no redundant constraints."""
    return replace(v, frame="body", attitude="quaternion")


# ----------------------------------------------------------------------------------------------
# Problem pieces
# ----------------------------------------------------------------------------------------------


def quat_conj_mul(a, b):
    """a^* (x) b for quaternions (w, x, y, z): the rotation from a to b."""
    aw, av = a[0], -a[1:4]
    bw, bv = b[0], b[1:4]
    return ca.vertcat(aw * bw - ca.dot(av, bv), aw * bv + bw * av + ca.cross(av, bv))


def target_quaternion(angle_deg: float) -> np.ndarray:
    """The attitude reached by a pitch rotation of ``angle_deg`` about body y."""
    h = math.radians(angle_deg) / 2
    return np.array([math.cos(h), 0.0, math.sin(h), 0.0])


@dataclass
class Setup:
    study: Study
    vehicle: Vehicle
    model: Model
    scenario: Scenario
    functions: ScenarioFunctions
    x0: np.ndarray
    ode: ca.Function
    kernel: str
    kernels: Kernels  # the compiled kernels: replays run on them whatever ``kernel`` the NLP uses
    say: Any = None  # progress messages (compiling)
    # (substeps, scenario shape, Phi): made once, shared by copies of the setup for the same grid
    _interval: tuple[int, Any, ca.Function] | None = None
    # (scenario shape, exact Hessian, F): the collocation right-hand side, made once likewise
    _collocation: tuple[Any, bool, ca.Function] | None = None


def setup(v: Vehicle, st: Study, kernel: str = "compiled", say=None) -> Setup:
    """The study's vehicle, scenario, compiled kernels and initial state, with the ODE in form ``kernel``."""

    if kernel not in KERNELS:
        raise ConfigError(f"--kernel: expected one of {', '.join(KERNELS)}, got {kernel!r}")
    vs = study_vehicle(v)
    sc = parse_scenario(st.name, dict(st.base), vs, param_sizes(vs))
    k = kernels_prepare(vs, derivatives=kernel == "external")
    m = k.model
    if kernel == "external":
        ode = k.external("ode", derivatives=True)
    else:
        ode = ca.Function(f"{m.name}_ode", [m.x, m.u, m.p], [m.xdot], ["x", "u", "p"], ["xdot"])
    fns = scenario_functions(m, sc)
    x0 = initial_state(m, sc, fns)
    s = Setup(st, vs, m, sc, fns, x0, ode, kernel, k, say)
    s.x0 = initial_state_at_start(s)
    return s


def control_inputs(s: Setup):
    """u(t, x, w, theta), p: the scenario's inputs (numbers ``theta``, :func:`~sloshgen.simulate.theta_of`)
    with the decision variable w (normalised) placed."""
    m = s.model
    st = s.study
    t = ca.MX.sym("t")
    x = ca.MX.sym("x", m.layout_x.size)
    w = ca.MX.sym("w")
    th = ca.MX.sym("theta", s.functions.theta.size)
    u, p = s.functions.shape.inputs(t, x, t, th)  # the base scenario holds no programme: tm unused
    ou = _offsets(m.layout_u)
    if st.control == "torque":
        o, _ = ou["T_e"]
        e = np.zeros(m.layout_u.size)
        e[o + 1] = st.bound
        u = u + ca.DM(e) * w
    else:
        b = s.scenario.burn
        assert b is not None  # a gimbal study runs on a burn (checked by study_from_config)
        Rb = thrust_body(b, w * math.radians(st.bound))
        TR = ca.cross(ca.DM(list(b.gimbal_point)), Rb)
        oR, _ = ou["R"]
        oT, _ = ou["T_R"]
        sel = np.ones(m.layout_u.size)
        sel[oR:oR + 3] = 0
        sel[oT:oT + 3] = 0
        put = ca.MX.zeros(m.layout_u.size)
        put[oR:oR + 3] = Rb
        put[oT:oT + 3] = TR
        u = u * ca.DM(sel) + put
    return ca.Function("ctrl", [t, x, w, th], [u, p], ["t", "x", "w", "theta"], ["u", "p"])


def model_rhs(s: Setup, ctrl: ca.Function, ode_call, t, x, w, theta):
    """F(t, x, w, theta) = f(x, stabilise(x, u, p), p) with ``(u, p) = ctrl(t, x, w, theta)``:
    system (2) with the scenario's inputs and Baumgarte terms, the ODE in form ``ode_call``."""
    u, p = ctrl(t, x, w, theta)
    return ode_call(x, s.functions.shape.stabilise(x, u, p, theta), p)


def rk4_interval(s: Setup, ode_call) -> ca.Function:
    """Phi(t0, h, x, w, theta): ``substeps`` RK4 steps of size h over one control interval."""
    m = s.model
    nx = m.layout_x.size
    ctrl = control_inputs(s)
    t0, h = ca.MX.sym("t0"), ca.MX.sym("h")
    X = ca.MX.sym("x", nx)
    W = ca.MX.sym("w")
    TH = ca.MX.sym("theta", s.functions.theta.size)

    def F(t, x):
        return model_rhs(s, ctrl, ode_call, t, x, W, TH)

    x = X
    mids = []
    for j in range(s.study.substeps):
        x = rk4_step(F, t0 + j * h, x, h)
        mids.append(x)
    # the states at the inner substeps too: the path bound holds at every RK4 step, not only at
    # the nodes, which halves the gaps a swing could peak in (2 substeps)
    inner = ca.horzcat(*mids[:-1]) if len(mids) > 1 else ca.MX.zeros(nx, 0)
    return ca.Function("Phi", [t0, h, X, W, TH], [x, inner], ["t0", "h", "x", "w", "theta"], ["xf", "inner"])


def interval_function(s: Setup) -> ca.Function:
    """Phi of the NLP in the setup's kernel form: the compiled interval with its generated
    Jacobian (``compiled``, built and cached on first use), else :func:`rk4_interval`."""
    if s._interval is None or s._interval[0] != s.study.substeps or s._interval[1] is not s.functions.shape:
        if s.kernel == "compiled":
            from . import interval

            m = s.model
            Phi, jac = interval.functions(s.ode, control_inputs(s), s.functions.shape.stabilise,
                                          m.layout_x.size, s.functions.theta.size, s.study.substeps)
            s._interval = (s.study.substeps, s.functions.shape, interval.prepare(m, Phi, jac, say=s.say))
        else:
            s._interval = (s.study.substeps, s.functions.shape, rk4_interval(s, s.ode))
    return s._interval[2]


def collocation_function(s: Setup) -> ca.Function:
    """F(t, x, w, theta) of the collocation NLP in the setup's kernel form: compiled with its
    derivatives (``compiled``; to second order for an exact Hessian), else an MX function calling
    the ODE in its form."""
    exact = s.study.hessian == "exact"
    if s._collocation is None or s._collocation[0] is not s.functions.shape or s._collocation[1] != exact:
        m = s.model
        ctrl = control_inputs(s)
        if s.kernel == "compiled":
            from . import collocation

            units = collocation.functions(s.ode, ctrl, s.functions.shape.stabilise, m.layout_x.size,
                                          s.functions.theta.size, exact)
            F = collocation.prepare(m, units, exact, say=s.say)
        else:
            t, x, w = ca.MX.sym("t"), ca.MX.sym("x", m.layout_x.size), ca.MX.sym("w")
            th = ca.MX.sym("theta", s.functions.theta.size)
            F = ca.Function("F", [t, x, w, th], [model_rhs(s, ctrl, s.ode, t, x, w, th)])
        s._collocation = (s.functions.shape, exact, F)
    return s._collocation[2]


def collocation_defects(F, C, X: list, times: list, h, w, theta) -> list:
    """The collocation equations of one interval (:mod:`sloshgen.collocation`): for each point
    j = 1..d, ``h F(t_j, X_j, w, theta) - sum_r C[r, j] X_r``, with ``X`` the interval's states
    X_0 .. X_d and ``times`` t_1 .. t_d."""
    return [h * F(times[j - 1], X[j], w, theta) - sum(float(C[r, j]) * X[r] for r in range(len(X)))
            for j in range(1, len(X))]


def collocation_guess(s: Setup, Phi, nodes: np.ndarray, w: np.ndarray, T: float, member: Member,
                      tau: np.ndarray) -> np.ndarray:
    """The free collocation states (intervals, d - 1, nx) of a warm start: each interval's node
    integrated by the shooting interval ``Phi`` to tau_1 .. tau_{d-1}."""
    st = s.study
    N, Msub = st.intervals, st.substeps
    hk = T / N
    return np.array([[np.array(Phi(st.start + k * hk, tj * hk / Msub, nodes[k], w[k], member.theta)[0]).ravel()
                      for tj in tau[1:-1]] for k in range(N)]).reshape(N, len(tau) - 2, nodes.shape[1])


def slosh_terms(s: Setup, x, t, theta=None, shape=None):
    """Per tank: lateral offset of r_da from the rest direction (m) and r-dot_da (m/s), body axes,
    rod length and bob mass, for the scenario numbers ``theta`` (default: the study's) of the
    scenario shape ``shape`` (default: the study's)."""
    m = s.model
    ox, ou, op = _offsets(m.layout_x), _offsets(m.layout_u), _offsets(m.layout_p)
    th = s.functions.theta if theta is None else theta
    u, p = (shape or s.functions.shape).inputs(t, x, t, th)
    out = []
    for tk in s.vehicle.tanks:
        o = ox[f"r_{tk.name}"][0]
        pd = p[op[f"rho_pd_{tk.name}"][0]: op[f"rho_pd_{tk.name}"][0] + 3]
        vd = u[ou[f"vd_{tk.name}"][0]: ou[f"vd_{tk.name}"][0] + 3]
        r_da = x[o:o + 3] - pd
        rd_da = x[ox[f"v_{tk.name}"][0]: ox[f"v_{tk.name}"][0] + 3] - vd
        n = ca.DM(list(tk.rest_direction))
        lateral = r_da - ca.dot(r_da, n) * n
        l = u[ou[f"l_{tk.name}"][0]]
        m_b = p[op[f"m_{tk.name}"][0]]
        out.append((tk, lateral, rd_da, l, m_b))
    return out


# ----------------------------------------------------------------------------------------------
# Rigid-body (frozen propellant) model and its optimum: the comparison and the warm start
# ----------------------------------------------------------------------------------------------


def rigid_properties(s: Setup, t):
    """Mass, centre of mass and inertia about it of the vehicle with the bobs frozen at rest."""
    v = s.vehicle
    m = s.model
    u, p = s.functions.inputs(t, ca.DM(s.x0), t)
    op = _offsets(m.layout_p)
    M = p[op["m_e"][0]]
    rc = p[op["rho_pe"][0]: op["rho_pe"][0] + 3]
    Jv = p[op["J_com"][0]: op["J_com"][0] + 6]
    J = ca.vertcat(ca.horzcat(Jv[0], Jv[3], Jv[4]), ca.horzcat(Jv[3], Jv[1], Jv[5]),
                   ca.horzcat(Jv[4], Jv[5], Jv[2]))
    parts = [(M, rc, J)]
    ou = _offsets(m.layout_u)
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


def rigid_torque(s: Setup, w, t, com, u):
    """Body-axes moment about the centre of mass produced by the normalised control w."""
    st = s.study
    if st.control == "torque":
        return ca.vertcat(0, st.bound * w, 0)
    b = s.scenario.burn
    assert b is not None
    Rb = thrust_body(b, w * math.radians(st.bound))
    return ca.cross(ca.DM(list(b.gimbal_point)) - com, Rb)


@dataclass
class Solution:
    T: float
    t_nodes: np.ndarray
    x: np.ndarray  # (intervals+1, nx) or rigid (intervals+1, 7)
    w: np.ndarray  # normalised controls (intervals,)
    stats: dict
    objective: float
    constraint_violation: float
    solve_s: float
    timings: dict = field(default_factory=dict)
    members: np.ndarray | None = None  # (members, intervals+1, nx): every member's nodes
    member_labels: tuple[str, ...] = ()

    @property
    def controls(self) -> np.ndarray:
        return self.w


def _ipopt_opts(exact_hessian: bool, max_iter: int, expand: bool = False) -> dict[str, Any]:
    o = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
         "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": max_iter, "expand": expand,
         "show_eval_warnings": False,  # a NaN at a trial point is IPOPT's to handle (it backtracks)
         # MUMPS with AMD ordering: IPOPT's own linear algebra 15 % faster on the slew and half
         # the time per iteration on the robust ensemble than its automatic choice
         "ipopt.mumps_pivot_order": 0}
    if not exact_hessian:
        o["ipopt.hessian_approximation"] = "limited-memory"
    return o


def solve_rigid(s: Setup, abrupt: bool = False) -> Solution:
    """The manoeuvre for the rigid body (propellant frozen at rest), same grid, cost and bounds;
    ``abrupt``: minimum time without rate limit and with a token effort weight (bang-bang)."""
    st = s.study
    if abrupt:
        st = replace(st, free_time=True, rate_bound=None, effort_weight=1e-4)
        s = replace(s, study=st)
    N, Msub = st.intervals, st.substeps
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
    sol = _solve_ms(s, Phi, 7, [Member("nominal", np.zeros(0), x0)], N, Msub, T_guess,
                    terminal=lambda xN, tN, th: ca.vertcat(quat_conj_mul(ca.DM(qT), xN[0:4])[1:4], xN[4:7]),
                    soft=None, warm=None, exact_hessian=True, scale=np.ones(7))
    return sol


def _rigid_time_guess(s: Setup) -> float:
    """Bang-bang time of the rigid slew: 2 sqrt(theta J / T_max)."""
    st = s.study
    Mt, com, J, u = rigid_properties(s, ca.DM(st.start))
    Jyy = float(ca.evalf(J[1, 1]))
    return 2 * math.sqrt(math.radians(abs(st.angle_deg)) * Jyy / st.bound)


@dataclass(frozen=True)
class Member:
    """One vehicle of the transcription: its label, scenario numbers theta and initial state."""

    label: str
    theta: np.ndarray
    x0: np.ndarray


def _solve_ms(s: Setup, Phi, nx, members: list[Member], N, Msub, T_guess, terminal, soft, warm,
              exact_hessian, scale, kernel: str = "mx", max_iter: int = 3000, path=None,
              colloc=None) -> Solution:
    """Multiple shooting NLP: controls w_k in [-1, 1] shared by every member, time T, and per
    member nodes z_k (x = scale * z). ``terminal(xN, tN, theta)``: equalities at the end;
    ``soft(xN, tN, theta)``: (cost, [(expr, lo, hi)]) at the end; ``path(xk, tk, theta)``:
    [(expr, lo, hi)] at every node after the first and at the inner RK4 steps (``Phi``'s second
    output: the states after each substep but the last). The control's rate bound holds between
    neighbouring intervals and from and to rest (zero) at the ends of the manoeuvre.

    ``colloc = (F, tau, C)``: Radau collocation (:mod:`sloshgen.collocation`) instead of shooting:
    per interval the collocation states at tau_1..tau_{d-1} are variables, the last point is the
    next node (Radau's continuity), F(t, x, w, theta) is collocated at each point and the path
    bound holds there; ``warm`` then carries the collocation states too."""
    st = s.study
    nm = len(members)
    Z = [[ca.MX.sym(f"z{i}_{k}", nx) for k in range(N + 1)] for i in range(nm)]
    nc = 0 if colloc is None else len(colloc[1]) - 2  # free collocation states per interval
    Zc = [[[ca.MX.sym(f"c{i}_{k}_{j}", nx) for j in range(nc)] for k in range(N)] for i in range(nm)]
    Wc = [ca.MX.sym(f"w{k}") for k in range(N)]
    sc = ca.DM(scale)
    if st.free_time:
        Tn = ca.MX.sym("Tn")  # T / T_guess
        T = Tn * T_guess
    else:
        Tn = None
        T = ca.DM(st.horizon)
    h = T / (N * Msub)
    g, lbg, ubg = [], [], []

    def add(expr, lo, hi):
        g.append(expr)
        n = expr.shape[0]
        lbg.extend(lo if isinstance(lo, list) else [lo] * n)
        ubg.extend(hi if isinstance(hi, list) else [hi] * n)

    J = 0
    if st.rate_bound is not None:  # rate from rest, between intervals, back to rest
        ext = [0.0] + Wc + [0.0]
        for k in range(N + 1):
            add((ext[k + 1] - ext[k]) * st.bound / (T / N), -st.rate_bound, st.rate_bound)
    for i, mb in enumerate(members):
        th = ca.DM(mb.theta)
        add(Z[i][0] * sc - ca.DM(mb.x0), 0.0, 0.0)
        for k in range(N):
            xk = Z[i][k] * sc
            if colloc is None:
                xn, inner = Phi(st.start + k * Msub * h, h, xk, Wc[k], th)
                add((xn - Z[i][k + 1] * sc) / sc, 0.0, 0.0)
                points = [(inner[:, j], st.start + (k * Msub + j + 1) * h) for j in range(inner.shape[1])]
                points.append((Z[i][k + 1] * sc, st.start + (k + 1) * Msub * h))
            else:
                F, tau, C = colloc
                hk = T / N
                X = [xk] + [z * sc for z in Zc[i][k]] + [Z[i][k + 1] * sc]
                points = [(X[j], st.start + (k + tau[j]) * hk) for j in range(1, len(X))]
                for defect in collocation_defects(F, C, X, [tp for _, tp in points], hk, Wc[k], th):
                    add(defect / sc, 0.0, 0.0)
            if path is not None:
                for xp, tp in points:
                    for expr, lo, hi in path(xp, tp, th):
                        add(expr, lo, hi)
        xN = Z[i][N] * sc
        add(terminal(xN, st.start + T, th), 0.0, 0.0)
        if soft is not None:
            cost, cons = soft(xN, st.start + T, th)
            J = J + cost
            for expr, lo, hi in cons:
                add(expr, lo, hi)
    effort = sum(Wc[k] ** 2 * (T / N) for k in range(N))
    J = J + st.effort_weight * effort
    if st.free_time:
        J = J + T
    opti_vars = ca.vertcat(*[z for zi in Z for z in zi], *[c for ci in Zc for ck in ci for c in ck], *Wc,
                           *([Tn] if Tn is not None else []))
    nlp: dict[str, Any] = {"x": opti_vars, "f": J, "g": ca.vertcat(*g)}
    t_build = time.perf_counter()
    opts = _ipopt_opts(exact_hessian, max_iter, expand=kernel == "sx")
    if colloc is not None:  # METIS: on the collocation NLP AMD's orderings cost IPOPT 2 to 5 times
        opts["ipopt.mumps_pivot_order"] = 5  # the time per iteration and more iterations
    solver = ca.nlpsol("solver", "ipopt", nlp, opts)
    t_build = time.perf_counter() - t_build
    nv = opti_vars.shape[0]
    lbx = -np.inf * np.ones(nv)
    ubx = np.inf * np.ones(nv)
    o = nm * (N + 1) * nx + nm * N * nc * nx  # nodes, collocation states, then the controls
    lbx[o:o + N] = -1.0
    ubx[o:o + N] = 1.0
    if Tn is not None:
        lbx[-1] = 0.05
        ubx[-1] = st.horizon / T_guess
    tail = [np.ones(1)] if Tn is not None else []
    if warm is None:
        z0 = np.concatenate([np.asarray(mb.x0) / scale for mb in members for _ in range(N + 1 + N * nc)]
                            + [np.zeros(N)] + tail)
    else:
        wx, ww, wT = warm[:3]  # wx: (members, N + 1, nx), or (N + 1, nx) for one member
        wx = np.asarray(wx).reshape(nm, N + 1, nx)
        wc = np.asarray(warm[3]).reshape(nm, N, nc, nx) if nc else np.zeros((0, nx))
        z0 = np.concatenate([(wx / scale).ravel(), (wc / scale).ravel(), ww]
                            + ([np.array([wT / T_guess])] if Tn is not None else []))
    t_start = time.perf_counter()
    res = solver(x0=z0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    wall = time.perf_counter() - t_start
    stats = solver.stats()
    zopt = np.array(res["x"]).ravel()
    xs = zopt[:nm * (N + 1) * nx].reshape(nm, N + 1, nx) * scale
    ws = zopt[o:o + N]
    Topt = float(zopt[-1] * T_guess) if Tn is not None else st.horizon
    gval = np.array(res["g"]).ravel()
    lb, ub = np.array(lbg), np.array(ubg)
    viol = float(np.max(np.maximum(0, np.maximum(lb - gval, gval - ub)))) if gval.size else 0.0
    keep = {k: stats[k] for k in ("return_status", "success", "iter_count") if k in stats}
    timings: dict[str, Any] = {"build_s": t_build}
    for fn in ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l"):
        if f"n_call_{fn}" in stats and stats[f"n_call_{fn}"]:
            timings[fn] = {"calls": int(stats[f"n_call_{fn}"]), "total_s": float(stats[f"t_wall_{fn}"]),
                           "per_call_ms": 1e3 * float(stats[f"t_wall_{fn}"]) / stats[f"n_call_{fn}"]}
    return Solution(Topt, st.start + np.linspace(0, Topt, N + 1), xs[0], ws, keep,
                    float(res["f"]), viol, wall, timings, members=xs,
                    member_labels=tuple(mb.label for mb in members))


# ----------------------------------------------------------------------------------------------
# The slosh-aware problem
# ----------------------------------------------------------------------------------------------


def initial_guess_from(s: Setup, Phi, w: np.ndarray, T: float, member: Member | None = None) -> np.ndarray:
    """Nodes of the multiple-shooting NLP from integrating controls ``w`` over horizon ``T``."""
    st = s.study
    N, Msub = st.intervals, st.substeps
    mb = member or nominal_member(s)
    h = T / (N * Msub)
    xs = [mb.x0]
    for k in range(N):
        xs.append(np.array(Phi(st.start + k * Msub * h, h, xs[-1], w[k], mb.theta)[0]).ravel())
    return np.array(xs)


def state_scale(m, xs: np.ndarray) -> np.ndarray:
    """Per-state scaling of the NLP: the largest magnitude along ``xs`` (any leading axes), at least 1."""
    nat = np.ones(m.layout_x.size)
    xs = np.asarray(xs).reshape(-1, m.layout_x.size)
    return np.maximum(nat, np.max(np.abs(xs), axis=0))


def nominal_member(s: Setup) -> Member:
    """The study's own vehicle: its scenario numbers and initial state."""
    return Member("nominal", s.functions.theta, s.x0)


def ensemble(s: Setup) -> list[Member]:
    """The members of a robust study: the nominal, then per dispersion the vehicle with that entry
    at -k and +k standard deviations (k = ``ensemble_sigma``; a uniform one at its low and high
    end, a truncated normal clipped to its bounds); each member's numbers as theta, its initial
    state (the pendulums at rest at their own rod length) from the scenario it makes."""
    from .mission.dispersions import add_offset, copy_table

    st = s.study
    out = [nominal_member(s)]
    for d in st.dispersions:
        if d.distribution == "uniform":
            offsets = (d.low, d.high)
        else:
            k = st.ensemble_sigma * d.sigma
            offsets = (-k, k) if d.distribution == "normal" else (max(-k, d.low), min(k, d.high))
        for off in offsets:
            raw = copy_table(st.base)
            add_offset(raw, d.target, off)
            sc = parse_scenario(f"{st.name}_member", raw, s.vehicle, param_sizes(s.vehicle))
            fns = scenario_functions(s.model, sc)
            if fns.shape is not s.functions.shape:
                raise ConfigError(f"study.{st.name}.dispersion: {d.target} changes the scenario's shape")
            out.append(Member(f"{d.target} {off:+g}", fns.theta, initial_state(s.model, sc, fns)))
    return out


def _slosh_path(s: Setup):
    """Every deflection within ``slosh_max_deg``: |lateral offset|^2 / (l sin theta_max)^2 <= 1."""
    lim = math.sin(math.radians(s.study.slosh_max_deg)) ** 2
    x, t = ca.MX.sym("x", s.model.layout_x.size), ca.MX.sym("t")
    th = ca.MX.sym("theta", s.functions.theta.size)
    terms = slosh_terms(s, x, t, th)
    # one SX function per point: one call node in the NLP's graph instead of a few dozen MX nodes
    # (a third of the constraint Jacobian's time in CasADi's virtual machine)
    f = ca.Function("slosh_path", [x, t, th], [ca.vertcat(*[ca.sumsqr(lat) / (l ** 2 * lim)
                                                             for tk, lat, rd, l, mb in terms])]).expand()

    def path(xk, tk, theta):
        return [(f(xk, tk, theta), -ca.inf, 1.0)]
    return path


def end_conditions(s: Setup):
    """``terminal(xN, tN, theta)``: the equalities at the end of the manoeuvre, and
    ``soft(xN, tN, theta)``: (cost, [(expr, lo, hi)]), for the study's ``terminal`` mode: "hard"
    (at the target at rest, slosh within its boxes), "bounds" (every member within the pointing,
    rate and slosh bounds) or "soft" (terminal error and slosh energy in the cost)."""
    st = s.study
    m = s.model
    ox = _offsets(m.layout_x)
    qT = target_quaternion(st.angle_deg)
    oq, ow = ox["q"][0], ox["omega"][0]

    def attitude_rate(xN):
        return ca.vertcat(quat_conj_mul(ca.DM(qT), xN[oq:oq + 4])[1:4], xN[ow:ow + 3])

    pos = math.sin(math.radians(st.slosh_deg))
    rate = math.radians(st.slosh_rate_deg)
    if st.terminal == "hard":
        def terminal(xN, tN, th):
            return attitude_rate(xN)

        def soft(xN, tN, th):
            cons = []
            for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
                cons.append((lat / l, [-pos] * 3, [pos] * 3))
                cons.append((rd / l, [-rate] * 3, [rate] * 3))
            return 0, cons
    elif st.terminal == "bounds":  # every member within the bounds: squared norms (smooth) over
        def terminal(xN, tN, th):  # the squared bound, so IPOPT's absolute tolerance is relative
            return ca.MX.zeros(0, 1)

        def soft(xN, tN, th):
            e = attitude_rate(xN)
            cons = [(ca.sumsqr(e[0:3]) / math.sin(math.radians(st.pointing_deg) / 2) ** 2, -ca.inf, 1.0),
                    (ca.sumsqr(e[3:6]) / math.radians(st.pointing_rate_deg) ** 2, -ca.inf, 1.0)]
            for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
                cons.append((ca.sumsqr(lat) / (l * pos) ** 2, -ca.inf, 1.0))
                cons.append((ca.sumsqr(rd) / (l * rate) ** 2, -ca.inf, 1.0))
            return 0, cons
    else:
        def terminal(xN, tN, th):
            return ca.MX.zeros(0, 1)

        def soft(xN, tN, th):
            err = attitude_rate(xN)
            cost = 0
            for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
                cost = cost + (ca.sumsqr(lat / l) / math.radians(st.slosh_deg) ** 2
                               + ca.sumsqr(rd / l) / math.radians(st.slosh_rate_deg) ** 2)
            # attitude in units of 0.01 deg, rate in 0.01 deg/s: terminal error dominates slosh
            cost = cost + ca.sumsqr(err[0:3]) / math.radians(0.005) ** 2 \
                + ca.sumsqr(err[3:6]) / math.radians(0.01) ** 2
            return cost, []
    return terminal, soft


def solve(s: Setup, rigid: Solution | None = None, max_iter: int = 3000,
          warm: Solution | None = None) -> tuple[Solution, Solution]:
    """The slosh-aware optimum (warm-started from the rigid one, which is returned too, or from
    ``warm``); a robust study solves for its whole :func:`ensemble` at once. A collocation study
    should be given the shooting optimum as ``warm`` (what :func:`sloshgen.optimize.run` does):
    from the rigid programme its free states start far outside the path bound."""
    st = s.study
    m = s.model
    N, Msub = st.intervals, st.substeps
    nx = m.layout_x.size
    rigid = rigid or solve_rigid(s)
    Phi = interval_function(s)
    start = warm or rigid
    T0 = start.T
    members = ensemble(s) if st.robust else [nominal_member(s)]
    warm_x = np.array([initial_guess_from(s, Phi, start.w, T0, mb) for mb in members])
    scale = state_scale(m, warm_x)
    terminal, soft = end_conditions(s)
    warm_all: tuple = (warm_x, start.w, T0)
    colloc = None
    if st.transcription == "radau":
        from .collocation import radau

        tau, C, _ = radau(st.degree)
        colloc = (collocation_function(s), tau, C)
        warm_all += (np.array([collocation_guess(s, Phi, wx, start.w, T0, mb, tau)
                               for wx, mb in zip(warm_x, members)]),)
    sol = _solve_ms(s, Phi, nx, members, N, Msub, T0, terminal, soft, warm_all,
                    exact_hessian=st.hessian == "exact", scale=scale, kernel=s.kernel, max_iter=max_iter,
                    path=_slosh_path(s), colloc=colloc)
    return sol, rigid


# ----------------------------------------------------------------------------------------------
# Replay through the simulator, comparison with the rigid-body programme
# ----------------------------------------------------------------------------------------------


def replay_scenario(s: Setup, sol: Solution, integrator: str):
    """The scenario that flies the control programme ``sol.w`` (held per interval), from t = 0
    (the manoeuvre starts at ``study.start``) to ``coast_after`` seconds past its end."""
    name, raw = replay_table(s, sol, integrator)
    return parse_scenario(name, raw, s.vehicle, param_sizes(s.vehicle))


def replay_table(s: Setup, sol: Solution, integrator: str) -> tuple[str, dict]:
    """The raw scenario table of :func:`replay_scenario` and its name."""
    st = s.study
    N, Msub = st.intervals, st.substeps
    h = sol.T / (N * Msub)
    n_start = st.start / h
    aligned = abs(n_start - round(n_start)) <= 1e-9 * max(1.0, n_start)
    if aligned:  # outputs at the RK4 steps: the nodes are output times
        out = h
        n_total = int(round(st.start / h)) + N * Msub + int(math.ceil(st.coast_after / h - 1e-9))
    elif integrator == "rk4":
        raise ConfigError(f"study.{st.name}: the start {st.start} s is not on the RK4 grid "
                          f"(h = {h:g} s); replay with dop853")
    else:  # a free-time programme off the grid: a fine output grid, switches stay exact (DOP853
        out = 0.005  # restarts at every switch)
        n_total = int(math.ceil((st.start + sol.T + st.coast_after) / out - 1e-9))
    times = [0.0] + [st.start + k * sol.T / N for k in range(N + 1)]
    raw = dict(st.base)
    raw.update({"duration": n_total * out, "output_step": out, "step": h if aligned else out,
                "integrator": integrator, "rtol": 1e-11, "atol": 1e-11})
    if st.control == "torque":
        vals = [[0.0, 0.0, 0.0]] + [[0.0, st.bound * float(w), 0.0] for w in sol.w] + [[0.0, 0.0, 0.0]]
        raw["inputs"] = dict(raw.get("inputs", {}), T_e={"t": times, "value": vals, "interpolation": "hold"})
    else:
        vals = [[0.0, 0.0]] + [[st.bound * float(w), 0.0] for w in sol.w] + [[0.0, 0.0]]
        raw["burn"] = dict(raw["burn"], gimbal_deg={"t": times, "value": vals, "interpolation": "hold"})
    if st.start == 0.0:  # a program starting at 0: drop the leading zero segment
        times = times[1:]
        vals = vals[1:]
        prog = {"t": times, "value": vals, "interpolation": "hold"}
        if st.control == "torque":
            raw["inputs"]["T_e"] = prog
        else:
            raw["burn"]["gimbal_deg"] = prog
    return f"{st.name}_replay", raw


@dataclass
class Replay:
    run: object
    derived: object
    metrics: dict


def replay(s: Setup, sol: Solution, integrator: str = "dop853") -> Replay:
    """Replay the programme of ``sol`` through the simulator (``integrator``) and measure it."""
    from .results import evaluate
    from .simulate import run

    k = s.kernels
    sc = replay_scenario(s, sol, integrator)
    r = run(s.vehicle, sc, kernels=k)
    d = evaluate(r, k.external("invariants"))
    st = s.study
    t = r.trajectory.t
    end = st.start + sol.T
    after = t >= end - 1e-9
    i_end = int(np.argmin(np.abs(t - end)))
    qT = target_quaternion(st.angle_deg)
    ox = _offsets(r.model.layout_x)
    oq, ow = ox["q"][0], ox["omega"][0]
    q = r.trajectory.x[i_end, oq:oq + 4]
    err = np.array(quat_conj_mul(ca.DM(qT), ca.DM(q))).ravel()
    metrics = {
        "attitude_error_deg_at_end": float(2 * math.degrees(math.asin(min(1.0, float(np.linalg.norm(err[1:4])))))),
        "rate_deg_s_at_end": float(math.degrees(np.linalg.norm(r.trajectory.x[i_end, ow:ow + 3]))),
        "max_rate_deg_s_after": float(math.degrees(np.max(np.linalg.norm(r.trajectory.x[after, ow:ow + 3], axis=1)))),
    }
    during = (t >= st.start - 1e-9) & (t <= end + 1e-9)
    for tk in s.vehicle.tanks:
        th = d.get(f"deflection_{tk.name}")
        metrics[f"deflection_deg_at_end_{tk.name}"] = float(th[i_end])
        metrics[f"max_deflection_deg_during_{tk.name}"] = float(np.max(th[during]))
        metrics[f"max_deflection_deg_after_{tk.name}"] = float(np.max(th[after]))
    # nodes of the optimised trajectory against the replay at the same times
    N = st.intervals
    node_t = st.start + np.arange(N + 1) * sol.T / N
    idx = np.searchsorted(t, node_t - 1e-9)
    on_grid = np.all(idx < t.size) and np.max(np.abs(t[np.minimum(idx, t.size - 1)] - node_t)) < 1e-9
    if sol.x.shape[1] == r.trajectory.x.shape[1] and on_grid:
        scale = np.maximum(1.0, np.max(np.abs(sol.x), axis=0))
        metrics["max_node_difference"] = float(np.max(np.abs(r.trajectory.x[idx] - sol.x) / scale))
    return Replay(r, d, metrics)


def initial_state_at_start(s: Setup) -> np.ndarray:
    """The state at ``study.start`` of the base scenario flown without control (propellant at rest)."""
    if s.study.start == 0.0:
        return s.x0
    from .simulate import run

    raw = dict(s.study.base, duration=s.study.start, output_step=s.study.start, rtol=1e-12, atol=1e-12)
    sc = parse_scenario(f"{s.study.name}_approach", raw, s.vehicle, param_sizes(s.vehicle))
    return run(s.vehicle, sc, kernels=s.kernels).trajectory.x[-1]


# ----------------------------------------------------------------------------------------------
# Robust studies: the programme flown by every dispersed vehicle of a Monte Carlo set
# ----------------------------------------------------------------------------------------------


def terminal_measures(s: Setup, shape) -> ca.Function:
    """(x, t, theta) -> [attitude error (deg), rate (deg/s), then per tank deflection (deg) and
    r-dot_da across the rod / l (deg/s)]: the quantities a robust study bounds at the end, for
    the numbers theta of scenario shape ``shape``."""
    m = s.model
    ox = _offsets(m.layout_x)
    x = ca.MX.sym("x", m.layout_x.size)
    t = ca.MX.sym("t")
    th = ca.MX.sym("theta", len(shape.theta_names))
    qT = target_quaternion(s.study.angle_deg)
    e = quat_conj_mul(ca.DM(qT), x[ox["q"][0]:ox["q"][0] + 4])
    d = 180 / math.pi
    out = [2 * d * ca.asin(ca.fmin(1, ca.norm_2(e[1:4]))), d * ca.norm_2(x[ox["omega"][0]:ox["omega"][0] + 3])]
    for tk, lat, rd, l, mb in slosh_terms(s, x, t, th, shape):
        out += [d * ca.asin(ca.fmin(1, ca.norm_2(lat) / l)), d * ca.norm_2(rd) / l]
    return ca.Function("terminal_measures", [x, t, th], [ca.vertcat(*out)])


def dispersed_check(s: Setup, sol: Solution, runs: int, seed: int = 0, threads: int = 2,
                    say=lambda msg: None) -> dict:
    """Fly ``sol``'s programme on ``runs`` vehicles drawn from the study's dispersions (the Monte
    Carlo engine, DOP853 at rtol 1e-11) and measure each at the end of the manoeuvre against the
    study's terminal bounds: the fraction within all of them, and percentiles of each measure."""
    from .mission.dispersions import Study as DispersionStudy
    from .montecarlo import engine_library, integrate_batch

    st = s.study
    name, raw = replay_table(s, sol, "dop853")
    dstudy = DispersionStudy(name, {}, st.dispersions, (), runs)
    lib, digest = engine_library(s.vehicle, dstudy, raw, say=say)
    b = integrate_batch(s.vehicle, raw, dstudy, seed, list(range(runs)), lib, digest, threads)
    if b.xs is None or len(b.live) < runs or np.any(b.status):
        failed = runs - (0 if b.status is None else int(np.sum(np.asarray(b.status) == 0)))
        raise RunError(f"study.{st.name}: {failed} of {runs} dispersed replays failed")
    sc = b.worker.base
    t = np.linspace(0.0, sc.duration, b.xs.shape[1])
    end = st.start + sol.T
    i_end = int(np.argmin(np.abs(t - end)))
    f = terminal_measures(s, b.worker.functions.shape)
    vals = np.array([np.array(f(b.xs[i, i_end], t[i_end], b.thetas[i])).ravel() for i in range(runs)])
    bounds = [st.pointing_deg, st.pointing_rate_deg] + [st.slosh_deg, st.slosh_rate_deg] * len(s.vehicle.tanks)
    names = ["attitude_error_deg", "rate_deg_s"] + [f"{a}_{tk.name}" for tk in s.vehicle.tanks
                                                    for a in ("deflection_deg", "deflection_rate_deg_s")]
    ok = np.all(vals <= np.array(bounds) * (1 + 1e-9), axis=1)
    return {"runs": runs, "seed": seed, "within_all_bounds": float(np.mean(ok)),
            "end_time_s": float(t[i_end]),
            "measures": {n: {"bound": bd, "p50": float(np.percentile(vals[:, j], 50)),
                             "p95": float(np.percentile(vals[:, j], 95)), "max": float(np.max(vals[:, j])),
                             "within": float(np.mean(vals[:, j] <= bd * (1 + 1e-9)))}
                         for j, (n, bd) in enumerate(zip(names, bounds))},
            "values": vals}
