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
