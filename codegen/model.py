"""The verified model as CasADi functions, with the state, input and parameter layouts.

The equations come from :mod:`derivation.blocks`, the builder that the verification checks
against the step-by-step derivation of systems (1) and (2) (``sloshgen verify``: "paper-grouped
blocks = derived mass matrix / forcing / coupling", "rank-one shares = ..."). Here it runs on
:class:`CasadiOps`, an algebra over CasADi SX, so the C that ships is the formula that was
verified. The kernels keep the equations' O(N) structure (:func:`build`): the body's blocks of
(1)/(2) once, one per-pendulum function (its rank-one share, :func:`derivation.blocks.rank_one`)
mapped over the pendulums, the 6x6 solve once, each bob's acceleration (27) in a second loop.
:func:`build_flat` is the same builder in one piece, the reference the tests hold the kernels to;
they evaluate every function against the sympy derivation at random points as well.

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
from functools import cached_property
from typing import Any

import casadi as ca

from sloshgen.derivation.blocks import NO_TERMS, Pend, blocks, fold, rank_one

from . import slosh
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

    @property
    def T(self):
        return Mx(self.v.T)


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

    @staticmethod
    def dot(a, b):
        return Mx(ca.dot(a.v, b.v))

    @staticmethod
    def cross(a, b):
        return Mx(ca.cross(a.v, b.v))

    @staticmethod
    def outer(a, b):
        return Mx(ca.mtimes(a.v, b.v.T))

    @staticmethod
    def sum(items, term):
        """A plain fold, as for sympy; over no pendulums (the body's own part) zero."""
        out = fold(items, term)
        return Mx(0) if out is NO_TERMS else out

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
    """Nominal x, u, p of the vehicle, the test point of the generated kernels: at rest in its frame
    on its nominal orbit (:meth:`Vehicle.nominal_orbit`), the bobs hanging at their rest
    directions, and a thrust R that gives the vehicle a specific force of 1 m/s^2 against the
    first tank's rest direction (a thrust of the vehicle's own scale, so every term of the kernels
    is exercised); each damping rate is its tank's damping ratio at that specific force."""
    import math

    r, vel = v.nominal_orbit()
    x = {"r_op": list(r), "rho_op": list(r), "v_op": list(vel),
         "q": [1.0, 0.0, 0.0, 0.0], "C": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
         "E": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "omega": [0.0, 0.0, 0.0]}
    total = v.body_mass + sum(k.bob_mass for k in v.tanks)
    up = [-a for a in v.tanks[0].rest_direction]
    n = math.sqrt(sum(a * a for a in up))
    u = {"F_e": [0.0] * 3, "T_e": [0.0] * 3, "R": [total * NOMINAL_SPECIFIC_FORCE * a / n + 0.0 for a in up],
         "T_R": [0.0] * 3}
    J = v.body_inertia
    p = {"m_e": [v.body_mass], "rho_pe": list(v.body_com),
         "J_com": [J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2]], "g": list(v.g), "mu": [v.mu]}
    for t in v.tanks:
        x[f"r_{t.name}"] = [s + t.length * d for s, d in zip(t.suspension, t.rest_direction)]
        x[f"v_{t.name}"] = [0.0] * 3
        u.update({f"l_{t.name}": [t.length], f"dl_{t.name}": [0.0], f"ddl_{t.name}": [0.0],
                  f"vd_{t.name}": [0.0] * 3, f"ad_{t.name}": [0.0] * 3})
        p.update({f"m_{t.name}": [t.bob_mass], f"rho_pd_{t.name}": list(t.suspension)})
        p[f"c_{t.name}"] = [damping_rate(t, NOMINAL_SPECIFIC_FORCE)]
    return {"x": x, "u": u, "p": p}


#: The specific force of the kernels' test point [m/s^2] (:func:`default_values`); a scenario's own
#: forces decide its damping (sloshgen.dynamics.functions).
NOMINAL_SPECIFIC_FORCE = 1.0


