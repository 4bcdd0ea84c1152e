"""Linear models on the constraint manifold: ``sloshgen linearize``.

The Cartesian model is not linearised by a plain Jacobian: each bob has 6 states for 4 degrees of
freedom (|r_da| = l and r_da . r-dot_da = l l-dot, eqs. (21)-(27)) and the direction cosines 9
states for 3, so ``jac_<model>_ode`` at an equilibrium carries zero and constraint-drift
eigenvalues that are not motions. Here the state is parametrised exactly on the manifold,

    x = phi(z),  z = (dtheta (3), domega (3), dv (3), per tank (alpha, beta, alpha-dot, beta-dot)),

with the attitude C = C* R(dtheta) (a body-fixed rotation, R from the quaternion (1, dtheta/2);
C* the condition's attitude),
omega = domega and v'_op = dv in body axes, and each bob on its sphere,
r_da = l (n + alpha e1 + beta e2) / sqrt(1 + alpha^2 + beta^2), r-dot_da its time derivative,
n the direction the bob hangs in (against the specific force of the thrust; the tank's rest
direction without one) and (e1, e2) perpendicular to it (body y and z for n = -x). The reduced
dynamics z-dot = T(z)^+ f(phi(z), u(w), p), T = d phi / d z, are exact on the manifold; A and B are
their Jacobians at z = 0 by CasADi's algorithmic differentiation of the model's SX expressions.

Simplifications, stated: a condition freezes its scenario at one time (mass properties, lengths,
suspension points, thrust, damping at that time; l-dot = l-ddot = 0); the position of p is not a
coordinate (held where the condition is: its own ``position`` and ``attitude_deg``, else its
scenario's initial ones, else the vehicle's nominal orbit; gravity and its gradient are taken
there, so gravity gradients of a displaced vehicle are left out),
and the nominal v'_op is zero (the motion does not depend on it: Galilean invariance); the model is
linearised in body axes (system (2)) whatever the vehicle's frame.

Outputs: A, B, C, D with named states, inputs and outputs (``linear.npz``, ``linear.mat``), the
modes (frequency, damping ratio, participation of the attitude and of each tank), a pole map and
Bode plots from the gimbal pitch angle to the pitch rate and to each tank's deflection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.codegen import slosh
from sloshgen.codegen.model import Model, quat_mul, quat_to_dcm

from . import kernels as kern
from .dynamics import initial_attitude, offsets, program_sx, scenario_functions, thrust_body
from .dynamics.attitude import dcm_from_euler_321, quat_from_dcm
from .errors import RunError
from .loop import closed_loop, participation
from .mission import Mission
from .mission.conditions import Condition, ConditionError
from .plotting import pyplot, save
from .staging import Owner, Staging, inputs_digest, json_text, vehicle_id

#: Residual rates of a condition (rad/s^2, 1/s^2 and rad/s), over its specific force (at least 1
#: m/s^2), above which it is not an equilibrium. The bobs are trimmed along the local specific
#: force, gravity gradient included (:func:`hang_directions`); what stays is the gravity-gradient
#: torque of masses off the axis in orbit (4e-8 for a 30 kg tank 0.6 m off the axis in low orbit),
#: reported as the trim's residual. A deflected gimbal or a thrust line off the centre of mass
#: leaves 1e-4 to 1e-2.
EQUILIBRIUM_TOL = 1e-6


@dataclass
class Linearization:
    """A, B, C, D of the reduced model at a condition, with names, the modes and what it is."""

    condition: Condition
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    acceleration: np.ndarray  # the steady specific force of the condition, body axes, m/s^2
    modes: list[dict]
    T: np.ndarray  # the tangent basis d phi / d z at the condition (rows: the model's states)
    x0: np.ndarray  # the condition's state, inputs and parameters
    u0: np.ndarray
    p0: np.ndarray
    model: Model
    trim_residual: float = 0.0  # the condition's residual rates over the specific force (the trim's)
    attitude: np.ndarray = field(default_factory=lambda: np.eye(3))  # C* (body -> inertial) at the condition
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))  # of p, inertial axes, m
    closed: Any = None  # the scenario's controller closing the loop: a sloshgen.loop.ClosedLoop

    def state_space(self):
        """The model as a python-control ``StateSpace`` with named signals."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, states=self.states, inputs=self.inputs,
                          outputs=self.outputs, name=self.condition.name)

    def frequency_response(self, w: np.ndarray) -> np.ndarray:
        """G(j w) for every output and input: (len(w), outputs, inputs)."""
        n = self.A.shape[0]
        return np.array([self.C @ np.linalg.solve(1j * wk * np.eye(n) - self.A, self.B) + self.D
                         for wk in w])

    def text(self) -> str:
        c = self.condition
        a = float(np.linalg.norm(self.acceleration))
        lines = [f"condition {c.name}: scenario {c.scenario} at t = {c.time:g} s"
                 + (f" ({c.description})" if c.description else ""),
                 f"  {len(self.states)} states on the constraint manifold (3 attitude, 3 rate, 3 velocity, "
                 f"4 per pendulum), {len(self.inputs)} inputs, {len(self.outputs)} outputs; "
                 f"steady specific force {a:.4g} m/s^2; trim residual {self.trim_residual:.1e} of it",
                 f"  {'mode':<6} {'freq [Hz]':>10} {'damping':>10}  participation"]
        for k, md in enumerate(self.modes):
            part = ", ".join(f"{n} {v:.2f}" for n, v in md["participation"].items() if v >= 0.01)
            zeta = md["damping_ratio"] if abs(md["damping_ratio"]) > 1e-12 else 0.0  # not -0, not -6e-17
            lines.append(f"  {k + 1:<6} {md['frequency_hz']:>10.5g} {zeta:>10.4g}  {part}")
        zero = sum(1 for ev in np.linalg.eigvals(self.A) if abs(ev) < 1e-7)
        lines.append(f"  {zero} zero eigenvalue(s): rigid-body motions without restoring force")
        if self.closed is not None:
            lines.append(self.closed.text())
        return "\n".join(lines)

    def write(self, out: str | Path, plots: bool = True) -> list[str]:
        """``linear.npz``, ``linear.mat``, ``modes.json`` and the plots, all or nothing."""
        from scipy.io import savemat

        arrays = {"A": self.A, "B": self.B, "C": self.C, "D": self.D,
                  "states": np.array(self.states), "inputs": np.array(self.inputs),
                  "outputs": np.array(self.outputs)}
        if self.closed is not None:  # the discrete closed loop x_{j+1} = A_closed x_j, and the loop opened
            cl = self.closed  # at the actuator: x_{j+1} = A_open x_j + B_open c_j, controller's c = C_open x_j
            arrays.update(A_closed=cl.A, A_open=cl.open_loop[0], B_open=cl.open_loop[1], C_open=cl.open_loop[2],
                          closed_states=np.array(cl.state_names), period=np.array(cl.period))
        owner = Owner("linearize", f"condition {self.condition.name}",
                      inputs_digest(replace(self.model.vehicle, source=""), self.condition),
                      vehicle=vehicle_id(self.model.vehicle))
        staged = Staging(out, owner)
        with staged as stage:
            np.savez(str(stage / "linear.npz"), **arrays)  # type: ignore[arg-type]  # (numpy's stub: allow_pickle)
            savemat(stage / "linear.mat", {k: (np.array(v, dtype=object) if v.dtype.kind == "U" else v)
                                           for k, v in arrays.items()})
            doc = {"condition": self.condition.__dict__, "acceleration_m_s2": self.acceleration.tolist(),
                   "trim_residual": self.trim_residual,
                   "states": self.states, "inputs": self.inputs, "outputs": self.outputs,
                   "modes": self.modes}
            (stage / "modes.json").write_text(json_text(doc), encoding="utf-8")
            if self.closed is not None:
                (stage / "closed_loop.json").write_text(json_text(self.closed.as_dict()), encoding="utf-8")
            if plots:
                self._plots(stage)
                if self.closed is not None:
                    self._loop_plots(stage)
        return staged.names

    def _plots(self, out: Path) -> None:
        plt = pyplot()

        ev = np.linalg.eigvals(self.A)
        fig, ax = plt.subplots(figsize=(6, 5))
        ax.plot(ev.real, ev.imag, "x", ms=9)
        ax.axvline(0, color="k", lw=0.6)
        ax.set_xlabel("Re [1/s]")
        ax.set_ylabel("Im [rad/s]")
        ax.set_title(f"poles, condition {self.condition.name}")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, out / "poles.png", dpi=100)
        # from the gimbal pitch angle of a burn; else (a thrust given as inputs.R, a coast) from the
        # external pitch moment: every condition gets its Bode plot
        src = "gimbal_pitch" if "gimbal_pitch" in self.inputs else "T_e_y"
        what = "gimbal pitch" if src == "gimbal_pitch" else "pitch moment T_e,y"
        j = self.inputs.index(src)
        w = np.logspace(-2, 2, 800)
        G = self.frequency_response(w)
        rows = [self.outputs.index("omega_y")] + [i for i, o in enumerate(self.outputs) if o.endswith("defl_z")]
        fig, ax = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        for i in rows:
            ax[0].loglog(w / (2 * math.pi), np.abs(G[:, i, j]), label=f"{self.outputs[i]} / {what}")
            ax[1].semilogx(w / (2 * math.pi), np.degrees(np.unwrap(np.angle(G[:, i, j]))))
        for md in self.modes:
            if md["frequency_hz"] > 0:
                for a in ax:
                    a.axvline(md["frequency_hz"], color="0.7", lw=0.6, ls="--")
        ax[0].set_ylabel("|G| [deg/s, deg per rad]" if src == "gimbal_pitch" else "|G| [deg/s, deg per N m]")
        ax[0].legend(fontsize=8)
        ax[1].set_ylabel("phase [deg]")
        ax[1].set_xlabel("frequency [Hz]")
        ax[0].set_title(f"Bode from the {what}, condition {self.condition.name}")
        fig.tight_layout()
        save(fig, out / "bode.png", dpi=100)


    def _loop_plots(self, out: Path) -> None:
        """The closed loop's poles in the z plane and as s = ln(z) / T (where the slow poles near z = 1
        separate: left of the axis stable), and the Bode and Nichols plots of each loop gain L_i."""
        plt = pyplot()

        cl = self.closed
        ev = np.linalg.eigvals(cl.A)
        fig, ax = plt.subplots(1, 2, figsize=(12, 6))
        th = np.linspace(0, 2 * math.pi, 400)
        ax[0].plot(np.cos(th), np.sin(th), color="k", lw=0.6)
        bad = np.abs(ev) > 1.0 + 1e-6
        ax[0].plot(ev.real[~bad], ev.imag[~bad], "x", ms=9)
        ax[0].plot(ev.real[bad], ev.imag[bad], "rx", ms=11, label="outside |z| = 1")
        ax[0].set_aspect("equal")
        ax[0].set_xlabel("Re z")
        ax[0].set_ylabel("Im z")
        ax[0].set_title(f"closed-loop poles (z), condition {self.condition.name}")
        s = np.log(ev[np.abs(ev) > 1e-12].astype(complex)) / cl.period
        near = np.abs(s) < 2 * math.pi * 2.0  # the slosh and rigid-body band: below 2 Hz
        sb = s[near].real > 1e-6 / cl.period
        ax[1].plot(s[near].real[~sb], s[near].imag[~sb] / (2 * math.pi), "x", ms=9)
        ax[1].plot(s[near].real[sb], s[near].imag[sb] / (2 * math.pi), "rx", ms=11, label="unstable")
        ax[1].axvline(0, color="k", lw=0.6)
        ax[1].set_xlabel("Re s [1/s]")
        ax[1].set_ylabel("Im s / 2 pi [Hz]")
        ax[1].set_title("s = ln(z) / T, modes below 2 Hz")
        for a in ax:
            a.grid(alpha=0.3)
            if bad.any():
                a.legend(fontsize=8)
        fig.tight_layout()
        save(fig, out / "closed_loop_poles.png", dpi=100)
        w = 2 * math.pi * np.logspace(-3, math.log10(0.5 / cl.period), 800)
        fig, ax = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        for i in cl.channels:
            L = cl.frequency_response(i, w)
            ax[0].semilogx(w / (2 * math.pi), 20 * np.log10(np.abs(L)), label=f"L_{'xyz'[i]}")
            # in (-360, 0]: a lightly damped slosh pole and its zero swing the phase by 180 deg and back,
            # which unwrapping would turn into a turn of 360
            ax[1].semilogx(w / (2 * math.pi), -np.mod(-np.degrees(np.angle(L)), 360.0))
        for md in self.modes:
            if md["frequency_hz"] > 0:
                for a in ax:
                    a.axvline(md["frequency_hz"], color="0.7", lw=0.6, ls="--")
        ax[0].axhline(0, color="k", lw=0.6)
        ax[1].axhline(-180, color="k", lw=0.6)
        ax[0].set_ylabel("|L| [dB]")
        ax[0].legend(fontsize=8)
        ax[1].set_ylabel("phase [deg]")
        ax[1].set_xlabel("frequency [Hz] (dashed: the open-loop plant's modes)")
        ax[0].set_title(f"loop gains broken at the actuator, condition {self.condition.name}")
        fig.tight_layout()
        save(fig, out / "loop_bode.png", dpi=100)
        # Nichols: gain against phase, the critical point (-180 deg, 0 dB) marked, the margins'
        # distance to it read off directly
        fig, ax = plt.subplots(figsize=(7, 6))
        for i in cl.channels:
            L = cl.frequency_response(i, w)
            ax.plot(-np.mod(-np.degrees(np.angle(L)), 360.0), 20 * np.log10(np.abs(L)), ".", ms=2.5,
                    label=f"L_{'xyz'[i]}")
        ax.plot([-180.0], [0.0], "r+", ms=14, mew=2, label="critical point")
        ax.set_xlim(-360.0, 0.0)
        ax.set_xlabel("phase [deg]")
        ax.set_ylabel("|L| [dB]")
        ax.set_title(f"Nichols chart of the loop gains, condition {self.condition.name}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save(fig, out / "loop_nichols.png", dpi=100)


def linearize(mission: Mission, condition: str | Condition | None = None, say=lambda msg: None) -> Linearization:
    """The linear model of ``mission`` at ``condition`` (a name, default the first, or one
    already validated by :meth:`Mission.condition`)."""
    cond = condition if isinstance(condition, Condition) else mission.condition(condition)
    sc = mission.scenarios[cond.scenario]
    if sc.guidance is not None:
        raise ConditionError(f"condition.{cond.name}.scenario: {sc.name} is guided; its flight condition is its "
                             f"study's ({sc.guidance.study}): freeze a scenario of that flight condition instead")
    v = replace(mission.vehicle, frame="body")
    k = kern.prepare(v, say=say)
    m = k.model
    u0, p0, a_s = _frozen_inputs(m, sc, cond)
    Cs, r_op = placement(v, sc, cond)
    nz = 9 + 4 * v.n
    z = ca.SX.sym("z", nz)
    inputs = (["gimbal_pitch", "gimbal_yaw"] if sc.burn is not None else []) + [
        "T_e_x", "T_e_y", "T_e_z", "F_e_x", "F_e_y", "F_e_z"]
    w = ca.SX.sym("w", len(inputs))
    x, states = _on_manifold(m, z, u0, p0, a_s, Cs, r_op)
    u = _perturbed_inputs(m, sc, cond, u0, w)
    f = ca.substitute(m.xdot, ca.vertcat(m.x, m.u, m.p), ca.vertcat(x, u, ca.DM(p0)))
    T = ca.jacobian(x, z)
    ox = offsets(m.layout_x)
    keep = [i for i in range(m.layout_x.size) if not ox["rho_op"][0] <= i < ox["rho_op"][0] + 3]
    Ts = T[keep, :]
    zdot = ca.solve(ca.mtimes(Ts.T, Ts), ca.mtimes(Ts.T, f[keep]))
    fn = ca.Function("lin", [z, w], [zdot, ca.jacobian(zdot, z), ca.jacobian(zdot, w), T, x])
    zd0, A, B, T0, x0 = (np.array(a) for a in fn(np.zeros(nz), np.zeros(len(inputs))))
    trim = _check_equilibrium(cond, zd0.ravel(), states, a_s, _moment_about_com(m, u0, p0))
    Cm, outputs = _outputs(v, nz)
    D = np.zeros((Cm.shape[0], len(inputs)))
    lin = Linearization(cond, A, B, Cm, D, states, inputs, outputs, a_s, [], T0, x0.ravel(), u0, p0, m, trim,
                        Cs, r_op)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise RunError(f"condition.{cond.name}: the linear model is not finite at the condition (overflow: "
                       "check the magnitudes of the vehicle and the scenario)")
    try:
        lin.modes = modes(lin, [t.name for t in v.tanks])
    except np.linalg.LinAlgError as exc:
        raise RunError(f"condition.{cond.name}: the modes cannot be computed ({exc})") from None
    if sc.control is not None:  # the scenario's controller closes the loop
        lin.closed = closed_loop(lin, sc)
    return lin


def _frozen_inputs(m: Model, sc, cond: Condition) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The condition's inputs u0 and parameters p0 with the drain stopped (l-dot = l-ddot = 0, the
    suspension points at rest), and the specific force a_s of the thrust and external force."""
    v = m.vehicle
    fns = scenario_functions(m, sc)
    ox, ou = offsets(m.layout_x), offsets(m.layout_u)
    # the condition's inputs and parameters (the state enters only through held programs' tm)
    x_probe = np.zeros(m.layout_x.size)
    if "q" in ox:
        x_probe[ox["q"][0]] = 1.0
    else:
        x_probe[ox["E"][0]:ox["E"][0] + 9] = np.eye(3).ravel(order="F")
    u0, p0 = (np.array(a.full()).ravel() for a in fns.inputs(cond.time, x_probe, cond.time))
    for tk in v.tanks:  # frozen: the drain stops at the condition
        for name in (f"dl_{tk.name}", f"ddl_{tk.name}", f"vd_{tk.name}", f"ad_{tk.name}"):
            o, n = ou[name]
            u0[o:o + n] = 0.0
    m_e, _, bobs = _masses(m, u0, p0)
    M = m_e + sum(mb for _, mb, _, _ in bobs)
    force = u0[ou["R"][0]:ou["R"][0] + 3] + u0[ou["F_e"][0]:ou["F_e"][0] + 3]
    return u0, p0, force / M


def _masses(m: Model, u0: np.ndarray, p0: np.ndarray) -> tuple[float, np.ndarray, list[tuple]]:
    """The body's mass and centre of mass from p, and per tank (name, bob mass, suspension point,
    rod length), as the condition's inputs and parameters set them."""
    v = m.vehicle
    ou, op = offsets(m.layout_u), offsets(m.layout_p)
    m_e = p0[op["m_e"][0]] if "m_e" in op else v.body_mass
    r_pe = p0[op["rho_pe"][0]:op["rho_pe"][0] + 3] if "rho_pe" in op else np.array(v.body_com)
    bobs = [(tk.name, p0[op[f"m_{tk.name}"][0]], p0[op[f"rho_pd_{tk.name}"][0]:op[f"rho_pd_{tk.name}"][0] + 3],
             u0[ou[f"l_{tk.name}"][0]]) for tk in v.tanks]
    return m_e, r_pe, bobs


