"""The one plotting mechanism of sloshgen: matplotlib's Agg backend chosen once, figures written one
way. Every plot (simulation, linearisation, optimal control, Monte Carlo, the benchmarks) takes
pyplot from :func:`pyplot` and writes through :func:`save`; matplotlib is imported only when a plot
is made, so a ``--no-plots`` command never loads it (0.3 s). Several figures of one command are
drawn side by side on the machine's cores (:func:`draw_all`), by a process that imported matplotlib
while the command computed where the command started one (:func:`start_painter`).
"""

from __future__ import annotations

import atexit
import functools
import importlib
import os
import pickle
import signal
import struct
import time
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


def _run(jobs: list[Callable[[], object]]) -> None:
    for job in jobs:
        job()


def _fork(body: Callable[[], object]) -> int:
    """A child forked to run ``body`` with the default SIGINT and SIGTERM (the command's handlers
    would raise in it as in the command), exiting 0 when it returns; its pid here."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover (the child's coverage is not collected)
        code = 1
        try:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            body()
            code = 0
        finally:
            os._exit(code)
    return pid


def draw_all(jobs: list[Callable[[], object]], workers: int | None = None) -> None:
    """Run ``jobs`` (each draws one figure and writes it), split over ``workers`` processes (the
    cores, at most one per job): this one and children forked from it, which inherit the data
    and write their files themselves. Agg draws the same bits in any process, so the files are
    byte for byte those of a sequential run.

    Why: drawing is matplotlib's Python, 0.15-0.3 s per figure, and one process draws one figure
    at a time. A child that fails is run again here, so its error is raised as itself; when this
    process is interrupted, its children are killed and reaped before the interruption goes on,
    so none writes after the command has cleaned up."""
    if workers is None and _PAINTER and _PAINTER[0].draw(jobs):
        return
    n = max(1, min(len(jobs), cores() if workers is None else workers))
    if n == 1 or not hasattr(os, "fork"):
        _run(jobs)
        return
    chunks = [jobs[k::n] for k in range(n)]
    pyplot()  # imported once, before the fork: every child starts with it
    children: dict[int, list] = {}
    try:
        for chunk in chunks[1:]:
            children[_fork(functools.partial(_run, chunk))] = chunk
        _run(chunks[0])
        for pid in list(children):
            _, status = os.waitpid(pid, 0)
            chunk = children.pop(pid)
            if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0):
                _run(chunk)  # again here: the child's error, raised as itself
    finally:
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except OSError:
                pass


# ----------------------------------------------------------------------------------------------
# The painter: matplotlib imported while the command computes
# ----------------------------------------------------------------------------------------------

#: This process's painter, once started (:func:`start_painter`).
_PAINTER: list[_Painter] = []


class _Painter:
    """A child forked at a command's start: it imports matplotlib (0.4-0.6 s, the largest part of
    a simulation's plots) while the command computes, then runs the :func:`draw_all` it is sent
    (the jobs pickled through a pipe) and answers 0 when every figure was written. Its figures
    are the bytes this process would draw (Agg draws the same bits in any process)."""

    def __init__(self, preload: tuple[str, ...]):
        jobs_r, self._jobs = os.pipe()
        self._done, done_w = os.pipe()
        def serve():  # pragma: no cover (the child's coverage is not collected)
            # its own process group: it and the children its draw_all forks are stopped as one
            os.setpgid(0, 0)
            os.close(self._jobs)
            os.close(self._done)
            _serve(jobs_r, done_w, preload)

        self.pid: int | None = _fork(serve)
        try:
            os.setpgid(self.pid, self.pid)  # set on both sides of the fork: whichever runs first
        except OSError:
            pass
        os.close(jobs_r)
        os.close(done_w)
        atexit.register(self.close)

    def draw(self, jobs: list[Callable[[], object]]) -> bool:
        """Whether the painter drew ``jobs``: False when they cannot be pickled or it failed (the
        caller then draws them itself, and a figure's error is raised there as itself)."""
        if self.pid is None:
            return False
        try:
            payload = pickle.dumps(jobs)
        except Exception:  # a closure, a module: drawn in this process
            return False
        try:
            os.write(self._jobs, struct.pack("<Q", len(payload)))
            view = memoryview(payload)
            while view:
                view = view[os.write(self._jobs, view):]
            ok = os.read(self._done, 1) == b"\0"
        except OSError:
            ok = False
        except BaseException:  # interrupted while it draws: it must not write after the cleanup
            self.close()
            raise
        if not ok:
            self.close()
        return ok

    def close(self) -> None:
        """Stop the painter and the children it draws with, and wait until none is left: idle or
        still importing, it has nothing to finish; interrupted, none may write after the command
        cleans up."""
        if self.pid is None:
            return
        pid, self.pid = self.pid, None
        try:
            os.killpg(pid, signal.SIGKILL)
        except OSError:
            pass
        for fd in (self._jobs, self._done):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            os.waitpid(pid, 0)
        except OSError:
            pass
        deadline = time.monotonic() + 5.0
        while _group_alive(pid) and time.monotonic() < deadline:
            time.sleep(0.002)


def _group_alive(pgid: int) -> bool:
    """Whether a process of group ``pgid`` still runs (a zombie does not: it writes nothing)."""
    try:
        names = os.listdir("/proc")
    except OSError:  # no procfs: the signal's delivery is all there is to wait for
        return False
    for d in names:
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                return True
    return False


def _read_exactly(fd: int, n: int) -> bytes | None:
    out = b""
    while len(out) < n:
        chunk = os.read(fd, n - len(out))
        if not chunk:
            return None
        out += chunk
    return out


def _serve(jobs_r: int, done_w: int, preload: tuple[str, ...]) -> None:  # pragma: no cover (child)
    pyplot()
    for name in preload:  # the modules the jobs' functions live in, imported before they come
        importlib.import_module(name)
    while True:
        head = _read_exactly(jobs_r, 8)
        if head is None:  # the command is done (or gone)
            return
        payload = _read_exactly(jobs_r, struct.unpack("<Q", head)[0])
        if payload is None:
            return
        try:
            draw_all(pickle.loads(payload))
            os.write(done_w, b"\0")
        except Exception:
            os.write(done_w, b"\1")


def start_painter(preload: tuple[str, ...] = ()) -> None:
    """Fork this process's painter now, before a command computes: its next :func:`draw_all`
    is drawn there, matplotlib already imported (and ``preload``, the modules of the jobs'
    functions). Once per process; nothing where fork is missing or the machine has one core."""
    if _PAINTER or not hasattr(os, "fork") or cores() < 2:
        return
    _PAINTER.append(_Painter(preload))
