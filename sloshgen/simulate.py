"""Simulation of a scenario with the compiled kernels.

The right-hand side is the compiled ``<model>_ode`` kernel, fed by small functions built from
the scenario with CasADi and generated to C for the engine. Every number of the scenario they
read (program knots and values, parameter overrides, Baumgarte gains, the burn's numbers) is the
runtime vector ``theta`` (:func:`theta_of`), so they are built once per scenario *shape*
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

Integrators: ``dop853`` (adaptive 8th order) and ``rk4`` (fixed step) run in the C engine
(:mod:`sloshgen.engine`), with :func:`integrate` (scipy's DOP853, CasADi's RK4) as the reference
they are tested against; ``cvodes`` (CasADi's SUNDIALS, BDF with the generated Jacobian).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model, default_values, quat_to_dcm

from .errors import RunError
from .mission import fill
from .mission.scenario import (
    FORCE_INPUTS,
    Burn,
    Drift,
    Program,
    Scenario,
    ScenarioError,
    TankFill,
    nominal_orbit,
)
from .rk4 import rk4_step

# ----------------------------------------------------------------------------------------------
# The scenario's numbers as a runtime vector theta
# ----------------------------------------------------------------------------------------------


def _map_numbers(sc: Scenario, f) -> Scenario:
    """``sc`` with every number the scenario functions read replaced by ``f(name, value)``: the
    programs' times and values, parameter overrides, Baumgarte gains and the burn's numbers.

    The one traversal behind :func:`theta_of` (the values, in this order) and the symbolic
    scenario the functions are built from, so the two can never disagree on the order.
    """
    def prog(where: str, pr: Program) -> Program:
        t = tuple(f(f"{where}.t[{k}]", a) for k, a in enumerate(pr.t))
        val = tuple(tuple(f(f"{where}.value[{k}][{j}]", a) for j, a in enumerate(row))
                    for k, row in enumerate(pr.value))
        return Program(t, val, pr.hold)

    def vec(where: str, xs) -> tuple:
        return tuple(f(f"{where}[{k}]", a) for k, a in enumerate(xs))

    inputs = {k: prog(f"inputs.{k}", pr) for k, pr in sorted(sc.inputs.items())}
    parameters = {k: vec(f"parameters.{k}", vals) for k, vals in sorted(sc.parameters.items())}
    baum = sc.drift.baumgarte
    drift = Drift(None if baum is None else vec("drift.baumgarte", baum), sc.drift.project)
    burn = None
    if sc.burn is not None:
        b = sc.burn
        tanks = {}
        for name, tf in b.tanks.items():
            w = f"burn.tank.{name}"
            tanks[name] = TankFill(*(f(f"{w}.{fld}", getattr(tf, fld))
                                     for fld in ("radius", "density", "bottom", "fill", "flow")),
                                   *(None if getattr(tf, fld) is None else f(f"{w}.{fld}", getattr(tf, fld))
                                     for fld in ("damping_ratio", "viscosity")))
        burn = Burn(f("burn.exhaust_velocity", b.exhaust_velocity),
                    vec("burn.gimbal_point", b.gimbal_point), prog("burn.gimbal_deg", b.gimbal_deg),
                    f("burn.dry_mass", b.dry_mass), vec("burn.dry_com", b.dry_com),
                    tuple(vec(f"burn.dry_inertia[{i}]", row) for i, row in enumerate(b.dry_inertia)),
                    tanks)
    rods = {k: f(f"rod_length.{k}", val) for k, val in sorted(sc.rod_length.items())}
    return replace(sc, inputs=inputs, parameters=parameters, drift=drift, burn=burn, rod_length=rods)


def theta_of(sc: Scenario) -> tuple[tuple[str, ...], np.ndarray]:
    """The names (scenario-table paths) and values of the scenario's runtime vector theta."""
    names: list[str] = []
    vals: list[float] = []

    def take(name, value):
        names.append(name)
        vals.append(float(value))
        return value

    _map_numbers(sc, take)
    return tuple(names), np.array(vals)


