"""Writing outputs all or nothing: the one staging mechanism of every command.

A command checks its output paths before it computes anything (:func:`preflight_dir`,
:func:`preflight_file`), writes everything into a staging directory beside the destination
(:class:`Staging`) and publishes it with renames only when every file is complete. A failure, a
full disk or Ctrl-C leaves the destination as it was. Published files and directories get the
modes the user's umask asks for (``mkstemp``/``mkdtemp`` alone would make them private).
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import shutil
import stat
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeGuard

from . import __version__
from .errors import InputError, RunError, check_terminated, os_problem
from .escape import path_component, shown

#: Operating-system refusals that are the environment's, not a bug's: reported in one line.
ENVIRONMENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS,
                                errno.EFBIG, errno.EIO, errno.ENOTDIR, errno.EEXIST})

_UMASK: int | None = None


def finite(obj):
    """``obj`` with every non-finite number (NaN, infinity) replaced by None, numpy scalars and
    arrays made Python numbers and lists: what JSON can hold."""
    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return finite(obj.tolist())
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return finite(float(obj))


def json_text(obj) -> str:
    """``obj`` as indented JSON with a final newline. A non-finite number is written as null (JSON
    has no NaN; the record beside it says why); the result always parses as strict JSON."""
    return json.dumps(finite(obj), indent=1, allow_nan=False) + "\n"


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


#: Where a command writes when no ``--out`` is given: ``runs/<model>-<subject>``.
RUNS = Path("runs")


def run_dir(*parts: str) -> Path:
    """The default output directory of a command, ``runs/<part>-<part>...``, made from names of
    the mission file through :func:`sloshgen.escape.path_component`: one component under
    :data:`RUNS`, whatever the names hold."""
    out = RUNS / path_component("-".join(parts))
    if out.parent != RUNS or out.name in ("", ".", ".."):  # path_component guarantees it; kept as the contract
        raise InputError(f"--out: cannot derive an output directory from {shown('-'.join(parts))}")
    return out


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


def write_atomic_with(path: str | Path, write) -> None:
    """:func:`write_atomic` for a writer that wants a path (``write(tmp)``, a Parquet writer): the
    file complete or absent, umask honoured, no copy of its bytes in memory."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=_parent(path), prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if _environmental(exc):
            raise os_problem(path, exc) from None
        raise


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


#: The file that marks an output directory as one command's (:class:`Owner`).
MARKER = "sloshgen-output.json"

#: The lock file a long-running command holds in its output directory (:class:`DirectoryLock`).
LOCK = ".sloshgen.lock"


@dataclass(frozen=True)
class Owner:
    """Who publishes into an output directory: the ``command``, its ``subject`` (the scenario,
    study or condition, with a Monte Carlo study's seed), a SHA-256 of the validated inputs and
    the settings that shaped the outputs. Written as :data:`MARKER` with the published names."""

    command: str
    subject: str
    inputs: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    vehicle: str = ""  # :func:`vehicle_id`: whose outputs they are

    def record(self, files: list[str]) -> dict[str, Any]:
        rec = {"generator": f"sloshgen {__version__}; do not edit: it marks the directory as this command's",
               "command": self.command, "subject": self.subject, "inputs_sha256": self.inputs,
               "settings": self.settings, "files": files}
        if self.vehicle:
            rec["vehicle"] = self.vehicle
        return rec


def vehicle_id(v) -> str:
    """A vehicle as an output directory's marker names it: its name and a digest of all its
    numbers (not of the file it was read from), so another vehicle of the same name, or the same
    vehicle from another mission, is told apart."""
    from dataclasses import replace

    return f"{v.name} (sha256 {inputs_digest(replace(v, source=''))[:12]})"


def inputs_digest(*parts) -> str:
    """SHA-256 of validated inputs (dataclasses, tables) by their text: the same vehicle and
    scenario give the same digest whatever file they were read from."""
    h = hashlib.sha256()
    for part in parts:
        h.update(repr(part).encode("utf-8") + b"\0")
    return h.hexdigest()


