"""Content-addressed cache of node outputs; an entry appears whole or not at all, and is used
only while its files are what was written.

Layout: ``ROOT/entries/KEY[:2]/KEY/`` holds the artifact files and ``entry.json``. An entry is
staged in ``ROOT/staging/`` (artifacts first, ``entry.json`` last) and moved into place by one
directory rename, so a reader sees either nothing or the complete entry. ``entry.json`` records
each artifact's size and SHA-256: ``get`` checks the sizes, every ``Entry.load`` checks the
checksum and raises ``DamagedEntry`` on a mismatch (``starfx.engine.store.entries``), so a
damaged file is recomputed, never used. ``ROOT/locks/KEY.lock`` serialises the computing of one
key across processes; ``ROOT/files/`` remembers the photos' and results' SHA-256 by their
stamps (``starfx.engine.store.filekeys``). An entry directory's modification time is its last
use (``get`` touches it), for ``prune``.

``prune`` removes an entry only while holding its key's lock, and never one used in the last
``IN_USE_SECONDS``: ``get`` checks and touches an entry under the same lock (shared), so an
entry a run has just found is not removed under it, and one removed before stays a miss.

The cache never follows a link below its root: a link (or a stray file) where a folder of
``entries/`` or ``staging/`` belongs is not an entry; ``verify --discard`` removes the link
itself, never what it points to, and ``put`` replaces it with a folder of its own.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import stat
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from starfx.engine.store.artifacts import to_json, write_artifact
from starfx.engine.store.atomic import cannot_write, remove_orphans, temporary_folder
from starfx.engine.store.entries import ENTRY_FILE, Entry, read_record, real_folder
from starfx.engine.store.filekeys import FOLDER as FILE_KEYS
from starfx.engine.store.filekeys import forget_changed_files
from starfx.engine.store.keys import file_key
from starfx.errors import ConfigError, OutputError

# A run reads an entry within one pair's work of finding it (seconds; minutes for the largest
# photos on a busy host): ``prune`` leaves entries used this recently.
IN_USE_SECONDS = 300.0
# (cache root, key) of the locks this process holds: its own ``get`` must not wait for them.
_HELD: set[tuple[str, str]] = set()


def default_cache_root(explicit: str | Path | None) -> Path:
    """``--cache DIR``, else ``$STARFX_CACHE``, else the user's cache folder's ``starfx``:
    ``$XDG_CACHE_HOME/starfx``, else ``~/.cache/starfx`` (on macOS ``~/Library/Caches/starfx``),
    wherever the command runs."""
    chosen = explicit or os.environ.get("STARFX_CACHE") or user_cache_folder() / "starfx"
    root = Path(chosen).expanduser().resolve()
    if root.exists() and not root.is_dir():
        given = "--cache" if explicit else "$STARFX_CACHE" if os.environ.get("STARFX_CACHE") else ""
        raise ConfigError(f"{root}: {given or 'the cache'} names a file, not a folder")
    return root


def user_cache_folder() -> Path:
    """Where the user's programs keep their caches: ``$XDG_CACHE_HOME`` (an absolute path, as
    the XDG spec asks), else ``~/Library/Caches`` on macOS, ``~/.cache`` elsewhere."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):
        return Path(xdg)
    return Path.home() / ("Library/Caches" if sys.platform == "darwin" else ".cache")


def _own_folder(path: Path) -> Path:
    """``path`` as a folder of the cache's own: a link or stray file there is removed (never
    what a link points to) and a folder made."""
    if os.path.lexists(path) and not real_folder(path):
        path.unlink()
    path.mkdir(parents=True, exist_ok=True)
    return path


