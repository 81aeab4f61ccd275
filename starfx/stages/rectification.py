"""Rectifying homographies from matches (Sect. 3): Hartley's, or the base left as it is and the
match's rows aligned to it; and the test that a pair has the sideways baseline depth needs."""

from __future__ import annotations

import cv2
import numpy as np

from starfx.errors import InputError

MIN_MATCHES = 8  # the eight-point algorithm's minimum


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


def reduce_homography(homography: np.ndarray, scale_x: float, scale_y: float) -> np.ndarray:
    """The same homography between the images and the canvas both shrunk by (scale_x, scale_y)."""
    scaling = np.diag([scale_x, scale_y, 1.0])
    return scaling @ homography @ np.diag([1.0 / scale_x, 1.0 / scale_y, 1.0])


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
