"""Stage 1, features: ORB keypoints and descriptors on the base and the match image (Sect. 3).

Large images are shrunk first (``max_side_px``): the self-calibration fits a few parameters to
hundreds of matches, and keypoints a pixel or two off at full size do not move it.
"""

from __future__ import annotations

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import (
    full_scale,
    luma,
    same_pixels,
    shrink,
    stretch_contrast,
    to_gray8,
    to_preview,
)

# Columns of a keypoint array: what cv2.KeyPoint holds, as float32.
KEYPOINT_COLUMNS = ("x", "y", "size", "angle", "response", "octave")


def detect_orb(
    gray: np.ndarray,
    n_features: int,
    scale_factor: float,
    n_levels: int,
    fast_threshold: int,
) -> tuple[np.ndarray, np.ndarray]:
    """ORB keypoints, (N, 6) float32 (``KEYPOINT_COLUMNS``), and (N, 32) uint8 descriptors."""
    orb = cv2.ORB_create(
        nfeatures=n_features,
        scaleFactor=scale_factor,
        nlevels=n_levels,
        fastThreshold=fast_threshold,
    )
    keypoints, descriptors = orb.detectAndCompute(gray, None)
    if descriptors is None:
        return no_keypoints()
    table = np.array(
        [(k.pt[0], k.pt[1], k.size, k.angle, k.response, k.octave) for k in keypoints], np.float32
    )
    return table, descriptors


def no_keypoints() -> tuple[np.ndarray, np.ndarray]:
    """``detect_orb``'s keypoints and descriptors when there are none."""
    return np.zeros((0, len(KEYPOINT_COLUMNS)), np.float32), np.zeros((0, 32), np.uint8)


def shrunk_gray8(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w) uint8 luma of an RGB image at (width, height) ``size``. When shrunk, the luma is
    taken first, so area averaging runs over one channel instead of three."""
    if (image.shape[1], image.shape[0]) == tuple(size):
        return to_gray8(image)
    gray = shrink(luma(image), size)
    if gray.dtype == np.uint8:
        return gray
    levels = gray.astype(np.float32) * np.float32(255.0 / full_scale(image.dtype)) + 0.5
    return np.clip(levels, 0, 255).astype(np.uint8)


def to_full_size(keypoints: np.ndarray, scale_x: float, scale_y: float) -> np.ndarray:
    """Keypoints found on an image shrunk by (scale_x, scale_y), in full-size pixels: a shrunk
    pixel's centre x lies at (x + 0.5) / scale_x - 0.5 in the full-size image."""
    rescaled = keypoints.copy()
    rescaled[:, 0] = (keypoints[:, 0] + 0.5) / scale_x - 0.5
    rescaled[:, 1] = (keypoints[:, 1] + 0.5) / scale_y - 0.5
    rescaled[:, 2] = keypoints[:, 2] / scale_x
    return rescaled


def keypoint_preview(image: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    preview = to_preview(image)
    scale = preview.shape[1] / image.shape[1]
    for x, y in np.rint(keypoints[:, :2] * scale).astype(int).tolist():
        cv2.circle(preview, (x, y), 2, (0, 255, 0), 1, cv2.LINE_AA)
    return preview


@implementation(
    "features",
    "orb",
    outputs={
        "base_keypoints": "array",
        "base_descriptors": "array",
        "match_keypoints": "array",
        "match_descriptors": "array",
        "image_size": "table",
        "preview": "preview",
    },
    captions={"preview": "ORB keypoints on the base image"},
)
def orb(
    base: np.ndarray,
    match: np.ndarray,
    *,
    n_features: int = param(5000, "ORB keypoints kept per image, at most", bounds=(1, None)),
    scale_factor: float = param(
        1.2, "ORB's pyramid: each level this many times smaller", bounds=(1.01, 4.0)
    ),
    n_levels: int = param(8, "ORB's pyramid levels", bounds=(1, 32)),
    fast_threshold: int = param(20, "FAST corner threshold, in levels of the stretched image"),
    stretch_percentiles: list = param(
        [0.5, 99.5],
        "contrast stretch between these percentiles first ([0, 100]: none)",
        bounds=(0.0, 100.0),
    ),
    max_side_px: int = param(
        1600,
        "images are shrunk so the longer side is at most this (0: no limit)",
        bounds=(64, None),
    ),
) -> dict:
    """ORB (oriented FAST + rotated BRIEF) on both images, as the paper uses, after a contrast
    stretch between ``stretch_percentiles`` (``[0, 100]`` leaves the images as they are).

    Images whose longer side exceeds ``max_side_px`` (0: no limit) are shrunk to it first;
    keypoints are given in full-size pixels either way. Two identical images (a lone shot, its
    own match) have nothing to match, and calibration takes them for a lone shot without
    looking at matches: none are detected.
    """
    low, high = stretch_percentiles
    height, width = base.shape[:2]
    scale = min(1.0, max_side_px / max(width, height)) if max_side_px > 0 else 1.0
    small = (max(1, round(width * scale)), max(1, round(height * scale)))

    def detect(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        keypoints, descriptors = detect_orb(
            stretch_contrast(shrunk_gray8(image, small), low, high),
            n_features,
            scale_factor,
            n_levels,
            fast_threshold,
        )
        return to_full_size(keypoints, small[0] / width, small[1] / height), descriptors

    if same_pixels(match, base):
        base_keypoints, base_descriptors = no_keypoints()
        match_keypoints, match_descriptors = base_keypoints, base_descriptors
    else:
        base_keypoints, base_descriptors = detect(base)
        match_keypoints, match_descriptors = detect(match)
    return {
        "base_keypoints": base_keypoints,
        "base_descriptors": base_descriptors,
        "match_keypoints": match_keypoints,
        "match_descriptors": match_descriptors,
        "image_size": {"width": width, "height": height},
        "preview": keypoint_preview(base, base_keypoints),
    }