def damping_rate(t, a: float) -> float:
    """c = 2 zeta omega of tank ``t``: its damping ratio at the pendulum's small-oscillation
    frequency omega = sqrt(a / l) under the specific force ``a`` [m/s^2] (the heavy-body frequency;
    SP-106's omega^2 = (a xi / R) tanh(xi h / R) for the same analog)."""
    import math

    return 2.0 * t.damping_ratio * math.sqrt(a / t.length)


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
    """Solve M x = b (b one column or several) for symmetric positive definite M by an unrolled
    LDL^T factorisation.

    M is SPD (verified: body mass matrix plus one rank-one term per bob), so LDL^T needs no
    pivoting and no square roots; unrolled for n = 6 it costs about n^3/6 multiply-adds, fewer
    than CasADi's symbolic QR, and the common subexpressions stay shared.
    """
    n = M.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    D: list[Any] = [None] * n
    inv: list[Any] = [None] * n  # 1 / D_j: six divisions instead of 21 on the solve's critical path
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        inv[j] = 1 / d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * D[k]
            L[i][j] = s * inv[j]
    cols = []
    for c in range(b.shape[1]):
        y: list[Any] = [None] * n
        for i in range(n):
            s = b[i, c]
            for k in range(i):
                s = s - L[i][k] * y[k]
            y[i] = s
        xs: list[Any] = [None] * n
        for i in reversed(range(n)):
            s = y[i] * inv[i]
            for k in range(i + 1, n):
                s = s - L[k][i] * xs[k]
            xs[i] = s
        cols.append(ca.vertcat(*xs))
    return ca.horzcat(*cols)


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
class Flat:
    """The kernels as single SX expressions in the symbols x, u, p: what symbolic consumers
    (linearisation, the optimal control's SX kernel) differentiate and substitute."""

    x: ca.SX
    u: ca.SX
    p: ca.SX
    mass_matrix: ca.SX
    mass_matrix_full: ca.SX
    forcing: ca.SX
    forcing_full: ca.SX
    xdot: ca.SX
    accelerations: ca.SX
    invariants: dict


@dataclass
class Model:
    """The verified model of a vehicle: its layouts and its kernels.

    ``functions`` are the kernels that ship (CasADi MX functions keeping the equations' O(N)
    structure: the body's part, one per-pendulum function mapped over the pendulums, the 6x6
    LDL^T solve, each bob's acceleration from the solution); ``parts`` are the SX functions they
    call. The flat SX expressions (:class:`Flat`: ``m.x``, ``m.xdot``, ...) are the same kernels
    expanded, built on first use.
    """

    vehicle: Vehicle
    layout_x: Layout
    layout_u: Layout
    layout_p: Layout

    @property
    def name(self) -> str:
        return self.vehicle.name

    @cached_property
    def _built(self) -> tuple[dict[str, ca.Function], dict[str, ca.Function]]:
        # built on first use: a command that finds its compiled code cached needs the layouts
        # only (the parts and kernels cost 0.08 s of a 0.5 s warm simulate)
        v, lx, lu, lp = self.vehicle, self.layout_x, self.layout_u, self.layout_p
        parts, frame_entries = _parts(v, lx, lu, lp)
        return _kernels(v, lx, lu, lp, parts, frame_entries), parts

    @property
    def functions(self) -> dict[str, ca.Function]:
        return self._built[0]

    @property
    def parts(self) -> dict[str, ca.Function]:
        return self._built[1]

    @cached_property
    def flat(self) -> Flat:
        x = ca.SX.sym("x", self.layout_x.size)
        u = ca.SX.sym("u", self.layout_u.size)
        p = ca.SX.sym("p", self.layout_p.size)
        fs = self.functions

        def ev(role, *args):
            return [ca.cse(e) for e in fs[role].expand().call(list(args))]

        M, Mf = ev("mass_matrix", x, p)
        f, ff = ev("rhs", x, u, p)
        (xdot,) = ev("ode", x, u, p)
        (acc,) = ev("accelerations", x, u, p)
        inv = dict(zip(fs["invariants"].name_out(), ev("invariants", x, u, p)))
        return Flat(x, u, p, M, Mf, f, ff, xdot, acc, inv)

    # the flat expressions under the names sympy.physics.mechanics uses for the same contract
    x = property(lambda self: self.flat.x)
    u = property(lambda self: self.flat.u)
    p = property(lambda self: self.flat.p)
    mass_matrix = property(lambda self: self.flat.mass_matrix)
    mass_matrix_full = property(lambda self: self.flat.mass_matrix_full)
    forcing = property(lambda self: self.flat.forcing)
    forcing_full = property(lambda self: self.flat.forcing_full)
    xdot = property(lambda self: self.flat.xdot)
    accelerations = property(lambda self: self.flat.accelerations)
    invariants = property(lambda self: self.flat.invariants)


# ----------------------------------------------------------------------------------------------
# What every pendulum shares: the frame, and how it enters a pendulum's terms
# ----------------------------------------------------------------------------------------------


