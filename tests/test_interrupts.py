"""An interrupted solve is never published: Ctrl-C or SIGTERM while IPOPT runs (CasADi turns the
KeyboardInterrupt into a return status, NonIpopt_Exception_Thrown, and hands back the iterate)
ends `sloshgen optimize` with 130 / 143 and writes nothing.

The signal is sent at a random moment of a named stage of the solve (the stage's progress line
on stderr starts the clock), with the random delays drawn from a seeded generator so a failure
can be replayed.
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _signal_during(tmp_path, stage: str, sig: int, delay: float):
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "optimize", "slew", "--out", str(out), "--no-plots"],
                         cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    lines = []
    deadline = time.monotonic() + 300
    for line in p.stderr:  # wait for the stage to begin
        lines.append(line)
        if line.startswith(stage) or time.monotonic() > deadline:
            break
    time.sleep(delay)
    p.send_signal(sig)
    rest_out, rest_err = p.communicate(timeout=300)
    return p.returncode, "".join(lines) + rest_err, out


@pytest.mark.parametrize("stage, sig, k", [("rigid-body programme", signal.SIGINT, 0),
                                           ("slosh-aware optimum", signal.SIGINT, 1),
                                           ("slosh-aware optimum", signal.SIGINT, 2),
                                           ("slosh-aware optimum", signal.SIGTERM, 3)])
def test_a_signal_inside_ipopt_publishes_nothing(tmp_path, stage, sig, k):
    delay = float(np.random.default_rng(k).uniform(0.05, 0.6))
    status, err, out = _signal_during(tmp_path, stage, sig, delay)
    expected = 130 if sig == signal.SIGINT else 143
    if status == 0:  # the solve finished before the signal: then the answer is the whole one
        pytest.fail(f"the study finished within {delay:.2f} s of '{stage}': the test's signal came too late")
    assert status == expected, (status, err[-1500:])
    assert "Traceback" not in err, err[-3000:]
    # one line: CasADi printed a WARNING ("KeyboardInterruptException") of its own before it where
    # the signal landed in an evaluation of the NLP's functions rather than in IPOPT's callback
    after = err.split(stage, 1)[1].splitlines()[1:]
    assert after[-1] in ("sloshgen: interrupted", "sloshgen: terminated"), err[-1500:]
    assert not [ln for ln in after if "CasADi" in ln or "WARNING" in ln], err[-1500:]
    assert not out.exists(), sorted(p.name for p in out.iterdir())
    assert [p.name for p in tmp_path.iterdir()] == []  # no staging left beside it either


def _children_of(pid: int) -> list[int]:
    try:
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    except FileNotFoundError:
        return []
    return [int(a) for a in out.split()]


@pytest.mark.parametrize("sig, delay", [(signal.SIGTERM, 0.3), (signal.SIGTERM, 0.9), (signal.SIGTERM, 1.5),
                                        (signal.SIGINT, 0.6)])
def test_a_signal_while_the_dask_cluster_starts_is_one_line(tmp_path, sig, delay):
    """Interrupted while LocalCluster starts its workers (the window where distributed's atexit
    hook printed a 29-line traceback and once left a worker alive): one line, the exit status,
    every worker gone."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # 1000 runs: the command outlasts the longest delay (40 runs had finished within 1.5 s of the
    # cluster's start on a quiet machine, and the signal found nothing to interrupt)
    p = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--runs", "1000", "--workers", "2",
                          "--out", str(tmp_path / "mc"), "--no-plots"], cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    seen = []
    for line in p.stderr:
        seen.append(line)
        if line.startswith("starting a local Dask cluster"):
            break
    time.sleep(delay)
    kids = _children_of(p.pid)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    err = "".join(seen) + err
    if p.returncode == 0:
        pytest.fail(f"the study finished within {delay:.2f} s of the cluster's start: the test's signal came too late")
    assert p.returncode == (143 if sig == signal.SIGTERM else 130), err[-2000:]
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    after = lines[[k for k, ln in enumerate(lines) if ln.startswith("starting a local Dask")][0] + 1:]
    assert "Traceback" not in err and after == ["sloshgen: terminated" if sig == signal.SIGTERM
                                                 else "sloshgen: interrupted"], err[-3000:]
    deadline = time.monotonic() + 20
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [k for k in kids if _alive(k)], "a worker outlived the command"


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read()
    except OSError:
        return b""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purposes
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_ctrl_c_at_a_terminal_reaches_the_workers_too_and_is_still_one_line(tmp_path):
    """A terminal's Ctrl-C is SIGINT to the whole process group, the Dask workers included: each
    worker printed a KeyboardInterrupt traceback (64 lines in all). The workers ignore SIGINT
    (sloshgen/montecarlo/quiet_worker.py); the command stops them and says one line."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = tmp_path / "mc"
    p = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--runs", "4000", "--workers", "2",
                          "--out", str(out), "--no-plots"], cwd=tmp_path, env=env, start_new_session=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    bdir = out / "batches"
    while p.poll() is None and time.monotonic() < deadline and not (bdir.is_dir() and any(bdir.iterdir())):
        time.sleep(0.2)  # until the first batch is on disk: the workers are busy
    kids = _children_of(p.pid)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    lines = [ln.strip() for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "runs:" not in ln]
    assert "Traceback" not in err and lines[-1] == "sloshgen: interrupted", err[-3000:]
    assert lines[:-1] == ["starting a local Dask cluster of 2 worker(s)"] or all(
        ln.startswith(("compiling", "starting")) for ln in lines[:-1]), lines
    deadline = time.monotonic() + 20
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [k for k in kids if _alive(k)], "a worker outlived the command"


def test_a_worker_drops_only_the_heartbeat_record_of_a_closed_scheduler():
    """The preload's filter (sloshgen/montecarlo/quiet_worker.py): the heartbeat's error when the
    command has closed the scheduler is dropped, any other error of the worker is kept."""
    import logging

    from sloshgen.montecarlo import quiet_worker

    log = logging.getLogger("distributed.worker")
    seen = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    h = Keep()
    log.addHandler(h)
    try:
        quiet_worker.dask_setup()
        log.error("Failed to communicate with scheduler during heartbeat.")
        log.error("Unexpected exception during heartbeat. Closing worker.")
    finally:
        log.removeHandler(h)
        log.filters.clear()
        signal.signal(signal.SIGINT, signal.default_int_handler)
    assert seen == ["Unexpected exception during heartbeat. Closing worker."]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_figures_are_drawn_side_by_side_leaves_nothing(tmp_path, sig):
    """Interrupted while forked children draw the plots (sloshgen.plotting: the painter, forked
    when the command starts, and the children its draw_all forks): the command exits as the
    signal, the painter and its children are killed first, and neither the output nor its staging
    directory is left behind."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = tmp_path / "sim"
    warm = [sys.executable, "-m", "sloshgen.cli", "simulate", "--duration", "20", "--no-plots", "--out", str(out)]
    subprocess.run(warm, cwd=tmp_path, env=env, capture_output=True, check=True)  # no compiler among the children
    shutil.rmtree(out)
    p = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "simulate", "--duration", "20", "--out", str(out)],
                         cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    kids: list[int] = []
    drawers: list[int] = []
    while not drawers and p.poll() is None and time.monotonic() < deadline:
        # a forked child runs the parent's command line (matplotlib's font search runs fc-list):
        # the painter, and the children it draws with once the run is done
        kids = [k for k in _children_of(p.pid) if _cmdline(k) == _cmdline(p.pid)]
        drawers = [d for k in kids for d in _children_of(k) if _cmdline(d) == _cmdline(p.pid)]
        time.sleep(0.005)
    if not drawers:
        pytest.fail(f"no child drew a figure (exit {p.poll()}): the machine has one core?")
    kids += drawers
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == (143 if sig == signal.SIGTERM else 130), err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    assert not [k for k in kids if _alive(k)], "a child drawing a figure outlived the command"
    assert not out.exists() and [q.name for q in tmp_path.iterdir()] == []


