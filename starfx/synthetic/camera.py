"""The pinhole camera of the synthetic street and the hand-held pose of its second shot."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CAMERA_HEIGHT_M = 1.5
_HORIZON_FRAC = 0.42
_NEAR_DISPARITY_FRAC = 0.06  # ground disparity at the bottom row, in units of image width


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    canvas_width: int  # layers reach past the right border: match column x shows base x + d
    focal_px: float
    cx: float
    cy: float
    baseline_m: float

    def disparity(self, z_m: float) -> float:
        return self.focal_px * self.baseline_m / z_m

    def project(self, x_m: float, height_m: float, z_m: float) -> tuple[float, float]:
        scale = self.focal_px / z_m
        return self.cx + x_m * scale, self.cy + (CAMERA_HEIGHT_M - height_m) * scale


def make_camera(width: int, height: int) -> Camera:
    cy = _HORIZON_FRAC * (height - 1)
    near_disparity = _NEAR_DISPARITY_FRAC * width
    baseline_m = near_disparity * CAMERA_HEIGHT_M / (height - 1 - cy)
    pad = int(np.ceil(near_disparity)) + 4
    return Camera(width, height, width + pad, float(width), (width - 1) / 2.0, cy, baseline_m)


def hand_held_homography(
    width: int, height: int, roll_deg: float, shift_y_px: float, zoom: float
) -> np.ndarray:
    """Ideal match -> the match of a second, hand-held shot: roll (clockwise on screen for a
    positive angle) and isotropic zoom about the image centre, then a vertical shift."""
    centre_x, centre_y = (width - 1) / 2.0, (height - 1) / 2.0
    cos_t, sin_t = np.cos(np.deg2rad(roll_deg)), np.sin(np.deg2rad(roll_deg))
    to_centre = np.array([[1.0, 0.0, -centre_x], [0.0, 1.0, -centre_y], [0.0, 0.0, 1.0]])
    roll_zoom = np.array(
        [[zoom * cos_t, -zoom * sin_t, 0.0], [zoom * sin_t, zoom * cos_t, 0.0], [0.0, 0.0, 1.0]]
    )
    back = np.array([[1.0, 0.0, centre_x], [0.0, 1.0, centre_y + shift_y_px], [0.0, 0.0, 1.0]])
    return back @ roll_zoom @ to_centre
