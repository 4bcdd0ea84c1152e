"""The N-independent blocks of systems (1) and (2), in the paper's grouping.

One builder, :func:`blocks`, writes the mass matrix, forcing and pendulum coupling of (1)/(2) as
the paper groups them: a body part plus one term per pendulum built from
Q_i = r_{d_i a_i}^{-2} S^2(r_{d_i a_i}); :func:`rank_one` writes pendulum i's share of them in
rank-one form. The builder knows only an algebra's operations (``ops``: S, I3, inv_sq, sq, dot,
cross, outer, sum, scalar), so it runs on

* :class:`derivation.grouped.Concrete`, sympy matrices: :func:`derivation.verify.run` checks them
  against the step-by-step derivation of :mod:`derivation.systems`, so this grouping is a verified
  rewriting of the derived model, not a transcription of the printed one;
* :class:`derivation.grouped.Tex`, LaTeX of the same expressions, which is how the report prints
  the corrected forms of (1) and (2);
* the CasADi algebra of :mod:`codegen.model`, which generates the kernels from it.

Because the builder is shared, the LaTeX shown as "derived" is the formula that was checked and
the formula compiled. This module imports no sympy: code generation's runtime path (the kernels,
the simulation engine) loads it without the symbolic library.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

# ----------------------------------------------------------------------------------------------
# Sums over pendulums
# ----------------------------------------------------------------------------------------------


class _NoTerms:
    """The sum over no pendulums: the additive identity of any algebra's matrices."""

    def __add__(self, o):
        return o

    __radd__ = __add__

    def __sub__(self, o):
        return -o

    def __rsub__(self, o):
        return o

    def __neg__(self):
        return self

    def __mul__(self, o):
        return self

    __rmul__ = __mul__


NO_TERMS = _NoTerms()


def fold(items, term):
    """sum of ``term(item)`` over ``items`` as a plain left fold (any algebra's ``+``);
    :data:`NO_TERMS` over none."""
    out = None
    for it in items:
        out = term(it) if out is None else out + term(it)
    return NO_TERMS if out is None else out


# ----------------------------------------------------------------------------------------------
# The builder
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Pend:
    """What the builder needs of pendulum i, in either algebra."""

    m: object
    r_pa: object
    rd_pa: object
    r_da: object
    rd_da: object
    rdd_pd: object
    l: object
    dl: object
    ddl: object
    g: object


@dataclass(frozen=True)
class Blocks:
    """M q = f for q = (a, omega-dot), and r-ddot_pa_i = A_i q + b_i."""

    M11: object
    M12: object
    M21: object
    M22: object
    f1: object
    f2: object
    A: Sequence[tuple[object, object]]  # (coefficient of a, coefficient of omega-dot) per pendulum
    b: Sequence[object]


def blocks(ops, M, first_moment, J, F, T_, omega, pends: Sequence[Pend],
           transport: object | None = None) -> Blocks:
    """The blocks of system (1); with ``transport`` = v'_op, those of system (2).

    ``first_moment`` is M r_pc, ``J`` the inertia about p with the pendulums frozen, ``F``/``T_``
    all applied forces and their moment about p. In body axes (2) the unknown is v-dot'_op and the
    translational acceleration is v-dot'_op + S(omega') v'_op, so each row gains minus its
    acceleration coefficient times S(omega') v'_op.
    """
    S_, I = ops.S, ops.I3
    W = S_(omega)

    def Q(p):
        return ops.inv_sq(p.r_da) * S_(p.r_da) * S_(p.r_da)

    def c(p):
        # the constraint's along-the-rod term of (26)/(27): (|r-dot_da|^2 - l-dot^2 - l l-ddot)/r^2
        return (ops.sq(p.rd_da) - ops.scalar(p.dl) * ops.scalar(p.dl)
                - ops.scalar(p.l) * ops.scalar(p.ddl)) * ops.inv_sq(p.r_da)

    def bracket(p):
        """r-ddot_pa at q = 0, from (27) generalised to a moving suspension point."""
        return (
            -(Q(p) * p.g)
            + Q(p) * W * W * p.r_pa
            + 2 * (Q(p) * W * p.rd_pa)
            - c(p) * p.r_da
            + (I + Q(p)) * p.rdd_pd
        )

    ps = list(pends)
    M11 = ops.scalar(M) * I + ops.sum(ps, lambda p: p.m * Q(p))
    M12 = -(S_(first_moment) + ops.sum(ps, lambda p: p.m * Q(p) * S_(p.r_pa)))
    M21 = S_(first_moment) + ops.sum(ps, lambda p: p.m * S_(p.r_pa) * Q(p))
    M22 = J - ops.sum(ps, lambda p: p.m * S_(p.r_pa) * Q(p) * S_(p.r_pa))
    # -sum m_a (r-ddot_pa + 2 omega x r-dot_pa) of (20) at q = 0, in the paper's grouping of (1)
    def rhs(arm):
        """The pendulum terms of a row; ``arm(p)`` is the row's left factor (None: identity)."""
        def L(p, x):
            return x if arm is None else arm(p) * x

        return (ops.sum(ps, lambda p: p.m * L(p, Q(p) * p.g))
                - ops.sum(ps, lambda p: p.m * L(p, Q(p) * W * W * p.r_pa))
                - ops.sum(ps, lambda p: 2 * p.m * L(p, (Q(p) + I) * W * p.rd_pa))
                + ops.sum(ps, lambda p: p.m * c(p) * L(p, p.r_da))
                - ops.sum(ps, lambda p: p.m * L(p, (I + Q(p)) * p.rdd_pd)))

    f1 = F - W * W * first_moment + rhs(None)
    f2 = T_ - W * (J * omega) + rhs(lambda p: S_(p.r_pa))
    A = [(Q(p), -(Q(p) * S_(p.r_pa))) for p in ps]
    b = [bracket(p) for p in ps]
    if transport is not None:
        Wv = W * transport
        f1 = f1 - M11 * Wv
        f2 = f2 - M21 * Wv
        b = [bi + Q(p) * Wv for bi, p in zip(b, ps)]
    return Blocks(M11, M12, M21, M22, f1, f2, A, b)


