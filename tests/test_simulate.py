"""Simulation with the compiled kernels, checked against laws of mechanics, not stored numbers."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sloshgen import dynamics, kernels, mission
from sloshgen.codegen import config
from sloshgen.codegen.model import layouts
from sloshgen.mission import scenario
from sloshgen.simulation import results
from sloshgen.simulation import run as sim


def make(v, raw, name="t"):
    psizes = {e.name: e.size for e in layouts(v)[2].entries}
    return scenario.parse(name, raw, v, psizes)


def go(v, raw, **kw):
    sc = make(v, raw)
    r = sim.run(v, sc, **kw)
    k = kernels.prepare(v)
    d = results.evaluate(r, k.external("invariants"))
    return r, d


def builtin(name):
    m = mission.load()
    return m.vehicle, m.scenario_table(name)


FREE = {"duration": 8.0, "output_step": 0.05, "rtol": 1e-11, "atol": 1e-11,
        "initial": {"omega": [0.03, 0.08, -0.05],
                    "deflection_deg": {"oxidizer": [12.0, 30.0], "fuel": [7.0, 200.0]},
                    "deflection_rate_deg": {"oxidizer": [5.0]}},
        "parameters": {"mu": 0.0}}


@pytest.mark.parametrize("frame", ["body", "inertial"])
def test_free_motion_conserves_energy_and_momenta(frame):
    v = config.with_overrides(config.load(), frame=frame)
    r, d = go(v, FREE)
    s = results.drift_summary(r.model, r.scenario, d)
    for name in ("energy", "momentum", "angular_momentum"):
        assert s[name]["conserved"], name
        assert s[name]["max_relative_drift"] < 1e-11, (name, s[name])
    # the motion is not trivial: the pendulums swing and the body tumbles
    assert np.ptp(d.get("deflection_oxidizer")) > 5
    assert np.ptp(d.get("yaw")) > 1


def test_centre_of_mass_falls_freely_in_uniform_gravity():
    g = np.array([0.3, -1.1, -9.80665])
    raw = config.tomllib.loads(config.DEFAULT_CONFIG.read_text().replace(
        'gravity = "central"', 'gravity = "uniform"'))
    v = config.parse(raw, "uniform")
    sc = dict(FREE, parameters={"g": g.tolist()})
    r, d = go(v, sc)
    m = r.model
    com = []
    off = {e.name: o for e, o in m.layout_x.offsets()}
    poff = {e.name: o for e, o in m.layout_p.offsets()}
    for k in range(d.u.shape[0]):
        x, p, C = r.trajectory.x[k], d.p[k], d.C[k]
        rop = C @ x[off["rho_op"]:off["rho_op"] + 3]
        mass = p[poff["m_e"]]
        first = mass * (rop + C @ p[poff["rho_pe"]:poff["rho_pe"] + 3])
        for tk in v.tanks:
            mb = p[poff[f"m_{tk.name}"]]
            mass += mb
            first += mb * (rop + C @ x[off[f"r_{tk.name}"]:off[f"r_{tk.name}"] + 3])
        com.append(first / mass)
    com = np.array(com)
    t = r.trajectory.t
    v0c = (com[1] - com[0]) / (t[1] - t[0]) - 0.5 * g * (t[1] - t[0])
    expect = com[0] + np.outer(t, v0c) + 0.5 * np.outer(t * t, g)
    fall = np.max(np.abs(com - com[0]))
    assert fall > 100  # it did fall
    # the initial velocity estimate is exact for a parabola; compare the whole arc
    assert np.max(np.abs(com - expect)) < 1e-7 * fall


def _period(t, y):
    s = np.sign(y)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    crossings = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    return 2 * np.mean(np.diff(crossings)), len(crossings)


@pytest.mark.parametrize("body_mass", [1e8, 3000.0])
def test_pendulum_period_under_thrust(body_mass):
    """Small-angle period on a non-rotating body under thrust R: 2 pi sqrt(l / a) for a body much
    heavier than the bob, 2 pi sqrt(l M / R) in general (the body recoils: omega^2 = (a/l)(1+m/M))."""
    v = config.with_overrides(config.load(), pendulums=1)
    tk = v.tanks[0]
    R = 5.0 * (body_mass + tk.bob_mass)  # 5 m/s^2 of thrust acceleration
    raw = {"duration": 12.0, "output_step": 0.002, "rtol": 1e-12, "atol": 1e-12,
           "initial": {"deflection_deg": {tk.name: [0.5, 0.0]}},
           "inputs": {"R": [R, 0.0, 0.0]},
           # an inertia so large the body cannot rotate; no gravity
           "parameters": {"mu": 0.0, "m_e": body_mass, "J_com": [1e15, 1e15, 1e15, 0, 0, 0]}}
    r, d = go(v, raw)
    off = {e.name: o for e, o in r.model.layout_x.offsets()}
    lateral = r.trajectory.x[:, off[f"r_{tk.name}"] + 1] - tk.suspension[1]
    T, n = _period(r.trajectory.t, lateral)
    assert n >= 6
    a = R / (body_mass + tk.bob_mass)
    expect = 2 * math.pi * math.sqrt(tk.length / a * body_mass / (body_mass + tk.bob_mass))
    # amplitude correction of the period at 0.5 deg: theta^2/16 = 5e-6
    assert abs(T / expect - 1) < 5e-5, (T, expect)
    if body_mass > 1e7:
        assert abs(T / (2 * math.pi * math.sqrt(tk.length / a)) - 1) < 5e-5


def test_inertial_and_body_axes_models_give_the_same_trajectory():
    forced = dict(FREE, duration=5.0, inputs={
        "R": {"t": [0.0, 2.0, 2.5], "value": [[1.5e4, 0, 0], [1.5e4, 0, 0], [1.5e4, 300.0, -200.0]]},
        "T_e": [50.0, -80.0, 120.0]}, parameters={})
    out = {}
    for frame in ("body", "inertial"):
        v = config.with_overrides(config.load(), frame=frame)
        out[frame] = go(v, forced)[1]
    b, i = out["body"], out["inertial"]
    names = [n for n, _, _ in b.columns if n.startswith(("r_op_inertial", "v_op_inertial", "omega_body",
                                                         "deflection_", "rod_rate_", "energy",
                                                         "momentum", "angular_momentum"))]
    assert len(names) > 15
    for n in names:
        x, y = b.get(n), i.get(n)
        assert np.max(np.abs(x - y)) <= 1e-8 * max(1.0, np.max(np.abs(x))), n
    np.testing.assert_allclose(b.C, i.C, atol=1e-10)


def test_rod_length_enters_the_kernel_only_through_l_lddot_plus_ldot_squared():
    """The premise of the Baumgarte stabilisation: xdot is unchanged when (l, l', l'') change with
    l l'' + l'^2 kept fixed, in both frames."""
    import casadi as ca

    from sloshgen.codegen.model import build, default_values, pack

    rng = np.random.default_rng(3)
    for frame in ("body", "inertial"):
        v = config.with_overrides(config.load(), frame=frame)
        m = build(v)
        f = ca.Function("f", [m.x, m.u, m.p], [m.xdot])
        dv = default_values(v)
        x = np.array(pack(m.layout_x, dv["x"])) + 0.05 * rng.normal(size=m.layout_x.size)
        u = np.array(pack(m.layout_u, dv["u"])) + rng.normal(size=m.layout_u.size)
        p = np.array(pack(m.layout_p, dv["p"]))
        ref = np.array(f(x, u, p)).ravel()
        u2 = u.copy()
        changed = u.copy()
        for e, o in m.layout_u.offsets():
            if e.name.startswith("l_"):
                l, dl, ddl = u[o:o + 3]
                u2[o:o + 3] = [1.3 * l, 0.5 * dl, (l * ddl + dl * dl - 0.25 * dl * dl) / (1.3 * l)]
                changed[o + 2] = ddl + 0.1  # control: changing the sum does change xdot
        assert np.max(np.abs(np.array(f(x, u2, p)).ravel() - ref)) <= 1e-12 * np.max(np.abs(ref))
        assert np.max(np.abs(np.array(f(x, changed, p)).ravel() - ref)) > 1e-6


def _rod_residual(raw):
    v = config.load()
    r, d = go(v, raw)
    res = np.max(np.abs(d.invariants["rod_length"]), axis=1)
    return r.trajectory.t, res


LONG = dict(FREE, duration=200.0, output_step=0.5, integrator="rk4", step=0.025)


def test_drift_grows_without_stabilisation_and_stays_bounded_with_it():
    """RK4 at a coarse step over 200 s: the unstabilised residual grows steadily; with Baumgarte it
    settles at a level set by the step and the gains (larger gains, higher level with RK4: the
    stages see the correction term stiffen); projection keeps it at round-off."""
    t, free = _rod_residual(dict(LONG, drift={}))  # none: an empty drift table (the default has Baumgarte)
    _, baum = _rod_residual(dict(LONG, drift={"baumgarte": [1.0, 1.0]}))
    _, proj = _rod_residual(dict(LONG, drift={"project": True}))
    tenth, half = len(t) // 10, len(t) // 2
    assert free[-1] > 10 * np.max(free[:tenth]) and free[-1] > 1e-9
    assert np.max(free[half:]) == free[-1] or free[-1] > 0.9 * np.max(free[half:])
    assert np.max(baum[tenth:]) <= 2 * np.max(baum[:tenth])  # bounded: no growth after settling
    assert np.max(baum[half:]) < free[-1] / 10
    assert np.max(proj) < 1e-12


def test_rocket_equation_for_a_burn_with_draining_tanks():
    """Meshchersky's equation integrated (Tsiolkovsky): with no gravity, axial thrust R = ve mdot
    and the bobs at rest on the axis, delta-v = ve ln(M0 / M1), M the total mass incl. bobs."""
    v, raw = builtin("burn")
    raw = dict(raw, duration=40.0, initial={}, parameters={"mu": 0.0}, drift={})
    r, d = go(v, raw)
    M = d.get("m_e") + sum(d.get(f"m_{tk.name}") for tk in v.tanks)
    ve = raw["burn"]["exhaust_velocity"]
    dv = d.get("v_op_inertial[0]")[-1] - d.get("v_op_inertial[0]")[0]
    expect = ve * math.log(M[0] / M[-1])
    assert expect > 20
    assert abs(dv / expect - 1) < 1e-6, (dv, expect)
    # the propellant used is the drain rate times the time
    flow = sum(t["flow"] for t in raw["burn"]["tank"].values())
    assert abs((M[0] - M[-1]) - flow * 40.0) < 1e-9 * M[0]
    # variable rod length: the lengths change, the constraints hold
    for tk in v.tanks:
        assert d.get(f"l_{tk.name}")[-1] > d.get(f"l_{tk.name}")[0] * 1.002
    assert np.max(np.abs(d.invariants["rod_length"])) < 1e-10


def test_cvodes_agrees_with_dop853():
    v, raw = builtin("switch")
    sc = make(v, dict(raw, duration=11.0, output_step=0.1))
    a = sim.run(v, sc)
    b = sim.run(v, replace(sc, integrator="cvodes"))
    assert results.compare(a.trajectory, b.trajectory, sc)["max_relative_difference"] < 1e-6


def test_compiled_kernel_and_sx_give_the_same_trajectory():
    v, raw = builtin("switch")
    sc = make(v, dict(raw, duration=11.0, output_step=0.1))
    a = sim.run(v, sc)
    b = sim.run(v, sc, backend="sx")
    assert results.compare(a.trajectory, b.trajectory, sc)["max_relative_difference"] < 1e-10


def test_fill_model_keeps_liquid_mass_and_centre_of_mass():
    from sloshgen.mission import fill

    v, raw = builtin("burn")
    sc = make(v, raw)
    for name, tf in sc.burn.tanks.items():
        for h in (0.2, 0.5, 1.0, 1.7):
            sp = fill.slosh_parameters(tf, h)
            assert abs(sp["m0"] + sp["m1"] - tf.density * math.pi * tf.radius ** 2 * h) < 1e-9
            liquid_com = tf.bottom + h / 2
            assert abs((sp["m0"] * sp["x0"] + sp["m1"] * sp["x1"]) / sp["m_liq"] - liquid_com) < 1e-12
            # deep liquid: the bob lies about R/xi... within the liquid, below the free surface
            assert tf.bottom < sp["x1"] < tf.bottom + h
        # the pendulum frequency sqrt(a / l) is SP-106's omega^2 = (g xi / R) tanh(xi h / R)
        l = fill.slosh_parameters(tf, 1.0)["l"]
        assert abs(1 / l - fill.XI / tf.radius * math.tanh(fill.XI * 1.0 / tf.radius)) < 1e-12


def test_schedule_derivatives_match_finite_differences():
    """l-dot, l-ddot, suspension velocity and acceleration come from CasADi differentiation of the
    fill model; compare with central differences of l(t) and rho_pd(t)."""
    v, raw = builtin("burn")
    sc = make(v, raw)
    from sloshgen.codegen.model import build

    m = build(v)
    fns = dynamics.scenario_functions(m, sc)
    x0 = dynamics.initial_state(m, sc, fns)
    ou = {e.name: o for e, o in m.layout_u.offsets()}
    op = {e.name: o for e, o in m.layout_p.offsets()}

    def at(t):
        u, p = fns.inputs(t, x0, t)
        return np.array(u).ravel(), np.array(p).ravel()

    t, h = 30.0, 1e-2
    (u0, _), (um, pm), (up, pp) = at(t), at(t - h), at(t + h)
    for tk in v.tanks:
        o = ou[f"l_{tk.name}"]
        assert abs(u0[o + 1] - (up[o] - um[o]) / (2 * h)) < 1e-8
        assert abs(u0[o + 2] - (up[o + 1] - um[o + 1]) / (2 * h)) < 1e-9
        q = op[f"rho_pd_{tk.name}"]
        vd = ou[f"vd_{tk.name}"]
        np.testing.assert_allclose(u0[vd:vd + 3], (pp[q:q + 3] - pm[q:q + 3]) / (2 * h), atol=1e-8)
        assert u0[o + 1] > 0  # the level falls, the pendulum lengthens


@pytest.mark.parametrize("integrator", ["dop853", "rk4"])
def test_held_torque_program_is_a_couple_with_the_right_impulse(integrator):
    """A piecewise-constant moment T_e (a pure couple) leaves linear momentum unchanged and changes
    the angular momentum about o by the integral of C(t) T_e dt, the held value over exactly its
    interval (sampled at each step's middle, never leaking into the next interval)."""
    v = config.load()
    prog = {"t": [0.0, 1.0, 2.5], "value": [[0, 0, 0], [300.0, -800.0, 500.0], [0, 0, 0]],
            "interpolation": "hold"}
    # at rest at o: the angular momentum about o is then small and its change is not lost in
    # round-off (in orbit |L| ~ 4e14 kg m^2/s)
    initial = dict(FREE["initial"], position=[0.0, 0.0, 0.0], velocity=[0.0, 0.0, 0.0])
    raw = dict(FREE, duration=4.0, output_step=0.005, integrator=integrator, step=0.005,
               inputs={"T_e": prog}, initial=initial)
    r, d = go(v, raw)
    L = d.invariants["angular_momentum"]
    P = d.invariants["momentum"]
    assert np.max(np.abs(P - P[0])) < 1e-9
    t = r.trajectory.t
    Te = np.where(((t >= 1.0) & (t < 2.5))[:, None], np.array([300.0, -800.0, 500.0]), 0.0)
    torque_i = np.einsum("kij,kj->ki", d.C, Te)
    inside = (t >= 1.0) & (t <= 2.5)
    ti, Ti = t[inside], torque_i[inside]
    Ti[-1] = torque_i[np.nonzero(inside)[0][-1] - 1]  # the value held up to t = 2.5
    impulse = np.sum(0.5 * (Ti[1:] + Ti[:-1]) * np.diff(ti)[:, None], axis=0)
    assert np.linalg.norm(impulse) > 1000
    np.testing.assert_allclose(L[-1] - L[0], impulse, rtol=0, atol=1e-4 * np.linalg.norm(impulse))


def test_the_one_rk4_step_is_fourth_order_taylor_on_a_linear_ode():
    """For x' = A x one RK4 step is exactly sum_{k<=4} (hA)^k / k! x: an independent reference
    for the step that simulation, the OCP transcription and the C driver share."""
    from sloshgen.rk4 import rk4_step

    rng = np.random.default_rng(4)
    A = rng.normal(size=(5, 5))
    x = rng.normal(size=5)
    h = 0.1
    P = np.eye(5)
    term = np.eye(5)
    for k in range(1, 5):
        term = term @ (h * A) / k
        P = P + term
    got = rk4_step(lambda t, y: A @ y, 0.0, x, h)
    np.testing.assert_allclose(got, P @ x, rtol=1e-13, atol=1e-13)
    # and it is the C engine's loop: the template writes the same stages in the same order
    tpl = (Path(__file__).resolve().parents[1] / "sloshgen" / "simulation" / "templates" / "rk4.h.j2").read_text()
    assert "x[i] = x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);" in tpl


def test_a_pitch_past_90_deg_reads_as_one_rotation():
    """3-2-1 angles of a 120 deg pitch are (180, 60, 180): the summary states the rotation itself."""
    from sloshgen.dynamics.attitude import dcm_from_euler_321

    C0 = dcm_from_euler_321(0.3, 0.1, -0.2)
    turn = dcm_from_euler_321(0.0, math.radians(120.0), 0.0)  # 120 deg about body y
    r = results.rotation_from_start(np.stack([C0, C0 @ turn]))
    assert abs(r["rotation_from_start_deg"] - 120.0) < 1e-9
    np.testing.assert_allclose(r["rotation_axis_initial_body"], [0.0, 1.0, 0.0], atol=1e-12)
    half = results.rotation_from_start(np.stack([C0, C0 @ dcm_from_euler_321(math.pi, 0.0, 0.0)]))
    assert abs(half["rotation_from_start_deg"] - 180.0) < 1e-9
    np.testing.assert_allclose(np.abs(half["rotation_axis_initial_body"]), [0.0, 0.0, 1.0], atol=1e-7)
