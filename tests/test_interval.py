"""The compiled shooting interval (sloshgen/ocp/interval.py): its value and its hand-differentiated
Jacobian against CasADi's AD of the plain RK4 interval (ocp.rk4_interval on the SX model)."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from sloshgen import mission, ocp


def _point(s, rng):
    nx = s.model.layout_x.size
    x = np.asarray(s.x0) * (1 + 0.02 * rng.standard_normal(nx)) + 0.01 * rng.standard_normal(nx)
    return [s.study.start + 0.3, 0.21, x, 0.37, np.asarray(s.functions.theta)]


@pytest.mark.parametrize("name, substeps", [("slew", 1), ("switch", 2)])  # switch: the OCP test's build
def test_compiled_interval_and_its_jacobian_equal_ad_of_rk4(name, substeps):
    m = mission.load()
    st = replace(m.study(name), substeps=substeps)
    s = ocp.setup(m.vehicle, st, "compiled")
    compiled = ocp.interval_function(s)
    assert compiled.is_a("External")
    reference = ocp.rk4_interval(s, s.ode)  # MX graph over the SX ODE: CasADi differentiates it
    args = [ca.MX.sym(n, *compiled.sparsity_in(i).shape) for i, n in enumerate(compiled.name_in())]
    z = ca.vertcat(*args[:4])  # t0, h, x, w: what the NLP differentiates (theta is a constant)
    # theta is declared not differentiable: its blocks of jac_Phi are structurally empty
    jp = compiled.jacobian()
    assert [jp.sparsity_out(k).nnz() for k in range(jp.n_out()) if jp.name_out(k).endswith("_theta")] == [0, 0]

    def jac(f):
        xf, inner = f(*args)
        out = ca.vertcat(xf, ca.vec(inner))
        return ca.Function("j", args, [out, ca.jacobian(out, z)])

    jc, jr = jac(compiled), jac(reference)
    rng = np.random.default_rng(1)
    for _ in range(3):
        p = _point(s, rng)
        vc, Jc = (np.array(a) for a in jc(*p))
        vr, Jr = (np.array(a) for a in jr(*p))
        assert vc.shape == (s.model.layout_x.size * substeps, 1)
        np.testing.assert_allclose(vc, vr, rtol=1e-12, atol=1e-12 * np.max(np.abs(vr)))
        scale = np.max(np.abs(Jr), axis=1, keepdims=True) + 1e-300
        assert np.max(np.abs(Jc - Jr) / scale) < 1e-9
        # the columns of time and control are not trivially zero: they are what is being tested
        assert np.min(np.max(np.abs(Jr[:, [1, 2 + s.model.layout_x.size]]), axis=0)) > 0
        if name == "switch":  # a burn: the inputs depend on time, so does the interval
            assert np.max(np.abs(Jr[:, 0])) > 0