@dataclass(frozen=True)
class RankOne:
    """Pendulum i's whole share of M q = f (its frozen mass, first moment, inertia and gravity
    included) and its coupling, in rank-one form. With d = r_{d_i a_i}, w = (d, r_pa x d),
    k = m_a / |d|^2 and e = d / |d|^2:

        M_i = k w w^T,  f_i = k sigma w (+ the part of the applied force the frozen body carries
        that the bob does not, e.g. slosh damping),  r-ddot_pa = e (w^T q) - [I, -S(r_pa)] q + b,

    b = u - sigma e, u = g - omega x (omega x r_pa) - 2 omega x r-dot_pa (- omega x v'_op in body
    axes), sigma = d . (u - r-ddot_pd) + |r-dot_da|^2 - l-dot^2 - l l-ddot.

    It follows from Q = |d|^-2 S^2(d) = e d^T - I in :func:`blocks`: (I + Q) is the projection on
    the rod, so each pendulum's 3x3 blocks collapse onto the one direction w; the gyroscopic terms
    omega x (J_i omega) and S(r_pa) Q S^2(omega) r_pa cancel. ``sloshgen verify`` checks the sum of
    the body's blocks and these terms against the derivation of (1) and (2). About 150 flops per
    pendulum instead of the 3x3 products."""

    M11: object
    M21: object
    M22: object
    f1: object
    f2: object
    e: object
    w1: object  # d
    w2: object  # r_pa x d
    b: object


def rank_one(ops, omega, p: Pend, g_frozen=None, transport=None) -> RankOne:
    """The :class:`RankOne` terms of pendulum ``p``; ``g_frozen`` is the force per unit mass the
    frozen body carries for the bob (its gravity) when it differs from the bob's applied ``p.g``;
    ``transport`` is omega x v'_op in body axes (shared by all pendulums, so formed once)."""
    X = ops.cross
    d, r = p.r_da, p.r_pa
    wd = X(r, d)
    inv = ops.inv_sq(d)
    k = p.m * inv
    # omega x (omega x r) + 2 omega x r-dot = omega x (omega x r + 2 r-dot): one product fewer
    u = p.g - X(omega, X(omega, r) + 2 * p.rd_pa)
    if transport is not None:
        u = u - transport
    sigma = ops.dot(d, u - p.rdd_pd) + ops.sq(p.rd_da) - p.dl * p.dl - p.l * p.ddl
    e = inv * d
    ks = k * sigma
    f1, f2 = ks * d, ks * wd
    if g_frozen is not None:
        extra = p.m * (g_frozen - p.g)
        f1, f2 = f1 + extra, f2 + X(r, extra)
    kd, kw = k * d, k * wd
    return RankOne(M11=ops.outer(kd, d), M21=ops.outer(kw, d), M22=ops.outer(kw, wd), f1=f1, f2=f2,
                   e=e, w1=d, w2=wd, b=u - sigma * e)


def rank_one_blocks(ops, M, first_moment, J, F, T_, omega, pends: Sequence[Pend],
                    g_frozen: Sequence[object] | None = None, transport: object | None = None) -> Blocks:
    """The blocks of (1) (with ``transport``, (2)) as the body's own blocks plus one
    :class:`RankOne` share per pendulum. ``M``, ``first_moment``, ``J``, ``F``, ``T_`` are the
    body's alone (without the bobs); the result equals :func:`blocks` with the aggregates."""
    body = blocks(ops, M, first_moment, J, F, T_, omega, [], transport)
    gs = list(g_frozen) if g_frozen is not None else [None] * len(pends)
    tr = None if transport is None else ops.cross(omega, transport)
    ts = [rank_one(ops, omega, p, g, tr) for p, g in zip(pends, gs)]
    return Blocks(
        M11=body.M11 + ops.sum(ts, lambda t: t.M11),
        M12=body.M12 + ops.sum(ts, lambda t: t.M21.T),
        M21=body.M21 + ops.sum(ts, lambda t: t.M21),
        M22=body.M22 + ops.sum(ts, lambda t: t.M22),
        f1=body.f1 + ops.sum(ts, lambda t: t.f1),
        f2=body.f2 + ops.sum(ts, lambda t: t.f2),
        A=[(ops.outer(t.e, t.w1) - ops.I3, ops.outer(t.e, t.w2) + ops.S(p.r_pa)) for t, p in zip(ts, pends)],
        b=[t.b for t in ts],
    )
