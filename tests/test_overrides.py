"""Per-pair overrides (SHOOT/starfx-overrides/NAME.yaml): honoured by every run, part of the
keys of only the nodes they change, recorded in the manifest, and a malformed file fails its
pair alone."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import copy_demo_pair, run_starfx

from starfx import load
from starfx.engine.graph.overrides import (
    LightEdit,
    PairOverrides,
    edited_highlights,
    overrides_path,
    read_overrides,
    with_light_edits,
    write_overrides,
)
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image
from starfx.engine.run.planning import plan_pair
from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.cache import Cache
from starfx.errors import ConfigError

STEREO = ("features", "calibration", "disparity", "filtering", "highlights")
LOOK = ("color", "luminance", "render")


def _star_change(result: np.ndarray, base: np.ndarray, x: float, y: float) -> float:
    """How much the result differs from the photo in a 41 px box around (x, y)."""
    left, top = round(x) - 20, round(y) - 20
    window = np.s_[max(top, 0) : top + 41, max(left, 0) : left + 41]
    return float(np.abs(result[window].astype(float) - base[window].astype(float)).mean())


@pytest.fixture(scope="module")
def shoot(demo_run, tmp_path_factory):
    """Two copies of the demo pair, run once into a shared cache."""
    root = tmp_path_factory.mktemp("overrides")
    folder = root / "shoot"
    for name in ("a", "b"):
        copy_demo_pair(demo_run, folder, name)
    first = run_starfx(str(folder), "--quiet", out=root / "out", cache=root / "cache")
    assert first.returncode == 0, first.stderr
    return root, folder, first


def _rerun(root: Path, folder: Path):
    return run_starfx(str(folder), "--quiet", out=root / "out", cache=root / "cache")


def test_a_light_turned_off_loses_its_star_and_only_the_look_nodes_recompute(shoot):
    root, folder, first = shoot
    lights = first.manifest("a")["highlights"]
    target = max(lights, key=lambda light: light["luminance"])  # the most visible star
    added = {"x": 100.0, "y": 700.0}  # a dark spot of the street, no light there
    path = root / "out" / "starfx-overrides" / "a.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "lights:\n"
        f"  - {{x: {target['x']:.1f}, y: {target['y']:.1f}, star: off}}\n"
        f"  - {{x: {added['x']}, y: {added['y']}, star: add, radius_px: 3}}\n"
        "  - {x: 5, y: 5, scale: 2}\n"
    )
    before = read_image(first.out / "a.png").pixels  # the rerun overwrites it
    try:
        again = _rerun(root, folder)
        assert again.returncode == 0, again.stderr
        manifest = again.manifest("a")
        assert {n: manifest["nodes"][n]["cached"] for n in STEREO} == dict.fromkeys(STEREO, True)
        assert {n: manifest["nodes"][n]["cached"] for n in LOOK} == dict.fromkeys(LOOK, False)
        # the edits are a node of their own, between the highlights and what reads them
        assert manifest["nodes"]["highlights+edits"]["cached"] is False
        assert all(again.cached("b").values()), "the other pair is untouched"
        assert manifest["overrides"]["file"] == str(path)
        assert manifest["overrides"]["lights"][0] == {
            "x": round(target["x"], 1),
            "y": round(target["y"], 1),
            "star": "off",
        }
        rows = manifest["highlights"]
        off = [row for row in rows if row.get("by_hand") == "off"]
        assert len(off) == 1 and off[0]["luminance"] == 0.0
        assert off[0]["rejected"] == "off by hand"
        new = [row for row in rows if row.get("by_hand") == "added"]
        assert len(new) == 1 and new[0]["luminance"] > 0
        assert new[0]["depth_source"] == "ring" and "hue_deg" in new[0]
        assert any("(5, 5): no light there" in warning for warning in manifest["warnings"])
        explained = subprocess.run(
            [sys.executable, "-m", "starfx", "inspect", str(again.out / "a.json"), "--explain"],
            capture_output=True,
            text=True,
        ).stdout
        assert "input highlights: node highlights+edits changed" in explained
        base = read_image(Path(manifest["base"])).pixels
        after = read_image(again.out / "a.png").pixels
        assert _star_change(before, base, target["x"], target["y"]) > 10
        assert _star_change(after, base, target["x"], target["y"]) < 0.2 * _star_change(
            before, base, target["x"], target["y"]
        )
        assert _star_change(after, base, added["x"], added["y"]) > 5
    finally:
        path.unlink()
    back = _rerun(root, folder)
    assert back.manifest("a")["overrides"] is None
    cached = back.cached("a")
    assert all(cached[name] for name in STEREO + ("color", "luminance")), "the earlier entries"
    assert "rebuilt" in back.manifest("a")["nodes"]["render"], "its image is only the result file"


def test_a_rejected_region_turned_on_gets_a_star(shoot):
    root, folder, first = shoot
    rejected = load(first.out / "b.json", "highlights")["rejected"]
    speck = next(region for region in rejected if region["reason"] == "too small")
    path = root / "out" / "starfx-overrides" / "b.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"lights: [{{x: {speck['x']}, y: {speck['y']}, star: on}}]\n")
    try:
        again = _rerun(root, folder)
        assert again.returncode == 0, again.stderr
        on = [row for row in again.manifest("b")["highlights"] if row.get("by_hand") == "on"]
        assert len(on) == 1 and on[0]["luminance"] > 0 and on[0]["rejected"] is None
    finally:
        path.unlink()


def test_a_malformed_override_file_fails_only_its_pair_in_one_line(shoot):
    root, folder, _ = shoot
    path = root / "out" / "starfx-overrides" / "b.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("lights:\n  - {x: 10, y: 20, star: maybe}\n")
    try:
        again = _rerun(root, folder)
    finally:
        path.unlink()
    assert again.returncode == 1
    manifest = again.manifest("b")
    assert manifest["status"] == "failed"
    assert manifest["error"] == (
        f"{path}: lights[0]: star must be one of on, off, add, got 'maybe'"
    )
    assert again.manifest("a")["status"] == "ok"
    assert str(path) in again.stderr and "Traceback" not in again.stderr


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("lights: [{x: 1}]", "lights[0]: needs x and y"),
        ("lights: [{x: 1, y: 2}]", "lights[0]: says nothing"),
        ("lights: [{x: 1, y: 2, scale: -1}]", "lights[0]: scale must be a positive number"),
        ("lights: [{x: 1e300, y: 2, star: off}]", "lights[0]: x is at most 1000000, got 1e+300"),
        ("lights: [{x: 1, y: 2, star: add, radius_px: 1e300}]", "radius_px is at most 1000"),
        ("lights: [{x: 1, y: 2, scale: 1e9}]", "lights[0]: scale is at most 100,"),
        ("lights: [{x: 1, y: 2, star: off, size: 3}]", "lights[0]: a light is"),
        ("lights: {x: 1}", "'lights' is a list"),
        ("params: [1]", "'params' maps node names"),
        ("colour: red", "overrides are a mapping of 'params' and 'lights'"),
        ("lights: [x: 1", "invalid YAML in the overrides"),
        ("lights: []\nlights: [{x: 1, y: 2, star: off}]", ":2: duplicate key 'lights'"),
        (
            "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
            + "".join(
                f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)},"
                f" *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n"
                for i in range(6)
            ),
            "expands to over",
        ),
    ],
)
def test_each_malformed_file_is_named_with_its_problem(tmp_path, text, problem):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as raised:
        read_overrides(path)
    message = str(raised.value)
    assert message.startswith(str(path)) and problem in message and "\n" not in message


def test_overrides_read_numbers_as_pipeline_files_do(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("params:\n  render: {strength: 7e-1}\nlights: [{x: 1, y: 2, scale: 2E0}]\n")
    overrides = read_overrides(path)
    assert overrides.params == {"render": {"strength": 0.7}}
    assert overrides.lights[0].scale == 2.0


def OVERRIDES(tmp_path: Path) -> Path:  # noqa: N802 - the tests' overrides folder
    return tmp_path / "out" / "starfx-overrides"


def _plans(demo_run, tmp_path, params=None, lights=()):
    folder = copy_demo_pair(demo_run, tmp_path / "shoot", "p")
    pair = discover_pairs([folder]).pairs[0]
    pipeline, cache = load_pipeline("default"), Cache(tmp_path / "cache")
    plain = plan_pair(pair, pipeline, cache, OVERRIDES(tmp_path))
    write_overrides(
        PairOverrides(overrides_path(OVERRIDES(tmp_path), pair), params or {}, lights), pair.name
    )
    return plain, plan_pair(pair, pipeline, cache, OVERRIDES(tmp_path))


def test_override_params_change_the_keys_of_their_node_and_those_after(demo_run, tmp_path):
    plain, tuned = _plans(demo_run, tmp_path, params={"luminance": {"c_intensity": 2.0}})
    changed = {name for name in plain.pipeline.nodes if plain.keys[name] != tuned.keys[name]}
    assert changed == {"luminance", "render"}
    assert tuned.pipeline.nodes["luminance"].params["c_intensity"] == 2.0


def test_an_override_param_the_node_lacks_fails_the_pair_naming_the_file(demo_run, tmp_path):
    _, tuned = _plans(demo_run, tmp_path, params={"render": {"sise_fraction": 0.2}})
    assert tuned.error.startswith(str(OVERRIDES(tmp_path) / "p.yaml:"))
    assert "unknown param 'sise_fraction'" in tuned.error and "did you mean" in tuned.error


def test_params_of_another_implementation_are_left_out_with_a_line(demo_run, tmp_path):
    params = {"highlights": {"min_glow": 0.3, "min_radius_px": 2.5}}
    pair = discover_pairs([copy_demo_pair(demo_run, tmp_path / "shoot", "p")]).pairs[0]
    folder = OVERRIDES(tmp_path)
    write_overrides(PairOverrides(overrides_path(folder, pair), params), pair.name)
    cache = Cache(tmp_path / "cache")
    tuned = plan_pair(pair, load_pipeline("default"), cache, folder)
    assert tuned.error is None and tuned.left_out == ()
    assert tuned.pipeline.nodes["highlights"].params["min_glow"] == 0.3
    paper = plan_pair(pair, load_pipeline("paper"), cache, folder)
    assert paper.error is None
    assert paper.pipeline.nodes["highlights"].params["min_radius_px"] == 2.5, "a shared param"
    (line,) = paper.left_out
    path = overrides_path(folder, pair)
    assert line == f"{path}: highlights.min_glow is no param of highlights/paper, left out"
    write_overrides(PairOverrides(path, {"sharpen": {"amount": 1.0}}), pair.name)
    lacking = plan_pair(pair, load_pipeline("default"), cache, folder)
    assert lacking.error is None and lacking.keys == _keys_without_overrides(pair, cache, folder)
    assert lacking.left_out == (
        f"{overrides_path(folder, pair)}: no node 'sharpen' in this pipeline, its params left out",
    )


def _keys_without_overrides(pair, cache, folder):
    """The pair's keys with its overrides file moved away for the moment."""
    path = overrides_path(folder, pair)
    kept = path.read_bytes()
    path.unlink()
    try:
        return plan_pair(pair, load_pipeline("default"), cache, folder).keys
    finally:
        path.write_bytes(kept)


