"""The model under a scenario: the scenario functions that feed the kernels, built in CasADi
and generated to C for the engines (no integrator here).

The right-hand side of every engine is the compiled ``<model>_ode`` kernel (eqs. (1)/(2)), fed by
small functions built from the scenario. Every number of the scenario they
read (program knots and values, parameter overrides, Baumgarte gains, the burn's numbers) is the
runtime vector ``theta`` (:func:`sloshgen.dynamics.theta.theta_of`), so they are built once per scenario *shape*
(:class:`ScenarioShape`) and serve every scenario of it:

* ``inputs(t, x, tm, theta) -> (u, p)``: the programs of forces and moments (given in body axes,
  turned into the model's frame), the burn (thrust from the drain rates and the gimbal program, the
  fill model's mass properties, rod lengths l(t), l-dot, l-ddot and suspension-point motion, all
  differentiated exactly, and the slosh damping at each fill level), parameter overrides;
* ``stabilise(x, u, p, theta) -> u``: Baumgarte stabilisation of the rod constraints. The kernel enforces
  the twice-differentiated constraint (eqs. (22)-(27)) through l l-ddot + l-dot^2 only (a test
  shows xdot depends on l, l-dot, l-ddot only through that sum), so replacing l-ddot by
  l-ddot - (2 alpha c' + beta^2 c) / l, with c = (|r_da|^2 - l^2) / 2, makes the coupled system
  obey c'' + 2 alpha c' + beta^2 c = 0 exactly, rod tension and its reaction on the body included;
* ``project(x, u, p) -> x``: projection onto the constraints after a step: each r_da scaled to
  length l, its rate made consistent (r_da . r-dot_da = l l-dot), the direction cosines
  re-orthonormalised by two Newton polar iterations (X <- (3 X - X X^T X) / 2), a quaternion
  normalised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sloshgen.codegen.model import Model, default_values
from sloshgen.mission import fill
from sloshgen.mission.scenario import FORCE_INPUTS, Program, Scenario, ScenarioError

from .attitude import attitude_error, dcm_from_euler_321_sx, dcm_from_state
from .theta import map_numbers, shape_key, theta_of


def program_sx(prog: Program, t, tm):
    """A program as an SX expression of its (symbolic) knots and values; a held (piecewise-constant)
    one is sampled at ``tm``, the middle of the integration segment, so a step never sees the
    value of the next interval; a linear one is held constant outside its table."""
    n = len(prog.t)
    cols = []
    for k in range(prog.width):
        vals = [row[k] for row in prog.value]
        expr = ca.SX(0) + vals[0]
        for j in range(1, n):
            if prog.hold:
                expr = expr + (vals[j] - vals[j - 1]) * (tm >= prog.t[j])
            else:
                seg = ca.fmin(ca.fmax(t, prog.t[j - 1]), prog.t[j]) - prog.t[j - 1]
                expr = expr + (vals[j] - vals[j - 1]) / (prog.t[j] - prog.t[j - 1]) * seg
        cols.append(expr)
    return ca.vertcat(*cols)


def thrust_body(burn, pitch, yaw=0.0):
    """The reactive force of a burn in body axes: R = v_e * total drain rate, gimballed by
    ``pitch`` (towards +z) and ``yaw`` (towards +y) in rad; floats, SX or MX."""
    thrust = burn.exhaust_velocity * sum(tf.flow for tf in burn.tanks.values())
    return thrust * ca.vertcat(ca.cos(pitch) * ca.cos(yaw), ca.cos(pitch) * ca.sin(yaw), ca.sin(pitch))


def offsets(layout) -> dict[str, tuple[int, int]]:
    """Offset and size of each named entry of a kernel layout (``x``, ``u`` or ``p``)."""
    return {e.name: (off, e.size) for e, off in layout.offsets()}


@dataclass(frozen=True)
class ScenarioShape:
    """The scenario functions of one scenario shape, with the scenario's numbers as the runtime
    input ``theta`` (:func:`sloshgen.dynamics.theta.theta_of`), so one build (and one C library) serves every scenario
    of the shape, e.g. every run of a Monte Carlo study:

    * ``inputs(t, x, tm, theta) -> (u, p)``, ``stabilise(x, u, p, theta) -> u_eff``,
      ``project(x, u, p) -> x`` (see the module docstring);
    * ``theta_names``: the scenario-table path of each entry of theta.
    """

    inputs: ca.Function
    stabilise: ca.Function
    project: ca.Function
    attitude: ca.Function  # x -> C (body -> inertial), column-major: how outputs read the state
    theta_names: tuple[str, ...]
    key: str
    inputs_use_x: bool = True  # False: u, p depend on time only (body axes), so a C loop may
    inputs_use_tm: bool = True  # reuse them between stages at one time (tm: held programs)
    #: closed loop: ``sc_measure(t, x, theta) -> y``, the controller's true measurements
    #: (attitude error e, body rates; :func:`measurement`); None for an open-loop scenario
    measure: ca.Function | None = None
    control_filters: tuple[str, ...] = ()  # the rate filters' kinds, in order
    control_delay: int = 0  # samples of computational delay
    control_lag: bool = False  # the actuator has a first-order lag
    inputs_use_t: bool = True  # False: u, p are constants of the run (computed once per run)
    stabilises: bool = True  # False: no Baumgarte terms, ``stabilise`` returns u as it is


@dataclass
class ScenarioFunctions:
    """A scenario's functions: its shape's, with its own theta."""

    shape: ScenarioShape
    theta: np.ndarray

    def inputs(self, t, x, tm):
        return self.shape.inputs(t, x, tm, self.theta)

    def stabilise(self, x, u, p):
        return self.shape.stabilise(x, u, p, self.theta)

    def project(self, x, u, p):
        return self.shape.project(x, u, p)


_SHAPES: dict[tuple[int, str], tuple[Model, ScenarioShape]] = {}


def scenario_functions(m: Model, sc: Scenario) -> ScenarioFunctions:
    """The scenario's inputs, Baumgarte stabilisation and projection (built once per shape and
    model in a process) with the scenario's theta."""
    names, theta = theta_of(sc)
    key = (id(m), shape_key(sc))
    if key not in _SHAPES:  # the model is kept with its shape, so its id is not reused
        _SHAPES[key] = (m, build_shape(m, sc, names, key[1]))
    return ScenarioFunctions(_SHAPES[key][1], theta)


