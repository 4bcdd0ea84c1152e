"""`sloshgen optimize <study>`: solve, verify by replay, compare with the rigid-body programme, write.

Files (one directory, all or nothing): ``solution.json`` (the optimum, IPOPT's status, iterations,
timings per function and derivative evaluation, constraint violation, the replay checks and the
comparison metrics), ``solution.npz`` (nodes, controls, replayed trajectories) and plots
``controls.png``, ``attitude.png``, ``slosh.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import ocp
from .errors import RunError
from .mission.studies import Study
from .results import write_json
from .staging import Staging


@dataclass
class StudyResult:
    """A solved study: the optimum, the rigid-body comparisons, their replays, the summary."""

    setup: ocp.Setup
    optimum: ocp.Solution
    comparisons: dict  # label -> Solution (rigid-body programmes)
    replays: dict  # label -> Replay (DOP853), plus "optimum (rk4)"
    summary: dict

    def write(self, out, plots: bool = True) -> list[str]:
        """``solution.json``, ``solution.npz`` and the plots into ``out``, all or nothing."""
        staged = Staging(out)
        with staged as stage:
            write_json(stage / "solution.json", self.summary)
            write_npz(stage / "solution.npz", self)
            if plots:
                plot_study(stage, self)
        return staged.names

    def text(self) -> str:
        return summary_text(self.summary)


def optimize(mission, study: str | Study, kernel: str = "external", say=lambda m: None) -> StudyResult:
    """Solve the mission's study ``study`` (a name, or a study from :meth:`Mission.study`); an
    optimiser that does not converge is a :class:`~sloshgen.errors.RunError` (nothing to write)."""
    st = study if isinstance(study, Study) else mission.study(study)
    res = run(mission.vehicle, st, kernel=kernel, say=say)
    stats = res.optimum.stats
    if not stats.get("success", False):
        raise RunError(f"optimize {st.name}: IPOPT did not converge "
                       f"({stats.get('return_status', 'unknown status')}); no solution written")
    return res


def run(v, st: Study, kernel: str = "external", say=lambda m: None) -> StudyResult:
    """Solve study ``st`` for vehicle ``v``: rigid-body programme, slosh-aware optimum, replays."""
    t0 = time.perf_counter()
    s = ocp.setup(v, st, kernel)
    say(f"rigid-body programme ({st.name})")
    rigid = ocp.solve_rigid(s)
    comps = {"rigid optimum": rigid}
    if st.control == "gimbal":
        comps["abrupt switch"] = ocp.solve_rigid(s, abrupt=True)
    say(f"slosh-aware optimum with the {kernel} kernel (IPOPT)")
    opt, _ = ocp.solve(s, rigid)
    say("replaying through the simulator")
    replays = {"optimum": ocp.replay(s, opt, "dop853"), "optimum (rk4)": ocp.replay(s, opt, "rk4")}
    for label, sol in comps.items():
        replays[label] = ocp.replay(s, sol, "dop853")
    summ = summary(s, opt, comps, replays, kernel, time.perf_counter() - t0)
    return StudyResult(s, opt, comps, replays, summ)


def summary(s, opt, comps, replays, kernel, wall) -> dict:
    """``solution.json``'s content: the optimum, IPOPT's statistics, replays, comparisons."""
    st = s.study
    return {
        "study": st.name, "description": st.description, "vehicle": s.vehicle.name,
        "kernel": kernel, "transcription": f"multiple shooting, {st.intervals} intervals x "
        f"{st.substeps} RK4 steps, controls held per interval", "free_time": st.free_time,
        "control": {"kind": st.control, "bound": st.bound, "rate_bound": st.rate_bound,
                    "unit": "N m" if st.control == "torque" else "deg"},
        "optimum": {"T_s": opt.T, "objective": opt.objective, "ipopt": opt.stats,
                    "solve_s": opt.solve_s, "max_constraint_violation": opt.constraint_violation,
                    "evaluations": opt.timings,
                    "controls": (np.asarray(opt.w) * st.bound).tolist()},
        "replay": {"dop853": replays["optimum"].metrics, "rk4": replays["optimum (rk4)"].metrics},
        "comparisons": {label: {"T_s": sol.T, "ipopt": sol.stats,
                                "replay_on_slosh_model": replays[label].metrics}
                        for label, sol in comps.items()},
        "wall_s": round(wall, 2),
    }


def summary_text(sm: dict) -> str:
    """The study's summary as the terminal shows it."""
    o = sm["optimum"]
    lines = [f"study {sm['study']}: {sm['description']}",
             f"  {sm['transcription']}; kernel {sm['kernel']}",
             f"  IPOPT {o['ipopt'].get('return_status')} in {o['ipopt'].get('iter_count')} iterations, "
             f"{o['solve_s']:.2f} s; T = {o['T_s']:.4f} s, objective {o['objective']:.6g}, "
             f"max constraint violation {o['max_constraint_violation']:.1e}",
             f"  replay: nodes vs simulator {sm['replay']['dop853'].get('max_node_difference', float('nan')):.1e} "
             f"(DOP853), {sm['replay']['rk4'].get('max_node_difference', float('nan')):.1e} (RK4, same step)"]
    rows = [("optimum (slosh-aware)", sm["replay"]["dop853"])]
    rows += [(label, c["replay_on_slosh_model"]) for label, c in sm["comparisons"].items()]
    tanks = [k[len("deflection_deg_at_end_"):] for k in rows[0][1] if k.startswith("deflection_deg_at_end_")]
    lines.append("  on the slosh model:            attitude err [deg]  rate [deg/s]  "
                 + "  ".join(f"{t} slosh at end / after [deg]" for t in tanks))
    for label, m in rows:
        lines.append(f"    {label:<26} {m['attitude_error_deg_at_end']:>12.2e}  {m['rate_deg_s_at_end']:>12.2e}  "
                     + "  ".join(f"{m['deflection_deg_at_end_' + t]:>14.3g} / "
                                 f"{m['max_deflection_deg_after_' + t]:<10.3g}" for t in tanks))
    return "\n".join(lines)


