"""The diagnosis before the solve (sloshgen.ocp.diagnose): a study whose actuator cannot hold the
steady moment about the centre of mass, or cannot turn the rigid body by the target's angle within
the horizon, refused in one line before any NLP is built; every study that solves passes. Each
number is checked against a computation of the test's own from the vehicle's numbers."""

import math
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq
from tables import SLEW, merged

from sloshgen import mission, ocp
from sloshgen.codegen import config
from sloshgen.codegen.model import default_values
from sloshgen.dynamics import offsets
from sloshgen.escape import MAX_MESSAGE
from sloshgen.mission.studies import centre_of_mass
from sloshgen.ocp import diagnose
from sloshgen.validate import ConfigError

LANDER = Path(__file__).parent / "missions" / "lander.toml"
AUX = '\n[[tank]]\nname = "aux"\nbob_mass = 30.0\nsuspension = [1.0, 0.5, 0.3]\nlength = 0.15\n'


def _mission(tmp_path, study="", extra=""):
    """The built-in vehicle with the built-in stage's [study.slew], ``study`` merged in."""
    text = (config.DEFAULT_CONFIG.read_text() + extra
            + '\n[scenario.coast]\nduration = 1.0\n[scenario.coast.parameters]\nmu = 0.0\n[study.slew]\n' + SLEW)
    cfg = tmp_path / "v.toml"
    cfg.write_text(merged(text, study) if study else text)
    return mission.load(cfg)


def _setup(m, name="slew"):
    return ocp.setup(m.vehicle, m.study(name))


def _refusal(s) -> str:
    with pytest.raises(ConfigError) as e:
        ocp.diagnose_before(s)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"study.{s.study.name}: ")
    return msg


def _inertia_about_com(masses) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass and inertia about it of point masses [(m, position)]."""
    M = sum(mm for mm, _ in masses)
    c = sum(mm * np.asarray(r, float) for mm, r in masses) / M
    J = sum(mm * (np.dot(r - c, r - c) * np.eye(3) - np.outer(r - c, r - c))
            for mm, r in ((mm, np.asarray(r, float)) for mm, r in masses))
    return c, J


def _hanging(v):
    """The vehicle's point masses, each bob hanging at its rest position: [(m, position from p)]."""
    return [(v.body_mass, v.body_com)] + [(t.bob_mass, np.add(t.suspension, np.multiply(t.length, t.rest_direction)))
                                          for t in v.tanks]


# ---------------------------------------------------------------------------------------------
# Studies that solve pass
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["slew", "slew_robust", "switch"])
def test_the_builtin_studies_pass(name):
    m = mission.load()
    s = _setup(m, name)
    ocp.diagnose_before(s)
    r = ocp.diagnose_report(s)
    assert r["control"] == ("gimbal" if name == "switch" else "torque")
    if name == "switch":
        # the thrust through the gimbal at p (19.84 kN) within +-2 deg: F c_x sin(2 deg) either way,
        # c from the rigid body's own properties at the burn's 10 s
        c = np.array(ca.evalf(ocp.rigid_properties(s, ca.DM(s.study.start))[1])).ravel()
        F = 3200.0 * (4.3 + 1.9)
        lo, hi = r["gimbal_moment_y_N_m"]
        np.testing.assert_allclose([lo, hi], [-F * c[0] * math.sin(math.radians(2.0)),
                                              F * c[0] * math.sin(math.radians(2.0))], rtol=1e-6)
        assert "rigid_time_lower_bound_s" not in r
        return
    # the settling force acts through the centre of mass: no steady moment
    assert np.linalg.norm(r["steady_moment_N_m"]) < 1e-9
    assert 0 < r["rigid_time_lower_bound_s"] < r["horizon_s"]
    assert r["rigid_inertia_about"] == "y"  # pitch torque, a vehicle symmetric about its pitch plane


