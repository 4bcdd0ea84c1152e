"""Step 1: the rigid body of variable mass, equations (3)-(13) of the appendix.

A body of ``n`` material points of variable mass m_i(t), each obeying Meshchersky's equation

    d(m_i v_i)/dt = F_i^(e) + F_i^(i) + (dm_i/dt) u_i,

is summed into the force balance (3) and the moment balance (4) about the pole p. The points are
fixed in the body (r_pi moves only with the frame, d r_pi/dt = omega x r_pi), their velocity is
v_i = v_op + omega x r_pi and the velocity of the mass they gain or lose is
u_i = v_op + omega x r_pi + Delta u_i. Internal forces are pairwise and central,
F_i^(i) = sum_j lambda_ij (r_pj - r_pi) with lambda_ij = lambda_ji, so Newton's third law (5) and
(6) are consequences that the derivation checks rather than assumptions it imposes.

Everything is written out for ``n`` generic points (3 by default): each point enters the sums
linearly, so an identity that holds for three generic points with symbolic masses, mass rates,
positions and forces holds for any number of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from itertools import combinations

import sympy as sp

from .algebra import ZERO3, Rules, S, freeze, scalar_t, vec, vec_t


@dataclass
class RigidBodyOfVariableMass:
    """Symbols, kinematics and derived balances of Sec. 2.1 for ``n`` points."""

    n: int = 3
    rules: Rules = field(default_factory=Rules)

    def __post_init__(self) -> None:
        n = self.n
        self.v_op = vec_t("v_op")
        self.omega = vec_t("omega")
        self.a_op = vec("a_op")  # d v_op / dt = d^2 r_op / dt^2
        self.domega = vec("domega")  # d omega / dt
        self.m = [scalar_t(f"m_{i}") for i in range(1, n + 1)]
        self.dm = [sp.Symbol(f"dm_{i}", real=True) for i in range(1, n + 1)]
        self.r = [vec_t(f"r_p{i}") for i in range(1, n + 1)]
        self.F = [vec(f"F_{i}") for i in range(1, n + 1)]
        self.du = [vec(f"Du_{i}") for i in range(1, n + 1)]
        self.lam = {
            (i, j): sp.Symbol(f"lambda_{i + 1}{j + 1}", real=True)
            for i, j in combinations(range(n), 2)
        }
        self.rules.set(self.v_op, self.a_op)
        self.rules.set(self.omega, self.domega)
        for mi, dmi in zip(self.m, self.dm):
            self.rules.set(mi, dmi)
        for ri in self.r:
            self.rules.body_vector(ri, self.omega)

    # --- the model's ingredients -------------------------------------------------------------
    def v(self, i: int) -> sp.Matrix:
        """Velocity of point i of the rigid body."""
        return self.v_op + S(self.omega) * self.r[i]

    def u(self, i: int) -> sp.Matrix:
        """Absolute velocity of the mass point i gains or loses: u_i = v_op + omega x r_pi + Du_i."""
        return self.v(i) + self.du[i]

    def F_int(self, i: int) -> sp.Matrix:
        """Pairwise central internal force on point i."""
        f = ZERO3
        for j in range(self.n):
            if j != i:
                lam = self.lam[(min(i, j), max(i, j))]
                f = f + lam * (self.r[j] - self.r[i])
        return f

    def ddt(self, expr):
        return self.rules.ddt(expr)

    def sum(self, term) -> sp.Matrix:
        out = ZERO3
        for i in range(self.n):
            out = out + term(i)
        return out

    # --- aggregates of (8) and (11), and of the body --------------------------------------------
    @cached_property
    def M_d(self) -> sp.Expr:
        return sum(self.m)

    @cached_property
    def first_moment(self) -> sp.Matrix:
        """M_d r_pd = sum_i m_i r_pi (d is the body's centre of mass in Sec. 2.1)."""
        return self.sum(lambda i: self.m[i] * self.r[i])

    @cached_property
    def J_p(self) -> sp.Matrix:
        """Inertia tensor about p: J_p = -sum_i m_i S(r_pi)^2."""
        out = sp.zeros(3, 3)
        for i in range(self.n):
            out = out - self.m[i] * S(self.r[i]) ** 2
        return out

    @cached_property
    def F_e(self) -> sp.Matrix:
        """(8): resultant of the external forces."""
        return self.sum(lambda i: self.F[i])

    @cached_property
    def R(self) -> sp.Matrix:
        """(8): reactive force."""
        return self.sum(lambda i: self.dm[i] * self.du[i])

    @cached_property
    def T_e(self) -> sp.Matrix:
        """(11): moment of the external forces about p."""
        return self.sum(lambda i: S(self.r[i]) * self.F[i])

    @cached_property
    def T_R(self) -> sp.Matrix:
        """(11): moment of the reactive forces about p."""
        return self.sum(lambda i: S(self.r[i]) * self.dm[i] * self.du[i])

    # --- derived balances -------------------------------------------------------------------
    @cached_property
    def third_law_force(self) -> sp.Matrix:
        """(5) as computed: the sum of the internal forces."""
        return freeze(sp.expand(self.sum(self.F_int)))

    @cached_property
    def third_law_moment(self) -> sp.Matrix:
        """(6) as computed: the sum of the moments of the internal forces about p."""
        return freeze(sp.expand(self.sum(lambda i: S(self.r[i]) * self.F_int(i))))

    def meshchersky_residual(self, i: int) -> sp.Matrix:
        """d(m_i v_i)/dt - F_i^(e) - F_i^(i) - (dm_i/dt) u_i, zero along a motion."""
        return self.ddt(self.m[i] * self.v(i)) - self.F[i] - self.F_int(i) - self.dm[i] * self.u(i)

    @cached_property
    def force_balance(self) -> sp.Matrix:
        """(3) with (5) and u_i substituted: the residual of (7), (9) and the first row of (13)."""
        return freeze(sp.expand(self.sum(self.meshchersky_residual)))

    @cached_property
    def moment_balance(self) -> sp.Matrix:
        """(4) with (6) and u_i substituted: the residual of (10), (12) and the second row of (13)."""
        return freeze(
            sp.expand(self.sum(lambda i: S(self.r[i]) * self.meshchersky_residual(i)))
        )

    def frozen(self, expr):
        return freeze(expr)


def system13_residual(M_d, first_moment, J, F_e, R, T_e, T_R, a_op, domega, omega):
    """System (13) in the aggregates of (8) and (11), as residuals LHS - RHS of its two rows.

    ``first_moment`` is M_d r_pd. This is the form the later steps build on; that it equals the
    point-by-point balances of :class:`RigidBodyOfVariableMass` once (8) and (11) are substituted
    is checked by :func:`derivation.verify.run`, not assumed.
    """
    row1 = M_d * a_op - S(first_moment) * domega - F_e - R + S(omega) * S(omega) * first_moment
    row2 = S(first_moment) * a_op + J * domega - T_e - T_R + S(omega) * (J * omega)
    return row1, row2