@dataclass
class Frame:
    """The body's attitude C (body to inertial components), omega, v'_op (the transport velocity
    of system (2)), the position of p and gravity in the model's frame: what each pendulum's terms
    need of the rest of the vehicle. ``g`` is gravity's parameter already in the model's frame
    (uniform: the vector g, central: mu, none: empty)."""

    v: Vehicle
    C: Any
    w: Any
    v_op: Any
    r_op: Any
    g: Any
    w_x_v: Any = None  # omega x v'_op, formed once for all pendulums

    def __post_init__(self):
        if self.w_x_v is None:
            self.w_x_v = ca.cross(self.w, self.v_op)

    @property
    def body(self) -> bool:
        return self.v.frame == "body"

    def to_model(self, vb):
        """A body-fixed vector in the model's frame."""
        return vb if self.body else ca.mtimes(self.C, vb)

    def to_inertial(self, a):
        return ca.mtimes(self.C, a) if self.body else a

    def gravity_at(self, r_from_p):
        """Gravitational acceleration at a point ``r_from_p`` from p, model frame."""
        if self.v.gravity == "none":
            return ca.SX.zeros(3, 1)
        if self.v.gravity == "uniform":
            return self.g
        r = self.r_op + r_from_p
        rr = ca.dot(r, r)
        # |r|^3 as rr sqrt(rr): C's pow(rr, 1.5) was a tenth of the engine's time on the stage
        return -self.g * r / (rr * ca.sqrt(rr))

    def potential(self, m, r_from_p):
        """Gravitational potential energy of a point mass ``m`` at ``r_from_p``."""
        if self.v.gravity == "none":
            return ca.SX(0)
        r = self.r_op + r_from_p
        if self.v.gravity == "uniform":
            return -m * ca.dot(self.g, r)
        return -self.g * m / ca.sqrt(ca.dot(r, r))

    def pack(self):
        return ca.vertcat(ca.reshape(self.C, 9, 1), self.w, self.v_op, self.r_op, self.w_x_v, self.g)

    @staticmethod
    def size(v: Vehicle) -> int:
        return 21 + {"none": 0, "uniform": 3, "central": 1}[v.gravity]

    @staticmethod
    def unpack(v: Vehicle, s) -> Frame:
        return Frame(v, ca.reshape(s[0:9], 3, 3), s[9:12], s[12:15], s[15:18], s[21:], s[18:21])


@dataclass
class Bob:
    """One pendulum's quantities in the model's frame."""

    m: Any
    r_pa: Any
    rd_pa: Any
    r_pd: Any
    rd_pd: Any
    rdd_pd: Any
    l: Any
    dl: Any
    ddl: Any
    c: Any  # slosh damping rate, None without damping

    def pend(self, fr: Frame) -> Pend:
        """What :func:`derivation.blocks.blocks` needs of this pendulum (eqs. (20)-(27))."""
        g_a = fr.gravity_at(self.r_pa)
        g_bob = g_a
        if self.c is not None:
            # slosh damping, an extension beyond the paper: D = -m c (r-dot_da across the rod) on
            # the bob, -D on the tank wall at the bob. The pair is internal and has no moment, so
            # F and T keep only gravity; the bob's applied force per unit mass becomes g + D/m,
            # and the blocks' body rows receive -D through Q (g + D/m) (Q D = -D across the rod).
            g_bob = g_a - self.c * slosh.across(self.r_pa - self.r_pd, self.rd_pa - self.rd_pd)
        return Pend(m=Mx(self.m), r_pa=Mx(self.r_pa), rd_pa=Mx(self.rd_pa),
                    r_da=Mx(self.r_pa - self.r_pd), rd_da=Mx(self.rd_pa - self.rd_pd),
                    rdd_pd=Mx(self.rdd_pd), l=Mx(self.l), dl=Mx(self.dl), ddl=Mx(self.ddl),
                    g=Mx(g_bob))

    def frozen(self, fr: Frame) -> tuple:
        """The bob's share of the frozen vehicle of (20): mass, first moment and inertia about p,
        gravity force and its moment about p."""
        g_a = fr.gravity_at(self.r_pa)
        S_ = skew(self.r_pa)
        return (self.m, self.m * self.r_pa, -self.m * ca.mtimes(S_, S_), self.m * g_a,
                self.m * ca.cross(self.r_pa, g_a))


# one pendulum's slices of x, u and p, in layout order (see :func:`layouts`)
NX_BOB, NU_BOB = 6, 9


def np_bob(v: Vehicle) -> int:
    """Entries of one pendulum's slice of p: m, rho_pd (and c with damping)."""
    return 5 if v.damping else 4


def _bob(fr: Frame, xi, ui, pi) -> Bob:
    """A :class:`Bob` from one pendulum's slices of x (r_pa, v_pa), u (l, dl, ddl, vd, ad) and
    p (m, rho_pd[, c])."""
    return Bob(m=pi[0], r_pa=xi[0:3], rd_pa=xi[3:6], r_pd=fr.to_model(pi[1:4]),
               rd_pd=fr.to_model(ui[3:6]), rdd_pd=fr.to_model(ui[6:9]), l=ui[0], dl=ui[1],
               ddl=ui[2], c=pi[4] if fr.v.damping else None)


