"""``sloshgen simulate`` as one library call: :func:`simulate` returns a :class:`Simulation` that
writes its outputs (all or nothing) and describes itself.

    from sloshgen import mission, simulation
    sim = simulation.simulate(mission.load(), "switch", duration=12.0, c_driver=True)
    print(sim.text())
    sim.write("runs/switch")

The integration is :func:`sloshgen.simulation.run.run` on the compiled kernels (rk4 and dop853 in the
C engine, :mod:`sloshgen.simulation.engine`); the outputs are those of :mod:`sloshgen.simulation.results`; ``c_driver``
also writes the engine's tree with the scenario as a standalone C program (``driver.c``), builds
and runs it in a temporary directory and compares it with the run in this process.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from sloshgen import kernels as kern
from sloshgen.dynamics import scenario_functions
from sloshgen.errors import InputError
from sloshgen.mission import Mission
from sloshgen.mission.scenario import Scenario
from sloshgen.staging import Owner, Staging, inputs_digest, private_tempdir, vehicle_id

from . import engine as c_engine
from . import results
from . import run as sim


@dataclass
class Simulation:
    """A finished simulation: the run, its derived quantities and summary, and, with the C
    driver, the driver's sources and trajectory (CSV text)."""

    run: sim.Run
    derived: results.Derived
    summary: dict
    c_driver_files: dict[str, str] | None = None
    c_trajectory_csv: bytes | None = None

    @property
    def scenario(self) -> Scenario:
        return self.run.scenario

    @property
    def owner(self) -> Owner:
        """Who the output directory belongs to: ``simulate`` of this scenario."""
        v, sc = self.run.model.vehicle, self.scenario
        return Owner("simulate", subject(sc), inputs_digest(replace(v, source=""), sc),
                     {"frame": v.frame, "integrator": sc.integrator, "duration_s": sc.duration,
                      "c_driver": self.c_driver_files is not None}, vehicle_id(v))

    @property
    def failure(self) -> str | None:
        """Why this run's result cannot be trusted (:func:`results.failure`), or None."""
        return results.failure(self.summary)

    def write(self, out: str | Path, plots: bool = True) -> list[str]:
        """Write every output into ``out`` through one staging directory; the names written."""
        r, d, summ = self.run, self.derived, self.summary
        staged = Staging(out, self.owner)
        with staged as stage:
            if self.c_driver_files is not None and self.c_trajectory_csv is not None:
                cdir = stage / "c_driver"
                cdir.mkdir()
                for rel, text in self.c_driver_files.items():
                    (cdir / rel).write_text(text, encoding="utf-8", newline="\n")
                (stage / "trajectory_c.csv").write_bytes(self.c_trajectory_csv)
            results.write_csv(stage / "trajectory.csv", d)
            results.write_npz(stage / "trajectory.npz", r.trajectory, d)
            results.write_json(stage / "summary.json", summ)
            if plots:
                results.plots(stage, r.model, r.scenario, d, summ)
        return staged.names

    def text(self) -> str:
        """The summary a terminal shows: drift of each invariant, peaks, the C driver's check."""
        lines = [results.summary_text(self.summary)]
        if "c_driver" in self.summary:
            c = self.summary["c_driver"]
            lines.append(f"  C driver ({self.scenario.integrator}): max difference from this run "
                         f"{c['max_relative_difference']:.2e} ({c['compared_with']})")
        return "\n".join(lines)


def subject(sc: Scenario) -> str:
    """What a simulation's output directory holds: ``scenario <name>``."""
    return f"scenario {sc.name}"


def simulate(mission: Mission, scenario: str | Scenario | None = None, *, duration: float | None = None,
             integrator: str | None = None, c_driver: bool = False, engine: str = "c",
             say: Callable[[str], None] = lambda msg: None,
             progress: Callable[[int], None] | None = None) -> Simulation:
    """Simulate ``scenario`` of ``mission`` (a name, with command-line overrides applied, or a
    scenario already validated by :meth:`Mission.scenario`) on the compiled kernels, in the C
    engine (``engine="c"``) or the Python reference loops (``"python"``); with ``c_driver`` also
    build and run the scenario as a standalone C program and compare."""
    sc = (scenario if isinstance(scenario, Scenario)
          else mission.scenario(scenario, duration=duration, integrator=integrator))
    for warning in sc.warnings:  # plausible, valid, but perhaps in another unit: the run goes on
        say(f"warning: {warning}")
    if c_driver and sc.integrator == "cvodes":
        raise InputError("--c-driver: the C engine integrates with rk4 or dop853, not cvodes "
                         "(choose one with --integrator)")
    v = mission.vehicle
    k = kern.prepare(v, say=say)
    r = sim.run(v, sc, kernels=k, progress=progress, say=say, engine=engine)
    d = results.evaluate(r, k.external("invariants"))
    what = (f"C engine {r.engine.library.name} (kernel {k.primal.name})" if r.engine
            else f"compiled kernel {k.primal.name}")
    summ = results.summary(r.model, sc, r.trajectory, d, r.wall_s, what)
    out = Simulation(r, d, summ)
    if c_driver:
        fns = scenario_functions(r.model, sc)  # symbolic: a found engine's are compiled externals
        # one run, so no lanes.c: the tree to copy into a C simulator is plain C99
        files = c_engine.render(r.model, fns.shape, k.directory, with_lanes=False)
        files[c_engine.DRIVER] = c_engine.render_driver(r.model, sc, fns, r.x0)
        tmp = private_tempdir("cdriver")  # removed below, or by the next run after a kill
        try:
            for rel, text in files.items():
                (tmp / rel).write_text(text, encoding="utf-8", newline="\n")
            say("building and running the standalone C driver")
            prog = c_engine.build_driver(tmp)
            ctr = c_engine.run_driver(prog, tmp / "trajectory_c.csv")
            out.c_trajectory_csv = (tmp / "trajectory_c.csv").read_bytes()
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        out.c_driver_files = files
        summ["c_driver"] = results.compare(r.trajectory, ctr, sc)
    return out
