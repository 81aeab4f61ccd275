"""Night scenes with known lights, for measuring the highlight, colour and luminance stages.

Each scene is a ``starfx.synthetic.Scene``: a stereo pair, the truth disparity in the base frame
and the lamps (centroid, core radius, colour class, disparity). Besides the project's synthetic
street, real textures get lamps inserted at known disparities, in both views, with the
distractors that Eq. (5) must reject: a large blown-out area, an elongated bright strip, small
glints and single hot pixels. The real stereo pair is the Middlebury motorcycle that
scikit-image ships (dense truth disparity); a single real photo becomes a pair by shifting it
along a slanted plane of known disparity.

A lamp, as in the synthetic street: a core disc clipped to (255, 255, 255) in both views, a
bloom of its colour blended around it that moves with its disparity, and everything else kept
below the clip level. Lamps stand in front of what lies behind them (their disparity is above
the truth's around them), so the ring of Eq. (11)'s sampling sees farther background too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from starfx.evaluation import require
from starfx.stages.color import rgb_to_hsv
from starfx.stages.luminance import PAPER_HUE_CLASSES, color_class
from starfx.stages.render import linear_to_srgb, srgb_to_linear
from starfx.synthetic import (
    Lamp,
    Scene,
    blend_glow,
    hand_held_homography,
    night_scene,
)

# Lamp colours per class of Eq. (10), hues well inside their class ranges.
LAMP_COLOURS = (
    (1.0, 0.75, 0.2),  # sodium: yellow
    (1.0, 0.62, 0.12),  # deep sodium: yellow
    (1.0, 0.14, 0.08),  # signal and tail lights: red
    (1.0, 0.1, 0.3),  # magenta-red neon: red
    (0.15, 1.0, 0.4),  # signal: green
    (0.6, 0.8, 1.0),  # white LED: others
    (0.3, 0.4, 1.0),  # blue beacon: others
)
# The second shot's pose: roll and zoom about the image centre, then a vertical shift.
HAND_HELD_ROLL_DEG, HAND_HELD_ZOOM, HAND_HELD_SHIFT_Y_FRACTION = 0.5, 1.004, 0.004
_NIGHT_EXPOSURE = 0.06  # linear gain that turns a daylight photo into a night shot
_NIGHT_TINT = (1.0, 0.92, 0.8)  # sodium-lit night
_CAP = 254.0  # nothing but lamp cores and distractors reaches the clip level
_GLOW_SCALE_RADII = (0.5, 1.5)  # range of the lamps' bloom widths: hazy or crisp air
_IN_FRONT_PX = (0.0, 15.0)  # range of a lamp's disparity above the nearest surface behind it
_TRUTH_RADII = 3.0  # the truth disparity is the lamp's within this many core radii


@dataclass(frozen=True)
class _Light:
    x: float  # centre in the base view, px
    y: float
    radius_px: float
    rgb: tuple[float, float, float]
    disparity: float
    glow_scale_radii: float  # bloom half-opacity distance beyond the core edge, in core radii

    def blend(self, rgb: np.ndarray, x: float, y: float) -> None:
        """Its bloom around (x, y) into ``rgb``, in place (``synthetic.blend_glow``)."""
        blend_glow(rgb, (x, y), self.radius_px, self.rgb, self.glow_scale_radii)


def synthetic_scene(hand_held_match: bool, width: int = 1200, height: int = 800) -> Scene:
    """The project's synthetic night street, its match view aligned or shot hand-held."""
    if hand_held_match:
        return night_scene(width, height)
    return night_scene(width, height, roll_deg=0.0, shift_y_px=0.0, zoom=1.0)


def motorcycle_scene(hand_held_match: bool, seed: int = 1, lamp_count: int = 12) -> Scene:
    """The Middlebury motorcycle pair at night with lamps in front of its surfaces."""
    base, match, truth = require("skimage.data").stereo_motorcycle()
    truth = np.where(np.isfinite(truth), truth, np.nan).astype(np.float32)
    return lit_scene(base, match, truth, seed, lamp_count, hand_held_match)


