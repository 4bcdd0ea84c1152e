"""`sloshgen linearize`: the reduced linear model on the constraint manifold, checked against
SP-106's slosh frequency (heavy body), the closed-form frequency of a pendulum on a free
translating body, a small-amplitude nonlinear simulation with damping, and a finite-difference
linearisation of the compiled kernel on the same tangent basis."""

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from sloshgen import kernels, linearize, mission
from sloshgen.mission import fill
from sloshgen.mission.conditions import ConditionError
from sloshgen.simulation import results
from sloshgen.simulation import run as sim

ROOT = Path(__file__).resolve().parents[1]
XI = fill.XI


def mission_with(extra: str, damping: bool = False, pendulums: int = 2):
    text = mission.builtin_text()
    if damping:  # the built-in vehicle has model.damping = true and no damping ratios
        assert "damping = true" in text
        text = text.replace('rest_direction = [-1.0, 0.0, 0.0]\n', 'rest_direction = [-1.0, 0.0, 0.0]\n'
                            'damping_ratio = 0.02\n')
    if pendulums == 1:  # drop the fuel tank and the built-in tables that name it
        head, tail = text.split('[[tank]]\nname = "fuel"', 1)
        text = head + "\n" + tail.split("\n\n", 1)[1]
        text = text.split("# Scenarios for")[0]
    path = Path(tempfile.mkdtemp()) / "m.toml"
    path.write_text(text + "\n" + extra)
    return mission.load(path)


THRUST = """
[scenario.steady]
duration = 20.0
output_step = 0.01
rtol = 1e-11
atol = 1e-11
inputs = {{ R = [{F}, 0.0, 0.0] }}
parameters = {{ mu = 0.0{params} }}
initial = {{ deflection_deg = {{ {defl} }} }}

[condition.steady]
scenario = "steady"
"""


def steady(F=2.0e4, params="", defl="oxidizer = [0.5, 90.0]", **kw):
    return mission_with(THRUST.format(F=F, params=params, defl=defl), **kw)


def slosh(lin):
    return sorted({round(md["frequency_hz"], 9) for md in lin.modes if md["participation"]["attitude"] < 0.5})


def test_heavy_body_slosh_frequencies_are_sp106s():
    big = 1e9
    m = steady(F=3.0 * big, params=f", m_e = {big}, J_com = [{big * 10}, {big * 10}, {big * 10}, 0.0, 0.0, 0.0]")
    lin = linearize.linearize(m, "steady")
    v = m.vehicle
    a = float(np.linalg.norm(lin.acceleration))
    # SP-106 for the tanks these analogs stand for (codegen/vehicles/upper_stage.toml): R, h = 1 m
    expect = []
    for tk, R, h in zip(v.tanks, (1.0, 0.8), (1.0, 1.0)):
        w2 = a * XI / R * math.tanh(XI * h / R)
        expect.append(math.sqrt(w2) / (2 * math.pi))
        assert abs(tk.length - R / (XI * math.tanh(XI * h / R))) < 5e-4  # the analog's own l
    got = slosh(lin)
    assert len(got) == 2
    for g, e in zip(got, sorted(expect)):
        assert abs(g / e - 1) < 1e-3, (got, expect)


def test_pendulum_on_a_free_translating_body_has_the_closed_form_frequency():
    """Rotation locked by a huge inertia, translation free: omega^2 = F / (m_e l) exactly."""
    m = steady(params=", J_com = [1e15, 1e15, 1e15, 0.0, 0.0, 0.0]", pendulums=1)
    lin = linearize.linearize(m, "steady")
    tk = m.vehicle.tanks[0]
    expect = math.sqrt(2.0e4 / (m.vehicle.body_mass * tk.length)) / (2 * math.pi)
    got = slosh(lin)
    assert len(got) == 1 and abs(got[0] / expect - 1) < 1e-9, (got, expect)


