"""Every file starfx writes appears whole under its final name, or not at all.

A file is written under a hidden temporary name beside its target and renamed into place; a
folder (a cache entry being staged) is made under such a name and renamed as a whole. The
temporary name says who writes it: ``.NAME.WRITER.RANDOM[SUFFIX]``, WRITER being
``w-HOST-pPID`` with HOST this machine's and pid namespace's id (``writer_host``). A writer
killed mid-write leaves its temporary behind; ``remove_orphans`` deletes those of writers that
are gone. It judges only writers of its own host: a process of another machine or container
sharing the folder (a dask cluster on shared storage) may be alive with any pid, so its
temporaries are left alone until ``FOREIGN_ORPHAN_AGE_S`` after their last change.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

from starfx.errors import OutputError

UMASK = os.umask(0)
os.umask(UMASK)
HOST_ID_VARIABLE = "STARFX_HOST_ID"  # overrides writer_host (tests, unusual setups)
FOREIGN_ORPHAN_AGE_S = 24 * 3600.0
_NAME_BYTES = 96  # of the target's name in a temporary's, leaving room for writer and suffix
_WRITER = re.compile(r"\.w-(?P<host>[A-Za-z0-9_-]+)-p(?P<pid>\d+)\.")


@cache
def writer_host() -> str:
    """This process's host: the machine's name and its pid namespace, so two containers on
    one machine differ. ``$STARFX_HOST_ID`` overrides it."""
    explicit = os.environ.get(HOST_ID_VARIABLE)
    if explicit:
        return re.sub(r"[^A-Za-z0-9_]", "_", explicit)
    try:
        namespace = os.readlink("/proc/self/ns/pid")
    except OSError:
        namespace = ""
    return re.sub(r"[^A-Za-z0-9_]", "_", f"{socket.gethostname()}_{namespace}")


def temporary_prefix(name: str) -> str:
    """Prefix of a temporary being written for ``name``: hidden, and naming its writer. Of a
    long name only its start: a file name has at most 255 bytes."""
    short = name.encode()[:_NAME_BYTES].decode(errors="ignore")
    return f".{short}.w-{writer_host()}-p{os.getpid()}."


def write_with(path: Path, write: Callable[[Path], object], suffix: str = ".tmp") -> None:
    """Call ``write`` on a temporary path beside ``path`` (ending in ``suffix``: some writers
    choose the format by it), then rename it to ``path``; on any failure remove it. A file
    system's refusal (full, read-only, no permission) is an OutputError naming ``path``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        prefix = temporary_prefix(path.name)
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=suffix)
        os.close(fd)
    except OSError as error:
        raise OutputError(cannot_write(path, error)) from error
    temporary = Path(name)
    try:
        write(temporary)
        temporary.chmod(0o666 & ~UMASK)  # mkstemp makes owner-only files
        os.replace(temporary, path)
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise OutputError(cannot_write(path, error)) from error
        raise


def cannot_write(path: Path, error: OSError) -> str:
    """One line: which file could not be written, and the system's reason."""
    if error.strerror:
        return f"{path}: cannot write ({error.strerror})"
    message = str(error).splitlines()[0] if str(error) else type(error).__name__
    return message if message.startswith(str(path)) else f"{path}: cannot write ({message})"


def write_text(path: Path, text: str) -> None:
    write_with(path, lambda temporary: temporary.write_text(text, encoding="utf-8"))


def write_json(path: Path, document: Any) -> None:
    write_text(path, json.dumps(document, indent=1) + "\n")


def temporary_folder(parent: Path, name: str) -> Path:
    """A new folder in ``parent`` named as a temporary of ``name`` (to fill, then rename)."""
    parent.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=temporary_prefix(name), dir=parent))
    folder.chmod(0o777 & ~UMASK)  # mkdtemp makes it owner-only
    return folder


def remove_orphans(folder: Path) -> list[Path]:
    """Delete the temporaries in ``folder`` whose writers are gone: of this host, when their
    process no longer runs; of another host, when untouched for ``FOREIGN_ORPHAN_AGE_S``."""
    removed = []
    for path in folder.glob(".*.w-*-p*.*") if folder.is_dir() else ():
        writer = _WRITER.search(path.name)
        if writer is None or not _orphaned(writer["host"], int(writer["pid"]), path):
            continue
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _orphaned(host: str, pid: int, path: Path) -> bool:
    if host == writer_host():
        return not _running(pid)
    try:
        return time.time() - path.stat().st_mtime > FOREIGN_ORPHAN_AGE_S
    except OSError:
        return False


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
