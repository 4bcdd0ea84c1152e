"""Every displayed formula of the paper, transcribed once, faithfully, as data.

Each entry is keyed by its equation label and written in the symbols of the derivation's steps
(``ctx`` is a :class:`derivation.verify.Context`). The transcription copies what is printed,
including what looks wrong: a missing operator stays missing, a sign stays as printed, a vector
added to a scalar is written as such (and sympy refuses it, see :func:`attempt`). Operators the
paper prints (d/dt of a product, say) are evaluated with the same kinematic rules the derivation
uses, since they are the paper's own definitions (Sec. 1), not its results.

Where the printed symbol stands for a defined quantity (M, r_pc, J_p, F_p, T_p of (1); M_d, r_pd,
J_p^(d) of Sec. 2.1), the entry's ``reading`` says how it is read; the verifier applies readings
and ``assume`` specialisations (the paper's own: fixed suspension, constant length) to both sides
before comparing. Nothing here says what the right answer is.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

import sympy as sp

from .algebra import I3, S, dot, freeze, sq


@dataclass(frozen=True)
class Malformed:
    """A printed expression that cannot be formed (e.g. a vector added to a scalar)."""

    reason: str


def attempt(build: Callable[[], object]) -> object:
    """Build a printed expression; an ill-formed one becomes :class:`Malformed` with sympy's reason."""
    try:
        return build()
    except (TypeError, ValueError, sp.ShapeError) as exc:  # sympy's refusal is the finding
        return Malformed(_in_words(exc))


def _in_words(exc: Exception) -> str:
    """sympy's refusal as a reader of the paper would say it: a scalar added to a vector, or shapes
    that do not match; another refusal as sympy words it."""
    text = str(exc)
    op = re.match(r"unsupported operand type\(s\) for ([+-]): '(\w+)' and '(\w+)'", text)
    if op:
        kinds = ["vector or matrix" if "Matrix" in t else "scalar" for t in op.group(2, 3)]
        if kinds[0] != kinds[1]:
            if op.group(1) == "+":
                return "a scalar added to a vector or matrix"
            return f"a {kinds[1]} subtracted from a {kinds[0]}"
    if isinstance(exc, sp.ShapeError):
        return f"the shapes do not match ({text})"
    return f"{type(exc).__name__}: {text}"


@dataclass(frozen=True)
class Eq:
    """A printed equation lhs = rhs (vectors or scalars)."""

    lhs: object
    rhs: object


@dataclass(frozen=True)
class Chain:
    """A printed chain of equalities m_0 = m_1 = ...; each member is compared on its own."""

    members: tuple


@dataclass(frozen=True)
class Printed:
    label: str
    section: str
    what: str
    latex: str
    build: Callable | None  # ctx -> Eq | Chain | expression; None: nothing to compare
    assume: tuple = ()  # names of Context specialisations applied to both sides
    reading: str = ""  # how printed symbols are read, shown with the verdict
    why_not: str = ""  # for build=None: why the formula is not comparable
    holds_if: tuple = ()  # further specialisations to retry an erratum under, reported in the note


ENTRIES: list[Printed] = []


def entry(label, section, what, latex, assume=(), reading="", why_not="", holds_if=()):
    def deco(fn):
        ENTRIES.append(Printed(label, section, what, latex, fn, tuple(assume), reading, why_not,
                               tuple(holds_if)))
        return fn

    return deco


def not_comparable(label, section, what, latex, why):
    ENTRIES.append(Printed(label, section, what, latex, None, why_not=why))


# =============================================================================================
# Sec. 1: the skew matrix S and the derivative relation
# =============================================================================================


@entry("S(r)", "notation", "skew matrix of the cross product, applied to r2",
       r"S(r_1) = \begin{pmatrix} 0 & -z_1 & y_1 \\ z_1 & 0 & -x_1 \\ -y_1 & x_1 & 0 \end{pmatrix}")
def _(ctx):
    x, y, z = ctx.r1
    return sp.Matrix([[0, -z, y], [z, 0, -x], [-y, x, 0]]) * ctx.r2


@entry("S chain", "notation", "r1 x (r2 x (r3 x r4)) as a product of S matrices",
       r"r_1 \times (r_2 \times \dots (r_{n-1} \times r_n)) = S(r_1) S(r_2) \dots S(r_{n-1}) r_n")
def _(ctx):
    return Chain((S(ctx.r1) * S(ctx.r2) * ctx.r3, S(ctx.r1) * S(ctx.r2) * S(ctx.r3) * ctx.r4))


@entry("S^2(r)", "notation", "the square of S written out",
       r"S^2(r_1) = \begin{pmatrix} -y_1^2 - z_1^2 & x_1 y_1 & z_1 x_1 \\ x_1 y_1 & -x_1^2 - z_1^2 & "
       r"z_1 y_1 \\ z_1 x_1 & z_1 y_1 & -x_1^2 - y_1^2 \end{pmatrix}")
def _(ctx):
    x, y, z = ctx.r1
    return sp.Matrix([[-y**2 - z**2, x * y, z * x], [x * y, -x**2 - z**2, z * y],
                      [z * x, z * y, -x**2 - y**2]])


not_comparable("dr/dt", "notation", "absolute and relative derivative",
               r"\frac{dr}{dt} = \dot r + \omega \times r = \dot r + S(\omega) r",
               "definition of the relative derivative; every later step uses it as a rule")


# =============================================================================================
# Systems (1) and (2)
# =============================================================================================

_R1 = ("F_p, T_p: all applied forces on body and bobs (external, reactive R and T^(R), bob "
       "gravity) and their moment about p, as grouped in (20); M, r_pc, J_p: the body with the "
       "pendulums frozen; g(r_oa) at bob i")


def _sys1(ctx):
    """Printed symbols of (1) and their sums over the pendulums of ctx.sys."""
    s = ctx.sys
    return s, ctx.p_M, ctx.p_rpc, ctx.p_J, ctx.p_F, ctx.p_T, s.omega, s.a_op, s.domega


def _Q(p):
    return S(p.r_da) ** 2 / sq(p.r_da)


def _printed_translation(ctx):
    """The blocks and right-hand side printed in the first row of (1): A a - B dw = rhs.

    (2) prints the same terms in body-axes symbols, plus a transport term.
    """
    s, M, rpc, J, F, T, w, a, dw = _sys1(ctx)
    P = s.p
    A = M * I3 + sum((p.m * _Q(p) for p in P), sp.zeros(3))
    B = M * S(rpc) - sum((p.m * _Q(p) * S(p.r_pa) for p in P), sp.zeros(3))
    rhs = F + sum((p.m * _Q(p) * p.g for p in P), sp.zeros(3, 1)) - M * S(w) ** 2 * rpc \
        - sum((p.m * _Q(p) * S(w) ** 2 * p.r_pa for p in P), sp.zeros(3, 1)) \
        - sum((2 * p.m * (_Q(p) + I3) * S(w) * p.rd_pa for p in P), sp.zeros(3, 1)) \
        + sum((p.m * sq(p.rd_da) / sq(p.r_da) * p.r_da for p in P), sp.zeros(3, 1))
    return A, B, rhs


def _printed_rotation(ctx):
    """The blocks and right-hand side printed in the second row of (1): C a + D dw = rhs."""
    s, M, rpc, J, F, T, w, a, dw = _sys1(ctx)
    P = s.p
    C = M * S(rpc) + sum((p.m * S(p.r_pa) * _Q(p) for p in P), sp.zeros(3))
    D = J - sum((p.m * S(p.r_pa) * _Q(p) * S(p.r_pa) for p in P), sp.zeros(3))
    rhs = T + sum((p.m * S(p.r_pa) * _Q(p) * p.g for p in P), sp.zeros(3, 1)) - S(w) * (J * w) \
        - sum((p.m * S(p.r_pa) * _Q(p) * S(w) ** 2 * p.r_pa for p in P), sp.zeros(3, 1)) \
        - sum((2 * p.m * S(p.r_pa) * (_Q(p) + I3) * S(w) * p.rd_pa for p in P), sp.zeros(3, 1)) \
        + sum((p.m * sq(p.rd_da) / sq(p.r_da) * S(p.r_pa) * p.r_da for p in P), sp.zeros(3, 1))
    return C, D, rhs


