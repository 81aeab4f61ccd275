"""``starfx run -n``: its verdicts are what the real run then does, with the right reasons."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import copy_demo_pair, run_starfx

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.engine.run.planning import plan_pair
from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.cache import Cache
from starfx.report.dryrun import dry_run, format_dry_run


def _dry(pairs: Path, out: Path, cache: Path, *args: str) -> dict:
    done = run_starfx("-n", "--json", *args, str(pairs), out=out, cache=cache)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _verdicts(document: dict) -> dict[tuple[str, str], bool]:
    return {
        (pair["pair"], name): node["verdict"] == "would compute"
        for pair in document["pairs"]
        for name, node in pair["nodes"].items()
    }


def _computed(out: Path, names: list[str]) -> dict[tuple[str, str], bool]:
    found = {}
    for name in names:
        manifest = json.loads((out / f"{name}.json").read_text())
        found.update({(name, node): not r["cached"] for node, r in manifest["nodes"].items()})
    return found


@pytest.mark.slow  # tests/test_walk.py checks the same agreement by default
def test_a_dry_run_of_a_half_cached_shoot_names_what_the_run_computes(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    out, cache = tmp_path / "out", tmp_path / "cache"
    first = run_starfx("--quiet", str(pairs), out=out, cache=cache)
    assert first.returncode == 0, first.stderr
    # A second pair with an edited base (a different photo), and a new render param.
    base = read_image(pairs / "a_L.png").pixels.copy()
    base[:40, :40] = 0
    write_image(pairs / "b_L.png", base)
    shutil.copy(pairs / "a_R.png", pairs / "b_R.png")
    before = sorted(p.name for p in out.rglob("*"))

    document = _dry(pairs, out, cache, "--set", "render.strength=0.7")
    assert sorted(p.name for p in out.rglob("*")) == before, "a dry run writes nothing"
    nodes = {pair["pair"]: pair["nodes"] for pair in document["pairs"]}
    assert [n for n, v in nodes["a"].items() if v["verdict"] != "cached"] == ["render"]
    assert nodes["a"]["render"]["reasons"] == ["param strength: 1.0 -> 0.7"]
    assert all(v["verdict"] == "would compute" for v in nodes["b"].values())
    computed = 1 + len(nodes["b"])
    assert document["total"] == {
        "pairs": 2,
        "would_fail": 0,
        "would_compute": computed,
        "cached": 7,
    }

    run = run_starfx("--quiet", "--set", "render.strength=0.7", str(pairs), out=out, cache=cache)
    assert run.returncode == 0, run.stderr
    assert _computed(out, ["a", "b"]) == _verdicts(document)

    # Pair b again, its base edited once more: every node that reads the base, and what
    # follows, is recomputed because its input changed.
    base[:40, :40] = 255
    write_image(pairs / "b_L.png", base)
    edited = _dry(pairs, out, cache, "--set", "render.strength=0.7")
    b_nodes = next(p["nodes"] for p in edited["pairs"] if p["pair"] == "b")
    assert any(
        "input base: base image content changed" in r for r in b_nodes["features"]["reasons"]
    )
    assert all(
        v["verdict"] == "cached"
        for p in edited["pairs"]
        if p["pair"] == "a"
        for v in p["nodes"].values()
    )
    again = run_starfx("--quiet", "--set", "render.strength=0.7", str(pairs), out=out, cache=cache)
    assert again.returncode == 0, again.stderr
    assert _computed(out, ["a", "b"]) == _verdicts(edited)


def test_a_damaged_entry_the_run_reads_is_named_and_recomputed(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    out, cache = tmp_path / "out", tmp_path / "cache"
    assert run_starfx("--quiet", str(pairs), out=out, cache=cache).returncode == 0
    manifest = json.loads((out / "a.json").read_text())
    records = Path(manifest["nodes"]["highlights"]["artifacts"]["records"])
    records.write_text(records.read_text().replace("1", "2", 1))  # same size, other bytes

    document = _dry(pairs, out, cache)
    highlights = document["pairs"][0]["nodes"]["highlights"]
    assert highlights["verdict"] == "would compute"
    assert highlights["reasons"][0].startswith("damaged:")
    assert run_starfx("--quiet", str(pairs), out=out, cache=cache).returncode == 0
    assert _computed(out, ["a"]) == _verdicts(document)
    assert np.array_equal(
        read_image(out / "a.png").pixels, read_image(demo_run.out / "demo.png").pixels
    )


def test_a_dry_run_of_compare_counts_what_an_earlier_variant_computes(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    (tmp_path / "strong.yaml").write_text(
        "extends: default\nnodes:\n  render:\n    params: {strength: 1.6}\n"
    )
    command = [
        sys.executable, "-m", "starfx", "compare", "-p", "default", "-p", "strong.yaml",
        str(pairs), "-o", str(tmp_path / "out"), "--cache", str(tmp_path / "cache"), "--quiet",
    ]  # fmt: skip
    dry = subprocess.run([*command, "-n", "--json"], capture_output=True, text=True, cwd=tmp_path)
    assert dry.returncode == 0, dry.stderr
    document = json.loads(dry.stdout)
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()
    first, second = ({p["pair"]: p["nodes"] for p in v["pairs"]}["a"] for v in document["variants"])
    assert all(v["verdict"] == "would compute" for v in first.values())
    later = [n for n, v in second.items() if v["verdict"] == "would compute"]
    assert later == ["render"]
    assert second["features"]["reasons"] == ["computed by variant default"]

    done = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for variant, verdicts in zip(("default", "strong"), (first, second), strict=True):
        manifest = json.loads((tmp_path / "out" / variant / "a.json").read_text())
        computed = {n: not r["cached"] for n, r in manifest["nodes"].items()}
        assert computed == {n: v["verdict"] == "would compute" for n, v in verdicts.items()}


def test_a_pair_that_cannot_be_read_is_planned_to_fail_alone(demo_run, tmp_path: Path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    copy_demo_pair(demo_run, pairs, "b")
    found = discover_pairs([pairs]).pairs
    (pairs / "b_R.png").unlink()  # gone between finding the pairs and planning them
    pipeline, cache = load_pipeline("default"), Cache(tmp_path / "cache")
    plans = [plan_pair(pair, pipeline, cache) for pair in found]
    assert [plan.error for plan in plans] == [
        None,
        f"{pairs / 'b_R.png'}: cannot read (No such file or directory)",
    ]
    document = dry_run(plans, pipeline, cache, tmp_path / "out")
    assert document["total"]["would_fail"] == 1
    assert "b  would fail: " in format_dry_run(document)


def test_a_dry_run_of_the_demo_before_any_run_names_what_it_computes(demo_run, tmp_path: Path):
    """No demo pair in OUT yet: the dry run plans the pair the run would write, writing none."""
    out, cache = tmp_path / "out", tmp_path / "cache"
    fresh = _dry_demo(out, cache)
    assert set(fresh.values()) == {"would compute"} and len(fresh) == 8
    assert not out.exists() and not cache.exists()
    # demo_run's cache holds the demo's nodes; the result image is kept only in its own OUT
    warm = _dry_demo(out, demo_run.out.parent / "cache")
    assert {node for node, verdict in warm.items() if verdict != "cached"} == {"render"}


def _dry_demo(out: Path, cache: Path) -> dict[str, str]:
    done = run_starfx("-n", "--json", out=out, cache=cache)
    assert done.returncode == 0, done.stderr
    (pair,) = json.loads(done.stdout)["pairs"]
    assert pair["pair"] == "demo"
    return {name: node["verdict"] for name, node in pair["nodes"].items()}
