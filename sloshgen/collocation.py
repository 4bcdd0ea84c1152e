"""Direct collocation (Radau IIA): the optimal-control engine's second transcription, compiled.

On each control interval [t_k, t_k + h] the state is the polynomial of degree ``d`` through the
node X_k (tau = 0) and ``d`` collocation states X_kj at the Radau points tau_j of (0, 1], the last
at tau = 1. The collocation equations

    sum_r C[r, j] X_kr = h F(t_k + tau_j h, X_kj, w_k, theta),   j = 1..d,

make the polynomial's derivative equal to the model's right-hand side F at each point (F is the
kernel's ODE, system (2) of the paper, with the scenario's inputs and Baumgarte terms:
:func:`sloshgen.interval.rhs`), and continuity ``X_{k+1} = sum_r D[r] X_kr`` joins the intervals
(for Radau points D selects the last point). The scheme is the Radau IIA Runge-Kutta method of
order 2d - 1, A-stable, so the rod constraints' Baumgarte terms do not limit the grid.

The NLP calls F at every collocation point. F, its Jacobian and, for an exact Hessian of the
Lagrangian, its adjoint and the adjoint's Jacobian (the Hessian of lambda' F, forward over
reverse, a fifth of the size of F's second Jacobian) are generated C in one library
(:func:`sloshgen.interval.build`, the engine's one library mechanism), which
``casadi.external`` loads with every derivative found by name.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sloshgen.codegen.model import Model

from .interval import build, rhs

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