GC_SIGNAL = """
import gc, signal, sys, time
from sloshgen import cli
sig = signal.Signals[sys.argv[1]]
fired = []

def callback(phase, info):
    if phase == "start" and not fired:
        fired.append(1)
        signal.raise_signal(sig)  # its Python handler runs here, inside the callback

signal.signal(sig, cli._terminate if sig == signal.SIGTERM else cli._interrupt)
gc.callbacks.append(callback)
try:
    gc.collect()
    time.sleep(2)  # the signal sent again arrives here
    print("not raised")
except BaseException as exc:
    print("raised", type(exc).__name__, "after the callback" if fired else "before it")
"""


@pytest.mark.parametrize("sig,exc", [("SIGTERM", "Terminated"), ("SIGINT", "KeyboardInterrupt")])
def test_a_signal_inside_a_garbage_collector_callback_is_raised_after_it(sig, exc):
    """A SIGTERM that landed in distributed's gc callback (its GCDiagnosis, in the process holding
    the Dask scheduler) raised Terminated there, which Python prints with a traceback and drops
    (the full suite caught it once): the handler sends the signal again after the callback. In a
    fresh interpreter: a test runner's worker has signal state of its own."""
    p = subprocess.run([sys.executable, "-c", GC_SIGNAL, sig], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.stdout.strip() == f"raised {exc} after the callback", (p.stdout, p.stderr[-2000:])
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr[-2000:]
