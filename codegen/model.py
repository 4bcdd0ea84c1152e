"""The verified model as CasADi SX expressions, with the state, input and parameter layouts.

The equations come from :func:`derivation.blocks.blocks`, the builder that the verification checks
against the step-by-step derivation of systems (1) and (2) (``sloshgen verify``: "paper-grouped
blocks = derived mass matrix / forcing / coupling"). Here it runs on :class:`CasadiOps`, an
algebra over CasADi SX, so the C that ships is the formula that was verified; the tests evaluate
every function against the sympy derivation at random points as well.

Conventions (all documented per entry in ``<model>_layout.json``):

* body-fixed geometry (centre of mass, inertia, suspension points and their motion) is always
  given in body axes;
* forces and moments (F_e, T_e, R, T^(R)) are in the model's frame: inertial axes for system (1),
  body axes for system (2); moments are about the pole p;
* gravity is computed inside the kernel at the body's centre of mass and at every bob, uniform
  (vector g in inertial axes) or central (-mu r/|r|^3 about o), and added to F_p and T_p.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca

from sloshgen.derivation.blocks import Concrete, Pend, blocks

from .config import ConfigError, Vehicle

# ----------------------------------------------------------------------------------------------
# CasADi algebra for the shared builder: '*' is the matrix product, as in sympy
# ----------------------------------------------------------------------------------------------


class Mx:
    """An SX matrix whose ``*`` is the matrix product (scalar times matrix when one side is 1x1)."""

    __slots__ = ("v",)

    def __init__(self, v):
        self.v = v if isinstance(v, ca.SX) else ca.SX(v)

    @staticmethod
    def _of(o):
        return o if isinstance(o, Mx) else Mx(ca.SX(o))

    def __add__(self, o):
        return Mx(self.v + Mx._of(o).v)

    __radd__ = __add__

    def __sub__(self, o):
        return Mx(self.v - Mx._of(o).v)

    def __rsub__(self, o):
        return Mx(Mx._of(o).v - self.v)

    def __neg__(self):
        return Mx(-self.v)

    def __mul__(self, o):
        o = Mx._of(o)
        if self.v.shape == (1, 1) or o.v.shape == (1, 1):
            return Mx(self.v * o.v)
        return Mx(ca.mtimes(self.v, o.v))

    def __rmul__(self, o):
        return Mx._of(o) * self

    def __truediv__(self, o):
        return Mx(self.v / Mx._of(o).v)


def skew(v):
    """S(v): the skew matrix with S(v) r = v x r (the paper's Sec. 1)."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


class CasadiOps:
    I3 = Mx(ca.SX.eye(3))

    @staticmethod
    def S(v):
        return Mx(skew(v.v))

    @staticmethod
    def inv_sq(v):
        return Mx(1 / ca.dot(v.v, v.v))

    @staticmethod
    def sq(v):
        return Mx(ca.dot(v.v, v.v))

    sum = staticmethod(Concrete.sum)  # a plain fold, as for sympy

    @staticmethod
    def scalar(x):
        return x if isinstance(x, Mx) else Mx(x)


# ----------------------------------------------------------------------------------------------
# Layouts
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Entry:
    name: str
    size: int
    frame: str
    unit: str
    meaning: str


@dataclass
class Layout:
    """An ordered group of named entries forming one argument vector."""

    group: str
    entries: list[Entry] = field(default_factory=list)

    def add(self, name, size, frame, unit, meaning, source=None):
        """Append an entry; ``source`` names the configuration field the name comes from, so a
        clash (also case-insensitive: the C header's macros are upper case) is reported there."""
        clash = next((e.name for e in self.entries if e.name.upper() == name.upper()), None)
        if clash is not None:
            if source is not None:
                raise ConfigError(f"{source}: gives the {self.group} entry {name!r}, which clashes "
                                  f"with the entry {clash!r} of the layout; rename the tank")
            raise ValueError(f"duplicate layout entry {name}")
        self.entries.append(Entry(name, size, frame, unit, meaning))

    @property
    def size(self) -> int:
        return sum(e.size for e in self.entries)

    def offsets(self):
        off = 0
        for e in self.entries:
            yield e, off
            off += e.size

    def symbols(self) -> tuple[ca.SX, dict]:
        sym = ca.SX.sym(self.group, self.size)
        parts = {e.name: sym[off: off + e.size] for e, off in self.offsets()}
        return sym, parts

    def as_json(self) -> list[dict]:
        return [{"name": e.name, "offset": off, "size": e.size, "frame": e.frame, "unit": e.unit,
                 "meaning": e.meaning} for e, off in self.offsets()]

    def components(self) -> list[str]:
        """One label per vector component, e.g. 'v_op[1]', for documenting C arguments."""
        out = []
        for e in self.entries:
            out += [e.name] if e.size == 1 else [f"{e.name}[{k}]" for k in range(e.size)]
        return out


def layouts(v: Vehicle) -> tuple[Layout, Layout, Layout]:
    """The x, u and p layouts of vehicle ``v``: every entry's name, size, frame, unit, meaning."""
    frame_m = "inertial" if v.frame == "inertial" else "body"
    x, u, p = Layout("x"), Layout("u"), Layout("p")
    if v.frame == "inertial":
        x.add("r_op", 3, "inertial", "m", "position of the pole p from the origin o")
        x.add("v_op", 3, "inertial", "m/s", "absolute velocity of p")
    else:
        x.add("rho_op", 3, "body", "m", "position of p from o, body components")
        x.add("v_op", 3, "body", "m/s", "absolute velocity of p, body components (v'_op)")
    if v.attitude == "quaternion":
        x.add("q", 4, "-", "1", "unit quaternion (w, x, y, z), body to inertial")
    elif v.frame == "inertial":
        x.add("C", 9, "inertial", "1", "direction cosines: body axes e_1, e_2, e_3 in inertial "
              "components, column-major (de_j/dt = S(omega) e_j)")
    else:
        x.add("E", 9, "body", "1", "direction cosines: inertial axes e'_1, e'_2, e'_3 in body "
              "components, column-major (de'_j/dt = -S(omega') e'_j)")
    x.add("omega", 3, frame_m, "rad/s", "angular velocity of the body")
    for k, t in enumerate(v.tanks):
        w = f"tank[{k}].name"
        x.add(f"r_{t.name}", 3, frame_m, "m", f"bob of tank {t.name} from p (r_pa)", w)
        x.add(f"v_{t.name}", 3, frame_m, "m/s", f"velocity of the bob of tank {t.name} relative "
              "to the body (relative derivative of r_pa)", w)
    u.add("F_e", 3, frame_m, "N", "external force on the body, gravity excluded")
    u.add("T_e", 3, frame_m, "N m", "moment of the external force about p")
    u.add("R", 3, frame_m, "N", "reactive force of (8)")
    u.add("T_R", 3, frame_m, "N m", "reactive moment about p of (11)")
    for k, t in enumerate(v.tanks):
        w = f"tank[{k}].name"
        u.add(f"l_{t.name}", 1, "-", "m", f"rod length of tank {t.name}", w)
        u.add(f"dl_{t.name}", 1, "-", "m/s", "rate of the rod length", w)
        u.add(f"ddl_{t.name}", 1, "-", "m/s^2", "second derivative of the rod length", w)
        u.add(f"vd_{t.name}", 3, "body", "m/s", "velocity of the suspension point relative to the body", w)
        u.add(f"ad_{t.name}", 3, "body", "m/s^2", "acceleration of the suspension point relative to the body", w)
    if "body.mass" not in v.bake:
        p.add("m_e", 1, "-", "kg", "mass of the body without the bobs")
    if "body.com" not in v.bake:
        p.add("rho_pe", 3, "body", "m", "centre of mass of the body from p")
    if "body.inertia" not in v.bake:
        p.add("J_com", 6, "body", "kg m^2", "inertia of the body about its centre of mass: "
              "xx, yy, zz, xy, xz, yz")
    for k, t in enumerate(v.tanks):
        w = f"tank[{k}].name"
        p.add(f"m_{t.name}", 1, "-", "kg", f"bob mass of tank {t.name}", w)
        p.add(f"rho_pd_{t.name}", 3, "body", "m", f"suspension point of tank {t.name} from p", w)
        if v.damping:
            p.add(f"c_{t.name}", 1, "-", "1/s", f"slosh damping of tank {t.name}: force -m c (bob "
                  "velocity relative to the suspension point, across the rod) on the bob, its "
                  "reaction on the tank at the bob (beyond the paper)", w)
    if v.gravity == "uniform" and "gravity.g" not in v.bake:
        p.add("g", 3, "inertial", "m/s^2", "uniform gravitational acceleration")
    if v.gravity == "central" and "gravity.mu" not in v.bake:
        p.add("mu", 1, "-", "m^3/s^2", "gravitational parameter of the central body")
    return x, u, p


def default_values(v: Vehicle) -> dict[str, dict[str, list[float]]]:
    """Nominal x, u, p for the vehicle: at rest in its frame, bobs hanging, thrust on."""
    import math

    r = 6.778137e6
    vc = math.sqrt(v.mu / r)
    x = {"r_op": [0.0, 0.0, r], "rho_op": [0.0, 0.0, r], "v_op": [vc, 0.0, 0.0],
         "q": [1.0, 0.0, 0.0, 0.0], "C": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
         "E": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "omega": [0.0, 0.0, 0.0]}
    u = {"F_e": [0.0] * 3, "T_e": [0.0] * 3, "R": [2.0e4, 0.0, 0.0], "T_R": [0.0] * 3}
    J = v.body_inertia
    p = {"m_e": [v.body_mass], "rho_pe": list(v.body_com),
         "J_com": [J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2]], "g": list(v.g), "mu": [v.mu]}
    for t in v.tanks:
        x[f"r_{t.name}"] = [s + t.length * d for s, d in zip(t.suspension, t.rest_direction)]
        x[f"v_{t.name}"] = [0.0] * 3
        u.update({f"l_{t.name}": [t.length], f"dl_{t.name}": [0.0], f"ddl_{t.name}": [0.0],
                  f"vd_{t.name}": [0.0] * 3, f"ad_{t.name}": [0.0] * 3})
        p.update({f"m_{t.name}": [t.bob_mass], f"rho_pd_{t.name}": list(t.suspension)})
        p[f"c_{t.name}"] = [damping_rate(v, t, math.sqrt(sum(a * a for a in u["R"])))]
    return {"x": x, "u": u, "p": p}


