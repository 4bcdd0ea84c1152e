"""`sloshgen optimize <study>`: solve (:mod:`sloshgen.ocp`), verify by replay, compare with the
rigid-body programme, check a robust optimum on dispersed vehicles (:mod:`sloshgen.montecarlo`),
write.

Files (one directory, all or nothing): ``solution.json`` (the optimum, IPOPT's status, iterations,
timings per function and derivative evaluation, constraint violation, the replay checks and the
comparison metrics), ``solution.npz`` (nodes, controls, replayed trajectories) and plots
``controls.png``, ``attitude.png``, ``slosh.png``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import ocp
from .errors import RunError
from .mission.dispersions import MonteCarloStudy
from .mission.studies import Study
from .montecarlo import Job, engine_library, integrate_batch
from .plotting import draw_all, pyplot, save
from .simulation.results import write_json
from .staging import Owner, Staging, inputs_digest, vehicle_id

#: Iterations allowed to a robust study's stepping stones (the exact-target and the nominal
#: problems): the built-in ones take 23 and 18; where one stalls (measured: 3000 iterations, 2 min
#: on a stage with a tank off the pitch plane) the answer comes in seconds instead.
STEPPING_MAX_ITER = 500
#: L-BFGS's memory for a robust study's solves (the stepping stones, the ensemble's). With IPOPT's
#: 6 pairs the nominal problem with terminal bounds, started from the exact-target optimum,
#: stalled at the 500 iterations on a three-tank stage (16 s) and on the lander of tests/missions
#: (6 s; 20 pairs stalled too, at 1000), its dual infeasibility never below 1e-1; with 50 it
#: converged in 94 and 67 iterations (5.3 s, 2.1 s). On that stage's ensemble of three vehicles
#: (nominal, centre of mass -+0.06 m), from the elastic problem's answer, 6 pairs wandered for 500
#: iterations (72 s) where 50 reached the optimum's cost in 120 and stalled at it (50 s). The
#: built-in vehicle's stones take the same iterations either way (0.2 s more); the other studies
#: keep 6, where 50 cost the built-in slew 20 % per iteration and gained nothing.
ROBUST_LBFGS_HISTORY = 50
#: L-BFGS's memory for a growing ensemble's solves (:func:`grown`, and going on from a refined
#: mesh's feasible iterate). IPOPT's cost per iteration grows with the pairs and the members: from
#: the same elastic start, the three-tank stage's first round (3 members) took 30.5 s with 50 pairs
#: (124 iterations, stalled), 24.2 s with 6 (200, the limit) and 20.4 s with 20 (130, stalled), all at
#: T = 15.268 s; its growth to 11 members took 170 s with 20 against 447 s with 50 (that run shared
#: the machine with another for part of it).
GROWN_LBFGS_HISTORY = 20
#: At most this many refinements of the mesh (each a re-solve from the last optimum) to certify it.
MAX_REFINEMENTS = 4
#: Iterations allowed to a robust study's whole ensemble, solved at once from the nominal optimum,
#: before it is grown member by member instead (:func:`certified`): the built-in ensemble of 11
#: converges in 24; on a three-tank stage with a short pendulum off the pitch plane 17 members
#: were at a constraint violation of 0.27 after 300 iterations (0.9 s each).
WHOLE_MAX_ITER = 60
#: The whole robust ensemble is solved at once from the nominal optimum only where the nominal
#: programme keeps every member within this factor of every bound (the certificate's replay);
#: else it grows at once. The built-in ensemble of 11 (its worst member at 1.49 x) converges in 24
#: iterations; the lander of tests/missions without its mass dispersions (4.1 x) and the
#: three-tank stage (7.1 x) spent 60 iterations without converging (26 s and 43 s).
WHOLE_WITHIN = 2.0
#: Members of a robust ensemble added to the NLP per round of :func:`certified` (the worst first).
MEMBERS_PER_ROUND = 2
#: Iterations allowed to each solve of a growing ensemble (:func:`grown`; the built-in rounds take
#: 18-65), a robust re-solve on a refined mesh included (the built-in one takes 46 from the last
#: optimum; with no feasible iterate there, it starts from the elastic answer). One that stops there at a
#: feasible iterate (its start, the elastic answer, is one) is the round's programme: the next
#: round starts from it, and as the last it is written as a feasible solution, not proved optimal.
GROWN_MAX_ITER = 200
#: The barrier parameter a growing ensemble's solve starts from when its start (the elastic answer)
#: meets every bound, with IPOPT's monotone strategy: its adaptive one (the default with L-BFGS)
#: raised mu to 3 from there and left the feasible set (T from 20.5 s towards the 30 s horizon,
#: 200 iterations without a better feasible iterate, on the three-tank stage's ensemble of 5);
#: from 1e-5 it stalled at T = 15.64 s in 118 iterations (40 s), from 1e-3 it was at 15.64 s after 200.
GROWN_MU_INIT = 1e-5
#: The stall test's window (:data:`sloshgen.ocp.nlp.STALL_ITERATIONS`, 50 elsewhere) in a growing
#: ensemble's solves and a robust re-solve on a refined mesh: a round's optimum is the next round's
#: start, and the ensemble's solves stall (their best feasible cost within 1e-6 for the whole
#: window) at iterations 44-200, half of them the window. On the three-tank stage with 25 the
#: growth to 10 members took 55 s (369 iterations) against 132 s (857, to 11 members) with 50 in
#: the same session; with 15, 48 s (328 iterations), every round at the same optimum as with 25 to
#: 1e-5 s: the best cost of these rounds moved by at most 1e-5 (relative) after its first 5
#: iterations at it. With 10 the three-tank stage's whole robust slew took 63 s against 80 s with
#: 15 in one session (8: 61 s), and 65 and 69 s against 81 and 87 s run in alternation in a slower
#: spell, its final T 1.1e-5 (relative) above; the four-tank bus (whose solves
#: converge before the window closes), the built-in stage and the three-tank stage on 16 intervals
#: reach the same optima in the same time. Where the last round is the answer it is a feasible
#: iterate, not proved optimal.
GROWN_STALL_ITERATIONS = 10
#: A growth round's members that the last optimum keeps within this factor of every bound (the
#: certificate's replay) are added without the elastic step (:func:`grown`): from the last
#: optimum the ensemble's own solve, IPOPT's monotone barrier from :data:`GROWN_MU_INIT` and no
#: restoration phase, stays near the feasible set. On the three-tank stage's round of 10 (its new
#: member at 1.038 x) it stalled at a feasible T = 15.6953 s in 110 iterations (27 s) where the
#: elastic step took 204 (66 s) and the solve from its answer 183 more (53 s) to T = 15.6951 s.
NEAR_WITHIN = 2.0
#: The elastic step of :func:`grown` stops at the first iterate whose slacks sum to at most this
#: (every bound used at most 1 + 1e-5): a start for the ensemble's solve, not the smallest
#: relaxation (on the built-in ensemble of 7 that took 208 iterations, 30 s).
ELASTIC_ENOUGH = 1e-5


def usable(sol: ocp.Solution) -> bool:
    """Whether ``sol`` is an answer: IPOPT's optimum, or its last iterate where that meets every
    constraint, or its best iterate that did (a feasible solution, not proved optimal:
    :func:`optimality`)."""
    return bool(sol.stats.get("success", False)) or sol.constraint_violation < ocp.nlp.FEASIBLE


def optimality(sol: ocp.Solution) -> str:
    """"optimal" (IPOPT's optimality test passed at its tolerance, 1e-8), "acceptable" (passed at
    its acceptable level: IPOPT's ``acceptable_tol``, 1e-6, held over 15 iterations) or
    "feasible": meets every constraint, not proved optimal."""
    status = sol.stats.get("return_status")
    if status == "Solve_Succeeded":
        return "optimal"
    return "acceptable" if sol.stats.get("success", False) else "feasible"


@dataclass
class StudyResult:
    """A solved study: the optimum, the rigid-body comparisons, their replays, the summary."""

    setup: ocp.Problem
    optimum: ocp.Solution
    comparisons: dict  # label -> Solution (rigid-body programmes)
    replays: dict  # label -> Replay (DOP853), plus "optimum (rk4)"
    summary: dict
    robust_values: dict = field(default_factory=dict)  # label -> (runs, measures) of a robust check
    # the vehicle as the mission gave it (vehicle_id): the setup's is its body-axes, quaternion
    # form, whose digest differs, so a second run into the same --out was refused as another vehicle's
    vehicle: Any = None

    def write(self, out, plots: bool = True) -> list[str]:
        """``solution.json``, ``solution.npz`` and the plots into ``out``, all or nothing."""
        st, v = self.setup.study, self.vehicle if self.vehicle is not None else self.setup.vehicle
        owner = Owner("optimize", f"study {st.name}", inputs_digest(replace(v, source=""), replace(st, refinement=())),
                      {"kernel": self.summary.get("kernel"), "transcription": st.transcription}, vehicle_id(v))
        staged = Staging(out, owner)
        with staged as stage:
            write_json(stage / "solution.json", self.summary)
            write_npz(stage / "solution.npz", self)
            if plots:
                plot_study(stage, self)
        return staged.names

    def text(self) -> str:
        return summary_text(self.summary)


def optimize(mission, study: str | Study, kernel: str = "compiled", say=lambda m: None) -> StudyResult:
    """Solve the mission's study ``study`` (a name, or a study from :meth:`Mission.study`); an
    optimiser that does not converge is a :class:`~sloshgen.errors.RunError` (nothing to write)."""
    st = study if isinstance(study, Study) else mission.study(study)
    return run(mission.vehicle, st, kernel=kernel, say=say)  # run raises when a solve fails


def _failed(s: ocp.Problem, sol: ocp.Solution, stage: str = "", say=lambda m: None) -> RunError:
    """The error of a failed solve, naming the bounds that keep the study from a solution (the
    elastic problem from the failed iterate, :func:`sloshgen.ocp.why_infeasible`)."""
    if sol.stats.get("return_status") == "Maximum_WallTime_Exceeded":  # slow, not shown infeasible
        return RunError(not_converged(s.study, sol.stats, stage))
    say("no solution: which bounds keep the study from one (the elastic problem)")
    why = ocp.why_infeasible(s, sol)
    if not why.stats.get("success", False):  # from a diverged iterate: from the study's own start
        why = ocp.why_infeasible(s, None)
    found = why.violations if why.stats.get("success", False) else ()
    # solved with no bound moved: the bounds can be met, IPOPT did not find its way there
    met = why.T if why.stats.get("success", False) and not found else None
    because = ""
    if s.study.robust:  # what in the ensemble's vehicles could make it so
        because = spread_text(s.study, ocp.moment_spread(s, ocp.members_of(s), sol.T), sol.T)
    return RunError(not_converged(s.study, sol.stats, stage, found, ocp.bounding_keys(s),
                                  relaxed_failed=not found and met is None, because=because, met_T=met))


def _where(at: str) -> str:
    """Where a relaxed bound needs the most, as the failure's line puts it."""
    return f" ({at})" if at and at != "the end" else ""


def not_converged(st: Study, stats: dict | None, stage: str = "", violations=(), keys=(), relaxed_failed=False,
                  because: str = "", met_T: float | None = None) -> str:
    """One line: why there is no solution, naming the constraints violated at IPOPT's last iterate
    (``violations``: :attr:`sloshgen.ocp.Solution.violations`) and the study keys that bound them,
    else the bounds to loosen; ``stage``: the solve that failed when it is not the study's last
    (``nominal``, ``shooting``); ``keys``: the study keys bounding its constraints
    (:func:`sloshgen.ocp.bounding_keys`), listed whenever the relaxed problem found no solution
    either (``relaxed_failed``). ``stats`` None: no solve failed, the elastic problem alone showed
    that the bounds cannot all be met (:func:`grown`); ``because``: what in the vehicles makes them
    so (:func:`spread_text`), said with the relaxation or in place of the keys; ``met_T``: the
    relaxed problem was solved with no bound moved, at that horizon (the bounds can be met)."""
    status = "unknown status" if stats is None else stats.get("return_status", "unknown status")
    where = f"optimize {st.name}" + (f" ({stage})" if stage else "")
    if violations:
        # the elastic problem is solved locally (from IPOPT's last iterate or the warm start): the message says so
        listed = 1 if because else 4  # the one line stays whole (escape.MAX_MESSAGE)
        worst = "; ".join(f"{what}{_where(at)} at {factor:.3g} x study.{st.name}.{key}" if key
                          else f"{what}{_where(at)} ({factor:.3g} x)" for what, key, factor, at in violations[:listed])
        more = f" and {len(violations) - listed} more" if len(violations) > listed else ""
        if because:
            return (f"{where}: no one programme meets every bound: {because}; relaxed (a local solve), it "
                    f"needs {worst}{more}; no solution written")
        said = f" (IPOPT: {status})" if stats is not None else " by one programme"
        return (f"{where}: the bounds cannot all be met{said}; with its bounds relaxed (a local "
                f"solve), a solution needs {worst}{more}; no solution written")
    if "Infeasible" in status:
        names = list(keys) or ["bound", "horizon"]
        return (f"{where}: the bounds cannot all be met (IPOPT: {status}); loosen one of "
                f"study.{st.name}.{{{', '.join(names)}}}; no solution written")
    if status == "Maximum_WallTime_Exceeded":
        return (f"{where}: IPOPT did not converge within study.{st.name}.max_solve_s = {st.max_solve_s:g} s, "
                "and none of its iterates met every constraint; no solution written")
    if met_T is not None:
        return (f"{where}: IPOPT did not converge ({status}) although the bounds can be met: its relaxed "
                f"problem (every bound elastic, a local solve) moved none of them, at T = {met_T:.4g} s; "
                f"more study.{st.name}.intervals may give IPOPT a way there; no solution written")
    if relaxed_failed and because:
        return (f"{where}: IPOPT did not converge ({status}), nor its relaxed problem: {because}; loosen "
                f"study.{st.name}.pointing_rate_deg or narrow study.{st.name}.dispersion; no solution written")
    if relaxed_failed and keys:
        return (f"{where}: IPOPT did not converge ({status}), and its relaxed problem (every bound elastic) found "
                f"no solution either; loosen one of study.{st.name}.{{{', '.join(keys)}}}; no solution written")
    return f"{where}: IPOPT did not converge ({status}); no solution written"


def run(v, st: Study, kernel: str = "compiled", say=lambda m: None) -> StudyResult:
    """Solve study ``st`` for vehicle ``v``: rigid-body programme, slosh-aware optimum, replays; a
    solve that fails is a :class:`~sloshgen.errors.RunError` naming why (:func:`_failed`)."""
    t0 = time.perf_counter()
    s = ocp.setup(v, st, kernel, say=say)
    st = s.study  # its torque axes decided (ocp.resolve_axes)
    ocp.diagnose_before(s)  # a study no programme can fly, refused in milliseconds, not after minutes
    ocp.interval_function(s)  # built (or loaded) once, before the copies of s below share it
    say(f"rigid-body programme ({st.name})")
    rigid = ocp.solve_rigid(s)
    comps = {"rigid optimum": rigid}
    if st.control == "gimbal":
        comps["abrupt switch"] = ocp.solve_rigid(s, abrupt=True)
    robust: dict[str, Any] | None = None
    first: ocp.Certificate | None = None  # the start's certificate, where certified() need not fly it again
    if st.robust:
        say("nominal optimum (the nominal vehicle alone, same bounds)")
        nominal = stepping_stones(s, rigid)
        if not usable(nominal):
            raise _failed(replace(s, study=replace(st, dispersions=())), nominal, "nominal", say)
        comps["nominal optimum"] = nominal
        say("certifying the nominal optimum on the whole ensemble (DOP853)")
        first = ocp.certify(s, nominal)
        worst = max((f.usage for f in first.violations if not f.equality), default=1.0)
        if worst <= WHOLE_WITHIN:
            say(f"the nominal programme leaves its worst member at {worst:.3g} x a bound (within {WHOLE_WITHIN:g} x): "
                "the whole ensemble is solved at once")
            say(f"robust optimum over an ensemble of {1 + 2 * len(st.dispersions)} vehicles with the "
                f"{kernel} kernel (IPOPT, at most {WHOLE_MAX_ITER} iterations)")
            # without IPOPT's restoration phase: where the first steps from the nominal optimum cannot
            # reduce the members' violation, the ensemble is too far for one step, and restoration from
            # there did not come back (the lander of tests/missions: 2.2e4 to 1e6 in 60 iterations, 28 s)
            opt, _ = ocp.solve(s, rigid, warm=nominal, max_iter=WHOLE_MAX_ITER, restoration=False)
            first = None
        if first is not None or not usable(opt):
            why = (f"the nominal programme leaves a member at {worst:.3g} x a bound" if first is not None
                   else "the whole ensemble did not converge from the nominal optimum")
            say(f"{why}: the ensemble grows from the nominal alone by the members the certificate finds "
                "outside a bound")
            if first is None:
                first = ocp.certify(s, nominal)
            s, opt = replace(s, active=("nominal",)), nominal
    elif st.transcription == "radau":
        # collocation's free states make the rigid programme (whose bobs swing far past the path
        # bound) a poor start: from it L-BFGS does not converge and the exact Hessian takes 275
        # iterations on the slew; the shooting optimum is one solve away and a close start
        say(f"multiple-shooting optimum with the {kernel} kernel (the collocation's warm start)")
        shoot, _ = ocp.solve(replace(s, study=replace(st, transcription="shooting", hessian="limited-memory")),
                             rigid)
        if not usable(shoot):
            raise _failed(replace(s, study=replace(st, transcription="shooting", hessian="limited-memory")), shoot,
                          "shooting", say)
        say(f"Radau collocation optimum, degree {st.degree}, {st.hessian} Hessian (IPOPT)")
        opt, _ = ocp.solve(s, rigid, warm=shoot)
        comps["shooting optimum"] = shoot
    else:
        say(f"slosh-aware optimum with the {kernel} kernel (IPOPT)")
        opt, _ = ocp.solve(s, rigid)
    if not usable(opt):
        raise _failed(s, opt, say=say)
    s, opt, cert, history = certified(s, opt, rigid, say, first)
    st = s.study
    if st.robust:
        robust = {"members": [mb.label for mb in ocp.every_member(s)], "in_the_nlp": list(opt.member_labels)}
    say("replaying through the simulator")
    replays = {"optimum": ocp.replay(s, opt, "dop853"), "optimum (rk4)": ocp.replay(s, opt, "rk4")}
    for label, sol in comps.items():
        replays[label] = ocp.replay(s, sol, "dop853")
    if robust is not None:
        say(f"both programmes on {st.mc_runs} dispersed vehicles (Monte Carlo engine)")
        robust["check"] = {label: dispersed_check(s, sol, st.mc_runs, say=say)
                           for label, sol in (("robust", opt), ("nominal", comps["nominal optimum"]))}
    summ = summary(s, opt, comps, replays, kernel, time.perf_counter() - t0, robust, (cert, history))
    summ["diagnosis"] = ocp.diagnose_report(s)
    values = {k: c["values"] for k, c in (robust or {}).get("check", {}).items()}
    return StudyResult(s, opt, comps, replays, summ, values, vehicle=v)


def stepping_stones(s: ocp.Problem, rigid: ocp.Solution) -> ocp.Solution:
    """A robust study's nominal optimum (its vehicle alone, its bounds), the ensemble's warm start.
    The rigid programme swings the bobs far past the path bound, and from there the bounded
    terminal problem's restoration can fail; the exact-target problem converges from it, and its
    optimum is a feasible start for the bounded one."""
    st = s.study
    exact, _ = ocp.solve(replace(s, study=replace(st, dispersions=(), terminal="hard")), rigid,
                         max_iter=STEPPING_MAX_ITER, lbfgs_history=ROBUST_LBFGS_HISTORY)
    return ocp.solve(replace(s, study=replace(st, dispersions=())), rigid, max_iter=STEPPING_MAX_ITER,
                     warm=exact if usable(exact) else None, lbfgs_history=ROBUST_LBFGS_HISTORY)[0]


def _outside(s: ocp.Problem, cert: ocp.Certificate) -> list[str]:
    """The members of a robust ensemble that the NLP does not carry and whose replay the
    certificate finds outside a bound, the largest excess first."""
    if s.active is None:
        return []
    out: list[str] = []
    for f in cert.violations:
        if f.member not in s.active and f.member != "all" and f.member not in out:
            out.append(f.member)
    return out


def grown(s: ocp.Problem, rigid: ocp.Solution, last: ocp.Solution, say=lambda m: None,
          near: bool = False) -> tuple[ocp.Solution, dict]:
    """The optimum of the ensemble ``s.active`` from ``last`` (the smaller ensemble's optimum).
    ``near``: ``last`` keeps the members added within :data:`NEAR_WITHIN` of every bound, and the
    ensemble's own solve starts from it (:data:`GROWN_MU_INIT`, no restoration phase); where that
    ends without a feasible iterate, or where not ``near``,
    first the elastic problem from ``last`` (every bound relaxed by a slack, their sum minimised:
    :func:`sloshgen.ocp.why_infeasible`), stopped at the first iterate that meets every bound of every
    member carried (:data:`ELASTIC_ENOUGH`): from ``last`` itself the solve can wander infeasible
    (500 iterations on a three-tank stage). Where the elastic problem converges with bounds still
    relaxed, no programme meets them all: a :class:`~sloshgen.errors.RunError` names them and by
    how much. Then the ensemble's own solve from that start, at most :data:`GROWN_MAX_ITER`
    iterations. Returns the optimum (or its best feasible iterate) and the elastic step's IPOPT
    statistics (``{"skipped": ...}`` where the solve from ``last`` needed none)."""
    st = s.study
    labels = [mb.label for mb in ocp.members_of(s)]
    n = len(labels)
    if near:
        sol, _ = ocp.solve(s, rigid, warm=last, max_iter=GROWN_MAX_ITER, lbfgs_history=GROWN_LBFGS_HISTORY,
                           mu_init=GROWN_MU_INIT, restoration=False, stall_iterations=GROWN_STALL_ITERATIONS)
        if usable(sol):
            return sol, {"skipped": "the ensemble's solve from the last optimum found a feasible iterate"}
        say(f"the ensemble of {n} from the last optimum found no feasible iterate: from the elastic problem's answer")
    el = ocp.why_infeasible(s, last, rigid, stop_below=ELASTIC_ENOUGH)
    found = el.stats.get("success", False) or "reached" in el.stats
    if found and el.violations:
        raise RunError(not_converged(st, None, f"ensemble of {n}", el.violations,
                                     because=spread_text(st, ocp.moment_spread(s, ocp.members_of(s), last.T), last.T)))
    start = el if found else last
    sol, _ = ocp.solve(s, rigid, warm=start, max_iter=GROWN_MAX_ITER, lbfgs_history=GROWN_LBFGS_HISTORY,
                       mu_init=GROWN_MU_INIT if found else None, stall_iterations=GROWN_STALL_ITERATIONS)
    if not usable(sol) and found:
        sol = relaxed_answer(s, el, rigid, n, say) or sol
    if not usable(sol):
        raise _failed(s, sol, f"ensemble of {n}", say)
    return sol, {k: el.stats.get(k) for k in ("return_status", "iter_count")}


def relaxed_answer(s: ocp.Problem, el: ocp.Solution, rigid: ocp.Solution, n: int,
                   say=lambda m: None) -> ocp.Solution | None:
    """Where the ensemble's solve found no feasible iterate from the elastic step's first answer
    (within :data:`ELASTIC_ENOUGH` of every bound): the elastic problem solved to convergence
    from there, as the round's programme if it meets every bound of the problem itself (a
    feasible solution, not proved optimal: far from the optimum, at the horizon the relaxation
    found, but an answer the certificate can judge). None where it does not. A three-tank stage's
    robust slew on 16 intervals: its ensemble of 5 found no feasible iterate in 200 iterations from
    the first answer (T = 29.94 s), nor from the converged one."""
    say(f"the ensemble of {n} found no feasible iterate from the elastic problem's answer: that problem "
        "solved to convergence instead")
    full = ocp.why_infeasible(s, el, rigid)
    own = full.stats.get("unrelaxed", {})
    if not full.stats.get("success", False) or own.get("violation", math.inf) >= ocp.nlp.FEASIBLE:
        return None
    stats = {"return_status": "the relaxed problem's answer: it moves no bound", "success": False,
             "iter_count": full.stats.get("iter_count"), "relaxed": {"return_status": full.stats.get("return_status")}}
    return replace(full, stats=stats, objective=own["cost"], constraint_violation=own["violation"], violations=())


def spread_text(st: Study, spread, T: float) -> str:
    """The members' steady moments as the refusal of a growing ensemble says them
    (:func:`sloshgen.ocp.diagnose.moment_spread`), where the rate their difference builds over
    the manoeuvre is beyond what the end conditions allow (the pointing rate bound, or any with
    an exact target); else nothing."""
    if spread is None:
        return ""
    rate = math.degrees(spread.rate)
    if st.terminal == "bounds" and rate <= 2 * st.pointing_rate_deg:
        return ""
    return (f"the steady moments of {ocp.diagnose_pair(spread.members)} differ by "
            f"{float(np.linalg.norm(spread.difference)):.3g} N m, "
            f"{rate:.3g} deg/s between them in the {T:.3g} s manoeuvre that one torque cannot trim for both")


def certified(s: ocp.Problem, opt: ocp.Solution, rigid: ocp.Solution, say=lambda m: None,
              cert: ocp.Certificate | None = None):
    """Certify ``opt`` (:func:`sloshgen.ocp.certify`) and, while a constraint is exceeded on the
    replay, make the NLP hold it and re-solve from the last optimum: a robust ensemble's members
    outside a bound that the NLP does not carry are added to it (:data:`MEMBERS_PER_ROUND` at a
    time, :func:`grown`); where every member it exceeds is carried, the mesh is refined where it
    is (:func:`sloshgen.ocp.refine`), at most :data:`MAX_REFINEMENTS` times. The optimum of a
    part of the ensemble that the certificate finds within every bound on all of it is the whole
    ensemble's: the members left out only add constraints it already meets. Returns the problem on
    the final mesh and ensemble, its optimum, its certificate and the history (one entry per solve).
    ``cert``: ``opt``'s certificate where the caller has it already."""
    if cert is None:
        say("certifying the optimum on a dense replay (DOP853)")
        cert = ocp.certify(s, opt)
    history = [_round(s, opt, cert)]
    refinements = 0
    while not cert.certified:
        outside = _outside(s, cert)
        worst = cert.violations[0]
        if outside:
            adding = outside[:MEMBERS_PER_ROUND]
            part = replace(s, active=(*(s.active or ()), *adding))
            say(f"certificate: {worst.text(s.study)}; the NLP's ensemble grows to {len(part.active or ())} of "
                f"{cert.members} vehicles (+ {', '.join(adding)}), re-solving")
            theirs = [f for f in cert.violations if f.member in adding]
            near = bool(theirs) and all(not f.equality and f.usage <= NEAR_WITHIN for f in theirs)
            sol, elastic = grown(part, rigid, opt, say, near=near)
            s, opt = part, sol
            cert = ocp.certify(s, opt)
            history.append(dict(_round(s, opt, cert), elastic=elastic))
            continue
        if s.study.transcription != "shooting" or refinements >= MAX_REFINEMENTS:
            break
        factors = ocp.refine(s, opt, cert)
        if factors is None:  # every interval at its finest: the transcription can do no better
            break
        refinements += 1
        n_grown = sum(a != b for a, b in zip(factors, s.study.refinement or (1,) * s.study.intervals))
        say(f"certificate: {worst.text(s.study)}; refinement {refinements}: {n_grown} intervals refined, "
            "re-solving")
        finer = ocp.refined(s, factors)
        if s.study.robust:
            # the last optimum is a near-feasible start on the finer mesh: IPOPT's monotone barrier
            # from a small mu keeps the iterates near it, where its adaptive one (and 6 L-BFGS pairs)
            # wandered: the built-in ensemble's refined mesh in 22 iterations (4.9 s) against 46
            # (7.4 s) at the same T; the three-tank stage's 60 reached a feasible T = 15.706 s
            # against 29.95 s, and its refined mesh took 108 s against 154 s to the same optimum
            # with the growth rounds' stall window, and a stalled re-solve taken as it is: the
            # three-tank stage's refined mesh stalled at T = 15.7054 s in 53 iterations (19 s),
            # where 60 iterations without the window and a restart from their end for 80 more
            # (47 s) reached 15.7030 s: 0.016 % of the horizon for 28 s
            new, _ = ocp.solve(finer, rigid, warm=opt, max_iter=GROWN_MAX_ITER, mu_init=GROWN_MU_INIT,
                               lbfgs_history=GROWN_LBFGS_HISTORY, stall_iterations=GROWN_STALL_ITERATIONS)
        else:
            new, _ = ocp.solve(finer, rigid, warm=opt)
        refound: dict | None = None  # the elastic step's statistics, when the re-solve needed it
        if usable(new) and not new.stats.get("success") and "stalled" not in new.stats and s.study.robust:
            # stopped at the iteration limit at a feasible iterate, possibly far from the optimum
            # (the three-tank stage's first feasible one on its finer mesh had T = 26.5 s, against
            # 15.7 s on the coarse mesh): on from it with the monotone barrier from a small mu, which
            # keeps the iterates feasible
            say("the refined mesh's re-solve stopped at a feasible iterate: on from it")
            more, _ = ocp.solve(finer, rigid, warm=new, max_iter=GROWN_MAX_ITER, lbfgs_history=GROWN_LBFGS_HISTORY,
                                mu_init=GROWN_MU_INIT)
            if usable(more) and more.objective < new.objective:
                new = more
        if not usable(new) and s.study.robust:
            # the last optimum exceeds on the finer mesh the bounds it met on the coarse one: from it
            # the ensemble's solve found no feasible iterate in 200 iterations on the three-tank
            # stage (581 s), so a growth round's start instead, the elastic answer
            say("the refined mesh's re-solve did not converge from the last optimum: it starts from the "
                "elastic problem's answer instead")
            try:
                new, refound = grown(finer, rigid, opt, say)
            except RunError as exc:
                history.append({"substeps": list(finer.study.interval_substeps), "certified": None,
                                "kept": f"the previous mesh's optimum (this re-solve failed: {exc})"})
                break
        if not usable(new):
            history.append({"substeps": list(finer.study.interval_substeps), "ipopt": new.stats, "solve_s": new.solve_s,
                            "certified": None, "kept": "the previous mesh's optimum (this re-solve failed)"})
            break
        s, opt = finer, new
        cert = ocp.certify(s, opt)
        history.append(_round(s, opt, cert) if refound is None else dict(_round(s, opt, cert), elastic=refound))
    return s, opt, cert, history


def _round(s: ocp.Problem, opt: ocp.Solution, cert: ocp.Certificate) -> dict:
    bad = cert.violations
    return {"substeps": list(s.study.interval_substeps), "members": list(opt.member_labels), "T_s": opt.T,
            "ipopt": opt.stats, "solve_s": opt.solve_s, "certified": cert.certified,
            "worst": bad[0].text(s.study) if bad else None}


def dispersed_check(s: ocp.Problem, sol: ocp.Solution, runs: int, seed: int = 0, threads: int = 2,
                    say=lambda msg: None) -> dict:
    """Fly ``sol``'s programme on ``runs`` vehicles drawn from the study's dispersions (the Monte
    Carlo engine, DOP853 at rtol 1e-11) and measure each at the end of the manoeuvre against the
    study's terminal bounds: the fraction within all of them, and percentiles of each measure."""
    st = s.study
    name, raw = ocp.replay_table(s, sol, "dop853")
    dstudy = MonteCarloStudy(name, {}, st.dispersions, (), runs)
    lib, digest = engine_library(s.vehicle, dstudy, raw, say=say)
    b = integrate_batch(Job(s.vehicle, raw, dstudy, seed, digest, threads), list(range(runs)), lib)
    if b.xs is None or len(b.live) < runs or np.any(b.status):
        failed = runs - (0 if b.status is None else int(np.sum(np.asarray(b.status) == 0)))
        raise RunError(f"study.{st.name}: {failed} of {runs} dispersed replays failed")
    sc = b.worker.base
    t = np.linspace(0.0, sc.duration, b.xs.shape[1])
    end = st.start + sol.T
    i_end = int(np.argmin(np.abs(t - end)))
    f = ocp.terminal_measures(s, b.worker.functions.shape)
    vals = np.array([np.array(f(b.xs[i, i_end], t[i_end], b.thetas[i])).ravel() for i in range(runs)])
    bounds = [st.pointing_deg, st.pointing_rate_deg] + [st.slosh_deg, st.slosh_rate_deg] * len(s.vehicle.tanks)
    names = [key for key, _, _ in check_measures([tk.name for tk in s.vehicle.tanks])]
    ok = np.all(vals <= np.array(bounds) * (1 + 1e-9), axis=1)
    return {"runs": runs, "seed": seed, "within_all_bounds": float(np.mean(ok)),
            "end_time_s": float(t[i_end]),
            "measures": {n: {"bound": bd, "p50": float(np.percentile(vals[:, j], 50)),
                             "p95": float(np.percentile(vals[:, j], 95)), "max": float(np.max(vals[:, j])),
                             "within": float(np.mean(vals[:, j] <= bd * (1 + 1e-9)))}
                         for j, (n, bd) in enumerate(zip(names, bounds))},
            "values": vals}


def summary(s, opt, comps, replays, kernel, wall, robust=None, certificate=None) -> dict:
    """``solution.json``'s content: the optimum (optimal or only feasible), IPOPT's statistics,
    its certificate with the mesh refinement history, replays, comparisons, and for a robust study
    its ensemble and the dispersed check of the robust and nominal programmes."""
    st = s.study
    extra: dict[str, Any] = {}
    warnings = []
    if optimality(opt) == "feasible":
        which = ("its best feasible iterate (iteration "
                 f"{opt.stats['feasible_iterate']})" if "feasible_iterate" in opt.stats else "its last iterate")
        why = (f"its best feasible cost changed by less than {opt.stats['stalled']['rtol']:g} over "
               f"{opt.stats['stalled']['iterations']} iterations" if "stalled" in opt.stats
               else opt.stats.get("return_status"))
        warnings.append(f"IPOPT stopped ({why}); {which} meets every constraint "
                        f"(violation {opt.constraint_violation:.1e}): a feasible solution, not proved optimal")
    passes = {}
    if certificate is not None:
        cert, history = certificate
        extra["certificate"] = dict(cert.to_json(), refinements=history)
        passes = {"passes": len(history),
                  "iterations_in_all": sum(int(h["ipopt"].get("iter_count", 0)) for h in history),
                  "solve_s_in_all": sum(float(h.get("solve_s", 0.0)) for h in history)}
        for i, h in enumerate(history[:-1]):
            if not h["ipopt"].get("success", False):
                warnings.append(f"pass {i + 1} of {len(history)} stopped ({h['ipopt'].get('return_status')}) at a "
                                "feasible iterate; the next pass started from it")
        if not cert.certified:
            warnings.append("not certified: on the replay " + "; ".join(f.text(st) for f in cert.violations[:3]))
    if robust is not None:
        extra["robust"] = {"members": robust["members"], "in_the_nlp": robust["in_the_nlp"],
                           "ensemble_sigma": st.ensemble_sigma,
                           "bounds": {"pointing_deg": st.pointing_deg, "pointing_rate_deg_s": st.pointing_rate_deg,
                                      "slosh_deg": st.slosh_deg, "slosh_rate_deg_s": st.slosh_rate_deg},
                           "check": {k: {a: b for a, b in c.items() if a != "values"}
                                     for k, c in robust.get("check", {}).items()}}
    rates = control_rates(st, opt)
    coast = coast_report(s, replays["optimum"].metrics)
    return {
        "study": st.name, "description": st.description, "vehicle": s.vehicle.name,
        "kernel": kernel, "transcription": transcription_text(st), "hessian": st.hessian,
        "free_time": st.free_time,
        "control": {"kind": st.control, "components": control_names(st), "bound": list(st.control_bounds),
                    "rate_bound": None if st.control_rate_bounds is None else list(st.control_rate_bounds),
                    "unit": "N m" if st.control == "torque" else "deg"},
        "target": {"axis": list(st.rotation[0]), "angle_deg": float(np.degrees(st.rotation[1])),
                   "quaternion": list(st.target)},
        "optimum": {"T_s": opt.T, "objective": opt.objective, "optimality": optimality(opt), **passes,
                    "ipopt": opt.stats,
                    "solve_s": opt.solve_s, "max_constraint_violation": opt.constraint_violation,
                    "evaluations": opt.timings,
                    "controls": ocp.physical_controls(st, opt.w).tolist()},
        "replay": {"dop853": replays["optimum"].metrics, "rk4": replays["optimum (rk4)"].metrics},
        "comparisons": {label: {"T_s": sol.T, "ipopt": sol.stats,
                                "replay_on_slosh_model": replays[label].metrics}
                        for label, sol in comps.items()},
        "path": {"slosh_max_deg": st.slosh_max_deg, "max_control_rate": np.max(rates, axis=0).tolist(),
                 "max_deflection_deg_during": {tk.name: replays["optimum"].metrics[
                     f"max_deflection_deg_during_{tk.name}"] for tk in s.vehicle.tanks}},
        "coast": coast,
        "warnings": warnings + coast["warnings"],
        **extra,
        "wall_s": round(wall, 2),
    }


#: Above this body rate [deg/s] over the coast after T the optimum is not at rest for good.
REST_RATE_DEG_S = 0.05


def coast_report(s, m: dict) -> dict:
    """The state over the replay's coast after the manoeuvre (``coast_after`` seconds): the largest
    body rate and slosh, and a warning when the optimum is at rest at T only (what keeps turning
    it: a moment the flight condition leaves, e.g. a settling force off the centre of mass)."""
    st = s.study
    out = {"after_s": st.coast_after, "max_rate_deg_s": m["max_rate_deg_s_after"],
           "max_deflection_deg": {tk.name: m[f"max_deflection_deg_after_{tk.name}"] for tk in s.vehicle.tanks},
           "warnings": []}
    if st.coast_after > 0 and m["max_rate_deg_s_after"] > max(REST_RATE_DEG_S, 10 * m["rate_deg_s_at_end"]):
        worst = max(out["max_deflection_deg"], key=out["max_deflection_deg"].get)
        out["warnings"].append(
            f"the optimum is at rest at T only: over the {st.coast_after:g} s coast after it the body turns at up "
            f"to {m['max_rate_deg_s_after']:.3g} deg/s and {worst} sloshes to "
            f"{out['max_deflection_deg'][worst]:.3g} deg (a moment the flight condition leaves: the settling "
            "force's line off the centre of mass, gravity?)")
    out["warnings"] += slosh_growth(s, out["max_deflection_deg"])
    return out


def slosh_growth(s, after: dict) -> list[str]:
    """A warning per tank whose slosh over the coast grows past twice what the end conditions allow
    at T (the box of ``slosh_deg``, up to sqrt 2 times it on the angle for "hard"): a bob within
    its boxes at T swings freely with the amplitude sqrt(theta^2 + (theta-dot / omega)^2), so a
    slow pendulum (small omega = 2 pi / period) turns a small ``slosh_rate_deg`` into a large swing.
    The rate that keeps the swing within the deflection's box is slosh_deg * omega."""
    st = s.study
    if st.terminal not in ("hard", "bounds") or st.coast_after <= 0:
        return []
    box = st.slosh_deg * (math.sqrt(2.0) if st.terminal == "hard" else 1.0)
    periods = dict(zip([tk.name for tk in s.vehicle.tanks], ocp.rigid.slosh_periods(s)))
    out = []
    for name, d in after.items():
        if d > 2 * box:
            w = 2 * math.pi / periods[name] if math.isfinite(periods[name]) else 0.0
            hint = (f"; at its {w:.3g} rad/s a rate of {st.slosh_rate_deg:g} deg/s is a swing of "
                    f"{st.slosh_rate_deg / w:.3g} deg: study.{st.name}.slosh_rate_deg <= "
                    f"{st.slosh_deg * w:.2g} keeps it within the end's box" if w > 0 else "")
            out.append(f"tank {name} sloshes to {d:.3g} deg over the {st.coast_after:g} s coast, more than twice the "
                       f"{box:.3g} deg the end conditions allow at T{hint}")
    return out


def control_names(st: Study) -> list[str]:
    """The control's components as the summary and the plots name them."""
    if st.control == "gimbal":
        return ["gimbal pitch"]
    return [f"T_e,{'xyz'[a]}" for a in st.control_axes]


def control_rates(st: Study, sol: ocp.Solution) -> np.ndarray:
    """|:func:`control_jumps`|: what the rate bound holds on."""
    return np.abs(ocp.control_jumps(st, sol))


def transcription_text(st: Study) -> str:
    """The transcription in words, as ``solution.json`` and the terminal state it."""
    if st.transcription == "radau":
        return (f"Radau IIA collocation of degree {st.degree}, {st.intervals} intervals, controls held "
                "per interval, warm-started from the multiple-shooting optimum")
    # the mesh the optimum was solved on: the certificate's refinement, uniform or not, included
    steps = sorted(set(st.interval_substeps))
    per = f"{steps[0]}" if len(steps) == 1 else f"{steps[0]}..{steps[-1]}"
    refined = (" (refined where the certificate found a bound exceeded)"
               if any(f != 1 for f in st.refinement or ()) else "")
    return f"multiple shooting, {st.intervals} intervals x {per} RK4 steps{refined}, controls held per interval"


def check_measures(tanks: list[str]) -> list[tuple[str, str, str]]:
    """The measures of :func:`dispersed_check`, in the order of ``ocp.terminal_measures``: per
    measure its key in solution.json, its words in the summary and its unit."""
    out = [("attitude_error_deg", "attitude error", "deg"), ("rate_deg_s", "rate", "deg/s")]
    for t in tanks:
        out += [(f"deflection_deg_{t}", f"{t} deflection", "deg"),
                (f"deflection_rate_deg_s_{t}", f"{t} deflection rate", "deg/s")]
    return out


def summary_text(sm: dict) -> str:
    """The study's summary as the terminal shows it."""
    o = sm["optimum"]
    lines = [f"study {sm['study']}: {sm['description']}",
             f"  {sm['transcription']}; kernel {sm['kernel']}, {sm['hessian']} Hessian",
             f"  IPOPT {o['ipopt'].get('return_status')} in {o['ipopt'].get('iter_count')} iterations, "
             f"{o['solve_s']:.2f} s; T = {o['T_s']:.4f} s, objective {o['objective']:.6g}, "
             f"max constraint violation {o['max_constraint_violation']:.1e}",
             "  replay: largest state difference at the nodes (relative to each state's scale) "
             f"{sm['replay']['dop853'].get('max_node_difference', float('nan')):.1e} "
             f"(DOP853), {sm['replay']['rk4'].get('max_node_difference', float('nan')):.1e} (RK4, "
             + ("same step)" if len(set(sm.get("certificate", {}).get("refinements", [{"substeps": [0]}])[-1]
                                        ["substeps"])) == 1 else "the finest step)")]
    if o.get("optimality") == "feasible":
        lines[2] += " (feasible, not proved optimal)"
    elif o.get("optimality") == "acceptable":
        lines[2] += " (optimal to IPOPT's acceptable level)"
    if o.get("passes", 1) > 1:
        lines[2] += (f"; the last of {o['passes']} passes ({o['iterations_in_all']} iterations, "
                     f"{o['solve_s_in_all']:.2f} s of IPOPT in all)")
    cert = sm.get("certificate")
    if cert is not None:
        lines.append("  " + certificate_text(cert))
    if "shooting optimum" in sm["comparisons"]:
        T_ms = sm["comparisons"]["shooting optimum"]["T_s"]
        lines.append(f"  against multiple shooting: T = {T_ms:.6f} s; collocation - shooting "
                     f"{o['T_s'] - T_ms:+.2e} s, the two transcriptions' difference")
    rows = [(optimum_label(sm.get("robust") is not None), sm["replay"]["dop853"])]
    rows += [(label, c["replay_on_slosh_model"]) for label, c in sm["comparisons"].items()]
    tanks = [k[len("deflection_deg_at_end_"):] for k in rows[0][1] if k.startswith("deflection_deg_at_end_")]
    w = max(26, *(len(label) for label, _ in rows))
    # a robust study's replays here are each programme on the nominal vehicle; the certificate's
    # line above is over every member, so its path usage can exceed what the path line shows
    rb = sm.get("robust")
    nominal = " (nominal vehicle)" if rb is not None else ""
    head = "  on the nominal vehicle:" if rb is not None else "  on the slosh model:"
    lines.append(f"{head:<33}" + " " * (w - 26) + "attitude err [deg]  rate [deg/s]  "
                 + "  ".join(f"{t} slosh at end / after [deg]" for t in tanks))
    for label, m in rows:
        lines.append(f"    {label:<{w}} {m['attitude_error_deg_at_end']:>12.2e}  {m['rate_deg_s_at_end']:>12.2e}  "
                     + "  ".join(f"{m['deflection_deg_at_end_' + t]:>14.3g} / "
                                 f"{m['max_deflection_deg_after_' + t]:<10.3g}" for t in tanks))
    pa = sm["path"]
    lines.append(f"  path{nominal}: largest deflection during the manoeuvre "
                 + ", ".join(f"{t} {pa['max_deflection_deg_during'][t]:.3g}" for t in tanks)
                 + f" deg (bound {pa['slosh_max_deg']:g}); largest control rate "
                 + ", ".join(f"{n} {r:.4g}" for n, r in zip(sm["control"]["components"], pa["max_control_rate"]))
                 + f" {sm['control']['unit']}/s (bound {_listed(sm['control']['rate_bound'])})")
    if rb is not None:
        n, k = len(rb["members"]), len(rb["in_the_nlp"])
        rest = ("all in the NLP" if k == n else f"{k} in the NLP, " + (
            f"the other {n - k} within every bound on the certificate's replay" if sm["certificate"]["certified"]
            else "not certified"))
        lines.append(f"  robust over {n} vehicles ({rest}); "
                     f"T = {o['T_s']:.4f} s against the nominal "
                     f"optimum's {sm['comparisons']['nominal optimum']['T_s']:.4f} s")
        said = {key: (words, unit) for key, words, unit in check_measures(tanks)}
        for label, c in rb["check"].items():
            worst = ", ".join(f"{said[k][0]} p95 {v['p95']:.3g} {said[k][1]} (<= {v['bound']:g})"
                              for k, v in c["measures"].items())
            lines.append(f"    {label} programme on {c['runs']} dispersed vehicles: "
                         f"{100 * c['within_all_bounds']:.1f} % within every bound; {worst}")
    co = sm["coast"]
    if co["after_s"] > 0:
        lines.append(f"  coast: over the {co['after_s']:g} s after T the body turns at up to "
                     f"{co['max_rate_deg_s']:.3g} deg/s; slosh up to "
                     + ", ".join(f"{t} {d:.3g}" for t, d in co["max_deflection_deg"].items())
                     + " deg (the study's bounds hold at T, not over the coast)")
    lines += [f"  warning: {w}" for w in sm["warnings"]]
    return "\n".join(ln.rstrip() for ln in lines)  # the table's padded columns end in blanks


def optimum_label(robust: bool) -> str:
    """The optimum's name in the summary's table and the plots' legends: a robust study's beside
    its nominal optimum (slosh-aware too) says which it is."""
    return "robust optimum (slosh-aware)" if robust else "optimum (slosh-aware)"


def certificate_text(cert: dict) -> str:
    """The certificate in one line: its verdict, the largest use of the path and terminal bounds on
    the replay, and the refinements it took."""
    use = {w: max((f["usage"] for f in cert["findings"] if f["where"] == w and f["allowed"] > 1), default=None)
           for w in ("rate", "path", "terminal")}
    eq = max((f["usage"] for f in cert["findings"] if f["allowed"] < 1), default=None)
    parts = [f"{w} bounds used up to {u:.4g}" for w, u in use.items() if u is not None]
    if eq is not None:
        parts.append(f"end conditions within {eq:.2g} of their pointing bounds")
    hist = cert["refinements"]  # one entry per solve: a growth round of the ensemble or a finer mesh
    n = sum(a["substeps"] != b["substeps"] for a, b in zip(hist, hist[1:]))
    rounds = sum(a["substeps"] == b["substeps"] for a, b in zip(hist, hist[1:]))
    sub = hist[-1]["substeps"]
    mesh = (f"; {rounds} growth round{'s' if rounds != 1 else ''} of the ensemble" if rounds else "") + (
        f"; {n} refinement{'s' if n != 1 else ''} (RK4 substeps per interval {min(sub)}..{max(sub)})" if n else "")
    # the verdict's tolerance said with it: a path bound "used up to 1.002" is within it, not over
    tol = f"tolerance {100 * cert['tolerance']:g} % of each bound"
    verdict = f"certified ({tol})" if cert["certified"] else f"NOT certified ({tol} asked)"
    members = f", {cert['members']} members" if cert["members"] > 1 else ""
    return (f"certificate ({cert['integrator']}, {cert['points_per_interval']} points per interval{members}): "
            f"{verdict}; " + ", ".join(parts) + mesh)


def _listed(v) -> str:
    if v is None:
        return "none"
    return ", ".join(f"{a:g}" for a in v)


def write_npz(path, res: StudyResult) -> None:
    """``solution.npz``: nodes, controls and every replayed trajectory."""
    arrays: dict[str, Any] = {"T": res.optimum.T, "t_nodes": res.optimum.t_nodes, "x_nodes": res.optimum.x,
              "controls": ocp.physical_controls(res.setup.study, res.optimum.w)}
    for label, rp in res.replays.items():
        key = label.replace(" ", "_").replace("(", "").replace(")", "")
        arrays[f"replay_{key}_t"] = rp.run.trajectory.t
        arrays[f"replay_{key}_x"] = rp.run.trajectory.x
    for label, sol in res.comparisons.items():
        arrays[f"{label.replace(' ', '_')}_controls"] = ocp.physical_controls(res.setup.study, sol.w)
    for label, vals in res.robust_values.items():  # columns: the measures of solution.json's check
        arrays[f"dispersed_{label}_measures"] = vals
    if res.optimum.members is not None:
        arrays["x_nodes_members"] = res.optimum.members
    np.savez_compressed(path, **arrays)


def plot_study(out, res: StudyResult) -> list[str]:
    """``controls.png``, ``attitude.png``, ``slosh.png`` (and ``dispersed.png`` for a robust
    study) into ``out``; the file names."""
    plt = pyplot()

    def job(name, draw):
        def run():
            fig = draw(plt, res)
            fig.tight_layout()
            save(fig, out / f"{name}.png", dpi=110)
        return run

    figures = (("controls", _plot_controls), ("attitude", _plot_attitude), ("slosh", _plot_slosh))
    draw_all([job(name, draw) for name, draw in figures])
    made = [f"{name}.png" for name, _ in figures]
    check = res.summary.get("robust", {}).get("check")
    if check:
        made.append(plot_dispersed(out, res, plt))
    return made


def _plot_controls(plt, res: StudyResult):
    st = res.setup.study
    names = control_names(st)
    unit = "N m" if st.control == "torque" else "deg"
    series = [(optimum_label(st.robust), res.optimum)] + list(res.comparisons.items())
    nc = len(names)
    fig, axc = plt.subplots(2, nc, figsize=(8 if nc == 1 else 4.2 * nc, 5.5), sharex=True, squeeze=False)
    for label, sol in series:
        tt = st.start + np.linspace(0, sol.T, st.intervals + 1)
        c = ocp.physical_controls(st, sol.w)
        jumps = ocp.control_jumps(st, sol)  # the rate bound holds between intervals and from and to rest
        for j in range(nc):
            axc[0, j].step(tt, np.append(c[:, j], c[-1, j]), where="post", label=label)
            axc[1, j].plot(tt, jumps[:, j], ".-", label=label)
    rates = st.control_rate_bounds
    for j, name in enumerate(names):
        for a, lim in ((axc[0, j], st.control_bounds[j]), (axc[1, j], None if rates is None else rates[j])):
            if lim is not None:
                for sgn in (-1, 1):
                    a.axhline(sgn * lim, color="k", lw=0.6, ls=":")
        axc[0, j].set_ylabel(f"{name} [{unit}]")
        axc[1, j].set_ylabel(f"jump / interval [{unit}/s]")
        axc[1, j].set_xlabel("t [s]")
    title = f"study {st.name}: control programmes and their rates (dotted: bounds)"
    if nc == 1:
        axc[0, 0].set_title(title)
    else:
        fig.suptitle(title)
    axc[0, 0].legend(fontsize=8)
    return fig


def _plot_attitude(plt, res: StudyResult):
    st = res.setup.study
    pitch = st.control_axes == (1,)
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for label in ["optimum"] + list(res.comparisons):
        d = res.replays[label].derived
        t = d.get("t")
        name = optimum_label(st.robust) if label == "optimum" else label
        if pitch:
            ax[0].plot(t, d.get("pitch"), label=name)
            ax[1].plot(t, d.get("omega_body[1]"), label=name)
        else:  # the rotation from the start, which 3-2-1 angles would wrap past 90 deg of pitch
            R = np.einsum("ji,njk->nik", d.C[0], d.C)
            cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
            ax[0].plot(t, np.degrees(np.arccos(cos)), label=name)
            ax[1].plot(t, np.linalg.norm([d.get(f"omega_body[{k}]") for k in range(3)], axis=0), label=name)
    ax[0].axhline(np.degrees(st.rotation[1]) if not pitch else st.angle_deg, color="k", lw=0.6, ls=":")
    ax[0].set_ylabel("pitch [deg]" if pitch else "rotation from the start [deg]")
    ax[1].set_ylabel("pitch rate [deg/s]" if pitch else "|body rate| [deg/s]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"study {st.name}: programmes replayed on the slosh model (DOP853)")
    return fig


def _plot_slosh(plt, res: StudyResult):
    st = res.setup.study
    tanks = [tk.name for tk in res.setup.vehicle.tanks]
    fig, axs = plt.subplots(len(tanks), 1, figsize=(8, 3 * len(tanks)), sharex=True, squeeze=False)
    for i, tk in enumerate(tanks):
        for label in ["optimum"] + list(res.comparisons):
            d = res.replays[label].derived
            name = optimum_label(st.robust) if label == "optimum" else label
            axs[i, 0].semilogy(d.get("t"), np.maximum(d.get(f"deflection_{tk}"), 1e-6), label=name)
        if st.terminal in ("hard", "bounds"):
            axs[i, 0].axhline(st.slosh_deg, color="k", lw=0.6, ls=":")
        axs[i, 0].axhline(st.slosh_max_deg, color="r", lw=0.6, ls="--")
        axs[i, 0].axvline(st.start + res.optimum.T, color="grey", lw=0.6)
        axs[i, 0].set_ylabel(f"{tk} deflection [deg]")
    axs[-1, 0].set_xlabel("t [s]")
    axs[0, 0].legend(fontsize=8)
    axs[0, 0].set_title(f"study {st.name}: slosh during and after the manoeuvre "
                        "(dashed: path bound, dotted: terminal)")
    return fig


def plot_dispersed(out, res: StudyResult, plt) -> str:
    """``dispersed.png``: each terminal measure of the robust and the nominal programme over the
    dispersed vehicles (sorted, as a fraction of its bound)."""
    check = res.summary["robust"]["check"]
    names = list(next(iter(check.values()))["measures"])
    fig, axs = plt.subplots(1, len(names), figsize=(2.2 * len(names), 3.4), sharey=True)
    for j, n in enumerate(names):
        for label, c in res.robust_values.items():
            bound = check[label]["measures"][n]["bound"]
            axs[j].plot(np.sort(c[:, j]) / bound, np.linspace(0, 1, c.shape[0]), label=label)
        axs[j].axvline(1.0, color="k", lw=0.6, ls=":")
        axs[j].set_xlabel(n.replace("_deg_s", " [deg/s]").replace("_deg", " [deg]").replace("_", " ")
                          + "\n/ bound", fontsize=7)
    axs[0].set_ylabel("fraction of runs")
    axs[0].legend(fontsize=7)
    fig.suptitle(f"study {res.setup.study.name}: terminal measures on the dispersed vehicles")
    fig.tight_layout()
    save(fig, out / "dispersed.png", dpi=110)
    return "dispersed.png"
