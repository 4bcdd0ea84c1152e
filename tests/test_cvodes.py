"""CVODES on its generated right-hand side (sloshgen/simulation/cvodes.py): the compiled Jacobian
against central differences of the right-hand side the reference loops use (the kernel with the
scenario functions in CasADi's VM, another code path), and CVODES' trajectories against the C
engine's DOP853, on vehicles other than the built-in one."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sloshgen import dynamics, kernels, mission
from sloshgen.codegen import config
from sloshgen.codegen.model import layouts
from sloshgen.mission import scenario
from sloshgen.simulation import cvodes, reference, results
from sloshgen.simulation import run as sim

LANDER = Path(__file__).parent / "missions" / "lander.toml"

# a free tumble with held and linear programs in inertial axes (the inputs depend on the state)
FREE = {"duration": 1.0, "output_step": 0.05, "rtol": 1e-10, "atol": 1e-10,
        "initial": {"omega": [0.03, 0.08, -0.05],
                    "deflection_deg": {"oxidizer": [12.0, 30.0], "fuel": [7.0, 200.0]}},
        "inputs": {"T_e": {"t": [0.0, 0.25, 0.6], "value": [[0, 0, 0], [300.0, -800.0, 500.0], [0, 0, 0]],
                           "interpolation": "hold"},
                   "F_e": {"t": [0.2, 0.9], "value": [[100.0, 0, 0], [0, 50.0, -20.0]]}},
        "drift": {"baumgarte": [5.0, 5.0]}}


def cases():
    """(id, vehicle, scenario): the lander (three tanks, quaternions, damping at its thrust) and
    the built-in stage in inertial axes."""
    m = mission.load(LANDER)
    vi = config.with_overrides(config.load(), frame="inertial")
    psizes = {e.name: e.size for e in layouts(vi)[2].entries}
    return [("lander-descent", m.vehicle, m.scenario("descent", integrator="cvodes")),
            ("inertial-free", vi, scenario.parse("free", dict(FREE, integrator="cvodes"), vi, psizes))]


CASES = cases()


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_the_compiled_jacobian_is_the_derivative_of_the_right_hand_side(case):
    _, v, sc = case
    k = kernels.prepare(v)
    fns = dynamics.scenario_functions(k.model, sc)
    x0 = dynamics.initial_state(k.model, sc, fns)
    F = cvodes.prepare(k, fns.shape)
    ref = reference.rhs_function(k.external("ode"), fns, x0.size)
    assert fns.shape.inputs_use_x == (v.frame == "inertial")
    x = x0 + 1e-2 * np.random.default_rng(1).standard_normal(x0.size) * np.maximum(1.0, np.abs(x0))
    t, tm = 0.4, 0.5  # off the constraints: the Baumgarte terms act

    def f(y):
        return np.array(ref(t, y, tm).full()).ravel()

    assert np.allclose(np.array(F(t, x, tm, fns.theta).full()).ravel(), f(x), rtol=1e-13, atol=1e-13)
    J = np.array(F.jacobian()(t, x, tm, fns.theta, 0)[1].full())
    fd = np.empty_like(J)
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = 1e-6 * max(1.0, abs(x[j]))
        fd[:, j] = (f(x + e) - f(x - e)) / (2 * e[j])
    row = np.maximum(np.abs(fd).max(axis=1, keepdims=True), 1e-12)
    err = np.max(np.abs(J - fd) / row)
    assert err < 1e-6, err
    assert np.count_nonzero(J) > 2 * x.size  # a Jacobian with coupling, not a diagonal


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_cvodes_flies_what_dop853_flies(case):
    _, v, sc = case
    k = kernels.prepare(v)
    a = sim.run(v, replace(sc, integrator="dop853"), kernels=k)
    b = sim.run(v, sc, kernels=k)
    assert b.trajectory.integrator == "cvodes" and b.trajectory.stats["n_call_jacF"] > 0
    assert results.compare(a.trajectory, b.trajectory, sc)["max_relative_difference"] < 1e-6
