"""The cache: keys, hits and misses, entries that appear whole or not at all."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_starfx

from starfx.cli import main
from starfx.engine.imaging.imageio import read_image
from starfx.engine.store import cache as cache_module
from starfx.engine.store.artifacts import stored_map
from starfx.engine.store.cache import Cache, default_cache_root
from starfx.engine.store.keys import file_key, node_key
from starfx.errors import OutputError

KINDS = {"disparity": "map", "records": "table", "matrix": "array", "preview": "preview"}


def _outputs(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "disparity": rng.random((6, 9), dtype=np.float32),
        "records": [{"x": 1.5, "y": 2.0}],
        "matrix": np.eye(3),
        "preview": np.linspace((0, 40, 80), (160, 200, 240), 54).reshape(6, 9, 3).astype(np.uint8),
    }


def _same(name: str, loaded, value) -> bool:
    """Tables and arrays come back as they were, maps at the precision the cache keeps
    (``stored_map``), previews as a JPEG."""
    if isinstance(value, list):
        return loaded == value
    if KINDS.get(name) == "map":
        return loaded.dtype == np.float32 and np.array_equal(loaded, stored_map(value), True)
    if KINDS.get(name) == "preview":
        return loaded.shape == value.shape and np.abs(loaded - value.astype(int)).max() <= 8
    return np.array_equal(loaded, value)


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
        assert _same(name, entry.load(name), value), name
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
    assert _same("disparity", cache.get("e" * 64).load("disparity"), _outputs()["disparity"])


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
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.chdir(tmp_path)
    assert default_cache_root(None) == (tmp_path / "xdg" / "starfx").resolve()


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


def _age(cache: Cache, key: str, days: float) -> None:
    """Make the entry last used ``days`` ago."""
    when = time.time() - days * 86400
    os.utime(cache.root / "entries" / key[:2] / key, (when, when))


def _prune(cache: Cache, *options: str) -> int:
    return main(["cache", "prune", "--cache", str(cache.root), *options])


def test_prune_removes_the_oldest_first_down_to_max_size(tmp_path: Path, capsys):
    cache = Cache(tmp_path / "cache")
    for key, days in (("a", 3), ("b", 1), ("c", 2)):
        _entry(cache, key * 64, "filtering", key, 872)  # 1000 bytes each
        _age(cache, key * 64, days)
    assert _prune(cache, "--max-size", "1500", "--dry-run") == 0
    said = capsys.readouterr()
    assert [line.split()[2] for line in said.out.splitlines()] == ["a" * 16, "c" * 16]
    assert "would remove 2 entries, 2.0 KB; 1 entries, 1000 B left" in said.err
    assert len(list(cache.entries())) == 3, "a dry run removes nothing"
    assert _prune(cache, "--max-size", "1500") == 0
    said = capsys.readouterr()
    assert said.out.splitlines()[0].startswith("removed " + "a" * 16)
    assert "removed 2 entries, 2.0 KB; 1 entries, 1000 B left" in said.err
    assert [entry.key for entry in cache.entries()] == ["b" * 64]


def test_prune_keep_days_removes_what_was_not_used_since(tmp_path: Path, capsys):
    cache = Cache(tmp_path / "cache")
    for key, days in (("a", 40), ("b", 10), ("c", 31)):
        _entry(cache, key * 64, "render", None, 10)
        _age(cache, key * 64, days)
    assert cache.get("b" * 64) is not None  # a use makes it recent
    assert _prune(cache, "--keep-days", "30") == 0
    assert "removed 2 entries" in capsys.readouterr().err
    assert [entry.key for entry in cache.entries()] == ["b" * 64]
    assert _prune(cache, "--keep-days", "0.5", "--max-size", "0") == 0
    assert "kept 1 entries" in capsys.readouterr().err, "used just now: a run may read it"
    assert [entry.key for entry in cache.entries()] == ["b" * 64]


def test_prune_keeps_an_entry_whose_key_is_locked(tmp_path: Path, capsys):
    cache = Cache(tmp_path / "cache")
    _entry(cache, "a" * 64, "render", None, 10)
    _entry(cache, "b" * 64, "render", None, 10)
    _age(cache, "a" * 64, 5)
    _age(cache, "b" * 64, 5)
    (cache.root / "locks").mkdir()
    with open(cache.root / "locks" / f"{'a' * 64}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_SH)  # a run reading it (``get`` holds it so)
        assert _prune(cache, "--max-size", "0") == 0
    assert "removed 1 entries" in capsys.readouterr().err
    assert [entry.key for entry in cache.entries()] == ["a" * 64]


def test_prune_never_follows_a_link_out_of_the_cache(tmp_path: Path, capsys):
    cache = Cache(tmp_path / "cache")
    _entry(cache, "a" * 64, "render", None, 10)
    _age(cache, "a" * 64, 5)
    victims = tmp_path / "victims"
    elsewhere = Cache(victims)  # entries of the right shape, out of the cache
    _entry(elsewhere, "cd" * 32, "render", None, 10)
    _entry(elsewhere, "b" * 64, "render", None, 10)
    (cache.root / "entries" / "cd").symlink_to(victims / "entries" / "cd")
    (cache.root / "entries" / "aa" / ("b" * 64)).symlink_to(victims / "entries" / "bb" / ("b" * 64))
    for folder in victims.rglob("*"):
        os.utime(folder, (0, 0), follow_symlinks=False)
    before = sorted(victims.rglob("*"))
    assert _prune(cache, "--max-size", "0") == 0
    assert "removed 1 entries" in capsys.readouterr().err
    assert sorted(victims.rglob("*")) == before
    assert (cache.root / "entries" / "cd").is_symlink()


def test_prune_usage_mistakes_are_one_line_and_exit_2(tmp_path: Path, capsys):
    cache = Cache(tmp_path / "cache")
    for options in ([], ["--keep-days", "-1"], ["--keep-days", "nan"], ["--max-size", "2Q"]):
        assert _prune(cache, *options) == 2, options
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and error.startswith("starfx: error:"), error
    assert _prune(cache, "--max-size", "2G") == 0, "an empty (missing) cache"
    assert "removed 0 entries" in capsys.readouterr().err
    assert not cache.root.exists()


def test_a_map_is_stored_at_9_significant_bits_as_half_floats_unless_beyond_them(tmp_path: Path):
    cache = Cache(tmp_path)
    rng = np.random.default_rng(1)
    disparity = (rng.random((40, 60), dtype=np.float32) - 0.2) * 900
    disparity[3:9, 5:20] = np.nan  # unknown stays unknown
    disparity[10, 10:13] = (np.inf, -np.inf, 3e-6)
    entry = cache.put("h" * 64, {"d": disparity}, {"d": "map"}, {})
    loaded = entry.load("d")
    assert loaded.dtype == np.float32 and Path(entry.artifact_paths["d"]).suffix == ".png"
    assert np.array_equal(np.isnan(loaded), np.isnan(disparity))
    assert loaded[10, 10] == np.inf and loaded[10, 11] == -np.inf
    known = np.isfinite(disparity) & (np.abs(disparity) > 1e-4)
    error = np.abs(loaded[known] - disparity[known]) / np.abs(disparity[known])
    assert 2**-11 < error.max() <= 2**-9, "9 significant bits, rounded to the nearest"
    assert entry.record["artifacts"]["d"]["bytes"] < disparity.nbytes * 0.6
    wide = disparity.copy()
    wide[0, 0] = 1e6  # beyond half's 65504: the map keeps float32
    kept = cache.put("w" * 64, {"d": wide}, {"d": "map"}, {}).load("d")
    assert Path(cache.get("w" * 64).artifact_paths["d"]).suffix == ".exr"
    assert np.array_equal(kept, stored_map(wide), equal_nan=True)


def test_a_result_rendered_from_the_stored_maps_is_within_a_level(demo_run, tmp_path: Path):
    """The demo's result made from its filtered disparity as the cache keeps it (half float)
    against the cold run's, made from the map in memory: at most 1 level on 8 bits at the
    99.9th percentile."""
    cache = tmp_path / "cache"
    shutil.copytree(demo_run.out.parent / "cache", cache)
    cold = demo_run.manifest()
    for node in ("luminance", "render"):
        Cache(cache).discard(cold["nodes"][node]["key"])
    rerun = run_starfx("--quiet", out=tmp_path / "out", cache=cache)
    assert rerun.returncode == 0, rerun.stderr
    nodes = rerun.manifest()["nodes"]
    assert nodes["filtering"]["cached"] and not nodes["luminance"]["cached"]
    before = read_image(Path(cold["output"]["path"])).pixels.astype(int)
    after = read_image(Path(rerun.manifest()["output"]["path"])).pixels.astype(int)
    assert np.percentile(np.abs(after - before), 99.9) <= 1


@pytest.mark.slow  # a run beside a loop of prunes
def test_a_run_beside_prune_loses_no_entry_it_found(demo_run, tmp_path: Path):
    """Every entry is an hour old when a fully cached run starts; once the run has looked them
    all up, another process prunes the cache to 0 bytes again and again while the run reads
    them. Prune removes none (the lookup's lock and last use), so nothing is recomputed or
    found damaged."""
    cache = tmp_path / "cache"
    shutil.copytree(demo_run.out.parent / "cache", cache)
    for folder in (cache / "entries").glob("*/*"):
        os.utime(folder, (time.time() - 3600,) * 2)
    loop = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from starfx.engine.store.cache import Cache\n"
        "cache, done, until = Cache(Path(sys.argv[1])), Path(sys.argv[2]), time.time() + 60\n"
        "folders = list((cache.root / 'entries').glob('*/*'))\n"
        "while time.time() < until and not done.exists():\n"
        "    if all(f.stat().st_mtime > until - 120 for f in folders):  # all looked up\n"
        "        assert not cache.prune(max_bytes=0).removed\n"
    )
    done = tmp_path / "done"
    pruning = subprocess.Popen([sys.executable, "-c", loop, str(cache), str(done)])
    try:
        run = run_starfx("--quiet", out=tmp_path / "out", cache=cache)
    finally:
        done.touch()
        assert pruning.wait(timeout=90) == 0, "prune removed an entry the run had found"
    assert run.returncode == 0, run.stderr
    manifest = run.manifest()
    recomputed = [n for n, node in manifest["nodes"].items() if not node["cached"]]
    assert recomputed == ["render"], "its image is the result file, not in this OUT"
    assert not any("damaged" in warning for warning in manifest["warnings"]), manifest["warnings"]
