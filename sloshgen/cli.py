"""The sloshgen command line: it parses arguments, calls the library, and maps the library's
error classes to exit statuses (bad input 2, environment or failed run 1, Ctrl-C 130)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import textwrap
from pathlib import Path

from . import __version__
from .errors import InputError, RunError, SloshgenError
from .limits import MAX_PENDULUMS, MAX_RUNS, MAX_STEPS
from .staging import (
    ENVIRONMENT_ERRNOS,
    Staging,
    preflight_dir,
    preflight_file,
    write_all,
    write_atomic,
)

__all__ = ["main", "build_parser", "write_atomic"]

DESCRIPTION = ("Derive, verify and generate C for the equations of motion of a spacecraft with "
               "propellant slosh (Kibzun & Miroshkin 2009), and simulate, optimise and disperse "
               "them with the compiled kernels.")

# Kept for callers of the earlier API: bad input is an InputError.
UsageError = InputError


def _say(args):
    if args.quiet:
        return lambda msg: None
    return lambda msg: print(msg, file=sys.stderr)


def _progress(total: int):
    """Progress on stderr: ``[k/total] label`` for the printed formulas, then one line per
    consistency check (labels starting with ``check:``), so no step of the run is silent."""
    tty = sys.stderr.isatty()
    state = {"k": 0, "checks": 0}

    def step(label: str) -> None:
        if label.startswith("check:"):
            state["checks"] += 1
            msg = f"[{total}/{total}] consistency check {state['checks']}:{label[len('check:'):]}"
        else:
            state["k"] += 1
            msg = f"[{min(state['k'], total)}/{total}] {label}"
        if tty:
            sys.stderr.write("\r\033[K" + textwrap.shorten(msg, 100, placeholder="..."))
            sys.stderr.flush()
        else:
            sys.stderr.write(msg + "\n")

    def done() -> None:
        if tty:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()

    return step, done


def _table(result) -> str:
    rows = [("label", "what", "verdict", "how")]
    for v in result.verdicts:
        how = v.how if v.verdict != "not comparable" else v.note
        rows.append((v.label, v.what, v.verdict, how))
    w0 = max(len(r[0]) for r in rows)
    w2 = max(len(r[2]) for r in rows)
    lines = []
    for r in rows:
        what = textwrap.shorten(r[1], 44, placeholder="...")
        lines.append(f"{r[0]:<{w0}}  {what:<44}  {r[2]:<{w2}}  {textwrap.shorten(r[3] or '', 70, placeholder='...')}")
    lines.append("")
    errata = [v for v in result.verdicts if v.verdict == "erratum"]
    lines.append(f"{len(errata)} errata:")
    for v in errata:
        lines.append(f"  {v.label}: {v.what}")
        bad = [p["part"] for p in v.parts if not p["agrees"]]
        if bad:
            lines.append("    differs in: " + "; ".join(bad))
        for m in v.members:
            if not m["agrees"]:
                lines.append(f"    member {m['member']}: {m['how']}")
        if v.witness:
            lines.append("    smallest witness: " + ", ".join(f"{k}={x}" for k, x in v.witness.items())
                         + " (others 0)")
        if v.difference:
            lines.append("    printed - derived: " + v.difference)
        if v.derived:
            lines.append("    corrected: " + textwrap.shorten(v.derived, 300, placeholder=" ..."))
        if v.note:
            lines.append("    note: " + v.note)
    lines.append("")
    held = sum(c.holds for c in result.checks)
    lines.append(f"consistency checks: {held}/{len(result.checks)} hold")
    for c in result.checks:
        extra = f"; {c.measured}" if c.measured else ""
        lines.append(f"  [{'ok' if c.holds else 'FAIL'}] {c.name} ({c.how}{extra})")
    return "\n".join(lines)


def cmd_verify(args) -> int:
    json_path = preflight_file(args.json, "--json") if args.json else None
    report_path = preflight_file(args.report, "--report") if args.report else None
    from sloshgen.derivation import (  # deferred: sympy import is slow
        printed,
        report,
        verify,
    )

    step, done = _progress(len(printed.ENTRIES))
    result = verify.run(progress=None if args.quiet else step)
    if not args.quiet:
        done()
    print(_table(result))
    outputs: dict[Path, str] = {}
    if json_path:
        items = [v.as_json() for v in result.verdicts]
        items += [{"label": f"check: {c.name}", "verdict": "holds" if c.holds else "fails",
                   "printed": "", "derived": "", "note": c.how, "measured": c.measured,
                   "kind": "check"}
                  for c in result.checks]
        outputs[json_path] = json.dumps(items, indent=1, ensure_ascii=False) + "\n"
    if report_path:
        outputs[report_path] = report.render(result)
    write_all(outputs)
    return 0 if result.ok else 1


def cmd_generate(args) -> int:
    from sloshgen.codegen import config, emit

    vehicle = config.with_overrides(config.load(args.config), pendulums=args.pendulums,
                                    frame=args.frame)
    out = preflight_dir(args.out or Path("generated") / vehicle.name, "--out")
    g = emit.generate(vehicle, out, compile=args.compile, say=_say(args))
    for f in g.files:
        print(f)
    if g.library is not None:
        print(f"compiled {g.library}: agrees with the CasADi functions "
              f"(max relative difference {g.max_difference:.1e})")
    return 0


def cmd_simulate(args) -> int:
    from sloshgen.codegen import config

    from . import cdriver, results, simulate
    from . import kernels as kern

    vehicle, data = config.load_with_data(args.config)
    vehicle = config.with_overrides(vehicle, frame=args.frame)
    sc = simulate.load_scenario(vehicle, data, args.scenario,
                                {"duration": args.duration, "integrator": args.integrator})
    if args.c_driver and sc.duration / sc.step > MAX_STEPS:
        raise InputError(f"--c-driver: {sc.duration:g} s at the RK4 step {sc.step:g} s is "
                         f"{sc.duration / sc.step:.3g} steps, at most {MAX_STEPS:.3g}")
    out = preflight_dir(args.out or Path("runs") / f"{vehicle.name}-{sc.name}", "--out")
    say = _say(args)
    k = kern.prepare(vehicle, derivatives=sc.integrator == "cvodes", say=say)
    from tqdm import tqdm

    bar = tqdm(total=sc.n_output, desc=f"{sc.name} ({sc.integrator})", unit="out", delay=2.0,
               disable=args.quiet, file=sys.stderr, leave=False)
    last = [0]

    def tick(i):
        bar.update(i - last[0])
        last[0] = i

    try:
        r = simulate.run(vehicle, sc, kernels=k, progress=tick)
    finally:
        bar.close()
    inv_fn = k.external("invariants")
    d = results.derive(r.model, r.functions, inv_fn, r.trajectory)
    summ = results.summary(r.model, sc, r.trajectory, d, r.wall_s,
                           f"compiled kernel {k.primal.name}")
    staged = Staging(out)
    with staged as stage:
        if args.c_driver:
            cdir = stage / "c_driver"
            cdir.mkdir()
            for rel, text in cdriver.render(r.model, sc, r.functions, r.x0).items():
                (cdir / rel).write_text(text, encoding="utf-8", newline="\n")
            say("building and running the C RK4 driver")
            prog = cdriver.build(cdir, k.directory, vehicle.name)
            ctr = cdriver.run(prog, stage / "trajectory_c.csv")
            (cdir / cdriver.PROGRAM).unlink()
            summ["c_driver"] = results.compare(r.trajectory, ctr, sc)
        results.write_csv(stage / "trajectory.csv", d)
        results.write_npz(stage / "trajectory.npz", r.trajectory, d)
        results.write_json(stage / "summary.json", summ)
        if not args.no_plots:
            results.plots(stage, r.model, sc, d, summ)
    print(results.summary_text(summ))
    if "c_driver" in summ:
        c = summ["c_driver"]
        print(f"  C driver (RK4, h = {sc.step:g} s): max difference from the Python path "
              f"{c['max_relative_difference']:.2e} ({c['compared_with']})")
    print(f"wrote {out}/: " + ", ".join(staged.names))
    return 0


def cmd_optimize(args) -> int:
    from sloshgen.codegen import config

    from . import ocp, optimize, results

    vehicle, data = config.load_with_data(args.config)
    st = ocp.study_from_config(args.study, data)
    out = preflight_dir(args.out or Path("runs") / f"{vehicle.name}-optimize-{st.name}", "--out")
    res = optimize.run(vehicle, st, kernel=args.kernel, say=_say(args))
    stats = res.optimum.stats
    if not stats.get("success", False):
        raise RunError(f"optimize {st.name}: IPOPT did not converge "
                       f"({stats.get('return_status', 'unknown status')}); no solution written")
    staged = Staging(out)
    with staged as stage:
        results.write_json(stage / "solution.json", res.summary)
        optimize.write_npz(stage / "solution.npz", res)
        if not args.no_plots:
            optimize.plots(stage, res)
    print(optimize.summary_text(res.summary))
    print(f"wrote {out}/: " + ", ".join(staged.names))
    return 0


def _quiet_dask() -> None:
    """Ctrl-C tears the cluster down mid-task; its warnings about that are noise to the user."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def cmd_montecarlo(args) -> int:
    import hashlib

    from sloshgen.codegen import config

    from . import kernels as kern
    from . import montecarlo as mc
    from .scenario import param_sizes, scenarios_in
    from .scenario import parse as parse_scenario

    vehicle, data = config.load_with_data(args.config)
    if not 1 <= args.runs <= MAX_RUNS:
        raise InputError(f"--runs: expected 1..{MAX_RUNS} runs, got {args.runs}")
    if args.seed < 0:
        raise InputError(f"--seed: expected a non-negative integer, got {args.seed}")
    if args.workers < 0:
        raise InputError(f"--workers: expected 0 (serial, no Dask) or more, got {args.workers}")
    scenarios = scenarios_in(data)
    study = mc.parse(data, scenarios)
    base = dict(scenarios[study.scenario], **study.overrides)
    parse_scenario(study.scenario, base, vehicle, param_sizes(vehicle))  # the nominal must be valid
    out = preflight_dir(args.out or Path("runs") / f"{vehicle.name}-montecarlo", "--out")
    plan = mc.plan(vehicle, study, args.seed, args.runs, out, resume=args.resume)
    say = _say(args)
    if plan.damaged:
        say(f"{len(plan.damaged)} batch file(s) in {out}/batches cannot be read whole; "
            "recomputing them")
    k = kern.prepare(vehicle, say=say)
    lib = k.primal.read_bytes()
    digest = hashlib.sha256(lib).hexdigest()
    client = cluster = None
    from tqdm import tqdm

    try:
        if args.scheduler:
            from distributed import Client

            say(f"connecting to the Dask scheduler at {args.scheduler}")
            try:
                client = Client(args.scheduler, timeout=20)
            except OSError as exc:
                raise InputError(f"--scheduler: cannot connect to {args.scheduler}: {exc}") from None
        elif args.workers > 0:
            from distributed import Client, LocalCluster

            say(f"starting a local Dask cluster of {args.workers} worker(s)")
            # the workers share the terminal: on Ctrl-C their warnings about cancelled tasks
            # would bury the one line that matters; their errors still show
            cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        bar = tqdm(total=args.runs, desc="runs", unit="run", disable=args.quiet, file=sys.stderr,
                   leave=False)
        try:
            o = mc.execute(vehicle, base, study, args.seed, args.runs, out, lib, digest,
                           client=client, resume=args.resume, progress=bar.update, checked=plan)
        finally:
            bar.close()
    except KeyboardInterrupt:
        _quiet_dask()
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    stats = mc.statistics(o, vehicle)
    stats.update({"scenario": study.scenario, "seed": args.seed, "batch": study.batch,
                  "workers": "scheduler " + args.scheduler if args.scheduler else args.workers,
                  "kernel_sha256": digest, "nominal": o.nominal})
    mc.write_table(out / "results.parquet", o.rows)
    write_all({out / "summary.json": json.dumps(stats, indent=1, default=float) + "\n"})
    plotted = not args.no_plots and stats["ok"]
    if plotted:
        mc.plots(out, o, vehicle, study)
    print(mc.statistics_text(stats))
    print(f"wrote {out}/: results.parquet, summary.json, study.json, batches/"
          + (", histograms.png, scatter.png" if plotted else ""))
    return 0


