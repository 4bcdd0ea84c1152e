"""Verdicts: every printed formula of :mod:`derivation.printed` against its derived counterpart.

For each label the table :data:`DERIVED` names what the derivation computed (a residual for an
equation, a value for an expression, one value per member for a chain). The comparison

1. applies the entry's specialisations (the paper's own: fixed suspension, constant length, the
   reading of (2)'s velocities) to both sides;
2. evaluates printed minus derived, exactly, at random rational points: a non-zero value proves an
   erratum, and a greedy search then zeroes as many symbols as it can while the difference stays
   non-zero, giving the smallest witness;
3. otherwise tries an exact symbolic proof (cancel), and reports "at N random rational points"
   when the expression is too large for that (a non-zero rational function vanishes at a random
   rational point with negligible probability).

An equation is compared through its residual lhs - rhs, up to the sign of the whole equation.
When an equation differs, its parts (the coefficient of each unknown acceleration and the rest)
are compared one by one, which localises the erratum. Errata get a corrected form; a corrected
form is itself checked against the derivation before it is shown.
"""

from __future__ import annotations

import multiprocessing
import os
import random
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from . import printed as P
from .algebra import I3, Rules, S, dot, freeze, rational_rotation, sq, vec, vec_t
from .blocks import Pend, blocks, rank_one_blocks
from .bobs import BodyWithBobs
from .exact import Evaluator, rational_value
from .exact import P as PRIME
from .grouped import Concrete, T, Tex, assemble, concrete_pendulum, tex_blocks
from .meshchersky import RigidBodyOfVariableMass, system13_residual
from .pendulum import SphericalPendulum
from .systems import CoupledSystem, frozen_aggregates

POINTS = 4
SYMBOLIC_LIMIT = 4000  # count_ops above which only the rational-point evaluation is attempted


# =============================================================================================
# The context: one instance of every step, shared by printed and derived sides
# =============================================================================================


class Context:
    """Every derivation step, instantiated once; printed entries and derived values read it."""

    def __init__(self, n_pendulums: int = 2) -> None:
        self.rb = RigidBodyOfVariableMass(3)
        self.bb = BodyWithBobs(2)
        self.pd = SphericalPendulum()
        self.sys = CoupledSystem(n_pendulums, pendulum=self.pd)
        self.sys_b = CoupledSystem(n_pendulums, "body", pendulum=self.pd)
        self.r1, self.r2, self.r3, self.r4 = (vec(f"r{k}") for k in range(1, 5))
        agg = frozen_aggregates(self.sys)
        self.p_M, self.p_rpc, self.p_J, self.p_F, self.p_T = (
            agg["M"], agg["r_pc"], agg["J_p"], agg["F_p"], agg["T_p"])
        rb = self.rb
        M_d = freeze(rb.M_d)
        self.rb_agg = {
            "M_d": M_d, "r_pd": freeze(rb.first_moment) / M_d, "J": freeze(rb.J_p),
            "F": freeze(rb.F_e), "R": freeze(rb.R), "T": freeze(rb.T_e), "T_R": freeze(rb.T_R),
            "omega": freeze(rb.omega),
        }
        # attitude: e_j fixed in the body; e'_j = C^T E_j for an exact rational rotation C
        self.e_j = vec("e_j")
        self.de_j = vec("de_j")
        self.quat = sp.Matrix(sp.symbols("q_w q_x q_y q_z", real=True))
        self.C = rational_rotation(self.quat)
        self.E_j = vec("E_j")
        self.e_b_j = self.C.T * self.E_j
        self.de_b_j = vec("deb_j")
        # body axes: position of p in body components and the inertial velocity in body axes
        self.rho_op = vec("rho_op")
        self.rhod_op = vec("rhod_op")
        self.rhodd_op = vec("rhodd_op")
        self.v_b = self.sys_b.v_b
        self.dv_b = self.sys_b.dv_b

    # --- specialisations the paper applies -----------------------------------------------------
    @cached_property
    def specialisations(self) -> dict[str, dict]:
        fixed = dict(self.pd.fixed_suspension)
        const = dict(self.pd.constant_length)
        for p in self.sys.p:
            fixed.update({s: 0 for s in list(p.rd_pd) + list(p.rdd_pd)})
            const.update({p.dl: 0, p.ddl: 0})
        reading = {**dict(zip(self.rhodd_op, self.dv_b)), **dict(zip(self.rhod_op, self.v_b))}
        on_bob = {b.s: 0 for b in self.bb.bobs}
        return {"fixed suspension": fixed, "constant length": const, "body-axes reading": reading,
                "b_i = a_i": on_bob}

    # --- derived quantities not owned by one step ------------------------------------------------
    @cached_property
    def attitude_inertial(self) -> sp.Matrix:
        """(1) row 4 derived: e_j is fixed in the body, so de_j/dt = 0 + S(omega) e_j (Sec. 1)."""
        rules = Rules()
        e = vec_t("e_j")
        w = vec_t("omega")
        rules.body_vector(e, w)
        return freeze(rules.ddt(e))

    @cached_property
    def attitude_body(self) -> sp.Matrix:
        """(2) row 5 derived: e'_j = C^T E_j with dC/dt = S(omega) C (columns obey (1) row 4)."""
        w_inertial = self.C * self.sys.omega
        return (S(w_inertial) * self.C).T * self.E_j

    @cached_property
    def position_body(self) -> sp.Matrix:
        """(2) row 1 derived: r_op = C rho_op differentiated, solved for rho-dot_op."""
        C, w = self.C, self.C * self.sys.omega
        v_op = C * self.v_b
        return C.T * (v_op - S(w) * C * self.rho_op)

    @cached_property
    def rows2(self) -> sp.Matrix:
        return self.sys_b.rows

    def law2(self, p) -> sp.Matrix:
        return self.sys_b.law(p)

    @cached_property
    def rank_one(self):
        """The body's own blocks plus one rank-one share per pendulum (the kernels' form),
        inertial and body axes."""
        s = self.sys
        pends = [concrete_pendulum(p) for p in s.p]
        args = (Concrete, s.m_e, s.m_e * s.r_pe, s.J_e, s.F_e + s.R, s.T_e + s.T_R, s.omega, pends)
        return {"inertial": assemble(rank_one_blocks(*args)),
                "body": assemble(rank_one_blocks(*args, transport=self.v_b))}

    @cached_property
    def structured(self):
        """The blocks of :mod:`derivation.blocks` for ctx.sys, inertial and body axes."""
        s = self.sys
        agg = frozen_aggregates(s)
        pends = [concrete_pendulum(p) for p in s.p]
        args = (Concrete, agg["M"], agg["first_moment"], agg["J_p"], agg["F_p"], agg["T_p"], s.omega,
                pends)
        return {"inertial": assemble(blocks(*args)),
                "body": assemble(blocks(*args, transport=self.v_b))}


