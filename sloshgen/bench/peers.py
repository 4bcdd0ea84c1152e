"""Peer implementations of the same physics, and the common form their answers are compared in.

The physics: a free rigid body (the vehicle without propellant) carrying N spherical pendulums of
fixed length with point bobs on fixed suspension points, in uniform gravity, no applied forces.
Every implementation is given the same physical state and returns, in body axes:

* ``vdot``: the derivative of the body components of the velocity of p (v-dot'_op of system (2)),
* ``wdot``: the derivative of the body components of the angular velocity,
* ``rdd``: each bob's acceleration relative to the body (relative second derivative of r_pa).

Peers: Pinocchio (``pin``: free-flyer root, one spherical joint per pendulum, ``aba``), MuJoCo
(free joint, ball joints, ``mj_forward``), and sympy.physics.mechanics / PyDy (Kane's method in
minimal coordinates: Euler angles for the body, two angles per pendulum, PyDy's generated ODE
function with its linear solve). A point bob on a spherical joint has no inertia about its rod,
which makes the joint-space mass matrix singular; the peers get a tiny inertia
``AXIAL * m * l^2`` (isotropic, about the bob) to stay regular. It adds a twist mode that the
state never excites (zero twist rate) and perturbs the accelerations by O(AXIAL); the agreement
reported is measured with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AXIAL = 1e-9


@dataclass
class Physical:
    """A state in physical terms; all vectors in body axes unless said otherwise."""

    C: np.ndarray  # body -> inertial
    r_p: np.ndarray  # inertial position of p
    v_b: np.ndarray  # velocity of p, body components
    w_b: np.ndarray  # angular velocity, body components
    d: list[np.ndarray]  # unit rod directions r_da / l
    w_rel: list[np.ndarray]  # rod angular velocities relative to the body, perpendicular to d


@dataclass
class Params:
    m_e: float
    rho_pe: np.ndarray
    J_com: np.ndarray  # 3x3
    g: np.ndarray  # inertial
    m: list[float]
    rho_pd: list[np.ndarray]
    l: list[float]
    n: list[np.ndarray]  # rest directions


def params_of(v, g=(0.0, 0.0, -9.81)) -> Params:
    return Params(v.body_mass, np.array(v.body_com), np.array(v.body_inertia), np.array(g),
                  [t.bob_mass for t in v.tanks], [np.array(t.suspension) for t in v.tanks],
                  [t.length for t in v.tanks], [np.array(t.rest_direction) for t in v.tanks])


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def random_state(P: Params, rng) -> Physical:
    ds, ws = [], []
    for n in P.n:
        while True:  # within 60 deg of rest, away from the peers' angle singularities
            d = n + 0.6 * rng.normal(size=3)
            d /= np.linalg.norm(d)
            if d @ n > 0.5:
                break
        w = rng.normal(size=3)
        ds.append(d)
        ws.append(w - (w @ d) * d)
    # the angle ranges keep PyDy's z-y-x Euler angles away from gimbal lock
    yaw, pitch, roll = rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 1.0), rng.uniform(-math.pi, math.pi)
    C = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    return Physical(C, rng.normal(size=3), rng.normal(size=3), 0.5 * rng.normal(size=3), ds, ws)


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-12:  # opposite: half a turn about an axis perpendicular to a
        e = np.cross(a, [0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
        e /= np.linalg.norm(e)
        return 2 * np.outer(e, e) - np.eye(3)
    S = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + S + S @ S / (1 + c)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    return np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                     (R[1, 0] - R[0, 1]) / (4 * w)])


def relative_acc(R: np.ndarray, alpha_child: np.ndarray, w_rel: np.ndarray, r_da: np.ndarray):
    """Relative acceleration of the bob from a spherical joint's angular acceleration (child axes)."""
    return np.cross(R @ alpha_child, r_da) + np.cross(w_rel, np.cross(w_rel, r_da))


# ----------------------------------------------------------------------------------------------
# sloshgen (the compiled kernel, body axes, DCM)
# ----------------------------------------------------------------------------------------------


