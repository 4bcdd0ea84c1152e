"""Optimal control on the kernels: convergence, replay through the simulator, kernel variants."""

from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from tables import SLEW, merged

from sloshgen import mission, ocp, optimize
from sloshgen.mission import studies as ocp_studies


@pytest.fixture(scope="module")
def vehicle_data():
    m = mission.load()
    return m.vehicle, m


@pytest.fixture(scope="module")
def slew(vehicle_data):
    v, data = vehicle_data
    st = replace(data.study("slew"), intervals=20)
    return optimize.run(v, st)  # the default kernel: compiled intervals


def test_slew_converges_and_the_simulator_reproduces_it(slew):
    o = slew.optimum
    st = slew.setup.study
    assert o.stats["success"], o.stats
    assert o.constraint_violation < 1e-8
    # the certificate refined the mesh where the path bound was exceeded between RK4 points: the
    # simulator's RK4 (one step size) replays it at the finest step, to RK4's error on the rest
    assert len(set(st.interval_substeps)) > 1
    assert slew.replays["optimum (rk4)"].metrics["max_node_difference"] < 1e-4
    assert slew.replays["optimum"].metrics["max_node_difference"] < 1e-3
    m = slew.replays["optimum"].metrics  # DOP853: within the certificate's tolerance
    assert m["attitude_error_deg_at_end"] < 2e-3 * st.pointing_deg and m["rate_deg_s_at_end"] < 1e-4
    for tk in slew.setup.vehicle.tanks:
        assert m[f"deflection_deg_at_end_{tk.name}"] <= st.slosh_deg * (1 + 2e-3)
    assert slew.summary["certificate"]["certified"]


def test_the_same_scheme_replays_the_nodes_to_round_off(vehicle_data, slew):
    """On the study's own mesh (no refinement) the simulator's RK4 at the transcription's step is
    the transcription's scheme: it replays the nodes to round-off."""
    v, _ = vehicle_data
    s = replace(slew.setup, study=replace(slew.setup.study, refinement=()))
    opt, _ = ocp.solve(s, slew.comparisons["rigid optimum"], warm=slew.optimum)
    assert opt.stats["success"], opt.stats
    assert ocp.replay(s, opt, "rk4").metrics["max_node_difference"] < 1e-10


def test_rigid_programme_leaves_slosh_that_the_optimum_does_not(slew):
    rigid = slew.replays["rigid optimum"].metrics
    opt = slew.replays["optimum"].metrics
    assert slew.comparisons["rigid optimum"].stats["success"]
    # faster, but it leaves the vehicle off target and the propellant sloshing
    assert slew.comparisons["rigid optimum"].T < slew.optimum.T
    assert rigid["attitude_error_deg_at_end"] > 1.0
    for tk in slew.setup.vehicle.tanks:
        assert rigid[f"max_deflection_deg_after_{tk.name}"] > 100 * opt[f"deflection_deg_at_end_{tk.name}"]


def test_compiled_intervals_and_sx_reach_the_same_optimum(vehicle_data, slew):
    """The SX transcription, started at the compiled intervals' optimum, stays there: the two
    evaluations define the same optimum. (Started from the rigid optimum, each reaches a local
    optimum of the 20-interval slew; which one depends on the round-off of the path, 1e-12 in
    the body-axes accelerations, where the transport term omega x v'_op is 770 m/s^2 at orbital
    speed: 16.24 s or 16.34 s.)"""
    v, _ = vehicle_data
    s = ocp.setup(v, slew.setup.study, "sx")
    sol, _ = ocp.solve(s, slew.optimum)
    assert sol.stats["success"]
    assert abs(sol.T - slew.optimum.T) < 1e-7 * slew.optimum.T
    np.testing.assert_allclose(sol.w, slew.optimum.w, atol=1e-5)


