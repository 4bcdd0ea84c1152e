"""One scenario, end to end: the integration behind ``sloshgen simulate`` (:func:`run`)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model, build
from sloshgen.dynamics import ScenarioFunctions, initial_state, scenario_functions
from sloshgen.kernels import prepare
from sloshgen.mission.scenario import Scenario

from . import cvodes
from . import engine as c_engine
from .reference import integrate, integrate_closed, rhs_function
from .trajectory import Trajectory


@dataclass
class Run:
    model: Model
    scenario: Scenario
    functions: ScenarioFunctions
    x0: np.ndarray
    trajectory: Trajectory
    wall_s: float
    engine: c_engine.Engine | None = None  # the C engine that integrated it, if one did


def run(v: Vehicle, sc: Scenario, kernels=None, backend: str = "compiled", progress=None,
        engine: str = "c", say=None) -> Run:
    """Integrate scenario ``sc``: ``backend`` "compiled" (the C kernel) or "sx" (CasADi's VM).

    ``engine`` "c" integrates rk4 and dop853 in the C engine (:mod:`sloshgen.simulation.engine`);
    "python" runs the reference loops of :func:`~sloshgen.simulation.reference.integrate` (scipy's
    DOP853, CasADi's RK4) on the same functions, which the tests compare it with. CVODES is
    CasADi's in either case, on the compiled right-hand side and Jacobian of :mod:`.cvodes`.
    """
    if engine not in ("c", "python"):
        raise ValueError(f"engine: expected c or python, got {engine!r}")
    if backend == "compiled":
        kernels = kernels or prepare(v, say=say)
        m = kernels.model
        ode = kernels.external("ode")
    elif backend == "sx":
        m = build(v)
        ode = ca.Function(f"{m.name}_ode", [m.x, m.u, m.p], [m.xdot])
        engine = "python"
    else:
        raise ValueError(f"backend: expected compiled or sx, got {backend!r}")
    if engine == "c" and sc.integrator != "cvodes":
        eng, fns = c_engine.prepare_for(kernels, sc, say=say)
        x0 = initial_state(m, sc, fns)
        t0 = time.perf_counter()
        tr = eng.run(sc, x0, fns.theta, progress=progress)
        return Run(m, sc, fns, x0, tr, time.perf_counter() - t0, eng)
    fns = scenario_functions(m, sc)
    x0 = initial_state(m, sc, fns)
    if sc.control is not None:
        t0 = time.perf_counter()
        tr = integrate_closed(sc, ode, fns, x0, progress=progress)
        return Run(m, sc, fns, x0, tr, time.perf_counter() - t0)
    F = rhs_function(ode, fns, x0.size)
    cv = None
    if sc.integrator == "cvodes" and backend == "compiled":  # (the sx backend: CasADi's AD on F)
        cv = cvodes.bound(cvodes.prepare(kernels, fns.shape, say=say), fns.theta, x0.size)
    t0 = time.perf_counter()
    tr = integrate(sc, F, fns, x0, cvodes_rhs=cv, progress=progress)
    return Run(m, sc, fns, x0, tr, time.perf_counter() - t0)
