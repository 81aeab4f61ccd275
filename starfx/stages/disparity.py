"""Stage 3, disparity: SGM on the rectified pair, mapped back to the base image by H_b^-1 (Sect. 3).

Disparity is reported with "larger = nearer": when the rectified matches say the match camera
sits to the left (base x < match x), both views are mirrored for the matcher and back.

A disparity is kept only where it is trusted: the matcher accepted it, away from the ends of
the search range, a second matcher run from the match view agrees within ``lr_tolerance_px``
(the left-right check, which removes occlusions and false matches), and it points into the
part of the rectified match image that holds pixels of the match photo. Unknown stays NaN:
filling is the filtering stage's job.

The search range is the inlier matches' spread with a margin, widened toward near by a
coarse pass (``coarse_span``) for near content that has no features.

Large pairs are matched at a working size (``working_max_side_px`` on the longer side): SGM's
cost grows with the pixel count times the disparity range, about the cube of the scale, while
the depth order it finds hardly changes. Both maps stay at the working size, in full-size
pixels; the filtering stage brings the disparity to the base image's size.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import (
    PREVIEW_MAX_SIDE,
    colorize_disparity,
    noise_level,
    stretch_contrast,
    to_preview,
    to_uint8,
)
from starfx.stages.features import shrink, shrunk_gray8
from starfx.stages.rectification import reduce_homography

FIXED_POINT = 16.0  # OpenCV's matchers return disparities with 4 fractional bits
COARSE_FACTOR = 4  # the search range's coarse pass matches at this fraction of the size
COARSE_RANGE_FRACTION = 0.15  # and searches at least this share of the width (the paper's)
COLOUR_NOISE_LIMIT = 4.0  # base view noise (levels, stretched) above which luma matches better
HOLE_PASS_SLACK_PX = 2.0  # a hole takes the smaller match's value this close to its row's


def search_range(
    match_disparities_px: tuple[float, float, float],
    width: int,
    margin: float,
    floor_px: int,
    nearest_px: float | None = None,
) -> tuple[int, int]:
    """(min_disparity, num_disparities) covering the matches' 1st-99th percentile plus a margin
    of their spread, and up to ``nearest_px`` (plus one coarse pixel) when that is nearer."""
    low, _, high = match_disparities_px
    span = max(high - low, floor_px)
    low -= margin * span
    high += margin * span
    if nearest_px is not None:
        high = max(high, nearest_px + COARSE_FACTOR)
    minimum = int(np.floor(low))
    return minimum, int(min(max(disparity_count(minimum, high), 16), 16 * max(1, width // 32)))


def disparity_count(minimum: int, highest: float) -> int:
    """OpenCV's num_disparities reaching from ``minimum`` to ``highest``: a multiple of 16."""
    return int(np.ceil((highest - minimum) / 16.0)) * 16


def make_matcher(
    kind: str,
    min_disparity: int,
    num_disparities: int,
    block_size: int,
    uniqueness: int,
    speckle_window: int,
) -> cv2.StereoMatcher:
    """An OpenCV matcher: ``sgbm`` (semi-global matching [5]), ``sgbm-3way`` or ``bm``."""
    if kind == "bm":
        matcher = cv2.StereoBM_create(numDisparities=num_disparities, blockSize=block_size | 1)
        matcher.setMinDisparity(min_disparity)
        matcher.setUniquenessRatio(uniqueness)
        matcher.setSpeckleWindowSize(speckle_window)
        matcher.setSpeckleRange(2)
        return matcher
    mode = cv2.STEREO_SGBM_MODE_SGBM_3WAY if kind == "sgbm-3way" else cv2.STEREO_SGBM_MODE_SGBM
    return cv2.StereoSGBM_create(
        minDisparity=min_disparity,
        numDisparities=num_disparities,
        blockSize=block_size,
        P1=8 * block_size**2,
        P2=32 * block_size**2,
        disp12MaxDiff=1,
        uniquenessRatio=uniqueness,
        speckleWindowSize=speckle_window,
        speckleRange=2,
        mode=mode,
    )