def build_shape(m: Model, sc_numbers: Scenario, names: tuple[str, ...], key: str) -> ScenarioShape:
    """The four functions of a scenario shape, with ``sc_numbers``' numbers made the symbols theta."""
    th = ca.SX.sym("theta", len(names))
    it = iter(range(len(names)))
    sc = map_numbers(sc_numbers, lambda name, value: th[next(it)])
    t = ca.SX.sym("t")
    tm = ca.SX.sym("tm")
    x = ca.SX.sym("x", m.layout_x.size)
    inputs, up = _inputs(m, sc, t, x, tm, th)
    us = ca.SX.sym("u", m.layout_u.size)
    ps = ca.SX.sym("p", m.layout_p.size)
    stabilise = _stabilise(m, sc, x, us, ps, th)
    project = _project(m, x, us, ps)
    # the C driver passes plain dense arrays: every output must be dense (CasADi's C writes only
    # the structural non-zeros of a sparse output)
    for f in (inputs, stabilise, project):  # (sc_attitude is densified below)
        if not all(f.sparsity_out(k).is_dense() for k in range(f.n_out())):
            raise RuntimeError(f"{f.name()}: sparse output")
    attitude = ca.Function("sc_attitude", [x], [ca.densify(ca.reshape(dcm_from_state(m, x), 9, 1))], ["x"],
                           ["C"])
    measure = (ca.Function("sc_measure", [t, x, th], [ca.densify(measurement(m, sc, t, x, inputs, th))],
                           ["t", "x", "theta"], ["y"]) if sc.control is not None else None)
    return ScenarioShape(inputs, stabilise, project, attitude, names, key, bool(ca.depends_on(up, x)),
                         bool(ca.depends_on(up, tm)), measure, *control_shape(sc),
                         inputs_use_t=bool(ca.depends_on(up, t)), stabilises=sc.drift.baumgarte is not None)


