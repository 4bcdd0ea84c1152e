"""Exact evaluation of large sympy expressions, modulo a large prime.

``xreplace`` re-walks the whole tree for every point and sympy's code printers spend their time
ordering terms, which made both the bottleneck of the verification (system rows have tens of
thousands of operations). :class:`Evaluator` translates the expressions once, without ordering,
into Python code over integers modulo the Mersenne prime P = 2^61 - 1, and evaluates that.

This is exact arithmetic in the field Z/P: a rational function that is non-zero at a point modulo
P is non-zero there over the rationals (so an erratum found this way is certain), and a non-zero
rational function of degree d vanishes at a uniformly random point modulo P with probability at
most d/P (Schwartz-Zippel), about 1e-15 for the degrees met here. Exact rational values, for the
witnesses shown to a reader, come from :func:`rational_value`.
"""

from __future__ import annotations

import sys

import sympy as sp

P = (1 << 61) - 1


def _inv(x: int) -> int:
    if x % P == 0:
        raise ZeroDivisionError
    return pow(x, P - 2, P)


class _Translator:
    def __init__(self, names: dict) -> None:
        self.names = names

    def __call__(self, e) -> str:
        if e.is_Symbol:
            return self.names[e]
        if e.is_Integer:
            return str(int(e) % P)
        if e.is_Rational:
            return str(int(e.p) * _inv(int(e.q)) % P)
        if e.is_Add:
            return "((" + "+".join(self(a) for a in e.args) + ")%_P)"
        if e.is_Mul:
            return "((" + "*".join(self(a) for a in e.args) + ")%_P)"
        if e.is_Pow and e.exp.is_Integer:
            n = int(e.exp)
            base = self(e.base)
            return f"pow({base},{n},_P)" if n >= 0 else f"_inv(pow({base},{-n},_P))"
        raise ValueError(f"cannot evaluate {type(e).__name__} exactly: {e}")


class Evaluator:
    """Compile the entries of a matrix (or a list of expressions) for evaluation modulo P."""

    def __init__(self, exprs) -> None:
        exprs = [sp.sympify(e) for e in exprs]
        self.symbols = sorted(set().union(*[e.free_symbols for e in exprs]), key=str)
        names = {s: f"_a{k}" for k, s in enumerate(self.symbols)}
        tr = _Translator(names)
        old = sys.getrecursionlimit()
        sys.setrecursionlimit(max(old, 20000))
        try:
            body = ", ".join(tr(e) for e in exprs)
        finally:
            sys.setrecursionlimit(old)
        src = f"def _f({', '.join(names.values())}):\n    return [{body}]\n"
        scope = {"_P": P, "_inv": _inv}
        exec(compile(src, "<exact>", "exec"), scope)
        self._f = scope["_f"]

    def __call__(self, point: dict) -> list[int] | None:
        """Values modulo P at integer (or residue) values; None where a denominator vanishes."""
        try:
            return self._f(*[int(point[s]) % P for s in self.symbols])
        except ZeroDivisionError:
            return None


def rational_value(e, point: dict):
    """The exact rational value of e at a point of integers, or None if undefined there."""
    v = sp.sympify(e).xreplace({s: sp.Integer(int(x)) for s, x in point.items()})
    if v.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        return None
    return v
