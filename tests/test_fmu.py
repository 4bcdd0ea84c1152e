"""The FMU (FMI 2.0 and 3.0) checked by a real importer, FMPy: its model description validated, its
Co-Simulation against `sloshgen simulate` (same engine, same integrator and step: to round-off), its
Model Exchange with FMPy's own CVode against the same trajectory (to CVode's tolerance, the rod
constraints held by the Baumgarte terms over the whole run), and bad input answered with an FMI
error status and a log message, never a crash of the importer."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

from sloshgen import fmu, mission  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    m = mission.load()
    out = tmp_path_factory.mktemp("fmu")
    made = {}
    for name, fmi in (("coast", "2"), ("switch", "2"), ("coast", "3"), ("switch", "3")):
        f = fmu.build(m, name, fmi=fmi)
        d = out / f"{name}-{fmi}"
        f.write(d)
        made[name if fmi == "2" else f"{name} fmi3"] = (d / f"{f.name}.fmu", f)
    return m, made


def _per_state_error(x, ref, rtol):
    """The largest error of any state over that state's own scale: its excursion over the run, or
    (a state that barely moves) what the integrator's tolerance allows on its magnitude, 1e3 rtol
    |x|. Not relative to max(1, |x|), which lets 680 m through on a position of 6.8e6 m."""
    scale = np.maximum(np.ptp(ref, axis=0), 1e3 * rtol * np.max(np.abs(ref), axis=0))
    scale = np.where(scale > 0, scale, 1.0)  # a state that is zero throughout: absolute
    err = np.max(np.abs(x - ref), axis=0) / scale
    return float(err.max()), int(err.argmax())


def _states(m, res):
    from sloshgen.kernels import prepare

    comps = prepare(m.vehicle).model.layout_x.components()
    return np.column_stack([res[c] for c in comps])


@pytest.mark.parametrize("name", ["coast", "switch", "coast fmi3", "switch fmi3"])
def test_fmpy_validates_the_fmu(built, name):
    m, made = built
    path, _ = made[name]
    assert validate_fmu(str(path)) == []


@pytest.mark.parametrize("name,stop", [("coast", 6.0), ("switch", 14.0), ("coast fmi3", 6.0), ("switch fmi3", 14.0)])
def test_co_simulation_is_the_simulators_trajectory(built, name, stop):
    """The FMU's doStep runs the engine's loop (DOP853, the scenario's drift control): FMPy's
    Co-Simulation on the scenario's output grid gives `sloshgen simulate`'s states to round-off
    (switch: across the gimbal programme's kinks)."""
    m, made = built
    path, f = made[name]
    name = name.split()[0]
    sc = m.scenario(name)
    from sloshgen.kernels import prepare

    comps = prepare(m.vehicle).model.layout_x.components()
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=stop, output_interval=sc.output_step,
                            output=comps)
    from sloshgen.simulation.run import run

    r = run(m.vehicle, m.scenario(name, duration=stop))
    x = _states(m, res)
    np.testing.assert_allclose(res["time"], r.trajectory.t, atol=1e-12)
    scale = np.maximum(1.0, np.max(np.abs(r.trajectory.x), axis=0))
    assert np.max(np.abs(x - r.trajectory.x) / scale) < 1e-12  # measured: 0 (the same bits)


@pytest.mark.parametrize("which", ["coast", "coast fmi3"])
def test_model_exchange_with_cvode_follows_and_keeps_the_rods(built, which):
    """FMPy integrates the derivatives itself (CVode, rtol 1e-9): the trajectory is the simulator's
    within that tolerance's reach, and every rod stays at its length (the Baumgarte terms)."""
    m, made = built
    path, _ = made[which]
    sc = m.scenario("coast")
    from sloshgen.kernels import prepare
    from sloshgen.simulation.run import run

    k = prepare(m.vehicle)
    comps = k.model.layout_x.components()
    res = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-9,
                            stop_time=6.0, output_interval=sc.output_step, output=comps)
    r = run(m.vehicle, m.scenario("coast", duration=6.0))
    x = _states(m, res)
    t = res["time"]
    ref = np.array([np.interp(t, r.trajectory.t, r.trajectory.x[:, j]) for j in range(x.shape[1])]).T
    err, worst = _per_state_error(x, ref, 1e-9)
    assert err < 1e-4, (err, comps[worst])  # measured: 1.7e-5 (v_fuel[0])
    # rods: |r_pa - rho_pd| = l for every tank at every output
    for tk in m.vehicle.tanks:
        o = comps.index(f"r_{tk.name}[0]")
        d = x[:, o:o + 3] - np.array(tk.suspension)
        assert np.max(np.abs(np.linalg.norm(d, axis=1) - tk.length)) / tk.length < 1e-7


