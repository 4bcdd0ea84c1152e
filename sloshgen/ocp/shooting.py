"""Direct multiple shooting: each of ``intervals`` control intervals integrates the model with
``substeps`` classical RK4 steps, the scheme of ``sloshgen simulate``'s rk4 and the C driver, so a
solution is replayed exactly by those and, to RK4 accuracy, by DOP853. The node states stay on
the model's trajectory, so the rigid programme is a good start.

The interval Phi(t0, h, x, w, theta) -> (x_f, inner) comes in the problem's kernel form: for
``compiled`` generated C with its Jacobian (:mod:`sloshgen.ocp.interval`), else an MX function
of RK4 steps on the ODE in that form (:func:`rk4_interval`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.mission.studies import Study
from sloshgen.rk4 import rk4_step

from . import interval
from .problem import Member, Problem, control_inputs, control_key, model_rhs, nominal_member


def rk4_interval(s: Problem, ode_call) -> ca.Function:
    """Phi(t0, h, x, w, theta): ``substeps`` RK4 steps of size h over one control interval."""
    m = s.model
    nx = m.layout_x.size
    ctrl = control_inputs(s)
    t0, h = ca.MX.sym("t0"), ca.MX.sym("h")
    X = ca.MX.sym("x", nx)
    W = ca.MX.sym("w", len(s.study.control_axes))
    TH = ca.MX.sym("theta", s.functions.theta.size)

    def F(t, x):
        return model_rhs(s, ctrl, ode_call, t, x, W, TH)

    x = X
    mids = []
    for j in range(s.study.substeps):
        x = rk4_step(F, t0 + j * h, x, h)
        mids.append(x)
    # the states at the inner substeps too: the path bound holds at every RK4 step, not only at
    # the nodes, which halves the gaps a swing could peak in (2 substeps)
    inner = ca.horzcat(*mids[:-1]) if len(mids) > 1 else ca.MX.zeros(nx, 0)
    return ca.Function("Phi", [t0, h, X, W, TH], [x, inner], ["t0", "h", "x", "w", "theta"], ["xf", "inner"])


def interval_function(s: Problem, substeps: int | None = None) -> ca.Function:
    """Phi of the NLP in the problem's kernel form, of ``substeps`` RK4 steps (default the study's):
    the compiled interval with its generated Jacobian (``compiled``, built and cached on first
    use), else :func:`rk4_interval`."""
    M = s.study.substeps if substeps is None else substeps
    if M != s.study.substeps:
        s = replace(s, study=replace(s.study, substeps=M, refinement=()))

    def make():
        if s.kernel != "compiled":
            return rk4_interval(s, s.ode)
        m = s.model
        Phi, jac = interval.functions(s.ode, control_inputs(s), s.functions.shape.stabilise,
                                      m.layout_x.size, s.functions.theta.size, M)
        return interval.prepare(m, Phi, jac, say=s.say)
    return s.built.get(("interval", M, *control_key(s)), make)


def interval_functions(s: Problem) -> list[ca.Function]:
    """Phi of each control interval, of its own RK4 substeps (:attr:`Study.interval_substeps`: the
    study's ``substeps`` where the certificate refined nothing)."""
    return [interval_function(s, M) for M in s.study.interval_substeps]


@dataclass(frozen=True)
class Shooting:
    """The shooting transcription (:class:`sloshgen.ocp.nlp.Transcription`) with interval ``Phi``
    of ``substeps`` RK4 steps, or per interval its own (``Phi`` and ``substeps`` as sequences: a
    refined mesh): the defect is Phi's end state minus the next node; the path bound holds at each
    inner RK4 step and at the next node."""

    Phi: Any
    substeps: int | tuple[int, ...]
    free: int = 0
    solver_options: dict = field(default_factory=dict)

    def grid(self, st: Study, T, N: int):
        Ms = self.substeps if isinstance(self.substeps, tuple) else (self.substeps,) * N
        Phis = self.Phi if isinstance(self.Phi, (list, tuple)) else [self.Phi] * N

        def interval(k, xk, free, x_next, w, theta):
            Msub = Ms[k]
            h = T / (N * Msub)
            xn, inner = Phis[k](st.start + k * Msub * h, h, xk, w, theta)
            points = [(inner[:, j], st.start + (k * Msub + j + 1) * h) for j in range(inner.shape[1])]
            points.append((x_next, st.start + (k + 1) * Msub * h))
            return [xn - x_next], points
        return interval


def initial_guess_from(s: Problem, Phi, w: np.ndarray, T: float, member: Member | None = None) -> np.ndarray:
    """Nodes of the multiple-shooting NLP from integrating controls ``w`` over horizon ``T`` with
    ``Phi`` (one interval function of the study's ``substeps``, or one per interval of its
    :attr:`~sloshgen.mission.studies.Study.interval_substeps`)."""
    st = s.study
    N = st.intervals
    per = isinstance(Phi, (list, tuple))
    Ms = st.interval_substeps if per else (st.substeps,) * N
    mb = member or nominal_member(s)
    xs = [mb.x0]
    for k in range(N):
        h = T / (N * Ms[k])
        xs.append(np.array((Phi[k] if per else Phi)(st.start + k * Ms[k] * h, h, xs[-1], w[k], mb.theta)[0]).ravel())
    return np.array(xs)


def state_scale(m, xs: np.ndarray) -> np.ndarray:
    """Per-state scaling of the NLP: the largest magnitude along ``xs`` (any leading axes), at least 1."""
    nat = np.ones(m.layout_x.size)
    xs = np.asarray(xs).reshape(-1, m.layout_x.size)
    return np.maximum(nat, np.max(np.abs(xs), axis=0))
