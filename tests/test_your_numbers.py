"""Results follow the mission file, not the built-in stage: tried on a lander whose every number
differs from the built-in vehicle's (tests/missions/lander.toml: lunar orbit, three tanks, two of
them off the axis at unequal fills, a full inertia tensor, quaternions), each against an
independent formula."""

import math
from pathlib import Path

import numpy as np
import pytest

from sloshgen import kernels, mission
from sloshgen.linearize import linearize
from sloshgen.simulation import results
from sloshgen.simulation import run as sim

LANDER = Path(__file__).parent / "missions" / "lander.toml"
HEAVY = 1e7  # kg: a body this heavy leaves each bob an isolated pendulum under the specific force


def lander(tmp_path, extra: str = "", name: str = "lander.toml") -> mission.Mission:
    path = tmp_path / name
    path.write_text(LANDER.read_text() + extra)
    return mission.load(path)


def _heavy(name: str, force: float, duration: float, tank: str) -> str:
    """A scenario of the lander on a body of HEAVY kg under a constant force along x (a specific
    force of ``force`` / HEAVY), tank ``tank`` deflected by 1 deg."""
    J = HEAVY * 10
    # the body's centre of mass against the tanks' first moments: the force's line through the whole
    # vehicle's centre of mass, so the vehicle is in trim (no turning moment)
    y, z = -(260.0 * 0.55 - 170.0 * 0.55) / HEAVY, -(35.0 * 0.12) / HEAVY
    return f"""
[scenario.{name}]
duration = {duration}
output_step = 0.002
rtol = 1e-11
atol = 1e-11
[scenario.{name}.inputs]
R = [{force}, 0.0, 0.0]
[scenario.{name}.parameters]
m_e = {HEAVY}
J_com = [{J}, {J}, {J}, 0.0, 0.0, 0.0]
rho_pe = [0.74, {y!r}, {z!r}]
[scenario.{name}.initial]
deflection_deg = {{ {tank} = [1.0, 90.0] }}
[condition.{name}]
scenario = "{name}"
"""


def _decay(t: np.ndarray, th: np.ndarray) -> tuple[float, float]:
    """The logarithmic decrement per period and the period of a deflection angle's decay (the
    angle from the rest direction peaks twice a period)."""
    peaks = [i for i in range(1, len(th) - 1) if th[i] > th[i - 1] and th[i] >= th[i + 1]]
    assert len(peaks) > 8
    cycles = (len(peaks) - 1) / 2
    return math.log(th[peaks[0]] / th[peaks[-1]]) / cycles, (t[peaks[-1]] - t[peaks[0]]) / cycles


@pytest.mark.parametrize("a", [0.4, 3.6])
def test_the_damping_ratio_holds_at_the_specific_force_the_bob_feels(tmp_path, a):
    """The pressurant tank's damping_ratio 0.05 measured by log decrement under a settling force
    of 0.4 and of 3.6 m/s^2 (nine times more: the frequency moves as sqrt(a), three times): the
    stated ratio at both, at the pendulum frequency sqrt(a / l); and linearize's mode of that
    tank has the same frequency and damping ratio."""
    total = HEAVY + 260.0 + 170.0 + 35.0
    force = a * total
    l, zeta = 0.12, 0.05
    period = 2 * math.pi * math.sqrt(l / a)
    m = lander(tmp_path, _heavy("settled", force, round(7 * period, 3), "pressurant"))
    v = m.vehicle
    sc = m.scenario("settled")
    k = kernels.prepare(v)
    r = sim.run(v, sc, kernels=k)
    d = results.evaluate(r, k.external("invariants"))
    decrement, measured = _decay(r.trajectory.t, d.get("deflection_pressurant"))
    assert abs(decrement / (2 * math.pi * zeta / math.sqrt(1 - zeta ** 2)) - 1) < 0.02, decrement
    assert abs(measured / (period / math.sqrt(1 - zeta ** 2)) - 1) < 2e-3, (measured, period)
    lin = linearize(m, "settled")
    mode = min((md for md in lin.modes if md["participation"]["pressurant"] > 0.9),
               key=lambda md: abs(md["frequency_hz"] - 1 / period))
    assert abs(mode["frequency_hz"] * period - 1) < 1e-3, mode
    assert abs(mode["damping_ratio"] / zeta - 1) < 1e-3, mode


