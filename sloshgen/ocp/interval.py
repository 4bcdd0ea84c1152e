"""Compiled shooting intervals: one control interval of the optimal-control transcription as C.

The multiple-shooting NLP of :mod:`sloshgen.ocp` calls, per interval k and ensemble member,

    Phi(t0, h, x, w, theta) -> (x_f, inner)

``substeps`` classical RK4 steps of size h from state x at time t0 under the normalised control w
and scenario numbers theta (:func:`sloshgen.ocp.shooting.rk4_interval` is the same map as an MX graph).
IPOPT needs its Jacobian at every iteration, and building that Jacobian by CasADi's AD on the MX
graph costs about 0.9 ms per interval in CasADi's virtual machine (26 ms per Jacobian of the slew's
NLP), more than the C of the kernels it calls. Here the Jacobian is generated C instead:

* the right-hand side ``F(t, x, w, theta) = f(x, stabilise(x, u, p), p)`` with
  ``(u, p) = inputs(t, x, w, theta)`` (system (2) of the paper, the kernel's ``ode``, with the
  scenario's inputs and Baumgarte terms) as one SX function;
* its tangent ``G(t, x, w, theta, D) -> (F, F_t D_t + F_x D_x + F_w D_w)``, the sparse
  Jacobians of F times a dense block of directions D, one SX function;
* the RK4 recursion differentiated by hand (the variational equations of the discrete scheme,
  the same operation order as :func:`sloshgen.rk4.rk4_step`): for stage i with
  ``x_i = x + c_i h k_{i-1}``, ``dx_i = dx + c_i (dh k_{i-1} + h dk_{i-1})`` and
  ``dt_i = dt0 + (j + c_i) dh`` on substep j. The directions are Phi's inputs t0, h, x and w;
  theta, the scenario's numbers, is a constant of every NLP (each member's own), declared not
  differentiable (``is_diff_in``), so its block of ``jac_Phi`` is structurally empty: the 9
  directions of the slew's theta were a quarter of the Jacobian's work.

``Phi`` and ``jac_Phi`` are written into one library (CasADi's ``external`` finds ``jac_Phi`` by
its name and uses it for every derivative of ``Phi``), built once per model and scenario shape by
sloshgen's one generator of compiled function libraries (:mod:`sloshgen.compiled`).
"""

from __future__ import annotations

import casadi as ca

from sloshgen.codegen.model import Model
from sloshgen.compiled import build
from sloshgen.rk4 import rk4_step

LIBRARY = "libsloshgen_interval.so"
INPUTS = ("t0", "h", "x", "w", "theta")
WHAT = "one shooting interval (RK4) and its Jacobian"  # named in every file's preamble


def rhs(ode: ca.Function, ctrl: ca.Function, stabilise: ca.Function, nx: int, ntheta: int):
    """F(t, x, w, theta) and its tangent G(t, x, w, theta, D_t, D_x, D_w) as SX functions, for
    ``nd`` = 2 + nx + nw directions (one per differentiated input of Phi; nw: the control's
    components, ``ctrl``'s third input); theta is not differentiable (``is_diff_in``)."""
    nw = ctrl.size1_in(2)
    t, w = ca.SX.sym("t"), ca.SX.sym("w", nw)
    x, th = ca.SX.sym("x", nx), ca.SX.sym("theta", ntheta)
    u, p = ctrl.expand()(t, x, w, th)
    f = ode(x, stabilise(x, u, p, th), p)
    nd = 2 + nx + nw
    D = [ca.SX.sym("D_t", 1, nd), ca.SX.sym("D_x", nx, nd), ca.SX.sym("D_w", nw, nd)]
    Df = sum(ca.mtimes(ca.jacobian(f, v), d) for v, d in zip((t, x, w), D))
    F = ca.Function("F", [t, x, w, th], [f], ["t", "x", "w", "theta"], ["f"],
                    {"is_diff_in": [True, True, True, False]})
    G = ca.Function("G", [t, x, w, th, *D], [f, Df], ["t", "x", "w", "theta", "D_t", "D_x", "D_w"], ["f", "Df"])
    return F, G


