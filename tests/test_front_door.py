"""The way in and the ways out: each failure a user can meet is one line, the right exit status,
no traceback and nothing half-written; the commands work from an empty directory.

Every test runs the installed CLI in a temporary directory, as a user would. Where the failure
needs the machine's help (``chattr +i``, a small tmpfs, a fake ``cc`` on PATH) the test skips
cleanly when the machine cannot do it.
"""

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from tables import merged

from sloshgen.mission import builtin_text

ROOT = Path(__file__).resolve().parents[1]
HAVE_CC = shutil.which("cc") is not None and shutil.which("make") is not None
CONFIG = builtin_text()


def run(*args, cwd, env=None, timeout=600):
    e = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-m", "sloshgen.cli", *args], capture_output=True,
                          text=True, env=e, cwd=cwd, timeout=timeout)


def one_line(p, status, *fragments):
    """The refusal contract: exit status, one line on stderr, no traceback, naming the thing."""
    assert p.returncode == status, (p.returncode, p.stderr[-2000:])
    err = p.stderr.strip()
    assert "Traceback" not in err, err
    assert err.count("\n") == 0, err
    assert err.startswith("sloshgen: error: "), err
    for f in fragments:
        assert f in err, (f, err)
    return err


def listing(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*")) if path.exists() else []


def config_with(tmp_path, *pairs, name="v.toml", extra=""):
    """The built-in mission with each (old, new) replaced once and ``extra`` appended, as a file."""
    text = CONFIG
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text + extra, encoding="utf-8")
    return path