class Sloshgen:
    name = "sloshgen"

    def __init__(self, m, ode, P: Params):
        from sloshgen.codegen.model import default_values, pack

        self.m, self.ode, self.P = m, ode, P
        lay = m.layout_x
        self.off = {e.name: o for e, o in lay.offsets()}
        d = default_values(m.vehicle)
        u = {k: [0.0] * len(val) for k, val in d["u"].items()}
        for t in m.vehicle.tanks:
            u[f"l_{t.name}"] = [t.length]
        self.u = np.array(pack(m.layout_u, u))
        pv = dict(d["p"], g=list(P.g))
        self.p = np.array(pack(m.layout_p, pv))

    def state(self, s: Physical) -> np.ndarray:
        x = np.zeros(self.m.layout_x.size)
        o = self.off
        x[o["rho_op"]:o["rho_op"] + 3] = s.C.T @ s.r_p
        x[o["v_op"]:o["v_op"] + 3] = s.v_b
        x[o["E"]:o["E"] + 9] = s.C.T.reshape(-1, order="F")
        x[o["omega"]:o["omega"] + 3] = s.w_b
        for k, t in enumerate(self.m.vehicle.tanks):
            r_da = self.P.l[k] * s.d[k]
            x[o[f"r_{t.name}"]:o[f"r_{t.name}"] + 3] = self.P.rho_pd[k] + r_da
            x[o[f"v_{t.name}"]:o[f"v_{t.name}"] + 3] = np.cross(s.w_rel[k], r_da)
        return x

    def accelerations(self, s: Physical):
        xd = np.array(self.ode(self.state(s), self.u, self.p)).ravel()
        o = self.off
        return (xd[o["v_op"]:o["v_op"] + 3], xd[o["omega"]:o["omega"] + 3],
                [xd[o[f"v_{t.name}"]:o[f"v_{t.name}"] + 3] for t in self.m.vehicle.tanks])


# ----------------------------------------------------------------------------------------------
# Pinocchio
# ----------------------------------------------------------------------------------------------


class Pinocchio:
    name = "pinocchio"

    def __init__(self, P: Params):
        import pinocchio as pin

        self.pin, self.P = pin, P
        model = pin.Model()
        model.gravity = pin.Motion(np.concatenate([P.g, np.zeros(3)]))
        root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
        model.appendBodyToJoint(root, pin.Inertia(P.m_e, P.rho_pe, P.J_com), pin.SE3.Identity())
        for k in range(len(P.m)):
            j = model.addJoint(root, pin.JointModelSpherical(), pin.SE3(np.eye(3), P.rho_pd[k]), f"p{k}")
            I = AXIAL * P.m[k] * P.l[k] ** 2 * np.eye(3)
            model.appendBodyToJoint(j, pin.Inertia(P.m[k], P.l[k] * P.n[k], I), pin.SE3.Identity())
        self.model, self.data = model, model.createData()
        self.tau = np.zeros(model.nv)

    def coordinates(self, s: Physical):
        q = [s.r_p, _xyzw(quat_wxyz(s.C))]
        v = [s.v_b, s.w_b]
        self.R = []
        for k in range(len(self.P.m)):
            R = min_rotation(self.P.n[k], s.d[k])
            self.R.append(R)
            q.append(_xyzw(quat_wxyz(R)))
            v.append(R.T @ s.w_rel[k])
        return np.concatenate(q), np.concatenate(v)

    def call(self, q, v):
        return self.pin.aba(self.model, self.data, q, v, self.tau)

    def accelerations(self, s: Physical):
        q, v = self.coordinates(s)
        a = np.array(self.call(q, v))
        rdd = [relative_acc(self.R[k], a[6 + 3 * k: 9 + 3 * k], s.w_rel[k], self.P.l[k] * s.d[k])
               for k in range(len(self.P.m))]
        return a[0:3], a[3:6], rdd


def _xyzw(q):
    return np.array([q[1], q[2], q[3], q[0]])


# ----------------------------------------------------------------------------------------------
# MuJoCo
# ----------------------------------------------------------------------------------------------


def mujoco_xml(P: Params) -> str:
    J = P.J_com
    bobs = []
    for k in range(len(P.m)):
        e = AXIAL * P.m[k] * P.l[k] ** 2
        pos = P.l[k] * P.n[k]
        bobs.append(f'<body name="p{k}" pos="{_f(P.rho_pd[k])}"><joint type="ball" damping="0" armature="0"/>'
                    f'<inertial pos="{_f(pos)}" mass="{float(P.m[k])!r}" diaginertia="{_f([e, e, e])}"/></body>')
    return (f'<mujoco><option gravity="{_f(P.g)}" timestep="0.001"><flag contact="disable" '
            f'constraint="disable" energy="disable"/></option>'
            f'<compiler inertiafromgeom="false" balanceinertia="false" boundmass="0" boundinertia="0"/>'
            f'<worldbody><body name="body"><freejoint/>'
            f'<inertial pos="{_f(P.rho_pe)}" mass="{float(P.m_e)!r}" fullinertia="'
            f'{_f([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])}"/>{"".join(bobs)}'
            f'</body></worldbody></mujoco>')


