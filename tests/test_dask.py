"""Running a shoot on a real dask.distributed cluster (a scheduler and two workers on
127.0.0.1), through joblib's dask backend: the same outputs as local loky workers, and a
worker killed mid-batch costs nothing but time."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_starfx, starfx_run_command
from test_faults import _outputs, _write_pair

pytestmark = pytest.mark.slow  # deselected by default; CI runs them

DASK = Path(sys.executable).parent / "dask"


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _start_worker(address: str, folder: Path, name: str) -> subprocess.Popen:
    command = [
        str(DASK),
        "worker",
        address,
        "--nthreads",
        "1",
        "--no-nanny",
        "--no-dashboard",
        "--name",
        name,
        "--local-directory",
        str(folder / name),
    ]
    with open(folder / f"{name}.log", "w") as log:  # the worker keeps its own copy of the file
        return subprocess.Popen(command, stdout=log, stderr=log, cwd=folder)


@pytest.fixture
def cluster(tmp_path: Path):
    """A scheduler and two single-threaded workers, all ended when the test ends."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    command = [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"]
    with open(tmp_path / "scheduler.log", "w") as log:
        scheduler = subprocess.Popen(command, stdout=log, stderr=log, cwd=tmp_path)
    workers = [_start_worker(address, tmp_path, f"worker{i}") for i in range(2)]
    try:
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for process in [*workers, scheduler]:
            if process.poll() is None:
                process.kill()
            process.wait()


def _shoot(folder: Path, count: int) -> Path:
    pairs = folder / "shoot"
    pairs.mkdir()
    for seed in range(count):
        _write_pair(pairs, f"n{seed}", 90 + seed)
    return pairs


def test_a_dask_run_gives_the_same_outputs_as_loky(cluster, tmp_path: Path):
    address, _ = cluster
    pairs = _shoot(tmp_path, 3)
    on_cluster = ("--backend", "dask", "--scheduler", address)
    on_dask = run_starfx(
        str(pairs), *on_cluster, out=tmp_path / "dask", cache=tmp_path / "dask-cache"
    )
    assert on_dask.returncode == 0, on_dask.stderr
    assert "3/3" in on_dask.stderr, "progress comes back from the cluster"
    local = run_starfx(
        str(pairs), "-j", "2", "--quiet", out=tmp_path / "loky", cache=tmp_path / "loky-cache"
    )
    assert local.returncode == 0
    assert _outputs(tmp_path / "dask") == _outputs(tmp_path / "loky")
    rerun = run_starfx(
        str(pairs), "--quiet", *on_cluster, out=tmp_path / "dask", cache=tmp_path / "dask-cache"
    )
    assert all(rerun.cached("n0").values()), "cached pairs are not sent to the cluster"


def test_a_worker_killed_mid_batch_costs_only_time(cluster, tmp_path: Path):
    address, workers = cluster
    pairs = _shoot(tmp_path, 4)
    command = starfx_run_command(
        str(pairs),
        "--quiet",
        "--backend",
        "dask",
        "--scheduler",
        address,
        out=tmp_path / "out",
        cache=tmp_path / "cache",
    )
    run = subprocess.Popen(command, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list((tmp_path / "cache" / "entries").glob("*/*/entry.json")):
        assert time.monotonic() < deadline and run.poll() is None, "no work started"
        time.sleep(0.1)
    os.kill(workers[0].pid, signal.SIGKILL)  # in the middle of the batch
    _, stderr = run.communicate(timeout=300)
    assert run.returncode == 0, stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())
    assert sorted(summary["pairs"]) == ["n0", "n1", "n2", "n3"]
    assert all(pair["status"] == "ok" for pair in summary["pairs"].values())
    reference = run_starfx(
        str(pairs), "-j", "1", "--quiet", out=tmp_path / "ref", cache=tmp_path / "ref-cache"
    )
    assert reference.returncode == 0
    assert _outputs(tmp_path / "out") == _outputs(tmp_path / "ref")


def test_the_dask_backend_needs_a_reachable_scheduler(tmp_path: Path):
    missing = run_starfx(
        "--backend",
        "dask",
        out=tmp_path / "out",
        cache=tmp_path / "cache",
        env={"STARFX_SCHEDULER": ""},
    )
    assert missing.returncode == 2 and "needs --scheduler" in missing.stderr
    nobody = run_starfx(
        "--backend",
        "dask",
        "--scheduler",
        f"tcp://127.0.0.1:{_free_port()}",
        out=tmp_path / "out",
        cache=tmp_path / "cache",
    )
    assert nobody.returncode == 2 and "cannot reach the scheduler" in nobody.stderr
