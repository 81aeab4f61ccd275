"""Stage 1, features: ORB keypoints and descriptors on the base and the match image (Sect. 3)."""

from __future__ import annotations

import cv2
import numpy as np

from starfx.engine.registry import implementation
from starfx.stages._pixels import stretch_contrast, to_gray8, to_preview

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
        return np.zeros((0, 6), np.float32), np.zeros((0, 32), np.uint8)
    table = np.array(
        [(k.pt[0], k.pt[1], k.size, k.angle, k.response, k.octave) for k in keypoints], np.float32
    )
    return table, descriptors


def keypoint_preview(image: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    preview = to_preview(image)
    scale = preview.shape[1] / image.shape[1]
    for x, y in keypoints[:, :2] * scale:
        cv2.circle(preview, (round(x), round(y)), 2, (0, 255, 0), 1, cv2.LINE_AA)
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
)
def orb(
    base: np.ndarray,
    match: np.ndarray,
    *,
    n_features: int = 5000,
    scale_factor: float = 1.2,
    n_levels: int = 8,
    fast_threshold: int = 20,
    stretch_percentiles: list = [0.5, 99.5],
) -> dict:
    """ORB (oriented FAST + rotated BRIEF) on both images, as the paper uses, after a contrast
    stretch between ``stretch_percentiles`` (``[0, 100]`` leaves the images as they are)."""
    low, high = stretch_percentiles
    (base_keypoints, base_descriptors), (match_keypoints, match_descriptors) = (
        detect_orb(
            stretch_contrast(to_gray8(image), low, high),
            n_features,
            scale_factor,
            n_levels,
            fast_threshold,
        )
        for image in (base, match)
    )
    height, width = base.shape[:2]
    return {
        "base_keypoints": base_keypoints,
        "base_descriptors": base_descriptors,
        "match_keypoints": match_keypoints,
        "match_descriptors": match_descriptors,
        "image_size": {"width": width, "height": height},
        "preview": keypoint_preview(base, base_keypoints),
    }
