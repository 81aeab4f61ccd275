"""The one reader of the files a user hands starfx (pipelines, overrides, ``pairs.csv``,
manifests, labels) and of the cache's records.

A file is read only when it is a regular file of at most ``MAX_USER_FILE_BYTES``: a link to
``/dev/zero`` would be read until memory runs out, a FIFO would hang the run, a device may act
on being opened, so none is opened, and a file growing while it is read is cut off at the limit.
A document nested deeper than ``MAX_NESTING_DEPTH`` is refused too (Python's parsers and the
code walking the document recurse). Each refusal is one ``ConfigError`` line naming the file,
the problem and the limit.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

from starfx.errors import ConfigError

MAX_USER_FILE_BYTES = 16 << 20  # 16 MiB: a pipeline is a few KB, a pairs.csv of 100k pairs 5 MB
MAX_NESTING_DEPTH = 32  # a pipeline's deepest param is nested 7 levels
_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _refused(path: Path, what: str, mode: int) -> ConfigError:
    return ConfigError(f"{path}: {_kind(mode)}, not a regular file: refused as the {what}")


def read_user_bytes(
    path: Path, what: str, max_bytes: int = MAX_USER_FILE_BYTES, follow_links: bool = True
) -> bytes:
    """The bytes of ``path``, ``what`` it is named in errors; a ConfigError when it is no
    regular file or holds more than ``max_bytes``. A missing or unreadable file raises its
    OSError; with ``follow_links`` False a link is one (``ELOOP``)."""
    status = os.stat(path) if follow_links else os.lstat(path)
    if stat.S_ISLNK(status.st_mode):
        raise OSError(40, "a link, not followed", str(path))
    if not stat.S_ISREG(status.st_mode):
        raise _refused(path, what, status.st_mode)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    if not follow_links:
        flags |= getattr(os, "O_NOFOLLOW", 0)
    descriptor = os.open(path, flags)  # non-blocking: a FIFO swapped in meanwhile cannot hang it
    try:
        opened = os.fstat(descriptor)
        if not stat.S_ISREG(opened.st_mode):
            raise _refused(path, what, opened.st_mode)
        os.set_blocking(descriptor, True)
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(descriptor, min(1 << 20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    finally:
        os.close(descriptor)
    if size > max_bytes:
        raise ConfigError(
            f"{path}: larger than {_megabytes(max_bytes)}, the most starfx reads of a file it is"
            f" given: refused as the {what}"
        )
    return b"".join(chunks)


def read_user_text(path: Path, what: str, max_bytes: int = MAX_USER_FILE_BYTES) -> str:
    """``read_user_bytes`` as UTF-8 text; a ConfigError naming the file when it is not."""
    data = read_user_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{path}: the {what} is not UTF-8 text (byte {error.start}: {data[error.start]:#04x})"
        ) from None


def nesting_problem(document: Any, limit: int = MAX_NESTING_DEPTH) -> str | None:
    """A line saying ``document`` (of dicts and lists) is nested deeper than ``limit``, or
    None; walked without recursion."""
    todo = [(document, 1)]
    while todo:
        value, depth = todo.pop()
        if isinstance(value, dict):
            children = list(value.values())
        elif isinstance(value, (list, tuple)):
            children = list(value)
        else:
            continue
        if depth > limit:
            return f"nested deeper than {limit} levels, the most starfx reads"
        todo.extend((child, depth + 1) for child in children)
    return None


def _megabytes(size: int) -> str:
    return f"{size / (1 << 20):g} MiB"