# =============================================================================================
# Derived counterparts
# =============================================================================================


@dataclass(frozen=True)
class Residual:
    """A derived equation, as lhs - rhs."""

    value: object


@dataclass(frozen=True)
class Derived:
    build: Callable  # ctx -> Residual | value | tuple of values (chain)
    corrected: tuple[str, Callable] | None = None  # (LaTeX, ctx -> printed-like object)
    groups: Callable | None = None  # ctx -> [(name, symbols)] for localising an equation


def _pend_groups(ctx):
    p = ctx.pd
    return [("d^2 r_op/dt^2", list(p.a_op)), ("d omega/dt", list(p.domega)),
            ("relative acceleration", list(p.rdd_da) + list(p.rdd_pd))]


def _sys_groups(ctx, frame="inertial"):
    s = ctx.sys
    acc = ctx.dv_b if frame == "body" else s.a_op
    g = [("translational acceleration", list(acc)), ("angular acceleration", list(s.domega))]
    if frame == "body":
        g.append(("printed rho-ddot_op / rho-dot_op", list(ctx.rhodd_op) + list(ctx.rhod_op)))
    return g + [("pendulum acceleration", [x for p in s.p for x in p.rdd_pa])]


def _sys_row(k, frame):
    def build(ctx):
        rows = ctx.rows2 if frame == "body" else ctx.sys.rows
        return Residual(rows[3 * k: 3 * k + 3, 0])
    return build


def _sys_row_corrected(k, frame):
    bl = tex_blocks(frame)
    acc = r"\dot v'_{op}" if frame == "body" else r"\frac{d^2 r_{op}}{dt^2}"
    dw = r"\dot\omega'" if frame == "body" else r"\frac{d\omega}{dt}"
    if k == 0:
        tex = rf"\left[{bl.M11.s}\right] {acc} - \left[{(-bl.M12).s}\right] {dw} = {bl.f1.s}"
    else:
        tex = rf"\left[{bl.M21.s}\right] {acc} + \left[{bl.M22.s}\right] {dw} = {bl.f2.s}"

    def build(ctx):
        M, f, _ = ctx.structured[frame]
        q = sp.Matrix(list(ctx.dv_b if frame == "body" else ctx.sys.a_op) + list(ctx.sys.domega))
        return P.Eq((M * q)[3 * k: 3 * k + 3, 0], f[3 * k: 3 * k + 3, 0])
    return tex, build


def _pend_row_corrected(frame):
    bl = tex_blocks(frame)
    A1, A2 = bl.A[0]
    acc = T(r"\dot v'_{op}" if frame == "body" else r"\frac{d^2 r_{op}}{dt^2}")
    dw = T(r"\dot\omega'" if frame == "body" else r"\frac{d\omega}{dt}")
    r = r"\rho" if frame == "body" else "r"
    tex = rf"\ddot {r}_{{pa_i}} = " + (A1 * acc + A2 * dw + bl.b[0]).s

    def build(ctx):
        _, _, pend = ctx.structured[frame]
        A, b = pend[0]
        q = sp.Matrix(list(ctx.dv_b if frame == "body" else ctx.sys.a_op) + list(ctx.sys.domega))
        return P.Eq(ctx.sys.p[0].rdd_pa, A * q + b)
    return tex, build


def _pend_law_corrected():
    """(27) corrected, for the single pendulum of step 3 (general: moving d, variable l)."""
    bl = blocks(Tex, T("M"), T("M r_{pc}"), T("J_p"), T("F_p"), T("T_p"), T("\\omega"), [Pend(
        m=T("m_a"), r_pa=T("r_{pa}"), rd_pa=T("\\dot r_{pa}"), r_da=T("r_{da}"),
        rd_da=T("\\dot r_{da}"), rdd_pd=T("\\ddot r_{pd}"), l=T("l"), dl=T("\\dot l"),
        ddl=T("\\ddot l"), g=T("g(r_{oa})"))])
    A1, A2 = bl.A[0]
    tex = r"\ddot r_{pa} = " + (A1 * T(r"\frac{d^2 r_{op}}{dt^2}") + A2 * T(r"\frac{d\omega}{dt}")
                                 + bl.b[0]).s

    def build(ctx):
        p = ctx.pd
        pend = Pend(m=p.m, r_pa=p.r_pa, rd_pa=p.rd_pa, r_da=p.r_da, rd_da=p.rd_da,
                    rdd_pd=p.rdd_pd, l=p.l, dl=p.dl, ddl=p.ddl, g=p.g)
        bl = blocks(Concrete, 1, sp.zeros(3, 1), sp.zeros(3), sp.zeros(3, 1), sp.zeros(3, 1),
                    p.omega, [pend])
        A1, A2 = bl.A[0]
        return P.Eq(p.rdd_pa, A1 * p.a_op + A2 * p.domega + bl.b[0])
    return tex, build


def _eq21_corrected():
    tex = (r"S(r_{da})\ddot{r}_{pa} = S(r_{da}) \left( g(r_{oa}) - \frac{d^2 r_{op}}{dt^2} - 2\omega "
           r"\times \dot{r}_{pa} - \dot{\omega} \times r_{pa} - \omega \times (\omega \times r_{pa}) \right)")

    def build(ctx):
        p = ctx.pd
        w = p.omega
        return P.Eq(S(p.r_da) * p.rdd_pa, S(p.r_da) * (p.g - p.a_op - 2 * S(w) * p.rd_pa
                                                      - S(p.domega) * p.r_pa - S(w) * S(w) * p.r_pa))
    return tex, build


