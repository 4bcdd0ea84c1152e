"""The certificate of an optimum (sloshgen/ocp/certificate.py): every constraint judged on a dense
adaptive replay, the mesh refined where one is exceeded, and a feasible iterate labelled as such.

The references are independent of the certificate: scipy's DOP853 on the model's right-hand side
(not the simulator's engine), deflections as the angle between r_da and the rest direction (not
the slosh module's lateral offset)."""

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sloshgen import mission, ocp, optimize
from sloshgen.dynamics import offsets
from sloshgen.ocp.certificate import TOLERANCE


@pytest.fixture(scope="module")
def coarse():
    """The built-in slew on a grid too coarse for its path bound: 12 intervals of one RK4 step."""
    m = mission.load()
    st = replace(m.study("slew"), intervals=12, substeps=1)
    return optimize.run(m.vehicle, st)


def _rhs(s):
    """f(t, x, w) of the study's model with the control w held, as plain numbers."""
    ctrl = ocp.control_inputs(s)
    t, x = ca.MX.sym("t"), ca.MX.sym("x", s.model.layout_x.size)
    w = ca.MX.sym("w", len(s.study.control_axes))
    th = ca.DM(s.functions.theta)
    f = ca.Function("f", [t, x, w], [ocp.model_rhs(s, ctrl, s.ode, t, x, w, th)])
    return lambda tt, xx, ww: np.array(f(tt, xx, ww)).ravel()


def _independent_replay(s, sol, per_interval=60):
    """scipy's DOP853 at rtol 1e-11, interval by interval with the control held: (t, x)."""
    f = _rhs(s)
    st = s.study
    N = st.intervals
    w = np.asarray(sol.w).reshape(N, -1)
    x = np.asarray(s.x0, float)
    ts, xs = [], []
    for k in range(N):
        a, b = st.start + k * sol.T / N, st.start + (k + 1) * sol.T / N
        r = solve_ivp(lambda tt, xx: f(tt, xx, w[k]), (a, b), x, method="DOP853", rtol=1e-11, atol=1e-11,
                      t_eval=np.linspace(a, b, per_interval + 1))
        ts.append(r.t[1:])
        xs.append(r.y.T[1:])
        x = r.y[:, -1]
    return np.concatenate(ts), np.vstack(xs)


def _deflections_deg(s, x):
    """Per tank: the angle between r_da and the tank's rest direction [deg], points along x."""
    ox = offsets(s.model.layout_x)
    out = {}
    for tk in s.vehicle.tanks:
        o = ox[f"r_{tk.name}"][0]
        r = x[:, o:o + 3] - np.array(tk.suspension)
        n = np.array(tk.rest_direction) / np.linalg.norm(tk.rest_direction)
        out[tk.name] = np.degrees(np.arccos(np.clip(r @ n / np.linalg.norm(r, axis=1), -1, 1)))
    return out


def test_a_coarse_transcription_is_refined_until_the_replay_keeps_every_bound(coarse):
    st, cert = coarse.setup.study, coarse.summary["certificate"]
    history = cert["refinements"]
    assert history[0]["certified"] is False and "study.slew.slosh_" in history[0]["worst"]
    assert cert["certified"] and history[-1]["certified"]
    assert len(history) >= 2 and len(set(st.interval_substeps)) > 1  # refined more where it was exceeded
    assert cert["points_per_interval"] >= 40
    assert coarse.summary["warnings"] == [] and coarse.summary["optimum"]["optimality"] == "optimal"
    # the independent replay: every deflection within the path bound (to the certificate's
    # tolerance), at the end within the terminal box, the target reached
    s, sol = coarse.setup, coarse.optimum
    t, x = _independent_replay(s, sol)
    th = _deflections_deg(s, x)
    tol = TOLERANCE
    for name, d in th.items():
        assert np.max(d) <= st.slosh_max_deg * (1 + tol) + 1e-9, name
        assert d[-1] <= st.slosh_deg * math.sqrt(2) * (1 + tol), name  # a box of sin(0.1 deg) per component
    ox = offsets(s.model.layout_x)
    q = x[-1, ox["q"][0]:ox["q"][0] + 4]
    err = np.array(ocp.quat_conj_mul(ca.DM(ocp.target_quaternion(st)), ca.DM(q))).ravel()
    assert 2 * math.degrees(math.asin(min(1.0, np.linalg.norm(err[1:])))) < tol * st.pointing_deg


