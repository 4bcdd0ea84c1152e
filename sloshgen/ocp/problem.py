"""The optimal-control problem of a study, before any transcription: the vehicle under the study's
base scenario with its dynamics in one of four kernel forms (system (2), body axes, quaternion),
the control's place in the inputs, the members of a robust ensemble, and the slosh quantities the
constraints are written in.

:class:`Problem` is the description (:func:`setup` builds it from a vehicle and a study). The
functions derived from it that cost a build (the compiled shooting interval, the collocation
right-hand side) are kept in its :class:`Built` cache, keyed by every field they read, so a copy
of the problem with another study (``dataclasses.replace``) shares the cache safely.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.codegen import slosh
from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model
from sloshgen.dynamics import ScenarioFunctions, initial_state, offsets, scenario_functions, thrust_body
from sloshgen.kernels import Kernels
from sloshgen.kernels import prepare as kernels_prepare
from sloshgen.mission.dispersions import add_offset, copy_table
from sloshgen.mission.scenario import Scenario, param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.mission.studies import Study
from sloshgen.simulation.run import run
from sloshgen.validate import ConfigError

KERNELS = ("compiled", "external", "sx", "mx")


def study_vehicle(v: Vehicle) -> Vehicle:
    """Body axes and a quaternion: 4 attitude states instead of 9, no redundant constraints."""
    return replace(v, frame="body", attitude="quaternion")


def quat_conj_mul(a, b):
    """a^* (x) b for quaternions (w, x, y, z): the rotation from a to b."""
    aw, av = a[0], -a[1:4]
    bw, bv = b[0], b[1:4]
    return ca.vertcat(aw * bw - ca.dot(av, bv), aw * bv + bw * av + ca.cross(av, bv))


def target_quaternion(st: Study) -> np.ndarray:
    """The study's target attitude relative to the start (w, x, y, z): :attr:`Study.target`."""
    return np.array(st.target)


def pitch_symmetric(v: Vehicle, st: Study) -> list[str]:
    """Why the vehicle under the study's base scenario is not symmetric about its pitch plane
    (y -> -y: the body's centre of mass and inertia, every tank with its mirror image); empty
    when it is."""
    par = st.base.get("parameters", {})
    com = [float(a) for a in par.get("rho_pe", v.body_com)]
    if "J_com" in par:
        jv = [float(a) for a in par["J_com"]]
        jxy, jyz, big = jv[3], jv[5], max(abs(a) for a in jv)
    else:
        J = v.body_inertia
        jxy, jyz, big = J[0][1], J[1][2], max(abs(a) for r in J for a in r)
    problems = []
    if abs(com[1]) > 1e-9 * max(1.0, max(abs(a) for a in com)):
        problems.append(f"the body's centre of mass is {com[1]:g} m off the pitch plane")
    if max(abs(jxy), abs(jyz)) > 1e-9 * big:
        problems.append("the body's inertia has xy or yz products")
    # (by default the settling force acts at the centre of mass: off the plane only where a tank is)
    if abs((st.settling_force or (0.0, 0.0, 0.0))[1]) > 0 or abs((st.settling_point or (0.0, 0.0, 0.0))[1]) > 0:
        problems.append("the settling force has a part across the pitch plane or acts off it")

    def image(t, mirror: bool) -> tuple:
        given = par.get(f"m_{t.name}", t.bob_mass)  # a parameter override: a number or a list of one
        m_b = float(given[0] if isinstance(given, list) else given)
        sy = -1.0 if mirror else 1.0
        return tuple(round(a, 9) for a in (m_b, t.length, t.suspension[0], sy * t.suspension[1], t.suspension[2],
                                           t.rest_direction[0], sy * t.rest_direction[1], t.rest_direction[2]))

    unmatched = [image(t, False) for t in v.tanks]
    for t in v.tanks:
        mirror = image(t, True)
        if mirror in unmatched:
            unmatched.remove(mirror)
        else:
            problems.append(f"tank {t.name} (suspension y = {t.suspension[1]:g} m) has no mirror image across "
                            "the pitch plane")
    return problems