@pytest.mark.parametrize("which", ["coast", "coast fmi3"])
@pytest.mark.parametrize("start,fragment", [
    ({"parameters.mu[0]": float("nan")}, "parameters.mu[0]: not a finite number"),
    ({"parameters.mu[0]": -1.0}, "parameters.mu[0]: must not be negative"),
])
def test_bad_parameters_give_an_fmi_error_and_a_log_line(built, start, fragment, which):
    m, made = built
    path, _ = made[which]
    lines = []

    def logger(*args):  # FMI 2: (component, instance, status, category, message); FMI 3: (env, status, category, message)
        message = args[-1]
        lines.append(message.decode() if isinstance(message, bytes) else str(message))

    with pytest.raises(Exception):
        fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=0.1, start_values=start,
                          logger=logger, debug_logging=False)
    assert any(fragment in ln for ln in lines), lines


def test_the_same_scenario_gives_the_same_fmu_byte_for_byte():
    m = mission.load()
    assert fmu.build(m, "coast").data == fmu.build(m, "coast").data


@pytest.mark.parametrize("args,fragment", [
    (["--fmi", "1"], "--fmi: expected one of 2, 3, got '1'"),
    (["--scenario", "nope"], "--scenario: no scenario 'nope'"),
])
def test_the_command_refuses_in_one_line(tmp_path, args, fragment):
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "fmu", *args, "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=tmp_path)
    assert p.returncode == 2 and fragment in p.stderr and p.stderr.strip().count("\n") == 0, p.stderr
    assert not (tmp_path / "o").exists()


def test_model_exchange_of_a_burn_keeps_its_rods_as_they_shorten(built):
    """The switch scenario under FMPy's CVode: a burn whose rods change length with the fill, and a
    gimbal programme whose kinks are the FMU's time events. The rod residuals |r_da|^2 - l^2 (an
    output) stay at CVode's tolerance over the whole run, and the states follow the simulator's."""
    m, made = built
    path, _ = made["switch"]
    from sloshgen.kernels import prepare
    from sloshgen.simulation.run import run

    comps = prepare(m.vehicle).model.layout_x.components()
    n = len(m.vehicle.tanks)
    rods = [f"rod_length[{j}]" for j in range(n)] if n > 1 else ["rod_length"]
    res = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-9,
                            stop_time=14.0, output_interval=0.02, output=comps + rods)
    for j, tk in enumerate(m.vehicle.tanks):
        assert np.max(np.abs(res[rods[j]])) / tk.length ** 2 < 1e-6
    r = run(m.vehicle, m.scenario("switch", duration=14.0))
    x = _states(m, res)
    ref = np.array([np.interp(res["time"], r.trajectory.t, r.trajectory.x[:, j]) for j in range(x.shape[1])]).T
    err, worst = _per_state_error(x, ref, 1e-9)
    assert err < 1e-4, (err, comps[worst])


