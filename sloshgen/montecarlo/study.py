"""A Monte Carlo study on the client: its directory checked and its batches listed before any
work (:func:`plan`), then computed serially or on Dask and each written at once (:func:`execute`)."""

from __future__ import annotations

import hashlib
import itertools
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sloshgen.codegen.config import Vehicle
from sloshgen.errors import os_problem, signals_held
from sloshgen.mission.dispersions import MonteCarloError, MonteCarloStudy
from sloshgen.staging import Owner, contents, inputs_digest, json_text, mark, write_atomic, write_atomic_with

from .batch import Job, run_batch, run_study_batch


def batches(runs: int, size: int) -> list[list[int]]:
    """Run indices 0..runs-1 in groups of ``size``."""
    return [list(range(a, min(runs, a + size))) for a in range(0, runs, size)]


#: The key of a batch file's provenance in its Parquet metadata.
PROVENANCE = b"sloshgen.batch"


def write_table(path: Path, rows, provenance: dict | None = None) -> None:
    """Rows (a list of dicts, or an Arrow table) as a Parquet table at ``path``, written
    atomically (a batch, or the results), with ``provenance`` in the file's metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = rows if isinstance(rows, pa.Table) else pa.Table.from_pylist(rows)
    if provenance is not None:
        # the data's own digest beside where it came from: --resume takes a batch only if both hold
        signed = dict(provenance, data_sha256=rows_digest(table.to_pylist()))
        table = table.replace_schema_metadata({PROVENANCE: json.dumps(signed, sort_keys=True).encode()})
    write_atomic_with(path, lambda tmp: pq.write_table(table, tmp))


def rows_digest(rows: list[dict]) -> str:
    """SHA-256 of a batch's rows as Parquet gives them back (every double by its exact ``repr``,
    keys sorted): one changed bit in a value changes it."""
    text = json.dumps(rows, sort_keys=True, allow_nan=True, default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def provenance(meta: dict, b: int, idx: list[int]) -> dict:
    """What batch ``b`` of a study is: the study's inputs and seed, and its runs."""
    return {"inputs": meta["inputs"], "seed": meta["seed"], "batch": b, "first_run": idx[0], "last_run": idx[-1],
            "rows": len(idx)}


def read_batch(path: Path) -> tuple[list[dict] | None, dict | None]:
    """:func:`read_batch_table` with the rows as dicts."""
    table, prov = read_batch_table(path)
    return (None if table is None else table.to_pylist()), prov


def read_batch_table(path: Path):
    """A batch file's rows and provenance; (None, None) when it cannot be read whole (truncated,
    not Parquet) or its rows are not those its digest was taken of (a flipped bit in a data page,
    a value rewritten with the metadata kept), provenance None when it carries none (a file of an
    older or foreign writer)."""
    import pyarrow.parquet as pq

    try:  # ParquetFile, not read_table: the datasets layer keeps ~7 kB per file read, for good
        with pq.ParquetFile(path) as f:
            table = f.read(use_threads=False)
    except (OSError, ValueError, EOFError):
        return None, None
    raw = (table.schema.metadata or {}).get(PROVENANCE)
    try:
        prov = json.loads(raw) if raw else None
    except ValueError:
        prov = None
    if isinstance(prov, dict):
        if prov.pop("data_sha256", None) != rows_digest(table.to_pylist()):
            return None, None
    return table, prov


@dataclass
class Outcome:
    """A study's runs as one Arrow table sorted by run index (columns, not a dict per run: the
    client's memory stays that of the numbers, 10^5 runs in tens of MB), the nominal run, and
    what was computed, resumed or recomputed."""

    table: Any
    nominal: dict
    computed_batches: list[int]
    skipped_batches: list[int]
    wall_s: float
    damaged_batches: list[int] = field(default_factory=list)  # unreadable on disk: recomputed
    foreign_batches: list[int] = field(default_factory=list)  # of another study or seed: recomputed

    @property
    def rows(self) -> list[dict]:
        """Every run as a dict (a copy: for small studies and tests)."""
        return self.table.to_pylist()

    @property
    def runs(self) -> int:
        return int(self.table.num_rows)

    def column(self, key: str, ok_only: bool = True):
        """Column ``key`` as a numpy array, of the successful runs only unless ``ok_only`` is off."""
        import numpy as np
        import pyarrow.compute as pc

        col = self.table[key]
        if ok_only:  # only this column filtered: the table itself is never copied
            col = pc.filter(col, pc.equal(self.table["status"], "ok"))
        return np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)

    def failures(self, limit: int = 20) -> tuple[int, list[dict]]:
        """How many runs failed, and the first ``limit`` of them (run, error)."""
        import pyarrow.compute as pc

        bad = self.table.filter(pc.not_equal(self.table["status"], "ok"))
        return int(bad.num_rows), bad.select(["run", "error"]).slice(0, limit).to_pylist()


