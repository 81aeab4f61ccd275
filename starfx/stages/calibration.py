"""Stage 2, calibration: match features, filter them (Eq. 3), RANSAC F, rectifying homographies.

The paper self-calibrates an uncalibrated pair: kNN matching with a ratio test and a position
test (Eq. 3), a fundamental matrix F by RANSAC, and rectifying homographies H_b, H_m from F and
the matches (Hartley's method, OpenCV ``stereoRectifyUncalibrated``).
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from starfx.engine.registry import implementation
from starfx.errors import InputError
from starfx.stages._pixels import to_gray8, to_preview

MIN_MATCHES = 8  # the eight-point algorithm's minimum


def knn_ratio_matches(
    base_descriptors: np.ndarray, match_descriptors: np.ndarray, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """kNN (k=2) Hamming matches; keep those with delta_1 < ratio * delta_2 (Eq. 3).

    Returns (all nearest matches, mask of those passing the ratio test) with each match as
    (base index, match index).
    """
    if len(base_descriptors) == 0 or len(match_descriptors) < 2:
        return np.zeros((0, 2), np.int64), np.zeros(0, bool)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = matcher.knnMatch(base_descriptors, match_descriptors, k=2)
    knn = [candidates for candidates in knn if len(candidates) == 2]
    indices = np.array([(c[0].queryIdx, c[0].trainIdx) for c in knn], np.int64).reshape(-1, 2)
    passes = np.array([c[0].distance < ratio * c[1].distance for c in knn], bool)
    return indices, passes


def position_test(
    base_points: np.ndarray, match_points: np.ndarray, max_dx_px: float, max_dy_px: float
) -> np.ndarray:
    """Eq. (3): |x_b - x_m| < T_cross,x and |y_b - y_m| < T_cross,y."""
    offset = np.abs(base_points - match_points)
    return (offset[:, 0] < max_dx_px) & (offset[:, 1] < max_dy_px)


def fundamental_ransac(
    base_points: np.ndarray, match_points: np.ndarray, threshold_px: float, confidence: float
) -> tuple[np.ndarray, np.ndarray]:
    """F with x_m^T F x_b = 0 by RANSAC, and the inlier mask."""
    if len(base_points) < MIN_MATCHES:
        raise InputError(f"only {len(base_points)} matches survive the filter (need {MIN_MATCHES})")
    fundamental, mask = cv2.findFundamentalMat(
        base_points, match_points, cv2.FM_RANSAC, threshold_px, confidence
    )
    if fundamental is None or fundamental.shape != (3, 3):
        raise InputError("no fundamental matrix fits the matches (degenerate geometry)")
    return fundamental, mask.ravel().astype(bool)


def hartley_homographies(
    base_points: np.ndarray,
    match_points: np.ndarray,
    fundamental: np.ndarray,
    size: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """H_b, H_m that send epipolar lines to image rows (Hartley's uncalibrated rectification)."""
    ok, base_h, match_h = cv2.stereoRectifyUncalibrated(
        base_points, match_points, fundamental, size
    )
    if not ok:
        raise InputError("uncalibrated rectification failed (degenerate geometry)")
    return base_h, match_h


def fit_canvas(
    base_h: np.ndarray, match_h: np.ndarray, size: tuple[int, int], max_growth: float
) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Translate both homographies so the rectified base image lies on the canvas.

    Self-calibrated homographies can shift the image out of view; the canvas is the warped base
    image's bounding box, at most ``max_growth`` times the image size per side.
    """
    width, height = size
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
    warped = cv2.perspectiveTransform(corners[None], base_h)[0]
    low = warped.min(axis=0)
    extent = warped.max(axis=0) - low
    if not np.all(np.isfinite(warped)) or np.any(extent > max_growth * np.array(size)):
        raise InputError("rectification warps the image out of shape (degenerate geometry)")
    shift = np.array([[1, 0, -low[0]], [0, 1, -low[1]], [0, 0, 1]], np.float64)
    canvas = (int(np.ceil(extent[0])), int(np.ceil(extent[1])))
    return shift @ base_h, shift @ match_h, canvas


def match_preview(
    base: np.ndarray, match: np.ndarray, base_points: np.ndarray, match_points: np.ndarray
) -> np.ndarray:
    """Fig. 2: base and match side by side with a line per match."""
    left, right = to_preview(base, 640), to_preview(match, 640)
    scale = left.shape[1] / base.shape[1]
    picture = np.hstack([left, right])
    step = max(1, len(base_points) // 300)  # a readable number of lines
    for (xb, yb), (xm, ym) in zip(
        base_points[::step] * scale, match_points[::step] * scale, strict=True
    ):
        start, end = (round(xb), round(yb)), (round(xm) + left.shape[1], round(ym))
        cv2.line(picture, start, end, (255, 200, 0), 1, cv2.LINE_AA)
    return picture


def rectified_preview(
    base: np.ndarray, match: np.ndarray, base_h: np.ndarray, match_h: np.ndarray, canvas: tuple
) -> np.ndarray:
    """Fig. 3 top: the rectified pair side by side with a few horizontal epipolar lines."""
    halves = [
        to_preview(cv2.warpPerspective(to_gray8(image), h, canvas), 640)
        for image, h in ((base, base_h), (match, match_h))
    ]
    picture = np.hstack(halves)
    for row in np.linspace(0, picture.shape[0] - 1, 12)[1:-1].round().astype(int):
        picture[row, :, :] = (255, 80, 80)
    return picture


@implementation(
    "calibration",
    "hartley",
    outputs={
        "matches": "array",
        "filtered": "array",
        "inliers": "array",
        "fundamental": "array",
        "base_homography": "array",
        "match_homography": "array",
        "summary": "table",
        "matches_preview": "preview",
        "filtered_preview": "preview",
        "rectified_preview": "preview",
    },
)
def hartley(
    base: np.ndarray,
    match: np.ndarray,
    features: Mapping,
    *,
    ratio: float = 0.8,
    cross_x_fraction: float = 0.15,
    cross_y_fraction: float = 0.01,
    ransac_threshold_px: float = 1.0,
    ransac_confidence: float = 0.999,
    max_canvas_growth: float = 2.0,
) -> dict:
    """The paper's self-calibration; matches are (N, 4) arrays of (x_b, y_b, x_m, y_m)."""
    height, width = base.shape[:2]
    indices, passes_ratio = knn_ratio_matches(
        features["base_descriptors"], features["match_descriptors"], ratio
    )
    base_points = features["base_keypoints"][indices[:, 0], :2].astype(np.float64)
    match_points = features["match_keypoints"][indices[:, 1], :2].astype(np.float64)
    matches = np.hstack([base_points, match_points])
    keep = passes_ratio & position_test(
        base_points, match_points, cross_x_fraction * width, cross_y_fraction * height
    )
    filtered = matches[keep]
    fundamental, inliers = fundamental_ransac(
        filtered[:, :2], filtered[:, 2:], ransac_threshold_px, ransac_confidence
    )
    base_h, match_h = hartley_homographies(
        filtered[inliers, :2], filtered[inliers, 2:], fundamental, (width, height)
    )
    base_h, match_h, canvas = fit_canvas(base_h, match_h, (width, height), max_canvas_growth)
    rectified_base = cv2.perspectiveTransform(filtered[inliers, None, :2], base_h)[:, 0]
    rectified_match = cv2.perspectiveTransform(filtered[inliers, None, 2:], match_h)[:, 0]
    residual_y = np.abs(rectified_base[:, 1] - rectified_match[:, 1])
    disparities = rectified_base[:, 0] - rectified_match[:, 0]
    summary = {
        "method": "hartley",
        "matches": len(matches),
        "after_filter": len(filtered),
        "inliers": int(inliers.sum()),
        "canvas": {"width": canvas[0], "height": canvas[1]},
        "residual_y_median_px": float(np.median(residual_y)),
        "residual_y_p95_px": float(np.percentile(residual_y, 95)),
        "match_disparity_px": [float(v) for v in np.percentile(disparities, [1, 50, 99])],
    }
    return {
        "matches": matches,
        "filtered": filtered,
        "inliers": inliers,
        "fundamental": fundamental,
        "base_homography": base_h,
        "match_homography": match_h,
        "summary": summary,
        "matches_preview": match_preview(base, match, matches[:, :2], matches[:, 2:]),
        "filtered_preview": match_preview(base, match, filtered[:, :2], filtered[:, 2:]),
        "rectified_preview": rectified_preview(base, match, base_h, match_h, canvas),
    }