def _pitch_target(st: Study) -> bool:
    """Whether the study's target is a rotation about body y."""
    (ax, ay, az), angle = st.rotation
    return abs(ax) < 1e-12 and abs(az) < 1e-12


def resolve_axes(v: Vehicle, st: Study) -> Study:
    """The study with ``axes = "auto"`` decided: the pitch torque alone where it reaches the target
    and leaves roll and yaw at rest (a rotation about y of a vehicle symmetric about its pitch
    plane), else the full torque."""
    if st.control != "torque" or st.axes != "auto":
        return st
    one = _pitch_target(st) and not pitch_symmetric(v, st)
    return replace(st, axes="y" if one else "xyz")


class Built:
    """Functions derived from a problem that cost a build, each made once per key (the fields of
    the problem and its study that it reads)."""

    def __init__(self) -> None:
        self._made: dict[tuple, Any] = {}

    def get(self, key: tuple, make):
        """The function of ``key``, made by ``make()`` the first time it is asked for."""
        if key not in self._made:
            self._made[key] = make()
        return self._made[key]


@dataclass
class Problem:
    """A study's problem: ``study``, its ``vehicle`` (body axes, quaternion), the kernel ``model``,
    the base ``scenario`` with its ``functions``, the state ``x0`` at the manoeuvre's start, the
    ODE in form ``kernel`` (``ode``), the compiled ``kernels`` (replays run on them whatever form
    the NLP uses), ``say`` for progress messages, the ``built`` cache, and of a robust study's
    ensemble the members the NLP carries (``active``, by label; None: all of them). The
    certificate judges every member whatever ``active`` holds (:func:`every_member`)."""

    study: Study
    vehicle: Vehicle
    model: Model
    scenario: Scenario
    functions: ScenarioFunctions
    x0: np.ndarray
    ode: ca.Function
    kernel: str
    kernels: Kernels
    say: Any = None
    built: Built = field(default_factory=Built, repr=False, compare=False)
    active: tuple[str, ...] | None = None


def check_reachable(v: Vehicle, st: Study) -> None:
    """Refuse in one line, before anything is built, a study whose end conditions fix states its
    control cannot reach. The full torque (``axes = "xyz"``) moves every attitude and rate. A
    pitch-only control (a torque about body y, or the gimbal's pitch) acts in the pitch plane (x-z):
    it reaches only a rotation about y, and with end conditions "hard" and "bounds" (every attitude
    and rate at rest) roll and yaw stay at rest only if the manoeuvre does not move them, which
    holds for a vehicle symmetric about its pitch plane (:func:`pitch_symmetric`). An asymmetric
    vehicle couples the pitch slosh into roll and yaw (IPOPT then fails after minutes:
    Restoration_Failed or Infeasible_Problem_Detected)."""
    if st.control_axes == (0, 1, 2):
        return
    what = "a torque about body y" if st.control == "torque" else "the gimbal's pitch"
    fix = 'set axes = "xyz" (the full torque)' if st.control == "torque" else "use a torque study"
    if not _pitch_target(st):
        (ax, ay, az), angle = st.rotation
        raise ConfigError(f"study.{st.name}: the control ({what}) turns the vehicle about y only and the target is a "
                          f"rotation about [{ax:.3g}, {ay:.3g}, {az:.3g}]; {fix}")
    if st.terminal not in ("hard", "bounds"):
        return
    problems = pitch_symmetric(v, st)
    if problems:
        raise ConfigError(f"study.{st.name}: the control ({what}) acts in the pitch plane only and {problems[0]}: "
                          "the manoeuvre would move roll and yaw, which no control reaches and the end "
                          f"conditions bring to rest; {fix}, or make the vehicle symmetric about its x-z plane")