def test_the_frozen_vehicle_is_the_rigid_bodys():
    """The diagnosis's mass, centre of mass and inertia are those of the rigid-body optimum's
    model (rigid_properties: the bobs hanging along their rest directions), and the vehicle's own
    numbers by the parallel axes."""
    m = mission.load()
    s = _setup(m)
    r = ocp.diagnose_report(s)
    Mt, com, J, u = ocp.rigid_properties(s, ca.DM(0.0))
    assert r["mass_kg"] == pytest.approx(float(ca.evalf(Mt)), rel=1e-12)
    np.testing.assert_allclose(r["centre_of_mass_m"], np.array(ca.evalf(com)).ravel(), atol=1e-12)
    np.testing.assert_allclose(r["inertia_kg_m2"], np.array(ca.evalf(J)), rtol=1e-12, atol=1e-9)
    c, Jp = _inertia_about_com(_hanging(m.vehicle))
    np.testing.assert_allclose(r["inertia_kg_m2"], Jp + np.array(m.vehicle.body_inertia), rtol=1e-12)


def test_the_test_vehicles_studies_that_solve_pass(tmp_path):
    """The studies tests/test_ocp_vehicles.py solves: a tank off the pitch plane (the full torque
    with per-axis bounds), a rotation about [0.3, 0.5, 0.8]; and the slew in 12 s, which IPOPT
    finds no solution for but the rigid body could fly (a necessary condition does not refuse it),
    so neither the longer horizon that solves."""
    ax = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    h = math.radians(40.0) / 2
    q = [math.cos(h), *(float(math.sin(h) * a) for a in ax)]
    for study, extra in [
        ("\n[study.slew]\nbound = [800.0, 1500.0, 1200.0]\nrate_bound = [1000.0, 1500.0, 1500.0]\nintervals = 20\n",
         AUX),
        (f"\n[study.slew]\nquaternion = {q}\nintervals = 20\n", ""),
        ("\n[study.slew]\nhorizon = 12.0\nintervals = 20\n", ""),
    ]:
        s = _setup(_mission(tmp_path, study, extra))
        ocp.diagnose_before(s)
        assert ocp.diagnose_report(s)["rigid_time_lower_bound_s"] < 12.0


def test_the_bound_is_the_rigid_bodys_own_minimum_time():
    """The bound without rate bound, with the pitch inertia, is the rigid body's minimum-time
    optimum (bang-bang, solved by IPOPT on the rigid model: solve_rigid's abrupt manoeuvre) to the
    solver's accuracy, and the diagnosis's bound with the rate bound and the propellant's swing is
    below the rigid optimum with the rate bound."""
    m = mission.load()
    s = _setup(m)
    st = s.study
    r = ocp.diagnose_report(s)
    J_yy = r["inertia_kg_m2"][1][1]
    abrupt = ocp.solve_rigid(s, abrupt=True)
    assert abrupt.stats["success"]
    assert ocp.rigid_min_time(st.rotation[1], J_yy, st.control_bounds) == pytest.approx(abrupt.T, rel=1e-6)
    assert ocp.rigid_min_time(st.rotation[1], J_yy, st.control_bounds) <= abrupt.T
    rated = ocp.solve_rigid(s)
    assert rated.stats["success"] and r["rigid_time_lower_bound_s"] < rated.T


# ---------------------------------------------------------------------------------------------
# The steady moment about the centre of mass
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("point,axes,axis", [([1.0, 0.0, 0.14], "auto", 1), ([1.0, 0.1, 0.0], "xyz", 2)])
def test_a_settling_force_off_the_centre_of_mass_beyond_the_bound_is_refused(tmp_path, point, axes, axis):
    """The settling force 2000 N along x at a point 0.14 m below (0.1 m beside) the centre of mass:
    (point - c) x F, 280 N m about y (200 N m about z), beyond a 40 N m bound; passed with a bound
    1.5 times the moment."""
    study = f'\n[study.slew]\nsettling_point = {point}\nbound = 40.0\naxes = "{axes}"\n'
    m = _mission(tmp_path, study)
    c = np.array(centre_of_mass(default_values(m.vehicle)))
    M = np.cross(np.array(point) - c, [2000.0, 0.0, 0.0])
    s = _setup(m)
    msg = _refusal(s)
    name = "xyz"[axis]
    assert f"the steady moment about the centre of mass is {abs(M[axis]):.3g} N m about {name}" in msg
    assert f"beyond the 40 N m torque bound on {name}" in msg
    assert "the settling force 2000 N at settling_point" in msg
    off = float(np.linalg.norm(np.cross(np.array(point) - c, [1.0, 0.0, 0.0])))
    assert f"{off:.3g} m off the centre of mass" in msg
    assert "study.slew.bound" in msg and "study.slew.settling_point" in msg
    np.testing.assert_allclose(ocp.diagnose_report(s)["steady_moment_N_m"], M, rtol=1e-9, atol=1e-9)
    s = _setup(_mission(tmp_path, merged(study, f"[study.slew]\nbound = {1.5 * abs(M[axis])}\n")))
    ocp.diagnose_before(s)


