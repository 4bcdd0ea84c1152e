"""No silent wrong result: each case is the failure a user met, and the test asserts that it is now
either right or refused in one line (exit status, no traceback, nothing half-written).

The sections below are numbered as the cases were reported; docs/errors.md ("Output directories
are owned", "Invariants are judged", "The cache") states the behaviour each test holds the code to.
"""

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_front_door import CONFIG, config_with, listing, one_line, run

from sloshgen.staging import MARKER, DirectoryLock, json_text

ROOT = Path(__file__).resolve().parents[1]


def strict_json(path: Path):
    """JSON as a strict parser reads it: NaN and Infinity are not JSON."""
    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


COAST = """
[scenario.quick]
description = "a short coast"
duration = 1.0
output_step = 0.1
integrator = "rk4"
step = 0.01
[scenario.quick.parameters]
mu = 0.0
[scenario.quick.initial]
deflection_deg = { oxidizer = [5.0, 0.0] }
"""


# ---------------------------------------------------------------------------------------------
# 1. Monte Carlo directories: one run at a time, batches checked by their provenance
# ---------------------------------------------------------------------------------------------


def test_a_second_monte_carlo_run_into_a_busy_directory_is_refused(tmp_path):
    out = tmp_path / "mc"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; sys.path.insert(0, sys.argv[1]); from sloshgen.staging import DirectoryLock; "
        "lock = DirectoryLock(__import__('pathlib').Path(sys.argv[2])).acquire(); print('locked', flush=True); "
        "time.sleep(60)"), str(ROOT), str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        p = run("montecarlo", "--runs", "2", "--workers", "0", "--quiet", "--out", "mc", cwd=tmp_path)
        one_line(p, 2, "--out", "in use by another sloshgen run", f"pid {holder.pid}")
        assert listing(out) == [".sloshgen.lock"]
        # the running study has written batches: a second start still hears that it is in use
        (out / "batches").mkdir()
        (out / "batches" / "batch-00000.parquet").write_bytes(b"PAR1")
        (out / "study.json").write_text("{}")
        for extra in ([], ["--resume"]):
            p = run("montecarlo", "--runs", "2", "--workers", "0", "--quiet", "--out", "mc", *extra, cwd=tmp_path)
            one_line(p, 2, "--out", "in use by another sloshgen run", f"pid {holder.pid}")
    finally:
        holder.kill()
        holder.wait()
    # the kernel released the dead holder's lock: the directory is usable again
    lock = DirectoryLock(out).acquire()
    lock.release()


def _mc_job(seed):
    from sloshgen import mission
    from sloshgen import montecarlo as mc

    m = mission.load()
    study = m.dispersions()
    study = type(study)(study.scenario, dict(study.overrides, duration=1.0, output_step=0.1, step=0.01),
                        study.dispersions, study.groups, 2)
    base = m.nominal_table(study)
    lib, digest = mc.engine_library(m.vehicle, study, base)
    return mc.Job(m.vehicle, base, study, seed, digest), lib


def test_a_batch_copied_from_another_seed_is_recomputed_not_published(tmp_path):
    """Row 1: seed-1 batches in a seed-0 directory were published under seed 0 on --resume."""
    from sloshgen import montecarlo as mc

    job0, lib = _mc_job(0)
    job1, _ = _mc_job(1)
    a, b = tmp_path / "a", tmp_path / "b"
    truth = mc.execute(job0, 6, a, lib)
    mc.execute(job1, 6, b, lib)
    for name in ("batch-00000.parquet", "batch-00002.parquet"):  # a foreign batch, twice
        (a / "batches" / name).write_bytes((b / "batches" / name).read_bytes())
    pl = mc.plan(job0.vehicle, job0.study, 0, 6, a, resume=True)
    assert pl.foreign == [0, 2] and pl.skipped == [1]
    again = mc.execute(job0, 6, a, lib, resume=True, checked=pl)
    assert again.foreign_batches == [0, 2]
    assert [r["run"] for r in again.rows] == list(range(6))
    for r0, r1 in zip(truth.rows, again.rows):
        assert {k: v for k, v in r0.items() if k != "wall_s"} == {k: v for k, v in r1.items() if k != "wall_s"}


