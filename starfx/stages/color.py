"""Stage 6, color: hue and saturation of a highlight from its surroundings (Sect. 4.2, Eq. 7-8)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import to_unit


def rgb_to_hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (7): H in degrees [0, 360), S in [0, 1] and V of (..., 3) RGB in [0, 1]."""
    red, green, blue = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    value = rgb.max(axis=-1)
    delta = value - rgb.min(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        saturation = np.where(value > 0, delta / value, 0.0)
        hue = np.select(
            [delta == 0, value == red, value == green],
            [0.0, 60.0 * (green - blue) / delta, 120.0 + 60.0 * (blue - red) / delta],
            240.0 + 60.0 * (red - green) / delta,
        )
    hue = np.where(hue < 0, hue + 360.0, hue)
    return hue, saturation, value


def most_saturated_nearby(
    image: np.ndarray, x: float, y: float, radius_px: float
) -> tuple[float, float, int, int]:
    """Eq. (8): (H, S, column, row) of the most saturated pixel within ``radius_px`` of (x, y)
    in an RGB image of any pixel type.

    Ties in saturation go to the brighter pixel, so dark noise never beats the glow. Only the
    window around the disc is brought to [0, 1], never the whole photo.
    """
    height, width = image.shape[:2]
    reach = int(np.ceil(radius_px))
    top, bottom = max(0, int(y) - reach), min(height, int(y) + reach + 2)
    left, right = max(0, int(x) - reach), min(width, int(x) + reach + 2)
    rows, cols = np.mgrid[top:bottom, left:right]
    inside = (cols - x) ** 2 + (rows - y) ** 2 <= radius_px**2
    hue, saturation, value = rgb_to_hsv(to_unit(image[top:bottom, left:right]))
    candidates = np.flatnonzero(inside)
    best = candidates[np.lexsort((value.ravel()[candidates], saturation.ravel()[candidates]))[-1]]
    return (
        float(hue.ravel()[best]),
        float(saturation.ravel()[best]),
        int(cols.ravel()[best]),
        int(rows.ravel()[best]),
    )


@implementation(
    "color",
    "paper",
    outputs={"records": "table"},
    highlight_records=True,
)
def paper(
    base: np.ndarray,
    highlights: Mapping,
    *,
    neighbourhood_factor: float = param(1.5, "Eq. 8: hue from a disc of this many radii R_S"),
) -> dict:
    """Per highlight: hue_deg and saturation from the disc of radius 1.5 * R_S (Eq. 8)."""
    records = []
    for highlight in highlights["records"]:
        radius = neighbourhood_factor * highlight["radius_px"]
        hue, saturation, column, row = most_saturated_nearby(
            base, highlight["x"], highlight["y"], radius
        )
        records.append({"hue_deg": hue, "saturation": saturation, "color_from": [column, row]})
    return {"records": records}


@implementation("color", "white", outputs={"records": "table"}, highlight_records=True)
def white(highlights: Mapping) -> dict:
    """Every highlight white (S = 0): the tutorials' monochromatic stars, which cannot know the
    colour an overexposed core has lost (the paper's Sect. 6)."""
    return {
        "records": [
            {"hue_deg": 0.0, "saturation": 0.0, "color_from": None} for _ in highlights["records"]
        ]
    }
