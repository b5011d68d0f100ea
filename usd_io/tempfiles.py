"""Temporaries beside an output, named after their owner so that leftovers can be removed.

Every write goes to a temporary beside OUTPUT (``.warpquat-tmp-HOST-PID-XXXXXXXX``) that is
renamed into place, so that OUTPUT is never half-written. A run that is killed (SIGKILL,
power loss) leaves its temporary behind; the next write into the same folder removes the
temporaries of this host whose process is no longer alive. A live run's temporaries, this
host's or another's (a farm writing to shared storage), are never touched.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path

PREFIX = ".warpquat-tmp-"
#: the unnamed temporaries of warpquat 0.1.0 (``.warpquat-XXXXXXXX``): their owner is
#: unknown, so they are removed only once this old
LEGACY_AGE_S = 24 * 3600
_LEGACY = re.compile(r"^\.warpquat-[a-z0-9_]{8}(\.[a-z]+)?$")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9.]", "_", socket.gethostname()) or "host"


def _owner_prefix() -> str:
    return f"{PREFIX}{_host()}-{os.getpid()}-"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def is_stale(name: str, *, now: float | None = None, mtime: float | None = None) -> bool:
    """Whether the entry `name` is a temporary whose owner on this host is dead (or, for
    warpquat 0.1.0's unnamed ones, older than LEGACY_AGE_S)."""
    if name.startswith(PREFIX):
        parts = name[len(PREFIX):].split("-")
        if len(parts) < 3 or parts[0] != _host() or not parts[1].isdigit():
            return False
        return not _alive(int(parts[1]))
    if _LEGACY.match(name) and mtime is not None:
        return (now or time.time()) - mtime > LEGACY_AGE_S
    return False


def sweep_stale(folder) -> list[Path]:
    """Remove the stale temporaries in `folder`; returns what was removed."""
    folder = Path(folder) if str(folder) else Path(".")
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        if not entry.name.startswith(".warpquat-"):
            continue
        try:
            mtime = entry.stat(follow_symlinks=False).st_mtime
        except OSError:
            continue
        if not is_stale(entry.name, now=now, mtime=mtime):
            continue
        path = Path(entry.path)
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
        except OSError:
            pass  # another run removed it first, or it is not ours to remove
    return removed


#: folders this process has swept: once each, so that a batch of N files into one folder
#: scans it N times, not N^2 entries (a run killed later is swept by the next process)
_swept: set[str] = set()


def _sweep_once(folder: Path) -> None:
    key = os.path.realpath(folder)
    if key not in _swept:
        _swept.add(key)
        sweep_stale(folder)


def make_temp_dir(folder) -> Path:
    """A new temporary folder in `folder` (after removing stale ones there, once a process)."""
    folder = Path(folder) if str(folder) else Path(".")
    _sweep_once(folder)
    return Path(tempfile.mkdtemp(prefix=_owner_prefix(), dir=folder))


@contextlib.contextmanager
def atomic_file(path):
    """A temporary file beside `path` to write, renamed onto `path` when the block ends
    without an error, removed whatever happens."""
    path = Path(path)
    tmp = make_temp_file(path.parent, suffix=path.suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def make_temp_file(folder, suffix: str = "") -> Path:
    """A new empty temporary file in `folder` (after removing stale ones there, once a process)."""
    folder = Path(folder) if str(folder) else Path(".")
    _sweep_once(folder)
    fd, name = tempfile.mkstemp(prefix=_owner_prefix(), suffix=suffix, dir=folder)
    os.close(fd)
    return Path(name)


def missing_folders(folder: Path) -> list[Path]:
    """`folder` and those of its parents that do not exist yet, deepest first."""
    missing = []
    for path in (folder, *folder.parents):
        if path.exists():
            break
        missing.append(path)
    return missing


def remove_if_empty(folders: list[Path]) -> None:
    """Remove the folders a command made (deepest first) that are still empty: a batch that
    wrote nothing leaves nothing behind."""
    for path in folders:
        try:
            path.rmdir()
        except OSError:  # not empty (outputs, or a file someone else put there) or gone
            return