def functions(ode: ca.Function, ctrl: ca.Function, stabilise: ca.Function, nx: int, ntheta: int,
              substeps: int) -> tuple[ca.Function, ca.Function]:
    """``Phi`` and ``jac_Phi`` (CasADi's Jacobian signature: the inputs, then the nominal outputs,
    then one block per output and input) as MX functions calling the SX ``F`` and ``G``."""
    F, G = rhs(ode, ctrl, stabilise, nx, ntheta)
    nw = ctrl.size1_in(2)
    t0, h, X, W = ca.MX.sym("t0"), ca.MX.sym("h"), ca.MX.sym("x", nx), ca.MX.sym("w", nw)
    TH = ca.MX.sym("theta", ntheta)
    args = [t0, h, X, W, TH]

    xv, values = X, []
    for j in range(substeps):
        xv = rk4_step(lambda tt, y: F(tt, y, W, TH), t0 + j * h, xv, h)
        values.append(xv)
    inner = ca.horzcat(*values[:-1]) if substeps > 1 else ca.MX.zeros(nx, 0)
    Phi = ca.Function("Phi", args, [xv, inner], list(INPUTS), ["xf", "inner"],
                      {"is_diff_in": [True, True, True, True, False]})

    nd = 2 + nx + nw
    E = ca.DM.eye(nd)
    e_t0, e_h = ca.MX(E[0, :]), ca.MX(E[1, :])
    Dw = ca.MX(E[2 + nx:2 + nx + nw, :])
    x, Dx = X, ca.MX(E[2:2 + nx, :])
    tangents = []
    for j in range(substeps):
        t, Dt = t0 + j * h, e_t0 + j * e_h

        def stage(tt, Dtt, xx, Dxx):
            return G(tt, xx, W, TH, Dtt, Dxx, Dw)

        # the tangent of rk4_step, term by term (d(c h k) = c (dh k + h dk))
        k1, d1 = stage(t, Dt, x, Dx)
        k2, d2 = stage(t + h / 2, Dt + e_h / 2, x + h / 2 * k1, Dx + h / 2 * d1 + ca.mtimes(k1 / 2, e_h))
        k3, d3 = stage(t + h / 2, Dt + e_h / 2, x + h / 2 * k2, Dx + h / 2 * d2 + ca.mtimes(k2 / 2, e_h))
        k4, d4 = stage(t + h, Dt + e_h, x + h * k3, Dx + h * d3 + ca.mtimes(k3, e_h))
        ks = k1 + 2 * k2 + 2 * k3 + k4
        x = x + h / 6 * ks
        Dx = Dx + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4) + ca.mtimes(ks / 6, e_h)
        tangents.append(Dx)
    J_xf = tangents[-1]
    J_inner = ca.vertcat(*tangents[:-1]) if substeps > 1 else ca.MX(0, nd)
    cols = {"t0": slice(0, 1), "h": slice(1, 2), "x": slice(2, 2 + nx), "w": slice(2 + nx, nd)}
    nominal = [ca.MX.sym("out_xf", ca.Sparsity(nx, 1)), ca.MX.sym("out_inner", ca.Sparsity(nx, substeps - 1))]
    blocks, names = [], []
    for out, J in (("xf", J_xf), ("inner", J_inner)):
        for name in INPUTS:
            blocks.append(J[:, cols[name]] if name in cols else ca.MX(ca.Sparsity(J.size1(), ntheta)))
            names.append(f"jac_{out}_{name}")
    jac = ca.Function("jac_Phi", args + nominal, blocks, list(INPUTS) + ["out_xf", "out_inner"], names)
    return Phi, jac


def prepare(m: Model, Phi: ca.Function, jac: ca.Function, say=None) -> ca.Function:
    """``Phi`` as a compiled external with its Jacobian, built once and cached by content."""
    return build(m, [("interval", [Phi], "OPT_PRIMAL"), ("interval_jac", [jac], "OPT_DERIVATIVES")],
                 LIBRARY, "Phi", WHAT, say=say)
