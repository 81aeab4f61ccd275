"""The contact sheet opens with the photo before and after, at a size to look at."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from starfx.engine.imaging.imageio import read_image, write_image
from starfx.report.sheet import PHOTO_WIDTH, _jpeg_reduced, contact_sheet, photo_layout


def _shown(sheet: np.ndarray, tile) -> np.ndarray:
    return sheet[tile.top : tile.top + tile.height, tile.left : tile.left + tile.width]


def test_the_sheet_opens_with_the_photo_before_and_after(demo_run):
    manifest = demo_run.manifest()
    sheet = read_image(demo_run.out / "demo.sheet.png").pixels
    made = contact_sheet(manifest)
    np.testing.assert_array_equal(sheet, made.pixels)
    base = read_image(Path(manifest["base"])).pixels
    result = read_image(demo_run.out / "demo.png").pixels
    assert base.shape[1] <= PHOTO_WIDTH, "the demo is shown at its own size"
    before, after = made.photos
    assert (before.label, after.label) == ("before", "after")
    assert (before.width, before.height) == (after.width, after.height) == base.shape[1::-1]
    np.testing.assert_array_equal(_shown(sheet, before), base)
    np.testing.assert_array_equal(_shown(sheet, after), result)
    assert before.top == after.top and after.left > before.left, "side by side"
    for tile in made.photos:
        label = sheet[tile.top - 28 : tile.top, tile.left : tile.left + 200]
        assert np.any(label > 200), f"{tile.label}: a label above it"
    photos_end = max(tile.top + tile.height for tile in made.photos)
    assert made.tiles and all(tile.top > photos_end for tile in made.tiles), "panels after"


def test_a_large_photo_is_shrunk_to_the_photo_width(demo_run, tmp_path):
    manifest = demo_run.manifest()
    big = {}
    for name, path in (("base", manifest["base"]), ("result", manifest["output"]["path"])):
        pixels = read_image(Path(path)).pixels
        big[name] = cv2.resize(pixels, None, fx=2.5, fy=2.5, interpolation=cv2.INTER_CUBIC)
        write_image(tmp_path / f"{name}.png", big[name])
    changed = json.loads(json.dumps(manifest))
    changed["base"] = str(tmp_path / "base.png")
    changed["output"]["path"] = str(tmp_path / "result.png")
    made = contact_sheet(changed)
    for tile, name in zip(made.photos, ("base", "result"), strict=True):
        assert (tile.width, tile.height) == (PHOTO_WIDTH, 800)
        expected = cv2.resize(big[name], (PHOTO_WIDTH, 800), interpolation=cv2.INTER_AREA)
        difference = np.abs(_shown(made.pixels, tile).astype(int) - expected)
        assert difference.mean() < 1, name


def test_the_photos_a_run_holds_are_shown_without_reading_their_files(demo_run, tmp_path):
    """The worker hands the sheet the photo and the result it has in memory: shown as their
    files would be, and the files are not read (here they are gone)."""
    manifest = demo_run.manifest()
    held = {
        side: cv2.resize(read_image(Path(path)).pixels, None, fx=2.5, fy=2.5)
        for side, path in (("before", manifest["base"]), ("after", manifest["output"]["path"]))
    }
    for side, pixels in held.items():
        write_image(tmp_path / f"{side}.png", pixels)
    from_files = json.loads(json.dumps(manifest))
    from_files["base"], from_files["output"]["path"] = (
        str(tmp_path / f"{side}.png") for side in ("before", "after")
    )
    gone = json.loads(json.dumps(manifest))
    gone["base"], gone["output"]["path"] = (str(tmp_path / f"gone-{s}.png") for s in "ab")
    expected, made = contact_sheet(from_files), contact_sheet(gone, held)
    for tile, shown in zip(expected.photos, made.photos, strict=True):
        difference = np.abs(_shown(made.pixels, shown).astype(int) - _shown(expected.pixels, tile))
        assert difference.mean() < 0.5, tile.label


def test_a_failed_pair_still_shows_its_photo(demo_run):
    manifest = {**demo_run.manifest(), "status": "failed", "error": "render: disk full"}
    manifest.pop("output")
    made = contact_sheet(manifest)
    before, after = made.photos
    base = read_image(Path(manifest["base"])).pixels
    np.testing.assert_array_equal(_shown(made.pixels, before), base)
    empty = _shown(made.pixels, after).reshape(-1, 3)
    assert len(np.unique(empty, axis=0)) == 1, "no result: an empty frame"


def test_before_and_after_sit_side_by_side_unless_the_photo_is_a_panorama():
    camera = photo_layout(6000, 4000)
    assert [(t.width, t.height) for t in camera] == [(PHOTO_WIDTH, 800)] * 2
    assert camera[0].top == camera[1].top and camera[1].left > camera[0].left + PHOTO_WIDTH
    portrait = photo_layout(4000, 6000)
    assert [(t.width, t.height) for t in portrait] == [(PHOTO_WIDTH, 1800)] * 2
    assert portrait[0].top == portrait[1].top
    small = photo_layout(800, 600)
    assert [(t.width, t.height) for t in small] == [(800, 600)] * 2
    panorama = photo_layout(9000, 3000)
    assert panorama[0].left == panorama[1].left and panorama[1].top > panorama[0].top + 400


def test_a_large_turned_jpeg_is_decoded_reduced_and_shown_upright(demo_run, tmp_path):
    manifest = demo_run.manifest()
    base = read_image(Path(manifest["base"])).pixels
    stored = cv2.resize(base, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)  # 3600 x 2400
    photo = tmp_path / "turned.jpg"
    write_image(photo, stored, {"Orientation": 6, "Compression": "jpeg:95"})
    assert _jpeg_reduced(photo)[0].shape == (1200, 1800, 3), "decoded at half its size"
    changed = {**json.loads(json.dumps(manifest)), "base": str(photo)}
    made = contact_sheet(changed)
    before = made.photos[0]
    assert (before.width, before.height) == (PHOTO_WIDTH, 1800), "upright: a portrait"
    turned = np.rot90(read_image(photo).pixels, k=-1)
    expected = cv2.resize(turned, (PHOTO_WIDTH, 1800), interpolation=cv2.INTER_AREA)
    difference = np.abs(_shown(made.pixels, before).astype(int) - expected)
    assert difference.mean() < 2


def test_a_lone_shot_s_sheet_says_it_is_one(demo_run):
    """(Its depth stages keep no previews to show: ``test_lone``.)"""
    from starfx.report.sheet import _title

    manifest = demo_run.manifest()
    lone = {**manifest, "lone": True}
    assert "lone shot" in _title(lone) and "lone shot" not in _title(manifest)
