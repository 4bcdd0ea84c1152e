"""The CasADi functions against the sympy derivation of systems (1) and (2) at random points."""

from functools import cache

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from sloshgen.codegen import config, functions, model
from sloshgen.derivation.crosscheck import random_rotation, skew
from sloshgen.derivation.systems import CoupledSystem

TOL = 1e-12


@cache
def _sympy(n, frame):
    s = CoupledSystem(n, frame)
    syms = sorted(set().union(s.mass_matrix.free_symbols, s.forcing.free_symbols,
                              *[a.free_symbols | b.free_symbols for a, b in s.coupling]), key=str)
    f = sp.lambdify(syms, [s.mass_matrix, s.forcing, *[a for a, _ in s.coupling],
                           *[b for _, b in s.coupling]], modules="numpy", cse=True)
    return s, syms, f


def _random_inputs(m, rng):
    d = model.default_values(m.vehicle)
    X = {e.name: np.array(d["x"][e.name], float) for e in m.layout_x.entries}
    U = {e.name: rng.normal(size=e.size) for e in m.layout_u.entries}
    P = {e.name: np.array(d["p"][e.name], float) * (1 + 0.1 * rng.normal(size=e.size))
         for e in m.layout_p.entries}
    C = random_rotation(rng)
    if "C" in X:
        X["C"] = C.ravel(order="F")
    if "E" in X:
        X["E"] = C.T.ravel(order="F")
    X["omega"] = 0.1 * rng.normal(size=3)
    X["v_op"] = X["v_op"] + rng.normal(size=3)
    for t in m.vehicle.tanks:
        X[f"r_{t.name}"] = X[f"r_{t.name}"] + 0.1 * rng.normal(size=3)
        X[f"v_{t.name}"] = 0.3 * rng.normal(size=3)
    if m.vehicle.frame == "inertial":
        for t in m.vehicle.tanks:  # the bobs' inertial components follow the rotated body
            X[f"r_{t.name}"] = C @ X[f"r_{t.name}"]
        X["r_op"] = C @ X["r_op"] if "r_op" in X else X["r_op"]
    flat = lambda lay, vals: np.concatenate([np.atleast_1d(vals[e.name]) for e in lay.entries])  # noqa
    return X, U, P, C, flat(m.layout_x, X), flat(m.layout_u, U), flat(m.layout_p, P)


def _sympy_values(m, s, X, U, P, C):
    """The derivation's symbols for the same physical instant (see codegen.model's conventions)."""
    v = m.vehicle
    body = v.frame == "body"
    R = np.eye(3) if body else C
    J = P["J_com"]
    Jc = np.array([[J[0], J[3], J[4]], [J[3], J[1], J[5]], [J[4], J[5], J[2]]])
    rho_pe = P["rho_pe"]
    Je = R @ (Jc - P["m_e"][0] * skew(rho_pe) @ skew(rho_pe)) @ R.T
    r_pe = R @ rho_pe
    r_op = X["rho_op"] if body else X["r_op"]

    def grav(r_from_p):
        r = r_op + r_from_p
        return -P["mu"][0] * r / np.linalg.norm(r) ** 3

    g_e = grav(r_pe)
    vals = {}
    m_e = P["m_e"][0]
    vals[s.m_e] = m_e
    for k in range(3):
        vals[s.r_pe[k]] = r_pe[k]
        vals[s.F_e[k]] = U["F_e"][k] + m_e * g_e[k]
        vals[s.T_e[k]] = U["T_e"][k] + np.cross(r_pe, m_e * g_e)[k]
        vals[s.R[k]] = U["R"][k]
        vals[s.T_R[k]] = U["T_R"][k]
        vals[s.omega[k]] = X["omega"][k]
        vals[s.v_b[k]] = X["v_op"][k]
        for j in range(3):
            vals[s.J_e[k, j]] = Je[k, j]
    for p, t in zip(s.p, v.tanks):
        vals[p.m] = P[f"m_{t.name}"][0]
        vals[p.l] = U[f"l_{t.name}"][0]
        vals[p.dl] = U[f"dl_{t.name}"][0]
        vals[p.ddl] = U[f"ddl_{t.name}"][0]
        g_a = grav(X[f"r_{t.name}"])
        for k in range(3):
            vals[p.r_pa[k]] = X[f"r_{t.name}"][k]
            vals[p.rd_pa[k]] = X[f"v_{t.name}"][k]
            vals[p.r_pd[k]] = (R @ P[f"rho_pd_{t.name}"])[k]
            vals[p.rd_pd[k]] = (R @ U[f"vd_{t.name}"])[k]
            vals[p.rdd_pd[k]] = (R @ U[f"ad_{t.name}"])[k]
            vals[p.g[k]] = g_a[k]
    return vals


