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
    f = {k: emitted(m, m.functions[k]) for k in ("mass_matrix", "rhs", "ode", "accelerations", "invariants")}
    q_doc = ("q = (v-dot'_op, omega-dot') in body axes" if m.vehicle.frame == "body"
             else "q = (a_op, d omega/dt) in inertial axes")
    out = [
        Spec(f["mass_matrix"],
             f"Mass matrices: M (6x6, symmetric positive definite) of M q = f, {q_doc}; M_full "
             "((6+3N) square) of the block system [[M, 0], [-A, I]] (q, r-ddot_pa) = (f, b)."),
        Spec(f["rhs"],
             "Right-hand sides: f (6) of M q = f and f_full = (f, b_1, ..., b_N) of the block system."),
        Spec(f["ode"],
             "Explicit first-order form xdot = F(x, u, p): M q = f solved by LDL^T inside the kernel.",
             derivatives=True),
        Spec(f["accelerations"],
             "Accelerations (q, r-ddot_pa_1, ..., r-ddot_pa_N), relative accelerations of the bobs "
             "in the model's frame."),
        Spec(f["invariants"],
             "Invariants: total energy (kinetic + gravitational), linear momentum and angular "
             "momentum about o in inertial axes, rod residuals |r_da|^2 - l^2 and "
             "r_da . r-dot_da - l l-dot per pendulum, attitude residual (||C^T C - I||_F or "
             "|q|^2 - 1)."),
    ]
    return out


def primal_functions(m: Model) -> list[ca.Function]:
    """The CasADi functions of :func:`specs`, in emission order."""
    return [s.function for s in specs(m)]


#: Up to this many states (N <= 2) the kernels are emitted expanded, as straight-line code: from C
#: the ODE is 1.4x (N = 1) and 2x (N = 2) faster at -O2 than through the loop's calls and copies,
#: and ``jac_`` 5x and 4x (the loop form runs its sparse products in CasADi's generic loops).
#: Expanded, the C grows with N (``jac_``: 1 MB and 4 s of gcc at N = 5, 3 MB and 17 s at 10);
#: as loops it does not.
EXPANDED_MAX_STATES = 30


def emitted(m: Model, f: ca.Function) -> ca.Function:
    """Kernel ``f`` of model ``m`` in the form its C is generated from (see EXPANDED_MAX_STATES)."""
    return f.expand(f.name(), {}) if m.layout_x.size <= EXPANDED_MAX_STATES else f


def ode_jacobian(m: Model) -> ca.Function:
    """``jac_<model>_ode``: the structured Jacobian of :func:`codegen.model.build` (linear in N
    but for its dense rows), in its emitted form."""
    return emitted(m, m.functions["ode_jacobian"])


def derivative_units(m: Model) -> list[tuple[str, list[ca.Function], str]]:
    """The derivative kernels of the ODE by C file (suffix, functions, what they are), named as
    casadi.external expects them, for every N: ``fwd1_``/``adj1_`` (CasADi's, through the same
    per-pendulum parts) and ``jac_``. Two files, so that make -j2 compiles them side by side."""
    ode = emitted(m, m.functions["ode"])
    return [("_derivatives", [ode.forward(1), ode.reverse(1)],
             "CasADi-generated directional derivatives of the ODE kernel (fwd1_, adj1_)"),
            ("_jacobian", [ode_jacobian(m)], "the ODE kernel's Jacobian (jac_), with its sparsity")]


def derivative_functions(m: Model) -> list[ca.Function]:
    """jac_/fwd1_/adj1_ of the ODE (:func:`derivative_units`)."""
    return [f for _, funs, _ in derivative_units(m) for f in funs]


_NOT_ARITHMETIC = (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST)


def operation_count(f: ca.Function) -> int:
    """Arithmetic operations of one call of ``f`` (an MX function expanded, its maps unrolled):
    CasADi's SX instructions less inputs, outputs and constants."""
    g = f.expand() if f.is_a("MXFunction") else f
    return sum(1 for i in range(g.n_instructions()) if g.instruction_id(i) not in _NOT_ARITHMETIC)