def test_a_batch_without_provenance_is_not_trusted(tmp_path):
    from sloshgen import montecarlo as mc

    job, lib = _mc_job(0)
    mc.execute(job, 4, tmp_path, lib)
    path = tmp_path / "batches" / "batch-00001.parquet"
    rows, prov = mc.study.read_batch(path)
    assert prov == mc.study.provenance(mc.plan(job.vehicle, job.study, 0, 4, tmp_path, resume=True).meta, 1, [2, 3])
    mc.write_table(path, rows)  # the same rows, written by someone else: no provenance
    assert mc.plan(job.vehicle, job.study, 0, 4, tmp_path, resume=True).foreign == [1]


# ---------------------------------------------------------------------------------------------
# 2. Output directories are owned: no command publishes into another's, no stale file stays
# ---------------------------------------------------------------------------------------------


def test_simulate_refuses_another_commands_directory_and_leaves_it_untouched(tmp_path):
    cfg = config_with(tmp_path, extra=COAST)
    out = tmp_path / "mc"
    out.mkdir()
    (out / MARKER).write_text(json.dumps({"command": "montecarlo", "subject": "dispersion study of scenario switch",
                                          "files": ["summary.json"]}))
    (out / "summary.json").write_text('{"runs": 1000}')
    before = {p: p.read_bytes() for p in out.iterdir()}
    for cmd in (("simulate", "--scenario", "quick"), ("linearize",), ("optimize", "slew")):
        p = run(*cmd, "--config", str(cfg), "--quiet", "--out", "mc", cwd=tmp_path)
        one_line(p, 2, "--out", "holds the outputs of `sloshgen montecarlo`")
    assert {p: p.read_bytes() for p in out.iterdir()} == before


def test_simulate_refuses_a_directory_of_files_it_did_not_write(tmp_path):
    cfg = config_with(tmp_path, extra=COAST)
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "mine.txt").write_text("do not lose me")
    p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--quiet", "--out", "notes", cwd=tmp_path)
    one_line(p, 2, "--out", "not a directory of `sloshgen simulate`", "mine.txt")
    assert listing(tmp_path / "notes") == ["mine.txt"]


def test_rerun_replaces_its_own_outputs_as_a_whole_and_another_scenario_is_refused(tmp_path):
    cfg = config_with(tmp_path, extra=COAST)
    p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--quiet", "--out", "q", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "q" / "attitude.png").exists()
    p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--no-plots", "--quiet", "--out", "q",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert listing(tmp_path / "q") == [MARKER, "summary.json", "trajectory.csv", "trajectory.npz"]
    marker = strict_json(tmp_path / "q" / MARKER)
    assert marker["command"] == "simulate" and marker["subject"] == "scenario quick"
    assert len(marker["inputs_sha256"]) == 64
    p = run("simulate", "--config", str(cfg), "--scenario", "coast", "--quiet", "--out", "q", cwd=tmp_path)
    one_line(p, 2, "--out", "scenario quick", "not of scenario coast")


# ---------------------------------------------------------------------------------------------
# 3, 4. Invariants are judged against their scale; no NaN in any JSON
# ---------------------------------------------------------------------------------------------

DRIFTING = """
[scenario.drifting]
description = "a coast without drift control on a coarse RK4 step: the rods stretch"
duration = 400.0
output_step = 1.0
integrator = "rk4"
step = 0.25
[scenario.drifting.drift]
[scenario.drifting.parameters]
mu = 0.0
[scenario.drifting.initial]
omega = [0.02, 0.05, -0.03]
deflection_deg = { oxidizer = [30.0, 30.0], fuel = [20.0, 200.0] }
deflection_rate_deg = { oxidizer = [20.0] }
"""


def test_a_run_whose_rods_drifted_fails_in_one_line_and_writes_nothing(tmp_path):
    """Row 3: a run with the fuel rod shrunk to 1 % of its length said "conserved": true."""
    cfg = config_with(tmp_path, extra=DRIFTING)
    p = run("simulate", "--config", str(cfg), "--scenario", "drifting", "--quiet", "--out", "d", cwd=tmp_path)
    one_line(p, 1, "scenario.drifting", "constraint drifted", "nothing written")
    assert not (tmp_path / "d").exists()
    p = run("simulate", "--config", str(cfg), "--scenario", "drifting", "--keep-violated", "--no-plots",
            "--out", "d", cwd=tmp_path)
    assert p.returncode == 1 and "outputs kept for diagnosis" in p.stderr
    assert "VIOLATED" in p.stdout
    s = strict_json(tmp_path / "d" / "summary.json")
    rod = s["invariants"]["rod_length"]
    assert rod["status"] == "violated" and not rod["conserved"] and rod["failed"]
    assert rod["max_relative_residual"] > 1e-3