@pytest.fixture
def immutable(tmp_path):
    """A directory nothing can be created in, even by root (chattr +i)."""
    d = tmp_path / "ro"
    d.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(d)],
                                                         capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available on this filesystem")
    yield d
    subprocess.run(["chattr", "-i", str(d)], check=True)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 256 KiB tmpfs: a full disk for every output bigger than that."""
    d = tmp_path / "tiny"
    d.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(d)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root?)")
    yield d
    subprocess.run(["umount", str(d)], check=True)


def fake_cc(tmp_path, body: str) -> dict:
    """An environment whose ``cc`` is the given shell script (real make stays)."""
    b = tmp_path / "fakebin"
    b.mkdir(exist_ok=True)
    (b / "cc").write_text("#!/bin/sh\n" + body + "\n")
    (b / "cc").chmod(0o755)
    return {"PATH": f"{b}{os.pathsep}{os.environ['PATH']}", "CC": "cc"}


# ---------------------------------------------------------------------------------------------
# The README's first command from an empty directory; parents of --out are created
# ---------------------------------------------------------------------------------------------


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_simulate_c_driver_from_an_empty_directory(tmp_path):
    """The front door's last step: `runs/` does not exist in a fresh clone."""
    p = run("simulate", "--c-driver", "--duration", "2", "--no-plots", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "runs" / "upper_stage-burn"
    assert {"summary.json", "trajectory.csv", "trajectory_c.csv", "c_driver"} <= set(os.listdir(out))
    assert os.listdir(tmp_path / "runs") == ["upper_stage-burn"]  # no staging left beside it


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_out_with_missing_parents_is_created(tmp_path):
    p = run("simulate", "--scenario", "coast", "--duration", "1", "--no-plots", "--quiet",
            "--out", "a/b/c", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "a" / "b" / "c" / "summary.json").is_file()
    assert os.listdir(tmp_path / "a" / "b") == ["c"]


def test_version_and_plain_help(tmp_path):
    from sloshgen import __version__

    p = run("--version", cwd=tmp_path)
    assert p.returncode == 0 and p.stdout.strip() == f"sloshgen {__version__}"
    p = run("--help", cwd=tmp_path)
    assert p.returncode == 0 and "``" not in p.stdout and "sloshgen" in p.stdout


# ---------------------------------------------------------------------------------------------
# 1. generate --compile above the full-Jacobian size
# ---------------------------------------------------------------------------------------------


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_generate_compile_emits_the_ode_jacobian_at_any_size(tmp_path):
    """N = 20 (138 states): the compiled jac_, found by casadi.external, equals CasADi's own
    automatic differentiation of the flat SX model (an independent Jacobian)."""
    import casadi as ca
    import numpy as np

    from sloshgen.codegen import config, model

    p = run("generate", "--pendulums", "20", "--compile", "--out", "g20", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "agrees with the CasADi functions" in p.stdout
    assert "jac_upper_stage_ode" in (tmp_path / "g20" / "upper_stage_jacobian.h").read_text()
    v = config.with_overrides(config.load(), pendulums=20)
    fl = model.build_flat(v)
    ad = ca.Function("ad", [fl.x, fl.u, fl.p], [fl.xdot]).jacobian()
    ext = ca.external("upper_stage_ode", str(tmp_path / "g20" / "libupper_stage.so")).jacobian()
    m = model.build(v)
    d = model.default_values(v)
    rng = np.random.default_rng(3)
    x = np.array(model.pack(m.layout_x, d["x"])) + 0.01 * rng.normal(size=m.layout_x.size)
    u = np.array(model.pack(m.layout_u, d["u"])) + rng.normal(size=m.layout_u.size)
    pv = np.array(model.pack(m.layout_p, d["p"]))
    for got, ref in zip(ext(x, u, pv, 0), ad(x, u, pv, 0)):
        g, r = np.array(got), np.array(ref)
        assert np.abs(g - r).max() <= 1e-12 * max(1.0, np.abs(r).max())


# ---------------------------------------------------------------------------------------------
# 2. Write failures: immutable directories, a full disk, a bad cache
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("args", [
    ("generate", "--out", "ro/gen"),
    ("simulate", "--duration", "1", "--out", "ro/sim"),
    ("optimize", "slew", "--out", "ro/opt"),
    ("montecarlo", "--runs", "2", "--workers", "0", "--out", "ro/mc"),
    ("verify", "--json", "ro/v.json"),
])
def test_unwritable_output_is_refused_before_any_work(immutable, args):
    t0 = time.perf_counter()
    p = run(*args, "--quiet", cwd=immutable.parent)
    one_line(p, 1, "ro/", "Operation not permitted")
    assert time.perf_counter() - t0 < 60  # refused up front, not after the run
    assert listing(immutable) == []


def test_verify_refuses_an_unwritable_report_before_writing_the_json(immutable):
    p = run("verify", "--quiet", "--json", "v.json", "--report", "ro/r.md", cwd=immutable.parent)
    one_line(p, 1, "ro/r.md")
    assert not (immutable.parent / "v.json").exists()


@pytest.mark.parametrize("what", ["file", "immutable"])
def test_unusable_kernel_cache_is_one_line(tmp_path, immutable, what):
    if what == "file":
        cache = tmp_path / "cachefile"
        cache.write_text("")
        fragment = "is not a directory"
    else:
        cache = immutable / "cache"
        fragment = "not writable"
    p = run("simulate", "--duration", "1", "--no-plots", "--quiet", "--out", "s", cwd=tmp_path,
            env={"SLOSHGEN_CACHE": str(cache)})
    one_line(p, 1, "SLOSHGEN_CACHE", str(cache), fragment)
    assert not (tmp_path / "s").exists()


def test_full_disk_leaves_nothing(tiny_disk):
    p = run("generate", "--quiet", "--out", str(tiny_disk / "gen"), cwd=tiny_disk.parent)
    one_line(p, 1, "No space left on device", str(tiny_disk / "gen"))
    assert os.listdir(tiny_disk) == []


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_full_disk_during_simulate_leaves_nothing(tiny_disk):
    p = run("simulate", "--scenario", "coast", "--duration", "5", "--no-plots", "--quiet", "--out",
            str(tiny_disk / "run"), cwd=tiny_disk.parent)
    one_line(p, 1, "No space left on device")
    assert os.listdir(tiny_disk) == []


# ---------------------------------------------------------------------------------------------
# 3. A failed generate --compile publishes nothing; the message is the compiler's
# ---------------------------------------------------------------------------------------------


def test_compiler_error_publishes_nothing(tmp_path):
    env = fake_cc(tmp_path, 'echo "upper_stage.c:7:3: error: the fake compiler refuses" >&2; exit 1')
    p = run("generate", "--compile", "--quiet", "--out", "g", cwd=tmp_path, env=env)
    one_line(p, 1, "compilation failed", "upper_stage.c:7:3: error: the fake compiler refuses")
    assert not (tmp_path / "g").exists()
    assert [n for n in os.listdir(tmp_path) if n.startswith(".")] == []


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_compiler_warning_publishes_nothing(tmp_path):
    real = shutil.which("cc")
    env = fake_cc(tmp_path, f'echo "x.c:1:1: warning: the fake compiler warns" >&2; exec {real} "$@"')
    p = run("generate", "--pendulums", "1", "--compile", "--quiet", "--out", "g", cwd=tmp_path, env=env)
    one_line(p, 1, "warnings are errors", "x.c:1:1: warning: the fake compiler warns")
    assert not (tmp_path / "g").exists()


def test_missing_compiler_is_one_line(tmp_path):
    p = run("generate", "--compile", "--quiet", "--out", "g", cwd=tmp_path,
            env={"CC": "no-such-compiler-here"})
    one_line(p, 1, "no-such-compiler-here", "not found")
    assert not (tmp_path / "g").exists()


def test_ctrl_c_during_compile_publishes_nothing(tmp_path):
    marker = tmp_path / "cc-started"
    env = fake_cc(tmp_path, f'touch {marker}; exec sleep 120')
    proc = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "generate", "--compile", "--quiet",
                             "--out", "g"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT), **env})
    deadline = time.time() + 120
    while not marker.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert marker.exists(), "the compiler was never started"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip() == "sloshgen: interrupted", err
    assert not (tmp_path / "g").exists()
    assert sorted(os.listdir(tmp_path)) == ["cc-started", "fakebin"]