def _planar_slosh_omega2(m_e, x_e, J, m, x_h, l, F):
    """omega^2 of one pendulum on a free rigid body under a body-fixed thrust F at p, in the
    plane: an own Lagrange model in (X, Z, theta, phi) with the thrust as a generalised force,
    linearised about the uniformly accelerating motion (sympy, sharing nothing with the kernels)."""
    import sympy as sp

    t, eps, w2 = sp.symbols("t eps w2")
    X, Z, th, ph = (sp.Function(n)(t) for n in ("X", "Z", "th", "ph"))
    dz, dth, dph = (sp.Function(n)(t) for n in ("dz", "dth", "dph"))

    def R(a):
        return sp.Matrix([[sp.cos(a), -sp.sin(a)], [sp.sin(a), sp.cos(a)]])

    P = sp.Matrix([X, Z])
    G = P + R(th) * sp.Matrix([x_e, 0])
    B = P + R(th) * (sp.Matrix([x_h, 0]) + l * sp.Matrix([-sp.cos(ph), -sp.sin(ph)]))
    T = (m_e * G.diff(t).dot(G.diff(t)) + J * th.diff(t) ** 2 + m * B.diff(t).dot(B.diff(t))) / 2
    thrust = F * R(th) * sp.Matrix([1, 0])
    sub = {X: F / (m_e + m) * t ** 2 / 2, Z: eps * dz, th: eps * dth, ph: eps * dph}
    small = [dz, dth, dph]
    Mm, K = sp.zeros(3, 3), sp.zeros(3, 3)
    for i, qi in enumerate([Z, th, ph]):
        e = sp.diff(T.diff(qi.diff(t)), t) - T.diff(qi) - thrust.dot(P.diff(qi))
        e = sp.expand(sp.diff(e.subs(sub).doit(), eps).subs(eps, 0))
        for j, v in enumerate(small):
            Mm[i, j] = e.coeff(v.diff(t, 2))
            K[i, j] = e.subs({s.diff(t, 2): 0 for s in small}).subs({s.diff(t): 0 for s in small}).coeff(v)
    roots = [complex(r) for r in sp.Poly(sp.expand((K - w2 * Mm).det()), w2).nroots()]
    return max(r.real for r in roots)


def test_pendulum_on_a_free_rigid_body_has_the_planar_lagrange_frequency():
    m = steady(pendulums=1)
    lin = linearize.linearize(m, "steady")
    v = m.vehicle
    tk = v.tanks[0]
    w2 = _planar_slosh_omega2(v.body_mass, v.body_com[0], v.body_inertia[1][1], tk.bob_mass,
                              tk.suspension[0], tk.length, 2.0e4)
    got = slosh(lin)
    assert len(got) == 1 and abs(got[0] / (math.sqrt(w2) / (2 * math.pi)) - 1) < 1e-9, (got, w2)
    # and the rotation matters: locking it (previous test) gives another frequency
    assert abs(w2 - 2.0e4 / (v.body_mass * tk.length)) > 0.05 * w2


def test_small_amplitude_simulation_has_the_linear_frequency_and_decay():
    m = steady(damping=True, pendulums=1)
    lin = linearize.linearize(m, "steady")
    [md] = [md for md in lin.modes if md["participation"]["attitude"] < 0.5][:1]
    assert 0.005 < md["damping_ratio"] < 0.05
    v = m.vehicle
    sc = m.scenarios["steady"]
    k = kernels.prepare(v)
    r = sim.run(v, sc, kernels=k)
    d = results.evaluate(r, k.external("invariants"))
    th, t = d.get("deflection_oxidizer"), r.trajectory.t
    peaks = [i for i in range(1, len(th) - 1) if th[i] > th[i - 1] and th[i] >= th[i + 1]]
    cycles = (len(peaks) - 1) / 2  # an angle from the rest direction: two peaks per period
    period = (t[peaks[-1]] - t[peaks[0]]) / cycles
    decrement = math.log(th[peaks[0]] / th[peaks[-1]]) / cycles
    zeta = decrement / math.sqrt(4 * math.pi ** 2 + decrement ** 2)
    wd = md["frequency_hz"] * math.sqrt(1 - md["damping_ratio"] ** 2)  # the damped frequency
    assert abs(1 / period / wd - 1) < 2e-3, (1 / period, wd)
    assert abs(zeta / md["damping_ratio"] - 1) < 0.03, (zeta, md["damping_ratio"])


