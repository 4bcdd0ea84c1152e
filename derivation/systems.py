"""Step 4: the coupled systems (1) (inertial axes) and (2) (body axes), and the output contract.

System (1) is (20) with each bob's relative acceleration replaced by the pendulum law (27) of
step 3 (renamed for pendulum i), the bob forces being gravity only (F_a^(e) = m_a g(r_oa),
F_a^(i) = R_a = 0: a bob gains or loses mass at its own velocity). Since (20) and the law are
linear in the accelerations q = (a_op, d omega/dt), the reduced system is M(x) q = f(x, u): the
mass matrix is the Jacobian of the residual rows with respect to q and the forcing is minus the
residual at q = 0. Nothing printed is used.

System (2) is the same model in body components. Every operation of (1) is built from S(.), dot
products and matrix products, all covariant under a rotation C (S(C r) = C S(r) C^T), so the
body-axes rows are the inertial rows with every vector replaced by its body components, except the
translational acceleration: a_op = C (v-dot'_op + omega' x v'_op), v'_op = C^T v_op. That the
rows really are covariant is checked by :func:`derivation.verify.run` with an exact rational
rotation, not assumed.

Output contract (as sympy.physics.mechanics): for q = (a_op | v-dot'_op, d omega/dt | omega-dot')
and the pendulum relative accelerations r-ddot_pa_i,

* ``mass_matrix`` M (6x6) and ``forcing`` f (6): M q = f, the first two rows of (1)/(2);
* ``mass_matrix_full`` and ``forcing_full`` ((6+3N)): the block system of (1)/(2) with the pendulum
  rows r-ddot_pa_i - A_i q = b_i appended, i.e. [[M, 0], [-A, I]] (q, r-ddot) = (f, b);
* ``kinematics``: the first-order rows for position, attitude and the pendulum positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from .algebra import S, freeze, vec
from .bobs import BodyWithBobs
from .pendulum import SphericalPendulum

FRAMES = ("inertial", "body")


@dataclass(frozen=True)
class PendulumSymbols:
    """Symbols of pendulum i: the state (r_pa, r-dot_pa), parameters and inputs."""

    i: int
    m: sp.Symbol
    r_pa: sp.Matrix
    rd_pa: sp.Matrix
    rdd_pa: sp.Matrix
    r_pd: sp.Matrix
    rd_pd: sp.Matrix
    rdd_pd: sp.Matrix
    l: sp.Symbol
    dl: sp.Symbol
    ddl: sp.Symbol
    g: sp.Matrix

    @classmethod
    def make(cls, i: int) -> PendulumSymbols:
        return cls(
            i=i,
            m=sp.Symbol(f"m_a{i}", positive=True),
            r_pa=vec(f"r_pa{i}"),
            rd_pa=vec(f"rd_pa{i}"),
            rdd_pa=vec(f"rdd_pa{i}"),
            r_pd=vec(f"r_pd{i}"),
            rd_pd=vec(f"rd_pd{i}"),
            rdd_pd=vec(f"rdd_pd{i}"),
            l=sp.Symbol(f"l{i}", positive=True),
            dl=sp.Symbol(f"dl{i}", real=True),
            ddl=sp.Symbol(f"ddl{i}", real=True),
            g=vec(f"g_a{i}"),
        )

    @property
    def r_da(self) -> sp.Matrix:
        return self.r_pa - self.r_pd

    @property
    def rd_da(self) -> sp.Matrix:
        return self.rd_pa - self.rd_pd


@dataclass
class CoupledSystem:
    """System (1) (``frame="inertial"``) or (2) (``frame="body"``) for ``n`` pendulums.

    Derived from (20) and (27). In body axes every vector symbol denotes body components, the
    translational unknown is v-dot'_op (``dv_b``) and the inertial velocity of p in body axes is
    ``v_b``; the derivation substitutes a_op = v-dot'_op + omega' x v'_op into the inertial rows.
    """

    n: int
    frame: str = "inertial"
    pendulum: SphericalPendulum = field(default_factory=SphericalPendulum)

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"frame: expected one of {FRAMES}, got {self.frame!r}")
        self.body = BodyWithBobs(nb=self.n)
        self.p = [PendulumSymbols.make(i) for i in range(1, self.n + 1)]
        b = self.body
        self.a_op, self.domega = b.a_op, b.domega
        self.omega = freeze(b.omega)
        self.m_e, self.r_pe, self.J_e = b.m_e, b.r_pe, b.J_e
        self.F_e, self.R, self.T_e, self.T_R = b.F_e, b.R, b.T_e, b.T_R
        self.v_b = vec("vb_op")
        self.dv_b = vec("dvb_op")
        if self.frame == "body":
            self.transport = dict(zip(self.a_op, self.dv_b + S(self.omega) * self.v_b))
            self.q = list(self.dv_b) + list(self.domega)
        else:
            self.transport = {}
            self.q = list(self.a_op) + list(self.domega)
        self.q_full = self.q + [x for p in self.p for x in p.rdd_pa]

    def law(self, p: PendulumSymbols) -> sp.Matrix:
        law = self.pendulum.law_for(
            p.r_pa, p.rd_pa, p.r_pd, p.rd_pd, p.rdd_pd, p.l, p.dl, p.ddl, p.g,
            self.a_op, self.domega, self.omega,
        )
        return law.xreplace(self.transport) if self.transport else law

    @cached_property
    def bob_forces(self) -> dict:
        """F_a^(e) = m_a g(r_oa), F_a^(i) = R_a = 0, and the bob symbols of step 2 renamed."""
        repl = {}
        for bob, p in zip(self.body.bobs, self.p):
            for k in range(3):
                repl[bob.F_e[k]] = p.m * p.g[k]
                repl[bob.F_i[k]] = 0
                repl[bob.R[k]] = 0
            for old, new in zip(list(freeze(bob.r)) + list(freeze(bob.rd)) + list(bob.rdd),
                                list(p.r_pa) + list(p.rd_pa) + list(p.rdd_pa)):
                repl[old] = new
        return repl

    @cached_property
    def rows20(self) -> sp.Matrix:
        """The body rows of (20) for these pendulums, as a 6-vector of residuals."""
        r1, r2 = self.body.system20
        return sp.Matrix.vstack(r1, r2).xreplace(self.bob_forces)

    @cached_property
    def rows(self) -> sp.Matrix:
        """The body rows of (1): (20) with the law (27) substituted for each r-ddot_pa."""
        sub = {}
        for p in self.p:
            for s, e in zip(p.rdd_pa, self.law(p)):
                sub[s] = e
        rows = self.rows20.xreplace(sub)
        if self.transport:
            rows = rows.xreplace(self.transport)
        return rows

    @cached_property
    def mass_matrix(self) -> sp.Matrix:
        return self.rows.jacobian(self.q)

    @cached_property
    def forcing(self) -> sp.Matrix:
        return -self.rows.xreplace({s: 0 for s in self.q})

    @cached_property
    def pendulum_rows(self) -> list[sp.Matrix]:
        """The pendulum rows of (1) as residuals r-ddot_pa - law."""
        return [p.rdd_pa - self.law(p) for p in self.p]

    @cached_property
    def rows_full(self) -> sp.Matrix:
        return sp.Matrix.vstack(self.rows, *self.pendulum_rows)

    @cached_property
    def mass_matrix_full(self) -> sp.Matrix:
        """(6+3N) block matrix [[M, 0], [-A, I]] of (1)/(2) in (q, r-ddot_pa_1..N)."""
        return self.rows_full.jacobian(self.q_full)

    @cached_property
    def forcing_full(self) -> sp.Matrix:
        return -self.rows_full.xreplace({s: 0 for s in self.q_full})

    @cached_property
    def kinematics(self) -> dict:
        """First-order rows: position of p, attitude, pendulum positions (relative derivatives).

        Inertial axes, (1): d r_op/dt = v_op, de_j/dt = S(omega) e_j (e_j: columns of C).
        Body axes, (2): rho-dot_op = v'_op - S(omega') rho_op, e'-dot_j = -S(omega') e'_j (e'_j:
        columns of C^T, i.e. rows of C). Both: d r_pa_i/dt (relative) = r-dot_pa_i.
        """
        C = sp.Matrix(3, 3, lambda i, j: sp.Symbol(f"C_{i + 1}{j + 1}", real=True))
        W = S(self.omega)
        out = {}
        if self.frame == "inertial":
            out["r_op"] = (vec("r_op"), vec("v_op"))
            out["C"] = (C, W * C)
        else:
            rho = vec("rho_op")
            out["rho_op"] = (rho, self.v_b - W * rho)
            out["C^T"] = (C.T, -W * C.T)
        for p in self.p:
            out[f"r_pa{p.i}"] = (p.r_pa, p.rd_pa)
        return out

    @cached_property
    def coupling(self) -> list[tuple[sp.Matrix, sp.Matrix]]:
        """For each pendulum, (A_i, b_i) with r-ddot_pa_i = A_i q + b_i."""
        out = []
        for p in self.p:
            law = self.law(p)
            A = law.jacobian(self.q)
            b = law.xreplace({s: 0 for s in self.q})
            out.append((A, b))
        return out


def frozen_aggregates(sys: CoupledSystem) -> dict:
    """The paper's aggregates of (1) in terms of the body alone and the pendulums.

    M = m_e + sum m_a; M r_pc = m_e r_pe + sum m_a r_pa; J_p = J_e - sum m_a S(r_pa)^2 (body with
    the pendulums frozen, as in the list of notation); F_p, T_p: all applied forces and their
    moment about p, external, reactive (R, T^(R) of (8), (11)) and the bobs' gravity, as grouped
    in (20).
    """
    M = sys.m_e + sum(p.m for p in sys.p)
    first = sys.m_e * sys.r_pe
    J = sys.J_e
    F = sys.F_e + sys.R
    T = sys.T_e + sys.T_R
    for p in sys.p:
        first = first + p.m * p.r_pa
        J = J - p.m * S(p.r_pa) ** 2
        F = F + p.m * p.g
        T = T + p.m * S(p.r_pa) * p.g
    return {"M": M, "first_moment": first, "r_pc": first / M, "J_p": J, "F_p": F, "T_p": T}
