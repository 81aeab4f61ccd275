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

from starfx.engine.registry import implementation
from starfx.errors import InputError
from starfx.stages._pixels import stretch_contrast, to_gray8, to_preview
from starfx.stages.features import preview_of, shrunk_gray8

MIN_MATCHES = 8  # the eight-point algorithm's minimum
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


PAIR_PREVIEW_SIDE = 640  # px, each half of the side-by-side previews


def reduce_homography(homography: np.ndarray, scale_x: float, scale_y: float) -> np.ndarray:
    """The same homography between the images and the canvas both shrunk by (scale_x, scale_y)."""
    scaling = np.diag([scale_x, scale_y, 1.0])
    return scaling @ homography @ np.diag([1.0 / scale_x, 1.0 / scale_y, 1.0])


@dataclass(frozen=True)
class PairPreviews:
    """The pair shrunk once for the calibration's three previews."""

    base: np.ndarray  # (h, w, 3) uint8
    match: np.ndarray
    scale_x: float  # preview width / image width
    scale_y: float

    @classmethod
    def of(cls, base: np.ndarray, match: np.ndarray) -> PairPreviews:
        left, right = preview_of(base, PAIR_PREVIEW_SIDE), preview_of(match, PAIR_PREVIEW_SIDE)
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


def row_alignment(
    base_points: np.ndarray,
    match_points: np.ndarray,
    size: tuple[int, int],
    model: str = "perspective",
    iterations: int = 5,
) -> np.ndarray:
    """H_m with y_b = (H_m p_m)_y, by robust least squares on the vertical parallax alone.

    In coordinates centred on the image, ``similarity`` solves
    y_b = a x_m + b y_m + t for (a, b, t): H_m rotates by atan2(a, b), scales by hypot(a, b)
    and shifts by t. ``perspective`` adds the keystone of a camera turned a little to a side
    or up or down, y_b = (a x_m + b y_m + t) / (p x_m + q y_m + 1), solved linearised as
    y_b = a x_m + b y_m + t - p x_m y_b - q y_m y_b; p and q divide x as well, as a camera
    rotation's homography does. Matches whose residual exceeds 3 robust sigmas are trimmed.
    The horizontal shift is left at zero: it cannot be told from disparity.
    """
    centre = np.array(size, np.float64) / 2.0
    base_centred, match_centred = base_points - centre, match_points - centre
    target = base_centred[:, 1]
    columns = [match_centred, np.ones((len(target), 1))]
    if model == "perspective":
        columns.append(-match_centred * target[:, None])
    design = np.column_stack(columns)
    used = np.ones(len(target), bool)
    for _ in range(iterations):
        solution, *_ = np.linalg.lstsq(design[used], target[used], rcond=None)
        residual = np.abs(design @ solution - target)
        sigma = 1.4826 * np.median(residual[used]) + 1e-6
        used = residual < max(3.0 * sigma, 0.5)
        if used.sum() < MIN_MATCHES:
            raise InputError("too few matches agree on the vertical alignment")
    a, b, shift_y, *keystone = solution
    return _similarity_about(centre, a, b, shift_y, *keystone)


def coarse_row_alignment(
    base_points: np.ndarray,
    match_points: np.ndarray,
    size: tuple[int, int],
    threshold_px: float = 1.5,
    trials: int = 500,
) -> np.ndarray:
    """RANSAC of the row model of ``row_alignment`` over unfiltered matches (seeded, so
    deterministic): the best of ``trials`` three-match fits by count within ``threshold_px``."""
    if len(base_points) < MIN_MATCHES:
        raise InputError(f"only {len(base_points)} matches to align the rows (need {MIN_MATCHES})")
    centre = np.array(size, np.float64) / 2.0
    design = np.column_stack([match_points - centre, np.ones(len(match_points))])
    target = base_points[:, 1] - centre[1]
    samples = np.random.default_rng(0).integers(0, len(target), size=(trials, 3))
    best, best_count = None, -1
    for sample in samples:
        try:
            solution = np.linalg.solve(design[sample], target[sample])
        except np.linalg.LinAlgError:
            continue
        count = int((np.abs(design @ solution - target) < threshold_px).sum())
        if count > best_count:
            best, best_count = solution, count
    if best is None:
        raise InputError("no row alignment fits the matches (degenerate geometry)")
    return _similarity_about(centre, *best)