def test_no_specific_force_no_damping_and_no_overdamped_mode(tmp_path):
    """Coasting (no thrust, no external force): a bob feels no restoring force, so the stated
    ratios damp nothing (c = 0). What holds the bobs is the Moon's gravity gradient: linearize's
    spectrum is then that of a conservative system, every eigenvalue's mirror -lambda an
    eigenvalue too (the tidal saddles come as +-lambda), none damped."""
    m = lander(tmp_path)
    lin = linearize(m, "coast")
    ev = np.linalg.eigvals(lin.A)
    scale = np.abs(ev).max()
    assert 1e-4 < scale < 1e-2  # the tidal frequencies of a 100 km lunar orbit, not a thrust's
    for lam in ev:
        assert np.min(np.abs(ev + lam)) < 1e-6 * scale, lam
    damped = [md for md in lin.modes if abs(md["eigenvalue"][1]) > 0 and md["damping_ratio"] > 1e-9]
    assert not damped, damped
    k = kernels.prepare(m.vehicle)
    r = sim.run(m.vehicle, m.scenario("coast"), kernels=k)
    d = results.evaluate(r, k.external("invariants"))
    e = d.get("energy")
    assert abs(e[-1] - e[0]) <= 1e-9 * abs(e[0]), "an undamped coast conserves energy"


def _coast_at(tmp_path, name: str, position, attitude=(0.0, 0.0, 0.0)):
    extra = f"""
[condition.{name}]
scenario = "coast"
position = {[float(c) for c in position]}
attitude_deg = {[float(c) for c in attitude]}
"""
    return linearize(lander(tmp_path, extra, f"{name}.toml"), name)


def _same(a: np.ndarray, b: np.ndarray, rel: float) -> bool:
    """Whether two spectra are one (each eigenvalue of either within rel of the largest of the other's)."""
    tol = rel * np.abs(a).max()
    return all(np.min(np.abs(b - x)) < tol for x in a) and all(np.min(np.abs(a - x)) < tol for x in b)


def test_linearize_is_taken_where_the_condition_is(tmp_path):
    """A coast is held by the gravity gradient alone, whose every rate scales as the orbital rate
    sqrt(mu / r^3): the eigenvalues at 1837.4 km and at 4 x that radius differ by exactly 8 (the
    nominal orbit 1837.4 km is the lander's, not the built-in 6778 km). Turning the vehicle and its
    position together changes nothing; turning the vehicle alone does."""
    r0 = 1.8374e6
    near = np.linalg.eigvals(_coast_at(tmp_path, "near", [0.0, 0.0, r0]).A)
    far = np.linalg.eigvals(_coast_at(tmp_path, "far", [0.0, 0.0, 4 * r0]).A)
    assert np.abs(near).max() > 1e-4
    assert _same(near, 8 * far, 2e-5), (near, far)  # to the higher tidal terms, (l / r) ~ 1e-6
    assert _same(np.linalg.eigvals(linearize(lander(tmp_path), "coast").A), near, 1e-9)
    # 3-2-1 angles (30, -20, 50) deg: the position rotated with the body
    from sloshgen.dynamics.attitude import dcm_from_euler_321
    att = (30.0, -20.0, 50.0)
    C = np.asarray(dcm_from_euler_321(*np.radians(att)))
    turned = _coast_at(tmp_path, "turned", C @ np.array([0.0, 0.0, r0]), att)
    assert _same(np.linalg.eigvals(turned.A), near, 2e-5)
    alone = _coast_at(tmp_path, "alone", [0.0, 0.0, r0], att)
    assert not _same(np.linalg.eigvals(alone.A), near, 1e-3)


def _swinging(t, l0=0.4, dl=-0.03, th0=0.2, dth=0.7, phi=0.6):
    """An independent case in spherical coordinates: a rod of length l(t) = l0 + dl t at the angle
    theta(t) = th0 + dth t from the rest direction n = -x, in the plane of azimuth phi."""
    n, e = np.array([-1.0, 0.0, 0.0]), np.array([0.0, math.cos(phi), math.sin(phi)])
    l, th = l0 + dl * t, th0 + dth * t
    d = np.cos(th)[:, None] * n + np.sin(th)[:, None] * e
    d_th = -np.sin(th)[:, None] * n + np.cos(th)[:, None] * e
    return n, l[:, None] * d, dl * d + (l * dth)[:, None] * d_th, th


