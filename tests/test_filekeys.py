"""A run remembers its photos' keys by their stamps (starfx.engine.store.filekeys)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from starfx.engine.store import filekeys
from starfx.engine.store.cache import Cache
from starfx.engine.store.filekeys import FOLDER, remembered_file_key
from starfx.engine.store.keys import file_key


@pytest.fixture
def later(monkeypatch):
    """Hashing happens a minute after the files were written: they have settled."""
    now = time.time_ns()
    monkeypatch.setattr(filekeys.time, "time_ns", lambda: now + 60_000_000_000)


def _written(path: Path, content: bytes) -> Path:
    path.write_bytes(content)
    return path


def _records(cache_root: Path) -> list[Path]:
    return sorted((cache_root / FOLDER).glob("*.json"))


def test_a_settled_file_is_hashed_once_while_its_stamp_holds(tmp_path: Path, later):
    cache_root = tmp_path / "cache"
    cache_root.mkdir()
    photo = _written(tmp_path / "photo.jpg", b"pixels")
    assert remembered_file_key(cache_root, photo) == file_key(photo)
    (record,) = _records(cache_root)
    # The record's key, not the file's bytes, answers while the stamp is the same.
    document = json.loads(record.read_text())
    record.write_text(json.dumps({**document, "sha256": "f" * 64}))
    assert remembered_file_key(cache_root, photo) == "f" * 64
    _written(photo, b"other pixels")  # its size, its times: another stamp
    assert remembered_file_key(cache_root, photo) == file_key(photo)


def test_a_file_written_just_now_is_not_recorded(tmp_path: Path):
    cache_root = tmp_path / "cache"
    cache_root.mkdir()
    fresh = _written(tmp_path / "fresh.jpg", b"pixels")
    os.utime(fresh, ns=(1_000_000_000, 1_000_000_000))  # dated back: its change time is now
    assert remembered_file_key(cache_root, fresh) == file_key(fresh)
    assert _records(cache_root) == [], "written within the tick, it could change unseen"


@pytest.mark.parametrize("fraction_ns", [0, 250_000_000])
def test_a_stamp_with_fractions_of_a_second_settles_in_a_tenth(
    tmp_path: Path, monkeypatch, fraction_ns
):
    """Stamps in whole seconds may come from FAT (2 s): they wait; finer ones are kept soon."""
    cache_root = tmp_path / "cache"
    cache_root.mkdir()
    photo = _written(tmp_path / "photo.jpg", b"pixels")
    written_ns = 1_700_000_000_000_000_000 + fraction_ns
    os.utime(photo, ns=(written_ns, written_ns))
    changed_ns = os.stat(photo).st_ctime_ns
    for after_ns, recorded in ((50_000_000, False), (500_000_000, fraction_ns > 0)):
        monkeypatch.setattr(
            filekeys.time, "time_ns", lambda after_ns=after_ns: changed_ns + after_ns
        )
        assert remembered_file_key(cache_root, photo) == file_key(photo)
        assert bool(_records(cache_root)) == recorded, (fraction_ns, after_ns)
    monkeypatch.setattr(filekeys.time, "time_ns", lambda: changed_ns + 2_500_000_000)
    remembered_file_key(cache_root, photo)
    assert len(_records(cache_root)) == 1, "settled after 2 s either way"


def test_a_result_the_run_wrote_is_recorded_at_once(tmp_path: Path):
    cache_root = tmp_path / "cache"
    cache_root.mkdir()
    result = _written(tmp_path / "result.jpg", b"stars")
    assert filekeys.written_file_key(cache_root, result) == file_key(result)
    (record,) = _records(cache_root)
    record.write_text(json.dumps({**json.loads(record.read_text()), "sha256": "e" * 64}))
    assert remembered_file_key(cache_root, result) == "e" * 64, "a rerun reads the record"


def test_no_cache_is_made_to_record_a_key(tmp_path: Path, later):
    absent = tmp_path / "no-cache"
    photo = _written(tmp_path / "photo.jpg", b"pixels")
    assert remembered_file_key(absent, photo) == file_key(photo)
    assert not absent.exists(), "a dry run's cache is never made"


def test_prune_forgets_the_records_of_files_gone_or_changed(tmp_path: Path, later):
    cache_root = tmp_path / "cache"
    cache_root.mkdir()
    kept, changed, gone = (_written(tmp_path / f"{n}.jpg", n.encode()) for n in "abc")
    for photo in (kept, changed, gone):
        remembered_file_key(cache_root, photo)
    assert len(_records(cache_root)) == 3
    _written(changed, b"changed")
    gone.unlink()
    Cache(cache_root).prune()
    (record,) = _records(cache_root)
    assert json.loads(record.read_text())["path"] == str(kept.absolute())
