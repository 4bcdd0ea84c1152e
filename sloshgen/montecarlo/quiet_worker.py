"""Preloaded into every local Dask worker process (``LocalCluster(preload=...)``).

A terminal's Ctrl-C goes to its whole foreground process group, the spawned workers included:
each printed a KeyboardInterrupt traceback (dozens of lines over the one line that matters).
The workers ignore SIGINT; the command itself stops them when Ctrl-C reaches it.
"""

from __future__ import annotations

import signal


def dask_setup(worker=None) -> None:
    """distributed's preload hook: SIGINT ignored in this worker process."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: leave the worker as distributed made it
        pass
