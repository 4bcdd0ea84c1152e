"""Monte Carlo dispersion studies of a scenario, executed on Dask (the engine; the dispersions
themselves, their validation and sampling are :mod:`sloshgen.mission.dispersions`).

Execution: batches of ``batch`` runs are Dask tasks on a ``LocalCluster`` (default) or the
scheduler at ``--scheduler``. Each task samples and validates its runs in Python, then integrates
all of them in one call of the C engine (:mod:`sloshgen.engine`; the scenario's numbers are the
engine's runtime input theta, so nothing is rebuilt per run; ``threads`` threads per call) and
evaluates their outputs in one more. The engine is compiled once on the client and its shared
library shipped to the workers as bytes (scattered once): workers need no compiler and every run
uses the same binary, so results do not depend on which worker ran them. Workers must share the client's
platform (the library is x86-64/glibc code where it was built). Each finished batch is written to
``batches/batch-NNNNN.parquet`` at once (a lost worker loses no completed result); ``--resume``
with the same seed and study skips the batches already on disk.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model, build

from . import engine as c_engine
from . import kernels as kern
from .engine import LIBRARY, Engine, settings, status_text
from .errors import InputError, os_problem
from .limits import MAX_RUNS, MAX_THREADS
from .mission.dispersions import MonteCarloError, Study, add_offset, copy_table, sample
from .mission.scenario import Scenario, param_sizes
from .mission.scenario import parse as parse_scenario
from .results import derive
from .simulate import ScenarioFunctions, Trajectory, initial_state, scenario_functions
from .staging import write_atomic

# pyarrow, distributed and matplotlib are imported where used: a serial study needs no Dask,
# a --no-plots one no matplotlib, and worker processes start faster without them

# ----------------------------------------------------------------------------------------------
# One run, one batch (executed on the workers)
# ----------------------------------------------------------------------------------------------

_CACHE: dict = {}


@dataclass
class _Worker:
    """What a process needs to run batches of a study: the model, the base scenario and its
    functions, the engine loaded from the shipped library."""

    model: Model
    base: Scenario
    functions: ScenarioFunctions
    engine: Engine


def _reachable(address: str) -> None:
    """Refuse a ``tcp://host:port`` scheduler that nothing listens on at once: Dask's client
    retries a refused connection for its whole timeout (10 s) before it gives up."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address)
    if u.scheme != "tcp" or not u.hostname or u.port is None:
        return  # other protocols and malformed addresses: Dask's own error
    try:
        socket.create_connection((u.hostname, u.port), timeout=10).close()
    except OSError as exc:
        raise InputError(f"--scheduler: cannot connect to {address}: {exc}") from None


def _worker(v: Vehicle, base: dict, study: Study, lib: bytes, digest: str) -> _Worker:
    """This process's engine of the study, from the shipped library bytes (built once per process)."""
    key = (v.name, digest, study.digest(), json.dumps(base, sort_keys=True, default=str))
    if key not in _CACHE:
        d = Path(tempfile.gettempdir()) / f"sloshgen-mc-{os.getuid()}" / digest
        d.mkdir(parents=True, exist_ok=True)
        path = d / LIBRARY
        if not path.exists() or hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(lib)
            os.replace(tmp, path)
        m = build(v)
        sc = parse_scenario(study.scenario, base, v, param_sizes(v), consistency=False)
        fns = scenario_functions(m, sc)
        _CACHE[key] = _Worker(m, sc, fns, Engine.load(m, fns.shape, path))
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

    worker: _Worker
    rows: list[dict]
    live: list[dict]
    thetas: list[np.ndarray]
    xs: np.ndarray | None = None
    status: np.ndarray | None = None
    stats: list[dict] | None = None