def control_shape(sc: Scenario) -> tuple[tuple[str, ...], int, bool]:
    """What of a closed loop's controller is shape, not theta: its rate filters' kinds, its
    samples of delay, whether its actuator lags (nothing in open loop)."""
    c = sc.control
    return (tuple(f.kind for f in c.filters), c.delay, bool(c.lag)) if c else ((), 0, False)


def measurement(m: Model, sc: Scenario, t, x, inputs: ca.Function, th):
    """What a controller measures of the true state at time t (docs/control.md): the attitude
    error e of :func:`~sloshgen.dynamics.attitude.attitude_error` from the target attitude (its
    3-2-1 program at t) and the body rates in body axes, (e; omega_body); for a state-feedback law
    then each tank's coordinates of the linear model (:func:`tank_coordinates`)."""
    assert sc.control is not None
    ang = program_sx(sc.control.target_deg, t, t) * (math.pi / 180)
    C = dcm_from_state(m, x)
    e = attitude_error(dcm_from_euler_321_sx(ang[0], ang[1], ang[2]), C)
    o, _ = offsets(m.layout_x)["omega"]
    w = x[o:o + 3]
    body = m.vehicle.frame == "body"
    y = [e, w if body else ca.mtimes(C.T, w)]
    if sc.control.law == "state_feedback":
        u, p = inputs(t, x, t, th)
        y.append(tank_coordinates(m, x, u, p, C))
    return ca.vertcat(*y)


def tank_coordinates(m: Model, x, u, p, C):
    """Per tank (alpha, beta, alpha-dot, beta-dot): the bob's direction d = r_da / |r_da| as
    (n + alpha e1 + beta e2) / sqrt(1 + alpha^2 + beta^2), the coordinates of sloshgen.linearize,
    so alpha = (r_da . e1) / (r_da . n) and beta likewise, with their time derivatives from r-dot_da
    (relative to the body). n is where the bob hangs: against the specific force of the applied
    force (R + F_e), the tank's rest direction without one; (e1, e2) are
    :func:`sloshgen.codegen.slosh.transverse_basis` of n. Body axes throughout."""
    from sloshgen.codegen.slosh import transverse_basis

    v = m.vehicle
    ox, ou, op = offsets(m.layout_x), offsets(m.layout_u), offsets(m.layout_p)
    body = v.frame == "body"
    to_body = (lambda a: a) if body else (lambda a: ca.mtimes(C.T, a))
    force = to_body(u[ou["R"][0]:ou["R"][0] + 3] + u[ou["F_e"][0]:ou["F_e"][0] + 3])
    f = ca.norm_2(force)
    out = []
    for tk in v.tanks:
        rest = ca.DM(tk.rest_direction) / float(np.linalg.norm(tk.rest_direction))
        n = ca.if_else(f > 1e-12, -force / ca.fmax(f, 1e-300), rest)
        e1, e2 = transverse_basis(n)
        # the suspension point and its motion are body-axes inputs (as the projection reads them)
        pd = p[op[f"rho_pd_{tk.name}"][0]:op[f"rho_pd_{tk.name}"][0] + 3]
        vd = u[ou[f"vd_{tk.name}"][0]:ou[f"vd_{tk.name}"][0] + 3]
        rb = to_body(x[ox[f"r_{tk.name}"][0]:ox[f"r_{tk.name}"][0] + 3])
        rdb = to_body(x[ox[f"v_{tk.name}"][0]:ox[f"v_{tk.name}"][0] + 3])  # the relative derivative of r_pa
        r, rd = rb - pd, rdb - vd
        rn, r1, r2 = ca.dot(r, n), ca.dot(r, e1), ca.dot(r, e2)
        dn, d1, d2 = ca.dot(rd, n), ca.dot(rd, e1), ca.dot(rd, e2)
        out += [r1 / rn, r2 / rn, (d1 * rn - r1 * dn) / (rn * rn), (d2 * rn - r2 * dn) / (rn * rn)]
    return ca.vertcat(*out)


