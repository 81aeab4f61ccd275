"""OpenCV's stereo matchers on a rectified pair, for the disparity stage: the search range, the
matching with its checks, and the coarse and hole passes at smaller sizes.

A disparity is kept only where it is trusted: the matcher accepted it, away from the ends of
the search range, a second matcher run from the match view agrees within ``lr_tolerance_px``
(the left-right check, which removes occlusions and false matches), and it points into the
part of the rectified match image that holds pixels of the match photo. Unknown stays NaN:
filling is the filtering stage's job.

The search range is the inlier matches' spread with a margin, widened toward near by a
coarse pass (``coarse_span``) for near content that has no features.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

FIXED_POINT = 16.0  # OpenCV's matchers return disparities with 4 fractional bits
COARSE_FACTOR = 4  # the search range's coarse pass matches at this fraction of the size
COARSE_RANGE_FRACTION = 0.15  # and searches at least this share of the width (the paper's)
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
