"""The C engine (sloshgen/simulation/engine.py) against the Python reference loops on the same functions:
RK4 to the bit, DOP853 to round-off of scipy's own algorithm; one build per scenario shape; batches
independent of threads and of their neighbours; failures as one line."""

from dataclasses import replace

import numpy as np
import pytest
from tables import FREE, parsed

from sloshgen import dynamics, kernels, mission
from sloshgen.codegen import config
from sloshgen.simulation import engine, results
from sloshgen.simulation import run as sim
from sloshgen.simulation.trajectory import SimulationError


def builtin(name):
    m = mission.load()
    return m.vehicle, m.scenario_table(name)




def cases():
    """(id, vehicle, raw scenario): body and inertial axes, held and linear programs, constant
    inputs without drift control, a burn, projection on and off, quaternion and direction cosines."""
    v = config.load()
    vi = config.with_overrides(v, frame="inertial")
    vq = replace(v, attitude="quaternion")
    vb, burn = builtin("switch")
    constant = {**{k: val for k, val in FREE.items() if k != "inputs"}, "drift": {}}
    return [("body-held-linear", v, FREE),
            ("constant-inputs-no-drift-control", v, constant),
            ("inertial-projected", vi, dict(FREE, drift={"project": True})),
            ("quaternion", vq, FREE),
            ("burn-gimbal", vb, dict(burn, duration=12.0, output_step=0.1))]


CASES = cases()


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_c_engine_reproduces_the_python_loops(case):
    name, v, raw = case
    k = kernels.prepare(v)
    for integ in ("rk4", "dop853"):
        sc = parsed(v, dict(raw, integrator=integ))
        shape = dynamics.scenario_functions(k.model, sc).shape
        # inputs computed once per run, the kernel fed u itself: the same bits as every stage's
        assert shape.inputs_use_t == (bool(raw.get("inputs")) or "burn" in raw), name
        assert shape.stabilises == ("baumgarte" in raw.get("drift", {})), name
        c = sim.run(v, sc, kernels=k)
        py = sim.run(v, sc, kernels=k, engine="python")
        assert c.trajectory.integrator == f"{integ} (C engine)" and py.trajectory.integrator == integ
        assert np.array_equal(c.trajectory.t, py.trajectory.t)
        diff = results.compare(py.trajectory, c.trajectory, sc)["max_relative_difference"]
        if integ == "rk4":  # the same operations in the same order
            assert diff == 0.0, diff
            assert c.trajectory.stats["rhs_evaluations"] == py.trajectory.stats["rhs_evaluations"]
        else:  # scipy's algorithm: the same steps up to the summation order of its dot products
            assert diff < 1e-10, diff
            n_c, n_py = c.trajectory.stats["rhs_evaluations"], py.trajectory.stats["rhs_evaluations"]
            assert abs(n_c - n_py) <= 0.02 * n_py + 24, (n_c, n_py)  # a step or two (12 RHS each)
        # the outputs evaluated in C are CasADi's
        inv = k.external("invariants")
        a = c.engine.along(c.trajectory.t, c.trajectory.x, c.functions.theta)
        b = results.along(c.functions, inv, c.trajectory)
        for key in ("u", "p", "C"):
            np.testing.assert_allclose(a[key], b[key], rtol=1e-13, atol=1e-13)
        for key in b["invariants"]:
            np.testing.assert_allclose(a["invariants"][key], b["invariants"][key], rtol=1e-12, atol=1e-9)


