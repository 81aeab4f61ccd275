"""Stars look the same at any resolution: a photo rendered at 1000 px and at 3000 px, the
larger shrunk to the smaller, match on the stars' pixels (ray width and length scale with the
image, not in pixels)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from starfx.engine.graph.resources import shipped_dir
from starfx.stages.render import eq12

LIGHTS = [(300.0, 200.0, 1.0), (620.3, 410.7, 0.5), (800.0, 150.0, 0.25)]  # x, y at 1000 px; V_S
BACKGROUND = 20


def _rendered(width: int, texture: np.ndarray) -> np.ndarray:
    """The three lights on a plain dark photo ``width`` wide (3:2), each at the place that
    shrinking the photo to 1000 px moves it to."""
    height = round(width * 2 / 3)
    scale = width / 1000
    base = np.full((height, width, 3), BACKGROUND, np.uint8)
    at = [((x + 0.5) * scale - 0.5, (y + 0.5) * scale - 0.5) for x, y, _ in LIGHTS]
    highlights = {"records": [{"x": x, "y": y} for x, y in at]}
    color = {"records": [{"hue_deg": 30.0, "saturation": 0.5}] * len(LIGHTS)}
    luminance = {"records": [{"luminance": v} for *_, v in LIGHTS]}
    return eq12(base, highlights, color, luminance, texture=texture)["image"]


# The mean difference on the stars' pixels allowed: a star filter's rays are about a pixel
# wide at 1000 px, where resampling the texture once (to 201 px) or twice (to 601 px, then the
# photo shrunk) differs more than for an iris's broad rays.
@pytest.mark.parametrize(("texture_name", "levels"), [("aperture-6", 3.0), ("star-filter-6", 4.5)])
def test_a_star_keeps_its_look_from_1000_to_3000_px(texture_name, levels):
    path = shipped_dir("textures") / f"{texture_name}.png"
    texture = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    small = _rendered(1000, texture).astype(float)
    big = _rendered(3000, texture)
    shrunk = cv2.resize(big, small.shape[1::-1], interpolation=cv2.INTER_AREA).astype(float)
    stars = np.abs(shrunk - BACKGROUND).sum(axis=2) > 30
    small_stars = np.abs(small - BACKGROUND).sum(axis=2) > 30
    assert stars.mean() > 0.002
    assert abs(small_stars.mean() / stars.mean() - 1) < 0.1, "the same share of the photo"
    assert np.abs(shrunk - small)[stars].mean() <= levels
