"""Monte Carlo dispersion studies of a scenario, executed on Dask (the engine; the dispersions
themselves, their validation and sampling are :mod:`sloshgen.mission.dispersions`).

Execution: batches of ``batch`` runs are Dask tasks on a ``LocalCluster`` (default) or the
scheduler at ``--scheduler``. Each task samples and validates its runs in Python, then integrates
all of them in one call of the C engine (:mod:`sloshgen.simulation.engine`; the scenario's numbers are the
engine's runtime input theta, so nothing is rebuilt per run; ``threads`` threads per call) and
evaluates their outputs in one more. The engine is compiled once on the client and its shared
library shipped to the workers as bytes (with every task): workers need no compiler and every run
uses the same binary, so results do not depend on which worker ran them. Workers must share the client's
platform (the library is x86-64/glibc code where it was built). Each finished batch is written to
``batches/batch-NNNNN.parquet`` at once (a lost worker loses no completed result); ``--resume``
with the same seed and study skips the batches already on disk.

The package: :mod:`~sloshgen.montecarlo.batch` (one batch of runs, on a worker),
:mod:`~sloshgen.montecarlo.study` (the study's batches on disk and their execution, on the
client), :mod:`~sloshgen.montecarlo.report` (statistics and plots), and here the command as one
library call.
"""

from __future__ import annotations

import hashlib
import logging
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from sloshgen import kernels as kern
from sloshgen.codegen.config import Vehicle
from sloshgen.errors import InputError, signals_held
from sloshgen.escape import shown
from sloshgen.limits import MAX_RUNS, MAX_THREADS
from sloshgen.mission.dispersions import MonteCarloError, MonteCarloStudy, sample
from sloshgen.mission.scenario import param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.simulation import engine as c_engine
from sloshgen.staging import DirectoryLock, Owner, check_not_in_use, json_text, mark, write_atomic

from .batch import Batch, Job, Worker, integrate_batch, run_batch, worker
from .report import PLOTS, plot_study, statistics, statistics_text, terminal_errors
from .study import Outcome, Plan, batches, execute, owner, plan, write_table

__all__ = [
    "Batch", "Job", "MonteCarlo", "MonteCarloError", "Outcome", "Plan", "Resources", "Worker", "batches",
    "engine_library", "execute", "integrate_batch", "monte_carlo", "plan", "plot_study", "run_batch", "sample",
    "statistics", "statistics_text", "terminal_errors", "worker", "write_table",
]

# pyarrow, distributed and matplotlib are imported where used: a serial study needs no Dask,
# a --no-plots one no matplotlib, and worker processes start faster without them


@dataclass
class MonteCarlo:
    """A finished study in ``out`` (its batches already there): statistics and what to write.
    It holds the directory's lock until :meth:`write` has published the results."""

    out: Path
    outcome: Outcome
    statistics: dict
    vehicle: Vehicle
    study: MonteCarloStudy
    owner: Owner | None = None
    lock: DirectoryLock | None = None

    def write(self, plots: bool = True) -> list[str]:
        """Write the results table, the summary and (when some run succeeded) the plots; plots of
        an earlier run of this study that this one does not make are removed."""
        try:
            write_table(self.out / "results.parquet", self.outcome.table)
            write_atomic(self.out / "summary.json", json_text(self.statistics))
            names = ["results.parquet", "summary.json", "study.json", "batches/"]
            made = []
            if plots and self.statistics["ok"]:
                made = plot_study(self.out, self.outcome, self.vehicle, self.study)
            for stale in PLOTS:
                if stale not in made and (self.out / stale).exists():
                    (self.out / stale).unlink()
            if self.owner is not None:
                mark(self.out, self.owner, ["results.parquet", "summary.json", "study.json", "batches", *made])
            return names + made
        finally:
            if self.lock is not None:
                self.lock.release()

    def text(self) -> str:
        return statistics_text(self.statistics)


