"""The Python reference integrators, which the C engine (:mod:`sloshgen.simulation.engine`) is
tested against, and CVODES: x' = F(t, x) with F the ``<model>_ode`` kernel of eqs. (1)/(2) fed
by the scenario functions (:mod:`sloshgen.dynamics.functions`).

* ``rk4``: CasADi's RK4 (:func:`sloshgen.rk4.rk4_step`, the C engine's operation order), the
  steps of one output interval in one call;
* ``dop853``: scipy's DOP853, restarting at every kink of the programs;
* ``cvodes``: CasADi's SUNDIALS (BDF, Newton), restarting likewise, on the right-hand side and
  its Jacobian as generated C (:mod:`.cvodes`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sloshgen.dynamics import ScenarioFunctions
from sloshgen.mission.scenario import Scenario
from sloshgen.rk4 import grid_step, rk4_step

from .control import Controller, held_theta, sample_times
from .trajectory import SimulationError, Trajectory


def rhs_function(ode: ca.Function, fns: ScenarioFunctions, nx: int) -> ca.Function:
    """F(t, x, tm) = xdot; ``tm`` is the middle of the current segment (for held programs)."""
    T = ca.MX.sym("t")
    Tm = ca.MX.sym("tm")
    X = ca.MX.sym("x", nx)
    u, p = fns.inputs(T, X, Tm)
    return ca.Function("F", [T, X, Tm], [ode(X, fns.stabilise(X, u, p), p)], ["t", "x", "tm"],
                       ["xdot"])


def rk4_step_function(F: ca.Function, fns: ScenarioFunctions, nx: int, h: float,
                      project: bool) -> ca.Function:
    """One classical RK4 step from t to t_end (then the projection, if asked): the C driver's
    scheme exactly."""
    T = ca.MX.sym("t")
    Te = ca.MX.sym("t_end")
    X = ca.MX.sym("x", nx)
    Tm = T + h / 2  # held programs are sampled at the middle of the step, as in the C driver
    xn = rk4_step(lambda t, x: F(t, x, Tm), T, X, h, Te)
    if project:
        u, p = fns.inputs(Te, xn, Tm)
        xn = fns.project(xn, u, p)
    return ca.Function("rk4_step", [T, Te, X], [xn])


def _check_finite(t: float, x: np.ndarray) -> None:
    if not np.all(np.isfinite(x)):
        raise SimulationError(f"the state became non-finite at t = {t:.6g} s")


def _segmented(sc: Scenario, fns: ScenarioFunctions, t_out, xs, advance, tick) -> None:
    """Adaptive integration output step by output step, restarting at every kink of the programs
    (``advance(x, s0, s1)`` integrates one smooth segment), projecting at output times if asked."""
    bps = sc.breakpoints()
    x = xs[0].copy()
    for k in range(t_out.size - 1):
        a, b = t_out[k], t_out[k + 1]
        cuts = [a] + [c for c in bps if a < c < b] + [b]
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            x = advance(x, s0, s1)
        if sc.drift.project:
            u, p = fns.inputs(b, x, b)
            x = np.array(fns.project(x, u, p).full()).ravel()
        _check_finite(b, x)
        xs[k + 1] = x
        tick(k + 1)


def integrate(sc: Scenario, F: ca.Function, fns: ScenarioFunctions, x0: np.ndarray,
              cvodes_rhs: ca.Function | None = None, progress=None) -> Trajectory:
    """Integrate x' = F(t, x) over the scenario's grid with its integrator (restarting at kinks);
    CVODES on ``cvodes_rhs`` (F(t, x, tm) with a Jacobian: :func:`.cvodes.bound`) if given."""
    nx = x0.size
    K = sc.n_output
    t_out = np.linspace(0.0, sc.duration, K + 1)
    xs = np.empty((K + 1, nx))
    xs[0] = x0
    tick = progress or (lambda k: None)
    if sc.integrator == "rk4":
        stats = _rk4(sc, F, fns, t_out, xs, tick)
    elif sc.integrator == "dop853":
        stats = _dop853(sc, F, fns, t_out, xs, tick)
    elif sc.integrator == "cvodes":
        stats = _cvodes(sc, F if cvodes_rhs is None else cvodes_rhs, fns, t_out, xs, tick)
    else:
        stats = {}
    return Trajectory(t_out, xs, sc.integrator, stats)


def _rk4(sc: Scenario, F: ca.Function, fns: ScenarioFunctions, t_out, xs, tick) -> dict:
    nx = xs.shape[1]
    K = t_out.size - 1
    step = rk4_step_function(F, fns, nx, sc.step, sc.drift.project)
    per = int(round(sc.output_step / sc.step))
    # the steps of one output interval in a single call: CasADi loops in its VM, not Python
    X, Tt, Te = ca.MX.sym("x", nx), ca.MX.sym("t"), ca.MX.sym("t_end")
    stepx = ca.Function("rk4_stepx", [X, Tt, Te], [step(Tt, Te, X)])
    block = stepx.mapaccum("rk4_block", per)
    x = xs[0].copy()
    for k in range(K):
        times, ends = zip(*(grid_step(k, j, per, sc.step) for j in range(per)))
        x = np.array(block(x, ca.DM(times).T, ca.DM(ends).T).full())[:, -1]
        _check_finite(t_out[k + 1], x)
        xs[k + 1] = x
        tick(k + 1)
    return {"steps": K * per, "rhs_evaluations": 4 * K * per}


def _dop853(sc: Scenario, F: ca.Function, fns: ScenarioFunctions, t_out, xs, tick) -> dict:
    from scipy.integrate import solve_ivp

    nfev = [0]

    def fun(t, x, tm):
        nfev[0] += 1
        return np.array(F(t, x, tm).full()).ravel()

    def advance(x, s0, s1):
        sol = solve_ivp(fun, (s0, s1), x, method="DOP853", rtol=sc.rtol, atol=sc.atol,
                        args=(0.5 * (s0 + s1),))
        if sol.status != 0:
            raise SimulationError(f"DOP853 failed at t = {sol.t[-1]:.6g} s: {sol.message}")
        return sol.y[:, -1]

    _segmented(sc, fns, t_out, xs, advance, tick)
    return {"rhs_evaluations": nfev[0]}


def _cvodes(sc: Scenario, Fd: ca.Function, fns: ScenarioFunctions, t_out, xs, tick) -> dict:
    """CVODES (BDF, Newton with the Jacobian of ``Fd``), one call per
    smooth stretch between the programs' kinks with the output times inside it as its grid:
    restarting BDF at every output time (as a projection at output times must) costs its
    start-up, a few small steps, each time."""
    nx = xs.shape[1]
    X, T, Tm = ca.MX.sym("x", nx), ca.MX.sym("t"), ca.MX.sym("tm")
    dae = {"x": X, "p": Tm, "t": T, "ode": Fd(T, X, Tm)}
    opts = {"abstol": sc.atol, "reltol": sc.rtol, "max_num_steps": 100000}
    totals: dict[str, float] = {}

    def call(I, x, tm, s0):
        try:
            out = np.array(I(x0=x, p=tm)["xf"].full())
        except RuntimeError as exc:
            raise SimulationError(f"CVODES failed after t = {s0:.6g} s: {str(exc).splitlines()[-1]}") from None
        for key, val in I.stats().items():
            if key in ("nsteps", "nfevals", "nlinsetups", "netfails", "nniters", "nncfails", "n_call_jacF"):
                totals[key] = totals.get(key, 0) + val
        return out

    if sc.drift.project:  # a restart at every output time: one integrator of normalised time
        tau, par = ca.MX.sym("tau"), ca.MX.sym("par", 2)
        I = ca.integrator("I", "cvodes", {"x": X, "p": par, "t": tau,
                                          "ode": par[1] * Fd(par[0] + par[1] * tau, X, par[0] + par[1] / 2)},
                          0.0, [1.0], opts)
        _segmented(sc, fns, t_out, xs, lambda x, s0, s1: call(I, x, [s0, s1 - s0], s0)[:, -1], tick)
        return totals
    cuts = [0.0] + [c for c in sc.breakpoints() if 0.0 < c < t_out[-1]] + [float(t_out[-1])]
    x, k = xs[0].copy(), 0
    for s0, s1 in zip(cuts[:-1], cuts[1:]):
        inside = [float(t) for t in t_out[k + 1:] if t < s1]
        grid = inside + [s1]
        I = ca.integrator("I", "cvodes", dae, s0, grid, opts)
        out = call(I, x, 0.5 * (s0 + s1), s0).T
        n = len(inside) + int(k + 1 + len(inside) < t_out.size and t_out[k + 1 + len(inside)] == s1)
        bad = ~np.isfinite(out).all(axis=1)
        if bad.any():  # (a check per output time in Python cost a third of the integration)
            _check_finite(grid[int(np.argmax(bad))], out[int(np.argmax(bad))])
        xs[k + 1:k + 1 + n] = out[:n]  # s1 itself, when it is an output time
        k += n
        x = out[-1]
        tick(k)
    return totals


# ----------------------------------------------------------------------------------------------
# Closed loop: the sampled-data controller of sloshgen.simulation.control between the steps
# ----------------------------------------------------------------------------------------------


def _closed_rhs(ode: ca.Function, fns: ScenarioFunctions, nx: int) -> ca.Function:
    """F(t, x, tm, theta) = xdot: :func:`rhs_function` with theta an input (its held values
    change at every sample)."""
    T, Tm = ca.MX.sym("t"), ca.MX.sym("tm")
    X = ca.MX.sym("x", nx)
    Th = ca.MX.sym("theta", fns.theta.size)
    u, p = fns.shape.inputs(T, X, Tm, Th)
    return ca.Function("F", [T, X, Tm, Th], [ode(X, fns.shape.stabilise(X, u, p, Th), p)])


def integrate_closed(sc: Scenario, ode: ca.Function, fns: ScenarioFunctions, x0: np.ndarray,
                     progress=None) -> Trajectory:
    """A closed-loop scenario in Python: the controller (:class:`~sloshgen.simulation.control.Controller`)
    at every sample, rk4 (the C engine's bits: samples at the start of every steps-per-sample-th
    step, times from the step index) or scipy's DOP853 restarting at every sample and kink."""
    assert sc.control is not None and fns.shape.measure is not None
    nx = x0.size
    K = sc.n_output
    t_out = np.linspace(0.0, sc.duration, K + 1)
    xs = np.empty((K + 1, nx))
    xs[0] = x0
    held = np.zeros((K + 1, 7))
    names = fns.shape.theta_names
    ctl = Controller.of(sc, names, fns.theta)
    th = fns.theta.copy()
    measure = fns.shape.measure
    F = _closed_rhs(ode, fns, nx)
    tick = progress or (lambda k: None)
    x = x0.copy()

    def sample(j: int, t: float, x: np.ndarray) -> None:
        nonlocal th
        y = np.array(measure(t, x, th).full()).ravel()
        th = held_theta(names, fns.theta, ctl.sample(j, t, y))

    if sc.integrator == "rk4":
        h = sc.step
        T, Te, X, Th = ca.MX.sym("t"), ca.MX.sym("t_end"), ca.MX.sym("x", nx), ca.MX.sym("theta", th.size)
        xn = rk4_step(lambda t, x: F(t, x, T + h / 2, Th), T, X, h, Te)
        if sc.drift.project:
            u, p = fns.shape.inputs(Te, xn, T + h / 2, Th)
            xn = fns.shape.project(xn, u, p)
        step = ca.Function("rk4_step", [T, Te, X, Th], [xn])
        per = int(round(sc.output_step / h))
        per_sample = int(round((1.0 / ctl.get("rate_hz")) / h))
        for k in range(K):
            for j in range(per):
                g = k * per + j
                t, te = grid_step(k, j, per, h)
                if g % per_sample == 0:
                    sample(g // per_sample, t, x)
                x = np.array(step(t, te, x, th).full()).ravel()
            _check_finite(t_out[k + 1], x)
            xs[k + 1] = x
            held[k + 1] = ctl.held
            tick(k + 1)
        return Trajectory(t_out, xs, "rk4 (Python, closed loop)", {"steps": K * per}, held)
    if sc.integrator != "dop853":
        raise SimulationError(f"a closed-loop scenario integrates with rk4 or dop853, not {sc.integrator}")
    from scipy.integrate import solve_ivp

    period = 1.0 / ctl.get("rate_hz")
    bps = sc.breakpoints()
    for k in range(K):
        a, e = float(t_out[k]), float(t_out[k + 1])
        samples = dict(sample_times(a, e, period))
        cuts = sorted({a, e, *(c for c in bps if a < c < e), *samples.values()})
        by_time = {ts: j for j, ts in samples.items()}
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            if s0 in by_time:
                sample(by_time[s0], s0, x)
            thk = th
            sol = solve_ivp(lambda t, y: np.array(F(t, y, 0.5 * (s0 + s1), thk).full()).ravel(), (s0, s1), x,
                            method="DOP853", rtol=sc.rtol, atol=sc.atol)
            if sol.status != 0:
                raise SimulationError(f"DOP853 failed at t = {sol.t[-1]:.6g} s: {sol.message}")
            x = sol.y[:, -1]
        if sc.drift.project:
            u, p = fns.shape.inputs(e, x, e, th)
            x = np.array(fns.shape.project(x, u, p).full()).ravel()
        _check_finite(e, x)
        xs[k + 1] = x
        held[k + 1] = ctl.held
        tick(k + 1)
    return Trajectory(t_out, xs, "dop853 (Python, closed loop)", {}, held)