def checked_disparity(
    matcher: cv2.StereoMatcher,
    base_view: np.ndarray,
    match_view: np.ndarray,
    match_valid: np.ndarray,
    lr_tolerance_px: float,
) -> np.ndarray:
    """float32 disparity of the rectified pair, NaN where not trusted (see the module doc).

    OpenCV's matchers give up on the columns nearer the side than the largest disparity (for
    the right matcher, on the other side); both views are padded there by that width, so a
    pixel is lost only where its match truly falls outside the match view.
    """
    pad = max(0, matcher.getMinDisparity() + matcher.getNumDisparities())
    width = base_view.shape[1]

    def padded(gray: np.ndarray) -> np.ndarray:
        return cv2.copyMakeBorder(gray, 0, 0, pad, pad, cv2.BORDER_REPLICATE)

    def compute(stereo: cv2.StereoMatcher, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        disparity = stereo.compute(padded(left), padded(right))[:, pad : pad + width]
        return disparity.astype(np.float32) / FIXED_POINT

    # The second matcher of the left-right check runs beside the first when OpenCV may use
    # more than one thread (each releases the GIL): about twice as fast on two cores.
    with ThreadPoolExecutor(2 if cv2.getNumThreads() > 1 else 1) as threads:
        from_base = threads.submit(compute, matcher, base_view, match_view)
        if lr_tolerance_px > 0:
            right = cv2.ximgproc.createRightMatcher(matcher)
            from_match = threads.submit(compute, right, match_view, base_view)
        raw = from_base.result()
    # A disparity at either end of the range is where the search stopped, not a match.
    lowest = matcher.getMinDisparity()
    unknown = (raw <= lowest) | (raw >= lowest + matcher.getNumDisparities() - 1)
    columns = np.arange(raw.shape[1], dtype=np.float32)[None, :]
    match_columns = np.round(columns - np.where(unknown, 0, raw)).astype(np.int64)
    inside = (match_columns >= 0) & (match_columns < raw.shape[1])
    rows = np.arange(raw.shape[0])[:, None]
    clipped = np.clip(match_columns, 0, raw.shape[1] - 1)
    trusted = ~unknown & inside & match_valid[rows, clipped]
    if lr_tolerance_px > 0:
        # The right matcher reports negative disparities in the match view's frame.
        trusted &= np.abs(raw + from_match.result()[rows, clipped]) <= lr_tolerance_px
    return np.where(trusted, raw, np.nan).astype(np.float32)


def shrunk_pair(
    base_view: np.ndarray, match_view: np.ndarray, match_valid: np.ndarray, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rectified pair (area averaged) and the match view's valid mask at ``size``."""
    base_small, match_small = (
        cv2.resize(view, size, interpolation=cv2.INTER_AREA) for view in (base_view, match_view)
    )
    valid = cv2.resize(match_valid.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    return base_small, match_small, valid


def coarse_span(
    base_view: np.ndarray,
    match_view: np.ndarray,
    match_valid: np.ndarray,
    low: float,
    high: float,
    uniqueness: int,
) -> tuple[float, float] | None:
    """The 1st and 99th percentile of the disparity the rectified pair shows when matched at
    1 / ``COARSE_FACTOR`` size over a wide range: from ``low`` (and 0) to ``high`` or the
    paper's 0.15 x width, whichever is more. Features gather on textured, mostly far content;
    this lets a near road or wall without features fall inside the fine search. The pass costs
    about 1/64 of the fine one. None when the pair is too small for it or nothing matched.
    """
    height, width = base_view.shape[:2]
    size = (width // COARSE_FACTOR, height // COARSE_FACTOR)
    if min(size) < 32:
        return None
    coarse_base, coarse_match, coarse_valid = shrunk_pair(base_view, match_view, match_valid, size)
    minimum = int(np.floor(min(low, 0.0) / COARSE_FACTOR)) - 1
    maximum = max(high, COARSE_RANGE_FRACTION * width) / COARSE_FACTOR
    count = disparity_count(minimum, maximum)
    matcher = make_matcher("sgbm", minimum, count, 5, uniqueness, speckle_window=25)
    coarse = checked_disparity(matcher, coarse_base, coarse_match, coarse_valid, 1.0)
    known = coarse[np.isfinite(coarse)]
    if known.size < 0.01 * coarse.size:
        return None
    span_low, span_high = np.percentile(known, [1, 99]) * COARSE_FACTOR
    return float(span_low), float(span_high)


def row_neighbours(disparity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every pixel, the nearest known values left and right of it on its row (NaN where
    there is none) and the length of the run of unknown pixels it lies in (0 when known)."""
    height, width = disparity.shape
    columns = np.broadcast_to(np.arange(width, dtype=np.int32), (height, width))
    known = np.isfinite(disparity)
    left = np.maximum.accumulate(np.where(known, columns, -1), axis=1)
    right = np.minimum.accumulate(np.where(known, columns, width)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(height)[:, None]
    from_left = np.where(left >= 0, disparity[rows, np.clip(left, 0, width - 1)], np.nan)
    from_right = np.where(right < width, disparity[rows, np.clip(right, 0, width - 1)], np.nan)
    run = np.where(known, 0, right - left - 1)
    return from_left, from_right, run


def holes_from_smaller(
    disparity: np.ndarray,
    base_view: np.ndarray,
    match_view: np.ndarray,
    match_valid: np.ndarray,
    search: tuple[int, int],
    matcher_for: Callable[[int, int], cv2.StereoMatcher],
    lr_tolerance_px: float,
    factor: int,
) -> np.ndarray:
    """The rectified map with its holes filled from the pair matched at 1 / ``factor`` size.

    Area averaging halves the noise per halving of the size: in a dark, noisy night image the
    smaller match finds textureless floors and walls that the full one loses. It also fattens
    near objects by a few pixels and finds stray values in a textureless sky, so a hole takes
    its value only within ``HOLE_PASS_SLACK_PX`` of the farther of the known values beside it
    on its row: the surface around the hole continued. An occlusion keeps its hole for the
    filtering stage's background fill. The pass costs about 1 / factor^3 of the full one.
    ``search`` is the full match's (min_disparity, num_disparities);
    ``matcher_for(min_disparity, num_disparities)`` makes a matcher.
    """
    height, width = disparity.shape
    size = (width // factor, height // factor)
    if min(size) < 16 or np.isfinite(disparity).all():
        return disparity
    small_base, small_match, small_valid = shrunk_pair(base_view, match_view, match_valid, size)
    minimum = int(np.floor(search[0] / factor))
    count = max(16, disparity_count(minimum, sum(search) / factor))
    small = checked_disparity(
        matcher_for(minimum, count), small_base, small_match, small_valid, lr_tolerance_px
    )
    smaller = cv2.resize(small, (width, height), interpolation=cv2.INTER_NEAREST) * factor
    from_left, from_right, _ = row_neighbours(disparity)
    farther_beside = np.fmin(from_left, from_right)
    with np.errstate(invalid="ignore"):
        takes = np.isnan(disparity) & (np.abs(smaller - farther_beside) <= HOLE_PASS_SLACK_PX)
    return np.where(takes, smaller, disparity).astype(np.float32)


def working_size(size: tuple[int, int], largest_scale: float, max_side_px: int) -> tuple[int, int]:
    """(width, height) to match at: ``largest_scale`` of full size, or less so that the longer
    side is at most ``max_side_px`` (0: no such limit). SGM's cost grows with the pixel count
    times the disparity range, about the cube of the scale."""
    width, height = size
    scale = largest_scale
    if max_side_px > 0:
        scale = min(scale, max_side_px / max(width, height))
    return max(16, round(width * scale)), max(16, round(height * scale))


def to_base_frame(rectified: np.ndarray, base_h: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """d(p) = d_hat(H_b p): the rectified map sampled back on the base image grid."""
    return cv2.warpPerspective(
        rectified,
        base_h,
        size,
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float("nan"),
    )


def matcher_views(
    base: np.ndarray,
    match: np.ndarray,
    small: tuple[int, int],
    stretch_percentiles: list,
    colour: str,
) -> tuple[np.ndarray, np.ndarray, str]:
    """The pair at (width, height) ``small`` as the matcher sees it, uint8, and what it holds:
    ``rgb`` or ``luma``, as ``colour`` says; ``auto`` is RGB unless the base view's noise is
    over ``COLOUR_NOISE_LIMIT``.

    Colour adds the chroma texture that luma averages away (the motorcycle's worst bad-2.0
    0.16 -> 0.12), but each channel carries about sqrt(3) x the noise of luma: on the noisy
    night pair luma alone matches better (bad-2.0 0.38 against 0.43). Shrunk by area
    averaging before the rectifying warp, so the matcher sees no aliasing; each view's
    ``stretch_percentiles`` range (of all its channels' values) is stretched to 0-255, as
    SGM's penalties assume a full intensity range.
    """
    low, high = stretch_percentiles
    base_luma = stretch_contrast(shrunk_gray8(base, small), low, high) if colour != "rgb" else None
    if colour == "auto":
        colour = "luma" if noise_level(base_luma) > COLOUR_NOISE_LIMIT else "rgb"
    if colour == "luma":
        return base_luma, stretch_contrast(shrunk_gray8(match, small), low, high), colour
    base_rgb, match_rgb = (
        stretch_contrast(to_uint8(shrink(image, small)[:, :, :3]), low, high)
        for image in (base, match)
    )
    return base_rgb, match_rgb, colour


def rectified_disparity(
    base: np.ndarray,
    match: np.ndarray,
    calibration: Mapping,
    kind: str,
    block_size: int,
    uniqueness: int,
    speckle_window: int,
    range_margin: float,
    range_floor_px: int,
    stretch_percentiles: list,
    lr_tolerance_px: float,
    hole_pass_factor: int,
    colour: str,
    small: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, dict]:
    """The pair shrunk to ``small`` (width, height), rectified and matched: the rectified map
    and the base-frame map, both at that size, in full-size pixels."""
    summary = calibration["summary"]
    height, width = base.shape[:2]
    scale_x, scale_y = small[0] / width, small[1] / height
    canvas = (summary["canvas"]["width"], summary["canvas"]["height"])
    small_canvas = (max(16, round(canvas[0] * scale_x)), max(16, round(canvas[1] * scale_y)))
    base_h = reduce_homography(calibration["base_homography"], scale_x, scale_y)
    match_h = reduce_homography(calibration["match_homography"], scale_x, scale_y)
    base_view, match_view, colour = matcher_views(base, match, small, stretch_percentiles, colour)
    rectified_base, rectified_match = (
        cv2.warpPerspective(view, h, small_canvas)
        for view, h in ((base_view, base_h), (match_view, match_h))
    )
    match_valid = cv2.warpPerspective(np.ones(small[::-1], np.uint8), match_h, small_canvas) > 0
    low, median, high = (scale_x * v for v in summary["match_disparity_px"])
    mirrored = median < 0
    if mirrored:  # match camera on the left: mirror both so the matcher searches positive shifts
        rectified_base, rectified_match, match_valid = (
            np.ascontiguousarray(view[:, ::-1])
            for view in (rectified_base, rectified_match, match_valid)
        )
        low, median, high = -high, -median, -low
    span = coarse_span(rectified_base, rectified_match, match_valid, low, high, uniqueness)
    min_disparity, num_disparities = search_range(
        (low, median, high),
        small_canvas[0],
        range_margin,
        max(16, round(range_floor_px * scale_x)),
        None if span is None else span[1],
    )

    def matcher_for(minimum: int, count: int) -> cv2.StereoMatcher:
        return make_matcher(kind, minimum, count, block_size, uniqueness, speckle_window)

    disparity = checked_disparity(
        matcher_for(min_disparity, num_disparities),
        rectified_base,
        rectified_match,
        match_valid,
        lr_tolerance_px,
    )
    if hole_pass_factor > 1:
        disparity = holes_from_smaller(
            disparity,
            rectified_base,
            rectified_match,
            match_valid,
            (min_disparity, num_disparities),
            matcher_for,
            lr_tolerance_px,
            hole_pass_factor,
        )
    if mirrored:
        disparity = disparity[:, ::-1]
    rectified = np.ascontiguousarray(disparity / np.float32(scale_x), dtype=np.float32)
    info = {
        "matcher": kind,
        "matched_on": colour,
        # The search range in full-size pixels; num_disparities is OpenCV's, at the working size.
        "min_disparity_px": min_disparity / scale_x,
        "max_disparity_px": (min_disparity + num_disparities) / scale_x,
        "num_disparities": num_disparities,
        "working_scale": scale_x,
        "working_size": {"width": small[0], "height": small[1]},
        "camera_order": "match-left" if mirrored else "match-right",
        "coarse_span_px": None if span is None else [v / scale_x for v in span],
    }
    return rectified, to_base_frame(rectified, base_h, small), info


DISPARITY_CAPTIONS = {
    "rectified_preview": "rectified frame",
    "preview": "before filtering (Fig. 3)",
}
DISPARITY_OUTPUTS = {
    "disparity_rectified": "map",
    "disparity": "map",
    "summary": "table",
    "rectified_preview": "preview",
    "preview": "preview",
}


def disparity_outputs(rectified: np.ndarray, base_frame: np.ndarray, info: dict) -> dict:
    return {
        "disparity_rectified": rectified,
        "disparity": base_frame,
        "summary": {**info, "coverage": float(np.isfinite(base_frame).mean())},
        "rectified_preview": to_preview(colorize_disparity(preview_size(rectified))),
        "preview": to_preview(colorize_disparity(preview_size(base_frame))),
    }


def preview_size(disparity: np.ndarray) -> np.ndarray:
    """The map shrunk (nearest, so unknown stays NaN) to at most the preview size: colouring
    it there costs a fraction of colouring it whole."""
    scale = PREVIEW_MAX_SIDE / max(disparity.shape)
    if scale >= 1.0:
        return disparity
    size = (max(1, round(disparity.shape[1] * scale)), max(1, round(disparity.shape[0] * scale)))
    return cv2.resize(disparity, size, interpolation=cv2.INTER_NEAREST)


COLOUR_CHOICES = {"colour": ("auto", "rgb", "luma")}
DISPARITY_PARAMS = {
    "block_size": "matching block side, in px at the working size (odd)",
    "uniqueness": "OpenCV's uniqueness ratio, percent: the best cost must beat the next by it",
    "speckle_window": "disparity blobs smaller than this many px are removed (0: none)",
    "range_margin": "the search range reaches beyond the matches' span by this share of it",
    "range_floor_px": "the matches' span is taken as at least this many px",
    "stretch_percentiles": "contrast stretch of the images between these percentiles first",
    "lr_tolerance_px": "left-right check: the two matches may disagree by this many px (0: off)",
    "hole_pass_factor": "holes are looked up in a match at 1 / this size (0: not)",
    "colour": "match on RGB, on luma, or auto: luma when the base photo is noisy",
    "working_scale": "match at this share of full size",
    "working_max_side_px": "or smaller, so that the longer side is at most this (0: no limit)",
}
DISPARITY_BOUNDS = {
    "block_size": (1, 255),
    "uniqueness": (0, 100),
    "stretch_percentiles": (0.0, 100.0),
    "working_scale": (0.01, 1.0),
    "working_max_side_px": (64, None),
}


def _register(kind: str, default_block_size: int) -> None:
    @implementation(
        "disparity",
        kind,
        outputs=DISPARITY_OUTPUTS,
        captions=DISPARITY_CAPTIONS,
    )
    def node(
        base: np.ndarray,
        match: np.ndarray,
        calibration: Mapping,
        *,
        block_size: int = param(
            default_block_size,
            "matching block side, in px at the working size (odd)",
            bounds=(1, 255),
        ),
        uniqueness: int = param(
            15,
            "OpenCV's uniqueness ratio, percent: the best cost must beat the next by it",
            bounds=(0, 100),
        ),
        speckle_window: int = param(
            100, "disparity blobs smaller than this many px are removed (0: none)"
        ),
        range_margin: float = param(
            0.25, "the search range reaches beyond the matches' span by this share of it"
        ),
        range_floor_px: int = param(16, "the matches' span is taken as at least this many px"),
        stretch_percentiles: list = param(
            [0.5, 99.5],
            "contrast stretch of the images between these percentiles first",
            bounds=(0.0, 100.0),
        ),
        lr_tolerance_px: float = param(
            1.0, "left-right check: the two matches may disagree by this many px (0: off)"
        ),
        hole_pass_factor: int = param(
            3, "holes are looked up in a match at 1 / this size (0: not)"
        ),
        colour: str = param(
            "auto",
            "match on RGB, on luma, or auto: luma when the base photo is noisy",
            choices=("auto", "rgb", "luma"),
        ),
        working_scale: float = param(1.0, "match at this share of full size", bounds=(0.01, 1.0)),
        working_max_side_px: int = param(
            896,
            "or smaller, so that the longer side is at most this (0: no limit)",
            bounds=(64, None),
        ),
    ) -> dict:
        """Disparity of the rectified pair over the range its matches span, with the left-right
        check (``lr_tolerance_px`` 0 turns it off) and its holes looked up in a match at
        1 / ``hole_pass_factor`` size (0: not); all unknown when self-calibration failed.

        The pair is matched at ``working_scale`` of full size, or less so that the longer side
        is at most ``working_max_side_px`` (0: no limit). Both maps stay at that size, in
        full-size pixels: the filtering stage brings the disparity to the base image's size.
        """
        height, width = base.shape[:2]
        small = working_size((width, height), working_scale, working_max_side_px)
        if not calibration["summary"]["ok"]:
            unknown = np.full(small[::-1], np.nan, np.float32)
            return disparity_outputs(unknown, unknown, {"fallback": "no calibration"})
        return disparity_outputs(
            *rectified_disparity(
                base,
                match,
                calibration,
                kind,
                block_size,
                uniqueness,
                speckle_window,
                range_margin,
                range_floor_px,
                stretch_percentiles,
                lr_tolerance_px,
                hole_pass_factor,
                "luma" if kind == "bm" else colour,
                small,
            )
        )


_register("sgbm", 5)
_register("sgbm-3way", 5)
_register("bm", 15)