def test_radau_optimum_is_the_shooting_optimum_to_the_transcriptions_error(slew):
    st = replace(slew.setup.study, transcription="radau", hessian="exact")
    s = replace(slew.setup, study=st)
    rigid, shoot = slew.comparisons["rigid optimum"], slew.optimum
    exact, _ = ocp.solve(s, rigid, warm=shoot)
    lbfgs, _ = ocp.solve(replace(s, study=replace(st, hessian="limited-memory")), rigid, warm=shoot)
    for sol in (shoot, exact, lbfgs):
        assert sol.stats["success"], sol.stats
    # one NLP, two Hessians: one optimum
    assert abs(exact.T - lbfgs.T) < 1e-7 * exact.T
    np.testing.assert_allclose(exact.w, lbfgs.w, atol=1e-5)
    # two transcriptions of one problem: the same optimum to their discretisation errors (RK4 with
    # 2 steps against Radau IIA of order 5 over intervals of 0.8 s: about 1e-4 of T)
    assert 0 < abs(exact.T - shoot.T) < 1e-3 * shoot.T
    # the collocation programme flown by the simulator (DOP853) meets the bounds it was solved for
    r = ocp.replay(s, exact, "dop853").metrics
    assert r["max_node_difference"] < 1e-4
    assert r["attitude_error_deg_at_end"] < 1e-3 and r["rate_deg_s_at_end"] < 1e-3
    for tk in s.vehicle.tanks:
        assert r[f"deflection_deg_at_end_{tk.name}"] <= st.slosh_deg * 1.01
        assert r[f"max_deflection_deg_during_{tk.name}"] <= st.slosh_max_deg * 1.01


def test_switch_study_beats_the_abrupt_switch(vehicle_data):
    v, data = vehicle_data
    st = data.study("switch")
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


def test_rigid_bang_bang_time_is_the_analytic_one(vehicle_data):
    """The abrupt rigid slew (no rate bound, token effort) takes 2 sqrt(theta J_yy / T_max); J_yy
    of the frozen vehicle is summed here by hand from the vehicle's default values (the dry body's
    J_com about its centre of mass, the bobs as point masses at rest, parallel axes)."""
    from sloshgen.codegen.model import default_values

    v, data = vehicle_data
    st = data.study("slew")
    s = ocp.setup(v, st)
    d = default_values(v)
    p, u = d["p"], d["u"]
    parts = [(p["m_e"][0], np.array(p["rho_pe"]))]
    for tk in v.tanks:
        pos = np.array(p[f"rho_pd_{tk.name}"]) + u[f"l_{tk.name}"][0] * np.array(tk.rest_direction)
        parts.append((p[f"m_{tk.name}"][0], pos))
    M = sum(a for a, _ in parts)
    com = sum(a * r for a, r in parts) / M
    Jyy = p["J_com"][1] + sum(a * ((r - com)[0] ** 2 + (r - com)[2] ** 2) for a, r in parts)
    T_analytic = 2 * np.sqrt(np.radians(st.angle_deg) * Jyy / st.bound)
    sol = ocp.solve_rigid(s, abrupt=True)
    assert sol.stats["success"]
    assert abs(sol.T - T_analytic) < 2e-4 * T_analytic, (sol.T, T_analytic)
    assert np.max(np.abs(sol.w)) > 1 - 1e-6  # saturated: bang-bang


