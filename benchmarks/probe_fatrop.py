"""fatrop against IPOPT on the slew's Radau collocation NLP in the stage-wise form fatrop needs.

    python benchmarks/probe_fatrop.py [--intervals 10] [--limit 120] [--out docs/benchmarks]

fatrop (the structure-exploiting interior-point solver CasADi ships) needs an exact Hessian and an
NLP laid out stage by stage: variables ``[x_0 u_0 x_1 u_1 ... x_N]``, constraints ``[gap_0 stage_0
gap_1 stage_1 ... stage_N]`` with each gap ``x_{k+1} = f(x_k, u_k)`` and each stage's constraints
on its own ``(x_k, u_k)`` only. The study's collocation NLP (``sloshgen.ocp``) has a global time and
rate bounds between neighbouring controls, so this probe writes the same problem stage-wise:

* stage state: the node x_k, the time T_k (a gap T_{k+1} = T_k) and the previous control
  (a gap wp_{k+1} = w_k, so the rate bound is a stage constraint);
* stage control: w_k and the d collocation states, the last of which is the next node (the gap);
* stage constraints: the initial state (stage 0), the collocation equations with the compiled
  right-hand side and its second derivatives (:mod:`sloshgen.ocp.collocation`), the path bound at the
  collocation points, the rate bound; at stage N the terminal conditions and the rate back to rest.

Both solvers start from the shooting optimum, with the same tolerance, each in a child process
under a time limit (a solver that hangs is reported, not waited for). Writes ``fatrop.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def stagewise(intervals: int):
    """The stage-wise NLP, its bounds, the equality flags and its start; the shooting optimum."""
    from sloshgen import mission, ocp
    from sloshgen.ocp.collocation import radau

    m0 = mission.load()
    st = replace(m0.study("slew"), intervals=intervals, transcription="radau", hessian="exact")
    s = ocp.setup(m0.vehicle, st)
    sh = replace(s, study=replace(st, transcription="shooting", hessian="limited-memory"))
    shoot, _ = ocp.solve(sh, ocp.solve_rigid(sh))
    Phi, F = ocp.interval_function(s), ocp.collocation_function(s)
    nx, N, d = s.model.layout_x.size, intervals, st.degree
    tau, C, _ = radau(d)
    mb = ocp.nominal_member(s)
    th = ca.DM(mb.theta)
    Tg = shoot.T
    nodes = ocp.initial_guess_from(s, Phi, shoot.w, Tg, mb)
    cg = ocp.collocation_guess(s, Phi, nodes, shoot.w, Tg, mb, tau)
    scale = ocp.state_scale(s.model, nodes)
    sc = ca.DM(scale)
    records = ocp.study_constraints(s)
    path = [c for c in records if c.where == "path"]
    terminal = [c for c in records if c.where == "terminal"]
    X = [ca.MX.sym(f"x{k}", nx) for k in range(N + 1)]
    Tn = [ca.MX.sym(f"T{k}") for k in range(N + 1)]
    Wp = [ca.MX.sym(f"wp{k}") for k in range(N + 1)]
    W = [ca.MX.sym(f"w{k}") for k in range(N)]
    Xc = [[ca.MX.sym(f"c{k}_{j}", nx) for j in range(d)] for k in range(N)]
    V: list = []
    x0: list = []
    lbx: list = []
    ubx: list = []
    g: list = []
    lbg: list = []
    ubg: list = []
    eq: list = []

    def add(e, lo, hi):
        n = e.shape[0]
        lo = lo if isinstance(lo, list) else [lo] * n
        hi = hi if isinstance(hi, list) else [hi] * n
        g.append(e)
        lbg.extend(lo)
        ubg.extend(hi)
        eq.extend(a == b for a, b in zip(lo, hi))

    def var(v, start, lo=-np.inf, hi=np.inf):
        V.append(v)
        x0.extend(np.atleast_1d(start).tolist())
        lbx.extend([lo] * v.shape[0])
        ubx.extend([hi] * v.shape[0])

    for k in range(N + 1):
        var(X[k], nodes[k] / scale)
        var(Tn[k], 1.0, 0.05, st.horizon / Tg)
        var(Wp[k], shoot.w[k - 1] if k else 0.0)
        if k < N:
            var(W[k], shoot.w[k], -1.0, 1.0)
            for j in range(d):
                var(Xc[k][j], (cg[k, j] if j < d - 1 else nodes[k + 1]) / scale)
    J = 0
    for k in range(N):
        add(X[k + 1] - Xc[k][d - 1], 0.0, 0.0)  # gap k
        add(Tn[k + 1] - Tn[k], 0.0, 0.0)
        add(Wp[k + 1] - W[k], 0.0, 0.0)
        hk = Tn[k] * Tg / N
        if k == 0:
            add(X[0] * sc - ca.DM(mb.x0), 0.0, 0.0)
            add(Wp[0], 0.0, 0.0)
        add((W[k] - Wp[k]) * st.bound / hk, -st.rate_bound, st.rate_bound)
        Xs = [X[k] * sc] + [c * sc for c in Xc[k]]
        times = [st.start + (k + tau[j]) * hk for j in range(1, d + 1)]
        for j, defect in enumerate(ocp.collocation_defects(F, C, Xs, times, hk, W[k], th), start=1):
            add(defect / sc, 0.0, 0.0)
            for c in path:
                add(c.expr(Xs[j], times[j - 1], th), list(c.lo), list(c.hi))
        J = J + st.effort_weight * W[k] ** 2 * hk
    TN = Tn[N] * Tg
    xN = X[N] * sc
    add(-Wp[N] * st.bound / (TN / N), -st.rate_bound, st.rate_bound)
    for c in terminal:
        add(c.expr(xN, st.start + TN, th), list(c.lo), list(c.hi))
    nlp = {"x": ca.vertcat(*V), "f": J + TN, "g": ca.vertcat(*g)}
    return nlp, (x0, lbx, ubx, lbg, ubg), eq, Tg, shoot.T, nx


def child(solver: str, intervals: int) -> None:
    """Solve with ``solver`` and print one JSON line: status, iterations, times, T*."""
    from sloshgen import ocp

    nlp, (x0, lbx, ubx, lbg, ubg), eq, Tg, T_shoot, nx = stagewise(intervals)
    if solver == "fatrop":
        opts = {"structure_detection": "auto", "equality": eq, "expand": False, "print_time": False,
                "fatrop.print_level": 0, "fatrop.tol": 1e-8, "fatrop.max_iter": 1000}
    else:
        opts = ocp.ipopt_options(True, 1000)
        opts["ipopt.mumps_pivot_order"] = 5
    tb = time.perf_counter()
    S = ca.nlpsol("S", solver, nlp, opts)
    tb = time.perf_counter() - tb
    t0 = time.perf_counter()
    r = S(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    wall = time.perf_counter() - t0
    stats = S.stats()
    T = float(np.array(r["x"]).ravel()[nx]) * Tg
    print(json.dumps({"solver": solver, "build_s": tb, "solve_s": wall, "iterations": stats.get("iter_count"),
                      "status": stats.get("return_status"), "T": T, "T_shooting": T_shoot}), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intervals", type=int, default=10)
    ap.add_argument("--limit", type=float, default=120.0, help="seconds each solver may take")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    ap.add_argument("--child", choices=["ipopt", "fatrop"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.intervals)
        return 0
    rows = []
    for solver in ("ipopt", "fatrop"):
        print(f"{solver}: solving (at most {args.limit:g} s)", file=sys.stderr)
        t0 = time.perf_counter()
        try:
            p = subprocess.run([sys.executable, __file__, "--child", solver, "--intervals", str(args.intervals)],
                               capture_output=True, text=True, timeout=args.limit, cwd=ROOT)
            lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
            rows.append(json.loads(lines[-1]) if lines else
                        {"solver": solver, "status": f"exit {p.returncode}: {p.stderr.strip()[-200:]}"})
        except subprocess.TimeoutExpired:
            rows.append({"solver": solver, "status": f"no result within {args.limit:g} s (killed)",
                         "wall_s": time.perf_counter() - t0})
        print(f"{solver}: {rows[-1]}", file=sys.stderr)
    lines = [f"<!-- Generated by benchmarks/probe_fatrop.py; slew, {args.intervals} intervals. -->", "",
             f"The slew's Radau collocation NLP (degree 3, {args.intervals} intervals) in the stage-wise "
             f"form, exact Hessian from the compiled second derivatives, from the shooting optimum; "
             f"CasADi {ca.__version__}, each solver at most {args.limit:g} s:", "",
             "| solver | build [s] | solve [s] | iterations | status | T* [s] | T* - shooting T* [s] |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if "T" in r:
            lines.append(f"| {r['solver']} | {r['build_s']:.2f} | {r['solve_s']:.2f} | {r['iterations']} | "
                         f"{r['status']} | {r['T']:.6f} | {r['T'] - r['T_shooting']:+.1e} |")
        else:
            lines.append(f"| {r['solver']} | | | | {r['status']} | | |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fatrop.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