@entry("(1) row 1", "systems", "translation of the pole p, inertial axes",
       r"[MI_3 + \sum_i m_{a_i} r_{d_i a_i}^{-2} S^2(r_{d_i a_i})] \frac{d^2 r_{op}}{dt^2} - [MS(r_{pc}) - "
       r"\sum_i m_{a_i} r_{d_i a_i}^{-2} S^2(r_{d_i a_i}) S(r_{pa_i})] \frac{d\omega}{dt} = F_p + \sum_i "
       r"m_{a_i} r_{d_i a_i}^{-2} S^2(r_{d_i a_i}) g(r_{oa}) - MS^2(\omega) r_{pc} - \sum_i m_{a_i} "
       r"r_{d_i a_i}^{-2} S^2(r_{d_i a_i}) S^2(\omega) r_{pa_i} - \sum_i 2m_{a_i} (r_{d_i a_i}^{-2} "
       r"S^2(r_{d_i a_i}) + I_3) S(\omega) \dot{r}_{pa_i} + \sum_i m_{a_i} r_{d_i a_i}^{-2} "
       r"\dot{r}_{d_i a_i}^2 r_{d_i a_i}",
       assume=("fixed suspension", "constant length"), reading=_R1)
def _(ctx):
    A, B, rhs = _printed_translation(ctx)
    return Eq(A * ctx.sys.a_op - B * ctx.sys.domega, rhs)


@entry("(1) row 2", "systems", "rotation about p, inertial axes",
       r"[MS(r_{pc}) + \sum_i m_{a_i} r_{d_i a_i}^{-2} S(r_{pa_i}) S^2(r_{d_i a_i})] \frac{d^2 r_{op}}{dt^2} "
       r"+ [J_p - \sum_i m_{a_i} r_{d_i a_i}^{-2} S(r_{pa_i}) S^2(r_{d_i a_i}) S(r_{pa_i})] \frac{d\omega}"
       r"{dt} = T_p + \sum_i m_{a_i} r_{d_i a_i}^{-2} S(r_{pa_i}) S^2(r_{d_i a_i}) g(r_{oa}) - \omega "
       r"\times (J_p \omega) - \sum_i m_{a_i} r_{d_i a_i}^{-2} S(r_{pa_i}) S^2(r_{d_i a_i}) S^2(\omega) "
       r"r_{pa_i} - \sum_i 2m_{a_i} S(r_{pa_i}) (r_{d_i a_i}^{-2} S^2(r_{d_i a_i}) + I_3) S(\omega) "
       r"\dot{r}_{pa_i} + \sum_i m_{a_i} r_{d_i a_i}^{-2} \dot{r}_{d_i a_i}^2 S(r_{pa_i}) r_{d_i a_i}",
       assume=("fixed suspension", "constant length"), reading=_R1)
def _(ctx):
    C, D, rhs = _printed_rotation(ctx)
    return Eq(C * ctx.sys.a_op + D * ctx.sys.domega, rhs)


@entry("(1) row 3", "systems", "relative acceleration of pendulum i, inertial axes",
       r"\ddot{r}_{pa_i} = r_{da}^{-2} S^2(r_{d_i a_i}) \frac{d^2 r_{op}}{dt^2} + r_{da}^{-2} "
       r"S^2(r_{d_i a_i}) S(r_{pa_i}) \frac{d\omega}{dt} - r_{da}^{-2} S^2(r_{d_i a_i}) g(r_{oa}) + "
       r"r_{da}^{-2} S^2(r_{d_i a_i}) S^2(\omega) r_{pa_i} + 2r_{da}^{-2} S^2(r_{d_i a_i}) S(\omega) "
       r"\dot{r}_{pa_i} - r_{da}^{-2} r_{d_i a_i} \dot{r}_{pa_i}^2",
       assume=("fixed suspension", "constant length"), reading="pendulum 1 of ctx.sys")
def _(ctx):
    s = ctx.sys
    p, w, a, dw = s.p[0], s.omega, s.a_op, s.domega
    Q = _Q(p)
    rhs = Q * a + Q * S(p.r_pa) * dw - Q * p.g + Q * S(w) ** 2 * p.r_pa + 2 * Q * S(w) * p.rd_pa \
        - p.r_da * sq(p.rd_pa) / sq(p.r_da)
    return Eq(p.rdd_pa, rhs)


@entry("(1) row 4", "systems", "attitude kinematics, direction cosines",
       r"\frac{de_j}{dt} = S(\omega) e_j")
def _(ctx):
    return Eq(ctx.de_j, S(ctx.sys.omega) * ctx.e_j)


_R2 = (_R1 + "; all vectors in body components; in rows 2-4 the printed \\ddot\\rho_{op} is read "
       "as \\dot v'_{op} and \\dot\\rho_{op} as v'_{op}, the inertial velocity of p in body axes, "
       "the only reading under which the transport terms are meaningful")


@entry("(2) row 1", "systems", "position kinematics of p in body axes",
       r"\dot{\rho}_{op} = \dot{\rho}_{op} - S(\omega')\rho_{op}")
def _(ctx):
    return Eq(ctx.rhod_op, ctx.rhod_op - S(ctx.sys.omega) * ctx.rho_op)


def _sys2_reading(ctx):
    return {**dict(zip(ctx.rhodd_op, ctx.dv_b)), **dict(zip(ctx.rhod_op, ctx.v_b))}


@entry("(2) row 2", "systems", "translation of the pole p, body axes",
       r"[MI_3 + \sum_i m_{a_i} \rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i})] \ddot{\rho}_{op} - [MS(\rho_{pc}) - "
       r"\sum_i m_{a_i} \rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i}) S(\rho_{pa_i})] \dot{\omega}' = F_p + "
       r"\sum_i m_{a_i} \rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i}) g(\rho_{oa}) - MS^2(\omega') \rho_{pc} - "
       r"\sum_i m_{a_i} \rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i}) S^2(\omega') \rho_{pa_i} - \sum_i "
       r"2m_{a_i} (\rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i}) + I_3) S(\omega') \dot{\rho}_{pa_i} + \sum_i "
       r"m_{a_i} \rho_{d_i a_i}^{-2} \dot{\rho}_{d_i a_i}^2 \rho_{d_i a_i} - [MI_3 + \sum_i m_{a_i} "
       r"\rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i})] S(\omega') \dot{\rho}_{op}",
       assume=("fixed suspension", "constant length", "body-axes reading"), reading=_R2)
def _(ctx):
    A, B, rhs = _printed_translation(ctx)
    w = ctx.sys.omega
    return Eq(A * ctx.rhodd_op - B * ctx.sys.domega, rhs - A * S(w) * ctx.rhod_op)


@entry("(2) row 3", "systems", "rotation about p, body axes",
       r"[MS(\rho_{pc}) + \sum_i m_{a_i} \rho_{d_i a_i}^{-2} S(\rho_{pa_i}) S^2(\rho_{d_i a_i})] "
       r"\ddot{\rho}_{op} + [J_p - \sum_i m_{a_i} \rho_{d_i a_i}^{-2} S(\rho_{pa_i}) S^2(\rho_{d_i a_i}) "
       r"S(\rho_{pa_i})] \dot{\omega}' = T_p + \sum_i m_{a_i} \rho_{d_i a_i}^{-2} S(\rho_{pa_i}) "
       r"S^2(\rho_{d_i a_i}) g(\rho_{oa}) - \omega' \times (J_p \omega') - \sum_i m_{a_i} \rho_{d_i "
       r"a_i}^{-2} S(\rho_{pa_i}) S^2(\rho_{d_i a_i}) S^2(\omega') \rho_{pa_i} - \sum_i 2m_{a_i} "
       r"S(\rho_{pa_i}) (\rho_{d_i a_i}^{-2} S^2(\rho_{d_i a_i}) + I_3) S(\omega') \dot{\rho}_{pa_i} + "
       r"\sum_i m_{a_i} \rho_{d_i a_i}^{-2} \dot{\rho}_{d_i a_i}^2 S(\rho_{pa_i}) \rho_{d_i a_i} - "
       r"[MS(\rho_{pc}) + \sum_i m_{a_i} \rho_{d_i a_i}^{-2} S(\rho_{pa_i}) S^2(\rho_{d_i a_i})] "
       r"S(\omega') \dot{\rho}_{op}",
       assume=("fixed suspension", "constant length", "body-axes reading"), reading=_R2)
