"""Piecewise-programmed guidance (sloshgen/guidance.py, docs/control.md): the built-in slew's optimal
programme flown on a vehicle whose inertia the planner does not know, re-planned from the true
state at guidance instants; the re-planned trajectory replayed independently (scipy's DOP853 on
the programme actually flown); a failed re-plan keeps the programme in force; bad tables refused."""

import numpy as np
import pytest

from sloshgen import guidance, kernels, mission, ocp
from sloshgen.errors import InputError
from sloshgen.mission.scenario import param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.simulation import run as sim

GUIDED = """
[scenario.guided]
duration = 24.0
output_step = 0.05

[scenario.guided.parameters]
J_com = [3100.0, 15900.0, 15300.0, 0.0, 0.0, 0.0]

[scenario.guided.guidance]
study = "slew"
instants = [3.0, 6.0, 9.0, 12.0, 14.0, 15.5, 16.5, 17.5]
"""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    path = tmp_path_factory.mktemp("guided") / "m.toml"
    path.write_text(mission.builtin_text() + GUIDED, encoding="utf-8")
    m = mission.load(path)
    return m, guidance.fly(m, m.scenario("guided"))


def test_replanning_from_the_true_state_removes_the_open_loop_terminal_error(flown):
    """The inertia 5-9 % above the planner's: the first programme alone ends 4 deg off the target;
    re-planned at eight instants it ends within 0.1 deg, every re-plan warm-started in about a
    second (the plan from rest takes several)."""
    _, res = flown
    g = res.summary["guidance"]
    open_err = g["open_loop"]["manoeuvre_end"]["attitude_error_deg"]
    guided_err = g["guided"]["manoeuvre_end"]["attitude_error_deg"]
    assert open_err > 2.0
    assert guided_err < 0.1 and guided_err < open_err / 20
    replans = g["plans"][1:]
    assert len(replans) == 8 and sum(not p["kept_previous"] for p in replans) >= 6
    assert max(p["solve_s"] for p in replans if not p["kept_previous"]) < 5.0
    assert "re-planned" in res.text() and "first programme alone" in res.text()


def test_the_guided_trajectory_is_the_programme_it_flew(flown):
    """Every programme in force, each from its instant to the next, composed into one held T_e
    table and flown by the Python reference (scipy's DOP853) on the truth: the guided C run's
    states to 1e-8 of their scale."""
    m, res = flown
    g = res.summary["guidance"]
    st = ocp.setup(m.vehicle, m.study("slew")).study
    sc = m.scenario("guided")
    tr = res.run.trajectory
    prog = g["programme"]
    assert len(prog["t"]) > 31 and prog["t"] == sorted(prog["t"])  # more than the first plan's knots
    raw = guidance.truth_table(m.scenario_table("guided"), st, prog, sc)
    ref_sc = parse_scenario("replay", raw, res.run.model.vehicle, param_sizes(res.run.model.vehicle))
    r = sim.run(res.run.model.vehicle, ref_sc, kernels=kernels.prepare(res.run.model.vehicle), engine="python")
    scale = np.maximum(1.0, np.abs(tr.x).max(axis=0))
    assert (np.abs(r.trajectory.x - tr.x) / scale).max() < 1e-8


def test_a_failed_replan_keeps_the_programme_in_force(tmp_path, monkeypatch):
    """A re-plan that does not converge (here: forced) is logged and the programme in force flies
    on: the run is the open-loop one."""
    path = tmp_path / "m.toml"
    path.write_text(mission.builtin_text() + GUIDED.replace("instants = [3.0, 6.0, 9.0, 12.0, 14.0, 15.5, 16.5, 17.5]",
                                                            "instants = [5.0]"), encoding="utf-8")
    m = mission.load(path)
    real = ocp.solve
    calls = []

    def failing(s, rigid=None, max_iter=3000, warm=None, elastic=False):
        sol, rig = real(s, rigid=rigid, max_iter=max_iter, warm=warm, elastic=elastic)
        calls.append(1)
        if len(calls) > 1:  # every re-plan
            sol.stats = dict(sol.stats, success=False, return_status="Maximum_Iterations_Exceeded")
            sol.constraint_violation = 1.0
        return sol, rig

    monkeypatch.setattr(ocp, "solve", failing)
    said = []
    res = guidance.fly(m, m.scenario("guided"), say=said.append)
    g = res.summary["guidance"]
    assert g["plans"][1]["kept_previous"] and "the programme in force is kept" in " ".join(said)
    assert g["guided"]["manoeuvre_end"]["attitude_error_deg"] == pytest.approx(
        g["open_loop"]["manoeuvre_end"]["attitude_error_deg"], rel=1e-9)


