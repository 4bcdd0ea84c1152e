"""The C simulation engine against its floor, today's Python loops and MuJoCo's rollout.

    python benchmarks/bench_engine.py [--repeats 3] [--runs 200] [--out docs/benchmarks]

Measured side by side in one run, one thread, on this machine:

1. per built-in scenario and integrator, the C engine's time per right-hand side as a multiple of
   the kernel's own time (``<model>_ode`` timed in a C loop: the floor), and the Python reference
   loops (scipy's DOP853, CasADi's RK4) on the same functions;
2. ``burn`` at equal accuracy: C DOP853 and scipy's DOP853 at the scenario's tolerance, both
   measured against C DOP853 at rtol = atol = 1e-13;
3. Monte Carlo: runs per second of the built-in study in one process (one Dask worker's work),
   against runs x right-hand sides x kernel time;
4. MuJoCo's ``rollout`` (RK4, h = 0.002 s) and the engine (RK4, the same step) on the same free
   body + N spherical pendulums in uniform gravity (the peers of ``sloshgen bench``), after
   checking that both give the same trajectory over 2 s: steps per second for N = 1, 2, 5, 10, 20.

Writes ``engine.md`` and ``engine.png``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from sloshgen import dynamics, kernels, mission
from sloshgen import montecarlo as mc
from sloshgen.bench import peers, timing
from sloshgen.mission.scenario import param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.plotting import pyplot, save
from sloshgen.simulation import engine, reference

ROOT = Path(__file__).resolve().parents[1]
H = 0.002


def best(fn, repeats: int) -> float:
    """The fastest of ``repeats`` calls of ``fn``: the least disturbed measurement."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def floor(eng: engine.Engine, fns, sc, x0) -> float:
    """Seconds per call of the kernel at the scenario's initial state and inputs, in C."""
    u, p = (np.array(a.full()).ravel() for a in fns.inputs(0.0, x0, 0.0))
    ue = np.array(fns.stabilise(x0, u, p).full()).ravel()
    return min(eng.time_kernel(x0, ue, p, 200_000) for _ in range(3))


def scenarios(m, k, repeats: int, say) -> list[dict]:
    rows = []
    for name in ("burn", "switch", "coast"):
        for integ in ("rk4", "dop853"):
            sc = m.scenario(name, integrator=integ)
            fns = dynamics.scenario_functions(k.model, sc)
            x0 = dynamics.initial_state(k.model, sc, fns)
            eng = engine.prepare(k, fns.shape)
            kt = floor(eng, fns, sc, x0)
            tr = eng.run(sc, x0, fns.theta)
            t_c = best(lambda: eng.run(sc, x0, fns.theta), repeats)
            F = reference.rhs_function(k.external("ode"), fns, x0.size)
            t0 = time.perf_counter()
            ref = reference.integrate(sc, F, fns, x0)
            t_py = time.perf_counter() - t0
            n = tr.stats["rhs_evaluations"]
            diff = float(np.max(np.abs(tr.x - ref.x) / np.maximum(1.0, np.max(np.abs(ref.x), axis=0))))
            rows.append({"scenario": name, "integrator": integ, "rhs": n, "kernel_us": kt * 1e6,
                         "c_s": t_c, "c_per_rhs_us": t_c / n * 1e6, "ratio": t_c / n / kt,
                         "python_s": t_py, "speedup": t_py / t_c, "difference": diff})
            say(f"  {name:7s} {integ:7s} C {t_c:.3f} s ({rows[-1]['ratio']:.2f} x floor), "
                f"Python {t_py:.2f} s")
    return rows