def _(ctx):
    C, D, rhs = _printed_rotation(ctx)
    w = ctx.sys.omega
    return Eq(C * ctx.rhodd_op + D * ctx.sys.domega, rhs - C * S(w) * ctx.rhod_op)


@entry("(2) row 4", "systems", "relative acceleration of pendulum i, body axes",
       r"\dot{\rho}_{pa_i} = \rho_{da}^{-2} S^2(\rho_{d_i a_i}) \ddot{\rho}_{op} + \rho_{da}^{-2} "
       r"S^2(\rho_{d_i a_i}) S(\rho_{pa_i}) \frac{d\omega'}{dt} - \rho_{da}^{-2} S^2(\rho_{d_i a_i}) "
       r"g(\rho_{oa}) + \rho_{da}^{-2} S^2(\rho_{d_i a_i}) S^2(\omega') \rho_{pa_i} + \rho_{da}^{-2} "
       r"S^2(\rho_{d_i a_i}) S(\omega') (2\dot{\rho}_{pa_i} + v_{op}) - \rho_{da}^{-2} \rho_{d_i a_i} "
       r"\dot{\rho}_{pa_i}^2",
       assume=("fixed suspension", "constant length", "body-axes reading"),
       reading=_R2 + "; v_op read as v'_op")
def _(ctx):
    s = ctx.sys
    p, w, dw = s.p[0], s.omega, s.domega
    Q = _Q(p)
    rhs = Q * ctx.rhodd_op + Q * S(p.r_pa) * dw - Q * p.g + Q * S(w) ** 2 * p.r_pa \
        + Q * S(w) * (2 * p.rd_pa + ctx.v_b) - p.r_da * sq(p.rd_pa) / sq(p.r_da)
    return Eq(p.rd_pa, rhs)


@entry("(2) row 5", "systems", "attitude kinematics, inertial axes seen from the body",
       r"\dot{e}'_j = -S(\omega) e'_j",
       reading="omega is the angular velocity in inertial axes, as in the list of notation")
def _(ctx):
    return Eq(ctx.de_b_j, -S(ctx.C * ctx.sys.omega) * ctx.e_b_j)


# =============================================================================================
# Sec. 2.1: the rigid body of variable mass, (3)-(13)
# =============================================================================================

not_comparable("Meshchersky", "meshchersky", "Meshchersky's equation for one point",
               r"\frac{d(m_i v_i)}{dt} = F_i^{(e)} + F_i^{(i)} + \frac{dm_i}{dt} u_i",
               "the postulate the derivation starts from")


def _rb(ctx):
    return ctx.rb


@entry("(3)", "meshchersky", "force balance summed over the points",
       r"\sum_{i=1}^n \frac{d(m_i v_i)}{dt} = \sum_{i=1}^n F_i^{(e)} + \sum_{i=1}^n F_i^{(i)} + "
       r"\sum_{i=1}^n \frac{dm_i}{dt} u_i")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: b.ddt(b.m[i] * b.v(i)))),
              freeze(b.sum(lambda i: b.F[i] + b.F_int(i) + b.dm[i] * b.u(i))))


@entry("(4)", "meshchersky", "moment balance about p summed over the points",
       r"\sum_{i=1}^n r_{pi} \times \frac{d(m_i v_i)}{dt} = \sum_{i=1}^n r_{pi} \times F_i^{(e)} + "
       r"\sum_{i=1}^n r_{pi} \times F_i^{(i)} + \sum_{i=1}^n r_{pi} \times \frac{dm_i}{dt} u_i")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: S(b.r[i]) * b.ddt(b.m[i] * b.v(i)))),
              freeze(b.sum(lambda i: S(b.r[i]) * (b.F[i] + b.F_int(i) + b.dm[i] * b.u(i)))))


@entry("(5)", "meshchersky", "internal forces sum to zero", r"\sum_{i=1}^n F_i^{(i)} = 0")
def _(ctx):
    return sp.zeros(3, 1)


@entry("(6)", "meshchersky", "moments of internal forces sum to zero",
       r"\sum_{i=1}^n r_{pi} \times F_i^{(i)} = 0")
def _(ctx):
    return sp.zeros(3, 1)


@entry("after (6) line 1", "meshchersky", "(3) with u_i substituted",
       r"\sum_{i=1}^n \frac{d(m_i(v_{op} + \omega \times r_{pi}))}{dt} = \sum_{i=1}^n F_i^{(e)} + "
       r"\sum_{i=1}^n \frac{dm_i}{dt} (v_{op} + \omega \times r_{pi} + \Delta u_i)")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: b.ddt(b.m[i] * (b.v_op + S(b.omega) * b.r[i])))),
              freeze(b.sum(lambda i: b.F[i] + b.dm[i] * (b.v_op + S(b.omega) * b.r[i] + b.du[i]))))


@entry("after (6) line 2", "meshchersky", "product rule applied",
       r"\sum_{i=1}^n \frac{dm_i}{dt} (v_{op} + \omega \times r_{pi}) + \sum_{i=1}^n m_i \frac{d(v_{op} "
       r"+ \omega \times r_{pi})}{dt} = \sum_{i=1}^n F_i^{(e)} + \sum_{i=1}^n \frac{dm_i}{dt} (v_{op} + "
       r"\omega \times r_{pi}) + \sum_{i=1}^n \frac{dm_i}{dt} \Delta u_i")
def _(ctx):
    b = _rb(ctx)
    vi = lambda i: b.v_op + S(b.omega) * b.r[i]  # noqa: E731
    return Eq(freeze(b.sum(lambda i: b.dm[i] * vi(i) + b.m[i] * b.ddt(vi(i)))),
              freeze(b.sum(lambda i: b.F[i] + b.dm[i] * vi(i) + b.dm[i] * b.du[i])))


@entry("after (6) line 3", "meshchersky", "mass-rate terms cancelled",
       r"\sum_{i=1}^n m_i \frac{d(v_{op} + \omega \times r_{pi})}{dt} = \sum_{i=1}^n F_i^{(e)} + "
       r"\sum_{i=1}^n \frac{dm_i}{dt} \Delta u_i")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: b.m[i] * b.ddt(b.v_op + S(b.omega) * b.r[i]))),
              freeze(b.sum(lambda i: b.F[i] + b.dm[i] * b.du[i])))


@entry("(7)", "meshchersky", "force balance of the rigid body of variable mass, per point",
       r"\sum_{i=1}^n m_i \frac{dv_{op}}{dt} + \sum_{i=1}^n m_i \frac{\omega}{dt} \times r_{pi} = "
       r"\sum_{i=1}^n F_i^{(e)} + \sum_{i=1}^n \frac{dm_i}{dt} \Delta u_i - \sum_{i=1}^n m_i \omega "
       r"\times (\omega \times r_{pi})")
def _(ctx):
    b = _rb(ctx)
    dt = sp.Symbol("dt", positive=True)  # printed "\omega/dt": the d of d\omega is missing
    return Eq(freeze(b.sum(lambda i: b.m[i] * b.a_op + b.m[i] * S(b.omega / dt) * b.r[i])),
              freeze(b.sum(lambda i: b.F[i] + b.dm[i] * b.du[i]
                           - b.m[i] * S(b.omega) * S(b.omega) * b.r[i])))


not_comparable("(8)", "meshchersky", "definitions of F^(e) and the reactive force R",
               r"F^{(e)} = \sum_{i=1}^n F_i^{(e)}, \quad R = \sum_{i=1}^n \frac{dm_i}{dt} \Delta u_i",
               "definitions; used as the reading of (9), (13)")

