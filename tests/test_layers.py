"""Layers only look down: derivation <- codegen <- mission <- engines <- CLI, all on the base
modules; inside the engines, sub-layers (the kernel cache and RK4 step <- dynamics <- simulation
<- optimal control, Monte Carlo, linear models <- the optimize command <- benchmarks). Read from
the import statements of every module (including imports inside functions). No module imports
another module's private name, and no import cycle exists between modules."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BASE = {"sloshgen", "sloshgen.errors", "sloshgen.limits", "sloshgen.validate", "sloshgen.staging", "sloshgen.escape",
        "sloshgen.templating", "sloshgen.plotting"}
# layer -> the layers it may import (besides the base and itself); the engines' sub-layers follow
# the layer table of docs/architecture.md
LAYERS = {
    "derivation": set(),
    "codegen": {"derivation"},
    "mission": {"derivation", "codegen"},
    "build": {"derivation", "codegen", "mission"},
    "dynamics": {"derivation", "codegen", "mission", "build"},
    "simulation": {"derivation", "codegen", "mission", "build", "dynamics"},
    "ocp": {"derivation", "codegen", "mission", "build", "dynamics", "simulation"},
    "montecarlo": {"derivation", "codegen", "mission", "build", "dynamics", "simulation"},
    # the closed loop of a linear model (sloshgen/loop.py), which linearize attaches
    "loop": {"derivation", "codegen", "mission", "build", "dynamics", "simulation"},
    "linearize": {"derivation", "codegen", "mission", "build", "dynamics", "simulation", "loop"},
    "fmu": {"derivation", "codegen", "mission", "build", "dynamics", "simulation"},
    "optimize": {"derivation", "codegen", "mission", "build", "dynamics", "simulation", "ocp", "montecarlo"},
    # piecewise-programmed guidance: a simulation that re-plans an optimal programme at instants
    "guidance": {"derivation", "codegen", "mission", "build", "dynamics", "simulation", "ocp"},
    "bench": {"derivation", "codegen", "mission", "build", "dynamics", "simulation", "montecarlo"},
    "cli": {"derivation", "codegen", "mission", "build", "dynamics", "simulation", "ocp", "montecarlo",
            "linearize", "loop", "fmu", "optimize", "guidance", "bench"},
}
BUILD = {"sloshgen.kernels", "sloshgen.compiled", "sloshgen.rk4"}
PACKAGES = ("derivation", "codegen", "mission", "dynamics", "simulation", "ocp", "montecarlo", "fmu", "bench")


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
    if module in BUILD:
        return "build"
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in PACKAGES:
        return parts[1]
    if len(parts) == 2 and parts[1] in LAYERS:
        return parts[1]
    return "unknown"


def imports(path: Path, module: str) -> set[tuple[str, str]]:
    """(module, imported name or "") for every import of sloshgen code in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {(a.name, "") for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out |= {(target, a.name) for a in node.names}
    return {(m, n) for m, n in out if m == "sloshgen" or m.startswith("sloshgen.")}


def known(name: str, modules: set[str]) -> str | None:
    """The module or package that an imported name refers to (names of functions map to theirs)."""
    while name and name not in modules:
        name = name.rsplit(".", 1)[0] if "." in name else ""
    return name or None


def library():
    files = [p for d in ("derivation", "codegen", "sloshgen") for p in (ROOT / d).rglob("*.py")]
    modules = {module_name(p) for p in files}
    return files, modules


def edges(files, modules):
    """(importer, imported module, the name imported from it or "") over the whole library."""
    for p in files:
        me = module_name(p)
        for target, name in imports(p, me):
            full = f"{target}.{name}" if name else target
            mod = known(full, modules)  # `from . import fill` names the module sloshgen.mission.fill
            if mod is None or mod == me:
                continue
            yield me, mod, (name if mod == target else "")


def test_every_import_looks_down():
    files, modules = library()
    bad = []
    for me, target, _ in edges(files, modules):
        mine, theirs = layer_of(me), layer_of(target)
        allowed = {"base"} if mine == "base" else LAYERS.get(mine, set()) | {mine, "base"}
        if mine == "unknown" or theirs not in allowed:
            bad.append(f"{me} ({mine}) imports {target} ({theirs})")
    assert not bad, "\n".join(sorted(set(bad)))


def test_no_private_name_crosses_a_module():
    files, modules = library()
    bad = sorted({f"{me} imports {target}.{name}" for me, target, name in edges(files, modules)
                  if name.startswith("_") and name != "__version__"})
    assert not bad, "\n".join(bad)


def cycles_of(graph: dict[str, set[str]]) -> list[str]:
    """Every cycle a depth-first search of ``graph`` closes, as "a -> b -> a"."""
    state: dict[str, int] = {}
    cycles = []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(" -> ".join(stack[stack.index(n):] + [n]))
            elif n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return cycles


def test_no_import_cycle():
    """Between modules (a package's __init__ re-exporting its modules is not a cycle: they do not
    import it back)."""
    files, modules = library()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for me, target, _ in edges(files, modules):
        graph[me].add(target)
    cycles = cycles_of(graph)
    assert not cycles, "\n".join(cycles)


def test_the_checks_can_fail():
    assert layer_of("sloshgen.simulation.engine") == "simulation" and layer_of("sloshgen.codegen.emit") == "codegen"
    assert "ocp" not in LAYERS["simulation"] and "montecarlo" not in LAYERS["ocp"]
    assert layer_of("sloshgen.newthing") == "unknown"  # a new top-level module must be placed
    assert cycles_of({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a -> b -> c -> a"]
    assert cycles_of({"a": {"b"}, "b": set()}) == []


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
        patterns = data.get(pkg, [])
        for f in d.rglob("*"):
            if f.suffix not in (".j2", ".toml"):
                continue
            owner = f.parent  # a data file belongs to the nearest package above it
            while owner != d and not (owner / "__init__.py").exists():
                owner = owner.parent
            if owner == d:
                rel = f.relative_to(d).as_posix()
                assert any(Path(rel).match(pat) for pat in patterns), (pkg, rel)