@pytest.mark.parametrize("frame", ["body", "inertial"])
@pytest.mark.parametrize("n", [1, 2])
def test_casadi_functions_equal_the_sympy_derivation(frame, n):
    v = config.with_overrides(config.load(), pendulums=n, frame=frame)
    m = model.build(v)
    fs = {f.name(): f for f in functions.primal_functions(m)}
    s, syms, f = _sympy(n, frame)
    rng = np.random.default_rng(5 + n)
    for _ in range(3):
        X, U, P, C, x, u, p = _random_inputs(m, rng)
        vals = _sympy_values(m, s, X, U, P, C)
        out = f(*[vals[z] for z in syms])
        M_ref = np.array(out[0], float)
        f_ref = np.array(out[1], float).ravel()
        M, M_full = (np.array(a) for a in fs[f"{v.name}_mass_matrix"](x, p))
        f_cas, f_full = (np.array(a).ravel() for a in fs[f"{v.name}_rhs"](x, u, p))
        scale = np.abs(M_ref).max()
        assert np.abs(M - M_ref).max() < TOL * scale
        assert np.abs(f_cas - f_ref).max() < TOL * max(1.0, np.abs(f_ref).max())
        q = np.linalg.solve(M_ref, f_ref)
        acc = np.array(fs[f"{v.name}_accelerations"](x, u, p)).ravel()
        rdd = [np.array(out[2 + k], float) @ q + np.array(out[2 + n + k], float).ravel()
               for k in range(n)]
        ref = np.concatenate([q, *rdd])
        assert np.abs(acc - ref).max() < 1e-10 * max(1.0, np.abs(ref).max())
        # the full block system reproduces the same accelerations
        sol = np.linalg.solve(M_full, f_full)
        assert np.abs(sol - ref).max() < 1e-10 * max(1.0, np.abs(ref).max())


def test_ode_jacobian_matches_finite_differences():
    v = config.load()
    m = model.build(v)
    ode = functions.specs(m)[2].function
    jac = ode.jacobian()
    rng = np.random.default_rng(1)
    _, _, _, _, x, u, p = _random_inputs(m, rng)
    J = np.array(jac(x, u, p, 0)[0])
    for k in range(0, x.size, 2):
        e = np.zeros(x.size)
        # positions are ~7e6 m: a metre is a small step there, 1e-6 would drown in round-off
        e[k] = 1.0 if k < 3 else 1e-6 * max(1.0, abs(x[k]))
        fd = (np.array(ode(x + e, u, p)) - np.array(ode(x - e, u, p))).ravel() / (2 * e[k])
        assert np.abs(fd - J[:, k]).max() < 1e-5 * max(1.0, np.abs(J[:, k]).max())


def test_invariants_at_rest_are_consistent():
    v = config.load()
    m = model.build(v)
    inv = functions.specs(m)[4].function
    d = model.default_values(v)
    x = model.pack(m.layout_x, d["x"])
    u = model.pack(m.layout_u, d["u"])
    p = model.pack(m.layout_p, d["p"])
    out = dict(zip(inv.name_out(), inv(x, u, p)))
    assert np.abs(np.array(out["rod_length"])).max() < 1e-12  # bobs hang at their rod length
    assert np.abs(np.array(out["rod_rate"])).max() < 1e-12
    assert abs(float(out["attitude"])) < 1e-15
    M_total = v.body_mass + sum(t.bob_mass for t in v.tanks)
    mom = np.array(out["momentum"]).ravel()
    assert np.allclose(mom, M_total * np.array(d["x"]["v_op"]), rtol=1e-12)


