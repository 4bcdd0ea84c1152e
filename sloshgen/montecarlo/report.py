"""What a Monte Carlo study tells: terminal errors against the nominal run, their statistics as
the terminal and ``summary.json`` show them, histograms and scatter plots."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sloshgen.codegen.config import Vehicle
from sloshgen.dynamics.attitude import dcm_from_euler_321_stack, rotation_angle
from sloshgen.mission.dispersions import MonteCarloStudy

from ..plotting import pyplot, save
from .study import Outcome

#: The plots a study writes.
PLOTS = ("histograms.png", "scatter.png")


def terminal_errors(o: Outcome, v: Vehicle) -> dict[str, np.ndarray]:
    """Each run's terminal error against the nominal (undispersed) run."""
    n = o.nominal
    col = o.column

    # the angle of the rotation from the nominal's terminal attitude to the run's (not a norm of
    # 3-2-1 angle differences: those wrap and mix axes; 503 deg was reported for an 8.6 deg error)
    angles = np.radians(np.column_stack([col(f"{a}_deg") for a in ("yaw", "pitch", "roll")]))
    nominal = dcm_from_euler_321_stack(np.radians([[n[f"{a}_deg"] for a in ("yaw", "pitch", "roll")]]))
    att = np.degrees(rotation_angle(nominal, dcm_from_euler_321_stack(angles))) if len(angles) else np.zeros(0)
    rate = np.sqrt(sum((col(f"omega_body_{j}_deg_s") - n[f"omega_body_{j}_deg_s"]) ** 2 for j in range(3)))
    vel = np.sqrt(sum((col(f"v_op_{j}_m_s") - n[f"v_op_{j}_m_s"]) ** 2 for j in range(3)))
    pos = np.sqrt(sum((col(f"r_op_{j}_m") - n[f"r_op_{j}_m"]) ** 2 for j in range(3)))
    out = {"attitude_error_deg": att, "rate_error_deg_s": rate, "velocity_error_m_s": vel,
           "position_error_m": pos, "pitch_error_deg": col("pitch_deg") - n["pitch_deg"]}
    for tk in v.tanks:
        out[f"peak_deflection_{tk.name}_deg"] = col(f"peak_deflection_{tk.name}_deg")
    return out


def statistics(o: Outcome, v: Vehicle) -> dict:
    """Counts, failures and percentiles of the terminal errors against the nominal run."""
    errs = terminal_errors(o, v)
    n_failed, failed = o.failures(20)
    stats = {}
    for k, a in errs.items():
        if a.size == 0:
            continue
        stats[k] = {"mean": float(np.mean(a)), "std": float(np.std(a, ddof=1)) if a.size > 1 else 0.0,
                    "p5": float(np.percentile(a, 5)), "p50": float(np.percentile(a, 50)),
                    "p95": float(np.percentile(a, 95)), "p99": float(np.percentile(a, 99)),
                    "max": float(np.max(a))}
    return {"runs": o.runs, "ok": o.runs - n_failed, "failed": n_failed,
            "failures": [{"run": r["run"], "error": r["error"]} for r in failed],
            "terminal": stats, "computed_batches": len(o.computed_batches),
            "skipped_batches": len(o.skipped_batches),
            "damaged_batches_recomputed": len(o.damaged_batches),
            "foreign_batches_recomputed": len(o.foreign_batches), "wall_s": round(o.wall_s, 2)}


def statistics_text(s: dict) -> str:
    """The statistics as the terminal shows them."""
    lines = [f"{s['runs']} runs: {s['ok']} ok, {s['failed']} failed; {s['computed_batches']} batches "
             f"computed, {s['skipped_batches']} resumed from disk; {s['wall_s']:.1f} s for the batches "
             "(start-up and plots not counted)"]
    if s.get("damaged_batches_recomputed"):
        lines.append(f"  {s['damaged_batches_recomputed']} damaged batch file(s) on disk recomputed")
    if s.get("foreign_batches_recomputed"):
        lines.append(f"  {s['foreign_batches_recomputed']} batch file(s) of another study or seed recomputed")
    lines.append(f"  {'per run':<32} {'mean':>10} {'std':>10} {'p5':>10} {'p50':>10} "
                 f"{'p95':>10} {'p99':>10}")
    for k, st in s["terminal"].items():
        lines.append(f"  {k:<32} " + " ".join(f"{st[q]:>10.4g}" for q in ("mean", "std", "p5", "p50", "p95", "p99")))
    # the header said "terminal error vs nominal" over rows of absolute peaks too (from a newcomer's trial)
    lines.append("  (*_error: at the end, against the nominal run; peak_*: the largest over the run)")
    for f in s["failures"][:5]:
        lines.append(f"  run {f['run']} failed: {f['error']}")
    return "\n".join(lines)


def plot_study(out: Path, o: Outcome, v: Vehicle, study: MonteCarloStudy) -> list[str]:
    """Histograms of the terminal errors and scatter plots of each offset; the file names."""
    plt = pyplot()

    errs = terminal_errors(o, v)
    keys = list(errs)
    n = len(keys)
    cols = 3
    rows_ = math.ceil(n / cols)
    fig, ax = plt.subplots(rows_, cols, figsize=(11, 3 * rows_), squeeze=False)
    for i, k in enumerate(keys):
        a = ax[i // cols, i % cols]
        a.hist(errs[k], bins=40)
        a.set_xlabel(k)
    for i in range(n, rows_ * cols):
        ax[i // cols, i % cols].axis("off")
    fig.suptitle(f"Monte Carlo, scenario {study.scenario}: {len(errs[keys[0]])} runs")
    fig.tight_layout()
    save(fig, out / "histograms.png", dpi=100)
    targets = study.targets
    fig, ax = plt.subplots(len(targets), 2, figsize=(10, 2.6 * len(targets)), squeeze=False)
    tank0 = v.tanks[0].name
    for i, t in enumerate(targets):
        xs = o.column(f"d:{t}")
        ax[i, 0].scatter(xs, errs["pitch_error_deg"], s=4)
        ax[i, 0].set_ylabel("pitch error [deg]")
        ax[i, 1].scatter(xs, errs[f"peak_deflection_{tank0}_deg"], s=4, color="tab:orange")
        ax[i, 1].set_ylabel(f"peak {tank0} slosh [deg]")
        for a in ax[i]:
            a.set_xlabel(f"offset of {t}")
    fig.tight_layout()
    save(fig, out / "scatter.png", dpi=100)
    return ["histograms.png", "scatter.png"]
