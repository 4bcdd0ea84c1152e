"""Piecewise-programmed guidance, as the paper's section 1 describes it: at instants fixed before
the flight the programme's parameters are recomputed from the true motion.

A guided scenario (``[scenario.NAME.guidance]``: a torque ``study`` and its ``instants``) flies the
study's slosh-aware optimal programme (:func:`sloshgen.ocp.solve`, planned on the study's nominal
vehicle) on the scenario's own vehicle, the *truth*: the study's flight condition with the
scenario's ``parameters`` (a dispersed inertia, a bob's mass: what the planner does not know) and
``initial`` state. At each guidance instant t_g the integration stops, the remaining manoeuvre is
re-solved from the simulated true state x(t_g) over its remaining (free) time, warm-started from the
programme in force (shrinking horizon), and the new programme replaces the old from t_g on. A
re-plan that fails keeps the programme in force and is logged. The same truth is also flown with
the first programme alone (open loop), so the summary shows what re-planning removes.

The programme is the torque T_e held over each of the study's intervals: a held program of
``intervals + 1`` knots in theta, so every programme of the run has the scenario shape of the first
and one C engine flies them all (:meth:`sloshgen.simulation.engine.Engine.span`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from . import ocp
from .dynamics import initial_state, scenario_functions
from .dynamics.attitude import rotation_angle
from .errors import InputError, RunError
from .mission import Mission
from .mission.dispersions import copy_table
from .mission.scenario import Scenario, param_sizes
from .mission.scenario import parse as parse_scenario
from .simulation import engine as c_engine
from .simulation import results
from .simulation.command import Simulation
from .simulation.run import Run
from .simulation.trajectory import Trajectory
from .validate import ConfigError


@dataclass
class Plan:
    """One programme: when it was made, from where, and its solve."""

    t: float  # the guidance instant (0: the first plan)
    T: float  # the manoeuvre's remaining time [s]
    torque: np.ndarray  # (intervals, 3) N m, body axes, held over each interval
    solve_s: float
    status: str
    iterations: int
    kept: bool = False  # a failed re-plan: the programme in force was kept


def torque(st, sol: ocp.Solution) -> np.ndarray:
    """The torque of each interval of ``sol`` on the three body axes [N m], (intervals, 3)."""
    w = ocp.physical_controls(st, sol.w)
    tq = np.zeros((w.shape[0], 3))
    for j, axis in enumerate(st.control_axes):
        tq[:, axis] = w[:, j]
    return tq


def programme(st, sol: ocp.Solution, t0: float) -> dict:
    """The held program table of T_e of solution ``sol`` started at ``t0``: the torque of each
    interval from its knot, zero from the manoeuvre's end on."""
    tq = torque(st, sol)
    N = tq.shape[0]
    knots = [t0 + k * sol.T / N for k in range(N + 1)]
    return {"t": knots, "value": [list(map(float, r)) for r in tq] + [[0.0, 0.0, 0.0]], "interpolation": "hold"}


def truth_table(sc_raw: dict, st, prog: dict, sc: Scenario) -> dict:
    """The truth's scenario table: the study's flight condition with the guided scenario ``sc``'s
    grid, tolerances, initial state, drift control and parameters over it, the programme as T_e."""
    raw = copy_table(st.base)
    raw.pop("drift", None)  # the study's transcription flies without drift control; the truth as asked
    for k in ("initial", "drift", "control"):
        if k in sc_raw:
            raw[k] = copy_table(sc_raw[k])
    raw.update(duration=sc.duration, output_step=sc.output_step, integrator="dop853", rtol=sc.rtol, atol=sc.atol,
               description=sc.description)
    raw["parameters"] = dict(raw.get("parameters", {}), **copy_table(sc_raw.get("parameters", {})))
    raw.setdefault("inputs", {})["T_e"] = prog
    return raw


def _study(mission: Mission, sc: Scenario):
    g = sc.guidance
    assert g is not None
    where = f"scenario.{sc.name}.guidance.study"
    try:
        st = mission.study(g.study)
    except ConfigError as exc:  # "study: unknown study ..." named at the guidance table's key
        raise InputError(f"{where}: {str(exc).removeprefix('study: ')}") from None
    if st.control != "torque":
        raise InputError(f"{where}: {g.study} steers the {st.control}; guidance re-plans a torque study's programme")
    if st.robust:
        raise InputError(f"{where}: {g.study} is robust; guidance re-plans the nominal study (the truth is the "
                         "scenario's own vehicle)")
    if "burn" in st.base:
        raise InputError(f"{where}: {g.study} flies during a burn; guidance re-plans a study of a steady flight "
                         "condition")
    return st


