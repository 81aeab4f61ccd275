"""Stage 3, disparity: SGM on the rectified pair, mapped back to the base image by H_b^-1 (Sect. 3).

Disparity is reported with "larger = nearer": when the rectified matches say the match camera
sits to the left (base x < match x), both views are mirrored for the matcher and back.

A disparity is kept only where it is trusted, over a search range the matches span, and
unknown stays NaN (``starfx.stages.stereo_matching``): filling is the filtering stage's job.

Large pairs are matched at a working size (``working_max_side_px`` on the longer side): SGM's
cost grows with the pixel count times the disparity range, about the cube of the scale, while
the depth order it finds hardly changes. Both maps stay at the working size, in full-size
pixels; the filtering stage brings the disparity to the base image's size.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import (
    PREVIEW_MAX_SIDE,
    colorize_disparity,
    noise_level,
    shrink,
    stretch_contrast,
    to_preview,
    to_uint8,
)
from starfx.stages.features import shrunk_gray8
from starfx.stages.rectification import reduce_homography
from starfx.stages.stereo_matching import (
    checked_disparity,
    coarse_span,
    holes_from_smaller,
    make_matcher,
    search_range,
)

COLOUR_NOISE_LIMIT = 4.0  # base view noise (levels, stretched) above which luma matches better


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