def burn_accuracy(m, k, say) -> dict:
    sc = m.scenario("burn")
    fns = dynamics.scenario_functions(k.model, sc)
    x0 = dynamics.initial_state(k.model, sc, fns)
    eng = engine.prepare(k, fns.shape)
    tight = replace(sc, rtol=1e-13, atol=1e-13)
    ref = eng.run(tight, x0, fns.theta)
    t0 = time.perf_counter()
    c = eng.run(sc, x0, fns.theta)
    t_c = time.perf_counter() - t0
    F = reference.rhs_function(k.external("ode"), fns, x0.size)
    t0 = time.perf_counter()
    py = reference.integrate(sc, F, fns, x0)
    t_py = time.perf_counter() - t0
    scale = np.maximum(1.0, np.max(np.abs(ref.x), axis=0))

    def err(tr):
        return float(np.max(np.abs(tr.x - ref.x) / scale))

    # equal accuracy: the C engine at the loosest tolerance whose error does not exceed scipy's
    for tol in (sc.rtol, sc.rtol / 3, sc.rtol / 10, sc.rtol / 30, sc.rtol / 100):
        eq = replace(sc, rtol=tol, atol=tol)
        t0 = time.perf_counter()
        ce = eng.run(eq, x0, fns.theta)
        t_eq = time.perf_counter() - t0
        if err(ce) <= err(py):
            break
    out = {"rtol": sc.rtol, "c_s": t_c, "python_s": t_py, "c_error": err(c), "python_error": err(py),
           "equal_rtol": tol, "equal_s": t_eq, "equal_error": err(ce), "speedup": t_py / t_eq,
           "reference_rhs": ref.stats["rhs_evaluations"]}
    say(f"  burn at rtol {sc.rtol:g}: C {t_c:.3f} s (error {out['c_error']:.1e}), scipy {t_py:.2f} s "
        f"(error {out['python_error']:.1e}); C at rtol {tol:.2g}: {t_eq:.3f} s (error "
        f"{out['equal_error']:.1e}): {out['speedup']:.0f}x at equal accuracy")
    return out


def monte_carlo(m, runs: int, say) -> dict:
    v = m.vehicle
    study = m.dispersions()
    base = m.nominal_table(study)
    lib, digest = mc.engine_library(v, study, base)
    mc.run_batch(mc.Job(v, base, study, 0, digest), [0], lib)  # this process's engine and shape, once
    out = {}
    for threads in (1, 2):
        t0 = time.perf_counter()
        for b in mc.batches(runs, study.batch):
            rows = mc.run_batch(mc.Job(v, base, study, 0, digest, threads), b, lib)
            assert all(r["status"] == "ok" for r in rows)
        out[threads] = runs / (time.perf_counter() - t0)
    w = mc.worker(v, base, study, lib, digest)
    sc = parse_scenario(study.scenario, base, v, param_sizes(v), consistency=False)
    x0 = dynamics.initial_state(w.model, sc, w.functions)
    k = kernels.prepare(v)
    kt = floor(engine.prepare(k, w.functions.shape), w.functions, sc, x0)
    rhs = 4 * round(sc.duration / sc.step)
    res = {"runs": runs, "runs_per_s": out[1], "runs_per_s_2_threads": out[2], "rhs_per_run": rhs,
           "kernel_us": kt * 1e6, "floor_runs_per_s": 1 / (rhs * kt), "lanes": w.engine.lanes}
    res["ratio"] = res["floor_runs_per_s"] / res["runs_per_s"]
    say(f"  Monte Carlo: {out[1]:.1f} runs/s (2 threads: {out[2]:.1f}); floor {res['floor_runs_per_s']:.1f}")
    return res


