"""The fast stage code against straightforward references: equal results, bit for bit.

Each test compares a faster way of computing a stage step (histograms, lookup tables, work in
windows, tiles or bands of rows) with the plain whole-image computation it replaces, on small
random inputs.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from starfx import diffraction, pixels
from starfx.pixels import full_scale, to_unit
from starfx.stages import highlights, lights, render

RNG_SEEDS = range(5)


def _random_image(rng: np.random.Generator, shape: tuple[int, ...], dtype) -> np.ndarray:
    """Random pixels over the whole range of ``dtype`` (floats: -0.1 to 1.2, so both clips act)."""
    if np.issubdtype(dtype, np.integer):
        return rng.integers(0, np.iinfo(dtype).max, shape, dtype=dtype, endpoint=True)
    return rng.uniform(-0.1, 1.2, shape).astype(dtype)


# --- percentiles and the contrast stretch ------------------------------------------------


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_histogram_percentiles_are_numpys(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        size = int(rng.integers(1, 3000))
        levels = rng.integers(0, rng.integers(1, 257), size).astype(np.uint8)
        if rng.random() < 0.5:  # dark night levels: most pixels in a few low levels
            levels = np.minimum(rng.gamma(0.5, 8.0, size), 255).astype(np.uint8)
        percents = [0.0, 0.5, 25.0, 50.0, 99.5, 100.0, *rng.uniform(0, 100, 4)]
        assert np.array_equal(
            pixels.percentiles_u8(levels, percents), np.percentile(levels, percents)
        )


def test_histogram_counts_stay_exact_past_float32s_integers():
    """OpenCV counts in float32, which stops at 2^24: a night sky of 18 M black pixels."""
    levels = np.zeros((4500, 4000), np.uint8)
    levels[:10] = 200
    counts = pixels.histogram_u8(levels)
    assert counts[0] == 4490 * 4000 and counts[200] == 40_000 and counts.sum() == levels.size


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_contrast_stretch_by_lookup_table_is_per_pixel(seed):
    rng = np.random.default_rng(seed)
    gray = np.minimum(rng.gamma(0.8, 20.0, (60, 80)), 255).astype(np.uint8)
    other = np.minimum(rng.gamma(0.8, 30.0, (60, 80)), 255).astype(np.uint8)
    for levels_of in (None, other):
        low, high = np.percentile(gray if levels_of is None else levels_of, [0.5, 99.5])
        scaled = (gray.astype(np.float32) - low) * (255.0 / (high - low))
        expected = np.clip(scaled + 0.5, 0, 255).astype(np.uint8)
        result = pixels.stretch_contrast(gray, 0.5, 99.5, levels_of=levels_of)
        assert result.dtype == np.uint8 and np.array_equal(result, expected)


# --- previews ----------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("shape", [(700, 530), (700, 530, 3)])
def test_previews_are_the_image_shrunk_then_converted(dtype, shape):
    """A gray image is repeated to RGB after the resize (``shrink``: halvings, then by area),
    then a 16-bit one converted by lookup table, a float one a block of rows at a time."""
    image = _random_image(np.random.default_rng(1), shape, dtype)
    for max_side in (1000, 333, 96):
        scale = min(1.0, max_side / max(image.shape[:2]))
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        expected = pixels.shrink(image, size) if scale < 1 else image
        if expected.ndim == 2:
            expected = expected[:, :, np.newaxis].repeat(3, axis=2)
        if dtype != np.uint8:
            expected = np.clip(to_unit(expected) * 255.0 + 0.5, 0, 255).astype(np.uint8)
        assert np.array_equal(pixels.to_preview(image, max_side), expected)


# --- highlights --------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_overexposed_mask_is_eq4_on_every_channel(dtype):
    rng = np.random.default_rng(2)
    scale = full_scale(np.dtype(dtype))
    image = _random_image(rng, (50, 60, 3), dtype)
    step = 1 if scale > 1 else 1e-7
    near_clip = (scale - rng.integers(0, 4, (50, 60, 3)) * step).astype(dtype)
    at_clip = rng.random((50, 60)) < 0.5
    image[at_clip] = near_clip[at_clip]
    if dtype == np.float32:
        image[0, :4, 0] = [np.nan, np.inf, -np.inf, 0.98]
    for clip_level in (-0.5, 0.0, 0.5, 0.98, 250 / 255, 254.5 / 255, 1.0, 1.0000001, 2.0):
        expected = np.all(image >= clip_level * scale, axis=2)
        assert np.array_equal(highlights.overexposed_mask(image, clip_level), expected)


def _regions_reference(mask: np.ndarray) -> tuple[np.ndarray, list[dict]]:
    """The whole mask labelled at once."""
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    records = []
    for label in range(1, count):
        left, top, width, height, area = (int(v) for v in stats[label])
        records.append(
            {
                "label": label,
                "x": float(centroids[label][0]),
                "y": float(centroids[label][1]),
                "area_px": area,
                "bbox": [left, top, width, height],
                "aspect": max(width, height) / min(width, height),
            }
        )
    return labels, records


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_regions_labelled_by_bands_of_rows_are_the_whole_masks(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        height, width = (int(v) for v in rng.integers(1, 200, 2))
        mask = rng.random((height, width)) < rng.uniform(0.02, 0.7)
        mask[rng.random(height) < rng.uniform(0, 0.7)] = False  # empty rows between bands
        labels, records = highlights.overexposed_regions(mask)
        expected_labels, expected_records = _regions_reference(mask)
        assert labels.dtype == np.min_scalar_type(len(expected_records))
        assert np.array_equal(labels, expected_labels)
        assert records == expected_records


def test_regions_of_a_big_mask_with_far_rows_keep_exact_centroids():
    """Centroids far down a tall map: the band's mean, moved, must round like the whole map's."""
    rng = np.random.default_rng(3)
    mask = np.zeros((5000, 300), bool)
    for top in rng.integers(0, 4990, 40):
        mask[top : top + int(rng.integers(1, 9)), rng.integers(0, 300, 30)] = True
    assert highlights.overexposed_regions(mask)[1] == _regions_reference(mask)[1]


# --- render ------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_every_integer_level_survives_both_codecs_unchanged(dtype):
    """What the tiled canvas relies on: outside every star, the image stays as it is."""
    levels = np.arange(np.iinfo(dtype).max + 1, dtype=dtype).reshape(-1, 1, 1).repeat(3, axis=2)
    assert np.array_equal(render.from_unit(to_unit(levels), levels.dtype), levels)
    assert np.array_equal(render.encode_linear(render.decode_linear(levels), levels.dtype), levels)


def test_float_pixels_through_both_codecs_lose_only_their_negatives():
    values = np.float32([-2.0, -0.0, 0.0, 1e-30, 0.5, 1.0, 7.5, np.inf, np.nan]).reshape(-1, 1, 1)
    values = values.repeat(3, axis=2)
    for back in (
        render.from_unit(to_unit(values), values.dtype),
        render.encode_linear(render.decode_linear(values), values.dtype),
    ):
        assert np.array_equal(back, np.maximum(values, 0), equal_nan=True)


def _crop(shape: tuple[int, ...], top: int, left: int, patch: np.ndarray):
    """The canvas window under a patch at (top, left) and the part of the patch over it."""
    rows = slice(max(0, top), min(shape[0], top + patch.shape[0]))
    cols = slice(max(0, left), min(shape[1], left + patch.shape[1]))
    if rows.stop <= rows.start or cols.stop <= cols.start:
        return None, None
    return (rows, cols), patch[
        rows.start - top : rows.stop - top, cols.start - left : cols.stop - left
    ]


def _eq12_reference(image, alpha, stars):
    """Eq. (12) on the whole image decoded at once, each star added as one broadcast product."""
    canvas = to_unit(image)
    for x, y, rgb in stars:
        top, left, patch = render.place_star(alpha, x, y)
        window, part = _crop(canvas.shape, top, left, patch)
        if window is not None:
            canvas[window] += part * rgb
    return render.from_unit(canvas, image.dtype)


def _random_stars(rng, shape, count, rgb_dtype=np.float32):
    """Stars anywhere on the image, some overlapping, some half or fully off it."""
    height, width = shape[:2]
    return [
        (
            float(rng.uniform(-0.3 * width, 1.3 * width)),
            float(rng.uniform(-0.3 * height, 1.3 * height)),
            rng.uniform(0, 2.5, 3).astype(rgb_dtype),
        )
        for _ in range(count)
    ]


@pytest.fixture
def small_tiles(monkeypatch):
    """Tiles a few pixels wide, so small images span many of them."""
    monkeypatch.setattr(render, "TILE_SHAPE", (7, 12))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("alpha_channels", [0, 1, 3])
def test_eq12_in_tiles_is_eq12_on_the_whole_image(small_tiles, dtype, alpha_channels):
    rng = np.random.default_rng(4)
    image = _random_image(rng, (45, 70, 3), dtype)
    shape = (21, 21, alpha_channels) if alpha_channels else (21, 21)
    alpha = rng.random(shape).astype(np.float32) * (rng.random(shape) < 0.7)
    for rgb_dtype in (np.float32, np.float64):
        stars = _random_stars(rng, image.shape, 12, rgb_dtype)
        result = render.render_stars(image, alpha, stars)
        expected = _eq12_reference(image, alpha, stars)
        assert result.dtype == image.dtype
        assert np.array_equal(result, expected, equal_nan=dtype == np.float32)


def _linear_reference(image, alpha, stars, texture_gamma):
    """render/linear on the whole image decoded at once, with one broadcast expression."""
    canvas = render.decode_linear(image)
    for x, y, rgb, peak in stars:
        light = diffraction.linear_intensity(alpha, texture_gamma)
        top, left, patch = render.place_star(light, x, y)
        window, part = _crop(canvas.shape, top, left, patch)
        if window is not None:
            star = peak * part
            canvas[window] += star * rgb + np.maximum(star - 1.0, 0.0) * (1.0 - rgb)
    return render.encode_linear(canvas, image.dtype)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_linear_light_in_tiles_is_linear_light_on_the_whole_image(small_tiles, dtype):
    rng = np.random.default_rng(5)
    image = _random_image(rng, (40, 64, 3), dtype)
    texture = rng.random((15, 15)).astype(np.float32)
    size_fraction, texture_gamma, exposure = 15 / 40, 0.6, 30000.0
    records = {"highlights": [], "color": [], "luminance": []}
    stars = []
    for x, y, _ in _random_stars(rng, image.shape, 10):
        hue, saturation, value = (float(v) for v in rng.uniform([0, 0, 0], [360, 1, 1e-4]))
        records["highlights"].append({"x": x, "y": y})
        records["color"].append({"hue_deg": hue, "saturation": saturation})
        records["luminance"].append({"luminance": value})
        colour = render.hsv_to_rgb(hue, saturation, 1.0)
        stars.append(
            (
                x,
                y,
                colour if dtype == np.float32 else render.srgb_to_linear(colour),
                exposure * value,
            )
        )
    result = render.linear(
        image,
        *({"records": r} for r in records.values()),
        texture=texture,
        texture_gamma=texture_gamma,
        size_fraction=size_fraction,
        exposure=exposure,
    )["image"]
    alpha = render.texture_alpha(texture, render.texture_size(image.shape, size_fraction))
    expected = _linear_reference(image, alpha, stars, texture_gamma)
    assert result.dtype == image.dtype
    assert np.array_equal(result, expected, equal_nan=dtype == np.float32)


def test_a_read_only_photo_is_halved_shrunk_and_made_luma_once_as_a_writable_one():
    image = _random_image(np.random.default_rng(5), (400, 600, 3), np.uint8)
    frozen = image.copy()
    frozen.flags.writeable = False
    assert pixels.halved(frozen) is pixels.halved(frozen), "kept while the photo lives"
    assert pixels.halved(image) is not pixels.halved(image)
    np.testing.assert_array_equal(pixels.halved(frozen), pixels.halved(image))
    for size in ((150, 100), (96, 64), (300, 200)):
        np.testing.assert_array_equal(pixels.shrink(frozen, size), pixels.shrink(image, size))
        assert pixels.shrink(frozen, size) is pixels.shrink(frozen, size)
    assert pixels.luma(frozen) is pixels.luma(frozen) and not pixels.luma(frozen).flags.writeable
    np.testing.assert_array_equal(pixels.luma(frozen), pixels.luma(image))


def test_same_pixels_tells_one_picture_from_two():
    image = _random_image(np.random.default_rng(6), (300, 200, 3), np.uint8)
    other = image.copy()
    assert pixels.same_pixels(image, image) and pixels.same_pixels(image, other)
    other[150, 100, 1] ^= 1  # one channel of one pixel, off the sampled rows
    assert not pixels.same_pixels(image, other)
    assert not pixels.same_pixels(image, image[:, :, :2].copy())


@pytest.mark.parametrize("scale", [255, 65535])
def test_the_white_level_rounds_every_channel_mean_and_peak_as_numpy_does(scale, monkeypatch):
    """``white_level`` rounds with OpenCV in one pass: for every mean of three 8- or 16-bit
    channels (and every peak) the levels numpy's clip-and-round gives."""
    values = np.concatenate(
        [np.arange(3 * scale + 1) / np.float32(3 * scale), np.arange(scale + 1) / np.float32(scale)]
    ).astype(np.float32)[np.newaxis]
    seen = []
    monkeypatch.setattr(lights, "percentiles_u8", lambda levels, _: seen.append(levels) or [255])
    lights.white_level(values)
    expected = np.clip(values * 255.0 + 0.5, 0, 255).astype(np.uint8)
    assert np.array_equal(seen[0], expected)
