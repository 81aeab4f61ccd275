"""What the camera adds to the light: the lamps' bloom, sensor noise and clipping."""

from __future__ import annotations

import numpy as np

GLOW_EXTENT_RADII = 10.0
_GLOW_SCALE_RADII = 1.5  # bloom half-opacity distance beyond the core edge
_GLOW_PEAK = 250.0  # brightest glow channel; stays below the clip level so cores do not grow
_CAP = 254.0  # everything that is not meant to be blown out stays below (255, 255, 255)


def blend_glow(
    rgb: np.ndarray,
    centre_px: tuple[float, float],
    radius_px: float,
    colour: tuple,
    scale_radii: float = _GLOW_SCALE_RADII,
) -> None:
    """Blend a lamp's bloom into rgb in place.

    Opacity is 1 on the core and 1 / (1 + ((r - R) / g R)**2) outside (with the bloom width g
    ``scale_radii``, 1.5: 0.9 at 1.5 R, 0.36 at 3 R), windowed smoothly to 0 at 10 R; blending
    (not adding) keeps the lamp's hue where the bloom dominates.
    """
    reach = int(np.ceil(GLOW_EXTENT_RADII * radius_px))
    cx, cy = int(round(centre_px[0])), int(round(centre_px[1]))
    y0, y1 = max(cy - reach, 0), min(cy + reach + 1, rgb.shape[0])
    x0, x1 = max(cx - reach, 0), min(cx + reach + 1, rgb.shape[1])
    ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    xs = np.arange(x0, x1, dtype=np.float32)[None, :]
    dist_px = np.hypot(xs - centre_px[0], ys - centre_px[1])
    outside = np.maximum(dist_px - radius_px, 0.0) / (scale_radii * radius_px)
    window = np.clip(1.0 - (dist_px / (GLOW_EXTENT_RADII * radius_px)) ** 4, 0.0, 1.0) ** 2
    alpha = (window / (1.0 + outside**2))[..., None]
    glow_rgb = _GLOW_PEAK * np.array(colour, np.float32) / max(colour)
    patch = rgb[y0:y1, x0:x1]
    patch[:] = patch * (1.0 - alpha) + alpha * glow_rgb


def sensor_readout(
    rgb: np.ndarray,
    blown: np.ndarray,
    hot_pixels: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
) -> np.ndarray:
    """Shot and read noise, clipping below white, then the blown-out regions and hot pixels.

    The noise is triangular with unit variance (difference of two uniforms): close enough to
    Gaussian for a mild sensor noise and several times cheaper to draw.
    """
    image = rng.random(rgb.shape, dtype=np.float32)
    image -= rng.random(rgb.shape, dtype=np.float32)
    image *= np.sqrt(6.0 * (2.0**2 + 0.03 * rgb))
    image += rgb
    np.clip(image, 0.0, _CAP, out=image)
    image[blown] = 255.0
    image[hot_pixels] = 255.0
    return np.rint(image).astype(np.uint8)