def mujoco_side_by_side(ns: list[int], steps: int, repeats: int, say) -> list[dict]:
    import mujoco
    from mujoco import rollout

    rows = []
    for n in ns:
        v = timing.vehicle(n)
        k = kernels.prepare(v)
        P = peers.params_of(v)
        s = peers.random_state(P, np.random.default_rng(n))
        sg = peers.Sloshgen(k.model, None, P)
        x0 = sg.state(s)
        mj = peers.MuJoCo(P)
        q, qd = mj.coordinates(s)
        model, data = mj.model, mj.data
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        model.opt.timestep = H
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        data.qpos[:] = q
        data.qvel[:] = qd
        data.time = 0.0
        init = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, init, spec)

        def scenario(duration, output_step):
            raw = {"duration": duration, "output_step": output_step, "integrator": "rk4", "step": H,
                   "parameters": {"g": list(P.g)}}
            return parse_scenario("rollout", raw, v, param_sizes(v))

        # the same trajectory first: 2 s, compared in physical terms
        check = scenario(2.0, 2.0)
        fns = dynamics.scenario_functions(k.model, check)
        eng = engine.prepare(k, fns.shape)
        xs = eng.run(check, x0, fns.theta).x[-1]
        st, _ = rollout.rollout(model, data, init[None, :], nstep=round(2.0 / H))
        mujoco.mj_setState(model, data, st[0, -1], spec)
        o = sg.off
        E = xs[o["E"]:o["E"] + 9].reshape(3, 3, order="F")  # C^T
        dev = [np.max(np.abs(xs[o["omega"]:o["omega"] + 3] - data.qvel[3:6])),
               np.max(np.abs(E.T @ xs[o["rho_op"]:o["rho_op"] + 3] - data.qpos[0:3]))]
        for j, t in enumerate(v.tanks):
            d_sg = (xs[o[f"r_{t.name}"]:o[f"r_{t.name}"] + 3] - P.rho_pd[j]) / P.l[j]
            qj = data.qpos[7 + 4 * j: 11 + 4 * j]
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, qj)
            dev.append(np.max(np.abs(d_sg - R.reshape(3, 3) @ P.n[j])))
        # then the speed: `steps` RK4 steps each, interleaved, the best of `repeats`
        long = scenario(steps * H, 50 * H)
        fl = dynamics.scenario_functions(k.model, long)
        t_sg, t_mj = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            eng.run(long, x0, fl.theta)
            t_sg.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            rollout.rollout(model, data, init[None, :], nstep=steps)
            t_mj.append(time.perf_counter() - t0)
        row = {"n": n, "agreement": float(max(dev)), "sloshgen_steps_per_s": steps / min(t_sg),
               "mujoco_steps_per_s": steps / min(t_mj)}
        row["ratio"] = row["sloshgen_steps_per_s"] / row["mujoco_steps_per_s"]
        rows.append(row)
        say(f"  N = {n:2d}: agree to {row['agreement']:.1e}; sloshgen {row['sloshgen_steps_per_s']:.0f} "
            f"steps/s, MuJoCo {row['mujoco_steps_per_s']:.0f} steps/s: {row['ratio']:.1f}x")
    return rows


