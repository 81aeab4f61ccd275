"""Content-addressed cache of node outputs; an entry appears whole or not at all.

Layout: ``ROOT/entries/KEY[:2]/KEY/`` holds the artifact files and ``entry.json``. An entry is
staged in ``ROOT/staging/`` (artifacts first, ``entry.json`` last) and moved into place by one
directory rename, so a reader sees either nothing or the complete entry. An entry is used only if
its ``entry.json`` parses and every artifact it lists is present with its recorded size.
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
from typing import Any

from starfx.engine.artifacts import read_artifact, to_json, write_artifact
from starfx.engine.imageio import UMASK

ENTRY_FILE = "entry.json"
_FORMAT_VERSION = 1


def default_cache_root(explicit: str | Path | None) -> Path:
    """``--cache DIR``, else ``$STARFX_CACHE``, else ``./.starfx-cache``."""
    chosen = explicit or os.environ.get("STARFX_CACHE") or ".starfx-cache"
    return Path(chosen).expanduser().resolve()


def node_key(impl_ident: str, code_version: str, params: dict[str, Any], input_keys: dict) -> str:
    """Hash of the implementation, its code, its canonical params and its inputs' keys."""
    document = {
        "format": _FORMAT_VERSION,
        "impl": impl_ident,
        "code": code_version,
        "params": to_json(params),
        "inputs": input_keys,
    }
    return hashlib.sha256(json.dumps(document, sort_keys=True).encode()).hexdigest()


def file_key(path: Path) -> str:
    """Key of a pair image: the hash of its bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class Entry:
    key: str
    directory: Path
    record: dict[str, Any]

    @property
    def artifact_paths(self) -> dict[str, str]:
        return {
            name: str(self.directory / a["file"]) for name, a in self.record["artifacts"].items()
        }

    def load(self, name: str) -> Any:
        artifact = self.record["artifacts"][name]
        return read_artifact(self.directory / artifact["file"], artifact["kind"])


class Cache:
    def __init__(self, root: Path):
        self.root = Path(root)

    def _entry_dir(self, key: str) -> Path:
        return self.root / "entries" / key[:2] / key

    def get(self, key: str) -> Entry | None:
        directory = self._entry_dir(key)
        try:
            record = json.loads((directory / ENTRY_FILE).read_text())
            for artifact in record["artifacts"].values():
                if (directory / artifact["file"]).stat().st_size != artifact["bytes"]:
                    return None
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return Entry(key, directory, record)

    def put(self, key: str, outputs: dict[str, Any], kinds: dict[str, str], meta: dict) -> Entry:
        """Store ``outputs`` (artifact name -> value) atomically; return the entry."""
        staging_root = self.root / "staging"
        staging_root.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f"{key[:16]}.", dir=staging_root))
        try:
            artifacts = {}
            for name, kind in kinds.items():
                path = write_artifact(staging, name, kind, outputs[name])
                artifacts[name] = {"file": path.name, "kind": kind, "bytes": path.stat().st_size}
            record = {"key": key, "created": time.time(), **to_json(meta), "artifacts": artifacts}
            (staging / ENTRY_FILE).write_text(json.dumps(record, indent=1, sort_keys=True))
            staging.chmod(0o777 & ~UMASK)  # mkdtemp makes it owner-only
            final = self._entry_dir(key)
            final.parent.mkdir(parents=True, exist_ok=True)
            if final.exists() and self.get(key) is None:
                # A damaged entry is moved out of the way, never used or merged into.
                os.rename(final, tempfile.mkdtemp(prefix="damaged.", dir=staging_root))
            try:
                os.rename(staging, final)
            except OSError:
                # Another process stored the same key first: equal keys, equal entries; keep theirs.
                if self.get(key) is None:
                    raise
        finally:
            for leftover in (staging, *staging_root.glob("damaged.*")):
                shutil.rmtree(leftover, ignore_errors=True)
        return Entry(key, final, record)