@pytest.mark.parametrize("edit, field", [
    ('instants = [3.01]', "guidance.instants[0]: 3.01 s is not on the output grid"),
    ('instants = [5.0, 4.0]', "guidance.instants[1]: 4 s does not follow 5 s"),
    ('instants = [30.0]', "guidance.instants[0]: 30 s is not before the end"),
    ('study = "switch"', "guidance.study: switch steers the gimbal"),
    ('study = "nope"', "guidance.study: unknown study 'nope'"),
])
def test_a_bad_guidance_table_is_refused_in_one_line(tmp_path, edit, field):
    key = edit.split(" =")[0]
    text = "\n".join(edit if ln.startswith(key + " =") else ln for ln in GUIDED.splitlines())
    path = tmp_path / "m.toml"
    path.write_text(mission.builtin_text() + text, encoding="utf-8")
    with pytest.raises(InputError) as exc:
        m = mission.load(path)
        guidance.fly(m, m.scenario("guided"))
    assert f"scenario.guided.{field}" in str(exc.value) and "\n" not in str(exc.value)


def test_a_guided_scenario_takes_no_inputs_and_no_other_integrator(tmp_path):
    for extra, field in (("[scenario.guided.inputs]\nR = [1.0, 0.0, 0.0]\n", "scenario.guided.inputs: a guided"),
                         ('', "scenario.guided.integrator: a guided scenario integrates with dop853")):
        text = GUIDED + extra
        if not extra:
            text = text.replace("output_step = 0.05", 'output_step = 0.05\nintegrator = "rk4"\nstep = 0.01')
        path = tmp_path / "m.toml"
        path.write_text(mission.builtin_text() + text, encoding="utf-8")
        with pytest.raises(InputError, match=field.replace(".", r"\.")):
            mission.load(path)


def test_a_guided_scenario_has_no_fmu_and_no_condition_of_its_own(tmp_path):
    """Both would be of the wrong flight condition (a guided scenario's is its study's): refused."""
    from sloshgen import fmu
    from sloshgen.linearize import linearize

    path = tmp_path / "m.toml"
    path.write_text(mission.builtin_text() + GUIDED + '\n[condition.g]\nscenario = "guided"\n', encoding="utf-8")
    m = mission.load(path)
    with pytest.raises(InputError, match=r"scenario\.guided\.guidance: the FMU is the open-loop plant"):
        fmu.build(m, "guided")
    with pytest.raises(InputError, match=r"condition\.g\.scenario: guided is guided"):
        linearize(m, "g")


def test_the_builtin_guided_slew_is_held_on_its_target_after_the_manoeuvre():
    """slew_guided: re-planned, then the reaction-control hold from t = 21 s brings the residual
    error (0.05 deg and 0.04 deg/s at the manoeuvre's end) to a few thousandths of a degree by 40 s;
    the hold commands nothing before its start."""
    m = mission.load()
    res = guidance.fly(m, m.scenario("slew_guided"))
    g = res.summary["guidance"]
    d = res.derived
    t = d.get("t")
    err = d.get("target_error")
    assert g["guided"]["manoeuvre_end"]["attitude_error_deg"] < 0.1
    assert err[-1] < 0.01 and err[-1] < 0.2 * g["guided"]["manoeuvre_end"]["attitude_error_deg"]
    cmd = np.column_stack([d.get(f"control_command[{k}]") for k in range(3)])
    assert np.all(cmd[t <= 21.0] == 0.0) and np.abs(cmd[t > 21.5]).max() > 0.5
    assert res.summary["control"]["final_attitude_error_deg"] == pytest.approx(err[-1], rel=1e-6)
