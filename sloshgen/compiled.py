"""Libraries of CasADi functions compiled into the kernel cache: the one generator of the
libraries the engines load as ``casadi.external`` (the optimal-control intervals and collocation
right-hand sides, CVODES' right-hand side with its Jacobian).

A library is a list of *units* ``(stem, functions, opt)``: each unit is one C file ``<stem>.c``
(CasADi's code generator) compiled at one of the C backend's optimisation levels, and the
Makefile (``templates/library.mk.j2``) links them into one shared library. CasADi's ``external``
finds a function's derivatives in it by their names (``jac_<entry>``, ``adj1_<entry>``, ...). The
tree is built by the kernel cache's one build mechanism (:func:`sloshgen.kernels.ensure`) in a
directory named by the hash of its content, so a library is compiled once and verified by content
whenever it is used.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import casadi as ca

from sloshgen.codegen import emit
from sloshgen.codegen.model import Model
from sloshgen.kernels import cache_root, ensure, lookup, preamble, recipe_key, record, tree_hash
from sloshgen.templating import environment

TEMPLATES = Path(__file__).parent / "templates"

Units = list[tuple[str, list[ca.Function], str]]


def render(m: Model, units: Units, library: str, entry: str, what: str) -> dict[str, str]:
    """A compiled library's tree: per unit ``(stem, functions, opt)`` the C file ``<stem>.c`` and
    its header (``opt``: ``OPT_PRIMAL``, ``OPT_DERIVATIVES`` or ``OPT_SECOND``, the C backend's
    optimisation levels), and the Makefile that links them into ``library``; ``entry`` is the
    function the engine loads."""
    files = {}
    with tempfile.TemporaryDirectory(prefix="sloshgen-lib-") as tmp:
        for stem, funs, _ in units:
            cg = ca.CodeGenerator(f"{stem}.c", emit.C_BACKEND.codegen_options())
            for f in funs:
                cg.add(f)
            cg.generate(tmp + os.sep)
            for ext in (".c", ".h"):
                rel = stem + ext
                files[rel] = preamble(m, rel, what) + Path(tmp, rel).read_text(encoding="utf-8")
    be = emit.C_BACKEND
    ctx = {"cflags": be.cflags, "opt_primal": be.opt_primal, "opt_derivatives": be.opt_derivatives,
           "opt_second": be.opt_second, "library": library, "entry": entry,
           "units": [{"stem": stem, "opt": opt} for stem, _, opt in units],
           "objects": " ".join(f"{stem}.o" for stem, _, _ in units)}
    makefile = environment(TEMPLATES).get_template("library.mk.j2").render(ctx)
    files["Makefile"] = preamble(m, "Makefile", what) + makefile
    return dict(sorted(files.items()))


def directory(m: Model, units: Units, library: str, entry: str, what: str, say=None) -> Path:
    """The cache directory of the library :func:`render` writes, compiled if missing or damaged."""
    files = render(m, units, library, entry, what)
    h = tree_hash(files)
    be = emit.C_BACKEND
    h.update(f"{os.environ.get('CC', 'cc')}\0{be.cflags}\0{be.opt_primal}\0{be.opt_derivatives}\0"
             f"{be.opt_second}".encode())
    d = cache_root() / f"{m.name}-{Path(library).stem.removeprefix('libsloshgen_')}-{h.hexdigest()[:16]}"
    ensure(d, files, [library], say=say, what=f"the {m.name} {what}")
    return d


def build(m: Model, units: Units, library: str, entry: str, what: str, say=None) -> ca.Function:
    """``entry`` of the library :func:`render` writes, compiled once and cached by content, loaded
    as a ``casadi.external``."""
    return ca.external(entry, str(directory(m, units, library, entry, what, say) / library))


def recalled(m: Model, recipe: tuple[str, ...], units: Callable[[], Units], library: str, entry: str,
             what: str, say=None) -> ca.Function:
    """:func:`build`, found without building ``units()`` or rendering when the cache's index
    holds the library of ``recipe`` (what the functions are made from: a kind, then the kernel
    entry, the scenario shape, ...) and it still carries its recorded hash."""
    root = cache_root()
    key = f"{recipe[0]}-" + recipe_key(*recipe)
    d = lookup(root, key, [library])
    if d is None:
        d = directory(m, units(), library, entry, what, say)
        record(root, key, d, [library])
    return ca.external(entry, str(d / library))
