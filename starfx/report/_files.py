"""Atomic writes of the report's own files: a temporary file beside the target, then a rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from starfx.engine.imageio import UMASK


def write_text_atomic(path: Path, text: str) -> None:
    _replace_with(path, lambda temporary: temporary.write_text(text, encoding="utf-8"))


def _replace_with(path: Path, write: Callable[[Path], object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    temporary = Path(name)
    try:
        write(temporary)
        temporary.chmod(0o666 & ~UMASK)  # mkstemp makes owner-only files
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