def test_reduced_model_equals_finite_differences_of_the_compiled_kernel():
    m = mission.load()
    lin = linearize.linearize(m, "ignition")
    k = kernels.prepare(m.vehicle)
    ode = k.external("ode")
    ox = {e.name: o for e, o in k.model.layout_x.offsets()}
    keep = [i for i in range(lin.T.shape[0]) if not ox["rho_op"] <= i < ox["rho_op"] + 3]
    Ts = lin.T[keep]
    A = np.zeros_like(lin.A)
    for j in range(A.shape[1]):
        eps = 1e-6  # rad, rad/s, m/s: p moves by eps |r_op| on the orbit, still linear
        fp = np.array(ode(lin.x0 + eps * lin.T[:, j], lin.u0, lin.p0)).ravel()
        fm = np.array(ode(lin.x0 - eps * lin.T[:, j], lin.u0, lin.p0)).ravel()
        A[:, j] = np.linalg.lstsq(Ts, ((fp - fm) / (2 * eps))[keep], rcond=None)[0]
    scale = np.abs(lin.A).max()
    assert np.max(np.abs(A - lin.A)) < 1e-6 * scale
    # the plain Jacobian of the full state has spurious zero modes the reduction removes
    n = lin.x0.size
    J = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-6
        J[:, j] = (np.array(ode(lin.x0 + e, lin.u0, lin.p0)) - np.array(ode(lin.x0 - e, lin.u0, lin.p0))).ravel() / 2e-6
    zero_full = sum(abs(e) < 1e-7 for e in np.linalg.eigvals(J))
    zero_red = sum(abs(e) < 1e-7 for e in np.linalg.eigvals(lin.A))
    assert zero_full > zero_red


def test_state_space_and_files(tmp_path):
    m = mission.load()
    lin = linearize.linearize(m, "ignition")
    ss = lin.state_space()
    assert ss.nstates == 17 and "gimbal_pitch" in ss.input_labels and "omega_y" in ss.output_labels
    names = lin.write(tmp_path / "lin")
    assert {"linear.npz", "linear.mat", "modes.json", "poles.png", "bode.png"} <= set(names)
    z = np.load(tmp_path / "lin" / "linear.npz")
    np.testing.assert_array_equal(z["A"], lin.A)
    from scipy.io import loadmat

    mat = loadmat(tmp_path / "lin" / "linear.mat")
    np.testing.assert_array_equal(mat["B"], lin.B)
    doc = json.loads((tmp_path / "lin" / "modes.json").read_text())
    assert doc["modes"][0]["frequency_hz"] > 0 and doc["condition"]["name"] == "ignition"


def test_a_condition_off_equilibrium_is_refused_in_one_line(tmp_path):
    m = mission_with('[condition.turning]\nscenario = "switch"\ntime = 11.0\n')
    with pytest.raises(ConditionError, match=r"condition.turning: not an equilibrium of flight"):
        linearize.linearize(m, "turning")
    bad = Path(tempfile.mkdtemp()) / "b.toml"
    bad.write_text(mission.builtin_text() + '\n[condition.late]\nscenario = "burn"\ntime = 99.0\n')
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "linearize", "--config", str(bad), "--out",
                        str(tmp_path / "x")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0
    assert "condition.late.time: 99.0 s is after the end of scenario burn" in p.stderr
    assert not (tmp_path / "x").exists()


def test_a_condition_without_a_burn_has_its_bode_plot_too(tmp_path):
    """A coast (or a thrust given as inputs.R) has no gimbal: the Bode plot is from the pitch moment."""
    m = mission.load()
    lin = linearize.linearize(m, "coast")
    assert "gimbal_pitch" not in lin.inputs and "T_e_y" in lin.inputs
    assert "bode.png" in lin.write(tmp_path / "lin")


