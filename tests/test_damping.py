"""Slosh damping (model.damping, an extension beyond the paper) against an independent
Newton-Euler model with the same force, the energy balance, the undamped kernels and the SP-106
damping of a burn."""

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from sloshgen import kernels, mission
from sloshgen.codegen import config, model
from sloshgen.derivation import crosscheck as X
from sloshgen.mission import fill, scenario
from sloshgen.simulation import results
from sloshgen.simulation import run as sim


def damped(v=None, zeta=(0.02, 0.05), **kw):
    v = v or config.load()
    tanks = tuple(replace(t, damping_ratio=z) for t, z in zip(v.tanks, zeta))
    return replace(v, damping=True, tanks=tanks, **kw)


def make(v, raw, name="t"):
    return scenario.parse(name, raw, v, scenario.param_sizes(v))


def _random(m, rng, c):
    """Random state and inputs of model ``m`` (inertial axes) and the same instant as a Case."""
    v = m.vehicle
    d = model.default_values(v)
    C = X.random_rotation(rng)
    Xv = {e.name: np.array(d["x"][e.name], float) for e in m.layout_x.entries}
    U = {e.name: rng.normal(size=e.size) for e in m.layout_u.entries}
    P = {e.name: np.array(d["p"][e.name], float) * (1 + 0.1 * rng.normal(size=e.size))
         for e in m.layout_p.entries}
    Xv["C"] = C.ravel(order="F")
    Xv["omega"] = 0.2 * rng.normal(size=3)
    Xv["v_op"] = Xv["v_op"] + rng.normal(size=3)
    for k, t in enumerate(v.tanks):
        Xv[f"r_{t.name}"] = C @ (Xv[f"r_{t.name}"] + 0.1 * rng.normal(size=3))
        Xv[f"v_{t.name}"] = 0.3 * rng.normal(size=3)
        P[f"c_{t.name}"] = np.array([c[k]])
    flat = lambda lay, vals: np.concatenate([np.atleast_1d(vals[e.name]) for e in lay.entries])  # noqa
    x, u, p = flat(m.layout_x, Xv), flat(m.layout_u, U), flat(m.layout_p, P)
    J = P["J_com"]
    Jc = np.array([[J[0], J[3], J[4]], [J[3], J[1], J[5]], [J[4], J[5], J[2]]])
    r_op = Xv["r_op"]

    def grav(r):
        r = r_op + r
        return -P["mu"][0] * r / np.linalg.norm(r) ** 3

    m_e, r_pe = P["m_e"][0], C @ P["rho_pe"]
    tn = [t.name for t in v.tanks]
    r_pa = np.array([Xv[f"r_{n}"] for n in tn])
    case = X.Case(m_e, r_pe, C @ Jc @ C.T, U["F_e"] + m_e * grav(r_pe),
                  U["T_e"] + np.cross(r_pe, m_e * grav(r_pe)), U["R"], U["T_R"], Xv["omega"],
                  Xv["v_op"], np.array([P[f"m_{n}"][0] for n in tn]),
                  np.array([C @ P[f"rho_pd_{n}"] for n in tn]), np.array([C @ U[f"vd_{n}"] for n in tn]),
                  np.array([C @ U[f"ad_{n}"] for n in tn]), r_pa, np.array([Xv[f"v_{n}"] for n in tn]),
                  np.array([U[f"l_{n}"][0] for n in tn]), np.array([U[f"dl_{n}"][0] for n in tn]),
                  np.array([U[f"ddl_{n}"][0] for n in tn]), np.array([grav(r) for r in r_pa]),
                  np.array(c, float))
    return x, u, p, case


@pytest.mark.parametrize("n", [1, 3])
def test_damped_model_matches_newton_euler_with_the_same_force(n):
    v = damped(config.with_overrides(config.load(), pendulums=n, frame="inertial"), zeta=[0.03] * n)
    m = model.build(v)
    acc = ca.Function("acc", [m.x, m.u, m.p], [m.accelerations])
    rng = np.random.default_rng(11 + n)
    for _ in range(3):
        c = rng.uniform(0.5, 3.0, size=n)
        x, u, p, case = _random(m, rng, c)
        got = np.array(acc(x, u, p)).ravel()
        a, dw, rel = X.newton_euler(case)
        ref = np.r_[a, dw, rel.ravel()]
        assert X.relative_error(got, ref) < 1e-12
        # and the force matters: the undamped Newton-Euler answer is far from it
        a0, dw0, rel0 = X.newton_euler(replace(case, c=None))
        assert X.relative_error(got, np.r_[a0, dw0, rel0.ravel()]) > 1e-3