def test_one_build_serves_every_scenario_of_a_shape():
    v, raw = builtin("switch")
    k = kernels.prepare(v)
    a = parsed(v, dict(raw, duration=4.0, integrator="rk4"))
    changed = dict(raw["burn"], exhaust_velocity=3100.0,
                   gimbal_deg=dict(raw["burn"]["gimbal_deg"], t=[1.0, 1.2, 2.0, 2.4, 3.0, 3.2]))
    b = parsed(v, dict(raw, duration=4.0, integrator="rk4", burn=changed))
    fa, fb = dynamics.scenario_functions(k.model, a), dynamics.scenario_functions(k.model, b)
    assert fa.shape is fb.shape and not np.array_equal(fa.theta, fb.theta)
    ea, eb = engine.prepare(k, fa.shape), engine.prepare(k, fb.shape)
    assert ea.library == eb.library
    ra, rb = sim.run(v, a, kernels=k), sim.run(v, b, kernels=k)
    assert np.max(np.abs(ra.trajectory.x - rb.trajectory.x)) > 1e-3  # theta reached the C code
    for sc, r in ((a, ra), (b, rb)):
        py = sim.run(v, sc, kernels=k, engine="python")
        assert np.array_equal(py.trajectory.x, r.trajectory.x)


def test_batch_is_independent_of_threads_and_of_neighbours():
    v, raw = builtin("switch")
    k = kernels.prepare(v)
    sc = parsed(v, dict(raw, duration=3.0, integrator="rk4", output_step=0.05, step=0.005))
    fns = dynamics.scenario_functions(k.model, sc)
    eng = engine.prepare(k, fns.shape)
    x0 = dynamics.initial_state(k.model, sc, fns)
    rng = np.random.default_rng(1)
    X0 = x0 + rng.normal(scale=1e-3, size=(5, x0.size)) * (np.abs(x0) > 1e-9)
    TH = fns.theta * (1 + rng.normal(scale=1e-3, size=(5, fns.theta.size)))
    one, _, st1 = eng.run_batch(sc, X0, TH, [sc.breakpoints()] * 5, threads=1)
    three, _, st3 = eng.run_batch(sc, X0, TH, [sc.breakpoints()] * 5, threads=3)
    assert not st1.any() and not st3.any()
    assert np.array_equal(one, three)
    alone, _, _ = eng.run_batch(sc, X0[2:3], TH[2:3], [sc.breakpoints()])
    assert np.array_equal(alone[0], one[2])
    single = eng.run(sc, X0[2], TH[2])
    assert np.array_equal(single.x, one[2])
    assert np.max(np.abs(one[0] - one[1])) > 1e-6


def test_standalone_driver_is_the_engine(tmp_path):
    """The --c-driver tree builds with no warning and its program gives the library's bits."""
    v, raw = builtin("burn")
    k = kernels.prepare(v)
    sc = parsed(v, dict(raw, duration=2.0))
    r = sim.run(v, sc, kernels=k)
    files = engine.render(r.model, dynamics.scenario_functions(r.model, sc).shape, k.directory)
    files[engine.DRIVER] = engine.render_driver(r.model, sc, r.functions, r.x0)
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    from sloshgen.codegen import emit

    emit.compile_tree(tmp_path, targets=(engine.PROGRAM,), strict=True)
    ct = engine.run_driver(tmp_path / engine.PROGRAM, tmp_path / "c.csv")
    assert np.array_equal(ct.x, r.trajectory.x) and np.array_equal(ct.t, r.trajectory.t)
    assert "Do not edit" in files[engine.DRIVER] and "Do not edit" in files["sloshgen_engine.c"]


def test_a_diverging_run_stops_with_one_line():
    v = config.load()
    # a thrust of 10^9 N swings the bobs at ~900 rad/s: RK4 at 0.05 s (h omega = 45) explodes
    sc = parsed(v, dict(FREE, integrator="rk4", output_step=0.05, step=0.05, drift={},
                      inputs={"R": [1e9, 0.0, 0.0]}))
    with pytest.raises(SimulationError) as err:
        sim.run(v, sc)
    msg = str(err.value)
    assert "rk4 (C engine): the state became non-finite at t = " in msg and "\n" not in msg


def test_dop853_stops_at_its_step_limit(monkeypatch):
    v = config.load()
    sc = parsed(v, dict(FREE, integrator="dop853", output_step=1.0))
    monkeypatch.setattr(engine, "MAX_SEGMENT_STEPS", 3)
    with pytest.raises(SimulationError, match=r"more than 3 steps between two output times at t = "):
        sim.run(v, sc)