def _plan(s: ocp.Problem, rigid, warm, t: float, say) -> tuple[ocp.Solution, Plan, ocp.Solution]:
    c0 = time.perf_counter()
    sol, rigid = ocp.solve(s, rigid=rigid, warm=warm)
    dt = time.perf_counter() - c0
    ok = bool(sol.stats.get("success", False)) or sol.constraint_violation < ocp.nlp.FEASIBLE
    plan = Plan(t, float(sol.T), torque(s.study, sol), dt, str(sol.stats.get("return_status", "")),
                int(sol.stats.get("iter_count", 0)), kept=not ok)
    say(f"guidance: {'plan' if t == 0 else 're-plan'} at t = {t:g} s: {plan.status}, {plan.iterations} iterations, "
        f"{dt:.2f} s; manoeuvre {'ends' if ok else 'would end'} at t = {t + sol.T:.4g} s")
    return sol, plan, rigid


def _target_dcm(qT: np.ndarray) -> np.ndarray:
    import casadi as ca

    from .codegen.model import quat_to_dcm

    return np.array(ca.DM(quat_to_dcm(ca.DM(qT))))


def _to_target(d: results.Derived, qT: np.ndarray) -> np.ndarray:
    """The rotation angle from the study's target attitude to the body's at every output [deg]."""
    return np.degrees(rotation_angle(_target_dcm(qT), d.C))


def _errors(d: results.Derived, qT: np.ndarray, t_at: float) -> dict:
    """Attitude error to the target [deg], rate [deg/s] and each tank's deflection [deg] at the output
    nearest ``t_at`` and at the end."""
    import casadi as ca

    from .codegen.model import quat_to_dcm

    Ct = np.array(ca.DM(quat_to_dcm(ca.DM(qT))))
    t = d.get("t")
    C = d.C
    out = {}
    for label, k in (("manoeuvre_end", int(np.argmin(np.abs(t - t_at)))), ("run_end", t.size - 1)):
        rate = math.sqrt(sum(float(d.get(f"omega_body[{j}]")[k]) ** 2 for j in range(3)))
        defl = {n[len("deflection_"):]: float(v[k]) for n, _, v in d.columns if n.startswith("deflection_")
                and not n.startswith("deflection_rate_")}
        out[label] = {"t_s": float(t[k]), "attitude_error_deg": math.degrees(float(rotation_angle(Ct, C[k]))),
                      "rate_deg_s": rate, "deflection_deg": defl}
    return out


