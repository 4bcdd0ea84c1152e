"""The NLP of a study on any transcription, and its solution by IPOPT.

The decision variables are, in this order: per member the node states z_k (x = scale * z, k =
0..N), per member and interval the transcription's free states (none for shooting, the
collocation states for Radau), the controls w_k in [-1, 1] shared by every member, and, for a
free-time study, T / T_guess. A transcription (:mod:`~sloshgen.ocp.shooting`,
:mod:`~sloshgen.ocp.collocation`) gives each interval's defects and the points where the path
bound holds; everything else (start and end conditions, the control's rate bound, the cost, the
variable bounds and the solution's unpacking) is the same for both and lives here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import casadi as ca
import numpy as np

from sloshgen.errors import RunError, check_terminated, signals_held
from sloshgen.mission.studies import Study

from .problem import Member


@dataclass
class Solution:
    T: float
    t_nodes: np.ndarray
    x: np.ndarray  # (intervals+1, nx) or rigid (intervals+1, 7)
    w: np.ndarray  # normalised controls: (intervals,) for one component, else (intervals, components)
    stats: dict
    objective: float
    constraint_violation: float
    solve_s: float
    timings: dict = field(default_factory=dict)
    members: np.ndarray | None = None  # (members, intervals+1, nx): every member's nodes
    member_labels: tuple[str, ...] = ()
    # an elastic solve's answer (Options.elastic): the bounds that must move for the problem to
    # have a solution, largest first: (what, the study key that bounds it, the factor it needs,
    # where it needs the most: "interval k of N", "the end", ...)
    violations: tuple[tuple[str, str, float, str], ...] = ()

    @property
    def controls(self) -> np.ndarray:
        return self.w


#: Correction pairs L-BFGS keeps (IPOPT's ``limited_memory_max_history``; its default, 6)
LBFGS_HISTORY = 6


def ipopt_options(exact_hessian: bool, max_iter: int, expand: bool = False,
                  max_wall_s: float | None = None, lbfgs_history: int = LBFGS_HISTORY,
                  mu_init: float | None = None, restoration: bool = True) -> dict[str, Any]:
    """IPOPT's options for every study NLP (a transcription may override some). ``mu_init``: the
    monotone barrier strategy from that barrier parameter instead of IPOPT's adaptive one (its
    default with L-BFGS), for a start that already meets every constraint. ``restoration=False``:
    the solve ends (Maximum_Iterations_Exceeded) where IPOPT would enter its restoration phase."""
    o: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
         "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": max_iter, "expand": expand,
         "show_eval_warnings": False,  # a NaN at a trial point is IPOPT's to handle (it backtracks)
         # MUMPS with AMD ordering: IPOPT's own linear algebra 15 % faster on the slew and half
         # the time per iteration on the robust ensemble than its automatic choice
         "ipopt.mumps_pivot_order": 0}
    if not exact_hessian:
        o["ipopt.hessian_approximation"] = "limited-memory"
        o["ipopt.limited_memory_max_history"] = lbfgs_history
        # the L-BFGS pairs as rows and columns of the one factorised KKT matrix, where IPOPT's
        # default (Sherman-Morrison) solves it again for each of 2 x the pairs every iteration: the
        # three-tank stage's first robust round (3 members, 20 pairs) 0.076 s an iteration against
        # 0.14, its whole robust slew certified in 297 s against 428 s; the same optima elsewhere
        o["ipopt.limited_memory_aug_solver"] = "extended"
    if max_wall_s is not None:
        o["ipopt.max_wall_time"] = float(max_wall_s)
    if mu_init is not None:
        o["ipopt.mu_strategy"] = "monotone"
        o["ipopt.mu_init"] = float(mu_init)
    if not restoration:
        o["ipopt.max_resto_iter"] = 0
    return o


class Transcription(Protocol):
    """How the dynamics hold on one control interval."""

    @property
    def free(self) -> int:
        """Free states per interval (besides the nodes)."""
        ...

    @property
    def solver_options(self) -> dict[str, Any]:
        """IPOPT options that replace :func:`ipopt_options`' for this transcription."""
        ...

    def grid(self, st: Study, T, N: int):
        """``interval(k, xk, free, x_next, w, theta) -> (defects, points)`` for horizon ``T`` over
        ``N`` intervals: the equalities of interval k (each to be divided by the state scale) and
        the (state, time) points after its start where the path bound holds."""
        ...


