"""Stage 8, render: a star texture added at every highlight (Sect. 5, Eq. 12).

Eq. (12): I(p + p_S) = I(p + p_S) + alpha(p) * (R_S, G_S, B_S), with alpha the N x N star
texture centred on the highlight's centroid p_S and (R_S, G_S, B_S) the RGB of the highlight's
(H_S, S_S, V_S). The pattern keeps its shape at any luminance: a weaker light shows less of it.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from starfx.engine.registry import implementation
from starfx.stages._pixels import full_scale, to_preview, to_unit


def texture_alpha(texture: np.ndarray, size_px: int) -> np.ndarray:
    """The texture as an (N, N) float32 alpha in [0, 1] with its peak at the centre pixel."""
    alpha = to_unit(texture).mean(axis=2) if texture.ndim == 3 else to_unit(texture)
    interpolation = cv2.INTER_AREA if size_px < alpha.shape[0] else cv2.INTER_LINEAR
    alpha = cv2.resize(alpha, (size_px, size_px), interpolation=interpolation)
    peak = float(alpha.max())
    return alpha / peak if peak > 0 else alpha


def hsv_to_rgb(hue_deg: float, saturation: float, value: float) -> np.ndarray:
    """(R, G, B) of an HSV colour, the inverse of Eq. (7); ``value`` may exceed 1."""
    sector = (hue_deg % 360.0) / 60.0
    chroma = value * saturation
    second = chroma * (1 - abs(sector % 2 - 1))
    index = int(sector) % 6
    red, green, blue = [
        (chroma, second, 0),
        (second, chroma, 0),
        (0, chroma, second),
        (0, second, chroma),
        (second, 0, chroma),
        (chroma, 0, second),
    ][index]
    floor = value - chroma
    return np.array([red + floor, green + floor, blue + floor], np.float32)


def add_star(canvas: np.ndarray, alpha: np.ndarray, x: float, y: float, rgb: np.ndarray) -> None:
    """Eq. (12) in place on a float (H, W, 3) canvas, with sub-pixel placement of the centre."""
    size = alpha.shape[0]
    column, row = int(np.floor(x)), int(np.floor(y))
    shift = np.float32([[1, 0, x - column], [0, 1, y - row]])
    patch = cv2.warpAffine(alpha, shift, (size + 1, size + 1), flags=cv2.INTER_LINEAR)
    top, left = row - size // 2, column - size // 2
    height, width = canvas.shape[:2]
    crop_top, crop_left = max(0, -top), max(0, -left)
    crop_bottom = min(size + 1, height - top)
    crop_right = min(size + 1, width - left)
    if crop_bottom <= crop_top or crop_right <= crop_left:
        return
    region = canvas[top + crop_top : top + crop_bottom, left + crop_left : left + crop_right]
    region += patch[crop_top:crop_bottom, crop_left:crop_right, None] * rgb


def render_stars(
    image: np.ndarray,
    alpha: np.ndarray,
    stars: list[tuple[float, float, np.ndarray]],
) -> np.ndarray:
    """The image with every (x, y, rgb) star added, in the image's own pixel type."""
    canvas = to_unit(image)
    for x, y, rgb in stars:
        add_star(canvas, alpha, x, y, rgb)
    scale = full_scale(image.dtype)
    if np.issubdtype(image.dtype, np.integer):
        return np.clip(canvas * scale + 0.5, 0, scale).astype(image.dtype)
    return np.maximum(canvas, 0).astype(image.dtype)


def texture_size(image_shape: tuple[int, ...], size_fraction: float) -> int:
    """N: an odd side, ``size_fraction`` of the image's shorter side."""
    return max(3, int(round(size_fraction * min(image_shape[:2]))) // 2 * 2 + 1)


@implementation(
    "render",
    "eq12",
    outputs={"image": "image", "preview": "preview"},
    files={"texture": "textures"},
)
def eq12(
    base: np.ndarray,
    highlights: Mapping,
    color: Mapping,
    luminance: Mapping,
    *,
    texture: str | np.ndarray = "aperture-6",
    size_fraction: float = 0.3,
    strength: float = 1.0,
) -> dict:
    """The paper's rendering. ``texture`` names a shipped texture or an image path in the
    pipeline; the engine hands this function its decoded pixels. ``strength`` scales every star.
    """
    alpha = texture_alpha(texture, texture_size(base.shape, size_fraction))
    stars = [
        (h["x"], h["y"], strength * hsv_to_rgb(c["hue_deg"], c["saturation"], v["luminance"]))
        for h, c, v in zip(
            highlights["records"], color["records"], luminance["records"], strict=True
        )
    ]
    image = render_stars(base, alpha, stars)
    return {"image": image, "preview": to_preview(image)}
