"""Pixel helpers shared by the stages, the reports and the engine: value scales, gray
conversion and small previews."""

from __future__ import annotations

import weakref
from collections.abc import Callable

import cv2
import numpy as np

PREVIEW_MAX_SIDE = 960
_BLOCK_ROWS = 256  # rows converted at a time by to_uint8
_SAMPLED_ROWS = 97  # same_pixels compares every 97th row first


def same_pixels(first: np.ndarray, second: np.ndarray) -> bool:
    """Whether two images hold the same pixels: two photos differ in a sample of their rows
    already, so the whole comparison (30 ms at 24 MP) is for images that may be one."""
    if first is second:
        return True
    if first.shape != second.shape or first.dtype != second.dtype:
        return False
    sample = slice(None, None, _SAMPLED_ROWS)
    return np.array_equal(first[sample], second[sample]) and np.array_equal(first, second)


def full_scale(dtype: np.dtype) -> float:
    """G_max of the paper's Eq. (4): the value of a clipped channel for this pixel type."""
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max)
    return 1.0


def to_gray8(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 luma of an (H, W, 3) RGB image of any pixel type."""
    scaled = to_unit(image)
    gray = cv2.cvtColor(scaled, cv2.COLOR_RGB2GRAY)
    return np.clip(gray * 255.0 + 0.5, 0, 255).astype(np.uint8)


_EXACT_FLOAT_COUNT = 1 << 24  # calcHist counts in float32: exact up to here


def histogram_u8(levels: np.ndarray) -> np.ndarray:
    """int64 counts of the 256 levels of a uint8 array of any shape. OpenCV's histogram is
    several times faster than ``np.bincount`` (which widens every value to int64 first); it
    counts in float32, so a block of at most 2^24 values at a time keeps the counts exact."""
    flat = levels.reshape(-1, 1)
    counts = np.zeros(256, np.int64)
    for start in range(0, len(flat), _EXACT_FLOAT_COUNT):
        block = flat[start : start + _EXACT_FLOAT_COUNT]
        counts += cv2.calcHist([block], [0], None, [256], [0, 256]).ravel().astype(np.int64)
    return counts


def percentiles_u8(levels: np.ndarray, percents: list[float]) -> np.ndarray:
    """``np.percentile(levels, percents)`` (linear interpolation) of a uint8 image, from its
    histogram: exact, and without sorting millions of pixels.

    The k-th smallest level is the first whose cumulative count exceeds k; between the two
    ranks around (n - 1) p / 100, numpy's own interpolation formula, from the nearer side.
    """
    cumulative = np.cumsum(histogram_u8(levels))
    rank = (levels.size - 1) * (np.asarray(percents, np.float64) / 100)
    below = np.floor(rank)
    fraction = rank - below
    low = np.searchsorted(cumulative, below, side="right")
    high = np.searchsorted(cumulative, np.minimum(below + 1, levels.size - 1), side="right")
    span = high - low
    return np.where(fraction < 0.5, low + span * fraction, high - span * (1 - fraction))


def stretch_contrast(
    image: np.ndarray, low_percent: float, high_percent: float, levels_of: np.ndarray | None = None
) -> np.ndarray:
    """Map the ``low``-``high`` percentile range of a dark night uint8 image (gray, or RGB with
    the percentiles of all its values) linearly onto 0-255, so FAST's fixed threshold and SGM's
    penalties see the same contrast as in a daylight image.

    With ``levels_of``, the percentiles are that image's: matching a pair assumes both views
    go through one map, and a black border in one of them must not change its stretch.
    """
    low, high = percentiles_u8(
        image if levels_of is None else levels_of, [low_percent, high_percent]
    )
    return stretch_levels(image, low, high)


def stretch_levels(image: np.ndarray, low: float, high: float) -> np.ndarray:
    """A uint8 image with levels ``low``-``high`` mapped linearly onto 0-255 (clipped)."""
    if high - low < 1:
        return image
    # Computed once per level and looked up: per pixel, the same numbers.
    scaled = (np.arange(256, dtype=np.float32) - low) * (255.0 / (high - low))
    return cv2.LUT(image, np.clip(scaled + 0.5, 0, 255).astype(np.uint8))


# Immerkaer's kernel: zero on planes and ramps; on white noise of sigma, a response of 6 sigma.
NOISE_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32) / 6


def noise_level(gray: np.ndarray) -> float:
    """The standard deviation of the noise of a uint8 image, in levels: the median absolute
    response to ``NOISE_KERNEL`` [Immerkaer 1996] (the median, so edges do not count)."""
    response = cv2.filter2D(gray.astype(np.float32), -1, NOISE_KERNEL)
    return 1.4826 * float(np.median(np.abs(response)))


def to_unit(image: np.ndarray) -> np.ndarray:
    """float32 copy with full scale mapped to 1.0."""
    return image.astype(np.float32) / np.float32(full_scale(image.dtype))


def to_uint8(image: np.ndarray) -> np.ndarray:
    """uint8 of an image of any pixel type, full scale at 255, rounded (a uint8 image: a copy).
    A block of rows at a time: a float copy of a whole 24 MP photo would cost more than the
    arithmetic."""
    if image.dtype == np.uint8:
        return image.copy()
    result = np.empty(image.shape, np.uint8)
    for top in range(0, len(image), _BLOCK_ROWS):
        unit = to_unit(image[top : top + _BLOCK_ROWS])
        result[top : top + _BLOCK_ROWS] = np.clip(unit * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return result


def shrink(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The image at (width, height) ``size`` by area averaging; itself when already that size.
    Of a read-only image, kept while it lives (``derived``).

    Exact halvings come first while the image stays at least twice ``size``: OpenCV's 2 x 2
    box path is several times faster than one area resampling of a large image.
    """
    width, height = size
    if (image.shape[1], image.shape[0]) == (width, height):
        return image
    return derived(image, size, lambda: _shrunk(image, size))


def _shrunk(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    width, height = size
    while image.shape[1] >= 2 * width and image.shape[0] >= 2 * height:
        if image.shape[1] % 2 or image.shape[0] % 2:
            break  # an odd side would lose a row or column
        image = halved(image)
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def halved(image: np.ndarray) -> np.ndarray:
    """The image (even sides) at half its size by 2 x 2 area averaging; of a read-only image,
    kept while it lives (``derived``)."""
    size = (image.shape[1] // 2, image.shape[0] // 2)
    return derived(image, "half", lambda: cv2.resize(image, size, interpolation=cv2.INTER_AREA))


def luma(image: np.ndarray) -> np.ndarray:
    """(H, W) luma of an RGB image, in its pixel type (OpenCV's weights); of a read-only image,
    kept while it lives (``derived``)."""
    return derived(image, "luma", lambda: cv2.cvtColor(image, cv2.COLOR_RGB2GRAY))


# Read-only images (a run's decoded photos) -> what ``derived`` made of them, while they live:
# the stages of a pair shrink the same base photo to the same sizes and take its luma several
# times (features, calibration, their previews, disparity, filtering, the luminance preview),
# each 2 x 2 halving of 24 MP 15 to 20 ms, each luma about 10.
_DERIVED: dict[tuple[int, object], tuple[weakref.ref, np.ndarray]] = {}


def derived(image: np.ndarray, what: object, make: Callable[[], np.ndarray]) -> np.ndarray:
    """``make()``, an array made from ``image``. Of a read-only image it is made once per
    ``what`` and kept, read-only too, while the image lives."""
    if image.flags.writeable:
        return make()
    key = (id(image), what)
    kept = _DERIVED.get(key)
    if kept is not None and kept[0]() is image:
        return kept[1]
    made = make()
    made.flags.writeable = False
    _DERIVED[key] = (weakref.ref(image, lambda _: _DERIVED.pop(key, None)), made)
    return made


def to_preview(image: np.ndarray, max_side: int = PREVIEW_MAX_SIDE) -> np.ndarray:
    """(h, w, 3) uint8 picture no larger than ``max_side`` for a person to look at: shrunk
    (``shrink``, whose halves of a run's photos are shared), then brought to 8 bits.

    Always a new array: previews are drawn on, and a stage never changes its inputs.
    """
    is_gray = image.ndim == 2  # repeated to RGB last: the resize treats each channel on its own
    scale = min(1.0, max_side / max(image.shape[:2]))
    if scale < 1.0:
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        image = shrink(image, size)
    if image.dtype == np.uint16:  # each level converted once and looked up: the same numbers
        image = to_uint8(np.arange(65536, dtype=np.uint16))[image]
    elif image.dtype != np.uint8:
        image = to_uint8(image)
    if is_gray:
        return image[:, :, np.newaxis].repeat(3, axis=2)
    return image.copy()


def colorize_disparity(disparity: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 perceptual colour map of a disparity map (viridis over its 1st-99th
    percentiles), unknown in black, with a scale bar of the values in the bottom-right corner."""
    finite = np.isfinite(disparity)
    if not finite.any():
        return np.zeros((*disparity.shape, 3), np.uint8)
    low, high = np.percentile(disparity[finite], [1, 99])
    span = max(float(high - low), 1e-6)
    rgb = viridis(np.clip((np.where(finite, disparity, low) - low) / span, 0, 1))
    rgb[~finite] = 0
    titles = ["disparity px, larger = nearer"] + (["black: unknown"] if not finite.all() else [])
    draw_scale_bar(rgb, float(low), float(low) + span, titles)
    return rgb


def viridis(unit_values: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB of the viridis colour map for values in [0, 1]."""
    levels = (np.asarray(unit_values, np.float32) * 255).astype(np.uint8)
    bgr = cv2.applyColorMap(levels.reshape(-1, 1), cv2.COLORMAP_VIRIDIS)
    return bgr[:, 0, ::-1].reshape(*levels.shape, 3).copy()


_FONT = cv2.FONT_HERSHEY_SIMPLEX


def draw_scale_bar(picture: np.ndarray, low: float, high: float, titles: list[str]) -> None:
    """Draw, in place, a viridis bar from ``low`` to ``high`` with three values under it and
    ``titles`` over it, on a dark panel in the bottom-right corner of an RGB uint8 picture.

    Sizes are in units of ``max(H, W) / PREVIEW_MAX_SIDE`` so the text stays legible once the
    picture is shrunk to a preview; the panel shrinks to fit small pictures.
    """
    height, width = picture.shape[:2]
    unit = min(max(height, width) / PREVIEW_MAX_SIDE, width / 300, height / 130)
    font_scale, thickness = 0.5 * unit, max(1, round(unit))
    pad, bar_height, line_height = round(8 * unit), round(14 * unit), round(18 * unit)
    if bar_height < 3:
        return  # too small a picture to hold a readable bar
    text_width = max(cv2.getTextSize(t, _FONT, font_scale, thickness)[0][0] for t in titles)
    bar_width = max(round(220 * unit), text_width)
    panel_width = bar_width + 2 * pad
    panel_height = pad + line_height * len(titles) + bar_height + line_height + pad
    left, top = width - panel_width - pad, height - panel_height - pad
    if left < 0 or top < 0:
        return
    panel = picture[top : top + panel_height, left : left + panel_width]
    panel[:] = (panel * 0.25).astype(np.uint8)  # darkened, so the map still shows through
    white = (255, 255, 255)
    for index, title in enumerate(titles):
        baseline = pad + line_height * (index + 1) - round(5 * unit)
        cv2.putText(panel, title, (pad, baseline), _FONT, font_scale, white, thickness, cv2.LINE_AA)
    bar_top = pad + line_height * len(titles)
    panel[bar_top : bar_top + bar_height, pad : pad + bar_width] = viridis(
        np.linspace(0, 1, bar_width)
    )[np.newaxis]
    decimals = int(np.clip(2 - np.floor(np.log10(max(high - low, 1e-6))), 0, 3))
    for fraction in (0.0, 0.5, 1.0):
        label = f"{low + fraction * (high - low):.{decimals}f}"
        label_width = cv2.getTextSize(label, _FONT, font_scale, thickness)[0][0]
        x = pad + round(fraction * (bar_width - 1))
        tick_bottom = bar_top + bar_height + round(3 * unit)
        cv2.line(panel, (x, bar_top + bar_height), (x, tick_bottom), white, thickness)
        text_x = min(max(x - label_width // 2, pad), pad + bar_width - label_width)
        baseline = bar_top + bar_height + line_height
        cv2.putText(
            panel, label, (text_x, baseline), _FONT, font_scale, white, thickness, cv2.LINE_AA
        )