def _reduced(bl) -> tuple[ca.SX, ca.SX]:
    """The 6x6 M and the 6-vector f of blocks ``bl``; M symmetric exactly (the off-diagonal blocks
    are transposes, verified: the lower one is used for both)."""
    M = ca.vertcat(ca.horzcat(bl.M11.v, bl.M12.v), ca.horzcat(bl.M21.v, bl.M22.v))
    return ca.tril(M) + ca.tril(M, False).T, ca.vertcat(bl.f1.v, bl.f2.v)


# ----------------------------------------------------------------------------------------------
# The body's part
# ----------------------------------------------------------------------------------------------


def _body(v: Vehicle, X: dict, U: dict, param) -> tuple[Frame, dict, tuple]:
    """The frame, the body's mass properties in the model's frame (inertia about the centre of
    mass and, by parallel axes, about p) and its frozen terms (M, first, Jp, F, T) of (20)."""
    body = v.frame == "body"
    if v.attitude == "quaternion":
        C = quat_to_dcm(X["q"])
    elif body:
        C = ca.reshape(X["E"], 3, 3).T
    else:
        C = ca.reshape(X["C"], 3, 3)
    if v.gravity == "uniform":
        g = param("g", "gravity.g")
        g = ca.mtimes(C.T, g) if body else g
    elif v.gravity == "central":
        g = param("mu", "gravity.mu")
    else:
        g = ca.SX(0, 1)
    fr = Frame(v, C, X["omega"], X["v_op"], X["rho_op"] if body else X["r_op"], g)
    m_e = param("m_e", "body.mass")
    rho_pe = param("rho_pe", "body.com")
    Jv = param("J_com", "body.inertia")
    J_com_b = ca.vertcat(ca.horzcat(Jv[0], Jv[3], Jv[4]), ca.horzcat(Jv[3], Jv[1], Jv[5]),
                         ca.horzcat(Jv[4], Jv[5], Jv[2]))
    Sb = skew(rho_pe)
    J_e_b = J_com_b - m_e * ca.mtimes(Sb, Sb)  # about p, parallel axes
    to_frame = (lambda J: J) if body else (lambda J: ca.mtimes([C, J, C.T]))
    r_pe = fr.to_model(rho_pe)
    mass = {"m_e": m_e, "r_pe": r_pe, "J_e": to_frame(J_e_b), "J_com": to_frame(J_com_b)}
    g_e = fr.gravity_at(r_pe)
    F = U["F_e"] + U["R"] + m_e * g_e
    T = U["T_e"] + U["T_R"] + m_e * ca.cross(r_pe, g_e)
    return fr, mass, (m_e, m_e * r_pe, mass["J_e"], F, T)


def _blocks(fr: Frame, frozen: tuple, bobs: list[Bob]):
    """:func:`derivation.blocks.blocks` on the CasADi algebra: system (1), or (2) with the
    transport velocity v'_op in body axes."""
    M, first, Jp, F, T = frozen
    return blocks(CasadiOps, Mx(M), Mx(first), Mx(Jp), Mx(F), Mx(T), Mx(fr.w),
                  [b.pend(fr) for b in bobs], transport=Mx(fr.v_op) if fr.body else None)


def _rank_one(fr: Frame, b: Bob):
    """Bob ``b``'s share of M q = f and its coupling, :func:`derivation.blocks.rank_one`."""
    g_a = fr.gravity_at(b.r_pa)
    return rank_one(CasadiOps, Mx(fr.w), b.pend(fr), Mx(g_a) if b.c is not None else None,
                    transport=Mx(fr.w_x_v) if fr.body else None)


def _bob_acceleration(c, xi, q):
    """r-ddot_pa = e (w^T q) - [I, -S(r_pa)] q + b of :class:`derivation.blocks.RankOne`, with
    c = (e, w, b)."""
    return c[0:3] * ca.dot(c[3:9], q) - q[0:3] + ca.cross(xi[0:3], q[3:6]) + c[9:12]


def _body_rates(v: Vehicle, X: dict, fr: Frame, q):
    """The body's rows of x-dot (the kinematic rows of (1)/(2): position, attitude) with q."""
    body = v.frame == "body"
    w = fr.w
    W = skew(w)
    parts = [X["v_op"] - ca.mtimes(W, X["rho_op"]) if body else X["v_op"], q[0:3]]
    if v.attitude == "quaternion":
        qa = X["q"]
        wq = ca.vertcat(0, w)
        parts.append(0.5 * (quat_mul(qa, wq) if body else quat_mul(wq, qa)))
    elif body:
        parts.append(ca.reshape(-ca.mtimes(W, ca.reshape(X["E"], 3, 3)), 9, 1))
    else:
        parts.append(ca.reshape(ca.mtimes(W, fr.C), 9, 1))
    parts.append(q[3:6])
    return ca.vertcat(*parts)