def claim(out: Path, command: str, subject: str, where: str = "--out", vehicle: str = "",
          replace: bool = False) -> dict | None:
    """Refuse (one line, exit 2) to publish into ``out`` unless it is absent, empty, or marked as
    ``command``'s outputs of ``subject`` (of ``vehicle``, when given: another vehicle's or another
    mission's outputs of the same subject are replaced only with ``replace``, ``--replace``): a
    directory of another command, of another scenario or study, or of files sloshgen did not write
    stays untouched. The earlier marker, if any."""
    entries = contents(out)
    if not entries:
        return None
    marker = out / MARKER
    if not marker.is_file():
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise InputError(f"{where}: {out} is not a directory of `sloshgen {command}` (it holds {shown}); "
                         "choose another directory")
    try:
        old = json.loads(marker.read_text(encoding="utf-8"))
        theirs, what = str(old["command"]), str(old["subject"])
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{where}: {marker} cannot be read; choose another directory") from None
    if theirs != command:
        raise InputError(f"{where}: {out} holds the outputs of `sloshgen {theirs}` ({what}); "
                         "choose another directory")
    if what != subject:
        raise InputError(f"{where}: {out} holds the {command} outputs of {what}, not of {subject}; "
                         "choose another directory")
    theirs_v = old.get("vehicle") if isinstance(old, dict) else None
    if vehicle and isinstance(theirs_v, str) and theirs_v != vehicle and not replace:
        raise InputError(f"{where}: {out} holds the {command} outputs of {what} for vehicle {theirs_v}, not "
                         f"{vehicle} (another vehicle, or the mission changed); --replace overwrites them, or "
                         "choose another directory")
    return old


