"""Pixel helpers shared by the stages: value scales, gray conversion and small previews."""

from __future__ import annotations

import cv2
import numpy as np

PREVIEW_MAX_SIDE = 960


def full_scale(dtype: np.dtype) -> float:
    """G_max of the paper's Eq. (4): the value of a clipped channel for this pixel type."""
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max)
    return 1.0


def to_gray8(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 luma of an (H, W, 3) RGB image of any pixel type."""
    scaled = to_unit(image)
    gray = cv2.cvtColor(scaled, cv2.COLOR_RGB2GRAY)
    return np.clip(gray * 255.0 + 0.5, 0, 255).astype(np.uint8)


def stretch_contrast(gray: np.ndarray, low_percent: float, high_percent: float) -> np.ndarray:
    """Map the ``low``-``high`` percentile range of a dark night image linearly onto 0-255, so
    FAST's fixed threshold sees the same contrast as in a daylight image."""
    low, high = np.percentile(gray, [low_percent, high_percent])
    if high - low < 1:
        return gray
    scaled = (gray.astype(np.float32) - low) * (255.0 / (high - low))
    return np.clip(scaled + 0.5, 0, 255).astype(np.uint8)


def to_unit(image: np.ndarray) -> np.ndarray:
    """float32 copy with full scale mapped to 1.0."""
    return image.astype(np.float32) / np.float32(full_scale(image.dtype))


def to_preview(image: np.ndarray, max_side: int = PREVIEW_MAX_SIDE) -> np.ndarray:
    """(h, w, 3) uint8 picture no larger than ``max_side`` for a person to look at.

    Always a new array: previews are drawn on, and a stage never changes its inputs.
    """
    if image.ndim == 2:
        image = image[:, :, np.newaxis].repeat(3, axis=2)
    if image.dtype != np.uint8:
        image = np.clip(to_unit(image) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    scale = min(1.0, max_side / max(image.shape[:2]))
    if scale < 1.0:
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return image.copy()


def colorize_disparity(disparity: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 perceptual colour map of a disparity map (viridis), unknown in black."""
    finite = np.isfinite(disparity)
    if not finite.any():
        return np.zeros((*disparity.shape, 3), np.uint8)
    low, high = np.percentile(disparity[finite], [1, 99])
    span = max(float(high - low), 1e-6)
    normalized = np.clip((np.where(finite, disparity, low) - low) / span, 0, 1)
    bgr = cv2.applyColorMap((normalized * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    rgb[~finite] = 0
    return rgb