def actuator_output(ctl, t):
    """The actuator's output at time t inside a sample interval (docs/control.md): the held
    command, reached through the first-order lag from its output at the sample, exactly,
    a(t) = c + (a_k - c) exp(-(t - t_k) / tau); the command itself without a lag. ``ctl`` the
    (symbolic) controller, its held values those of the interval."""
    h = ctl.held
    cmd = ca.vertcat(*h[0:3])
    if not ctl.lag:
        return cmd
    return cmd + (ca.vertcat(*h[3:6]) - cmd) * ca.exp(-(t - h[6]) / ctl.tau)


def _inputs(m: Model, sc: Scenario, t, x, tm, th) -> tuple[ca.Function, ca.SX]:
    """``sc_inputs(t, x, tm, theta) -> (u, p)`` and the expression (u; p) it evaluates."""
    v = m.vehicle
    body = v.frame == "body"
    C = dcm_from_state(m, x)
    to_model = (lambda a: a) if body else (lambda a: ca.mtimes(C, a))
    d = default_values(v)
    uv = {k: ca.SX(ca.DM(val)) for k, val in d["u"].items()}
    for k in FORCE_INPUTS:
        uv[k] = ca.SX.zeros(3, 1)
    pv = {e.name: ca.SX(ca.DM(d["p"][e.name])) for e in m.layout_p.entries}
    for k, vals in sc.parameters.items():
        pv[k] = ca.SX(ca.vertcat(*vals))
    body_force = {k: program_sx(prog, t, tm) for k, prog in sc.inputs.items()}
    point = body_force.pop("R_point", None)
    if point is not None:  # R at a point of the body: its moment about p joins T_R (11)
        body_force["T_R"] = ca.cross(point, body_force.get("R", ca.SX.zeros(3, 1))) + body_force.get(
            "T_R", ca.SX.zeros(3, 1))
    if sc.control is not None and sc.control.acts_on == "moment":  # a pure couple, body axes
        body_force["T_e"] = body_force.get("T_e", ca.SX.zeros(3, 1)) + actuator_output(sc.control, t)
    for k, val in sc.rod_length.items():  # a constant rod: l-dot and l-ddot stay zero
        uv[f"l_{k}"] = ca.SX(val)
    zeta = {tk.name: tk.damping_ratio for tk in v.tanks}
    if sc.burn is not None:
        zeta = _burn(m, sc, t, tm, uv, pv, body_force)
    if v.damping:
        _damping(m, sc, uv, pv, body_force, zeta)
    for inp, val in body_force.items():
        uv[inp] = to_model(val)
    u = ca.vertcat(*[ca.reshape(uv[e.name], e.size, 1) for e in m.layout_u.entries])
    p = ca.vertcat(*[ca.reshape(pv[e.name], e.size, 1) for e in m.layout_p.entries])
    # the fill model and its time derivatives repeat subexpressions (tanh of the fill height,
    # the tank's mass): eliminated once here, every right-hand side of the C engine is cheaper
    up = ca.cse(ca.vertcat(u, p))
    u, p = up[:m.layout_u.size], up[m.layout_u.size:]
    inputs = ca.Function("sc_inputs", [t, x, tm, th], [ca.densify(u), ca.densify(p)],
                         ["t", "x", "tm", "theta"], ["u", "p"])
    return inputs, up


