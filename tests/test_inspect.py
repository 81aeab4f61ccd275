"""``starfx inspect`` and ``--explain`` on real runs, and ``starfx.load`` against the nodes."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_NODES, copy_demo_pair, run_in_memory, run_starfx

import starfx
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.engine.store.artifacts import to_json
from starfx.errors import ConfigError


def starfx_command(*args: str) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [sys.executable, "-m", "starfx", *args], capture_output=True, text=True, cwd=Path("/")
    )
    assert done.returncode == 0, done.stderr
    return done


def explanation_sections(text: str) -> dict[str, list[str]]:
    """``--explain`` output as node -> its reason lines (the '  - ' lines under 'NODE: ...')."""
    sections: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        header = re.fullmatch(r"(\w+): (recomputed|changed, found in the cache)", line)
        if header:
            current = header.group(1)
            sections[current] = []
        elif line.startswith("  - ") and current is not None:
            sections[current].append(line[4:])
    return sections


def test_inspect_lists_every_node_with_key_cache_seconds_params_artifacts(demo_run):
    manifest = demo_run.manifest()
    table = starfx_command("inspect", str(demo_run.out / "demo.json")).stdout
    lines = table.splitlines()
    for name, record in manifest["nodes"].items():
        row = next(line for line in lines if line.startswith(f"{name} "))
        assert record["key"][:12] in row and record["impl"] in row
        assert row.split()[3] == ("yes" if record["cached"] else "no")
        assert f"{record['seconds']:.3f}" in row
        block = lines[lines.index(row) + 1 : lines.index(row) + 3]
        assert all(f"{param}=" in block[0] for param in record["params"])
        assert block[1].split(None, 1)[1] == ", ".join(record["artifacts"])


def test_inspect_one_node_shows_it_in_full(demo_run):
    record = demo_run.manifest()["nodes"]["filtering"]
    text = starfx_command("inspect", str(demo_run.out / "demo.json"), "filtering").stdout
    assert record["key"] in text and record["code"] in text
    assert "node disparity" in text and record["inputs"]["disparity"] in text
    for name, path in record["artifacts"].items():
        assert name in text and path in text
    height, width = read_image(Path(record["artifacts"]["disparity"])).pixels.shape[:2]
    assert f"float32 {height}x{width}, 100% known" in text, "the map's summary"
    assert f"float32 2x{height}x{width}" in text, "the upsampling coefficients' summary"
    for param, value in record["params"].items():
        assert any(line.split(None, 1) == [param, str(value)] for line in text.splitlines())


def test_inspect_of_the_highlights_lists_each_light_and_each_rejected_region_with_why(demo_run):
    text = starfx_command("inspect", str(demo_run.out / "demo.json"), "highlights").stdout
    lines = text.splitlines()
    records = demo_run.manifest()["highlights"]
    assert f"records ({len(records)})" in lines
    first = next(i for i, line in enumerate(lines) if line.startswith("rejected ("))
    count = int(lines[first].split("(")[1].rstrip(")"))
    rows = lines[first + 1 : first + 1 + min(count, 25)]
    assert count > 0 and all(row.startswith("  (") and " reason " in row for row in rows)


def test_explain_names_the_param_changed_with_set(demo_run, tmp_path: Path):
    cache = demo_run.out.parent / "cache"
    out = tmp_path / "out"
    assert run_starfx("--quiet", out=out, cache=cache).returncode == 0
    changed = run_starfx("--quiet", "--set", "render.strength=1.375", out=out, cache=cache)
    assert changed.returncode == 0, changed.stderr
    text = starfx_command("inspect", "--explain", str(out / "demo.json")).stdout
    sections = explanation_sections(text)
    assert set(sections) == {"render"}
    assert sections["render"] == ["param strength: 1.0 -> 1.375"]
    assert "render: recomputed" in text
    assert (
        f"unchanged, from the cache: {', '.join(n for n in changed.cached() if n != 'render')}"
        in text
    )


def test_explain_names_the_input_image_that_changed(demo_run, tmp_path: Path):
    pair = copy_demo_pair(demo_run, tmp_path / "pairs", "street")
    cache, out = demo_run.out.parent / "cache", tmp_path / "out"
    assert run_starfx("--quiet", str(pair), out=out, cache=cache).returncode == 0
    match = read_image(pair / "street_R.png").pixels.copy()
    match[0, 0] ^= 1
    write_image(pair / "street_R.png", match)
    assert run_starfx("--quiet", str(pair), out=out, cache=cache).returncode == 0
    sections = explanation_sections(
        starfx_command("inspect", "--explain", str(out / "street.json")).stdout
    )
    assert set(sections) == PAPER_NODES - {"highlights", "color"}, "base-only nodes kept"
    assert len(sections["features"]) == 1
    assert sections["features"][0].startswith("input match: match image content changed")
    assert [line.split(" (")[0] for line in sections["calibration"]] == [
        "input match: match image content changed",
        "input features: node features changed",
    ]
    assert [line.split(" (")[0] for line in sections["render"]] == [
        "input luminance: node luminance changed"
    ]


@pytest.fixture(scope="module")
def outputs_as_run(demo_scene) -> dict[str, dict]:
    return run_in_memory(demo_scene.base, demo_scene.match, as_run=True)


def test_load_returns_what_each_node_computed(demo_run, outputs_as_run):
    """As computed (as a run computes them: its nodes read maps as the cache keeps them), but
    the previews, kept as JPEG."""
    manifest_path = demo_run.out / "demo.json"
    artifacts = {node: r["artifacts"] for node, r in demo_run.manifest()["nodes"].items()}
    for node, computed in outputs_as_run.items():
        loaded = starfx.load(manifest_path, node)
        assert set(loaded) == set(computed), node
        for name, value in computed.items():
            if isinstance(value, np.ndarray):
                assert loaded[name].dtype == value.dtype, (node, name)
                suffix = Path(artifacts[node].get(name, "result")).suffix
                if suffix == ".png":  # a map, to a step of the cache's precision: the run's
                    # OpenCV threads differ from these in the last float32 bits
                    np.testing.assert_allclose(loaded[name], value, rtol=2**-8)
                elif suffix == ".jpg":
                    error = np.abs(loaded[name].astype(int) - value)
                    assert loaded[name].shape == value.shape and error.mean() < 2.5, (node, name)
                else:
                    np.testing.assert_array_equal(loaded[name], value, err_msg=f"{node}.{name}")
            else:
                assert loaded[name] == to_json(value), (node, name)


def test_load_names_the_nodes_when_one_is_missing(demo_run):
    with pytest.raises(ConfigError, match="no node 'depth'.*filtering"):
        starfx.load(demo_run.out / "demo.json", "depth")


def test_import_starfx_stays_light():
    code = (
        "import sys, starfx\n"
        "heavy = [m for m in ('numpy', 'cv2', 'starfx.api') if m in sys.modules]\n"
        "print(heavy, callable(starfx.load))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.strip() == "[] True", done.stderr
