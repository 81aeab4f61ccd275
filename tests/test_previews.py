"""Disparity previews with a scale bar, and the contact sheet ``starfx run`` writes per pair."""

from __future__ import annotations

import cv2
import numpy as np
from conftest import run_starfx

from starfx.engine.imaging.imageio import read_image
from starfx.engine.store.cache import Cache
from starfx.pixels import colorize_disparity, draw_scale_bar, viridis
from starfx.report.sheet import contact_sheet


def test_scale_bar_runs_dark_to_bright_in_the_bottom_right_corner():
    picture = np.full((600, 900, 3), 128, np.uint8)
    draw_scale_bar(picture, 2.0, 40.0, ["disparity px"])
    changed = np.any(picture != 128, axis=2)
    rows, cols = np.nonzero(changed)
    assert rows.min() > 300 and cols.min() > 450, "only the bottom-right corner is drawn on"
    darkest, brightest = viridis(np.array([0.0, 1.0]))
    at_dark = np.nonzero(np.all(picture == darkest, axis=2))
    at_bright = np.nonzero(np.all(picture == brightest, axis=2))
    assert len(at_dark[0]) and len(at_bright[0])
    assert at_dark[1].max() < at_bright[1].min(), "low values left, high values right"
    assert np.any(np.all(picture > 200, axis=2)), "white labels"


def test_scale_bar_skips_a_picture_too_small_to_read():
    picture = np.full((40, 40, 3), 128, np.uint8)
    draw_scale_bar(picture, 0.0, 1.0, ["disparity px"])
    assert np.all(picture == 128)


def test_colorized_disparity_keeps_its_colours_outside_the_bar():
    ramp = np.tile(np.linspace(0.0, 50.0, 900, dtype=np.float32), (600, 1))
    ramp[:50, :100] = np.nan
    colours = colorize_disparity(ramp)
    assert colours.shape == (600, 900, 3) and colours.dtype == np.uint8
    assert np.all(colours[:50, :100] == 0), "unknown is black"
    low, high = np.percentile(ramp[np.isfinite(ramp)], [1, 99])
    expected = viridis(np.clip((ramp[100:300] - low) / (high - low), 0, 1))
    np.testing.assert_array_equal(colours[100:300], expected)
    plain_corner = viridis(np.clip((ramp[450:, 600:] - low) / (high - low), 0, 1))
    assert not np.array_equal(colours[450:, 600:], plain_corner), "the bar is drawn there"


def test_run_writes_a_labelled_contact_sheet_of_every_preview(demo_run):
    manifest = demo_run.manifest()
    cache = Cache(demo_run.out.parent / "cache")
    made = contact_sheet(manifest)
    sheet, tiles = made.pixels, made.tiles
    written = read_image(demo_run.out / "demo.sheet.png").pixels
    np.testing.assert_array_equal(written, sheet)
    previews = [
        (node, name)
        for node, record in manifest["nodes"].items()
        for name, stored in cache.get(record["key"]).record["artifacts"].items()
        if stored["kind"] == "preview"
    ]
    assert sorted((t.preview.node, t.preview.artifact) for t in tiles) == sorted(previews)
    assert len(previews) == 10
    for tile in tiles:
        shown = sheet[tile.top : tile.top + tile.height, tile.left : tile.left + tile.width]
        resized = cv2.resize(
            tile.preview.pixels(), (tile.width, tile.height), interpolation=cv2.INTER_AREA
        )
        assert np.abs(shown.astype(int) - resized).mean() < 1, tile.preview.caption
        label = sheet[tile.top - 24 : tile.top, tile.left : tile.left + tile.width]
        assert np.any(label > 200), f"{tile.preview.caption}: a label above the tile"
    corners = {(t.left, t.top) for t in tiles}
    assert len(corners) == len(tiles), "no two tiles in one place"


def test_a_cached_rerun_leaves_the_sheet_alone(demo_run, tmp_path):
    cache = demo_run.out.parent / "cache"
    first = run_starfx("--quiet", out=tmp_path / "out", cache=cache)
    sheet = tmp_path / "out" / "demo.sheet.png"
    made = sheet.stat().st_mtime_ns
    again = run_starfx("--quiet", out=tmp_path / "out", cache=cache)
    assert first.returncode == again.returncode == 0
    assert sheet.stat().st_mtime_ns == made
    changed = run_starfx(
        "--quiet", "--set", "render.strength=0.625", out=tmp_path / "out", cache=cache
    )
    assert changed.returncode == 0 and sheet.stat().st_mtime_ns != made, "new render, new sheet"


def test_no_sheets_writes_the_result_alone_tagged_as_starfx_s(demo_run, tmp_path):
    cache = demo_run.out.parent / "cache"
    done = run_starfx("--quiet", "--no-sheets", out=tmp_path / "out", cache=cache)
    assert done.returncode == 0, done.stderr
    assert not list((tmp_path / "out").glob("*.sheet.*"))
    result = read_image(tmp_path / "out" / "demo.png")
    assert result.attributes["Software"].startswith("starfx ")
