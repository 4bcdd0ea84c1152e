"""Optimal control on the kernels: convergence, replay through the simulator, kernel variants."""

from dataclasses import replace

import numpy as np
import pytest

from sloshgen import mission, ocp, optimize
from sloshgen.mission.studies import study_from_config


@pytest.fixture(scope="module")
def vehicle_data():
    m = mission.load()
    return m.vehicle, m.tables


@pytest.fixture(scope="module")
def slew(vehicle_data):
    v, data = vehicle_data
    st = replace(study_from_config("slew", data), intervals=20)
    return optimize.run(v, st, kernel="external")


def test_slew_converges_and_the_simulator_reproduces_it(slew):
    o = slew.optimum
    st = slew.setup.study
    assert o.stats["success"], o.stats
    assert o.constraint_violation < 1e-8
    # the same scheme (RK4, same step) replays the nodes to round-off; DOP853 to RK4's error
    assert slew.replays["optimum (rk4)"].metrics["max_node_difference"] < 1e-10
    assert slew.replays["optimum"].metrics["max_node_difference"] < 1e-3
    m = slew.replays["optimum (rk4)"].metrics
    assert m["attitude_error_deg_at_end"] < 1e-6 and m["rate_deg_s_at_end"] < 1e-6
    for tk in slew.setup.vehicle.tanks:
        assert m[f"deflection_deg_at_end_{tk.name}"] <= st.slosh_deg * (1 + 1e-6)


def test_rigid_programme_leaves_slosh_that_the_optimum_does_not(slew):
    rigid = slew.replays["rigid optimum"].metrics
    opt = slew.replays["optimum"].metrics
    assert slew.comparisons["rigid optimum"].stats["success"]
    # faster, but it leaves the vehicle off target and the propellant sloshing
    assert slew.comparisons["rigid optimum"].T < slew.optimum.T
    assert rigid["attitude_error_deg_at_end"] > 1.0
    for tk in slew.setup.vehicle.tanks:
        assert rigid[f"max_deflection_deg_after_{tk.name}"] > 100 * opt[f"deflection_deg_at_end_{tk.name}"]


def test_external_kernel_and_sx_reach_the_same_optimum(vehicle_data, slew):
    v, _ = vehicle_data
    s = ocp.setup(v, slew.setup.study, "sx")
    sol, _ = ocp.solve(s, slew.comparisons["rigid optimum"])
    assert sol.stats["success"]
    assert abs(sol.T - slew.optimum.T) < 1e-7 * slew.optimum.T
    np.testing.assert_allclose(sol.w, slew.optimum.w, atol=1e-5)


def test_switch_study_beats_the_abrupt_switch(vehicle_data):
    v, data = vehicle_data
    st = study_from_config("switch", data)
    res = optimize.run(v, st)
    assert res.optimum.stats["success"]
    opt = res.replays["optimum"].metrics
    abrupt = res.replays["abrupt switch"].metrics
    assert res.replays["optimum (rk4)"].metrics["max_node_difference"] < 1e-10
    assert opt["attitude_error_deg_at_end"] < 0.01 < abrupt["attitude_error_deg_at_end"]
    for tk in v.tanks:
        assert 100 * opt[f"max_deflection_deg_after_{tk.name}"] < abrupt[f"max_deflection_deg_after_{tk.name}"]
    # the gimbal programme respects its bounds and rate limit
    delta = np.asarray(res.optimum.w) * st.bound
    assert np.max(np.abs(delta)) <= st.bound + 1e-9
    assert np.max(np.abs(np.diff(delta))) / (st.horizon / st.intervals) <= st.rate_bound * (1 + 1e-6)


@pytest.mark.parametrize("table,fragment", [
    ("[study.slew]\nintervals = 0", "study.slew.intervals: expected an integer"),
    ("[study.slew]\nbound = -5.0", "study.slew.bound: must be positive"),
    ("[study.slew]\nangle_deg = 200.0", "study.slew.angle_deg"),
    ("[study.slew]\nweather = 1", "study.slew.weather: unknown key"),
])
def test_bad_study_table_is_refused_in_one_line(tmp_path, table, fragment):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cfg = tmp_path / "c.toml"
    cfg.write_text(mission.builtin_text() + "\n" + table + "\n")
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "optimize", "slew", "--config", str(cfg),
                        "--quiet", "--out", str(out)], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(root)}, cwd=root)
    assert p.returncode == 2 and fragment in p.stderr, p.stderr
    assert p.stderr.strip().count("\n") == 0 and not out.exists()


def test_optimize_cli_writes_solution_and_plots(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cfg = tmp_path / "c.toml"
    cfg.write_text(mission.builtin_text() + "\n[study.slew]\nintervals = 20\nangle_deg = 45.0\n")
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "optimize", "slew", "--config", str(cfg),
                        "--quiet", "--out", str(out)], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(root)}, cwd=root)
    assert p.returncode == 0, p.stderr
    assert {f.name for f in out.iterdir()} == {"solution.json", "solution.npz", "controls.png",
                                               "attitude.png", "slosh.png"}
    s = json.loads((out / "solution.json").read_text())
    assert s["optimum"]["ipopt"]["success"] and s["kernel"] == "external"
    assert s["optimum"]["evaluations"]["nlp_jac_g"]["calls"] > 0
    assert "Solve_Succeeded" in p.stdout