def test_zero_damping_reproduces_the_undamped_kernel_bit_for_bit():
    v0 = config.load()
    vd = damped(v0)
    k0, kd = kernels.prepare(v0), kernels.prepare(vd)
    f0, fd = k0.external("ode"), kd.external("ode")
    m0, md = k0.model, kd.model
    od = {e.name: o for e, o in md.layout_p.offsets()}
    rng = np.random.default_rng(5)
    d = model.default_values(v0)
    for _ in range(5):
        x = np.array(model.pack(m0.layout_x, d["x"])) + 0.05 * rng.normal(size=m0.layout_x.size)
        u = rng.normal(size=m0.layout_u.size)
        p0 = np.array(model.pack(m0.layout_p, d["p"]))
        pd = np.array(model.pack(md.layout_p, d["p"]))
        for t in v0.tanks:
            pd[od[f"c_{t.name}"]] = 0.0
        assert np.array_equal(np.array(f0(x, u, p0)), np.array(fd(x, u, pd)))
        pd[od[f"c_{v0.tanks[0].name}"]] = 1.0
        assert not np.array_equal(np.array(f0(x, u, p0)), np.array(fd(x, u, pd)))


def test_energy_decreases_by_exactly_the_dissipated_power():
    """Free coast (no gravity, no forces): the damping pair is internal and has no moment, so
    linear and angular momentum stay; the energy falls by the integral of sum D . r-dot_pa."""
    v = damped(zeta=(0.0, 0.0))
    raw = {"duration": 6.0, "output_step": 0.005, "rtol": 1e-12, "atol": 1e-12,
           "initial": {"omega": [0.03, 0.08, -0.05], "position": [0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0],
                       "deflection_deg": {"oxidizer": [12.0, 30.0], "fuel": [7.0, 200.0]},
                       "deflection_rate_deg": {"oxidizer": [5.0]}},
           "parameters": {"mu": 0.0, "c_oxidizer": 0.4, "c_fuel": 0.7}}
    sc = make(v, raw)
    k = kernels.prepare(v)
    r = sim.run(v, sc, kernels=k)
    d = results.evaluate(r, k.external("invariants"))
    E, P, L = d.invariants["energy"][:, 0], d.invariants["momentum"], d.invariants["angular_momentum"]
    x = r.trajectory.x
    ox = {e.name: o for e, o in k.model.layout_x.offsets()}
    op = {e.name: o for e, o in k.model.layout_p.offsets()}
    power = np.zeros(len(E))
    for t in v.tanks:
        r_da = x[:, ox[f"r_{t.name}"]:ox[f"r_{t.name}"] + 3] - d.p[:, op[f"rho_pd_{t.name}"]:op[f"rho_pd_{t.name}"] + 3]
        rd = x[:, ox[f"v_{t.name}"]:ox[f"v_{t.name}"] + 3]  # r-dot_pa relative; the hinge is fixed
        across = rd - np.sum(r_da * rd, axis=1)[:, None] / np.sum(r_da * r_da, axis=1)[:, None] * r_da
        D = -d.p[:, op[f"m_{t.name}"]][:, None] * d.p[:, op[f"c_{t.name}"]][:, None] * across
        power += np.sum(D * rd, axis=1)
    t = r.trajectory.t
    # Simpson on the fine output grid
    dissipated = np.concatenate([[0.0], np.cumsum((power[:-1] + power[1:]) / 2 * np.diff(t))])
    simpson = (t[1] - t[0]) / 3 * (power[0] + 4 * power[1:-1:2].sum() + 2 * power[2:-1:2].sum() + power[-1])
    assert E[0] - E[-1] > 0.05 * (E[0] - E.min() + 1e-300)
    assert abs((E[-1] - E[0]) - simpson) < 1e-6 * abs(simpson)
    assert np.max(np.abs((E - E[0]) - dissipated)) < 1e-3 * abs(dissipated[-1])
    assert np.max(np.abs(P - P[0])) < 1e-9 * max(1.0, np.abs(P).max())
    assert np.max(np.abs(L - L[0])) < 1e-9 * np.abs(L).max()