def slanted_photo_scene(
    photo: np.ndarray,
    hand_held_match: bool,
    seed: int = 2,
    lamp_count: int = 12,
    disparity_range_px: tuple[float, float] = (4.0, 40.0),
) -> Scene:
    """A single photo as a stereo pair of a plane whose disparity grows from top to bottom."""
    height, width = photo.shape[:2]
    top_px, bottom_px = disparity_range_px
    rows = np.arange(height, dtype=np.float32)
    row_disparity = top_px + (bottom_px - top_px) * rows / (height - 1)
    truth = np.repeat(row_disparity[:, None], width, axis=1)
    # Match column x_m sees the base point x_m + d: d depends on the row only.
    map_x = np.arange(width, dtype=np.float32)[None, :] + row_disparity[:, None]
    map_y = np.repeat(rows[:, None], width, axis=1)
    match = cv2.remap(photo, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    truth[map_x >= width] = np.nan
    return lit_scene(photo, match, truth, seed, lamp_count, hand_held_match)


def rocket_scene(hand_held_match: bool) -> Scene:
    """scikit-image's rocket photo (a launch pad at dusk) on a slanted plane, with lamps."""
    return slanted_photo_scene(require("skimage.data").rocket(), hand_held_match)


SCENES: dict[str, Callable[[], Scene]] = {
    "synthetic": lambda: synthetic_scene(False),
    "synthetic hand-held": lambda: synthetic_scene(True),
    "motorcycle": lambda: motorcycle_scene(False),
    "motorcycle hand-held": lambda: motorcycle_scene(True),
    "rocket hand-held": lambda: rocket_scene(True),
}


def lit_scene(
    base: np.ndarray,
    match: np.ndarray,
    truth: np.ndarray,
    seed: int,
    lamp_count: int,
    hand_held_match: bool,
) -> Scene:
    """A rectified daylight pair (uint8 RGB) as a night shot with lamps and distractors."""
    rng = np.random.default_rng(seed)
    height, width = base.shape[:2]
    base_rgb, match_rgb = _night(base), _night(match)
    base_blown = np.zeros((height, width), bool)
    match_blown = np.zeros((height, width), bool)
    truth = truth.copy()
    keep_out = _paint_distractors(rng, truth, base_blown, match_blown)
    lights = _place_lights(rng, truth, lamp_count, keep_out)
    rows, cols = np.mgrid[0:height, 0:width]
    for light in lights:
        light.blend(base_rgb, light.x, light.y)
        light.blend(match_rgb, light.x - light.disparity, light.y)
        base_blown |= np.hypot(cols - light.x, rows - light.y) <= light.radius_px
        match_blown |= np.hypot(cols - light.x + light.disparity, rows - light.y) <= light.radius_px
        near = np.hypot(cols - light.x, rows - light.y) <= _TRUTH_RADII * light.radius_px
        truth[near] = light.disparity
    homography = (
        hand_held_homography(
            width, height, -HAND_HELD_ROLL_DEG, HAND_HELD_SHIFT_Y_FRACTION * height, HAND_HELD_ZOOM
        )
        if hand_held_match
        else np.eye(3)
    )
    size = (width, height)
    match_rgb = cv2.warpPerspective(match_rgb, homography, size, borderMode=cv2.BORDER_REFLECT)
    warped_blown = cv2.warpPerspective(match_blown.astype(np.float32), homography, size)
    match_blown = warped_blown > 0.5
    hot_pixels = _hot_pixels(rng, (height, width), lights, keep_out)
    base_out = _readout(base_rgb, base_blown, hot_pixels, rng)
    match_out = _readout(match_rgb, match_blown, hot_pixels, rng)
    saturated = np.all(base_out == 255, axis=2)
    lamps = []
    for light in lights:
        core = saturated & (np.hypot(cols - light.x, rows - light.y) <= light.radius_px + 1)
        hue, _, _ = rgb_to_hsv(np.array(light.rgb))
        lamps.append(
            Lamp(
                x=float(cols[core].mean()),
                y=float(rows[core].mean()),
                radius_px=light.radius_px,
                rgb=light.rgb,
                hue_deg=float(hue),
                color_class=color_class(float(hue), PAPER_HUE_CLASSES),
                disparity=light.disparity,
            )
        )
    return Scene(base_out, match_out, truth, tuple(lamps), homography)


def _hot_pixels(
    rng: np.random.Generator,
    shape: tuple[int, int],
    lights: list[_Light],
    keep_out: list[tuple[int, int, int, int]],
    count: int = 4,
) -> tuple[np.ndarray, np.ndarray]:
    """Sensor defects: ``count`` pixels, the same in both views, clear of lamps and distractors."""
    rows, cols = [], []
    while len(rows) < count:
        row, col = int(rng.integers(10, shape[0] - 10)), int(rng.integers(10, shape[1] - 10))
        clear_of_lamps = all(
            np.hypot(col - x, row - light.y) > 6 * light.radius_px
            for light in lights
            for x in (light.x, light.x - light.disparity)
        )
        if clear_of_lamps and not any(_boxes_near((col, row, 1, 1), b, 3) for b in keep_out):
            rows.append(row)
            cols.append(col)
    return np.array(rows), np.array(cols)


def _night(image: np.ndarray) -> np.ndarray:
    """A daylight photo as float RGB (0..255) of a night shot: darkened in linear light."""
    linear = srgb_to_linear(image.astype(np.float32) / 255.0)
    dark = linear * _NIGHT_EXPOSURE * np.array(_NIGHT_TINT, np.float32)
    return linear_to_srgb(dark) * 255.0


def _paint_distractors(
    rng: np.random.Generator, truth: np.ndarray, base_blown: np.ndarray, match_blown: np.ndarray
) -> list[tuple[int, int, int, int]]:
    """Blow out a large area, an elongated strip and two glints, each at the truth's disparity
    there, in both views (in place). Returns their boxes (left, top, width, height)."""
    height, width = truth.shape
    boxes = []
    shapes = [
        (int(0.1 * width), int(0.08 * width)),  # a lit shop window: too large
        (int(0.08 * width), 4),  # a lit sign strip: elongated
        (2, 2),  # glints: too small
        (3, 3),
    ]
    for box_width, box_height in shapes:
        for _ in range(200):
            left = int(rng.integers(int(0.1 * width), int(0.9 * width) - box_width))
            top = int(rng.integers(int(0.05 * height), int(0.95 * height) - box_height))
            region = truth[top : top + box_height, left : left + box_width]
            known = region[np.isfinite(region)]
            apart = all(not _boxes_near((left, top, box_width, box_height), b, 30) for b in boxes)
            if known.size == region.size and apart and left - known.max() > 2:
                break
        else:
            raise ValueError("no room for the distractors in this scene")
        shift = int(round(float(np.median(known))))
        base_blown[top : top + box_height, left : left + box_width] = True
        match_blown[top : top + box_height, left - shift : left - shift + box_width] = True
        boxes.append((left, top, box_width, box_height))
    return boxes


def _boxes_near(a: tuple[int, ...], b: tuple[int, ...], margin: float) -> bool:
    return (
        a[0] < b[0] + b[2] + margin
        and b[0] < a[0] + a[2] + margin
        and a[1] < b[1] + b[3] + margin
        and b[1] < a[1] + a[3] + margin
    )


def _place_lights(
    rng: np.random.Generator,
    truth: np.ndarray,
    count: int,
    keep_out: list[tuple[int, int, int, int]],
) -> list[_Light]:
    """``count`` lamps in front of the surfaces behind them, their glows apart from each other
    and from the distractors, in every colour of ``LAMP_COLOURS`` in turn."""
    height, width = truth.shape
    lights: list[_Light] = []
    for index in range(count):
        for _ in range(2000):
            x = float(rng.uniform(0.05 * width, 0.95 * width))
            y = float(rng.uniform(0.05 * height, 0.95 * height))
            behind = _disc_values(truth, x, y, 12.0)
            if not np.all(np.isfinite(behind)):
                continue
            disparity = float(behind.max() + rng.uniform(*_IN_FRONT_PX))
            # Nearer lamps look larger, with some spread in the lamps' real sizes.
            radius = float(np.clip(0.12 * disparity * rng.uniform(0.85, 1.15), 3.0, 8.0))
            reach = 6.0 * radius
            inside = reach <= x - disparity and x + reach < width and reach <= y < height - reach
            apart = all(
                np.hypot(x - other.x, y - other.y) > 5.0 * (radius + other.radius_px) + 10
                and abs((x - disparity) - (other.x - other.disparity)) + abs(y - other.y)
                > 5.0 * (radius + other.radius_px) + 10
                for other in lights
            )
            clear = all(
                not _boxes_near((left - reach, y - reach, 2 * reach, 2 * reach), box, 0)
                for box in keep_out
                for left in (x, x - disparity)
            )
            if inside and apart and clear:
                colour = LAMP_COLOURS[index % len(LAMP_COLOURS)]
                glow_scale = float(rng.uniform(*_GLOW_SCALE_RADII))
                lights.append(_Light(x, y, radius, colour, disparity, glow_scale))
                break
        else:
            raise ValueError(f"no room for lamp {index + 1} of {count} in this scene")
    return lights


def _disc_values(image: np.ndarray, x: float, y: float, radius_px: float) -> np.ndarray:
    """The values of ``image`` within ``radius_px`` of (x, y)."""
    reach = int(np.ceil(radius_px))
    top, left = max(0, int(y) - reach), max(0, int(x) - reach)
    window = image[top : int(y) + reach + 2, left : int(x) + reach + 2]
    rows, cols = np.mgrid[top : top + window.shape[0], left : left + window.shape[1]]
    return window[np.hypot(cols - x, rows - y) <= radius_px]


def _readout(
    rgb: np.ndarray,
    blown: np.ndarray,
    hot_pixels: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
) -> np.ndarray:
    """Shot and read noise, a cap below white, then the blown-out pixels and hot pixels."""
    noisy = rgb + rng.normal(0.0, 1.0, rgb.shape) * np.sqrt(2.0**2 + 0.03 * rgb)
    image = np.clip(noisy, 0.0, _CAP)
    image[blown] = 255.0
    image[hot_pixels] = 255.0
    return np.rint(image).astype(np.uint8)