def shape_key(sc: Scenario) -> str:
    """What the scenario functions are built from, without the numbers (theta carries those):
    which inputs and programs (with their lengths and interpolation), parameters, burn, drift."""
    skeleton = _map_numbers(sc, lambda name, value: 0.0)
    skeleton = replace(skeleton, name="", description="", duration=0.0, output_step=0.0,
                       integrator="", rtol=0.0, atol=0.0, step=0.0, initial={}, sources={})
    return repr(skeleton)


# ----------------------------------------------------------------------------------------------
# Scenario functions in CasADi
# ----------------------------------------------------------------------------------------------


def _program_sx(prog: Program, t, tm):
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


def attitude_sx(m: Model, x):
    """C (body -> inertial components) from the state, in any of the model's conventions."""
    lay = {e.name: (off, e.size) for e, off in m.layout_x.offsets()}
    if "q" in lay:
        o, _ = lay["q"]
        return quat_to_dcm(x[o:o + 4])
    if "E" in lay:
        o, _ = lay["E"]
        return ca.reshape(x[o:o + 9], 3, 3).T
    o, _ = lay["C"]
    return ca.reshape(x[o:o + 9], 3, 3)


def _offsets(layout) -> dict[str, tuple[int, int]]:
    return {e.name: (off, e.size) for e, off in layout.offsets()}


