"""An independent cross-check of systems (1) and (2): Newton-Euler with one multiplier per rod.

Nothing here reuses the derivation's algebra (no S1/S2 matrices, no projector S^2/r^2, no
elimination of the reactions, no pole-based moment balance). The body obeys Newton's law for its
centre of mass and Euler's equation about it; each bob obeys Newton's law in absolute terms; each
rod pulls bob and suspension point with equal and opposite forces lambda_i r_da along the rod;
each rod constraint |r_oa - r_od|^2 = l^2 is differentiated twice with absolute velocities and
accelerations of the bob and of the (possibly moving) suspension point. The resulting square
linear system for (a_op, d omega/dt, bob absolute accelerations, lambda) is solved with numpy.

The derived model is evaluated from its sympy expressions (lambdified) and must give the same
accelerations: a_op, d omega/dt and each bob's acceleration relative to the body.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import sympy as sp


def skew(v):
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass
class Case:
    """A random instantaneous state, parameters and inputs, in inertial components."""

    m_e: float
    r_pe: np.ndarray
    J_com: np.ndarray  # body inertia about its own centre of mass
    F: np.ndarray  # external force on the body (its gravity included)
    T: np.ndarray  # external moment about p
    R: np.ndarray
    T_R: np.ndarray
    omega: np.ndarray
    v_op: np.ndarray
    m: np.ndarray  # bob masses
    r_pd: np.ndarray  # (N, 3)
    rd_pd: np.ndarray
    rdd_pd: np.ndarray
    r_pa: np.ndarray
    rd_pa: np.ndarray
    l: np.ndarray
    dl: np.ndarray
    ddl: np.ndarray
    g: np.ndarray  # gravity at each bob, (N, 3)
    # slosh damping (beyond the paper): rate c_i of the force -m_i c_i (r-dot_da across the rod)
    # on bob i, its reaction on the body at the bob; None: undamped, the paper's model
    c: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.m)

    @property
    def J_p(self) -> np.ndarray:
        """Body inertia about p (parallel axes)."""
        S = skew(self.r_pe)
        return self.J_com - self.m_e * S @ S

    def rotated(self, C: np.ndarray) -> Case:
        """The same physical case with every vector's components taken in the frame C^T."""
        rot = lambda v: v @ C  # noqa: E731  rows are vectors: (C^T v)^T = v^T C
        return Case(self.m_e, rot(self.r_pe), C.T @ self.J_com @ C, rot(self.F), rot(self.T),
                    rot(self.R), rot(self.T_R), rot(self.omega), rot(self.v_op), self.m,
                    rot(self.r_pd), rot(self.rd_pd), rot(self.rdd_pd), rot(self.r_pa),
                    rot(self.rd_pa), self.l, self.dl, self.ddl, rot(self.g), self.c)


def random_case(n: int, rng: np.random.Generator, moving_suspension: bool = True) -> Case:
    A = rng.normal(size=(3, 3))
    J_com = A @ A.T + 3.0 * np.eye(3)
    r_pd = rng.normal(size=(n, 3))
    r_da = rng.normal(size=(n, 3))
    l = np.linalg.norm(r_da, axis=1)
    rd_da = rng.normal(size=(n, 3))
    rd_pd = rng.normal(size=(n, 3)) * moving_suspension
    rdd_pd = rng.normal(size=(n, 3)) * moving_suspension
    dl = np.einsum("ij,ij->i", r_da, rd_da) / l  # velocity-level constraint (23) holds
    return Case(
        m_e=float(rng.uniform(1.0, 5.0)), r_pe=rng.normal(size=3), J_com=J_com,
        F=rng.normal(size=3), T=rng.normal(size=3), R=rng.normal(size=3), T_R=rng.normal(size=3),
        omega=rng.normal(size=3), v_op=rng.normal(size=3), m=rng.uniform(0.2, 2.0, size=n),
        r_pd=r_pd, rd_pd=rd_pd, rdd_pd=rdd_pd, r_pa=r_pd + r_da, rd_pa=rd_pd + rd_da, l=l, dl=dl,
        ddl=rng.normal(size=n), g=rng.normal(size=(n, 3)),
    )


