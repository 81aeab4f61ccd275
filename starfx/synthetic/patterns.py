"""Tileable noise and anti-aliased stripes: the textures the synthetic street is drawn with."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TILE_PX = 512


@dataclass(frozen=True)
class Tiles:
    coarse: np.ndarray  # tileable fractal noise, unit std, for stains and clouds
    fine: np.ndarray  # tileable nearly white noise, unit std, for grain


def fractal_tile(rng: np.random.Generator, size: int, exponent: float) -> np.ndarray:
    """Tileable noise with a 1/f**exponent amplitude spectrum, zero mean and unit std."""
    freq = np.hypot(np.fft.fftfreq(size)[:, None], np.fft.rfftfreq(size)[None, :])
    freq[0, 0] = 1.0
    spectrum = np.fft.rfft2(rng.standard_normal((size, size))) / freq**exponent
    spectrum[0, 0] = 0.0
    tile = np.fft.irfft2(spectrum, s=(size, size))
    return (tile / tile.std()).astype(np.float32)


def sample_tile(tile: np.ndarray, u_texel: np.ndarray, v_texel: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a tileable texture at (possibly negative) texel coordinates.

    cv2 wraps out-of-range coordinates itself; its fixed-point maps need |coordinate| < 32k.
    """
    u, v = np.broadcast_arrays(u_texel, v_texel)
    map_u = u.astype(np.float32, copy=False)
    map_v = v.astype(np.float32, copy=False)
    return cv2.remap(tile, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def band(coord: np.ndarray, low: float, high: float, px_per_unit: np.ndarray) -> np.ndarray:
    """Anti-aliased indicator of low <= coord < high."""
    inside = np.minimum(coord - low, high - coord) * px_per_unit + 0.5
    return np.clip(inside, 0.0, 1.0)


def periodic_box(
    coord: np.ndarray, period: float, start: float, length: float, px_per_unit: np.ndarray
) -> np.ndarray:
    """Anti-aliased indicator of [start, start + length) + k * period along coord.

    Where the period shrinks below ~3 px the pattern fades to its mean instead of aliasing.
    """
    half_period = 0.5 * period
    centre = start + 0.5 * length
    dist_to_centre = np.abs(np.mod(coord - centre + half_period, period) - half_period)
    cover = np.clip((0.5 * length - dist_to_centre) * px_per_unit + 0.5, 0.0, 1.0)
    fade = np.clip(period * px_per_unit / 3.0 - 1.0, 0.0, 1.0)
    mean = length / period
    return mean + fade * (cover - mean)
