"""One walker decides what a run computes: the dry run names the nodes the real run then
computes, change by change; the in-memory API and tune ask the same walker."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import copy_demo_pair, run_starfx

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.engine.run.walk import (
    CACHED,
    COMPUTE,
    MISSING,
    RESULT_REBUILT,
    UNUSED,
    to_compute,
    walk,
)

DEFAULT = load_pipeline("default")
NODES = list(DEFAULT.nodes)


def _verdicts(**kwargs) -> dict[str, str]:
    held = kwargs.pop("held", set(NODES))
    return {name: v.verdict for name, v in walk(DEFAULT, held.__contains__, **kwargs).items()}


def test_a_held_graph_computes_nothing_and_a_rebuilt_result_alone():
    assert set(_verdicts().values()) == {CACHED}
    verdicts = walk(DEFAULT, set(NODES).__contains__, rebuild=["render"])
    assert to_compute(verdicts) == ["render"]
    assert verdicts["render"].reasons == (RESULT_REBUILT,)


def test_a_missing_node_is_computed_with_what_it_reads_that_nothing_holds():
    held = set(NODES) - {"calibration", "luminance"}
    verdicts = walk(DEFAULT, held.__contains__)
    assert to_compute(verdicts) == ["calibration", "luminance"]
    assert verdicts["calibration"].reasons == (MISSING,)


def test_nothing_held_and_one_node_wanted_computes_it_and_its_ancestors_only():
    verdicts = _verdicts(held=set(), wanted=["calibration"])
    assert [n for n, v in verdicts.items() if v == COMPUTE] == ["features", "calibration"]
    assert {v for n, v in verdicts.items() if n not in ("features", "calibration")} == {UNUSED}


def test_a_damaged_entry_counts_only_when_it_is_read():
    problems = {"features": ["features.npz does not match its checksum"]}
    assert _verdicts(damaged=problems)["features"] == CACHED  # nothing reads it
    verdicts = walk(DEFAULT, (set(NODES) - {"calibration"}).__contains__, damaged=problems)
    assert to_compute(verdicts) == ["features", "calibration"]  # calibration reads it
    assert verdicts["features"].reasons[0].startswith("damaged: features.npz")
    assert _verdicts(damaged=problems, read=["features"])["features"] == COMPUTE


def test_a_node_made_earlier_by_the_same_command_counts_as_cached():
    verdicts = walk(DEFAULT, lambda name: False, made_before={"features": "variant a"})
    assert verdicts["features"].verdict == CACHED
    assert verdicts["features"].reasons == ("computed by variant a",)
    assert to_compute(verdicts) == NODES[1:]


def _dry_computes(pairs: Path, out: Path, cache: Path, args: list[str]) -> set[str]:
    done = run_starfx("-n", "--json", *args, str(pairs), out=out, cache=cache)
    assert done.returncode == 0, done.stderr
    (pair,) = json.loads(done.stdout)["pairs"]
    return {name for name, node in pair["nodes"].items() if node["verdict"] == "would compute"}


def _run_computes(pairs: Path, out: Path, cache: Path, args: list[str]) -> set[str]:
    done = run_starfx("--quiet", *args, str(pairs), out=out, cache=cache)
    assert done.returncode == 0, done.stderr
    manifest = json.loads((out / "a.json").read_text())
    return {name for name, record in manifest["nodes"].items() if not record["cached"]}


def _change_render(pairs: Path, args: list[str]) -> None:
    args += ["--set", "render.strength=0.7"]


def _change_highlights(pairs: Path, args: list[str]) -> None:
    args += ["--set", "highlights.min_glow=0.12"]


def _change_texture(pairs: Path, args: list[str]) -> None:
    texture = pairs.parent / "my-star.png"
    shipped = Path(__file__).parents[1] / "textures" / "aperture-8.png"
    shutil.copy(shipped, texture)
    args += ["--set", f"render.texture={texture}"]


def _change_overrides(pairs: Path, args: list[str]) -> None:
    (pairs.parent / "out" / "starfx-overrides").mkdir()
    path = pairs.parent / "out" / "starfx-overrides" / "a.yaml"
    path.write_text("params:\n  render: {size_fraction: 0.25}\n")


def _change_photo(pairs: Path, args: list[str]) -> None:
    base = read_image(pairs / "a_L.png").pixels.copy()
    base[:40, :40] = 0
    write_image(pairs / "a_L.png", base)


CHANGES = {
    "a render param": (_change_render, {"render"}),
    "a highlights param": (_change_highlights, {"highlights", "color", "luminance", "render"}),
    "a new texture file": (_change_texture, {"render"}),
    "an overrides file": (_change_overrides, {"render"}),
    "the base photo replaced": (_change_photo, set(NODES)),
}


def test_the_dry_run_names_the_nodes_the_run_computes_change_by_change(demo_run, tmp_path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    out, cache = tmp_path / "out", tmp_path / "cache"
    args: list[str] = []
    assert _dry_computes(pairs, out, cache, args) == set(NODES)
    assert _run_computes(pairs, out, cache, args) == set(NODES)
    for change, (make, expected) in CHANGES.items():
        make(pairs, args)
        planned = _dry_computes(pairs, out, cache, args)
        assert planned == _run_computes(pairs, out, cache, args), change
        assert planned == expected, change
    assert _dry_computes(pairs, out, cache, args) == set(), "then all cached"


@pytest.mark.parametrize("names", [None, ["features", "calibration"], ["filtering"]])
def test_the_in_memory_api_computes_what_the_walker_names(names, monkeypatch):
    from starfx.engine.run import execution

    called: list[str] = []
    monkeypatch.setattr(
        execution, "compute_node", lambda node, inputs, files: called.append(node.name) or {}
    )
    monkeypatch.setattr(execution, "decoded_file_values", lambda node: {})
    execution.run_in_memory(DEFAULT, None, None, names)
    assert called == to_compute(walk(DEFAULT, lambda name: False, names))


def test_the_dry_run_and_the_run_agree_on_a_result_asked_for_at_another_quality(demo_run, tmp_path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for side in ("L", "R"):
        photo = read_image(copy_demo_pair(demo_run, tmp_path / "png", "a") / f"a_{side}.png")
        write_image(pairs / f"a_{side}.jpg", photo.pixels, {"Compression": "jpeg:90"})
    out, cache = tmp_path / "out", tmp_path / "cache"
    assert _run_computes(pairs, out, cache, []) == set(NODES)
    assert _dry_computes(pairs, out, cache, []) == set()
    planned = _dry_computes(pairs, out, cache, ["--quality", "70"])
    assert planned == _run_computes(pairs, out, cache, ["--quality", "70"]) == {"render"}
