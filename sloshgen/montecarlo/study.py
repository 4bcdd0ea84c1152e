"""A Monte Carlo study on the client: its directory checked and its batches listed before any
work (:func:`plan`), then computed serially or on Dask and each written at once (:func:`execute`)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from sloshgen.codegen.config import Vehicle
from sloshgen.errors import os_problem
from sloshgen.mission.dispersions import MonteCarloError, MonteCarloStudy
from sloshgen.staging import write_atomic

from .batch import Job, run_batch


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


def plan(v: Vehicle, study: MonteCarloStudy, seed: int, runs: int, out: Path, resume: bool = False) -> Plan:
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


def execute(job: Job, runs: int, out: Path, lib: bytes, client=None, resume: bool = False, progress=None,
            checked: Plan | None = None) -> Outcome:
    """Run every batch of ``job`` (on ``client``, or serially in this process when it is None)."""
    pl = checked or plan(job.vehicle, job.study, job.seed, runs, out, resume)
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
    nominal = run_batch(replace(job, threads=1), [-1], lib)[0]
    if client is None:
        for b in pl.todo:
            rows = run_batch(job, pl.batches[b], lib)
            write_table(bdir / f"batch-{b:05d}.parquet", rows)
            tick(len(rows))
    else:
        from distributed import as_completed

        [lib_f] = client.scatter([lib], broadcast=True, hash=False)
        futures = {client.submit(run_batch, job, pl.batches[b], lib_f,
                                 key=f"sloshgen-mc-{job.digest[:8]}-{job.seed}-{b}", pure=False, retries=3): b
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
