"""Emission: generated/ is up to date, output is byte-stable, the C compiles cleanly and agrees."""

import importlib.util
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sloshgen.codegen import config, emit, model

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated" / "upper_stage"
HAVE_CC = shutil.which("cc") is not None and shutil.which("make") is not None


@pytest.fixture(scope="module")
def default_model():
    return model.build(config.load())


@pytest.fixture(scope="module")
def files(default_model):
    return emit.render_files(default_model)


def test_generated_is_up_to_date(files, update):
    """generated/upper_stage is the output for the default configuration; pytest --update rewrites."""
    if update:
        emit.write_tree(files, GENERATED)
    on_disk = {p.name for p in GENERATED.iterdir() if p.is_file() and not p.name.startswith(".")
               and p.suffix not in (".o", ".so", ".a") and not p.name.endswith("_example")}
    assert on_disk == set(files)
    for name, text in files.items():
        assert (GENERATED / name).read_text(encoding="utf-8") == text, f"{name} is stale: pytest --update"


def test_output_is_byte_stable(default_model, files):
    again = emit.render_files(model.build(config.load()))
    assert again == files
    for name, text in files.items():
        assert "do not edit" in text.lower(), name


def test_templates_are_strict(default_model):
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(emit.TEMPLATES),
                             undefined=jinja2.StrictUndefined)
    ctx = emit.context(default_model)
    ctx.pop("name")
    with pytest.raises(jinja2.UndefinedError):
        env.get_template("Makefile.j2").render(ctx)


def test_output_directory_is_written_whole_or_not_at_all(tmp_path, files):
    bad = dict(files)
    bad["../escape.txt"] = "x"
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="escapes"):
        emit.write_tree(bad, out)
    assert not out.exists() and not (tmp_path / "escape.txt").exists()
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def built(tmp_path_factory, default_model, files):
    if not HAVE_CC:
        pytest.skip("no C compiler/make on this machine")
    out = tmp_path_factory.mktemp("build") / "upper_stage"
    emit.write_tree(files, out)
    emit.compile_tree(out)  # raises on any compiler warning (-Wall -Wextra -pedantic)
    return out


def test_compiled_kernels_agree_with_casadi(built, default_model):
    assert emit.check_compiled(default_model, built / "libupper_stage.so") < 1e-12


def test_external_picks_up_generated_derivatives(built):
    ode = ca.external("upper_stage_ode", str(built / "libupper_stage.so"))
    assert ode.jacobian().class_name() == "External"
    assert ode.forward(1).class_name() == "External"
    assert ode.reverse(1).class_name() == "External"


def test_example_runs_and_prints_every_state(built, default_model):
    p = subprocess.run([str(built / "upper_stage_example")], capture_output=True, text=True)
    assert p.returncode == 0
    lines = p.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == default_model.layout_x.components()
    d = model.default_values(default_model.vehicle)
    f = ca.Function("f", [default_model.x, default_model.u, default_model.p], [default_model.xdot])
    ref = np.array(f(model.pack(default_model.layout_x, d["x"]), model.pack(default_model.layout_u, d["u"]),
                     model.pack(default_model.layout_p, d["p"]))).ravel()
    got = np.array([float(ln.split()[1]) for ln in lines])
    assert np.allclose(got, ref, rtol=1e-14, atol=1e-12)


def test_loader_packs_and_evaluates(built):
    spec = importlib.util.spec_from_file_location("loader", built / "upper_stage_loader.py")
    loader = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loader)
    funs = loader.load()
    nominal = loader.LAYOUT["nominal"]
    xdot = np.array(funs["upper_stage_ode"](nominal["x"], nominal["u"], nominal["p"])).ravel()
    state = loader.unpack("x", xdot)
    # thrust / total mass (the nominal thrust is the layout's, stated as 1 m/s^2 of specific force),
    # up to the ~3e-6 m/s^2 tidal pull along x of the offset masses
    R = nominal["u"][6:9]
    assert R[0] == pytest.approx(6214.0) and R[1] == R[2] == 0.0  # 4083 + 1550 + 581 kg
    assert state["v_op"][0] == pytest.approx(R[0] / 6214.0, rel=1e-5)
    with pytest.raises(ValueError, match="x.v_op"):
        loader.pack("x", {**loader.unpack("x", nominal["x"]), "v_op": [1.0]})


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_example_under_address_and_undefined_sanitizers(tmp_path, files):
    out = tmp_path / "san"
    emit.write_tree(files, out)
    flags = ["-std=c99", "-O0", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    exe = out / "example_san"
    p = subprocess.run(["cc", *flags, "-o", str(exe), "upper_stage_example.c", "upper_stage.c",
                        "upper_stage_derivatives.c", "-lm"], cwd=out, capture_output=True, text=True)
    if p.returncode != 0 and "sanitize" in p.stderr:
        pytest.skip("sanitizer runtime not available: " + p.stderr.strip().splitlines()[-1])
    assert p.returncode == 0, p.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "runtime error" not in run.stderr and "AddressSanitizer" not in run.stderr


def test_generation_does_not_depend_on_the_hash_seed(tmp_path, files):
    import os
    import sys

    out = tmp_path / "seeded"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONHASHSEED": "12345"}
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "generate", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    for name, text in files.items():
        assert (out / name).read_text(encoding="utf-8") == text, name


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_cli_generate_compile_checks_the_library(tmp_path):
    import os
    import sys

    out = tmp_path / "cli"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "generate", "--pendulums", "1",
                        "--frame", "inertial", "--out", str(out), "--compile"],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert "agrees with the CasADi functions" in p.stdout
    assert (out / "libupper_stage.so").exists() and (out / "libupper_stage.a").exists()
