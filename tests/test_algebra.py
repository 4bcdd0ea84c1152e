import sympy as sp

from sloshgen.derivation.algebra import (
    Rules,
    S,
    freeze,
    rational_rotation,
    sq,
    vec,
    vec_t,
)


def test_S_is_the_cross_product():
    a, b = vec("a"), vec("b")
    assert sp.expand(S(a) * b - a.cross(b)) == sp.zeros(3, 1)


def test_S_square_is_symmetric_and_projects():
    a = vec("a")
    S2 = S(a) ** 2
    assert S2 == S2.T
    assert sp.expand(S2 - (a * a.T - sq(a) * sp.eye(3))) == sp.zeros(3)


def test_rules_separate_relative_and_transport_parts():
    r, rd, w = vec_t("r"), vec_t("rd"), vec_t("w")
    rdd, dw = vec("rdd"), vec("dw")
    R = Rules()
    R.body_vector(r, w, rel=rd)
    R.body_vector(rd, w, rel=rdd)
    R.set(w, dw)
    acc = freeze(R.ddt(R.ddt(r)))
    rf, rdf, wf = freeze(r), freeze(rd), freeze(w)
    expected = rdd + 2 * S(wf) * rdf + S(dw) * rf + S(wf) * S(wf) * rf
    assert sp.expand(acc - expected) == sp.zeros(3, 1)


def test_rules_refuse_an_unknown_derivative():
    x = sp.Function("x")(sp.Symbol("t", real=True))
    try:
        Rules().ddt(x)
    except ValueError as exc:
        assert "no kinematic rule" in str(exc)
    else:
        raise AssertionError("a derivative without a rule went through")


def test_rational_rotation_is_orthogonal_with_unit_determinant():
    q = sp.Matrix(sp.symbols("w x y z", real=True))
    C = rational_rotation(q)
    assert (C.T * C).applyfunc(sp.cancel) == sp.eye(3)
    assert sp.cancel(C.det()) == 1