def integrate_batch(v: Vehicle, base: dict, study: Study, seed: int, indices: list[int], lib: bytes,
                    digest: str, threads: int = 1) -> Batch:
    """Runs ``indices`` (run -1: the nominal) sampled, validated and started in this process and
    integrated by one call of the C engine; a run that cannot start is a failed row."""
    w = _worker(v, base, study, lib, digest)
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
        try:
            sc = parse_scenario(study.scenario, raw, v, sizes, consistency=False)
            fns = scenario_functions(m, sc)
            if fns.shape is not w.functions.shape:
                raise MonteCarloError("the dispersed scenario has another shape than the nominal")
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
        b.xs, b.stats, b.status = w.engine.run_batch(w.base, np.array(x0s), np.array(thetas), breaks, threads)
    return b


def run_batch(v: Vehicle, base: dict, study: Study, seed: int, indices: list[int], lib: bytes,
              digest: str, threads: int = 1) -> list[dict]:
    """The rows of runs ``indices`` (run -1: the nominal), computed in this process (a Dask task):
    :func:`integrate_batch`, then every run's outputs evaluated in C in one call as well. A failed
    run is a row, not an exception."""
    b = integrate_batch(v, base, study, seed, indices, lib, digest, threads)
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
    theta_rows = np.repeat(np.array(thetas)[ok], K, axis=0)
    d = derive(m, tr, w.engine.along(tr.t, tr.x, theta_rows))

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


def _ordered(rows: list[dict], v: Vehicle, study: Study) -> list[dict]:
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


# ----------------------------------------------------------------------------------------------
# The study on the client
# ----------------------------------------------------------------------------------------------


def batches(runs: int, size: int) -> list[list[int]]:
    """Run indices 0..runs-1 in groups of ``size``."""
    return [list(range(a, min(runs, a + size))) for a in range(0, runs, size)]


