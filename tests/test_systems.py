"""Step 4: systems (1) and (2) and the output contract."""

import random

import pytest
import sympy as sp

from sloshgen.derivation.blocks import blocks
from sloshgen.derivation.exact import Evaluator
from sloshgen.derivation.grouped import Concrete, assemble, concrete_pendulum
from sloshgen.derivation.systems import CoupledSystem, frozen_aggregates


def _zero_at_random_points(M, seed, points=3):
    ev = Evaluator(M)
    rng = random.Random(seed)
    for _ in range(points):
        vals = ev({s: rng.randrange(1, 1 << 61) for s in ev.symbols})
        assert vals is not None and all(v == 0 for v in vals)


@pytest.fixture(scope="module")
def sys2(ctx):
    return ctx.sys


def test_reduced_mass_matrix_is_symmetric(sys2):
    M = sys2.mass_matrix
    assert M.shape == (6, 6)
    _zero_at_random_points(M - M.T, "sym")


def test_full_block_system_structure(sys2):
    Mf = sys2.mass_matrix_full
    n = sys2.n
    assert Mf.shape == (6 + 3 * n, 6 + 3 * n)
    assert Mf[:6, 6:] == sp.zeros(6, 3 * n)  # body rows of (1) are free of pendulum accelerations
    assert Mf[6:, 6:] == sp.eye(3 * n)  # each pendulum row is solved for its own acceleration
    _zero_at_random_points(Mf[:6, :6] - sys2.mass_matrix, "full-M")
    for i, (A, b) in enumerate(sys2.coupling):
        _zero_at_random_points(Mf[6 + 3 * i: 9 + 3 * i, :6] + A, f"full-A{i}")
        _zero_at_random_points(sys2.forcing_full[6 + 3 * i: 9 + 3 * i, 0] - b, f"full-b{i}")


def test_blocks_assemble_any_n_like_the_direct_derivation():
    # the N-independent blocks, assembled for N = 3, equal the derivation done for 3 pendulums
    s = CoupledSystem(3)
    agg = frozen_aggregates(s)
    M, f, pend = assemble(blocks(Concrete, agg["M"], agg["first_moment"], agg["J_p"], agg["F_p"],
                                 agg["T_p"], s.omega, [concrete_pendulum(p) for p in s.p]))
    _zero_at_random_points(M - s.mass_matrix, "blocks-M")
    _zero_at_random_points(f - s.forcing, "blocks-f")


def test_body_axes_system_differs_only_by_transport(ctx):
    # (2): same mass matrix as (1), forcing reduced by M11/M21 S(omega') v'_op
    sb, si = ctx.sys_b, ctx.sys
    _zero_at_random_points(sb.mass_matrix - si.mass_matrix, "body-M")
    W = sp.Matrix([[0, -si.omega[2], si.omega[1]], [si.omega[2], 0, -si.omega[0]],
                   [-si.omega[1], si.omega[0], 0]])
    expected = si.forcing - si.mass_matrix[:, :3] * W * sb.v_b
    _zero_at_random_points(sb.forcing - expected, "body-f")


def test_kinematics_rows(ctx):
    k = ctx.sys.kinematics
    C, dC = k["C"]
    assert dC.shape == (3, 3) and set(k) == {"r_op", "C", "r_pa1", "r_pa2"}
    kb = ctx.sys_b.kinematics
    assert set(kb) == {"rho_op", "C^T", "r_pa1", "r_pa2"}


def test_unknown_frame_is_refused():
    with pytest.raises(ValueError, match="frame"):
        CoupledSystem(1, "rotating")