def _bob_rates(fr: Frame, r_pa, rd_pa, rdd):
    """One bob's rows of x-dot: in body axes the relative derivatives, in inertial components
    d/dt = relative derivative + omega x (.)."""
    if fr.body:
        return ca.vertcat(rd_pa, rdd)
    W = skew(fr.w)
    return ca.vertcat(rd_pa + ca.mtimes(W, r_pa), rdd + ca.mtimes(W, rd_pa))


def _body_invariants(v: Vehicle, X: dict, fr: Frame, mass: dict) -> list:
    """The body's energy, momentum and angular momentum about o (inertial components), and the
    attitude residual."""
    m_e, r_pe, J_com = mass["m_e"], mass["r_pe"], mass["J_com"]
    v_e = fr.v_op + ca.cross(fr.w, r_pe)
    kin = 0.5 * m_e * ca.dot(v_e, v_e) + 0.5 * ca.dot(fr.w, ca.mtimes(J_com, fr.w))
    ang = m_e * ca.cross(fr.r_op + r_pe, v_e) + ca.mtimes(J_com, fr.w)
    if v.attitude == "quaternion":
        att = ca.dot(X["q"], X["q"]) - 1
    else:
        att = ca.norm_fro(ca.mtimes(fr.C.T, fr.C) - ca.SX.eye(3))
    return [kin + fr.potential(m_e, r_pe), fr.to_inertial(m_e * v_e), fr.to_inertial(ang), att]


def _bob_invariants(fr: Frame, b: Bob) -> list:
    """One bob's energy, momentum and angular momentum (inertial components), and its rod
    residuals |r_da|^2 - l^2 and r_da . r-dot_da - l l-dot."""
    v_a = fr.v_op + ca.cross(fr.w, b.r_pa) + b.rd_pa
    energy = 0.5 * b.m * ca.dot(v_a, v_a) + fr.potential(b.m, b.r_pa)
    r_da = b.r_pa - b.r_pd
    return [energy, fr.to_inertial(b.m * v_a), fr.to_inertial(b.m * ca.cross(fr.r_op + b.r_pa, v_a)),
            ca.dot(r_da, r_da) - b.l * b.l, ca.dot(r_da, b.rd_pa - b.rd_pd) - b.l * b.dl]


INVARIANTS = ("energy", "momentum", "angular_momentum", "rod_length", "rod_rate", "attitude")


# ----------------------------------------------------------------------------------------------
# The kernels
# ----------------------------------------------------------------------------------------------


def _symbols_and_body(v: Vehicle, lx: Layout, lu: Layout, lp: Layout) -> tuple:
    """The symbols x, u, p with their entries by name, and the body's frame, mass properties and
    frozen terms of :func:`_body` in them (baked parameters as constants)."""
    x, X = lx.symbols()
    u, U = lu.symbols()
    p, Pp = lp.symbols()
    defaults = default_values(v)["p"]

    def param(name, bake_key):
        return ca.SX(ca.DM(defaults[name])) if bake_key in v.bake else Pp[name]

    return (x, X, u, U, p, Pp, *_body(v, X, U, param))


