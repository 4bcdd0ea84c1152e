"""Hostile mission files: a name or a file name from the user reaches no sink unescaped.

Every sink has its escaping function (:mod:`sloshgen.escape`); each is tested here with the
strings that break it (``*/``, ``--``, ``-->``, quotes, newlines, NUL, ``..``, 10 kB), the C ones
by compiling the result and scanning the object's symbols. Mission names are refused in one
line by the one rule (:func:`sloshgen.validate.name`), default output directories stay under
``runs/``, and ``generate --out`` claims its directory as every other command does.
"""

import json
import shutil
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest
from test_front_door import CONFIG, HAVE_CC, listing, one_line, run

from sloshgen import escape, validate
from sloshgen.errors import InputError
from sloshgen.staging import RUNS, run_dir

HOSTILE = [
    "*/ int evil(void) { return system(\"id\"); } /*",
    "a */ b", "/* nested", "--", "-->", "stage--v2", "x-", '"quoted" \'single\'', "line\nbreak\r\n",
    "nul\x00byte", "..", ".", "../../../../tmp/x", "back\\", "??/ trigraph", "tab\there", "\u00e9t\u00e9 \u2603",
    "\x7f\x1b[31m", "&amp; <tag>", "$(id) `id` ;rm", "-rf", "A" * 10_000,
]


def _cc(tmp_path: Path, source: str, name: str = "t") -> Path:
    c = tmp_path / f"{name}.c"
    c.write_text(source, encoding="utf-8")
    p = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wno-overlength-strings", "-c", str(c),
                        "-o", str(tmp_path / f"{name}.o")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    return tmp_path / f"{name}.o"


def _symbols(obj: Path) -> set[str]:
    out = subprocess.run(["nm", "--defined-only", "-P", str(obj)], capture_output=True, text=True, check=True)
    return {ln.split()[0] for ln in out.stdout.splitlines() if ln.strip()}


# ---------------------------------------------------------------------------------------------
# The escaping functions, one per sink
# ---------------------------------------------------------------------------------------------


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("nm") is None, reason="needs cc and nm")
def test_c_comment_and_string_compile_to_nothing_but_what_was_meant(tmp_path):
    lines = [f"/* {escape.c_comment(s)} */\nstatic const char s{k}[] = {escape.c_string(s)};"
             for k, s in enumerate(HOSTILE)]
    sizes = ", ".join(f"sizeof s{k}" for k in range(len(HOSTILE)))
    datas = ", ".join(f"s{k}" for k in range(len(HOSTILE)))
    src = "\n".join(lines) + f"\nconst unsigned long sizes[] = {{ {sizes} }};\nconst char* data[] = {{ {datas} }};\n"
    obj = _cc(tmp_path, src)
    # nothing but the arrays written here: no function, no variable of the strings' making
    assert _symbols(obj) == {"sizes", "data"} | {f"s{k}" for k in range(len(HOSTILE))}
    # and the strings are the bytes they were: a program prints each one back
    main = src + ("#include <stdio.h>\nint main(void) { unsigned k; for (k = 0; k < sizeof sizes / sizeof *sizes; k++)"
                  " { fwrite(data[k], 1, sizes[k] - 1, stdout); fputc(0xff, stdout); } return 0; }\n")
    (tmp_path / "m.c").write_text(main, encoding="utf-8")
    subprocess.run(["cc", "-std=c99", "-o", str(tmp_path / "m"), str(tmp_path / "m.c")], check=True)
    got = subprocess.run([str(tmp_path / "m")], capture_output=True, check=True).stdout
    assert got.split(b"\xff")[:-1] == [s.encode("utf-8") for s in HOSTILE]


@pytest.mark.parametrize("s", HOSTILE)
def test_c_comment_is_one_printable_line_that_cannot_close(s):
    out = escape.c_comment(s)
    assert "*/" not in out and "/*" not in out
    assert all(0x20 <= ord(c) <= 0x7E for c in out)


@pytest.mark.parametrize("s", HOSTILE)
def test_xml_attribute_and_comment_parse_back(s):
    doc = f'<?xml version="1.0" encoding="UTF-8"?>\n<!-- {escape.xml_comment(s)} -->\n<a d="{escape.xml_attr(s)}" e=\'{escape.xml_attr(s)}\'/>'
    root = ET.fromstring(doc.encode("utf-8"))
    allowed = "".join(c if (c in "\t\n\r" or 0x20 <= ord(c) <= 0xD7FF or 0xE000 <= ord(c) <= 0xFFFD) else "\ufffd"
                      for c in s)
    assert root.get("d") == allowed and root.get("e") == allowed
    assert "--" not in escape.xml_comment(s) and not escape.xml_comment(s).endswith("-")


@pytest.mark.parametrize("s", HOSTILE)
def test_line_comment_stays_one_line(s):
    out = escape.line_comment(s)
    assert "\n" not in out and "\r" not in out and not out.endswith("\\")