def placement(v, sc, cond: Condition) -> tuple[np.ndarray, np.ndarray]:
    """Where the condition is: the attitude C* (body -> inertial) and the inertial position of p,
    the condition's own ``attitude_deg`` and ``position`` or else its scenario's initial ones (the
    vehicle's nominal orbit where the scenario gives none)."""
    C = (initial_attitude(sc) if cond.attitude_deg is None
         else dcm_from_euler_321(*(math.radians(a) for a in cond.attitude_deg)))
    r = cond.position if cond.position is not None else sc.initial.get("position", v.nominal_orbit()[0])
    return np.asarray(C, dtype=float), np.asarray(r, dtype=float)


def hang_directions(m: Model, u0: np.ndarray, p0: np.ndarray, a_s: np.ndarray, attitude=None,
                    position=None) -> dict[str, np.ndarray]:
    """Where each bob hangs at the condition (the trim): along the specific force it feels in the
    body's frame, g(r_bob) - a_p, with a_p the body's acceleration (the applied force and every
    mass's gravity over the total mass). With central gravity the bobs off the axis feel the
    gravity gradient (10^-6 of a 0.5 m/s^2 thrust in low orbit): the fixed point, two iterations
    from the thrust's direction. Without a specific force (a coast) the gravity gradient alone holds
    the bobs (10^-6 m/s^2 in low orbit), from the tanks' rest directions; with none at all (uniform
    gravity or none), the rest directions."""
    v = m.vehicle
    op = offsets(m.layout_p)
    coast = np.linalg.norm(a_s) <= 1e-12
    Cs = np.eye(3) if attitude is None else np.asarray(attitude, dtype=float)
    r_op = np.asarray(v.nominal_orbit()[0] if position is None else position, dtype=float)
    mu = p0[op["mu"][0]] if "mu" in op else v.mu
    g_uniform = p0[op["g"][0]:op["g"][0] + 3] if "g" in op else np.array(v.g)

    def g(r_from_p: np.ndarray) -> np.ndarray:
        """Gravity at a point given from p in body axes, in body axes."""
        if v.gravity == "none":
            return np.zeros(3)
        if v.gravity == "uniform":
            return Cs.T @ np.asarray(g_uniform, dtype=float)
        r = r_op + Cs @ r_from_p
        return Cs.T @ (-mu * r / np.linalg.norm(r) ** 3)

    m_e, r_pe, bobs = _masses(m, u0, p0)
    M = m_e + sum(mb for _, mb, _, _ in bobs)
    n = {tk.name: np.array(tk.rest_direction, dtype=float) / np.linalg.norm(tk.rest_direction) if coast
         else -a_s / np.linalg.norm(a_s) for tk in v.tanks}
    for _ in range(2 if not coast else 4):  # a coast's tidal field is not along the rest direction
        a_p = a_s + (m_e * g(r_pe) + sum(mb * g(pd + l * n[name]) for name, mb, pd, l in bobs)) / M
        for name, mb, pd, l in bobs:
            e = g(pd + l * n[name]) - a_p
            if np.linalg.norm(e) > 1e-300:
                n[name] = e / np.linalg.norm(e)
    return n


