"""Stage 7, luminance: V_S from colour class and depth (Sect. 4.3, Eq. 9-11).

Eq. (11): V_S = C_intensity * C_color(S) * d(p_S)^2, with d the filtered disparity at the
highlight. Here d is taken in percent of the image width, so one C_intensity gives the same
look at any resolution, and V_S is in units of the image's full scale (1.0 = G_max).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from starfx.engine.registry import implementation

# Eq. (10) as (class, from_deg, to_deg) ranges; hues in no range are "others".
PAPER_HUE_CLASSES = [
    ["red", 0.0, 30.0],
    ["yellow", 30.0, 75.0],
    ["green", 75.0, 165.0],
    ["red", 330.0, 360.0],
]
# Eq. (9).
PAPER_COLOR_WEIGHTS = {"red": 0.3, "yellow": 1.0, "green": 0.4, "others": 0.2}


def color_class(hue_deg: float, hue_classes: list[list]) -> str:
    """Eq. (10): the class whose [from, to) range holds the hue, else ``others``."""
    for name, start, stop in hue_classes:
        if start <= hue_deg < stop:
            return name
    return "others"


def sample_disparity(disparity: np.ndarray, x: float, y: float, radius_px: float) -> float | None:
    """Median of the known disparities within ``radius_px`` of the centroid, or None.

    A blown-out core has no texture to match, so its own disparity is unreliable; the disc
    reaches its glow, which moves with the lamp.
    """
    height, width = disparity.shape
    reach = int(np.ceil(radius_px))
    top, bottom = max(0, int(y) - reach), min(height, int(y) + reach + 2)
    left, right = max(0, int(x) - reach), min(width, int(x) + reach + 2)
    rows, cols = np.mgrid[top:bottom, left:right]
    inside = (cols - x) ** 2 + (rows - y) ** 2 <= radius_px**2
    values = disparity[top:bottom, left:right][inside]
    values = values[np.isfinite(values)]
    return float(np.median(values)) if len(values) else None


def luminance(c_intensity: float, color_weight: float, disparity_percent: float) -> float:
    """Eq. (11): V_S = C_intensity * C_color * d^2."""
    return c_intensity * color_weight * disparity_percent**2


@implementation("luminance", "paper", outputs={"records": "table"})
def paper(
    highlights: Mapping,
    color: Mapping,
    filtering: Mapping,
    *,
    c_intensity: float = 1.0,
    color_weights: dict = PAPER_COLOR_WEIGHTS,
    hue_classes: list = PAPER_HUE_CLASSES,
    sample_radius_factor: float = 1.5,
) -> dict:
    """Per highlight: color_class, disparity (px, None if unknown) and luminance.

    A highlight with no known disparity nearby (the paper's Fig. 10 failure) is given the median
    disparity of the whole map, flagged ``depth_fallback``, so it still gets a star.
    """
    disparity = filtering["disparity"]
    width = disparity.shape[1]
    known = disparity[np.isfinite(disparity)]
    typical = float(np.median(known)) if len(known) else None
    records = []
    for highlight, colour in zip(highlights["records"], color["records"], strict=True):
        sampled = sample_disparity(
            disparity, highlight["x"], highlight["y"], sample_radius_factor * highlight["radius_px"]
        )
        used = sampled if sampled is not None else typical
        name = color_class(colour["hue_deg"], hue_classes)
        weight = color_weights.get(name, color_weights.get("others", 0.0))
        value = (
            0.0 if used is None else luminance(c_intensity, weight, 100.0 * max(used, 0) / width)
        )
        records.append(
            {
                "color_class": name,
                "disparity": sampled,
                "depth_fallback": sampled is None,
                "luminance": value,
            }
        )
    return {"records": records}