@pytest.mark.parametrize("s", HOSTILE + ["", "ok_name-1"])
def test_path_component_is_one_harmless_name(s):
    out = escape.path_component(s)
    assert out not in ("", ".", "..") and "/" not in out and "\x00" not in out
    assert not out.startswith((".", "-")) and len(out.encode()) <= escape.MAX_COMPONENT
    assert (RUNS / out).parent == RUNS


def test_path_component_keeps_names_apart():
    names = HOSTILE + ["A" * 10_001, "a/b", "a%2Fb", "ok", "OK"]
    assert len({escape.path_component(s) for s in names}) == len(set(names))
    assert escape.path_component("burn") == "burn" and escape.path_component("a-b_c") == "a-b_c"


def test_shown_and_message_are_short():
    assert len(escape.shown("A" * 10_000)) < 100
    assert len(escape.message("x" * 250_000)) <= escape.MAX_MESSAGE
    assert "\n" not in escape.message("two\nlines")


@pytest.mark.parametrize("s", [h for h in HOSTILE if h not in ("stage--v2", "x-", "-rf")] + [
    "1st", "a b", "é", "", "name\n", "-x", "a" * 49])
def test_the_name_rule_refuses_hostile_names(s):
    with pytest.raises(InputError, match="not a usable name") as e:
        validate.name(s, "scenario")
    assert len(str(e.value)) < 250


@pytest.mark.parametrize("s", ["burn", "stage-v2", "stage--v2", "x-", "_x", "a" * 48])
def test_the_name_rule_takes_ordinary_names(s):
    assert validate.name(s, "scenario") == s


def test_default_run_directories_stay_under_runs():
    for parts in (("upper_stage", "../../../../tmp/x"), ("m", "a" * 10_000), ("m", ".."), ("..",)):
        out = run_dir(*parts)
        assert out.parent == RUNS and ".." not in out.parts


# ---------------------------------------------------------------------------------------------
# Through the sinks themselves: the engine's driver, the FMU's core and description
# ---------------------------------------------------------------------------------------------


@pytest.mark.skipif(not HAVE_CC or shutil.which("nm") is None, reason="needs cc, make and nm")
def test_a_hostile_scenario_name_in_the_driver_compiles_to_nothing(tmp_path):
    """The name rule bypassed: the driver's comments still hold whatever the name says."""
    from sloshgen import mission
    from sloshgen.dynamics import initial_state, scenario_functions
    from sloshgen.kernels import prepare
    from sloshgen.simulation import engine

    m = mission.load()
    sc = replace(m.scenario("coast"), name=HOSTILE[0] + "\n" + HOSTILE[1])
    k = prepare(m.vehicle)
    fns = scenario_functions(k.model, sc)
    text = engine.render_driver(k.model, sc, fns, initial_state(k.model, sc, fns))
    assert "evil(void)" in text  # the name is there, as the comment's text
    src = tmp_path / "driver.c"
    src.write_text(text, encoding="utf-8")
    # comments stripped, nothing else preprocessed (the engine's headers are not needed)
    p = subprocess.run(["cc", "-fpreprocessed", "-dD", "-E", str(src)], capture_output=True, text=True, check=True)
    # after preprocessing (comments gone) nothing of the name is left in the program
    assert "evil" not in p.stdout and "system" not in p.stdout


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
@pytest.mark.parametrize("fmi", ["2", "3"])
def test_an_fmu_of_names_that_break_xml_comments_validates(tmp_path, fmi):
    """A mission file named ``stage--v2-.toml`` and a scenario ``a--b-``: both reach the model
    description's comments and attributes; FMPy validates the archive."""
    fmpy_validation = pytest.importorskip("fmpy.validation")
    from sloshgen import fmu, mission

    cfg = _renamed(tmp_path, "a--b-", file="stage--v2-.toml")
    m = mission.load(cfg)
    f = fmu.build(m, "a--b-", fmi=fmi)
    f.write(tmp_path / "out")
    path = tmp_path / "out" / f"{f.name}.fmu"
    assert fmpy_validation.validate_fmu(str(path)) == []
    import zipfile

    xml = zipfile.ZipFile(path).read("modelDescription.xml").decode()
    assert "stage- -v2-.toml" in xml and 'scenario a--b-"' in xml


# ---------------------------------------------------------------------------------------------
# Through the command line: refused in one line, nothing written anywhere
# ---------------------------------------------------------------------------------------------


def _toml_key(s: str) -> str:
    return json.dumps(s)  # a TOML basic string is a JSON string for these characters