def setup(v: Vehicle, st: Study, kernel: str = "compiled", say=None) -> Problem:
    """The study's vehicle, scenario, compiled kernels and initial state, with the ODE in form ``kernel``;
    a study whose end conditions are out of its control's reach is refused first (:func:`check_reachable`)."""

    if kernel not in KERNELS:
        raise ConfigError(f"--kernel: expected one of {', '.join(KERNELS)}, got {kernel!r}")
    st = resolve_axes(v, st)
    check_reachable(v, st)
    vs = study_vehicle(v)
    # the transcription's steps are coarse: Baumgarte terms would be stiff on them, so a study's
    # base (and with it every replay and member) flies without drift control unless it asks
    st = replace(st, base={"drift": {}, **st.base})
    sc = parse_scenario(st.name, dict(st.base), vs, param_sizes(vs))
    k = kernels_prepare(vs, derivatives=kernel == "external")
    m = k.model
    if kernel == "external":
        ode = k.external("ode", derivatives=True)
    else:
        ode = ca.Function(f"{m.name}_ode", [m.x, m.u, m.p], [m.xdot], ["x", "u", "p"], ["xdot"])
    fns = scenario_functions(m, sc)
    x0 = initial_state(m, sc, fns)
    s = Problem(st, vs, m, sc, fns, x0, ode, kernel, k, say)
    s.x0 = initial_state_at_start(s)
    return s


def initial_state_at_start(s: Problem) -> np.ndarray:
    """The state at ``study.start`` of the base scenario flown without control (propellant at rest)."""
    if s.study.start == 0.0:
        return s.x0
    raw = dict(s.study.base, duration=s.study.start, output_step=s.study.start, rtol=1e-12, atol=1e-12)
    sc = parse_scenario(f"{s.study.name}_approach", raw, s.vehicle, param_sizes(s.vehicle))
    return run(s.vehicle, sc, kernels=s.kernels).trajectory.x[-1]


def control_key(s: Problem) -> tuple:
    """What :func:`control_inputs` reads: part of the cache key of every function built on it."""
    return (s.kernel, id(s.functions.shape), s.study.control, s.study.control_axes, s.study.control_bounds)


def control_inputs(s: Problem):
    """u(t, x, w, theta), p: the scenario's inputs (numbers ``theta``, :func:`~sloshgen.dynamics.theta_of`)
    with the decision variables w (normalised: one per control component,
    :attr:`~sloshgen.mission.studies.Study.control_bounds`) placed."""
    m = s.model
    st = s.study
    t = ca.MX.sym("t")
    x = ca.MX.sym("x", m.layout_x.size)
    w = ca.MX.sym("w", len(st.control_axes))
    th = ca.MX.sym("theta", s.functions.theta.size)
    u, p = s.functions.shape.inputs(t, x, t, th)  # the base scenario holds no programme: tm unused
    ou = offsets(m.layout_u)
    if st.control == "torque":
        o, _ = ou["T_e"]
        E = np.zeros((m.layout_u.size, len(st.control_axes)))
        for j, (axis, bound) in enumerate(zip(st.control_axes, st.control_bounds)):
            E[o + axis, j] = bound
        u = u + ca.mtimes(ca.DM(E), w)
    else:
        b = s.scenario.burn
        assert b is not None  # a gimbal study runs on a burn (checked by study_from_config)
        Rb = thrust_body(b, w * math.radians(st.control_bounds[0]))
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


def physical_controls(st: Study, w) -> np.ndarray:
    """The programme of normalised controls ``w`` ((intervals,) or (intervals, components)) in
    physical units, (intervals, components): N m per torque axis, or deg of gimbal pitch."""
    w = np.asarray(w, dtype=float)
    return w.reshape(w.shape[0], -1) * np.array(st.control_bounds)


def model_rhs(s: Problem, ctrl: ca.Function, ode_call, t, x, w, theta):
    """F(t, x, w, theta) = f(x, stabilise(x, u, p), p) with ``(u, p) = ctrl(t, x, w, theta)``:
    system (2) with the scenario's inputs and Baumgarte terms, the ODE in form ``ode_call``."""
    u, p = ctrl(t, x, w, theta)
    return ode_call(x, s.functions.shape.stabilise(x, u, p, theta), p)


