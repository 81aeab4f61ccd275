"""Lone shots: a photo that pairs with nothing runs without depth, its manifest says so, and
``--lone skip`` leaves it out as before."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_starfx

from starfx import load
from starfx.commands.run import say_outcome
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.registry import DEPTH_STAGES
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.engine.run.planning import NO_MATCH_KEY, PairFiles, plan_pair
from starfx.engine.run.sources import PairSources
from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.cache import Cache
from starfx.report.sheet import contact_sheet
from starfx.stages import features
from starfx.stages.filtering import full_size_disparity
from starfx.synthetic import night_scene

SIZE = (640, 416)  # small: the whole run of a lone shot takes a fraction of a second


@pytest.fixture(scope="module")
def scene():
    return night_scene(*SIZE)


def _lone_folder(scene, folder: Path, name: str = "night.png") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    write_image(folder / name, scene.base)
    return folder


def test_a_lone_image_renders_stars_and_its_manifest_says_lone(scene, tmp_path: Path):
    image = _lone_folder(scene, tmp_path / "in") / "night.png"
    run = run_starfx(str(image), out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    assert "starfx: 0 pairs, 1 lone shot, 0 images skipped" in run.stderr
    assert "starfx: 1 of 1 (0 pairs, 1 lone shot) rendered into" in run.stderr
    manifest = run.manifest("night")
    assert (manifest["status"], manifest["lone"], manifest["match"]) == ("ok", True, None)
    assert manifest["base"] == str(image.resolve())
    assert manifest["paired_by"] == "lone shot: the only image named"
    assert manifest["warnings"][0] == (
        "a lone shot (no match image: the only image named): stars sized from each light's own"
        " evidence, without depth"
    )
    assert not any(w.startswith("calibration:") for w in manifest["warnings"])  # said once
    assert manifest["nodes"]["highlights"]["impl"] == "light-sources"  # the lone changes
    assert "night: warning: a lone shot (no match image" in run.stderr
    # No depth: the calibration fell back, every light sized from its own evidence.
    calibration = json.loads(
        (Path(manifest["nodes"]["calibration"]["artifacts"]["summary"])).read_text()
    )
    assert calibration["ok"] is False
    filtered = full_size_disparity(load(run.out / "night.json", "filtering"), scene.base)
    assert filtered.shape == scene.base.shape[:2] and not np.isfinite(filtered).any()
    stars = [h for h in manifest["highlights"] if h.get("luminance")]
    assert len(stars) >= 3
    assert all(h["disparity"] is None and h["depth_fallback"] for h in stars)
    # The stars are drawn: around the lights the result is brighter than the photo.
    result = read_image(run.out / "night.png").pixels.astype(np.int32)
    photo = scene.base.astype(np.int32)
    assert result.shape == photo.shape
    raised = result.sum(axis=2) - photo.sum(axis=2)

    def drawn(star: dict) -> bool:
        x, y = round(star["x"]), round(star["y"])
        return (raised[max(0, y - 25) : y + 26, max(0, x - 25) : x + 26] > 30).sum() > 20

    assert drawn(max(stars, key=lambda star: star["luminance"]))
    assert sum(map(drawn, stars)) >= 3
    summary = json.loads((run.out / "run.json").read_text())
    assert summary["pairs"]["night"]["status"] == "ok"
    assert summary["pairs"]["night"]["lone"] is True
    assert summary["skipped"] == {}
    # inspect and a rerun take it as a pair: every node cached.
    inspected = subprocess.run(
        [sys.executable, "-m", "starfx", "inspect", str(run.out / "night.json")],
        capture_output=True,
        text=True,
    )
    assert inspected.stdout.startswith("lone shot night: ok"), inspected.stdout
    again = run_starfx(str(image), "--quiet", out=tmp_path / "out", cache=tmp_path / "cache")
    assert again.returncode == 0 and all(again.cached("night").values())


def test_a_lone_shot_keeps_no_depth_previews_and_shares_no_entry_with_two_copies(
    scene, tmp_path: Path
):
    """A lone shot's depth stages would preview the photo matched with itself and maps of
    unknown depth: its cache keeps none of those, and its sheet shows none. A pair of two
    files of the same picture is no lone shot: it computes its own depth nodes (warned that
    the two are one picture) rather than take the lone shot's, and keeps their previews."""
    image = _lone_folder(scene, tmp_path / "in") / "night.png"
    cache = tmp_path / "cache"
    lone = run_starfx(str(image), "--quiet", out=tmp_path / "out", cache=cache)
    assert lone.returncode == 0, lone.stderr

    def previews(manifest: dict) -> set[str]:
        return {
            name
            for name, record in manifest["nodes"].items()
            if any(artifact.endswith("preview") for artifact in record["artifacts"])
        }

    kept = previews(lone.manifest("night"))
    assert {"highlights", "render"} <= kept and not kept & set(DEPTH_STAGES)
    assert {tile.preview.node for tile in contact_sheet(lone.manifest("night")).tiles} == kept
    copies = tmp_path / "copies"
    copies.mkdir()
    for side in "LR":
        (copies / f"night_{side}.png").write_bytes(image.read_bytes())
    pair = run_starfx(str(copies), "--quiet", out=tmp_path / "copies-out", cache=cache)
    manifest = pair.manifest("night")
    assert manifest["lone"] is False and not any(pair.cached("night").values())
    same = "calibration: the match image is the same picture as the base: no parallax; stars"
    assert f"{same} are sized without depth" in manifest["warnings"]
    assert previews(manifest) == kept | set(DEPTH_STAGES)