def engine_library(v: Vehicle, study: MonteCarloStudy, base: dict, say=lambda msg: None) -> tuple[bytes, str]:
    """The C engine of the study's scenario shape (compiled once, cached) as the bytes shipped
    to the workers, and its SHA-256: one binary for every run of the study."""
    k = kern.prepare(v, say=say)
    nominal = parse_scenario(study.scenario, base, v, param_sizes(v), consistency=False)
    eng, _ = c_engine.prepare_for(k, nominal, say=say)  # found by its key: no shape built when cached
    lib = eng.library.read_bytes()
    return lib, hashlib.sha256(lib).hexdigest()


def _reachable(address: str) -> None:
    """Refuse a ``tcp://host:port`` scheduler that nothing listens on at once: Dask's client
    retries a refused connection for its whole timeout (10 s) before it gives up."""
    import socket
    from urllib.parse import urlsplit

    try:
        u = urlsplit(address)
        port = u.port
    except ValueError:  # "tcp://[::1", a port that is not a number
        raise InputError(f"--scheduler: {shown(address)} is not an address (expected tcp://HOST:PORT)") from None
    if u.scheme not in ("tcp", "tls") or not u.hostname or port is None:
        raise InputError(f"--scheduler: {shown(address)} is not an address Dask's client takes here "
                         "(expected tcp://HOST:PORT or tls://HOST:PORT)")
    if u.scheme != "tcp":
        return  # TLS: the connection needs the security settings, Dask's client checks it
    try:
        socket.create_connection((u.hostname, port), timeout=10).close()
    except OSError as exc:
        raise InputError(f"--scheduler: cannot connect to {address}: {exc}") from None