def _rates_across(s, x):
    """Per tank: r-dot_da across the rod over the rod's length, per body component [deg/s]."""
    ox = offsets(s.model.layout_x)
    out = {}
    for tk in s.vehicle.tanks:
        r = x[:, ox[f"r_{tk.name}"][0]:ox[f"r_{tk.name}"][0] + 3] - np.array(tk.suspension)
        v = x[:, ox[f"v_{tk.name}"][0]:ox[f"v_{tk.name}"][0] + 3]
        l = np.linalg.norm(r, axis=1)[:, None]
        u = r / l
        out[tk.name] = np.degrees((v - np.sum(v * u, axis=1)[:, None] * u) / l)
    return out


def test_the_first_coarse_optimum_is_refused_for_what_an_independent_replay_shows(coarse):
    """What the refinement repaired was there: the optimum of the study's own coarse mesh, flown
    by scipy, leaves a terminal box (the fuel's deflection rate at the end) beyond the tolerance,
    and the certificate's usage of every path and terminal-rate record is the independent one
    (the path's sin ratio against the angle between r_da and the rest direction)."""
    s = replace(coarse.setup, study=replace(coarse.setup.study, refinement=()))
    st = s.study
    first, _ = ocp.solve(s, coarse.comparisons["rigid optimum"])
    assert first.stats["success"]
    cert = ocp.certify(s, first)
    assert not cert.certified
    t, x = _independent_replay(s, first)
    found = {f.name: f.usage for f in cert.findings}
    worst_rate = 0.0
    for name, d in _deflections_deg(s, x).items():
        ratio = math.sin(math.radians(np.max(d))) / math.sin(math.radians(st.slosh_max_deg))
        assert found[f"tank {name}: deflection during the manoeuvre"] == pytest.approx(ratio, rel=2e-3)
    for name, r in _rates_across(s, x).items():
        end = np.max(np.abs(r[-1])) / st.slosh_rate_deg
        assert found[f"tank {name}: deflection rate at the end"] == pytest.approx(end, rel=1e-3, abs=1e-4)
        worst_rate = max(worst_rate, end)
    assert worst_rate > 1 + TOLERANCE


def test_a_programme_off_its_optimum_is_not_certified_and_the_finding_says_where(coarse):
    s, sol = coarse.setup, coarse.optimum
    off = replace(sol, w=np.asarray(sol.w) * 1.03)
    cert = ocp.certify(s, off)
    assert not cert.certified
    bad = {f.name for f in cert.violations}
    assert "the end attitude" in bad or "the end rate" in bad
    line = cert.violations[0].text(s.study.name)
    assert f"study.{s.study.name}." in line and "t = " in line
    # given the study, the line says the bound's value beside its key (a newcomer read "1.007 x
    # study.slew_robust.slosh_max_deg" as 1.007 x the 0.5 deg the study's header states)
    path = replace(cert.violations[0], key="slosh_max_deg", equality=False)
    assert f"x study.{s.study.name}.slosh_max_deg = {s.study.slosh_max_deg:g} (t = " in path.text(s.study)


def test_a_feasible_iterate_is_an_answer_labelled_not_proved_optimal(coarse):
    """IPOPT stopped by its iteration limit at an iterate that meets every constraint: usable,
    labelled "feasible", and the summary says so."""
    s = coarse.setup
    stopped, _ = ocp.solve(s, coarse.comparisons["rigid optimum"], max_iter=10, warm=coarse.optimum)
    assert stopped.stats["return_status"] == "Maximum_Iterations_Exceeded"
    assert optimize.usable(stopped) and optimize.optimality(stopped) == "feasible"
    summ = optimize.summary(s, stopped, coarse.comparisons, coarse.replays, "compiled", 1.0, None,
                            (ocp.certify(s, stopped), []))
    assert summ["optimum"]["optimality"] == "feasible"
    assert any("not proved optimal" in w for w in summ["warnings"])


def test_the_records_name_the_keys_a_failed_study_loosens():
    m = mission.load()
    s = ocp.setup(m.vehicle, m.study("slew"))
    recs = ocp.study_constraints(s)
    assert [c.where for c in recs][:2] == ["rate", "path"]
    assert ocp.bounding_keys(s) == ["bound", "rate_bound", "slosh_max_deg", "slosh_deg", "slosh_rate_deg",
                                    "horizon"]
    rs = ocp.setup(m.vehicle, m.study("slew_robust"))
    assert {"pointing_deg", "pointing_rate_deg", "ensemble_sigma"} <= set(ocp.bounding_keys(rs))