def _on_manifold(m: Model, z, u0: np.ndarray, p0: np.ndarray, a_s: np.ndarray, Cs: np.ndarray,
                 r_op: np.ndarray) -> tuple[ca.SX, list[str]]:
    """x = phi(z) (the module docstring) about the attitude ``Cs`` and position ``r_op`` of the
    condition (:func:`placement`), and the names of z."""
    v = m.vehicle
    ox, ou, op = offsets(m.layout_x), offsets(m.layout_u), offsets(m.layout_p)
    hang = hang_directions(m, u0, p0, a_s, Cs, r_op)
    dth, dom, dv = z[0:3], z[3:6], z[6:9]
    dq = ca.vertcat(1, dth / 2) / ca.sqrt(1 + ca.dot(dth, dth) / 4)
    C = ca.mtimes(ca.DM(Cs), quat_to_dcm(dq))  # C = C* R(dtheta): dtheta in body axes
    x = ca.SX.zeros(m.layout_x.size)
    if "q" in ox:
        x[ox["q"][0]:ox["q"][0] + 4] = quat_mul(ca.DM(quat_from_dcm(Cs)), dq)
    else:
        x[ox["E"][0]:ox["E"][0] + 9] = ca.reshape(C.T, 9, 1)
    x[ox["rho_op"][0]:ox["rho_op"][0] + 3] = ca.mtimes(C.T, ca.DM(r_op))
    x[ox["v_op"][0]:ox["v_op"][0] + 3] = dv
    x[ox["omega"][0]:ox["omega"][0] + 3] = dom
    states = ["theta_x", "theta_y", "theta_z", "omega_x", "omega_y", "omega_z", "v_x", "v_y", "v_z"]
    for i, tk in enumerate(v.tanks):
        o = 9 + 4 * i
        al, be, dal, dbe = z[o], z[o + 1], z[o + 2], z[o + 3]
        hang_dir = hang[tk.name]
        e1, e2 = slosh.transverse_basis(hang_dir)
        n_dm = ca.DM(hang_dir)
        ang = ca.vertcat(al, be)
        d = (n_dm + al * ca.DM(e1) + be * ca.DM(e2)) / ca.sqrt(1 + al * al + be * be)
        l = u0[ou[f"l_{tk.name}"][0]]
        r_da = l * d
        rd_da = ca.mtimes(ca.jacobian(r_da, ang), ca.vertcat(dal, dbe))
        pd = p0[op[f"rho_pd_{tk.name}"][0]:op[f"rho_pd_{tk.name}"][0] + 3]
        x[ox[f"r_{tk.name}"][0]:ox[f"r_{tk.name}"][0] + 3] = ca.DM(pd) + r_da
        x[ox[f"v_{tk.name}"][0]:ox[f"v_{tk.name}"][0] + 3] = rd_da
        states += [f"{tk.name}_defl_y", f"{tk.name}_defl_z", f"{tk.name}_rate_y", f"{tk.name}_rate_z"]
    return x, states