def test_a_compare_variant_without_an_override_s_param_still_runs_the_pair(demo_run, tmp_path):
    folder = copy_demo_pair(demo_run, tmp_path / "shoot", "p")
    pair = discover_pairs([folder]).pairs[0]
    tuned = tmp_path / "tuned"  # named with --overrides
    write_overrides(
        PairOverrides(overrides_path(tuned, pair), {"highlights": {"min_glow": 0.2}}), "p"
    )
    out = tmp_path / "compare"
    command = [sys.executable, "-m", "starfx", "compare", str(folder), "-p", "default"]
    command += ["-p", "paper", "-o", str(out), "--cache", str(tmp_path / "cache")]
    command += ["--overrides", str(tuned)]
    done = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "highlights.min_glow is no param of highlights/paper, left out" in done.stderr
    variants = json.loads((out / "compare.json").read_text())["pairs"]["p"]["variants"]
    assert {name: variant["status"] for name, variant in variants.items()} == {
        "default": "ok",
        "paper": "ok",
    }


def test_written_overrides_read_back_the_same(tmp_path):
    lights = (LightEdit(10.5, 20.0, "off"), LightEdit(3.0, 4.0, None, 1.5))
    written = PairOverrides(tmp_path / "o" / "p.yaml", {"render": {"strength": 1.5}}, lights)
    write_overrides(written, "p")
    assert read_overrides(written.path) == written
    assert written.path.read_text().startswith("# starfx overrides for the pair p")
    write_overrides(PairOverrides(written.path), "p")
    assert not written.path.exists(), "no edits left: no file"