def test_a_moment_about_an_axis_without_control_is_refused(tmp_path):
    """A moment about z (the settling force beside the centre of mass) with a torque about y alone:
    no bound holds it, whatever its size. (setup refuses such a vehicle first, the settling force
    off the pitch plane; the diagnosis refuses it on its own too.)"""
    s = _setup(_mission(tmp_path, '\n[study.slew]\nsettling_point = [1.0, 0.1, 0.0]\naxes = "xyz"\n'))
    ocp.diagnose_before(s)  # the full torque holds the 200 N m
    msg = _refusal(replace(s, study=replace(s.study, axes="y")))
    assert "200 N m about z" in msg and "does not act about" in msg and 'study.slew.axes = "xyz"' in msg


def _lander(tmp_path, gravity="on"):
    cfg = tmp_path / "lander.toml"
    cfg.write_text(LANDER.read_text() + "\n[study.slew]\nbound = 200.0\nrate_bound = 400.0\n"
                   f'settling_force = [300.0, 0.0, 0.0]\ngravity = "{gravity}"\n')
    return mission.load(cfg)


def test_the_gravity_gradient_is_that_of_the_point_masses_gravity_acts_on(tmp_path):
    """The lander in its 100 km lunar orbit, gravity on: the moment is the gradient's 3 mu / r^3
    (r^ x J r^) about the centre of mass, r from the Moon's centre (p on the inertial z axis, the
    body axes the inertial ones at the start) and J the inertia of the point masses the kernels
    put gravity on, the body's centre of mass and the bobs. That the body's own inertia feels no
    gradient is the kernels': with the bobs' masses made negligible, the body does not turn."""
    m = _lander(tmp_path)
    v = m.vehicle
    c, J_pts = _inertia_about_com(_hanging(v))
    r = np.array(v.nominal_orbit()[0]) + c
    rh = r / np.linalg.norm(r)
    want = 3 * v.mu / np.linalg.norm(r) ** 3 * np.cross(rh, J_pts @ rh)
    s = _setup(m)
    rep = ocp.diagnose_report(s)
    got = np.array(rep["steady_moment_parts_N_m"]["gravity_gradient"])
    assert np.linalg.norm(want) > 1e-6  # the lander's products of inertia: a moment to see
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.linalg.norm(want))
    np.testing.assert_allclose(rep["steady_moment_N_m"], want, rtol=1e-6, atol=1e-9 * np.linalg.norm(want))
    ocp.diagnose_before(s)
    # gravity off: no gradient
    off = ocp.diagnose_report(_setup(_lander(tmp_path, "off")))
    assert not np.any(off["steady_moment_parts_N_m"]["gravity_gradient"])
    # the kernels: the body alone (bobs of 1e-12 kg) in the same field does not turn
    u, p = diagnose._at_start(s)
    op, ox = offsets(s.model.layout_p), offsets(s.model.layout_x)
    for tk in v.tanks:
        p[op[f"m_{tk.name}"][0]] = 1e-12
    ou = offsets(s.model.layout_u)
    for f in ("R", "T_R"):  # the settling force acts at the centre of mass with the bobs
        u[ou[f][0]:ou[f][0] + 3] = 0.0
    wd = np.array(s.ode(s.x0, u, p)).ravel()[ox["omega"][0]:ox["omega"][0] + 3]
    J_com = np.array(v.body_inertia)
    k = 3 * v.mu / np.linalg.norm(np.array(v.nominal_orbit()[0]) + np.array(v.body_com)) ** 3
    assert np.linalg.norm(J_com @ wd) < 1e-6 * k * np.linalg.norm(np.cross(rh, J_com @ rh))