def _f(v) -> str:
    return " ".join(repr(float(a)) for a in v)


class MuJoCo:
    name = "mujoco"

    def __init__(self, P: Params):
        import mujoco

        self.mj, self.P = mujoco, P
        self.xml = mujoco_xml(P)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)

    def coordinates(self, s: Physical):
        q = [s.r_p, quat_wxyz(s.C)]
        v = [s.C @ s.v_b, s.w_b]
        self.R = []
        for k in range(len(self.P.m)):
            R = min_rotation(self.P.n[k], s.d[k])
            self.R.append(R)
            q.append(quat_wxyz(R))
            v.append(R.T @ s.w_rel[k])
        return np.concatenate(q), np.concatenate(v)

    def call(self, q, v):
        self.data.qpos[:] = q
        self.data.qvel[:] = v
        self.mj.mj_forward(self.model, self.data)
        return self.data.qacc

    def accelerations(self, s: Physical):
        q, v = self.coordinates(s)
        a = np.array(self.call(q, v))
        vdot = s.C.T @ a[0:3] - np.cross(s.w_b, s.v_b)
        rdd = [relative_acc(self.R[k], a[6 + 3 * k: 9 + 3 * k], s.w_rel[k], self.P.l[k] * s.d[k])
               for k in range(len(self.P.m))]
        return vdot, a[3:6], rdd


# ----------------------------------------------------------------------------------------------
# sympy.physics.mechanics / PyDy: Kane's method in minimal coordinates
# ----------------------------------------------------------------------------------------------