def test_path_and_rate_bounds_are_active_and_the_replay_keeps_them(slew):
    st = slew.setup.study
    s = slew.setup
    o = slew.optimum
    # nodes: the largest deflection is at its bound (the slosh limit shapes the optimum)
    terms = [ocp.slosh_terms(s, ca.DM(o.x[k]), st.start + k * o.T / st.intervals)
             for k in range(1, st.intervals + 1)]
    sines = np.array([[float(np.linalg.norm(np.array(lat).ravel())) / float(l) for _, lat, _, l, _ in row]
                      for row in terms])
    peak = np.degrees(np.arcsin(sines.max()))
    assert abs(peak - st.slosh_max_deg) < 1e-5, peak
    # the control's rate bound (from rest, between intervals, back to rest) is active too
    jumps = np.abs(np.diff(np.concatenate([[0.0], o.w, [0.0]]))) * st.bound / (o.T / st.intervals)
    assert abs(jumps.max() - st.rate_bound) < 1e-6 * st.rate_bound
    # the dense DOP853 replay exceeds the bound (held at every RK4 step) only by the
    # transcription's error
    m = slew.replays["optimum"].metrics
    for tk in s.vehicle.tanks:
        assert m[f"max_deflection_deg_during_{tk.name}"] <= st.slosh_max_deg + 0.02
    # without the bounds the optimum swings far beyond them and jumps faster
    free = replace(st, slosh_max_deg=89.0, rate_bound=None)
    loose, _ = ocp.solve(replace(s, study=free), slew.comparisons["rigid optimum"])
    assert loose.stats["success"] and loose.T < o.T
    rp = ocp.replay(replace(s, study=free), loose).metrics
    assert max(rp[f"max_deflection_deg_during_{tk.name}"] for tk in s.vehicle.tanks) > 2 * st.slosh_max_deg


def test_robust_programme_keeps_the_bounds_where_the_nominal_one_fails(vehicle_data):
    """A small robust study (thrust and fuel rod length at -+3 sigma: 5 vehicles) against the
    nominal optimum under the same bounds, both flown on 40 vehicles drawn from the dispersions."""
    v, data = vehicle_data
    full = mission.load().study("slew_robust")
    st = replace(full, intervals=16, mc_runs=40,
                 dispersions=tuple(d for d in full.dispersions if d.target in ("inputs.R[0]", "rod_length.fuel")))
    res = optimize.run(v, st)
    assert res.optimum.stats["success"]
    assert res.optimum.members.shape[0] == 5
    chk = res.summary["robust"]["check"]
    assert chk["robust"]["within_all_bounds"] >= 0.9
    assert chk["nominal"]["within_all_bounds"] <= 0.5
    assert res.optimum.T > res.comparisons["nominal optimum"].T  # robustness costs time
    # every member's last node (what the RK4 replay reproduces to round-off) is within the bounds
    s = res.setup
    f = ocp.terminal_measures(s, s.functions.shape)
    bounds = np.array([st.pointing_deg, st.pointing_rate_deg] + [st.slosh_deg, st.slosh_rate_deg] * len(v.tanks))
    carried = [mb for mb in ocp.ensemble(s) if mb.label in res.optimum.member_labels]
    for mb, xs in zip(carried, res.optimum.members, strict=True):
        vals = np.array(f(xs[-1], st.start + res.optimum.T, mb.theta)).ravel()
        assert np.all(vals <= bounds * (1 + 1e-6)), (mb.label, vals)
    assert res.summary["certificate"]["members"] == 5 and res.summary["certificate"]["certified"]
    # the Monte Carlo lines in words and units, not solution.json's keys
    assert "attitude error p95" in res.text() and " deg/s (<= 0.5)" in res.text()
    assert "fuel deflection rate p95" in res.text() and "deflection_rate_deg_s" not in res.text()
    # the replays' table and path line are the nominal vehicle's, the certificate's line every
    # member's, and the coast has no bound (a newcomer read the path line against the certificate's,
    # and the coast's slosh against the header's bound); the header names the rate bound as such
    lines = res.text().splitlines()
    assert any(ln.startswith("  path (nominal vehicle): largest deflection") for ln in lines)
    assert any(ln.startswith("  on the nominal vehicle:") for ln in lines)
    assert next(ln for ln in lines if ln.startswith("  coast:")).endswith("(the study's bounds hold at T, not over the coast)")
    assert "of torque (its rate at most 1500 N m/s)" in lines[0]
    assert res.summary["robust"]["members"] == [mb.label for mb in ocp.ensemble(s)]
    # the ensemble grown from the nominal alone by the members the certificate finds outside a
    # bound (what optimize falls back on where the whole ensemble does not converge at once)
    # reaches the whole ensemble's optimum, two members a round
    rigid, nominal = res.comparisons["rigid optimum"], res.comparisons["nominal optimum"]
    part, grown, cert, history = optimize.certified(replace(s, active=("nominal",)), nominal, rigid)
    assert cert.certified and len(history) >= 2 and grown.stats["success"]
    assert 2 <= len(history[1]["members"]) <= 1 + optimize.MEMBERS_PER_ROUND
    assert grown.T == pytest.approx(res.optimum.T, rel=1e-5)
    # and the whole ensemble, solved from the grown optimum, stays there: the members left out
    # only added bounds it already met
    whole, _ = ocp.solve(replace(part, active=None), rigid, warm=grown)
    assert whole.stats["success"] and whole.members.shape[0] == 5
    assert whole.T == pytest.approx(grown.T, rel=1e-5)