def _parts(v: Vehicle, lx: Layout, lu: Layout, lp: Layout) -> tuple[dict[str, ca.Function], dict[str, list[int]]]:
    """The SX functions every kernel is assembled from: the body's part, one pendulum's part
    (called once per pendulum), the solve, the rates, the invariants and the Jacobian's local
    parts; and, per part that reads the frame s, the entries of s it reads. Each goes through
    CasADi's exact common-subexpression elimination (the builder forms some products twice)."""
    n = v.name
    x, X, u, U, p, Pp, fr, mass, frozen = _symbols_and_body(v, lx, lu, lp)
    Mb, fb = _reduced(_blocks(fr, frozen, []))
    Mb = ca.tril(Mb)
    s = fr.pack()
    frame_entries: dict[str, list[int]] = {}

    def fn(name, ins, outs, names_in, names_out):
        if "s" in names_in:
            # a part reads only some of the frame s (body axes, uniform gravity: omega, omega x v
            # and g of 24 entries): it takes those, which the loop then copies once per pendulum
            k = names_in.index("s")
            # (one entry at least: CasADi's map of an empty argument does not compile cleanly)
            used = [i for i, d in enumerate(ca.which_depends(ca.veccat(*outs), ins[k], 1, False)) if d] or [0]
            su = ca.SX.sym("s", len(used))
            full = ca.SX.zeros(ins[k].numel(), 1)  # the other entries are never read
            for j, i in enumerate(used):
                full[i] = su[j]
            outs = ca.substitute(list(outs), [ins[k]], [full])  # all at once: shared nodes stay shared
            ins = [*ins[:k], su, *ins[k + 1:]]
            frame_entries[name] = used
        return ca.Function(f"{n}_{name}", ins, [ca.cse(e) for e in outs], names_in, names_out)

    q = ca.SX.sym("q", 6)
    parts = {
        "body": fn("body", [x, u, p], [Mb, fb, s], ["x", "u", "p"], ["M", "f", "s"]),
        "body_rates": fn("body_rates", [x, u, p, q], [_body_rates(v, X, fr, q)],
                         ["x", "u", "p", "q"], ["xdot"]),
        "body_invariants": fn("body_invariants", [x, u, p], _body_invariants(v, X, fr, mass),
                              ["x", "u", "p"], ["energy", "momentum", "angular_momentum", "attitude"]),
    }
    # the LDL^T solve reads the lower triangle only: the reduced M travels as its 21 entries
    M6 = ca.SX.sym("M", ca.Sparsity.lower(6))
    f6 = ca.SX.sym("f", 6)
    parts["solve"] = fn("solve", [M6, f6], [ldl_solve(M6, f6)], ["M", "f"], ["q"])
    si = ca.SX.sym("s", Frame.size(v))
    xi, ui, pi = ca.SX.sym("x_i", NX_BOB), ca.SX.sym("u_i", NU_BOB), ca.SX.sym("p_i", np_bob(v))
    fri = Frame.unpack(v, si)
    bob = _bob(fri, xi, ui, pi)
    t = _rank_one(fri, bob)
    Mi = ca.tril(ca.vertcat(ca.horzcat(t.M11.v, t.M21.v.T), ca.horzcat(t.M21.v, t.M22.v)))
    fi = ca.vertcat(t.f1.v, t.f2.v)
    ci = ca.vertcat(t.e.v, t.w1.v, t.w2.v, t.b.v)  # what the bob's acceleration needs of it
    parts["pendulum"] = fn("pendulum", [si, xi, ui, pi], [Mi, fi, ci],
                           ["s", "x_i", "u_i", "p_i"], ["M_i", "f_i", "c_i"])
    c = ca.SX.sym("c_i", 12)
    rdd = _bob_acceleration(c, xi, q)
    parts["bob_rates"] = fn("bob_rates", [q, si, xi, c], [rdd, _bob_rates(fri, xi[0:3], xi[3:6], rdd)],
                            ["q", "s", "x_i", "c_i"], ["rdd_i", "xdot_i"])
    # A_i of r-ddot_pa = A_i q + b_i, for the block system of the mass-matrix kernel
    A = ca.horzcat(ca.mtimes(c[0:3], c[3:6].T) - ca.SX.eye(3), ca.mtimes(c[0:3], c[6:9].T) + skew(xi[0:3]))
    parts["coupling"] = fn("coupling", [xi, c], [A.T], ["x_i", "c_i"], ["A_i_T"])
    parts["bob_invariants"] = fn("bob_invariants", [si, xi, ui, pi], _bob_invariants(fri, bob),
                                 ["s", "x_i", "u_i", "p_i"],
                                 ["energy", "momentum", "angular_momentum", "rod_length", "rod_rate"])
    # The Jacobian's parts. With q fixed, r = f - M q and the state rates h(q, .) have dq = M^-1 dr
    # (M q = f differentiated), so the ODE's Jacobian is assembled from local Jacobians: the body's
    # over (x, u, p), each pendulum's over its own slices and the frame s, and one 6x6 inverse.
    r_i = fi - ca.mtimes(Mi + ca.tril(Mi, False).T, q)
    h_i = _bob_rates(fri, xi[0:3], xi[3:6], _bob_acceleration(ci, xi, q))
    jac = ca.jacobian
    parts["pendulum_jacobian"] = fn(
        "pendulum_jacobian", [q, si, xi, ui, pi],
        [jac(r_i, si), jac(r_i, xi), jac(r_i, ui), jac(r_i, pi), jac(h_i, q).T, jac(h_i, si).T,
         jac(h_i, xi), jac(h_i, ui), jac(h_i, pi)],
        ["q", "s", "x_i", "u_i", "p_i"], ["dr_ds", "dr_dx", "dr_du", "dr_dp", "dh_dq_T", "dh_ds_T",
                                          "dh_dx", "dh_du", "dh_dp"])
    r_b = fb - ca.mtimes(Mb + ca.tril(Mb, False).T, q)
    h_b = _body_rates(v, X, fr, q)
    parts["body_jacobian"] = fn(
        "body_jacobian", [q, x, u, p],
        [jac(r_b, x), jac(r_b, u), jac(r_b, p), jac(s, x), jac(s, u), jac(s, p), jac(h_b, q),
         jac(h_b, x), jac(h_b, u), jac(h_b, p)],
        ["q", "x", "u", "p"], ["dr_dx", "dr_du", "dr_dp", "ds_dx", "ds_du", "ds_dp", "dh_dq",
                               "dh_dx", "dh_du", "dh_dp"])
    parts["inverse"] = fn("inverse", [M6], [ldl_solve(M6, ca.SX.eye(6))], ["M"], ["M_inv"])
    return parts, frame_entries


