"""One batch of a Monte Carlo study, as a worker runs it: its runs sampled, validated and
started in Python, integrated by one call of the C engine and their outputs evaluated in one more."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model, build
from sloshgen.dynamics import ScenarioFunctions, initial_state, theta_of
from sloshgen.dynamics.theta import key_and_theta
from sloshgen.mission.control import MAX_SEED
from sloshgen.mission.dispersions import MonteCarloError, MonteCarloStudy, add_offset, copy_table, sample
from sloshgen.mission.scenario import Scenario, param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.simulation.engine import LIBRARY, Engine, library_shape, settings, status_text
from sloshgen.simulation.results import derive
from sloshgen.simulation.trajectory import Trajectory
from sloshgen.staging import private_tempdir

_CACHE: dict = {}


@dataclass(frozen=True)
class Job:
    """What every batch of a study needs besides the engine library's bytes (passed beside it to
    every task): the vehicle, the nominal scenario table, the study, the seed, the library's
    SHA-256 and the threads per engine call."""

    vehicle: Vehicle
    base: dict
    study: MonteCarloStudy
    seed: int
    digest: str
    threads: int = 1


@dataclass
class Worker:
    """What a process needs to run batches of a study: the model, the base scenario and its
    functions, the engine loaded from the shipped library."""

    model: Model
    base: Scenario
    functions: ScenarioFunctions
    engine: Engine


_PRIVATE: list[Path] = []


def _private_dir() -> Path:
    if not _PRIVATE:
        import atexit
        import shutil

        _PRIVATE.append(private_tempdir("mc"))
        atexit.register(shutil.rmtree, _PRIVATE[0], True)
    return _PRIVATE[0]


def worker(v: Vehicle, base: dict, study: MonteCarloStudy, lib: bytes, digest: str) -> Worker:
    """This process's engine of the study, from the shipped library bytes (built once per process)."""
    key = (v.name, digest, study.digest(), json.dumps(base, sort_keys=True, default=str))
    if key not in _CACHE:
        # the library is loaded from a directory only this process can write (no other user can
        # swap it between the check and the load), removed at exit or by the next run after a kill
        if hashlib.sha256(lib).hexdigest() != digest:
            raise RuntimeError("the engine library shipped to this worker does not match its digest")
        d = _private_dir()
        path = d / f"{digest[:16]}-{LIBRARY}"
        if not path.exists():
            path.write_bytes(lib)
        m = build(v)  # its layouts: the symbolic parts are not needed here
        sc = parse_scenario(study.scenario, base, v, param_sizes(v), consistency=False)
        # the scenario's functions are the shipped library's own (the engine's C): a worker
        # builds no CasADi function of the shape (0.12 s of its start)
        shape = library_shape(path, sc)
        _CACHE[key] = Worker(m, sc, ScenarioFunctions(shape, theta_of(sc)[1]), Engine.load(m, shape, path))
    return _CACHE[key]


def _failed(row: dict, v: Vehicle, error: str) -> dict:
    row.update(status="failed", error=error)
    row.update(_terminal_nan(v))
    return row


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


@dataclass
class Batch:
    """Runs of a study integrated by one engine call: every run's row, the rows that started
    (``live``) with their theta, and their outputs ``xs`` (live, outputs, states) with the
    engine's per-run status (0: ok) and statistics."""

    worker: Worker
    rows: list[dict]
    live: list[dict]
    thetas: list[np.ndarray]
    xs: np.ndarray | None = None
    status: np.ndarray | None = None
    stats: list[dict] | None = None


def integrate_batch(job: Job, indices: list[int], lib: bytes) -> Batch:
    """Runs ``indices`` (run -1: the nominal) sampled, validated and started in this process and
    integrated by one call of the C engine; a run that cannot start is a failed row."""
    v, base, study, seed = job.vehicle, job.base, job.study, job.seed
    w = worker(v, base, study, lib, job.digest)
    m = w.model
    sizes = param_sizes(v)
    rows, x0s, thetas, breaks, live = [], [], [], [], []
    for index in indices:
        offsets = sample(study, seed, index) if index >= 0 else {t: 0.0 for t in study.targets}
        row = {"run": index, "status": "ok", "error": ""}
        row.update({f"d:{t}": val for t, val in offsets.items()})
        rows.append(row)
        raw = copy_table(base)
        for t, val in offsets.items():
            add_offset(raw, t, val)
        if index >= 0 and isinstance(raw.get("control"), dict):
            # each run draws its own sensor noise (docs/control.md): the scenario's seed + 1 + the run's index
            sensor = raw["control"].setdefault("sensor", {})
            sensor["seed"] = (int(sensor.get("seed", 0)) + 1 + index) % (MAX_SEED + 1)
        try:
            sc = parse_scenario(study.scenario, raw, v, sizes, consistency=False)
            key, _, theta = key_and_theta(sc)
            if key != w.functions.shape.key:
                raise MonteCarloError("the dispersed scenario has another shape than the nominal")
            fns = ScenarioFunctions(w.functions.shape, theta)
            x0s.append(initial_state(m, sc, fns))
        except Exception as exc:  # a failed run is data, not a crash of the study
            _failed(row, v, _error_text(exc))
            row["wall_s"] = 0.0
            continue
        thetas.append(fns.theta)
        breaks.append(sc.breakpoints())
        live.append(row)
    b = Batch(w, rows, live, thetas)
    if live:
        b.xs, b.stats, b.status = w.engine.run_batch(w.base, np.array(x0s), np.array(thetas), breaks, job.threads)
    return b