def test_a_solve_past_its_time_limit_answers_in_one_line():
    """``max_solve_s``: IPOPT's wall-clock limit; a stop there without a feasible iterate is one line
    naming the key (no elastic problem: the study is slow, not shown infeasible)."""
    m = mission.load()
    st = replace(m.study("slew"), max_solve_s=0.01)
    with pytest.raises(optimize.RunError) as e:
        optimize.run(m.vehicle, st)
    msg = str(e.value)
    assert "\n" not in msg and "study.slew.max_solve_s = 0.01 s" in msg and "no solution written" in msg


def test_a_relaxed_bound_is_named_with_where_it_needs_the_most():
    """The elastic answer's rows carry where they hold: each bound is named once, with its largest
    factor and the interval that needs it, and the failure's line says so."""
    from sloshgen.ocp.nlp import relaxations

    names = [("tank a: deflection during the manoeuvre", "slosh_max_deg", 2, "interval 3 of 10"),
             ("tank a: deflection during the manoeuvre", "slosh_max_deg", 2, "interval 4 of 10"),
             ("the horizon", "horizon", 1, "")]
    found = relaxations(names, np.array([0.1, 0.44, 0.5]))  # largest first; a squared ratio's root
    assert found == (("the horizon", "horizon", pytest.approx(1.5), ""),
                     ("tank a: deflection during the manoeuvre", "slosh_max_deg", pytest.approx(1.2),
                      "interval 4 of 10"))
    line = optimize.not_converged(mission.load().study("slew"), {"return_status": "Infeasible_Problem_Detected"},
                                  violations=found)
    assert "tank a: deflection during the manoeuvre (interval 4 of 10) at 1.2 x study.slew.slosh_max_deg" in line


def test_the_optimum_says_how_it_was_proved_and_a_failed_relaxation_lists_the_keys(coarse):
    acc = replace(coarse.optimum, stats={"return_status": "Solved_To_Acceptable_Level", "success": True})
    assert optimize.optimality(acc) == "acceptable" and optimize.optimality(coarse.optimum) == "optimal"
    o = coarse.summary["optimum"]
    hist = coarse.summary["certificate"]["refinements"]
    assert o["passes"] == len(hist) >= 2
    assert o["iterations_in_all"] == sum(h["ipopt"]["iter_count"] for h in hist)
    assert f"the last of {o['passes']} passes" in coarse.text()
    assert [ln for ln in coarse.text().splitlines() if ln != ln.rstrip()] == []  # no padded table rows
    line = optimize.not_converged(coarse.setup.study, {"return_status": "Restoration_Failed"},
                                  keys=ocp.bounding_keys(coarse.setup), relaxed_failed=True)
    assert "Restoration_Failed" in line and "relaxed problem" in line
    assert "loosen one of study.slew.{bound, rate_bound, slosh_max_deg" in line



def test_a_failed_solve_whose_relaxation_moves_no_bound_says_the_bounds_can_be_met(coarse, monkeypatch):
    """Where IPOPT finds no feasible iterate but the elastic problem is solved with every slack at
    zero, the bounds can be met and IPOPT did not find its way there: the line says so and at which
    T, instead of "its relaxed problem found no solution either" and a list of keys to loosen (a
    three-tank stage's robust slew on 16 intervals: its relaxed problem met every bound at T = 29.6 s)."""
    relaxed = replace(coarse.optimum, T=29.64, stats={"return_status": "Solve_Succeeded", "success": True},
                      violations=())
    monkeypatch.setattr(optimize.ocp, "why_infeasible", lambda *a, **k: relaxed)
    failed = replace(coarse.optimum, stats={"return_status": "Maximum_Iterations_Exceeded", "success": False})
    line = str(optimize._failed(coarse.setup, failed, "ensemble of 5"))
    assert "Maximum_Iterations_Exceeded" in line and "the bounds can be met" in line and "T = 29.64 s" in line
    assert "loosen" not in line and "no solution either" not in line and "no solution written" in line