class Cache:
    def __init__(self, root: Path):
        self.root = Path(root)

    @staticmethod
    def holding(artifact_path: str | Path) -> Cache:
        """The cache whose entry holds the artifact file at ``artifact_path``."""
        return Cache(Path(artifact_path).parents[3])  # ROOT/entries/KEY[:2]/KEY/FILE

    def _entry_dir(self, key: str) -> Path:
        return self.root / "entries" / key[:2] / key

    def _inside(self, directory: Path) -> bool:
        """Whether the folders from the root down to ``directory``'s are the cache's own (no
        link among them)."""
        return all(real_folder(folder) for folder in (self.root / "entries", directory.parent))

    def get(self, key: str) -> Entry | None:
        """The entry if it is complete (every file present at its recorded size), else None."""
        directory = self._entry_dir(key)
        if not (self._inside(directory) and real_folder(directory)):
            return None
        with self._shared(key):
            record = read_record(directory)
            if record is None:
                return None
            try:
                for artifact in record["artifacts"].values():
                    status = os.lstat(directory / artifact["file"])
                    if not stat.S_ISREG(status.st_mode) or status.st_size != artifact["bytes"]:
                        return None
            except OSError:
                return None
            with suppress(OSError):  # a read-only cache is still read
                os.utime(directory)  # last used, for prune
        return Entry(key, directory, record)

    @contextmanager
    def _shared(self, key: str) -> Iterator[None]:
        """The key's lock, shared, when it can be had at once: ``prune`` cannot remove the
        entry meanwhile. Without it (a read-only cache, the key being computed or removed)
        the entry is read as it is: a file gone later is a ``DamagedEntry``, recomputed."""
        if (str(self.root), key) in _HELD:
            yield
            return
        try:
            handle = open(_own_folder(self.root / "locks") / f"{key}.lock", "a")  # noqa: SIM115 (closed below)
        except OSError:
            yield
            return
        with handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                yield
                return
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def unwritable(self) -> str | None:
        """Why nothing can be stored in the cache (a read-only disk, no permission, a file in
        its path), or None when entries can be."""
        try:
            temporary_folder(_own_folder(self.root / "staging"), "write-check").rmdir()
        except OSError as error:
            return error.strerror or type(error).__name__
        return None

    @contextmanager
    def lock(self, key: str) -> Iterator[None]:
        """Hold the key's lock: one process computes an entry while the others wait for it.
        A cache that cannot be written has no lock to hold, and gets no entry from this
        process: the result it rebuilds from cached inputs is only written to OUT."""
        locks = self.root / "locks"
        try:
            handle = open(_own_folder(locks) / f"{key}.lock", "a")  # noqa: SIM115 (closed by the with below)
        except OSError:
            if self.unwritable() is None:
                raise
            yield
            return
        with handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            _HELD.add((str(self.root), key))
            try:
                yield
            finally:
                _HELD.discard((str(self.root), key))
                fcntl.flock(handle, fcntl.LOCK_UN)

    def put(self, key: str, outputs: dict[str, Any], kinds: dict[str, str], meta: dict) -> Entry:
        """Store ``outputs`` (artifact name -> value) atomically; return the entry. A cache
        that cannot be written is an OutputError naming it."""
        try:
            return self._put(key, outputs, kinds, meta)
        except OSError as error:
            raise OutputError(cannot_write(self.root, error)) from error

    def _put(self, key: str, outputs: dict[str, Any], kinds: dict[str, str], meta: dict) -> Entry:
        staging = temporary_folder(_own_folder(self.root / "staging"), key[:16])
        try:
            artifacts = {}
            for name, kind in kinds.items():
                path = write_artifact(staging, name, kind, outputs[name])
                artifacts[name] = {
                    "file": path.name,
                    "kind": kind,
                    "bytes": path.stat().st_size,
                    "sha256": file_key(path),
                }
            record = {"key": key, "created": time.time(), **to_json(meta), "artifacts": artifacts}
            (staging / ENTRY_FILE).write_text(json.dumps(record, indent=1, sort_keys=True))
            final = self._entry_dir(key)
            _own_folder(_own_folder(self.root / "entries") / key[:2])
            if os.path.lexists(final) and self.get(key) is None:
                # An incomplete entry is moved out of the way, never merged into.
                self.discard(key)
            try:
                os.rename(staging, final)
            except OSError:
                # Another process stored the same key first: equal keys, equal entries; keep theirs.
                if self.get(key) is None:
                    raise
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return Entry(key, final, record)

    def discard(self, key: str) -> None:
        """Remove an entry: renamed away first, so no reader sees it half deleted."""
        directory = self._entry_dir(key)
        if self._inside(directory):
            self.remove(directory)

    def remove(self, path: Path) -> None:
        """Remove what is at ``path`` in the cache: a folder renamed away first, a link or a
        stray file unlinked (never what a link points to)."""
        if not real_folder(path):
            with suppress(FileNotFoundError):
                path.unlink()
            return
        doomed = temporary_folder(_own_folder(self.root / "staging"), "discarded")
        with suppress(FileNotFoundError):
            os.rename(path, doomed / path.name)
        shutil.rmtree(doomed, ignore_errors=True)

    def _listing(self) -> tuple[list[Path], list[tuple[Path, str]]]:
        """The entry folders under ``ROOT/entries``, and what is there that is none (a link,
        a file, a folder that cannot be listed) with why; no link is followed."""
        entries = self.root / "entries"
        folders: list[Path] = []
        strays: list[tuple[Path, str]] = []
        if not real_folder(entries):
            if os.path.lexists(entries):
                strays.append((entries, _not_a_folder(entries)))
            return folders, strays
        for shard in _children(entries, strays):
            if not real_folder(shard):
                strays.append((shard, _not_a_folder(shard)))
                continue
            for directory in _children(shard, strays):
                if real_folder(directory):
                    folders.append(directory)
                else:
                    strays.append((directory, _not_a_folder(directory)))
        return folders, strays

    def entries(self) -> Iterator[Entry]:
        """Every entry whose record can be read and has the shape starfx writes, damaged
        files or not."""
        for directory in self._listing()[0]:
            record = read_record(directory)
            if record is not None:
                yield Entry(directory.name, directory, record)

    def broken_entries(self) -> list[tuple[Path, str]]:
        """What in ``entries/`` is no usable entry, with why: a folder without a readable
        record of the right shape (emptied or edited by hand, or by a faulty disk), a link, a
        stray file, a folder that cannot be listed."""
        folders, strays = self._listing()
        broken = [
            (directory, "no readable entry.json")
            for directory in folders
            if read_record(directory) is None
        ]
        return sorted(broken + strays)

    def prune(
        self,
        max_bytes: int | None = None,
        max_age_seconds: float | None = None,
        dry_run: bool = False,
    ) -> Pruned:
        """Remove the entries unused for more than ``max_age_seconds``, then the least
        recently used until the rest take at most ``max_bytes``; also the staging folders of
        writers that died and the recorded keys of files gone or changed (``filekeys``). An
        entry used in the last ``IN_USE_SECONDS``, or whose key is locked (being computed,
        read or removed), is kept. ``dry_run``: remove nothing, say what would go."""
        if not dry_run and real_folder(self.root / "staging"):
            remove_orphans(self.root / "staging")
        if not dry_run and real_folder(self.root / FILE_KEYS):
            forget_changed_files(self.root)
        now = time.time()
        by_last_use = sorted(
            ((entry.last_used, entry) for entry in self.entries()), key=lambda pair: pair[0]
        )
        total = sum(entry.size_bytes for _, entry in by_last_use)
        removed: list[Entry] = []
        in_use: list[Entry] = []
        for used, entry in by_last_use:
            too_old = max_age_seconds is not None and now - used > max_age_seconds
            if not (too_old or (max_bytes is not None and total > max_bytes)):
                break  # the rest were used later: none is older, and the size is met
            if now - used < IN_USE_SECONDS or not (dry_run or self._remove_unused(entry, now)):
                in_use.append(entry)
                continue
            removed.append(entry)
            total -= entry.size_bytes
        return Pruned(removed, in_use, total, len(by_last_use) - len(removed))

    def _remove_unused(self, entry: Entry, now: float) -> bool:
        """Remove ``entry`` under its key's lock, unless the lock is held or the entry was
        used in the last ``IN_USE_SECONDS``; whether it was removed. A cache that cannot be
        written is an OutputError naming it."""
        try:
            handle = open(_own_folder(self.root / "locks") / f"{entry.key}.lock", "a")  # noqa: SIM115 (closed below)
        except OSError as error:
            raise OutputError(cannot_write(self.root, error)) from error
        with handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return False
            try:
                if now - entry.last_used < IN_USE_SECONDS:  # found by a run since it was listed
                    return False
                self.remove(entry.directory)
            except OSError as error:
                raise OutputError(cannot_write(self.root, error)) from error
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)
        return True


@dataclass(frozen=True)
class Pruned:
    """What ``prune`` removed (or would), what it kept because a run may be using it, and the
    bytes and entries left."""

    removed: list[Entry]
    in_use: list[Entry]
    left_bytes: int
    left_entries: int

    @property
    def freed_bytes(self) -> int:
        return sum(entry.size_bytes for entry in self.removed)


def _children(folder: Path, strays: list[tuple[Path, str]]) -> list[Path]:
    """A cache folder's entries, sorted; none, noted in ``strays``, when it cannot be listed."""
    try:
        return sorted(folder.iterdir())
    except OSError as error:
        strays.append((folder, f"cannot be listed ({error.strerror})"))
        return []


def _not_a_folder(path: Path) -> str:
    if path.is_symlink():
        return "a link, not an entry folder (never followed)"
    return "not an entry folder"
