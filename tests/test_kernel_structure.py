"""The structured kernels (one per-pendulum function called in a loop, the rank-one form of
derivation.blocks.rank_one) against the one-piece builder (derivation.blocks.blocks with all N
pendulums at once, model.build_flat), and the structured Jacobian against CasADi's automatic
differentiation of that one-piece model. The derivation and the Newton-Euler cross-check hold
the one-piece form (tests/test_codegen_model.py, tests/test_crosscheck.py)."""

import re
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from sloshgen.codegen import config, emit, model

ROLES = ("mass_matrix", "rhs", "ode", "accelerations", "invariants")


def _point(m, rng):
    d = model.default_values(m.vehicle)
    x = np.array(model.pack(m.layout_x, d["x"]))
    x = x * (1 + 0.01 * rng.normal(size=x.size)) + 0.05 * rng.normal(size=x.size)
    u = np.array(model.pack(m.layout_u, d["u"])) + rng.normal(size=m.layout_u.size)
    p = np.array(model.pack(m.layout_p, d["p"])) * (1 + 0.05 * rng.normal(size=m.layout_p.size))
    return x, u, p


def _flat_functions(fl):
    xup = [fl.x, fl.u, fl.p]
    return {"mass_matrix": ca.Function("M", [fl.x, fl.p], [fl.mass_matrix, fl.mass_matrix_full]),
            "rhs": ca.Function("f", xup, [fl.forcing, fl.forcing_full]),
            "ode": ca.Function("ode", xup, [fl.xdot]),
            "accelerations": ca.Function("acc", xup, [fl.accelerations]),
            "invariants": ca.Function("inv", xup, list(fl.invariants.values()))}


def _worst(m, flat, points=2, seed=0):
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(points):
        x, u, p = _point(m, rng)
        for role in ROLES:
            args = [x, p] if role == "mass_matrix" else [x, u, p]
            got = m.functions[role].call(args)
            ref = flat[role].call(args)
            assert len(got) == len(ref)
            for g, r in zip(got, ref):
                g, r = np.array(g).ravel(), np.array(r).ravel()
                worst = max(worst, float(np.abs(g - r).max()) / max(1.0, float(np.abs(r).max())))
    return worst


def _three_tank(v):
    """The built-in stage with an off-axis tank and a second copy of the first, both damped."""
    t = v.tanks[0]
    aux = replace(t, name="aux", bob_mass=30.0, suspension=(1.0, 0.5, 0.3), length=0.15,
                  rest_direction=(-1.0, 0.2, 0.1), damping_ratio=0.05)
    return replace(v, tanks=(*v.tanks, aux, replace(t, name="ox2", suspension=(2.0, -0.4, 0.0))))


@pytest.mark.parametrize("n", range(1, 21))
def test_the_structured_kernels_equal_the_one_piece_builder(n):
    v = config.with_overrides(config.load(), pendulums=n)
    assert _worst(model.build(v), _flat_functions(model.build_flat(v)), seed=n) < 1e-12


VARIANTS = {
    "inertial": dict(frame="inertial"),
    "quaternion-uniform": dict(attitude="quaternion", gravity="uniform"),
    "inertial-quaternion-none": dict(frame="inertial", attitude="quaternion", gravity="none"),
    "undamped": dict(damping=False),
    "baked": dict(bake=("body.com", "body.inertia", "body.mass", "gravity.mu")),
}


@pytest.mark.parametrize("name", [*VARIANTS, "three-tank", "three-tank-inertial"])
def test_other_vehicles_agree_too(name):
    v = config.with_overrides(config.load(), pendulums=3)
    if name.startswith("three-tank"):
        v = _three_tank(config.load())
        if name.endswith("inertial"):
            v = replace(v, frame="inertial")
    else:
        v = replace(v, **VARIANTS[name])
    assert _worst(model.build(v), _flat_functions(model.build_flat(v)), seed=7) < 1e-12


@pytest.mark.parametrize("case", ["body-1", "body-7", "inertial-quaternion-2", "three-tank", "uniform-undamped-4"])
def test_the_structured_jacobian_equals_automatic_differentiation(case):
    base = config.load()
    if case == "three-tank":
        v = _three_tank(base)
    else:
        kind, n = case.rsplit("-", 1)
        v = config.with_overrides(base, pendulums=int(n))
        if kind == "inertial-quaternion":
            v = replace(v, frame="inertial", attitude="quaternion")
        if kind == "uniform-undamped":
            v = replace(v, gravity="uniform", damping=False)
    m = model.build(v)
    fl = model.build_flat(v)
    ad = ca.Function("ad", [fl.x, fl.u, fl.p], [fl.xdot]).jacobian()
    jac = m.functions["ode_jacobian"]
    rng = np.random.default_rng(2)
    for k in range(3):
        # the declared sparsity is CasADi's structural one (not a dense superset)
        assert jac.sparsity_out(k).nnz() == ad.sparsity_out(k).nnz()
    for _ in range(2):
        x, u, p = _point(m, rng)
        for got, ref in zip(jac(x, u, p, 0), ad(x, u, p, 0)):
            g, r = np.array(got), np.array(ref)
            assert np.abs(g - r).max() <= 1e-12 * max(1.0, np.abs(r).max())


def test_the_generated_kernel_code_does_not_grow_with_n():
    """One per-pendulum function in a loop: the kernels' C at N = 40 is the C at N = 3 (the first
    size emitted as loops) but for its sizes and sparsity tables."""
    sizes = {}
    for n in (3, 40):
        m = model.build(config.with_overrides(config.load(), pendulums=n))
        files = emit.render_files(m)
        text = files["upper_stage.c"]
        body = [ln for ln in text.splitlines() if not ln.startswith("static const casadi_int casadi_s")
                and not re.fullmatch(r"[\s\d,{};]*", ln)]  # the sparsity tables' rows
        sizes[n] = (len(text), sum(len(ln) for ln in body), text.count("static int casadi_f"))
    assert sizes[40][2] == sizes[3][2]  # the same functions
    assert sizes[40][1] < 1.1 * sizes[3][1]  # the same code
    assert sizes[40][0] < 1.5 * sizes[3][0]


def test_a_wrong_rank_one_term_is_caught_by_verify(monkeypatch):
    """The verification of the kernels' rank-one form can fail: a flipped Coriolis sign in the
    per-pendulum terms is reported against the derivation."""
    from sloshgen.derivation import blocks as B
    from sloshgen.derivation import verify as V

    right = B.rank_one

    def wrong(ops, omega, p, g_frozen=None, transport=None):
        return right(ops, omega, replace(p, rd_pa=-p.rd_pa), g_frozen, transport)

    monkeypatch.setattr(B, "rank_one", wrong)
    ctx = V.Context(1)
    M1, f1, _ = ctx.rank_one["inertial"]
    assert V.zero_test(M1 - ctx.sys.mass_matrix, "M", symbolic=False).zero  # M has no velocity
    assert not V.zero_test(f1 - ctx.sys.forcing, "f", symbolic=False).zero
