"""Layers only look down: derivation <- codegen <- mission <- engines <- CLI, all on the base
modules. Read from the import statements of every module (including imports inside functions)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BASE = {"sloshgen", "sloshgen.errors", "sloshgen.limits", "sloshgen.validate", "sloshgen.staging",
        "sloshgen.templating"}
LAYERS = {  # layer -> the layers it may import (besides the base and itself)
    "derivation": set(),
    "codegen": {"derivation"},
    "mission": {"derivation", "codegen"},
    "engines": {"derivation", "codegen", "mission"},
    "cli": {"derivation", "codegen", "mission", "engines"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] in ("derivation", "codegen"):
        parts = ["sloshgen", *parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(module: str) -> str:
    if module in BASE:
        return "base"
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in ("derivation", "codegen", "mission"):
        return parts[1]
    if module == "sloshgen.cli":
        return "cli"
    return "engines"


def imports(path: Path, module: str) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.add(target)
            out |= {f"{target}.{a.name}" for a in node.names}  # `from . import fill`
    return {m for m in out if m == "sloshgen" or m.startswith("sloshgen.")}


def known(name: str, modules: set[str]) -> str | None:
    """The module or package that an imported name refers to (names of functions map to theirs)."""
    while name and name not in modules:
        name = name.rsplit(".", 1)[0] if "." in name else ""
    return name or None


def test_every_import_looks_down():
    files = [p for d in ("derivation", "codegen", "sloshgen") for p in (ROOT / d).rglob("*.py")]
    modules = {module_name(p) for p in files}
    bad = []
    for p in files:
        me = module_name(p)
        mine = layer_of(me)
        allowed = LAYERS.get(mine, set()) | {mine, "base"}
        if mine == "base":
            allowed = {"base"}
        for imp in imports(p, me):
            target = known(imp, modules)
            if target is None or target == me:
                continue
            if layer_of(target) not in allowed:
                bad.append(f"{me} ({mine}) imports {target} ({layer_of(target)})")
    assert not bad, "\n".join(sorted(set(bad)))


def test_the_check_can_fail():
    assert layer_of("sloshgen.simulate") == "engines" and layer_of("sloshgen.codegen.emit") == "codegen"
    assert "engines" not in LAYERS["codegen"] | {"codegen", "base"}


def test_the_wheel_lists_every_package_and_its_data():
    """An installed wheel has what the checkout has: every package of the tree and its
    templates and TOML files (an editable install would hide a missing one)."""
    from sloshgen.codegen.config import tomllib  # tomli before Python 3.11

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = {"sloshgen": ROOT / "sloshgen", **{k: ROOT / v for k, v in cfg["package-dir"].items()}}
    listed = set(cfg["packages"])
    found = set()
    for name, d in dirs.items():
        for init in d.rglob("__init__.py"):
            rel = init.parent.relative_to(d).parts
            pkg = ".".join((name, *rel))
            if not any(pkg.startswith(other + ".") or pkg == other for other in dirs if other != name
                       and other.startswith(name + ".")):
                found.add(pkg)
    assert found <= listed, found - listed
    data = cfg["package-data"]
    for pkg in listed:
        d = dirs.get(pkg) or ROOT.joinpath(*pkg.split("."))
        needed = {p.relative_to(d).as_posix() for p in d.rglob("*") if p.suffix in (".j2", ".toml")
                  and not any(q.name == "__init__.py" for q in p.parent.glob("__init__.py")
                              if p.parent != d)}
        patterns = data.get(pkg, [])
        for f in needed:
            assert any(Path(f).match(pat) for pat in patterns), (pkg, f)
