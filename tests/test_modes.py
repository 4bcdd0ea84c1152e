"""Several slosh modes per tank (SP-106 ch. 6): each lateral mode n of a cylindrical tank is one
pendulum, l_n = R / (xi_n tanh(xi_n h / R)), m_n = m 2 R tanh(xi_n h / R) / (xi_n (xi_n^2 - 1) h).
The references here are the textbook formulas with xi_n from scipy's roots of J_1', and the
natural frequencies omega_n^2 = (a xi_n / R) tanh(xi_n h / R) against `sloshgen linearize` of a
burn in the heavy-body limit."""

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from scipy.special import jnp_zeros

from sloshgen import linearize, mission
from sloshgen.mission import fill
from sloshgen.mission.scenario import ScenarioError, TankFill

XI = jnp_zeros(1, 3)  # 1.8412, 5.3314, 8.5363
R, RHO, H, BOTTOM = 1.0, 1141.0, 1.0, 2.7886114


def textbook(n, R=R, h=H, rho=RHO, bottom=BOTTOM):
    xi = XI[n - 1]
    m = rho * math.pi * R * R * h
    th = math.tanh(xi * h / R)
    l = R / (xi * th)
    mn = m * 2 * R * th / (xi * (xi * xi - 1) * h)
    x_bob = bottom + h / 2 + h / 2 - (2 * R / xi) * math.tanh(xi * h / (2 * R))
    return {"l": l, "m": mn, "hinge": x_bob + l, "x_bob": x_bob, "liquid": m}


def test_the_mode_tables_roots_are_those_of_the_bessel_function():
    assert np.allclose(fill.XIS, XI, rtol=1e-4, atol=0)


@pytest.mark.parametrize("h", [0.3, 1.0, 2.5])
def test_each_modes_pendulum_is_sp106s(h):
    tf = TankFill(radius=R, density=RHO, bottom=BOTTOM, fill=h, flow=0.0, modes=3)
    total = 0.0
    for n in (1, 2, 3):
        sp, ref = fill.slosh_parameters(tf, h, n), textbook(n, h=h)
        for key, want in (("l", ref["l"]), ("m1", ref["m"]), ("hinge", ref["hinge"])):
            assert abs(sp[key] / want - 1) < 1e-3, (n, key, sp[key], want)
        total += sp["m1"]
    # what does not slosh moves with the tank, and the liquid keeps its centre of mass
    assert abs(sp["m0"] - (sp["m_liq"] - total)) < 1e-9 * sp["m_liq"]
    x_cg = BOTTOM + h / 2
    first = sp["m0"] * sp["x0"] + sum(fill.slosh_parameters(tf, h, n)["m1"] * fill.slosh_parameters(tf, h, n)["x1"]
                                      for n in (1, 2, 3))
    assert abs(first / sp["m_liq"] - x_cg) < 1e-12


BIG = 1.0e8  # the heavy-body limit: the tank's own natural frequencies


def _mission(modes=3, with_tanks=None, tank_table_extra=""):
    """The built-in vehicle with its oxidizer's modes 2..modes as tanks of their own (values from
    the textbook formulas above), a body heavy enough for the tank's own frequencies, and one
    burn of it at t = 0."""
    text = mission.builtin_text().split("# The built-in mission")[0]
    with_tanks = modes if with_tanks is None else with_tanks
    extra = ""
    for n in range(2, with_tanks + 1):
        ref = textbook(n)
        extra += (f'\n[[tank]]\nname = "oxidizer_mode{n}"\nbob_mass = {float(ref["m"])!r}\n'
                  f'suspension = [{float(ref["hinge"])!r}, 0.0, 0.0]\nlength = {float(ref["l"])!r}\n'
                  'rest_direction = [-1.0, 0.0, 0.0]\n')
    text = text.replace('[[tank]]\nname = "fuel"', extra.lstrip("\n") + '\n[[tank]]\nname = "fuel"', 1)
    tanks = {"oxidizer": TankFill(R, RHO, BOTTOM, H, 4.3, modes=min(modes, with_tanks)),
             "fuel": TankFill(0.8, 810.0, 0.7105352, 1.0, 1.9)}
    burn = type("B", (), dict(dry_mass=BIG, dry_com=(-0.365, 0.0, 0.0),
                              dry_inertia=((BIG, 0, 0), (0, BIG, 0), (0, 0, BIG)), tanks=tanks))
    bp = fill.body_properties(burn, 0.0)
    J = [float(a) for a in bp["J_com"]]
    body = (f"[body]\nmass = {float(bp['m_e'])!r}\ncom = [{', '.join(repr(float(c)) for c in bp['rho_pe'])}]\n"
            f"inertia = [[{J[0]!r}, {J[3]!r}, {J[4]!r}], [{J[3]!r}, {J[1]!r}, {J[5]!r}], "
            f"[{J[4]!r}, {J[5]!r}, {J[2]!r}]]\n")
    text = text[:text.index("[body]")] + body + text[text.index("[[tank]]"):]
    ve = 3.0 * BIG / 6.2  # 3 m/s^2 of thrust acceleration on the heavy body
    text += f"""
[scenario.heavy]
duration = 1.0
output_step = 0.1
integrator = "dop853"

[scenario.heavy.burn]
exhaust_velocity = {ve!r}
dry_mass = {BIG!r}
dry_com = [-0.365, 0.0, 0.0]
dry_inertia = [[{BIG!r}, 0.0, 0.0], [0.0, {BIG!r}, 0.0], [0.0, 0.0, {BIG!r}]]
tank.oxidizer = {{ radius = {R}, density = {RHO}, bottom = {BOTTOM}, fill = {H}, flow = 4.3, modes = {modes}{tank_table_extra} }}
tank.fuel = {{ radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9 }}

[condition.heavy]
scenario = "heavy"
time = 0.0
"""
    path = Path(tempfile.mkdtemp()) / "modes.toml"
    path.write_text(text)
    return mission.load(path)


def test_the_linearised_burn_has_the_tanks_first_three_natural_frequencies():
    m = _mission()
    assert [t.name for t in m.vehicle.tanks] == ["oxidizer", "oxidizer_mode2", "oxidizer_mode3", "fuel"]
    lin = linearize.linearize(m, "heavy")
    a = float(np.linalg.norm(lin.acceleration))
    got = sorted({round(md["frequency_hz"], 5) for md in lin.modes if md["participation"]["attitude"] < 0.5})
    want = [math.sqrt(a * XI[n] / R * math.tanh(XI[n] * H / R)) / (2 * math.pi) for n in range(3)]
    fuel = math.sqrt(a * XI[0] / 0.8 * math.tanh(XI[0] * 1.0 / 0.8)) / (2 * math.pi)
    assert len(got) == 4
    for g, w in zip(got, sorted([*want, fuel])):
        assert abs(g / w - 1) < 2e-3, (got, want, fuel)


def test_a_mode_without_its_tank_is_refused_naming_it():
    with pytest.raises(ScenarioError, match=r"tank.oxidizer.modes: mode 3 needs the vehicle tank 'oxidizer_mode3'"):
        _mission(modes=3, with_tanks=2).scenario("heavy")


def test_a_modes_count_out_of_range_is_refused():
    with pytest.raises(ScenarioError, match=r"tank.oxidizer.modes: expected an integer 1 .. 3, got 4"):
        _mission(modes=4, with_tanks=3).scenario("heavy")