def _perturbed_inputs(m: Model, sc, cond: Condition, u0: np.ndarray, w) -> ca.SX:
    """u(w): gimbal angles about the condition's, external moment and force (body axes)."""
    ou = offsets(m.layout_u)
    u = ca.SX(ca.DM(u0))
    off = 0
    if sc.burn is not None:
        oR, oT = ou["R"][0], ou["T_R"][0]
        # the gimbal program at the condition, by the simulator's own program evaluation
        g0 = np.radians(np.array(ca.evalf(program_sx(sc.burn.gimbal_deg, cond.time, cond.time))).ravel())
        Rw = thrust_body(sc.burn, g0[0] + w[0], g0[1] + w[1])
        u[oR:oR + 3] = Rw
        gp = ca.DM(list(sc.burn.gimbal_point))
        u[oT:oT + 3] = ca.DM(u0[oT:oT + 3]) + ca.cross(gp, Rw - ca.DM(u0[oR:oR + 3]))
        off = 2
    oTe, oFe = ou["T_e"][0], ou["F_e"][0]
    u[oTe:oTe + 3] = ca.DM(u0[oTe:oTe + 3]) + w[off:off + 3]
    u[oFe:oFe + 3] = ca.DM(u0[oFe:oFe + 3]) + w[off + 3:off + 6]
    return u


