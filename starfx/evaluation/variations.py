"""Variations of a labelled pair, as a photo the labels were not made on may differ from it.

``starfx eval real --vary NAME`` runs each pair also as each variation, its labels moved with
it, to see whether the method holds beyond the photos it was looked at on: another resolution
(``smaller``, ``larger``), a longer exposure that clips more of each lamp and its glare
(``brighter``), a higher ISO (``noisier``), and a second shot taken by hand where the pair came
rectified (``hand-held``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from starfx.evaluation.labels import LabelledPair, PairLabels
from starfx.pixels import full_scale

SMALLER, LARGER = 0.6, 2.0  # image scales
EXPOSURE = 1.4  # brighter: every value times this, clipped at full scale
NOISE = 5.0 / 255.0  # noisier: Gaussian noise of this standard deviation, in full scales
NOISE_SEED = 0
# hand-held: the match turned about its centre, enlarged and moved down, by these
HAND_TURN_DEG, HAND_SCALE, HAND_SHIFT_PX = 0.8, 1.008, 4.0


def scaled(pair: LabelledPair, scale: float) -> LabelledPair:
    """Both images resized by ``scale`` (area-averaged down, cubic up), the labels with them."""
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC

    def resize(image: np.ndarray) -> np.ndarray:
        size = (round(image.shape[1] * scale), round(image.shape[0] * scale))
        return cv2.resize(image, size, interpolation=interpolation)

    def move(labels: tuple) -> tuple:
        return tuple(
            replace(label, x=label.x * scale, y=label.y * scale, radius_px=label.radius_px * scale)
            for label in labels
        )

    labels = PairLabels(move(pair.labels.lights), move(pair.labels.non_sources))
    return replace(pair, base=resize(pair.base), match=resize(pair.match), labels=labels)


def exposed(pair: LabelledPair, factor: float = EXPOSURE) -> LabelledPair:
    """Both images as a longer exposure: every value times ``factor``, clipped."""

    def expose(image: np.ndarray) -> np.ndarray:
        top = full_scale(image.dtype)
        return np.clip(image.astype(np.float64) * factor, 0, top).astype(image.dtype)

    return replace(pair, base=expose(pair.base), match=expose(pair.match))


def noisier(pair: LabelledPair, sigma: float = NOISE) -> LabelledPair:
    """Both images with Gaussian noise of ``sigma`` full scales (seeded: runs repeat)."""
    generator = np.random.default_rng(NOISE_SEED)

    def noise(image: np.ndarray) -> np.ndarray:
        top = full_scale(image.dtype)
        noisy = image + generator.normal(0.0, sigma * top, image.shape)
        if np.issubdtype(image.dtype, np.integer):
            noisy = np.rint(noisy)
        return np.clip(noisy, 0, top).astype(image.dtype)

    return replace(pair, base=noise(pair.base), match=noise(pair.match))


def hand_held(pair: LabelledPair) -> LabelledPair:
    """The match as a second shot by hand: turned, enlarged and moved down a little."""
    height, width = pair.match.shape[:2]
    warp = cv2.getRotationMatrix2D((width / 2, height / 2), HAND_TURN_DEG, HAND_SCALE)
    warp[1, 2] += HAND_SHIFT_PX
    match = cv2.warpAffine(
        pair.match, warp, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
    return replace(pair, match=match)


VARIATIONS: dict[str, Callable[[LabelledPair], LabelledPair]] = {
    "smaller": lambda pair: scaled(pair, SMALLER),
    "larger": lambda pair: scaled(pair, LARGER),
    "brighter": exposed,
    "noisier": noisier,
    "hand-held": hand_held,
}