@pytest.mark.parametrize("table,fragment", [
    ("[study.slew]\nintervals = 0", "study.slew.intervals: expected an integer"),
    ("[study.slew]\nbound = -5.0", "study.slew.bound: must be positive"),
    ("[study.slew]\nangle_deg = 200.0", "study.slew.angle_deg"),
    ("[study.slew]\nweather = 1", "study.slew.weather: unknown key"),
    ("[study.slew]\nslosh_max_deg = 95.0", "study.slew.slosh_max_deg: expected a deflection below 90"),
    ("[study.slew]\nensemble_sigma = 2.0", "study.slew.ensemble_sigma: unknown key"),
    ("[[study.slew_robust.dispersion]]\ntarget = \"rod_length.lox\"\ndistribution = \"normal\"\nsigma = 0.01",
     "study.slew_robust.dispersion[0].target: unknown parameter 'rod_length.lox'"),
    ("[[study.slew_robust.dispersion]]\ntarget = \"inputs.R[0]\"\ndistribution = \"gauss\"",
     "study.slew_robust.dispersion[0].distribution: expected one of"),
])
def test_bad_study_table_is_refused_in_one_line(tmp_path, table, fragment):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cfg = tmp_path / "c.toml"
    cfg.write_text(merged(mission.builtin_text(), table))
    out = tmp_path / "o"
    name = "slew_robust" if "slew_robust" in table else "slew"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "optimize", name, "--config", str(cfg),
                        "--out", str(out)], capture_output=True, text=True,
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
    # the second transcription through the CLI: a study table's override, solved after the
    # shooting optimum it starts from (the default transcription's CLI path: the front-door tests)
    cfg.write_text(merged(mission.builtin_text(), "[study.slew]\nintervals = 20\nangle_deg = 45.0\n"
                          "transcription = \"radau\"\n"))
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "optimize", "slew", "--config", str(cfg),
                        "--out", str(out)], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(root)}, cwd=root)
    assert p.returncode == 0, p.stderr
    assert {f.name for f in out.iterdir()} == {"solution.json", "solution.npz", "controls.png",
                                               "attitude.png", "slosh.png", "sloshgen-output.json"}
    s = json.loads((out / "solution.json").read_text())
    assert s["optimum"]["ipopt"]["success"] and s["kernel"] == "compiled"
    assert s["optimum"]["evaluations"]["nlp_jac_g"]["calls"] > 0
    assert s["transcription"].startswith("Radau IIA collocation of degree 3")
    assert s["comparisons"]["shooting optimum"]["ipopt"]["success"]
    assert "Solve_Succeeded" in p.stdout and "against multiple shooting" in p.stdout