def _moment_about_com(m: Model, u0: np.ndarray, p0: np.ndarray) -> tuple[float, float]:
    """The applied moment about the vehicle's centre of mass (the bobs at rest along the force)
    and the distance the force's line passes from it: what turns a vehicle whose tank is off the
    axis while the thrust acts at p."""
    ou = offsets(m.layout_u)
    F = u0[ou["R"][0]:ou["R"][0] + 3] + u0[ou["F_e"][0]:ou["F_e"][0] + 3]
    T = u0[ou["T_R"][0]:ou["T_R"][0] + 3] + u0[ou["T_e"][0]:ou["T_e"][0] + 3]
    m_e, r_pe, bobs = _masses(m, u0, p0)
    f = float(np.linalg.norm(F))
    rest = {tk.name: np.array(tk.rest_direction) for tk in m.vehicle.tanks}
    first = m_e * r_pe + sum(mb * (pd + l * (-F / f if f > 0 else rest[name])) for name, mb, pd, l in bobs)
    tau = T - np.cross(first / (m_e + sum(mb for _, mb, _, _ in bobs)), F)
    return float(np.linalg.norm(tau)), (float(np.linalg.norm(tau)) / f if f > 0 else 0.0)


def _check_equilibrium(cond: Condition, zd0: np.ndarray, states: list[str], a_s: np.ndarray,
                       moment: tuple[float, float] = (0.0, 0.0)) -> float:
    """The trim's residual: the largest rate of the states that must rest (all but the velocity's,
    which a thrust changes) over the specific force (at least 1 m/s^2); a condition above
    EQUILIBRIUM_TOL is refused, naming the state and what moves it."""
    nz = zd0.size
    keep = [i for i in range(nz) if i not in (6, 7, 8)]
    residual = zd0[keep]
    rel = float(np.max(np.abs(residual))) / max(1.0, float(np.linalg.norm(a_s))) if residual.size else 0.0
    if rel > EQUILIBRIUM_TOL:
        worst = states[keep[int(np.argmax(np.abs(residual)))]]
        tau, miss = moment
        if tau > 1e-9:
            cause = (f"the applied force and moments leave {tau:.3g} N m about the centre of mass (the force's "
                     f"line passes {1e3 * miss:.3g} mm from it: a tank off the axis, a deflected gimbal, an "
                     "applied moment); balance it, e.g. the body's centre of mass against the tank's")
        else:
            cause = ("a moment about the centre of mass: the thrust line off it, a deflected gimbal, an applied "
                     "moment" if worst.startswith(("omega", "theta")) else
                     "the bob is not at rest where it hangs: the tank accelerates relative to the body or its "
                     "suspension moves")
        raise ConditionError(f"condition.{cond.name}: not an equilibrium of flight: d/dt {worst} = "
                             f"{np.max(np.abs(residual)):.3g}, {rel:.2g} of the specific force (tolerance "
                             f"{EQUILIBRIUM_TOL:g}); {cause}")
    return rel


