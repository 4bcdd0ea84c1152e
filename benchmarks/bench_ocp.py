"""Optimal control: the compiled intervals versus the compiled kernel, CasADi SX, MX and rockit,
side by side in one run.

    python benchmarks/bench_ocp.py [--study slew] [--repeats 3] [--rockit-repeats 1] [--grids 30,60,120]
                                   [--exact-max 60] [--out docs/benchmarks]

For each kernel form (``compiled``: every shooting interval and its Jacobian as generated C;
``external``: the compiled ODE kernel with its generated derivatives in an MX graph; ``sx``: the
NLP expanded to SX; ``mx``: an MX graph calling the SX ODE function) it solves the same study,
interleaving the forms across repeats so machine drift cancels, and reports NLP build time, solve
time, IPOPT iterations and the time per evaluation of the constraints and their Jacobian. It also
times the ODE and its Jacobian alone (one call evaluated 2000 times through ``map``, so Python's
overhead is not what is measured). Medians of the repeats, with the spread (half the range).

rockit (the CasADi-based optimal-control toolkit, the ``bench`` extra) solves the identical problem
in the same run: the same SX right-hand side (the project's model with the scenario's inputs),
multiple shooting with the same intervals and RK4 substeps, the same state and time scaling,
bounds (path bound on rockit's integrator grid, rate bounds between intervals and from and to
rest), cost, warm start (the rigid programme's nodes) and IPOPT options; as rockit's MX graph, its
NLP expanded to SX, and expanded with the exact Hessian. Its optimum is replayed through the
simulator's RK4 (nodes against the replay) and compared with the project's T*.

The grid sweep solves each grid by shooting and then by the second transcription, Radau IIA
collocation (``transcription = "radau"``), from the shooting optimum with L-BFGS and with the
compiled exact Hessian, and on the study's own grid once more with the exact Hessian from the rigid
programme (collocation standing alone). Writes ``ocp.md`` and ``ocp.png``.
"""

from __future__ import annotations

import argparse
import gc
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from sloshgen import mission, ocp
from sloshgen.codegen.model import default_values, pack
from sloshgen.mission.studies import STUDIES
from sloshgen.ocp import interval
from sloshgen.plotting import pyplot, save

ROOT = Path(__file__).resolve().parents[1]

KINDS = ("compiled", "external", "mx", "sx")
ROCKIT = {"rockit mx": {}, "rockit sx": {"expand": True}, "rockit sx exact": {"expand": True, "exact": True}}


def med(xs):
    return statistics.median(xs), (max(xs) - min(xs)) / 2


def ode_timings(s: ocp.Problem, batch: int = 2000) -> dict:
    m = s.model
    d = default_values(s.vehicle)
    x = np.array(pack(m.layout_x, d["x"]))
    u = np.array(pack(m.layout_u, d["u"]))
    p = np.array(pack(m.layout_p, d["p"]))
    X = np.tile(x[:, None], batch) * (1 + 1e-3 * np.random.default_rng(0).normal(size=(x.size, batch)))
    ode = s.ode
    if s.kernel == "mx":  # an MX function around the SX one: the call node CasADi's MX graph sees
        xs, us, ps = (ca.MX.sym(n, k) for n, k in (("x", x.size), ("u", u.size), ("p", p.size)))
        ode = ca.Function("ode_mx", [xs, us, ps], [s.ode(xs, us, ps)])
    jac = ode.jacobian()
    out = {}
    for name, f, args in (("ode", ode, (X, u, p)),
                          ("jac", jac, (X, u, p, np.zeros((x.size, batch))))):
        fm = f.map(batch)
        fm(*args)  # warm up
        t0 = time.perf_counter()
        fm(*args)
        out[name] = (time.perf_counter() - t0) / batch * 1e9
    return out


