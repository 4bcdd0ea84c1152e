"""Vector algebra and time derivatives shared by every step of the derivation.

Section 1 of the paper: the skew matrix S(r) with S(r1) r2 = r1 x r2, the chain property
r1 x (r2 x ... r_n) = S(r1) S(r2) ... r_n, and the link between absolute and relative derivatives,
dr/dt = r-dot + omega x r = r-dot + S(omega) r.

Vectors are 3x1 sympy matrices of inertial (or, for system (2), body) components. Quantities that
depend on time are sympy functions of ``t`` while a step differentiates them; :func:`freeze` then
replaces every function of ``t`` (and its derivatives, which the kinematic rules have already
eliminated) by a plain symbol so that results can be compared and printed.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

t = sp.Symbol("t", real=True)
I3 = sp.eye(3)
ZERO3 = sp.zeros(3, 1)
AXES = ("x", "y", "z")


def S(r: sp.Matrix) -> sp.Matrix:
    """Skew matrix of Sec. 1: S(r1) r2 = r1 x r2."""
    x, y, z = r
    return sp.Matrix([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def dot(a: sp.Matrix, b: sp.Matrix) -> sp.Expr:
    return (a.T * b)[0, 0]


def sq(a: sp.Matrix) -> sp.Expr:
    """The paper's r^2 for a vector r: the squared norm r . r."""
    return dot(a, a)


def vec(name: str, **assumptions) -> sp.Matrix:
    """A constant 3-vector of symbols ``name_x, name_y, name_z``."""
    return sp.Matrix([sp.Symbol(f"{name}_{k}", real=True, **assumptions) for k in AXES])


def vec_t(name: str) -> sp.Matrix:
    """A 3-vector whose components are functions of t."""
    return sp.Matrix([sp.Function(f"{name}_{k}", real=True)(t) for k in AXES])


def scalar_t(name: str) -> sp.Expr:
    return sp.Function(name, real=True)(t)


def _symbol_for(fn_name: str) -> sp.Symbol:
    return sp.Symbol(fn_name, real=True)


@dataclass
class Rules:
    """Kinematic rules: what the first time derivative of each function of t is.

    A rule maps ``f(t)`` to the expression for ``d f/dt``. Applying the rules right after every
    differentiation keeps second derivatives from ever appearing as ``Derivative`` objects: they
    come out as derivatives of the rule's right-hand side, which is how the paper's relative and
    absolute derivatives are separated (Sec. 1: dr/dt = r-dot + S(omega) r).
    """

    table: dict

    def __init__(self) -> None:
        self.table = {}

    def set(self, f, df) -> None:
        if isinstance(f, sp.MatrixBase):
            for fk, dfk in zip(f, df):
                self.table[fk] = dfk
        else:
            self.table[f] = df

    def ddt(self, expr):
        """Absolute time derivative d/dt under the rules."""
        if isinstance(expr, sp.MatrixBase):
            return expr.applyfunc(self.ddt)
        d = sp.diff(expr, t)
        repl = {sp.Derivative(f, t): df for f, df in self.table.items()}
        d = d.xreplace(repl)
        leftover = d.atoms(sp.Derivative)
        if leftover:
            raise ValueError(f"no kinematic rule for {sorted(map(str, leftover))}")
        return d

    def body_vector(self, r, omega, rel=None) -> None:
        """r is expressed in inertial axes and moves with the body frame: dr/dt = rel + S(omega) r."""
        self.set(r, (ZERO3 if rel is None else rel) + S(omega) * r)


def freeze(expr):
    """Replace every function of t by a plain symbol of the same name."""
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(freeze)
    if not isinstance(expr, sp.Basic):
        return expr
    fns = {f: _symbol_for(f.func.__name__) for f in expr.atoms(sp.core.function.AppliedUndef)}
    return expr.xreplace(fns)


def rational_rotation(q: sp.Matrix) -> sp.Matrix:
    """Rotation matrix of the (unnormalised) quaternion q = (w, x, y, z), exact in rationals.

    Dividing the Euler-Rodrigues matrix by |q|^2 gives C^T C = I identically, so identities that
    need orthogonality (frame changes, system (2)) can be checked exactly with rational entries.
    """
    w, x, y, z = q
    n = w**2 + x**2 + y**2 + z**2
    C = sp.Matrix(
        [
            [w**2 + x**2 - y**2 - z**2, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w**2 - x**2 + y**2 - z**2, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w**2 - x**2 - y**2 + z**2],
        ]
    )
    return C / n