def test_a_robust_study_on_another_vehicle_disperses_its_own_tanks(tmp_path):
    """The built-in ensemble names the built-in tanks; a three-tank vehicle (one off the axis) gets
    the same kinds of uncertainty from its own numbers instead of a refusal."""
    from sloshgen.codegen import config

    text = config.DEFAULT_CONFIG.read_text() + (
        '\n[[tank]]\nname = "aux"\nbob_mass = 30.0\nsuspension = [1.0, 0.5, 0.3]\nlength = 0.15\n'
        '\n[scenario.coast]\nduration = 1.0\n[scenario.coast.parameters]\nmu = 0.0\n[study.slew]\n' + SLEW)
    cfg = tmp_path / "three.toml"
    cfg.write_text(text)
    st = mission.load(cfg).study("slew_robust")
    targets = [d.target for d in st.dispersions]
    assert targets == ["inputs.R[0]", "rod_length.oxidizer", "rod_length.fuel", "rod_length.aux",
                       "parameters.m_oxidizer[0]", "parameters.m_fuel[0]", "parameters.m_aux[0]",
                       "parameters.rho_pe[0]"]
    sig = {d.target: d.sigma for d in st.dispersions}
    assert sig["rod_length.aux"] == 0.026 * 0.15 and sig["parameters.m_aux[0]"] == 0.026 * 30.0
    assert sig["inputs.R[0]"] == 50.0
    # the built-in vehicle keeps the built-in ensemble
    assert mission.load().study("slew_robust").dispersions == ocp_studies.SLEW_ROBUST.dispersions


def _three_tank(tmp_path, extra_tanks):
    from sloshgen.codegen import config

    text = config.DEFAULT_CONFIG.read_text() + extra_tanks + (
        '\n[scenario.coast]\nduration = 1.0\n[scenario.coast.parameters]\nmu = 0.0\n[study.slew]\n' + SLEW)
    cfg = tmp_path / "v.toml"
    cfg.write_text(text)
    return cfg


def test_a_study_out_of_its_controls_reach_is_refused_in_seconds(tmp_path):
    """A 30 kg tank off the pitch plane: the one-axis slew took 38 s to answer Restoration_Failed
    (3 min 50 s with 60 intervals); its roll and yaw coupling has no actuator. Now a line, at once."""
    import os
    import subprocess
    import sys
    import time

    cfg = _three_tank(tmp_path, '\n[[tank]]\nname = "aux"\nbob_mass = 30.0\nsuspension = [1.0, 0.5, 0.3]\n'
                                'length = 0.15\n')
    cfg.write_text(merged(cfg.read_text(), '[study.slew]\naxes = "y"\n'))  # the pitch torque alone, by choice
    t0 = time.perf_counter()
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "optimize", "slew", "--config", str(cfg), "--quiet",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(root)}, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert "study.slew" in err and "tank aux" in err and "roll and yaw" in err and 'axes = "xyz"' in err
    assert time.perf_counter() - t0 < 30  # no kernel built, no solve started
    assert not (tmp_path / "o").exists()


def test_a_vehicle_symmetric_about_its_pitch_plane_is_in_reach(tmp_path):
    """A bus with its extra tanks mirrored across the pitch plane (+y and -y) passes the check;
    breaking the mirror (one mass) is refused, naming the tank."""
    tanks = ''.join(f'\n[[tank]]\nname = "{n}"\nbob_mass = 40.0\nsuspension = [1.2, {y}, 0.0]\nlength = 0.2\n'
                    for n, y in (("left", 0.6), ("right", -0.6)))
    m = mission.load(_three_tank(tmp_path, tanks))
    st = ocp.resolve_axes(m.vehicle, m.study("slew"))
    assert st.axes == "y"  # "auto": the pitch torque suffices
    ocp.check_reachable(m.vehicle, st)
    bad = mission.load(_three_tank(tmp_path, tanks.replace("bob_mass = 40.0", "bob_mass = 41.0", 1)))
    assert ocp.resolve_axes(bad.vehicle, bad.study("slew")).axes == "xyz"  # "auto": the full torque
    with pytest.raises(Exception, match="tank left .* no mirror image"):
        ocp.check_reachable(bad.vehicle, replace(bad.study("slew"), axes="y"))
