"""A cache entry: the artifact files of one node's outputs and ``entry.json``, their record
(each artifact's file, kind, size and SHA-256). An artifact is loaded only while its file
matches the recorded checksum; a record is read only when it has the shape ``Cache.put``
writes, and never through a link."""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from starfx.engine.imaging.userfiles import read_user_bytes
from starfx.engine.store.artifacts import read_artifact
from starfx.engine.store.keys import file_key
from starfx.errors import StarfxError

ENTRY_FILE = "entry.json"


class DamagedEntry(Exception):
    """A cache entry's file no longer matches the checksum recorded when it was written."""

    def __init__(self, key: str, file_name: str):
        super().__init__(f"cache entry {key[:12]}: {file_name} is damaged")
        self.key = key
        self.file_name = file_name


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

    @property
    def last_used(self) -> float:
        """When it was last used: its folder's modification time (0 once it is gone)."""
        try:
            return self.directory.stat().st_mtime
        except OSError:
            return 0.0

    @property
    def size_bytes(self) -> int:
        return sum(a["bytes"] for a in self.record["artifacts"].values())

    def load(self, name: str) -> Any:
        """The artifact's value, after checking its file against the recorded checksum."""
        artifact = self.record["artifacts"][name]
        path = self.directory / artifact["file"]
        try:
            intact = file_key(path) == artifact.get("sha256")
        except OSError:
            intact = False
        if not intact:
            raise DamagedEntry(self.key, artifact["file"])
        return read_artifact(path, artifact["kind"])

    def problems(self) -> list[str]:
        """Every artifact file that is missing or does not match its checksum."""
        found = []
        for artifact in self.record["artifacts"].values():
            path = self.directory / artifact["file"]
            if not _regular_file(path):
                found.append(f"{artifact['file']} is missing (or not a file of its own)")
            elif "sha256" not in artifact:
                found.append(f"{artifact['file']} has no checksum (an older starfx wrote it)")
            else:
                try:
                    intact = file_key(path) == artifact["sha256"]
                except OSError as error:
                    found.append(f"{artifact['file']} cannot be read ({error.strerror})")
                    continue
                if not intact:
                    found.append(f"{artifact['file']} does not match its checksum")
        return found


def read_record(directory: Path) -> dict[str, Any] | None:
    """The entry's ``entry.json`` when it is what ``put`` writes, else None: valid JSON of
    another shape is as good as none."""
    if not real_folder(directory):
        return None
    try:
        record = json.loads(read_user_bytes(directory / ENTRY_FILE, "entry", follow_links=False))
    except (OSError, ValueError, RecursionError, StarfxError):
        return None
    artifacts = record.get("artifacts") if isinstance(record, dict) else None
    if not isinstance(artifacts, dict):
        return None
    for artifact in artifacts.values():
        if not (
            isinstance(artifact, dict)
            and isinstance(artifact.get("file"), str)
            and Path(artifact["file"]).name == artifact["file"] not in ("", ".", "..")
            and isinstance(artifact.get("bytes"), int)
            and isinstance(artifact.get("kind"), str)
        ):
            return None
    return record


def real_folder(path: Path) -> bool:
    """A folder itself, not a link to one."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except OSError:
        return False


def _regular_file(path: Path) -> bool:
    """A file itself, not a link, a FIFO or a device."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False
