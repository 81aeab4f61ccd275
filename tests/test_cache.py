"""The cache: keys, hits and misses, entries that appear whole or not at all."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import numpy as np
import pytest

from starfx.cli import main
from starfx.engine import cache as cache_module
from starfx.engine.cache import Cache, default_cache_root, file_key, node_key
from starfx.errors import OutputError

KINDS = {"disparity": "map", "records": "table", "matrix": "array", "preview": "preview"}


def _outputs(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "disparity": rng.random((6, 9), dtype=np.float32),
        "records": [{"x": 1.5, "y": 2.0}],
        "matrix": np.eye(3),
        "preview": rng.integers(0, 255, (6, 9, 3), dtype=np.uint8),
    }


def test_key_depends_on_impl_code_params_and_inputs():
    base = node_key("render/eq12", "code-a", {"strength": 1.0}, {"base": "k1"})
    assert base == node_key("render/eq12", "code-a", {"strength": 1.0}, {"base": "k1"})
    variants = [
        node_key("render/other", "code-a", {"strength": 1.0}, {"base": "k1"}),
        node_key("render/eq12", "code-b", {"strength": 1.0}, {"base": "k1"}),
        node_key("render/eq12", "code-a", {"strength": 1.5}, {"base": "k1"}),
        node_key("render/eq12", "code-a", {"strength": 1.0}, {"base": "k2"}),
    ]
    assert len({base, *variants}) == 5


def test_file_key_is_the_content(tmp_path: Path):
    (tmp_path / "a").write_bytes(b"same")
    (tmp_path / "b").write_bytes(b"same")
    (tmp_path / "c").write_bytes(b"other")
    assert file_key(tmp_path / "a") == file_key(tmp_path / "b") != file_key(tmp_path / "c")


def test_put_then_get_returns_equal_values(tmp_path: Path):
    cache = Cache(tmp_path)
    assert cache.get("k" * 64) is None
    stored = cache.put("k" * 64, _outputs(), KINDS, {"node": "test"})
    entry = cache.get("k" * 64)
    assert entry is not None and entry.record == stored.record
    for name, value in _outputs().items():
        loaded = entry.load(name)
        assert loaded == value if isinstance(value, list) else np.array_equal(loaded, value)
    assert list((tmp_path / "staging").iterdir()) == []


def test_a_write_that_dies_midway_leaves_no_entry(tmp_path: Path, monkeypatch):
    cache = Cache(tmp_path)
    real_write = cache_module.write_artifact
    calls = []

    def dying_write(directory, name, kind, value):
        calls.append(name)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(directory, name, kind, value)

    monkeypatch.setattr(cache_module, "write_artifact", dying_write)
    with pytest.raises(OutputError, match=f"{tmp_path}: cannot write .No space left on device"):
        cache.put("d" * 64, _outputs(), KINDS, {})
    assert cache.get("d" * 64) is None
    assert not (tmp_path / "entries").exists()
    assert list((tmp_path / "staging").iterdir()) == []


@pytest.mark.parametrize("damage", ["delete artifact", "truncate artifact", "break record"])
def test_a_damaged_entry_is_a_miss_and_is_replaced(tmp_path: Path, damage):
    cache = Cache(tmp_path)
    entry = cache.put("e" * 64, _outputs(), KINDS, {})
    target = entry.directory / entry.record["artifacts"]["disparity"]["file"]
    if damage == "delete artifact":
        target.unlink()
    elif damage == "truncate artifact":
        target.write_bytes(target.read_bytes()[:20])
    else:
        (entry.directory / "entry.json").write_text("{not json")
    assert cache.get("e" * 64) is None
    cache.put("e" * 64, _outputs(), KINDS, {})
    assert np.array_equal(cache.get("e" * 64).load("disparity"), _outputs()["disparity"])


def test_a_second_writer_of_the_same_key_keeps_the_first_entry(tmp_path: Path):
    cache = Cache(tmp_path)
    first = cache.put("f" * 64, _outputs(), KINDS, {"writer": 1})
    second = cache.put("f" * 64, _outputs(), KINDS, {"writer": 2})
    assert second.directory == first.directory
    record = json.loads((first.directory / "entry.json").read_text())
    assert record["writer"] == 1


def test_cache_location_precedence(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("STARFX_CACHE", str(tmp_path / "env"))
    assert default_cache_root(tmp_path / "flag") == (tmp_path / "flag").resolve()
    assert default_cache_root(None) == (tmp_path / "env").resolve()
    monkeypatch.delenv("STARFX_CACHE")
    monkeypatch.chdir(tmp_path)
    assert default_cache_root(None) == (tmp_path / ".starfx-cache").resolve()


def _entry(cache: Cache, key: str, node: str, pair: str | None, size: int) -> None:
    """An entry of one ``size``-byte array (an .npy of ``size`` + 128 bytes of header)."""
    meta = {"node": node, "impl": f"{node}/test", "pair": pair}
    cache.put(key, {"a": np.zeros(size, np.uint8)}, {"a": "array"}, meta)


def test_du_sums_bytes_by_node_and_pair_from_the_records(tmp_path: Path, capsys):
    cache = Cache(tmp_path / "cache")
    _entry(cache, "a" * 64, "filtering", "street", 1000)
    _entry(cache, "b" * 64, "filtering", "alley", 3000)
    _entry(cache, "c" * 64, "render", "street", 500)
    assert main(["cache", "du", "--cache", str(cache.root), "--json"]) == 0
    usage = json.loads(capsys.readouterr().out)
    assert usage["entries"] == 3 and usage["bytes"] == 4500 + 3 * 128
    assert usage["nodes"]["filtering (filtering/test)"] == {"entries": 2, "bytes": 4256}
    assert usage["pairs"] == {
        "street": {"entries": 2, "bytes": 1756},
        "alley": {"entries": 1, "bytes": 3128},
    }
    assert main(["cache", "du", "--cache", str(cache.root)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:2] == ["filtering", "(filtering/test)"], "largest first"
    assert lines[-1].split()[:2] == ["total", "3"]


def test_du_of_a_missing_or_empty_cache_is_zero_and_writes_nothing(tmp_path: Path, capsys):
    missing = tmp_path / "nowhere"
    assert main(["cache", "du", "--cache", str(missing)]) == 0
    assert capsys.readouterr().out.split()[:3] == ["total", "0", "0"]
    assert not missing.exists()
    (tmp_path / "file").write_text("x")
    assert main(["cache", "du", "--cache", str(tmp_path / "file")]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "names a file, not a folder" in error
