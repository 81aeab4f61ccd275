"""Stage 4, filtering: joint bilateral filter of the disparity, guided by the base image (Sect. 3).

Unknown disparities must not leak into known ones, so the filter is applied as a normalized
convolution: filter(d * valid) / filter(valid), both with the base image's bilateral weights.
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


@implementation(
    "filtering",
    "joint-bilateral",
    outputs={"disparity": "map", "preview": "preview"},
)
def joint_bilateral_node(
    base: np.ndarray,
    disparity: Mapping,
    *,
    diameter_px: int = 9,
    sigma_color: float = 25.0,
    sigma_space_px: float = 9.0,
) -> dict:
    """Filtered disparity in the base frame, NaN where unknown, larger = nearer."""
    guide = to_unit(base) * np.float32(255.0)
    filtered = joint_bilateral(
        disparity["disparity"], guide, diameter_px, sigma_color, sigma_space_px
    )
    return {"disparity": filtered, "preview": to_preview(colorize_disparity(filtered))}
