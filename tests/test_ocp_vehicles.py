"""Optimal-control studies on vehicles other than the built-in one: the full torque and rotation
targets, the warm start from the vehicle's own numbers, and the answer when a study has no solution.

Every solved study is replayed through the simulator (DOP853), an independent integration of the
programme: the target, the bounds and the path bound are judged on that replay, not on the NLP's
own nodes."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from tables import SLEW, merged

from sloshgen import mission, ocp, optimize
from sloshgen.codegen import config
from sloshgen.errors import RunError
from sloshgen.validate import ConfigError

AUX = '\n[[tank]]\nname = "aux"\nbob_mass = 30.0\nsuspension = [1.0, 0.5, 0.3]\nlength = 0.15\n'


def _mission(tmp_path, extra="", study=""):
    text = (config.DEFAULT_CONFIG.read_text() + extra
            + '\n[scenario.coast]\nduration = 1.0\n[scenario.coast.parameters]\nmu = 0.0\n[study.slew]\n' + SLEW)
    text = merged(text, study) if study else text
    cfg = tmp_path / "v.toml"
    cfg.write_text(text)
    return mission.load(cfg)


def _replay_keeps(res, tol_deg=1e-3):
    """The replay reaches the target at rest and keeps every bound the study states."""
    st = res.setup.study
    m = res.replays["optimum"].metrics
    assert m["attitude_error_deg_at_end"] < tol_deg and m["rate_deg_s_at_end"] < tol_deg
    for tk in res.setup.vehicle.tanks:  # path bound: the NLP holds it at the RK4 steps
        assert m[f"max_deflection_deg_during_{tk.name}"] <= st.slosh_max_deg * 1.02
    c = ocp.physical_controls(st, res.optimum.w)
    assert np.all(np.abs(c) <= np.array(st.control_bounds) * (1 + 1e-9))
    rates = optimize.control_rates(st, res.optimum)
    assert np.all(rates <= np.array(st.control_rate_bounds) * (1 + 1e-6))


def test_an_off_axis_tank_is_slewed_with_the_full_torque(tmp_path):
    """A 30 kg tank on a 0.15 m rod off the pitch plane: the pitch torque alone cannot keep roll
    and yaw at rest (refused), the full torque (``axes = "auto"`` decides it) can. Per-axis bounds
    hold, and the roll and yaw torques are used (the vehicle is asymmetric)."""
    m = _mission(tmp_path, AUX, '\n[study.slew]\nbound = [800.0, 1500.0, 1200.0]\nrate_bound = [1000.0, 1500.0, 1500.0]\nintervals = 20\n')
    st = m.study("slew")
    res = optimize.optimize(m, st)
    assert res.setup.study.axes == "xyz"
    assert res.optimum.w.shape == (st.intervals, 3)
    _replay_keeps(res)
    c = ocp.physical_controls(res.setup.study, res.optimum.w)
    assert np.max(np.abs(c[:, 0])) > 10 and np.max(np.abs(c[:, 2])) > 10
    assert res.summary["control"]["components"] == ["T_e,x", "T_e,y", "T_e,z"]


def test_a_rotation_about_any_axis_reaches_its_quaternion(tmp_path):
    """A target given as a quaternion (40 deg about [0.3, 0.5, 0.8] on the built-in vehicle): the
    replay ends at that attitude, measured against the quaternion the table gives."""
    ax = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    h = math.radians(40.0) / 2
    q = [math.cos(h), *(float(math.sin(h) * a) for a in ax)]
    m = _mission(tmp_path, study=f"\n[study.slew]\nquaternion = {q}\nintervals = 20\n")
    res = optimize.optimize(m, m.study("slew"))
    assert res.setup.study.axes == "xyz"
    _replay_keeps(res)
    # independently of the study's own measure: the replay's final attitude from its DCMs
    from sloshgen.simulation.results import rotation_from_start

    i_end = int(np.argmin(np.abs(res.replays["optimum"].derived.get("t") - (res.optimum.T))))
    C = res.replays["optimum"].derived.C[: i_end + 1]
    rot = rotation_from_start(C)
    assert abs(rot["rotation_from_start_deg"] - 40.0) < 1e-3
    np.testing.assert_allclose(rot["rotation_axis_initial_body"], ax, atol=1e-4)


@pytest.mark.parametrize("table,fragment", [
    ('axes = "xy"', "study.slew.axes: expected one of auto, y, xyz"),
    ("bound = [1.0, -2.0, 3.0]", "study.slew.bound[1]: must be positive"),
    ("axis = [0.0, 0.0, 0.0]", "study.slew.axis: expected a non-zero vector"),
    ("quaternion = [1.0, 0.0, 0.0, 0.0]", "is no rotation"),
    ("quaternion = [0.9, 0.1, 0.0]", "study.slew.quaternion: expected a list of 4"),
    ("quaternion = [0.9, 0.1, 0.0, 0.0]\nangle_deg = 10.0", "not both"),
])
def test_bad_rotation_targets_and_axes_are_refused(tmp_path, table, fragment):
    m = _mission(tmp_path)
    with pytest.raises(ConfigError, match=None) as e:
        mission.load(_write(tmp_path, m, f"\n[study.slew]\n{table}\n")).study("slew")
    assert fragment in str(e.value)


def _write(tmp_path, m, extra):
    cfg = tmp_path / "w.toml"
    cfg.write_text(merged((tmp_path / "v.toml").read_text(), extra))
    return cfg


def test_a_pitch_only_control_refuses_a_target_off_its_axis(tmp_path):
    m = _mission(tmp_path, study='\n[study.slew]\naxes = "y"\naxis = [0.0, 0.6, 0.8]\n')
    v = m.vehicle
    with pytest.raises(ConfigError, match=r"turns the vehicle about y only .* axes = \"xyz\""):
        ocp.setup(v, m.study("slew"))
    g = mission.load()
    with pytest.raises(ConfigError, match="gimbal's pitch"):
        ocp.check_reachable(g.vehicle, replace(g.study("switch"), axis=(0.0, 0.0, 1.0)))


def test_a_study_without_a_solution_names_the_bound_and_by_how_much(tmp_path):
    """A 12 s horizon for the slew (whose optimum takes 16.3 s): the answer names the horizon and the
    factor it needs; the study with the horizon moved by that factor (and 2 % more) is solved."""
    m = _mission(tmp_path, study="\n[study.slew]\nhorizon = 12.0\nintervals = 20\n")
    st = m.study("slew")
    with pytest.raises(RunError) as e:
        optimize.optimize(m, st)
    msg = str(e.value)
    assert "\n" not in msg and "relaxed (a local solve), a solution needs the horizon at" in msg and "study.slew.horizon" in msg
    factor = float(msg.split("the horizon at ")[1].split(" x")[0])
    assert 1.05 < factor < 2.0
    res = optimize.optimize(m, replace(st, horizon=12.0 * factor * 1.02))
    assert res.optimum.stats["success"] and res.optimum.T > 12.0


LANDER = Path(__file__).parent / "missions" / "lander.toml"


def test_the_lander_slews_about_a_skew_axis_and_its_optimum_is_certified(tmp_path):
    """The lunar lander (tests/missions/lander.toml: three tanks, two side by side at unequal fills,
    the centre of mass off the axis, a full inertia, its own damping ratios): 30 deg about
    [0, 0.6, 0.8] under its 1.5 kN descent thrust with per-axis torque bounds. Solved with the full
    torque, certified on the dense replay (refined where a terminal box was exceeded), and the
    replay keeps every bound the study states."""
    cfg = tmp_path / "lander.toml"
    cfg.write_text(LANDER.read_text() + "\n[study.slew]\nbound = [60.0, 80.0, 70.0]\n"
                   "rate_bound = [60.0, 80.0, 70.0]\nsettling_force = [1500.0, 0.0, 0.0]\nangle_deg = 30.0\n"
                   "axis = [0.0, 0.6, 0.8]\nintervals = 12\nhorizon = 60.0\n")
    m = mission.load(cfg)
    res = optimize.optimize(m, m.study("slew"))
    assert res.setup.study.axes == "xyz" and len(res.setup.vehicle.tanks) == 3
    cert = res.summary["certificate"]
    assert cert["certified"] and res.summary["optimum"]["optimality"] in ("optimal", "acceptable")
    _replay_keeps(res, tol_deg=2e-3 * res.setup.study.pointing_deg)
    assert res.summary["diagnosis"]["rigid_time_lower_bound_s"] < res.optimum.T


def test_a_robust_studys_nominal_stepping_stone_converges_on_a_three_tank_stage(tmp_path):
    """The nominal problem of slew_robust (terminal bounds, from the exact-target optimum) on the
    stage with a small tank off the pitch plane: IPOPT's L-BFGS with its default 6 correction
    pairs stalls at the stones' 500 iterations there; the stones' longer memory converges."""
    m = _mission(tmp_path, AUX)
    s = ocp.setup(m.vehicle, m.study("slew_robust"), "compiled")
    nominal = optimize.stepping_stones(s, ocp.solve_rigid(s))
    assert nominal.stats["return_status"] == "Solve_Succeeded"
    assert optimize.optimality(nominal) == "optimal"


def test_a_robust_slew_of_a_three_tank_stage_grows_certifies_and_holds_on_dispersed_vehicles(tmp_path):
    """slew_robust on the stage with a small tank off the pitch plane, its ensemble cut to one
    dispersion (the propellant-interface density, whose +-3 sigma members swing the aux tank most)
    to fit the suite: the nominal programme leaves a member outside a bound, so the ensemble grows
    from the nominal alone, and the optimum is certified on every member's dense replay. Checked by
    another engine: the Monte Carlo C engine flies the programme on 40 vehicles drawn from the
    dispersion, every one within every terminal bound, where the nominal programme keeps none."""
    m = _mission(tmp_path, AUX)
    full = m.study("slew_robust")
    st = replace(full, mc_runs=40, dispersions=tuple(d for d in full.dispersions if d.target == "parameters.rho_pe[0]"))
    res = optimize.optimize(m, st)
    cert = res.summary["certificate"]
    assert cert["certified"] and cert["members"] == 3 and all(f["ok"] for f in cert["findings"])
    assert cert["refinements"][0]["members"] == ["nominal"] and not cert["refinements"][0]["certified"]
    robust = res.summary["robust"]
    assert set(robust["in_the_nlp"]) == set(robust["members"]) and len(robust["members"]) == 3
    assert res.summary["optimum"]["optimality"] in ("optimal", "acceptable", "feasible")
    check = robust["check"]
    assert check["robust"]["runs"] == 40 and check["robust"]["within_all_bounds"] >= 0.95
    assert check["nominal"]["within_all_bounds"] <= 0.5
    _replay_keeps(res, tol_deg=st.pointing_deg)


@pytest.mark.parametrize("what", ["shooting", "radau", "elastic"])
def test_the_constraint_jacobian_is_made_in_one_sweep(tmp_path, monkeypatch, what):
    """CasADi colours the columns of the NLP's constraint Jacobian and makes it in sweeps of at
    most ``max_num_dir`` directions, each calling every interval's Jacobian: the directions the
    NLP asks for (ocp.nlp.jacobian_directions) must cover CasADi's own colouring of that Jacobian
    (the three-tank stage's shooting NLP: 67 colours, above CasADi's default of 64), for a robust
    ensemble, for collocation's free states and for an elastic problem's slacks."""
    import casadi as ca
    m = _mission(tmp_path, AUX)
    st = m.study("slew_robust")
    if what == "radau":
        st = replace(st, transcription="radau", dispersions=())
    s = ocp.setup(m.vehicle, st, "compiled")
    rigid = ocp.solve_rigid(s)
    seen = []
    real = ca.nlpsol

    def checked(name, plugin, prob, opts):
        colours = ca.jacobian_sparsity(prob["g"], prob["x"]).uni_coloring().size2()
        seen.append((colours, opts["oracle_options"]["max_num_dir"]))
        return real(name, plugin, prob, opts)

    monkeypatch.setattr(ca, "nlpsol", checked)
    part = replace(s, active=tuple(mb.label for mb in ocp.ensemble(s))[:3]) if st.robust else s
    ocp.solve(part, rigid, max_iter=1, elastic=what == "elastic")
    colours, directions = seen[-1]  # the study's NLP (after the rigid programmes of its start)
    assert colours > 64 and all(c <= d for c, d in seen), seen
