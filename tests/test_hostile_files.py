"""Hostile input, round three: the names starfx gives files, the paths a shoot's files name, the
user files it reads (special files, huge or deeply nested ones), the cache's links and the tune
server's limits. Each class ends in a one-line error, or fails only what it touches."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import copy_demo_pair

from starfx.engine.imaging.imageio import write_image
from starfx.engine.imaging.userfiles import MAX_NESTING_DEPTH, MAX_USER_FILE_BYTES
from starfx.engine.shoot.names import MAX_NAME_BYTES
from starfx.engine.shoot.pairs import discover_pairs
from starfx.errors import ConfigError


def _starfx(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """``starfx ARGS`` run in ``cwd``, its cache there too unless ``--cache`` says otherwise
    (never the user's cache folder, the default)."""
    return subprocess.run(
        [sys.executable, "-m", "starfx", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        env={**os.environ, "STARFX_CACHE": str(Path(cwd) / ".starfx-cache")},
    )


def _one_line_error(done: subprocess.CompletedProcess, *words: str) -> str:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("starfx: error:"), done.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _touch(folder: Path, *names: str) -> None:
    for name in names:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(b"x")


# Names: a pair's name is one file name in OUT, checked once, where pairs are found.


@pytest.mark.parametrize("name", ["../../../escaped", "/abs/path/name", "..", "a/b"])
def test_a_pairs_csv_name_that_is_a_path_is_refused_before_any_work(demo_run, tmp_path: Path, name):
    (tmp_path / "deep").mkdir()
    shoot = copy_demo_pair(demo_run, tmp_path / "deep" / "shoot", "a")
    (shoot / "pairs.csv").write_text(f"{name},a_L.png,a_R.png\n")
    done = _starfx("run", "--quiet", str(shoot), "-o", "out", cwd=tmp_path / "deep")
    _one_line_error(done, "pairs.csv:1", repr(name), "not a")
    written = {p.name for p in tmp_path.rglob("*") if p.is_file()} - {"a_L.png", "a_R.png"}
    assert written == {"pairs.csv"}, "nothing written, inside -o or out of it"


def test_tune_refuses_a_pairs_csv_name_that_is_a_path_so_save_cannot_escape(
    demo_run, tmp_path: Path
):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    (shoot / "pairs.csv").write_text("../../escaped,a_L.png,a_R.png\n")
    done = _starfx("tune", str(shoot), "-o", "out", "--port", "0", cwd=tmp_path, timeout=60)
    _one_line_error(done, "pairs.csv:1", "'../../escaped'")


@pytest.mark.parametrize(
    "line, words",
    [
        ("a\0b,x.png,y.png", ["pairs.csv:1", "control character"]),
        ("a,x\0.png,y.png", ["pairs.csv:1", "control character"]),
        ("a,../x.png,y.png", ["pairs.csv:1", "'../x.png'", "climbs out"]),
        ("a,/etc/x.png,y.png", ["pairs.csv:1", "'/etc/x.png'", "not inside"]),
        (".hidden,x.png,y.png", ["pairs.csv:1", "dot"]),
    ],
)
def test_a_pairs_csv_line_naming_a_file_outside_or_with_a_nul_is_named(tmp_path: Path, line, words):
    _touch(tmp_path, "shoot/x.png", "shoot/y.png", "etc/x.png")
    (tmp_path / "shoot" / "pairs.csv").write_text(line + "\n")
    with pytest.raises(ConfigError) as raised:
        discover_pairs([tmp_path / "shoot"])
    for word in words:
        assert word in str(raised.value)


def test_a_pairs_csv_naming_a_fifo_says_it_is_no_regular_file(tmp_path: Path):
    _touch(tmp_path, "shoot/x.png")
    os.mkfifo(tmp_path / "shoot" / "y.png")
    (tmp_path / "shoot" / "pairs.csv").write_text("a,x.png,y.png\n")
    with pytest.raises(ConfigError, match=r"pairs.csv:1: y.png: not a regular file in"):
        discover_pairs([tmp_path / "shoot"])


def test_a_pair_name_too_long_for_its_files_is_refused_with_the_limit(tmp_path: Path):
    fits, too_long = "n" * MAX_NAME_BYTES, "m" * (MAX_NAME_BYTES + 4)
    _touch(tmp_path, f"{fits}_L.png", f"{fits}_R.png")
    assert [pair.name for pair in discover_pairs([tmp_path]).pairs] == [fits]
    _touch(tmp_path, f"{too_long}_L.png", f"{too_long}_R.png")
    with pytest.raises(ConfigError, match=rf"{MAX_NAME_BYTES + 4} bytes long: at most 245"):
        discover_pairs([tmp_path])


def test_a_folder_name_with_a_newline_is_refused_on_one_line(tmp_path: Path):
    _touch(tmp_path, "a\nb/1.png", "a\nb/2.png")
    with pytest.raises(ConfigError) as raised:
        discover_pairs([tmp_path])
    assert "\n" not in str(raised.value) and "a\\nb/1.png" in str(raised.value)
    assert "holds a control character" in str(raised.value)


def test_a_pairs_csv_saved_with_a_bom_or_a_name_with_bidi_controls(tmp_path: Path):
    _touch(tmp_path, "shoot/x.png", "shoot/y.png")
    (tmp_path / "shoot" / "pairs.csv").write_bytes(b"\xef\xbb\xbfstreet,x.png,y.png\n")
    assert [pair.name for pair in discover_pairs([tmp_path / "shoot"]).pairs] == ["street"]
    (tmp_path / "shoot" / "pairs.csv").write_text("evil\u202egnp.exe,x.png,y.png\n")
    with pytest.raises(ConfigError, match="pairs.csv:1: .* bidirectional control character"):
        discover_pairs([tmp_path / "shoot"])


def test_pair_names_that_differ_only_in_case_or_accent_encoding_are_refused(tmp_path: Path):
    _touch(tmp_path, "street_L.png", "street_R.png", "Street_L.png", "Street_R.png")
    with pytest.raises(ConfigError, match="'Street' and 'street' differ only in case"):
        discover_pairs([tmp_path])
    composed, decomposed = "caf\u00e9", "cafe\u0301"  # one name, as macOS and Linux spell it
    _touch(tmp_path / "accents", *(f"{n}_{s}.png" for n in (composed, decomposed) for s in "LR"))
    with pytest.raises(ConfigError, match="differ only in case or in how their accents"):
        discover_pairs([tmp_path / "accents"])


def test_a_file_name_not_utf8_is_one_line_naming_it(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "ok")
    for side in "LR":
        latin1 = os.fsencode(shoot) + f"/bad\xff_{side}.png".encode("latin-1")
        os.link(shoot / f"ok_{side}.png", latin1)
    done = _starfx("run", "--quiet", "shoot", "-o", "out", cwd=tmp_path)
    _one_line_error(done, "not UTF-8", "rename it")
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "out" / "ok.png").exists(), "refused before any work"


# The cache: no link below its root is followed; an unreadable entry does not stop the rest.


def _table_entry(cache_root: Path, key: str) -> Path:
    from starfx.engine.store.cache import Cache

    return Cache(cache_root).put(key, {"t": {"a": 1}}, {"t": "table"}, {"node": "x"}).directory


def test_cache_verify_discard_never_follows_a_link_out_of_the_cache(tmp_path: Path):
    cache = tmp_path / "cache"
    kept = _table_entry(cache, "a" * 64)
    victims = tmp_path / "victims"
    for name in ("cdXYZ", "whole", "record"):
        (victims / name).mkdir(parents=True)
        (victims / name / "precious").write_text("the user's")
    (cache / "entries" / "cd").symlink_to(victims)  # a shard that is a link
    (cache / "entries" / "aa" / ("b" * 64)).symlink_to(victims / "whole")  # an entry
    linked = _table_entry(cache, "e" * 64)
    (linked / "entry.json").unlink()
    (linked / "entry.json").symlink_to("/dev/zero")  # read until memory runs out
    os.mkfifo(cache / "entries" / "aa" / ("f" * 64))  # a FIFO where an entry belongs
    before = sorted(p.relative_to(victims) for p in victims.rglob("*"))
    for command in (["ls"], ["gc", "--max-size", "1G"], ["verify"], ["verify", "--discard"]):
        done = _starfx("cache", *command, "--cache", str(cache), cwd=tmp_path, timeout=60)
        assert "Traceback" not in done.stderr, done.stderr
        assert done.returncode == (1 if command == ["verify"] else 0), (command, done.stderr)
        assert sorted(p.relative_to(victims) for p in victims.rglob("*")) == before, command
    assert "never followed" in done.stdout and "starfx: 4 damaged, discarded" in done.stderr
    left = sorted(str(p.relative_to(cache)) for p in (cache / "entries").rglob("*") if p.is_file())
    assert left == [f"{kept.relative_to(cache)}/entry.json", f"{kept.relative_to(cache)}/t.json"]
    assert kept.is_dir()


def test_a_cache_shard_that_is_a_link_is_never_written_through(tmp_path: Path):
    from starfx.engine.store.cache import Cache

    cache, elsewhere = tmp_path / "cache", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (cache / "entries").mkdir(parents=True)
    (cache / "entries" / "ab").symlink_to(elsewhere)
    (cache / "staging").symlink_to(elsewhere)
    key = "ab" + "0" * 62
    assert Cache(cache).get(key) is None
    entry = Cache(cache).put(key, {"t": [1]}, {"t": "table"}, {})
    assert list(elsewhere.iterdir()) == [], "nothing written outside the cache"
    assert not (cache / "entries" / "ab").is_symlink() and entry.directory.is_dir()
    assert Cache(cache).get(key).load("t") == [1]


def test_a_damaged_entry_in_another_key_s_folder_is_discarded_where_it_is(tmp_path: Path):
    cache = tmp_path / "cache"
    entry = _table_entry(cache, "c" * 64)
    (entry / "t.json").write_text('{"a": 2}')
    (cache / "entries" / "ab").mkdir()
    entry.rename(cache / "entries" / "ab" / entry.name)  # moved by hand into the wrong shard
    for expected in ("starfx: 1 damaged, discarded", "starfx: 0 damaged"):
        done = _starfx("cache", "verify", "--discard", "--cache", str(cache), cwd=tmp_path)
        assert done.returncode == 0 and done.stderr.strip() == expected, done.stderr


def test_a_cache_lock_folder_that_is_a_link_is_not_written_through(tmp_path: Path):
    from starfx.engine.store.cache import Cache

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "locks").symlink_to(elsewhere)
    with Cache(tmp_path / "cache").lock("d" * 64):
        pass
    assert list(elsewhere.iterdir()) == [] and (tmp_path / "cache" / "locks").is_dir()


