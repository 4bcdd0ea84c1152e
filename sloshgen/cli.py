"""The sloshgen command line: it parses arguments, calls the library, and maps the library's
error classes to exit statuses (bad input 2, environment or failed run 1, Ctrl-C 130)."""

from __future__ import annotations

import argparse
import gc
import os
import signal
import sys
import textwrap
import threading
import time
from pathlib import Path

from . import __version__

# Each command imports the mission layer (and with it CasADi and sympy) itself: --version and
# --help import neither.
from .errors import TERMINATION, InputError, RunError, SloshgenError, Terminated, check_terminated
from .escape import message
from .limits import MAX_PENDULUMS
from .staging import (
    ENVIRONMENT_ERRNOS,
    Owner,
    Staging,
    claim,
    preflight_dir,
    preflight_file,
    run_dir,
    vehicle_id,
    write_atomic,
)

__all__ = ["main", "build_parser", "write_atomic"]

QUIET = "no progress on stderr and no summary on stdout: only the line naming what was written"
REPLACE = ("overwrite the outputs of the same subject from another vehicle or another mission file in --out "
           "(refused without it)")
DESCRIPTION = ("Derive, verify and generate C for the equations of motion of a spacecraft with "
               "propellant slosh (Kibzun & Miroshkin 2009), and simulate, optimise, disperse and "
               "linearise them with the compiled kernels.")


def _say(args):
    if args.quiet:
        return lambda msg: None

    def say(msg: str) -> None:
        # a progress message while a bar is drawn (the C driver's build during a simulation's bar)
        # starts a line of its own: on a terminal the bar is cleared and drawn again below it
        bar = _ACTIVE_BAR[0]
        tty = sys.stderr.isatty()
        if bar is not None:
            if tty:
                bar.clear()
            else:
                print(file=sys.stderr)
        print(msg, file=sys.stderr)
        if bar is not None and tty:
            bar.refresh()
    return say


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


def _report(args, out: Path, names: list[str], text) -> None:
    """What every writing command prints: the result's summary (``text()``) unless ``--quiet``,
    then the one line naming what was written."""
    if not args.quiet:
        print(text())
    print(f"wrote {out}/: " + ", ".join(names))


def cmd_verify(args) -> int:
    json_path = preflight_file(args.json, "--json") if args.json else None
    report_path = preflight_file(args.report, "--report") if args.report else None
    from .derivation import printed, report, verify  # deferred: sympy import is slow

    step, done = _progress(len(printed.ENTRIES))
    result = verify.run(progress=None if args.quiet else step)
    if not args.quiet:
        done()
    print(report.table(result))
    report.write(result, json_path=json_path, report_path=report_path)
    written = [str(p) for p in (report_path, json_path) if p is not None]
    if written:  # every other command says what it wrote
        print(f"wrote {', '.join(written)}")
    return 0 if result.ok else 1


def cmd_generate(args) -> int:
    from . import mission
    from .codegen import config, emit

    vehicle = config.with_overrides(mission.vehicle_of(args.config), pendulums=args.pendulums,
                                    frame=args.frame)
    out = preflight_dir(args.out or Path("generated") / vehicle.name, "--out")
    g = emit.generate(vehicle, out, compile=args.compile, say=_say(args))
    print(f"wrote {out}/" if args.quiet else g.text())
    return 0


