"""What closing the loop costs in the C engine, measured side by side in one run, one thread.

    python benchmarks/bench_control.py [--repeats 5] [--runs 500] [--out docs/benchmarks]

1. Per right-hand side: the built-in TVC autopilot (``tvc``: 20 Hz, two notches, lag, delay) and
   the reaction-control hold (``hold``: 10 Hz, a low-pass, lag) against the same scenarios with
   the controller removed (open loop, the same burn or thrust), each run in the C engine (DOP853 at
   the scenario's tolerance; rk4 at 2 ms): wall time per right-hand side, and per run (a closed
   loop also restarts the adaptive integrator at every sample, which costs right-hand sides);
2. a closed-loop Monte Carlo: the built-in study's dispersions on ``tvc`` (20 s, rk4 at 5 ms, the
   study's grid), whole library call in one process (``workers = 0``: one worker's work), runs per
   second against the built-in study itself (``switch``: the same burn and grid, open loop);
3. guidance (``slew_guided``): the first plan's solve against each warm-started re-plan's, and the
   time between the guidance instants they must fit in.

Writes ``control.md``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from sloshgen import guidance, kernels, mission
from sloshgen import montecarlo as mc
from sloshgen.simulation import run as sim

ROOT = Path(__file__).resolve().parents[1]


def open_loop(m, name: str, **over):
    """Scenario ``name`` of mission ``m`` with ``over`` applied, and the same without its controller."""
    sc = m.scenario(name, **over)
    return sc, replace(sc, control=None)


def per_rhs(m, k, sc, repeats: int) -> tuple[float, float, int]:
    """Best wall time of the whole run and per right-hand side (C engine), and the RHS count."""
    best = float("inf")
    rhs = 0
    for _ in range(repeats):
        r = sim.run(m.vehicle, sc, kernels=k)
        wall = r.wall_s
        rhs = r.trajectory.stats["rhs_evaluations"]
        best = min(best, wall)
    return best, best / rhs, rhs


def study(text: str, scenario: str, runs: int, tmp: Path) -> float:
    """Runs per second of the built-in [montecarlo] study flown on ``scenario`` (without the two
    dispersions of the switch's gimbal programme, which a closed loop has not): the whole call."""
    path = tmp / f"{scenario}.toml"
    blocks = text.split("[[montecarlo.dispersion]]")
    kept = [b for b in blocks[1:] if "burn.gimbal_deg" not in b.split("\n", 2)[1]]
    text = "[[montecarlo.dispersion]]".join([blocks[0], *kept])
    path.write_text(text.replace('[montecarlo]\nscenario = "switch"', f'[montecarlo]\nscenario = "{scenario}"'),
                    encoding="utf-8")
    m = mission.load(path)
    t0 = time.perf_counter()
    res = mc.monte_carlo(m, tmp / f"out-{scenario}", runs=runs, resources=mc.Resources(workers=0))
    wall = time.perf_counter() - t0
    ok = sum(1 for s in res.outcome.table.column("status").to_pylist() if s == "ok")
    if ok != runs:
        raise SystemExit(f"{scenario}: {runs - ok} runs failed")
    return runs / wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    a = ap.parse_args()
    m = mission.load()
    k = kernels.prepare(m.vehicle)
    L = ["# Closing the loop: what it costs in the C engine", "",
         f"`python benchmarks/bench_control.py --repeats {a.repeats} --runs {a.runs}`; "
         f"{platform.processor() or platform.machine()}, one thread, Python {sys.version.split()[0]}. "
         f"Best of {a.repeats}.", "",
         "| scenario | integrator | closed: run [ms] | open: run [ms] | closed: RHS | open: RHS | closed: us/RHS | "
         "open: us/RHS | per RHS, closed / open |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in ("tvc", "hold"):
        for integ in ("dop853", "rk4"):
            over = {"integrator": integ} if integ != "dop853" else {}
            closed, opened = open_loop(m, name, **over)
            if integ == "rk4":
                closed = replace(closed, step=0.002)
                opened = replace(opened, step=0.002)
            wc, pc, nc = per_rhs(m, k, closed, a.repeats)
            wo, po, no = per_rhs(m, k, opened, a.repeats)
            L.append(f"| {name} | {integ} | {1e3 * wc:.2f} | {1e3 * wo:.2f} | {nc} | {no} | {1e6 * pc:.3f} | "
                     f"{1e6 * po:.3f} | **{pc / po:.3f}** |")
            print(L[-1])
    with tempfile.TemporaryDirectory() as tmp:
        text = mission.builtin_text()
        closed_rate = study(text, "tvc", a.runs, Path(tmp))
        open_rate = study(text, "switch", a.runs, Path(tmp))
    L += ["", "| Monte Carlo (the built-in dispersions, 20 s at rk4 5 ms, whole call, one process) | runs/s |",
          "| --- | --- |", f"| tvc, closed loop | **{closed_rate:.1f}** |",
          f"| switch, the built-in study as it is: the same burn and grid, open loop | {open_rate:.1f} |", "",
          "A closed loop's right-hand side is the open loop's (the controller runs once per sample, not per "
          "right-hand side, and the actuator's output is part of the generated inputs); what it adds is the "
          "per-sample work and, with DOP853, the restarts at every sample."]
    g = guidance.fly(m, m.scenario("slew_guided")).summary["guidance"]
    plans = g["plans"]
    gaps = [b - a for a, b in zip([0.0, *g["instants_s"]], g["instants_s"])]
    re = [p["solve_s"] for p in plans[1:]]
    L += ["", "| guidance (slew_guided) | s |", "| --- | --- |",
          f"| the first plan (from the rigid warm start) | {plans[0]['solve_s']:.2f} |",
          f"| a re-plan, warm-started: median / largest of {len(re)} | "
          f"**{sorted(re)[len(re) // 2]:.2f}** / {max(re):.2f} |",
          f"| the time between guidance instants: shortest | {min(gaps):.2f} |"]
    print("\n".join(L[-12:]))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "control.md").write_text("\n".join(L) + "\n", encoding="utf-8")
    print(f"wrote {out}/control.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