def damping_rate(v: Vehicle, t, thrust: float) -> float:
    """c = 2 zeta omega of tank ``t``: its damping ratio at the pendulum's small-oscillation
    frequency omega = sqrt(a / l) under the specific force a = thrust / total mass (the
    heavy-body frequency; SP-106's omega^2 = (a xi / R) tanh(xi h / R) for the same analog)."""
    import math

    total = v.body_mass + sum(k.bob_mass for k in v.tanks)
    return 2.0 * t.damping_ratio * math.sqrt(thrust / total / t.length)


def pack(layout: Layout, values: dict) -> list[float]:
    """The flat vector of ``layout`` from a dict entry name -> values."""
    out = []
    for e in layout.entries:
        vals = values[e.name]
        if len(vals) != e.size:
            raise ValueError(f"{layout.group}.{e.name}: expected {e.size} values, got {len(vals)}")
        out += [float(a) for a in vals]
    return out


# ----------------------------------------------------------------------------------------------
# The model
# ----------------------------------------------------------------------------------------------


def ldl_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """Solve M x = b for symmetric positive definite M by an unrolled LDL^T factorisation.

    M is SPD (verified: body mass matrix plus one rank-one term per bob), so LDL^T needs no
    pivoting and no square roots; unrolled for n = 6 it costs about n^3/6 multiply-adds, fewer
    than CasADi's symbolic QR, and the common subexpressions stay shared.
    """
    n = M.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    D: list[Any] = [None] * n
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * D[k]
            L[i][j] = s / D[j]
    y: list[Any] = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s
    xs: list[Any] = [None] * n
    for i in reversed(range(n)):
        s = y[i] / D[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * xs[k]
        xs[i] = s
    return ca.vertcat(*xs)


def quat_to_dcm(q):
    """Direction cosines (body to inertial) of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_mul(a, b):
    """The quaternion product a (x) b, (w, x, y, z) convention."""
    aw, av = a[0], a[1:4]
    bw, bv = b[0], b[1:4]
    return ca.vertcat(aw * bw - ca.dot(av, bv), aw * bv + bw * av + ca.cross(av, bv))


@dataclass
class Model:
    vehicle: Vehicle
    x: ca.SX
    u: ca.SX
    p: ca.SX
    layout_x: Layout
    layout_u: Layout
    layout_p: Layout
    mass_matrix: ca.SX
    mass_matrix_full: ca.SX
    forcing: ca.SX
    forcing_full: ca.SX
    xdot: ca.SX
    accelerations: ca.SX
    invariants: dict

    @property
    def name(self) -> str:
        return self.vehicle.name


def build(v: Vehicle) -> Model:
    """The verified model of systems (1)/(2) for vehicle ``v`` as CasADi SX, with its layouts."""
    lx, lu, lp = layouts(v)
    x, X = lx.symbols()
    u, U = lu.symbols()
    p, Pp = lp.symbols()
    defaults = default_values(v)["p"]

    def param(name, bake_key):
        if bake_key in v.bake:
            return ca.SX(ca.DM(defaults[name]))
        return Pp[name]

    body = v.frame == "body"
    fr = _frame(v, X, param)
    C, w, m_e, r_pe = fr["C"], fr["w"], fr["m_e"], fr["r_pe"]
    r_op_model, v_op = fr["r_op"], X["v_op"]

    def gravity_at(r_from_p):
        r = r_op_model + r_from_p
        if v.gravity == "none":
            return ca.SX.zeros(3, 1)
        if v.gravity == "uniform":
            g = param("g", "gravity.g")
            return ca.mtimes(C.T, g) if body else g
        mu = param("mu", "gravity.mu")
        return -mu * r / ca.power(ca.dot(r, r), 1.5)

    g_e = gravity_at(r_pe)
    F = U["F_e"] + U["R"] + m_e * g_e
    T = U["T_e"] + U["T_R"] + m_e * ca.cross(r_pe, g_e)
    frozen = (m_e, m_e * r_pe, fr["J_e"], F, T)
    M, first, Jp, F, T, pends, tanks = _bobs(v, X, U, Pp, fr["to_model"], gravity_at, frozen)
    bl = blocks(CasadiOps, Mx(M), Mx(first), Mx(Jp), Mx(F), Mx(T), Mx(w), pends,
                transport=Mx(v_op) if body else None)
    Mred = ca.vertcat(ca.horzcat(bl.M11.v, bl.M12.v), ca.horzcat(bl.M21.v, bl.M22.v))
    # symmetrise exactly: the two off-diagonal blocks are transposes (verified), use one of them
    Mred = ca.tril(Mred) + ca.tril(Mred, False).T
    f = ca.vertcat(bl.f1.v, bl.f2.v)
    A = [ca.horzcat(a1.v, a2.v) for a1, a2 in bl.A]
    b = [bi.v for bi in bl.b]
    n3 = 3 * v.n
    Mfull = ca.vertcat(ca.horzcat(Mred, ca.SX.zeros(6, n3)),
                       ca.horzcat(-ca.vertcat(*A), ca.SX.eye(n3)))
    ffull = ca.vertcat(f, *b)
    qdd = ldl_solve(Mred, f)
    rdd = [ca.mtimes(Ai, qdd) + bi for Ai, bi in zip(A, b)]
    acc = ca.vertcat(qdd, *rdd)
    xdot = _first_order(v, X, C, w, qdd, tanks, rdd)
    invariants = _invariants(v, fr, X, U, tanks, param)
    # The builder works in 3x3 blocks and forms the same products more than once (S(r) S(r)
    # per pendulum in several blocks, the LDL^T factors in every solve); common-subexpression
    # elimination merges identical nodes: exact (the same operations on the same operands), and
    # the ODE kernel has 2.4 times fewer operations at N = 10.
    Mred, Mfull, f, ffull = (ca.cse(e) for e in (Mred, Mfull, f, ffull))
    xdot, acc = ca.cse(xdot), ca.cse(acc)
    invariants = {k: ca.cse(e) for k, e in invariants.items()}
    return Model(v, x, u, p, lx, lu, lp, Mred, Mfull, f, ffull, xdot, acc, invariants)


def _frame(v: Vehicle, X: dict, param) -> dict:
    """The attitude C (body to inertial components), the map of body vectors into the model's
    frame, omega, and the body's mass, centre of mass and inertia (about the centre of mass and,
    by parallel axes, about p) in the model's frame; the position of p."""
    body = v.frame == "body"
    # attitude: C maps body components to inertial components
    if v.attitude == "quaternion":
        C = quat_to_dcm(X["q"])
    elif body:
        C = ca.reshape(X["E"], 3, 3).T
    else:
        C = ca.reshape(X["C"], 3, 3)
    to_model = (lambda vb: vb) if body else (lambda vb: ca.mtimes(C, vb))
    m_e = param("m_e", "body.mass")
    rho_pe = param("rho_pe", "body.com")
    Jv = param("J_com", "body.inertia")
    J_com_b = ca.vertcat(ca.horzcat(Jv[0], Jv[3], Jv[4]), ca.horzcat(Jv[3], Jv[1], Jv[5]),
                         ca.horzcat(Jv[4], Jv[5], Jv[2]))
    Sb = skew(rho_pe)
    J_e_b = J_com_b - m_e * ca.mtimes(Sb, Sb)  # about p, parallel axes
    if body:
        return {"C": C, "to_model": to_model, "w": X["omega"], "m_e": m_e, "r_pe": rho_pe, "J_e": J_e_b,
                "J_com": J_com_b, "r_op": X["rho_op"]}
    return {"C": C, "to_model": to_model, "w": X["omega"], "m_e": m_e, "r_pe": to_model(rho_pe),
            "J_e": ca.mtimes([C, J_e_b, C.T]), "J_com": ca.mtimes([C, J_com_b, C.T]), "r_op": X["r_op"]}


