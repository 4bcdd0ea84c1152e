"""A warm command finds its compiled kernels and engine by what they are generated from (the
cache index of sloshgen.kernels), renders nothing, and imports nothing it does not use (sympy
least of all); an index that does not match the cache's content is never used."""

import json
import os
import subprocess
import sys

import pytest

from sloshgen import kernels, mission
from sloshgen.codegen import emit
from sloshgen.dynamics import scenario_functions
from sloshgen.simulation import engine


def test_the_runtime_path_imports_neither_sympy_nor_scipy_integrate():
    """Every runtime command's module, and a whole simulation through the library call: the
    symbolic derivation (sympy) stays out of the process."""
    code = ("import sys\n"
            "from sloshgen import mission, simulation, montecarlo, linearize, fmu, optimize, guidance\n"
            "sim = simulation.simulate(mission.load(), 'coast', duration=0.5)\n"
            "assert sim.failure is None, sim.failure\n"
            "print(sorted(m for m in ('sympy', 'scipy.integrate') if m in sys.modules))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ.copy())
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout


@pytest.fixture
def cold(tmp_path, monkeypatch):
    """A cache of its own, and no model or sources remembered by this process."""
    monkeypatch.setenv("SLOSHGEN_CACHE", str(tmp_path / "cache"))
    kernels._sources.cache_clear()
    yield tmp_path / "cache"
    kernels._sources.cache_clear()


def _refuse(*_a, **_k):
    raise AssertionError("rendered although the cache holds it")


def _coast():
    m = mission.load()
    return m.vehicle, m.scenario("coast", duration=0.2)


def test_a_warm_prepare_renders_nothing_and_loads_the_same_libraries(cold, monkeypatch):
    v, sc = _coast()
    k = kernels.prepare(v)
    e = engine.prepare(k, scenario_functions(k.model, sc).shape)
    records = sorted(p.name.split("-")[0] for p in (cold / kernels.INDEX).glob("*.json"))
    assert records == ["engine", "kernels"]
    kernels._sources.cache_clear()
    monkeypatch.setattr(emit, "render_files", _refuse)
    monkeypatch.setattr(engine, "render", _refuse)
    k2 = kernels.prepare(v)
    e2 = engine.prepare(k2, scenario_functions(k2.model, sc).shape)
    assert (k2.directory, k2.primal, e2.library) == (k.directory, k.primal, e.library)


def test_a_damaged_library_is_not_found_through_the_index(cold, monkeypatch):
    """A byte of the indexed library changed: the index no longer vouches for it, the kernels
    are generated again (the content key finds the entry), the library rebuilt and re-indexed."""
    v, _ = _coast()
    k = kernels.prepare(v)
    data = bytearray(k.primal.read_bytes())
    data[len(data) // 2] ^= 0xFF
    k.primal.write_bytes(bytes(data))
    kernels._sources.cache_clear()
    calls = []
    real = emit.render_files
    monkeypatch.setattr(emit, "render_files", lambda m: calls.append(1) or real(m))
    k2 = kernels.prepare(v)
    assert calls == [1]
    assert k2.primal.read_bytes() != bytes(data)
    assert kernels.lookup(cold, "kernels-" + kernels.recipe_key("kernels", _recipe_of(v)), [k2.primal.name]) == k2.directory


def _recipe_of(v):
    from dataclasses import replace

    return repr(replace(v, source=""))


@pytest.mark.parametrize("forge", ["hash", "entry", "garbage", "code"])
def test_an_index_that_does_not_match_is_never_used(cold, monkeypatch, forge):
    """A recorded hash that is not the manifest's, an entry that is not there, a record that is
    not JSON, or sloshgen's code changed since the record: the kernels are generated again."""
    v, _ = _coast()
    kernels.prepare(v)
    (rec,) = [p for p in (cold / kernels.INDEX).glob("kernels-*.json")]
    data = json.loads(rec.read_text())
    if forge == "hash":
        data["libraries"] = {lib: "0" * 64 for lib in data["libraries"]}
        rec.write_text(json.dumps(data))
    elif forge == "entry":
        data["entry"] = "../elsewhere"
        rec.write_text(json.dumps(data))
    elif forge == "garbage":
        rec.write_text("{not json")
    else:
        monkeypatch.setattr(kernels, "code_digest", lambda: "an edited checkout")
    kernels._sources.cache_clear()
    calls = []
    real = emit.render_files
    monkeypatch.setattr(emit, "render_files", lambda m: calls.append(1) or real(m))
    kernels.prepare(v)
    assert calls == [1]


def test_cleaning_the_cache_drops_its_index(cold):
    v, _ = _coast()
    kernels.prepare(v)
    assert list((cold / kernels.INDEX).glob("*.json"))
    kernels.prune(0.0, cold)
    assert not list((cold / kernels.INDEX).glob("*.json"))


def test_the_code_digest_covers_the_generators_and_templates(tmp_path):
    """A changed template or module changes the digest (so every recipe), a new bytecode file
    does not; the process's digest is that of its own trees."""
    import shutil
    from pathlib import Path

    import sloshgen

    tree = tmp_path / "sloshgen"
    shutil.copytree(Path(sloshgen.__file__).parent, tree, ignore=shutil.ignore_patterns("__pycache__"))
    before = kernels.tree_digest([("sloshgen", tree)])
    (tree / "__pycache__").mkdir(exist_ok=True)
    (tree / "__pycache__" / "x.cpython-311.pyc").write_bytes(b"junk")
    assert kernels.tree_digest([("sloshgen", tree)]) == before
    template = tree / "simulation" / "templates" / "engine.c.j2"
    template.write_text(template.read_text() + "\n")
    assert kernels.tree_digest([("sloshgen", tree)]) != before
    module = tree / "dynamics" / "functions.py"
    template.write_text(template.read_text()[:-1])
    assert kernels.tree_digest([("sloshgen", tree)]) == before
    module.write_text(module.read_text().replace("def ", "def  ", 1))
    assert kernels.tree_digest([("sloshgen", tree)]) != before


def test_a_warm_simulation_builds_neither_the_symbolic_model_nor_the_scenario_shape():
    """The engine found by the shape's key serves the scenario's functions from its own library
    (the same C it integrates with): a second process flies the built-in burn without building
    the model's parts or any CasADi function of the shape, with the first process's bits."""
    code = ("import sys, numpy as np\n"
            "from sloshgen import mission, simulation\n"
            "from sloshgen.codegen import model\n"
            "from sloshgen.dynamics import functions\n"
            "def refuse(*a, **k):\n"
            "    raise AssertionError('built although the engine is cached')\n"
            "if sys.argv[1] == 'warm':\n"
            "    model._parts = functions.build_shape = refuse\n"
            "sim = simulation.simulate(mission.load(), 'burn', duration=2.0)\n"
            "np.save(sys.argv[2], sim.run.trajectory.x)\n")
    import numpy as np

    def run(mode, out):
        p = subprocess.run([sys.executable, "-c", code, mode, str(out)], capture_output=True, text=True,
                           env=os.environ.copy())
        assert p.returncode == 0, p.stderr
        return np.load(out)

    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        first = run("cold", f"{tmp}/a.npy")
        assert np.array_equal(run("warm", f"{tmp}/b.npy"), first)