def _outputs(v, nz: int) -> tuple[np.ndarray, list[str]]:
    """C and the output names: attitude and rates in degrees, velocity, deflections in degrees."""
    outputs = ["theta_x", "theta_y", "theta_z", "omega_x", "omega_y", "omega_z", "v_x", "v_y", "v_z"]
    Cm = np.zeros((9 + 2 * v.n, nz))
    Cm[0:6, 0:6] = np.degrees(np.eye(6))
    Cm[6:9, 6:9] = np.eye(3)
    for i, tk in enumerate(v.tanks):
        Cm[9 + 2 * i, 9 + 4 * i] = math.degrees(1.0)
        Cm[10 + 2 * i, 10 + 4 * i] = math.degrees(1.0)
        outputs += [f"{tk.name}_defl_y", f"{tk.name}_defl_z"]
    return Cm, outputs


def modes(lin: Linearization, tanks: list[str]) -> list[dict]:
    """Oscillatory and decaying modes of A (zero eigenvalues left out), slowest first: frequency,
    damping ratio and the share of the attitude and of each tank in the mode's configuration."""
    ev, V = np.linalg.eig(lin.A)
    out = []
    for k in np.argsort(np.abs(ev)):
        lam = ev[k]
        if abs(lam) < 1e-7 or lam.imag < -1e-12:
            continue
        vec = V[:, k]
        out.append({"eigenvalue": [float(lam.real), float(lam.imag)],
                    "frequency_hz": float(abs(lam) / (2 * math.pi)),
                    "damping_ratio": float(-lam.real / abs(lam)),
                    "participation": participation(vec, tanks, 9)})  # after theta, omega, v
    return out