def write_table(path: Path, rows: list[dict]) -> None:
    """Rows as a Parquet table at ``path``, written atomically (a batch, or the results)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist(rows), sink)
    write_atomic(path, sink.getvalue().to_pybytes())


def _read_rows(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def _batch_rows(path: Path) -> int | None:
    """Rows of a batch file, or None when it cannot be read whole (truncated, not Parquet)."""
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).num_rows
    except (OSError, ValueError, EOFError):
        return None


@dataclass
class Outcome:
    rows: list[dict]  # sorted by run index
    nominal: dict
    computed_batches: list[int]
    skipped_batches: list[int]
    wall_s: float
    damaged_batches: list[int] = field(default_factory=list)  # unreadable on disk: recomputed


@dataclass
class Plan:
    """What a study will compute in ``out``: checked before anything is compiled or started."""

    out: Path
    meta: dict
    batches: list[list[int]]
    todo: list[int]
    skipped: list[int]
    damaged: list[int]


def plan(v: Vehicle, study: Study, seed: int, runs: int, out: Path, resume: bool = False) -> Plan:
    """Check ``out`` against the study and list the batches to compute, before any work.

    ``out`` must be absent, empty or a directory of this very study (same seed, runs, batch size,
    dispersions, vehicle): a directory of another command (a ``simulate`` run) or of another
    study is refused. With ``resume`` the batches on disk are read now; one that cannot be read
    whole (a truncated file) is recomputed, which gives the same rows as the lost ones, since run
    i depends on (seed, i) only.
    """
    meta = {"seed": seed, "runs": runs, "batch": study.batch, "study": study.digest(),
            "vehicle": v.name}
    bdir = out / "batches"
    meta_path = out / "study.json"
    if out.is_dir() and any(out.iterdir()) and not meta_path.exists():
        names = sorted(p.name for p in out.iterdir())
        raise MonteCarloError(f"--out: {out} is not a Monte Carlo directory (it holds "
                              f"{', '.join(names[:3])}{', ...' if len(names) > 3 else ''}); "
                              "choose another directory")
    if bdir.exists() and any(bdir.iterdir()):
        if not resume:
            raise MonteCarloError(f"--out: {out} holds batches of an earlier study; use --resume "
                                  "or another directory")
        try:
            old = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            raise MonteCarloError(f"--resume: {meta_path} cannot be read; cannot resume") from None
        if old != meta:
            diff = sorted(k for k in meta if old.get(k) != meta[k])
            raise MonteCarloError(f"--resume: {out} was written with a different "
                                  f"{', '.join(diff) or 'study'}; cannot resume")
    groups = batches(runs, study.batch)
    todo, skipped, damaged = [], [], []
    for b, idx in enumerate(groups):
        path = bdir / f"batch-{b:05d}.parquet"
        if resume and path.exists():
            if _batch_rows(path) == len(idx):
                skipped.append(b)
                continue
            damaged.append(b)
        todo.append(b)
    return Plan(out, meta, groups, todo, skipped, damaged)


def execute(v: Vehicle, base: dict, study: Study, seed: int, runs: int, out: Path, lib: bytes,
            digest: str, client=None, resume: bool = False, progress=None,
            checked: Plan | None = None, threads: int = 1) -> Outcome:
    """Run every batch (on ``client``, or serially in this process when it is None)."""
    pl = checked or plan(v, study, seed, runs, out, resume)
    bdir = out / "batches"
    try:
        bdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_problem(out, exc) from None
    write_atomic(out / "study.json", json.dumps(pl.meta, indent=1) + "\n")
    t0 = time.perf_counter()
    tick = progress or (lambda n: None)
    for b in pl.skipped:
        tick(len(pl.batches[b]))
    nominal = run_batch(v, base, study, seed, [-1], lib, digest)[0]
    if client is None:
        for b in pl.todo:
            rows = run_batch(v, base, study, seed, pl.batches[b], lib, digest, threads)
            write_table(bdir / f"batch-{b:05d}.parquet", rows)
            tick(len(rows))
    else:
        from distributed import as_completed

        [lib_f] = client.scatter([lib], broadcast=True, hash=False)
        futures = {client.submit(run_batch, v, base, study, seed, pl.batches[b], lib_f, digest, threads,
                                 key=f"sloshgen-mc-{digest[:8]}-{seed}-{b}", pure=False, retries=3): b
                   for b in pl.todo}
        for fut in as_completed(futures):
            b = futures[fut]
            rows = fut.result()
            write_table(bdir / f"batch-{b:05d}.parquet", rows)
            tick(len(rows))
    rows = []
    for b in range(len(pl.batches)):
        rows += _read_rows(bdir / f"batch-{b:05d}.parquet")
    rows.sort(key=lambda r: r["run"])
    return Outcome(rows, nominal, pl.todo, pl.skipped, time.perf_counter() - t0, pl.damaged)


# ----------------------------------------------------------------------------------------------
# Statistics, files, plots
# ----------------------------------------------------------------------------------------------


def terminal_errors(o: Outcome, v: Vehicle) -> dict[str, np.ndarray]:
    """Each run's terminal error against the nominal (undispersed) run."""
    rows = [r for r in o.rows if r["status"] == "ok"]
    n = o.nominal

    def col(key):
        return np.array([r[key] for r in rows])

    att = np.sqrt(sum((col(f"{a}_deg") - n[f"{a}_deg"]) ** 2 for a in ("yaw", "pitch", "roll")))
    rate = np.sqrt(sum((col(f"omega_body_{j}_deg_s") - n[f"omega_body_{j}_deg_s"]) ** 2 for j in range(3)))
    vel = np.sqrt(sum((col(f"v_op_{j}_m_s") - n[f"v_op_{j}_m_s"]) ** 2 for j in range(3)))
    pos = np.sqrt(sum((col(f"r_op_{j}_m") - n[f"r_op_{j}_m"]) ** 2 for j in range(3)))
    out = {"attitude_error_deg": att, "rate_error_deg_s": rate, "velocity_error_m_s": vel,
           "position_error_m": pos, "pitch_error_deg": col("pitch_deg") - n["pitch_deg"]}
    for tk in v.tanks:
        out[f"peak_deflection_{tk.name}_deg"] = col(f"peak_deflection_{tk.name}_deg")
    return out