def test_engine_settings_are_checked_in_c():
    v, raw = builtin("coast")
    k = kernels.prepare(v)
    sc = parsed(v, dict(raw, duration=1.0, integrator="rk4"))
    fns = dynamics.scenario_functions(k.model, sc)
    eng = engine.prepare(k, fns.shape)
    x0 = dynamics.initial_state(k.model, sc, fns)
    with pytest.raises(SimulationError, match="invalid integration settings"):
        eng.run(replace(sc, step=-0.1), x0, fns.theta)


def test_the_ctypes_mirrors_match_the_engine_header(tmp_path):
    """sg_settings and sg_stats as the C compiler lays them out (sizeof, offsetof of every field,
    from the rendered sloshgen_engine.h) equal their ctypes mirrors in sloshgen.simulation.engine:
    a field added or reordered on one side only is caught here, not as garbage in a run."""
    import ctypes
    import subprocess

    from sloshgen.dynamics import scenario_functions

    m = mission.load()
    k = kernels.prepare(m.vehicle)
    files = engine.render(k.model, scenario_functions(k.model, m.scenario("coast")).shape, k.directory)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    lines = []
    for struct, mirror in (("sg_settings", engine.Settings), ("sg_stats", engine.Stats)):
        lines.append(f'printf("{struct} size %zu\\n", sizeof({struct}));')
        for field, _ in mirror._fields_:
            lines.append(f'printf("{struct} {field} %zu\\n", offsetof({struct}, {field}));')
    (tmp_path / "probe.c").write_text('#include <stddef.h>\n#include <stdio.h>\n#include "sloshgen_engine.h"\n'
                                      "int main(void) {\n" + "\n".join(lines) + "\nreturn 0;\n}\n")
    subprocess.run(["cc", "-I", str(tmp_path), "-o", str(tmp_path / "probe"), str(tmp_path / "probe.c")],
                   check=True, capture_output=True)
    got = dict(line.rsplit(" ", 1) for line in subprocess.run([str(tmp_path / "probe")], capture_output=True,
                                                              text=True, check=True).stdout.splitlines())
    for struct, mirror in (("sg_settings", engine.Settings), ("sg_stats", engine.Stats)):
        assert int(got[f"{struct} size"]) == ctypes.sizeof(mirror), struct
        for field, _ in mirror._fields_:
            assert int(got[f"{struct} {field}"]) == getattr(mirror, field).offset, (struct, field)
    # and the header names no field the mirror lacks: its struct bodies list exactly these
    header = files["sloshgen_engine.h"]
    for struct, mirror in (("sg_settings", engine.Settings), ("sg_stats", engine.Stats)):
        body = header.split(f"}} {struct};")[0].rsplit("typedef struct {", 1)[1]
        names = [part.split()[-1] for ln in body.splitlines() if ";" in ln
                 for part in ln.split(";")[0].split(",")]  # "long k_first, k_last;" declares two
        assert names == [f for f, _ in mirror._fields_], (struct, names)


def test_the_dop853_tableau_is_the_published_one_as_scipy_holds_it():
    """sloshgen/simulation/dop853.py against scipy's dop853_coefficients (Hairer's dop853.f values),
    bit for bit, and the order conditions the weights must meet: sum B = 1, B . C = 1/2,
    B . C^2 = 1/3, each row of A summing to its node."""
    from scipy.integrate._ivp import dop853_coefficients as dc

    from sloshgen.simulation import dop853 as ours

    n = dc.N_STAGES
    assert ours.N_STAGES == n
    assert np.array_equal(ours.C, dc.C[:n]) and np.array_equal(np.array(ours.A), dc.A[:n, :n])
    for name in ("B", "E3", "E5"):
        assert np.array_equal(getattr(ours, name), getattr(dc, name)), name
    B, C, A = np.array(ours.B), np.array(ours.C), np.array(ours.A)
    assert abs(B.sum() - 1) < 1e-14 and abs(B @ C - 0.5) < 1e-14 and abs(B @ C ** 2 - 1 / 3) < 1e-14
    assert np.allclose(A.sum(axis=1), C, atol=1e-14)