_RMD = ("M_d = sum m_i, M_d r_pd = sum m_i r_pi, J_p^(d) = -sum m_i S^2(r_pi) (d: the body's centre "
        "of mass in Sec. 2.1), F^(e), R, T_p^(e), T_p^(R) as defined in (8), (11)")


@entry("(9)", "meshchersky", "translation of p for the body of variable mass",
       r"M_d \frac{d^2 r_{op}}{dt^2} + \frac{d\omega}{dt} \times M_d r_{pd} = F^{(e)} + R - \omega "
       r"\times (\omega \times M_d r_{pd})", reading=_RMD)
def _(ctx):
    b, g = _rb(ctx), ctx.rb_agg
    return Eq(g["M_d"] * b.a_op + S(b.domega) * g["M_d"] * g["r_pd"],
              g["F"] + g["R"] - S(g["omega"]) * S(g["omega"]) * g["M_d"] * g["r_pd"])


@entry("(10) line 1", "meshchersky", "(4) with u_i substituted",
       r"\sum r_{pi} \times \frac{d(m_i(v_{op} + \omega \times r_{pi}))}{dt} = \sum r_{pi} \times "
       r"F_i^{(e)} + \sum r_{pi} \times \frac{dm_i}{dt} (v_{op} + \omega \times r_{pi} + \Delta u_i)")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: S(b.r[i]) * b.ddt(b.m[i] * (b.v_op + S(b.omega) * b.r[i])))),
              freeze(b.sum(lambda i: S(b.r[i]) * (b.F[i] + b.dm[i] * (b.v_op + S(b.omega) * b.r[i]
                                                                          + b.du[i])))))


@entry("(10) line 2", "meshchersky", "product rule applied",
       r"\sum r_{pi} \times \frac{dm_i}{dt} (v_{op} + \omega \times r_{pi}) + \sum r_{pi} \times m_i "
       r"\frac{d(v_{op} + \omega \times r_{pi})}{dt} = \sum r_{pi} \times F_i^{(e)} + \sum r_{pi} "
       r"\times \frac{dm_i}{dt} (v_{op} + \omega \times r_{pi}) + \sum r_{pi} \times \frac{dm_i}{dt} "
       r"\Delta u_i")
def _(ctx):
    b = _rb(ctx)
    vi = lambda i: b.v_op + S(b.omega) * b.r[i]  # noqa: E731
    return Eq(freeze(b.sum(lambda i: S(b.r[i]) * (b.dm[i] * vi(i) + b.m[i] * b.ddt(vi(i))))),
              freeze(b.sum(lambda i: S(b.r[i]) * (b.F[i] + b.dm[i] * vi(i) + b.dm[i] * b.du[i]))))


@entry("(10) line 3", "meshchersky", "mass-rate terms cancelled",
       r"\sum r_{pi} \times m_i \frac{d(v_{op} + \omega \times r_{pi})}{dt} = \sum r_{pi} \times "
       r"F_i^{(e)} + \sum r_{pi} \times \frac{dm_i}{dt} \Delta u_i")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: S(b.r[i]) * b.m[i] * b.ddt(b.v_op + S(b.omega) * b.r[i]))),
              freeze(b.sum(lambda i: S(b.r[i]) * (b.F[i] + b.dm[i] * b.du[i]))))


@entry("(10)", "meshchersky", "moment balance, per point",
       r"\sum r_{pi} \times m_i \frac{dv_{op}}{dt} + \sum m_i r_{pi} \times (\frac{d\omega}{dt} \times "
       r"r_{pi}) + \sum m_i r_{pi} \times (\omega \times (\omega \times r_{pi})) = \sum r_{pi} \times "
       r"F_i^{(e)} + \sum r_{pi} \times \frac{dm_i}{dt} \Delta u_i")
def _(ctx):
    b = _rb(ctx)
    return Eq(freeze(b.sum(lambda i: S(b.r[i]) * b.m[i] * b.a_op
                           + b.m[i] * S(b.r[i]) * S(b.domega) * b.r[i]
                           + b.m[i] * S(b.r[i]) * S(b.omega) * S(b.omega) * b.r[i])),
              freeze(b.sum(lambda i: S(b.r[i]) * (b.F[i] + b.dm[i] * b.du[i]))))


not_comparable("(11)", "meshchersky", "definitions of T_p^(e) and the reactive moment T_p^(R)",
               r"T_p^{(e)} = \sum r_{pi} \times F_i^{(e)}, \quad T_p^{(R)} = \sum r_{pi} \times "
               r"\frac{dm_i}{dt} \Delta u_i", "definitions; used as the reading of (12), (13)")


@entry("after (11)", "meshchersky", "moment balance in the aggregates",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} + \omega \times "
       r"(J_p^{(d)} \omega) = T_p^{(e)} + T_p^{(R)}", reading=_RMD)
def _(ctx):
    b, g = _rb(ctx), ctx.rb_agg
    return Eq(S(g["M_d"] * g["r_pd"]) * b.a_op + g["J"] * b.domega + S(g["omega"]) * (g["J"] * g["omega"]),
              g["T"] + g["T_R"])


@entry("(12)", "meshchersky", "rotation about p for the body of variable mass",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} = T_p^{(e)} + "
       r"T_p^{(R)} - \omega \times (J_p^{(d)} \omega)", reading=_RMD)
def _(ctx):
    b, g = _rb(ctx), ctx.rb_agg
    return Eq(S(g["M_d"] * g["r_pd"]) * b.a_op + g["J"] * b.domega,
              g["T"] + g["T_R"] - S(g["omega"]) * (g["J"] * g["omega"]))


@entry("(13) row 1", "meshchersky", "system (13), translation",
       r"M_d \frac{d^2 r_{op}}{dt^2} - M_d r_{pd} \times \frac{d\omega}{dt} = F^{(e)} + R - \omega "
       r"\times (\omega \times M_d r_{pd})", reading=_RMD)
def _(ctx):
    b, g = _rb(ctx), ctx.rb_agg
    return Eq(g["M_d"] * b.a_op - S(g["M_d"] * g["r_pd"]) * b.domega,
              g["F"] + g["R"] - S(g["omega"]) * S(g["omega"]) * g["M_d"] * g["r_pd"])


@entry("(13) row 2", "meshchersky", "system (13), rotation",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} = T_p^{(e)} + "
       r"T_p^{(R)} - \omega \times (J_p^{(d)} \omega)", reading=_RMD)
def _(ctx):
    b, g = _rb(ctx), ctx.rb_agg
    return Eq(S(g["M_d"] * g["r_pd"]) * b.a_op + g["J"] * b.domega,
              g["T"] + g["T_R"] - S(g["omega"]) * (g["J"] * g["omega"]))


# =============================================================================================
# Sec. 2.1: moving material points, (14)-(20)
# =============================================================================================

not_comparable("(14)", "bobs", "equation of a moving point with the body's reaction",
               r"m_{a_i} \frac{d^2 r_{oa_i}}{dt^2} = (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i}) + N_{a_i}",
               "the model of the bobs the derivation starts from")

_RB = ("M_d, r_pd, J_p^(d): the body's mass, centre of mass and inertia about p (here m_e, r_pe, "
       "J_e); b_i on the line of action of N_{a_i} through a_i")


not_comparable("(15) force", "bobs", "reaction of the bobs on the body", r"N = - \sum_{i=1}^n N_{a_i}",
               "Newton's third law, the definition of N")


@entry("(15)", "bobs", "moment of the reactions on the body about p",
       r"T_p^{(N)} = - \sum_{i=1}^n r_{pa_i} \times N_{a_i}", reading=_RB)
def _(ctx):
    bb = ctx.bb
    return freeze(-bb.sum(lambda b: S(b.r) * b.N))


def _body_lhs(bb, row):
    if row == 1:
        return bb.m_e * bb.a_op - S(bb.m_e * bb.r_pe) * bb.domega
    return S(bb.m_e * bb.r_pe) * bb.a_op + bb.J_e * bb.domega


