"""`sloshgen simulate`: files, plots, the C driver, and refusal of bad scenarios before any run."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sloshgen.mission import builtin_text

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, cwd=ROOT):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "sloshgen.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd)


def test_simulate_writes_trajectory_summary_plots_and_runs_the_c_driver(tmp_path):
    out = tmp_path / "run"
    p = _run("simulate", "--scenario", "switch", "--duration", "12", "--c-driver",
             "--out", str(out))  # not --quiet: the summary is checked
    assert p.returncode == 0, p.stderr
    names = {f.name for f in out.iterdir()}
    assert {"trajectory.csv", "trajectory.npz", "summary.json", "attitude.png", "slosh.png",
            "translation.png", "invariants.png", "mass.png", "c_driver", "trajectory_c.csv"} <= names
    assert {f.name for f in (out / "c_driver").iterdir()} == {
        "driver.c", "sloshgen_engine.c", "sloshgen_engine.h", "scenario.c", "scenario.h", "Makefile",
        "upper_stage.c", "upper_stage.h", "upper_stage_api.h", "sloshgen_rk4.h"}
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t [s]" and "omega[1] [rad/s]" in header and "deflection_fuel [deg]" in header
    s = json.loads((out / "summary.json").read_text())
    assert s["scenario"] == "switch" and s["integrator"] == "dop853" and s["duration_s"] == 12.0
    assert s["c_driver"]["max_relative_difference"] == 0.0  # the same engine, built standalone
    assert s["body_mass_kg"]["final"] < s["body_mass_kg"]["initial"]
    assert s["tanks"]["fuel"]["max_deflection_deg"] > 1.0  # the switch at t = 10 s excites slosh
    assert "C driver" in p.stdout and "invariants:" in p.stdout
    # the velocity change says its axes and that gravity is in it (it read as the engine's delta-v)
    assert "velocity change (inertial axes" in p.stdout and "delta-v" not in p.stdout
    import numpy as np

    z = np.load(out / "trajectory.npz")
    assert z["x"].shape[0] == len((out / "trajectory.csv").read_text().splitlines()) - 1


BAD = [
    # (old text, new text, message fragment)
    ("duration = 60.0", "duration = -5.0", "scenario.burn.duration: must be positive"),
    ("duration = 60.0", "duration = nan", "scenario.burn.duration: must be finite"),
    ("duration = 60.0", "duration = 60.0\ncolour = 1", "scenario.burn.colour: unknown key"),
    ("omega = [0.0, 0.0, 0.0]", "omega = [0.0, 0.0]", "scenario.burn.initial.omega: expected a list of 3"),
    ("deflection_deg = { oxidizer = [3.0, 0.0], fuel", "deflection_deg = { lox = [3.0, 0.0], fuel",
     "scenario.burn.initial.deflection_deg.lox: unknown tank"),
    ("dry_mass = 1000.0\ndry_com = [-0.365, 0.0, 0.0]\ndry_inertia = [[1600.0, 0.0, 0.0], [0.0, 3000.0, 0.0], [0.0, 0.0, 3000.0]]\ntank.oxidizer = { radius = 1.0, density = 1141.0, bottom = 2.7886114, fill = 1.0, flow = 4.3, viscosity = 1.7e-7 }\ntank.fuel = { radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9, viscosity = 2.2e-6 }\n\n[scenario.switch]",
     "dry_mass = 1500.0\ndry_com = [-0.365, 0.0, 0.0]\ndry_inertia = [[1600.0, 0.0, 0.0], [0.0, 3000.0, 0.0], [0.0, 0.0, 3000.0]]\ntank.oxidizer = { radius = 1.0, density = 1141.0, bottom = 2.7886114, fill = 1.0, flow = 4.3, viscosity = 1.7e-7 }\ntank.fuel = { radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9, viscosity = 2.2e-6 }\n\n[scenario.switch]",
     "scenario.burn.burn.dry_mass: dry mass plus the non-sloshing liquid"),
    ("tank.oxidizer = { radius = 1.0, density = 1141.0, bottom = 2.7886114, fill = 1.0, flow = 4.3, viscosity = 1.7e-7 }\ntank.fuel = { radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9, viscosity = 2.2e-6 }\n\n[scenario.switch]",
     "tank.oxidizer = { radius = 1.0, density = 1141.0, bottom = 2.7886114, fill = 0.8, flow = 4.3, viscosity = 1.7e-7 }\ntank.fuel = { radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9, viscosity = 2.2e-6 }\n\n[scenario.switch]",
     "scenario.burn.burn.tank.oxidizer.fill: gives bob_mass"),
    ("flow = 4.3, viscosity = 1.7e-7 }\ntank.fuel = { radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9, viscosity = 2.2e-6 }\n\n[scenario.switch]",
     "flow = 90.0, viscosity = 1.7e-7 }\ntank.fuel = { radius = 0.8, density = 810.0, bottom = 0.7105352, fill = 1.0, flow = 1.9, viscosity = 2.2e-6 }\n\n[scenario.switch]",
     "scenario.burn.burn.tank.oxidizer.flow: the tank drains"),
    ("gimbal_deg = { t = [10.0, 10.2, 12.0, 12.4,", "gimbal_deg = { t = [10.0, 10.2, 12.0, 11.4,",
     "scenario.switch.burn.gimbal_deg.t: times must increase strictly"),
    ("value = [[0.0, 0.0], [1.5, 0.0], [1.5, 0.0], [-1.5, 0.0], [-1.5, 0.0], [0.0, 0.0]]",
     "value = [[0.0, 0.0], [1.5, 0.0], [1.5, 0.0], [-1.5, 0.0], [0.0, 0.0]]",
     "scenario.switch.burn.gimbal_deg.value: expected 6 rows"),
    ("output_step = 0.02\nintegrator = \"dop853\"\nrtol = 1e-10", "output_step = 0.07\nintegrator = \"dop853\"\nrtol = 1e-10",
     "scenario.burn.output_step: must divide the duration"),
    ("integrator = \"dop853\"\nrtol = 1e-10", "integrator = \"euler\"\nrtol = 1e-10",
     "scenario.burn.integrator: expected one of"),
    ("[scenario.coast.parameters]\nmu = 0.0", "[scenario.coast.parameters]\nmu = 0.0\nm_fuel = -3.0",
     "scenario.coast.parameters.m_fuel: a mass must be positive"),
    ("[scenario.coast.parameters]\nmu = 0.0", "[scenario.coast.parameters]\nwind = 0.0",
     "scenario.coast.parameters.wind: not a parameter"),
    ("[scenario.burn.drift]\nbaumgarte = [5.0, 5.0]", "[scenario.burn.drift]\nbaumgarte = [-5.0, 5.0]",
     "scenario.burn.drift.baumgarte: gains"),
]


@pytest.mark.parametrize("old,new,fragment", BAD, ids=[b[2].split(":")[0] for b in BAD])
def test_bad_scenario_is_refused_in_one_line_before_anything_runs(tmp_path, old, new, fragment):
    text = builtin_text()
    assert old in text, old
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text.replace(old, new, 1))
    scen = fragment.split(".")[1]
    out = tmp_path / "out"
    p = _run("simulate", "--config", str(cfg), "--scenario", scen, "--quiet", "--out", str(out))
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.strip().count("\n") == 0, p.stderr
    assert fragment in p.stderr and "Traceback" not in p.stderr
    assert not out.exists()


@pytest.mark.parametrize("args,fragment", [
    (["--scenario", "orbit"], "--scenario: no scenario 'orbit'"),
    (["--duration", "0"], "scenario.burn.duration: must be positive"),
    (["--duration", "1.01"], "scenario.burn.output_step: must divide the duration"),
])
def test_bad_command_line_is_refused(tmp_path, args, fragment):
    out = tmp_path / "o"
    p = _run("simulate", *args, "--quiet", "--out", str(out))
    assert p.returncode == 2 and fragment in p.stderr and p.stderr.strip().count("\n") == 0
    assert not out.exists()


def test_failed_integration_exits_1_in_one_line_and_writes_nothing(tmp_path):
    text = builtin_text().replace("[scenario.burn.drift]\nbaumgarte = [5.0, 5.0]",
                                              "[scenario.burn.drift]\nbaumgarte = [5000.0, 5.0]")
    cfg = tmp_path / "unstable.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    p = _run("simulate", "--config", str(cfg), "--scenario", "burn", "--integrator", "rk4",
             "--duration", "2", "--quiet", "--out", str(out))
    assert p.returncode == 1, (p.stdout, p.stderr)
    assert "non-finite" in p.stderr and p.stderr.strip().count("\n") == 0 and "Traceback" not in p.stderr
    assert not out.exists()