def write(res: dict, out: Path) -> None:
    plt = pyplot()

    out.mkdir(parents=True, exist_ok=True)
    L = ["# The C simulation engine: against its floor, the Python loops and MuJoCo", "",
         f"Measured by `benchmarks/bench_engine.py` in one run on {res['machine']}, one thread, "
         f"gcc {res['cflags']}. Regenerate with `python benchmarks/bench_engine.py`.", "",
         "## Per scenario: time per right-hand side against the kernel's own (the floor)", "",
         "| scenario | integrator | RHS | kernel [us] | C engine [s] | per RHS [us] | x floor | "
         "Python loop [s] | speed-up | C vs Python |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["scenarios"]:
        L.append(f"| {r['scenario']} | {r['integrator']} | {r['rhs']} | {r['kernel_us']:.3f} | {r['c_s']:.4f} | "
                 f"{r['c_per_rhs_us']:.3f} | {r['ratio']:.2f} | {r['python_s']:.2f} | {r['speedup']:.0f}x | "
                 f"{r['difference']:.1e} |")
    b = res["burn"]
    L += ["", "C vs Python: largest difference of the states, per component scaled by its largest "
          "magnitude (0: the same bits).", "",
          f"## `burn` at equal accuracy (rtol = atol = {b['rtol']:g})", "",
          "| integrator | time [s] | error against C DOP853 at 1e-13 |", "|---|---|---|",
          f"| C engine DOP853 | {b['c_s']:.4f} | {b['c_error']:.2e} |",
          f"| scipy DOP853 (the Python path before the engine) | {b['python_s']:.2f} | {b['python_error']:.2e} |",
          f"| C engine DOP853 at rtol = atol = {b['equal_rtol']:.2g} | {b['equal_s']:.4f} | {b['equal_error']:.2e} |",
          "", "The same algorithm at the same tolerance: the two runs differ by round-off in their dot "
          "products, which changes the step sequence and so the error at the level of the tolerance. "
          f"At equal accuracy (the C engine at the loosest tolerance whose error is at most scipy's) "
          f"the engine is **{b['speedup']:.0f}x** faster.", ""]
    mcr = res["montecarlo"]
    L += ["## Monte Carlo (the built-in study, one process)", "",
          f"{mcr['runs']} runs of {mcr['rhs_per_run']} right-hand sides each: **{mcr['runs_per_s']:.1f} runs/s** "
          f"on one thread ({mcr['runs_per_s_2_threads']:.1f} on two), all Python work of a run (sampling, "
          "validation, initial state, outputs) included. The kernel alone, one run per call, runs x right-hand "
          f"sides x its time ({mcr['kernel_us']:.3f} us), would allow {mcr['floor_runs_per_s']:.1f} runs/s; "
          f"a batch integrates {mcr['lanes']} runs per RK4 step (lanes.c, docs/simulation.md), so its "
          "engine is not bound by that figure.", "",
          "## MuJoCo's rollout and the engine, RK4 at h = 0.002 s, one thread", "",
          "The same free body + N spherical pendulums in uniform gravity (the peer model of "
          "`sloshgen bench`), from the same random state; agreement: largest difference of body rate, "
          "position of p and rod directions after 2 s.", "",
          "| N | agreement | sloshgen [steps/s] | MuJoCo rollout [steps/s] | ratio |", "|---|---|---|---|---|"]
    for r in res["mujoco"]:
        L.append(f"| {r['n']} | {r['agreement']:.1e} | {r['sloshgen_steps_per_s']:.0f} | "
                 f"{r['mujoco_steps_per_s']:.0f} | {r['ratio']:.1f}x |")
    L += ["", "![engine](engine.png)", ""]
    (out / "engine.md").write_text("\n".join(L))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    labels = [f"{r['scenario']}\n{r['integrator']}" for r in res["scenarios"]]
    ax[0].bar(labels, [r["ratio"] for r in res["scenarios"]])
    ax[0].axhline(1.0, color="k", lw=0.8)
    ax[0].set_ylabel("time per RHS / kernel time")
    ax[0].set_title("C engine against its floor")
    ns = [r["n"] for r in res["mujoco"]]
    ax[1].plot(ns, [r["sloshgen_steps_per_s"] for r in res["mujoco"]], "o-", label="sloshgen engine")
    ax[1].plot(ns, [r["mujoco_steps_per_s"] for r in res["mujoco"]], "s-", label="MuJoCo rollout")
    ax[1].set_xlabel("pendulums N")
    ax[1].set_ylabel("RK4 steps per second")
    ax[1].set_yscale("log")
    ax[1].legend()
    ax[1].set_title("RK4, h = 0.002 s, one thread")
    fig.tight_layout()
    save(fig, out / "engine.png", dpi=100)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--steps", type=int, default=20000, help="RK4 steps of the MuJoCo comparison")
    ap.add_argument("--pendulums", default="1,2,5,10,20", help="N of the MuJoCo comparison")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    args = ap.parse_args()
    m = mission.load()
    k = kernels.prepare(m.vehicle)
    say = print
    say("scenarios:")
    res = {"machine": f"{platform.processor() or platform.machine()}, Python {sys.version.split()[0]}",
           "cflags": f"{engine.emit.C_BACKEND.cflags} {engine.emit.C_BACKEND.opt_primal}"}
    res["scenarios"] = scenarios(m, k, args.repeats, say)
    res["burn"] = burn_accuracy(m, k, say)
    res["montecarlo"] = monte_carlo(m, args.runs, say)
    say("MuJoCo rollout:")
    res["mujoco"] = mujoco_side_by_side([int(a) for a in args.pendulums.split(",")], args.steps, args.repeats, say)
    write(res, Path(args.out))
    print(f"wrote {args.out}/engine.md, engine.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