def test_an_edit_names_the_nearest_light_within_its_radius():
    highlights = {
        "records": [
            {"x": 10.0, "y": 10.0, "radius_px": 2.0, "bbox": [8, 8, 5, 5]},
            {"x": 16.0, "y": 10.0, "radius_px": 2.0, "bbox": [14, 8, 5, 5]},
        ],
        "rejected": [],
    }
    edited, unmatched = edited_highlights(
        highlights, (LightEdit(15.0, 10.0, "off"), LightEdit(40.0, 40.0, "off"))
    )
    assert [r.get("by_hand") for r in edited["records"]] == [None, "off"]
    assert unmatched == ["override at (40, 40): no light there"]
    assert "by_hand" not in highlights["records"][1], "the node's own outputs are not changed"


def test_the_overrides_folder_is_no_input_folder(demo_run, tmp_path):
    folder = copy_demo_pair(demo_run, tmp_path / "shoot", "p")
    (folder / "starfx-overrides").mkdir()
    shutil.copy(folder / "p_L.png", folder / "starfx-overrides" / "stray.png")
    discovery = discover_pairs([folder])
    assert [pair.name for pair in discovery.pairs] == ["p"]
    assert not discovery.unpaired


def test_an_overrides_file_is_said_by_run_dry_run_and_compare(demo_run, tmp_path):
    """It decides over every pipeline: the console, the dry run and compare.html say so."""
    folder = copy_demo_pair(demo_run, tmp_path / "shoot", "p")
    pair = discover_pairs([folder]).pairs[0]
    lights = (LightEdit(100.0, 100.0, "off"),)
    path = overrides_path(OVERRIDES(tmp_path), pair)
    write_overrides(PairOverrides(path, {"render": {"strength": 1.4}}, lights), "p")
    cache = tmp_path / "cache"
    done = run_starfx(str(folder), "--quiet", out=tmp_path / "out", cache=cache)
    assert done.returncode == 0, done.stderr
    said = f"starfx: p: its overrides file {path} sets params render.strength and 1 light edits"
    assert said in done.stderr
    dry = run_starfx("-n", str(folder), "-p", "star-filter", out=tmp_path / "out", cache=cache)
    assert f"p  {said[len('starfx: p: ') :]}" in dry.stdout
    out = tmp_path / "compare"
    command = [sys.executable, "-m", "starfx", "compare", str(folder), "-p", "default"]
    command += ["-p", "star-filter", "-o", str(out), "--cache", str(cache)]
    command += ["--overrides", str(path.parent)]
    done = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert str(path) in (out / "compare.html").read_text()