@dataclass
class Plan:
    """What a study will compute in ``out``: checked before anything is compiled or started."""

    out: Path
    meta: dict
    batches: list[list[int]]
    todo: list[int]
    skipped: list[int]
    damaged: list[int]
    foreign: list[int] = field(default_factory=list)


def plan(v: Vehicle, study: MonteCarloStudy, seed: int, runs: int, out: Path, resume: bool = False) -> Plan:
    """Check ``out`` against the study and list the batches to compute, before any work.

    ``out`` must be absent, empty or a directory of this very study (same seed, batch size,
    dispersions, vehicle: its ``study.json``): a directory of another command (a ``simulate``
    run) or of another study is refused, naming what differs. The same study again replaces the
    batches on disk; with ``resume`` they are kept and read now, whatever the run count was (run
    i depends on (seed, i) only: a study resumed to more runs has the rows of a fresh study of
    that count). A batch that cannot be read whole (a truncated file, a changed value) is
    recomputed, which gives the same rows as the lost ones; so is one whose provenance (inputs,
    seed, runs: its metadata) is not this study's (a file copied in), which is never published.
    """
    meta = {"seed": seed, "runs": runs, "batch": study.batch, "study": study.digest(),
            "vehicle": v.name, "inputs": inputs_digest(replace(v, source=""), study)}
    bdir = out / "batches"
    meta_path = out / "study.json"
    names = contents(out)
    if names and not meta_path.exists():
        raise MonteCarloError(f"--out: {out} is not a Monte Carlo directory (it holds "
                              f"{', '.join(names[:3])}{', ...' if len(names) > 3 else ''}); "
                              "choose another directory")
    if bdir.exists() and any(bdir.iterdir()):
        try:
            old = json.loads(meta_path.read_text())
            if not isinstance(old, dict):
                raise ValueError
        except (OSError, ValueError):
            raise MonteCarloError(f"--out: {meta_path} cannot be read; choose another directory") from None
        diff = sorted(k for k in meta if k != "runs" and old.get(k) != meta[k])
        if diff:
            raise MonteCarloError(f"--out: {out} holds the batches of another study (a different "
                                  f"{', '.join(diff)}); choose another directory")
    groups = batches(runs, study.batch)
    todo, skipped, damaged, foreign = [], [], [], []
    for b, idx in enumerate(groups):
        path = bdir / f"batch-{b:05d}.parquet"
        if resume and path.exists():
            rows, prov = read_batch(path)
            if rows is None or len(rows) != len(idx):
                damaged.append(b)
            elif prov != provenance(meta, b, idx):
                foreign.append(b)
            else:
                skipped.append(b)
                continue
        todo.append(b)
    return Plan(out, meta, groups, todo, skipped, damaged, foreign)