def statistics(o: Outcome, v: Vehicle) -> dict:
    """Counts, failures and percentiles of the terminal errors against the nominal run."""
    errs = terminal_errors(o, v)
    failed = [r for r in o.rows if r["status"] != "ok"]
    stats = {}
    for k, a in errs.items():
        if a.size == 0:
            continue
        stats[k] = {"mean": float(np.mean(a)), "std": float(np.std(a, ddof=1)) if a.size > 1 else 0.0,
                    "p5": float(np.percentile(a, 5)), "p50": float(np.percentile(a, 50)),
                    "p95": float(np.percentile(a, 95)), "p99": float(np.percentile(a, 99)),
                    "max": float(np.max(a))}
    return {"runs": len(o.rows), "ok": len(o.rows) - len(failed), "failed": len(failed),
            "failures": [{"run": r["run"], "error": r["error"]} for r in failed[:20]],
            "terminal": stats, "computed_batches": len(o.computed_batches),
            "skipped_batches": len(o.skipped_batches),
            "damaged_batches_recomputed": len(o.damaged_batches), "wall_s": round(o.wall_s, 2)}


def statistics_text(s: dict) -> str:
    """The statistics as the terminal shows them."""
    lines = [f"{s['runs']} runs: {s['ok']} ok, {s['failed']} failed; {s['computed_batches']} batches "
             f"computed, {s['skipped_batches']} resumed from disk, {s['wall_s']:.1f} s"]
    if s.get("damaged_batches_recomputed"):
        lines.append(f"  {s['damaged_batches_recomputed']} damaged batch file(s) on disk recomputed")
    lines.append(f"  {'terminal error vs nominal':<32} {'mean':>10} {'std':>10} {'p5':>10} {'p50':>10} "
                 f"{'p95':>10} {'p99':>10}")
    for k, st in s["terminal"].items():
        lines.append(f"  {k:<32} " + " ".join(f"{st[q]:>10.4g}" for q in ("mean", "std", "p5", "p50", "p95", "p99")))
    for f in s["failures"][:5]:
        lines.append(f"  run {f['run']} failed: {f['error']}")
    return "\n".join(lines)


