"""Step 2: material points moving inside the body of variable mass, equations (14)-(20).

The body of step 1 (system (13), in its aggregates) carries ``nb`` bobs a_i of mass m_{a_i}. Each
bob obeys (14), m_{a_i} d^2 r_{oa_i}/dt^2 = F_{a_i}^(e) + F_{a_i}^(i) + R_{a_i} + N_{a_i}; by
Newton's third law the body feels -N_{a_i} applied at a point b_i (15). The bob moves relative to
the body: d r_pa/dt = r-dot_pa + omega x r_pa and d r-dot_pa/dt = r-ddot_pa + omega x r-dot_pa,
which is where the relative and absolute derivatives of (19) and (20) separate.

Notation: Sec. 2.1 of the paper calls the body's own centre of mass d (M_d, r_pd, J_p^(d)). Here it
is ``e`` (m_e, r_pe, J_e), as in the paper's list of notation, because d names the pendulum's
suspension point in Sec. 2.2 and in systems (1) and (2).

The point b_i is taken on the line of action of N_{a_i} through a_i, r_pb = r_pa - s_i N_{a_i} with
an arbitrary scalar s_i: the moment of the reaction is then the same whichever point of the line
the paper means, and the printed switch between r_pb and r_pa in (16)-(20) can be checked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from .algebra import ZERO3, Rules, S, freeze, vec, vec_t
from .meshchersky import system13_residual


def sym_matrix(name: str) -> sp.Matrix:
    """A symmetric 3x3 matrix of symbols (an inertia tensor)."""
    e = {}
    for i, a in enumerate("xyz"):
        for j, b in enumerate("xyz"):
            k = (min(i, j), max(i, j))
            e[(i, j)] = sp.Symbol(f"{name}_{'xyz'[k[0]]}{'xyz'[k[1]]}", real=True)
    return sp.Matrix(3, 3, lambda i, j: e[(i, j)])


@dataclass
class Bob:
    """Symbols of bob i (1-based): mass, position and velocity relative to the body, forces."""

    i: int
    m: sp.Symbol
    r: sp.Matrix  # r_pa(t), inertial components
    rd: sp.Matrix  # relative velocity r-dot_pa(t)
    rdd: sp.Matrix  # relative acceleration r-ddot_pa
    F_e: sp.Matrix
    F_i: sp.Matrix
    R: sp.Matrix
    N: sp.Matrix
    s: sp.Symbol

    @property
    def applied(self) -> sp.Matrix:
        return self.F_e + self.F_i + self.R

    @property
    def r_pb(self) -> sp.Matrix:
        return self.r - self.s * self.N


@dataclass
class BodyWithBobs:
    """Symbols, kinematics and derived residuals of (14)-(20) for ``nb`` bobs."""

    nb: int = 2
    rules: Rules = field(default_factory=Rules)

    def __post_init__(self) -> None:
        self.r_op = vec_t("r_op")
        self.v_op = vec_t("v_op")
        self.omega = vec_t("omega")
        self.a_op = vec("a_op")
        self.domega = vec("domega")
        self.m_e = sp.Symbol("m_e", positive=True)
        self.r_pe = vec("r_pe")
        self.J_e = sym_matrix("J_e")
        self.F_e = vec("F_e")
        self.R = vec("R")
        self.T_e = vec("T_e")
        self.T_R = vec("T_R")
        self.bobs = []
        for i in range(1, self.nb + 1):
            b = Bob(
                i=i,
                m=sp.Symbol(f"m_a{i}", positive=True),
                r=vec_t(f"r_pa{i}"),
                rd=vec_t(f"rd_pa{i}"),
                rdd=vec(f"rdd_pa{i}"),
                F_e=vec(f"F_a{i}e"),
                F_i=vec(f"F_a{i}i"),
                R=vec(f"R_a{i}"),
                N=vec(f"N_a{i}"),
                s=sp.Symbol(f"s_{i}", real=True),
            )
            self.bobs.append(b)
            self.rules.body_vector(b.r, self.omega, rel=b.rd)
            self.rules.body_vector(b.rd, self.omega, rel=b.rdd)
        self.rules.set(self.r_op, self.v_op)
        self.rules.set(self.v_op, self.a_op)
        self.rules.set(self.omega, self.domega)

    def ddt(self, expr):
        return self.rules.ddt(expr)

    def sum(self, term) -> sp.Matrix:
        out = ZERO3
        for b in self.bobs:
            out = out + term(b)
        return out

    def accel(self, b: Bob) -> sp.Matrix:
        """Absolute acceleration d^2 r_oa/dt^2 of bob b, with r_oa = r_op + r_pa."""
        return self.ddt(self.ddt(self.r_op + b.r))

    def body13(self):
        return system13_residual(
            self.m_e, self.m_e * self.r_pe, self.J_e, self.F_e, self.R, self.T_e, self.T_R,
            self.a_op, self.domega, self.omega,
        )

    # --- (14) and (16): with the reactions ------------------------------------------------------
    def bob_residual(self, b: Bob) -> sp.Matrix:
        """(14): m_a d^2 r_oa/dt^2 - (F^(e) + F^(i) + R_a) - N_a."""
        return freeze(b.m * self.accel(b) - b.applied - b.N)

    @cached_property
    def system16(self):
        """(16): system (13) with -N_a applied to the body at b_i, and the bob equations (14)."""
        row1, row2 = self.body13()
        row1 = row1 + self.sum(lambda b: b.N)
        row2 = row2 + self.sum(lambda b: S(b.r_pb) * b.N)
        return [freeze(sp.expand(row1)), freeze(sp.expand(row2))] + [
            self.bob_residual(b) for b in self.bobs
        ]

    # --- (17)-(20): reactions eliminated ------------------------------------------------------
    def reaction(self, b: Bob) -> sp.Matrix:
        """N_a expressed from (14)."""
        return b.m * self.accel(b) - b.applied

    @cached_property
    def system20(self):
        """(17)-(20): (16) with each N_a replaced by its value from (14); body rows only.

        The moment uses b_i on the line of N_a through a_i, as the pendulum's frictionless rod
        guarantees (Sec. 2.2), so r_pb x N_a = r_pa x N_a.
        """
        row1, row2 = self.body13()
        row1 = row1 + self.sum(self.reaction)
        row2 = row2 + self.sum(lambda b: S(b.r) * self.reaction(b))
        return [freeze(sp.expand(row1)), freeze(sp.expand(row2))]

    @cached_property
    def moment_arm_independence(self) -> sp.Matrix:
        """r_pb x N_a - r_pa x N_a for b on the line of N_a: zero is what lets (17) use r_pa."""
        return freeze(sp.expand(self.sum(lambda b: S(b.r_pb) * b.N - S(b.r) * b.N)))

    def frozen(self, expr):
        return freeze(expr)


def system20_residual(M, first_moment, J, F, R, T, T_R, a_op, domega, omega, bobs):
    """System (20) grouped as the paper groups it, residuals LHS - RHS of its two body rows.

    ``M``, ``first_moment`` (M r_pc) and ``J`` are the mass, first moment and inertia about p of
    the body with the bobs frozen; ``bobs`` is a list of (m, r_pa, r-dot_pa, r-ddot_pa) of plain
    symbols. F, R, T, T_R are the totals of (20): external (plus the bobs' applied) force, reactive
    force, and their moments about p.
    """
    rel1 = ZERO3
    rel2 = ZERO3
    for m, r, rd, rdd in bobs:
        rel = m * (rdd + 2 * S(omega) * rd)
        rel1 = rel1 + rel
        rel2 = rel2 + S(r) * rel
    row1 = M * a_op - S(first_moment) * domega - F - R + S(omega) * S(omega) * first_moment + rel1
    row2 = S(first_moment) * a_op + J * domega - T - T_R + S(omega) * (J * omega) + rel2
    return row1, row2
