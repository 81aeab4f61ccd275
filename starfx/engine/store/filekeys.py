"""The keys of a run's photos and results, remembered in the cache by each file's stamp: a rerun
over an unchanged shoot hashes no photo again (a shoot of 6 pairs of 24 MP JPEGs: 78 MB,
about 0.1 s of a fully cached run's 0.5).

``CACHE/files/NAME.json`` holds one file's absolute path, its stamp when it was hashed (size,
inode, modification and change times: ``file_stamp``) and its SHA-256. A record is kept only
for a file whose stamp had settled when it was hashed, and unchanged by the hashing: a file
written again within its file system's time resolution could keep its stamp with other bytes,
so a file that fresh is hashed again each time until it settles. Stamps in whole seconds may
come from a file system that keeps no finer (2 s on FAT): they settle in ``SETTLED_NS``.
Stamps with fractions of a second settle in ``SETTLED_FINE_NS``, many ticks of any clock that
keeps them (10 ms on exFAT, a few on ext4): a rerun right after a run need not hash its results.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from contextlib import suppress
from pathlib import Path

from starfx.engine.store.atomic import write_json
from starfx.engine.store.keys import file_key
from starfx.errors import OutputError

FOLDER = "files"  # under the cache's root
SETTLED_NS = 2_000_000_000  # whole-second stamps
SETTLED_FINE_NS = 100_000_000  # stamps with fractions of a second


def file_stamp(path: Path) -> tuple[int, ...]:
    """What changes whenever a file is written or replaced: its size, inode, modification and
    change times (the change time no one can set back)."""
    status = os.stat(path)
    return (status.st_size, status.st_ino, status.st_mtime_ns, status.st_ctime_ns)


def remembered_file_key(cache_root: Path, path: Path) -> str:
    """``file_key(path)``, from the record under ``cache_root`` while the file's stamp is the
    one recorded; hashed (and recorded, ``record_file_key``) otherwise. An unreadable file is
    an OSError, as for ``file_key``."""
    absolute = str(Path(path).absolute())
    stamp = file_stamp(path)
    record = _read_record(_record_path(cache_root, absolute))
    if record.get("path") == absolute and record.get("stamp") == list(stamp):
        return str(record["sha256"])
    key = file_key(path)
    record_file_key(cache_root, path, stamp, key)
    return key


def written_file_key(cache_root: Path, path: Path) -> str:
    """``file_key`` of a file this run has just put in place (its result, renamed there whole),
    recorded at once: no one else was writing it, so it need not settle first."""
    stamp = file_stamp(path)
    key = file_key(path)
    _record(cache_root, path, stamp, key)
    return key


def record_file_key(cache_root: Path, path: Path, stamp: tuple[int, ...], key: str) -> None:
    """Record ``key``, hashed from ``path`` when it had ``stamp``, if the file still has it and
    had settled then; only into a cache that exists (a dry run creates none), and never an
    error (a read-only cache records nothing)."""
    whole_seconds = stamp[2] % 1_000_000_000 == 0
    settled = time.time_ns() - max(stamp[2], stamp[3]) > (
        SETTLED_NS if whole_seconds else SETTLED_FINE_NS
    )
    if settled:
        _record(cache_root, path, stamp, key)


def _record(cache_root: Path, path: Path, stamp: tuple[int, ...], key: str) -> None:
    if not cache_root.is_dir():
        return
    absolute = str(Path(path).absolute())
    with suppress(OSError, OutputError):
        if file_stamp(path) == stamp:
            record = {"path": absolute, "stamp": list(stamp), "sha256": key}
            write_json(_record_path(cache_root, absolute), record)


def forget_changed_files(cache_root: Path) -> int:
    """Remove the records of files gone or changed since they were hashed; how many."""
    removed = 0
    folder = cache_root / FOLDER
    for record_path in folder.glob("*.json") if folder.is_dir() else ():
        record = _read_record(record_path)
        try:
            current = list(file_stamp(Path(record["path"]))) == record["stamp"]
        except (OSError, KeyError, TypeError, ValueError):
            current = False
        if not current:
            with suppress(OSError):
                record_path.unlink()
                removed += 1
    return removed


def _record_path(cache_root: Path, absolute: str) -> Path:
    name = hashlib.sha256(os.fsencode(absolute)).hexdigest()[:40]
    return cache_root / FOLDER / f"{name}.json"


def _read_record(record_path: Path) -> dict:
    try:
        record = json.loads(record_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) and isinstance(record.get("sha256"), str) else {}
