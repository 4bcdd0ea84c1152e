"""Monte Carlo throughput: runs per second on Dask with 1 and 2 workers against a plain loop.

    python benchmarks/bench_montecarlo.py [--runs 200] [--repeats 3] [--command-runs 1000] [--out docs/benchmarks]

1. The whole command, a fresh interpreter each: ``sloshgen montecarlo --runs 1000 --no-plots``
   serially (``--workers 0``) and on 1 and 2 Dask workers, start-up included: runs per second
   and per worker.
2. Where a run's time goes, the serial study timed by phase in this process: sampling,
   validating and starting each run (Python), the C engine, the outputs and metrics along each
   trajectory, writing the batches, the rest (reading them back, the table).
3. The same batches of the built-in ``[montecarlo]`` study run serially in this process (no
   Dask) and on a ``LocalCluster`` of 1 and 2 single-threaded worker processes, interleaved
   across repeats; cluster start-up excluded and reported apart. Dask's overhead is the 1-worker
   time over the serial time.

Writes ``montecarlo.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sloshgen import mission
from sloshgen import montecarlo as mc
from sloshgen.montecarlo import batch as mc_batch
from sloshgen.montecarlo import study as mc_study
from sloshgen.simulation.engine import Engine

ROOT = Path(__file__).resolve().parents[1]

def whole_command(runs: int, workers: int) -> float:
    """Wall time of ``sloshgen montecarlo --runs runs --workers workers --no-plots`` in a fresh
    interpreter (bytecode written, the caches warm)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    exe = shutil.which("sloshgen") or "sloshgen"
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([exe, "montecarlo", "--runs", str(runs), "--workers", str(workers), "--out",
                        str(Path(tmp) / "mc"), "--quiet", "--no-plots"], check=True, env=env,
                       stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0


def phases(m, runs: int) -> dict[str, float]:
    """Seconds of each phase of a serial study of ``runs`` runs in this process."""
    spent = {"engine": 0.0, "integrate": 0.0, "batch": 0.0, "write": 0.0}

    def timed(key, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t0
        return wrapper

    saved = (Engine.run_batch, mc_batch.integrate_batch, mc_study.run_batch, mc_study.write_table)
    Engine.run_batch = timed("engine", saved[0])  # type: ignore[method-assign]
    mc_batch.integrate_batch = timed("integrate", saved[1])
    mc_study.run_batch = timed("batch", saved[2])
    mc_study.write_table = timed("write", saved[3])
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            mc.monte_carlo(m, Path(tmp) / "mc", runs=runs, resources=mc.Resources(workers=0)).write(plots=False)
            total = time.perf_counter() - t0
    finally:
        Engine.run_batch, mc_batch.integrate_batch, mc_study.run_batch, mc_study.write_table = saved  # type: ignore[method-assign]
    out = {"sampling, validating and starting the runs": spent["integrate"] - spent["engine"],
           "the C engine": spent["engine"], "outputs and metrics": spent["batch"] - spent["integrate"],
           "writing the batches": spent["write"]}
    out["the rest (engine library, reading back, the table)"] = total - sum(out.values())
    out["total"] = total
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--command-runs", type=int, default=1000)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    m = mission.load()
    v = m.vehicle
    whole_command(20, 0)  # the caches warm
    # interleaved (0, 1, 2, 0, 1, 2, ...): a shared machine's speed drifts over minutes, and one
    # configuration's repeats in a row would all land in one phase of it
    walls: dict[int, list[float]] = {0: [], 1: [], 2: []}
    for _ in range(args.repeats):
        for w in walls:
            walls[w].append(whole_command(args.command_runs, w))
    command = {w: min(t) for w, t in walls.items()}
    for w, t in command.items():
        print(f"whole command, workers {w}: {t:.2f} s", file=sys.stderr)
    split = phases(m, args.command_runs)
    study = m.dispersions()
    base = m.nominal_table(study)
    lib, digest = mc.engine_library(v, study, base)
    mc.run_batch(mc.Job(v, base, study, 0, digest), [0], lib)  # warm this process's caches
    clusters = {}
    startup = {}
    for n in (1, 2):
        t0 = time.perf_counter()
        cl = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        c = Client(cl)
        c.run(mc.run_batch, mc.Job(v, base, study, 0, digest), [0], lib)  # every worker loads its engine
        startup[n] = time.perf_counter() - t0
        clusters[n] = (cl, c)
    times = {"serial": [], 1: [], 2: []}
    for rep in range(args.repeats):
        for mode in ("serial", 1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                client = None if mode == "serial" else clusters[mode][1]
                t0 = time.perf_counter()
                o = mc.execute(mc.Job(v, base, study, rep, digest), args.runs, Path(tmp), lib, client=client)
                times[mode].append(time.perf_counter() - t0)
                assert len(o.rows) == args.runs
            print(f"[{rep + 1}/{args.repeats}] {mode}: {times[mode][-1]:.2f} s", file=sys.stderr)
    for cl, c in clusters.values():
        c.close()
        cl.close()
    med = {m: statistics.median(t) for m, t in times.items()}
    spread = {m: (max(t) - min(t)) / 2 for m, t in times.items()}
    n = args.command_runs
    lines = [f"<!-- Generated by benchmarks/bench_montecarlo.py; {args.runs} runs, batch {study.batch}, "
             f"{args.repeats} repeats. -->", "",
             f"The whole command, `sloshgen montecarlo --runs {n} --no-plots` of the built-in study in a "
             f"fresh interpreter, start-up (imports, the engine library, Dask's cluster) included; best of "
             f"{args.repeats} interleaved repeats, and the range of all of them (this machine is shared: its "
             "speed drifts over minutes):", "",
             "| `--workers` | wall [s] | runs/s | runs/s per worker | all repeats [s] |",
             "| --- | --- | --- | --- | --- |"]
    for w, t in command.items():
        lines.append(f"| {w}{' (serial, no Dask)' if w == 0 else ''} | {t:.2f} | {n / t:.1f} | "
                     f"{n / t / max(w, 1):.1f} | {min(walls[w]):.2f}-{max(walls[w]):.2f} |")
    lines += ["", f"Where the time of a serial study of {n} runs goes (in one process, timed by phase):", "",
              "| phase | [s] | per run [ms] | share |", "| --- | --- | --- | --- |"]
    for k, t in split.items():
        lines.append(f"| {k} | {t:.2f} | {1e3 * t / n:.2f} | {t / split['total']:.0%} |")
    lines += ["",
             f"{args.runs} runs of scenario `{study.scenario}` ({study.overrides}), batches of {study.batch}; "
             f"{platform.machine()}, CPython {platform.python_version()}. Median ± half range of "
             f"{args.repeats} interleaved repeats; cluster start-up excluded.", "",
             "| execution | wall [s] | runs/s | vs serial |", "| --- | --- | --- | --- |"]
    for m, label in (("serial", "plain loop, this process"), (1, "Dask LocalCluster, 1 worker"),
                     (2, "Dask LocalCluster, 2 workers")):
        lines.append(f"| {label} | {med[m]:.2f} ± {spread[m]:.2f} | {args.runs / med[m]:.1f} | "
                     f"{med['serial'] / med[m]:.2f} |")
    lines += ["", f"Dask overhead (1 worker / serial): {med[1] / med['serial']:.3f}; "
              f"cluster start-up: {startup[1]:.1f} s (1 worker), {startup[2]:.1f} s (2 workers)."]
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "montecarlo.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