#: Age after which staging whose process cannot be identified (no pid in its name) is stale.
STALE_AFTER_S = 24 * 3600


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (one of another user's counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(parent: Path, prefix: str, shared: bool = False) -> list[Path]:
    """Remove ``parent/<prefix><pid>-*`` staging of processes that died (killed, SIGKILL, a power
    cut): what a run could not clean up itself is cleaned up by the next one. In a ``shared``
    parent (the system's temporary directory) only this user's directories with a pid in their
    name, judged without following links."""
    removed = []
    for p in parent.glob(f"{prefix}*"):
        head = p.name[len(prefix):].split("-")[0]
        pid = int(head) if head.isdigit() else None
        try:
            if shared:
                st = os.lstat(p)
                if pid is None or not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
                    continue
            stale = (not process_alive(pid)) if pid is not None else (
                time.time() - p.stat().st_mtime > STALE_AFTER_S)
        except OSError:
            continue
        if stale and pid != os.getpid():
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def private_tempdir(what: str) -> Path:
    """A new directory of this process only in the system's temporary directory: ``mkdtemp``
    (mode 0700, a fresh name, never an existing path or a symlink another user planted), named
    ``sloshgen-<what>-<pid>-*`` so that the next run removes it if this process is killed before
    it can (only directories of this user, checked without following links)."""
    base = Path(tempfile.gettempdir())
    prefix = f"sloshgen-{what}-"
    remove_stale(base, prefix, shared=True)
    try:
        d = Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-"))
        st = os.lstat(d)
    except OSError as exc:
        raise os_problem(base, exc, "cannot create a temporary directory") from None
    if st.st_uid != os.getuid() or st.st_mode & 0o077:  # what mkdtemp promises, checked
        shutil.rmtree(d, ignore_errors=True)
        raise RunError(f"{d}: not a private directory (owner or mode changed under us); not used")
    return d


def contents(out: Path) -> list[str]:
    """What ``out`` holds besides a run's lock and staging: the names an owner is judged by."""
    if not out.is_dir():
        return []
    return sorted(p.name for p in out.iterdir()
                  if not (p.name == LOCK or (p.name.startswith(".") and ".sloshgen-" in p.name)))


class Staging:
    """``with Staging(out) as stage:`` write into ``stage``; on success its entries replace those
    of ``out`` (created with its parents if need be); on any failure nothing reaches ``out``.

    With an ``owner``, ``out`` is claimed first (:func:`claim`), the marker is published with the
    outputs, and whatever the owner published there before and did not publish now is removed,
    so no stale file of an earlier run stays beside the new ones. The publication holds the
    directory's lock and judges the marker as it is then, so two runs of one command that finish
    together leave one run's outputs, not a mixture.

    ``names`` lists what was published. Environment failures while writing (full disk, no
    permission) become a one-line :class:`RunError` naming ``out``.
    """

    def __init__(self, out: str | Path, owner: Owner | None = None):
        self.out = Path(out)
        self.owner = owner
        self.names: list[str] = []
        self.stage: Path | None = None

    def __enter__(self) -> Path:
        if self.out.exists() and not self.out.is_dir():
            raise InputError(f"--out: {self.out} exists and is not a directory")
        if self.owner is not None:  # refused before anything is written
            claim(self.out, self.owner.command, self.owner.subject)
        parent = _parent(self.out)
        prefix = f".{self.out.name}.sloshgen-"
        try:
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale(parent, prefix)
            self.stage = Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-", dir=parent))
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
        check_terminated()  # nothing is published once SIGTERM arrived
        names = sorted(p.name for p in self.stage.iterdir() if p.name != MARKER)
        # a tree that carries its own marker (a generated tree, byte-stable and checked in) keeps it
        if self.owner is not None and not (self.stage / MARKER).exists():
            (self.stage / MARKER).write_text(json_text(self.owner.record(names)), encoding="utf-8")
        try:
            if not self.out.exists():
                os.replace(self.stage, self.out)
            elif self.owner is None:
                self._replace(names, [])
            else:
                # another run of the same command may have published here while this one computed:
                # under the directory's lock, judge it and its earlier outputs by its marker now
                lock = DirectoryLock(self.out).acquire()
                try:
                    earlier = claim(self.out, self.owner.command, self.owner.subject) or {}
                    self._replace(names, [n for n in earlier.get("files", []) if isinstance(n, str)
                                          and n not in names and "/" not in n and n not in (".", "..", MARKER)])
                finally:
                    lock.release()
        except OSError as exc:
            raise os_problem(self.out, exc) from None
        self.names = names

    def _replace(self, names: list[str], stale: list[str]) -> None:
        """Move the staged entries into ``out``, then remove the owner's ``stale`` earlier outputs."""
        assert self.stage is not None
        for name in sorted(p.name for p in self.stage.iterdir()):
            target = self.out / name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(self.stage / name, target)
        for name in stale:
            target = self.out / name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()


def check_not_in_use(out: Path, where: str = "--out") -> None:
    """Refuse (one line) a directory whose lock another live run holds, creating nothing: what a
    second start must hear first, before any other judgement of the directory's contents."""
    import fcntl

    try:
        fd = os.open(Path(out) / LOCK, os.O_RDONLY)
    except OSError:
        return  # no lock file: nobody holds it
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            raise InputError(f"{where}: {out} is in use by another sloshgen run (pid {holder}); "
                             "wait for it to finish or choose another directory") from None
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


class DirectoryLock:
    """An exclusive lock on an output directory for the whole of a run (``flock``: released by
    the kernel when the process dies, so a killed run never leaves the directory locked). A
    second run into the same directory is refused in one line."""

    def __init__(self, out: Path, where: str = "--out"):
        self.out = Path(out)
        self.where = where
        self.fd: int | None = None
        self.created = False

    def acquire(self) -> DirectoryLock:
        import fcntl

        try:
            self.created = not self.out.exists()
            self.out.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.out / LOCK, os.O_RDWR | os.O_CREAT, file_mode())
        except OSError as exc:
            raise os_problem(self.out, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise InputError(f"{self.where}: {self.out} is in use by another sloshgen run (pid {holder}); "
                             "wait for it to finish or choose another directory") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def release(self) -> None:
        """Unlock; a directory this lock created and nothing else filled is removed again."""
        if self.fd is None:
            return
        try:
            os.unlink(self.out / LOCK)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None
        if self.created:
            try:
                self.out.rmdir()  # only if empty: a refused or failed start leaves nothing
            except OSError:
                pass

    def __del__(self):
        self.release()


def mark(out: Path, owner: Owner, files: list[str]) -> None:
    """Write ``owner``'s :data:`MARKER` into ``out`` for a directory filled in place (Monte Carlo)."""
    write_atomic(out / MARKER, json_text(owner.record(sorted(set(files)))))