def newton_euler(c: Case):
    """Accelerations (a_op, d omega/dt, relative bob accelerations (N, 3)) by Newton-Euler."""
    n = c.n
    size = 6 + 4 * n
    A = np.zeros((size, size))
    b = np.zeros(size)
    w = c.omega
    W = skew(w)
    ia, iw = slice(0, 3), slice(3, 6)
    bob = lambda i: slice(6 + 3 * i, 9 + 3 * i)  # noqa: E731
    lam = lambda i: 6 + 3 * n + i  # noqa: E731
    r_da = c.r_pa - c.r_pd
    # body centre of mass: m_e (a_op + dw x r_pe + w x (w x r_pe)) = F + R - sum lambda r_da
    A[0:3, ia] = c.m_e * np.eye(3)
    A[0:3, iw] = -c.m_e * skew(c.r_pe)
    b[0:3] = c.F + c.R - c.m_e * W @ W @ c.r_pe
    # Euler about the centre of mass: J dw + w x J w = T_e + sum (r_pd - r_pe) x (-lambda r_da)
    A[3:6, iw] = c.J_com
    b[3:6] = c.T + c.T_R - np.cross(c.r_pe, c.F + c.R) - np.cross(w, c.J_com @ w)
    for i in range(n):
        A[0:3, lam(i)] = r_da[i]
        A[3:6, lam(i)] = np.cross(c.r_pd[i] - c.r_pe, r_da[i])
        # bob: m A_i - lambda r_da = m g
        A[bob(i), bob(i)] = c.m[i] * np.eye(3)
        A[bob(i), lam(i)] = -r_da[i]
        b[bob(i)] = c.m[i] * c.g[i]
        # rod: r_da . (A_i - A_d) = dl^2 + l ddl - |v_a - v_d|^2, A_d = a_op + dw x r_pd + known
        row = 6 + 3 * n + i
        A[row, bob(i)] = r_da[i]
        A[row, ia] = -r_da[i]
        A[row, iw] = r_da[i] @ skew(c.r_pd[i])  # -r_da . (dw x r_pd) = r_da . (r_pd x dw)
        v_rel = np.cross(w, r_da[i]) + (c.rd_pa[i] - c.rd_pd[i])
        known_d = W @ W @ c.r_pd[i] + 2 * W @ c.rd_pd[i] + c.rdd_pd[i]
        b[row] = c.dl[i] ** 2 + c.l[i] * c.ddl[i] - v_rel @ v_rel + r_da[i] @ known_d
    for i in range(n if c.c is not None else 0):
        # the damping pair: D on the bob, -D on the body at the same point
        rd_da = c.rd_pa[i] - c.rd_pd[i]
        D = -c.m[i] * c.c[i] * (rd_da - (r_da[i] @ rd_da) / (r_da[i] @ r_da[i]) * r_da[i])
        b[bob(i)] += D
        b[0:3] -= D
        b[3:6] -= np.cross(c.r_pa[i] - c.r_pe, D)
    x = np.linalg.solve(A, b)
    a, dw = x[ia], x[iw]
    rel = np.array([x[bob(i)] - a - np.cross(dw, c.r_pa[i]) - 2 * W @ c.rd_pa[i]
                    - W @ W @ c.r_pa[i] for i in range(n)])
    return a, dw, rel


# ----------------------------------------------------------------------------------------------
# The derived model, evaluated numerically
# ----------------------------------------------------------------------------------------------


@cache
def _derived_functions(n: int, frame: str = "inertial"):
    from .systems import CoupledSystem

    s = CoupledSystem(n, frame)
    syms = _symbol_order(s)
    A = [a for a, _ in s.coupling]
    bvec = [bb for _, bb in s.coupling]
    f = sp.lambdify(syms, [s.mass_matrix, s.forcing, *A, *bvec], modules="numpy", cse=True)
    return s, syms, f


def _symbol_order(s):
    out = list(s.r_pe) + list(s.J_e.values()) + list(s.F_e) + list(s.T_e) + list(s.R) + list(s.T_R)
    out += list(s.omega) + [s.m_e] + list(s.v_b)
    for p in s.p:
        out += [p.m, p.l, p.dl, p.ddl] + list(p.r_pa) + list(p.rd_pa) + list(p.r_pd)
        out += list(p.rd_pd) + list(p.rdd_pd) + list(p.g)
    # J_e.values() repeats symmetric entries; keep the first occurrence of each symbol
    seen, uniq = set(), []
    for x in out:
        if x not in seen:
            seen.add(x)
            uniq.append(x)
    return uniq


def _values(s, c: Case) -> dict:
    vals = {}
    J = c.J_p
    for i in range(3):
        for j in range(3):
            vals[s.J_e[i, j]] = J[i, j]
    for vec_s, vec_v in ((s.r_pe, c.r_pe), (s.F_e, c.F), (s.T_e, c.T), (s.R, c.R), (s.T_R, c.T_R),
                         (s.omega, c.omega), (s.v_b, c.v_op)):
        vals.update(zip(vec_s, vec_v))
    vals[s.m_e] = c.m_e
    for k, p in enumerate(s.p):
        vals.update({p.m: c.m[k], p.l: c.l[k], p.dl: c.dl[k], p.ddl: c.ddl[k]})
        for vs, vv in ((p.r_pa, c.r_pa[k]), (p.rd_pa, c.rd_pa[k]), (p.r_pd, c.r_pd[k]),
                       (p.rd_pd, c.rd_pd[k]), (p.rdd_pd, c.rdd_pd[k]), (p.g, c.g[k])):
            vals.update(zip(vs, vv))
    return vals


def _solve(c: Case, frame: str):
    s, syms, f = _derived_functions(c.n, frame)
    vals = _values(s, c)
    out = f(*[vals[x] for x in syms])
    M, rhs = np.array(out[0], dtype=float), np.array(out[1], dtype=float).ravel()
    q = np.linalg.solve(M, rhs)
    A = out[2: 2 + c.n]
    b = out[2 + c.n:]
    rel = np.array([np.array(A[i], dtype=float) @ q + np.array(b[i], dtype=float).ravel()
                    for i in range(c.n)])
    return q[:3], q[3:], rel, M


def derived_inertial(c: Case):
    """Accelerations from the derived system (1): solve M q = f, then r-ddot_i = A_i q + b_i."""
    return _solve(c, "inertial")


def derived_body(c: Case, C: np.ndarray):
    """Accelerations from the derived system (2) for the case seen in body axes C^T.

    System (2) solves for v-dot'_op (the relative derivative of the inertial velocity's body
    components), omega-dot' and the bobs' relative accelerations in body components; they are
    mapped back to inertial components for comparison: a_op = C (v-dot' + omega' x v').
    """
    cb = c.rotated(C)
    vdot_b, dw_b, rel_b, M = _solve(cb, "body")
    a = C @ (vdot_b + np.cross(cb.omega, cb.v_op))
    return a, C @ dw_b, rel_b @ C.T, M


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def relative_error(x, y) -> float:
    x, y = np.ravel(x), np.ravel(y)
    return float(np.max(np.abs(x - y)) / max(1.0, float(np.max(np.abs(y)))))