def test_a_folder_mixing_a_pair_and_a_lone_shot_runs_both(scene, demo_run, tmp_path: Path):
    shoot = _lone_folder(scene, tmp_path / "shoot")
    for side in ("base", "match"):
        pixels = read_image(demo_run.manifest()[side]).pixels
        write_image(shoot / f"street_{'L' if side == 'base' else 'R'}.png", pixels)
    run = run_starfx(str(shoot), out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    assert "starfx: 1 pair (1 by names), 1 lone shot, 0 images skipped" in run.stderr
    assert re.search(r"2/2 \[.*(result/s|s/result)\]", run.stderr), "a pair and a shot"
    pair, lone = run.manifest("street"), run.manifest("night")
    assert (pair["status"], pair["lone"], pair["match"]) == (
        "ok",
        False,
        str(shoot / "street_R.png"),
    )
    assert (lone["status"], lone["lone"], lone["match"]) == ("ok", True, None)
    assert lone["paired_by"] == "lone shot: its name has no side (NAME_L / NAME_R)"
    assert not any("lone shot" in warning for warning in pair["warnings"])
    summary = json.loads((run.out / "run.json").read_text())
    assert {name: entry["lone"] for name, entry in summary["pairs"].items()} == {
        "night": True,
        "street": False,
    }
    # --lone skip: the old behaviour, the lone shot skipped with why.
    skipping = run_starfx(
        str(shoot), "--lone", "skip", out=tmp_path / "out2", cache=tmp_path / "cache"
    )
    assert skipping.returncode == 0, skipping.stderr
    assert f"starfx: skipped {shoot / 'night.png'}: its name has no side" in skipping.stderr
    assert "starfx: 1 pair (1 by names), 0 lone shots, 1 image skipped" in skipping.stderr
    assert sorted(p.name for p in (tmp_path / "out2").glob("*.json")) == ["run.json", "street.json"]
    summary = json.loads((tmp_path / "out2" / "run.json").read_text())
    assert list(summary["pairs"]) == ["street"]
    assert summary["skipped"] == {
        str(shoot / "night.png"): "its name has no side (NAME_L / NAME_R)"
    }


def test_lone_skip_with_nothing_paired_is_the_old_refusal(scene, tmp_path: Path):
    folder = _lone_folder(scene, tmp_path / "in")
    for command in ("run", "compare", "pairs", "tune"):
        extra = ["-p", "default", "-p", "star-filter"] if command == "compare" else []
        done = subprocess.run(
            [sys.executable, "-m", "starfx", command, str(folder), "--lone", "skip", *extra],
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
        assert done.returncode == 2, (command, done.stderr)
        assert done.stderr.strip().splitlines()[-1] == (
            f"starfx: error: {folder}: no stereo pairs found (NAME_L/NAME_R images, shots a"
            " moment apart, or a pairs.csv); night.png: the only image in its folder"
        ), command
    done = subprocess.run(
        [sys.executable, "-m", "starfx", "run", str(folder), "--lone", "never"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 2
    assert "argument --lone: 'never': choose run or skip" in done.stderr


def test_compare_takes_a_lone_shot_as_a_pair(scene, tmp_path: Path):
    folder = _lone_folder(scene, tmp_path / "in")
    done = subprocess.run(
        [sys.executable, "-m", "starfx", "compare", str(folder), "-p", "default", "-p"]
        + ["star-filter", "-o", str(tmp_path / "ab"), "--cache", str(tmp_path / "cache")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    document = json.loads((tmp_path / "ab" / "compare.json").read_text())
    assert list(document["pairs"]) == ["night"]
    for variant in ("default", "star-filter"):
        manifest = json.loads((tmp_path / "ab" / variant / "night.json").read_text())
        assert manifest["status"] == "ok" and manifest["lone"] is True
    assert (tmp_path / "ab" / "compare.html").is_file()


def test_a_lone_shot_is_decoded_hashed_and_detected_once(scene, tmp_path: Path, monkeypatch):
    """One file: one decode, the same array as base and match, and ORB run once on it."""
    (pair,) = discover_pairs([_lone_folder(scene, tmp_path / "in")]).pairs
    pipeline = load_pipeline("default")
    cache = Cache(tmp_path / "cache")
    plan = plan_pair(pair, pipeline, cache)
    assert plan.keys["match"] == NO_MATCH_KEY != plan.keys["base"]
    from starfx.engine.run import sources as sources_module

    decoded = []
    read = sources_module.read_image
    monkeypatch.setattr(
        sources_module, "read_image", lambda path, *rest: decoded.append(path) or read(path, *rest)
    )
    images = PairSources(pair, PairFiles(), cache, plan.keys, plan.stamps)
    images.prefetch({"base", "match"})
    assert images.pixels("match") is images.pixels("base")
    assert decoded == [pair.base]
    detected = []
    detect = features.detect_orb
    monkeypatch.setattr(
        features, "detect_orb", lambda gray, *rest: detected.append(gray) or detect(gray, *rest)
    )
    base = images.pixels("base")
    alone = features.orb(base, images.pixels("match"))
    copy = features.orb(base, base.copy())  # identical, not the same array: the same
    assert detected == [], "nothing to match: no keypoints detected"
    for name in ("base_keypoints", "base_descriptors", "match_keypoints", "match_descriptors"):
        assert len(alone[name]) == 0 and np.array_equal(copy[name], alone[name]), name
    assert len(features.orb(base, base[:, ::-1])["base_keypoints"]) > 100  # a pair: detected
    assert len(detected) == 2


def test_photos_without_capture_times_each_render_as_a_lone_shot(scene, tmp_path: Path):
    """Two views without EXIF in one folder: nothing says they are a pair, so each gets its own
    result instead of one result with the other's depth."""
    shoot = tmp_path / "exported"
    shoot.mkdir()
    write_image(shoot / "harbour.png", scene.base)
    write_image(shoot / "street.png", scene.match)
    run = run_starfx(str(shoot), out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    assert "starfx: 0 pairs, 2 lone shots, 0 images skipped" in run.stderr
    assert re.search(r"2/2 \[.*(shot/s|s/shot)\]", run.stderr), "the bar counts shots"
    for name in ("harbour", "street"):
        manifest = run.manifest(name)
        assert (manifest["status"], manifest["lone"]) == ("ok", True)
        assert manifest["paired_by"].startswith("lone shot: no capture time to pair it by")
        assert manifest["warnings"][0].startswith("a lone shot (no match image: no capture time")
        assert (run.out / f"{name}.png").is_file()
    # Why they are lone is said once for both, each manifest keeping its own warning.
    assert run.stderr.count("warning: a lone shot") == 1
    assert "starfx: harbour, street: warning: a lone shot (no match image: no capture" in run.stderr


def test_a_warning_many_pairs_share_is_said_once_naming_the_first_three(capsys):
    shared, own = "a lone shot (no match image: the only image in its folder)", "calibration: x"
    manifests = [
        {"pair": f"p{index}", "status": "ok", "warnings": [shared] + [own] * (index == 4)}
        for index in range(6)
    ]
    assert say_outcome(manifests, [], "v/") == 0
    assert capsys.readouterr().err.splitlines() == [
        f"starfx: v/p0, v/p1, v/p2 and 3 more: warning: {shared}",
        f"starfx: v/p4: warning: {own}",
    ]
