"""`sloshgen bench`: peers agree with sloshgen before anything is timed; a smoke run of the harness."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _missing(mod):
    return importlib.util.find_spec(mod) is None


@pytest.fixture(scope="module")
def setup2():
    from sloshgen import kernels
    from sloshgen.bench import peers
    from sloshgen.bench import timing as bench_peers

    v = bench_peers.vehicle(2)
    k = kernels.prepare(v)
    P = peers.params_of(v)
    return peers, P, peers.Sloshgen(k.model, k.external("ode"), P)


@pytest.mark.parametrize("peer,mod,tol", [("Pinocchio", "pinocchio", 1e-8), ("MuJoCo", "mujoco", 1e-8),
                                          ("PyDy", "pydy", 1e-12)])
def test_peer_gives_the_same_accelerations(setup2, peer, mod, tol):
    """Independent formulations (Featherstone's ABA, MuJoCo's CRB + sparse factorisation, Kane's
    method in minimal coordinates) against the verified kernel at random states. The tolerance of
    the joint-space peers reflects the tiny axial inertia a point bob needs on a spherical joint."""
    if _missing(mod):
        pytest.skip(f"{mod} not installed (pip install -e '.[bench]')")
    peers, P, sg = setup2
    impl = getattr(peers, peer)(P)
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(5):
        s = peers.random_state(P, rng)
        worst = max(worst, peers.agreement(sg.accelerations(s), impl.accelerations(s)))
    assert worst < tol


def test_agreement_check_can_fail(setup2):
    """A peer with a wrong bob mass is caught by the same check."""
    if _missing("pinocchio"):
        pytest.skip("pinocchio not installed (pip install -e '.[bench]')")
    from dataclasses import replace

    peers, P, sg = setup2
    bad = peers.Pinocchio(replace(P, m=[P.m[0] * 1.01] + P.m[1:]))
    s = peers.random_state(P, np.random.default_rng(2))
    assert peers.agreement(sg.accelerations(s), bad.accelerations(s)) > 1e-4


def test_bench_smoke_run_writes_table_and_plot(tmp_path):
    out = tmp_path / "b"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "bench", "--pendulums", "1", "--repeats", "1",
                        "--quick", "--out", str(out)], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    assert {f.name for f in out.iterdir()} == {"peers.md", "peers.png", "sloshgen-output.json"}
    text = (out / "peers.md").read_text()
    assert "sloshgen C ode" in text and "CasADi SX VM ode" in text
    for mod in ("pinocchio", "mujoco", "pydy"):
        if _missing(mod):
            assert f"{mod}: not installed, skipped" in p.stderr
        else:
            assert "agrees with sloshgen" in p.stderr


def test_bench_refuses_bad_pendulum_list(tmp_path):
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "bench", "--pendulums", "1,x", "--out",
                        str(tmp_path / "b")], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2 and "--pendulums" in p.stderr and p.stderr.strip().count("\n") == 0
