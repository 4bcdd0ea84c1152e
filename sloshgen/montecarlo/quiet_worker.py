"""Preloaded into every local Dask worker process (``LocalCluster(preload=...)``).

A terminal's Ctrl-C goes to its whole foreground process group, the spawned workers included:
each printed a KeyboardInterrupt traceback (dozens of lines over the one line that matters).
The workers ignore SIGINT; the command itself stops them when Ctrl-C reaches it.

When the command closes the cluster, a worker whose heartbeat is in flight as the scheduler goes
finds the stream closed and logs it at error level with a traceback (seen once under load in the
Ctrl-C test): the scheduler's going away is the command's doing, and the worker closes itself
after it. That one record is dropped; every other error of the worker still shows.
"""

from __future__ import annotations

import logging
import signal


def _not_a_heartbeat_to_a_closed_scheduler(record: logging.LogRecord) -> bool:
    return "Failed to communicate with scheduler during heartbeat" not in record.getMessage()


def dask_setup(worker=None) -> None:
    """distributed's preload hook: SIGINT ignored in this worker process, the heartbeat's record
    of a closed scheduler dropped."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: leave the worker as distributed made it
        pass
    logging.getLogger("distributed.worker").addFilter(_not_a_heartbeat_to_a_closed_scheduler)