def _bobs(v: Vehicle, X: dict, U: dict, Pp: dict, to_model, gravity_at, frozen: tuple):
    """Each pendulum's terms of (20): its mass, first moment and inertia added to the frozen
    vehicle's ``frozen = (M, first, Jp, F, T)`` (in this order, pendulum by pendulum), its gravity
    to the applied F and T, and its :class:`Pend` for the blocks; also each tank's (tank, m, r_pa,
    rd_pa, r_pd, rd_pd, g_a) for the invariants."""
    M, first, Jp, F, T = frozen
    pends = []
    tanks = []
    for t in v.tanks:
        m = Pp[f"m_{t.name}"]
        r_pa = X[f"r_{t.name}"]
        rd_pa = X[f"v_{t.name}"]
        r_pd = to_model(Pp[f"rho_pd_{t.name}"])
        rd_pd = to_model(U[f"vd_{t.name}"])
        rdd_pd = to_model(U[f"ad_{t.name}"])
        g_a = gravity_at(r_pa)
        g_bob = g_a
        if v.damping:
            # slosh damping, an extension beyond the paper: D = -m c (r-dot_da across the rod) on
            # the bob, -D on the tank wall at the bob. The pair is internal and has no moment, so
            # F and T keep only gravity; the bob's applied force per unit mass becomes g + D/m,
            # and the blocks' body rows receive -D through Q (g + D/m) (Q D = -D across the rod).
            r_da, rd_da = r_pa - r_pd, rd_pa - rd_pd
            across = rd_da - ca.dot(r_da, rd_da) / ca.dot(r_da, r_da) * r_da
            g_bob = g_a - Pp[f"c_{t.name}"] * across
        M = M + m
        first = first + m * r_pa
        Jp = Jp - m * ca.mtimes(skew(r_pa), skew(r_pa))
        F = F + m * g_a
        T = T + m * ca.cross(r_pa, g_a)
        pends.append(Pend(m=Mx(m), r_pa=Mx(r_pa), rd_pa=Mx(rd_pa), r_da=Mx(r_pa - r_pd),
                          rd_da=Mx(rd_pa - rd_pd), rdd_pd=Mx(rdd_pd), l=Mx(U[f"l_{t.name}"]),
                          dl=Mx(U[f"dl_{t.name}"]), ddl=Mx(U[f"ddl_{t.name}"]), g=Mx(g_bob)))
        tanks.append((t, m, r_pa, rd_pa, r_pd, rd_pd, g_a))
    return M, first, Jp, F, T, pends, tanks