def _first_offset(layout: Layout, name: str) -> int:
    return next(off for e, off in layout.offsets() if e.name == name)


def _kernels(v: Vehicle, lx: Layout, lu: Layout, lp: Layout, parts: dict,
             frame_entries: dict[str, list[int]]) -> dict[str, ca.Function]:
    """The kernels as MX functions of (x, u, p): the body's part once, the pendulum's part mapped
    over the N pendulums (a loop in the generated C, its M_i and f_i summed), M q = f solved once,
    each bob's acceleration r-ddot_pa = A_i q + b_i of (27) in a second loop. Each pendulum's
    share is the rank-one form of :func:`derivation.blocks.rank_one`."""
    n, N = v.name, v.n
    x, u, p = (ca.MX.sym(g, lay.size) for g, lay in (("x", lx), ("u", lu), ("p", lp)))
    t0 = v.tanks[0].name
    ox, ou, op = (_first_offset(lx, f"r_{t0}"), _first_offset(lu, f"l_{t0}"),
                  _first_offset(lp, f"m_{t0}"))
    kp = np_bob(v)
    Xb = ca.reshape(x[ox: ox + NX_BOB * N], NX_BOB, N)
    Ub = ca.reshape(u[ou: ou + NU_BOB * N], NU_BOB, N)
    Pb = ca.reshape(p[op: op + kp * N], kp, N)

    def mapped(part, reduce_in, reduce_out):
        f = parts[part]
        return f if N == 1 else f.map(f"{f.name()}_loop", "serial", N, reduce_in, reduce_out, {})

    def frame(part, s):
        """The entries of the frame s that part ``part`` reads."""
        return s[frame_entries[part]]

    Mb, fb, s = parts["body"](x, u, p)
    Mi, fi, c = mapped("pendulum", [0], [0, 1])(frame("pendulum", s), Xb, Ub, Pb)
    M, f = Mb + Mi, fb + fi  # M: its lower triangle
    q = parts["solve"](M, f)
    rdd, xdot_b = mapped("bob_rates", [0, 1], [])(q, frame("bob_rates", s), Xb, c)
    xdot = ca.vertcat(parts["body_rates"](x, u, p, q), ca.reshape(xdot_b, NX_BOB * N, 1))
    acc = ca.vertcat(q, ca.reshape(rdd, 3 * N, 1))
    n3 = 3 * N
    ffull = ca.vertcat(f, ca.reshape(c[9:12, :], n3, 1))
    eb, mb, hb, att = parts["body_invariants"](x, u, p)
    ei, mi, hi, rl, rr = mapped("bob_invariants", [0], [0, 1, 2])(frame("bob_invariants", s), Xb, Ub, Pb)
    inv = [eb + ei, mb + mi, hb + hi, rl.T, rr.T, att]
    # the mass matrix does not depend on u: its kernel evaluates the same parts at u = 0
    Mb0, _, s0 = parts["body"](x, ca.MX(lu.size, 1), p)
    Mi0, _, c0 = mapped("pendulum", [0], [0, 1])(frame("pendulum", s0), Xb, ca.MX(NU_BOB, N), Pb)
    M0 = Mb0 + Mi0
    M0 = M0 + ca.tril(M0, False).T
    At0 = mapped("coupling", [], [])(Xb, c0)
    Mfull0 = ca.densify(ca.vertcat(ca.horzcat(M0, ca.MX(6, n3)), ca.horzcat(-At0.T, ca.MX.eye(n3))))
    xup = ["x", "u", "p"]
    jac = _jacobian(v, (x, u, p), (ox, ou, op), (Xb, Ub, Pb), q, M, frame("pendulum_jacobian", s), parts, mapped)
    return {
        "ode_jacobian": ca.Function(f"jac_{n}_ode", [x, u, p, ca.MX.sym("out_xdot", ca.Sparsity(lx.size, 1))],
                                    jac, [*xup, "out_xdot"], ["jac_xdot_x", "jac_xdot_u", "jac_xdot_p"]),
        "mass_matrix": ca.Function(f"{n}_mass_matrix", [x, p], [M0, Mfull0], ["x", "p"], ["M", "M_full"]),
        "rhs": ca.Function(f"{n}_rhs", [x, u, p], [f, ffull], xup, ["f", "f_full"]),
        "ode": ca.Function(f"{n}_ode", [x, u, p], [xdot], xup, ["xdot"]),
        "accelerations": ca.Function(f"{n}_accelerations", [x, u, p], [acc], xup, ["acc"]),
        "invariants": ca.Function(f"{n}_invariants", [x, u, p], inv, xup, list(INVARIANTS)),
    }