def test_a_tank_off_the_axis_in_orbit_is_trimmed_in_the_gravity_gradient(tmp_path, monkeypatch):
    """A small tank off the pitch plane in orbit (central gravity) under a settling thrust: its bob
    feels the gravity gradient (10^-6 of the thrust); hung along the thrust alone the condition was
    refused (d/dt rate = 5.6e-6); trimmed along the local specific force it is linearised, with
    three slosh modes and the residual (the gravity-gradient torque) reported."""
    from sloshgen.codegen import config

    # the body's centre of mass offsets the small tank's, so the thrust line passes through the
    # vehicle's: no moment, only the gradient
    body = config.DEFAULT_CONFIG.read_text()
    assert "com = [2.0, 0.0, 0.0]" in body
    body = body.replace("com = [2.0, 0.0, 0.0]", f"com = [2.0, {-30.0 * 0.5 / 4083.0!r}, {-30.0 * 0.3 / 4083.0!r}]")
    text = body + (
        '\n[[tank]]\nname = "aux"\nbob_mass = 30.0\nsuspension = [1.0, 0.5, 0.3]\nlength = 0.15\n'
        '\n[scenario.settle]\nduration = 1.0\n[scenario.settle.inputs]\nR = [2000.0, 0.0, 0.0]\n'
        '\n[condition.orbit]\nscenario = "settle"\n')
    cfg = tmp_path / "three.toml"
    cfg.write_text(text)
    m = mission.load(cfg)
    assert m.vehicle.gravity == "central"
    lin = linearize.linearize(m, "orbit")
    # what no trim of the bobs removes: the gravity-gradient torque of the off-axis mass
    assert 0 < lin.trim_residual < 1e-7
    slosh = [md for md in lin.modes if md["frequency_hz"] > 0]
    assert len(slosh) >= 3
    hang = linearize.hang_directions(lin.model, lin.u0, lin.p0, lin.acceleration)
    tilt = np.degrees(np.arccos(np.clip(-hang["aux"][0], -1, 1)))
    assert 0 < tilt < 1e-3  # the gradient tilts it, slightly
    # hung along the thrust alone, as before the trim: the gradient's 5e-6 is refused
    monkeypatch.setattr(linearize, "hang_directions",
                        lambda mm, u0, p0, a, *where: {tk.name: -a / np.linalg.norm(a) for tk in mm.vehicle.tanks})
    with pytest.raises(ConditionError, match=r"d/dt aux_rate_z = 5\.\d+e-06"):
        linearize.linearize(m, "orbit")


