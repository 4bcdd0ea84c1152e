"""An interrupted solve is never published: Ctrl-C or SIGTERM while IPOPT runs (CasADi turns the
KeyboardInterrupt into a return status, NonIpopt_Exception_Thrown, and hands back the iterate)
ends `sloshgen optimize` with 130 / 143 and writes nothing.

The signal is sent at a random moment of a named stage of the solve (the stage's progress line
on stderr starts the clock), with the random delays drawn from a seeded generator so a failure
can be replayed.
"""

import os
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
    assert err.strip().splitlines()[-1] in ("sloshgen: interrupted", "sloshgen: terminated")
    assert not out.exists(), sorted(p.name for p in out.iterdir())
    assert [p.name for p in tmp_path.iterdir()] == []  # no staging left beside it either