def _first_order(v: Vehicle, X: dict, C, w, qdd, tanks, rdd):
    """x-dot: the state derivatives as derivatives of the components (the kinematic rows of
    (1)/(2): position, attitude, the bobs' positions) with the accelerations ``qdd``, ``rdd``."""
    body = v.frame == "body"
    v_op = X["v_op"]
    W = skew(w)
    parts = []
    if body:
        parts.append(v_op - ca.mtimes(W, X["rho_op"]))
    else:
        parts.append(v_op)
    parts.append(qdd[0:3])
    if v.attitude == "quaternion":
        q = X["q"]
        wq = ca.vertcat(0, w)
        parts.append(0.5 * (quat_mul(q, wq) if body else quat_mul(wq, q)))
    elif body:
        E = ca.reshape(X["E"], 3, 3)
        parts.append(ca.reshape(-ca.mtimes(W, E), 9, 1))
    else:
        parts.append(ca.reshape(ca.mtimes(W, C), 9, 1))
    parts.append(qdd[3:6])
    for (t, m, r_pa, rd_pa, *_), r2 in zip(tanks, rdd):
        if body:
            parts += [rd_pa, r2]
        else:  # inertial components: d/dt = relative derivative + omega x (.)
            parts += [rd_pa + ca.mtimes(W, r_pa), r2 + ca.mtimes(W, rd_pa)]
    return ca.vertcat(*parts)


