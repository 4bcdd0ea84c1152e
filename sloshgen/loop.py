"""Closed-loop linear analysis: the plant of ``sloshgen linearize`` with the scenario's sampled-data
controller (docs/control.md), as one discrete-time model.

The plant (A, B) on the constraint manifold (:mod:`sloshgen.linearize`) is driven by the held
command c (3 law axes; on a gimbal, pitch = c_y and yaw = -c_z in degrees), through the
actuator's first-order lag a' = (c - a) / tau when it has one, and discretised exactly over a
sample period T by the zero-order hold: s_{j+1} = Phi s_j + Gamma c_j, Phi = exp(A_a T). The
controller samples y_j = (e_j, omega_j) with e the linearised attitude error (its exact Jacobian
at the condition) and runs, as the engines do,

    rate filters (each biquad's DF2T realisation, per axis), the integral I_j = I_{j-1} + T e_j,
    u_j = -(kp e_j + ki I_j + kd omega_f,j), the command c_j = u_j (or u_{j-1} with the delay),

saturation and rate limits left out (a linear analysis of the unsaturated loop), sensor noise and
bias too. Results: the closed-loop poles (z and their continuous equivalents log(z) / T) with each
mode's frequency, damping ratio and participation; per law axis the loop gain L_i(z) broken at
the actuator (the other axes closed), its gain and phase margins by python-control; a Bode plot of
each L_i.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg import expm

from .dynamics import program_sx
from .dynamics.attitude import attitude_error, dcm_from_euler_321_sx
from .errors import RunError
from .mission.scenario import Scenario
from .simulation.control import biquad

AXES = ("x", "y", "z")
#: Distance from the unit circle within which a closed-loop pole is taken to lie on it: the double
#: pole at z = 1 of an axis without gains splits by ~1e-8 in floating point (a Jordan block).
MARGINAL = 1e-6


@dataclass
class ClosedLoop:
    """The discrete closed loop of a linearisation and a controller (the module docstring)."""

    period: float
    A: np.ndarray  # closed-loop transition matrix (plant, actuator, filters, integral, delay)
    open_loop: tuple[np.ndarray, np.ndarray, np.ndarray]  # (A_o, B_o, C_o): command c -> controller's c
    plant_states: int  # the first plant_states states are the plant's z without v (then the actuator's)
    state_names: list[str]
    channels: list[int]  # the law axes the loop acts on (gains not all zero)
    modes: list[dict]
    margins: dict[str, dict]

    @property
    def unstable_poles(self) -> int:
        """Poles outside the unit circle (beyond MARGINAL)."""
        return int(np.sum(np.abs(np.linalg.eigvals(self.A)) > 1.0 + MARGINAL))

    @property
    def marginal_poles(self) -> int:
        """Poles on the unit circle (within MARGINAL): motions no loop acts on (an axis without gains)."""
        return int(np.sum(np.abs(np.abs(np.linalg.eigvals(self.A)) - 1.0) <= MARGINAL))

    @property
    def stable(self) -> bool:
        """No pole outside the unit circle (poles on it: marginally, :attr:`marginal_poles`)."""
        return self.unstable_poles == 0

    @property
    def verdict(self) -> str:
        if self.unstable_poles:
            return f"UNSTABLE ({self.unstable_poles} poles outside |z| = 1)"
        if self.marginal_poles:
            return f"marginally stable ({self.marginal_poles} poles on |z| = 1: motions no loop acts on)"
        return "stable"

    def loop_gain(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of L_i(z), the loop broken at the actuator of law axis ``i``, the other axes
        closed, with the sign of negative feedback (closed loop L / (1 + L))."""
        Ao, Bo, Co = self.open_loop
        others = [j for j in self.channels if j != i]
        Ai = Ao + Bo[:, others] @ Co[others, :]
        return Ai, Bo[:, [i]], -Co[[i], :]

    def frequency_response(self, i: int, w: np.ndarray) -> np.ndarray:
        """L_i(exp(j w T)) at the frequencies ``w`` [rad/s]."""
        Ai, Bi, Ci = self.loop_gain(i)
        n = Ai.shape[0]
        return np.array([(Ci @ np.linalg.solve(np.exp(1j * wk * self.period) * np.eye(n) - Ai, Bi))[0, 0]
                         for wk in w])

    def text(self) -> str:
        lines = [f"  closed loop (sample {1 / self.period:g} Hz): {self.verdict}",
                 f"  {'mode':<6} {'freq [Hz]':>10} {'damping':>10}  participation"]
        for k, md in enumerate(self.modes):
            part = ", ".join(f"{n} {v:.2f}" for n, v in md["participation"].items() if v >= 0.01)
            lines.append(f"  {k + 1:<6} {md['frequency_hz']:>10.5g} {md['damping_ratio']:>10.4g}  {part}")
        if not self.stable:
            lines.append("  (an unstable loop has no margins: the crossings below are where it would be judged)")
        elif any((mg["gain_margin_db"] or 0) < 0 for mg in self.margins.values()):
            lines.append("  (a negative gain margin: the loop goes unstable if its gain falls by that much, a "
                         "conditionally stable loop, e.g. with an integral or a slosh mode in it)")
        for ax, mg in self.margins.items():
            gm = "inf" if mg["gain_margin_db"] is None else f"{mg['gain_margin_db']:.2f} dB"
            pm = "inf" if mg["phase_margin_deg"] is None else f"{mg['phase_margin_deg']:.1f} deg"
            at_g = "" if mg["gain_margin_at_hz"] is None else f" at {mg['gain_margin_at_hz']:.4g} Hz"
            at_p = "" if mg["phase_margin_at_hz"] is None else f" at {mg['phase_margin_at_hz']:.4g} Hz"
            lines.append(f"  loop {ax} (broken at the actuator): gain margin {gm}{at_g}, phase margin {pm}{at_p} "
                         f"(smallest of {len(mg['phase_crossings'])} and {len(mg['gain_crossings'])} crossings)")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"period_s": self.period, "stable": self.stable, "verdict": self.verdict,
                "unstable_poles": self.unstable_poles, "marginal_poles": self.marginal_poles,
                "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(self.A)))),
                "modes": self.modes, "margins": self.margins}