def test_the_same_coast_with_the_default_drift_control_holds(tmp_path):
    cfg = config_with(tmp_path, extra=DRIFTING.replace("[scenario.drifting.drift]\n", ""))
    p = run("simulate", "--config", str(cfg), "--scenario", "drifting", "--no-plots", "--quiet", "--out", "d",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    s = strict_json(tmp_path / "d" / "summary.json")
    assert s["drift_control"] == {"baumgarte": None, "projection": True}
    for name in ("rod_length", "rod_rate", "attitude"):
        assert s["invariants"][name]["status"] == "held", (name, s["invariants"][name])


def test_json_has_no_nan_and_a_non_finite_invariant_is_never_conserved():
    text = json_text({"a": math.nan, "b": [1.0, math.inf, np.float64(-math.inf)], "c": np.array([2.0, np.nan])})
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": [2.0, None]}
    from sloshgen.simulation import results

    assert results._verdict(math.nan, 1e-6) == "non-finite"
    assert results._verdict(math.inf, 1e-6, expected=False) == "non-finite"


# ---------------------------------------------------------------------------------------------
# 5. Every output column has its own name
# ---------------------------------------------------------------------------------------------


def test_every_column_survives_in_the_csv_and_the_npz(tmp_path):
    """Row 5: the npz had 73 arrays for the CSV's 76 columns."""
    cfg = config_with(tmp_path, extra=COAST)
    p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--no-plots", "--quiet", "--out", "q",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    header = (tmp_path / "q" / "trajectory.csv").read_text().splitlines()[0].split(",")
    names = [h.rsplit(" [", 1)[0] for h in header]
    assert len(names) == len(set(names))
    z = np.load(tmp_path / "q" / "trajectory.npz")
    assert list(z["columns"]) == names
    assert set(names) <= set(z.files)
    data = np.loadtxt(tmp_path / "q" / "trajectory.csv", delimiter=",", skiprows=1)
    for k, n in enumerate(names):
        np.testing.assert_array_equal(z[n], data[:, k], err_msg=n)
    assert "deflection_rate_oxidizer" in names and "rod_rate_oxidizer" in names


# ---------------------------------------------------------------------------------------------
# 6, 7. Meaningless numbers refused where they are read; no traceback anywhere
# ---------------------------------------------------------------------------------------------

BAD = [
    ("negative damping", ("[scenario.coast.parameters]\nmu = 0.0",
                          "[scenario.coast.parameters]\nmu = 0.0\nc_oxidizer = -50.0"), "c_oxidizer", "negative"),
    ("negative mu", ("[scenario.coast.parameters]\nmu = 0.0", "[scenario.coast.parameters]\nmu = -1.0"),
     "parameters.mu", "negative"),
    ("tiny rod", ("[scenario.coast.parameters]\nmu = 0.0",
                  "[scenario.coast.parameters]\nmu = 0.0\n[scenario.coast.rod_length]\noxidizer = 1e-12"),
     "rod_length.oxidizer", "at least"),
    ("rtol 10", ("rtol = 1e-11\n", "rtol = 10.0\n"), "rtol", "(0, 1)"),
    ("huge integer", ("rtol = 1e-11\n", "rtol = 1" + "0" * 400 + "\n"), "rtol", "finite"),
]


@pytest.mark.parametrize("case,pair,field,words", BAD, ids=[b[0] for b in BAD])
def test_a_meaningless_scenario_number_is_refused(tmp_path, case, pair, field, words):
    cfg = config_with(tmp_path, pair)
    p = run("simulate", "--config", str(cfg), "--scenario", "coast", "--quiet", "--out", "o", cwd=tmp_path)
    one_line(p, 2, field, words)
    assert listing(tmp_path) == ["v.toml"]


VEHICLE_BAD = [
    ("inertia not positive definite", "inertia = [[", "not positive definite"),
    ("inertia violating the triangle inequality", "inertia = [[", "triangle inequality"),
    ("inertia of 1e308", "inertia = [[", "at most"),
    ("mass of 9.2e18 kg", "mass = ", "at most"),
]


def _vehicle_line(key):
    for line in CONFIG.splitlines():
        if line.strip().startswith(key):
            return line
    raise AssertionError(key)


@pytest.mark.parametrize("case,key,words", VEHICLE_BAD, ids=[b[0] for b in VEHICLE_BAD])
def test_a_meaningless_vehicle_is_refused_by_every_command(tmp_path, case, key, words):
    line = _vehicle_line(key)
    new = {"inertia not positive definite": "inertia = [[100.0, 0.0, 0.0], [0.0, -5.0, 0.0], [0.0, 0.0, 100.0]]",
           "inertia violating the triangle inequality":
               "inertia = [[100.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]",
           "inertia of 1e308": "inertia = [[1e308, 1e308, 0.0], [1e308, 1e308, 0.0], [0.0, 0.0, 1e308]]",
           "mass of 9.2e18 kg": "mass = 9.2e18"}[case]
    cfg = config_with(tmp_path, (line, new))
    for cmd in (("simulate", "--scenario", "coast"), ("linearize",), ("generate", "--out", "g")):
        p = run(*cmd, "--config", str(cfg), "--quiet", *(("--out", "o") if cmd[0] != "generate" else ()),
                cwd=tmp_path)
        one_line(p, 2, words)
    assert listing(tmp_path) == ["v.toml"]


def test_deeply_nested_toml_and_a_huge_file_are_one_line(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text(CONFIG + "\n[scenario.deep]\nduration = 1.0\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    one_line(run("simulate", "--config", "deep.toml", "--quiet", cwd=tmp_path), 2, "deep.toml")
    big = tmp_path / "big.toml"
    with big.open("w") as fh:
        fh.write(CONFIG)
        fh.write("\n# " + "x" * (9 * 2 ** 20) + "\n")
    one_line(run("simulate", "--config", "big.toml", "--quiet", cwd=tmp_path), 2, "big.toml", "MiB")


def test_too_many_program_knots_are_refused_before_any_work(tmp_path):
    n = 20_001
    t = ", ".join(f"{k * 1e-3:.3f}" for k in range(n))
    v = ", ".join("[0.0, 0.0, 0.0]" for _ in range(n))
    cfg = config_with(tmp_path, extra=f"\n[scenario.knots]\nduration = 1.0\n[scenario.knots.inputs]\n"
                                      f"T_e = {{ t = [{t}], value = [{v}] }}\n")
    p = run("simulate", "--config", str(cfg), "--scenario", "knots", "--quiet", cwd=tmp_path, timeout=120)
    one_line(p, 2, "scenario.knots.inputs.T_e", "knots")


def test_output_into_a_closed_pipe_ends_quietly(tmp_path):
    """Row 7: `sloshgen ... | head -1` ended in a BrokenPipeError traceback. The pipe is closed
    before the command writes, so the failure is certain, not a race with head."""
    code = ("import os, sys\n"
            "r, w = os.pipe(); os.close(r); os.dup2(w, 1)\n"
            "sys.argv = ['sloshgen', 'cache', '--list']\n"
            "from sloshgen.cli import console\n"
            "console()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": str(ROOT), "SLOSHGEN_CACHE": str(tmp_path / "c")})
    assert p.returncode == 141, p.stderr
    assert p.stderr == "", p.stderr


# ---------------------------------------------------------------------------------------------
# 8. SIGTERM is an interruption: one line, exit 143, nothing half-written, no staging left
# ---------------------------------------------------------------------------------------------


def test_sigterm_during_a_simulation_is_one_line_and_leaves_nothing(tmp_path):
    cfg = config_with(tmp_path, extra=DRIFTING.replace("duration = 400.0", "duration = 4000.0")
                      .replace("[scenario.drifting.drift]\n", "").replace('integrator = "rk4"', 'integrator = "dop853"'))
    e = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "simulate", "--config", str(cfg), "--scenario",
                             "drifting", "--engine", "python", "--quiet", "--out", "d"], cwd=tmp_path, env=e,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(8)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip() == "sloshgen: terminated", err
    assert listing(tmp_path) == ["v.toml"]


def test_staging_of_a_dead_process_is_removed_by_the_next_run(tmp_path):
    cfg = config_with(tmp_path, extra=COAST)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".q.sloshgen-{dead.pid}-abc123"
    stale.mkdir()
    (stale / "trajectory.csv").write_text("half")
    p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--no-plots", "--quiet", "--out", "q",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert not stale.exists()


# ---------------------------------------------------------------------------------------------
# 9. The engine cache: keyed by content, inspectable, usable read-only
# ---------------------------------------------------------------------------------------------


@contextlib.contextmanager
def read_only(d: Path):
    """``d`` as a read-only view: a read-only bind mount (as root, whom permissions do not bind),
    else its directories without write permission."""
    if os.geteuid() == 0:
        view = d.parent / (d.name + "-ro")
        view.mkdir()
        ok = subprocess.run(["mount", "--bind", str(d), str(view)], capture_output=True).returncode == 0 and \
            subprocess.run(["mount", "-o", "remount,ro,bind", str(view)], capture_output=True).returncode == 0
        if not ok:
            subprocess.run(["umount", str(view)], capture_output=True)
            pytest.skip("cannot bind-mount read-only here")
        try:
            assert not os.access(view, os.W_OK) or subprocess.run(["touch", str(view / "x")]).returncode != 0
            yield view
        finally:
            subprocess.run(["umount", str(view)], check=True)
        return
    dirs = [d, *(p for p in d.rglob("*") if p.is_dir())]
    for p in dirs:
        p.chmod(0o555)
    try:
        yield d
    finally:
        for p in dirs:
            p.chmod(0o755)


def test_the_same_mission_under_two_names_shares_one_engine(tmp_path):
    cache = tmp_path / "cache"
    for name in ("alpha.toml", "beta.toml"):
        cfg = config_with(tmp_path, name=name, extra=COAST)
        p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--no-plots", "--quiet",
                "--out", name[:-5], cwd=tmp_path, env={"SLOSHGEN_CACHE": str(cache)})
        assert p.returncode == 0, p.stderr
    engines = [d.name for d in cache.iterdir() if "-engine-" in d.name]
    assert len(engines) == 1, engines
    p = run("cache", "--list", cwd=tmp_path, env={"SLOSHGEN_CACHE": str(cache)})
    assert p.returncode == 0, p.stderr
    assert engines[0] in p.stdout and "MiB" in p.stdout
    # a complete cache made read-only still serves the same run
    with read_only(cache) as ro:
        p = run("simulate", "--config", "alpha.toml", "--scenario", "quick", "--no-plots", "--quiet",
                "--out", "alpha", cwd=tmp_path, env={"SLOSHGEN_CACHE": str(ro)})
        assert p.returncode == 0, p.stderr
        assert "compiling" not in p.stderr
    p = run("cache", "--clean", cwd=tmp_path, env={"SLOSHGEN_CACHE": str(cache)})
    assert p.returncode == 0, p.stderr
    assert [d for d in cache.iterdir() if not d.name.startswith(".")] == []