def write_npz(path, res: StudyResult) -> None:
    """``solution.npz``: nodes, controls and every replayed trajectory."""
    arrays: dict[str, Any] = {"T": res.optimum.T, "t_nodes": res.optimum.t_nodes, "x_nodes": res.optimum.x,
              "controls": np.asarray(res.optimum.w) * res.setup.study.bound}
    for label, rp in res.replays.items():
        key = label.replace(" ", "_").replace("(", "").replace(")", "")
        arrays[f"replay_{key}_t"] = rp.run.trajectory.t
        arrays[f"replay_{key}_x"] = rp.run.trajectory.x
    for label, sol in res.comparisons.items():
        arrays[f"{label.replace(' ', '_')}_controls"] = np.asarray(sol.w) * res.setup.study.bound
    np.savez_compressed(path, **arrays)


def plot_study(out, res: StudyResult) -> list[str]:
    """``controls.png``, ``attitude.png``, ``slosh.png`` into ``out``; the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st = res.setup.study
    made = []
    unit = "T_e,y [N m]" if st.control == "torque" else "gimbal pitch [deg]"
    series = [("optimum (slosh-aware)", res.optimum)] + list(res.comparisons.items())

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for label, sol in series:
        tt = st.start + np.linspace(0, sol.T, st.intervals + 1)
        ax.step(tt, np.append(sol.w, sol.w[-1]) * st.bound, where="post", label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(unit)
    ax.set_title(f"study {st.name}: control programmes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "controls.png", dpi=110)
    plt.close(fig)
    made.append("controls.png")

    labels = ["optimum"] + list(res.comparisons)
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for label in labels:
        d = res.replays[label].derived
        t = d.get("t")
        name = "optimum (slosh-aware)" if label == "optimum" else label
        ax[0].plot(t, d.get("pitch"), label=name)
        ax[1].plot(t, d.get("omega_body[1]"), label=name)
    ax[0].axhline(st.angle_deg, color="k", lw=0.6, ls=":")
    ax[0].set_ylabel("pitch [deg]")
    ax[1].set_ylabel("pitch rate [deg/s]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"study {st.name}: programmes replayed on the slosh model (DOP853)")
    fig.tight_layout()
    fig.savefig(out / "attitude.png", dpi=110)
    plt.close(fig)
    made.append("attitude.png")

    tanks = [tk.name for tk in res.setup.vehicle.tanks]
    fig, axs = plt.subplots(len(tanks), 1, figsize=(8, 3 * len(tanks)), sharex=True, squeeze=False)
    for i, tk in enumerate(tanks):
        for label in labels:
            d = res.replays[label].derived
            name = "optimum (slosh-aware)" if label == "optimum" else label
            axs[i, 0].semilogy(d.get("t"), np.maximum(d.get(f"deflection_{tk}"), 1e-6), label=name)
        if st.terminal == "hard":
            axs[i, 0].axhline(st.slosh_deg, color="k", lw=0.6, ls=":")
        axs[i, 0].axvline(st.start + res.optimum.T, color="grey", lw=0.6)
        axs[i, 0].set_ylabel(f"{tk} deflection [deg]")
    axs[-1, 0].set_xlabel("t [s]")
    axs[0, 0].legend(fontsize=8)
    axs[0, 0].set_title(f"study {st.name}: slosh during and after the manoeuvre")
    fig.tight_layout()
    fig.savefig(out / "slosh.png", dpi=110)
    plt.close(fig)
    made.append("slosh.png")
    return made
