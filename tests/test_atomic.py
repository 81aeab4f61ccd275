"""One atomic writer for every file, and orphan cleanup that hosts sharing a folder can trust."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import copy_demo_pair, run_starfx

from starfx.engine.store import atomic

DEAD_PID = 4_000_000  # above Linux's pid_max: no process here has it

# A writer on another host (another container's pid namespace): its pid means nothing here,
# and here it names no running process. It stages a cache entry and writes a result slowly.
FOREIGN_WRITER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from starfx.engine.store import atomic
    atomic.os.getpid = lambda: {pid}

    staged = atomic.temporary_folder(Path(sys.argv[2]), "0123456789abcdef")
    (staged / "pixels.tif").write_text("staged")

    def write(temporary):
        temporary.write_text("result")
        Path(sys.argv[3]).write_text(staged.name)
        time.sleep(float(sys.argv[4]))

    atomic.write_with(Path(sys.argv[1]), write)
    """
).format(pid=DEAD_PID)


def _temporary(folder: Path, name: str, host: str, pid: int) -> Path:
    path = folder / f".{name}.w-{host}-p{pid}.abc123.tmp"
    path.write_text("partial")
    return path


def test_cleanup_removes_only_the_dead_writers_of_its_own_host(tmp_path: Path, monkeypatch):
    monkeypatch.setenv(atomic.HOST_ID_VARIABLE, "host_a")
    atomic.writer_host.cache_clear()
    try:
        mine_dead = _temporary(tmp_path, "a.png", "host_a", DEAD_PID)
        mine_alive = _temporary(tmp_path, "b.png", "host_a", os.getpid())
        foreign = _temporary(tmp_path, "c.png", "host_b", DEAD_PID)
        foreign_stale = _temporary(tmp_path, "d.png", "host_b", DEAD_PID)
        old = time.time() - atomic.FOREIGN_ORPHAN_AGE_S - 60
        os.utime(foreign_stale, (old, old))
        final = tmp_path / "e.png"
        final.write_text("a result")
        removed = atomic.remove_orphans(tmp_path)
    finally:
        atomic.writer_host.cache_clear()
    assert sorted(removed) == sorted([mine_dead, foreign_stale])
    assert mine_alive.exists() and foreign.exists() and final.exists()


def test_every_write_is_atomic_and_named_after_its_writer(tmp_path: Path):
    target = tmp_path / "out" / "run.json"

    def fail(temporary: Path) -> None:
        assert temporary.name.startswith(f".run.json.w-{atomic.writer_host()}-p{os.getpid()}.")
        temporary.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic.write_with(target, fail)
    assert list(target.parent.iterdir()) == [], "a failed write leaves nothing"
    atomic.write_json(target, {"a": 1})
    assert target.read_text() == '{\n "a": 1\n}\n'
    assert list(target.parent.iterdir()) == [target]


def test_a_run_sharing_folders_with_another_host_leaves_its_live_files(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "demo")
    out, cache = tmp_path / "out", tmp_path / "cache"
    staging = cache / "staging"
    staging.mkdir(parents=True)
    out.mkdir()
    started = tmp_path / "started"
    script = tmp_path / "foreign_writer.py"
    script.write_text(FOREIGN_WRITER)
    environment = {**os.environ, atomic.HOST_ID_VARIABLE: "other_host"}
    writer = subprocess.Popen(
        [sys.executable, str(script), str(out / "other.png"), str(staging), str(started), "20"],
        env=environment,
    )
    try:
        deadline = time.monotonic() + 60
        while not started.exists():
            assert time.monotonic() < deadline and writer.poll() is None, "the writer did not start"
            time.sleep(0.05)
        (temporary,) = out.glob(".other.png.w-other_host-p*")
        staged = staging / started.read_text()
        # This host's runs clean the orphans of the folders they share.
        for name in ("cold", "cached"):
            run = run_starfx(
                "--quiet", str(pairs), out=out, cache=cache, env={atomic.HOST_ID_VARIABLE: "this"}
            )
            assert run.returncode == 0, (name, run.stderr)
            assert temporary.exists(), "a live result of another host was removed"
            assert (staged / "pixels.tif").exists(), (
                "a live cache entry of another host was removed"
            )
    finally:
        writer.terminate()
        writer.wait()