def _quiet_dask() -> None:
    """Ctrl-C tears the cluster down mid-task; its warnings about that are noise to the user."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


@dataclass(frozen=True)
class Resources:
    """Where a study runs: a local Dask cluster of ``workers`` processes (0: serially in this
    process) or the scheduler at ``scheduler``; ``threads`` threads per engine call."""

    workers: int = 2
    scheduler: str | None = None
    threads: int = 1

    def check(self) -> None:
        """Refuse impossible numbers in one line each, naming the option."""
        if self.workers < 0:
            raise InputError(f"--workers: expected 0 (serial, no Dask) or more, got {self.workers}")
        if not 1 <= self.threads <= MAX_THREADS:
            raise InputError(f"--threads: expected 1..{MAX_THREADS} threads per batch, got {self.threads}")


#: The Dask configuration of the local cluster's workers (the Nanny hands it to each worker
#: process, a restarted one included). distributed samples every worker's running task's stack
#: every 10 ms and keeps one call tree per second for the last 1000 seconds (twice: all tasks, and
#: per task prefix); a batch spends its time in many short Python calls (sampling, validation,
#: scenario parsing), so each second's trees are tens of kB and a worker grew for its first 17
#: minutes (2 to 5 kB per batch of 20 short runs), for a profile only the dashboard's Profile
#: page shows (empty for these workers now).
#: A dotted key: the Nanny merges this over its whole configuration one level deep only, and
#: each worker process applies the result with dask.config.set, which takes dotted keys.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}


@contextmanager
def _client(res: Resources, say):
    """A Dask client on ``res`` (None for a serial study), closed with its local cluster after."""
    client = cluster = None
    # distributed's sync() schedules a cancel callback when Ctrl-C or SIGTERM interrupts it, and
    # that callback can fail (NameError on its unset future) on the event loop's thread before
    # this thread reaches _quiet_dask below: tornado then logs a traceback over the one line that
    # matters (seen once in 6 CI runs of the SIGTERM test). Loop-callback errors stay silent while
    # the client lives; the tasks' own errors still arrive through their futures.
    if res.scheduler or res.workers > 0:
        # imported first: distributed's import sets the levels of its loggers and tornado's from its
        # configuration, and so undid the silence below when it came after it
        import distributed  # noqa: F401
    callbacks = logging.getLogger("tornado.application")
    level = callbacks.level
    callbacks.setLevel(logging.CRITICAL + 1)
    interrupted = False
    try:
        if res.scheduler:
            from distributed import Client

            say(f"connecting to the Dask scheduler at {res.scheduler}")
            _reachable(res.scheduler)
            try:
                client = Client(res.scheduler, timeout=10)
            except (OSError, ValueError, TypeError) as exc:
                raise InputError(f"--scheduler: cannot connect to {res.scheduler}: {exc}") from None
            try:
                client.wait_for_workers(1, timeout=10)
            except (TimeoutError, OSError):
                raise InputError(f"--scheduler: no worker is attached to {res.scheduler} (start one with "
                                 f"`dask worker {res.scheduler}`)") from None
        elif res.workers > 0:
            from distributed import Client, LocalCluster

            say(f"starting a local Dask cluster of {res.workers} worker(s)")
            # the workers share the terminal: on Ctrl-C their warnings about cancelled tasks
            # would bury the one line that matters; their errors still show. The HTTP server on a
            # free port (":0"): None means 8787, and a second study on the machine warned about it.
            # The workers' statistical profiler is off (WORKER_CONFIG): it is what grew them per batch
            with signals_held():  # a cluster half started cannot be closed cleanly
                cluster = LocalCluster(n_workers=res.workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.ERROR,
                                       preload=["sloshgen.montecarlo.quiet_worker"], config=WORKER_CONFIG)
                client = Client(cluster)
        yield client
    except KeyboardInterrupt:
        _quiet_dask()
        interrupted = True
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if not interrupted:  # after Ctrl-C the loop's callbacks still fail until exit: they stay silent
            callbacks.setLevel(level)


def monte_carlo(mission, out: Path, runs: int = 100, seed: int = 0, resources: Resources = Resources(),
                resume: bool = False, say=lambda msg: None, progress=None) -> MonteCarlo:
    """Run the mission's ``[montecarlo]`` study into ``out``: ``runs`` runs from ``seed`` on
    ``resources`` (a local Dask cluster by default), each batch one call of the C engine.

    ``out`` and, with ``resume``, the batches on disk are checked before anything is compiled or
    started; each finished batch is written at once, so an interrupted study can be resumed.
    """
    if not 1 <= runs <= MAX_RUNS:
        raise InputError(f"--runs: expected 1..{MAX_RUNS} runs, got {runs}")
    if seed < 0:
        raise InputError(f"--seed: expected a non-negative integer, got {seed}")
    resources.check()
    v = mission.vehicle
    study = mission.dispersions()
    base = mission.nominal_table(study)
    check_not_in_use(out)  # a study running there is what a second start hears first
    plan(v, study, seed, runs, out, resume=resume)  # refuse before taking the directory
    lock = DirectoryLock(out).acquire()
    try:
        pl = plan(v, study, seed, runs, out, resume=resume)  # again, now that no one else writes
        if pl.damaged:
            files = ", ".join(f"batch-{b:05d}.parquet" for b in pl.damaged[:3])
            files += ", ..." if len(pl.damaged) > 3 else ""
            say(f"{len(pl.damaged)} batch file(s) in {out}/batches cannot be read whole or fail their data "
                f"digest ({files}); recomputing them")
        if pl.foreign:
            say(f"{len(pl.foreign)} batch file(s) in {out}/batches are not this study's (another seed or "
                "study, or no provenance); recomputing them")
        lib, digest = engine_library(v, study, base, say)
        job = Job(v, base, study, seed, digest, resources.threads)
        with _client(resources, say) as client:
            o = execute(job, runs, out, lib, client=client, resume=resume, progress=progress, checked=pl)
    except BaseException:
        lock.release()
        raise
    stats = statistics(o, v)
    stats.update({"scenario": study.scenario, "seed": seed, "batch": study.batch,
                  "workers": "scheduler " + resources.scheduler if resources.scheduler else resources.workers,
                  "threads": resources.threads, "engine_sha256": digest, "nominal": o.nominal})
    return MonteCarlo(out, o, stats, v, study, owner(job), lock)
