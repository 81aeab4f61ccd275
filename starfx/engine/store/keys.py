"""What a cache entry is stored under: a node's key (its implementation, code, params, inputs'
keys and libraries, and the cache's storage format) and a file's (the SHA-256 of its bytes)."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import stat
from pathlib import Path
from typing import Any

from starfx.engine.store.artifacts import to_json

_FORMAT_VERSION = 5  # the cache's storage format; 5: maps at 9 significant bits (stored_map)


def node_key(
    impl_ident: str,
    code_version: str,
    params: dict[str, Any],
    input_keys: dict,
    libraries: dict[str, str] | None = None,
) -> str:
    """Hash of the implementation, its code, its canonical params, its inputs' keys and the
    versions of the libraries that compute it."""
    document = {
        "format": _FORMAT_VERSION,
        "impl": impl_ident,
        "code": code_version,
        "libraries": libraries or {},
        "params": to_json(params),
        "inputs": input_keys,
    }
    return hashlib.sha256(json.dumps(document, sort_keys=True).encode()).hexdigest()


def file_key(path: Path) -> str:
    """Key of a file: the SHA-256 of its bytes. A FIFO or device put where a file was is an
    OSError, never read (a FIFO would hang, ``/dev/zero`` never end)."""
    digest = hashlib.sha256()
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    with open(descriptor, "rb") as stream:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        os.set_blocking(descriptor, True)
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