# ---------------------------------------------------------------------------------------------
# The rigid body's least time
# ---------------------------------------------------------------------------------------------


def _ramped_time(angle, J, b, rate, N):
    """The least T of the bound for one axis, closed form: tau(s) = min(b, rate (s + T / N)) up to
    T / 2 (the bound from the end mirrors it), angle J = 2 integral_0^(T/2) (T/2 - s) tau(s) ds."""
    def reach(T):
        h, half = T / N, T / 2
        s1 = max(0.0, min(half, b / rate - h))
        ramp = rate * (half / 2 * s1 ** 2 + half * h * s1 - s1 ** 3 / 3 - h * s1 ** 2 / 2)
        return 2 * (ramp + b * (half - s1) ** 2 / 2) - angle * J
    return brentq(reach, 1e-6, 1e4, xtol=1e-14, rtol=1e-14)


def test_the_least_time_on_numbers():
    """Without rate bound: the bang-bang time 2 sqrt(angle J / b) (the torque's norm over its axes,
    the disturbance added); with one: the closed form of the ramped torque; ending within a
    momentum H_e: sooner. Each against the test's own closed form."""
    th, J = math.radians(60.0), 2.1e4
    assert ocp.rigid_min_time(th, J, (1500.0,)) == pytest.approx(2 * math.sqrt(th * J / 1500.0), rel=1e-9)
    assert ocp.rigid_min_time(th, J, (300.0, 400.0, 1200.0)) == pytest.approx(2 * math.sqrt(th * J / 1300.0),
                                                                             rel=1e-9)
    assert ocp.rigid_min_time(th, J, (1500.0,), disturbance=100.0) == pytest.approx(2 * math.sqrt(th * J / 1600.0),
                                                                                   rel=1e-9)
    for b, rate, N in [(1500.0, 1500.0, 30), (40.0, 10.0, 20), (1500.0, 1e6, 30), (100.0, 1.0, 8)]:
        assert ocp.rigid_min_time(th, J, (b,), (rate,), intervals=N) == pytest.approx(
            _ramped_time(th, J, b, rate, N), rel=1e-6)
    # ending with momentum up to H_e (constant torque tau): tau t*^2 / 2 + H_e (T - t*) + tau (T - t*)^2 / 2,
    # the bounds from the start and the end meeting at t* = (H_e + tau T) / (2 tau)
    tau, He = 1500.0, 2000.0

    def reach(T):
        ts = (He + tau * T) / (2 * tau)
        return tau * ts ** 2 / 2 + He * (T - ts) + tau * (T - ts) ** 2 / 2 - th * J
    assert ocp.rigid_min_time(th, J, (tau,), end_momentum=He) == pytest.approx(brentq(reach, 1.0, 100.0), rel=1e-6)
    assert ocp.rigid_min_time(th, J, (tau,), end_momentum=He) < ocp.rigid_min_time(th, J, (tau,))
    assert ocp.rigid_min_time(0.0, J, (tau,)) == 0.0