@dataclass(frozen=True)
class ScenarioShape:
    """The scenario functions of one scenario shape, with the scenario's numbers as the runtime
    input ``theta`` (:func:`theta_of`), so one build (and one C library) serves every scenario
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
        _SHAPES[key] = (m, _build_shape(m, sc, names, key[1]))
    return ScenarioFunctions(_SHAPES[key][1], theta)


def _build_shape(m: Model, sc_numbers: Scenario, names: tuple[str, ...], key: str) -> ScenarioShape:
    th = ca.SX.sym("theta", len(names))
    it = iter(range(len(names)))
    sc = _map_numbers(sc_numbers, lambda name, value: th[next(it)])
    v = m.vehicle
    body = v.frame == "body"
    t = ca.SX.sym("t")
    tm = ca.SX.sym("tm")
    x = ca.SX.sym("x", m.layout_x.size)
    C = attitude_sx(m, x)
    to_model = (lambda a: a) if body else (lambda a: ca.mtimes(C, a))
    d = default_values(v)
    uv = {k: ca.SX(ca.DM(val)) for k, val in d["u"].items()}
    for k in FORCE_INPUTS:
        uv[k] = ca.SX.zeros(3, 1)
    pv = {e.name: ca.SX(ca.DM(d["p"][e.name])) for e in m.layout_p.entries}
    for k, vals in sc.parameters.items():
        pv[k] = ca.SX(ca.vertcat(*vals))
    body_force = {k: _program_sx(prog, t, tm) for k, prog in sc.inputs.items()}
    for k, val in sc.rod_length.items():  # a constant rod: l-dot and l-ddot stay zero
        uv[f"l_{k}"] = ca.SX(val)
    if sc.burn is not None:
        b = sc.burn
        for need in ("m_e", "rho_pe", "J_com"):
            if need not in pv:
                raise ScenarioError(f"scenario.{sc.name}.burn: the body parameter {need} is baked "
                                    "into the kernels; a burn changes it (remove it from codegen.bake)")
        lateral = {tk.name: tk.suspension[1:] for tk in v.tanks}
        bp = fill.body_properties(b, t, lateral)
        pv["m_e"] = bp["m_e"]
        pv["rho_pe"] = ca.vertcat(*bp["rho_pe"])
        pv["J_com"] = ca.vertcat(*bp["J_com"])
        for tk in v.tanks:
            sp = fill.slosh_parameters(b.tanks[tk.name], fill.fill_height(b.tanks[tk.name], t))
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
        g = _program_sx(b.gimbal_deg, t, tm) * (math.pi / 180)
        Rb = thrust_body(b, g[0], g[1])
        if v.damping:  # c = 2 zeta omega at the fill level, omega^2 = a / l (heavy-body frequency)
            a = ca.norm_2(Rb) / (pv["m_e"] + sum(pv[f"m_{tk.name}"] for tk in v.tanks))
            for tk in v.tanks:
                tf = b.tanks[tk.name]
                h = fill.fill_height(tf, t)
                zeta = (fill.damping_ratio_sp106(tf, h, a) if tf.viscosity is not None
                        else tf.damping_ratio if tf.damping_ratio is not None else tk.damping_ratio)
                pv[f"c_{tk.name}"] = 2 * zeta * ca.sqrt(a / uv[f"l_{tk.name}"])
        body_force["R"] = Rb
        body_force["T_R"] = ca.cross(ca.vertcat(*b.gimbal_point), Rb) + body_force.get(
            "T_R", ca.SX.zeros(3, 1))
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

    # Baumgarte: rewrite l-ddot (see the module docstring)
    us = ca.SX.sym("u", m.layout_u.size)
    ps = ca.SX.sym("p", m.layout_p.size)
    ou = _offsets(m.layout_u)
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

    # projection onto |r_da| = l, r_da . r-dot_da = l l-dot and the attitude manifold
    ox = _offsets(m.layout_x)
    op = _offsets(m.layout_p)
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
    Cn = attitude_sx(m, xn)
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
    project = ca.Function("sc_project", [x, us, ps], [ca.densify(xn)], ["x", "u", "p"], ["x_proj"])
    # the C driver passes plain dense arrays: every output must be dense (CasADi's C writes only
    # the structural non-zeros of a sparse output)
    for f in (inputs, stabilise, project):  # (sc_attitude is densified below)
        if not all(f.sparsity_out(k).is_dense() for k in range(f.n_out())):
            raise RuntimeError(f"{f.name()}: sparse output")
    attitude = ca.Function("sc_attitude", [x], [ca.densify(ca.reshape(attitude_sx(m, x), 9, 1))], ["x"],
                           ["C"])
    return ScenarioShape(inputs, stabilise, project, attitude, names, key, bool(ca.depends_on(up, x)),
                         bool(ca.depends_on(up, tm)))


# ----------------------------------------------------------------------------------------------
# Initial state from its physical description
# ----------------------------------------------------------------------------------------------


def euler_321(yaw, pitch, roll) -> np.ndarray:
    """Direction cosines (body to inertial) of yaw-pitch-roll (3-2-1) angles in radians."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll), math.sin(roll))
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def dcm_to_euler_321(C: np.ndarray) -> np.ndarray:
    """(yaw, pitch, roll) in rad, C = Rz(yaw) Ry(pitch) Rx(roll)."""
    return np.array([math.atan2(C[1, 0], C[0, 0]), -math.asin(max(-1.0, min(1.0, C[2, 0]))),
                     math.atan2(C[2, 1], C[2, 2])])