@dataclass(frozen=True)
class Conditions:
    """The study's constraints, :class:`~sloshgen.ocp.constraints.Constraint` records placed by
    where they hold (``rate``: between the intervals, from and to rest; ``path``: at every point a
    transcription names; ``terminal``: at the end, per member), and the terminal ``cost(xN, tN,
    theta)`` (None: none)."""

    records: tuple = ()
    cost: Any = None

    def at(self, where: str) -> list:
        return [c for c in self.records if c.where == where]


@dataclass(frozen=True)
class Start:
    """A warm start: nodes ``x`` ((members, N + 1, nx) or (N + 1, nx) for one member), controls
    ``w``, horizon ``T``, and the transcription's free states ((members, N, free, nx)) if any."""

    x: np.ndarray
    w: np.ndarray
    T: float
    free: np.ndarray | None = None


@dataclass(frozen=True)
class Options:
    exact_hessian: bool = False
    expand: bool = False  # the whole NLP expanded to SX (the ``sx`` kernel form)
    max_iter: int = 3000
    # every inequality (rate bound, path bound, terminal bounds) and the horizon relaxed by a slack
    # relative to its bound, the sum of the slacks minimised: which bounds keep the problem from a
    # solution, and by how much (Solution.violations)
    elastic: bool = False
    lbfgs_history: int = LBFGS_HISTORY
    # stop at the first iterate within FEASIBLE of every constraint whose cost is at most this (an
    # elastic solve asked only for a start that meets every bound, not for the smallest relaxation)
    stop_below: float | None = None
    mu_init: float | None = None  # ipopt_options' mu_init: a feasible start kept near the boundary
    # False: give up where IPOPT would need its restoration phase (no step from the start reduces
    # the constraint violation enough), for a solve that has a better fallback than restoration
    restoration: bool = True
    stall_iterations: int = 0  # FeasibleKeeper's window (0: STALL_ITERATIONS)


def jacobian_directions(nx: int, nc: int, nw: int) -> int:
    """Directions of one forward sweep that makes the whole constraint Jacobian (CasADi's
    ``max_num_dir`` for the NLP's functions): an interval's rows hold its node, free states and
    controls and the next interval's, so its columns need about 2 ((1 + nc) nx + nw) + 1 colours
    (the three-tank stage's shooting NLP: 67, for any number of members; a few more for an elastic
    problem's slacks). CasADi's default of 64 made that Jacobian in two sweeps, each calling every
    interval's Jacobian (jac_Phi): 99 ms a call on 9 members against 63 ms in one sweep."""
    return max(64, 2 * ((1 + nc) * nx + nw) + 9)


#: IPOPT's return statuses of a solve that an exception or a stop request cut short.
INTERRUPTED = ("NonIpopt_Exception_Thrown", "User_Requested_Stop", "Unrecoverable_Exception")