class _Bar:
    """A progress bar on stderr that appears once a run has taken 2 s: tqdm is imported then,
    so a warm command that ends sooner does not pay its import (40 ms of a 0.5 s command)."""

    DELAY_S = 2.0

    def __init__(self, args, total: int, desc: str, unit: str):
        self.kw = {"total": total, "desc": desc, "unit": unit, "file": sys.stderr, "leave": False}
        self.disable = bool(args.quiet)
        self.n = 0
        self.t0 = time.monotonic()
        self.bar = None

    def update(self, k: int) -> None:
        self.n += k
        if self.bar is not None:
            self.bar.update(k)
        elif not self.disable and time.monotonic() - self.t0 >= self.DELAY_S:
            from tqdm import tqdm

            self.bar = tqdm(initial=self.n, **self.kw)  # drawn now
            _BAR_DRAWN[0] = True
            _ACTIVE_BAR[0] = self.bar

    def close(self) -> None:
        if self.bar is not None:
            _ACTIVE_BAR[0] = None
            # tqdm redraws at most every 0.1 s: into a file its last line said 2978/3000 of a run
            # that had ended
            self.bar.refresh()
            self.bar.close()
            if not sys.stderr.isatty():
                # into a file or a pipe the cleared bar leaves its line open ("\r" and blanks): the
                # next message would continue it
                print(file=sys.stderr)
                _BAR_DRAWN[0] = False


def _bar(args, total: int, desc: str, unit: str) -> _Bar:
    return _Bar(args, total, desc, unit)


#: Whether a progress bar has drawn a line the final message must not continue (a bar into a file
#: or a pipe is not cleared when an interruption closes it mid-line).
_BAR_DRAWN = [False]
#: The tqdm bar drawn and not yet closed, that a progress message must not continue (:func:`_say`).
_ACTIVE_BAR: list = [None]


def _tick(bar: _Bar, n: int) -> None:
    """Progress, and the point where a swallowed SIGTERM is noticed mid-run."""
    check_terminated()
    bar.update(n)


def _last_line(text: str) -> None:
    """The command's final line on stderr, on a line of its own."""
    if _BAR_DRAWN[0] and not sys.stderr.isatty():
        text = "\n" + text
    _BAR_DRAWN[0] = False
    print(text, file=sys.stderr)


def cmd_simulate(args) -> int:
    if not args.no_plots:  # matplotlib imported in a child while the run computes (plotting.py)
        from .plotting import start_painter

        start_painter(preload=("sloshgen.simulation.results",))
    from . import mission, simulation

    m = mission.load(args.config).with_frame(args.frame)
    sc = m.scenario(args.scenario, duration=args.duration, integrator=args.integrator)
    out = preflight_dir(args.out or run_dir(m.vehicle.name, sc.name), "--out")
    claim(out, "simulate", simulation.command.subject(sc), vehicle=vehicle_id(m.vehicle), replace=args.replace)
    if sc.guidance is not None:  # the study's programme, re-planned at the guidance instants
        from . import guidance

        if args.c_driver or args.engine != "c":
            raise InputError(f"scenario.{sc.name}.guidance: a guided run flies in the C engine of this process "
                             "(no --c-driver, no --engine python)")
        result = guidance.fly(m, sc, say=_say(args))
    else:
        bar = _bar(args, sc.n_output, f"{sc.name} ({sc.integrator})", "out")
        try:
            result = simulation.simulate(m, sc, c_driver=args.c_driver, engine=args.engine, say=_say(args),
                                         progress=lambda i: _tick(bar, i - bar.n))
        finally:
            bar.close()
    why = result.failure
    if why and not args.keep_violated:
        raise RunError(f"scenario.{sc.name}: {why} (nothing written; --keep-violated writes the "
                       "outputs for diagnosis)")
    names = result.write(out, plots=not args.no_plots)
    _report(args, out, names, result.text)
    if why:
        raise RunError(f"scenario.{sc.name}: {why} (outputs kept for diagnosis)")
    return 0


def cmd_optimize(args) -> int:
    from . import mission, optimize

    m = mission.load(args.config)
    st = m.study(args.study)
    out = preflight_dir(args.out or run_dir(m.vehicle.name, "optimize", st.name), "--out")
    claim(out, "optimize", f"study {st.name}", vehicle=vehicle_id(m.vehicle), replace=args.replace)
    result = optimize.optimize(m, st, kernel=args.kernel, say=_say(args))
    names = result.write(out, plots=not args.no_plots)
    _report(args, out, names, result.text)
    return 0