def _renamed(tmp_path, new: str, table: str = "scenario", old: str = "coast", file="v.toml") -> Path:
    text = CONFIG.replace(f"[{table}.{old}", f"[{table}.{_toml_key(new)}")
    if table == "scenario":
        text = text.replace(f'scenario = "{old}"', f"scenario = {_toml_key(new)}")
    path = tmp_path / file
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("bad", ["../../../../tmp/x", "a */ system(\"id\"); /*", "stage--v2\n", "A" * 10_000,
                                 "nul\x00", "x y", ".."])
@pytest.mark.parametrize("command, table", [("simulate", "scenario"), ("linearize", "condition"),
                                            ("fmu", "scenario")])
def test_hostile_names_are_refused_in_one_line(tmp_path, bad, command, table):
    work = tmp_path / "work"
    work.mkdir()
    cfg = _renamed(tmp_path, bad, table)
    p = run(command, "--config", str(cfg), cwd=work, timeout=120)
    err = one_line(p, 2, f"{table}: ", "not a usable name")
    assert len(err) < 300
    assert listing(work) == []
    assert not Path("/tmp/x").exists() or Path("/tmp/x").stat().st_mtime < cfg.stat().st_mtime


def test_unknown_scenario_option_is_echoed_short(tmp_path):
    p = run("simulate", "--scenario", "B" * 10_000, cwd=tmp_path, timeout=120)
    err = one_line(p, 2, "--scenario: no scenario")
    assert len(err) < 300


def test_a_deeply_dotted_key_gives_a_short_line(tmp_path):
    cfg = tmp_path / "v.toml"
    cfg.write_text(CONFIG + "\n[scenario.coast." + ".".join(["k"] * 20_000) + "]\nx = 1\n", encoding="utf-8")
    p = run("simulate", "--config", str(cfg), cwd=tmp_path, timeout=120)
    err = one_line(p, 2)
    assert len(err) <= len("sloshgen: error: ") + escape.MAX_MESSAGE


# ---------------------------------------------------------------------------------------------
# generate --out: the same ownership rules as every other command
# ---------------------------------------------------------------------------------------------


def test_generate_refuses_a_directory_of_the_users_files(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "README.md").write_text("my notes\n")
    (out / "Makefile").write_text("all:\n\ttrue\n")
    p = run("generate", "--out", str(out), cwd=tmp_path, timeout=300)
    one_line(p, 2, "--out", "is not a directory of `sloshgen generate`")
    assert (out / "README.md").read_text() == "my notes\n" and sorted(x.name for x in out.iterdir()) == [
        "Makefile", "README.md"]


