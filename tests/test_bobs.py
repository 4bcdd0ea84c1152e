"""Step 2, (14)-(20): reactions eliminated, relative and absolute derivatives separated."""

import sympy as sp

from sloshgen.derivation.algebra import S, freeze
from sloshgen.derivation.bobs import BodyWithBobs, system20_residual


def test_reaction_moment_does_not_depend_on_the_point_of_the_line():
    assert BodyWithBobs(2).moment_arm_independence == sp.zeros(3, 1)


def test_system20_grouping_equals_the_eliminated_system():
    bb = BodyWithBobs(2)
    w = freeze(bb.omega)
    M = bb.m_e + sum(b.m for b in bb.bobs)
    first = bb.m_e * bb.r_pe
    J = bb.J_e
    F = bb.F_e + bb.sum(lambda b: b.F_e + b.F_i)
    T = bb.T_e + bb.sum(lambda b: S(b.r) * (b.F_e + b.F_i))
    R = bb.R + bb.sum(lambda b: b.R)
    TR = bb.T_R + bb.sum(lambda b: S(b.r) * b.R)
    for b in bb.bobs:
        first = first + b.m * b.r
        J = J - b.m * S(b.r) ** 2
    bobs = [(b.m, freeze(b.r), freeze(b.rd), b.rdd) for b in bb.bobs]
    r1, r2 = system20_residual(M, freeze(first), freeze(J), freeze(F), freeze(R), freeze(T),
                               freeze(TR), bb.a_op, bb.domega, w, bobs)
    d1, d2 = bb.system20
    assert sp.expand(r1 - d1) == sp.zeros(3, 1)
    assert sp.expand(r2 - d2) == sp.zeros(3, 1)


def test_system20_has_no_reactions_left():
    bb = BodyWithBobs(2)
    for row in bb.system20:
        for b in bb.bobs:
            assert not any(e.has(*b.N) for e in row)