def cmd_montecarlo(args) -> int:
    from . import mission, montecarlo

    m = mission.load(args.config)
    out = preflight_dir(args.out or run_dir(m.vehicle.name, "montecarlo"), "--out")
    bar = _bar(args, args.runs, "runs", "run")
    try:
        where = montecarlo.Resources(args.workers, args.scheduler, args.threads)
        result = montecarlo.monte_carlo(m, out, runs=args.runs, seed=args.seed, resources=where,
                                        resume=args.resume, say=_say(args),
                                        progress=lambda n: _tick(bar, n))
    finally:
        bar.close()
    names = result.write(plots=not args.no_plots)
    _report(args, out, names, result.text)
    return 0


def cmd_linearize(args) -> int:
    from . import linearize, mission

    m = mission.load(args.config)
    cond = m.condition(args.condition)
    out = preflight_dir(args.out or run_dir(m.vehicle.name, "linearize", cond.name), "--out")
    claim(out, "linearize", f"condition {cond.name}", vehicle=vehicle_id(m.vehicle), replace=args.replace)
    result = linearize.linearize(m, cond, say=_say(args))
    names = result.write(out, plots=not args.no_plots)
    _report(args, out, names, result.text)
    return 0


def cmd_fmu(args) -> int:
    from . import fmu, mission

    m = mission.load(args.config)
    name = args.scenario or m.default_scenario
    m.scenario(name)  # an unknown name is refused before the directory is claimed
    out = preflight_dir(args.out or run_dir(m.vehicle.name, "fmu", name), "--out")
    claim(out, "fmu", fmu.subject(name, args.fmi), vehicle=vehicle_id(m.vehicle), replace=args.replace)
    result = fmu.build(m, name, fmi=args.fmi, kind=args.kind, say=_say(args))
    names = result.write(out)
    _report(args, out, names, result.text)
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
    out = preflight_dir(args.out or run_dir("bench"), "--out")
    claim(out, "bench", "kernel timings")
    from .bench import timing

    staged = Staging(out, Owner("bench", "kernel timings", settings={"pendulums": ns, "repeats": args.repeats}))
    with staged as stage:
        timing.run(ns, args.repeats, stage, quick=args.quick, say=_say(args))
    _report(args, out, staged.names, (out / "peers.md").read_text)
    return 0


def cmd_init(args) -> int:
    from .mission import reference

    text = reference.template()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    path = preflight_file(args.out, "--out")
    if path.exists():
        raise InputError(f"--out: {path} exists; choose another name (init never overwrites a mission file)")
    write_atomic(path, text)
    print(f"wrote {path}: the built-in mission with every key documented; edit it, then --config {path}")
    return 0


def cmd_tanks(args) -> int:
    from . import mission
    print(mission.tank_report(args.config).text())
    return 0


