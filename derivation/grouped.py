"""The builder of :mod:`derivation.blocks` on sympy and on LaTeX: the grouped systems (1) and (2)
that :func:`derivation.verify.run` checks against the derivation (:class:`Concrete`) and that the
report prints as the corrected forms (:class:`Tex`)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .algebra import I3, S, sq
from .blocks import Blocks, Pend, blocks, fold


class Concrete:
    """Sympy matrices; sums over pendulums are written out."""

    I3 = I3

    @staticmethod
    def S(v):
        return S(v)

    @staticmethod
    def dot(a, b):
        return (a.T * b)[0, 0]

    @staticmethod
    def cross(a, b):
        return S(a) * b

    @staticmethod
    def outer(a, b):
        return a * b.T

    @staticmethod
    def inv_sq(v):
        return 1 / sq(v)

    @staticmethod
    def sq(v):
        return sq(v)

    @staticmethod
    def sum(items, term):
        return fold(items, term)

    @staticmethod
    def scalar(x):
        return x


@dataclass(frozen=True)
class T:
    """A LaTeX fragment with a precedence: 0 sum, 1 product, 2 atom."""

    s: str
    prec: int = 2

    def _wrap(self, prec):
        return f"\\left({self.s}\\right)" if self.prec < prec else self.s

    def __add__(self, o):
        o = _tex(o)
        if o.prec <= 1 and o.s.startswith("-"):
            return T(f"{self.s} - {o.s[1:]}", 0)
        return T(f"{self.s} + {o.s}", 0)

    def __sub__(self, o):
        o = _tex(o)
        return T(f"{self.s} - {o._wrap(1)}", 0)

    def __neg__(self):
        if self.prec == 1 and self.s.startswith("-"):
            return T(self.s[1:], 1)  # -(-x) = x
        return T(f"-{self._wrap(1)}", 1)

    def __mul__(self, o):
        o = _tex(o)
        return T(f"{self._wrap(1)} {o._wrap(1)}", 1)

    def __rmul__(self, o):
        return _tex(o) * self

    def __truediv__(self, o):
        o = _tex(o)
        return T(f"\\frac{{{self.s}}}{{{o.s}}}", 2)


def _tex(x) -> T:
    if isinstance(x, T):
        return x
    if isinstance(x, int):
        return T(str(x), 2 if x >= 0 else 1)
    return T(sp.latex(x), 2)


class Tex:
    """LaTeX of the same expressions; a sum over pendulums becomes one generic term under sum_i."""

    I3 = T("I_3")

    @staticmethod
    def S(v):
        return T(f"S({v.s})")

    @staticmethod
    def inv_sq(v):
        return T(f"{v.s}^{{-2}}")

    @staticmethod
    def sq(v):
        return T(f"{v.s}^{{2}}")

    @staticmethod
    def sum(items, term):
        return T(f"\\sum_i {term(items[0])._wrap(1)}", 1)

    @staticmethod
    def scalar(x):
        return _tex(x)


def tex_pendulum(i: str = "i", frame: str = "inertial") -> Pend:
    r = "\\rho" if frame == "body" else "r"
    return Pend(
        m=T(f"m_{{a_{i}}}"),
        r_pa=T(f"{r}_{{pa_{i}}}"),
        rd_pa=T(f"\\dot {r}_{{pa_{i}}}"),
        r_da=T(f"{r}_{{d_{i}a_{i}}}"),
        rd_da=T(f"\\dot {r}_{{d_{i}a_{i}}}"),
        rdd_pd=T(f"\\ddot {r}_{{pd_{i}}}"),
        l=T(f"l_{i}"),
        dl=T(f"\\dot l_{i}"),
        ddl=T(f"\\ddot l_{i}"),
        g=T(f"g({r}_{{oa_{i}}})"),
    )


def tex_blocks(frame: str = "inertial") -> Blocks:
    """The derived blocks of (1) or (2) as LaTeX."""
    if frame == "body":
        rho = "\\rho"
        return blocks(Tex, T("M"), T(f"M {rho}_{{pc}}"), T("J_p"), T("F_p"), T("T_p"),
                      T("\\omega'"), [tex_pendulum(frame="body")], transport=T("v'_{op}"))
    return blocks(Tex, T("M"), T("M r_{pc}"), T("J_p"), T("F_p"), T("T_p"), T("\\omega"),
                  [tex_pendulum()])


def concrete_pendulum(p) -> Pend:
    """A :class:`Pend` from :class:`derivation.systems.PendulumSymbols`."""
    return Pend(m=p.m, r_pa=p.r_pa, rd_pa=p.rd_pa, r_da=p.r_da, rd_da=p.rd_da, rdd_pd=p.rdd_pd,
                l=p.l, dl=p.dl, ddl=p.ddl, g=p.g)


def assemble(bl: Blocks):
    """Concrete blocks to (M 6x6, f 6x1, [(A_i 3x6, b_i)])."""
    M = sp.Matrix(sp.BlockMatrix([[bl.M11, bl.M12], [bl.M21, bl.M22]]))
    f = sp.Matrix.vstack(bl.f1, bl.f2)
    A = [sp.Matrix.hstack(a1, a2) for a1, a2 in bl.A]
    return M, f, list(zip(A, bl.b))
