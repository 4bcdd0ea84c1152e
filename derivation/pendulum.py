"""Step 3: the spherical pendulum of variable length, equations (21)-(27) of Sec. 2.2.

A bob of mass m hangs from the suspension point d on a massless rod of length l(t); the rod's
reaction N acts along da (no friction), N = nu r_da with an unknown scalar nu. The bob's
equation, crossed with r_da to remove N, is (21); alone it cannot be solved for the relative
acceleration because det S(r_da) = 0. The rod constraint (22) |r_da|^2 = l^2, differentiated once
(23) and twice (24), supplies the missing row: for the branch x_da != 0 it replaces the first row
of S(r_da), giving S_1x, S_2x, n_x, whose inverse yields (25); the y and z branches are the same
construction on the other rows. All three collapse to the singularity-free forms (26) and (27).

The suspension point may move in the body (the paper's last remark, r-dot_pd != 0): it carries a
relative velocity r-dot_pd and acceleration r-ddot_pd, and r_pa = r_pd + r_da. The paper's printed
forms take d fixed in the body; the verification applies that specialisation to compare.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from .algebra import AXES, I3, Rules, S, dot, freeze, scalar_t, sq, vec, vec_t


@dataclass(frozen=True)
class Branch:
    """The construction of Sec. 2.2 for the branch where component k of r_da is non-zero."""

    k: int
    S1: sp.Matrix
    S2: sp.Matrix
    n: sp.Matrix
    row_k: sp.Expr  # (24) divided by the k-th component: the constraint row
    system: sp.Matrix  # S1 r-ddot = S2 (...) + ... as residual LHS - RHS
    rhs: sp.Matrix  # the right-hand side of that system: system = S1 r-ddot_da - rhs
    det_S1: sp.Expr
    S1_inv: sp.Matrix
    S1_inv_S2: sp.Matrix
    rdd_pa: sp.Matrix  # (25): the solved relative acceleration, not yet cancelled
    rdd_pa_cancelled: sp.Matrix

    @property
    def axis(self) -> str:
        return AXES[self.k]


@dataclass
class SphericalPendulum:
    """Symbols, kinematics and derived forms of (21)-(27) for one pendulum."""

    rules: Rules = field(default_factory=Rules)

    def __post_init__(self) -> None:
        R = self.rules
        self._r_op = vec_t("r_op")
        self._v_op = vec_t("v_op")
        self._omega = vec_t("omega")
        self._r_pd = vec_t("r_pd")
        self._rd_pd = vec_t("rd_pd")
        self._r_da = vec_t("r_da")
        self._rd_da = vec_t("rd_da")
        self._l = scalar_t("l")
        self._dl = scalar_t("dl")
        self.a_op = vec("a_op")
        self.domega = vec("domega")
        self.rdd_pd = vec("rdd_pd")
        self.rdd_da = vec("rdd_da")
        self.ddl = sp.Symbol("ddl", real=True)
        self.g = vec("g")
        self.m = sp.Symbol("m_a", positive=True)
        self.nu = sp.Symbol("nu", real=True)
        R.set(self._r_op, self._v_op)
        R.set(self._v_op, self.a_op)
        R.set(self._omega, self.domega)
        R.body_vector(self._r_pd, self._omega, rel=self._rd_pd)
        R.body_vector(self._rd_pd, self._omega, rel=self.rdd_pd)
        R.body_vector(self._r_da, self._omega, rel=self._rd_da)
        R.body_vector(self._rd_da, self._omega, rel=self.rdd_da)
        R.set(self._l, self._dl)
        R.set(self._dl, self.ddl)
        # Frozen (plain-symbol) names of the same quantities, for comparison and for later steps.
        self.omega = freeze(self._omega)
        self.r_pd = freeze(self._r_pd)
        self.rd_pd = freeze(self._rd_pd)
        self.r_da = freeze(self._r_da)
        self.rd_da = freeze(self._rd_da)
        self.l = freeze(self._l)
        self.dl = freeze(self._dl)
        self.r_pa = self.r_pd + self.r_da
        self.rd_pa = self.rd_pd + self.rd_da
        self.rdd_pa = self.rdd_pd + self.rdd_da

    def ddt(self, expr):
        return self.rules.ddt(expr)

    @property
    def fixed_suspension(self) -> dict:
        """The paper's assumption from (25) on: d does not move in the body."""
        subs = {s: 0 for s in list(self.rd_pd) + list(self.rdd_pd)}
        return subs

    @property
    def constant_length(self) -> dict:
        """Remark 3 and systems (1), (2): l-dot = l-ddot = 0."""
        return {self.dl: 0, self.ddl: 0}

    # --- the bob and (21) ---------------------------------------------------------------------
    @cached_property
    def N(self) -> sp.Matrix:
        return self.nu * self._r_da

    @cached_property
    def abs_accel_pa(self) -> sp.Matrix:
        """d^2 r_pa/dt^2 with the relative and transport parts separated (Sec. 1)."""
        return freeze(self.ddt(self.ddt(self._r_pd + self._r_da)))

    @cached_property
    def bob_residual(self) -> sp.Matrix:
        """First display of Sec. 2.2: d^2 r_oa/dt^2 - g - N/m, r_oa = r_op + r_pd + r_da."""
        acc = self.ddt(self.ddt(self._r_op + self._r_pd + self._r_da))
        return freeze(acc - self.g - self.N / self.m)

    @cached_property
    def eq21(self) -> sp.Matrix:
        """(21): the bob equation crossed with r_da; N drops out because S(r_da) r_da = 0."""
        crossed = sp.Matrix(sp.expand(S(self.r_da) * self.bob_residual))
        if any(c.has(self.nu) for c in crossed):
            raise AssertionError("the reaction did not drop out of (21)")
        return crossed

    # --- the constraint (22)-(24) -------------------------------------------------------------
    @cached_property
    def eq22(self) -> sp.Expr:
        return sq(self.r_da) - self.l**2

    @cached_property
    def ddt_r_sq(self) -> sp.Expr:
        """After (22): d/dt (r_da^2) under the kinematics."""
        return sp.expand(freeze(self.ddt(sq(self._r_da))))

    @cached_property
    def ddt_l_sq(self) -> sp.Expr:
        return sp.expand(freeze(self.ddt(self._l**2)))

    @cached_property
    def eq23(self) -> sp.Expr:
        """(23): (22) differentiated once and halved."""
        return sp.expand((self.ddt_r_sq - self.ddt_l_sq) / 2)

    @cached_property
    def ddt_r_rd(self) -> sp.Expr:
        """After (23): d/dt (r_da . r-dot_da)."""
        return sp.expand(freeze(self.ddt(dot(self._r_da, self._rd_da))))

    @cached_property
    def ddt_l_dl(self) -> sp.Expr:
        return sp.expand(freeze(self.ddt(self._l * self._dl)))

    @cached_property
    def transport_cancels(self) -> sp.Expr:
        """(omega x r_da) . r-dot_da + r_da . (omega x r-dot_da), which the paper states is zero."""
        w = self.omega
        return sp.expand(dot(S(w) * self.r_da, self.rd_da) + dot(self.r_da, S(w) * self.rd_da))

    @cached_property
    def eq24(self) -> sp.Expr:
        """(24): (23) differentiated, computed from the rules applied to (22)."""
        unfrozen = (dot(self._r_da, self._rd_da) - self._l * self._dl)
        return sp.expand(freeze(self.ddt(unfrozen)))

    # --- the three branches -------------------------------------------------------------------
    def branch(self, k: int) -> Branch:
        rk = self.r_da[k]
        row_k = sp.expand(self.eq24 / rk)
        S1 = S(self.r_da).copy()
        S1[k, :] = sp.Matrix([[sp.diff(row_k, self.rdd_da[j]) for j in range(3)]])
        S2 = S(self.r_da).copy()
        S2[k, :] = sp.zeros(1, 3)
        n = I3[:, k]
        system = sp.Matrix(self.eq21)
        system[k, 0] = row_k
        # system is linear in the relative acceleration: system = S1 rdd_da - rhs
        jac = system.jacobian(self.rdd_da)
        if sp.simplify(jac - S1) != sp.zeros(3, 3):
            raise AssertionError("branch system is not S1 times the relative acceleration")
        rhs = -system.xreplace({s: 0 for s in self.rdd_da})
        det_S1 = sp.factor(S1.det())
        S1_inv = S1.inv().applyfunc(sp.factor)
        S1_inv_S2 = (S1_inv * S2).applyfunc(sp.factor)
        rdd_da = S1_inv * rhs
        rdd_pa = self.rdd_pd + rdd_da
        return Branch(
            k=k, S1=S1, S2=S2, n=n, row_k=row_k, system=system, rhs=rhs, det_S1=det_S1, S1_inv=S1_inv,
            S1_inv_S2=S1_inv_S2, rdd_pa=rdd_pa,
            rdd_pa_cancelled=rdd_pa.applyfunc(lambda e: sp.expand(sp.cancel(e))),
        )

    @cached_property
    def branches(self) -> tuple[Branch, Branch, Branch]:
        return tuple(self.branch(k) for k in range(3))

    @cached_property
    def law(self) -> sp.Matrix:
        """(26)/(27): the relative acceleration of the bob, branch-free.

        Taken from the x-branch after cancelling; :func:`derivation.verify.run` checks that the
        y- and z-branches give the same expression, so the division by x_da is removable.
        """
        return self.branches[0].rdd_pa_cancelled

    def law_for(self, r_pa, rd_pa, r_pd, rd_pd, rdd_pd, l, dl, ddl, g, a_op, domega, omega):
        """The law (27) with this class's symbols renamed, e.g. for pendulum i of a system."""
        repl = {}
        for k in range(3):
            repl[self.r_da[k]] = r_pa[k] - r_pd[k]
            repl[self.rd_da[k]] = rd_pa[k] - rd_pd[k]
            repl[self.r_pd[k]] = r_pd[k]
            repl[self.rd_pd[k]] = rd_pd[k]
            repl[self.rdd_pd[k]] = rdd_pd[k]
            repl[self.g[k]] = g[k]
            repl[self.a_op[k]] = a_op[k]
            repl[self.domega[k]] = domega[k]
            repl[self.omega[k]] = omega[k]
        repl.update({self.l: l, self.dl: dl, self.ddl: ddl})
        return self.law.xreplace(repl)