def execute(job: Job, runs: int, out: Path, lib: bytes, client=None, resume: bool = False, progress=None,
            checked: Plan | None = None) -> Outcome:
    """Run every batch of ``job`` (on ``client``, or serially in this process when it is None)."""
    pl = checked or plan(job.vehicle, job.study, job.seed, runs, out, resume)
    bdir = out / "batches"
    try:
        bdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_problem(out, exc) from None
    write_atomic(out / "study.json", json_text(pl.meta))
    mark(out, owner(job), ["study.json", "batches"])
    t0 = time.perf_counter()
    tick = progress or (lambda n: None)
    for b in pl.skipped:
        tick(len(pl.batches[b]))
    if client is None:
        nominal = run_batch(replace(job, threads=1), [-1], lib)[0]
        for b in pl.todo:
            rows = run_batch(job, pl.batches[b], lib)
            write_table(bdir / f"batch-{b:05d}.parquet", rows, provenance(pl.meta, b, pl.batches[b]))
            tick(len(rows))
    else:
        from distributed import as_completed

        from .plugin import DaskStudyPlugin

        # the job and the library reach every worker once, by a worker plugin (a worker that dies
        # and is replaced, or one that joins late, gets it too; a scattered copy died with the only
        # worker that held it); the tasks carry only their runs
        plugin = DaskStudyPlugin(job, lib)
        client.register_plugin(plugin, name=plugin.name)

        def submit(b: int):
            # a Ctrl-C inside distributed's Future.__init__ left a half-built future whose __del__
            # printed an AttributeError traceback after "sloshgen: interrupted": held, it is raised
            # once the future exists (and the CLI's exit releases it)
            with signals_held():
                return client.submit(run_study_batch, plugin.name, pl.batches[b],
                                     key=f"sloshgen-mc-{job.digest[:8]}-{job.seed}-{b}", pure=False, retries=3)

        # a bounded window of batches in flight, each future released once its file is written:
        # the client's memory stays flat in the number of runs
        try:
            waiting = iter(pl.todo)
            window = max(4, 4 * len(client.scheduler_info().get("workers", {})))
            futures = {submit(b): b for b in itertools.islice(waiting, window)}
            # the nominal run here while the workers start on the first batches (their plugin and
            # their first engine load take longer than it)
            nominal = run_batch(replace(job, threads=1), [-1], lib)[0]
            done = as_completed(list(futures))
            for fut in done:
                b = futures.pop(fut)
                rows = fut.result()
                with signals_held():  # the same for a future half released
                    fut.release()
                write_table(bdir / f"batch-{b:05d}.parquet", rows, provenance(pl.meta, b, pl.batches[b]))
                tick(len(rows))
                nxt = next(waiting, None)
                if nxt is not None:
                    new = submit(nxt)
                    futures[new] = nxt
                    done.add(new)
                del fut, rows
        finally:
            try:  # a scheduler that outlives the study does not keep its plugin
                client.unregister_worker_plugin(plugin.name)
            except Exception:  # interrupted, or the cluster already gone: nothing to tidy
                pass
    import pyarrow as pa

    tables, pending = [], []
    for b, idx in enumerate(pl.batches):
        path = bdir / f"batch-{b:05d}.parquet"
        got, prov = read_batch_table(path)
        if got is None or prov != provenance(pl.meta, b, idx):  # changed under the lock's nose
            raise MonteCarloError(f"--out: {path} is not this study's batch {b} any more; rerun with --resume")
        pending.append(got.replace_schema_metadata(None))
        if len(pending) >= 100:  # small tables cost far more than their numbers: merged as they come
            tables.append(pa.concat_tables(pending, promote_options="permissive").combine_chunks())
            pending = []
            pa.default_memory_pool().release_unused()  # the reads' buffers, held by the allocator otherwise
    tables += pending
    for extra in sorted(bdir.glob("batch-*.parquet")):  # of a larger count before: not this study's runs
        tail = extra.stem.split("-")[-1]
        if tail.isdigit() and int(tail) >= len(pl.batches):
            extra.unlink()
    table = pa.concat_tables(tables, promote_options="permissive")  # chunks of 100 batches: no copy
    del tables
    pa.default_memory_pool().release_unused()  # what the reads left in the allocator's caches
    import pyarrow.compute as pc

    order = table["run"]
    if len(order) > 1 and not pc.all(pc.greater(order.slice(1), order.slice(0, len(order) - 1))).as_py():
        table = table.sort_by("run")  # batches are contiguous and in order: sorted already, as a rule
    return Outcome(table, nominal, pl.todo, pl.skipped, time.perf_counter() - t0, pl.damaged, pl.foreign)


def owner(job: Job) -> Owner:
    """Who a Monte Carlo directory belongs to: this study of its scenario, this seed."""
    return Owner("montecarlo", f"dispersion study of scenario {job.study.scenario}",
                 inputs_digest(replace(job.vehicle, source=""), job.study),
                 {"seed": job.seed, "batch": job.study.batch, "threads": job.threads})
