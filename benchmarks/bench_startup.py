"""What a user waits for around the kernels: the command line's start and a warm simulation, measured
in one run on this machine (the kernel and engine caches warm: the first repeat fills them).

    python benchmarks/bench_startup.py [--repeats 5] [--no-verify] [--out docs/benchmarks]

1. wall time of whole commands as a user types them (a fresh interpreter each, bytecode written
   as a user's Python writes it): the interpreter alone, ``--version``, ``--help``,
   ``simulate --no-plots`` and ``simulate`` of the built-in burn, best of the repeats, and
   ``verify --quiet`` once (about 40 s; ``--no-verify`` leaves it out);
2. a profile of each runtime command's wall time (simulate, montecarlo, linearize, fmu, optimize)
   in a fresh interpreter: importing what it uses, finding or building its compiled code
   (:func:`sloshgen.kernels.prepare`, :func:`sloshgen.kernels.ensure` and the renderers), writing
   (inside :class:`sloshgen.staging.Staging`), and the rest, its computation;
3. the same simulation as library calls in one process, broken down: importing, loading the
   mission, a first ``simulate`` (the caches warm), a second one (what a sweep from Python pays per
   run), the integration alone, writing the outputs without plots, the plots alone;
4. cvodes against dop853 on the built-in burn at the same tolerance (the integration alone, and the
   largest difference of the states).

Writes ``startup.md``, so a regression shows where it is.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    """The environment of a user's shell: bytecode written (a CI's PYTHONDONTWRITEBYTECODE would
    charge every command with compiling sloshgen's modules)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def command(args: list[str], repeats: int, cwd: Path, python: list[str] | None = None) -> float:
    """Best wall time of ``sloshgen ARGS`` (or of ``python``'s own arguments) in a fresh interpreter."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *(python or ["-m", "sloshgen.cli", *args])], cwd=cwd, check=True,
                       capture_output=True, env=_env())
        best = min(best, time.perf_counter() - t0)
    return best


#: Run in a fresh interpreter: ``sloshgen ARGV`` with the phases of its wall time timed (only the
#: outermost of nested phases counts), printed as JSON on the last line.
PROFILER = r"""
import importlib, json, sys, time
t0 = time.perf_counter()
modules, argv = sys.argv[1].split(","), sys.argv[2:]
for name in ["sloshgen.cli", "sloshgen.kernels", "sloshgen.staging", *modules]:
    importlib.import_module(name)
from sloshgen import cli, kernels, staging
from sloshgen.codegen import emit
spent = {"import": time.perf_counter() - t0, "find or build compiled code": 0.0, "write": 0.0}
depth = [0]

def timed(phase, fn):
    def wrapper(*a, **k):
        if depth[0]:
            return fn(*a, **k)
        depth[0] += 1
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            spent[phase] += time.perf_counter() - t
            depth[0] -= 1
    return wrapper

build = "find or build compiled code"
from sloshgen.simulation import engine
patched = {}
for owner, name in ((kernels, "prepare"), (kernels, "ensure"), (emit, "render_files"), (engine, "prepare"),
                    (engine, "prepare_for"), (engine, "render")):
    fn = getattr(owner, name)
    patched[fn] = timed(build, fn)
for mod in list(sys.modules.values()):  # every module's own name for them (from ... import)
    if getattr(mod, "__name__", "").startswith("sloshgen"):
        for key, val in list(vars(mod).items()):
            if callable(val) and val in patched:
                setattr(mod, key, patched[val])
enter, exit_ = staging.Staging.__enter__, staging.Staging.__exit__
starts = {}
def stage_enter(self):
    starts[id(self)] = time.perf_counter()
    return enter(self)
def stage_exit(self, *exc):
    try:
        return exit_(self, *exc)
    finally:
        spent["write"] += time.perf_counter() - starts.pop(id(self), time.perf_counter())