#: The studies this worker process was given (:class:`StudyPlugin`): name -> (job, library bytes).
_STUDIES: dict[str, tuple[Job, bytes]] = {}


class StudyPlugin:
    """A Dask worker plugin that gives every worker of the cluster, a replacement or a late joiner
    included, the study's job and engine library once. The tasks then carry only their run
    indices (:func:`run_study_batch`): each task shipped the 130 kB library and the job before, and
    the client grew by ~190 kB per batch for the whole study."""

    def __init__(self, job: Job, lib: bytes):
        self.job, self.lib = job, lib
        self.name = f"sloshgen-mc-{job.digest[:16]}-{job.seed}"

    def setup(self, worker=None) -> None:
        _STUDIES[self.name] = (self.job, self.lib)

    def teardown(self, worker=None) -> None:
        _STUDIES.pop(self.name, None)


def run_study_batch(name: str, indices: list[int]) -> list[dict]:
    """:func:`run_batch` of the study plugin ``name`` installed on this worker."""
    if name not in _STUDIES:
        raise RuntimeError(f"this worker has no study {name} (its plugin did not reach it)")
    job, lib = _STUDIES[name]
    return run_batch(job, indices, lib)


def run_batch(job: Job, indices: list[int], lib: bytes) -> list[dict]:
    """The rows of runs ``indices`` (run -1: the nominal), computed in this process (a Dask task):
    :func:`integrate_batch`, then every run's outputs evaluated in C in one call as well. A failed
    run is a row, not an exception."""
    v, study = job.vehicle, job.study
    b = integrate_batch(job, indices, lib)
    w, m, rows, live, thetas = b.worker, b.worker.model, b.rows, b.live, b.thetas
    if not live:
        return _ordered(rows, v, study)
    xs, stats, status = b.xs, b.stats, b.status
    assert xs is not None and stats is not None and status is not None  # set when runs started
    K = xs.shape[1]
    times = np.linspace(0.0, w.base.duration, K)
    ok = [i for i, rc in enumerate(status) if rc == 0]
    for i, rc in enumerate(status):
        live[i]["wall_s"] = stats[i]["wall_s"]
        if rc:
            _failed(live[i], v, f"SimulationError: {w.base.integrator} (C engine): "
                                f"{status_text(int(rc), settings(w.base))} at t = {stats[i]['t_fail']:.6g} s")
    if not ok:
        return _ordered(rows, v, study)
    n = len(ok)
    tr = Trajectory(np.tile(times, n), xs[ok].reshape(n * K, -1), w.base.integrator)
    d = derive(m, tr, w.engine.along(tr.t, tr.x, np.array(thetas)[ok], rows=K))

    def per_run(name: str) -> np.ndarray:
        return d.get(name).reshape(n, K)

    cols = {f"{a}_deg": per_run(a)[:, -1] for a in ("yaw", "pitch", "roll")}
    for j in range(3):
        cols[f"omega_body_{j}_deg_s"] = per_run(f"omega_body[{j}]")[:, -1]
        cols[f"v_op_{j}_m_s"] = per_run(f"v_op_inertial[{j}]")[:, -1]
        cols[f"r_op_{j}_m"] = per_run(f"r_op_inertial[{j}]")[:, -1]
    for tk in v.tanks:
        defl = per_run(f"deflection_{tk.name}")
        cols[f"peak_deflection_{tk.name}_deg"] = np.max(defl, axis=1)
        cols[f"final_deflection_{tk.name}_deg"] = defl[:, -1]
    cols["max_rod_residual_m2"] = np.max(np.abs(d.invariants["rod_length"]).reshape(n, -1), axis=1)
    cols["max_attitude_residual"] = np.max(np.abs(d.invariants["attitude"]).reshape(n, -1), axis=1)
    for j, i in enumerate(ok):
        live[i].update({k: float(a[j]) for k, a in cols.items()})
    return _ordered(rows, v, study)


def _ordered(rows: list[dict], v: Vehicle, study: MonteCarloStudy) -> list[dict]:
    """The rows with the same columns in one order, whichever runs failed."""
    order = (["run", "status", "error"] + [f"d:{t}" for t in study.targets] + list(_terminal_nan(v))
             + ["wall_s"])
    return [{k: r[k] for k in order} for r in rows]


def _terminal_nan(v: Vehicle) -> dict:
    out = {f"{a}_deg": math.nan for a in ("yaw", "pitch", "roll")}
    for j in range(3):
        out.update({f"omega_body_{j}_deg_s": math.nan, f"v_op_{j}_m_s": math.nan, f"r_op_{j}_m": math.nan})
    for tk in v.tanks:
        out[f"peak_deflection_{tk.name}_deg"] = math.nan
        out[f"final_deflection_{tk.name}_deg"] = math.nan
    out["max_rod_residual_m2"] = math.nan
    out["max_attitude_residual"] = math.nan
    return out