def _body_rhs(bb, row):
    w = bb.omega
    if row == 1:
        return bb.F_e + bb.R - S(w) * S(w) * (bb.m_e * bb.r_pe)
    return bb.T_e + bb.T_R - S(w) * (bb.J_e * w)


@entry("(16) row 1", "bobs", "translation with the reactions of the bobs",
       r"M_d \frac{d^2 r_{op}}{dt^2} - M_d r_{pd} \times \frac{d\omega}{dt} = F^{(e)} + R - \omega "
       r"\times (\omega \times M_d r_{pd}) - \sum_{i=1}^n N_{a_i}", reading=_RB)
def _(ctx):
    bb = ctx.bb
    return Eq(freeze(_body_lhs(bb, 1)), freeze(_body_rhs(bb, 1) - bb.sum(lambda b: b.N)))


@entry("(16) row 2", "bobs", "rotation with the reactions of the bobs",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} = T_p^{(e)} + "
       r"T_p^{(R)} - \omega \times (J_p^{(d)} \omega) - \sum_{i=1}^n r_{pb_i} \times N_{a_i}",
       reading=_RB)
def _(ctx):
    bb = ctx.bb
    return Eq(freeze(_body_lhs(bb, 2)), freeze(_body_rhs(bb, 2) - bb.sum(lambda b: S(b.r_pb) * b.N)))


for _k in (16, 17, 18, 19, 20):
    not_comparable(f"({_k}) row 3", "bobs", "the bob equation, repeated",
                   r"m_{a_i} \frac{d^2 r_{oa_i}}{dt^2} = (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i}) + N_{a_i}",
                   "repeats (14), the model of the bobs")


@entry("(17) row 1", "bobs", "translation, N_{a_i} replaced from (14)",
       r"M_d \frac{d^2 r_{op}}{dt^2} - M_d r_{pd} \times \frac{d\omega}{dt} = F^{(e)} + R - \omega "
       r"\times (\omega \times M_d r_{pd}) - \sum_{i=1}^n (m_{a_i} \frac{d^2 r_{oa_i}}{dt^2} - "
       r"(F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i}))", reading=_RB)
def _(ctx):
    bb = ctx.bb
    return Eq(freeze(_body_lhs(bb, 1)),
              freeze(_body_rhs(bb, 1) - bb.sum(lambda b: b.m * bb.accel(b) - b.applied)))


@entry("(17) row 2", "bobs", "rotation, N_{a_i} replaced from (14)",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} = T_p^{(e)} + "
       r"T_p^{(R)} - \omega \times (J_p^{(d)} \omega) - \sum_{i=1}^n r_{pa_i} \times (m_{a_i} "
       r"\frac{d^2 r_{oa_i}}{dt^2} - (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i}))", reading=_RB)
def _(ctx):
    bb = ctx.bb
    return Eq(freeze(_body_lhs(bb, 2)),
              freeze(_body_rhs(bb, 2) - bb.sum(lambda b: S(b.r) * (b.m * bb.accel(b) - b.applied))))


@entry("(18) row 1", "bobs", "translation, r_oa = r_op + r_pa",
       r"M_d \frac{d^2 r_{op}}{dt^2} - M_d r_{pd} \times \frac{d\omega}{dt} = F^{(e)} + R - \omega "
       r"\times (\omega \times M_d r_{pd}) - \sum m_{a_i} \frac{d^2 (r_{op} + r_{pa_i})}{dt^2} + "
       r"\sum (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i})", reading=_RB)
def _(ctx):
    bb = ctx.bb
    acc = lambda b: bb.ddt(bb.ddt(bb.r_op + b.r))  # noqa: E731
    return Eq(freeze(_body_lhs(bb, 1)),
              freeze(_body_rhs(bb, 1) - bb.sum(lambda b: b.m * acc(b)) + bb.sum(lambda b: b.applied)))


@entry("(18) row 2", "bobs", "rotation, r_oa = r_op + r_pa",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} = T_p^{(e)} + "
       r"T_p^{(R)} - \omega \times (J_p^{(d)} \omega) - \sum r_{pb_i} \times m_{a_i} \frac{d^2 (r_{op} "
       r"+ r_{pa_i})}{dt^2} + \sum r_{pb_i} \times (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i})",
       reading=_RB)
def _(ctx):
    bb = ctx.bb
    acc = lambda b: bb.ddt(bb.ddt(bb.r_op + b.r))  # noqa: E731
    # b_i on the line of the reaction, whose value (14) gives: N = m a - (F + F^(i) + R)
    rpb = lambda b: b.r - b.s * (b.m * acc(b) - b.applied)  # noqa: E731
    return Eq(freeze(_body_lhs(bb, 2)),
              freeze(_body_rhs(bb, 2) - bb.sum(lambda b: S(rpb(b)) * b.m * acc(b))
                     + bb.sum(lambda b: S(rpb(b)) * b.applied)))


def _rel(bb, b, sign_domega=-1):
    """The printed expansion of d^2 r_pa/dt^2 in (19)."""
    w = bb.omega
    return (b.rdd + 2 * S(w) * b.rd + sign_domega * S(b.r) * bb.domega + S(w) * S(w) * b.r)


@entry("(19) row 1", "bobs", "translation, relative and transport accelerations of the bobs",
       r"M_d \frac{d^2 r_{op}}{dt^2} - M_d r_{pd} \times \frac{d\omega}{dt} = F^{(e)} + R - \omega "
       r"\times (\omega \times M_d r_{pd}) - \sum m_{a_i} \frac{d^2 r_{op}}{dt^2} - \sum m_{a_i} "
       r"(\ddot{r}_{pa_i} + 2\omega \times \dot{r}_{pa_i} - r_{pa_i} \times \frac{d\omega}{dt} + \omega "
       r"\times (\omega \times r_{pa_i})) + \sum (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i})", reading=_RB)
def _(ctx):
    bb = ctx.bb
    return Eq(freeze(_body_lhs(bb, 1)),
              freeze(_body_rhs(bb, 1) - bb.sum(lambda b: b.m * bb.a_op)
                     - bb.sum(lambda b: b.m * _rel(bb, b)) + bb.sum(lambda b: b.applied)))


@entry("(19) row 2", "bobs", "rotation, relative and transport accelerations of the bobs",
       r"M_d r_{pd} \times \frac{d^2 r_{op}}{dt^2} + J_p^{(d)} \frac{d\omega}{dt} = T_p^{(e)} + "
       r"T_p^{(R)} - \omega \times (J_p^{(d)} \omega) - \sum r_{pa_i} \times m_{a_i} \frac{d^2 r_{op}}"
       r"{dt^2} - \sum r_{pb_i} \times m_{a_i} (\ddot{r}_{pa_i} + 2\omega \times \dot{r}_{pa_i} - "
       r"r_{pa_i} \times \frac{d\omega}{dt} + \omega \times (\omega \times r_{pa_i})) + \sum r_{pb_i} "
       r"\times (F_{a_i}^{(e)} + F_{a_i}^{(i)} + R_{a_i})", reading=_RB, holds_if=("b_i = a_i",))
def _(ctx):
    bb = ctx.bb
    acc = lambda b: bb.a_op + _rel(bb, b)  # noqa: E731
    rpb = lambda b: b.r - b.s * (b.m * acc(b) - b.applied)  # noqa: E731
    return Eq(freeze(_body_lhs(bb, 2)),
              freeze(_body_rhs(bb, 2) - bb.sum(lambda b: S(b.r) * b.m * bb.a_op)
                     - bb.sum(lambda b: S(rpb(b)) * b.m * _rel(bb, b))
                     + bb.sum(lambda b: S(rpb(b)) * b.applied)))


@entry("(20) row 1", "bobs", "translation grouped: absolute accelerations on the left",
       r"(M_d + \sum m_{a_i}) \frac{d^2 r_{op}}{dt^2} - (M_d r_{pd} + \sum m_{a_i} r_{pa_i}) \times "
       r"\frac{d\omega}{dt} = (F^{(e)} + \sum (F_{a_i}^{(e)} + F_{a_i}^{(i)})) + (R + \sum R_{a_i}) - "
       r"\omega \times (\omega \times (M_d r_{pd} + \sum m_{a_i} r_{pa_i})) - \sum m_{a_i} "
       r"(\ddot{r}_{pa_i} + 2\omega \times \dot{r}_{pa_i})", reading=_RB)