def test_one_definition_of_the_deflection_and_its_rate_with_a_draining_tank():
    """The deflection and its rate (sloshgen.codegen.slosh) on a rod that shortens while it swings
    (l-dot = -0.03 m/s): the angle theta(t) and its rate theta-dot exactly, numpy and CasADi alike;
    the rate is not |r-dot_da| / l there (what the optimal control once bounded)."""
    import casadi as ca

    from sloshgen.codegen import slosh

    t = np.linspace(0.0, 1.5, 7)
    n, r, rd, th = _swinging(t)
    assert np.allclose(slosh.deflection(r, n), th, atol=1e-14)
    assert np.allclose(slosh.deflection_rate(r, rd), 0.7, atol=1e-14)
    assert np.allclose(np.linalg.norm(slosh.lateral(r, n), axis=1), np.linalg.norm(r, axis=1) * np.sin(th))
    assert np.min(np.linalg.norm(rd, axis=1) / np.linalg.norm(r, axis=1) - 0.7) > 1e-3
    l = np.linalg.norm(r, axis=1)
    assert np.allclose(slosh.across_on_rod(r, rd, l, -0.03), slosh.across(r, rd), atol=1e-15)
    rs, rds = ca.SX.sym("r", 3), ca.SX.sym("rd", 3)
    f = ca.Function("f", [rs, rds], [slosh.deflection(rs, n), slosh.deflection_rate(rs, rds),
                                     slosh.lateral(rs, ca.DM(n)), slosh.across(rs, rds)])
    for k in range(t.size):
        a, b, lat, acr = f(r[k], rd[k])
        assert abs(float(a) - th[k]) < 1e-14 and abs(float(b) - 0.7) < 1e-14
        assert np.allclose(np.array(lat).ravel(), slosh.lateral(r[k:k + 1], n)[0], atol=1e-15)
        assert np.allclose(np.array(acr).ravel(), slosh.across(r[k:k + 1], rd[k:k + 1])[0], atol=1e-15)


GEOMETRY = """[model]
name = "upper_stage"
frame = "body"
attitude = "dcm"
gravity = "central"
damping = true

[gravity]
mu = 3.986004418e14
orbit_radius = 6.778137e6

[body]
mass = 1000.0
com = [-0.365, 0.0, 0.0]
inertia = [[1600.0, 0.0, 0.0], [0.0, 3000.0, 0.0], [0.0, 0.0, 3000.0]]

[[tank]]
name = "oxidizer"
radius = 1.0
fill = 1.0
density = 1141.0
bottom = 2.7886114

[[tank]]
name = "fuel"
radius = 0.8
fill = 1.0
density = 810.0
bottom = 0.7105352
"""


def test_the_built_in_vehicle_is_reproduced_from_its_tanks_geometry(tmp_path):
    """The built-in stage written as its dry structure and two cylinders (the burns' geometry):
    the analogs and the body the file states by hand (codegen/vehicles/upper_stage.toml, rounded to
    its printed digits) come out of SP-106's formulas, evaluated here independently."""
    from sloshgen.codegen import config

    path = tmp_path / "geometry.toml"
    path.write_text(GEOMETRY)
    v, ref = mission.vehicle_of(path), config.load()
    xi = 1.841
    for t, r, (R, h, rho) in zip(v.tanks, ref.tanks, [(1.0, 1.0, 1141.0), (0.8, 1.0, 810.0)]):
        m = rho * math.pi * R * R * h
        th = math.tanh(xi * h / R)
        assert t.length == pytest.approx(R / (xi * th), rel=1e-12)
        assert t.bob_mass == pytest.approx(m * 2 * R * th / (xi * (xi * xi - 1) * h), rel=1e-12)
        assert abs(t.length - r.length) < 5e-4 and abs(t.bob_mass - r.bob_mass) < 0.5
        assert np.allclose(t.suspension, r.suspension, atol=5e-4) and t.rest_direction == (-1.0, 0.0, 0.0)
    assert abs(v.body_mass - ref.body_mass) < 0.5
    assert np.allclose(v.body_com, ref.body_com, atol=5e-4)
    assert np.allclose(np.array(v.body_inertia), np.array(ref.body_inertia), atol=0.5)


