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
from .constraints import end_conditions, slosh_path
from .nlp import Solution
from .problem import Problem, ensemble, nominal_member
from .rigid import solve_rigid
from .shooting import Shooting, initial_guess_from, interval_function, state_scale


def solve(s: Problem, rigid: Solution | None = None, max_iter: int = 3000,
          warm: Solution | None = None) -> tuple[Solution, Solution]:
    """The slosh-aware optimum (warm-started from the rigid one, which is returned too, or from
    ``warm``); a robust study solves for its whole :func:`~sloshgen.ocp.problem.ensemble` at once.
    A collocation study should be given the shooting optimum as ``warm`` (what
    :func:`sloshgen.optimize.run` does): from the rigid programme its free states start far outside
    the path bound."""
    st = s.study
    rigid = rigid or solve_rigid(s)
    Phi = interval_function(s)
    start = warm or rigid
    T0 = start.T
    members = ensemble(s) if st.robust else [nominal_member(s)]
    warm_x = np.array([initial_guess_from(s, Phi, start.w, T0, mb) for mb in members])
    terminal, soft = end_conditions(s)
    tr: nlp.Transcription = Shooting(Phi, st.substeps)
    free = None
    if st.transcription == "radau":
        radau = collocation.transcription(s)
        free = np.array([collocation.collocation_guess(s, Phi, wx, start.w, T0, mb, radau.tau)
                         for wx, mb in zip(warm_x, members)])
        tr = radau
    return nlp.solve(st, tr, members, nlp.Conditions(terminal, soft, slosh_path(s)), T0, state_scale(s.model, warm_x),
                     nlp.Start(warm_x, start.w, T0, free),
                     nlp.Options(st.hessian == "exact", s.kernel == "sx", max_iter)), rigid
