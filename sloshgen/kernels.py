"""Compiled kernels for a vehicle, built once and cached by the content of the generated C.

Simulation and optimisation run the compiled C (``casadi.external``), not the symbolic
expressions. The tree is the one ``sloshgen generate`` writes, built with its Makefile (the one C
build recipe, :func:`codegen.emit.compile_tree`) into ``<cache>/<name>-<hash>/``. The hash covers
the generated C without its preamble (so the same vehicle saved under two file names shares one
build), the compiler and its flags, so a changed model can never pick up a stale library. The
cache root is ``$SLOSHGEN_CACHE`` or ``~/.cache/sloshgen``.

The cache trusts nothing it did not verify: ``manifest.json`` records the SHA-256 of every
library built, and a library whose content no longer matches (a truncated copy, a full disk
during an earlier build) is rebuilt before it is loaded. Builds run in ``.build-<pid>-*`` staging
directories; one left by a killed process is removed by the next run.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from sloshgen.codegen import emit
from sloshgen.codegen.config import Vehicle
from sloshgen.codegen.model import Model, build
from sloshgen.errors import BuildError, RunError, os_problem
from sloshgen.staging import write_atomic

MANIFEST = "manifest.json"
STALE_AFTER_S = 24 * 3600  # staging of a process that cannot be identified


def cache_root() -> Path:
    """The cache directory, created if need be; an unusable one is a one-line :class:`RunError`."""
    env = os.environ.get("SLOSHGEN_CACHE")
    root = Path(env) if env else Path.home() / ".cache" / "sloshgen"
    what = "SLOSHGEN_CACHE" if env else "kernel cache"
    if root.exists() and not root.is_dir():
        raise RunError(f"{what}: {root} is not a directory")
    try:
        root.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=".probe-", dir=root))
    except OSError as exc:
        raise RunError(f"{what}: {root}: not writable: {exc.strerror or type(exc).__name__}") from None
    return root


@dataclass
class Kernels:
    model: Model
    directory: Path
    primal: Path  # shared library with the primal kernels (-O2)
    full: Path | None  # with the derivative kernels too (for CVODES, IPOPT)

    def external(self, what: str, derivatives: bool = False) -> ca.Function:
        lib = self.full if derivatives else self.primal
        if lib is None:
            raise BuildError("derivative kernels were not compiled")
        return ca.external(f"{self.model.name}_{what}", str(lib))


def content_key(v: Vehicle, files: dict[str, str]) -> str:
    """SHA-256 of what determines the libraries: the generated files without the preamble that
    names the configuration file, the compiler and the flags."""
    h = hashlib.sha256()
    for rel, text in files.items():
        pre = emit.preamble(v, rel)
        body = text[len(pre):] if text.startswith(pre) else text
        h.update(rel.encode() + b"\0" + body.encode() + b"\0")
    be = emit.C_BACKEND
    cc = os.environ.get("CC", "cc")
    h.update(f"{cc}\0{shutil.which(cc)}\0{be.cflags}\0{be.opt_primal}\0{be.opt_derivatives}".encode())
    return h.hexdigest()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _manifest(d: Path) -> dict[str, str]:
    try:
        data = json.loads((d / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _verified(d: Path, lib: str) -> bool:
    want = _manifest(d).get(lib)
    path = d / lib
    return bool(want) and path.is_file() and _sha256(path) == want


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(root: Path) -> list[Path]:
    """Remove build staging left by processes that died (their pid is in the name)."""
    removed = []
    for p in root.glob(".build-*"):
        parts = p.name.split("-")
        pid = int(parts[1]) if len(parts) > 2 and parts[1].isdigit() else None
        try:
            stale = (not _alive(pid)) if pid is not None else (
                time.time() - p.stat().st_mtime > STALE_AFTER_S)
        except OSError:
            continue
        if stale and pid != os.getpid():
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def prepare(v: Vehicle, derivatives: bool = False, say=None) -> Kernels:
    """Generate, compile (if not cached and verified) and return the kernels of vehicle ``v``."""
    m = build(v)
    files = emit.render_files(m)
    root = cache_root()
    d = root / f"{v.name}-{content_key(v, files)[:16]}"
    primal, full = f"lib{v.name}_primal.so", f"lib{v.name}.so"
    ok = ensure(d, files, [primal, full] if derivatives else [primal], (full,), say,
                f"the {v.name} kernels")
    return Kernels(model=m, directory=d, primal=d / primal, full=d / full if ok[full] else None)


def ensure(d: Path, files: dict[str, str], need: list[str], also: tuple[str, ...] | list[str] = (), say=None,
           what: str = "", objects: tuple[Path, ...] = ()) -> dict[str, bool]:
    """Make the libraries ``need`` of the tree ``files`` present and verified in cache directory
    ``d`` (built with the tree's Makefile when missing or damaged); whether each of ``need`` and
    ``also`` (checked, not built) is there. The one cache of every C build sloshgen runs.

    ``objects``: objects already compiled from sources of the tree with the same flags (the
    kernel's, for the engine), copied in after the sources so that make does not compile them
    again."""
    root = d.parent
    clean_stale(root)
    ok = {lib: _verified(d, lib) for lib in [*need, *also]}  # each library hashed once
    missing = [lib for lib in need if not ok[lib]]
    if missing:
        if say:
            damaged = [lib for lib in missing if (d / lib).exists()]
            say(f"compiling {what} (cached in {d})" + (
                f"; {', '.join(damaged)} failed verification, rebuilding" if damaged else ""))
        _build(d, root, files, missing, objects)
        ok.update({lib: _verified(d, lib) for lib in missing})
        bad = [lib for lib in missing if not ok[lib]]
        if bad:
            raise BuildError(f"kernel cache: {d / bad[0]} does not match the library just built "
                             "(another process writing the same cache?)")
    return ok


def _build(d: Path, root: Path, files: dict[str, str], libs: list[str],
           objects: tuple[Path, ...] = ()) -> None:
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".build-{os.getpid()}-", dir=root))
    except OSError as exc:
        raise os_problem(root, exc) from None
    try:
        if d.is_dir():  # keep the objects built before, add what is missing
            shutil.copytree(d, stage, dirs_exist_ok=True)
            for lib in libs:
                (stage / lib).unlink(missing_ok=True)
        else:
            emit.stage_files(files, stage)
            for obj in objects:
                if obj.is_file():
                    shutil.copyfile(obj, stage / obj.name)  # newer than its source: not rebuilt
        emit.compile_tree(stage, targets=tuple(libs), strict=False)
        sums = {**_manifest(stage), **{lib: _sha256(stage / lib) for lib in libs}}
        (stage / MANIFEST).write_text(json.dumps(sums, indent=1, sort_keys=True) + "\n")
        if not d.exists():
            try:
                os.replace(stage, d)
                return
            except OSError:  # another process finished first: merge into theirs
                pass
        for lib in libs:
            os.replace(stage / lib, d / lib)
        write_atomic(d / MANIFEST, json.dumps({**_manifest(d), **{lib: sums[lib] for lib in libs}},
                                              indent=1, sort_keys=True) + "\n")
    except OSError as exc:
        raise os_problem(root, exc, "cannot build the kernels") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