def test_an_elastic_answer_is_measured_on_the_problem_itself(coarse):
    """The elastic problem's answer carries its cost and violation on the study's own problem
    (what a growth round needs to take it as a feasible programme): from the optimum every slack
    is zero, the violation below FEASIBLE, and the cost the slew's own (T plus the weighted
    effort, computed here from the answer's controls)."""
    s = coarse.setup
    el = ocp.why_infeasible(s, coarse.optimum)
    own = el.stats["unrelaxed"]
    assert el.stats["success"] and el.violations == () and own["violation"] < ocp.nlp.FEASIBLE
    st = s.study
    assert st.free_time and st.terminal == "hard"
    effort = float(np.sum(np.asarray(el.w) ** 2)) * el.T / st.intervals
    assert own["cost"] == pytest.approx(el.T + st.effort_weight * effort, rel=1e-9)
    assert own["cost"] != pytest.approx(el.objective)  # the elastic cost is the sum of the slacks


def test_a_relaxed_answer_that_meets_every_bound_is_a_feasible_programme(coarse, monkeypatch):
    """Where a growth round's solve found no feasible iterate, the elastic problem solved to
    convergence is the round's programme if it meets every bound of the problem itself (labelled
    feasible, its own cost); not where it is outside one (a three-tank stage's robust slew on 16
    intervals failed there, and is now certified)."""
    base = replace(coarse.optimum, objective=0.0, violations=())
    for viol, kept in ((1e-9, True), (1e-3, False)):
        relaxed = replace(base, stats={"return_status": "Solve_Succeeded", "success": True, "iter_count": 28,
                                       "unrelaxed": {"cost": 17.5, "violation": viol}})
        monkeypatch.setattr(optimize.ocp, "why_infeasible", lambda *a, **k: relaxed)
        sol = optimize.relaxed_answer(coarse.setup, coarse.optimum, coarse.comparisons["rigid optimum"], 5)
        assert (sol is not None) == kept
        if sol is not None:
            assert optimize.usable(sol) and optimize.optimality(sol) == "feasible"
            assert sol.objective == 17.5 and sol.constraint_violation == viol
            assert sol.stats["relaxed"]["return_status"] == "Solve_Succeeded"

def test_slosh_that_grows_over_the_coast_is_warned_with_the_rate_that_would_hold_it(coarse):
    """A bob within its end boxes swings on with amplitude sqrt(theta^2 + (theta-dot / omega)^2):
    past twice the box over the coast, the summary says so and names the end rate that keeps it
    (slosh_deg * omega, omega = sqrt(a / l) under the settling force)."""
    s = coarse.setup
    m = dict(coarse.replays["optimum"].metrics)
    assert optimize.coast_report(s, m)["warnings"] == []  # the built-in slew's coast: 0.19 deg
    m["max_deflection_deg_after_fuel"] = 1.0
    w = optimize.coast_report(s, m)["warnings"]
    assert len(w) == 1 and w[0].startswith("tank fuel sloshes to 1 deg over the 20 s coast")
    v = s.vehicle
    fuel = next(t for t in v.tanks if t.name == "fuel")
    a = 2000.0 / (v.body_mass + sum(t.bob_mass for t in v.tanks))
    omega = math.sqrt(a / fuel.length)
    assert f"slosh_rate_deg <= {s.study.slosh_deg * omega:.2g}" in w[0]


def _tight_robust(pointing_deg: float):
    """The built-in robust slew on 15 intervals with one dispersion, the fuel bob's mass at -+45 kg,
    and its pointing bound at ``pointing_deg``: the bob mass spreads the members' pitch inertia, so
    one torque programme turns them by different angles (about 0.15 deg apart from the target at
    the nominal optimum's end)."""
    m = mission.load()
    st = m.study("slew_robust")
    d = next(d for d in st.dispersions if d.target == "parameters.m_fuel[0]")
    return m, replace(st, intervals=15, dispersions=(d,), pointing_deg=pointing_deg)


