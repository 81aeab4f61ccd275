"""Matching for self-calibration: kNN with the ratio and position tests of Eq. (3), RANSAC F
on what remains, and the refinement of the inliers to sub-pixel positions."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from starfx.pixels import stretch_contrast
from starfx.stages.features import shrunk_gray8
from starfx.stages.rectification import coarse_row_alignment, fundamental_ransac

REFINE_MAX_SIDE_PX = 1600  # matches are refined on the pair shrunk to this (as ORB sees it)

REFINE_WINDOW_PX = 21

REFINE_MAX_MOVE_PX = 4.0  # at the refining size; coarse ORB levels are off by up to 1.2^7 / 2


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


@dataclass(frozen=True)
class FilteredMatches:
    matches: np.ndarray  # (N, 4) x_b, y_b, x_m, y_m: every nearest-neighbour match
    filtered: np.ndarray  # (M, 4): those passing Eq. (3)
    fundamental: np.ndarray  # (3, 3) F by RANSAC on ``filtered``
    inliers: np.ndarray  # (M,) bool: RANSAC inliers of ``filtered``

    def with_refined_inliers(self, base: np.ndarray, match: np.ndarray) -> FilteredMatches:
        """The same matches, the inliers' match points moved by ``refined_match_points``."""
        filtered = self.filtered.copy()
        filtered[self.inliers, 2:] = refined_match_points(
            base, match, self.base_inliers, self.match_inliers
        )
        return FilteredMatches(self.matches, filtered, self.fundamental, self.inliers)

    @property
    def base_inliers(self) -> np.ndarray:
        return self.filtered[self.inliers, :2]

    @property
    def match_inliers(self) -> np.ndarray:
        return self.filtered[self.inliers, 2:]


def refined_match_points(
    base: np.ndarray, match: np.ndarray, base_points: np.ndarray, match_points: np.ndarray
) -> np.ndarray:
    """The match points moved to where their base points' neighbourhoods lie in the match
    image, to a fraction of a pixel, by pyramidal Lucas-Kanade flow started at the ORB match.

    ORB places a keypoint of pyramid level L on that level's grid, 1.2^L px apart: enough to
    bias the row alignment's zoom by a few tenths of a percent, which is a disparity error
    growing to a pixel or two at the image sides. Points the flow loses, or moves farther than
    ``REFINE_MAX_MOVE_PX``, keep their ORB position.
    """
    height, width = base.shape[:2]
    scale = min(1.0, REFINE_MAX_SIDE_PX / max(width, height))
    small = (max(1, round(width * scale)), max(1, round(height * scale)))
    base_gray, match_gray = (shrunk_gray8(image, small) for image in (base, match))
    base_gray, match_gray = (
        stretch_contrast(gray, 0.5, 99.5, levels_of=base_gray) for gray in (base_gray, match_gray)
    )
    factors = np.array([small[0] / width, small[1] / height])

    def to_small(points: np.ndarray) -> np.ndarray:
        return ((points + 0.5) * factors - 0.5).astype(np.float32).reshape(-1, 1, 2)

    start = to_small(match_points)
    flowed, status, _ = cv2.calcOpticalFlowPyrLK(
        base_gray,
        match_gray,
        to_small(base_points),
        start.copy(),
        winSize=(REFINE_WINDOW_PX, REFINE_WINDOW_PX),
        maxLevel=2,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    moved = np.linalg.norm((flowed - start)[:, 0], axis=1)
    kept = (status[:, 0] == 1) & (moved <= REFINE_MAX_MOVE_PX)
    refined = (flowed[:, 0].astype(np.float64) + 0.5) / factors - 0.5
    return np.where(kept[:, None], refined, match_points)


def filtered_matches(
    features: Mapping,
    size: tuple[int, int],
    ratio: float,
    cross_x_fraction: float,
    cross_y_fraction: float,
    ransac_threshold_px: float,
    ransac_confidence: float,
    pre_align_rows: bool,
) -> FilteredMatches:
    """kNN matches, the filter of Eq. (3), then F and its inliers by RANSAC.

    With ``pre_align_rows`` the position test sees the match points after a coarse row
    alignment (see ``coarse_row_alignment``), so a hand-held roll or shift larger than
    T_cross,y does not empty the filter.
    """
    width, height = size
    indices, passes_ratio = knn_ratio_matches(
        features["base_descriptors"], features["match_descriptors"], ratio
    )
    base_points = features["base_keypoints"][indices[:, 0], :2].astype(np.float64)
    match_points = features["match_keypoints"][indices[:, 1], :2].astype(np.float64)
    matches = np.hstack([base_points, match_points])
    tested_points = match_points
    if pre_align_rows:
        candidates = passes_ratio & (
            np.abs(base_points[:, 0] - match_points[:, 0]) < cross_x_fraction * width
        )
        coarse = coarse_row_alignment(base_points[candidates], match_points[candidates], size)
        tested_points = cv2.perspectiveTransform(match_points[:, None], coarse)[:, 0]
    keep = passes_ratio & position_test(
        base_points, tested_points, cross_x_fraction * width, cross_y_fraction * height
    )
    filtered = matches[keep]
    fundamental, inliers = fundamental_ransac(
        filtered[:, :2], filtered[:, 2:], ransac_threshold_px, ransac_confidence
    )
    return FilteredMatches(matches, filtered, fundamental, inliers)


@dataclass(frozen=True)
class MatchFilter:
    """The params of Eq. (3) and of RANSAC F, common to every calibration."""

    ratio: float
    cross_x_fraction: float
    cross_y_fraction: float
    ransac_threshold_px: float
    ransac_confidence: float
    min_inliers: int
    min_parallax_px: float
    pre_align_rows: bool
    refine_inliers: bool

    def apply(self, features: Mapping, size: tuple[int, int]) -> FilteredMatches:
        return filtered_matches(
            features,
            size,
            self.ratio,
            self.cross_x_fraction,
            self.cross_y_fraction,
            self.ransac_threshold_px,
            self.ransac_confidence,
            self.pre_align_rows,
        )
