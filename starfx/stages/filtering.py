"""Stage 4, filtering: edge-aware smoothing and filling of the disparity, guided by the base image.

The paper smooths with a joint bilateral filter (Sect. 3). Unknown disparities must not leak
into known ones, so every filter here is applied as a normalized convolution:
filter(d * valid) / filter(valid), with the base image's edge-aware weights. Holes (occlusions,
textureless areas, the strip the match view does not see) are then filled, so a lamp in an
occlusion still gets a depth (the paper's Fig. 10 failure): ``fill`` is ``smooth`` (an
edge-aware global interpolation, the fast global smoother [Min et al. 2014] as a normalized
convolution), ``occlusion`` (holes shaped like occlusions take their background, the others
the smooth fill; see ``fill_occlusions``) or ``none``.

Both happen at the size of the disparity map, the disparity stage's working size, guided by
the base image shrunk to it. The node keeps the map at that size with the coefficients of
guided upsampling (the fast guided filter [He and Sun 2015]); a reader brings the windows it
reads to the base image's size (``filtered_disparity``), so depth edges follow the full-size
photo.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import (
    colorize_disparity,
    full_scale,
    luma,
    noise_level,
    percentiles_u8,
    shrink,
    stretch_levels,
    to_gray8,
    to_preview,
    to_uint8,
)
from starfx.stages.disparity import preview_size
from starfx.stages.stereo_matching import row_neighbours

MIN_WEIGHT = 1e-3  # share of the window's weight that must be known for a filtered value
NOISE_REFERENCE = 2.0  # guide noise (levels) the colour sigmas hold for; above, they grow
OCCLUSION_SLACK = (1.5, 2.0)  # an occlusion is at most this x the disparity step + px long
MEDIAN_ROWS = 9  # rows of the median a background fill takes
EDGE_VALUES = 15  # the unseen strip at the border continues the median of this many known px


def joint_bilateral(
    disparity: np.ndarray,
    guide: np.ndarray,
    diameter_px: int,
    sigma_color: float,
    sigma_space_px: float,
) -> np.ndarray:
    """Joint bilateral filter [Petschnigg et al.] of a map with NaN holes, guided by ``guide``.

    ``guide`` is (H, W, 3) float32 in [0, 255]; ``sigma_color`` is in those units.
    """
    valid = np.isfinite(disparity).astype(np.float32)
    filled = np.where(valid > 0, disparity, 0).astype(np.float32)
    filtered = cv2.ximgproc.jointBilateralFilter(
        guide, filled, diameter_px, sigma_color, sigma_space_px
    )
    weight = cv2.ximgproc.jointBilateralFilter(
        guide, valid, diameter_px, sigma_color, sigma_space_px
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        result = filtered / weight
    result[weight < MIN_WEIGHT] = np.nan
    return result


def fast_global_smoother(
    guide_u8: np.ndarray, values: np.ndarray, smoothness: float, sigma_color: float
) -> np.ndarray:
    """ximgproc's fast global smoother [Min et al. 2014] on one OpenCV thread: with more its
    results change in the last bits with the thread count, and a render must not depend on -j."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return cv2.ximgproc.fastGlobalSmootherFilter(guide_u8, values, smoothness, sigma_color)
    finally:
        cv2.setNumThreads(threads)


def fill_occlusions(disparity: np.ndarray, smooth: np.ndarray, match_left: bool) -> np.ndarray:
    """Holes that have the shape of an occlusion take the background beside them, the others
    ``smooth`` (a fill of the whole map).

    With the match camera on the right, the background a near object hides from the match
    view is a strip just left of the object, as wide as the two disparities differ: a run of
    unknown pixels whose left neighbour is farther than its right one, and not much longer
    than they differ (``OCCLUSION_SLACK``: the left-right check and the matcher's block widen
    it), takes the left value. The strip at the left border that the match view does not see
    continues the known values right of it: the median of the first ``EDGE_VALUES`` of them,
    as a stray match often sits right at the strip's edge. Both take the median of that value
    over ``MEDIAN_ROWS`` rows, so that one stray match does not streak along its row. With the
    match camera on the left, both sides swap. Everything else (textureless areas, a dark
    road, gaps between near parts) takes ``smooth``: a stray far value must not spread along a
    row.
    """
    if match_left:
        return fill_occlusions(disparity[:, ::-1], smooth[:, ::-1], False)[:, ::-1]
    background, occluder, run = row_neighbours(disparity)
    widening, extra_px = OCCLUSION_SLACK
    occluded = (occluder > background) & (run <= widening * (occluder - background) + extra_px)
    unseen = np.isnan(background) & np.isfinite(occluder)
    edge = np.broadcast_to(first_known_median(disparity, EDGE_VALUES)[:, None], disparity.shape)
    values = smooth.copy()
    for where, beside in ((occluded, background), (unseen, edge)):
        values[where] = vertical_median_at(beside, where, MEDIAN_ROWS)
    return np.where(np.isfinite(disparity), disparity, values).astype(np.float32)