def dcm_to_quat(C: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of direction cosines ``C``."""
    w = math.sqrt(max(0.0, 1 + C[0, 0] + C[1, 1] + C[2, 2])) / 2
    if w > 1e-3:
        return np.array([w, (C[2, 1] - C[1, 2]) / (4 * w), (C[0, 2] - C[2, 0]) / (4 * w),
                         (C[1, 0] - C[0, 1]) / (4 * w)])
    k = int(np.argmax(np.diag(C)))
    i, j = (k + 1) % 3, (k + 2) % 3
    s = math.sqrt(1 + C[k, k] - C[i, i] - C[j, j]) * 2
    q = np.zeros(4)
    q[0] = (C[j, i] - C[i, j]) / s
    q[1 + k] = s / 4
    q[1 + i] = (C[i, k] + C[k, i]) / s
    q[1 + j] = (C[j, k] + C[k, j]) / s
    return q


def _deflected(n: np.ndarray, theta: float, phi: float):
    """Unit direction at angle theta from n, azimuth phi from the body y (or z) axis about n."""
    ref = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - ref.dot(n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    side = math.cos(phi) * e1 + math.sin(phi) * e2
    return math.cos(theta) * n + math.sin(theta) * side, -math.sin(theta) * n + math.cos(theta) * side


def initial_state(m: Model, sc: Scenario, fns: ScenarioFunctions) -> np.ndarray:
    """The state x(0) from the scenario's physical initial conditions, on the constraints."""
    v = m.vehicle
    ini = sc.initial
    C = euler_321(*(math.radians(a) for a in ini.get("attitude_deg", (0.0, 0.0, 0.0))))
    r_nominal, v_nominal = nominal_orbit(v)
    r = np.array(ini.get("position", r_nominal))
    vel = np.array(ini.get("velocity", v_nominal))
    w_b = np.array(ini.get("omega", (0.0, 0.0, 0.0)))
    provisional = np.zeros(m.layout_x.size)
    ox = _offsets(m.layout_x)
    vals: dict[str, np.ndarray] = {}
    body = v.frame == "body"
    if body:
        vals["rho_op"], vals["v_op"] = C.T @ r, C.T @ vel
        vals["omega"] = w_b
    else:
        vals["r_op"], vals["v_op"] = r, vel
        vals["omega"] = C @ w_b
    if "q" in ox:
        vals["q"] = dcm_to_quat(C)
    elif "E" in ox:
        vals["E"] = C.T.reshape(-1, order="F")
    else:
        vals["C"] = C.reshape(-1, order="F")
    for name, arr in vals.items():
        o, n = ox[name]
        provisional[o:o + n] = arr
    u, p = (np.array(a.full()).ravel() for a in fns.inputs(0.0, provisional, 0.0))
    ou, op = _offsets(m.layout_u), _offsets(m.layout_p)
    to_m = (lambda a: a) if body else (lambda a: C @ a)
    for tk in v.tanks:
        l = u[ou[f"l_{tk.name}"][0]]
        dl = u[ou[f"dl_{tk.name}"][0]]
        o = ou[f"vd_{tk.name}"][0]
        vd = u[o:o + 3] if body else C.T @ u[o:o + 3]
        o = op[f"rho_pd_{tk.name}"][0]
        pd = p[o:o + 3]
        theta, phi = (math.radians(a) for a in ini["deflection_deg"].get(tk.name, (0.0, 0.0)))
        rate = math.radians(ini["deflection_rate_deg"].get(tk.name, (0.0,))[0])
        dirn, ddir = _deflected(np.array(tk.rest_direction), theta, phi)
        vals[f"r_{tk.name}"] = to_m(pd + l * dirn)
        vals[f"v_{tk.name}"] = to_m(vd + l * rate * ddir + dl * dirn)
    x = provisional
    for name, arr in vals.items():
        o, n = ox[name]
        x[o:o + n] = arr
    return x


# ----------------------------------------------------------------------------------------------
# Integration
# ----------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    t: np.ndarray  # (K,)
    x: np.ndarray  # (K, nx)
    integrator: str
    stats: dict = field(default_factory=dict)


class SimulationError(RunError):
    """The integration (or the C driver) failed on a valid scenario."""


def rhs_function(ode: ca.Function, fns: ScenarioFunctions, nx: int) -> ca.Function:
    """F(t, x, tm) = xdot; ``tm`` is the middle of the current segment (for held programs)."""
    T = ca.MX.sym("t")
    Tm = ca.MX.sym("tm")
    X = ca.MX.sym("x", nx)
    u, p = fns.inputs(T, X, Tm)
    return ca.Function("F", [T, X, Tm], [ode(X, fns.stabilise(X, u, p), p)], ["t", "x", "tm"],
                       ["xdot"])


def rk4_step_function(F: ca.Function, fns: ScenarioFunctions, nx: int, h: float,
                      project: bool) -> ca.Function:
    """One classical RK4 step (then the projection, if asked): the C driver's scheme exactly."""
    T = ca.MX.sym("t")
    X = ca.MX.sym("x", nx)
    Tm = T + h / 2  # held programs are sampled at the middle of the step, as in the C driver
    xn = rk4_step(lambda t, x: F(t, x, Tm), T, X, h)
    if project:
        u, p = fns.inputs(T + h, xn, Tm)
        xn = fns.project(xn, u, p)
    return ca.Function("rk4_step", [T, X], [xn])


def _check_finite(t: float, x: np.ndarray) -> None:
    if not np.all(np.isfinite(x)):
        raise SimulationError(f"the state became non-finite at t = {t:.6g} s")


def _segmented(sc: Scenario, fns: ScenarioFunctions, t_out, xs, advance, tick) -> None:
    """Adaptive integration output step by output step, restarting at every kink of the programs
    (``advance(x, s0, s1)`` integrates one smooth segment), projecting at output times if asked."""
    bps = sc.breakpoints()
    x = xs[0].copy()
    for k in range(t_out.size - 1):
        a, b = t_out[k], t_out[k + 1]
        cuts = [a] + [c for c in bps if a < c < b] + [b]
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            x = advance(x, s0, s1)
        if sc.drift.project:
            u, p = fns.inputs(b, x, b)
            x = np.array(fns.project(x, u, p).full()).ravel()
        _check_finite(b, x)
        xs[k + 1] = x
        tick(k + 1)


def integrate(sc: Scenario, F: ca.Function, fns: ScenarioFunctions, x0: np.ndarray,
              ode_with_derivatives: ca.Function | None = None, progress=None) -> Trajectory:
    """Integrate x' = F(t, x) over the scenario's grid with its integrator (restarting at kinks)."""
    nx = x0.size
    K = sc.n_output
    t_out = np.linspace(0.0, sc.duration, K + 1)
    xs = np.empty((K + 1, nx))
    xs[0] = x0
    tick = progress or (lambda k: None)
    stats: dict = {}
    if sc.integrator == "rk4":
        step = rk4_step_function(F, fns, nx, sc.step, sc.drift.project)
        per = int(round(sc.output_step / sc.step))
        # the steps of one output interval in a single call: CasADi loops in its VM, not Python
        X, Tt = ca.MX.sym("x", nx), ca.MX.sym("t")
        stepx = ca.Function("rk4_stepx", [X, Tt], [step(Tt, X)])
        block = stepx.mapaccum("rk4_block", per)
        x = x0.copy()
        for k in range(K):
            t0 = k * (per * sc.step)  # from the step index, as the C driver does
            times = [t0 + j * sc.step for j in range(per)]
            x = np.array(block(x, ca.DM(times).T).full())[:, -1]
            _check_finite(t_out[k + 1], x)
            xs[k + 1] = x
            tick(k + 1)
        stats = {"steps": K * per, "rhs_evaluations": 4 * K * per}
    elif sc.integrator == "dop853":
        from scipy.integrate import solve_ivp

        nfev = [0]

        def fun(t, x, tm):
            nfev[0] += 1
            return np.array(F(t, x, tm).full()).ravel()

        def advance(x, s0, s1):
            sol = solve_ivp(fun, (s0, s1), x, method="DOP853", rtol=sc.rtol, atol=sc.atol,
                            args=(0.5 * (s0 + s1),))
            if sol.status != 0:
                raise SimulationError(f"DOP853 failed at t = {sol.t[-1]:.6g} s: {sol.message}")
            return sol.y[:, -1]

        _segmented(sc, fns, t_out, xs, advance, tick)
        stats = {"rhs_evaluations": nfev[0]}
    elif sc.integrator == "cvodes":
        if ode_with_derivatives is None:
            raise SimulationError("cvodes needs the kernels compiled with derivatives")
        Fd = rhs_function(ode_with_derivatives, fns, nx)
        X = ca.MX.sym("x", nx)
        tau = ca.MX.sym("tau")
        par = ca.MX.sym("par", 2)  # (start time, interval length)
        dae = {"x": X, "p": par, "t": tau,
               "ode": par[1] * Fd(par[0] + par[1] * tau, X, par[0] + par[1] / 2)}
        I = ca.integrator("I", "cvodes", dae, 0.0, [1.0],
                          {"abstol": sc.atol, "reltol": sc.rtol, "max_num_steps": 100000})

        def advance(x, s0, s1):
            try:
                return np.array(I(x0=x, p=[s0, s1 - s0])["xf"].full()).ravel()
            except RuntimeError as exc:
                raise SimulationError(f"CVODES failed at t = {s0:.6g} s: "
                                      f"{str(exc).splitlines()[-1]}") from None

        _segmented(sc, fns, t_out, xs, advance, tick)
        stats = dict(I.stats())
        stats = {k: v for k, v in stats.items() if isinstance(v, (int, float, bool))}
    return Trajectory(t_out, xs, sc.integrator, stats)


# ----------------------------------------------------------------------------------------------
# One scenario, end to end (the library entry point behind `sloshgen simulate`)
# ----------------------------------------------------------------------------------------------


@dataclass
class Run:
    model: Model
    scenario: Scenario
    functions: ScenarioFunctions
    x0: np.ndarray
    trajectory: Trajectory
    wall_s: float
    engine: Any = None  # the C engine that integrated it (sloshgen.engine.Engine), if one did


def run(v: Vehicle, sc: Scenario, kernels=None, backend: str = "compiled", progress=None,
        engine: str = "c", say=None) -> Run:
    """Integrate scenario ``sc``: ``backend`` "compiled" (the C kernel) or "sx" (CasADi's VM).

    ``engine`` "c" integrates rk4 and dop853 in the C engine (:mod:`sloshgen.engine`); "python"
    runs the reference loops of :func:`integrate` (scipy's DOP853, CasADi's RK4) on the same
    functions, which the tests compare it with. CVODES is CasADi's in either case.
    """
    import time

    from sloshgen.codegen.model import build

    from .kernels import prepare

    if engine not in ("c", "python"):
        raise ValueError(f"engine: expected c or python, got {engine!r}")
    if backend == "compiled":
        kernels = kernels or prepare(v, derivatives=sc.integrator == "cvodes", say=say)
        m = kernels.model
        ode = kernels.external("ode")
        ode_d = kernels.external("ode", derivatives=True) if sc.integrator == "cvodes" else None
    elif backend == "sx":
        m = build(v)
        ode = ca.Function(f"{m.name}_ode", [m.x, m.u, m.p], [m.xdot])
        ode_d = ode
        engine = "python"
    else:
        raise ValueError(f"backend: expected compiled or sx, got {backend!r}")
    fns = scenario_functions(m, sc)
    x0 = initial_state(m, sc, fns)
    if engine == "c" and sc.integrator != "cvodes":
        from . import engine as c_engine

        eng = c_engine.prepare(kernels, fns.shape, say=say)
        t0 = time.perf_counter()
        tr = eng.run(sc, x0, fns.theta, progress=progress)
        return Run(m, sc, fns, x0, tr, time.perf_counter() - t0, eng)
    F = rhs_function(ode, fns, x0.size)
    t0 = time.perf_counter()
    tr = integrate(sc, F, fns, x0, ode_with_derivatives=ode_d, progress=progress)
    return Run(m, sc, fns, x0, tr, time.perf_counter() - t0)
