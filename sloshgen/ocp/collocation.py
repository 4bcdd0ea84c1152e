"""Direct collocation (Radau IIA): the optimal-control engine's second transcription, compiled.

On each control interval [t_k, t_k + h] the state is the polynomial of degree ``d`` through the
node X_k (tau = 0) and ``d`` collocation states X_kj at the Radau points tau_j of (0, 1], the last
at tau = 1. The collocation equations

    sum_r C[r, j] X_kr = h F(t_k + tau_j h, X_kj, w_k, theta),   j = 1..d,

make the polynomial's derivative equal to the model's right-hand side F at each point (F is the
kernel's ODE, system (2) of the paper, with the scenario's inputs and Baumgarte terms:
:func:`sloshgen.ocp.interval.rhs`), and continuity ``X_{k+1} = sum_r D[r] X_kr`` joins the intervals
(for Radau points D selects the last point). The scheme is the Radau IIA Runge-Kutta method of
order 2d - 1, A-stable, so the rod constraints' Baumgarte terms do not limit the grid.

The NLP calls F at every collocation point. F, its Jacobian and, for an exact Hessian of the
Lagrangian, its adjoint and the adjoint's Jacobian (the Hessian of lambda' F, forward over
reverse, a fifth of the size of F's second Jacobian) are generated C in one library
(:func:`sloshgen.compiled.build`, the one library mechanism), which
``casadi.external`` loads with every derivative found by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.codegen.model import Model
from sloshgen.compiled import build
from sloshgen.mission.studies import Study

from .interval import rhs
from .problem import Member, Problem, control_inputs, control_key, model_rhs

LIBRARY = "libsloshgen_collocation.so"


def radau(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``tau`` (0 and the ``degree`` Radau points), the derivative matrix ``C`` (``C[r, j]``: the
    derivative of the r-th Lagrange basis polynomial at tau_j) and the continuity weights ``D``
    (every basis polynomial at tau = 1)."""
    tau = np.array([0.0, *ca.collocation_points(degree, "radau")])
    n = degree + 1
    C, D = np.zeros((n, n)), np.zeros(n)
    for r in range(n):
        p = np.poly1d([1.0])
        for q in range(n):
            if q != r:
                p *= np.poly1d([1.0, -tau[q]]) / (tau[r] - tau[q])
        D[r] = p(1.0)
        C[r, :] = np.polyder(p)(tau)
    return tau, C, D


def functions(ode: ca.Function, ctrl: ca.Function, stabilise: ca.Function, nx: int, ntheta: int,
              hessian: bool) -> list[tuple[str, list[ca.Function], str]]:
    """The library's units: F and its Jacobian; with ``hessian`` also F's adjoint ``adj1_F`` and
    its Jacobian ``jac_adj1_F``, from which CasADi's AD assembles the Lagrangian's Hessian."""
    F, _ = rhs(ode, ctrl, stabilise, nx, ntheta)
    units = [("collocation", [F], "OPT_PRIMAL"), ("collocation_jac", [F.jacobian()], "OPT_DERIVATIVES")]
    if hessian:
        adj = F.reverse(1)
        units.append(("collocation_hess", [adj, adj.jacobian()], "OPT_SECOND"))
    return units


def prepare(m: Model, units, hessian: bool, say=None) -> ca.Function:
    """F as a compiled external with its derivatives, built once and cached by content."""
    what = "collocation right-hand side and its derivatives" + (" to second order" if hessian else "")
    return build(m, units, LIBRARY, "F", what, say=say)


def collocation_function(s: Problem) -> ca.Function:
    """F(t, x, w, theta) of the collocation NLP in the problem's kernel form: compiled with its
    derivatives (``compiled``; to second order for an exact Hessian), else an MX function calling
    the ODE in its form."""
    exact = s.study.hessian == "exact"

    def make():
        m = s.model
        ctrl = control_inputs(s)
        if s.kernel == "compiled":
            units = functions(s.ode, ctrl, s.functions.shape.stabilise, m.layout_x.size,
                              s.functions.theta.size, exact)
            return prepare(m, units, exact, say=s.say)
        t, x, w = ca.MX.sym("t"), ca.MX.sym("x", m.layout_x.size), ca.MX.sym("w", len(s.study.control_axes))
        th = ca.MX.sym("theta", s.functions.theta.size)
        return ca.Function("F", [t, x, w, th], [model_rhs(s, ctrl, s.ode, t, x, w, th)])
    return s.built.get(("collocation", exact, *control_key(s)), make)


def collocation_defects(F, C, X: list, times: list, h, w, theta) -> list:
    """The collocation equations of one interval (the module docstring): for each point
    j = 1..d, ``h F(t_j, X_j, w, theta) - sum_r C[r, j] X_r``, with ``X`` the interval's states
    X_0 .. X_d and ``times`` t_1 .. t_d."""
    return [h * F(times[j - 1], X[j], w, theta) - sum(float(C[r, j]) * X[r] for r in range(len(X)))
            for j in range(1, len(X))]


def collocation_guess(s: Problem, Phi, nodes: np.ndarray, w: np.ndarray, T: float, member: Member,
                      tau: np.ndarray) -> np.ndarray:
    """The free collocation states (intervals, d - 1, nx) of a warm start: each interval's node
    integrated by the shooting interval ``Phi`` to tau_1 .. tau_{d-1}."""
    st = s.study
    N, Msub = st.intervals, st.substeps
    hk = T / N
    return np.array([[np.array(Phi(st.start + k * hk, tj * hk / Msub, nodes[k], w[k], member.theta)[0]).ravel()
                      for tj in tau[1:-1]] for k in range(N)]).reshape(N, len(tau) - 2, nodes.shape[1])


@dataclass(frozen=True)
class Radau:
    """The Radau IIA transcription (:class:`sloshgen.ocp.nlp.Transcription`) of degree ``len(tau) - 1``
    with right-hand side ``F``: per interval the collocation states at tau_1 .. tau_{d-1} are free
    variables, the last point is the next node (Radau's continuity), F is collocated at each
    point and the path bound holds there."""

    F: Any
    tau: np.ndarray
    C: np.ndarray
    # METIS: on the collocation NLP AMD's orderings cost IPOPT 2 to 5 times the time per
    # iteration and more iterations
    solver_options: dict = field(default_factory=lambda: {"ipopt.mumps_pivot_order": 5})

    @property
    def free(self) -> int:
        return len(self.tau) - 2

    def grid(self, st: Study, T, N: int):
        hk = T / N

        def interval(k, xk, free, x_next, w, theta):
            X = [xk, *free, x_next]
            points = [(X[j], st.start + (k + self.tau[j]) * hk) for j in range(1, len(X))]
            return collocation_defects(self.F, self.C, X, [tp for _, tp in points], hk, w, theta), points
        return interval


def transcription(s: Problem) -> Radau:
    """The study's Radau transcription of degree ``study.degree`` on the problem's right-hand side."""
    tau, C, _ = radau(s.study.degree)
    return Radau(collocation_function(s), tau, C)
