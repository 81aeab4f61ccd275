"""The synthetic night street as a stereo pair with its truth: lamps, disparity, the pose."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from starfx.stages.color import rgb_to_hsv
from starfx.stages.luminance import PAPER_HUE_CLASSES, color_class
from starfx.synthetic.camera import hand_held_homography, make_camera
from starfx.synthetic.exposure import blend_glow, sensor_readout
from starfx.synthetic.layout import LAMP_SPECS
from starfx.synthetic.patterns import TILE_PX, Tiles, fractal_tile
from starfx.synthetic.street import core_radius_px, scene_layers
from starfx.synthetic.views import render_base, render_ideal_match

_GLOW_TRUTH_RADII = 3.0  # the truth disparity is the lamp's within this many core radii


@dataclass(frozen=True)
class Lamp:
    """A light source whose core is clipped to white, with its true position, colour and depth."""

    x: float  # centroid of its overexposed core in base image pixel coords (x = column)
    y: float
    radius_px: float  # radius of the saturated (255, 255, 255) core disc
    rgb: tuple[float, float, float]  # the lamp's colour, each 0..1 (used for its glow)
    hue_deg: float  # hue of that colour in degrees, HSV convention
    color_class: str  # "red" | "yellow" | "green" | "others" by the paper's Eq. 10 on hue_deg
    disparity: float  # true disparity of the lamp in px (base x - match x), larger = nearer


@dataclass(frozen=True)
class Scene:
    """A synthetic stereo pair with its truth."""

    base: np.ndarray  # (H, W, 3) uint8 RGB
    match: np.ndarray  # (H, W, 3) uint8 RGB
    disparity: np.ndarray  # (H, W) float32 true disparity in the base frame, NaN where undefined
    lamps: tuple[Lamp, ...]
    match_homography: np.ndarray  # 3x3 float64, match = warp(ideal_match, this)


def _check_lamp_layout(centres: list, radii: list, width: int, height: int) -> None:
    """Raise if a lamp is within 4 radii of the border or of another lamp's glow."""
    for i, ((x, y), radius) in enumerate(zip(centres, radii, strict=True)):
        if min(x, y, width - 1 - x, height - 1 - y) < 4.0 * radius:
            raise ValueError(
                f"lamps do not fit a {width}x{height} image: lamp {i} is near the border"
            )
        for j, ((x_other, y_other), radius_other) in enumerate(zip(centres, radii, strict=True)):
            gap = np.hypot(x - x_other, y - y_other) - _GLOW_TRUTH_RADII * radius_other
            if i != j and gap < 4.0 * radius:
                raise ValueError(
                    f"lamps do not fit a {width}x{height} image: lamps {i} and {j} too close"
                )


def night_scene(
    width: int = 1200,
    height: int = 800,
    seed: int = 0,
    roll_deg: float = 0.6,
    shift_y_px: float = 4.0,
    zoom: float = 1.005,
) -> Scene:
    """Render a deterministic night-street stereo pair with truth disparity and lamps.

    The layout is designed for 3:2 images around 1200 x 800; sizes whose lamp layout breaks
    (lamps near the border or each other) raise ValueError.
    """
    rng = np.random.default_rng(seed)
    cam = make_camera(width, height)
    lamp_disparities = [cam.disparity(spec.z_m) for spec in LAMP_SPECS]
    lamp_radii = [core_radius_px(d) for d in lamp_disparities]
    lamp_centres = [cam.project(spec.x_m, spec.height_m, spec.z_m) for spec in LAMP_SPECS]
    _check_lamp_layout(lamp_centres, lamp_radii, width, height)

    tiles = Tiles(fractal_tile(rng, TILE_PX, 1.6), fractal_tile(rng, TILE_PX, 0.4))
    layers = scene_layers(cam, rng, tiles, lamp_centres)
    base_rgb, disparity, base_blown = render_base(layers, cam)
    ideal_rgb, ideal_blown = render_ideal_match(layers, cam)

    # lens softness, then the bloom, which is optical and so sits on top of everything
    base_rgb = cv2.GaussianBlur(base_rgb, (0, 0), 0.7)
    ideal_rgb = cv2.GaussianBlur(ideal_rgb, (0, 0), 0.7)
    for spec, (x, y), d, radius in zip(
        LAMP_SPECS, lamp_centres, lamp_disparities, lamp_radii, strict=True
    ):
        blend_glow(base_rgb, (x, y), radius, spec.rgb)
        blend_glow(ideal_rgb, (x - d, y), radius, spec.rgb)
        reach = int(np.ceil(_GLOW_TRUTH_RADII * radius))
        x0, y0 = int(round(x)) - reach, int(round(y)) - reach
        ys = np.arange(y0, y0 + 2 * reach + 1)[:, None]
        xs = np.arange(x0, x0 + 2 * reach + 1)[None, :]
        in_glow = (xs - x) ** 2 + (ys - y) ** 2 <= (_GLOW_TRUTH_RADII * radius) ** 2
        disparity[y0 : y0 + 2 * reach + 1, x0 : x0 + 2 * reach + 1][in_glow] = d

    homography = hand_held_homography(width, height, roll_deg, shift_y_px, zoom)
    size = (width, height)
    match_rgb = cv2.warpPerspective(
        ideal_rgb, homography, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
    match_blown = (
        cv2.warpPerspective(
            ideal_blown.astype(np.float32),
            homography,
            size,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT,
        )
        > 0.5
    )

    # hot pixels are sensor defects: the same pixel positions in both views
    hot_pixels = (
        np.array([int(0.06 * height), int(0.04 * height), int(0.93 * height)]),
        np.array([int(0.23 * width), int(0.79 * width), int(0.44 * width)]),
    )
    base = sensor_readout(base_rgb, base_blown, hot_pixels, rng)
    match = sensor_readout(match_rgb, match_blown, hot_pixels, rng)

    saturated = np.all(base == 255, axis=2)
    lamps = []
    for spec, (x, y), d, radius in zip(
        LAMP_SPECS, lamp_centres, lamp_disparities, lamp_radii, strict=True
    ):
        reach = int(np.ceil(radius)) + 2
        x0, y0 = int(round(x)) - reach, int(round(y)) - reach
        rows, cols = np.nonzero(saturated[y0 : y0 + 2 * reach + 1, x0 : x0 + 2 * reach + 1])
        hue = float(rgb_to_hsv(np.array(spec.rgb, np.float64))[0])  # Eq. 7
        lamps.append(
            Lamp(
                x=float(cols.mean() + x0),
                y=float(rows.mean() + y0),
                radius_px=radius,
                rgb=spec.rgb,
                hue_deg=hue,
                color_class=color_class(hue, PAPER_HUE_CLASSES),  # Eq. 10
                disparity=d,
            )
        )
    return Scene(base, match, disparity, tuple(lamps), homography)
