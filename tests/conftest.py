"""Shared fixtures: the demo scene with its truth, and a way to run the real command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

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


def run_starfx(*args: str, out: Path, cache: Path, env: dict | None = None, cwd=None) -> Run:
    """``python -m starfx run ... -o OUT --cache CACHE`` in a real subprocess.

    It runs outside the checkout, so it is the installed package that runs.
    """
    command = [sys.executable, "-m", "starfx", "run", *args, "-o", str(out), "--cache", str(cache)]
    environment = {**os.environ, **(env or {})}
    cwd = cwd or Path(out).parent
    done = subprocess.run(command, capture_output=True, text=True, env=environment, cwd=cwd)
    return Run(done.returncode, done.stdout, done.stderr, out)


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> Run:
    """One cold run of the demo, shared by the tests that only read its results."""
    folder = tmp_path_factory.mktemp("demo")
    run = run_starfx("--quiet", out=folder / "out", cache=folder / "cache")
    assert run.returncode == 0, run.stderr
    return run


@pytest.fixture(scope="session")
def demo_outputs(demo_scene) -> dict[str, dict]:
    """The default pipeline's node functions run in memory on the demo scene (no engine)."""
    from starfx.engine.imageio import read_image
    from starfx.engine.pipeline import load_pipeline

    pipeline = load_pipeline("default")
    outputs: dict[str, dict] = {}
    images = {"base": demo_scene.base, "match": demo_scene.match}
    for name, node in pipeline.nodes.items():
        inputs = {
            slot: images[source] if source in images else outputs[source]
            for slot, source in node.inputs.items()
        }
        files = {param: read_image(path).pixels for param, path in node.files.items()}
        outputs[name] = node.implementation.function(**inputs, **{**node.params, **files})
    return outputs
