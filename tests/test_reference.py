"""The mission file's reference (docs/mission.md) and the template of `sloshgen init` are rendered
from the validators' own table definitions: a key is accepted exactly when it is documented."""

import ast
import os
import subprocess
import sys
from pathlib import Path

from sloshgen.codegen.config import tomllib
from sloshgen.mission import builtin_text, reference
from sloshgen.validate import ConfigError, Table

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "mission.md"


def test_the_reference_page_is_up_to_date(update):
    text = reference.markdown()
    if update:
        DOC.write_text(text, encoding="utf-8")
    assert DOC.read_text(encoding="utf-8") == text, "docs/mission.md is stale: run pytest --update"


def test_every_table_check_of_the_validators_uses_a_documented_table():
    """Statically: every `keys(...)` call in the library takes its key set from a documented Table
    (`T.check(...)`, `T.names()`), except the top-level table names, which the reference lists in its
    introduction."""
    documented = {t.header for t in reference.TABLES}
    assert len(documented) == len(reference.TABLES)
    loose = []
    for d in ("codegen", "sloshgen"):
        for p in (ROOT / d).rglob("*.py"):
            if p.name == "validate.py":
                continue
            for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "keys":
                    src = ast.unparse(node.args[2])
                    if "names()" not in src:
                        loose.append(f"{p.relative_to(ROOT)}: keys(..., {src})")
    # the top-level tables, the built-in study names, a scenario's tank and parameter names
    allowed = {"set(config.VEHICLE_TABLES) | set(MISSION_TABLES)", "set(VEHICLE_TABLES)", "set(studies.STUDIES)",
               "set(STUDIES)", "{tk.name for tk in v.tanks}"}
    assert {s.split("keys(..., ")[1][:-1] for s in loose} <= allowed, loose


def test_a_documented_key_is_accepted_and_an_undocumented_one_refused():
    for t in reference.TABLES:
        if any(ch in k.name for k in t.keys for ch in ("NAME", "TANK")):
            continue  # keys named by the vehicle (parameters, rod lengths): checked by their own rules
        every = {k.name: 0 for k in t.keys}
        t.check(every, "t")  # every documented key passes the check the validators run
        try:
            t.check(dict(every, not_a_key=1), "t")
        except ConfigError as exc:
            assert "t.not_a_key: unknown key" in str(exc)
        else:
            raise AssertionError(f"{t.header} accepted an undocumented key")
        for k in t.keys:
            if k.required:
                try:
                    t.check({n: 0 for n in every if n != k.name}, "t")
                except ConfigError as exc:
                    assert f"t.{k.name}: missing" in str(exc)
                else:
                    raise AssertionError(f"{t.header}.{k.name} is documented as required but not checked")


def test_every_key_has_a_type_and_a_meaning():
    for t in reference.TABLES:
        assert isinstance(t, Table) and t.meaning and reference.example(t), t.header
        for k in t.keys:
            assert k.kind and len(k.meaning) > 10, (t.header, k.name)
            assert k.required or k.default or t.header == "[study.NAME]" or k.kind == "table" or "overrides" in k.meaning \
                or k.name in ("sigma", "low", "high", "viscosity"), (t.header, k.name, "no default stated")


def test_every_table_of_the_built_in_mission_is_documented_and_every_documented_one_has_an_example():
    heads = {ln.strip() for ln in builtin_text().splitlines() if ln.startswith("[")}
    for h in heads:
        assert any(reference._matches(t, h) for t in reference.TABLES), h


def test_init_writes_a_valid_commented_mission_and_never_overwrites(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "init", "--out", "mine.toml"], capture_output=True,
                       text=True, cwd=tmp_path, env=env)
    assert p.returncode == 0, p.stderr
    text = (tmp_path / "mine.toml").read_text()
    assert tomllib.loads(text) == tomllib.loads(builtin_text())  # the comments change nothing
    for t in reference.TABLES:
        assert f"# {t.header}: " in text, t.header
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "simulate", "--config", "mine.toml", "--scenario",
                        "coast", "--duration", "0.5", "--no-plots", "--quiet", "--out", "o"], capture_output=True,
                       text=True, cwd=tmp_path, env=env)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "init", "--out", "mine.toml"], capture_output=True,
                       text=True, cwd=tmp_path, env=env)
    assert p.returncode == 2 and "exists" in p.stderr and p.stderr.count("\n") == 1
    assert tomllib.loads((tmp_path / "mine.toml").read_text()) == tomllib.loads(builtin_text())


def test_a_misspelt_key_is_refused_with_the_key_it_resembles():
    from sloshgen.codegen import config

    try:
        config.TANK.check({"name": "a", "bob_mass": 1, "suspension": 0, "length": 1, "dampng_ratio": 0.1}, "tank[2]")
    except ConfigError as exc:
        assert str(exc) == "tank[2].dampng_ratio: unknown key (did you mean damping_ratio?)"
    else:
        raise AssertionError("accepted a misspelt key")
