"""Shared fixtures: the demo scene with its truth, and a way to run the real command line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from starfx.synthetic import Scene, night_scene


@pytest.fixture(scope="session")
def demo_scene() -> Scene:
    return night_scene()


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str
    out: Path

    def manifest(self, name: str = "demo") -> dict:
        return json.loads((self.out / f"{name}.json").read_text())

    def cached(self, name: str = "demo") -> dict[str, bool]:
        return {node: record["cached"] for node, record in self.manifest(name)["nodes"].items()}


def starfx_run_command(*args: str, out: Path, cache: Path) -> list[str]:
    """``python -m starfx run ... -o OUT --cache CACHE`` as a command line."""
    return [sys.executable, "-m", "starfx", "run", *args, "-o", str(out), "--cache", str(cache)]


def run_starfx(*args: str, out: Path, cache: Path, env: dict | None = None, cwd=None) -> Run:
    """``starfx_run_command`` in a real subprocess.

    It runs outside the checkout, so it is the installed package that runs.
    """
    command = starfx_run_command(*args, out=out, cache=cache)
    environment = {**os.environ, **(env or {})}
    cwd = cwd or Path(out).parent
    done = subprocess.run(command, capture_output=True, text=True, env=environment, cwd=cwd)
    return Run(done.returncode, done.stdout, done.stderr, out)


def copy_demo_pair(demo_run: Run, folder: Path, name: str) -> Path:
    """The demo's two images as the pair NAME in ``folder``."""
    folder.mkdir(exist_ok=True)
    shutil.copy(demo_run.manifest()["base"], folder / f"{name}_L.png")
    shutil.copy(demo_run.manifest()["match"], folder / f"{name}_R.png")
    return folder


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> Run:
    """One cold run of the demo, shared by the tests that only read its results."""
    folder = tmp_path_factory.mktemp("demo")
    run = run_starfx("--quiet", out=folder / "out", cache=folder / "cache")
    assert run.returncode == 0, run.stderr
    return run


PAPER_NODES = {
    "features",
    "calibration",
    "disparity",
    "filtering",
    "highlights",
    "color",
    "luminance",
    "render",
}


def run_in_memory(
    base, match, names=None, pipeline: str = "default", as_run: bool = False
) -> dict[str, dict]:
    """The pipeline's node functions (all, or ``names``) run in memory, without the cache."""
    from starfx.engine.graph.pipeline import load_pipeline
    from starfx.engine.run.execution import run_in_memory as run

    return run(load_pipeline(pipeline), base, match, names, as_run)


@pytest.fixture(scope="session")
def demo_outputs(demo_scene) -> dict[str, dict]:
    """The default pipeline's node functions run in memory on the demo scene."""
    return run_in_memory(demo_scene.base, demo_scene.match)


def flat_lamp_image() -> np.ndarray:
    """A textureless 450 x 300 frame with one lamp: a clipped 7 x 7 core in a soft glare."""
    glare = np.zeros((300, 450), np.float32)
    glare[150:157, 220:227] = 1.0
    glare = cv2.GaussianBlur(glare, (0, 0), 3.0)
    image = 40 + 215 * np.clip(glare / glare.max() * 1.6, 0, 1)
    image[150:157, 220:227] = 255
    return np.repeat(image[:, :, None], 3, axis=2).astype(np.uint8)