def test_sp106_damping_of_a_burn_decays_the_slosh_at_its_rate():
    """A burn on a very heavy dry stage (the pendulum is then decoupled from the body) with a
    viscous liquid: the fuel deflection decays with a logarithmic decrement per period of
    2 pi zeta / sqrt(1 - zeta^2), zeta from SP-106's smooth-wall formula at the run's fill and
    specific force, and swings at sqrt(a / l)."""
    m = mission.load()
    v = damped(m.vehicle)
    raw = m.scenario_table("burn")
    b = raw["burn"]
    heavy = 1e7
    tanks = {name: dict(t, viscosity=2e-4) for name, t in b["tank"].items()}
    burn = dict(b, tank=tanks, exhaust_velocity=b["exhaust_velocity"] * 3e4, dry_mass=heavy,
                dry_inertia=[[heavy * 10, 0, 0], [0, heavy * 10, 0], [0, 0, heavy * 10]])
    sc = scenario.parse("t", dict(raw, duration=10.0, output_step=0.002, burn=burn, rtol=1e-11, atol=1e-11,
                                  initial={"deflection_deg": {"fuel": [1.0, 90.0]}}),
                        v, scenario.param_sizes(v), consistency=False)
    k = kernels.prepare(v)
    r = sim.run(v, sc, kernels=k)
    d = results.evaluate(r, k.external("invariants"))
    th, t = d.get("deflection_fuel"), r.trajectory.t
    peaks = [i for i in range(1, len(th) - 1) if th[i] > th[i - 1] and th[i] >= th[i + 1]]
    assert len(peaks) > 8
    cycles = (len(peaks) - 1) / 2  # the deflection is an angle from the rest direction: two peaks a period
    decrement = math.log(th[peaks[0]] / th[peaks[-1]]) / cycles
    period = (t[peaks[-1]] - t[peaks[0]]) / cycles
    # the formula at the middle of the window
    mid = peaks[len(peaks) // 2]
    tf = sc.burn.tanks["fuel"]
    M = d.get("m_e")[mid] + sum(d.get(f"m_{tk.name}")[mid] for tk in v.tanks)
    a = sc.burn.exhaust_velocity * sum(x.flow for x in sc.burn.tanks.values()) / M
    h = fill.fill_height(tf, t[mid])
    zeta = fill.damping_ratio_sp106(tf, h, a)
    l = d.get("l_fuel")[mid]
    assert 2e-3 < zeta < 0.05
    assert abs(decrement / (2 * math.pi * zeta / math.sqrt(1 - zeta ** 2)) - 1) < 0.02, (decrement, zeta)
    assert abs(period / (2 * math.pi * math.sqrt(l / a)) - 1) < 2e-3


def test_monte_carlo_disperses_the_damping(tmp_path):
    """The viscosity is a number of the scenario, so a runtime input of the engine: dispersing it
    needs no rebuild, and more viscous fuel leaves less fuel slosh."""
    from sloshgen import montecarlo as mc

    text = mission.builtin_text().replace("duration = 20.0\nintegrator = \"rk4\"", "duration = 16.0\nintegrator = \"rk4\"")
    head, tail = text.split("[[montecarlo.dispersion]]", 1)  # the viscosity alone is dispersed
    text = head + "[condition." + tail.split("[condition.", 1)[1]
    text += ('\n[[montecarlo.dispersion]]\ntarget = "burn.tank.fuel.viscosity"\ndistribution = "uniform"\n'
             'low = 0.0\nhigh = 3e-3\n')
    path = tmp_path / "m.toml"
    path.write_text(text)
    m = mission.load(path)
    study = m.dispersions()
    base = m.nominal_table(study)
    v = m.vehicle
    lib, digest = mc.engine_library(v, study, base)
    rows = mc.run_batch(mc.Job(v, base, study, 3, digest), list(range(6)), lib)
    assert all(r["status"] == "ok" for r in rows)
    nu = np.array([r["d:burn.tank.fuel.viscosity"] for r in rows])
    final = np.array([r["final_deflection_fuel_deg"] for r in rows])
    assert np.ptp(nu) > 1e-3
    assert np.all(np.diff(final[np.argsort(nu)]) < 0), (nu, final)
