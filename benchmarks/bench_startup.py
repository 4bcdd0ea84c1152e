"""What a user waits for around the kernels: the command line's start and a warm simulation, measured
in one run on this machine (the kernel and engine caches warm: the first repeat fills them).

    python benchmarks/bench_startup.py [--repeats 5] [--out docs/benchmarks]

1. wall time of whole commands as a user types them (a fresh interpreter each): ``--version``,
   ``--help``, ``simulate --no-plots`` and ``simulate`` of the built-in burn, best of the repeats;
2. the same simulation as library calls in one process, broken down: importing, loading the
   mission, a first ``simulate`` (the caches warm), a second one (what a sweep from Python pays per
   run), the integration alone, writing the outputs without plots, the plots alone.

Writes ``startup.md``: the profile issue 35 asks for, so a regression shows where it is.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def command(args: list[str], repeats: int, cwd: Path) -> float:
    """Best wall time of ``sloshgen ARGS`` in a fresh interpreter."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "sloshgen.cli", *args], cwd=cwd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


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
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        command(["simulate", "--no-plots", "--out", "warm", "--replace"], 1, tmp)  # the caches filled
        cmds = [("sloshgen --version", ["--version"]), ("sloshgen --help", ["--help"]),
                ("sloshgen simulate --no-plots (the burn, 60 s)",
                 ["simulate", "--no-plots", "--out", "a", "--replace"]),
                ("sloshgen simulate (with its plots)", ["simulate", "--out", "b", "--replace"])]
        rows = [(what, command(args, a.repeats, tmp)) for what, args in cmds]
        parts = in_process(a.repeats, tmp)
    L = ["# Start-up and warm commands: what a user waits for around the kernels", "",
         f"`python benchmarks/bench_startup.py --repeats {a.repeats}`; {platform.processor() or platform.machine()}, "
         f"Python {sys.version.split()[0]}; best of {a.repeats}, the caches warm.", "",
         "| whole command (a fresh interpreter) | wall [s] |", "| --- | --- |"]
    L += [f"| `{what.split(' (')[0]}`{' (' + what.split(' (', 1)[1] if ' (' in what else ''} | {t:.3f} |"
          for what, t in rows]
    L += ["", "| in one process (library calls) | [s] |", "| --- | --- |"]
    L += [f"| {what} | {t:.3f} |" for what, t in parts.items()]
    text = "\n".join(L) + "\n"
    print(text)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "startup.md").write_text(text, encoding="utf-8")
    print(f"wrote {out}/startup.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
