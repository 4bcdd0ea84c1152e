"""Run the built-in scenarios and studies and refresh the plots and summaries in the docs.

    python examples/refresh_docs.py [--out docs] [--only simulation|control|optimize|montecarlo]

Each scenario runs through :func:`sloshgen.simulation.simulate` with the C driver, each study
through :func:`sloshgen.optimize.optimize` and the dispersion study through
:func:`sloshgen.montecarlo.monte_carlo` with 1000 runs (compiled kernels), the same library calls
``sloshgen simulate``, ``optimize`` and ``montecarlo`` make; the PNGs and JSON summaries land in
``<out>/simulation/<scenario>/``, ``<out>/optimize/<study>/`` and ``<out>/montecarlo/``; the bulky
arrays are dropped. The closed loops (``--only control``) are each simulated and linearised at their
condition (:func:`sloshgen.linearize.linearize`) into ``<out>/control/<scenario>/``, and the guided
slew (:func:`sloshgen.guidance.fly`) into ``<out>/control/slew_guided/``.
"""

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from sloshgen import guidance, linearize, mission, montecarlo, optimize, simulation
from sloshgen.staging import MARKER

SCENARIOS = ("burn", "switch", "coast")
CLOSED_LOOPS = ("tvc", "tvc_rigid", "hold")  # each has a condition of the same name
STUDIES = ("slew", "slew_robust", "switch")


def keep(written: Path, dest: Path) -> None:
    """Copy the plots and JSON summaries of a run into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    for f in written.iterdir():
        if f.suffix in (".png", ".json") and f.name != MARKER:  # the run's marker names a temporary directory
            shutil.copy(f, dest / f.name)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    ap.add_argument("--only", choices=("simulation", "control", "optimize", "montecarlo"), help="refresh one part")
    a = ap.parse_args()
    out = Path(a.out)
    m = mission.load()
    parts = {a.only} if a.only else {"simulation", "control", "optimize", "montecarlo"}
    for name in SCENARIOS if "simulation" in parts else ():
        with tempfile.TemporaryDirectory() as tmp:
            simulation.simulate(m, name, c_driver=True, say=print).write(tmp)
            keep(Path(tmp), out / "simulation" / name)
    for name in CLOSED_LOOPS if "control" in parts else ():
        with tempfile.TemporaryDirectory() as tmp:
            simulation.simulate(m, name, say=print).write(tmp)
            keep(Path(tmp), out / "control" / name)
        with tempfile.TemporaryDirectory() as tmp:
            lin = linearize.linearize(m, name, say=print)
            print(lin.text())
            lin.write(tmp)
            keep(Path(tmp), out / "control" / name)
    if "control" in parts:
        with tempfile.TemporaryDirectory() as tmp:
            guidance.fly(m, m.scenario("slew_guided"), say=print).write(tmp)
            keep(Path(tmp), out / "control" / "slew_guided")
    for name in STUDIES if "optimize" in parts else ():
        with tempfile.TemporaryDirectory() as tmp:
            optimize.optimize(m, name, say=print).write(tmp)
            keep(Path(tmp), out / "optimize" / name)
    if "montecarlo" not in parts:
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        montecarlo.monte_carlo(m, Path(tmp), runs=1000, say=print).write()
        keep(Path(tmp), out / "montecarlo")
    return 0


if __name__ == "__main__":
    sys.exit(main())