def cmd_cache(args) -> int:
    from . import kernels

    if args.max_size is not None and not args.max_size >= 0:
        raise InputError(f"--max-size: expected a size in MiB, at least 0, got {args.max_size:g}")
    root = kernels.cache_root()
    if args.clean:
        removed = kernels.prune(0.0, root)
        print(f"removed {len(removed)} entr{'y' if len(removed) == 1 else 'ies'} from {root}")
    elif args.max_size is not None:
        removed = kernels.prune(args.max_size * 2 ** 20, root)
        print(f"removed {len(removed)} least recently used entr{'y' if len(removed) == 1 else 'ies'} "
              f"from {root}")
    es = kernels.entries(root)
    print(f"{root}: {len(es)} entr{'y' if len(es) == 1 else 'ies'}, {sum(e.bytes for e in es) / 2 ** 20:.1f} MiB "
          f"(cap {kernels.max_bytes() / 2 ** 20:g} MiB, $SLOSHGEN_CACHE_MAX_MB)")
    if args.list:
        import time as _time

        for e in es:
            used = _time.strftime("%Y-%m-%d %H:%M", _time.localtime(e.last_used))
            print(f"  {e.path.name:<48} {e.kind:<12} {e.bytes / 2 ** 20:8.2f} MiB  last used {used}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with its refusals in one line (a bad option, an unknown study), exit 2, like every
    other refusal; the usage stays one ``--help`` away."""

    def error(self, message: str):
        # "sloshgen: error:" as every other refusal starts, whichever subcommand's parser refuses
        # (argparse's own says "sloshgen optimize: error:"); its help is the subcommand's
        self.exit(2, f"{self.prog.split()[0]}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        # an option the subcommand does not know is found by the top parser, whose help does not
        # list the subcommand's options: the subcommand refuses it, pointing at its own help
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            sub = getattr(self, "commands", {}).get(getattr(ns, "command", None), self)
            sub.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    ap = _Parser(prog="sloshgen", description=DESCRIPTION)
    ap.add_argument("--version", action="version", version=f"sloshgen {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    ap.commands = sub.choices  # type: ignore[attr-defined]

    def command(name: str, help: str, description: str | None = None) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help, description=description or help[0].upper() + help[1:] + ".")

    i = command("init", "write a commented mission file to start your own vehicle from",
                       description="Write the built-in mission (vehicle, scenarios, studies, dispersions, "
                                   "conditions) with every table's keys documented above it (type, unit, "
                                   "default, limits, meaning), to stdout or --out FILE; docs/mission.md is "
                                   "the same reference.")
    i.add_argument("--out", metavar="FILE.toml", help="write it to this new file (default: stdout)")
    i.set_defaults(func=cmd_init)
    tk = command("tanks", "print each tank's pendulum analog, computed from its geometry or as given, and the body",
                 description="Each [[tank]] as the model sees it: a tank given by its geometry (radius, fill, "
                             "density, bottom) converted to SP-106's pendulum analog of its first lateral mode "
                             "(bob mass, rod length, hinge) with the liquid that does not slosh, and the body "
                             "(structure plus that liquid) they give.")
    tk.add_argument("--config", metavar="FILE.toml", help="vehicle or mission file (default: built-in)")
    tk.set_defaults(func=cmd_tanks)
    v = command("verify", "re-derive the paper's appendix and verify every printed formula")
    v.add_argument("--json", metavar="FILE", help="write the verdicts as JSON")
    v.add_argument("--report", metavar="FILE", help="write the Markdown report (e.g. docs/derivation.md)")
    v.add_argument("--quiet", action="store_true", help="no progress on stderr (the verdicts are the output)")
    v.set_defaults(func=cmd_verify)
    g = command("generate", "generate C kernels, headers and build files for a vehicle")
    g.add_argument("--config", metavar="FILE.toml", help="vehicle configuration (default: built-in)")
    g.add_argument("--pendulums", type=int, metavar="N",
                   help="number of pendulums: the vehicle's tanks, then copies of them in order "
                        "(named <tank>_1, <tank>_2, ...) up to N")
    g.add_argument("--frame", choices=["inertial", "body"], help="system (1) or system (2)")
    g.add_argument("--out", metavar="DIR", help="output directory (default: generated/<name>)")
    g.add_argument("--compile", action="store_true",
                   help="build the libraries and check them against the CasADi functions")
    g.add_argument("--quiet", action="store_true", help=QUIET)
    g.set_defaults(func=cmd_generate)
    s = command("simulate", "simulate a scenario of the configuration with the compiled kernels")
    s.add_argument("--config", metavar="FILE.toml", help="vehicle and scenarios (default: built-in)")
    s.add_argument("--scenario", metavar="NAME", help="which [scenario.NAME] (default: the first)")
    s.add_argument("--duration", type=float, metavar="T", help="override the scenario's duration [s]")
    s.add_argument("--integrator", choices=["dop853", "cvodes", "rk4"], help="override the integrator")
    s.add_argument("--frame", choices=["inertial", "body"], help="system (1) or system (2)")
    s.add_argument("--engine", choices=["c", "python"], default="c",
                   help="integration loops: the C engine (default) or the Python reference loops "
                        "(scipy's DOP853, CasADi's RK4) on the same functions")
    s.add_argument("--c-driver", action="store_true",
                   help="also write, build and run the scenario as a standalone C program and compare")
    s.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-<scenario>)")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.add_argument("--keep-violated", action="store_true",
                   help="write the outputs of a run whose rod or attitude constraints drifted past the "
                        "limit (it still exits 1), for diagnosis")
    s.add_argument("--replace", action="store_true", help=REPLACE)
    s.add_argument("--quiet", action="store_true", help=QUIET)
    s.set_defaults(func=cmd_simulate)
    o = command("optimize", "optimal-control study (IPOPT) on the compiled kernels")
    o.add_argument("study", choices=["slew", "slew_robust", "switch"], help="slew: slosh-free slew; "
                   "slew_robust: the slew for an ensemble of dispersed vehicles, checked by Monte Carlo; "
                   "switch: thrust program switch during a burn")
    o.add_argument("--config", metavar="FILE.toml", help="vehicle (default: built-in); [study.NAME] "
                   "overrides the study's parameters")
    o.add_argument("--kernel", choices=["compiled", "external", "sx", "mx"], default="compiled",
                   help="shooting intervals with their Jacobians in generated C (default), the "
                   "compiled ODE kernel (casadi.external) in an MX graph, SX expressions, or MX calling SX")
    o.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-optimize-<study>)")
    o.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    o.add_argument("--replace", action="store_true", help=REPLACE)
    o.add_argument("--quiet", action="store_true", help=QUIET)
    o.set_defaults(func=cmd_optimize)
    c = command("montecarlo", "Monte Carlo dispersion study of a scenario on Dask")
    c.add_argument("--config", metavar="FILE.toml", help="vehicle, scenarios and [montecarlo] (default: built-in)")
    c.add_argument("--runs", type=int, default=100, metavar="K", help="number of runs (default 100)")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="seed; run i depends on (S, i) only")
    c.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://host:8786)")
    c.add_argument("--workers", type=int, default=2, metavar="W",
                   help="local cluster size when no --scheduler (default 2; 0: serial, no Dask)")
    c.add_argument("--threads", type=int, default=1, metavar="T",
                   help="threads of the C engine per batch (default 1; results do not depend on it)")
    c.add_argument("--resume", action="store_true", help="skip the batches already in --out")
    c.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-montecarlo)")
    c.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    c.add_argument("--quiet", action="store_true", help=QUIET)
    c.set_defaults(func=cmd_montecarlo)
    li = command("linearize", "linear model on the constraint manifold at a condition of flight")
    li.add_argument("--config", metavar="FILE.toml", help="vehicle, scenarios and [condition.*] (default: built-in)")
    li.add_argument("--condition", metavar="NAME", help="which [condition.NAME] (default: the first)")
    li.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-linearize-<condition>)")
    li.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    li.add_argument("--replace", action="store_true", help=REPLACE)
    li.add_argument("--quiet", action="store_true", help=QUIET)
    li.set_defaults(func=cmd_linearize)
    f = command("fmu", "export the model and a scenario as an FMU for any FMI importer (FMI 2.0 or 3.0, ModelExchange "
                "and CoSimulation)")
    f.add_argument("--config", metavar="FILE.toml", help="vehicle and scenarios (default: built-in)")
    f.add_argument("--scenario", metavar="NAME", help="which [scenario.NAME] (default: the first)")
    f.add_argument("--fmi", default="2", metavar="2|3", help="FMI version (default 2)")
    f.add_argument("--kind", default="both", metavar="me|cs|both",
                   help="Model Exchange, Co-Simulation or both in one FMU (default: both)")
    f.add_argument("--out", metavar="DIR", help="output directory (default: runs/<model>-fmu-<scenario>)")
    f.add_argument("--replace", action="store_true", help=REPLACE)
    f.add_argument("--quiet", action="store_true", help=QUIET)
    f.set_defaults(func=cmd_fmu)
    b = command("bench", "benchmark the kernels against Pinocchio, MuJoCo and PyDy")
    b.add_argument("--pendulums", default="1,2,3,5,10,20", metavar="N,N,...", help="values of N")
    b.add_argument("--repeats", type=int, default=5, help="interleaved repeats (default 5)")
    b.add_argument("--out", metavar="DIR", help="output directory (default: runs/bench)")
    b.add_argument("--quick", action="store_true", help="tiny timing budgets: a smoke run")
    b.add_argument("--quiet", action="store_true", help=QUIET)
    b.set_defaults(func=cmd_bench)
    ca = command("cache", "list or clean the cache of compiled kernels and engines",
                        description="The cache of compiled kernels and engines ($SLOSHGEN_CACHE, default "
                                    "~/.cache/sloshgen), keyed by content; kept under $SLOSHGEN_CACHE_MAX_MB "
                                    "(default 2048) by removing the least recently used entries.")
    ca.add_argument("--list", action="store_true", help="list every entry with its size and last use")
    ca.add_argument("--clean", action="store_true", help="remove every entry")
    ca.add_argument("--max-size", type=float, metavar="MB",
                    help="remove the least recently used entries until the cache holds at most MB MiB")
    ca.set_defaults(func=cmd_cache)
    return ap


def _in_gc_callback(frame) -> bool:
    """Whether ``frame`` runs inside one of the garbage collector's callbacks (distributed
    registers one in a process that holds a Dask scheduler)."""
    codes = {getattr(getattr(cb, "__func__", cb), "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        if frame.f_code in codes:
            return True
        frame = frame.f_back
    return False


def _raised_outside_gc(signum, frame) -> bool:
    """False where the signal landed in a garbage collector's callback, which prints an exception
    raised there with its traceback and drops it: the signal is sent again 50 ms later instead."""
    if not _in_gc_callback(frame):
        return True
    again = threading.Timer(0.05, os.kill, (os.getpid(), signum))
    again.daemon = True
    again.start()
    return False


def _terminate(signum, frame):
    TERMINATION["requested"] = True
    if _raised_outside_gc(signum, frame):
        raise Terminated()


def _interrupt(signum, frame):
    TERMINATION["interrupted"] = True
    if _raised_outside_gc(signum, frame):
        raise KeyboardInterrupt()


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv``; the exit status (0, 1 environment/run, 2 input, 130 Ctrl-C,
    143 SIGTERM, 141 output into a closed pipe)."""
    ap = build_parser()
    args = ap.parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    # Ctrl-C is an interruption even where the parent started us with SIGINT ignored (a background
    # job of a non-interactive shell, some test runners' workers): Python would keep ignoring it
    previous_int = signal.signal(signal.SIGINT, _interrupt)
    try:
        try:
            status = args.func(args)
        except Exception:
            # the signal's exception turned into another on its way out: a C extension whose
            # import it interrupted fails as ImportError (matplotlib's Agg, seen in the tests),
            # CasADi raises RuntimeError; what happened is the signal
            check_terminated()
            raise
        check_terminated()  # a SIGTERM whose exception something swallowed
        return status
    except Terminated:
        _last_line("sloshgen: terminated")
        return 143
    except BrokenPipeError:  # `sloshgen ... | head -1`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except SloshgenError as exc:
        _last_line(f"sloshgen: error: {message(exc)}")
        return exc.exit_status
    except OSError as exc:  # the operating system's refusal, not a bug of ours
        if exc.errno not in ENVIRONMENT_ERRNOS:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        _last_line(f"sloshgen: error: {message(f'{where}{exc.strerror}')}")
        return 1
    except KeyboardInterrupt:
        _last_line("sloshgen: interrupted")
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)


def console() -> None:
    """The console script: :func:`main`, and a closed pipe at exit stays quiet too."""
    try:
        status = main()
    except SystemExit as exc:  # argparse: --help, --version, a usage error
        status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        status = 141
    sys.exit(status)


if __name__ == "__main__":
    console()