def test_input_and_output_matrices_equal_finite_differences_of_the_scenario_and_the_deflection():
    """B: each input's column by finite differences of the compiled kernel, the gimbal's through
    the burn scenario itself flown with a constant gimbal angle of +-eps (the scenario's thrust and
    moment, not linearize's input map), the moment's and force's on u; C: each output by finite
    differences of the nonlinear quantity on phi(z) (the deflection by the one definition of
    sloshgen.codegen.slosh, its components along e1 and e2); D = 0 (the outputs are the state's)."""
    from sloshgen.codegen import slosh
    from sloshgen.dynamics import offsets, scenario_functions
    from sloshgen.mission.scenario import param_sizes, parse

    m = mission.load()
    lin = linearize.linearize(m, "ignition")
    k = kernels.prepare(m.vehicle)
    ode = k.external("ode")
    ox, ou = offsets(k.model.layout_x), offsets(k.model.layout_u)
    keep = [i for i in range(lin.T.shape[0]) if not ox["rho_op"][0] <= i < ox["rho_op"][0] + 3]
    Ts = lin.T[keep]

    def column(fp, fm, eps):
        return np.linalg.lstsq(Ts, ((np.array(fp).ravel() - np.array(fm).ravel()) / (2 * eps))[keep], rcond=None)[0]

    def gimballed(deg):
        raw = m.scenario_table("burn")
        raw["burn"]["gimbal_deg"] = [deg[0], deg[1]]
        sc = parse("probe", raw, m.vehicle, param_sizes(m.vehicle))
        u, p = (np.array(a).ravel() for a in scenario_functions(k.model, sc).inputs(0.0, lin.x0, 0.0))
        for tk in m.vehicle.tanks:  # the condition stops the drain
            for name in (f"dl_{tk.name}", f"ddl_{tk.name}", f"vd_{tk.name}", f"ad_{tk.name}"):
                o, n = ou[name]
                u[o:o + n] = 0.0
        return u, p

    B = np.zeros_like(lin.B)
    eps_deg = 1e-4
    for j in range(2):
        d = np.zeros(2)
        d[j] = eps_deg
        (up, pp), (um, pm) = gimballed(d), gimballed(-d)
        assert np.array_equal(pp, lin.p0) and np.array_equal(pm, lin.p0)
        B[:, j] = column(ode(lin.x0, up, pp), ode(lin.x0, um, pm), math.radians(eps_deg))
    for j, (name, i) in enumerate([("T_e", 0), ("T_e", 1), ("T_e", 2), ("F_e", 0), ("F_e", 1), ("F_e", 2)]):
        eps = 1e-2  # N m, N: the model is affine in them
        e = np.zeros_like(lin.u0)
        e[ou[name][0] + i] = eps
        B[:, 2 + j] = column(ode(lin.x0, lin.u0 + e, lin.p0), ode(lin.x0, lin.u0 - e, lin.p0), eps)
    assert lin.inputs[:2] == ["gimbal_pitch", "gimbal_yaw"]
    assert np.max(np.abs(B - lin.B)) < 1e-6 * np.abs(lin.B).max(), np.abs(B - lin.B).max()

    def outputs(x):
        """The outputs of the nonlinear state x, by their own definitions."""
        C = np.array(x[ox["E"][0]:ox["E"][0] + 9]).reshape(3, 3, order="F").T  # body -> inertial
        R = lin.attitude.T @ C  # the rotation from the condition's attitude, body axes
        ang = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))
        vec = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        rot = vec * (ang / (2 * math.sin(ang)) if ang > 1e-12 else 0.5)
        y = list(np.degrees(rot)) + list(np.degrees(x[ox["omega"][0]:ox["omega"][0] + 3]))
        y += list(x[ox["v_op"][0]:ox["v_op"][0] + 3])
        op = offsets(k.model.layout_p)
        for tk in m.vehicle.tanks:
            pd = lin.p0[op[f"rho_pd_{tk.name}"][0]:op[f"rho_pd_{tk.name}"][0] + 3]
            r_da = x[ox[f"r_{tk.name}"][0]:ox[f"r_{tk.name}"][0] + 3] - pd
            lat = slosh.lateral(r_da[None, :], np.array(tk.rest_direction))[0]
            th = slosh.deflection(r_da[None, :], np.array(tk.rest_direction))[0]
            # the deflection's components along body y and z (e1, e2 of n = -x)
            y += list(np.degrees(th * lat[1:] / max(np.linalg.norm(lat), 1e-300)))
        return np.array(y)

    Cfd = np.zeros_like(lin.C)
    for j in range(lin.C.shape[1]):
        eps = 1e-7
        xp = np.array(linearize_phi(lin, j, eps))
        xm = np.array(linearize_phi(lin, j, -eps))
        Cfd[:, j] = (outputs(xp) - outputs(xm)) / (2 * eps)
    assert np.max(np.abs(Cfd - lin.C)) < 1e-5 * np.abs(lin.C).max(), np.abs(Cfd - lin.C).max()
    assert not np.any(lin.D)


def linearize_phi(lin, j, eps):
    """phi(eps e_j) to second order: x0 + T (eps e_j) leaves the manifold by O(eps^2), which the
    outputs' central differences cancel."""
    return lin.x0 + eps * lin.T[:, j]