def test_light_edits_are_a_node_after_each_node_of_lights_and_its_readers_read_it():
    pipeline = load_pipeline("default")
    assert with_light_edits(pipeline, ()) is pipeline
    edited = with_light_edits(pipeline, (LightEdit(10.0, 20.0, "off"),))
    names = list(edited.nodes)
    assert names.index("highlights+edits") == names.index("highlights") + 1
    edits = edited.nodes["highlights+edits"]
    assert edits.inputs == {"highlights": "highlights"}
    assert edits.params["lights"] == [{"x": 10, "y": 20, "star": "off"}]
    readers = [
        name for name, node in pipeline.nodes.items() if "highlights" in node.inputs.values()
    ]
    assert readers and all(
        edited.nodes[name].inputs["highlights"] == "highlights+edits" for name in readers
    )
    # the engine knows no stage by name: a node's implementation says its records are lights
    paper = with_light_edits(load_pipeline("paper"), (LightEdit(1.0, 1.0, "on"),))
    assert "highlights+edits" in paper.nodes


def test_overrides_are_read_beside_the_results_and_no_overrides_ignores_them(demo_run, tmp_path):
    folder = copy_demo_pair(demo_run, tmp_path / "shoot", "p")
    pair = discover_pairs([folder]).pairs[0]
    out, cache = tmp_path / "out", tmp_path / "cache"
    stray = overrides_path(folder / "starfx-overrides", pair)  # where no run looks
    write_overrides(PairOverrides(stray, {"render": {"strength": 1.3}}), "p")
    done = run_starfx(str(folder), "--quiet", out=out, cache=cache)
    assert done.returncode == 0, done.stderr
    manifest = json.loads((out / "p.json").read_text())
    assert manifest["overrides"] is None
    said = f"{stray}: not read; this run reads overrides from {OVERRIDES(tmp_path)}"
    assert any(warning.startswith(said) for warning in manifest["warnings"])
    OVERRIDES(tmp_path).mkdir()
    stray.rename(overrides_path(OVERRIDES(tmp_path), pair))
    done = run_starfx(str(folder), "--quiet", out=out, cache=cache)
    manifest = json.loads((out / "p.json").read_text())
    assert manifest["overrides"]["params"] == {"render": {"strength": 1.3}}
    assert not manifest["nodes"]["render"]["cached"]
    done = run_starfx(str(folder), "--quiet", "--no-overrides", out=out, cache=cache)
    manifest = json.loads((out / "p.json").read_text())
    assert manifest["overrides"] is None and manifest["nodes"]["render"]["params"]["strength"] == 1
    assert done.returncode == 0 and "overrides file" not in done.stderr