def _error_jacobian(lin: Any, sc: Scenario) -> np.ndarray:
    """d e / d dtheta at the condition: the attitude error of the target (its program at the
    condition's time) to C* R(dtheta) (:func:`sloshgen.dynamics.attitude.attitude_error`)."""
    assert sc.control is not None
    dth = ca.SX.sym("dth", 3)
    ang = np.radians(np.array(ca.evalf(program_sx(sc.control.target_deg, lin.condition.time,
                                                   lin.condition.time))).ravel())
    Ct = dcm_from_euler_321_sx(*(float(a) for a in ang))
    dq = ca.vertcat(1, dth / 2) / ca.sqrt(1 + ca.dot(dth, dth) / 4)
    from .codegen.model import quat_to_dcm

    e = attitude_error(Ct, ca.mtimes(ca.DM(lin.attitude), quat_to_dcm(dq)))
    return np.array(ca.Function("J", [dth], [ca.jacobian(e, dth)])(np.zeros(3)))


def _filters(sc: Scenario, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rate filters' cascade, all three axes, as one discrete state space (DF2T of each biquad:
    y = b0 x + s1, s1' = b1 x - a1 y + s2, s2' = b2 x - a2 y)."""
    assert sc.control is not None
    A, B, C, D = np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), np.eye(3)
    for f in sc.control.filters:
        b0, b1, b2, a1, a2 = biquad(f.kind, f.hz, f.zeta, f.depth, T)
        Af = np.kron(np.eye(3), np.array([[-a1, 1.0], [-a2, 0.0]]))
        Bf = np.kron(np.eye(3), np.array([[b1 - a1 * b0], [b2 - a2 * b0]]))
        Cf = np.kron(np.eye(3), np.array([[1.0, 0.0]]))
        Df = b0 * np.eye(3)
        n = A.shape[0]  # this filter after the cascade so far: its input is the cascade's output
        A = np.block([[A, np.zeros((n, 6))], [Bf @ C, Af]])
        B = np.vstack([B, Bf @ D])
        C = np.hstack([Df @ C, Cf])
        D = Df @ D
    return A, B, C, D


def closed_loop(lin: Any, sc: Scenario) -> ClosedLoop:
    """The discrete closed loop of the linear model ``lin`` (a :class:`sloshgen.linearize.Linearization`,
    which imports this module) and the controller of scenario ``sc``."""
    c = sc.control
    if c is None:
        raise RunError(f"scenario.{sc.name}: no [scenario.{sc.name}.control] table: nothing closes the loop")
    T = c.period
    # the velocity of p drives nothing (Galilean invariance: A's columns of v are zero), so its
    # three integrators, which no attitude loop can hold, are left out of the loop
    keep = [k for k, n in enumerate(lin.states) if n not in ("v_x", "v_y", "v_z")]
    if np.any(lin.A[np.ix_(keep, [6, 7, 8])] != 0):
        raise RunError(f"condition.{lin.condition.name}: the attitude and slosh depend on the velocity of p; "
                       "the closed-loop analysis assumes they do not")
    A = lin.A[np.ix_(keep, keep)]
    nz = A.shape[0]
    # the command's way into the plant
    if c.acts_on == "moment":
        cols = [lin.inputs.index(n) for n in ("T_e_x", "T_e_y", "T_e_z")]
        M = np.eye(3)
    else:
        cols = [lin.inputs.index(n) for n in ("gimbal_pitch", "gimbal_yaw")]
        M = math.radians(1.0) * np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    Bc = lin.B[np.ix_(keep, cols)] @ M
    names = [lin.states[k] for k in keep]
    if c.lag:
        Aa = np.block([[A, Bc], [np.zeros((3, nz)), -np.eye(3) / c.tau]])
        Ba = np.vstack([np.zeros((nz, 3)), np.eye(3) / c.tau])
        names += [f"actuator_{a}" for a in AXES]
    else:
        Aa, Ba = A, Bc
    na = Aa.shape[0]
    E = expm(np.block([[Aa, Ba], [np.zeros((3, na + 3))]]) * T)
    Phi, Gam = E[:na, :na], E[:na, na:]
    # the measurement y = (e, omega[, the tanks' coordinates]) of the plant's state
    sf = c.law == "state_feedback"
    ny = 6 + (nz - 6 if sf else 0)
    Cy = np.zeros((ny, na))
    Cy[0:3, 0:3] = _error_jacobian(lin, sc)
    Cy[3:ny, 3:ny] = np.eye(ny - 3)  # the rates, then each tank's (alpha, beta, alpha-dot, beta-dot)
    # the controller: filters, integral, law, delay; from y to the command
    Af, Bf, Cf, Df = _filters(sc, T)
    nf = Af.shape[0]
    kp, ki, kd = (np.diag(g) for g in (c.kp, c.ki, c.kd))
    if sf:  # u = -(K_e e + K_w omega_f + K_r rest): K's columns by measurement
        K = np.array(c.gain)
        Ge, Gw, Gr = K[:, 0:3], K[:, 3:6], K[:, 6:]
    else:  # the integral I_j = I_{j-1} + T e_j is used after its update
        Ge, Gw, Gr = kp + ki * T, kd, np.zeros((3, 0))
    # states q = (filter states, integral); only the axes with an integral gain carry an integral
    # state (one without is a pole at z = 1 that nothing observes)
    Sel = np.eye(3)[[i for i in range(3) if c.ki[i] != 0.0]]
    ni = Sel.shape[0]
    Aq = np.block([[Af, np.zeros((nf, ni))], [np.zeros((ni, nf)), np.eye(ni)]])
    Bq = np.block([[np.zeros((nf, 3)), Bf, np.zeros((nf, ny - 6))], [T * Sel, np.zeros((ni, ny - 3))]])
    Cq = -np.hstack([Gw @ Cf, ki @ Sel.T])
    Dq = -np.hstack([Ge, Gw @ Df, Gr])
    names += [f"filter_{k}" for k in range(nf)] + [f"integral_{AXES[i]}" for i in range(3) if c.ki[i] != 0.0]
    if c.delay:
        Ak = np.block([[Aq, np.zeros((Aq.shape[0], 3))], [Cq, np.zeros((3, 3))]])
        Bk = np.vstack([Bq, Dq])
        Ck = np.hstack([np.zeros((3, Aq.shape[0])), np.eye(3)])
        Dk = np.zeros((3, ny))
        names += [f"pending_{a}" for a in AXES]
    else:
        Ak, Bk, Ck, Dk = Aq, Bq, Cq, Dq
    nk = Ak.shape[0]
    Ao = np.block([[Phi, np.zeros((na, nk))], [Bk @ Cy, Ak]])
    Bo = np.vstack([Gam, np.zeros((nk, 3))])
    Co = np.hstack([Dk @ Cy, Ck])
    gains = np.array(c.gain).T if sf else np.array([c.kp, c.ki, c.kd])
    channels = [i for i in range(3) if np.any(gains[:, i] != 0) and (c.acts_on == "moment" or i > 0)]
    Bo_used = Bo[:, channels]
    A_cl = Ao + Bo_used @ Co[channels, :]
    cl = ClosedLoop(T, A_cl, (Ao, Bo, Co), nz, names, channels, [], {})
    cl.modes = _modes(cl, lin)
    cl.margins = {AXES[i]: _margins(cl, i) for i in channels}
    return cl


def _modes(cl: ClosedLoop, lin: Any) -> list[dict]:
    """Each closed-loop pole z (upper half plane, z = 0 left out) as a continuous mode
    s = log(z) / T: frequency, damping ratio, the participation of the attitude and of each tank
    in its plant part."""
    ev, V = np.linalg.eig(cl.A)
    tanks = [n[:-len("_defl_y")] for n in lin.states if n.endswith("_defl_y")]
    out = []
    for k in np.argsort(np.abs(np.log(np.where(np.abs(ev) > 1e-300, ev, 1e-300)))):
        z = ev[k]
        if abs(z) < 1e-12 or z.imag < -1e-12:
            continue
        s = np.log(z) / cl.period
        if abs(s) < 1e-9:
            continue
        vec = V[:, k]
        part = participation(vec, tanks, 6)  # the tanks after theta and omega (no velocity here)
        if sum(float(np.linalg.norm(vec[a:b])) for a, b in _groups(tanks, 6)) < 1e-9 * float(np.linalg.norm(vec)):
            part = {}  # a mode of the controller alone (a filter of an axis without gains): round-off ratios
        out.append({"z": [float(z.real), float(z.imag)], "s": [float(s.real), float(s.imag)],
                    "frequency_hz": float(abs(s) / (2 * math.pi)), "damping_ratio": float(-s.real / abs(s)),
                    "participation": part})
    return out


def _groups(tanks: list[str], first: int) -> list[tuple[int, int]]:
    """The slices of a mode vector that are the attitude (0:3) and each tank's deflection (two from
    ``first`` on, four states a tank)."""
    return [(0, 3)] + [(first + 4 * i, first + 4 * i + 2) for i in range(len(tanks))]


def participation(vec: np.ndarray, tanks: list[str], first: int) -> dict[str, float]:
    """The share of the attitude and of each tank in a mode's configuration: the norms of their
    parts of the mode vector ``vec`` (the tanks' deflections from index ``first`` on), normalised
    to sum to 1. One definition for the open-loop modes and the closed loop's."""
    norms = [float(np.linalg.norm(vec[a:b])) for a, b in _groups(tanks, first)]
    total = sum(norms) or 1.0
    return {n: g / total for n, g in zip(["attitude", *tanks], norms)}


#: Frequencies of the margins' sweep: from this fraction of the Nyquist frequency up to it, log-spaced.
SWEEP = (1e-6, 20000)


def _margins(cl: ClosedLoop, i: int) -> dict:
    """Gain and phase margins of L_i (discrete, period T) from its frequency response on a dense
    log-spaced sweep up to the Nyquist frequency, each crossing refined by Brent's method: the
    gain margin 1 / |L| where the phase crosses -180 deg (Im L = 0, Re L < 0), the phase margin
    180 deg + arg L where |L| = 1; of several crossings the gain margin nearest 0 dB and the
    phase margin of least magnitude (margins of a stable loop; an unstable one's are listed, not
    margins). The sweep starts above
    0 Hz: a loop around a double integrator has its phase tend to -180 deg as w -> 0, which is no
    crossing (python-control's stability_margins on the state space reports one at 0 Hz there, and
    misplaces crossings when L has poles on the unit circle: a rigid body, an undamped slosh mode;
    on L's frequency response its margins are ours, tested)."""
    from scipy.optimize import brentq

    nyq = math.pi / cl.period
    w = np.logspace(math.log10(SWEEP[0] * nyq), math.log10(nyq * (1 - 1e-9)), SWEEP[1])
    L = cl.frequency_response(i, w)

    def at(f):
        return lambda x: f(cl.frequency_response(i, np.array([x]))[0])

    gms, pms = [], []
    im = L.imag
    for k in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        wc = brentq(at(lambda v: v.imag), w[k], w[k + 1], xtol=1e-14, rtol=1e-13)
        v = cl.frequency_response(i, np.array([wc]))[0]
        if v.real < 0 and abs(v.imag) <= 1e-6 * abs(v):  # not a jump through a pole on |z| = 1
            gms.append((1.0 / abs(v), wc))
    v = cl.frequency_response(i, np.array([nyq]))[0]  # z = -1: L is real there, often the margin's place
    if v.real < 0 and abs(v.imag) <= 1e-6 * abs(v):
        gms.append((1.0 / abs(v), nyq))
    mag = np.abs(L) - 1.0
    for k in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        wc = brentq(at(lambda v: abs(v) - 1.0), w[k], w[k + 1], xtol=1e-14, rtol=1e-13)
        v = cl.frequency_response(i, np.array([wc]))[0]
        pms.append(((math.degrees(np.angle(v)) + 180.0 + 180.0) % 360.0 - 180.0, wc))
    gm = min(gms, key=lambda g: abs(math.log(g[0])), default=None)
    pm = min(pms, key=lambda p: abs(p[0]), default=None)
    # a lightly damped slosh mode in the loop gives crossings of its own besides the rigid body's:
    # every one is listed (frequency, margin); the margins are the smallest perturbation at any of
    # them that puts L through -1: the gain margin nearest 0 dB, the phase margin of least |value|
    # (a stable loop stays stable for every gain and phase change within them)
    return {"phase_crossings": [{"hz": w_ / (2 * math.pi), "gain_margin_db": 20 * math.log10(g)} for g, w_ in gms],
            "gain_crossings": [{"hz": w_ / (2 * math.pi), "phase_margin_deg": p} for p, w_ in pms],
            "gain_margin": None if gm is None else gm[0],
            "gain_margin_db": None if gm is None else 20 * math.log10(gm[0]),
            "gain_margin_at_hz": None if gm is None else gm[1] / (2 * math.pi),
            "phase_margin_deg": None if pm is None else pm[0],
            "phase_margin_at_hz": None if pm is None else pm[1] / (2 * math.pi)}
