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
    """F with x_m^T F x_b = 0 by RANSAC, and the inlier mask.

    OpenCV's USAC (RANSAC with local optimisation and a test for degenerate samples), seeded
    so it repeats: plain RANSAC, on a pair whose matches lie mostly on one far plane (a night
    street seen by hand), often returns an F of that plane with a random epipole and drops
    the near matches as outliers (Oxford 00001 shot by hand: 1281 inliers against 1707).
    """
    if len(base_points) < MIN_MATCHES:
        raise InputError(f"only {len(base_points)} matches survive the filter (need {MIN_MATCHES})")
    fundamental, mask = cv2.findFundamentalMat(
        base_points, match_points, cv2.USAC_DEFAULT, threshold_px, confidence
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


# A step forward is named when an epipole in the frame fits more than this many matches, and
# this share of them, better than any sideways one (see forward_motion_evidence). Measured on
# Oxford pairs and synthetic streets: a step forward gives 59 or more and 1.9 % or more,
# hand-held sideways pairs -25 or less, one homography -38 to 0; 50 matches give noise.
FORWARD_MIN_EVIDENCE = 20.0
FORWARD_EVIDENCE_SHARE = 0.005
_IRLS_ROUNDS = 3
_SEARCH_MATCHES = 600  # the epipoles are searched on about this many of the matches
_CANDIDATES_X_MATCHES = 50_000  # epipoles x matches fitted at once: bounds the memory


def _cross_matrices(vectors: np.ndarray) -> np.ndarray:
    """[v]_x for each row v of (K, 3): [v]_x w = v x w."""
    x, y, z = vectors.T
    zero = np.zeros_like(x)
    return np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=1).reshape(-1, 3, 3)


def _epipole_costs(
    epipoles: np.ndarray, base_h: np.ndarray, match_h: np.ndarray, tolerance: float
) -> np.ndarray:
    """For each candidate base epipole (K, 3), the cost sum_i min(s_i^2, t^2) / t^2 of the
    best F with that epipole: s_i is match i's Sampson distance to F, t the ``tolerance``.

    F e = 0 exactly when F = M Q^T [e]_x, with Q (3 x 2) spanning the plane orthogonal to e
    and M any 3 x 2 matrix; each match gives x_m^T M (Q^T [e]_x x_b) = 0, linear in M's six
    entries. M is solved by least squares, reweighted by the Sampson denominators with the
    matches beyond 2 t left out (``_IRLS_ROUNDS`` rounds). Points are homogeneous (N, 3).
    """
    unit = epipoles / np.linalg.norm(epipoles, axis=1, keepdims=True)
    helper = np.eye(3)[np.argmin(np.abs(unit), axis=1)]
    first = np.cross(unit, helper)
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    basis = np.stack([first, np.cross(unit, first)], axis=1)  # Q^T, (K, 2, 3)
    projection = basis @ _cross_matrices(unit)  # Q^T [e]_x
    base_h, match_h = base_h.astype(np.float32), match_h.astype(np.float32)
    along = base_h @ projection.transpose(0, 2, 1).astype(np.float32)  # (K, N, 2)
    design = (match_h[None, :, :, None] * along[:, :, None, :]).reshape(len(unit), -1, 6)
    weighted = design
    for _ in range(_IRLS_ROUNDS):
        normal = (weighted.transpose(0, 2, 1) @ weighted).astype(np.float64)
        m = np.linalg.eigh(normal)[1][:, :, 0]
        fundamental = (m.reshape(-1, 3, 2) @ projection).astype(np.float32)
        f_base = base_h @ fundamental.transpose(0, 2, 1)  # F x_b, (K, N, 3)
        f_match = match_h @ fundamental[:, :, :2]  # the first two of F^T x_m
        denominator = np.sqrt(
            f_base[..., 0] ** 2 + f_base[..., 1] ** 2 + f_match[..., 0] ** 2 + f_match[..., 1] ** 2
        )
        denominator = np.maximum(denominator, np.float32(1e-30))
        sampson = np.einsum("kni,ni->kn", f_base, match_h) / denominator
        weighted = design * ((np.abs(sampson) < 2 * tolerance) / denominator)[..., None]
    return np.minimum(sampson**2, tolerance**2).sum(axis=1, dtype=np.float64) / tolerance**2


