"""From a trajectory to what an engineer reads: physical quantities, invariant drift, files, plots.

Files written by ``sloshgen simulate`` (all into one directory, all or nothing):

* ``trajectory.csv``: one row per output time; the header row names every column with its unit in
  brackets (``omega[1] [rad/s]``); state components first (the kernel's layout), then derived
  quantities (Euler angles, inertial position and velocity of p, each pendulum's deflection from
  its rest direction and the rod's angular rate relative to the body, rod length, bob mass) and
  the invariants;
* ``trajectory.npz``: the same columns as arrays, plus ``x``, ``u``, ``p`` matrices and ``columns``;
* ``summary.json``: scenario, integrator statistics, peaks, and each invariant's drift with
  whether the scenario conserves it (and why not, where it does not);
* PNG plots: ``attitude``, ``slosh``, ``translation``, ``invariants`` (and ``mass`` for a burn).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from sloshgen.codegen import slosh
from sloshgen.codegen.model import Model
from sloshgen.dynamics import ScenarioFunctions, offsets
from sloshgen.dynamics.attitude import euler_321_from_dcm
from sloshgen.limits import CONSTRAINT_FAIL, CONSTRAINT_TOL, INVARIANT_TOL
from sloshgen.mission.scenario import Scenario
from sloshgen.staging import json_text

from ..plotting import draw_all, pyplot, save
from .control import held_theta
from .run import Run
from .trajectory import Trajectory


@dataclass
class Derived:
    columns: list[tuple[str, str, np.ndarray]]  # (name, unit, values)
    u: np.ndarray
    p: np.ndarray
    C: np.ndarray  # (K, 3, 3) body -> inertial
    invariants: dict[str, np.ndarray]

    def get(self, name: str) -> np.ndarray:
        for n, _, val in self.columns:
            if n == name:
                return val
        raise KeyError(name)


def along(fns: ScenarioFunctions, invariants_fn: ca.Function, tr: Trajectory,
          theta: np.ndarray | None = None) -> dict[str, Any]:
    """The inputs u, p, direction cosines C and invariants at the samples of ``tr``, evaluated by
    CasADi (what :meth:`sloshgen.simulation.engine.Engine.along` computes in C); ``theta`` (one row per
    sample) evaluates several runs of one shape, concatenated, at once."""
    n = tr.t.size
    th = fns.theta if theta is None else theta.T
    U, P = fns.shape.inputs.map(n)(tr.t.reshape(1, -1), tr.x.T, tr.t.reshape(1, -1), th)
    U, P = np.array(U.full()).T, np.array(P.full()).T
    inv = invariants_fn.map(n)(tr.x.T, U.T, P.T)
    invariants = {invariants_fn.name_out(k): np.array(val.full()).T for k, val in enumerate(inv)}
    flat = np.array(fns.shape.attitude.map(n)(tr.x.T)).T  # rows: C column-major
    return {"u": U, "p": P, "C": flat.reshape(-1, 3, 3).transpose(0, 2, 1), "invariants": invariants}


def evaluate(r: Run, invariants_fn: ca.Function) -> Derived:
    """The derived quantities of run ``r``, its outputs evaluated by its C engine if it has one."""
    tr = r.trajectory
    fns = r.functions
    th = fns.theta if tr.theta is None else tr.theta
    if tr.held is not None:
        th = held_theta(fns.shape.theta_names, th, tr.held)
    rows = tr.held is not None or tr.theta is not None
    at = (r.engine.along(tr.t, tr.x, th) if r.engine is not None
          else along(fns, invariants_fn, tr, th if rows else None))
    d = derive(r.model, tr, at)
    if tr.held is not None and fns.shape.measure is not None:
        assert r.scenario.control is not None
        d.columns.extend(control_columns(fns, tr, th, "N m" if r.scenario.control.acts_on == "moment" else "deg"))
    return d


def control_columns(fns: ScenarioFunctions, tr: Trajectory, th: np.ndarray,
                    unit: str) -> list[tuple[str, str, np.ndarray]]:
    """A closed loop's columns: the attitude error e the controller sees (true, before the sensor;
    docs/control.md) and the command held just before each output."""
    assert fns.shape.measure is not None and tr.held is not None
    y = np.array(fns.shape.measure.map(tr.t.size)(tr.t.reshape(1, -1), tr.x.T, th.T).full()).T
    cols = [(f"attitude_error[{k}]", "deg", np.degrees(y[:, k])) for k in range(3)]
    cols += [(f"control_command[{k}]", unit, tr.held[:, k]) for k in range(3)]
    return cols


def derive(m: Model, tr: Trajectory, at: dict[str, Any]) -> Derived:
    """Physical quantities and invariants along trajectory ``tr`` (the columns of the outputs),
    from the inputs, attitude and invariants ``at`` its samples (:func:`along` or the engine's)."""
    v = m.vehicle
    U, P, C, invariants = at["u"], at["p"], at["C"], at["invariants"]
    ox, ou, op = offsets(m.layout_x), offsets(m.layout_u), offsets(m.layout_p)
    body = v.frame == "body"

    def to_body(name):  # model-frame vectors of the state, in body components
        o, _ = ox[name]
        a = tr.x[:, o:o + 3]
        return a if body else np.einsum("kji,kj->ki", C, a)

    def to_inertial(name):
        o, _ = ox[name]
        a = tr.x[:, o:o + 3]
        return np.einsum("kij,kj->ki", C, a) if body else a

    cols: list[tuple[str, str, np.ndarray]] = [("t", "s", tr.t)]
    for e, off in m.layout_x.offsets():
        for k in range(e.size):
            label = e.name if e.size == 1 else f"{e.name}[{k}]"
            cols.append((label, e.unit, tr.x[:, off + k]))
    eul = np.degrees(euler_321_from_dcm(C))
    for k, a in enumerate(("yaw", "pitch", "roll")):
        cols.append((a, "deg", eul[:, k]))
    wb = to_body("omega")
    for k in range(3):
        cols.append((f"omega_body[{k}]", "deg/s", np.degrees(wb[:, k])))
    r_i = to_inertial("rho_op" if body else "r_op")
    v_i = to_inertial("v_op")
    for k in range(3):
        cols.append((f"r_op_inertial[{k}]", "m", r_i[:, k]))
    for k in range(3):
        cols.append((f"v_op_inertial[{k}]", "m/s", v_i[:, k]))
    for tk in v.tanks:
        o = op[f"rho_pd_{tk.name}"][0]
        pd = P[:, o:o + 3]
        o = ou[f"vd_{tk.name}"][0]
        vd = U[:, o:o + 3]
        r_da = to_body(f"r_{tk.name}") - pd
        rd_da = to_body(f"v_{tk.name}") - vd
        rest = np.array(tk.rest_direction) / np.linalg.norm(tk.rest_direction)
        cols.append((f"deflection_{tk.name}", "deg", np.degrees(slosh.deflection(r_da, rest))))
        cols.append((f"deflection_rate_{tk.name}", "deg/s", np.degrees(slosh.deflection_rate(r_da, rd_da))))
        cols.append((f"l_{tk.name}", "m", U[:, ou[f"l_{tk.name}"][0]]))
        cols.append((f"m_{tk.name}", "kg", P[:, op[f"m_{tk.name}"][0]]))
    if "m_e" in op:
        cols.append(("m_e", "kg", P[:, op["m_e"][0]]))
    units = {"energy": "J", "momentum": "kg m/s", "angular_momentum": "kg m^2/s",
             "rod_length": "m^2", "rod_rate": "m^2/s", "attitude": "1"}
    for name, val in invariants.items():
        if val.shape[1] == 1:
            cols.append((name, units[name], val[:, 0]))
        else:
            labels = ([f"{name}[{k}]" for k in range(val.shape[1])] if name in ("momentum", "angular_momentum")
                      else [f"{name}_{tk.name}" for tk in v.tanks])
            for k, lab in enumerate(labels):
                cols.append((lab, units[name], val[:, k]))
    names = [n for n, _, _ in cols]
    clash = sorted({n for n in names if names.count(n) > 1} | (set(names) & NPZ_MATRICES))
    if clash:  # every output table is keyed by these names: a repeated one would lose a column
        raise RuntimeError(f"output columns named twice: {', '.join(clash)}")
    return Derived(cols, U, P, C, invariants)


# ----------------------------------------------------------------------------------------------
# Conservation: which invariants the scenario conserves, and their drift
# ----------------------------------------------------------------------------------------------


def conservation(m: Model, sc: Scenario) -> dict[str, str]:
    """Invariant -> "" if the scenario conserves it, else the reason it does not."""
    v = m.vehicle
    forces = [k for k, prog in sc.inputs.items()
              if k != "R_point" and any(any(a != 0 for a in row) for row in prog.value)]
    if sc.burn:
        forces.append("R (burn)")
    if v.gravity == "none":
        grav = ""
    elif v.gravity == "uniform":
        g = sc.parameters.get("g", v.g)
        grav = "" if all(a == 0 for a in g) else "uniform gravity"
    else:
        mu = sc.parameters.get("mu", (v.mu,))[0]
        grav = "" if mu == 0 else "central gravity"
    why_f = f"applied {', '.join(forces)}" if forces else ""
    out = {}
    out["momentum"] = "; ".join(r for r in (why_f, grav) if r)
    out["angular_momentum"] = "; ".join(r for r in (why_f, grav if grav == "uniform gravity" else "") if r)
    out["energy"] = "; ".join(r for r in (why_f, "variable mass and rod length" if sc.burn else "",
                                          "slosh damping" if damped(m, sc) else "") if r)
    return out


def damped(m: Model, sc: Scenario) -> bool:
    """Whether scenario ``sc`` damps the slosh (a damping ratio, a viscosity or a rate set)."""
    v = m.vehicle
    if not v.damping:
        return False
    if sc.burn is not None:
        return any((tf.viscosity or 0) > 0 or (tf.damping_ratio if tf.damping_ratio is not None
                                               else tk.damping_ratio) > 0
                   for tk, tf in ((tk, sc.burn.tanks[tk.name]) for tk in v.tanks))
    forced = bool({"R", "F_e"} & set(sc.inputs))  # without a specific force the ratio damps nothing
    return any(sc.parameters[f"c_{tk.name}"][0] > 0 if f"c_{tk.name}" in sc.parameters
               else forced and tk.damping_ratio > 0 for tk in v.tanks)


def invariant_tolerance(sc: Scenario) -> float:
    """The relative drift allowed to an invariant the scenario conserves (limits.INVARIANT_TOL)."""
    return max(INVARIANT_TOL, 1e4 * sc.rtol) if sc.integrator != "rk4" else INVARIANT_TOL


def _verdict(value: float, tol: float, expected: bool = True) -> str:
    """``held``, ``violated``, ``non-finite`` or (a drift the scenario does not forbid) ``not expected``."""
    if not math.isfinite(value):
        return "non-finite"
    if not expected:
        return "not expected"
    return "held" if value <= tol else "violated"


def drift_summary(m: Model, sc: Scenario, d: Derived) -> dict:
    """Each invariant's largest drift, judged against its scale: an invariant the scenario
    conserves (energy and momenta, :func:`conservation`) is ``held`` within
    :func:`invariant_tolerance` of its magnitude or ``violated``; a constraint residual (rod
    length and rate, eqs. (22)-(23), attitude) relative to its scale is ``held`` up to
    limits.CONSTRAINT_TOL, ``violated`` above; ``failed`` marks one above limits.CONSTRAINT_FAIL.
    A non-finite value is ``non-finite``, never conserved."""
    why = conservation(m, sc)
    tol = invariant_tolerance(sc)
    out = {}
    inv = d.invariants
    with np.errstate(all="ignore"):  # an overflowed run is judged, not warned about
        e = inv["energy"][:, 0]
        scale = max(abs(e[0]), 1e-300)
        drifts = {"energy": (float(e[0]), float(e[-1]), float(np.max(np.abs(e - e[0])) / scale))}
        for name in ("momentum", "angular_momentum"):
            a = inv[name]
            dev = np.linalg.norm(a - a[0], axis=1)
            drifts[name] = (a[0].tolist(), a[-1].tolist(), float(np.max(dev) / max(np.linalg.norm(a[0]), 1e-300)))
    for name, (first, last, rel) in drifts.items():
        status = _verdict(rel, tol, why[name] == "")
        if not np.all(np.isfinite(inv[name])):
            status = "non-finite"
        out[name] = {"conserved": status == "held", "status": status, "why_not": why[name], "tolerance": tol,
                     "initial": first, "final": last, "max_relative_drift": rel}
    for name, rel_scale in _constraint_scales(m, d).items():
        a = np.abs(inv[name])
        with np.errstate(all="ignore"):
            rel = float(np.max(a / rel_scale)) if a.size else 0.0
        status = _verdict(rel if np.all(np.isfinite(a)) else math.nan, CONSTRAINT_TOL)
        out[name] = {"conserved": status == "held", "status": status, "why_not": "", "tolerance": CONSTRAINT_TOL,
                     "max_abs_residual": float(np.max(a)) if a.size else 0.0,
                     "final_abs_residual": float(np.max(a[-1])) if a.size else 0.0,
                     "max_relative_residual": rel, "failed": not rel <= CONSTRAINT_FAIL}
    return out


def _constraint_scales(m: Model, d: Derived) -> dict[str, np.ndarray]:
    """What each constraint residual is measured against, per sample and tank: l^2 for
    |r_da|^2 - l^2, l^2 x 1 rad/s for r_da . r-dot_da - l l-dot, 1 for the attitude's."""
    tanks = m.vehicle.tanks
    l2 = np.column_stack([d.get(f"l_{tk.name}") ** 2 for tk in tanks]) if tanks else np.ones((d.u.shape[0], 0))
    return {"rod_length": l2, "rod_rate": l2, "attitude": np.ones_like(d.invariants["attitude"])}


def failure(s: dict) -> str | None:
    """The one-line reason a run's result cannot be trusted (its constraints failed, an invariant
    is not finite), or None."""
    inv = s["invariants"]
    for name in ("rod_length", "rod_rate", "attitude"):
        r = inv[name]
        if r["status"] == "non-finite":
            return f"the {name.replace('_', ' ')} residual became non-finite"
        if r["failed"]:
            return (f"the {name.replace('_', ' ')} constraint drifted to {r['max_relative_residual']:.3g} of its "
                    f"scale (limit {CONSTRAINT_FAIL:g}): the rods are no longer rigid; add drift control "
                    "([scenario.*.drift] baumgarte, project) or tighten the integrator")
    for name in ("energy", "momentum", "angular_momentum"):
        if inv[name]["status"] == "non-finite":
            return f"the {name.replace('_', ' ')} is not finite along the run (overflow: check the magnitudes)"
    return None


def summary(m: Model, sc: Scenario, tr: Trajectory, d: Derived, wall: float, kernel: str) -> dict:
    """``summary.json``'s content: the scenario, integrator, peaks, fill, drift."""
    v = m.vehicle
    tanks = {}
    for tk in v.tanks:
        th = d.get(f"deflection_{tk.name}")
        tanks[tk.name] = {"max_deflection_deg": float(np.max(th)), "final_deflection_deg": float(th[-1]),
                          "max_deflection_rate_deg_s": float(np.max(d.get(f"deflection_rate_{tk.name}"))),
                          "l_initial": float(d.get(f"l_{tk.name}")[0]),
                          "l_final": float(d.get(f"l_{tk.name}")[-1]),
                          "bob_mass_initial": float(d.get(f"m_{tk.name}")[0]),
                          "bob_mass_final": float(d.get(f"m_{tk.name}")[-1])}
    out = {
        "scenario": sc.name, "description": " ".join(sc.description.split()), "warnings": list(sc.warnings),
        "vehicle": v.name, "config": v.source, "frame": v.frame, "attitude": v.attitude,
        "gravity": v.gravity, "pendulums": v.n, "kernel": kernel,
        "duration_s": sc.duration, "output_step_s": sc.output_step, "integrator": sc.integrator,
        "rtol": sc.rtol if sc.integrator != "rk4" else None,
        "atol": sc.atol if sc.integrator != "rk4" else None,
        "rk4_step_s": sc.step if sc.integrator == "rk4" else None,
        "drift_control": {"baumgarte": list(sc.drift.baumgarte) if sc.drift.baumgarte else None,
                          "projection": sc.drift.project},
        "integrator_stats": tr.stats, "wall_time_s": round(wall, 3),
        "tanks": tanks,
        "final": {"yaw_pitch_roll_deg": [float(d.get(a)[-1]) for a in ("yaw", "pitch", "roll")],
                  **rotation_from_start(d.C),
                  "omega_body_deg_s": [float(d.get(f"omega_body[{k}]")[-1]) for k in range(3)],
                  "delta_v_inertial_m_s": [float(d.get(f"v_op_inertial[{k}]")[-1]
                                                 - d.get(f"v_op_inertial[{k}]")[0]) for k in range(3)]},
        "invariants": drift_summary(m, sc, d),
    }
    if "m_e" in [e.name for e in m.layout_p.entries]:
        me = d.get("m_e")
        out["body_mass_kg"] = {"initial": float(me[0]), "final": float(me[-1])}
    if sc.control is not None and any(n == "attitude_error[0]" for n, _, _ in d.columns):
        out["control"] = control_summary(sc, d)
    return out


def control_summary(sc: Scenario, d: Derived) -> dict:
    """A closed loop's end: the attitude error to the target (the rotation angle 2 asin(|e| / 2)),
    the largest held command per axis against the actuator's limit, and the share of the outputs at
    which a command sat on its limit (saturation for a while, or a limit cycle)."""
    assert sc.control is not None
    e = np.radians(np.column_stack([d.get(f"attitude_error[{k}]") for k in range(3)]))
    angle = np.degrees(2 * np.arcsin(np.clip(np.linalg.norm(e, axis=1) / 2, 0.0, 1.0)))
    cmd = np.column_stack([d.get(f"control_command[{k}]") for k in range(3)])
    mx = np.array(sc.control.max)
    at_limit = np.any(np.isfinite(mx) & (np.abs(cmd) >= mx * (1 - 1e-9)), axis=1)
    half = angle.size // 2  # the second half of the run: where a settled loop should be
    return {"final_attitude_error_deg": float(angle[-1]),
            "max_attitude_error_second_half_deg": float(angle[half:].max()),
            "max_command": [float(a) for a in np.abs(cmd).max(axis=0)],
            "actuator_max": [float(a) if np.isfinite(a) else None for a in mx],
            "saturated_share": float(at_limit.mean()),
            "saturated_share_second_half": float(at_limit[half:].mean())}


def rotation_from_start(C: np.ndarray) -> dict:
    """The final attitude as one rotation from the initial one: its angle (0..180 deg) and unit
    axis in the initial body axes. Unlike 3-2-1 angles it has no singularity at 90 deg of pitch,
    so a pitch manoeuvre past 90 deg reads as what it is."""
    R = C[0].T @ C[-1]  # final body axes in initial body axes
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # 2 sin(angle) axis
    angle = math.degrees(math.atan2(float(np.linalg.norm(v)) / 2, (float(np.trace(R)) - 1) / 2))
    if np.linalg.norm(v) > 1e-9:
        axis = v / np.linalg.norm(v)
    elif angle > 90:  # a half turn: the axis from the symmetric part
        k = int(np.argmax(np.diag(R)))
        axis = (R[:, k] + np.eye(3)[k]) / np.linalg.norm(R[:, k] + np.eye(3)[k])
    else:
        axis = np.array([1.0, 0.0, 0.0])
    return {"rotation_from_start_deg": angle, "rotation_axis_initial_body": axis.tolist()}


def _num(x) -> str:
    return "non-finite" if x is None or not math.isfinite(x) else f"{x:.2e}"


def summary_text(s: dict) -> str:
    """The simulation summary as the terminal shows it."""
    lines = [f"scenario {s['scenario']}: {s['description']}"]
    lines += [f"  warning: {w}" for w in s.get("warnings", [])]
    lines.append(f"  {s['vehicle']} ({s['frame']} axes, {s['pendulums']} pendulums), {s['kernel']}, "
                 f"{s['integrator']}"
                 + (f" rtol {s['rtol']:g} atol {s['atol']:g}" if s["rtol"] else f" h = {s['rk4_step_s']:g} s")
                 + f", {s['duration_s']:g} s simulated in {s['wall_time_s']:.2f} s")
    if "body_mass_kg" in s:
        lines.append(f"  body mass {s['body_mass_kg']['initial']:.1f} -> {s['body_mass_kg']['final']:.1f} kg")
    for name, t in s["tanks"].items():
        lines.append(f"  {name}: max deflection {t['max_deflection_deg']:.3f} deg (final "
                     f"{t['final_deflection_deg']:.3f}), rod {t['l_initial']:.4f} -> {t['l_final']:.4f} m, "
                     f"bob {t['bob_mass_initial']:.1f} -> {t['bob_mass_final']:.1f} kg")
    f = s["final"]
    lines.append(f"  final attitude: rotated {f['rotation_from_start_deg']:.4f} deg about ["
                 + ", ".join(f"{a:.4f}" for a in f["rotation_axis_initial_body"]) + "] (initial body axes); "
                 "3-2-1 " + ", ".join(f"{a:.4f}" for a in f["yaw_pitch_roll_deg"]) + " deg")
    # the change of the inertial velocity, gravity's share in it: not the propulsive delta-v (a
    # newcomer read the burn's -520 m/s, g x 60 s, as the engine's)
    grav = ", gravity's share included" if s["gravity"] != "none" else ""
    lines.append(f"  velocity change (inertial axes{grav}) "
                 + ", ".join(f"{a:.3f}" for a in f["delta_v_inertial_m_s"]) + " m/s")
    lines.append("  invariants:")
    for name, r in s["invariants"].items():
        if "max_relative_drift" in r:
            tag = {"held": "conserved", "not expected": f"not conserved here ({r['why_not']})"}.get(
                r["status"], f"{r['status'].upper()}: the scenario conserves it, tolerance {r['tolerance']:.0e}")
            lines.append(f"    {name:<17} max relative change {_num(r['max_relative_drift'])}  [{tag}]")
        else:
            tag = "held" if r["status"] == "held" else f"{r['status'].upper()}, tolerance {r['tolerance']:.0e}"
            lines.append(f"    {name:<17} max |residual| {_num(r['max_abs_residual'])}, "
                         f"{_num(r['max_relative_residual'])} of its scale  [{tag}]")
    if "control" in s:
        c = s["control"]
        lines.append(f"  closed loop: attitude error to the target {c['final_attitude_error_deg']:.4g} deg at the end "
                     f"(largest over the second half {c['max_attitude_error_second_half_deg']:.4g} deg); commands at "
                     f"the actuator's limit at {100 * c['saturated_share']:.1f} % of the outputs"
                     + (f", {100 * c['saturated_share_second_half']:.1f} % over the second half: saturated or a limit "
                        "cycle" if c["saturated_share_second_half"] > 0.05 else ""))
    if "guidance" in s:
        lines += guidance_text(s["guidance"])
    return "\n".join(lines)


def guidance_text(g: dict) -> list[str]:
    """The lines of a guided run (sloshgen.guidance): each plan, then the errors with and without
    re-planning."""
    lines = [f"  guidance: study {g['study']}, {len(g['plans']) - 1} re-plans"]
    for p in g["plans"]:
        what = "kept the programme in force" if p["kept_previous"] else f"ends at t = {p['ends_s']:.4g} s"
        lines.append(f"    t = {p['t_s']:<6g} {p['status']}, {p['iterations']} iterations, "
                     f"{p['solve_s']:.2f} s: {what}")
    for label in ("guided", "open_loop"):
        e = g[label]["manoeuvre_end"]
        lines.append(f"    {'re-planned' if label == 'guided' else 'first programme alone':<22} at the manoeuvre's end "
                     f"(t = {e['t_s']:.4g} s): attitude error {e['attitude_error_deg']:.4f} deg, rate "
                     f"{e['rate_deg_s']:.4f} deg/s, deflection "
                     + ", ".join(f"{n} {v:.3f}" for n, v in e["deflection_deg"].items()) + " deg")
    return lines


# ----------------------------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------------------------


def write_csv(path, d: Derived) -> None:
    """``trajectory.csv``: a header row ``name [unit]``, one row per output time."""
    header = ",".join(f"{n} [{u}]" for n, u, _ in d.columns)
    data = np.column_stack([val for _, _, val in d.columns])
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.17g")


def read_csv(path) -> tuple[list[str], np.ndarray]:
    """The header and the data of a CSV written by :func:`write_csv` (or the C driver)."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


#: the arrays ``trajectory.npz`` holds besides the columns
NPZ_MATRICES = frozenset({"x", "u", "p", "columns", "units"})


def write_npz(path, tr: Trajectory, d: Derived) -> None:
    """``trajectory.npz``: the CSV's columns as arrays plus the x, u, p matrices. Not compressed:
    doubles of a trajectory deflate by a quarter at most, for 0.1 s of a 0.5 s command."""
    arrays: dict[str, Any] = {n: val for n, _, val in d.columns}
    np.savez(path, x=tr.x, u=d.u, p=d.p, columns=np.array([n for n, _, _ in d.columns]),
                        units=np.array([u for _, u, _ in d.columns]), **arrays)


def write_json(path, obj) -> None:
    """``obj`` as indented JSON (:func:`sloshgen.staging.json_text`: a non-finite number is null)."""
    Path(path).write_text(json_text(obj), encoding="utf-8")


def plots(out, m: Model, sc: Scenario, d: Derived, s: dict) -> list[str]:
    """Attitude, slosh, translation, invariant (and, for a burn, mass) plots into ``out``; names.
    Each figure is a job of module-level parts (:func:`_figure`), so a painter process can draw it
    (sloshgen.plotting.start_painter)."""
    t = d.get("t")
    v = m.vehicle
    title = f"{v.name}: scenario {sc.name}"
    figures = [("attitude", "attitude", _plot_attitude), ("slosh", "slosh (pendulum analogs)", _plot_slosh),
               ("translation", "translation", _plot_translation), ("invariants", "invariant drift", _plot_invariants)]
    if sc.burn is not None:
        figures.append(("mass", "variable mass (fill model)", _plot_mass))
    if sc.control is not None:
        figures.append(("control", "closed loop", _plot_control))
    if "guidance" in s:
        figures.append(("guidance", "guidance re-planning", _plot_guidance))
    draw_all([functools.partial(_figure, out, name, f"{title}: {what}", draw, t, v, d, s)
              for name, what, draw in figures])
    return [f"{name}.png" for name, _, _ in figures]


def _figure(out, name: str, title: str, draw, t, v, d: Derived, s: dict) -> str:
    """One 2 x 1 figure of ``draw`` into ``out/name.png``; its file name."""
    plt = pyplot()
    # a line simplified where it deviates by less than a pixel: the residual plots' noise at 1e-16
    # is thousands of segments a pixel apart (0.2 s of the burn's plots)
    with plt.rc_context({"path.simplify_threshold": 1.0}):
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        draw(ax, t, v, d, s)
        ax[1].set_xlabel("t [s]")
        ax[0].set_title(title)
        # fixed margins for the fixed 2 x 1 layout: tight_layout measured every text of the figure
        # (1 s of the burn's 2.2 s of plots)
        fig.subplots_adjust(left=0.11, right=0.97, bottom=0.08, top=0.94, hspace=0.08)
        return save(fig, out / f"{name}.png", dpi=110)


def _plot_control(ax, t, v, d: Derived, s: dict) -> None:
    """The attitude error the controller sees and its held command (docs/control.md)."""
    for k, lab in enumerate("xyz"):
        ax[0].plot(t, d.get(f"attitude_error[{k}]"), label=f"e_{lab}")
    ax[0].set_ylabel("attitude error e [deg]")
    ax[0].legend()
    unit = next(u for n, u, _ in d.columns if n == "control_command[0]")
    for k, lab in enumerate("xyz"):
        ax[1].step(t, d.get(f"control_command[{k}]"), where="pre", label=f"command {lab}")
    ax[1].set_ylabel(f"held command [{unit}]")
    ax[1].legend()


def _plot_guidance(ax, t, v, d: Derived, s: dict) -> None:
    """The torque programme flown (each re-plan from its instant) and the attitude error to the
    target, re-planned and with the first programme alone (sloshgen.guidance)."""
    g = s["guidance"]
    prog = g["programme"]
    tk = [*prog["t"], t[-1]]
    for k, lab in enumerate("xyz"):
        vals = [row[k] for row in prog["value"]]
        ax[0].step(tk, [*vals, vals[-1]], where="post", label=f"T_e,{lab}")
    for p in g["plans"][1:]:
        for a in ax:
            a.axvline(p["t_s"], color="0.6" if not p["kept_previous"] else "r", lw=0.6, ls="--")
    ax[0].set_ylabel("torque programme [N m]")
    ax[0].legend(fontsize=8)
    ax[1].semilogy(t, np.maximum(d.get("target_error"), 1e-6), label="re-planned")
    ax[1].semilogy(t, np.maximum(d.get("target_error_open_loop"), 1e-6), label="first programme alone")
    ax[1].set_ylabel("error to the target [deg]")
    ax[1].legend(fontsize=8)


def _plot_attitude(ax, t, v, d: Derived, s: dict) -> None:
    for a in ("yaw", "pitch", "roll"):
        ax[0].plot(t, d.get(a), label=a)
    ax[0].set_ylabel("Euler angles 3-2-1 [deg]")
    ax[0].legend()
    for k, lab in enumerate("xyz"):
        ax[1].plot(t, d.get(f"omega_body[{k}]"), label=f"omega_{lab}")
    ax[1].set_ylabel("angular rate, body [deg/s]")
    ax[1].legend()


def _plot_slosh(ax, t, v, d: Derived, s: dict) -> None:
    for tk in v.tanks:
        ax[0].plot(t, d.get(f"deflection_{tk.name}"), label=tk.name)
        ax[1].plot(t, d.get(f"deflection_rate_{tk.name}"), label=tk.name)
    ax[0].set_ylabel("deflection from rest [deg]")
    ax[1].set_ylabel("rod angular rate rel. body [deg/s]")
    ax[0].legend()


def _plot_translation(ax, t, v, d: Derived, s: dict) -> None:
    for k, lab in enumerate("xyz"):
        r = d.get(f"r_op_inertial[{k}]")
        vv = d.get(f"v_op_inertial[{k}]")
        ax[0].plot(t, r - r[0], label=f"{lab} - {lab}(0)")
        ax[1].plot(t, vv - vv[0], label=f"v_{lab} - v_{lab}(0)")
    ax[0].set_ylabel("position of p, inertial [m]")
    ax[1].set_ylabel("velocity of p, inertial [m/s]")
    ax[0].legend()
    ax[1].legend()


def _plot_invariants(ax, t, v, d: Derived, s: dict) -> None:
    inv = d.invariants
    tiny = 1e-300
    e = inv["energy"][:, 0]
    for name, series in (("energy", np.abs(e - e[0]) / max(abs(e[0]), tiny)),
                         ("momentum", np.linalg.norm(inv["momentum"] - inv["momentum"][0], axis=1)
                          / max(np.linalg.norm(inv["momentum"][0]), tiny)),
                         ("angular momentum", np.linalg.norm(inv["angular_momentum"]
                                                             - inv["angular_momentum"][0], axis=1)
                          / max(np.linalg.norm(inv["angular_momentum"][0]), tiny))):
        key = name.replace(" ", "_")
        tag = "" if s["invariants"][key]["conserved"] else " (not conserved here)"
        ax[0].semilogy(t, np.maximum(series, 1e-18), label=name + tag)
    ax[0].set_ylabel("relative change")
    ax[0].legend(fontsize=8)
    for k, tk in enumerate(v.tanks):
        ax[1].semilogy(t, np.maximum(np.abs(inv["rod_length"][:, k]), 1e-18),
                       label=f"|r_da|^2 - l^2, {tk.name}")
        ax[1].semilogy(t, np.maximum(np.abs(inv["rod_rate"][:, k]), 1e-18), "--",
                       label=f"r_da.r'_da - l l', {tk.name}")
    ax[1].semilogy(t, np.maximum(np.abs(inv["attitude"][:, 0]), 1e-18), ":", label="attitude")
    ax[1].set_ylabel("constraint residual")
    ax[1].legend(fontsize=7)
    # residuals span up to 18 decades: eight minor ticks per decade are a grey comb there, and
    # laying them out was 0.17 s of this figure's 0.42 s
    from matplotlib.ticker import NullLocator  # (matplotlib only when plotting)

    for a in ax:
        a.yaxis.set_minor_locator(NullLocator())


def _plot_mass(ax, t, v, d: Derived, s: dict) -> None:
    ax[0].plot(t, d.get("m_e"), label="body (dry + non-sloshing liquid)")
    for tk in v.tanks:
        ax[0].plot(t, d.get(f"m_{tk.name}"), label=f"bob {tk.name}")
        ax[1].plot(t, d.get(f"l_{tk.name}"), label=f"rod {tk.name}")
    ax[0].set_ylabel("mass [kg]")
    ax[1].set_ylabel("pendulum length [m]")
    ax[0].legend()
    ax[1].legend()


def compare(ref: Trajectory, other: Trajectory, sc: Scenario) -> dict:
    """Largest difference between two trajectories on the same grid, per component scaled by
    that component's largest magnitude (at least 1)."""
    if ref.x.shape != other.x.shape or np.max(np.abs(ref.t - other.t)) > 1e-9 * max(1.0, sc.duration):
        raise ValueError("the trajectories are not on the same time grid")
    scale = np.maximum(1.0, np.max(np.abs(ref.x), axis=0))
    diff = np.max(np.abs(ref.x - other.x) / scale)
    what = ("the same engine code, so 0 expected" if ref.integrator.endswith("(C engine)") else
            "the Python reference loop: round-off for rk4, the tolerance for dop853")
    return {"max_relative_difference": float(diff), "compared_with": f"{ref.integrator}: {what}"}