def test_the_cache_keeps_to_its_size_cap(tmp_path):
    cache = tmp_path / "cache"
    cfg = config_with(tmp_path, extra=COAST + COAST.replace("quick", "quick2").replace('"rk4"', '"dop853"'))
    for sc in ("quick", "quick2"):
        p = run("simulate", "--config", str(cfg), "--scenario", sc, "--no-plots", "--quiet", "--out", sc,
                cwd=tmp_path, env={"SLOSHGEN_CACHE": str(cache)})
        assert p.returncode == 0, p.stderr
    before = sorted(d.name for d in cache.iterdir() if not d.name.startswith("."))
    p = run("cache", "--max-size", "0.001", cwd=tmp_path, env={"SLOSHGEN_CACHE": str(cache)})
    assert p.returncode == 0, p.stderr
    after = sorted(d.name for d in cache.iterdir() if not d.name.startswith("."))
    assert len(after) < len(before)
    one_line(run("cache", "--max-size", "-3", cwd=tmp_path, env={"SLOSHGEN_CACHE": str(cache)}), 2, "--max-size")


def test_a_burn_whose_body_is_not_the_vehicles_is_refused(tmp_path):
    """A newcomer's third tank, off the axis, with a burn entry whose masses agree: the burn's body
    at t = 0 had its centre of mass 33 mm from body.com, silently (only masses were compared)."""
    cfg = config_with(tmp_path, ("dry_com = [-0.365, 0.0, 0.0]", "dry_com = [-0.20, 0.0, 0.0]"))
    p = run("simulate", "--config", str(cfg), "--scenario", "coast", "--quiet", "--out", "o", cwd=tmp_path)
    one_line(p, 2, "scenario.burn.burn.dry_com", "centre of mass", "body.com")
    cfg = config_with(tmp_path, ("dry_inertia = [[1600.0, 0.0, 0.0], [0.0, 3000.0, 0.0], [0.0, 0.0, 3000.0]]",
                                 "dry_inertia = [[1600.0, 0.0, 0.0], [0.0, 3400.0, 0.0], [0.0, 0.0, 3000.0]]"))
    p = run("simulate", "--config", str(cfg), "--scenario", "coast", "--quiet", "--out", "o", cwd=tmp_path)
    one_line(p, 2, "scenario.burn.burn.dry_inertia", "J_yy")
    assert listing(tmp_path) == ["v.toml"]