def _(ctx):
    bb = ctx.bb
    w = bb.omega
    M = bb.m_e + sum(b.m for b in bb.bobs)
    first = bb.m_e * bb.r_pe + bb.sum(lambda b: b.m * b.r)
    return Eq(freeze(M * bb.a_op - S(first) * bb.domega),
              freeze(bb.F_e + bb.sum(lambda b: b.F_e + b.F_i) + bb.R + bb.sum(lambda b: b.R)
                     - S(w) * S(w) * first - bb.sum(lambda b: b.m * (b.rdd + 2 * S(w) * b.rd))))


@entry("(20) row 2", "bobs", "rotation grouped: absolute accelerations on the left",
       r"(M_d r_{pd} + \sum m_{a_i} r_{pa_i}) \times \frac{d^2 r_{op}}{dt^2} + (J_p^{(d)} - \sum m_{a_i} "
       r"S(r_{pa_i}) S(r_{pa_i})) \frac{d\omega}{dt} = (T_p^{(e)} + \sum r_{pa_i} \times (F_{a_i}^{(e)} "
       r"+ F_{a_i}^{(i)})) + (T_p^{(R)} + \sum r_{pa_i} \times R_{a_i}) - \omega \times ((J_p^{(d)} - "
       r"\sum m_{a_i} S(r_{pa_i}) S(r_{pa_i})) \omega) - \sum r_{pa_i} \times m_{a_i} (\ddot{r}_{pa_i} "
       r"+ 2\omega \times \dot{r}_{pa_i})", reading=_RB)
def _(ctx):
    bb = ctx.bb
    w = bb.omega
    first = bb.m_e * bb.r_pe + bb.sum(lambda b: b.m * b.r)
    J = bb.J_e - sum((b.m * S(b.r) * S(b.r) for b in bb.bobs), sp.zeros(3))
    return Eq(freeze(S(first) * bb.a_op + J * bb.domega),
              freeze(bb.T_e + bb.sum(lambda b: S(b.r) * (b.F_e + b.F_i)) + bb.T_R
                     + bb.sum(lambda b: S(b.r) * b.R) - S(w) * (J * w)
                     - bb.sum(lambda b: S(b.r) * b.m * (b.rdd + 2 * S(w) * b.rd))))


# =============================================================================================
# Sec. 2.2: the spherical pendulum of variable length, (21)-(27)
# =============================================================================================


def _pd(ctx):
    return ctx.pd


@entry("2.2 a", "pendulum", "bob's equation of motion",
       r"\frac{d^2 r_{oa}}{dt^2} = g(r_{oa}) + \frac{N}{m}")
def _(ctx):
    p = _pd(ctx)
    return Eq(freeze(p.ddt(p.ddt(p._r_op + p._r_pd + p._r_da))), p.g + freeze(p.N) / p.m)


@entry("2.2 b", "pendulum", "bob's equation with r_oa = r_op + r_pa",
       r"\frac{d^2 (r_{op} + r_{pa})}{dt^2} = g(r_{oa}) + \frac{N}{m}")
def _(ctx):
    p = _pd(ctx)
    return Eq(freeze(p.ddt(p.ddt(p._r_op)) + p.ddt(p.ddt(p._r_pd + p._r_da))),
              p.g + freeze(p.N) / p.m)


@entry("2.2 c", "pendulum", "acceleration of the bob relative to p, absolute derivative",
       r"\frac{d^2 (r_{pa})}{dt^2} = g(r_{oa}) - \frac{d^2 (r_{op})}{dt^2} + \frac{N}{m}")
def _(ctx):
    p = _pd(ctx)
    return Eq(p.abs_accel_pa, p.g - p.a_op + freeze(p.N) / p.m)


@entry("2.2 d", "pendulum", "crossed with r_da: the reaction drops out",
       r"r_{da} \times \frac{d^2 r_{pa}}{dt^2} = r_{da} \times \left( g(r_{oa}) - \frac{d^2 r_{op}}{dt^2} \right)")
def _(ctx):
    p = _pd(ctx)
    return Eq(S(p.r_da) * p.abs_accel_pa, S(p.r_da) * (p.g - p.a_op))


@entry("2.2 e", "pendulum", "absolute acceleration split into relative and transport parts",
       r"r_{da} \times (\ddot{r}_{pa} + 2\omega \times \dot{r}_{pa} + \dot{\omega} \times r_{pa} + "
       r"\omega \times (\omega \times r_{pa})) = r_{da} \times \left( g(r_{oa}) - \frac{d^2 r_{op}}{dt^2} \right)")
def _(ctx):
    p = _pd(ctx)
    w = p.omega
    return Eq(S(p.r_da) * (p.rdd_pa + 2 * S(w) * p.rd_pa + S(p.domega) * p.r_pa + S(w) * S(w) * p.r_pa),
              S(p.r_da) * (p.g - p.a_op))


@entry("(21) line 1", "pendulum", "relative acceleration crossed with r_da",
       r"r_{da} \times \ddot{r}_{pa} = r_{da} \times \left( g(r_{oa}) - \frac{d^2 r_{op}}{dt^2} - "
       r"2\omega \times \dot{r}_{pa} - \dot{\omega} \times r_{pa} - (\omega \times r_{pa}) \right)")
def _printed_21(ctx):
    """(21) as printed; its cross-product line and its S-matrix line are the same expression."""
    p = _pd(ctx)
    w = p.omega
    return Eq(S(p.r_da) * p.rdd_pa,
              S(p.r_da) * (p.g - p.a_op - 2 * S(w) * p.rd_pa - S(p.domega) * p.r_pa - S(w) * p.r_pa))


entry("(21)", "pendulum", "the same in matrix form",
      r"S(r_{da})\ddot{r}_{pa} = S(r_{da}) \left( g(r_{oa}) - \frac{d^2 r_{op}}{dt^2} - 2\omega \times "
      r"\dot{r}_{pa} - \dot{\omega} \times r_{pa} - (\omega \times r_{pa}) \right)")(_printed_21)


@entry("(22)", "pendulum", "rod constraint", r"r_{da}^2 = l^2(t)")
def _(ctx):
    p = _pd(ctx)
    return Eq(sq(p.r_da), p.l**2)


@entry("after (22)", "pendulum", "rod constraint differentiated once",
       r"\frac{d}{dt}(r_{da}^2) = 2r_{da}(\omega \times r_{da} + \dot{r}_{da}) = 2l(t)\dot{l}(t)")
def _(ctx):
    p = _pd(ctx)
    return Chain((2 * dot(p.r_da, S(p.omega) * p.r_da + p.rd_da), 2 * p.l * p.dl))


@entry("(23)", "pendulum", "velocity-level constraint", r"r_{da}\dot{r}_{da} = l(t)\dot{l}(t)")
def _(ctx):
    p = _pd(ctx)
    return Eq(dot(p.r_da, p.rd_da), p.l * p.dl)


@entry("after (23)", "pendulum", "velocity-level constraint differentiated",
       r"\frac{d}{dt}(r_{da}\dot{r}_{da}) = \frac{d}{dt}r_{da}\dot{r}_{da} + r_{da}\frac{d}{dt}\dot{r}_{da}"
       r" = (\omega \times r_{da} + \dot{r}_{da})\dot{r}_{da} + r_{da}(\omega \times \dot{r}_{da} + "
       r"\ddot{r}_{da}) = \dot{r}_{da}^2 + \ddot{r}_{da} + (\omega \times r_{da})\dot{r}_{da} + "
       r"r_{da}(\omega \times \dot{r}_{da}) = \dot{l}^2(t)l(t) + \ddot{l}(t)")
