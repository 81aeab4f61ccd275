"""A stopped run stops: after SIGKILL or SIGTERM of `starfx run`, no worker of it lives on."""

from __future__ import annotations

import os
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest
from conftest import starfx_run_command
from test_faults import _write_pair

pytestmark = pytest.mark.slow  # kill loops: deselected by default; CI runs them


def _marked_processes(mark: str) -> list[int]:
    """Pids of the live processes whose environment holds ``mark``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environment = (entry / "environ").read_bytes()
            state = (entry / "stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if mark.encode() in environment and state != "Z":
            found.append(int(entry.name))
    return found


@pytest.mark.parametrize("stop", [signal.SIGKILL, signal.SIGTERM])
def test_no_worker_outlives_a_stopped_run(tmp_path: Path, stop):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for seed in range(8):
        _write_pair(pairs, f"p{seed}", 40 + seed)
    mark = f"STARFX_TEST_RUN_{uuid.uuid4().hex}"
    command = starfx_run_command(
        str(pairs), "-j", "2", "--quiet", out=tmp_path / "out", cache=tmp_path / "cache"
    )
    process = subprocess.Popen(
        command, cwd=tmp_path, env={**os.environ, mark: "1"}, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while not any((tmp_path / "out").glob("p*.json")):  # the workers are busy by then
        assert process.poll() is None and time.monotonic() < deadline, "the run did not start"
        time.sleep(0.05)
    assert len(_marked_processes(mark)) >= 3, "the run and its two workers"
    os.kill(process.pid, stop)
    process.wait()
    time.sleep(5)
    assert _marked_processes(mark) == [], "workers still alive 5 s after the run was stopped"
    written = sorted(p.name for p in (tmp_path / "out").glob("p*.json"))
    time.sleep(2)
    assert sorted(p.name for p in (tmp_path / "out").glob("p*.json")) == written
    assert len(written) < 8, "the stopped run did not finish every pair"
