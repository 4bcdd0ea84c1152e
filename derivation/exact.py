"""Exact evaluation of large sympy expressions at rational points.

``xreplace`` re-walks the whole tree for every point, which is the bottleneck of the verification
(system rows have tens of thousands of operations). :class:`Evaluator` prints the expressions once
as Python code over :class:`fractions.Fraction` and evaluates that: still exact rational arithmetic,
orders of magnitude faster. A division by zero yields ``None`` (a singular point, to be resampled).
"""

from __future__ import annotations

from fractions import Fraction

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter


class _FractionPrinter(PythonCodePrinter):
    def _print_Rational(self, expr):
        return f"_F({expr.p}, {expr.q})"

    def _print_Integer(self, expr):
        return str(expr.p)

    def _print_Half(self, expr):
        return "_F(1, 2)"

    def _print_Pow(self, expr, rational=False):
        b, e = expr.as_base_exp()
        if e.is_Integer:
            return f"({self._print(b)})**({int(e)})"
        raise ValueError(f"non-integer power {expr} cannot be evaluated exactly")


class Evaluator:
    """Compile the entries of a matrix (or a list of expressions) for exact evaluation."""

    def __init__(self, exprs) -> None:
        exprs = list(exprs)
        self.symbols = sorted(set().union(*[sp.sympify(e).free_symbols for e in exprs]), key=str)
        names = [f"_a{k}" for k in range(len(self.symbols))]
        rename = dict(zip(self.symbols, sp.symbols(names)))
        printer = _FractionPrinter()
        body = ", ".join(printer.doprint(sp.sympify(e).xreplace(rename)) for e in exprs)
        src = f"def _f({', '.join(names)}):\n    return [{body}]\n"
        scope = {"_F": Fraction}
        exec(compile(src, "<exact>", "exec"), scope)
        self._f = scope["_f"]

    def __call__(self, point: dict) -> list[Fraction] | None:
        args = [Fraction(int(point[s].p), int(point[s].q)) if isinstance(point[s], sp.Rational)
                else Fraction(point[s]) for s in self.symbols]
        try:
            return self._f(*args)
        except ZeroDivisionError:
            return None
