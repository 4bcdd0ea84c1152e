"""Several runs per step (sloshgen/simulation/lanes.py): an RK4 batch integrated four runs at a
time over GCC vector types gives, run by run, the bits of each run integrated alone by the scalar
engine (``Engine.run``: one run per call, no lanes), on the built-in stage in body and inertial
axes and on the lunar lander; a run that goes non-finite in a group is reported exactly as alone."""

from pathlib import Path

import numpy as np
import pytest
from tables import FREE, parsed

from sloshgen import dynamics, kernels, mission
from sloshgen.codegen import config
from sloshgen.simulation import engine, lanes

LANDER = Path(__file__).parent / "missions" / "lander.toml"
#: lanes.c runs where the processor has AVX2 (x86-64 Linux: its flags in /proc/cpuinfo)
AVX2 = Path("/proc/cpuinfo").exists() and " avx2" in Path("/proc/cpuinfo").read_text()

def cases():
    m = mission.load()
    lander = mission.load(LANDER)
    burn = dict(m.scenario_table("switch"), duration=4.0, integrator="rk4")
    inertial = config.with_overrides(config.load(), frame="inertial")
    low = lander.scenario_table(lander.default_scenario)
    return [("builtin-switch-burn", m.vehicle, burn),
            ("inertial-projected", inertial, dict(FREE, integrator="rk4", drift={"project": True})),
            ("lander", lander.vehicle, dict(low, integrator="rk4", duration=min(3.0, low["duration"])))]


CASES = cases()


def batch(v, raw, runs=6):
    k = kernels.prepare(v)
    sc = parsed(v, raw)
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
        # every run stepped in its group of four or in the short one of two, none again alone
        assert [st["group"] for st in stats] == [4, 4, 4, 4, 2, 2]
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
    assert stats[2]["t_fail"] == st1[0]["t_fail"] and stats[2]["group"] == 1  # integrated again alone
    for i in (0, 1, 3):
        assert status[i] == 0 and stats[i]["group"] == 4 and np.array_equal(xs[i], eng.run(sc, X0[i], TH[i]).x)


def test_comparisons_are_lane_functions_and_any_other_is_refused():
    """GCC compiles a comparison of vectors and converts its -1 to a double silently (a NaN): the
    rewriting turns CasADi's comparisons, logic and if_else into lane functions that give 1 or 0
    as C does on doubles, and code still comparing reals is refused (no lanes)."""
    import casadi as ca

    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [ca.if_else(x > 0, x, -2 * x) + (x <= y) + ca.logic_not(x) + ca.logic_and(x, y)])
    text = lanes.source([f])
    assert text is not None
    body = lanes._functions_only(text)
    for op in ("sgl_lt(", "sgl_le(", "sgl_not(", "sgl_and(", "sgl_ifz("):
        assert op in body
    assert lanes.covered(text)
    assert not lanes.covered("static int casadi_f0(void) {\n  a1=(a2<w3);\n  return 0;\n}\n")
    assert not lanes.covered("static int casadi_f1(void) {\n  a1=a2?a3:a4;\n  return 0;\n}\n")
    # loops' integer and pointer comparisons are not on reals
    assert lanes.covered("static int casadi_f2(void) {\n  for (rr=(&w14), cs=w05+0; cs!=w05+1; cs+=1) *rr++ = *cs;\n}\n")


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_outputs_along_a_batch_are_each_samples_alone(case):
    """Engine.along evaluates four samples at once (inputs, attitude, invariants in lanes.c): each
    sample's bits are those of the sample evaluated alone (one row: the scalar path)."""
    _, v, raw = case
    eng, sc, X0, TH = batch(v, raw, runs=3)
    xs, _, status = eng.run_batch(sc, X0, TH, [sc.breakpoints()] * 3)
    assert not status.any()
    K = xs.shape[1]
    t = np.tile(np.linspace(0.0, sc.duration, K), 3)
    x = xs.reshape(3 * K, -1)
    together = eng.along(t, x, TH, rows=K)
    for i in (0, K // 2 + 1, 3 * K - 1):  # in the first group, a middle one, the unpaired tail
        alone = eng.along(t[i:i + 1], x[i:i + 1], TH[i // K])
        for key in ("u", "p", "C"):
            assert np.array_equal(together[key][i:i + 1], alone[key]), (key, i)
        for name, val in together["invariants"].items():
            assert np.array_equal(val[i:i + 1], alone["invariants"][name]), (name, i)
