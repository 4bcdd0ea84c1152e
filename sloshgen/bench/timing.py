"""sloshgen's compiled kernels against the tools users would otherwise pick, in one run.

    sloshgen bench [--pendulums 1,2,3,5,10,20] [--repeats 5] [--out docs/benchmarks] [--quick]

For each N (free rigid body + N spherical pendulums with point bobs, uniform gravity):

1. every peer is checked first against sloshgen's accelerations at random states (the largest
   relative difference is reported; a peer that disagrees is reported, not dropped);
2. then, interleaved across repeats so machine drift cancels: the compiled ODE, mass matrix + RHS
   and ODE Jacobian from C (a harness rendered from ``sloshgen/bench/templates/sloshgen_harness.c.j2``), the ODE
   from Python (one ``casadi.external`` call per evaluation), CasADi's SX VM (``map``), Pinocchio's
   ``aba`` from Python, MuJoCo's ``mj_forward`` from C (``templates/mujoco_harness.c.j2`` against
   the wheel's ``libmujoco``) and from Python, and PyDy's generated ODE function (Kane's method,
   minimal coordinates, lambdify with a numpy linear solve) from Python.

Peers are optional (``pip install -e '.[bench]'``); one that is not installed is skipped and the
output says so. Pinocchio is timed from Python only: building C++ against the wheel's headers
(Eigen, Boost) takes minutes per N on this machine, so its numbers include ~1 us of binding overhead.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import kernels
from ..codegen import config, emit
from ..codegen.functions import operation_count
from ..plotting import pyplot, save
from ..templating import environment
from . import peers

TEMPLATES = Path(__file__).resolve().parent / "templates"

PEERS = {"pinocchio": "pinocchio", "mujoco": "mujoco", "pydy": "pydy"}
PYDY_MAX_N = 5  # Kane's method in sympy: derivation time grows fast (measured in the output)


def available() -> dict[str, bool]:
    return {k: importlib.util.find_spec(mod) is not None for k, mod in PEERS.items()}


def vehicle(n: int):
    v = config.with_overrides(config.load(), pendulums=n, frame="body")
    # the peers model no slosh damping: neither does the kernel they are compared with
    return replace(v, gravity="uniform", attitude="dcm", damping=False)


def _env():
    return environment(TEMPLATES)


def sloshgen_c(k, sg, x, reps: int, blocks: int, tmp: Path) -> Path:
    """Render and build the C harness of the kernels; returns the executable."""
    m = k.model
    name = m.name
    has_jac = (k.directory / f"{name}_jacobian.c").is_file()
    jac_lines = []
    jf = m.functions["ode_jacobian"]
    nnz = [jf.nnz_out(i) for i in range(jf.n_out())]
    if has_jac:
        offs = np.cumsum([0] + nnz[:-1])
        jac_lines = (["t0 = now_ns();", "for (k = 0; k < reps; ++k) {",
                      f"  x[{x.size} - 1] = X0[{x.size} - 1] + 1e-12 * (double)(k & 7);",
                      "  arg[0] = x; arg[1] = U0; arg[2] = P0; arg[3] = xdot;"]
                     + [f"  res[{i}] = J + {int(o)};" for i, o in enumerate(offs)]
                     + [f"  jac_{name}_ode(arg, res, iw, w, 0);", "  acc += J[0];", "}",
                        'printf("jacobian %.3f\\n", (now_ns() - t0) / reps);'])
    nf = 6 + 3 * m.vehicle.n
    src = _env().get_template("sloshgen_harness.c.j2").render(
        name=name, nx=x.size, nu=sg.u.size, np_=sg.p.size, x0=emit.fmt_floats(x), u0=emit.fmt_floats(sg.u),
        p0=emit.fmt_floats(sg.p), reps=reps, blocks=blocks, nfull=nf, nfull2=nf * nf, jac_nnz=max(1, sum(nnz)),
        jac_sz_arg=max(4, jf.sz_arg()), jac_sz_res=max(3, jf.sz_res()), jac_sz_iw=max(1, jf.sz_iw()),
        jac_sz_w=max(1, jf.sz_w()), jac_lines=jac_lines)
    c = tmp / "sloshgen_harness.c"
    c.write_text(src)
    exe = tmp / "sloshgen_harness"
    be = emit.C_BACKEND
    files = [str(c), str(k.directory / f"{name}.c")]
    subprocess.run(["cc", *be.cflags.split(), be.opt_primal, "-I", str(k.directory), "-c", "-o",
                    str(tmp / "h.o"), str(c)], check=True, capture_output=True)
    subprocess.run(["cc", *be.cflags.split(), be.opt_primal, "-c", "-o", str(tmp / "k.o"), files[1]],
                   check=True, capture_output=True)
    objs = [str(tmp / "h.o"), str(tmp / "k.o")]
    if has_jac:
        subprocess.run(["cc", *be.cflags.split(), be.opt_derivatives, "-c", "-o", str(tmp / "d.o"),
                        str(k.directory / f"{name}_jacobian.c")], check=True, capture_output=True)
        objs.append(str(tmp / "d.o"))
    subprocess.run(["cc", "-o", str(exe), *objs, "-lm"], check=True, capture_output=True)
    return exe


def run_exe(*cmd) -> dict[str, list[float]]:
    return _parse(subprocess.run([str(c) for c in cmd], check=True, capture_output=True, text=True).stdout)


def mujoco_c(mj: peers.MuJoCo, q, v, reps: int, blocks: int, tmp: Path) -> tuple | None:
    """Render and build the MuJoCo harness against the wheel's library; (executable, model)."""
    import mujoco

    inc = Path(mujoco.__file__).parent / "include"
    libs = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    if not inc.is_dir() or not libs:
        return None
    src = _env().get_template("mujoco_harness.c.j2").render(
        nq=q.size, nv=v.size, qpos=emit.fmt_floats(q), qvel=emit.fmt_floats(v), reps=reps, blocks=blocks)
    c = tmp / "mujoco_harness.c"
    c.write_text(src)
    xml = tmp / "model.xml"
    xml.write_text(mj.xml)
    exe = tmp / "mujoco_harness"
    proc = subprocess.run(["cc", "-O2", "-std=c99", "-I", str(inc), "-o", str(exe), str(c),
                           str(libs[0]), f"-Wl,-rpath,{libs[0].parent}", "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        return None
    return exe, xml


def _parse(text: str) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for line in text.splitlines():
        key, val = line.rsplit(" ", 1)
        out.setdefault(key, []).append(float(val))
    return out


def ctypes_caller(k, x, u, p):
    """The compiled ODE kernel called from Python through ctypes: no CasADi in the call path."""
    import ctypes

    lib = ctypes.CDLL(str(k.primal))
    name = k.model.name
    f = getattr(lib, f"{name}_ode")
    work = getattr(lib, f"{name}_ode_work")
    sz = [ctypes.c_longlong() for _ in range(4)]
    work(*[ctypes.byref(a) for a in sz])
    n_arg, n_res, n_iw, n_w = (max(1, a.value) for a in sz)
    xs, us, ps = (np.ascontiguousarray(a, dtype=float) for a in (x, u, p))
    xdot = np.zeros(x.size)
    dp = ctypes.POINTER(ctypes.c_double)
    arg = (dp * n_arg)(xs.ctypes.data_as(dp), us.ctypes.data_as(dp), ps.ctypes.data_as(dp))
    res = (dp * n_res)(xdot.ctypes.data_as(dp))
    iw = (ctypes.c_longlong * n_iw)()
    w = (ctypes.c_double * n_w)()
    f.argtypes = [ctypes.POINTER(dp), ctypes.POINTER(dp), ctypes.POINTER(ctypes.c_longlong),
                  ctypes.POINTER(ctypes.c_double), ctypes.c_int]
    f.restype = ctypes.c_int

    def call():
        f(arg, res, iw, w, 0)

    call.keep = (xs, us, ps, xdot)  # the raw pointers in arg/res must not outlive these arrays
    call()
    ref = np.array(k.external("ode")(x, u, p)).ravel()
    if np.max(np.abs(xdot - ref)) > 1e-12 * max(1.0, np.max(np.abs(ref))):
        raise RuntimeError("ctypes call of the kernel disagrees with casadi.external")
    return call


def time_python(fn, budget: float) -> float:
    """ns per call of ``fn()``, calls repeated for about ``budget`` seconds."""
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt > budget / 4 or n > 1 << 22:
            break
        n *= 4
    reps = max(1, int(n * budget / max(dt, 1e-9)))
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps * 1e9


def run(ns: list[int], repeats: int, out: Path | None, quick: bool = False, say=print) -> dict:
    have = available()
    for p, ok in have.items():
        if not ok:
            say(f"{p}: not installed, skipped (pip install -e '.[bench]')")
    results = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.platform()}",
               "python": platform.python_version(), "casadi": emit.CASADI_VERSION, "peers": have, "rows": []}
    rng = np.random.default_rng(1)
    for n in ns:
        row = _row(n, have, rng, repeats, quick, say)
        results["rows"].append(row)
        say(f"N = {n}: " + ", ".join(f"{key} {val['median']:.0f} ns" for key, val in row["times"].items()))
    if out is not None:
        write(results, out)
    return results