def solve(st: Study, tr: Transcription, members: list[Member], cond: Conditions, T_guess: float,
          scale: np.ndarray, warm: Start | None = None, opts: Options = Options()) -> Solution:
    """The study's NLP on transcription ``tr`` for ``members`` (controls shared), solved by IPOPT.
    A ``rate`` record holds between neighbouring intervals and from and to rest (zero) at the
    ends of the manoeuvre."""
    N = st.intervals
    nx, nm, nc, nw = scale.size, len(members), tr.free, len(st.control_axes)
    var = _Variables(
        [[ca.MX.sym(f"z{i}_{k}", nx) for k in range(N + 1)] for i in range(nm)],
        [[[ca.MX.sym(f"c{i}_{k}_{j}", nx) for j in range(nc)] for k in range(N)] for i in range(nm)],
        [ca.MX.sym(f"w{k}", nw) for k in range(N)],
        ca.MX.sym("Tn") if st.free_time else None)  # T / T_guess
    T = var.Tn * T_guess if var.Tn is not None else ca.DM(st.horizon)
    J, g, lbg, ubg, names = _assemble(st, tr, members, cond, var, T, ca.DM(scale))
    v = ca.vertcat(*[z for zi in var.Z for z in zi], *[c for ci in var.Zc for ck in ci for c in ck], *var.W,
                   *([var.Tn] if var.Tn is not None else []))
    o = nm * (N + 1) * nx + nm * N * nc * nx  # nodes, free states, then the controls
    lbx, ubx = _bounds(v.shape[0], o, N * nw, st, T_guess, var.Tn is not None)
    z0 = _start(members, scale, N, nc, warm, T_guess, var.Tn is not None, nw)
    G = ca.vertcat(*g)
    nv = v.shape[0]
    # the problem itself, for an elastic solve's answer measured on it (stats["unrelaxed"]): its cost
    # and its rows (the first of the elastic problem's) with their bounds
    own_cost, own_rows = None, (0, np.zeros(0), np.zeros(0))
    if opts.elastic:
        own_cost, own_rows = ca.Function("own_cost", [v], [J]), (G.shape[0], np.array(lbg, float), np.array(ubg, float))
        J, G, lbg, ubg, v, lbx, ubx, z0, names = _elastic(G, lbg, ubg, names, v, lbx, ubx, z0, var.Tn)
    t_build = time.perf_counter()
    options = dict(ipopt_options(opts.exact_hessian, opts.max_iter, expand=opts.expand, max_wall_s=st.max_solve_s,
                                 lbfgs_history=opts.lbfgs_history, mu_init=opts.mu_init,
                                 restoration=opts.restoration),
                   **tr.solver_options)
    options["oracle_options"] = {"max_num_dir": jacobian_directions(nx, nc, nw)}
    try:
        # a signal while CasADi builds the callback or the solver (it calls back into Python) comes
        # back as CasADi's RuntimeError: check_terminated below turns it into the signal's exit
        keeper = FeasibleKeeper(v.shape[0], G.shape[0], np.array(lbg, float), np.array(ubg, float), opts.stop_below,
                                opts.stall_iterations or STALL_ITERATIONS)
        options["iteration_callback"] = keeper
        solver = ca.nlpsol("solver", "ipopt", {"x": v, "f": J, "g": G}, options)
        t_build = time.perf_counter() - t_build
        t_start = time.perf_counter()
        # held for the whole solve, not only inside the callback: CasADi checks for signals while
        # it evaluates the NLP's functions, and a handler raising there became its
        # KeyboardInterruptException, printed as a WARNING line of its own before the CLI's one-line
        # answer; held, the signal is recorded and the next iteration's callback stops IPOPT
        with signals_held(deliver=False) as arrived:
            keeper.arrived = arrived
            res = solver(x0=z0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    finally:
        # Ctrl-C or SIGTERM inside IPOPT comes back as a return status (NonIpopt_Exception_Thrown),
        # not as the exception: an interrupted solve must never be taken for an answer
        check_terminated()
    wall = time.perf_counter() - t_start
    stats = solver.stats()
    zall, gval = np.array(res["x"]).ravel(), np.array(res["g"]).ravel()
    lb, ub = np.array(lbg), np.array(ubg)
    kept, cost = None, float(res["f"])
    if (not stats.get("success", False) and (keeper.stalled or keeper.reached or _violation(gval, lb, ub) >= FEASIBLE)
            and keeper.best is not None):
        # IPOPT left the feasible set after passing through it, or stalled: the best feasible iterate is an answer
        cost, zall, gval, kept = keeper.best

    zopt = zall[:nv]
    xs = zopt[:nm * (N + 1) * nx].reshape(nm, N + 1, nx) * scale
    Topt = float(zopt[-1] * T_guess) if var.Tn is not None else st.horizon
    viol = _violation(gval, lb, ub)
    keep: dict[str, Any] = {k: stats[k] for k in ("return_status", "success", "iter_count") if k in stats}
    if kept is not None:
        keep["feasible_iterate"] = kept
    # stopped by the keeper, not by a signal: its best feasible iterate is the answer
    if keeper.reached:
        keep["reached"] = opts.stop_below
    elif keeper.stalled:
        keep["stalled"] = {"iterations": keeper.window, "rtol": STALL_RTOL, "at_iteration": keeper.iteration}
    elif keep.get("return_status") in INTERRUPTED:  # an exception inside the solve (Ctrl-C outside the CLI)
        raise RunError(f"IPOPT was stopped ({keep['return_status']}): the solve was interrupted, nothing "
                       "of it is an answer")
    w = zopt[o:o + N * nw].reshape(N, nw) if nw > 1 else zopt[o:o + N]
    worst = relaxations(names, zall[nv:]) if opts.elastic else ()
    if own_cost is not None:  # the answer on the problem itself: its cost, and how far outside its bounds
        m, lo, hi = own_rows
        keep["unrelaxed"] = {"cost": float(own_cost(zopt)), "violation": _violation(gval[:m], lo, hi)}
    return Solution(Topt, st.start + np.linspace(0, Topt, N + 1), xs[0], w, keep,
                    cost, viol, wall, _timings(stats, t_build), members=xs,
                    member_labels=tuple(mb.label for mb in members), violations=worst)


#: A constraint violation below this is feasible (:class:`FeasibleKeeper`, ``optimize.usable``).
FEASIBLE = 1e-6


def _violation(g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    return float(np.max(np.maximum(0, np.maximum(lb - g, g - ub)))) if g.size else 0.0


#: A solve whose best feasible cost has improved by less than STALL_RTOL (relative) over the last
#: STALL_ITERATIONS iterations, every iterate of which (feasible or not) had a cost within
#: STALL_BAND (relative) of that best, is stopped there (:class:`FeasibleKeeper`): L-BFGS near a
#: degenerate optimum (many active bounds shared by the members of a robust ensemble) can wander
#: for thousands of iterations, its dual infeasibility stuck near 1e-2, without lowering the cost.
STALL_ITERATIONS = 50
STALL_RTOL = 1e-6
STALL_BAND = 1e-3


class FeasibleKeeper(ca.Callback):
    """IPOPT's iteration callback: keeps the iterate of lowest cost among those within
    :data:`FEASIBLE` of every constraint (IPOPT's iterates keep the variable bounds), so a solve
    that ends outside the feasible set after passing through it still has a feasible answer:
    ``best`` = (cost, x, g, iteration). It stops the solve (IPOPT's User_Requested_Stop, with
    ``stalled`` set) once that best cost has stalled (over ``window`` iterations, :data:`STALL_ITERATIONS`
    unless given; :data:`STALL_RTOL`),
    and (``reached`` set) at the first feasible iterate of cost at most ``stop_below`` if given."""

    def __init__(self, nx: int, ng: int, lbg: np.ndarray, ubg: np.ndarray, stop_below: float | None = None,
                 window: int = STALL_ITERATIONS):
        ca.Callback.__init__(self)
        self.window = window
        self.nx, self.ng, self.lbg, self.ubg = nx, ng, lbg, ubg
        self.stop_below = stop_below
        self.reached = False
        self.best: tuple | None = None
        self.iteration = 0
        self.bests: list[float] = []  # the best feasible cost after each iteration (inf: none yet)
        self.costs: list[float] = []  # each iterate's cost, feasible or not
        self.stalled = False
        self.arrived: list[int] = []  # signals held around the solve (nlp.solve sets the list)
        self.construct("feasible_keeper", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        # inside IPOPT: a signal's exception raised here would be printed with its traceback by
        # the binding and lost; held, it stops IPOPT and check_terminated raises it after the solve
        with signals_held(deliver=False) as arrived:
            stop = self._iterate(arg)
        return [1 if stop or arrived or self.arrived else 0]

    def _iterate(self, arg) -> bool:
        g = np.array(arg[2]).ravel()
        f = float(arg[1])
        if _violation(g, self.lbg, self.ubg) < FEASIBLE and (self.best is None or f < self.best[0]):
            self.best = (f, np.array(arg[0]).ravel().copy(), g.copy(), self.iteration)
            self.reached = self.stop_below is not None and f <= self.stop_below
        self.iteration += 1
        self.bests.append(self.best[0] if self.best is not None else np.inf)
        self.costs.append(f)
        K = self.window
        if len(self.bests) > K and np.isfinite(then := self.bests[-1 - K]):
            now = self.bests[-1]
            self.stalled = (then - now <= STALL_RTOL * max(1.0, abs(then))
                            and max(abs(c - now) for c in self.costs[-K:]) <= STALL_BAND * max(1.0, abs(now)))
        return self.stalled or self.reached


def _elastic(G, lbg, ubg, names, v, lbx, ubx, z0, Tn):
    """The elastic problem (:attr:`Options.elastic`): per inequality row a slack s >= 0 relative to
    its bound (g <= hi + |hi| s, g >= lo - |lo| s), and for a free horizon T <= horizon (1 + s),
    the sum of the slacks as the cost. Returns the problem's parts and the name of each slack."""
    lb, ub = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
    rows = [i for i in range(lb.size) if lb[i] != ub[i]]
    S = ca.MX.sym("slack", len(rows))
    ge, gl, gu, snames = [G], list(lb), list(ub), []
    for j, i in enumerate(rows):  # the row itself unbounded, its bounds as elastic rows
        gl[i], gu[i] = -np.inf, np.inf
        if np.isfinite(ub[i]):
            ge.append(G[i] - max(abs(ub[i]), 1e-12) * S[j])
            gl.append(-np.inf)
            gu.append(ub[i])
        if np.isfinite(lb[i]):
            ge.append(G[i] + max(abs(lb[i]), 1e-12) * S[j])
            gl.append(lb[i])
            gu.append(np.inf)
        snames.append(names[i])
    extra = []
    lbx, ubx = lbx.copy(), ubx.copy()
    if Tn is not None:  # the horizon's bound, elastic too
        sT = ca.MX.sym("slack_T")
        horizon = float(ubx[v.shape[0] - 1])
        ubx[v.shape[0] - 1] = np.inf
        ge.append(Tn - horizon * sT)
        gl.append(-np.inf)
        gu.append(horizon)
        extra = [sT]
        snames.append(("the horizon", "horizon", 1, ""))
    slacks = ca.vertcat(S, *extra)
    n = slacks.shape[0]
    return (ca.sum1(slacks), ca.vertcat(*ge), gl, gu, ca.vertcat(v, slacks), np.concatenate([lbx, np.zeros(n)]),
            np.concatenate([ubx, np.inf * np.ones(n)]), np.concatenate([z0, np.ones(n)]), snames)


def relaxations(names: list, slacks: np.ndarray, tol: float = 1e-4) -> tuple[tuple[str, str, float, str], ...]:
    """The bounds an elastic solve had to move by more than ``tol`` (relative), each name once with
    the factor its bound needs (1 + s; the square root for a bound on a squared ratio) and where it
    needs the most, largest first."""
    worst: dict = {}
    for (what, key, power, at), sl in zip(names, slacks, strict=True):
        if sl > tol:
            f = (1 + float(sl)) ** (1 / power)
            if f > worst.get((what, key), (1.0, ""))[0]:
                worst[(what, key)] = (f, at)
    return tuple((w, k, f, at) for (w, k), (f, at) in sorted(worst.items(), key=lambda kv: -kv[1][0]))


@dataclass(frozen=True)
class _Variables:
    """The NLP's symbols: per member the nodes ``Z`` and free states ``Zc``, the controls ``W``,
    the normalised horizon ``Tn`` (None: fixed)."""

    Z: list
    Zc: list
    W: list
    Tn: Any


def _assemble(st: Study, tr: Transcription, members: list[Member], cond: Conditions, var: _Variables, T, sc):
    """The cost and the constraints (expressions, lower and upper bounds) of the NLP, in order:
    the rate bound, then per member its start, every interval's defects and path points, its end."""
    N = st.intervals
    interval = tr.grid(st, T, N)
    g: list = []
    lbg: list = []
    ubg: list = []
    names: list = []  # per row: (what, the study key bounding it, power, where)
    prefix = ""

    def add(expr, lo, hi, name=("", ""), at=""):
        g.append(expr)
        n = expr.shape[0]
        lbg.extend(lo if isinstance(lo, list) else [lo] * n)
        ubg.extend(hi if isinstance(hi, list) else [hi] * n)
        rows = name if isinstance(name, list) else [name] * n
        # (what, key[, power]): power 2 where the row bounds a squared ratio
        names.extend((prefix + r[0], r[1], r[2] if len(r) > 2 else 1, at) for r in rows)

    def place(c, expr, at):
        add(expr, list(c.lo), list(c.hi), c.row_names(), at)

    J: Any = 0
    rest = ca.DM.zeros(len(st.control_axes))
    ext = [rest] + var.W + [rest]
    b = ca.DM(list(st.control_bounds))
    for c in cond.at("rate"):  # the rate from rest, between intervals, back to rest
        for k in range(N + 1):
            at = "from rest" if k == 0 else "back to rest" if k == N else f"from interval {k} to {k + 1} of {N}"
            place(c, c.expr((ext[k + 1] - ext[k]) * b / (T / N)), at)
    for i, mb in enumerate(members):
        prefix = f"member {mb.label}: " if len(members) > 1 else ""
        th = ca.DM(mb.theta)
        Z = var.Z[i]
        add(Z[0] * sc - ca.DM(mb.x0), 0.0, 0.0, ("the start state", ""))
        for k in range(N):
            defects, points = interval(k, Z[k] * sc, [z * sc for z in var.Zc[i][k]], Z[k + 1] * sc, var.W[k], th)
            for defect in defects:
                add(defect / sc, 0.0, 0.0, ("the dynamics (continuity of the states)", ""))
            for c in cond.at("path"):
                for xp, tp in points:
                    place(c, c.expr(xp, tp, th), f"interval {k + 1} of {N}")
        xN, tN = Z[N] * sc, st.start + T
        for c in cond.at("terminal"):
            place(c, c.expr(xN, tN, th), "the end")
        if cond.cost is not None:
            J = J + cond.cost(xN, tN, th)
    effort = sum(ca.sumsqr(var.W[k]) * (T / N) for k in range(N))
    J = J + st.effort_weight * effort
    if st.free_time:
        J = J + T
    return J, g, lbg, ubg, names


def _bounds(nv: int, o: int, nw: int, st: Study, T_guess: float, free_time: bool):
    """Variable bounds: the ``nw`` controls from ``o`` within [-1, 1], a free horizon within
    (0.05 T_guess, horizon]."""
    lbx = -np.inf * np.ones(nv)
    ubx = np.inf * np.ones(nv)
    lbx[o:o + nw] = -1.0
    ubx[o:o + nw] = 1.0
    if free_time:
        lbx[-1] = 0.05
        ubx[-1] = st.horizon / T_guess
    return lbx, ubx


def _start(members: list[Member], scale: np.ndarray, N: int, nc: int, warm: Start | None, T_guess: float,
           free_time: bool, nw: int = 1) -> np.ndarray:
    """The scaled initial point: ``warm``, or every state at its member's x0 and no control."""
    tail = [np.ones(1)] if free_time else []
    if warm is None:
        return np.concatenate([np.asarray(mb.x0) / scale for mb in members for _ in range(N + 1 + N * nc)]
                              + [np.zeros(N * nw)] + tail)
    nm, nx = len(members), scale.size
    wx = np.asarray(warm.x).reshape(nm, N + 1, nx)
    wc = np.asarray(warm.free).reshape(nm, N, nc, nx) if nc else np.zeros((0, nx))
    return np.concatenate([(wx / scale).ravel(), (wc / scale).ravel(), np.asarray(warm.w).ravel()]
                          + ([np.array([warm.T / T_guess])] if free_time else []))


def _timings(stats: dict, t_build: float) -> dict[str, Any]:
    timings: dict[str, Any] = {"build_s": t_build}
    for fn in ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l"):
        if f"n_call_{fn}" in stats and stats[f"n_call_{fn}"]:
            timings[fn] = {"calls": int(stats[f"n_call_{fn}"]), "total_s": float(stats[f"t_wall_{fn}"]),
                           "per_call_ms": 1e3 * float(stats[f"t_wall_{fn}"]) / stats[f"n_call_{fn}"]}
    return timings
