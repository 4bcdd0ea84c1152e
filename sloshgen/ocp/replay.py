"""Replay of an optimum through the simulator: the scenario that flies its control programme
(held per interval) from t = 0, the run on the compiled kernels, and what it measures against
the study's target and bounds."""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sloshgen.dynamics import offsets
from sloshgen.mission.scenario import param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.simulation.results import Derived, evaluate
from sloshgen.simulation.run import Run, run
from sloshgen.validate import ConfigError

from .nlp import Solution
from .problem import Problem, physical_controls, quat_conj_mul, target_quaternion


def replay_scenario(s: Problem, sol: Solution, integrator: str):
    """The scenario that flies the control programme ``sol.w`` (held per interval), from t = 0
    (the manoeuvre starts at ``study.start``) to ``coast_after`` seconds past its end."""
    name, raw = replay_table(s, sol, integrator)
    return parse_scenario(name, raw, s.vehicle, param_sizes(s.vehicle))


def replay_table(s: Problem, sol: Solution, integrator: str, base: dict | None = None) -> tuple[str, dict]:
    """The raw scenario table of :func:`replay_scenario` and its name; ``base``: the scenario table
    it flies in (default the study's; a robust member's own). RK4 steps at the transcription's
    finest step (its own, on a mesh the certificate did not refine)."""
    st = s.study
    N, Msub = st.intervals, max(st.interval_substeps)
    h = sol.T / (N * Msub)
    n_start = st.start / h
    aligned = abs(n_start - round(n_start)) <= 1e-9 * max(1.0, n_start)
    if aligned:  # outputs at the RK4 steps: the nodes are output times
        out = h
        n_total = int(round(st.start / h)) + N * Msub + int(math.ceil(st.coast_after / h - 1e-9))
    elif integrator == "rk4":
        raise ConfigError(f"study.{st.name}: the start {st.start} s is not on the RK4 grid "
                          f"(h = {h:g} s); replay with dop853")
    else:  # a free-time programme off the grid: a fine output grid, switches stay exact (DOP853
        out = 0.005  # restarts at every switch)
        n_total = int(math.ceil((st.start + sol.T + st.coast_after) / out - 1e-9))
    times = [0.0] + [st.start + k * sol.T / N for k in range(N + 1)]
    raw = dict(st.base if base is None else base)
    raw.update({"duration": n_total * out, "output_step": out, "step": h if aligned else out,
                "integrator": integrator, "rtol": 1e-11, "atol": 1e-11})
    ctrl = physical_controls(st, sol.w)
    if st.control == "torque":
        rows = []
        for c in ctrl:
            T = [0.0, 0.0, 0.0]
            for axis, val in zip(st.control_axes, c):
                T[axis] = float(val)
            rows.append(T)
        vals = [[0.0, 0.0, 0.0]] + rows + [[0.0, 0.0, 0.0]]
        raw["inputs"] = dict(raw.get("inputs", {}), T_e={"t": times, "value": vals, "interpolation": "hold"})
    else:
        vals = [[0.0, 0.0]] + [[float(c[0]), 0.0] for c in ctrl] + [[0.0, 0.0]]
        raw["burn"] = dict(raw["burn"], gimbal_deg={"t": times, "value": vals, "interpolation": "hold"})
    if st.start == 0.0:  # a program starting at 0: drop the leading zero segment
        times = times[1:]
        vals = vals[1:]
        prog = {"t": times, "value": vals, "interpolation": "hold"}
        if st.control == "torque":
            raw["inputs"]["T_e"] = prog
        else:
            raw["burn"]["gimbal_deg"] = prog
    return f"{st.name}_replay", raw


@dataclass
class Replay:
    run: Run
    derived: Derived
    metrics: dict


def replay(s: Problem, sol: Solution, integrator: str = "dop853") -> Replay:
    """Replay the programme of ``sol`` through the simulator (``integrator``) and measure it."""
    k = s.kernels
    sc = replay_scenario(s, sol, integrator)
    r = run(s.vehicle, sc, kernels=k)
    d = evaluate(r, k.external("invariants"))
    st = s.study
    t = r.trajectory.t
    end = st.start + sol.T
    after = t >= end - 1e-9
    i_end = int(np.argmin(np.abs(t - end)))
    qT = target_quaternion(st)
    ox = offsets(r.model.layout_x)
    oq, ow = ox["q"][0], ox["omega"][0]
    q = r.trajectory.x[i_end, oq:oq + 4]
    err = np.array(quat_conj_mul(ca.DM(qT), ca.DM(q))).ravel()
    metrics = {
        "attitude_error_deg_at_end": float(2 * math.degrees(math.asin(min(1.0, float(np.linalg.norm(err[1:4])))))),
        "rate_deg_s_at_end": float(math.degrees(np.linalg.norm(r.trajectory.x[i_end, ow:ow + 3]))),
        "max_rate_deg_s_after": float(math.degrees(np.max(np.linalg.norm(r.trajectory.x[after, ow:ow + 3], axis=1)))),
    }
    during = (t >= st.start - 1e-9) & (t <= end + 1e-9)
    for tk in s.vehicle.tanks:
        th = d.get(f"deflection_{tk.name}")
        metrics[f"deflection_deg_at_end_{tk.name}"] = float(th[i_end])
        metrics[f"max_deflection_deg_during_{tk.name}"] = float(np.max(th[during]))
        metrics[f"max_deflection_deg_after_{tk.name}"] = float(np.max(th[after]))
    # nodes of the optimised trajectory against the replay at the same times
    N = st.intervals
    node_t = st.start + np.arange(N + 1) * sol.T / N
    idx = np.searchsorted(t, node_t - 1e-9)
    on_grid = np.all(idx < t.size) and np.max(np.abs(t[np.minimum(idx, t.size - 1)] - node_t)) < 1e-9
    if sol.x.shape[1] == r.trajectory.x.shape[1] and on_grid:
        scale = np.maximum(1.0, np.max(np.abs(sol.x), axis=0))
        metrics["max_node_difference"] = float(np.max(np.abs(r.trajectory.x[idx] - sol.x) / scale))
    return Replay(r, d, metrics)