def _(ctx):
    p = _pd(ctx)
    w, r, rd, rdd = p.omega, p.r_da, p.rd_da, p.rdd_da
    return Chain((
        freeze(dot(p.ddt(p._r_da), p._rd_da) + dot(p._r_da, p.ddt(p._rd_da))),
        dot(S(w) * r + rd, rd) + dot(r, S(w) * rd + rdd),
        attempt(lambda: sq(rd) + rdd + dot(S(w) * r, rd) + dot(r, S(w) * rd)),
        p.dl**2 * p.l + p.ddl,
    ))


@entry("transport cancels", "pendulum", "the transport terms of the derivative vanish",
       r"(\omega \times r_{da})\dot{r}_{da} + r_{da}(\omega \times \dot{r}_{da}) = 0")
def _(ctx):
    return sp.Integer(0)


@entry("before (24)", "pendulum", "acceleration-level constraint",
       r"\dot{r}_{da}^2 + r_{da}\ddot{r}_{da} = \dot{l}^2(t) + l(t)\ddot{l}(t)")
def _(ctx):
    p = _pd(ctx)
    return Eq(sq(p.rd_da) + dot(p.r_da, p.rdd_da), p.dl**2 + p.l * p.ddl)


@entry("(24)", "pendulum", "acceleration-level constraint in components",
       r"\dot{x}_{da}^2 + \dot{y}_{da}^2 + \dot{z}_{da}^2 + x_{da}\ddot{x}_{da} + y_{da}\ddot{y}_{da} + "
       r"z_{da}\ddot{z}_{da} = \dot{l}^2(t) + l(t)\ddot{l}(t)")
def _(ctx):
    p = _pd(ctx)
    (x, y, z), (xd, yd, zd), (xdd, ydd, zdd) = p.r_da, p.rd_da, p.rdd_da
    return Eq(xd**2 + yd**2 + zd**2 + x * xdd + y * ydd + z * zdd, p.dl**2 + p.l * p.ddl)


@entry("x-branch row", "pendulum", "(24) divided by x_da",
       r"\ddot{x}_{da} + \frac{y_{da}}{x_{da}}\ddot{y}_{da} + \frac{z_{da}}{x_{da}}\ddot{z}_{da} = "
       r"-\frac{1}{x_{da}}(\dot{r}_{da}^2 - \dot{l}^2(t) - l(t)\ddot{l}(t))")