def first_known_median(disparity: np.ndarray, count: int) -> np.ndarray:
    """Per row, the median of its first ``count`` known values from the left (NaN if none)."""
    known = np.isfinite(disparity)
    first = np.where(known & (np.cumsum(known, axis=1) <= count), disparity, np.nan)
    ordered = np.sort(first, axis=1)  # NaN sorts last
    taken = np.minimum(known.sum(axis=1), count)
    rows = np.arange(len(disparity))
    low, high = (ordered[rows, np.maximum(index, 0)] for index in ((taken - 1) // 2, taken // 2))
    return np.where(taken > 0, (low + high) / 2, np.nan).astype(np.float32)


def vertical_median_at(values: np.ndarray, where: np.ndarray, rows: int) -> np.ndarray:
    """At the pixels ``where`` is true, the median of ``values`` over ``rows`` rows centred
    on them (clipped at the edges, NaN left out)."""
    row, column = np.nonzero(where)
    offsets = np.arange(rows) - rows // 2
    window = np.clip(row[:, None] + offsets, 0, values.shape[0] - 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no value in the window: NaN
        return np.nanmedian(values[window, column[:, None]], axis=1)


def normalized_smoother(
    disparity: np.ndarray, guide_u8: np.ndarray, smoothness: float, sigma_color: float
) -> np.ndarray:
    """The fast global smoother [Min et al. 2014] of the known values as a normalized
    convolution, FGS(d * valid) / FGS(valid), NaN where almost nothing known reaches. Both are
    one call on two channels, which shares the guide's weights (the same values as two)."""
    valid = np.isfinite(disparity).astype(np.float32)
    known = np.where(valid > 0, disparity, 0).astype(np.float32)
    both = fast_global_smoother(guide_u8, cv2.merge([known, valid]), smoothness, sigma_color)
    smooth, weight = both[:, :, 0], both[:, :, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(weight > MIN_WEIGHT, smooth / weight, np.nan).astype(np.float32)


def fill_smooth(
    disparity: np.ndarray, guide_u8: np.ndarray, smoothness: float, sigma_color: float
) -> np.ndarray:
    """NaNs filled by the fast global smoother of the known values, guided by ``guide_u8``."""
    known = np.isfinite(disparity)
    if not known.any():
        return disparity
    interpolated = normalized_smoother(disparity, guide_u8, smoothness, sigma_color)
    return np.where(known, disparity, interpolated).astype(np.float32)


def filled(
    disparity: np.ndarray,
    guide_u8: np.ndarray,
    fill: str,
    smoothness: float,
    fill_sigma_color: float,
    match_left: bool,
) -> np.ndarray:
    """The map with its holes filled the way ``fill`` (one of ``FILL_CHOICES``) says."""
    if fill == "none":
        return disparity
    smooth = fill_smooth(disparity, guide_u8, smoothness, fill_sigma_color)
    if fill == "smooth":
        return smooth
    return fill_occlusions(disparity, smooth, match_left)


def guided_coefficients(
    disparity: np.ndarray, guide_small: np.ndarray, radius_px: int, epsilon: float
) -> np.ndarray:
    """The fast guided filter's [He and Sun 2015] coefficients: (2, h, w) float32 slope a and
    offset b at the map's size, so that d = a I + b with I the full-size luma.

    Each window of ``2 radius_px + 1`` pixels fits d = a I + b to the known disparities d and
    the guide's luma I (``guide_small``, in [0, 1]), ridge-regularised by ``epsilon``; a and b
    are then averaged over the windows. Where no window knows anything both are 0.
    """
    known = np.isfinite(disparity)
    weight = known.astype(np.float32)
    values = np.where(known, disparity, 0).astype(np.float32)
    window = (2 * radius_px + 1, 2 * radius_px + 1)

    def mean(array: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(array, -1, window, borderType=cv2.BORDER_REFLECT)

    with np.errstate(invalid="ignore", divide="ignore"):
        count = mean(weight)
        fitted = count > MIN_WEIGHT
        count = np.where(fitted, count, 1)
        mean_i = mean(guide_small * weight) / count
        mean_d = mean(values) / count
        covariance = mean(guide_small * values) / count - mean_i * mean_d
        variance = mean(guide_small * guide_small * weight) / count - mean_i * mean_i
        slope = np.where(fitted, covariance / (variance + epsilon), 0).astype(np.float32)
        offset = np.where(fitted, mean_d - slope * mean_i, 0).astype(np.float32)
        fitted_share = mean(fitted.astype(np.float32))
        slope, offset = (mean(c) / np.maximum(fitted_share, MIN_WEIGHT) for c in (slope, offset))
    return np.stack([slope, offset]).astype(np.float32)


@dataclass(frozen=True)
class UpsampledDisparity:
    """The filtered disparity at the base image's size, made only for the windows read:
    ``upsampling``'s slope a and offset b (``guided_coefficients``) enlarged bilinearly as
    ``cv2.resize`` enlarges, d = a I + b with I the base's luma, so depth edges follow the
    full-size photo; unknown (NaN) where the working-size map is, enlarged to the nearest.
    A 24 MP map made whole took more than the rest of the stage, and its file most of a
    pair's cache; the luminance stage reads a ring around each light."""

    working: np.ndarray  # (h, w) float32 the filtered map at the working size, NaN unknown
    upsampling: np.ndarray  # (2, h, w) float32: slope and offset
    base: np.ndarray  # the base image, (H, W, C)

    @property
    def shape(self) -> tuple[int, int]:
        return self.base.shape[0], self.base.shape[1]

    def __getitem__(self, window: tuple[slice, slice]) -> np.ndarray:
        """(rows, cols) float32 of the full-size map in the window of two slices (step 1)."""
        rows, cols = (
            range(*part.indices(size)) for part, size in zip(window, self.shape, strict=True)
        )
        height, width = self.working.shape
        row_taps = _linear_taps(rows, self.shape[0], height)
        col_taps = _linear_taps(cols, self.shape[1], width)
        slope, offset = (_bilinear(c, row_taps, col_taps) for c in self.upsampling)
        values = slope * unit_luma(self.base[rows.start : rows.stop, cols.start : cols.stop])
        values += offset
        nearest_rows = _nearest_taps(rows, self.shape[0], height)
        nearest_cols = _nearest_taps(cols, self.shape[1], width)
        values[~np.isfinite(self.working[np.ix_(nearest_rows, nearest_cols)])] = np.nan
        return values


def _linear_taps(
    positions: range, full: int, small: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For full-size ``positions`` along an axis of ``full`` px, the two working-size samples
    (of ``small``) and the weight of the second, as ``cv2.resize``'s bilinear enlargement
    takes them (pixel centres aligned, the border replicated)."""
    where = (np.arange(positions.start, positions.stop) + 0.5) * (small / full) - 0.5
    where = np.clip(where, 0, small - 1)
    low = np.floor(where).astype(np.intp)
    return low, np.minimum(low + 1, small - 1), (where - low).astype(np.float32)


def _nearest_taps(positions: range, full: int, small: int) -> np.ndarray:
    """``cv2.resize``'s nearest working-size sample of each full-size position."""
    where = np.floor(np.arange(positions.start, positions.stop) * (small / full))
    return np.minimum(where.astype(np.intp), small - 1)


def _bilinear(values: np.ndarray, row_taps: tuple, col_taps: tuple) -> np.ndarray:
    """``values`` (h, w) interpolated at the taps of ``_linear_taps``, rows then columns."""
    top, bottom, down = row_taps
    left, right, across = col_taps
    rows = values[top] + (values[bottom] - values[top]) * down[:, None]
    return rows[:, left] + (rows[:, right] - rows[:, left]) * across


def filtered_disparity(filtering: Mapping, base: np.ndarray) -> np.ndarray | UpsampledDisparity:
    """The filtering node's disparity at ``base``'s size, as a map to index by windows: the map
    itself when it has that size (a small photo, a depth given as it is), else made from its
    ``upsampling``. ``full_size_disparity`` makes it whole."""
    disparity = filtering["disparity"]
    if disparity.shape == base.shape[:2]:
        return disparity
    return UpsampledDisparity(disparity, filtering["upsampling"], base)


def full_size_disparity(filtering: Mapping, base: np.ndarray) -> np.ndarray:
    """The filtering node's whole disparity at ``base``'s size, float32, NaN where unknown."""
    return np.asarray(filtered_disparity(filtering, base)[:, :], dtype=np.float32)


def unit_luma(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 luma in [0, 1] of an RGB image of any pixel type (``pixels.luma``)."""
    return luma(image).astype(np.float32) * np.float32(1.0 / full_scale(image.dtype))


def filter_at_map_size(
    base: np.ndarray,
    disparity_outputs: Mapping,
    smooth: Callable[[np.ndarray, np.ndarray, float], np.ndarray],
    fill: str,
    fill_smoothness: float,
    fill_sigma_color: float,
    upsample_radius_px: int,
    upsample_epsilon: float,
    stretch_percentiles: list,
) -> dict:
    """The node's outputs: ``smooth(disparity, guide_u8, sigma_gain)`` and its holes
    ``filled`` at the disparity map's size (the disparity stage's working size), guided by the
    base image shrunk to it, and the coefficients that bring it to the base image's size
    (``guided_coefficients``; ``UpsampledDisparity`` applies them).

    The guide's ``stretch_percentiles`` range is stretched to 0-255, as for the matcher: the
    colour sigmas are in levels of a full-range image, and a dark night image (levels 0-40)
    would otherwise show no edge to stop at. Stretching a noisy night image amplifies its
    noise too, so the colour sigmas are multiplied by ``sigma_gain``, the stretched guide's
    noise over ``NOISE_REFERENCE`` (at least 1): an edge must stand out of the noise. Guided
    upsampling is invariant to the stretch but for its epsilon, divided by the squared gain.
    A map at the base's own size needs no upsampling: a slope of 0, the map as offset.

    A map with nothing known (self-calibration failed, or a lone shot) comes back unknown at
    once: smoothing and filling it would give the same.
    """
    disparity = disparity_outputs["disparity"]
    if not np.isfinite(disparity).any():  # no depth at all: nothing to filter
        unknown = np.full(disparity.shape, np.nan, np.float32)
        preview = to_preview(colorize_disparity(preview_size(disparity)))
        return {"disparity": unknown, "upsampling": no_upsampling(unknown), "preview": preview}
    match_left = disparity_outputs["summary"].get("camera_order") == "match-left"
    guide = shrink(base, (disparity.shape[1], disparity.shape[0]))
    gray = to_gray8(guide)
    low, high = percentiles_u8(gray, stretch_percentiles)
    guide_u8 = stretch_levels(to_uint8(guide), low, high)
    sigma_gain = max(1.0, noise_level(stretch_levels(gray, low, high)) / NOISE_REFERENCE)
    smoothed = filled(
        smooth(disparity, guide_u8, sigma_gain),
        guide_u8,
        fill,
        fill_smoothness,
        fill_sigma_color * sigma_gain,
        match_left,
    )
    if guide is base:
        upsampling = no_upsampling(smoothed)
    else:
        gain = 255.0 / max(high - low, 1.0)
        epsilon = upsample_epsilon / gain**2
        upsampling = guided_coefficients(smoothed, unit_luma(guide), upsample_radius_px, epsilon)
    preview = to_preview(colorize_disparity(preview_size(smoothed)))
    return {"disparity": smoothed, "upsampling": upsampling, "preview": preview}


def no_upsampling(disparity: np.ndarray) -> np.ndarray:
    """Coefficients that keep a map as it is: slope 0, the map (0 where unknown) as offset."""
    return np.stack([np.zeros_like(disparity), np.nan_to_num(disparity, nan=0.0)])


FILTERING_OUTPUTS = {"disparity": "map", "upsampling": "array", "preview": "preview"}
FILTERING_CAPTIONS = {"preview": "disparity after filtering (Fig. 3)"}
# params more than one implementation takes, declared once
FILL = param(
    "occlusion",
    "holes: occlusion (the background beside them), smooth (edge-aware), or none",
    choices=("occlusion", "smooth", "none"),
)
FILL_SMOOTHNESS = param(
    2000.0, "edge-aware fill: FGS lambda (it reaches about its square root in px)"
)
FILL_SIGMA_COLOR = param(8.0, "edge-aware fill: stops at guide edges of about this many levels")
UPSAMPLE_RADIUS_PX = param(1, "guided upsampling to full size: the window radius, in px")
UPSAMPLE_EPSILON = param(1e-4, "guided upsampling: its regularisation (larger: smoother)")
STRETCH_PERCENTILES = param(
    [0.5, 99.5],
    "the guide image is contrast-stretched between these percentiles",
    bounds=(0.0, 100.0),
)


@implementation(
    "filtering",
    "joint-bilateral",
    outputs=FILTERING_OUTPUTS,
    captions=FILTERING_CAPTIONS,
)
def joint_bilateral_node(
    base: np.ndarray,
    disparity: Mapping,
    *,
    diameter_px: int = param(
        9, "the joint bilateral filter's window, in full-size px (the paper: 9)"
    ),
    sigma_color: float = param(25.0, "its colour sigma, in levels of the stretched guide"),
    sigma_space_px: float = param(9.0, "its spatial sigma, in full-size px"),
    fill: str = FILL,
    fill_smoothness: float = FILL_SMOOTHNESS,
    fill_sigma_color: float = FILL_SIGMA_COLOR,
    upsample_radius_px: int = UPSAMPLE_RADIUS_PX,
    upsample_epsilon: float = UPSAMPLE_EPSILON,
    stretch_percentiles: list = STRETCH_PERCENTILES,
) -> dict:
    """The paper's joint bilateral filter, then hole filling, at the disparity's size (the
    window and ``sigma_space_px`` are full-size px), with the coefficients of its guided
    upsampling to full size; larger = nearer, NaN only where nothing is known at all."""

    def smooth(known: np.ndarray, guide_u8: np.ndarray, sigma_gain: float) -> np.ndarray:
        scale = known.shape[1] / base.shape[1]
        return joint_bilateral(
            known,
            guide_u8.astype(np.float32),
            max(3, round(diameter_px * scale) | 1),
            sigma_color * sigma_gain,
            sigma_space_px * scale,
        )

    return filter_at_map_size(
        base,
        disparity,
        smooth,
        fill,
        fill_smoothness,
        fill_sigma_color,
        upsample_radius_px,
        upsample_epsilon,
        stretch_percentiles,
    )


@implementation(
    "filtering",
    "wls",
    outputs=FILTERING_OUTPUTS,
    captions=FILTERING_CAPTIONS,
)
def wls_node(
    base: np.ndarray,
    disparity: Mapping,
    *,
    smoothness: float = param(
        500.0, "FGS lambda at full size: it smooths over about its square root in px"
    ),
    sigma_color: float = param(
        1.5, "FGS colour sigma: edges of the guide stronger than this stop it"
    ),
    fill: str = FILL,
    fill_smoothness: float = FILL_SMOOTHNESS,
    fill_sigma_color: float = FILL_SIGMA_COLOR,
    upsample_radius_px: int = UPSAMPLE_RADIUS_PX,
    upsample_epsilon: float = UPSAMPLE_EPSILON,
    stretch_percentiles: list = STRETCH_PERCENTILES,
) -> dict:
    """Weighted-least-squares smoothing (the fast global smoother of ximgproc, the solver behind
    its DisparityWLSFilter) of the known values, then hole filling, at the disparity's size,
    with the coefficients of its guided upsampling to full size.

    ``smoothness`` is FGS's lambda at full size; FGS smooths over about sqrt(lambda) px, so at
    the working size it is scaled by the squared scale to smooth as far in full-size px. The
    fill's lambda is used as is: holes are filled at least as far as at full size.
    """

    def smooth(known: np.ndarray, guide_u8: np.ndarray, sigma_gain: float) -> np.ndarray:
        working_smoothness = smoothness * (known.shape[1] / base.shape[1]) ** 2
        smoothed = normalized_smoother(
            known, guide_u8, working_smoothness, sigma_color * sigma_gain
        )
        smoothed[~np.isfinite(known)] = np.nan
        return smoothed

    return filter_at_map_size(
        base,
        disparity,
        smooth,
        fill,
        fill_smoothness,
        fill_sigma_color,
        upsample_radius_px,
        upsample_epsilon,
        stretch_percentiles,
    )
