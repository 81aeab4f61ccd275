"""Stage 4, filtering: edge-aware smoothing and filling of the disparity, guided by the base image.

The paper smooths with a joint bilateral filter (Sect. 3). Unknown disparities must not leak
into known ones, so every filter here is applied as a normalized convolution:
filter(d * valid) / filter(valid), with the base image's edge-aware weights. Holes (occlusions,
textureless areas, the strip the match view does not see) are then filled, so a lamp in an
occlusion still gets a depth (the paper's Fig. 10 failure): ``fill`` is ``smooth`` (an
edge-aware global interpolation, the fast global smoother [Min et al. 2014] as a normalized
convolution), ``background`` (each hole takes the farther of its row neighbours, right for
occlusions) or ``none``.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from starfx.engine.registry import implementation
from starfx.stages._pixels import colorize_disparity, to_preview, to_unit

MIN_WEIGHT = 1e-3  # share of the window's weight that must be known for a filtered value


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


def fill_background(disparity: np.ndarray) -> np.ndarray:
    """Each NaN takes the smaller (farther) of the nearest known values left and right on its
    row: an occluded pixel belongs to the background beside its occluder."""
    height, width = disparity.shape
    columns = np.broadcast_to(np.arange(width), (height, width))
    known = np.isfinite(disparity)
    left = np.maximum.accumulate(np.where(known, columns, -1), axis=1)
    right = np.minimum.accumulate(np.where(known, columns, width)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(height)[:, None]
    from_left = np.where(left >= 0, disparity[rows, np.clip(left, 0, width - 1)], np.inf)
    from_right = np.where(right < width, disparity[rows, np.clip(right, 0, width - 1)], np.inf)
    filled = np.where(known, disparity, np.minimum(from_left, from_right))
    return np.where(np.isfinite(filled), filled, np.nan).astype(np.float32)


def fill_smooth(
    disparity: np.ndarray, guide_u8: np.ndarray, smoothness: float, sigma_color: float
) -> np.ndarray:
    """NaNs filled by the fast global smoother of the known values, guided by ``guide_u8``."""
    valid = np.isfinite(disparity).astype(np.float32)
    if not valid.any():
        return disparity
    known = np.where(valid > 0, disparity, 0).astype(np.float32)
    smooth = fast_global_smoother(guide_u8, known, smoothness, sigma_color)
    weight = fast_global_smoother(guide_u8, valid, smoothness, sigma_color)
    with np.errstate(invalid="ignore", divide="ignore"):
        interpolated = np.where(weight > MIN_WEIGHT, smooth / weight, np.nan)
    return np.where(valid > 0, disparity, interpolated).astype(np.float32)


def filled(
    disparity: np.ndarray, base: np.ndarray, fill: str, smoothness: float, fill_sigma_color: float
) -> np.ndarray:
    """The map with its holes filled the way ``fill`` (one of ``FILL_CHOICES``) says."""
    if fill == "none":
        return disparity
    if fill == "background":
        return fill_background(disparity)
    guide_u8 = np.clip(to_unit(base) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return fill_smooth(disparity, guide_u8, smoothness, fill_sigma_color)


FILTERING_OUTPUTS = {"disparity": "map", "preview": "preview"}
FILL_CHOICES = {"fill": ("smooth", "background", "none")}


@implementation("filtering", "joint-bilateral", outputs=FILTERING_OUTPUTS, choices=FILL_CHOICES)
def joint_bilateral_node(
    base: np.ndarray,
    disparity: Mapping,
    *,
    diameter_px: int = 9,
    sigma_color: float = 25.0,
    sigma_space_px: float = 9.0,
    fill: str = "smooth",
    fill_smoothness: float = 500.0,
    fill_sigma_color: float = 8.0,
) -> dict:
    """The paper's joint bilateral filter, then hole filling; larger = nearer, NaN only where
    nothing is known at all."""
    guide = to_unit(base) * np.float32(255.0)
    smoothed = joint_bilateral(
        disparity["disparity"], guide, diameter_px, sigma_color, sigma_space_px
    )
    result = filled(smoothed, base, fill, fill_smoothness, fill_sigma_color)
    return {"disparity": result, "preview": to_preview(colorize_disparity(result))}


@implementation("filtering", "wls", outputs=FILTERING_OUTPUTS, choices=FILL_CHOICES)
def wls_node(
    base: np.ndarray,
    disparity: Mapping,
    *,
    smoothness: float = 8000.0,
    sigma_color: float = 1.5,
    fill: str = "smooth",
    fill_smoothness: float = 500.0,
    fill_sigma_color: float = 8.0,
) -> dict:
    """Weighted-least-squares smoothing (the fast global smoother of ximgproc, the solver behind
    its DisparityWLSFilter) as a normalized convolution, then hole filling."""
    guide_u8 = np.clip(to_unit(base) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    known = disparity["disparity"]
    valid = np.isfinite(known).astype(np.float32)
    smooth = fast_global_smoother(
        guide_u8, np.where(valid > 0, known, 0).astype(np.float32), smoothness, sigma_color
    )
    weight = fast_global_smoother(guide_u8, valid, smoothness, sigma_color)
    with np.errstate(invalid="ignore", divide="ignore"):
        smoothed = np.where((valid > 0) & (weight > MIN_WEIGHT), smooth / weight, np.nan)
    result = filled(smoothed.astype(np.float32), base, fill, fill_smoothness, fill_sigma_color)
    return {"disparity": result, "preview": to_preview(colorize_disparity(result))}