def rockit_solve(s: ocp.Problem, rigid: ocp.Solution, expand: bool = False, exact: bool = False) -> dict:
    """The study's slosh-aware problem written in rockit (its own transcription of the same
    problem: see the module's docstring), solved; T*, IPOPT's statistics, build and solve times,
    and the optimum as an :class:`ocp.Solution` for the replay."""
    from rockit import FreeTime, MultipleShooting, Ocp

    st = s.study
    mo = s.model
    nx, N = mo.layout_x.size, st.intervals
    F, _ = interval.rhs(s.ode, ocp.control_inputs(s), s.functions.shape.stabilise, nx, s.functions.theta.size)
    warm_x = ocp.initial_guess_from(s, ocp.interval_function(s), rigid.w, rigid.T)
    t_start = time.perf_counter()
    o = Ocp(t0=st.start, T=FreeTime(rigid.T), scale=rigid.T)
    x = o.state(nx, scale=ca.DM(ocp.state_scale(mo, warm_x)))
    w = o.control()
    th = ca.DM(s.functions.theta)
    o.set_der(x, F(o.t, x, w, th))
    o.subject_to(o.at_t0(x) == ca.DM(s.x0))
    o.subject_to(-1 <= (w <= 1))
    xT, tT = o.at_tf(x), st.start + o.T
    for c in ocp.study_constraints(s):  # the project's records; the rate bound below in rockit's terms
        if c.where == "terminal" and c.equality:
            o.subject_to(c.expr(xT, tT, th) == 0)
        elif c.where == "terminal":
            o.subject_to(ca.DM(list(c.lo)) <= (c.expr(xT, tT, th) <= ca.DM(list(c.hi))))
        elif c.where == "path":
            o.subject_to(c.expr(x, o.t, th) <= ca.DM(list(c.hi)), grid="integrator", include_first=False)
    if st.rate_bound is not None:
        r, b, dt = st.rate_bound, st.bound, o.T / N
        o.subject_to(-r <= ((o.next(w) - w) * b / dt <= r), include_last=False)
        o.subject_to(-r <= (o.at_t0(w) * b / dt <= r))
        o.subject_to(-r <= (o.at_tf(w) * b / dt <= r))
    o.subject_to(0.05 * rigid.T <= (o.T <= st.horizon))  # the bounds of the project's NLP on T
    o.add_objective(o.T)
    o.add_objective(st.effort_weight * o.integral(w ** 2, grid="control"))
    o.method(MultipleShooting(N=N, M=st.substeps, intg="rk"))
    o.solver("ipopt", {**ocp.ipopt_options(exact, 3000, expand=expand), "print_time": True})  # t_wall_total
    o.set_initial(x, warm_x.T)
    o.set_initial(w, np.asarray(rigid.w))
    o.set_initial(o.T, rigid.T)
    sol = o.solve_limited()  # a failed solve is a row of the table, not an exception
    total = time.perf_counter() - t_start
    stats = sol.stats
    T = float(sol.value(o.T))
    xs = np.asarray(sol.sample(x, grid="control")[1])
    ws = np.asarray(sol.sample(w, grid="control")[1]).ravel()[:N]
    solve_s = float(stats["t_wall_total"])
    return {"T": T, "iters": int(stats["iter_count"]), "status": stats["return_status"],
            "solve": solve_s, "build": total - solve_s,
            "solution": ocp.Solution(T, st.start + np.linspace(0, T, N + 1), xs, ws, {}, 0.0, 0.0, solve_s)}


def rockit_version() -> str:
    from importlib.metadata import version

    return version("rockit-meco")