def test_an_unreadable_cache_entry_is_reported_and_the_rest_discarded(tmp_path: Path):
    from test_hostile import _without_root_bypass

    cache = tmp_path / "cache"
    unreadable = _table_entry(cache, "a" * 64)
    damaged = _table_entry(cache, "b" * 64)
    (damaged / "t.json").write_text('{"a": 2}')
    (unreadable / "t.json").chmod(0)
    done = _without_root_bypass("cache", "verify", "--discard", "--cache", str(cache), cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert "t.json cannot be read (Permission denied)" in done.stdout
    assert "starfx: 2 damaged, discarded" in done.stderr
    assert not damaged.exists() and not unreadable.exists()


# The files a user hands starfx: regular files of a bounded size and depth, else one line.


def _special(path: Path, kind: str) -> None:
    if kind == "zero":
        path.symlink_to("/dev/zero")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "huge":
        with open(path, "wb") as file:
            file.truncate(MAX_USER_FILE_BYTES + 1)  # sparse: costs no disk
    elif kind == "folder":
        path.mkdir()
    else:  # nested deeper than the limit: a RecursionError in the YAML constructor
        path.write_text("lights:\n" + "".join("  " * i + "-\n" for i in range(1, 400)))


_SPECIAL_WORDS = {
    "zero": "a character device, not a regular file",
    "fifo": "a FIFO, not a regular file",
    "huge": "larger than 16 MiB",
    "folder": "a folder, not a regular file",
    "deep": f"nested deeper than {MAX_NESTING_DEPTH} levels",
}


@pytest.mark.parametrize("kind", sorted(_SPECIAL_WORDS))
def test_an_overrides_file_that_is_special_huge_or_deep_fails_its_pair_alone(
    demo_run, tmp_path: Path, kind
):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    copy_demo_pair(demo_run, shoot, "b")
    (tmp_path / "out" / "starfx-overrides").mkdir(parents=True)
    _special(tmp_path / "out" / "starfx-overrides" / "a.yaml", kind)
    done = _starfx("run", "-n", "--json", "shoot", "-o", "out", cwd=tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    errors = {pair["pair"]: pair.get("error") for pair in json.loads(done.stdout)["pairs"]}
    assert errors["b"] is None
    assert "starfx-overrides/a.yaml" in errors["a"] and _SPECIAL_WORDS[kind] in errors["a"]


def test_a_fifo_for_overrides_neither_hangs_nor_stops_the_other_pairs(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    copy_demo_pair(demo_run, shoot, "b")
    (tmp_path / "out" / "starfx-overrides").mkdir(parents=True)
    os.mkfifo(tmp_path / "out" / "starfx-overrides" / "a.yaml")
    done = _starfx("run", "--quiet", "shoot", "-o", "out", cwd=tmp_path, timeout=300)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]
    assert summary["b"]["status"] == "ok" and summary["a"]["status"] == "failed"
    assert summary["a"]["error"].endswith(
        "a.yaml: a FIFO, not a regular file: refused as the overrides"
    )


@pytest.mark.parametrize("kind", ["deep", "fifo", "huge", "zero"])
def test_a_pipeline_file_that_is_special_huge_or_deep_is_one_line(tmp_path: Path, kind):
    _special(tmp_path / "p.yaml", kind)
    if kind == "deep":
        (tmp_path / "p.yaml").write_text(
            "nodes:\n" + "".join("  " * i + "a:\n" for i in range(1, 400))
        )
    done = _starfx("run", "-n", "-p", "p.yaml", "-o", "out", cwd=tmp_path, timeout=60)
    _one_line_error(done, "p.yaml", _SPECIAL_WORDS[kind])


def test_a_set_value_nested_too_deep_is_one_line():
    value = "[" * 400 + "]" * 400
    done = _starfx("run", "-n", "--set", f"render.strength={value}", cwd=Path.cwd(), timeout=60)
    _one_line_error(done, "--set render.strength", f"nested deeper than {MAX_NESTING_DEPTH}")


@pytest.mark.parametrize("kind", ["zero", "fifo", "huge"])
def test_a_pairs_csv_that_is_special_or_huge_is_one_line(tmp_path: Path, kind):
    _touch(tmp_path, "shoot/x.png", "shoot/y.png")
    _special(tmp_path / "shoot" / "pairs.csv", kind)
    done = _starfx("pairs", "shoot", cwd=tmp_path, timeout=60)
    _one_line_error(done, "pairs.csv", _SPECIAL_WORDS[kind])


@pytest.mark.parametrize("kind", ["zero", "fifo", "deep"])
def test_a_manifest_handed_to_inspect_that_is_special_or_deep_is_one_line(tmp_path: Path, kind):
    if kind == "deep":
        (tmp_path / "m.json").write_text("[" * 100 + "]" * 100)
    else:
        _special(tmp_path / "m.json", kind)
    done = _starfx("inspect", "m.json", cwd=tmp_path, timeout=60)
    _one_line_error(done, "m.json", "deeper" if kind == "deep" else "not a regular file")


# starfx tune: its options and its request limits.


@pytest.mark.parametrize("port", ["99999", "-1", "80x"])
def test_tune_with_a_port_out_of_range_is_one_line(tmp_path: Path, port):
    _one_line_error(
        _starfx("tune", "--port", port, cwd=tmp_path), f"'{port}'", "0 (any free one) to 65535"
    )


def test_tune_on_a_network_address_warns_that_the_network_can_reach_it(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    lines = []
    for host in ("0.0.0.0", "127.0.0.1"):
        command = [sys.executable, "-m", "starfx", "tune", str(shoot), "-o", "out", "--port", "0"]
        server = subprocess.Popen(
            [*command, "--host", host], cwd=tmp_path, stderr=subprocess.PIPE, text=True
        )
        try:
            lines.append([server.stderr.readline()])
            if "warning" in lines[-1][0]:
                lines[-1].append(server.stderr.readline())
        finally:
            server.kill()
            server.wait()
    warned, quiet = lines
    assert "--host 0.0.0.0 is reachable from the network" in warned[0] and "open http" in warned[1]
    assert "open http" in quiet[0] and "warning" not in quiet[0]


# The cache folder: a file, or read-only, is said up front; a read-only one holding every node
# the run needs still serves it.


def test_a_cache_that_is_a_file_is_one_line(demo_run, tmp_path: Path):
    copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    (tmp_path / "cache").write_text("not a folder")
    for command in (["run", "shoot", "-o", "out"], ["cache", "ls"], ["tune", "shoot", "-o", "out"]):
        done = _starfx(*command, "--cache", "cache", cwd=tmp_path, timeout=60)
        _one_line_error(done, "cache", "names a file, not a folder")


def test_a_read_only_cache_serves_what_it_holds_and_refuses_the_rest_up_front(
    demo_run, tmp_path: Path
):
    import shutil

    from test_hostile import _without_root_bypass

    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "demo")
    cache = tmp_path / "cache"
    shutil.copytree(demo_run.out.parent / "cache", cache, symlinks=True)
    folders = [cache, *(p for p in cache.rglob("*") if p.is_dir())]
    for path in [*cache.rglob("*"), cache]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    try:
        served = _without_root_bypass(
            "run", "--quiet", "shoot", "-o", "out", "--cache", "cache", cwd=tmp_path
        )
        refused = _without_root_bypass(
            "run", "--quiet", "shoot", "-o", "out2", "--cache", "cache",
            "--set", "luminance.strongest_luminance=1.2", cwd=tmp_path,
        )  # fmt: skip
    finally:
        for folder in folders:
            folder.chmod(0o755)
    assert served.returncode == 0 and "Traceback" not in served.stderr, served.stderr
    assert (tmp_path / "out" / "demo.png").is_file()
    _one_line_error(refused, str(cache), "cannot be written (Permission denied)", "1 pairs")
    assert not (tmp_path / "out2" / "demo.png").exists()
    assert shoot.is_dir()


# Params and textures: what would draw black boxes is refused with its limit.


@pytest.mark.parametrize(
    "setting, words",
    [
        ("render.strength=1e308", ["render.strength", "too large", "at most 1e+09"]),
        ("render.texture={impl: aperture, params: {size: 8}}", ["size", "between 32 and 8192"]),
    ],
)
def test_a_param_that_would_overflow_or_a_texture_too_small_is_refused_up_front(
    tmp_path: Path, setting, words
):
    done = _starfx("run", "-n", "--set", setting, "-o", "out", cwd=tmp_path, timeout=60)
    _one_line_error(done, *words)


def test_a_texture_holding_nan_fails_the_pair_naming_it(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    texture = np.zeros((65, 65), np.float32)
    texture[28:37, 28:37] = 1.0
    texture[10:14, 10:14] = np.nan
    write_image(tmp_path / "nan.exr", texture)
    done = _starfx(
        "run", "--quiet", str(shoot), "-o", "out", "--set", "render.texture=nan.exr", cwd=tmp_path
    )
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    error = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]["a"]["error"]
    assert error.endswith("nan.exr: 16 values are NaN or infinite: not usable as a texture")
    assert not (tmp_path / "out" / "a.png").exists()


# Shoot files name files inside the shoot only.


def test_an_overrides_texture_outside_the_shoot_fails_its_pair_naming_it(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    copy_demo_pair(demo_run, shoot, "b")
    overrides = tmp_path / "out" / "starfx-overrides"
    overrides.mkdir(parents=True)
    texture = np.zeros((65, 65), np.uint16)
    texture[28:37, 28:37] = 65535
    write_image(tmp_path / "outside.png", texture)
    write_image(shoot / "textures" / "inside.png", texture)
    for name, value in (("a", tmp_path / "outside.png"), ("b", shoot / "textures" / "inside.png")):
        (overrides / f"{name}.yaml").write_text(f"params:\n  render: {{texture: {value}}}\n")
    done = _starfx("run", "-n", "--json", "shoot", "-o", "out", cwd=tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    errors = {pair["pair"]: pair.get("error") for pair in json.loads(done.stdout)["pairs"]}
    assert errors["b"] is None, "a file inside the shoot is fine"
    assert errors["a"].startswith(f"{overrides / 'a.yaml'}: render.texture:")
    assert "outside.png' is outside the shoot folder" in errors["a"]


def test_a_semi_transparent_photo_says_it_was_composited_over_black(demo_run, tmp_path: Path):
    from starfx.engine.imaging.imageio import read_image

    shoot = tmp_path / "shoot"
    shoot.mkdir()
    for side, suffix in (("base", "L"), ("match", "R")):
        pixels = read_image(demo_run.manifest()[side]).pixels
        alpha = np.full((*pixels.shape[:2], 1), 255, np.uint8)
        alpha[: pixels.shape[0] // 2] = 128
        write_image(shoot / f"rgba_{suffix}.png", np.concatenate([pixels, alpha], axis=2))
    done = _starfx("run", "--quiet", "shoot", "-o", "out", cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    warnings = json.loads((tmp_path / "out" / "rgba.json").read_text())["warnings"]
    said = [w for w in warnings if w.startswith("rgba_L.png:")]
    assert len(said) == 1 and "(50.0%) are partly transparent: composited over black" in said[0]


def test_outputs_replaced_by_fifos_neither_hang_a_rerun_nor_stay(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    command = ("run", "--quiet", str(shoot), "-o", "out", "--cache", "cache")
    assert _starfx(*command, cwd=tmp_path).returncode == 0
    for name in ("a.png", "a.json"):  # the result the manifest vouches for, then the manifest
        (tmp_path / "out" / name).unlink()
        os.mkfifo(tmp_path / "out" / name)
        done = _starfx(*command, cwd=tmp_path, timeout=120)
        assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
        assert (tmp_path / "out" / name).is_file(), f"{name} written anew"


def test_a_generated_texture_over_the_megapixel_limit_is_refused_like_a_file(
    demo_run, tmp_path: Path
):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    texture = "render.texture={impl: aperture, params: {size: 4096}}"  # 16.8 MP
    done = _starfx(
        "run", "--quiet", str(shoot), "-o", "out", "--max-megapixels", "10", "--set", texture,
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    error = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]["a"]["error"]
    assert error.endswith(
        "render.texture: 4096x4096 is 17 megapixels, over the 10 this run allows (--max-megapixels)"
    )


@pytest.mark.slow  # a timing: 60000 files
def test_a_pairs_csv_of_many_lines_is_paired_in_linear_time(tmp_path: Path):
    import time

    lines = []
    for i in range(30_000):
        (tmp_path / f"i{i}a.png").write_bytes(b"x")
        (tmp_path / f"i{i}b.png").write_bytes(b"x")
        lines.append(f"p{i},i{i}a.png,i{i}b.png")
    (tmp_path / "pairs.csv").write_text("\n".join(lines) + "\n")
    started = time.monotonic()
    assert len(discover_pairs([tmp_path]).pairs) == 30_000
    assert time.monotonic() - started < 15, "each name compared with every other: quadratic"


def test_a_strip_too_narrow_for_the_working_size_fails_alone_naming_the_limit(
    demo_run, tmp_path: Path
):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "good")
    strip = np.full((64, 100_000, 3), 40, np.uint8)
    for side in "LR":  # 64 px across, shrunk to 1600 px long: 1 px, an OpenCV assertion
        write_image(shoot / f"strip_{side}.png", strip)
    done = _starfx("run", "--quiet", "shoot", "-o", "out", cwd=tmp_path)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]
    assert summary["good"]["status"] == "ok"
    assert summary["strip"]["error"].endswith(
        "strip_L.png: image is 100000x64; starfx takes a side at most 100 times the other"
    )


def test_a_texture_replaced_during_a_run_never_poisons_the_cache(demo_run, tmp_path: Path):
    from starfx.engine.graph.pipeline import load_pipeline
    from starfx.engine.run.execution import execute_pair
    from starfx.engine.run.planning import PairFiles, plan_pair
    from starfx.engine.store.cache import Cache

    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "a")
    texture = np.zeros((65, 65), np.uint16)
    texture[28:37, 28:37] = 65535
    write_image(tmp_path / "star.png", texture)
    pair = discover_pairs([shoot]).pairs[0]
    pipeline = load_pipeline("default", [f"render.texture={tmp_path / 'star.png'}"])
    cache = Cache(tmp_path / "cache")
    plan = plan_pair(pair, pipeline, cache)  # keyed on the first texture
    write_image(tmp_path / "star.png", np.flipud(np.roll(texture, 9, axis=1)).copy())
    manifest = execute_pair(plan, cache.root, tmp_path / "out", 1, PairFiles())
    assert manifest["status"] == "failed", "computed from one texture, keyed on the other"
    assert manifest["error"].endswith(
        "star.png: the file changed while the run read it; nothing of it was kept, run again"
    )
    again = execute_pair(
        plan_pair(pair, pipeline, cache), cache.root, tmp_path / "out", 1, PairFiles()
    )
    assert again["status"] == "ok" and not again["nodes"]["render"]["cached"]


def test_a_large_junk_file_named_png_is_refused_from_its_first_bytes(tmp_path: Path):
    import time

    from starfx.engine.imaging.imageio import read_image
    from starfx.errors import InputError

    junk = tmp_path / "junk.png"
    with open(junk, "wb") as file:
        file.truncate(300 << 20)  # zeros: every reader OpenImageIO has tried it, 18 s
    started = time.monotonic()
    with pytest.raises(InputError, match="junk.png: not a readable image .*no PNG file"):
        read_image(junk)
    assert time.monotonic() - started < 2
    misnamed = tmp_path / "photo.png"  # a JPEG named .png still opens
    write_image(tmp_path / "photo.jpg", np.full((70, 80, 3), 90, np.uint8))
    misnamed.write_bytes((tmp_path / "photo.jpg").read_bytes())
    assert read_image(misnamed).pixels.shape == (70, 80, 3)