def _section(data: bytes, name: bytes) -> tuple[int, int]:
    """File offset and size of ELF64 section ``name`` (little-endian, as gcc writes on x86-64)."""
    import struct

    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    def header(k):
        return struct.unpack_from("<IIQQQQ", data, shoff + k * shentsize)
    strtab = header(shstrndx)[4]
    for k in range(shnum):
        nm, _, _, _, off, size = header(k)
        end = data.index(b"\0", strtab + nm)
        if data[strtab + nm:end] == name:
            return off, size
    raise KeyError(name)


def _flip_a_constant(path: Path) -> None:
    """One low mantissa bit of every double constant of the object's literal pools (.rodata.cst8,
    .rodata.cst16): plausible numbers, the kind of change nothing but a hash notices."""
    data = bytearray(path.read_bytes())
    flipped = 0
    for name in (b".rodata.cst8", b".rodata.cst16"):
        try:
            off, size = _section(bytes(data), name)
        except KeyError:
            continue
        for k in range(off, off + size - 7, 8):
            data[k] ^= 0x01
            flipped += 1
    assert flipped
    path.write_bytes(bytes(data))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])


@pytest.mark.parametrize("damage", [_flip_a_constant, _truncate])
def test_a_damaged_object_in_the_cache_is_never_linked(tmp_path, damage):
    """The engine links the kernel's object from the kernel's cache entry: a changed byte (a
    constant in .rodata) or a truncated copy is found by its hash and compiled again, so the run
    gives the clean run's trajectory bit for bit; the same for an object of the engine's own entry."""
    cache = tmp_path / "cache"
    cfg = config_with(tmp_path, extra=COAST)
    env = {"SLOSHGEN_CACHE": str(cache)}

    def simulate(out):
        p = run("simulate", "--config", str(cfg), "--scenario", "quick", "--no-plots", "--quiet", "--out", out,
                cwd=tmp_path, env=env)
        assert p.returncode == 0, p.stderr
        return (tmp_path / out / "trajectory.csv").read_bytes()

    clean = simulate("clean")
    kernel = next(d for d in cache.iterdir() if d.is_dir() and not d.name.startswith(".") and "-engine-" not in d.name)
    engine = next(d for d in cache.iterdir() if "-engine-" in d.name)
    damage(kernel / "upper_stage.o")
    shutil.rmtree(engine)  # the next run builds the engine again, from the kernel's object
    assert simulate("again") == clean
    engine = next(d for d in cache.iterdir() if "-engine-" in d.name)
    damage(engine / "sloshgen_engine.o")
    next(engine.glob("*.so")).unlink()
    assert simulate("third") == clean