def interval_timings(s: ocp.Problem, batch: int = 300) -> dict:
    """us per call of the compiled interval and of its Jacobian (through ``map``)."""
    Phi = ocp.interval_function(s)
    st = s.study
    args = [st.start + 0.1, 0.2, s.x0, 0.3, s.functions.theta]
    A = [np.tile(np.atleast_1d(np.asarray(a, dtype=float))[:, None], batch) for a in args]
    xf, inner = (np.array(o) for o in Phi(*args))
    jac = Phi.jacobian()
    out = {}
    for name, f, fa in (("Phi", Phi, A), ("jac_Phi", jac, A + [np.tile(xf, batch), np.tile(inner, batch)])):
        fm = f.map(batch)
        fm(*fa)
        t0 = time.perf_counter()
        fm(*fa)
        out[name] = (time.perf_counter() - t0) / batch * 1e6
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="slew", choices=list(STUDIES))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rockit-repeats", type=int, default=1,
                    help="repeats of each rockit variant (0: leave rockit out; its MX variant takes minutes)")
    ap.add_argument("--grids", default="30,60,120", help="interval counts of the grid sweep (compiled "
                    "intervals, L-BFGS), comma-separated; empty: none")
    ap.add_argument("--exact-max", type=int, default=60,
                    help="largest grid of the sweep solved by collocation with the exact Hessian too")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    args = ap.parse_args()
    m = mission.load()
    v, st = m.vehicle, m.study(args.study)
    setups = {k: ocp.setup(v, st, k) for k in KINDS}
    t0 = time.perf_counter()
    ocp.interval_function(setups["compiled"])  # generate and compile (or load from the cache)
    interval_build = time.perf_counter() - t0
    rigid = ocp.solve_rigid(setups["compiled"])
    rows = {k: {"build": [], "solve": [], "iters": [], "g": [], "jac_g": [], "ode": [], "jac": [],
                "T": []} for k in KINDS}
    rock = {k: {"build": [], "solve": [], "iters": [], "T": [], "status": [], "replay": [], "paired": []}
            for k in (ROCKIT if args.rockit_repeats > 0 else [])}
    for rep in range(args.repeats):
        for k in KINDS:
            sol, _ = ocp.solve(setups[k], rigid)
            r = rows[k]
            r["build"].append(sol.timings["build_s"])
            r["solve"].append(sol.solve_s)
            r["iters"].append(sol.stats["iter_count"])
            r["g"].append(sol.timings["nlp_g"]["per_call_ms"])
            r["jac_g"].append(sol.timings["nlp_jac_g"]["per_call_ms"])
            r["T"].append(sol.T)
            if k != "compiled":  # the compiled form calls intervals, timed below
                t = ode_timings(setups[k])
                r["ode"].append(t["ode"])
                r["jac"].append(t["jac"])
            print(f"[{rep + 1}/{args.repeats}] {k}: solve {sol.solve_s:.2f} s, {sol.stats['iter_count']} "
                  f"iterations, {sol.stats['return_status']}, T = {sol.T:.9f}", file=sys.stderr)
    iv = interval_timings(setups["compiled"])
    ours_replay = ocp.replay(setups["compiled"], ocp.solve(setups["compiled"], rigid)[0], "rk4")
    grids = [int(a) for a in args.grids.split(",") if a.strip()]
    sweep = []
    colloc = []  # (intervals, hessian, start, solution, shooting solution)
    builds: dict[str, float] = {}
    for n in grids:  # finer grids: the same study, the compiled intervals (one build: same shape)
        sg = ocp.setup(v, replace(st, intervals=n), "compiled")
        rg = ocp.solve_rigid(sg)
        sol, _ = ocp.solve(sg, rg)
        sweep.append((n, sol))
        print(f"grid {n}: solve {sol.solve_s:.2f} s, {sol.stats['iter_count']} iterations, "
              f"{sol.stats['return_status']}, T = {sol.T:.6f}", file=sys.stderr)
        # the second transcription on the same grid, from the shooting optimum (as `optimize` runs
        # it), with L-BFGS and, up to --exact-max, with the compiled exact Hessian
        for hess in ("limited-memory", "exact"):
            if hess == "exact" and n > args.exact_max:
                continue
            sr = replace(sg, study=replace(sg.study, transcription="radau", hessian=hess))
            tb = time.perf_counter()
            ocp.collocation_function(sr)
            builds.setdefault(hess, time.perf_counter() - tb)
            starts = [("shooting optimum", sol)] + ([("rigid programme", None)] if n == st.intervals and
                                                     hess == "exact" else [])
            for label, warm in starts:
                cs, _ = ocp.solve(sr, rg, warm=warm)
                colloc.append((n, hess, label, cs, sol))
                print(f"grid {n}: radau {hess} from the {label}: solve {cs.solve_s:.2f} s, "
                      f"{cs.stats['iter_count']} iterations, {cs.stats['return_status']}, T = {cs.T:.6f}",
                      file=sys.stderr)
    # rockit after the project's own solves and the sweep: its exact-Hessian NLP holds gigabytes,
    # which slows whatever runs after it in this process
    for rep in range(args.rockit_repeats):
        for k, kw in ROCKIT.items():
            if k not in rock:
                continue
            print(f"[rockit {rep + 1}/{args.rockit_repeats}] {k}: transcribing and solving", file=sys.stderr)
            # the machine's speed drifts by up to 2 x over minutes (other tenants): each rockit solve
            # is paired with one of ours just before it, and the ratio is the median of the pairs'
            # the last variant's NLP (gigabytes for the exact Hessian) collected first: its objects
            # slowed the next solve in this process, ours more than rockit's
            gc.collect()
            mine, _ = ocp.solve(setups["compiled"], rigid)
            gc.collect()
            res = rockit_solve(setups["compiled"], rigid, **kw)
            r = rock[k]
            for n in ("build", "solve", "iters", "T", "status"):
                r[n].append(res[n])
            r["paired"].append(res["solve"] / mine.solve_s)
            if rep == 0:  # the nodes of rockit's optimum against the simulator's RK4 replay
                rp = ocp.replay(setups["compiled"], res["solution"], "rk4")
                r["replay"].append(rp.metrics.get("max_node_difference", float("nan")))
            print(f"[rockit {rep + 1}/{args.rockit_repeats}] {k}: compiled just before {mine.solve_s:.2f} s; "
                  f"build {res['build']:.2f} s, "
                  f"solve {res['solve']:.2f} s, {res['iters']} iterations, {res['status']}, "
                  f"T = {res['T']:.9f}", file=sys.stderr)

    ours = rows["compiled"]
    base = statistics.median(ours["solve"])
    lines = [f"<!-- Generated by benchmarks/bench_ocp.py; study {args.study}, {args.repeats} repeats. -->",
             "", f"Study `{args.study}` ({st.intervals} intervals x {st.substeps} RK4 steps, "
             f"{setups['compiled'].model.layout_x.size} states), IPOPT with L-BFGS; machine: "
             f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}, "
             f"CasADi {ca.__version__}. Median ± half range of {args.repeats} interleaved repeats.", "",
             "| kernel | build NLP [s] | solve [s] | solve / compiled | iterations | g [ms/call] | "
             "jac_g [ms/call] | ODE [ns/call] | ODE Jacobian [ns/call] | T* [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for k in KINDS:
        r = rows[k]
        fmt = {n: med(r[n]) for n in ("build", "solve", "g", "jac_g")}
        ode = (f"{med(r['ode'])[0]:.0f} ± {med(r['ode'])[1]:.0f} | {med(r['jac'])[0]:.0f} ± {med(r['jac'])[1]:.0f}"
               if r["ode"] else "(intervals) | (intervals)")
        lines.append(
            f"| {k} | {fmt['build'][0]:.2f} ± {fmt['build'][1]:.2f} | {fmt['solve'][0]:.2f} ± "
            f"{fmt['solve'][1]:.2f} | {fmt['solve'][0] / base:.1f} | {int(statistics.median(r['iters']))} | "
            f"{fmt['g'][0]:.2f} ± {fmt['g'][1]:.2f} | {fmt['jac_g'][0]:.1f} ± {fmt['jac_g'][1]:.1f} | "
            f"{ode} | {statistics.median(r['T']):.9f} |")
    lines += ["", f"`compiled`: one interval (Phi, {st.substeps} RK4 steps) {iv['Phi']:.1f} us per call, "
              f"its Jacobian (jac_Phi) {iv['jac_Phi']:.1f} us per call; generating and compiling "
              f"the interval library took {interval_build:.1f} s in this run (0 when cached)."]
    if rock:
        lines += ["", f"The same problem in rockit {rockit_version()}, same run, {args.rockit_repeats} "
                  "repeat(s) of each variant (build: transcription and NLP construction; replay: largest "
                  "node difference against the simulator's RK4, scaled; solve / compiled: the median "
                  "over the repeats of the ratio to a compiled solve run just before it):", "",
                  "| variant | build [s] | solve [s] | solve / compiled | iterations | status | T* [s] | "
                  "T* - compiled T* [s] | replay |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        Tc = statistics.median(ours["T"])
        lines.append(f"| sloshgen compiled | {med(ours['build'])[0]:.2f} | {base:.2f} | 1.0 | "
                     f"{int(statistics.median(ours['iters']))} | Solve_Succeeded | {Tc:.9f} | 0 | "
                     f"{ours_replay.metrics.get('max_node_difference', float('nan')):.1e} |")
        for k, r in rock.items():
            b, sv = med(r["build"]), med(r["solve"])
            T = statistics.median(r["T"])
            lines.append(f"| {k} | {b[0]:.2f} ± {b[1]:.2f} | {sv[0]:.2f} ± {sv[1]:.2f} | "
                         f"{statistics.median(r['paired']):.1f} | "
                         f"{int(statistics.median(r['iters']))} | {r['status'][0]} | {T:.9f} | {T - Tc:+.1e} | "
                         f"{r['replay'][0]:.1e} |")
    if sweep:
        lines += ["", "Finer grids, compiled intervals with L-BFGS (one solve each, same run):", "",
                  "| intervals | solve [s] | iterations | ms per iteration | jac_g [ms/call] | status | T* [s] |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for n, sol in sweep:
            it = sol.stats["iter_count"]
            jac = sol.timings["nlp_jac_g"]["per_call_ms"]
            lines.append(f"| {n} | {sol.solve_s:.2f} | {it} | {1e3 * sol.solve_s / max(it, 1):.1f} | "
                         f"{jac:.1f} | {sol.stats['return_status']} | {sol.T:.6f} |")
    if colloc:
        lines += ["", f"Radau IIA collocation (degree {st.degree}) on the same grids, compiled right-hand side "
                  "with its Jacobian and, for the exact Hessian, its adjoint's Jacobian (library build "
                  + ", ".join(f"{h} {b:.1f} s" for h, b in builds.items()) + " in this run, 0 when cached); "
                  "one solve each, same run:", "",
                  "| intervals | Hessian | start | solve [s] | iterations | ms per iteration | jac_g [ms/call] | "
                  "hess_l [ms/call] | status | T* [s] | T* - shooting T* [s] |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for n, hess, label, cs, sh in colloc:
            it = cs.stats["iter_count"]
            hl = cs.timings.get("nlp_hess_l", {}).get("per_call_ms")
            lines.append(f"| {n} | {hess} | {label} | {cs.solve_s:.2f} | {it} | {1e3 * cs.solve_s / max(it, 1):.1f} | "
                         f"{cs.timings['nlp_jac_g']['per_call_ms']:.1f} | {'' if hl is None else f'{hl:.1f}'} | "
                         f"{cs.stats['return_status']} | {cs.T:.6f} | {cs.T - sh.T:+.1e} |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ocp.md").write_text(text)
    plt = pyplot()

    names = list(KINDS) + list(rock)
    solves = [statistics.median(rows[k]["solve"]) if k in rows else statistics.median(rock[k]["solve"]) for k in names]
    builds = [statistics.median(rows[k]["build"]) if k in rows else statistics.median(rock[k]["build"]) for k in names]
    fig, ax = plt.subplots(1, 3, figsize=(17, 3.8))
    colors = ["tab:green"] + ["tab:orange"] * (len(KINDS) - 1) + ["tab:blue"] * len(rock)
    ax[0].bar(names, solves, color=colors)
    ax[0].set_ylabel("IPOPT solve [s]")
    ax[0].set_yscale("log")
    ax[1].bar(names, builds, color=colors)
    ax[1].set_ylabel("build NLP [s]")
    ax[1].set_yscale("log")
    for a in ax[:2]:
        a.tick_params(axis="x", rotation=30, labelsize=8)
    if sweep:
        ax[2].plot([n for n, _ in sweep], [sol.solve_s for _, sol in sweep], "o-", color="tab:green",
                   label="shooting, L-BFGS")
    for hess, style in (("limited-memory", "s-"), ("exact", "^-")):
        pts = [(n, cs.solve_s) for n, h, label, cs, _ in colloc if h == hess and label == "shooting optimum"]
        if pts:
            ax[2].plot(*zip(*pts), style, label=f"Radau, {hess} (from the shooting optimum)")
    ax[2].set_xlabel("intervals")
    ax[2].set_ylabel("IPOPT solve [s]")
    ax[2].set_yscale("log")
    ax[2].legend(fontsize=8)
    fig.suptitle(f"study {args.study}: sloshgen's forms (green: compiled intervals) and rockit (blue), same problem")
    fig.tight_layout()
    save(fig, out / "ocp.png", dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