@pytest.mark.parametrize("frame,attitude", [("inertial", "quaternion"), ("body", "quaternion")])
def test_another_vehicle_in_either_frame_and_attitude_form(tmp_path, frame, attitude):
    """Three tanks, one off the axis, in system (1) or (2) with a quaternion: the FMU validates, and
    its Co-Simulation is the simulator's trajectory."""
    from sloshgen.codegen import config
    from sloshgen.kernels import prepare
    from sloshgen.simulation.run import run

    text = config.DEFAULT_CONFIG.read_text().replace('frame = "body"', f'frame = "{frame}"').replace(
        'attitude = "dcm"', f'attitude = "{attitude}"')
    text += ('\n[[tank]]\nname = "aux"\nbob_mass = 30.0\nsuspension = [1.0, 0.5, 0.3]\nlength = 0.15\n'
             '\n[scenario.coast]\nduration = 2.0\nintegrator = "rk4"\nstep = 0.01\noutput_step = 0.02\n'
             '[scenario.coast.initial]\nomega = [0.02, 0.05, -0.03]\n[scenario.coast.parameters]\nmu = 0.0\n'
             '[scenario.coast.inputs]\nT_e = [0.0, 20.0, 5.0]\n')
    cfg = tmp_path / "v.toml"
    cfg.write_text(text)
    m = mission.load(cfg)
    f = fmu.build(m, "coast")
    f.write(tmp_path / "o")
    path = tmp_path / "o" / f"{f.name}.fmu"
    assert validate_fmu(str(path)) == []
    comps = prepare(m.vehicle).model.layout_x.components()
    defl = [f"deflection_{tk.name}" for tk in m.vehicle.tanks]
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=2.0, output_interval=0.02,
                            output=comps + defl + ["energy"])
    r = run(m.vehicle, m.scenario("coast"))
    x = _states(m, res)
    scale = np.maximum(1.0, np.max(np.abs(r.trajectory.x), axis=0))
    assert np.max(np.abs(x - r.trajectory.x) / scale) < 1e-12
    # the outputs against the simulator's own derived quantities (sloshgen.simulation.results)
    from sloshgen.simulation.results import evaluate

    k = prepare(m.vehicle)
    d = evaluate(r, k.external("invariants"))
    for name in defl:
        np.testing.assert_allclose(res[name], d.get(name), atol=1e-9)
    assert np.max(res[defl[0]]) > 0.01  # the pendulums swing: a deflection to compare
    np.testing.assert_allclose(res["energy"], d.get("energy"), rtol=1e-12)


def test_the_sources_in_the_fmu_build_on_their_own(built, tmp_path):
    """A source FMU: its sources/ (the FMI headers included) build the binary with their Makefile
    and nothing else."""
    import zipfile

    _, made = built
    path, f = made["coast"]
    with zipfile.ZipFile(path) as z:
        for n in z.namelist():
            if n.startswith("sources/"):
                (tmp_path / n[len("sources/"):]).write_bytes(z.read(n))
    p = subprocess.run(["make", "-s"], cwd=tmp_path, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / f"{f.name}.so").stat().st_size > 10000


def test_a_changed_fill_level_starts_the_bobs_on_their_new_rods(built):
    """A burn parameter that moves the rods (the fuel's fill level): the FMU places the bobs as the
    scenario would with that fill, and its Co-Simulation is the simulator's run of the scenario
    with the same fill (the same initial state, the same trajectory)."""
    m, made = built
    path, _ = made["switch"]
    from sloshgen.kernels import prepare
    from sloshgen.mission.scenario import param_sizes
    from sloshgen.mission.scenario import parse as parse_scenario
    from sloshgen.simulation.run import run

    raw = m.scenario_table("switch")
    fill = raw["burn"]["tank"]["fuel"]["fill"]
    raw["burn"]["tank"]["fuel"]["fill"] = 0.99 * fill
    raw["duration"] = 4.0
    r = run(m.vehicle, parse_scenario("switch", raw, m.vehicle, param_sizes(m.vehicle)))
    comps = prepare(m.vehicle).model.layout_x.components()
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=4.0, output_interval=0.02,
                            start_values={"burn.tank.fuel.fill": 0.99 * fill}, output=comps)
    x = _states(m, res)
    scale = np.maximum(1.0, np.max(np.abs(r.trajectory.x), axis=0))
    assert np.max(np.abs(x - r.trajectory.x) / scale) < 1e-12
    o = comps.index("r_fuel[0]")
    base = run(m.vehicle, m.scenario("switch", duration=4.0))
    assert np.max(np.abs(base.trajectory.x[0, o:o + 3] - x[0, o:o + 3])) > 1e-4  # the rod did move


