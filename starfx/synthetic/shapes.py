"""Flat shapes for painting into a synthetic view: each a region in base-frame pixel
coordinates with a signed distance from its outline, drawn with 1-px anti-aliasing."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_Sdf = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Shape:
    """A region in base-frame pixel coordinates: its centre, the half sizes of a box about the
    centre that holds it, and a signed distance (px, negative inside) from its outline."""

    x: float
    y: float
    half_width: float
    half_height: float
    sdf: _Sdf

    @property
    def reach(self) -> float:
        """Radius of a disc about the centre that holds the shape."""
        return float(np.hypot(self.half_width, self.half_height))


def ellipse(x: float, y: float, a: float, b: float, angle_deg: float = 0.0) -> Shape:
    """Semi-axes a along ``angle_deg`` (clockwise from +x, y down) and b across it."""
    cos_t, sin_t = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))

    def sdf(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        p = (u - x) * cos_t + (v - y) * sin_t
        q = -(u - x) * sin_t + (v - y) * cos_t
        k = np.sqrt((p / a) ** 2 + (q / b) ** 2)
        gradient = np.sqrt((p / a**2) ** 2 + (q / b**2) ** 2) / np.maximum(k, 1e-6)
        return (k - 1.0) / np.maximum(gradient, 1e-6)

    half_width = np.hypot(a * cos_t, b * sin_t) + 1.0
    half_height = np.hypot(a * sin_t, b * cos_t) + 1.0
    return Shape(x, y, float(half_width), float(half_height), sdf)


def disc(x: float, y: float, radius: float) -> Shape:
    return ellipse(x, y, radius, radius)


def box(x: float, y: float, width: float, height: float, angle_deg: float = 0.0) -> Shape:
    cos_t, sin_t = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))

    def sdf(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        p = np.abs((u - x) * cos_t + (v - y) * sin_t) - width / 2
        q = np.abs(-(u - x) * sin_t + (v - y) * cos_t) - height / 2
        return np.hypot(np.maximum(p, 0.0), np.maximum(q, 0.0)) + np.minimum(np.maximum(p, q), 0.0)

    half_width = 0.5 * (width * abs(cos_t) + height * abs(sin_t)) + 1.0
    half_height = 0.5 * (width * abs(sin_t) + height * abs(cos_t)) + 1.0
    return Shape(x, y, float(half_width), float(half_height), sdf)


def union(*shapes: Shape) -> Shape:
    x = float(np.mean([s.x for s in shapes]))
    y = float(np.mean([s.y for s in shapes]))
    half_width = max(abs(s.x - x) + s.half_width for s in shapes)
    half_height = max(abs(s.y - y) + s.half_height for s in shapes)

    def sdf(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.minimum.reduce([s.sdf(u, v) for s in shapes])

    return Shape(x, y, float(half_width), float(half_height), sdf)


def coverage(sdf: np.ndarray) -> np.ndarray:
    """Share of a pixel inside the outline: 1-px anti-aliasing, so edges are sharp."""
    return np.clip(0.5 - sdf, 0.0, 1.0)