def _similarity_about(
    centre: np.ndarray, a: float, b: float, shift_y: float, p: float = 0.0, q: float = 0.0
) -> np.ndarray:
    """x' = (b x - a y) / w, y' = (a x + b y + shift_y) / w with w = p x + q y + 1, in
    coordinates centred on ``centre``: a similarity, with a keystone when p or q is not 0."""
    similarity = np.array([[b, -a, 0.0], [a, b, shift_y], [p, q, 1.0]])
    to_centre = np.array([[1, 0, -centre[0]], [0, 1, -centre[1]], [0, 0, 1]], np.float64)
    from_centre = np.array([[1, 0, centre[0]], [0, 1, centre[1]], [0, 0, 1]], np.float64)
    return from_centre @ similarity @ to_centre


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
DEPTH_FAILURE_CHOICES = {"on_depth_failure": ("fallback", "error")}


def with_depth_fallback(
    calibrate: Callable[[], dict],
    on_depth_failure: str,
    base: np.ndarray,
    match: np.ndarray,
    method: str,
) -> dict:
    """``calibrate()``, or when the pair defeats self-calibration (too few matches, degenerate
    geometry) and ``on_depth_failure`` is ``fallback``: outputs that say so, with identity
    homographies, so the pair still renders, its stars sized without depth."""
    try:
        return calibrate()
    except InputError as error:
        if on_depth_failure == "error":
            raise InputError(f"self-calibration failed: {error}") from error
        reason = f"self-calibration failed ({error}); stars are sized without depth"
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
        "warnings": [reason],
    }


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


def base_epipole(fundamental: np.ndarray) -> np.ndarray | None:
    """The epipole e_b (F e_b = 0) in base-image pixels, or None when it lies at infinity."""
    homogeneous = np.linalg.svd(fundamental)[2][-1]
    if abs(homogeneous[2]) < 1e-12 * np.abs(homogeneous[:2]).max():
        return None
    return homogeneous[:2] / homogeneous[2]


def homography_parallax_px(base_points: np.ndarray, match_points: np.ndarray) -> float:
    """The 90th percentile of how far the matches stray from the homography that fits most of
    them: what a camera that only turned, or shots of one plane, leave is noise alone."""
    homography, _ = cv2.findHomography(
        match_points.astype(np.float32), base_points.astype(np.float32), cv2.RANSAC, 1.0
    )
    if homography is None:
        return float("inf")
    moved = cv2.perspectiveTransform(match_points[:, None].astype(np.float64), homography)[:, 0]
    return float(np.percentile(np.hypot(*(moved - base_points).T), 90))


def check_sideways_baseline(
    base_points: np.ndarray,
    match_points: np.ndarray,
    fundamental: np.ndarray,
    size: tuple[int, int],
    min_parallax_px: float,
) -> None:
    """An InputError when the shots cannot give depth by disparity: the camera only turned
    (every match within ``2 * min_parallax_px`` of one homography, identical shots included;
    F is then meaningless, so this is tested first), or it moved along its axis (the epipole
    inside the frame: a car's consecutive frames)."""
    parallax = homography_parallax_px(base_points, match_points)
    if parallax < 2 * min_parallax_px:
        raise InputError(
            f"the shots differ by one homography (parallax {parallax:.2f} px beyond it: the"
            " camera turned, zoomed or stayed put), not by a sideways step"
        )
    epipole = base_epipole(fundamental)
    width, height = size
    if epipole is not None and 0 <= epipole[0] < width and 0 <= epipole[1] < height:
        raise InputError(
            f"the camera moved forward or back between the shots (epipole inside the frame at"
            f" {epipole[0]:.0f}, {epipole[1]:.0f}), not sideways"
        )


def self_calibrate(
    base: np.ndarray,
    match: np.ndarray,
    features: Mapping,
    method: str,
    match_filter: MatchFilter,
    rectify: Callable[[FilteredMatches, tuple[int, int]], tuple],
    on_depth_failure: str,
) -> dict:
    """Matches, F and the homographies ``rectify`` makes of them, with the depth fallback."""
    size = (base.shape[1], base.shape[0])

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
            found.fundamental,
            size,
            match_filter.min_parallax_px,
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
    choices=DEPTH_FAILURE_CHOICES,
    captions=CALIBRATION_CAPTIONS,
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
    min_inliers: int = 30,
    min_parallax_px: float = 1.0,
    on_depth_failure: str = "fallback",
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
    choices={**DEPTH_FAILURE_CHOICES, "row_model": ("perspective", "similarity")},
    captions=CALIBRATION_CAPTIONS,
)
def align_rows(
    base: np.ndarray,
    match: np.ndarray,
    features: Mapping,
    *,
    ratio: float = 0.8,
    cross_x_fraction: float = 0.15,
    cross_y_fraction: float = 0.01,
    ransac_threshold_px: float = 1.0,
    ransac_confidence: float = 0.999,
    min_inliers: int = 30,
    min_parallax_px: float = 1.0,
    row_model: str = "perspective",
    on_depth_failure: str = "fallback",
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