def _s1x_system_corrected():
    tex = (r"S_{1x}\ddot{r}_{da} = -S_{2x}\frac{d^2 r_{op}}{dt^2} + S_{2x}S(r_{pa})\frac{d\omega}{dt} + "
           r"S_{2x}(g(r_{oa}) - \omega \times (\omega \times r_{pa}) - 2\omega \times \dot{r}_{pa} - "
           r"\ddot r_{pd}) - \frac{1}{x_{da}}(\dot{r}_{da}^2 - \dot{l}^2 - l\ddot{l})n_{x_{da}}")

    def build(ctx):
        p = ctx.pd
        b = p.branches[0]
        w = p.omega
        return P.Eq(b.S1 * p.rdd_da,
                    -b.S2 * p.a_op + b.S2 * S(p.r_pa) * p.domega
                    + b.S2 * (p.g - S(w) * S(w) * p.r_pa - 2 * S(w) * p.rd_pa - p.rdd_pd)
                    - (sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / p.r_da[0] * I3[:, 0])
    return tex, build


def _eq25_corrected():
    tex = (r"\ddot{r}_{pa} = -S_{1x}^{-1}S_{2x}\frac{d^2r_{op}}{dt^2} + S_{1x}^{-1}S_{2x}S(r_{pa})"
           r"\frac{d\omega}{dt} + S_{1x}^{-1}S_{2x}(g(r_{oa}) - \omega \times (\omega \times r_{pa}) - "
           r"2\omega \times \dot{r}_{pa}) - \frac{1}{x_{da}}S_{1x}^{-1}(\dot{r}_{da}^2 - \dot{l}^2 - "
           r"l\ddot{l})n_{x_{da}} \quad (\dot r_{pd} = \ddot r_{pd} = 0)")

    def build(ctx):
        p = ctx.pd
        b = p.branches[0]
        w = p.omega
        K = b.S1_inv * b.S2
        return P.Eq(p.rdd_pa, -K * p.a_op + K * S(p.r_pa) * p.domega
                    + K * (p.g - S(w) * S(w) * p.r_pa - 2 * S(w) * p.rd_pa)
                    - b.S1_inv * (sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / p.r_da[0] * I3[:, 0])
    return tex, build


def _last_term(ctx):
    b = ctx.pd.branches[0]
    k = b.k
    # the constraint row's contribution to r-ddot: S1^{-1} (rhs_k n_k); (25) subtracts it
    return -(b.S1_inv * (b.rhs[k] * b.n)).applyfunc(sp.cancel)


DERIVED: dict[str, Derived] = {
    "S(r)": Derived(lambda c: c.r1.cross(c.r2)),
    "S chain": Derived(lambda c: (c.r1.cross(c.r2.cross(c.r3)),
                                  c.r1.cross(c.r2.cross(c.r3.cross(c.r4))))),
    "S^2(r)": Derived(lambda c: S(c.r1) * S(c.r1)),
    "(1) row 1": Derived(_sys_row(0, "inertial"), _sys_row_corrected(0, "inertial"),
                         lambda c: _sys_groups(c)),
    "(1) row 2": Derived(_sys_row(1, "inertial"), _sys_row_corrected(1, "inertial"),
                         lambda c: _sys_groups(c)),
    "(1) row 3": Derived(lambda c: Residual(c.sys.pendulum_rows[0]), _pend_row_corrected("inertial"),
                         lambda c: _sys_groups(c)),
    "(1) row 4": Derived(lambda c: Residual(c.de_j - c.attitude_inertial)),
    "(2) row 1": Derived(lambda c: Residual(c.rhod_op - c.position_body),
                         (r"\dot{\rho}_{op} = v'_{op} - S(\omega')\rho_{op}",
                          lambda c: P.Eq(c.rhod_op, c.v_b - S(c.sys.omega) * c.rho_op))),
    "(2) row 2": Derived(_sys_row(0, "body"), _sys_row_corrected(0, "body"),
                         lambda c: _sys_groups(c, "body")),
    "(2) row 3": Derived(_sys_row(1, "body"), _sys_row_corrected(1, "body"),
                         lambda c: _sys_groups(c, "body")),
    "(2) row 4": Derived(lambda c: Residual(c.sys.p[0].rdd_pa - c.law2(c.sys.p[0])),
                         _pend_row_corrected("body"), lambda c: _sys_groups(c, "body")),
    "(2) row 5": Derived(lambda c: Residual(c.de_b_j - c.attitude_body),
                         (r"\dot{e}'_j = -S(\omega') e'_j",
                          lambda c: P.Eq(c.de_b_j, -S(c.sys.omega) * c.e_b_j))),
    "(3)": Derived(lambda c: Residual(c.rb.force_balance)),
    "(4)": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(5)": Derived(lambda c: c.rb.third_law_force),
    "(6)": Derived(lambda c: c.rb.third_law_moment),
    "after (6) line 1": Derived(lambda c: Residual(c.rb.force_balance)),
    "after (6) line 2": Derived(lambda c: Residual(c.rb.force_balance)),
    "after (6) line 3": Derived(lambda c: Residual(c.rb.force_balance)),
    "(7)": Derived(lambda c: Residual(c.rb.force_balance),
                   (r"\sum m_i \frac{dv_{op}}{dt} + \sum m_i \frac{d\omega}{dt} \times r_{pi} = \sum "
                    r"F_i^{(e)} + \sum \frac{dm_i}{dt} \Delta u_i - \sum m_i \omega \times (\omega "
                    r"\times r_{pi})",
                    lambda c: P.Eq(freeze(c.rb.sum(lambda i: c.rb.m[i] * c.rb.a_op
                                                   + c.rb.m[i] * S(c.rb.domega) * c.rb.r[i])),
                                   freeze(c.rb.sum(lambda i: c.rb.F[i] + c.rb.dm[i] * c.rb.du[i]
                                                   - c.rb.m[i] * S(c.rb.omega) ** 2 * c.rb.r[i]))))),
    "(9)": Derived(lambda c: Residual(c.rb.force_balance)),
    "(10) line 1": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(10) line 2": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(10) line 3": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(10)": Derived(lambda c: Residual(c.rb.moment_balance)),
    "after (11)": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(12)": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(13) row 1": Derived(lambda c: Residual(c.rb.force_balance)),
    "(13) row 2": Derived(lambda c: Residual(c.rb.moment_balance)),
    "(15)": Derived(lambda c: freeze(-c.bb.sum(lambda b: S(b.r_pb) * b.N))),
    "(16) row 1": Derived(lambda c: Residual(c.bb.system16[0])),
    "(16) row 2": Derived(lambda c: Residual(c.bb.system16[1])),
    **{f"({k}) row {j}": Derived(lambda c, j=j: Residual(c.bb.system20[j - 1]))
       for k in (17, 18, 19, 20) for j in (1, 2)},
    "2.2 a": Derived(lambda c: Residual(c.pd.bob_residual)),
    "2.2 b": Derived(lambda c: Residual(c.pd.bob_residual)),
    "2.2 c": Derived(lambda c: Residual(c.pd.bob_residual)),
    "2.2 d": Derived(lambda c: Residual(c.pd.eq21)),
    "2.2 e": Derived(lambda c: Residual(c.pd.eq21)),
    "(21) line 1": Derived(lambda c: Residual(c.pd.eq21), _eq21_corrected()),
    "(21)": Derived(lambda c: Residual(c.pd.eq21), _eq21_corrected()),
    "(22)": Derived(lambda c: Residual(c.pd.eq22)),
    "after (22)": Derived(lambda c: (c.pd.ddt_r_sq, c.pd.ddt_l_sq)),
    "(23)": Derived(lambda c: Residual(c.pd.eq23)),
    "after (23)": Derived(
        lambda c: (c.pd.ddt_r_rd,) * 3 + (c.pd.ddt_l_dl,),
        (r"\dots = \dot{r}_{da}^2 + r_{da}\ddot{r}_{da} + (\omega \times r_{da})\dot{r}_{da} + "
         r"r_{da}(\omega \times \dot{r}_{da}) = \dot{l}^2(t) + l(t)\ddot{l}(t)",
         lambda c: P.Chain((
             dot(S(c.pd.omega) * c.pd.r_da + c.pd.rd_da, c.pd.rd_da)
             + dot(c.pd.r_da, S(c.pd.omega) * c.pd.rd_da + c.pd.rdd_da),
             dot(S(c.pd.omega) * c.pd.r_da + c.pd.rd_da, c.pd.rd_da)
             + dot(c.pd.r_da, S(c.pd.omega) * c.pd.rd_da + c.pd.rdd_da),
             sq(c.pd.rd_da) + dot(c.pd.r_da, c.pd.rdd_da) + dot(S(c.pd.omega) * c.pd.r_da, c.pd.rd_da)
             + dot(c.pd.r_da, S(c.pd.omega) * c.pd.rd_da),
             c.pd.dl**2 + c.pd.l * c.pd.ddl)))),
    "transport cancels": Derived(lambda c: c.pd.transport_cancels),
    "before (24)": Derived(lambda c: Residual(c.pd.eq24)),
    "(24)": Derived(lambda c: Residual(c.pd.eq24)),
    "x-branch row": Derived(lambda c: Residual(c.pd.branches[0].row_k)),
    **{f"S1{ax}": Derived(lambda c, k=k: c.pd.branches[k].S1) for k, ax in enumerate("xyz")},
    **{f"S2{ax}": Derived(lambda c, k=k: c.pd.branches[k].S2) for k, ax in enumerate("xyz")},
    **{f"n_{ax}": Derived(lambda c, k=k: c.pd.branches[k].n) for k, ax in enumerate("xyz")},
    **{f"S1{ax}^{{-1}}": Derived(lambda c, k=k: c.pd.branches[k].S1_inv) for k, ax in enumerate("xyz")},
    "S1x system": Derived(lambda c: Residual(c.pd.branches[0].system), _s1x_system_corrected(),
                          lambda c: _pend_groups(c)),
    "det S1x": Derived(lambda c: c.pd.branches[0].det_S1),
    "(25)": Derived(lambda c: Residual(c.pd.rdd_pa - c.pd.branches[0].rdd_pa), _eq25_corrected(),
                    lambda c: _pend_groups(c)),
    "S1x^{-1}S2x": Derived(lambda c: c.pd.branches[0].S1_inv_S2),
    "S1x^{-1}S2x = -S^2/r^2": Derived(lambda c: c.pd.branches[0].S1_inv_S2),
    "last term": Derived(
        lambda c: (_last_term(c),) * 3,
        (r"\frac{1}{x_{da}}S_{1x}^{-1}(r_{da})(\dot{r}_{da}^2 - \dot{l}^2(t) - l(t)\ddot{l}(t))n_{x_{da}} "
         r"= \frac{\dot{r}_{da}^2 - \dot{l}^2(t) - l(t)\ddot{l}(t)}{r_{da}^2}r_{da}",
         lambda c: P.Chain((
             c.pd.branches[0].S1_inv * (sq(c.pd.rd_da) - c.pd.dl**2 - c.pd.l * c.pd.ddl)
             / c.pd.r_da[0] * I3[:, 0],
             (sq(c.pd.rd_da) - c.pd.dl**2 - c.pd.l * c.pd.ddl) / sq(c.pd.r_da) * c.pd.r_da,
             (sq(c.pd.rd_da) - c.pd.dl**2 - c.pd.l * c.pd.ddl) / sq(c.pd.r_da) * c.pd.r_da)))),
    "(26)": Derived(lambda c: Residual(c.pd.rdd_pa - c.pd.law), _pend_law_corrected(),
                    lambda c: _pend_groups(c)),
    "(27)": Derived(lambda c: Residual(c.pd.rdd_pa - c.pd.law), _pend_law_corrected(),
                    lambda c: _pend_groups(c)),
    "remark: fixed d": Derived(lambda c: Residual(c.pd.rd_da - (c.pd.rd_pa - c.pd.rd_pd))),
}


# =============================================================================================
# Comparison
# =============================================================================================


def _as_matrix(x) -> sp.Matrix:
    if isinstance(x, sp.MatrixBase):
        return sp.Matrix(x)
    return sp.Matrix([[x]])


def residual(x) -> sp.Matrix:
    if isinstance(x, P.Eq):
        return _as_matrix(x.lhs) - _as_matrix(x.rhs)
    if isinstance(x, Residual):
        return _as_matrix(x.value)
    return _as_matrix(x)


class Zero:
    """Outcome of a zero test: ``zero`` True/False, with how and, if non-zero, a witness."""

    def __init__(self, zero, how="", witness=None, value=None, entry=None):
        self.zero, self.how, self.witness, self.value, self.entry = zero, how, witness, value, entry


def _random_point(symbols, rng) -> dict:
    return {s: rng.randrange(1, PRIME) for s in symbols}


def _regular_points(ev: Evaluator, seed: str, count: int = POINTS):
    """Random points modulo P where every entry is defined, with the values there."""
    rng = random.Random(seed)
    found = 0
    for _ in range(10 * count):
        pt = _random_point(ev.symbols, rng)
        vals = ev(pt)
        if vals is not None:
            found += 1
            yield pt, vals
            if found == count:
                return
    if found == 0:
        raise RuntimeError(f"{seed}: no regular point found")


def _is_zero_symbolically(e) -> bool:
    e = sp.sympify(e)
    if sp.expand(e) == 0:
        return True
    return sp.cancel(sp.together(e)) == 0


def zero_test(M, seed: str, symbolic: bool = True) -> Zero:
    """Is every entry of M identically zero? Exact modular evaluation, then a symbolic proof."""
    M = sp.Matrix(M) if isinstance(M, sp.MatrixBase) else sp.Matrix([[M]])
    ev = Evaluator(M)
    good = 0
    for pt, vals in _regular_points(ev, seed):
        good += 1
        if any(v != 0 for v in vals):
            return _witness(M, ev, seed)
    if symbolic and sum(sp.count_ops(e) for e in M) <= SYMBOLIC_LIMIT:
        if all(_is_zero_symbolically(e) for e in M):
            return Zero(True, "exact (symbolic cancellation)")
    return Zero(True, f"exact evaluation at {good} random points (mod 2^61-1)")


def _witness(M: sp.Matrix, ev: Evaluator, seed: str) -> Zero:
    """A small witness: a point of small integers, then as many symbols zeroed as possible."""
    rng = random.Random(seed + ":witness")
    for _ in range(50):
        pt = {s: rng.choice([-1, 1]) * rng.randint(1, 9) for s in ev.symbols}
        vals = ev(pt)
        if vals is None:
            continue
        nonzero = [k for k, v in enumerate(vals) if v != 0]
        if nonzero:
            idx = nonzero[0]
            cur = _minimise(ev, idx, pt)
            shown = {str(s): cur[s] for s in ev.symbols if cur[s] != 0}
            return Zero(False, witness=shown, value=rational_value(M[idx], cur), entry=idx)
    return Zero(False, witness={}, value="non-zero at a random point (mod 2^61-1)", entry=0)


def _minimise(ev: Evaluator, idx: int, pt: dict) -> dict:
    """Greedily set symbols to 0 (else 1) while entry idx stays defined and non-zero."""
    cur = dict(pt)
    for s in ev.symbols:
        for trial in (0, 1):
            cand = {**cur, s: trial}
            vals = ev(cand)
            if vals is not None and vals[idx] != 0:
                cur = cand
                break
    return cur


def _parts(D: sp.Matrix, groups, seed: str) -> list[dict]:
    """Compare the coefficient of each group of (linearly entering) unknowns, and the rest.

    D is printed minus derived residual. Both are linear in the accelerations, so the coefficient
    of unknown s at a point is D(s = 1, other unknowns 0) - D(all unknowns 0), evaluated exactly.
    """
    ev = Evaluator(D)
    unknowns = {s for _, syms in groups for s in syms}
    agrees = {name: True for name, _ in groups}
    present = {name: [s for s in syms if s in ev.symbols] for name, syms in groups}
    rest = True
    for pt, _ in _regular_points(ev, seed):
        base_pt = {s: (0 if s in unknowns else v) for s, v in pt.items()}
        base = ev(base_pt)
        if base is None:
            continue
        rest &= all(v == 0 for v in base)
        for name, syms in present.items():
            for s in syms:
                vals = ev({**base_pt, s: 1})
                if vals is not None and any(v != b for v, b in zip(vals, base)):
                    agrees[name] = False
    out = [{"part": f"coefficient of the {name}", "agrees": agrees[name]}
           for name, _ in groups if present[name]]
    return out + [{"part": "terms free of the accelerations", "agrees": rest}]


# =============================================================================================
# Verdicts
# =============================================================================================


@dataclass
class Verdict:
    label: str
    section: str
    what: str
    verdict: str  # reproduced | erratum | not comparable
    printed: str
    derived: str
    note: str = ""
    how: str = ""
    witness: dict = field(default_factory=dict)
    difference: str = ""
    parts: list = field(default_factory=list)
    members: list = field(default_factory=list)

    def as_json(self) -> dict:
        return {k: (v if not isinstance(v, sp.Basic) else str(v)) for k, v in self.__dict__.items()}


def _apply(x, subs):
    if not subs:
        return x
    if isinstance(x, P.Eq):
        return P.Eq(_sub(x.lhs, subs), _sub(x.rhs, subs))
    if isinstance(x, Residual):
        return Residual(_sub(x.value, subs))
    if isinstance(x, P.Chain):
        return P.Chain(tuple(_apply(m, subs) for m in x.members))
    if isinstance(x, tuple):
        return tuple(_apply(m, subs) for m in x)
    if isinstance(x, P.Malformed):
        return x
    return _sub(x, subs)


def _sub(x, subs):
    return x.xreplace(subs) if isinstance(x, (sp.Basic, sp.MatrixBase)) else x


def _describe_witness(z: Zero) -> tuple[dict, str]:
    w = {k: str(v) for k, v in z.witness.items()}
    return w, str(z.value)


def _compare_equation(label, p_obj, d_obj, groups) -> tuple[bool, str, dict, str, list]:
    """Equation: residuals equal up to sign. Returns (ok, how, witness, diff, parts)."""
    Pr, Dr = residual(p_obj), residual(d_obj)
    if Pr.shape != Dr.shape:
        return False, f"shape {Pr.shape} printed vs {Dr.shape} derived", {}, "", []
    zplus = zero_test(Pr - Dr, label + "+")
    if zplus.zero:
        return True, zplus.how, {}, "", []
    zminus = zero_test(Pr + Dr, label + "-")
    if zminus.zero:
        return True, zminus.how + ", equation multiplied by -1", {}, "", []
    w, v = _describe_witness(zplus)
    diff = _short_difference(Pr - Dr, zplus.entry)
    parts = _parts(Pr - Dr, groups, label + ":parts") if groups else []
    return False, f"differs in component {zplus.entry + 1}: {v} at the witness", w, diff, parts


def _short_difference(D: sp.Matrix, entry) -> str:
    """LaTeX of the differing component, when it simplifies to something short.

    Multivariate factorisation can take minutes on large inputs (and its running time depends on
    the generators' order), so it is tried only on small, few-symbol differences.
    """
    e = D[entry]
    if sp.count_ops(e) > 3000:
        return ""
    e = sp.cancel(sp.together(e))
    if sp.count_ops(e) > 200:
        return ""
    if len(e.free_symbols) <= 8:
        e = sp.factor(e)
    return sp.latex(e) if sp.count_ops(e) <= 60 else ""


def _compare_value(label, p_val, d_val) -> tuple[bool, str, dict, str]:
    if isinstance(p_val, P.Malformed):
        return False, f"ill-formed as printed ({p_val.reason})", {}, ""
    Pm, Dm = _as_matrix(p_val), _as_matrix(d_val)
    if Pm.shape != Dm.shape:
        return False, f"shape {Pm.shape} printed vs {Dm.shape} derived", {}, ""
    z = zero_test(Pm - Dm, label)
    if z.zero:
        return True, z.how, {}, ""
    w, v = _describe_witness(z)
    return False, f"differs in entry {z.entry + 1}: {v} at the witness", w, _short_difference(Pm - Dm, z.entry)


def _derived_tex(d_obj, printed_tex: str, ok: bool) -> str:
    if ok:
        return printed_tex
    if isinstance(d_obj, Residual):
        v = d_obj.value
        if sp.count_ops(v) <= 400:
            return sp.latex(v) + " = 0"
        return "(large; see the derivation)"
    if isinstance(d_obj, tuple):
        return " = ".join(sp.latex(x) for x in d_obj)
    return sp.latex(d_obj)


def check_one(ctx: Context, e: P.Printed) -> Verdict:
    if e.build is None:
        return Verdict(e.label, e.section, e.what, "not comparable", e.latex, "", note=e.why_not)
    spec = {}
    for name in e.assume:
        spec.update(ctx.specialisations[name])
    d = DERIVED[e.label]
    p_obj = _apply(e.build(ctx), spec)
    d_obj = _apply(d.build(ctx), spec)
    notes = []
    if e.assume:
        notes.append("compared with " + ", ".join(e.assume))
    if e.reading:
        notes.append("reading: " + e.reading)
    if isinstance(p_obj, P.Chain):
        members = []
        ok_all = True
        for k, (pm, dm) in enumerate(zip(p_obj.members, d_obj)):
            ok, how, w, diff = _compare_value(f"{e.label}#{k}", pm, dm)
            members.append({"member": k + 1, "agrees": ok, "how": how, "witness": w, "difference": diff})
            ok_all &= ok
        v = Verdict(e.label, e.section, e.what, "reproduced" if ok_all else "erratum", e.latex,
                    e.latex if ok_all else "", how="; ".join(
                        f"member {m['member']}: {'agrees' if m['agrees'] else m['how']}" for m in members),
                    members=members)
    elif isinstance(p_obj, P.Eq) or isinstance(d_obj, Residual):
        groups = d.groups(ctx) if d.groups else None
        ok, how, w, diff, parts = _compare_equation(e.label, p_obj, d_obj, groups)
        v = Verdict(e.label, e.section, e.what, "reproduced" if ok else "erratum", e.latex,
                    _derived_tex(d_obj, e.latex, ok), how=how, witness=w, difference=diff, parts=parts)
    else:
        ok, how, w, diff = _compare_value(e.label, p_obj, d_obj)
        v = Verdict(e.label, e.section, e.what, "reproduced" if ok else "erratum", e.latex,
                    _derived_tex(d_obj, e.latex, ok), how=how, witness=w, difference=diff)
    if v.verdict == "erratum" and e.holds_if:
        extra = dict(spec)
        for name in e.holds_if:
            extra.update(ctx.specialisations[name])
        ok = _compare_equation(e.label + "#if", _apply(e.build(ctx), extra), _apply(d.build(ctx), extra),
                               None)[0]
        notes.append(f"{'holds' if ok else 'still fails'} with " + ", ".join(e.holds_if))
    if v.verdict == "erratum" and d.corrected is not None:
        tex, build = d.corrected
        c_obj = _apply(build(ctx), spec)
        if isinstance(c_obj, P.Chain):
            c_ok = all(_compare_value(f"{e.label}#c{k}", cm, dm)[0]
                       for k, (cm, dm) in enumerate(zip(c_obj.members, d_obj)))
        else:
            c_ok = _compare_equation(e.label + "#c", c_obj, d_obj, None)[0]
        if c_ok:
            v.derived = tex
            notes.append("corrected form checked against the derivation")
        else:
            notes.append("CORRECTED FORM FAILED its check; derived form shown")
    v.note = "; ".join(notes)
    return v


# =============================================================================================
# Consistency checks of the derivation itself (not printed formulas)
# =============================================================================================


@dataclass
class Check:
    name: str
    holds: bool
    how: str
    measured: str = ""  # machine-dependent numbers: printed and in JSON, kept out of the report


COVARIANCE_CHECK = "rows of (1) are frame-covariant (basis of system (2))"


def consistency_checks(ctx: Context, progress: Callable[[str], None] | None = None,
                       newton_euler: Iterator[list[Check]] | None = None) -> list[Check]:
    """The checks of the derivation's own consistency, then the Newton-Euler cross-check (from
    ``newton_euler`` when given: :func:`newton_euler_check` of each of :data:`NEWTON_EULER_NS` in
    order, computed elsewhere)."""
    out = []
    say = progress or (lambda label: None)

    def add(name, M, seed=None, symbolic=True):
        say(f"check: {name}")
        z = zero_test(_as_matrix(M) if not isinstance(M, sp.MatrixBase) else M, seed or name,
                      symbolic=symbolic)
        out.append(Check(name, z.zero, z.how if z.zero else f"fails: {z.value} at {z.witness}"))

    rb, bb, pd, s = ctx.rb, ctx.bb, ctx.pd, ctx.sys
    # (13) in aggregates equals the point-by-point balances
    r1, r2 = system13_residual(ctx.rb_agg["M_d"], ctx.rb_agg["M_d"] * ctx.rb_agg["r_pd"],
                               ctx.rb_agg["J"], ctx.rb_agg["F"], ctx.rb_agg["R"], ctx.rb_agg["T"],
                               ctx.rb_agg["T_R"], rb.a_op, rb.domega, ctx.rb_agg["omega"])
    add("system (13) in the aggregates of (8), (11) = summed Meshchersky balances",
        sp.Matrix.vstack(r1 - rb.force_balance, r2 - rb.moment_balance))
    add("reaction moment independent of the point b_i on its line of action", bb.moment_arm_independence)
    for k in (1, 2):
        add(f"branch {'xyz'[k]} gives the same pendulum law as branch x",
            pd.branches[k].rdd_pa_cancelled - pd.law)
    for k, ax in enumerate("xyz"):
        add(f"S1{ax}^-1 S2{ax} = -S^2(r_da)/r_da^2", pd.branches[k].S1_inv_S2 + S(pd.r_da) ** 2 / sq(pd.r_da))
    add("(26) vector form = (27) matrix form for the derived law (general d, l)",
        pd.law - (pd.rdd_pd + (S(pd.r_da) * S(pd.r_da) / sq(pd.r_da))
                  * (pd.a_op - S(pd.r_pa) * pd.domega - pd.g + S(pd.omega) ** 2 * pd.r_pa
                     + 2 * S(pd.omega) * pd.rd_pa + pd.rdd_pd)
                  - (sq(pd.rd_da) - pd.dl**2 - pd.l * pd.ddl) / sq(pd.r_da) * pd.r_da))
    M, f, pend = ctx.structured["inertial"]
    add("paper-grouped blocks (derivation.blocks) = derived mass matrix of (1)", M - s.mass_matrix,
        symbolic=False)
    add("paper-grouped blocks (derivation.blocks) = derived forcing of (1)", f - s.forcing, symbolic=False)
    for i, ((A, b), (A_d, b_d)) in enumerate(zip(pend, s.coupling)):
        add(f"paper-grouped pendulum {i + 1} coupling = derived", sp.Matrix.hstack(A - A_d, b - b_d),
            symbolic=False)
    for frame in ("inertial", "body"):
        (M1, f1, p1), (M0, f0, p0) = ctx.rank_one[frame], ctx.structured[frame]
        ref = "derived" if frame == "inertial" else "paper-grouped, body axes"
        if frame == "inertial":
            M0, f0, p0 = s.mass_matrix, s.forcing, s.coupling
        add(f"rank-one shares (derivation.blocks.rank_one) = {ref} mass matrix of ({1 if frame == 'inertial' else 2})",
            M1 - M0, symbolic=False)
        add(f"rank-one shares (derivation.blocks.rank_one) = {ref} forcing of ({1 if frame == 'inertial' else 2})",
            f1 - f0, symbolic=False)
        for i, ((A, b), (A_d, b_d)) in enumerate(zip(p1, p0)):
            add(f"rank-one pendulum {i + 1} coupling = {ref}", sp.Matrix.hstack(A - A_d, b - b_d), symbolic=False)
    add("reduced mass matrix of (1) is symmetric", s.mass_matrix - s.mass_matrix.T, symbolic=False)
    add("reduced mass matrix of (1) = T^T diag(m_e I, J_com) T + sum m_a B_i^T n_i n_i^T B_i, "
        "hence positive definite for m_e > 0, J_com > 0",
        s.mass_matrix - _mass_matrix_decomposition(s), symbolic=False)
    # frame covariance behind system (2): C^T rows(C rho) = rows(rho) for a rational rotation
    say(f"check: {COVARIANCE_CHECK}")
    out.append(_covariance_check(ctx))
    add("(2) row 5 corrected: C^T-derivative of e'_j equals -S(omega') e'_j",
        ctx.attitude_body + S(s.omega) * ctx.e_b_j)
    if newton_euler is None:
        out.extend(newton_euler_checks(progress=progress))
    else:
        for n in NEWTON_EULER_NS:
            for label in _newton_euler_labels(n):  # announced as it is awaited: no silent stretch
                say(label)
            out.extend(next(newton_euler))
    return out


CROSSCHECK_TOL = 1e-12


NEWTON_EULER_NS = (1, 2, 3)


def newton_euler_checks(ns=NEWTON_EULER_NS, cases: int = 3,
                        progress: Callable[[str], None] | None = None) -> list[Check]:
    """The independent cross-check of :mod:`derivation.crosscheck`, as consistency checks."""
    out = []
    for n in ns:
        if progress:
            for label in _newton_euler_labels(n):
                progress(label)
        out.extend(newton_euler_check(n, cases))
    return out


def _newton_euler_labels(n: int) -> list[str]:
    """The progress labels of :func:`newton_euler_check`'s two checks (computed together), one per
    check: the progress counts them as the summary does."""
    return [f"check: system {label} = Newton-Euler with rod multipliers, N = {n}" for label in ("(1)", "(2)")]


def newton_euler_check(n: int, cases: int = 3) -> list[Check]:
    """Systems (1) and (2) for ``n`` generic pendulums against :mod:`derivation.crosscheck`'s
    Newton-Euler model at ``cases`` random states (moving suspension, variable length)."""
    import numpy as np

    from . import crosscheck as X

    rng = np.random.default_rng(2009 + n)
    worst = {"inertial": 0.0, "body": 0.0}
    for _ in range(cases):
        c = X.random_case(n, rng)
        a, dw, rel = X.newton_euler(c)
        ref = np.r_[a, dw, rel.ravel()]
        got = X.derived_inertial(c)
        worst["inertial"] = max(worst["inertial"], X.relative_error(np.r_[got[0], got[1], got[2].ravel()], ref))
        got = X.derived_body(c, X.random_rotation(rng))
        worst["body"] = max(worst["body"], X.relative_error(np.r_[got[0], got[1], got[2].ravel()], ref))
    return [Check(f"system {label} = Newton-Euler with rod multipliers, N = {n}", worst[frame] < CROSSCHECK_TOL,
                  f"relative difference below {CROSSCHECK_TOL:.0e} at {cases} random states "
                  f"(moving suspension, variable length)",
                  measured=f"max relative difference {worst[frame]:.1e}")
            for frame, label in (("inertial", "(1)"), ("body", "(2)"))]


def _mass_matrix_decomposition(s: CoupledSystem) -> sp.Matrix:
    """The mass matrix rebuilt as a sum of manifestly positive (semi)definite terms.

    The body: T^T diag(m_e I, J_com) T with T = [[I, -S(r_pe)], [0, I]] and J_com = J_e +
    m_e S(r_pe)^2 its inertia about its own centre of mass. Each bob: its mass times the
    projector onto its rod, n n^T = r_da r_da^T / r_da^2, seen through B_i = [I, -S(r_pa_i)].
    """
    Tm = sp.Matrix(sp.BlockMatrix([[I3, -S(s.r_pe)], [sp.zeros(3), I3]]))
    J_com = s.J_e + s.m_e * S(s.r_pe) ** 2
    D = sp.Matrix(sp.BlockMatrix([[s.m_e * I3, sp.zeros(3)], [sp.zeros(3), J_com]]))
    out = Tm.T * D * Tm
    for p in s.p:
        B = sp.Matrix.hstack(I3, -S(p.r_pa))
        nn = p.r_da * p.r_da.T / sq(p.r_da)
        out = out + p.m * B.T * nn * B
    return out


def _covariance_check(ctx: Context) -> Check:
    """Rotate every vector input of (1) by an exact rational C and compare C^T rows(C x) with rows(x)."""
    s = ctx.sys
    rng = random.Random("covariance")
    rows = sp.Matrix.vstack(s.rows, *s.pendulum_rows)
    syms = sorted(rows.free_symbols, key=str)
    vectors = []
    seen = set()
    for x in syms:
        base = str(x)[:-2] if str(x)[-2:] in ("_x", "_y", "_z") else None
        if base and base not in seen and base != "J_e":
            seen.add(base)
            vectors.append(base)
    for trial in range(2):
        q = [sp.Rational(rng.randint(-9, 9), rng.randint(1, 5)) for _ in range(4)]
        if all(v == 0 for v in q):
            q[0] = 1
        C = rational_rotation(sp.Matrix(q))
        pt = {k: sp.Rational(rng.randint(-29, 29), rng.randint(1, 13)) for k in syms}
        rot = dict(pt)
        for base in vectors:
            v = sp.Matrix([pt[sp.Symbol(f"{base}_{k}", real=True)] for k in "xyz"])
            w = C * v
            for k, ax in enumerate("xyz"):
                rot[sp.Symbol(f"{base}_{ax}", real=True)] = w[k]
        J = s.J_e.xreplace(pt)
        Jr = C * J * C.T
        for i in range(3):
            for j in range(3):
                rot[s.J_e[i, j]] = Jr[i, j]
        body = rows.xreplace(pt)
        inert = rows.xreplace(rot)
        blocks_ = [inert[3 * k: 3 * k + 3, 0] for k in range(rows.shape[0] // 3)]
        back = sp.Matrix.vstack(*[C.T * b for b in blocks_])
        if back != body:
            return Check(COVARIANCE_CHECK, False,
                         f"fails at trial {trial}")
    return Check(COVARIANCE_CHECK, True,
                 "exact at 2 random rational rotations and points")


# =============================================================================================
# Running everything
# =============================================================================================


@dataclass
class Result:
    verdicts: list[Verdict]
    checks: list[Check]

    @property
    def ok(self) -> bool:
        return all(c.holds for c in self.checks)


def run(progress: Callable[[str], None] | None = None, n_pendulums: int = 2,
        ctx: Context | None = None) -> Result:
    """Compare every printed formula with the derivation and run the consistency checks.

    System rows are compared for ``n_pendulums`` generic pendulums, so the printed sums over i are
    written out and cross terms between pendulums would show.
    """
    with _beside(newton_euler_check, NEWTON_EULER_NS) as newton_euler:
        ctx = ctx or Context(n_pendulums)
        verdicts = []
        for e in P.ENTRIES:
            if progress:
                progress(e.label)
            verdicts.append(check_one(ctx, e))
        checks = consistency_checks(ctx, progress, newton_euler)
    return Result(verdicts, checks)


@contextmanager
def _beside(fn: Callable, args: tuple):
    """``fn(a)`` for each of ``args`` in a second process while the block runs, where the machine
    has a second core; yields the iterator of the results in order (computed here, as they are
    asked for, on one core). The Newton-Euler cross-check builds systems (1) and (2) for N = 1, 2, 3
    apart from the context (29 of the 78 s of ``sloshgen verify``); the same checks either way, so
    the report does not change. A spawned interpreter, not a fork: nothing of this process
    (threads, sympy's caches) is copied."""
    if (os.cpu_count() or 1) < 2:
        yield map(fn, args)
        return
    pool = multiprocessing.get_context("spawn").Pool(1)
    try:
        yield pool.imap(fn, args)
        pool.close()
        pool.join()
    finally:
        pool.terminate()  # an interrupt or an error: the second process goes with this one