def _jacobian(v: Vehicle, z, offsets, slices, q, M, s, parts, mapped) -> list:
    """d x-dot / d(x, u, p) from the parts' local Jacobians (see :func:`_parts`): dq = M^-1 dr with
    r = f - M q at the solution q; each pendulum's rows are its dh/dq dq plus its own local terms.
    The work is linear in N but for the rows of the bobs' accelerations, which are dense (every
    bob feels every input through q): the output's own size."""
    N = v.n
    x, u, p = z
    Xb, Ub, Pb = slices
    Rb = parts["body_jacobian"](q, x, u, p)
    dr_b, ds, dh_dq_b, dh_b = Rb[0:3], Rb[3:6], Rb[6], Rb[7:10]
    Pj = mapped("pendulum_jacobian", [0, 1], [0])(q, s, Xb, Ub, Pb)
    dr_ds, dr_loc, G, H, dh_loc = Pj[0], Pj[1:4], Pj[4].T, Pj[5].T, Pj[6:9]
    Minv = parts["inverse"](M)
    out = []
    for k, (zk, off) in enumerate(zip(z, offsets)):
        nz, w = zk.size1(), dr_loc[k].size2()
        tail = nz - off - w

        def place(blk, rows):
            return ca.horzcat(ca.MX(rows, off), blk, ca.MX(rows, tail))

        dr = dr_b[k] + ca.mtimes(dr_ds, ds[k]) + place(dr_loc[k], 6)
        dq = ca.mtimes(Minv, dr)
        # the map stacks the pendulums' local blocks side by side; block-diagonal, the same
        # non-zeros are in the same order (column-major, one block per column)
        local = ca.sparsity_cast(dh_loc[k], ca.diagcat(*[parts["pendulum_jacobian"].sparsity_out(6 + k)] * N))
        rows_b = ca.mtimes(dh_dq_b, dq) + dh_b[k]
        rows_i = ca.mtimes(G, dq) + ca.mtimes(H, ds[k]) + place(local, NX_BOB * N)
        out.append(ca.vertcat(rows_b, rows_i))
    return out


def build(v: Vehicle) -> Model:
    """The verified model of systems (1)/(2) for vehicle ``v``: layouts and kernels."""
    return Model(v, *layouts(v))


def build_flat(v: Vehicle) -> Flat:
    """The same builder in one piece: :func:`derivation.blocks.blocks` called once with all N
    pendulums, M q = f solved, every output one SX expression (the form the kernels had before
    they were split per pendulum). The tests hold the structured kernels of :func:`build` to it:
    the split rests on (20)'s blocks being sums of one term per pendulum."""
    lx, lu, lp = layouts(v)
    x, X, u, U, p, Pp, fr, mass, frozen = _symbols_and_body(v, lx, lu, lp)
    bobs = []
    for t in v.tanks:
        k = t.name
        bobs.append(_bob(fr, ca.vertcat(X[f"r_{k}"], X[f"v_{k}"]),
                         ca.vertcat(U[f"l_{k}"], U[f"dl_{k}"], U[f"ddl_{k}"], U[f"vd_{k}"], U[f"ad_{k}"]),
                         ca.vertcat(Pp[f"m_{k}"], Pp[f"rho_pd_{k}"], *([Pp[f"c_{k}"]] if v.damping else []))))
        frozen = tuple(a + b for a, b in zip(frozen, bobs[-1].frozen(fr)))
    bl = _blocks(fr, frozen, bobs)
    M, f = _reduced(bl)
    A = [ca.horzcat(a1.v, a2.v) for a1, a2 in bl.A]
    b = [bi.v for bi in bl.b]
    n3 = 3 * v.n
    Mfull = ca.vertcat(ca.horzcat(M, ca.SX.zeros(6, n3)), ca.horzcat(-ca.vertcat(*A), ca.SX.eye(n3)))
    q = ldl_solve(M, f)
    rdd = [ca.mtimes(Ai, q) + bi for Ai, bi in zip(A, b)]
    xdot = ca.vertcat(_body_rates(v, X, fr, q), *[_bob_rates(fr, bo.r_pa, bo.rd_pa, r) for bo, r in zip(bobs, rdd)])
    eb, mb, hb, att = _body_invariants(v, X, fr, mass)
    per = [_bob_invariants(fr, bo) for bo in bobs]
    inv = {"energy": eb + sum(c[0] for c in per), "momentum": mb + sum(c[1] for c in per),
           "angular_momentum": hb + sum(c[2] for c in per),
           "rod_length": ca.vertcat(*[c[3] for c in per]), "rod_rate": ca.vertcat(*[c[4] for c in per]),
           "attitude": att}
    return Flat(x, u, p, M, Mfull, f, ca.vertcat(f, *b), xdot, ca.vertcat(q, *rdd), inv)
