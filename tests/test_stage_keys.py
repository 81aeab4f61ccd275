"""A node's cache key covers its stage's own code and data, not the engine that runs it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import PAPER_NODES, copy_demo_pair

import starfx
from starfx.engine.graph import codeversion
from starfx.engine.graph.registry import lookup
from starfx.engine.graph.resources import shipped_dir

EDIT = "\n\ndef _an_edit_of_this_module():\n    return 1\n"


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    """A copy of the starfx package, with its shipped pipelines and textures, to edit."""
    root = tmp_path / "src"
    copy = root / "starfx"
    shutil.copytree(
        Path(starfx.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__")
    )
    for kind in ("pipelines", "textures"):
        if not (copy / kind).is_dir():
            shutil.copytree(shipped_dir(kind), copy / kind)
    return root


def _run_copy(root: Path, pair: Path, out: Path, cache: Path) -> dict[str, bool]:
    """``starfx run`` from the copy; whether each node came from the cache."""
    environment = {**os.environ, "PYTHONPATH": str(root), codeversion.MEMO_VARIABLE: "off"}
    command = [sys.executable, "-m", "starfx", "run", str(pair), "-o", str(out)]
    done = subprocess.run(
        [*command, "--cache", str(cache), "--quiet"],
        capture_output=True,
        text=True,
        env=environment,
        cwd=root,
    )
    assert done.returncode == 0, done.stderr
    manifest = json.loads((out / "shot.json").read_text())
    return {node: record["cached"] for node, record in manifest["nodes"].items()}


def test_an_engine_edit_keeps_every_node_and_a_stage_edit_recomputes_it_and_below(
    package_copy: Path, demo_run, tmp_path: Path
):
    pair = copy_demo_pair(demo_run, tmp_path / "shoot", "shot")
    out, cache = tmp_path / "out", tmp_path / "cache"
    assert not any(_run_copy(package_copy, pair, out, cache).values())
    for engine_module in ("engine/store/atomic.py", "engine/graph/registry.py", "errors.py"):
        with (package_copy / "starfx" / engine_module).open("a") as module:
            module.write(EDIT)
    cached = _run_copy(package_copy, pair, out, cache)
    assert set(cached) == PAPER_NODES and all(cached.values()), cached
    with (package_copy / "starfx" / "stages" / "color.py").open("a") as module:
        module.write(EDIT)
    recomputed = {
        node for node, hit in _run_copy(package_copy, pair, out, cache).items() if not hit
    }
    assert recomputed == {"color", "luminance", "render"}


def test_the_light_model_file_is_in_the_light_sources_key(tmp_path: Path):
    implementation = lookup("highlights", "light-sources")
    model = tmp_path / "model.json"
    model.write_text("{}")
    edited = type(implementation)(**{**vars(implementation), "data": (model,)})
    before = edited.code_version
    model.write_text('{"intercept": 1}')
    codeversion.code_and_data_hash.cache_clear()
    assert edited.code_version != before
    assert implementation.code_version != codeversion.module_code_hash(
        implementation.function.__module__
    )


def test_a_stage_closure_stops_at_the_stage_api():
    closure = codeversion.module_closure("starfx.stages.light_sources")
    assert "starfx.stages.light_candidates" in closure
    assert not [name for name in closure if codeversion.in_stage_api(name)]
