"""Radau collocation: the scheme against its closed forms, the compiled point functions against
CasADi's AD, the study options (the optimum against the multiple-shooting one is in
``tests/test_ocp.py``, on its slew)."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from sloshgen import mission, ocp
from sloshgen.ocp import collocation, interval

# Radau IIA's stability functions, the (d-1, d) Pade approximants of exp(z) (Hairer and Wanner,
# Solving ODEs II, IV.5): what the collocation equations must reproduce on y' = z y
PADE = {
    1: lambda z: 1 / (1 - z),
    2: lambda z: (1 + z / 3) / (1 - 2 * z / 3 + z ** 2 / 6),
    3: lambda z: (1 + 2 * z / 5 + z ** 2 / 20) / (1 - 3 * z / 5 + 3 * z ** 2 / 20 - z ** 3 / 60),
}


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_collocation_equations_are_the_radau_iia_method(degree):
    tau, C, D = collocation.radau(degree)
    assert tau[0] == 0.0 and tau[-1] == 1.0 and np.allclose(D, np.eye(degree + 1)[-1])
    # C differentiates every polynomial of degree <= d exactly at the points
    rng = np.random.default_rng(degree)
    p = np.poly1d(rng.normal(size=degree + 1))
    assert np.allclose(p(tau) @ C, np.polyder(p)(tau), atol=1e-12)
    # one step of y' = z y, y(0) = 1: sum_r C[r, j] y_r = z y_j for j = 1..d, y_0 = 1
    for z in (-0.7, 0.3, -5.0, -50.0):
        A = C[1:, 1:].T - z * np.eye(degree)
        y = np.linalg.solve(A, -C[0, 1:])
        assert abs(y[-1] - PADE[degree](z)) < 1e-12 * max(1.0, abs(PADE[degree](z)))


@pytest.fixture(scope="module")
def slew_setup():
    m = mission.load()
    st = replace(m.study("slew"), intervals=20, transcription="radau", hessian="exact")
    return ocp.setup(m.vehicle, st)


def test_compiled_point_function_and_its_derivatives_equal_ad(slew_setup):
    s = slew_setup
    m = s.model
    nx, nth = m.layout_x.size, s.functions.theta.size
    F_sx, _ = interval.rhs(s.ode, ocp.control_inputs(s), s.functions.shape.stabilise, nx, nth)
    F_c = ocp.collocation_function(s)  # the compiled library, to second order
    assert isinstance(F_c, ca.Function) and F_c.class_name() == "External"
    t, x, w, th = ca.MX.sym("t"), ca.MX.sym("x", nx), ca.MX.sym("w"), ca.MX.sym("theta", nth)
    lam = ca.MX.sym("lam", nx)
    z = ca.vertcat(t, x, w)
    outs = {}
    for label, F in (("ad", F_sx), ("compiled", F_c)):
        f = F(t, x, w, th)
        outs[label] = ca.Function(label, [t, x, w, th, lam],
                                  [f, ca.jacobian(f, z), ca.hessian(ca.dot(lam, f), z)[0]])
    # a state off rest: swinging bobs, a rate, the rods not quite at their length
    rng = np.random.default_rng(1)
    x0 = np.array(s.x0) + 0.01 * rng.normal(size=nx)
    args = (0.4, x0, 0.6, s.functions.theta, rng.normal(size=nx))
    ref, got = outs["ad"](*args), outs["compiled"](*args)
    for a, b, what in zip(ref, got, ("value", "Jacobian", "Hessian of lambda' F")):
        a, b = np.array(a), np.array(b)
        assert np.max(np.abs(a)) > 0, what
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(a)), what


def test_exact_hessian_needs_collocation_and_a_robust_study_shooting():
    from sloshgen.validate import ConfigError

    m = mission.load()

    def study(name, **table):
        tables = dict(m.tables, study={**m.tables["study"], name: {**m.tables["study"].get(name, {}), **table}})
        return replace(m, tables=tables).study(name)

    with pytest.raises(ConfigError, match=r"study\.slew\.hessian: .*radau"):
        study("slew", hessian="exact")
    with pytest.raises(ConfigError, match=r"study\.slew\.transcription: expected one of shooting, radau"):
        study("slew", transcription="trapezoid")
    with pytest.raises(ConfigError, match=r"study\.slew_robust\.transcription"):
        study("slew_robust", transcription="radau")