def test_another_vehicles_outputs_of_the_same_scenario_are_not_replaced_without_asking(tmp_path):
    """The same scenario name of another vehicle (here the built-in with another gravity
    parameter: another mission) into one directory is refused in one line, and replaces it only
    with --replace; an FMI 3 archive never replaces an FMI 2 one."""
    ours = config_with(tmp_path, name="ours.toml", extra=COAST)
    theirs = config_with(tmp_path, ("mu = 3.986004418e14", "mu = 4.9048695e12"), name="theirs.toml", extra=COAST)
    args = ("--scenario", "quick", "--no-plots", "--quiet", "--out", "d")
    assert run("simulate", "--config", str(ours), *args, cwd=tmp_path).returncode == 0
    before = (tmp_path / "d" / "summary.json").read_bytes()
    one_line(run("simulate", "--config", str(theirs), *args, cwd=tmp_path), 2, "--out", "for vehicle upper_stage",
             "--replace")
    assert (tmp_path / "d" / "summary.json").read_bytes() == before
    assert run("simulate", "--config", str(ours), *args, cwd=tmp_path).returncode == 0  # the same mission: a rerun
    p = run("simulate", "--config", str(theirs), *args, "--replace", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "d" / "summary.json").read_bytes() != before
    f2 = run("fmu", "--scenario", "coast", "--fmi", "2", "--quiet", "--out", "f", cwd=tmp_path)
    assert f2.returncode == 0, f2.stderr
    one_line(run("fmu", "--scenario", "coast", "--fmi", "3", "--quiet", "--out", "f", cwd=tmp_path), 2,
             "holds the fmu outputs of scenario coast, FMI 2, not of scenario coast, FMI 3")