def _peers(have: dict[str, bool], P, n: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The installed peers' models of the N-pendulum vehicle, and notes on those not run."""
    impls: dict[str, Any] = {}
    notes: dict[str, Any] = {}
    if have["pinocchio"]:
        impls["pinocchio"] = peers.Pinocchio(P)
    if have["mujoco"]:
        impls["mujoco"] = peers.MuJoCo(P)
    if have["pydy"]:
        if n <= PYDY_MAX_N:
            t1 = time.perf_counter()
            impls["pydy"] = peers.PyDy(P)
            notes["pydy_derive_s"] = time.perf_counter() - t1
        else:
            notes["pydy"] = f"not run above N = {PYDY_MAX_N} (sympy derivation time)"
    return impls, notes


def _row(n: int, have: dict[str, bool], rng, repeats: int, quick: bool, say) -> dict:
    """One N: the peers' agreement with sloshgen first, then every timing, interleaved."""
    v = vehicle(n)
    t0 = time.perf_counter()
    k = kernels.prepare(v, derivatives=True)
    build_s = time.perf_counter() - t0
    m = k.model
    P = peers.params_of(v)
    sg = peers.Sloshgen(m, k.external("ode"), P)
    impls, notes = _peers(have, P, n)
    agree = {name: 0.0 for name in impls}
    states = [peers.random_state(P, rng) for _ in range(5 if quick else 20)]
    for s in states:
        ref = sg.accelerations(s)
        for name, im in impls.items():
            agree[name] = max(agree[name], peers.agreement(ref, im.accelerations(s)))
    for name, a in agree.items():
        say(f"N = {n}: {name} agrees with sloshgen to {a:.1e}" + ("" if a < 1e-6 else "  <-- DISAGREES"))
    sx = ca.Function("sx", [m.x, m.u, m.p], [m.xdot])
    samples = _timings(k, sg, sx, impls, states[0], repeats, quick, notes)
    return {"N": n, "nx": m.layout_x.size, "build_s": build_s, "agreement": agree, "notes": notes,
            "ode_ops": operation_count(m.functions["ode"]),
            "times": {key: {"median": statistics.median(v_), "spread": (max(v_) - min(v_)) / 2}
                      for key, v_ in samples.items()}}


def _timings(k, sg, sx, impls: dict, s, repeats: int, quick: bool, notes: dict) -> dict[str, list[float]]:
    """ns per call of every implementation at state ``s``, ``repeats`` rounds interleaved."""
    budget = 0.02 if quick else 0.2
    reps_c = 2000 if quick else 50000
    x = sg.state(s)
    ode_ext = k.external("ode")
    batch = 200 if quick else 2000
    sx_map = sx.map(batch)
    Xb = np.tile(x[:, None], batch)
    calls = {"sloshgen Python (casadi.external)": lambda: ode_ext(x, sg.u, sg.p)}
    if "pinocchio" in impls:
        qp, vp = impls["pinocchio"].coordinates(s)
        calls["pinocchio Python"] = lambda: impls["pinocchio"].call(qp, vp)
    if "mujoco" in impls:
        qm, vm = impls["mujoco"].coordinates(s)
        calls["mujoco Python"] = lambda: impls["mujoco"].call(qm, vm)
    if "pydy" in impls:
        xd = impls["pydy"].coordinates(s)
        calls["pydy Python"] = lambda: impls["pydy"].call(xd)
    calls["sloshgen Python (ctypes)"] = ctypes_caller(k, x, sg.u, sg.p)
    samples: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        exe = sloshgen_c(k, sg, x, reps_c, 1, tmp)
        mj_exe = mujoco_c(impls["mujoco"], qm, vm, reps_c, 1, tmp) if "mujoco" in impls else None
        if "mujoco" in impls and mj_exe is None:
            notes["mujoco C"] = "could not build against the wheel's library"
        for r in range(repeats):
            for key, vals in run_exe(exe).items():
                samples.setdefault(f"sloshgen C {key}", []).extend(vals)
            t1 = time.perf_counter()
            sx_map(Xb, sg.u, sg.p)
            samples.setdefault("CasADi SX VM ode", []).append((time.perf_counter() - t1) / batch * 1e9)
            if mj_exe is not None:
                samples.setdefault("mujoco C mj_forward", []).extend(run_exe(*mj_exe)["mj_forward"])
            for name, fn in calls.items():
                samples.setdefault(name, []).append(time_python(fn, budget))
    return samples


# the flop count of the best O(N) algorithm we can argue for (see README): per pendulum the unit
# rod direction, the bob's velocity-dependent acceleration, its rank-one term m w w^T (w = (n,
# r_pa x n)) on the 6x6 mass matrix and its forcing term, and after the solve its relative
# acceleration; once: the body's terms, the 6x6 LDL^T solve and the attitude kinematics.
FLOPS_FIXED = 330
FLOPS_PER_PENDULUM = 150


def write(results: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    keys = []
    for row in results["rows"]:
        for key in row["times"]:
            if key not in keys:
                keys.append(key)
    base_key = "sloshgen C ode"
    lines = ["<!-- Generated by sloshgen bench (sloshgen/bench/timing.py). -->", "",
             f"Machine: {results['machine']}; Python {results['python']}, CasADi {results['casadi']}. "
             "ns per call, median ± half range of the interleaved repeats.", "",
             "| N | nx | " + " | ".join(keys) + " |", "| --- | --- | " + " | ".join("---" for _ in keys) + " |"]
    for row in results["rows"]:
        cells = []
        for key in keys:
            t = row["times"].get(key)
            cells.append("n/a" if t is None else f"{t['median']:.0f} ± {t['spread']:.0f}")
        lines.append(f"| {row['N']} | {row['nx']} | " + " | ".join(cells) + " |")
    lines += ["", "Ratio of each implementation's ODE/forward dynamics time to the compiled ODE kernel "
              "(from C):", "", "| N | " + " | ".join(k for k in keys if k != base_key) + " |",
              "| --- | " + " | ".join("---" for k in keys if k != base_key) + " |"]
    for row in results["rows"]:
        b = row["times"][base_key]["median"]
        cells = [("n/a" if key not in row["times"] else f"{row['times'][key]['median'] / b:.1f}")
                 for key in keys if key != base_key]
        lines.append(f"| {row['N']} | " + " | ".join(cells) + " |")
    lines += ["", "Agreement with sloshgen's accelerations before timing (largest relative difference "
              "over random states):", "", "| N | " + " | ".join(results["peers"]) + " | ODE ops | "
              "best-algorithm flops (estimate) | ops / estimate | generate + compile [s] |",
              "| --- | " + " | ".join("---" for _ in results["peers"]) + " | --- | --- | --- | --- |"]
    for row in results["rows"]:
        cells = []
        for p in results["peers"]:
            if p in row["agreement"]:
                cells.append(f"{row['agreement'][p]:.1e}")
            elif p in row["notes"]:
                cells.append(row["notes"][p])
            else:
                cells.append("not installed")
        est = FLOPS_FIXED + FLOPS_PER_PENDULUM * row["N"]
        lines.append(f"| {row['N']} | " + " | ".join(cells) + f" | {row['ode_ops']} | {est} | "
                     f"{row['ode_ops'] / est:.1f} | {row['build_s']:.1f} |")
    (out / "peers.md").write_text("\n".join(lines) + "\n")
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(8, 5))
    Ns = [row["N"] for row in results["rows"]]
    for key in keys:
        pts = [(row["N"], row["times"][key]["median"]) for row in results["rows"] if key in row["times"]]
        if pts:
            ax.loglog(*zip(*pts), "o-", label=key)
    ax.set_xlabel("pendulums N")
    ax.set_ylabel("ns per call")
    ax.set_xticks(Ns)
    ax.set_xticklabels([str(n) for n in Ns])
    ax.legend(fontsize=7)
    ax.set_title("forward dynamics: sloshgen kernels vs peers (one run, interleaved)")
    fig.tight_layout()
    save(fig, out / "peers.png", dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pendulums", default="1,2,3,5,10,20")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="docs/benchmarks")
    ap.add_argument("--quick", action="store_true", help="tiny timing budgets (a smoke run)")
    args = ap.parse_args(argv)
    ns = [int(a) for a in args.pendulums.split(",")]
    run(ns, args.repeats, Path(args.out), args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