def _(ctx):
    p = _pd(ctx)
    (x, y, z), (xdd, ydd, zdd) = p.r_da, p.rdd_da
    return Eq(xdd + y / x * ydd + z / x * zdd, -(sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / x)


def _S1(k, r):
    x, y, z = r
    rows = {
        0: [[1, y / x, z / x], [z, 0, -x], [-y, x, 0]],
        1: [[0, -z, y], [x / y, 1, z / y], [-y, x, 0]],
        2: [[0, -z, y], [z, 0, -x], [x / z, y / z, 1]],
    }
    return sp.Matrix(rows[k])


def _S2(k, r):
    x, y, z = r
    rows = {
        0: [[0, 0, 0], [z, 0, -x], [-y, x, 0]],
        1: [[0, -z, y], [0, 0, 0], [-y, x, 0]],
        2: [[0, -z, y], [z, 0, -x], [0, 0, 0]],
    }
    return sp.Matrix(rows[k])


def _S1inv(k, r):
    x, y, z = r
    rows = {
        0: [[x**2, z, -y], [x * y, z * y / x, (x**2 + z**2) / x],
            [z * x, -(x**2 + y**2) / x, -z * y / x]],
        1: [[-z * x / y, y * x, -(y**2 + z**2) / y], [-z, y**2, x],
            [(x**2 + y**2) / y, z * y, z * x / y]],
        2: [[x * y / z, (y**2 + z**2) / z, z * x], [-(x**2 + z**2) / z, -x * y / z, z * y],
            [y, -x, z**2]],
    }
    return sp.Matrix(rows[k]) / sq(r)


_TEX_S1 = {
    0: r"S_{1x}(r_{da}) = \begin{pmatrix} 1 & \frac{y_{da}}{x_{da}} & \frac{z_{da}}{x_{da}} \\ z_{da} & 0 & -x_{da} \\ -y_{da} & x_{da} & 0 \end{pmatrix}",
    1: r"S_{1y}(r_{da}) = \begin{pmatrix} 0 & -z_{da} & y_{da} \\ \frac{x_{da}}{y_{da}} & 1 & \frac{z_{da}}{y_{da}} \\ -y_{da} & x_{da} & 0 \end{pmatrix}",
    2: r"S_{1z}(r_{da}) = \begin{pmatrix} 0 & -z_{da} & y_{da} \\ z_{da} & 0 & -x_{da} \\ \frac{x_{da}}{z_{da}} & \frac{y_{da}}{z_{da}} & 1 \end{pmatrix}",
}
_TEX_S2 = {
    0: r"S_{2x}(r_{da}) = \begin{pmatrix} 0 & 0 & 0 \\ z_{da} & 0 & -x_{da} \\ -y_{da} & x_{da} & 0 \end{pmatrix}",
    1: r"S_{2y}(r_{da}) = \begin{pmatrix} 0 & -z_{da} & y_{da} \\ 0 & 0 & 0 \\ -y_{da} & x_{da} & 0 \end{pmatrix}",
    2: r"S_{2z}(r_{da}) = \begin{pmatrix} 0 & -z_{da} & y_{da} \\ z_{da} & 0 & -x_{da} \\ 0 & 0 & 0 \end{pmatrix}",
}
_TEX_S1INV = {
    0: r"S_{1x}^{-1}(r_{da}) = \frac{1}{r_{da}^2} \begin{pmatrix} x_{da}^2 & z_{da} & -y_{da} \\ x_{da}y_{da} & \frac{z_{da}y_{da}}{x_{da}} & \frac{x_{da}^2 + z_{da}^2}{x_{da}} \\ z_{da}x_{da} & -\frac{x_{da}^2 + y_{da}^2}{x_{da}} & -\frac{z_{da}y_{da}}{x_{da}} \end{pmatrix}",
    1: r"S_{1y}^{-1}(r_{da}) = \frac{1}{r_{da}^2} \begin{pmatrix} -\frac{z_{da}x_{da}}{y_{da}} & y_{da}x_{da} & -\frac{y_{da}^2 + z_{da}^2}{y_{da}} \\ -z_{da} & y_{da}^2 & x_{da} \\ \frac{x_{da}^2 + y_{da}^2}{y_{da}} & z_{da}y_{da} & \frac{z_{da}x_{da}}{y_{da}} \end{pmatrix}",
    2: r"S_{1z}^{-1}(r_{da}) = \frac{1}{r_{da}^2} \begin{pmatrix} \frac{x_{da}y_{da}}{z_{da}} & \frac{y_{da}^2 + z_{da}^2}{z_{da}} & z_{da}x_{da} \\ -\frac{x_{da}^2 + z_{da}^2}{z_{da}} & -\frac{x_{da}y_{da}}{z_{da}} & z_{da}y_{da} \\ y_{da} & -x_{da} & z_{da}^2 \end{pmatrix}",
}

for _k, _ax in enumerate("xyz"):
    entry(f"S1{_ax}", "pendulum", f"{_ax}-branch: constraint row replacing row {_ax} of S(r_da)",
          _TEX_S1[_k])(lambda ctx, k=_k: _S1(k, ctx.pd.r_da))
    entry(f"S2{_ax}", "pendulum", f"{_ax}-branch: S(r_da) with row {_ax} zeroed", _TEX_S2[_k])(
        lambda ctx, k=_k: _S2(k, ctx.pd.r_da))
    entry(f"n_{_ax}", "pendulum", f"{_ax}-branch: unit vector of the constraint row",
          rf"n_{{{_ax}_{{da}}}} = " + ["(1, 0, 0)^T", "(0, 1, 0)^T", "(0, 0, 1)^T"][_k])(
        lambda ctx, k=_k: I3[:, k])
    entry(f"S1{_ax}^{{-1}}", "pendulum", f"{_ax}-branch: the inverse of S1{_ax}", _TEX_S1INV[_k])(
        lambda ctx, k=_k: _S1inv(k, ctx.pd.r_da))
    if _k == 0:
        # the x-branch statements that the paper prints only for x
        @entry("S1x system", "pendulum", "pendulum equation with S1x, S2x, n_x",
               r"S_{1x}(r_{da})\ddot{r}_{pa} = S_{2x}(r_{da})\frac{d^2 r_{op}}{dt^2} + S_{2x}(r_{da})S(r_{pa})"
               r"\frac{d\omega}{dt} + S_{2x}(r_{da})(g(r_{oa}) - \omega \times (\omega \times r_{pa}) - "
               r"2\omega \times \dot{r}_{pa}) - \frac{1}{x_{da}}(\dot{r}_{da}^2 - \dot{l}^2(t)l(t) - "
               r"\ddot{l}(t))n_{x_{da}}", assume=("fixed suspension",))
        def _(ctx):
            p = _pd(ctx)
            w, r = p.omega, p.r_da
            S2 = _S2(0, r)
            return Eq(_S1(0, r) * p.rdd_pa,
                      S2 * p.a_op + S2 * S(p.r_pa) * p.domega
                      + S2 * (p.g - S(w) * S(w) * p.r_pa - 2 * S(w) * p.rd_pa)
                      - (sq(p.rd_da) - p.dl**2 * p.l - p.ddl) / r[0] * I3[:, 0])

        @entry("det S1x", "pendulum", "determinant of S1x",
               r"\det S_{1x}(r_{da}) = r_{da}^2")
        def _(ctx):
            return sq(ctx.pd.r_da)

        @entry("(25)", "pendulum", "relative acceleration through S1x^{-1} S2x",
               r"\ddot{r}_{pa} = S_{1x}^{-1}S_{2x}\frac{d^2r_{op}}{dt^2} + S_{1x}^{-1}S_{2x}S(r_{pa})"
               r"\frac{d\omega}{dt} + S_{1x}^{-1}S_{2x}(g(r_{oa}) - \omega \times (\omega \times r_{pa}) - "
               r"2\omega \times \dot{r}_{pa}) - \frac{1}{x_{da}}S_{1x}^{-1}(\dot{r}_{da}^2 - \dot{l}^2(t) - "
               r"l(t)\ddot{l}(t))n_{x_{da}}", assume=("fixed suspension",),
               reading="S_{1x}^{-1} is the inverse of the printed S_{1x}")
        def _(ctx):
            p = _pd(ctx)
            w, r = p.omega, p.r_da
            inv = _S1(0, r).inv()
            K = inv * _S2(0, r)
            return Eq(p.rdd_pa,
                      K * p.a_op + K * S(p.r_pa) * p.domega
                      + K * (p.g - S(w) * S(w) * p.r_pa - 2 * S(w) * p.rd_pa)
                      - inv * (sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / r[0] * I3[:, 0])

        @entry("S1x^{-1}S2x", "pendulum", "the product written out",
               r"S_{1x}^{-1}S_{2x} = \frac{1}{r_{da}^2} \begin{pmatrix} z_{da}^2 + y_{da}^2 & -x_{da}y_{da} & "
               r"-z_{da}x_{da} \\ -x_{da}y_{da} & x_{da}^2 + z_{da}^2 & -z_{da}y_{da} \\ -z_{da}x_{da} & "
               r"-z_{da}y_{da} & x_{da}^2 + y_{da}^2 \end{pmatrix}")
        def _(ctx):
            x, y, z = ctx.pd.r_da
            return sp.Matrix([[z**2 + y**2, -x * y, -z * x], [-x * y, x**2 + z**2, -z * y],
                              [-z * x, -z * y, x**2 + y**2]]) / sq(ctx.pd.r_da)

        @entry("S1x^{-1}S2x = -S^2/r^2", "pendulum", "the product through S(r_da)",
               r"S_{1x}^{-1}(r_{da})S_{2x}(r_{da}) = -\frac{1}{r_{da}^2}S^2(r_{da})")
        def _(ctx):
            r = ctx.pd.r_da
            return -S(r) ** 2 / sq(r)

        @entry("last term", "pendulum", "the constraint term of (25) rewritten",
               r"\frac{1}{x_{da}}S_{1x}^{-1}(r_{da})(\dot{r}_{da}^2 + \dot{l}^2(t) - l(t)\dot{l}^2(t) - "
               r"l(t)\ddot{l}(t))n_{x_{da}} = \frac{\dot{r}_{da}^2}{r_{da}^2}r_{da} = \frac{\dot{r}_{da}^2 - "
               r"\dot{l}^2(t) - l(t)\ddot{l}(t)}{r_{da}^2}r_{da}",
               reading="S_{1x}^{-1} is the inverse of the printed S_{1x}")
        def _(ctx):
            p = _pd(ctx)
            r = p.r_da
            inv = _S1(0, r).inv()
            return Chain((
                inv * (sq(p.rd_da) + p.dl**2 - p.l * p.dl**2 - p.l * p.ddl) / r[0] * I3[:, 0],
                sq(p.rd_da) / sq(r) * r,
                (sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / sq(r) * r,
            ))


@entry("(26)", "pendulum", "pendulum equation, vector form",
       r"\ddot{r}_{pa} = -\frac{1}{r_{da}^2} r_{da} \times [r_{da} \times [g(r_{oa}) - \frac{d^2 r_{op}}{dt^2} "
       r"+ r_{pa} \times \frac{d\omega}{dt} - \omega \times (\omega \times r_{pa}) - 2\omega \times "
       r"\dot{r}_{pa}] - \frac{\dot{r}_{da}^2 - \dot{l}^2(t) - l(t)\ddot{l}(t)}{r_{da}^2} r_{da}",
       assume=("fixed suspension",))
def _(ctx):
    p = _pd(ctx)
    w, r = p.omega, p.r_da
    inner = p.g - p.a_op + S(p.r_pa) * p.domega - S(w) * S(w) * p.r_pa - 2 * S(w) * p.rd_pa
    return Eq(p.rdd_pa, -S(r) * (S(r) * inner) / sq(r) - (sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / sq(r) * r)


@entry("(27)", "pendulum", "pendulum equation, matrix form",
       r"\ddot{r}_{pa} = r_{da}^{-2} S^2(r_{da}) \frac{d^2 r_{op}}{dt^2} + r_{da}^{-2} S^2(r_{da}) S(r_{pa}) "
       r"\frac{d\omega}{dt} - r_{da}^{-2} S^2(r_{da}) g(r_{oa}) + r_{da}^{-2} S^2(r_{da}) S^2(\omega) "
       r"r_{pa} + 2r_{da}^{-2} S^2(r_{da}) S(\omega) \dot{r}_{pa} - \frac{\dot{r}_{da}^2 - \dot{l}^2(t) - "
       r"l(t)\ddot{l}(t)}{r_{da}^2} r_{da}", assume=("fixed suspension",))
def _(ctx):
    p = _pd(ctx)
    w, r = p.omega, p.r_da
    Q = S(r) ** 2 / sq(r)
    return Eq(p.rdd_pa, Q * p.a_op + Q * S(p.r_pa) * p.domega - Q * p.g + Q * S(w) ** 2 * p.r_pa
              + 2 * Q * S(w) * p.rd_pa - (sq(p.rd_da) - p.dl**2 - p.l * p.ddl) / sq(r) * r)


@entry("remark: fixed d", "pendulum", "with the suspension point fixed in the body",
       r"\dot{r}_{pd} \equiv 0 \Rightarrow \dot{r}_{da} = \dot{r}_{pa}", assume=("fixed suspension",))
def _(ctx):
    p = _pd(ctx)
    return Eq(p.rd_da, p.rd_pa)


not_comparable("remark: moving d", "pendulum", "suspension velocity from the rest positions",
               r"\dot{r}_{pd} = \dot{r}_{d_1 d_0}",
               "a modelling prescription for r-dot_pd, not a consequence of the equations")


BY_LABEL = {e.label: e for e in ENTRIES}
if len(BY_LABEL) != len(ENTRIES):
    raise RuntimeError("duplicate label in the transcription")