def test_generate_refuses_another_commands_directory_and_takes_its_own(tmp_path):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "sloshgen-output.json").write_text(json.dumps({"command": "simulate", "subject": "scenario burn"}))
    (theirs / "summary.json").write_text("{}")
    one_line(run("generate", "--out", str(theirs), cwd=tmp_path, timeout=300), 2, "holds the outputs of `sloshgen simulate`")
    ours = tmp_path / "ours"
    assert run("generate", "--out", str(ours), cwd=tmp_path, timeout=300).returncode == 0
    (ours / "upper_stage.c").write_text("stale")
    p = run("generate", "--out", str(ours), cwd=tmp_path, timeout=300)  # its own tree: regenerated
    assert p.returncode == 0, p.stderr
    assert (ours / "upper_stage.c").read_text() != "stale"
    marker = json.loads((ours / "sloshgen-output.json").read_text())
    assert marker["command"] == "generate" and "upper_stage.c" in marker["files"]
    p = run("generate", "--out", str(ours), "--pendulums", "3", cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr  # the same model at another N: the same owner


# ---------------------------------------------------------------------------------------------
# Bounded work, and what the cache listing says
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("old, new, field", [
    ("omega = [0.0, 0.0, 0.0]", "omega = [1e6, 0.0, 0.0]", "scenario.burn.initial.omega: |omega| = 1e+06 rad/s"),
    ("[scenario.burn.initial]", "[scenario.burn.initial]\ndeflection_rate_deg = { oxidizer = [1e7] }",
     "scenario.burn.initial.deflection_rate_deg.oxidizer: 1e+07 deg/s"),
])
def test_rates_that_make_a_run_unbounded_are_refused(tmp_path, old, new, field):
    assert old in CONFIG
    cfg = tmp_path / "v.toml"
    cfg.write_text(CONFIG.replace(old, new, 1), encoding="utf-8")
    one_line(run("simulate", "--config", str(cfg), "--out", "o", cwd=tmp_path, timeout=120), 2, field,
             "outside the stated limits")
    assert not (tmp_path / "o").exists()


def test_the_cache_listing_names_fmu_entries(tmp_path):
    from sloshgen import kernels

    for name in ("upper_stage-0123456789abcdef", "upper_stage-fmu-0123456789abcdef",
                 "upper_stage-engine-0123456789abcdef"):
        (tmp_path / name).mkdir()
    kinds = {e.path.name: e.kind for e in kernels.entries(tmp_path)}
    assert kinds == {"upper_stage-0123456789abcdef": "kernels", "upper_stage-fmu-0123456789abcdef": "fmu",
                     "upper_stage-engine-0123456789abcdef": "engine"}


def test_private_temp_directories_of_a_killed_run_are_removed_by_the_next(tmp_path, monkeypatch):
    """What a SIGKILL leaves in $TMPDIR (the C driver's tree, the compiler's temporaries, the
    Monte Carlo worker's library) is removed by the next run: only this user's directories of dead
    processes, never a live one's, never a symlink's target."""
    import os
    import tempfile

    from sloshgen.staging import private_tempdir

    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", None)
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f"sloshgen-build-{dead.pid}-abc"
    stale.mkdir()
    (stale / "ccXYZ.s").write_text("left by a killed gcc")
    alive = tmp_path / f"sloshgen-build-{os.getpid() + 0}-live"  # this process: alive
    alive.mkdir()
    target = tmp_path / "not-ours"
    target.mkdir()
    (target / "keep").write_text("x")
    link = tmp_path / f"sloshgen-build-{dead.pid}-link"
    link.symlink_to(target)
    d = private_tempdir("build")
    assert d.parent == tmp_path and (d.stat().st_mode & 0o777) == 0o700
    assert not stale.exists() and alive.exists() and (target / "keep").exists() and link.is_symlink()


@pytest.mark.skipif(not HAVE_CC or shutil.which("nm") is None, reason="needs cc, make and nm")
def test_names_that_are_legal_but_hostile_to_xml_give_exactly_the_documented_files(tmp_path):
    """A scenario `a--b-` from a file `stage--v2-.toml`: `simulate --c-driver` writes the
    documented outputs into runs/upper_stage-a--b-/ and nothing else anywhere; the published C
    driver tree compiles to the engine's symbols and the driver's own, nothing of the names."""
    work = tmp_path / "work"
    work.mkdir()
    cfg = _renamed(tmp_path, "a--b-", file="stage--v2-.toml")
    p = run("simulate", "--config", str(cfg), "--scenario", "a--b-", "--c-driver", "--no-plots", "--quiet",
            "--duration", "0.5", cwd=work, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    out = work / "runs" / "upper_stage-a--b-"
    assert sorted(x.name for x in work.iterdir()) == ["runs"] and [x.name for x in (work / "runs").iterdir()] == [
        out.name]
    assert sorted(x.name for x in out.iterdir()) == sorted(["c_driver", "sloshgen-output.json", "summary.json",
                                                            "trajectory.csv", "trajectory.npz", "trajectory_c.csv"])
    # the same scenario under an ordinary name from an ordinary file: the same symbols, bit for bit
    plain = _renamed(tmp_path, "plain", file="plain.toml")
    p = run("simulate", "--config", str(plain), "--scenario", "plain", "--c-driver", "--no-plots", "--quiet",
            "--duration", "0.5", "--out", "plain", cwd=tmp_path, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]

    def symbols_of(tree):
        build = tmp_path / f"build-{tree.parent.name}-{tree.name}"
        shutil.copytree(tree / "c_driver", build)
        subprocess.run(["make", "-s"], cwd=build, check=True, capture_output=True, timeout=600)
        return {o.name: _symbols(o) for o in build.glob("*.o")}

    hostile, ordinary = symbols_of(out), symbols_of(tmp_path / "plain")
    assert hostile and hostile == ordinary


@pytest.mark.parametrize("old, new, words", [
    ("exhaust_velocity = ", None, "an Isp in seconds? (321 s x g0 = 3148 m/s)"),
    ("omega = [0.0, 0.0, 0.0]", "omega = [0.0, 5.0, 0.0]", "omega is in rad/s (deg/s given?)"),
])
def test_a_number_in_the_wrong_unit_gives_a_warning_and_the_run_goes_on(tmp_path, old, new, words):
    import re

    if new is None:  # the burn's exhaust velocity typed as an Isp
        text = re.sub(r"exhaust_velocity = [0-9.e+]+", "exhaust_velocity = 321.0", CONFIG, count=1)
    else:
        assert old in CONFIG
        text = CONFIG.replace(old, new, 1)
    cfg = tmp_path / "v.toml"
    cfg.write_text(text, encoding="utf-8")
    p = run("simulate", "--config", str(cfg), "--duration", "0.2", "--no-plots", "--out", "o", cwd=tmp_path,
            timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    warned = [ln for ln in p.stderr.splitlines() if ln.startswith("warning: ")]
    assert len(warned) == 1 and words in warned[0], p.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert len(summary["warnings"]) == 1 and words in summary["warnings"][0]


def test_the_built_in_mission_gives_no_warning():
    from sloshgen import mission

    m = mission.load()
    assert all(not sc.warnings for sc in m.scenarios.values())
