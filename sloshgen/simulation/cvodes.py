"""CVODES' right-hand side as generated C: the scenario's x' = F(t, x) and its Jacobian dF/dx.

CVODES (BDF, Newton) calls the right-hand side at every stage and its Jacobian at every
linear-solver setup. Built as an MX graph of the kernel and the scenario functions, CasADi
evaluates both in its virtual machine and builds the Jacobian by AD at every integrator's
construction: 26 us per right-hand side on the built-in burn against the kernel's 0.2 us in C
(6x DOP853's time in the C engine). Here both are one library instead
(:func:`sloshgen.compiled.recalled`, cached per kernel entry and scenario shape):

* ``sc_F(t, x, tm, theta) = f(x, stabilise(x, u, p, theta), p)`` with
  ``(u, p) = inputs(t, x, tm, theta)``: system (1)/(2) of the paper (the model's ``ode``) under
  the scenario's inputs and Baumgarte terms, as one SX function;
* ``jac_sc_F``: its Jacobian with respect to x alone (t, tm and theta are declared not
  differentiable, ``is_diff_in``: CVODES needs no other block), which ``casadi.external`` finds
  by its name.

The model's SX expressions are compiled here, so CVODES needs no derivative kernels.
"""

from __future__ import annotations

import casadi as ca

from sloshgen.compiled import Units, recalled
from sloshgen.dynamics import ScenarioShape
from sloshgen.kernels import Kernels

LIBRARY = "libsloshgen_cvodes.so"
ENTRY = "sc_F"
WHAT = "CVODES right-hand side and its Jacobian"  # named in every file's preamble


def functions(k: Kernels, shape: ScenarioShape) -> Units:
    """The library's units: ``sc_F`` (at the primal kernels' optimisation) and ``jac_sc_F``
    (at the derivatives')."""
    m = k.model
    nx, nth = m.layout_x.size, len(shape.theta_names)
    t, tm, x, th = ca.SX.sym("t"), ca.SX.sym("tm"), ca.SX.sym("x", nx), ca.SX.sym("theta", nth)
    u, p = shape.inputs(t, x, tm, th)
    ode = ca.Function(f"{m.name}_ode", [m.x, m.u, m.p], [m.xdot])
    f = ode(x, shape.stabilise(x, u, p, th), p)
    F = ca.Function(ENTRY, [t, x, tm, th], [f], ["t", "x", "tm", "theta"], ["xdot"],
                    {"is_diff_in": [False, True, False, False]})
    return [("cvodes", [F], "OPT_PRIMAL"), ("cvodes_jac", [F.jacobian()], "OPT_DERIVATIVES")]


def prepare(k: Kernels, shape: ScenarioShape, say=None) -> ca.Function:
    """``sc_F(t, x, tm, theta)`` as a compiled external with its x-Jacobian, found by the kernel
    entry and the shape's key without building anything when cached."""
    return recalled(k.model, ("cvodes", k.directory.name, shape.key), lambda: functions(k, shape),
                    LIBRARY, ENTRY, WHAT, say=say)


def bound(F: ca.Function, theta, nx: int) -> ca.Function:
    """F(t, x, tm) of the scenario's numbers ``theta``: the form the integrators take."""
    T, X, Tm = ca.MX.sym("t"), ca.MX.sym("x", nx), ca.MX.sym("tm")
    return ca.Function("F", [T, X, Tm], [F(T, X, Tm, ca.DM(theta))], ["t", "x", "tm"], ["xdot"])