class PyDy:
    """Body: position of p in N and z-y-x Euler angles; speeds: body components of v_p and omega.
    Pendulum k: angles (a, b) with A_k = B Ry(a) Rz(b) and r_da = l A_k.x (rest along B.x rotated
    to the rest direction n_k). PyDy's ``generate_ode_function`` (lambdify backend) solves
    M u-dot = f numerically at every call."""

    name = "pydy"

    def __init__(self, P: Params):
        import sympy as sp
        from pydy.codegen.ode_function_generators import generate_ode_function
        from sympy.physics import mechanics as me

        self.P = P
        n = len(P.m)
        N = me.ReferenceFrame("N")
        q = me.dynamicsymbols(f"q0:{6 + 2 * n}")
        u = me.dynamicsymbols(f"u0:{6 + 2 * n}")
        B = me.ReferenceFrame("B")
        B.orient_body_fixed(N, (q[3], q[4], q[5]), "zyx")
        w_from_q = B.ang_vel_in(N)
        B.set_ang_vel(N, u[3] * B.x + u[4] * B.y + u[5] * B.z)
        O = me.Point("O")
        O.set_vel(N, 0)
        Pp = O.locatenew("P", q[0] * N.x + q[1] * N.y + q[2] * N.z)
        Pp.set_vel(N, u[0] * B.x + u[1] * B.y + u[2] * B.z)
        vP_from_q = q[0].diff() * N.x + q[1].diff() * N.y + q[2].diff() * N.z
        kd = [(vP_from_q - Pp.vel(N)).dot(e) for e in (N.x, N.y, N.z)]
        kd += [(w_from_q - B.ang_vel_in(N)).dot(e) for e in (B.x, B.y, B.z)]
        G = me.Point("G")
        G.set_pos(Pp, sum((P.rho_pe[i] * e for i, e in enumerate((B.x, B.y, B.z))), 0 * B.x))
        G.v2pt_theory(Pp, N, B)
        I = me.inertia(B, P.J_com[0, 0], P.J_com[1, 1], P.J_com[2, 2], P.J_com[0, 1], P.J_com[1, 2],
                       P.J_com[0, 2])
        bodies = [me.RigidBody("body", G, B, P.m_e, (I, G))]
        g = sum((P.g[i] * e for i, e in enumerate((N.x, N.y, N.z))), 0 * N.x)
        loads = [(G, P.m_e * g)]
        self.rda_exprs = []
        t = me.dynamicsymbols._t
        for k in range(n):
            Rn = min_rotation(np.array([1.0, 0, 0]), P.n[k])  # B.x -> rest direction
            Bn = me.ReferenceFrame(f"Bn{k}")
            Bn.orient_dcm(B, sp.Matrix(Rn.T))
            if np.max(np.abs(np.array(Bn.x.to_matrix(B), dtype=float).ravel() - P.n[k])) > 1e-12:
                raise RuntimeError("rest frame orientation convention")
            A = me.ReferenceFrame(f"A{k}")
            a, b = q[6 + 2 * k], q[7 + 2 * k]
            A.orient_body_fixed(Bn, (a, b, 0), "yzx")
            D = Pp.locatenew(f"D{k}", sum((P.rho_pd[k][i] * e for i, e in enumerate((B.x, B.y, B.z))),
                                          0 * B.x))
            Q = D.locatenew(f"Q{k}", P.l[k] * A.x)
            kd += [a.diff() - u[6 + 2 * k], b.diff() - u[7 + 2 * k]]
            Q.set_vel(N, Q.pos_from(O).dt(N))
            bodies.append(me.Particle(f"bob{k}", Q, P.m[k]))
            loads.append((Q, P.m[k] * g))
            self.rda_exprs.append(Q.pos_from(D).to_matrix(B))
        self.q, self.u, self.n = q, u, n
        KM = me.KanesMethod(N, q_ind=q, u_ind=u, kd_eqs=kd)
        KM.kanes_equations(bodies, loads)
        self.KM = KM
        self.rhs = generate_ode_function(KM.forcing_full, q, u, [], mass_matrix=KM.mass_matrix_full,
                                         generator="lambdify", linear_sys_solver="numpy")
        self.rda_fns = []
        for k in range(n):
            a, b = q[6 + 2 * k], q[7 + 2 * k]
            r = self.rda_exprs[k]
            J = r.jacobian([a, b])
            da, db = sp.symbols("da db")
            Jd = J.diff(t).subs({a.diff(t): da, b.diff(t): db})
            fixed = Jd * sp.Matrix([da, db])
            sa, sb = sp.symbols("sa sb")
            sub = {a: sa, b: sb}
            self.rda_fns.append((sp.lambdify([sa, sb], J.subs(sub), "numpy"),
                                 sp.lambdify([sa, sb, da, db], fixed.subs(sub), "numpy")))

    def coordinates(self, s: Physical):
        yaw = math.atan2(s.C[1, 0], s.C[0, 0])
        pitch = -math.asin(max(-1.0, min(1.0, s.C[2, 0])))
        roll = math.atan2(s.C[2, 1], s.C[2, 2])
        qs = list(s.r_p) + [yaw, pitch, roll]
        us = list(s.v_b) + list(s.w_b)
        for k in range(self.n):
            Rn = min_rotation(np.array([1.0, 0, 0]), self.P.n[k])
            t = Rn.T @ s.d[k]  # the rod direction in the rest frame: A.x = Ry(a) Rz(b) x
            b = math.asin(max(-1.0, min(1.0, t[1])))
            a = math.atan2(-t[2], t[0])
            J = np.array(self.rda_fns[k][0](a, b), dtype=float)
            rd = np.cross(s.w_rel[k], self.P.l[k] * s.d[k])
            ab = np.linalg.lstsq(J, rd, rcond=None)[0]
            qs += [a, b]
            us += list(ab)
        return np.array(qs + us)

    def call(self, x):
        return self.rhs(x, 0.0)

    def accelerations(self, s: Physical):
        x = self.coordinates(s)
        nq = 6 + 2 * self.n
        ud = np.array(self.call(x))[nq:]
        rdd = []
        for k in range(self.n):
            a, b = x[6 + 2 * k], x[7 + 2 * k]
            da, db = x[nq + 6 + 2 * k], x[nq + 7 + 2 * k]
            J = np.array(self.rda_fns[k][0](a, b), dtype=float)
            fixed = np.array(self.rda_fns[k][1](a, b, da, db), dtype=float).ravel()
            rdd.append(J @ ud[6 + 2 * k: 8 + 2 * k] + fixed)
        return ud[0:3], ud[3:6], rdd


def agreement(ref, other) -> float:
    """Largest difference between two answers, relative to the largest magnitude in ``ref``."""
    a = np.concatenate([ref[0], ref[1]] + list(ref[2]))
    b = np.concatenate([other[0], other[1]] + list(other[2]))
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(a))))
