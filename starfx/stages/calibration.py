"""Stage 2, calibration: match features, filter them (Eq. 3), RANSAC F, rectifying homographies.

The paper self-calibrates an uncalibrated pair: kNN matching with a ratio test and a position
test (Eq. 3), a fundamental matrix F by RANSAC, and rectifying homographies H_b, H_m from F and
its inlier matches. Two ways to get the homographies:

- ``hartley``: the paper's, Hartley's uncalibrated rectification (OpenCV
  ``stereoRectifyUncalibrated``). Its matching transform minimises the disparities of the
  matches with an affine map, which on two hand-held shots of about the same pose (epipoles
  near infinity) also removes the depth gradient: far and near can swap order.
- ``align-rows`` (default): the base image stays unwarped (H_b = I) and the match image gets
  the similarity (roll, zoom, vertical shift) that puts every inlier on its base row, fitted by
  least squares on the vertical parallax alone. Disparity then stays x_b - x_m, in order.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.errors import InputError
from starfx.pixels import same_pixels, to_gray8, to_preview
from starfx.stages.matching import FilteredMatches, MatchFilter
from starfx.stages.rectification import (
    check_sideways_baseline,
    fit_canvas,
    hartley_homographies,
    reduce_homography,
    row_alignment,
)

PAIR_PREVIEW_SIDE = 640  # px, each half of the side-by-side previews


@dataclass(frozen=True)
class PairPreviews:
    """The pair shrunk once for the calibration's three previews."""

    base: np.ndarray  # (h, w, 3) uint8
    match: np.ndarray
    scale_x: float  # preview width / image width
    scale_y: float

    @classmethod
    def of(cls, base: np.ndarray, match: np.ndarray) -> PairPreviews:
        left, right = to_preview(base, PAIR_PREVIEW_SIDE), to_preview(match, PAIR_PREVIEW_SIDE)
        return cls(left, right, left.shape[1] / base.shape[1], left.shape[0] / base.shape[0])

    def matches(self, base_points: np.ndarray, match_points: np.ndarray) -> np.ndarray:
        """Fig. 2: base and match side by side with a line per match."""
        picture = np.hstack([self.base, self.match])
        scale = np.array([self.scale_x, self.scale_y])
        step = max(1, len(base_points) // 300)  # a readable number of lines
        for (xb, yb), (xm, ym) in zip(
            base_points[::step] * scale, match_points[::step] * scale, strict=True
        ):
            start, end = (round(xb), round(yb)), (round(xm) + self.base.shape[1], round(ym))
            cv2.line(picture, start, end, (255, 200, 0), 1, cv2.LINE_AA)
        return picture

    def rectified(self, base_h: np.ndarray, match_h: np.ndarray, canvas: tuple) -> np.ndarray:
        """Fig. 3 top: the rectified pair side by side with a few horizontal epipolar lines."""
        small_canvas = (
            max(1, round(canvas[0] * self.scale_x)),
            max(1, round(canvas[1] * self.scale_y)),
        )
        halves = [
            to_preview(
                cv2.warpPerspective(
                    to_gray8(image), reduce_homography(h, self.scale_x, self.scale_y), small_canvas
                ),
                PAIR_PREVIEW_SIDE,
            )
            for image, h in ((self.base, base_h), (self.match, match_h))
        ]
        picture = np.hstack(halves)
        for row in np.linspace(0, picture.shape[0] - 1, 12)[1:-1].round().astype(int):
            picture[row, :, :] = (255, 80, 80)
        return picture


def calibration_outputs(
    base: np.ndarray,
    match: np.ndarray,
    found: FilteredMatches,
    base_h: np.ndarray,
    match_h: np.ndarray,
    canvas: tuple[int, int],
    method: str,
) -> dict:
    """The node's outputs, with the rectification quality measured on the inliers."""
    rectified_base = cv2.perspectiveTransform(found.base_inliers[:, None], base_h)[:, 0]
    rectified_match = cv2.perspectiveTransform(found.match_inliers[:, None], match_h)[:, 0]
    residual_y = np.abs(rectified_base[:, 1] - rectified_match[:, 1])
    disparities = rectified_base[:, 0] - rectified_match[:, 0]
    summary = {
        "method": method,
        "matches": len(found.matches),
        "after_filter": len(found.filtered),
        "inliers": int(found.inliers.sum()),
        "canvas": {"width": canvas[0], "height": canvas[1]},
        "residual_y_median_px": float(np.median(residual_y)),
        "residual_y_p95_px": float(np.percentile(residual_y, 95)),
        "match_disparity_px": [float(v) for v in np.percentile(disparities, [1, 50, 99])],
        "ok": True,
        "fallback": None,
    }
    matches, filtered = found.matches, found.filtered
    previews = PairPreviews.of(base, match)
    return {
        "matches": matches,
        "filtered": filtered,
        "inliers": found.inliers,
        "fundamental": found.fundamental,
        "base_homography": base_h,
        "match_homography": match_h,
        "summary": summary,
        "matches_preview": previews.matches(matches[:, :2], matches[:, 2:]),
        "filtered_preview": previews.matches(filtered[:, :2], filtered[:, 2:]),
        "rectified_preview": previews.rectified(base_h, match_h, canvas),
        "warnings": [],
    }


CALIBRATION_CAPTIONS = {
    "matches_preview": "matches before the Eq. 3 filter (Fig. 2)",
    "filtered_preview": "matches after the Eq. 3 filter (Fig. 2)",
    "rectified_preview": "rectified pair, epipolar lines (Fig. 3)",
}

CALIBRATION_OUTPUTS = {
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
    "warnings": "table",
}

# params more than one implementation takes, declared once
RATIO = param(
    0.8,
    "Eq. 3's ratio test: a match's distance must be under this share of the next best's",
    bounds=(0.0, 1.0),
)
CROSS_X_FRACTION = param(
    0.15, "Eq. 3: a match may move at most this share of the width sideways", bounds=(0.0, 1.0)
)
CROSS_Y_FRACTION = param(
    0.01, "Eq. 3: and at most this share of the height up or down", bounds=(0.0, 1.0)
)
RANSAC_THRESHOLD_PX = param(1.0, "RANSAC's distance of an inlier from its epipolar line, in px")
RANSAC_CONFIDENCE = param(
    0.999, "RANSAC's confidence of having found the fundamental matrix", bounds=(0.0, 1.0)
)
MIN_INLIERS = param(
    30, "fewer RANSAC inliers than this is a failed self-calibration", bounds=(8, None)
)
MIN_PARALLAX_PX = param(1.0, "a spread of the inliers' disparities under this (px) is no baseline")
ON_DEPTH_FAILURE = param(
    "fallback",
    "fallback: stars sized without depth, and a warning; error: the pair fails",
    choices=("fallback", "error"),
)


LONE_SHOT = "a lone shot: no match image"
SAME_PICTURE = "the match image is the same picture as the base: no parallax"


def without_depth(
    reason: str, base: np.ndarray, match: np.ndarray, method: str, warn: bool = True
) -> dict:
    """The outputs of a pair that gets no depth, for ``reason`` (the summary's fallback and,
    with ``warn``, the one warning): no matches, identity homographies, so it still renders,
    its stars sized without depth."""
    empty = np.zeros((0, 4), np.float64)
    size = (base.shape[1], base.shape[0])
    previews = PairPreviews.of(base, match)
    return {
        "matches": empty,
        "filtered": empty,
        "inliers": np.zeros(0, bool),
        "fundamental": np.zeros((3, 3)),
        "base_homography": np.eye(3),
        "match_homography": np.eye(3),
        "summary": {
            "method": method,
            "ok": False,
            "fallback": reason,
            "inliers": 0,
            "canvas": {"width": size[0], "height": size[1]},
        },
        "matches_preview": previews.matches(empty[:, :2], empty[:, 2:]),
        "filtered_preview": previews.matches(empty[:, :2], empty[:, 2:]),
        "rectified_preview": previews.rectified(np.eye(3), np.eye(3), size),
        "warnings": [reason] if warn else [],
    }


def with_depth_fallback(
    calibrate: Callable[[], dict],
    on_depth_failure: str,
    base: np.ndarray,
    match: np.ndarray,
    method: str,
) -> dict:
    """``calibrate()``, or when the pair defeats self-calibration (too few matches, degenerate
    geometry) and ``on_depth_failure`` is ``fallback``: ``without_depth`` outputs that say so."""
    try:
        return calibrate()
    except InputError as error:
        if on_depth_failure == "error":
            raise InputError(f"self-calibration failed: {error}") from error
        reason = f"self-calibration failed ({error}); stars are sized without depth"
    return without_depth(reason, base, match, method)


def self_calibrate(
    base: np.ndarray,
    match: np.ndarray,
    features: Mapping,
    method: str,
    match_filter: MatchFilter,
    rectify: Callable[[FilteredMatches, tuple[int, int]], tuple],
    on_depth_failure: str,
) -> dict:
    """Matches, F and the homographies ``rectify`` makes of them, with the depth fallback.

    A lone shot (the base handed in as its own match) has nothing to calibrate: it takes the
    fallback at once, whatever ``on_depth_failure`` says, as it is no pair that failed. Handed
    the very same array (the engine's lone shot, whose manifest says so), the node adds no
    warning of its own; two files of one picture get one that says so.
    """
    size = (base.shape[1], base.shape[0])
    if same_pixels(match, base):
        lone = match is base
        reason = f"{LONE_SHOT if lone else SAME_PICTURE}; stars are sized without depth"
        return without_depth(reason, base, match, method, warn=not lone)

    def calibrate() -> dict:
        found = match_filter.apply(features, size)
        if match_filter.refine_inliers and found.inliers.any():
            found = found.with_refined_inliers(base, match)
        if found.inliers.sum() < match_filter.min_inliers:
            raise InputError(
                f"only {found.inliers.sum()} matches fit one geometry"
                f" (need {match_filter.min_inliers})"
            )
        check_sideways_baseline(
            found.base_inliers,
            found.match_inliers,
            found.filtered[:, :2],
            found.filtered[:, 2:],
            size,
            match_filter.min_parallax_px,
            match_filter.ransac_threshold_px,
        )
        base_h, match_h, canvas = rectify(found, size)
        outputs = calibration_outputs(base, match, found, base_h, match_h, canvas, method)
        low, _, high = outputs["summary"]["match_disparity_px"]
        if high - low < match_filter.min_parallax_px:
            raise InputError(f"the shots show no parallax ({high - low:.2f} px): no depth in them")
        # Eq. (3) let through matches within +/- T_cross,x; rows made straight by a sane warp
        # keep them about there. Wider means the warp tore the image (Hartley's homographies on
        # a pair that is nearly rectified already): no disparity would come out of it.
        widest = 2 * match_filter.cross_x_fraction * size[0]
        if high - low > widest:
            raise InputError(
                f"rectification spreads the matches' disparities over {high - low:.0f} px, more"
                f" than the {widest:.0f} px the matches had (degenerate geometry)"
            )
        return outputs

    return with_depth_fallback(calibrate, on_depth_failure, base, match, method)


@implementation(
    "calibration",
    "hartley",
    outputs=CALIBRATION_OUTPUTS,
    captions=CALIBRATION_CAPTIONS,
)
def hartley(
    base: np.ndarray,
    match: np.ndarray,
    features: Mapping,
    *,
    ratio: float = RATIO,
    cross_x_fraction: float = CROSS_X_FRACTION,
    cross_y_fraction: float = CROSS_Y_FRACTION,
    ransac_threshold_px: float = RANSAC_THRESHOLD_PX,
    ransac_confidence: float = RANSAC_CONFIDENCE,
    max_canvas_growth: float = param(
        2.0, "the rectified canvas may be at most this many times the image", bounds=(1.0, None)
    ),
    min_inliers: int = MIN_INLIERS,
    min_parallax_px: float = MIN_PARALLAX_PX,
    on_depth_failure: str = ON_DEPTH_FAILURE,
) -> dict:
    """The paper's self-calibration; matches are (N, 4) arrays of (x_b, y_b, x_m, y_m).

    Fewer than ``min_inliers`` RANSAC inliers, or a disparity spread of the inliers under
    ``min_parallax_px`` (two shots from one spot), count as a failure of self-calibration.
    """
    match_filter = MatchFilter(
        ratio,
        cross_x_fraction,
        cross_y_fraction,
        ransac_threshold_px,
        ransac_confidence,
        min_inliers,
        min_parallax_px,
        pre_align_rows=False,
        refine_inliers=False,
    )

    def rectify(found: FilteredMatches, size: tuple[int, int]) -> tuple:
        base_h, match_h = hartley_homographies(
            found.base_inliers, found.match_inliers, found.fundamental, size
        )
        return fit_canvas(base_h, match_h, size, max_canvas_growth)

    return self_calibrate(base, match, features, "hartley", match_filter, rectify, on_depth_failure)


@implementation(
    "calibration",
    "align-rows",
    outputs=CALIBRATION_OUTPUTS,
    captions=CALIBRATION_CAPTIONS,
)
def align_rows(
    base: np.ndarray,
    match: np.ndarray,
    features: Mapping,
    *,
    ratio: float = RATIO,
    cross_x_fraction: float = CROSS_X_FRACTION,
    cross_y_fraction: float = CROSS_Y_FRACTION,
    ransac_threshold_px: float = RANSAC_THRESHOLD_PX,
    ransac_confidence: float = RANSAC_CONFIDENCE,
    min_inliers: int = MIN_INLIERS,
    min_parallax_px: float = MIN_PARALLAX_PX,
    row_model: str = param(
        "perspective",
        "how the match image is turned onto the base rows: perspective (roll, zoom, shift,"
        " keystone) or similarity (no keystone)",
        choices=("perspective", "similarity"),
    ),
    on_depth_failure: str = ON_DEPTH_FAILURE,
) -> dict:
    """Eq. (3) after a coarse row alignment, RANSAC F as the paper, then H_b = I and H_m
    from the vertical parallax of F's inliers, refined to a fraction of a pixel first
    (``refined_match_points``; ``row_model``: see ``row_alignment``); failures as for
    ``hartley``."""
    match_filter = MatchFilter(
        ratio,
        cross_x_fraction,
        cross_y_fraction,
        ransac_threshold_px,
        ransac_confidence,
        min_inliers,
        min_parallax_px,
        pre_align_rows=True,
        refine_inliers=True,
    )

    def rectify(found: FilteredMatches, size: tuple[int, int]) -> tuple:
        match_h = row_alignment(found.base_inliers, found.match_inliers, size, row_model)
        return np.eye(3), match_h, size

    return self_calibrate(
        base, match, features, "align-rows", match_filter, rectify, on_depth_failure
    )