def fly(mission: Mission, sc: Scenario, say=lambda msg: None) -> Simulation:
    """Fly guided scenario ``sc`` (the module docstring): the run with re-planning, its outputs
    and a summary whose ``guidance`` entry lists every plan and the errors with and without them."""
    g = sc.guidance
    if g is None:
        raise InputError(f"scenario.{sc.name}: no [scenario.{sc.name}.guidance] table")
    s = ocp.setup(mission.vehicle, _study(mission, sc), say=say)
    st = s.study  # with its axes resolved (ocp.resolve_axes)
    sol, first, rigid = _plan(s, None, None, 0.0, say)
    if first.kept:
        raise RunError(f"study.{st.name}: the first plan failed ({first.status}); nothing to fly")
    plans = [first]
    sc_raw = mission.scenario_table(sc.name)
    m = s.model
    vs = s.vehicle

    def truth(prog: dict) -> tuple[Scenario, np.ndarray]:
        raw = truth_table(sc_raw, st, prog, sc)
        sct = parse_scenario(sc.name, raw, vs, param_sizes(vs))
        return sct, scenario_functions(m, sct).theta

    flying = [(0.0, programme(st, sol, 0.0))]
    sct, theta = truth(flying[0][1])
    fns = scenario_functions(m, sct)
    eng = c_engine.prepare(s.kernels, fns.shape, say=say)
    x0 = initial_state(m, sct, fns)
    K = sct.n_output
    t_all, x_all = np.empty(K + 1), np.empty((K + 1, m.layout_x.size))
    th_rows = np.empty((K + 1, theta.size))
    held = np.zeros((K + 1, 7))
    mem = np.zeros(max(1, c_engine.control_context(fns.shape)["nmem"]))  # a hold's controller, if any
    t_all[0], x_all[0], th_rows[0] = 0.0, x0, theta
    c0 = time.perf_counter()
    k0, x = 0, x0
    for tg in [*g.instants, None]:
        k1 = K if tg is None else int(round(tg / sct.output_step))
        tb, xb, hb, _ = eng.span(sct, x, theta, k0, k1, mem)
        t_all[k0 + 1:k1 + 1], x_all[k0 + 1:k1 + 1], th_rows[k0 + 1:k1 + 1] = tb[1:], xb[1:], theta
        held[k0 + 1:k1 + 1] = hb[1:]
        x, k0 = xb[-1], k1
        if tg is None:
            break
        live = _in_force(plans)
        end = live.t + live.T
        if tg >= end:
            say(f"guidance: t = {tg:g} s is after the manoeuvre's end ({end:.4g} s): nothing to re-plan")
            continue
        new, plan, _ = _plan(replace(s, x0=x.copy()), rigid, shifted(sol, live.t, tg), tg, say)
        plans.append(plan)
        if plan.kept:
            say(f"guidance: the re-plan at t = {tg:g} s failed ({plan.status}); the programme in force is kept")
            continue
        sol = new
        flying.append((tg, programme(st, sol, tg)))
        sct, theta = truth(flying[-1][1])
    wall = time.perf_counter() - c0
    tr = Trajectory(t_all, x_all, f"{sct.integrator} (C engine, guided)", {}, theta=th_rows,
                    held=held if sct.control is not None else None)
    run = Run(m, sct, replace(fns, theta=theta), x0, tr, wall, eng)
    d = results.evaluate(run, s.kernels.external("invariants"))
    qT = ocp.target_quaternion(st)
    d.columns.append(("target_error", "deg", _to_target(d, qT)))
    summ = results.summary(m, sct, tr, d, wall, f"C engine {eng.library.name} (kernel {s.kernels.primal.name})")
    # the same truth under the first programme alone
    sc0, th0 = truth(flying[0][1])
    tr0 = eng.run(sc0, x0, th0)
    d0 = results.evaluate(Run(m, sc0, replace(fns, theta=th0), x0, tr0, 0.0, eng), s.kernels.external("invariants"))
    # the open loop's error on the same grid beside the guided one, for the outputs and the plot
    d.columns.append(("target_error_open_loop", "deg", _to_target(d0, qT)))
    live = _in_force(plans)
    t_end = live.t + live.T
    summ["guidance"] = {
        "study": st.name, "instants_s": list(g.instants),
        "plans": [{"t_s": p.t, "remaining_s": p.T, "ends_s": p.t + p.T, "status": p.status, "iterations": p.iterations,
                   "solve_s": p.solve_s, "kept_previous": p.kept} for p in plans],
        "programme": composed(flying),  # the torque T_e flown [N m, body axes], held from each knot
        "guided": _errors(d, qT, t_end),
        "open_loop": _errors(d0, qT, plans[0].t + plans[0].T),
    }
    return Simulation(run, d, summ)


def shifted(sol: ocp.Solution, t_plan: float, t_now: float) -> ocp.Solution:
    """The warm start of a re-plan at ``t_now``: what is left of ``sol`` (planned at ``t_plan``),
    its held controls resampled onto the same number of intervals over the remaining time."""
    w = np.asarray(sol.w, dtype=float)
    N = w.shape[0]
    left = t_plan + sol.T - t_now
    mids = t_now + (np.arange(N) + 0.5) * left / N  # each new interval's middle, on the old grid
    k = np.clip(((mids - t_plan) / (sol.T / N)).astype(int), 0, N - 1)
    return replace(sol, T=float(left), w=w[k], x=np.zeros((0, 0)), members=None)


def composed(programmes: list[tuple[float, dict]]) -> dict:
    """The programme flown, as one held table: each programme (from its instant) up to the instant of
    the next."""
    t: list[float] = []
    value: list[list[float]] = []
    for (ta, prog), nxt in zip(programmes, [*programmes[1:], None]):
        tb = math.inf if nxt is None else nxt[0]
        for tk, vk in zip(prog["t"], prog["value"]):
            if ta <= tk < tb:
                t.append(tk)
                value.append(vk)
    return {"t": t, "value": value, "interpolation": "hold"}


def _in_force(plans: list[Plan]) -> Plan:
    """The last plan that was flown (a failed re-plan keeps its predecessor)."""
    return next(p for p in reversed(plans) if not p.kept)
