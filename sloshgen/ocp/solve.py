"""The slosh-aware optimum of a study: the problem (:mod:`~sloshgen.ocp.problem`), its constraints
(:mod:`~sloshgen.ocp.constraints`) and the study's transcription (:mod:`~sloshgen.ocp.shooting`
or :mod:`~sloshgen.ocp.collocation`) assembled into one NLP (:mod:`~sloshgen.ocp.nlp`).

Scaling: every node state is ``x = s * z`` with ``s`` the largest magnitude of that component along
the warm start (at least its natural scale: 1 for quaternions and rates, 1 m or 1 m/s for
position and velocity), controls are normalised by their bounds, time by the warm start's.
Warm start: the rigid-body optimum (:mod:`~sloshgen.ocp.rigid`) or a given solution, replayed on
the slosh model node by node (and, for collocation, at its points) by the shooting interval.
"""

from __future__ import annotations

import numpy as np

from . import collocation, nlp
from .constraints import study_constraints, terminal_cost
from .nlp import Solution
from .problem import Problem, members_of
from .rigid import gentle_start, solve_rigid
from .shooting import Shooting, initial_guess_from, interval_function, interval_functions, state_scale


def solve(s: Problem, rigid: Solution | None = None, max_iter: int = 3000,
          warm: Solution | None = None, elastic: bool = False,
          lbfgs_history: int = nlp.LBFGS_HISTORY, stop_below: float | None = None,
          mu_init: float | None = None, restoration: bool = True,
          stall_iterations: int = 0) -> tuple[Solution, Solution]:
    """The slosh-aware optimum (warm-started from ``warm``, else from a rigid-body programme slow
    against the slosh, :func:`~sloshgen.ocp.rigid.gentle_start`; the rigid optimum is returned too);
    a robust study solves for its whole :func:`~sloshgen.ocp.problem.ensemble` at once.
    A collocation study should be given the shooting optimum as ``warm`` (what
    :func:`sloshgen.optimize.run` does): from the rigid programme its free states start far outside
    the path bound. ``elastic``: the elastic problem instead (:attr:`sloshgen.ocp.nlp.Options.elastic`),
    whose :attr:`~sloshgen.ocp.nlp.Solution.violations` name the bounds that keep the study from a
    solution (:func:`why_infeasible`). ``lbfgs_history``: the correction pairs of IPOPT's L-BFGS.
    ``stop_below``: stop at the first iterate meeting every constraint at that cost or lower
    (:attr:`~sloshgen.ocp.nlp.Options.stop_below`). ``mu_init``: IPOPT's monotone barrier from
    that parameter (:func:`~sloshgen.ocp.nlp.ipopt_options`). ``restoration=False``: the solve
    stops where IPOPT would enter its restoration phase (:attr:`~sloshgen.ocp.nlp.Options.restoration`).
    ``stall_iterations``: the window of the stall test (0: :data:`~sloshgen.ocp.nlp.STALL_ITERATIONS`)."""
    st = s.study
    rigid = rigid or solve_rigid(s)
    Phi = interval_function(s)
    Phis = interval_functions(s)  # per interval: a refined mesh's own substeps (the certificate's)
    start = warm or gentle_start(s, rigid)
    T0 = start.T
    members = members_of(s)
    warm_x = np.array([initial_guess_from(s, Phis, start.w, T0, mb) for mb in members])
    tr: nlp.Transcription = Shooting(tuple(Phis), st.interval_substeps)
    free = None
    if st.transcription == "radau":
        radau = collocation.transcription(s)
        free = np.array([collocation.collocation_guess(s, Phi, wx, start.w, T0, mb, radau.tau)
                         for wx, mb in zip(warm_x, members)])
        tr = radau
    cond = nlp.Conditions(tuple(study_constraints(s)), terminal_cost(s))
    return nlp.solve(st, tr, members, cond, T0, state_scale(s.model, warm_x), nlp.Start(warm_x, start.w, T0, free),
                     nlp.Options(st.hessian == "exact", s.kernel == "sx", max_iter, elastic, lbfgs_history,
                                 stop_below, mu_init, restoration, stall_iterations)), rigid


def why_infeasible(s: Problem, failed: Solution | None, rigid: Solution | None = None,
                   stop_below: float | None = None) -> Solution:
    """After a failed solve (``failed``), the elastic problem from its last iterate (None: from the
    study's own warm start, for an iterate that diverged): the bounds (path, rate, terminal,
    horizon) that must move for the study to have a solution, by name, with the factor each needs.
    Its ``stats`` say whether that problem itself was solved. ``stop_below``: stop at the first
    iterate meeting every bound whose slacks sum to at most that (a start, not the smallest
    relaxation; its ``stats`` then hold ``reached``)."""
    return solve(s, rigid, max_iter=500, warm=failed, elastic=True, stop_below=stop_below)[0]