staging.Staging.__enter__, staging.Staging.__exit__ = stage_enter, stage_exit
t1 = time.perf_counter()
rc = cli.main(argv)
spent["compute"] = time.perf_counter() - t1 - spent[build] - spent["write"]
spent["total"] = time.perf_counter() - t0
print(json.dumps({"rc": rc, **spent}))
"""


def profile(modules: list[str], args: list[str], repeats: int, cwd: Path) -> dict[str, float]:
    """The phases of ``sloshgen ARGS`` (best total of the repeats) and its wall time as a user
    sees it (interpreter included)."""
    best: dict[str, float] = {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-c", PROFILER, ",".join(modules), *args], cwd=cwd,
                           capture_output=True, text=True, env=_env())
        wall = time.perf_counter() - t0
        if p.returncode != 0:
            raise SystemExit(f"sloshgen {' '.join(args)}: {p.stderr.strip().splitlines()[-1]}")
        row = dict(json.loads(p.stdout.strip().splitlines()[-1]), wall=wall)
        if not best or row["wall"] < best["wall"]:
            best = row
    return best


#: The runtime commands profiled: (what, the modules they import, arguments)
PROFILED = [
    ("simulate --no-plots (the burn)", ["sloshgen.mission", "sloshgen.simulation"],
     ["simulate", "--no-plots", "--out", "p-sim", "--replace", "--quiet"]),
    ("simulate (with its plots)", ["sloshgen.mission", "sloshgen.simulation"],
     ["simulate", "--out", "p-simp", "--replace", "--quiet"]),
    ("montecarlo --runs 100 --workers 0", ["sloshgen.mission", "sloshgen.montecarlo"],
     ["montecarlo", "--runs", "100", "--workers", "0", "--no-plots", "--out", "p-mc", "--quiet"]),
    ("linearize (the first condition)", ["sloshgen.mission", "sloshgen.linearize"],
     ["linearize", "--no-plots", "--out", "p-lin", "--quiet"]),
    ("fmu", ["sloshgen.mission", "sloshgen.fmu"], ["fmu", "--out", "p-fmu", "--quiet"]),
    ("optimize slew", ["sloshgen.mission", "sloshgen.optimize"],
     ["optimize", "slew", "--no-plots", "--out", "p-opt", "--replace", "--quiet"]),
]


def integrators() -> list[tuple[str, float, float]]:
    """(integrator, best integration time of 3, largest state difference from dop853 relative to
    the state's scale) on the built-in burn, 20 s, at the scenario's tolerance."""
    import numpy as np

    from sloshgen import mission, simulation

    m = mission.load()
    out, ref = [], None
    for integ in ("dop853", "cvodes"):
        best, x = float("inf"), None
        for _ in range(3):
            sim = simulation.simulate(m, "burn", duration=20.0, integrator=integ)
            best, x = min(best, sim.run.wall_s), sim.run.trajectory.x
        ref = x if ref is None else ref
        scale = np.maximum(np.abs(ref).max(axis=0), 1e-12)
        out.append((integ, best, float(np.max(np.abs(x - ref).max(axis=0) / scale))))
    return out


def in_process(repeats: int, tmp: Path) -> dict[str, float]:
    """The library calls' times in this process (the caches warm from the commands before)."""
    out: dict[str, float] = {}
    t0 = time.perf_counter()
    from sloshgen import mission, simulation
    from sloshgen.simulation import results

    out["import sloshgen.mission, sloshgen.simulation"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = mission.load()
    out["mission.load() (the built-in mission)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim = simulation.simulate(m)
    out["first simulation.simulate(m) in the process"] = time.perf_counter() - t0
    best, integ = float("inf"), float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim = simulation.simulate(m)
        best = min(best, time.perf_counter() - t0)
        integ = min(integ, sim.run.wall_s)
    out["a further simulation.simulate(m) (a sweep's cost per run)"] = best
    out["  of which the integration (C engine)"] = integ
    t0 = time.perf_counter()
    sim.write(tmp / "noplots", plots=False)
    out["Simulation.write without plots (CSV, NPZ, JSON)"] = time.perf_counter() - t0
    import matplotlib

    matplotlib.use("Agg")
    t0 = time.perf_counter()
    import matplotlib.pyplot  # noqa: F401

    out["import matplotlib.pyplot"] = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        results.plots(tmp, sim.run.model, sim.scenario, sim.derived, sim.summary)
        best = min(best, time.perf_counter() - t0)
    out["the five plots of the burn"] = best
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-verify", action="store_true", help="leave out sloshgen verify (about 40 s)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        command(["simulate", "--no-plots", "--out", "warm", "--replace"], 1, tmp)  # the caches filled
        for _, modules, args in PROFILED:  # and those of the other commands
            profile(modules, args, 1, tmp)
        cmds = [("python -c pass (the interpreter alone)", None, ["-c", "pass"]),
                ("sloshgen --version", ["--version"], None), ("sloshgen --help", ["--help"], None),
                ("sloshgen simulate --no-plots (the burn, 60 s)",
                 ["simulate", "--no-plots", "--out", "a", "--replace"], None),
                ("sloshgen simulate (with its plots)", ["simulate", "--out", "b", "--replace"], None)]
        rows = [(what, command(args or [], a.repeats, tmp, python)) for what, args, python in cmds]
        if not a.no_verify:
            t = command(["verify", "--quiet", "--report", "verify.md"], 1, tmp)
            same = (tmp / "verify.md").read_bytes() == (ROOT / "docs" / "derivation.md").read_bytes()
            rows.append((f"sloshgen verify --quiet --report F (once; F {'is' if same else 'is NOT'} byte for byte "
                         "docs/derivation.md)", t))
        profiles = [(what, profile(modules, args, a.repeats, tmp)) for what, modules, args in PROFILED]
        parts = in_process(a.repeats, tmp)
        integ = integrators()
    L = ["# Start-up and warm commands: what a user waits for around the kernels", "",
         f"`python benchmarks/bench_startup.py --repeats {a.repeats}`; {platform.processor() or platform.machine()}, "
         f"{os.cpu_count()} cores, Python {sys.version.split()[0]}; best of {a.repeats}, the caches warm, "
         "bytecode written.", "",
         "| whole command (a fresh interpreter) | wall [s] |", "| --- | --- |"]
    L += [f"| `{what.split(' (')[0]}`{' (' + what.split(' (', 1)[1] if ' (' in what else ''} | {t:.3f} |"
          for what, t in rows]
    L += ["", "Where each warm command's wall time goes (a fresh interpreter; the interpreter's own start is the "
          "wall time less the total):", "",
          "| `sloshgen ...` | wall [s] | import | find or build compiled code | compute | write |",
          "| --- | --- | --- | --- | --- | --- |"]
    L += [f"| `{what.split(' (')[0]}`{' (' + what.split(' (', 1)[1] if ' (' in what else ''} | {p['wall']:.3f} | "
          f"{p['import']:.3f} | {p['find or build compiled code']:.3f} | {p['compute']:.3f} | {p['write']:.3f} |"
          for what, p in profiles]
    L += ["", "| in one process (library calls) | [s] |", "| --- | --- |"]
    L += [f"| {what} | {t:.3f} |" for what, t in parts.items()]
    d0 = integ[0][1]
    L += ["", "The built-in burn (20 s) at its tolerance, the integration alone (best of 3):", "",
          "| integrator | [s] | / dop853 | largest state difference from dop853 (of the state's scale) |",
          "| --- | --- | --- | --- |"]
    L += [f"| {n} | {t:.4f} | {t / d0:.1f}x | {e:.1e} |" for n, t, e in integ]
    text = "\n".join(L) + "\n"
    print(text)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "startup.md").write_text(text, encoding="utf-8")
    print(f"wrote {out}/startup.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