def test_a_growing_ensemble_no_programme_holds_is_refused_with_the_relaxation_it_needs():
    """With 0.1 deg of pointing the nominal programme leaves a member at 2.6 times it, so the ensemble
    grows from the nominal (optimize.WHOLE_WITHIN); the growth round's elastic problem shows that no programme meets the bounds and the
    study is refused in one line naming the members and the factor their pointing bound needs.
    That factor is checked on the NLP itself, a formulation without slacks: with the bound raised
    to 1.05 times it, the ensemble's own solve from the nominal optimum converges."""
    m, st = _tight_robust(0.1)
    with pytest.raises(optimize.RunError) as e:
        optimize.run(m.vehicle, st)
    msg = str(e.value)
    assert msg.startswith("optimize slew_robust (ensemble of 3): the bounds cannot all be met by one programme")
    assert "\n" not in msg and msg.endswith("no solution written")
    factors = [float(a.split(" x study.slew_robust.pointing_deg")[0].rsplit(" at ", 1)[1])
               for a in msg.split("; ") if "x study.slew_robust.pointing_deg" in a]
    assert factors and 1.0 < max(factors) < 3.0
    loose = replace(st, pointing_deg=0.1 * max(factors) * 1.05)
    s = ocp.setup(m.vehicle, loose)
    rigid = ocp.solve_rigid(s)
    nominal = optimize.stepping_stones(s, rigid)
    sol, _ = ocp.solve(s, rigid, warm=nominal, max_iter=500)
    assert sol.stats["return_status"] == "Solve_Succeeded" and len(sol.member_labels) == 3


def test_the_certificate_line_tells_growth_rounds_from_mesh_refinements():
    """The history holds one entry per solve: a robust ensemble's growth rounds keep the mesh, a
    refinement changes it. The summary's certificate line counted every entry as a refinement (a
    four-tank bus: '7 refinements' for 6 growth rounds and 1 refinement)."""
    base = {"integrator": "dop853", "points_per_interval": 40, "members": 21, "certified": True, "tolerance": 2e-3,
            "findings": [{"where": "path", "usage": 0.99, "allowed": 1.002}]}
    coarse, fine = [2] * 4, [2, 8, 4, 2]
    grown = [{"substeps": coarse, "members": ["nominal"] + ["m"] * k} for k in (0, 2, 4)]
    text = optimize.certificate_text(dict(base, refinements=grown + [{"substeps": fine, "members": ["m"] * 5}]))
    assert text.endswith("; 2 growth rounds of the ensemble; 1 refinement (RK4 substeps per interval 2..8)")
    assert "refinement" not in optimize.certificate_text(dict(base, refinements=grown))
    assert optimize.certificate_text(dict(base, refinements=grown[:1])).endswith("path bounds used up to 0.99")


def test_a_members_label_says_where_its_offset_lies_in_its_dispersion():
    """A finding's member is named with its offset in standard deviations (or the end of a uniform
    dispersion): a newcomer read 'member parameters.rho_pe[0] +0.06' as a bare number."""
    from sloshgen.mission.dispersions import Dispersion
    from sloshgen.ocp.problem import member_words

    st = replace(mission.load().study("slew_robust"), ensemble_sigma=3.0, dispersions=(
        Dispersion("inputs.R[0]", "normal", sigma=50.0), Dispersion("rod_length.fuel", "uniform", low=-0.01, high=0.02),
        Dispersion("parameters.rho_pe[0]", "truncated", sigma=0.02, low=-0.03, high=0.05)))
    assert member_words(st, "inputs.R[0] -150") == "inputs.R[0] -150 (-3 sigma)"
    assert member_words(st, "rod_length.fuel +0.02") == "rod_length.fuel +0.02 (its high end)"
    assert member_words(st, "rod_length.fuel -0.01") == "rod_length.fuel -0.01 (its low end)"
    assert member_words(st, "parameters.rho_pe[0] -0.03") == "parameters.rho_pe[0] -0.03 (-1.5 sigma, at its bound)"
    assert member_words(st, "nominal") == "nominal"


def test_the_transcription_line_names_the_mesh_the_optimum_was_solved_on():
    """The summary's transcription line gives each interval's RK4 steps after the certificate's
    refinement, a uniform one included (it named the study's own 2 steps where every interval had 4)."""
    st = replace(mission.load().study("slew"), intervals=3, substeps=2)
    assert "3 intervals x 2 RK4 steps, controls" in optimize.transcription_text(st)
    assert "3 intervals x 4 RK4 steps (refined where" in optimize.transcription_text(replace(st, refinement=(2, 2, 2)))
    assert "3 intervals x 2..8 RK4 steps (refined where" in optimize.transcription_text(replace(st, refinement=(1, 4, 2)))