@dataclass(frozen=True)
class Member:
    """One vehicle of the transcription: its label, scenario numbers theta, initial state and
    scenario table (None: the study's base)."""

    label: str
    theta: np.ndarray
    x0: np.ndarray
    raw: dict | None = None


def nominal_member(s: Problem) -> Member:
    """The study's own vehicle: its scenario numbers and initial state."""
    return Member("nominal", s.functions.theta, s.x0)


def member_words(st, label: str) -> str:
    """A member's label (:func:`ensemble`: the dispersion's target and its offset) with where that
    offset lies in the dispersion: "rod_length.aux -0.0117 (-3 sigma)", "... (its high end)"."""
    target, _, off = label.rpartition(" ")
    d = next((d for d in st.dispersions if d.target == target), None)
    if d is None:  # the nominal
        return label
    x = float(off)
    if d.distribution == "uniform":
        return f"{label} (its {'low' if x < 0.5 * (d.low + d.high) else 'high'} end)"
    k = st.ensemble_sigma * d.sigma
    sign = "+" if x > 0 else "-"
    if abs(abs(x) - k) <= 1e-5 * k:  # the label's offset has 6 digits
        return f"{label} ({sign}{st.ensemble_sigma:g} sigma)"
    return f"{label} ({sign}{abs(x) / d.sigma:.3g} sigma, at its bound)"


def ensemble(s: Problem) -> list[Member]:
    """The members of a robust study: the nominal, then per dispersion the vehicle with that entry
    at -k and +k standard deviations (k = ``ensemble_sigma``; a uniform one at its low and high
    end, a truncated normal clipped to its bounds); each member's numbers as theta, its initial
    state (the pendulums at rest at their own rod length) from the scenario it makes."""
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
            out.append(Member(f"{d.target} {off:+g}", fns.theta, initial_state(s.model, sc, fns), raw))
    return out


def every_member(s: Problem) -> list[Member]:
    """The vehicles a solution must hold the bounds on: the robust ensemble, or the nominal alone."""
    return ensemble(s) if s.study.robust else [nominal_member(s)]


def members_of(s: Problem) -> list[Member]:
    """The vehicles of the transcription: those of :func:`every_member` that ``s.active`` names."""
    every = every_member(s)
    return every if s.active is None else [mb for mb in every if mb.label in s.active]


def slosh_terms(s: Problem, x, t, theta=None, shape=None):
    """Per tank: the lateral offset of r_da from the rest direction (m) and r-dot_da across the rod
    (m/s), body axes (:mod:`sloshgen.codegen.slosh`: |lateral| = l sin(deflection), |across| = l
    times the deflection rate; across the rod by the rod's constraint, ``across_on_rod``), the rod
    length and the bob mass, for the scenario numbers ``theta`` (default: the study's) of the
    scenario shape ``shape`` (default: the study's)."""
    m = s.model
    ox, ou, op = offsets(m.layout_x), offsets(m.layout_u), offsets(m.layout_p)
    th = s.functions.theta if theta is None else theta
    u, p = (shape or s.functions.shape).inputs(t, x, t, th)
    out = []
    for tk in s.vehicle.tanks:
        o = ox[f"r_{tk.name}"][0]
        pd = p[op[f"rho_pd_{tk.name}"][0]: op[f"rho_pd_{tk.name}"][0] + 3]
        vd = u[ou[f"vd_{tk.name}"][0]: ou[f"vd_{tk.name}"][0] + 3]
        r_da = x[o:o + 3] - pd
        rd_da = x[ox[f"v_{tk.name}"][0]: ox[f"v_{tk.name}"][0] + 3] - vd
        n = ca.DM([a / math.sqrt(sum(b * b for b in tk.rest_direction)) for a in tk.rest_direction])
        l = u[ou[f"l_{tk.name}"][0]]
        m_b = p[op[f"m_{tk.name}"][0]]
        dl = u[ou[f"dl_{tk.name}"][0]]
        out.append((tk, slosh.lateral(r_da, n), slosh.across_on_rod(r_da, rd_da, l, dl), l, m_b))
    return out