def _burn(m: Model, sc: Scenario, t, tm, uv: dict, pv: dict, body_force: dict) -> dict:
    """A burn's inputs into ``uv``, ``pv`` and ``body_force``: the fill model's mass properties,
    rod lengths and suspension points with their exact time derivatives, the thrust with its
    gimbal programme and moment; returns each tank's damping ratio at each fill level (the rate
    itself: :func:`_damping`)."""
    v = m.vehicle
    b = sc.burn
    assert b is not None
    for need in ("m_e", "rho_pe", "J_com"):
        if need not in pv:
            raise ScenarioError(f"scenario.{sc.name}.burn: the body parameter {need} is baked "
                                "into the kernels; a burn changes it (remove it from codegen.bake)")
    lateral = {tk.name: tk.suspension[1:] for tk in v.tanks}
    bp = fill.body_properties(b, t, lateral)
    pv["m_e"] = bp["m_e"]
    pv["rho_pe"] = ca.vertcat(*bp["rho_pe"])
    pv["J_com"] = ca.vertcat(*bp["J_com"])
    modes = fill.pendulums(b.tanks)
    for tk in v.tanks:
        k, j = modes[tk.name]
        sp = fill.slosh_parameters(b.tanks[k], fill.fill_height(b.tanks[k], t), j)
        l = sp["l"]
        dl = ca.jacobian(l, t)
        pd = ca.vertcat(sp["hinge"], tk.suspension[1], tk.suspension[2])
        vd = ca.jacobian(pd, t)
        pv[f"m_{tk.name}"] = sp["m1"]
        pv[f"rho_pd_{tk.name}"] = pd
        uv[f"l_{tk.name}"] = l
        uv[f"dl_{tk.name}"] = dl
        uv[f"ddl_{tk.name}"] = ca.jacobian(dl, t)
        uv[f"vd_{tk.name}"] = vd
        uv[f"ad_{tk.name}"] = ca.jacobian(vd, t)
    g_deg = program_sx(b.gimbal_deg, t, tm)
    if sc.control is not None and sc.control.acts_on == "gimbal":
        a = actuator_output(sc.control, t)  # pitch from the law's y axis, yaw from minus its z
        g_deg = g_deg + ca.vertcat(a[1], -a[2])
    g = g_deg * (math.pi / 180)
    Rb = thrust_body(b, g[0], g[1])
    zeta = {}
    for tk in v.tanks:
        k, j = modes[tk.name]
        tf = b.tanks[k]
        # SP-106's viscous damping is the first mode's; a higher mode keeps its tank's ratio
        zeta[tk.name] = (fill.damping_ratio_sp106(tf, fill.fill_height(tf, t),
                                                   _specific_force(Rb + body_force.get("F_e", 0), pv, v))
                         if tf.viscosity is not None and j == 1
                         else tf.damping_ratio if tf.damping_ratio is not None else tk.damping_ratio)
    body_force["R"] = Rb
    body_force["T_R"] = ca.cross(ca.vertcat(*b.gimbal_point), Rb) + body_force.get(
        "T_R", ca.SX.zeros(3, 1))
    return zeta


#: The specific force below which a bob is taken to feel none [m/s^2]: it keeps the damping rate's
#: derivative finite at zero force (sqrt(|a|) has none there) and moves c by a part in 10^9 at 1 mm/s^2.
A_FLOOR = 1e-18


def _total_mass(pv: dict, v):
    """The vehicle's mass: the body's and every bob's, as the scenario's parameters set them."""
    return pv["m_e"] + sum(pv[f"m_{tk.name}"] for tk in v.tanks)


def _specific_force(force, pv: dict, v):
    """|a| = |F_e + R| / total mass: the specific force of the non-gravitational forces, which is
    what a bob feels relative to a body in free fall (gravity accelerates both alike)."""
    return ca.norm_2(force) / _total_mass(pv, v)