def test_a_horizon_too_short_for_the_rigid_body_is_refused(tmp_path):
    """A 5 s horizon for the 60 deg slew: the rigid body needs 7.15 s (pitch inertia 1.66e4 kg m^2,
    1.5 kN m ramped at 1.5 kN m/s on 30 intervals, the inertia lowered by the bobs' swing within
    5 deg). The number is the test's closed form at the inertia the report names, which is below
    the vehicle's pitch inertia computed here (so the time below the bang-bang one); the horizon
    2 % above it passes."""
    m = _mission(tmp_path, "\n[study.slew]\nhorizon = 5.0\n")
    s = _setup(m)
    msg = _refusal(s)
    T = float(msg.split("needs at least ")[1].split(" s")[0])
    assert "(a lower bound) to turn 60 deg with 1500 N m (1500 N m/s), about y" in msg
    assert "the horizon is 5 s" in msg and "study.slew.horizon" in msg and "study.slew.bound" in msg
    r = ocp.diagnose_report(s)
    lam = r["inertia_within_path_bound_kg_m2"][0]
    c, Jp = _inertia_about_com(_hanging(m.vehicle))
    J_yy = Jp[1, 1] + m.vehicle.body_inertia[1][1]
    assert 0.95 * J_yy < lam < J_yy
    th = math.radians(60.0)
    want = _ramped_time(th, lam, 1500.0, 1500.0, s.study.intervals)
    assert T == pytest.approx(want, rel=5e-3) and r["rigid_time_lower_bound_s"] == pytest.approx(want, rel=1e-6)
    assert T < _ramped_time(th, J_yy, 1500.0, 1500.0, s.study.intervals)
    assert r["rigid_time_lower_bound_s"] < 2 * math.sqrt(th * J_yy / 1500.0) + 1500.0 / 1500.0  # bang-bang plus a ramp
    ocp.diagnose_before(replace(s, study=replace(s.study, horizon=1.02 * r["rigid_time_lower_bound_s"])))
    # a full torque about a vehicle whose least inertia is its roll's: the bound takes the least
    s3 = _setup(_mission(tmp_path, '\n[study.slew]\nhorizon = 2.0\naxes = "xyz"\n'))
    msg = _refusal(s3)
    r3 = ocp.diagnose_report(s3)
    assert r3["rigid_inertia_about"] == "least" and "about its least inertia" in msg
    assert r3["least_inertia_kg_m2"] == pytest.approx(np.linalg.eigvalsh(Jp + np.array(m.vehicle.body_inertia))[0],
                                                      rel=1e-12)
    assert r3["inertia_within_path_bound_kg_m2"][0] < r3["least_inertia_kg_m2"]


# ---------------------------------------------------------------------------------------------
# A robust ensemble whose members' steady moments differ
# ---------------------------------------------------------------------------------------------


def _lander_robust(tmp_path, robust="", tank="ox_left", sigma=6.76):
    """The lander under a 1.5 kN settling force with one dispersion: a bob's mass, by default the
    left oxidizer's, sigma 6.76 kg (members at -+20.28 kg), 0.55 m off the x-z plane."""
    cfg = tmp_path / "lander_robust.toml"
    cfg.write_text(LANDER.read_text() + "\n[study.slew]\nbound = [60.0, 80.0, 70.0]\nrate_bound = [60.0, 80.0, 70.0]\n"
                   "settling_force = [1500.0, 0.0, 0.0]\n\n[study.slew_robust]\nintervals = 15\n" + robust
                   + f'\n[[study.slew_robust.dispersion]]\ntarget = "parameters.m_{tank}[0]"\n'
                   f'distribution = "normal"\nsigma = {sigma}\n')
    return mission.load(cfg)