def cmd_bench(args) -> int:
    try:
        ns = [int(a) for a in args.pendulums.split(",")]
    except ValueError:
        raise InputError(f"--pendulums: expected a comma-separated list of integers, got {args.pendulums!r}") from None
    if not ns or any(n < 1 or n > MAX_PENDULUMS for n in ns):
        raise InputError(f"--pendulums: each N must be in 1..{MAX_PENDULUMS}, got {args.pendulums!r}")
    if args.repeats < 1:
        raise InputError(f"--repeats: expected a positive integer, got {args.repeats}")
    out = preflight_dir(args.out or Path("runs") / "bench", "--out")
    from .bench import timing

    staged = Staging(out)
    with staged as stage:
        timing.run(ns, args.repeats, stage, quick=args.quick, say=_say(args))
    print((out / "peers.md").read_text())
    print(f"wrote {out}/: " + ", ".join(staged.names))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sloshgen", description=DESCRIPTION)
    ap.add_argument("--version", action="version", version=f"sloshgen {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    v = sub.add_parser("verify", help="re-derive the paper's appendix and verify every printed formula")
    v.add_argument("--json", metavar="FILE", help="write the verdicts as JSON")
    v.add_argument("--report", metavar="FILE", help="write the Markdown report (e.g. docs/derivation.md)")
    v.add_argument("--quiet", action="store_true", help="no progress on stderr")
    v.set_defaults(func=cmd_verify)
    g = sub.add_parser("generate", help="generate C kernels, headers and build files for a vehicle")
    g.add_argument("--config", metavar="FILE.toml", help="vehicle configuration (default: built-in)")
    g.add_argument("--pendulums", type=int, metavar="N", help="number of pendulums (tanks repeat)")
    g.add_argument("--frame", choices=["inertial", "body"], help="system (1) or system (2)")
    g.add_argument("--out", metavar="DIR", help="output directory (default: generated/<name>)")
    g.add_argument("--compile", action="store_true",
                   help="build the libraries and check them against the CasADi functions")
    g.add_argument("--quiet", action="store_true", help="no progress on stderr")
    g.set_defaults(func=cmd_generate)
    s = sub.add_parser("simulate", help="simulate a scenario of the configuration with the compiled kernels")
    s.add_argument("--config", metavar="FILE.toml", help="vehicle and scenarios (default: built-in)")
    s.add_argument("--scenario", metavar="NAME", help="which [scenario.NAME] (default: the first)")
    s.add_argument("--duration", type=float, metavar="T", help="override the scenario's duration [s]")
    s.add_argument("--integrator", choices=["dop853", "cvodes", "rk4"], help="override the integrator")
    s.add_argument("--frame", choices=["inertial", "body"], help="system (1) or system (2)")
    s.add_argument("--c-driver", action="store_true",
                   help="also build and run the generated C RK4 driver and compare")
    s.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-<scenario>)")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=cmd_simulate)
    o = sub.add_parser("optimize", help="optimal-control study (IPOPT) on the compiled kernels")
    o.add_argument("study", choices=["slew", "switch"], help="slew: slosh-free slew; switch: thrust "
                   "program switch during a burn")
    o.add_argument("--config", metavar="FILE.toml", help="vehicle (default: built-in); [study.NAME] "
                   "overrides the study's parameters")
    o.add_argument("--kernel", choices=["external", "sx", "mx"], default="external",
                   help="compiled kernel (casadi.external), SX expressions, or MX calling SX")
    o.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-optimize-<study>)")
    o.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    o.add_argument("--quiet", action="store_true", help="no progress on stderr")
    o.set_defaults(func=cmd_optimize)
    c = sub.add_parser("montecarlo", help="Monte Carlo dispersion study of a scenario on Dask")
    c.add_argument("--config", metavar="FILE.toml", help="vehicle, scenarios and [montecarlo] (default: built-in)")
    c.add_argument("--runs", type=int, default=100, metavar="K", help="number of runs (default 100)")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="seed; run i depends on (S, i) only")
    c.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://host:8786)")
    c.add_argument("--workers", type=int, default=2, metavar="W",
                   help="local cluster size when no --scheduler (default 2; 0: serial, no Dask)")
    c.add_argument("--resume", action="store_true", help="skip the batches already in --out")
    c.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-montecarlo)")
    c.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    c.add_argument("--quiet", action="store_true", help="no progress on stderr")
    c.set_defaults(func=cmd_montecarlo)
    b = sub.add_parser("bench", help="benchmark the kernels against Pinocchio, MuJoCo and PyDy")
    b.add_argument("--pendulums", default="1,2,3,5,10,20", metavar="N,N,...", help="values of N")
    b.add_argument("--repeats", type=int, default=5, help="interleaved repeats (default 5)")
    b.add_argument("--out", metavar="DIR", help="output directory (default: runs/bench)")
    b.add_argument("--quick", action="store_true", help="tiny timing budgets: a smoke run")
    b.add_argument("--quiet", action="store_true", help="no progress on stderr")
    b.set_defaults(func=cmd_bench)
    return ap




def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except SloshgenError as exc:
        print(f"sloshgen: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except OSError as exc:  # the operating system's refusal, not a bug of ours
        if exc.errno not in ENVIRONMENT_ERRNOS:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"sloshgen: error: {where}{exc.strerror}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("sloshgen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