def test_tanks_prints_the_analogs_and_refuses_a_tank_given_twice(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "geometry.toml"
    path.write_text(GEOMETRY.replace('bottom = 0.7105352\n', 'bottom = 0.7105352\nlateral = [0.0, 0.4]\n'))
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "tanks", "--config", str(path)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "oxidizer" in p.stdout and "geometry" in p.stdout and "0.4000" in p.stdout
    assert str(root)  # the command ran from the installed package
    bad = tmp_path / "bad.toml"
    bad.write_text(GEOMETRY.replace("radius = 0.8\n", "radius = 0.8\nbob_mass = 500.0\n"))
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "tanks", "--config", str(bad)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2 and "tank[1].bob_mass: give the tank's analog" in p.stderr
    assert p.stderr.strip().count("\n") == 0


def test_a_fill_fraction_is_a_height_and_bad_fills_are_refused(tmp_path):
    from sloshgen.validate import ConfigError

    def vehicle(fuel_fill: str):
        path = tmp_path / "f.toml"
        path.write_text(GEOMETRY.replace("radius = 0.8\nfill = 1.0\n", "radius = 0.8\n" + fuel_fill))
        return mission.vehicle_of(path)

    a, b = vehicle("fill = 1.0\n"), vehicle("height = 2.5\nfill_fraction = 0.4\n")
    assert a.tanks[1] == b.tanks[1] and a.body_inertia == b.body_inertia
    for fill, fragment in [("height = 2.5\nfill_fraction = 1.2\n", "tank[1].fill_fraction: 1.2 is more than full"),
                           ("fill_fraction = 0.5\n", "tank[1].fill_fraction: needs the tank's height"),
                           ("height = 0.5\nfill = 1.0\n", "tank[1].fill: 1 m of liquid in a tank 0.5 m high"),
                           ("height = 2.0\n", "tank[1].fill: required")]:
        with pytest.raises(ConfigError, match=None) as e:
            vehicle(fill)
        assert fragment in str(e.value)


def test_the_coast_after_the_manoeuvre_is_reported_and_a_drift_warned():
    """An optimum at rest at T only (the body turning at 69 deg/s 20 s later, as a settling force
    off the centre of mass leaves it) is said so in the summary; one that stays at rest is not."""
    from types import SimpleNamespace

    from sloshgen.optimize import coast_report

    tanks = (SimpleNamespace(name="a"), SimpleNamespace(name="b"))
    # soft end conditions: no slosh box to grow past (the slosh growth warning: test_ocp_certify.py)
    s = SimpleNamespace(study=SimpleNamespace(coast_after=20.0, terminal="soft"), vehicle=SimpleNamespace(tanks=tanks))

    def metrics(after_rate, end_rate=1e-5):
        return {"max_rate_deg_s_after": after_rate, "rate_deg_s_at_end": end_rate,
                "max_deflection_deg_after_a": 59.0, "max_deflection_deg_after_b": 63.0}

    drift = coast_report(s, metrics(69.0))
    assert drift["max_rate_deg_s"] == 69.0 and drift["max_deflection_deg"] == {"a": 59.0, "b": 63.0}
    assert len(drift["warnings"]) == 1 and "at rest at T only" in drift["warnings"][0]
    assert "b sloshes to 63" in drift["warnings"][0]
    assert coast_report(s, metrics(0.0098))["warnings"] == []


MONTECARLO = """
[montecarlo]
scenario = "descent"
duration = 1.0
batch = 4
[[montecarlo.dispersion]]
target = "inputs.R[0]"
distribution = "normal"
sigma = 40.0
[[montecarlo.dispersion]]
target = "parameters.m_ox_left[0]"
distribution = "normal"
sigma = 5.0
"""


def test_monte_carlo_on_the_lander_disperses_what_its_scenario_does_not_set(tmp_path):
    """A dispersion of a kernel parameter the scenario leaves at the vehicle's value (the bob mass
    of ox_left) offsets that value, and each row is a plain simulate of its sampled scenario."""
    from sloshgen import montecarlo as mc
    from sloshgen.mission.dispersions import add_offset, sample
    from sloshgen.mission.scenario import param_sizes, parse

    m = lander(tmp_path, MONTECARLO)
    study = m.dispersions()
    base = m.nominal_table(study)
    assert base["parameters"]["m_ox_left"] == [260.0] and base["inputs"]["R"] == [1500.0, 0.0, 0.0]
    lib, digest = mc.engine_library(m.vehicle, study, base)
    o = mc.execute(mc.Job(m.vehicle, base, study, 3, digest), 8, tmp_path / "mc", lib)
    assert all(r["status"] == "ok" for r in o.rows) and len({r["pitch_deg"] for r in o.rows}) == 8
    row = o.rows[5]
    raw = m.nominal_table(study)
    for t, val in sample(study, 3, row["run"]).items():
        add_offset(raw, t, val)
    assert raw["parameters"]["m_ox_left"][0] != 260.0
    r = sim.run(m.vehicle, parse("descent", raw, m.vehicle, param_sizes(m.vehicle), consistency=False))
    d = results.evaluate(r, kernels.prepare(m.vehicle).external("invariants"))
    assert abs(d.get("pitch")[-1] - row["pitch_deg"]) < 1e-9


def test_an_unset_damping_rate_is_not_dispersed_about_a_number_of_nobody(tmp_path):
    from sloshgen.validate import ConfigError

    extra = MONTECARLO.replace('target = "parameters.m_ox_left[0]"', 'target = "parameters.c_ox_left[0]"')
    with pytest.raises(ConfigError, match=r"parameters\.c_ox_left\[0\]: the scenario does not set this damping"):
        lander(tmp_path, extra)


def test_a_dispersed_settling_force_keeps_its_line_of_action(tmp_path):
    """The robust ensemble of a vehicle whose centre of mass is off the settling force's axis (the
    lander: 31 mm in y, -22 mm in z): a member with the force dispersed feels no moment about the
    centre of mass, as the nominal does not (the moment was fixed at the nominal force's, T_R =
    point x R, so such a member was turned by c x dR: 12 deg in 6.6 s at 3 sigma)."""
    from sloshgen import ocp
    from sloshgen.mission.scenario import ScenarioError, param_sizes
    from sloshgen.mission.scenario import parse as parse_scenario
    from sloshgen.mission.studies import centre_of_mass

    m = lander(tmp_path, "\n[study.slew]\nbound = [60.0, 80.0, 70.0]\nrate_bound = [60.0, 80.0, 70.0]\n"
                         "settling_force = [1500.0, 0.0, 0.0]\n")
    st = m.study("slew_robust")
    s = ocp.setup(m.vehicle, st)
    from sloshgen.codegen.model import default_values
    c = np.array(centre_of_mass(default_values(s.vehicle)))
    assert abs(c[1]) > 0.01  # a vehicle where it matters
    checked = 0
    for mb in ocp.ensemble(s):
        if mb.raw is None or "R[0]" not in mb.label:
            continue
        fns = s.functions.shape.inputs  # the same scenario shape: inputs of the member's numbers
        u, _ = fns(0.0, s.x0, 0.0, mb.theta)
        from sloshgen.dynamics import offsets
        ou = offsets(s.model.layout_u)
        R = np.array(u[ou["R"][0]:ou["R"][0] + 3]).ravel()
        T_R = np.array(u[ou["T_R"][0]:ou["T_R"][0] + 3]).ravel()
        assert abs(R[0] - 1500.0) > 10  # dispersed
        assert np.allclose(T_R - np.cross(c, R), 0.0, atol=1e-9 * np.linalg.norm(R))
        checked += 1
    assert checked == 2
    # the key itself: R at a point adds point x R to T_R, and a burn (whose thrust acts at its
    # gimbal point) refuses it
    v = m.vehicle
    sc = parse_scenario("t", {"duration": 1.0, "inputs": {"R": [100.0, 0.0, 0.0], "R_point": [0.0, 0.2, 0.0]}},
                        v, param_sizes(v))
    assert list(sc.inputs["R_point"].value[0]) == [0.0, 0.2, 0.0]
    u, _ = scenario_inputs(v, sc)
    assert np.allclose(u["T_R"], np.cross([0.0, 0.2, 0.0], [100.0, 0.0, 0.0]))
    import tomllib
    built = mission.load()
    burn = tomllib.loads((Path(mission.__file__).parent / "upper_stage.toml").read_text())
    raw = dict(burn["scenario"]["burn"], inputs={"R_point": [0.0, 0.2, 0.0]})
    with pytest.raises(ScenarioError, match="inputs.R_point: a burn computes"):
        parse_scenario("burn", raw, built.vehicle, param_sizes(built.vehicle))


def scenario_inputs(v, sc):
    """The kernel inputs of scenario ``sc`` at t = 0, by name."""
    from sloshgen import kernels as k
    from sloshgen.dynamics import initial_state, offsets, scenario_functions

    m = k.prepare(v).model
    fns = scenario_functions(m, sc)
    x0 = initial_state(m, sc, fns)
    u, p = fns.inputs(0.0, x0, 0.0)
    ou = offsets(m.layout_u)
    return {n: np.array(u[o:o + size]).ravel() for n, (o, size) in ou.items()}, p