def plot_study(out: Path, o: Outcome, v: Vehicle, study: Study) -> list[str]:
    """Histograms of the terminal errors and scatter plots of each offset; the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errs = terminal_errors(o, v)
    keys = list(errs)
    n = len(keys)
    cols = 3
    rows_ = math.ceil(n / cols)
    fig, ax = plt.subplots(rows_, cols, figsize=(11, 3 * rows_), squeeze=False)
    for i, k in enumerate(keys):
        a = ax[i // cols, i % cols]
        a.hist(errs[k], bins=40)
        a.set_xlabel(k)
    for i in range(n, rows_ * cols):
        ax[i // cols, i % cols].axis("off")
    fig.suptitle(f"Monte Carlo, scenario {study.scenario}: {len(errs[keys[0]])} runs")
    fig.tight_layout()
    fig.savefig(out / "histograms.png", dpi=100)
    plt.close(fig)
    ok = [r for r in o.rows if r["status"] == "ok"]
    targets = study.targets
    fig, ax = plt.subplots(len(targets), 2, figsize=(10, 2.6 * len(targets)), squeeze=False)
    tank0 = v.tanks[0].name
    for i, t in enumerate(targets):
        xs = np.array([r[f"d:{t}"] for r in ok])
        ax[i, 0].scatter(xs, errs["pitch_error_deg"], s=4)
        ax[i, 0].set_ylabel("pitch error [deg]")
        ax[i, 1].scatter(xs, errs[f"peak_deflection_{tank0}_deg"], s=4, color="tab:orange")
        ax[i, 1].set_ylabel(f"peak {tank0} slosh [deg]")
        for a in ax[i]:
            a.set_xlabel(f"offset of {t}")
    fig.tight_layout()
    fig.savefig(out / "scatter.png", dpi=100)
    plt.close(fig)
    return ["histograms.png", "scatter.png"]


# ----------------------------------------------------------------------------------------------
# The command as one library call
# ----------------------------------------------------------------------------------------------


@dataclass
class MonteCarlo:
    """A finished study in ``out`` (its batches already there): statistics and what to write."""

    out: Path
    outcome: Outcome
    statistics: dict
    vehicle: Vehicle
    study: Study

    def write(self, plots: bool = True) -> list[str]:
        """Write the results table, the summary and (when some run succeeded) the plots."""
        write_table(self.out / "results.parquet", self.outcome.rows)
        write_atomic(self.out / "summary.json",
                     json.dumps(self.statistics, indent=1, default=float) + "\n")
        names = ["results.parquet", "summary.json", "study.json", "batches/"]
        if plots and self.statistics["ok"]:
            names += plot_study(self.out, self.outcome, self.vehicle, self.study)
        return names

    def text(self) -> str:
        return statistics_text(self.statistics)


def engine_library(v: Vehicle, study: Study, base: dict, say=lambda msg: None) -> tuple[bytes, str]:
    """The C engine of the study's scenario shape (compiled once, cached) as the bytes shipped
    to the workers, and its SHA-256: one binary for every run of the study."""
    k = kern.prepare(v, say=say)
    nominal = parse_scenario(study.scenario, base, v, param_sizes(v), consistency=False)
    eng = c_engine.prepare(k, scenario_functions(k.model, nominal).shape, say=say)
    lib = eng.library.read_bytes()
    return lib, hashlib.sha256(lib).hexdigest()


def _quiet_dask() -> None:
    """Ctrl-C tears the cluster down mid-task; its warnings about that are noise to the user."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def monte_carlo(mission, out: Path, runs: int = 100, seed: int = 0, workers: int = 2,
                scheduler: str | None = None, resume: bool = False, say=lambda msg: None,
                progress=None, threads: int = 1) -> MonteCarlo:
    """Run the mission's ``[montecarlo]`` study into ``out``: ``runs`` runs from ``seed`` on a
    local Dask cluster of ``workers`` (0: serially here) or on ``scheduler``, each batch one call
    of the C engine on ``threads`` threads.

    ``out`` and, with ``resume``, the batches on disk are checked before anything is compiled or
    started; each finished batch is written at once, so an interrupted study can be resumed.
    """
    if not 1 <= runs <= MAX_RUNS:
        raise InputError(f"--runs: expected 1..{MAX_RUNS} runs, got {runs}")
    if seed < 0:
        raise InputError(f"--seed: expected a non-negative integer, got {seed}")
    if workers < 0:
        raise InputError(f"--workers: expected 0 (serial, no Dask) or more, got {workers}")
    if not 1 <= threads <= MAX_THREADS:
        raise InputError(f"--threads: expected 1..{MAX_THREADS} threads per batch, got {threads}")
    v = mission.vehicle
    study = mission.dispersions()
    base = mission.nominal_table(study)
    pl = plan(v, study, seed, runs, out, resume=resume)
    if pl.damaged:
        say(f"{len(pl.damaged)} batch file(s) in {out}/batches cannot be read whole; "
            "recomputing them")
    lib, digest = engine_library(v, study, base, say)
    client = cluster = None
    try:
        if scheduler:
            from distributed import Client

            say(f"connecting to the Dask scheduler at {scheduler}")
            _reachable(scheduler)
            try:
                client = Client(scheduler, timeout=10)
            except OSError as exc:
                raise InputError(f"--scheduler: cannot connect to {scheduler}: {exc}") from None
        elif workers > 0:
            from distributed import Client, LocalCluster

            say(f"starting a local Dask cluster of {workers} worker(s)")
            # the workers share the terminal: on Ctrl-C their warnings about cancelled tasks
            # would bury the one line that matters; their errors still show
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        o = execute(v, base, study, seed, runs, out, lib, digest, client=client, resume=resume,
                    progress=progress, checked=pl, threads=threads)
    except KeyboardInterrupt:
        _quiet_dask()
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    stats = statistics(o, v)
    stats.update({"scenario": study.scenario, "seed": seed, "batch": study.batch,
                  "workers": "scheduler " + scheduler if scheduler else workers, "threads": threads,
                  "engine_sha256": digest, "nominal": o.nominal})
    return MonteCarlo(out, o, stats, v, study)
