"""The one plotting mechanism of sloshgen: matplotlib's Agg backend chosen once, figures written one
way. Every plot (simulation, linearisation, optimal control, Monte Carlo, the benchmarks) takes
pyplot from :func:`pyplot` and writes through :func:`save`; matplotlib is imported only when a plot
is made, so a ``--no-plots`` command never loads it (0.3 s). Several figures of one command are
drawn side by side on the machine's cores (:func:`draw_all`).
"""

from __future__ import annotations

import functools
import os
import signal
from collections.abc import Callable
from pathlib import Path

#: PNG's zlib level: PIL's default (6) spent 0.2 s of the built-in burn's 1.05 s of plots for
#: files a third smaller; level 1 keeps them a few hundred kB
PNG_COMPRESS_LEVEL = 1


@functools.cache
def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (no display needed), set once per
    process."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: str | Path, dpi: int = 110) -> str:
    """``fig`` as a PNG at ``path``, then closed; the file's name."""
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    pyplot().close(fig)
    return Path(path).name


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def draw_all(jobs: list[Callable[[], object]], workers: int | None = None) -> None:
    """Run ``jobs`` (each draws one figure and writes it), split over ``workers`` processes (the
    cores, at most one per job): this one and children forked from it, which inherit the data
    and write their files themselves. Agg draws the same bits in any process, so the files are
    byte for byte those of a sequential run.

    Why: drawing is matplotlib's Python, 0.15-0.3 s per figure, and one process draws one figure
    at a time. A child that fails is run again here, so its error is raised as itself; when this
    process is interrupted, its children are killed and reaped before the interruption goes on,
    so none writes after the command has cleaned up."""
    n = max(1, min(len(jobs), cores() if workers is None else workers))
    if n == 1 or not hasattr(os, "fork"):
        for job in jobs:
            job()
        return
    chunks = [jobs[k::n] for k in range(n)]
    pyplot()  # imported once, before the fork: every child starts with it
    children: dict[int, list] = {}
    try:
        for chunk in chunks[1:]:
            pid = os.fork()
            if pid == 0:  # pragma: no cover (the child's coverage is not collected)
                code = 1
                try:
                    signal.signal(signal.SIGINT, signal.SIG_DFL)
                    signal.signal(signal.SIGTERM, signal.SIG_DFL)
                    for job in chunk:
                        job()
                    code = 0
                finally:
                    os._exit(code)
            children[pid] = chunk
        for job in chunks[0]:
            job()
        for pid in list(children):
            _, status = os.waitpid(pid, 0)
            chunk = children.pop(pid)
            if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0):
                for job in chunk:  # again here: the child's error, raised as itself
                    job()
    finally:
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except OSError:
                pass