def test_baked_parameters_leave_the_parameter_vector():
    v = config.load()
    from dataclasses import replace

    vb = replace(v, bake=("body.inertia", "body.mass", "gravity.mu"))
    m, mb = model.build(v), model.build(vb)
    assert mb.layout_p.size == m.layout_p.size - 8
    fa = ca.Function("a", [m.x, m.u, m.p], [m.xdot])
    fb = ca.Function("b", [mb.x, mb.u, mb.p], [mb.xdot])
    d = model.default_values(v)
    x, u = model.pack(m.layout_x, d["x"]), model.pack(m.layout_u, d["u"])
    assert np.allclose(np.array(fa(x, u, model.pack(m.layout_p, d["p"]))),
                       np.array(fb(x, u, model.pack(mb.layout_p, d["p"]))), rtol=1e-14, atol=0)


def _quat_from_dcm(C):
    w = np.sqrt(max(0.0, 1 + np.trace(C))) / 2
    return np.array([w, (C[2, 1] - C[1, 2]) / (4 * w), (C[0, 2] - C[2, 0]) / (4 * w),
                     (C[1, 0] - C[0, 1]) / (4 * w)])


@pytest.mark.parametrize("frame", ["body", "inertial"])
@pytest.mark.parametrize("gravity", ["uniform", "central"])
def test_quaternion_option_gives_the_same_motion(frame, gravity):
    """Same physical state with direction cosines and with a quaternion: same accelerations, and
    q-dot is the derivative of the quaternion of C(t)."""
    from dataclasses import replace

    v = replace(config.with_overrides(config.load(), frame=frame), gravity=gravity)
    md = model.build(v)
    mq = model.build(replace(v, attitude="quaternion"))
    rng = np.random.default_rng(11)
    X, U, P, C, x, u, p = _random_inputs(md, rng)
    if np.trace(C) < 0:  # keep the quaternion extraction well conditioned
        C = np.eye(3)
        X["C" if frame == "inertial" else "E"] = (C if frame == "inertial" else C.T).ravel(order="F")
        x = np.concatenate([np.atleast_1d(X[e.name]) for e in md.layout_x.entries])
    Xq = dict(X)
    Xq.pop("C", None)
    Xq.pop("E", None)
    Xq["q"] = _quat_from_dcm(C)
    xq = np.concatenate([np.atleast_1d(Xq[e.name]) for e in mq.layout_x.entries])
    fd = ca.Function("d", [md.x, md.u, md.p], [md.accelerations, md.xdot])
    fq = ca.Function("q", [mq.x, mq.u, mq.p], [mq.accelerations, mq.xdot])
    acc_d, xdot_d = (np.array(a).ravel() for a in fd(x, u, p))
    acc_q, xdot_q = (np.array(a).ravel() for a in fq(xq, u, p))
    assert np.allclose(acc_q, acc_d, rtol=1e-11, atol=1e-11)
    # attitude rates agree: C(q + dt q-dot) against C + dt C-dot (first order)
    off_q = dict((e.name, o) for e, o in mq.layout_x.offsets())["q"]
    off_c = dict((e.name, o) for e, o in md.layout_x.offsets())["C" if frame == "inertial" else "E"]
    qdot = xdot_q[off_q: off_q + 4]
    Mdot = xdot_d[off_c: off_c + 9].reshape(3, 3, order="F")
    Cdot = Mdot if frame == "inertial" else Mdot.T
    dt = 1e-7
    q2 = Xq["q"] + dt * qdot
    C2 = np.array(ca.Function("c", [mq.x], [model.quat_to_dcm(mq.x[off_q: off_q + 4])])(
        np.r_[np.zeros(off_q), q2, np.zeros(mq.layout_x.size - off_q - 4)]))
    assert np.allclose((C2 - C) / dt, Cdot, atol=1e-5)