def _invariants(v: Vehicle, fr: dict, X: dict, U: dict, tanks: list, param) -> dict:
    """Energy, momenta about o (inertial components), rod residuals, attitude residual, from the
    frame and body quantities ``fr`` of :func:`_frame` and each tank's terms of :func:`_bobs`."""
    body = v.frame == "body"
    C, w, m_e, r_pe, J_com, r_op = fr["C"], fr["w"], fr["m_e"], fr["r_pe"], fr["J_com"], fr["r_op"]
    v_op = X["v_op"]
    to_inertial = (lambda a: ca.mtimes(C, a)) if body else (lambda a: a)
    v_e = v_op + ca.cross(w, r_pe)
    kin = 0.5 * m_e * ca.dot(v_e, v_e) + 0.5 * ca.dot(w, ca.mtimes(J_com, w))
    mom = m_e * v_e
    r_oe = r_op + r_pe
    ang = m_e * ca.cross(r_oe, v_e) + ca.mtimes(J_com, w)

    def potential(m, r_from_p):
        r = r_op + r_from_p
        if v.gravity == "none":
            return ca.SX(0)
        if v.gravity == "uniform":
            g = param("g", "gravity.g")
            return -m * ca.dot(ca.mtimes(C.T, g) if body else g, r)
        return -param("mu", "gravity.mu") * m / ca.sqrt(ca.dot(r, r))

    pot = potential(m_e, r_pe)
    rod_len, rod_rate = [], []
    for t, m, r_pa, rd_pa, r_pd, rd_pd, g_a in tanks:
        v_a = v_op + ca.cross(w, r_pa) + rd_pa
        kin = kin + 0.5 * m * ca.dot(v_a, v_a)
        mom = mom + m * v_a
        ang = ang + m * ca.cross(r_op + r_pa, v_a)
        pot = pot + potential(m, r_pa)
        r_da = r_pa - r_pd
        l, dl = U[f"l_{t.name}"], U[f"dl_{t.name}"]
        rod_len.append(ca.dot(r_da, r_da) - l * l)
        rod_rate.append(ca.dot(r_da, rd_pa - rd_pd) - l * dl)
    if v.attitude == "quaternion":
        att = ca.dot(X["q"], X["q"]) - 1
    else:
        att = ca.norm_fro(ca.mtimes(C.T, C) - ca.SX.eye(3))
    return {
        "energy": kin + pot,
        "momentum": to_inertial(mom),
        "angular_momentum": to_inertial(ang),
        "rod_length": ca.vertcat(*rod_len),
        "rod_rate": ca.vertcat(*rod_rate),
        "attitude": att,
    }
