"""The error classes of every sloshgen command: one hierarchy, one exit status per class.

Every refusal names the field or path and the problem in one line. The CLI maps the classes to
exit statuses and prints no traceback for them; anything else is a bug and keeps its traceback.

* :class:`InputError` (exit 2): the user's input is wrong (a configuration field, an argument, an
  output path that names a file where a directory is needed). Nothing has run, nothing is written.
* :class:`RunError` (exit 1): the input was valid but the run could not complete: the environment
  (no compiler, an unwritable or full disk, a damaged cache) or the computation (an integration
  that fails, an optimiser that does not converge). Nothing of the run is published.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class SloshgenError(Exception):
    """Base class: a failure that is reported as one line, without a traceback."""

    exit_status = 1


class InputError(SloshgenError, ValueError):
    """Bad input (exit status 2); the message names the field or argument."""

    exit_status = 2


class RunError(SloshgenError):
    """A valid request that could not be completed (exit status 1)."""

    exit_status = 1


class BuildError(RunError):
    """Generating or compiling C failed: no compiler, a compiler error or warning, a bad library."""


def os_problem(path, exc: OSError, doing: str = "cannot write") -> RunError:
    """A one-line :class:`RunError` for an operating-system refusal (permissions, full disk)."""
    reason = exc.strerror or type(exc).__name__
    return RunError(f"{path}: {doing}: {reason}")


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, a batch scheduler, a container stop): handled as Ctrl-C is, every
    staging removed and nothing half-written, then exit 143."""


#: Set when SIGTERM ("requested") or Ctrl-C ("interrupted") arrived: the exception either raises
#: can be swallowed (a signal handler that runs inside a ``__del__`` or a C callback; CasADi turns
#: a KeyboardInterrupt inside IPOPT into a return status), so every solve and every publication
#: checks this too (:func:`check_terminated`).
TERMINATION = {"requested": False, "interrupted": False}


def check_terminated() -> None:
    """Raise :class:`Terminated` if SIGTERM arrived, KeyboardInterrupt if Ctrl-C did, even if
    their exception was lost on the way."""
    if TERMINATION["requested"]:
        raise Terminated()
    if TERMINATION["interrupted"]:
        raise KeyboardInterrupt()


@contextmanager
def signals_held(deliver: bool = True) -> Iterator[list[int]]:
    """Ctrl-C and SIGTERM held back while the block runs; yields the list of those that arrived.

    ``deliver=True``: raised after the block, so their handlers run then. (distributed's
    LocalCluster interrupted while its workers start leaves a cluster this process never got hold
    of, whose atexit hook then fails with a traceback; delivered after the block, the signal finds
    the cluster assigned and closed by the caller.)

    ``deliver=False``: only recorded in :data:`TERMINATION`, for :func:`check_terminated` to raise
    after the C code that called the block returns. This is for IPOPT's solve and its Python
    callback: an exception raised in the callback, even in a conversion of CasADi's arguments, is
    printed by the binding with its traceback and then lost, and one raised while CasADi checks
    for signals in its own evaluations is printed as a WARNING line. The callback sees the list
    and asks IPOPT to stop.
    A SIGTERM whose previous handler is the default one is delivered all the same (it ends the
    process, as it would have).

    Outside the main thread (where no handler can be set) nothing is held."""
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    pending: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: pending.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield pending
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for got in dict.fromkeys(pending):
            was = previous[signal.Signals(got)]
            if deliver or was is signal.SIG_DFL:
                signal.raise_signal(got)
            elif was is not signal.SIG_IGN:
                TERMINATION["requested" if got == signal.SIGTERM else "interrupted"] = True