def _damping(m: Model, sc: Scenario, uv: dict, pv: dict, body_force: dict, zeta: dict) -> None:
    """Each bob's damping rate c = 2 zeta omega with omega = sqrt(|a| / l), the pendulum's
    frequency under the specific force |a| it feels at that instant (the thrust or settling force
    and any external force, :func:`_specific_force`), so the ratio ``zeta`` the mission file states
    holds at every thrust level and at every fill level. Without a specific force there is no
    restoring force and no oscillation to damp: c = 0. A rate ``c_TANK`` the scenario sets is
    taken as given."""
    v = m.vehicle
    force = body_force.get("R", ca.SX.zeros(3, 1)) + body_force.get("F_e", ca.SX.zeros(3, 1))
    total = _total_mass(pv, v)
    a2 = ca.dot(force, force) / (total * total)  # not |F|^2: its derivative at F = 0 is 0/0
    for tk in v.tanks:
        if f"c_{tk.name}" in sc.parameters:
            continue
        z = zeta[tk.name]
        if isinstance(z, (int, float)) and z == 0.0:
            pv[f"c_{tk.name}"] = ca.SX(0.0)
            continue
        l = uv[f"l_{tk.name}"]
        # (a^2 + floor^2)^(1/4) - sqrt(floor): exactly 0 and smooth at a = 0
        pv[f"c_{tk.name}"] = 2 * z * (ca.sqrt(ca.sqrt(a2 + A_FLOOR ** 2) / l) - ca.sqrt(A_FLOOR / l))


def _stabilise(m: Model, sc: Scenario, x, us, ps, th) -> ca.Function:
    """``sc_stabilise(x, u, p, theta) -> u_eff``: Baumgarte, l-ddot rewritten (the module docstring)."""
    v = m.vehicle
    ou = offsets(m.layout_u)
    u_eff = ca.SX(us)
    if sc.drift.baumgarte is not None:
        alpha, beta = sc.drift.baumgarte
        inv = ca.Function("inv", [m.x, m.u, m.p], [m.invariants["rod_length"], m.invariants["rod_rate"]])
        c2, cd = inv(x, us, ps)
        for i, tk in enumerate(v.tanks):
            o_l, _ = ou[f"l_{tk.name}"]
            o_dd, _ = ou[f"ddl_{tk.name}"]
            u_eff[o_dd] = us[o_dd] - (2 * alpha * cd[i] + beta * beta * 0.5 * c2[i]) / us[o_l]
    stabilise = ca.Function("sc_stabilise", [x, us, ps, th], [ca.densify(u_eff)], ["x", "u", "p", "theta"],
                            ["u_eff"])
    return stabilise


def _project(m: Model, x, us, ps) -> ca.Function:
    """``sc_project(x, u, p) -> x``: onto |r_da| = l, r_da . r-dot_da = l l-dot and the attitude manifold."""
    v = m.vehicle
    body = v.frame == "body"
    ox, ou, op = offsets(m.layout_x), offsets(m.layout_u), offsets(m.layout_p)
    xn = ca.SX(x)
    if "q" in ox:
        o, _ = ox["q"]
        q = x[o:o + 4]
        xn[o:o + 4] = q / ca.norm_2(q)
    else:
        key = "E" if "E" in ox else "C"
        o, _ = ox[key]
        X = ca.reshape(x[o:o + 9], 3, 3)
        for _ in range(2):
            X = 1.5 * X - 0.5 * ca.mtimes([X, X.T, X])
        xn[o:o + 9] = ca.reshape(X, 9, 1)
    Cn = dcm_from_state(m, xn)
    to_m = (lambda a: a) if body else (lambda a: ca.mtimes(Cn, a))
    for tk in v.tanks:
        o_r, _ = ox[f"r_{tk.name}"]
        o_v, _ = ox[f"v_{tk.name}"]
        o_pd, _ = op[f"rho_pd_{tk.name}"]
        l = us[ou[f"l_{tk.name}"][0]]
        dl = us[ou[f"dl_{tk.name}"][0]]
        pd = to_m(ps[o_pd:o_pd + 3])
        vd = to_m(us[ou[f"vd_{tk.name}"][0]: ou[f"vd_{tk.name}"][0] + 3])
        r_da = x[o_r:o_r + 3] - pd
        r_da = l * r_da / ca.norm_2(r_da)
        rd_da = x[o_v:o_v + 3] - vd
        rd_da = rd_da - (ca.dot(r_da, rd_da) - l * dl) / (l * l) * r_da
        xn[o_r:o_r + 3] = pd + r_da
        xn[o_v:o_v + 3] = vd + rd_da
    return ca.Function("sc_project", [x, us, ps], [ca.densify(xn)], ["x", "u", "p"], ["x_proj"])
