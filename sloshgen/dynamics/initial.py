"""The state x(0) of a scenario from its physical description: attitude as 3-2-1 angles, position
and velocity (the nominal orbit by default), body rates, each pendulum's deflection and rate, all
placed on the rod constraints |r_da| = l, r_da . r-dot_da = l l-dot (eqs. (22)-(23))."""

from __future__ import annotations

import math

import numpy as np

from sloshgen.codegen.model import Model
from sloshgen.mission.scenario import Scenario

from .attitude import dcm_from_euler_321, quat_from_dcm
from .functions import ScenarioFunctions, offsets


def deflected(n: np.ndarray, theta: float, phi: float):
    """Unit direction at angle theta from n, azimuth phi from the body y (or z) axis about n."""
    ref = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - ref.dot(n) * n
    e1 /= np.linalg.norm(e1)
    # n x e1 written out: numpy's cross of two 3-vectors costs 20-40 us of each Monte Carlo run
    # (the same products and differences, so the same bits)
    e2 = np.array([n[1] * e1[2] - n[2] * e1[1], n[2] * e1[0] - n[0] * e1[2], n[0] * e1[1] - n[1] * e1[0]])
    side = math.cos(phi) * e1 + math.sin(phi) * e2
    return math.cos(theta) * n + math.sin(theta) * side, -math.sin(theta) * n + math.cos(theta) * side


def initial_attitude(sc: Scenario) -> np.ndarray:
    """C (body -> inertial) at t = 0 from the scenario's 3-2-1 angles."""
    return dcm_from_euler_321(*(math.radians(a) for a in sc.initial.get("attitude_deg", (0.0, 0.0, 0.0))))


def bob_direction(sc: Scenario, tk) -> tuple[np.ndarray, np.ndarray, float]:
    """Tank ``tk``'s bob at t = 0 (body axes): its unit direction d from the suspension point, the
    direction d' it swings along, and the deflection rate [rad/s]: r_da = l d, r-dot_da = l rate d'
    + l-dot d."""
    ini = sc.initial
    theta, phi = (math.radians(a) for a in ini["deflection_deg"].get(tk.name, (0.0, 0.0)))
    rate = math.radians(ini["deflection_rate_deg"].get(tk.name, (0.0,))[0])
    dirn, ddir = deflected(np.array(tk.rest_direction), theta, phi)
    return dirn, ddir, rate


def initial_state(m: Model, sc: Scenario, fns: ScenarioFunctions) -> np.ndarray:
    """The state x(0) from the scenario's physical initial conditions, on the constraints."""
    v = m.vehicle
    ini = sc.initial
    C = initial_attitude(sc)
    r_nominal, v_nominal = v.nominal_orbit()
    r = np.array(ini.get("position", r_nominal))
    vel = np.array(ini.get("velocity", v_nominal))
    w_b = np.array(ini.get("omega", (0.0, 0.0, 0.0)))
    provisional = np.zeros(m.layout_x.size)
    ox = offsets(m.layout_x)
    vals: dict[str, np.ndarray] = {}
    body = v.frame == "body"
    if body:
        vals["rho_op"], vals["v_op"] = C.T @ r, C.T @ vel
        vals["omega"] = w_b
    else:
        vals["r_op"], vals["v_op"] = r, vel
        vals["omega"] = C @ w_b
    if "q" in ox:
        vals["q"] = quat_from_dcm(C)
    elif "E" in ox:
        vals["E"] = C.T.reshape(-1, order="F")
    else:
        vals["C"] = C.reshape(-1, order="F")
    for name, arr in vals.items():
        o, n = ox[name]
        provisional[o:o + n] = arr
    u, p = (np.array(a.full()).ravel() for a in fns.inputs(0.0, provisional, 0.0))
    ou, op = offsets(m.layout_u), offsets(m.layout_p)
    to_m = (lambda a: a) if body else (lambda a: C @ a)
    for tk in v.tanks:
        l = u[ou[f"l_{tk.name}"][0]]
        dl = u[ou[f"dl_{tk.name}"][0]]
        o = ou[f"vd_{tk.name}"][0]
        vd = u[o:o + 3] if body else C.T @ u[o:o + 3]
        o = op[f"rho_pd_{tk.name}"][0]
        pd = p[o:o + 3]
        dirn, ddir, rate = bob_direction(sc, tk)
        vals[f"r_{tk.name}"] = to_m(pd + l * dirn)
        vals[f"v_{tk.name}"] = to_m(vd + l * rate * ddir + dl * dirn)
    x = provisional
    for name, arr in vals.items():
        o, n = ox[name]
        x[o:o + n] = arr
    return x
