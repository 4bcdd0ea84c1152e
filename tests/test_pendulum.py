"""Step 3, (21)-(27): the spherical pendulum of variable length."""

import sympy as sp

from sloshgen.derivation.algebra import S, sq
from sloshgen.derivation.pendulum import SphericalPendulum

P = SphericalPendulum()


def test_reaction_drops_out_of_21():
    assert not any(e.has(P.nu) for e in P.eq21)


def test_constraint_rows_23_and_24():
    assert sp.expand(P.eq23 - (P.r_da.dot(P.rd_da) - P.l * P.dl)) == 0
    expected = sq(P.rd_da) + P.r_da.dot(P.rdd_da) - P.dl**2 - P.l * P.ddl
    assert sp.expand(P.eq24 - expected) == 0


def test_each_branch_determinant_and_product():
    r = P.r_da
    for b in P.branches:
        assert sp.cancel(b.det_S1 - sq(r)) == 0
        assert (b.S1 * b.S1_inv).applyfunc(sp.cancel) == sp.eye(3)
        assert (b.S1_inv_S2 + S(r) ** 2 / sq(r)).applyfunc(sp.cancel) == sp.zeros(3, 3)


def test_branches_agree_and_law_is_singularity_free():
    for b in P.branches[1:]:
        assert (b.rdd_pa_cancelled - P.law).applyfunc(sp.cancel) == sp.zeros(3, 1)
    for e in P.law:
        # r_da^2 times the law is a polynomial: only |r_da|^2 divides, no 1/x_da is left
        assert sp.denom(sp.cancel(e * sq(P.r_da))) == 1


def test_law_satisfies_the_constraint_and_the_bob_equation():
    # acceleration-level constraint (24) holds for the law's relative acceleration
    rdd_da = P.law - P.rdd_pd
    c24 = P.eq24.xreplace(dict(zip(P.rdd_da, rdd_da)))
    assert sp.cancel(c24) == 0
    # the bob equation crossed with r_da holds too: (21) is satisfied
    e21 = P.eq21.xreplace(dict(zip(P.rdd_da, rdd_da)))
    assert e21.applyfunc(sp.cancel) == sp.zeros(3, 1)


def test_printed_27_sign_would_violate_21():
    # the printed (27) has +S^2 S(r_pa) d omega/dt; substituted into (21) it leaves a residual
    r, w = P.r_da, P.omega
    Q = S(r) ** 2 / sq(r)
    printed = (Q * P.a_op + Q * S(P.r_pa) * P.domega - Q * P.g + Q * S(w) ** 2 * P.r_pa
               + 2 * Q * S(w) * P.rd_pa - (sq(P.rd_da) - P.dl**2 - P.l * P.ddl) / sq(r) * r)
    fixed = {**P.fixed_suspension}
    e21 = P.eq21.xreplace(fixed).xreplace(dict(zip(P.rdd_da, printed)))
    assert e21.applyfunc(sp.cancel) != sp.zeros(3, 1)
