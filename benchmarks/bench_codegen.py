"""Code-generation benchmark: generation and compile time, operation counts, ns per ODE call.

For each N, in one run on one machine: generation time, compile time of the primal kernels at
-O2 and -O3 (derivatives at -O1, as shipped), the ODE kernel's operation count, and the time per
call of the compiled ODE kernel (a C loop) next to CasADi's SX virtual machine on the same
function (a C++ loop inside CasADi, reached through one Python call for many evaluations via
``map``). Writes a Markdown table and a log-log plot.

    python benchmarks/bench_codegen.py [--pendulums 1,2,3,5,10,20] [--out bench-out]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from sloshgen.codegen import config, emit, functions, model

ROOT = Path(__file__).resolve().parents[1]

HARNESS = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{name}_api.h"
static const casadi_real x0[{nx}] = {{ {x0} }};
static const casadi_real u0[{nu}] = {{ {u0} }};
static const casadi_real p0[{np_}] = {{ {p0} }};
int main(void) {{
  casadi_real x[{nx}], xdot[{nx}], acc = 0;
  struct timespec a, b;
  long k, reps = {reps};
  int r, j;
  for (j = 0; j < {nx}; ++j) x[j] = x0[j];
  for (r = 0; r < 7; ++r) {{
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < reps; ++k) {{
      x[{nx} - 1] = x0[{nx} - 1] + 1e-12 * (double)(k & 7);
      {name}_ode_eval(x, u0, p0, xdot);
      acc += xdot[0];
    }}
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.3f\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / (double)reps);
  }}
  fprintf(stderr, "%g\n", acc);
  return 0;
}}
"""


def run(ns, out: Path):
    rows = []
    for n in ns:
        v = config.with_overrides(config.load(), pendulums=n)
        t0 = time.perf_counter()
        m = model.build(v)
        files = emit.render_files(m)
        t_gen = time.perf_counter() - t0
        ode = functions.specs(m)[2].function
        d = model.default_values(v)
        x0, u0, p0 = (model.pack(lay, d[g]) for lay, g in
                      ((m.layout_x, "x"), (m.layout_u, "u"), (m.layout_p, "p")))
        with tempfile.TemporaryDirectory() as tmp:
            tree = Path(tmp) / v.name
            emit.write_tree(files, tree)
            times = {}
            for opt in ("-O2", "-O3"):
                subprocess.run(["make", "-s", "clean"], cwd=tree, check=True)
                t0 = time.perf_counter()
                subprocess.run(["make", "-s", "-j2", f"OPT_PRIMAL={opt}"], cwd=tree, check=True)
                times[opt] = time.perf_counter() - t0
            reps = max(2000, int(2e7 / max(1, ode.n_instructions())))
            (tree / "harness.c").write_text(HARNESS.format(
                name=v.name, nx=len(x0), nu=len(u0), np_=len(p0), reps=reps,
                x0=", ".join(map(repr, x0)), u0=", ".join(map(repr, u0)), p0=", ".join(map(repr, p0))))
            subprocess.run(["cc", "-std=c99", "-O2", "-o", "harness", "harness.c", f"lib{v.name}.a",
                            "-lm"], cwd=tree, check=True)
            res = subprocess.run(["./harness"], cwd=tree, capture_output=True, text=True, check=True)
            c_ns = [float(s) for s in res.stdout.split()]
        # CasADi's SX virtual machine on the same function, many calls per Python call
        batch = 2000
        fmap = ode.map(batch)
        X = np.tile(np.array(x0)[:, None], (1, batch))
        vm_ns = []
        for _ in range(7):
            t0 = time.perf_counter()
            fmap(X, u0, p0)
            vm_ns.append((time.perf_counter() - t0) / batch * 1e9)
        rows.append({
            "N": n, "nx": len(x0), "gen_s": t_gen, "cc_O2_s": times["-O2"], "cc_O3_s": times["-O3"],
            "ops": ode.n_instructions(), "c_ns": statistics.median(c_ns), "c_spread": max(c_ns) - min(c_ns),
            "vm_ns": statistics.median(vm_ns), "vm_spread": max(vm_ns) - min(vm_ns),
            "jac": m.layout_x.size <= functions.JACOBIAN_MAX_STATES,
        })
        r = rows[-1]
        print(f"N={n:2d} nx={r['nx']:3d} gen {r['gen_s']:.2f}s  make -O2 {r['cc_O2_s']:.1f}s "
              f"-O3 {r['cc_O3_s']:.1f}s  ops {r['ops']}  C {r['c_ns']:.0f} ns  SX VM {r['vm_ns']:.0f} ns "
              f"(x{r['vm_ns'] / r['c_ns']:.1f})", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| N | nx | generate [s] | make -O2 [s] | make -O3 [s] | ODE ops | compiled ODE [ns] | "
             "SX VM [ns] | VM / compiled | jac_ emitted |", "|" + " --- |" * 10]
    for r in rows:
        lines.append(f"| {r['N']} | {r['nx']} | {r['gen_s']:.2f} | {r['cc_O2_s']:.1f} | {r['cc_O3_s']:.1f} | "
                     f"{r['ops']} | {r['c_ns']:.0f} ± {r['c_spread'] / 2:.0f} | {r['vm_ns']:.0f} ± "
                     f"{r['vm_spread'] / 2:.0f} | {r['vm_ns'] / r['c_ns']:.1f} | {'yes' if r['jac'] else 'no'} |")
    (out / "codegen.md").write_text("\n".join(lines) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        N = [r["N"] for r in rows]
        ax[0].loglog(N, [r["c_ns"] for r in rows], "o-", label="compiled ODE (C loop)")
        ax[0].loglog(N, [r["vm_ns"] for r in rows], "s-", label="CasADi SX VM")
        ax[0].set_xlabel("pendulums N"), ax[0].set_ylabel("ns per call"), ax[0].legend()
        ax[1].loglog(N, [r["gen_s"] + r["cc_O2_s"] for r in rows], "o-", label="generate + make (-O2)")
        ax[1].set_xlabel("pendulums N"), ax[1].set_ylabel("seconds"), ax[1].legend()
        for a in ax:
            a.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "codegen.png", dpi=120)
    except ImportError:
        print("matplotlib not installed: no plot (pip install -e '.[bench]')")
    print("\n".join(lines))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pendulums", default="1,2,3,5,10,20")
    ap.add_argument("--out", default="bench-out")
    a = ap.parse_args()
    run([int(s) for s in a.pendulums.split(",")], Path(a.out))
