"""The mission file's reference, rendered from the validators' own table definitions
(:class:`sloshgen.validate.Table`): ``docs/mission.md`` and the commented template ``sloshgen
init`` writes. The validators check every table against the same definitions, so a key is
accepted exactly when it is documented.

A mission file is one TOML file: the vehicle's tables (:data:`sloshgen.codegen.config.TABLES`)
and what happens to it (scenarios, studies, dispersions, conditions).
"""

from __future__ import annotations

import re
from dataclasses import fields

from sloshgen.codegen import config
from sloshgen.validate import NAME_RULE, Key, Table

from . import builtin_text, conditions, dispersions, scenario, studies, tanks

#: Every table of a mission file, in the order the reference lists them.
TABLES: tuple[Table, ...] = (*config.TABLES, tanks.GEOMETRY_TANK, *scenario.TABLES, studies.STUDY_TABLE,
                             dispersions.MONTECARLO, dispersions.DISPERSION, dispersions.GROUP, conditions.CONDITION)

def _study_default(k: Key) -> str:
    """A study key's default: each built-in study's value (a study table overrides its study)."""
    names = {f.name for f in fields(studies.Study)}
    if k.name == "dispersion":
        return f"{len(studies.SLEW_ROBUST.dispersions)} dispersions (slew_robust): {k.default}"
    if k.name not in names:
        return k.default
    vals = {n: getattr(st, k.name) for n, st in studies.STUDIES.items()}
    if k.name in studies.ROBUST_ONLY:
        return f"{vals['slew_robust']:g} (slew_robust)"
    def text(v) -> str:
        if isinstance(v, tuple):
            return "[" + ", ".join(format(a, "g") for a in v) + "]"
        return v if isinstance(v, str) else format(v, "g")
    shown = ", ".join(f"{text(v)} ({n})" for n, v in vals.items() if v is not None)
    return shown or k.default


def _default(t: Table, k: Key) -> str:
    if k.required:
        return "required"
    return _study_default(k) if t is studies.STUDY_TABLE else (k.default or "-")


def _cell(text: str) -> str:
    return text.replace("|", "\\|") or "-"


def _sections(text: str) -> dict[str, str]:
    """The built-in mission's text of each table header (from the header to the next one)."""
    out: dict[str, str] = {}
    lines = text.splitlines()
    heads = [i for i, ln in enumerate(lines) if ln.startswith("[")]
    for a, b in zip(heads, heads[1:] + [len(lines)]):
        body = [ln for ln in lines[a:b] if ln.strip() and not ln.startswith("#")]
        out.setdefault(lines[a].strip(), "\n".join(body) + "\n")
    return out


def _matches(t: Table, header: str) -> bool:
    """Whether a TOML header line is an instance of ``t`` (NAME and TANK stand for any name)."""
    pat = re.escape(t.header).replace("NAME", "[A-Za-z0-9_]+").replace("TANK", "[A-Za-z0-9_]+")
    return re.fullmatch(pat, header) is not None


def example(t: Table) -> str:
    """A small example of table ``t``: its first instance in the built-in mission, else its own."""
    for header, body in _sections(builtin_text()).items():
        if _matches(t, header):
            return body
    return t.example


def markdown() -> str:
    """``docs/mission.md``: every table and key, with its type, unit, default, limits and meaning."""
    out = ["# The mission file", "",
           "One TOML file describes a vehicle and what happens to it: the vehicle's tables (`[model]`, "
           "`[gravity]`, `[body]`, `[[tank]]`, `[codegen]`) and the mission's (`[scenario.*]`, `[study.*]`, "
           "`[montecarlo]`, `[condition.*]`). Every command takes it as `--config FILE.toml` and checks all of it "
           "before computing; a key that is not listed here is refused, naming it. `sloshgen init` writes the "
           "built-in mission as a commented template to start from. Units are SI; vectors are lists of 3 "
           "numbers in body axes unless stated; `NAME` and `TANK` stand for a name of yours and a tank's name.",
           "", f"**Names.** Every name the file gives (a scenario, condition, study, model or tank) follows one "
           f"rule: {NAME_RULE}. Model and tank names are also C identifiers (no hyphen, not a C keyword, not "
           "starting with casadi). A name is refused in one line where the file is read; a name that "
           "passes still reaches generated C, XML, output directories and messages only through the escaping "
           "function of each (`sloshgen/escape.py`). The default output directory of a command, "
           "`runs/<model>-<name>`, is one directory under `runs/`.",
           "", "Generated from the validators' own definitions (`sloshgen/mission/reference.py`): do not edit.", ""]
    for t in TABLES:
        out += [f"## `{t.header}`", "", t.meaning[0].upper() + t.meaning[1:] + ".", "",
                "| key | type | unit | default | limits | meaning |", "| --- | --- | --- | --- | --- | --- |"]
        for k in t.keys:
            out.append(f"| `{k.name}` | {_cell(k.kind)} | {_cell(k.unit)} | {_cell(_default(t, k))} | "
                       f"{_cell(k.limits)} | {_cell(k.meaning)} |")
        ex = example(t)
        if ex:
            out += ["", "```toml", ex.rstrip("\n"), "```"]
        out.append("")
    return "\n".join(out)


def _comment(t: Table) -> list[str]:
    lines = [f"# {t.header}: {t.meaning}"]
    for k in t.keys:
        unit = f" [{k.unit}]" if k.unit else ""
        lines.append(f"#   {k.name} ({k.kind}{unit}; {_default(t, k)}): {k.meaning}"
                     + (f"; {k.limits}" if k.limits else ""))
    return lines


def template() -> str:
    """The built-in mission (vehicle and mission tables) with each table's keys commented above it:
    what ``sloshgen init`` writes, a valid mission file to edit."""
    out = ["# A sloshgen mission file: edit it, then run any command with --config THIS.toml.",
           "# Every table and key is documented in docs/mission.md; each table's keys are listed above it",
           "# as: key (type [unit]; default): meaning; limits.", ""]
    done: set[str] = set()
    for ln in builtin_text().splitlines():
        if ln.startswith("["):
            t = next((t for t in TABLES if _matches(t, ln.strip())), None)
            if t is not None and t.header not in done:
                done.add(t.header)
                out += _comment(t)
        out.append(ln)
    missing = [t for t in TABLES if t.header not in done]
    if missing:
        out += ["", "# Tables the built-in mission does not use, with an example each (uncomment to use):"]
        for t in missing:
            out += [""] + _comment(t) + [f"# {ln}" for ln in example(t).splitlines()]
    return "\n".join(out) + "\n"