# ---------------------------------------------------------------------------------------------
# 4. Modes follow the umask
# ---------------------------------------------------------------------------------------------


def test_outputs_follow_the_umask(tmp_path):
    from sloshgen import staging

    old = os.umask(0o022)
    staging._UMASK = None
    try:
        staging.write_all({tmp_path / "a.json": "{}\n", tmp_path / "b.md": "x\n"})
        with staging.Staging(tmp_path / "new" / "dir") as stage:
            (stage / "f.txt").write_text("x")
    finally:
        os.umask(old)
        staging._UMASK = None
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "b.md").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "new" / "dir").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "new" / "dir" / "f.txt").stat().st_mode) == 0o644


def test_generate_directory_follows_the_umask(tmp_path):
    p = subprocess.run(["sh", "-c", f'umask 027 && exec "{sys.executable}" -m sloshgen.cli '
                        'generate --quiet --out g'], cwd=tmp_path, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    assert stat.S_IMODE((tmp_path / "g").stat().st_mode) == 0o750
    assert stat.S_IMODE((tmp_path / "g" / "upper_stage.c").stat().st_mode) == 0o640


# ---------------------------------------------------------------------------------------------
# 5. Limits, decided in sloshgen.limits
# ---------------------------------------------------------------------------------------------


def test_too_many_tanks_are_refused(tmp_path):
    from sloshgen.limits import MAX_PENDULUMS

    tank = CONFIG[CONFIG.index("[[tank]]"):CONFIG.index("[[tank]]", CONFIG.index("[[tank]]") + 1)]
    extra = "".join(tank.replace('name = "oxidizer"', f'name = "t{k}"') for k in range(MAX_PENDULUMS))
    cfg = tmp_path / "many.toml"
    cfg.write_text(CONFIG.replace("[[tank]]", extra + "[[tank]]", 1))
    t0 = time.perf_counter()
    p = run("generate", "--config", str(cfg), "--quiet", "--out", "g", cwd=tmp_path)
    one_line(p, 2, "tank:", f"at most {MAX_PENDULUMS}")
    assert time.perf_counter() - t0 < 30 and not (tmp_path / "g").exists()


def test_huge_duration_is_refused_naming_the_option(tmp_path):
    p = run("simulate", "--scenario", "coast", "--duration", "1e9", "--quiet", cwd=tmp_path)
    one_line(p, 2, "--duration", "output samples")
    assert not (tmp_path / "runs").exists()


def test_huge_monte_carlo_is_refused(tmp_path):
    from sloshgen.limits import MAX_RUNS

    p = run("montecarlo", "--runs", str(MAX_RUNS + 1), "--quiet", cwd=tmp_path)
    one_line(p, 2, "--runs")


# ---------------------------------------------------------------------------------------------
# 6. Refusals name the real field
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tank", ["op", "e"])
def test_tank_name_clashing_with_the_layout(tmp_path, tank):
    cfg = config_with(tmp_path, ('name = "fuel"', f'name = "{tank}"'))
    p = run("generate", "--config", str(cfg), "--quiet", "--out", "g", cwd=tmp_path)
    one_line(p, 2, "tank[1].name", "clashes")
    assert not (tmp_path / "g").exists()


def test_tank_names_differing_only_in_case(tmp_path):
    cfg = config_with(tmp_path, ('name = "fuel"', 'name = "OXIDIZER"'))
    p = run("generate", "--config", str(cfg), "--quiet", "--out", "g", cwd=tmp_path)
    one_line(p, 2, "tank[1].name")


def test_repeated_tank_clashing_with_a_configured_one(tmp_path):
    cfg = config_with(tmp_path, ('name = "fuel"', 'name = "oxidizer_1"'))
    p = run("generate", "--config", str(cfg), "--pendulums", "3", "--quiet", "--out", "g",
            cwd=tmp_path)
    one_line(p, 2, "--pendulums", "oxidizer_1", "tank[1].name")


@pytest.mark.parametrize("name, why", [("casadi", "reserved"), ("casadi_f0", "reserved"),
                                       ("double", "C keyword"), ("2stage", "C identifier"),
                                       ("a" * 49, "at most 48")])
def test_model_names_refused_with_the_reason(tmp_path, name, why):
    cfg = config_with(tmp_path, ('name = "upper_stage"', f'name = "{name}"'))
    p = run("generate", "--config", str(cfg), "--quiet", cwd=tmp_path)
    one_line(p, 2, "model.name", why)
    assert not (tmp_path / "generated").exists()


# ---------------------------------------------------------------------------------------------
# 7. The kernel cache: keyed by content, verified before loading, cleaned after a kill
# ---------------------------------------------------------------------------------------------


def _prepare(tmp_path, cfg: Path, cache: Path, env=None, check=True):
    code = ("import sys; from sloshgen import kernels, mission; "
            "k = kernels.prepare(mission.vehicle_of(sys.argv[1])); "
            "print(k.directory); print(k.external('ode')([0.0] * k.model.layout_x.size, "
            "[0.0] * k.model.layout_u.size, [1.0] * k.model.layout_p.size).nnz())")
    p = subprocess.run([sys.executable, "-c", code, str(cfg)], capture_output=True, text=True,
                       cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT),
                                          "SLOSHGEN_CACHE": str(cache), **(env or {})})
    if check:
        assert p.returncode == 0, p.stderr
    return p


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_cache_is_keyed_by_content_and_verified(tmp_path):
    cache = tmp_path / "cache"
    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    a.write_text(CONFIG)
    b.write_text(CONFIG)
    d1 = _prepare(tmp_path, a, cache).stdout.split()[0]
    d2 = _prepare(tmp_path, b, cache).stdout.split()[0]
    assert d1 == d2  # the same vehicle under another file name: one build
    assert [p.name for p in cache.iterdir() if p.name != ".index"] == [Path(d1).name]
    lib = Path(d1) / "libupper_stage_primal.so"
    good = lib.read_bytes()
    lib.write_bytes(good[: len(good) // 3])  # a truncated cached library would SIGBUS on load
    p = _prepare(tmp_path, a, cache)
    assert p.returncode == 0 and lib.read_bytes() != good[: len(good) // 3]
    assert json.loads((Path(d1) / "manifest.json").read_text())[lib.name]


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_killed_build_leaves_no_compiler_and_its_staging_is_cleaned(tmp_path):
    cache = tmp_path / "cache"
    cfg = tmp_path / "v.toml"
    cfg.write_text(CONFIG)
    tag = f"sloshgen-test-cc-{uuid.uuid4().hex[:8]}"
    marker = tmp_path / "started"
    # like gcc, the fake compiler works in a child of its own (cc1): both must stop
    env = fake_cc(tmp_path, f'touch {marker}; "{sys.executable}" -c "import time; time.sleep(300)" '
                  f'{tag} & wait')
    code = ("import sys; from sloshgen import kernels, mission; "
            "kernels.prepare(mission.vehicle_of(sys.argv[1]))")
    proc = subprocess.Popen([sys.executable, "-c", code, str(cfg)], cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "SLOSHGEN_CACHE": str(cache),
                                 **env})
    deadline = time.time() + 120
    while not marker.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert marker.exists()
    proc.kill()
    proc.wait()
    for _ in range(50):  # the compiler is told to stop when its parent dies
        if subprocess.run(["pgrep", "-f", tag], capture_output=True).returncode != 0:
            break
        time.sleep(0.1)
    assert subprocess.run(["pgrep", "-f", tag], capture_output=True).returncode != 0
    assert [p.name for p in cache.glob(".build-*")]  # what the kill left...
    _prepare(tmp_path, cfg, cache)
    assert not list(cache.glob(".build-*"))  # ...is removed by the next run


# ---------------------------------------------------------------------------------------------
# 8. Monte Carlo: --out checked before compiling; damaged batches recomputed
# ---------------------------------------------------------------------------------------------


def _mc_config(tmp_path):
    return config_with(tmp_path, ('duration = 20.0\nintegrator = "rk4"',
                                  'duration = 2.0\nintegrator = "rk4"'),
                       ("batch = 25", "batch = 2"), name="mc.toml")


def test_resume_with_other_settings_is_refused_before_compiling(tmp_path):
    cfg = _mc_config(tmp_path)
    out = tmp_path / "mc"
    (out / "batches").mkdir(parents=True)
    (out / "batches" / "batch-00000.parquet").write_bytes(b"PAR1")
    (out / "study.json").write_text(json.dumps({"seed": 99}))
    # a compiler that fails: had the check come after compiling, this would be the message
    env = fake_cc(tmp_path, "echo 'x.c:1:1: error: must not be reached' >&2; exit 1")
    p = run("montecarlo", "--config", str(cfg), "--runs", "4", "--workers", "0", "--resume",
            "--quiet", "--out", "mc", cwd=tmp_path, env={**env, "SLOSHGEN_CACHE": str(tmp_path / "c")})
    one_line(p, 2, "--out", "holds the batches of another study", "a different batch, inputs, seed")


def test_montecarlo_refuses_a_simulate_directory(tmp_path):
    out = tmp_path / "sim"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "trajectory.csv").write_text("t [s]\n")
    for extra in ((), ("--resume",)):
        p = run("montecarlo", "--runs", "2", "--workers", "0", "--quiet", "--out", "sim", *extra,
                cwd=tmp_path)
        one_line(p, 2, "--out", "not a Monte Carlo directory")
    assert (out / "summary.json").read_text() == "{}"
    assert sorted(os.listdir(out)) == ["summary.json", "trajectory.csv"]


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_truncated_batch_is_found_first_and_recomputed(tmp_path):
    cfg = _mc_config(tmp_path)
    args = ("montecarlo", "--config", str(cfg), "--runs", "4", "--workers", "0", "--no-plots",
            "--quiet", "--out", "mc")
    p = run(*args, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    import pyarrow.parquet as pq

    def rows():
        t = pq.read_table(tmp_path / "mc" / "results.parquet").to_pylist()
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in t]

    before = rows()
    batch = tmp_path / "mc" / "batches" / "batch-00001.parquet"
    batch.write_bytes(batch.read_bytes()[:100])
    p = run(*args, "--resume", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert s["computed_batches"] == 1 and s["skipped_batches"] == 1
    assert s["damaged_batches_recomputed"] == 1
    assert rows() == before  # run i depends on (seed, i) only


# ---------------------------------------------------------------------------------------------
# 9. An optimisation that fails writes no solution
# ---------------------------------------------------------------------------------------------


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_infeasible_optimisation_writes_nothing(tmp_path):
    # 60 deg with 1 N m of torque in at most 2 s: no programme reaches the target, and the
    # diagnosis before the solve says so (IPOPT took 65 iterations to prove it on 8 intervals)
    cfg = tmp_path / "v.toml"
    cfg.write_text(merged(CONFIG, "[study.slew]\nbound = 1.0\nhorizon = 2.0\nintervals = 8\n"))
    p = run("optimize", "slew", "--config", str(cfg), "--no-plots", "--quiet", "--out", "opt",
            cwd=tmp_path)
    one_line(p, 2, "study.slew: even a rigid body needs at least 262 s (a lower bound) to turn 60 deg", "the horizon is 2 s",
             "raise study.slew.horizon")
    assert not (tmp_path / "opt").exists()


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_an_optimisation_run_again_into_its_own_directory_replaces_it(tmp_path):
    """The marker named the setup's vehicle (its body-axes, quaternion form), the claim the
    mission's: the same study run again into the same --out was refused as another vehicle's."""
    cfg = tmp_path / "v.toml"
    cfg.write_text(merged(CONFIG, "[study.slew]\nintervals = 12\n"))
    for _ in range(2):
        p = run("optimize", "slew", "--config", str(cfg), "--no-plots", "--quiet", "--out", "opt", cwd=tmp_path)
        assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads((tmp_path / "opt" / "solution.json").read_text())["study"] == "slew"
    other = tmp_path / "w.toml"  # another vehicle's numbers: still refused without --replace
    other.write_text(cfg.read_text().replace("mu = 3.986004418e14", "mu = 4.9048695e12"))
    p = run("optimize", "slew", "--config", str(other), "--no-plots", "--quiet", "--out", "opt", cwd=tmp_path)
    one_line(p, 2, "--out", "for vehicle upper_stage", "--replace")


# ---------------------------------------------------------------------------------------------
# 10. Documentation and interaction
# ---------------------------------------------------------------------------------------------


def test_readme_and_docs_name_only_files_that_exist():
    import re

    pages = [ROOT / "README.md"] + sorted(p for p in (ROOT / "docs").glob("*.md")
                                          if p.name != "derivation.md")
    for page in pages:
        text = page.read_text(encoding="utf-8")
        for path in re.findall(r"`((?:examples|benchmarks|docs|derivation|codegen|generated|sloshgen|tests)"
                               r"/[\w./-]*)`", text):
            assert (ROOT / path.rstrip("/")).exists(), (page.name, path)
        for link in re.findall(r"\]\(([^)#:]+)\)", text):
            assert (page.parent / link).exists(), (page.name, link)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "C compiler" in readme and "make" in readme
    assert "`index`" not in (ROOT / "docs" / "montecarlo.md").read_text(encoding="utf-8")


def test_verify_announces_every_step(result, progress_labels):
    """No silent stretch after the last printed formula: each consistency check is announced
    before it runs, one line each (the Newton-Euler checks of both frames, computed together, as
    two): the progress counts them as the summary does (it showed 27 where the summary said 30)."""
    from sloshgen.derivation import printed

    n = len(printed.ENTRIES)
    assert progress_labels[:n] == [e.label for e in printed.ENTRIES]
    announced = [lab[len("check: "):] for lab in progress_labels[n:]]
    assert announced == [c.name for c in result.checks]


def test_ci_runs_the_readme_commands_verbatim():
    """`.ci/run` holds the README's two set-up commands (the first two ```sh blocks) as lines of
    its own, so a README command that does not work cannot land."""
    import re

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    cmds = [c.strip() for c in re.findall(r"^```sh\n(.*?)^```", readme, flags=re.S | re.M)[:2]]
    assert len(cmds) == 2 and all("\n" not in c for c in cmds)
    assert "sloshgen simulate --c-driver" in cmds[0] and cmds[1].endswith("pytest")
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert cmds[0] in ci and cmds[1] in ci
    assert ci.index(cmds[0]) < ci.index(cmds[1])


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
@pytest.mark.parametrize("sig,status,line", [(signal.SIGINT, 130, "sloshgen: interrupted"),
                                             (signal.SIGTERM, 143, "sloshgen: terminated")],
                         ids=["ctrl-c", "sigterm"])
def test_ctrl_c_on_monte_carlo_prints_one_line(tmp_path, sig, status, line):
    cfg = _mc_config(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--config", str(cfg),
                             "--runs", "2000", "--workers", "1", "--out", "mc"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.time() + 240
    bdir = tmp_path / "mc" / "batches"
    while time.time() < deadline and not (bdir.exists() and any(bdir.iterdir())):
        time.sleep(0.3)
    assert bdir.exists() and any(bdir.iterdir()), "no batch finished"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    assert lines[-1] == line, err[-3000:]
    assert not any("distributed" in ln or "Traceback" in ln for ln in lines), err[-3000:]
    # the finished batches stay (a resume takes them), the lock is gone, no staging beside
    assert not (tmp_path / "mc" / ".sloshgen.lock").exists()
    assert [n for n in os.listdir(tmp_path) if n.startswith(".")] == []


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
def test_readme_library_example_runs_as_written(tmp_path):
    import re

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    [code] = re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "C driver (dop853): max difference from this run 0.00e+00" in p.stdout
    assert (tmp_path / "runs" / "switch-12s" / "summary.json").is_file()
