"""Step 1, (3)-(13): the balances of the body of variable mass."""

import sympy as sp

from sloshgen.derivation.algebra import S, freeze
from sloshgen.derivation.meshchersky import RigidBodyOfVariableMass, system13_residual


def _aggregates(b):
    M = freeze(b.M_d)
    return (M, freeze(b.first_moment), freeze(b.J_p), freeze(b.F_e), freeze(b.R), freeze(b.T_e),
            freeze(b.T_R), b.a_op, b.domega, freeze(b.omega))


def test_third_law_follows_from_central_pair_forces():
    b = RigidBodyOfVariableMass(3)
    assert b.third_law_force == sp.zeros(3, 1)
    assert b.third_law_moment == sp.zeros(3, 1)


def test_mass_rate_terms_cancel_in_the_force_balance():
    # Meshchersky with u_i = v_i + Du_i: only dm_i * Du_i survives, the reactive force R of (8)
    b = RigidBodyOfVariableMass(2)
    for dm, du in zip(b.dm, b.du):
        coeff = b.force_balance.diff(dm)
        assert sp.expand(coeff + du) == sp.zeros(3, 1)


def test_system13_in_aggregates_equals_point_balances():
    b = RigidBodyOfVariableMass(3)
    r1, r2 = system13_residual(*_aggregates(b))
    assert sp.expand(r1 - b.force_balance) == sp.zeros(3, 1)
    assert sp.expand(r2 - b.moment_balance) == sp.zeros(3, 1)


def test_system13_check_detects_a_wrong_sign():
    b = RigidBodyOfVariableMass(2)
    M, first, J, F, R, T, TR, a, dw, w = _aggregates(b)
    r1, _ = system13_residual(M, first, J, F, R, T, TR, a, dw, w)
    wrong = r1 + 2 * S(first) * dw  # the sign of the d omega/dt term flipped
    assert sp.expand(wrong - b.force_balance) != sp.zeros(3, 1)
