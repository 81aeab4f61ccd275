"""Hostile input, round three: the names starfx gives files, the paths a shoot's files name, the
user files it reads (special files, huge or deeply nested ones), the cache's links and the tune
server's limits. Each class ends in a one-line error, or fails only what it touches."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import copy_demo_pair

from starfx.engine.names import MAX_NAME_BYTES
from starfx.engine.pairs import discover_pairs
from starfx.errors import ConfigError


def _starfx(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "starfx", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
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


def test_a_pair_name_too_long_for_its_files_is_refused_with_the_limit(tmp_path: Path):
    fits, too_long = "n" * MAX_NAME_BYTES, "m" * (MAX_NAME_BYTES + 4)
    _touch(tmp_path, f"{fits}_L.png", f"{fits}_R.png")
    assert [pair.name for pair in discover_pairs([tmp_path]).pairs] == [fits]
    _touch(tmp_path, f"{too_long}_L.png", f"{too_long}_R.png")
    with pytest.raises(ConfigError, match=rf"{MAX_NAME_BYTES + 4} bytes long: at most 245"):
        discover_pairs([tmp_path])


def test_a_file_name_not_utf8_is_one_line_naming_it(demo_run, tmp_path: Path):
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "ok")
    for side in "LR":
        latin1 = os.fsencode(shoot) + f"/bad\xff_{side}.png".encode("latin-1")
        os.link(shoot / f"ok_{side}.png", latin1)
    done = _starfx("run", "--quiet", "shoot", "-o", "out", cwd=tmp_path)
    _one_line_error(done, "not UTF-8", "rename it")
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "out" / "ok.png").exists(), "refused before any work"