def test_the_members_moment_spread_is_what_their_replays_show(tmp_path):
    """The settling force acts through the nominal centre of mass; 20.28 kg more or less in a bob
    0.55 m off the axis moves each member's centre of mass by about 1 cm, so the members' steady
    moments differ by |dc x R|. The moments are checked against the test's own centres of mass,
    and the rate their difference builds is what the simulator shows: the rigid programme, flown
    (DOP853) by the two members, leaves them turning apart at that rate at its end."""
    from sloshgen.ocp import certificate

    m = _lander_robust(tmp_path)
    s = _setup(m, "slew_robust")
    members = ocp.ensemble(s)
    assert [mb.label for mb in members] == ["nominal", "parameters.m_ox_left[0] -20.28",
                                            "parameters.m_ox_left[0] +20.28"]
    rigid = ocp.solve_rigid(s)
    sp = ocp.moment_spread(s, members, rigid.T)
    assert sp.members == (members[1].label, members[2].label)
    v = m.vehicle
    R = np.array([1500.0, 0.0, 0.0])

    def com(extra):
        pts = _hanging(v)
        i = 1 + [t.name for t in v.tanks].index("ox_left")
        pts[i] = (pts[i][0] + extra, pts[i][1])
        return _inertia_about_com(pts)[0]
    c0 = com(0.0)  # where the settling force acts (the nominal centre of mass)
    # each member's moment about its own centre of mass of R acting at c0: (c0 - c) x R
    want = np.cross(c0 - com(-20.28), R) - np.cross(c0 - com(20.28), R)
    np.testing.assert_allclose(sp.difference, want, rtol=1e-6, atol=1e-9 * np.linalg.norm(want))
    o = offsets(s.model.layout_x)["omega"][0]
    ends = {mb.label: certificate._fly(s, rigid, mb)[1][-1, o:o + 3] for mb in members[1:]}
    flown = np.linalg.norm(ends[sp.members[0]] - ends[sp.members[1]])
    assert flown == pytest.approx(sp.rate, rel=0.02)
    assert math.degrees(sp.rate) > 10  # the scale the refusal below is about


def test_a_robust_ensemble_no_programme_can_hold_is_refused_before_the_solve(tmp_path):
    """The members above turn apart at about 11 deg/s by the rigid body's least time, against the
    0.1 deg/s their end rates may differ by: refused in one line naming the pair, the bound and
    the keys, before any NLP; with the rate bound loosened, the 20 deg they turn apart refuses
    it by the attitude bound. The margin's cases: the lander's pressurant bob (5 x, refused) and
    the three-tank stage (0.08 x, not); nor is a study without a spread (the built-in vehicle's
    ensemble: its dispersions move the centre of mass along the settling force)."""
    s = _setup(_lander_robust(tmp_path), "slew_robust")
    msg = _refusal(s)
    assert len("sloshgen: error: " + msg) <= MAX_MESSAGE  # the CLI's line, whole
    assert "members parameters.m_ox_left[0] -20.28 and +20.28 differ by 27.5 N m" in msg
    assert "pointing_rate_deg = 0.05" in msg and "loosen study.slew_robust.pointing_rate_deg" in msg
    assert "study.slew_robust.dispersion" in msg
    loose = _setup(_lander_robust(tmp_path, "pointing_rate_deg = 6.0\n"), "slew_robust")
    msg = _refusal(loose)
    assert "deg apart" in msg and "loosen study.slew_robust.pointing_deg" in msg
    both = _setup(_lander_robust(tmp_path, "pointing_rate_deg = 6.0\npointing_deg = 12.0\n"), "slew_robust")
    ocp.diagnose_before(both)
    # the pressurant bob, 0.12 m off the axis, at -+2.73 kg: 0.5 deg/s apart, 5 x the 0.1 allowed
    # (the solve found neither a solution nor a relaxed one in 443 s)
    msg = _refusal(_setup(_lander_robust(tmp_path, tank="pressurant", sigma=0.91), "slew_robust"))
    assert len("sloshgen: error: " + msg) <= MAX_MESSAGE
    ratio = float(msg.split(" x what pointing_rate_deg")[0].rsplit(", ", 1)[1])
    assert diagnose.SPREAD_MARGIN < ratio < 6
    # the three-tank stage's largest pair (the aux bob at -+2.34 kg): 0.008 deg/s; its ensemble solves
    three = _setup(_mission(tmp_path, extra=AUX), "slew_robust")
    ocp.diagnose_before(three)
    sp = ocp.moment_spread(three, ocp.ensemble(three), 3.0)
    assert sp.members == ("parameters.m_aux[0] -2.34", "parameters.m_aux[0] +2.34")
    assert math.degrees(sp.rate) < 0.01
    builtin = ocp.setup(mission.load().vehicle, mission.load().study("slew_robust"))
    sp = ocp.moment_spread(builtin, ocp.ensemble(builtin), 10.0)
    assert sp is None or sp.rate < 1e-12
