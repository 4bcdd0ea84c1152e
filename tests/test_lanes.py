"""Several runs per step (sloshgen/simulation/lanes.py): an RK4 batch integrated four runs at a
time over GCC vector types gives, run by run, the bits of each run integrated alone by the scalar
engine (``Engine.run``: one run per call, no lanes), on the built-in stage in body and inertial
axes and on the lunar lander; a run that goes non-finite in a group is reported exactly as alone."""

from pathlib import Path

import numpy as np
import pytest

from sloshgen import dynamics, kernels, mission
from sloshgen.codegen import config
from sloshgen.codegen.model import layouts
from sloshgen.mission import scenario
from sloshgen.simulation import engine, lanes

LANDER = Path(__file__).parent / "missions" / "lander.toml"
#: lanes.c runs where the processor has AVX2 (x86-64 Linux: its flags in /proc/cpuinfo)
AVX2 = Path("/proc/cpuinfo").exists() and " avx2" in Path("/proc/cpuinfo").read_text()

FREE = {"duration": 1.0, "output_step": 0.05, "step": 0.005,
        "initial": {"omega": [0.03, 0.08, -0.05],
                    "deflection_deg": {"oxidizer": [12.0, 30.0], "fuel": [7.0, 200.0]}},
        "parameters": {"mu": 0.0},
        "inputs": {"T_e": {"t": [0.0, 0.25, 0.6], "value": [[0, 0, 0], [300.0, -800.0, 500.0], [0, 0, 0]],
                           "interpolation": "hold"},
                   "F_e": {"t": [0.2, 0.9], "value": [[100.0, 0, 0], [0, 50.0, -20.0]]}},
        "drift": {"project": True}}


def make(v, raw):
    psizes = {e.name: e.size for e in layouts(v)[2].entries}
    return scenario.parse("t", raw, v, psizes)


def cases():
    m = mission.load()
    lander = mission.load(LANDER)
    burn = dict(m.scenario_table("switch"), duration=4.0, integrator="rk4")
    inertial = config.with_overrides(config.load(), frame="inertial")
    low = lander.scenario_table(lander.default_scenario)
    return [("builtin-switch-burn", m.vehicle, burn),
            ("inertial-projected", inertial, FREE),
            ("lander", lander.vehicle, dict(low, integrator="rk4", duration=min(3.0, low["duration"])))]


CASES = cases()


def batch(v, raw, runs=6):
    k = kernels.prepare(v)
    sc = make(v, raw)
    fns = dynamics.scenario_functions(k.model, sc)
    eng = engine.prepare(k, fns.shape)
    x0 = dynamics.initial_state(k.model, sc, fns)
    rng = np.random.default_rng(3)
    X0 = x0 + rng.normal(scale=1e-3, size=(runs, x0.size)) * (np.abs(x0) > 1e-9)
    TH = fns.theta * (1 + rng.normal(scale=1e-3, size=(runs, fns.theta.size)))
    return eng, sc, X0, TH


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_each_lane_is_its_run_alone(case):
    _, v, raw = case
    eng, sc, X0, TH = batch(v, raw)
    assert (eng.library.parent / "lanes.c").exists(), "the engine was built without lanes"
    assert eng.lanes == (lanes.LANES if AVX2 else 1)
    for threads in (1, 2):  # a group of four and one of two; on two threads, groups side by side
        xs, stats, status = eng.run_batch(sc, X0, TH, [sc.breakpoints()] * len(X0), threads=threads)
        assert not status.any()
        for i in range(len(X0)):
            alone = eng.run(sc, X0[i], TH[i])
            assert np.array_equal(xs[i], alone.x), f"run {i} differs from its run alone"
            assert stats[i]["rhs_evaluations"] == alone.stats["rhs_evaluations"]
    assert np.max(np.abs(xs[0] - xs[1])) > 1e-9  # the lanes do carry different runs


def test_a_run_that_fails_in_a_group_is_reported_as_alone():
    _, v, raw = CASES[0]
    eng, sc, X0, TH = batch(v, raw, runs=4)
    TH[2] = TH[2] * 1e200  # this run overflows; its neighbours in the group do not
    xs, stats, status = eng.run_batch(sc, X0, TH, [sc.breakpoints()] * 4)
    one, st1, status1 = eng.run_batch(sc, X0[2:3], TH[2:3], [sc.breakpoints()])
    assert status[2] != 0 and status[2] == status1[0]
    assert stats[2]["t_fail"] == st1[0]["t_fail"]
    for i in (0, 1, 3):
        assert status[i] == 0 and np.array_equal(xs[i], eng.run(sc, X0[i], TH[i]).x)


def test_what_the_rewriting_does_not_cover_does_not_compile():
    """A branch on a real number has no vector form: the rewritten code must not compile, so the
    engine falls back to one run at a time instead of computing something else."""
    import casadi as ca

    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ca.if_else(x > 0, x, -2 * x)])
    g = ca.Function("g", [x], [ca.sin(x) * x + 1.5])
    assert lanes.source([g]) is not None
    assert lanes.source([f]) is None
