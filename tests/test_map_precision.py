"""Maps are cached at 9 significant bits, and a run hands its nodes the map at that precision
whether it computed it or read it back: a result does not depend on what the cache held."""

from __future__ import annotations

import json

import numpy as np
from conftest import copy_demo_pair, run_starfx

from starfx.engine.imaging.imageio import read_image
from starfx.engine.store.artifacts import read_artifact, stored_map, write_artifact


def test_a_map_keeps_9_significant_bits_and_its_unknowns(tmp_path):
    rng = np.random.default_rng(0)
    values = rng.uniform(0.01, 900.0, (64, 64)).astype(np.float32)
    values[0, :4] = [np.nan, np.inf, -np.inf, 0.0]
    kept = stored_map(values)
    finite = np.isfinite(values)
    relative = np.abs(kept[finite] - values[finite]) / np.maximum(np.abs(values[finite]), 1e-30)
    assert relative.max() <= 2.0**-9 and relative.max() > 2.0**-12, "rounded, not truncated"
    assert np.isnan(kept[0, 0]) and kept[0, 1] == np.inf and kept[0, 2] == -np.inf
    assert np.array_equal(stored_map(kept), kept, equal_nan=True), "stored again: the same"
    path = write_artifact(tmp_path, "map", "map", values)
    assert np.array_equal(read_artifact(path, "map"), kept, equal_nan=True)


def test_a_result_is_the_same_from_a_cached_depth_map_as_from_a_computed_one(demo_run, tmp_path):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "a")
    change = ["--set", "luminance.c_intensity=1.3"]
    first = run_starfx("--quiet", str(pairs), out=tmp_path / "warm", cache=tmp_path / "c1")
    assert first.returncode == 0, first.stderr
    warm = run_starfx("--quiet", *change, str(pairs), out=tmp_path / "warm", cache=tmp_path / "c1")
    cold = run_starfx("--quiet", *change, str(pairs), out=tmp_path / "cold", cache=tmp_path / "c2")
    assert warm.returncode == cold.returncode == 0, warm.stderr + cold.stderr
    nodes = json.loads((tmp_path / "warm" / "a.json").read_text())["nodes"]
    assert nodes["filtering"]["cached"] and not nodes["luminance"]["cached"]
    assert np.array_equal(
        read_image(tmp_path / "warm" / "a.png").pixels,
        read_image(tmp_path / "cold" / "a.png").pixels,
    )
