"""Writing outputs all or nothing: the one staging mechanism of every command.

A command checks its output paths before it computes anything (:func:`preflight_dir`,
:func:`preflight_file`), writes everything into a staging directory beside the destination
(:class:`Staging`) and publishes it with renames only when every file is complete. A failure, a
full disk or Ctrl-C leaves the destination as it was. Published files and directories get the
modes the user's umask asks for (``mkstemp``/``mkdtemp`` alone would make them private).
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path
from typing import TypeGuard

from .errors import InputError, os_problem

#: Operating-system refusals that are the environment's, not a bug's: reported in one line.
ENVIRONMENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS,
                                errno.EFBIG, errno.EIO, errno.ENOTDIR, errno.EEXIST})

_UMASK: int | None = None


def umask() -> int:
    """The process umask (read once: ``os.umask`` can only be read by setting it)."""
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return _UMASK


def file_mode() -> int:
    """The mode of a new file under the umask."""
    return 0o666 & ~umask()


def dir_mode() -> int:
    """The mode of a new directory under the umask."""
    return 0o777 & ~umask()


def _parent(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists():
        if p == _parent(p):
            break
        p = _parent(p)
    return p


def _probe(directory: Path, shown: Path) -> None:
    """Create and remove a directory in ``directory``: the only test root and ``chattr`` obey."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".sloshgen-probe-", dir=directory))
    except OSError as exc:
        raise os_problem(shown, exc) from None


def preflight_dir(value: str | Path, field: str) -> Path:
    """Check an output directory before any work: a directory or absent, and creatable there.

    Missing parents are created at publication, not now, so a refused run leaves nothing behind.
    """
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise InputError(f"{field}: {out} exists and is not a directory")
    # the staging directory is made beside ``out``, so that is where writing must work
    base = _nearest_existing(_parent(out))
    if not base.is_dir():
        raise InputError(f"{field}: {base} is not a directory, cannot create {out} in it")
    _probe(base, out)
    if out.is_dir():  # publishing renames into it
        _probe(out, out)
    return out


def preflight_file(value: str | Path, field: str) -> Path:
    """Check an output file path before any work: its directory exists and takes new files."""
    path = Path(value)
    if path.is_dir():
        raise InputError(f"{field}: {path} is a directory, expected a file path")
    parent = _parent(path)
    if not parent.is_dir():
        raise InputError(f"{field}: directory {parent} does not exist")
    _probe(parent, path)
    return path


def _environmental(exc: BaseException | None) -> TypeGuard[OSError]:
    return isinstance(exc, OSError) and exc.errno in ENVIRONMENT_ERRNOS


def _write_temp(path: Path, data: str | bytes) -> Path:
    fd, tmp = tempfile.mkstemp(dir=_parent(path), prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            os.fchmod(fh.fileno(), file_mode())
    except BaseException as exc:
        os.unlink(tmp)
        if _environmental(exc):
            raise os_problem(path, exc) from None
        raise
    return Path(tmp)


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write one file through a temporary file beside it: complete or absent, umask honoured."""
    write_all({Path(path): data})


def write_all(files: dict[Path, str | bytes]) -> None:
    """Write several files so that either all are replaced or none is: every temporary file is
    complete before the first rename."""
    done: list[tuple[Path, Path]] = []
    try:
        for path, data in files.items():
            done.append((_write_temp(Path(path), data), Path(path)))
        for tmp, path in done:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise os_problem(path, exc) from None
    finally:
        for tmp, _ in done:
            if tmp.exists():
                tmp.unlink()


class Staging:
    """``with Staging(out) as stage:`` write into ``stage``; on success its entries replace those
    of ``out`` (created with its parents if need be); on any failure nothing reaches ``out``.

    ``names`` lists what was published. Environment failures while writing (full disk, no
    permission) become a one-line :class:`RunError` naming ``out``.
    """

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.names: list[str] = []
        self.stage: Path | None = None

    def __enter__(self) -> Path:
        if self.out.exists() and not self.out.is_dir():
            raise InputError(f"--out: {self.out} exists and is not a directory")
        parent = _parent(self.out)
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.stage = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.sloshgen-", dir=parent))
        except OSError as exc:
            raise os_problem(self.out, exc) from None
        os.chmod(self.stage, dir_mode())
        return self.stage

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.stage is not None
        try:
            if exc_type is None:
                self._publish()
        finally:
            shutil.rmtree(self.stage, ignore_errors=True)
        if _environmental(exc):
            raise os_problem(self.out, exc) from None

    def _publish(self) -> None:
        assert self.stage is not None
        names = sorted(p.name for p in self.stage.iterdir())
        try:
            if not self.out.exists():
                os.replace(self.stage, self.out)
            else:
                for name in names:
                    target = self.out / name
                    if target.is_dir() and not target.is_symlink():
                        shutil.rmtree(target)
                    os.replace(self.stage / name, target)
        except OSError as exc:
            raise os_problem(self.out, exc) from None
        self.names = names
