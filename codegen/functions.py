"""The CasADi functions of a model: names, named inputs and outputs, derivatives.

CasADi's naming conventions make ``casadi.external`` pick up generated derivatives: for a
function ``f`` they are ``jac_f`` (inputs + nominal outputs -> all Jacobian blocks), ``fwd1_f`` and
``adj1_f`` (one forward and one reverse directional derivative).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .model import Model


@dataclass(frozen=True)
class Spec:
    """One generated function and what its arguments mean."""

    function: ca.Function
    doc: str
    derivatives: bool = False


def specs(m: Model) -> list[Spec]:
    """The primal kernels of model ``m`` (mass matrix, RHS, ODE, accelerations, invariants) with their docs."""
    n = m.name
    x, u, p = m.x, m.u, m.p
    q_doc = ("q = (v-dot'_op, omega-dot') in body axes" if m.vehicle.frame == "body"
             else "q = (a_op, d omega/dt) in inertial axes")
    out = [
        Spec(ca.Function(f"{n}_mass_matrix", [x, p], [m.mass_matrix, m.mass_matrix_full],
                         ["x", "p"], ["M", "M_full"]),
             f"Mass matrices: M (6x6, symmetric positive definite) of M q = f, {q_doc}; M_full "
             "((6+3N) square) of the block system [[M, 0], [-A, I]] (q, r-ddot_pa) = (f, b)."),
        Spec(ca.Function(f"{n}_rhs", [x, u, p], [m.forcing, m.forcing_full],
                         ["x", "u", "p"], ["f", "f_full"]),
             "Right-hand sides: f (6) of M q = f and f_full = (f, b_1, ..., b_N) of the block system."),
        Spec(ca.Function(f"{n}_ode", [x, u, p], [m.xdot], ["x", "u", "p"], ["xdot"]),
             "Explicit first-order form xdot = F(x, u, p): M q = f solved by LDL^T inside the kernel.",
             derivatives=True),
        Spec(ca.Function(f"{n}_accelerations", [x, u, p], [m.accelerations], ["x", "u", "p"],
                         ["acc"]),
             "Accelerations (q, r-ddot_pa_1, ..., r-ddot_pa_N), relative accelerations of the bobs "
             "in the model's frame."),
        Spec(ca.Function(f"{n}_invariants", [x, u, p], list(m.invariants.values()),
                         ["x", "u", "p"], list(m.invariants.keys())),
             "Invariants: total energy (kinetic + gravitational), linear momentum and angular "
             "momentum about o in inertial axes, rod residuals |r_da|^2 - l^2 and "
             "r_da . r-dot_da - l l-dot per pendulum, attitude residual (||C^T C - I||_F or "
             "|q|^2 - 1)."),
    ]
    return out


# A full symbolic Jacobian grows with nx^2 and gcc's optimiser superlinearly with function size;
# above this many states only fwd1_/adj1_ are emitted and casadi.external assembles Jacobians
# from directional derivatives (one forward sweep per column).
JACOBIAN_MAX_STATES = 36


def primal_functions(m: Model) -> list[ca.Function]:
    """The CasADi functions of :func:`specs`, in emission order."""
    return [s.function for s in specs(m)]


def derivative_functions(m: Model) -> list[ca.Function]:
    """jac_/fwd1_/adj1_ of the ODE, named as casadi.external expects them."""
    fs = []
    for s in specs(m):
        if s.derivatives:
            f = s.function
            if m.layout_x.size <= JACOBIAN_MAX_STATES:
                fs.append(f.jacobian())
            fs += [f.forward(1), f.reverse(1)]
    return fs