def forward_motion_evidence(
    base_points: np.ndarray, match_points: np.ndarray, size: tuple[int, int], tolerance_px: float
) -> tuple[float, np.ndarray]:
    """How much better the matches fit an epipole inside the frame than any at infinity, and
    the best epipole inside the frame (base-image pixels).

    Whatever the camera did besides moving, the match image is the base image under one
    homography (a turn, a zoom, a shifted crop) plus parallax along the lines through the
    base epipole, in proportion to inverse depth. A sideways step puts that epipole at
    infinity: the parallax is parallel. A step forward or back puts it inside the frame: the
    parallax radiates from it, growing with depth differences, and no homography removes it.
    So F is fitted twice with its epipole held: the best of the directions at infinity
    (every 5 deg, then every 1 deg about the best) and the best point in the frame (a 9 x 7
    grid, then three finer 5 x 5 grids about the best), each scored by the truncated Sampson
    cost of ``_epipole_costs`` (``tolerance_px``: an inlier's distance from its epipolar
    line). The search sees every k-th match (about ``_SEARCH_MATCHES``); the two epipoles it
    finds are scored on all. The evidence is the sideways cost minus the forward one, in
    matches: above 0 the frame wins. F's own epipole is no guide: on a hand-held pair whose
    matches are mostly far and on one plane, it lands anywhere, often inside the frame.
    """
    size_array = np.array(size, np.float64)
    centre, scale = size_array / 2.0, 2.0 / size_array.max()

    def homogeneous(points: np.ndarray) -> np.ndarray:
        return np.column_stack([(points - centre) * scale, np.ones(len(points))])

    base_h, match_h = homogeneous(base_points), homogeneous(match_points)
    tolerance = tolerance_px * scale
    every = max(1, len(base_h) // _SEARCH_MATCHES)

    def cost(epipoles: np.ndarray, step: int = every) -> np.ndarray:
        base_seen, match_seen = base_h[::step], match_h[::step]
        batch = max(1, _CANDIDATES_X_MATCHES // len(base_seen))
        return np.concatenate(
            [
                _epipole_costs(epipoles[start : start + batch], base_seen, match_seen, tolerance)
                for start in range(0, len(epipoles), batch)
            ]
        )

    def at_infinity(angles_deg: np.ndarray) -> np.ndarray:
        angles = np.deg2rad(angles_deg)
        return np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])

    coarse = np.arange(0.0, 180.0, 5.0)
    fine = coarse[np.argmin(cost(at_infinity(coarse)))] + np.arange(-5.0, 5.5, 1.0)
    sideways = at_infinity(fine)[np.argmin(cost(at_infinity(fine)))]

    half = size_array * scale / 2.0
    grid_x, grid_y = np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 7))
    candidates = np.column_stack([grid_x.ravel(), grid_y.ravel()]) * half
    step = half / np.array([4.0, 3.0]) / 2.0  # half the coarse spacing
    offsets = np.stack(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3)), -1).reshape(-1, 2)
    for _ in range(4):
        best = candidates[np.argmin(cost(np.column_stack([candidates, np.ones(len(candidates))])))]
        candidates = np.vstack([best, np.clip(best + offsets * step, -half, half)])
        step = step / 2.5
    forward = np.append(best, 1.0)
    sideways_cost, forward_cost = cost(np.stack([sideways, forward]), step=1)
    return float(sideways_cost - forward_cost), best / scale + centre


def check_sideways_baseline(
    inlier_base: np.ndarray,
    inlier_match: np.ndarray,
    base_points: np.ndarray,
    match_points: np.ndarray,
    size: tuple[int, int],
    min_parallax_px: float,
    tolerance_px: float,
) -> None:
    """An InputError when the shots cannot give depth by disparity: the camera moved along its
    axis (a car's consecutive frames: the matches ``base_points``, ``match_points`` fit an
    epipole inside the frame better than any sideways one, by more than
    ``FORWARD_MIN_EVIDENCE`` and ``FORWARD_EVIDENCE_SHARE`` of them; see
    ``forward_motion_evidence``), or it only turned
    (every RANSAC inlier within ``2 * min_parallax_px`` of one homography, identical shots
    included). Forward motion is tested first: a step toward a far scene leaves little
    parallax beyond a homography, and is named for what it is; shots that differ by one
    homography fit every epipole alike, so they give no evidence either way."""
    evidence, epipole = forward_motion_evidence(base_points, match_points, size, tolerance_px)
    if evidence > max(FORWARD_MIN_EVIDENCE, FORWARD_EVIDENCE_SHARE * len(base_points)):
        raise InputError(
            f"the camera moved forward or back between the shots (the parallax radiates from"
            f" {epipole[0]:.0f}, {epipole[1]:.0f} inside the frame: that epipole fits"
            f" {evidence:.0f} of {len(base_points)} matches better than any sideways step),"
            " not sideways"
        )
    parallax = homography_parallax_px(inlier_base, inlier_match)
    if parallax < 2 * min_parallax_px:
        raise InputError(
            f"the shots differ by one homography (parallax {parallax:.2f} px beyond it: the"
            " camera turned, zoomed or stayed put), not by a sideways step"
        )
