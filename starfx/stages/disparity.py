"""Stage 3, disparity: SGM on the rectified pair, mapped back to the base image by H_b^-1 (Sect. 3).

Disparity is reported with "larger = nearer": when the rectified matches say the match camera
sits to the left (base x < match x), the sign is flipped.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from starfx.engine.registry import implementation
from starfx.stages._pixels import colorize_disparity, stretch_contrast, to_gray8, to_preview

SGBM_SCALE = 16.0  # StereoSGBM returns fixed-point disparities with 4 fractional bits


def search_range(
    match_disparities_px: tuple[float, float, float], width: int, margin: float, floor_px: int
) -> tuple[int, int]:
    """(min_disparity, num_disparities) covering the matches' 1st-99th percentile plus a margin."""
    low, _, high = match_disparities_px
    span = max(high - low, floor_px)
    low -= margin * span
    high += margin * span
    minimum = int(np.floor(low))
    count = int(np.ceil((high - minimum) / 16.0)) * 16
    return minimum, int(min(max(count, 16), 16 * max(1, width // 32)))


def sgbm_disparity(
    base_gray: np.ndarray,
    match_gray: np.ndarray,
    min_disparity: int,
    num_disparities: int,
    block_size: int,
    uniqueness: int,
    speckle_window: int,
    mode: int,
) -> np.ndarray:
    """Semi-global matching (OpenCV StereoSGBM); float32 px, NaN where no match was accepted."""
    channels = 1
    matcher = cv2.StereoSGBM_create(
        minDisparity=min_disparity,
        numDisparities=num_disparities,
        blockSize=block_size,
        P1=8 * channels * block_size**2,
        P2=32 * channels * block_size**2,
        disp12MaxDiff=1,
        uniquenessRatio=uniqueness,
        speckleWindowSize=speckle_window,
        speckleRange=2,
        mode=mode,
    )
    raw = matcher.compute(base_gray, match_gray).astype(np.float32)
    disparity = raw / SGBM_SCALE
    disparity[raw < min_disparity * SGBM_SCALE] = np.nan
    return disparity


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


@implementation(
    "disparity",
    "sgbm",
    outputs={
        "disparity_rectified": "map",
        "disparity": "map",
        "summary": "table",
        "rectified_preview": "preview",
        "preview": "preview",
    },
)
def sgbm(
    base: np.ndarray,
    match: np.ndarray,
    calibration: Mapping,
    *,
    block_size: int = 5,
    uniqueness: int = 10,
    speckle_window: int = 100,
    range_margin: float = 0.25,
    range_floor_px: int = 16,
    three_way: bool = False,
    stretch_percentiles: list = [0.5, 99.5],
) -> dict:
    """SGM disparity of the rectified pair, searched over the range the matches span."""
    height, width = base.shape[:2]
    summary = calibration["summary"]
    canvas = (summary["canvas"]["width"], summary["canvas"]["height"])
    base_h, match_h = calibration["base_homography"], calibration["match_homography"]
    # Dark night images are stretched first: SGM's penalties assume a full intensity range.
    low_percent, high_percent = stretch_percentiles
    rectified_base, rectified_match = (
        cv2.warpPerspective(stretch_contrast(to_gray8(image), low_percent, high_percent), h, canvas)
        for image, h in ((base, base_h), (match, match_h))
    )
    low, median, high = summary["match_disparity_px"]
    sign = 1.0 if median >= 0 else -1.0
    if sign < 0:  # match camera on the left: mirror both so SGBM searches positive shifts
        rectified_base, rectified_match = rectified_base[:, ::-1], rectified_match[:, ::-1]
        low, median, high = -high, -median, -low
    min_disparity, num_disparities = search_range(
        (low, median, high), width, range_margin, range_floor_px
    )
    mode = cv2.STEREO_SGBM_MODE_SGBM_3WAY if three_way else cv2.STEREO_SGBM_MODE_SGBM
    rectified = sgbm_disparity(
        np.ascontiguousarray(rectified_base),
        np.ascontiguousarray(rectified_match),
        min_disparity,
        num_disparities,
        block_size,
        uniqueness,
        speckle_window,
        mode,
    )
    if sign < 0:
        rectified = np.ascontiguousarray(rectified[:, ::-1])
    base_frame = to_base_frame(rectified, base_h, (width, height))
    finite = np.isfinite(base_frame)
    return {
        "disparity_rectified": rectified,
        "disparity": base_frame,
        "summary": {
            "min_disparity": min_disparity,
            "num_disparities": num_disparities,
            "camera_order": "match-right" if sign > 0 else "match-left",
            "coverage": float(finite.mean()),
        },
        "rectified_preview": to_preview(colorize_disparity(rectified)),
        "preview": to_preview(colorize_disparity(base_frame)),
    }