def test_the_lander_fmu_follows_its_own_numbers(tmp_path):
    """The FMU of a vehicle whose every number differs from the built-in one (tests/missions/
    lander.toml: the Moon, three tanks, quaternions, damping at its own thrust): FMPy validates it,
    its Co-Simulation is `simulate`'s trajectory state by state, and its deflection outputs are the
    simulator's, the one definition of sloshgen.codegen.slosh."""
    from sloshgen.kernels import prepare
    from sloshgen.simulation.results import evaluate
    from sloshgen.simulation.run import run

    m = mission.load(Path(__file__).parent / "missions" / "lander.toml")
    f = fmu.build(m, "descent")
    f.write(tmp_path / "o")
    path = tmp_path / "o" / f"{f.name}.fmu"
    assert validate_fmu(str(path)) == []
    k = prepare(m.vehicle)
    comps = k.model.layout_x.components()
    defl = [f"deflection_{tk.name}" for tk in m.vehicle.tanks]
    sc = m.scenario("descent", duration=2.0)
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=2.0, output_interval=sc.output_step,
                            output=comps + defl)
    r = run(m.vehicle, sc)
    err, worst = _per_state_error(_states(m, res), r.trajectory.x, 1e-12)
    assert err < 1e-9, (err, comps[worst])
    d = evaluate(r, k.external("invariants"))
    for name in defl:
        np.testing.assert_allclose(res[name], d.get(name), atol=1e-9)
    assert np.max(res["deflection_ox_left"]) > 1.0  # it does slosh


def test_the_fmu_deflection_of_a_draining_burn_is_the_simulators(built):
    """The FMU's deflection outputs (its C core) during the switch burn, whose rods shorten with the
    fill (l-dot != 0): the simulator's, the one definition of sloshgen.codegen.slosh."""
    from sloshgen.kernels import prepare
    from sloshgen.simulation.results import evaluate
    from sloshgen.simulation.run import run

    m, made = built
    path, _ = made["switch"]
    defl = [f"deflection_{tk.name}" for tk in m.vehicle.tanks]
    sc = m.scenario("switch", duration=14.0)
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=14.0, output_interval=sc.output_step,
                            output=defl)
    r = run(m.vehicle, sc)
    d = evaluate(r, prepare(m.vehicle).external("invariants"))
    assert np.max(np.abs(np.diff(d.get("l_oxidizer")))) > 0  # the rod does shorten
    for name in defl:
        np.testing.assert_allclose(res[name], d.get(name), atol=1e-9)
    assert np.max(res[defl[0]]) > 0.5


LOOP = """
[scenario.plant]
duration = 20.0
output_step = 0.02
rtol = 1e-10
atol = 1e-10

[scenario.plant.initial]
attitude_deg = [1.0, 2.0, -0.5]
omega = [0.0, 0.0035, -0.002]

[scenario.plant.inputs]
R = [2000.0, 0.0, 0.0]

[scenario.plant.parameters]
mu = 0.0
"""


def test_a_loop_closed_around_the_fmu_in_fmpy_is_sloshgens_closed_loop(tmp_path):
    """examples/fmu_closed_loop.py, a PD loop written from docs/control.md alone, around the
    open-loop plant's Co-Simulation FMU in FMPy: the closed loop sloshgen simulates with the same
    law in [scenario.NAME.control] (the same samples, the same integrator): to round-off."""
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import fmu_closed_loop
    finally:
        sys.path.pop(0)
    from sloshgen.kernels import prepare
    from sloshgen.simulation.results import evaluate
    from sloshgen.simulation.run import run

    kp, kd = [2200.0, 5500.0, 5500.0], [3500.0, 8800.0, 8800.0]
    loop = LOOP.replace("[scenario.plant", "[scenario.loop") + (
        f"\n[scenario.loop.control]\nrate_hz = 10.0\nkp = {kp}\nkd = {kd}\n")
    path = tmp_path / "m.toml"
    path.write_text(mission.builtin_text() + LOOP + loop, encoding="utf-8")
    m = mission.load(path)
    with pytest.raises(Exception, match=r"scenario\.loop\.control: the FMU is the open-loop plant"):
        fmu.build(m, "loop")
    f = fmu.build(m, "plant")
    f.write(tmp_path / "o")
    res = fmu_closed_loop.fly(str(tmp_path / "o" / f"{f.name}.fmu"), 20.0, 0.02, 10.0, kp, kd)
    k = prepare(m.vehicle)
    r = run(m.vehicle, m.scenario("loop"))
    d = evaluate(r, k.external("invariants"))
    w = np.radians(np.column_stack([d.get(f"omega_body[{j}]") for j in range(3)]))
    e = np.radians(np.column_stack([d.get(f"attitude_error[{j}]") for j in range(3)]))
    assert np.abs(res["omega"] - w).max() < 1e-10 * np.abs(w).max()
    assert np.abs(res["e"] - e).max() < 1e-10 * np.abs(e).max()
    assert np.abs(e[-1]).max() < 0.05 * np.abs(e[0]).max()  # the loop brought the attitude in
