"""Independent cross-check: the derived systems (1) and (2) against Newton-Euler with multipliers."""

import numpy as np
import pytest

from sloshgen.derivation import crosscheck as X

TOL = 1e-12


@pytest.mark.parametrize("n", [1, 2, 3])
def test_derived_system_1_and_2_match_newton_euler(n):
    rng = np.random.default_rng(100 + n)
    for _ in range(4):
        c = X.random_case(n, rng)
        ref = np.r_[np.concatenate(X.newton_euler(c)[:2]), X.newton_euler(c)[2].ravel()]
        a, dw, rel, _ = X.derived_inertial(c)
        assert X.relative_error(np.r_[a, dw, rel.ravel()], ref) < TOL
        a, dw, rel, _ = X.derived_body(c, X.random_rotation(rng))
        assert X.relative_error(np.r_[a, dw, rel.ravel()], ref) < TOL


@pytest.mark.parametrize("n", [1, 3])
def test_reduced_mass_matrix_is_symmetric_positive_definite(n):
    # the model says: body mass matrix (m_e > 0, J_com > 0) plus one rank-one term per bob
    rng = np.random.default_rng(7 + n)
    for _ in range(5):
        c = X.random_case(n, rng)
        M = X.derived_inertial(c)[3]
        assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0


def test_cross_check_detects_the_printed_sign_error():
    """The cross-check can fail: the printed (1) row 1 block for d omega/dt gives other accelerations."""
    rng = np.random.default_rng(3)
    c = X.random_case(1, rng, moving_suspension=False)
    c.dl[:] = 0.0
    c.ddl[:] = 0.0
    c.rd_pa[:] = c.rd_pa - (np.einsum("ij,ij->i", c.r_pa - c.r_pd, c.rd_pa)
                            / np.einsum("ij,ij->i", c.r_pa - c.r_pd, c.r_pa - c.r_pd))[:, None] \
        * (c.r_pa - c.r_pd)  # constant length: r_da . r-dot_da = 0
    a, dw, rel = X.newton_euler(c)
    s, syms, f = X._derived_functions(1)
    vals = X._values(s, c)
    out = f(*[vals[x] for x in syms])
    M = np.array(out[0], dtype=float)
    r = c.r_pa[0] - c.r_pd[0]
    Q = X.skew(r) @ X.skew(r) / (r @ r)
    M_printed = M.copy()
    M_printed[:3, 3:] += 2 * c.m[0] * Q @ X.skew(c.r_pa[0])  # the printed "- [M S - sum m Q S]"
    q_printed = np.linalg.solve(M_printed, np.array(out[1], dtype=float).ravel())
    assert X.relative_error(q_printed, np.r_[a, dw]) > 1e-3
    q = np.linalg.solve(M, np.array(out[1], dtype=float).ravel())
    assert X.relative_error(q, np.r_[a, dw]) < TOL
