"""Stage 5 for real photos: star-capable lights in PNG and JPEG (Eq. 4-6 made for real photos).

Eq. (4) asks R = G = B = G_max, which a JPEG rarely keeps, and Eq. (5)'s box aspect rejects a
lamp blurred by a shaky hand. ``lights`` reads where the photo actually clips
(``clipped_mask``), tests shape by second moments (``region_shape``), tells light sources from
glints, signs, windows and plates by their glare and their outline (``glow_level``), and finds
the lamp cores inside regions their glare joined (``merged_cores``).
"""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import full_scale, percentiles_u8
from starfx.stages.highlights import (
    HIGHLIGHT_CAPTIONS,
    HIGHLIGHT_OUTPUTS,
    box_radius_bound,
    highlight_outputs,
    overexposed_regions,
    region_circumradius,
)

# A JPEG keeps a blown-out core at 245-255 in the mean of its channels (its chroma is subsampled,
# so one channel of a coloured core dips further), where a lossless photo has exactly G_max.
AUTO_CLIP_FRACTION = 0.96
_WHITE_PERCENTILE = 99.99  # the white level: what the brightest 0.01 % of pixels reach
_MIN_WHITE = 0.9  # in units of full scale: a darker image has no highlight worth a star
_RECTANGLE_MIN_AREA_PX = 60  # smaller regions are too pixelated to tell a disc from a box
_GLOW_RING_PX = (2.0, 4.0)  # the ring, in px beyond the core's edge, where glare shows
_BACKGROUND_RINGS_PX = ((4.0, 8.0), (8.0, 16.0), (16.0, 32.0))  # where the background may show
_SIGN_MIN_AREA_PX = 100  # a sharp-edged region this large is a sign or reflector, not a glint


def channel_mean(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 mean of the R, G and B channels, full scale 1.0: of integer pixels, their
    exact sum divided once (a 24 MP photo in 0.12 s, where converting it to float took 0.9)."""
    if not np.issubdtype(image.dtype, np.integer):
        return image[:, :, :3].mean(axis=2, dtype=np.float32) / np.float32(full_scale(image.dtype))
    total = image[:, :, 0].astype(np.uint32 if image.dtype.itemsize > 1 else np.uint16)
    total += image[:, :, 1]
    total += image[:, :, 2]
    return total.astype(np.float32) / np.float32(3 * full_scale(image.dtype))


def white_level(mean_unit: np.ndarray, floor: float = _MIN_WHITE) -> float:
    """Where the image clips, in units of full scale: the level its brightest 0.01 % of pixels
    reach (of a map of full scale 1: the channels' mean, or their maximum), at least
    ``floor``."""
    levels = cv2.convertScaleAbs(mean_unit, alpha=255.0)  # rounded, saturated: in one pass
    return max(float(percentiles_u8(levels, [_WHITE_PERCENTILE])[0]) / 255.0, floor)


def clipped_mask(mean_unit: np.ndarray, clip_level: float | str) -> tuple[np.ndarray, float]:
    """Eq. (4) for lossy and noisy encodings: the pixels whose channel mean (``channel_mean``)
    reaches the clip threshold, and that threshold in units of full scale.

    ``clip_level`` ``auto`` reads the threshold from the image: ``AUTO_CLIP_FRACTION`` of its
    ``white_level``. A number sets it. The mean of the channels rather than every channel: a
    JPEG rarely keeps R = G = B = G_max, and a lit yellow facade (255, 255, 150) stays below.
    """
    if clip_level == "auto":
        threshold = AUTO_CLIP_FRACTION * white_level(mean_unit)
    else:
        threshold = float(clip_level)
    return mean_unit >= np.float32(threshold), threshold


def region_shape(labels: np.ndarray, record: dict) -> dict:
    """Second-moment shape of a region (``window_shape``) of the label map."""
    left, top, width, height = record["bbox"]
    window = (labels[top : top + height, left : left + width] == record["label"]).astype(np.uint8)
    return window_shape(window)


def window_shape(window: np.ndarray) -> dict:
    """Second-moment shape of the region a uint8 mask holds: ``elongation`` (the ratio of its
    ellipse's axes, 1 for a disc, motion blur and tilt included), ``orientation_deg`` of the
    long axis (0 = along x, 90 = vertical) and ``rectangularity`` (its area over that of its
    smallest rotated box: 1 for a box, pi / 4 for a disc)."""
    moments = cv2.moments(window, binaryImage=True)
    spread_x, spread_y, shear = moments["mu20"], moments["mu02"], moments["mu11"]
    orientation = float(np.degrees(0.5 * np.arctan2(2.0 * shear, spread_x - spread_y)) % 180.0)
    rows, cols = np.nonzero(window)
    (_, _), (box_w, box_h), _ = cv2.minAreaRect(np.column_stack([cols, rows]).astype(np.float32))
    rectangularity = float(moments["m00"] / ((box_w + 1.0) * (box_h + 1.0)))
    return {
        "elongation": moment_elongation(moments),
        "orientation_deg": orientation,
        "rectangularity": rectangularity,
    }


def moment_elongation(moments: dict) -> float:
    """The ratio of the axes of a region's second-moment ellipse (``cv2.moments``): 1 for a
    disc. A pixel is a unit square: its own spread (1/12) keeps a one-pixel-wide line finite."""
    half_difference = np.hypot((moments["mu20"] - moments["mu02"]) / 2.0, moments["mu11"])
    mean = (moments["mu20"] + moments["mu02"]) / 2.0 + moments["m00"] / 12.0
    return float(np.sqrt((mean + half_difference) / (mean - half_difference)))


def glow_level(
    mean_unit: np.ndarray,
    labels: np.ndarray,
    record: dict,
    threshold: float,
    joined: frozenset[int] = frozenset(),
) -> float:
    """The glare around a region, above what surrounds it: the mean channel mean
    ``_GLOW_RING_PX`` beyond its edge less the local background, as a share of the clip threshold
    less that background. 1 is glare as bright as the core, 0 none. A light source scatters a
    glow around its clipped core (the lens's veiling glare); a glint, a sign or a reflector ends
    at a sharp edge, also on a lit car body or facade. The background is the darkest of the rings
    ``_BACKGROUND_RINGS_PX`` beyond the edge (each a median): nearer rings hold the glare, the
    farther ones the neighbours' light. Pixels of the regions labelled ``joined`` (the rest of
    the region a core was found in) are neither glare nor background."""
    left, top, width, height = record["bbox"]
    pad = int(np.ceil(_BACKGROUND_RINGS_PX[-1][1])) + 1
    rows = slice(max(0, top - pad), min(labels.shape[0], top + height + pad))
    cols = slice(max(0, left - pad), min(labels.shape[1], left + width + pad))
    window = labels[rows, cols]
    distance = cv2.distanceTransform((window != record["label"]).astype(np.uint8), cv2.DIST_L2, 3)
    if joined:
        distance[np.isin(window, list(joined))] = 0.0
    around = mean_unit[rows, cols]
    glare = _ring_values(around, distance, _GLOW_RING_PX)
    if glare.size == 0:
        return 0.0
    rings = [_ring_values(around, distance, ring) for ring in _BACKGROUND_RINGS_PX]
    background = min((float(np.median(ring)) for ring in rings if ring.size), default=0.0)
    background = min(background, 0.99 * threshold)
    return max(0.0, (float(glare.mean()) - background) / (threshold - background))


def _ring_values(values: np.ndarray, distance: np.ndarray, ring: tuple[float, float]) -> np.ndarray:
    return values[(distance > ring[0]) & (distance <= ring[1])]


def classify_light_regions(
    mask: np.ndarray,
    mean_unit: np.ndarray,
    threshold: float,
    min_glow: float,
    max_elongation: float,
    max_rectangularity: float,
    min_radius_px: float,
    max_radius_px: float,
) -> tuple[np.ndarray, list[dict], list[dict]]:
    """Eq. (5) with a shape test that real lamps pass: the regions of ``mask`` split into kept
    and rejected records (label map, kept, rejected).

    A region is rejected when ``min_radius_px < R_S < max_radius_px`` fails (``too small``,
    ``too large``), when its second-moment ``elongation`` reaches ``max_elongation``
    (``elongated``: a bounding box's aspect would also reject a lamp blurred by a shaky hand
    or seen at a tilt), or when it is a box (``rectangularity`` above ``max_rectangularity``
    and large enough to tell): a lit ``window``, or when also at least twice as long as wide a
    licence ``plate`` or sign. Lamp cores are discs and ellipses. Last, a region whose
    ``glow_level`` is under ``min_glow`` has no glare: a ``glint``, or when large a ``sign``.

    An elongated region with clear glare (twice ``min_glow``) may be lamps that their glare
    joined, or a lamp over the wall it lights: its ``merged_cores`` are judged as regions of
    their own, their glare measured outside the whole region.
    """
    labels, records = overexposed_regions(mask, compact=False)  # int32: cores get labels
    kept, rejected = [], []
    pending = deque((record, None) for record in records)
    while pending:
        record, parent = pending.popleft()
        if box_radius_bound(record["bbox"]) <= min_radius_px:
            rejected.append({**record, "reason": "too small"})
            continue
        record.update(region_shape(labels, record), radius_px=region_circumradius(labels, record))
        if record["radius_px"] <= min_radius_px:
            reason = "too small"
        elif record["radius_px"] >= max_radius_px:
            reason = "too large"
        elif record["elongation"] >= max_elongation:
            reason = "elongated"
        elif (
            record["area_px"] >= _RECTANGLE_MIN_AREA_PX
            and record["rectangularity"] > max_rectangularity
        ):
            reason = "plate" if record["elongation"] >= 2.0 else "window"
        else:
            joined = frozenset(parent["cores"]) | {parent["label"]} if parent else frozenset()
            record["glow"] = glow_level(mean_unit, labels, record, threshold, joined)
            if record["glow"] >= min_glow:
                reason = None
            else:
                reason = "sign" if record["area_px"] >= _SIGN_MIN_AREA_PX else "glint"
        if reason is None:
            kept.append(record)
        else:
            rejected.append({**record, "reason": reason})
            strip = parent is None and record["elongation"] >= max_elongation
            if strip and glow_level(mean_unit, labels, record, threshold) >= 2 * min_glow:
                cores = merged_cores(labels, record, int(labels.max()) + 1)
                record["cores"] = [core["label"] for core in cores]
                pending.extendleft((core, record) for core in reversed(cores))
    return labels.astype(np.min_scalar_type(int(labels.max()))), kept, rejected


_CORE_OPENING_SHARES = (0.5, 0.7, 0.9)  # opening radii, as shares of the inscribed radius
_CORE_MAX_ELONGATION = 2.0  # a part this compact is a lamp's core


def merged_cores(labels: np.ndarray, record: dict, first_label: int) -> list[dict]:
    """Lamp cores inside an elongated region: a row of lamps whose glare joined them, a lamp
    over the lit wall or post below it. A core is a compact part where a disc wider than the
    region's necks fits: the parts of a morphological opening by a disc of radius
    ``_CORE_OPENING_SHARES`` of the region's inscribed radius, each smaller radius first and
    parts still elongated opened again by the next. A strip of even width (a tube, an edge)
    opens to itself and holds none; so does a box whose dark letters or bars are holes in it
    (a plate, a window), as its outline is opened with the holes filled. The cores are
    labelled ``first_label`` on in ``labels`` and recorded with ``core_of``, the region's
    label."""
    left, top, width, height = record["bbox"]
    region = np.pad(labels[top : top + height, left : left + width] == record["label"], 1)
    outlines, _ = cv2.findContours(
        region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
    )
    filled = cv2.drawContours(np.zeros(region.shape, np.uint8), outlines, -1, 1, cv2.FILLED)
    inscribed = float(cv2.distanceTransform(filled, cv2.DIST_L2, 5).max())
    cores, parts = [], [filled]
    for share in _CORE_OPENING_SHARES:
        radius = max(1, round(share * inscribed))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
        elongated = []
        for part in parts:
            opened = cv2.morphologyEx(part, cv2.MORPH_OPEN, disc)
            count, part_labels = cv2.connectedComponents(opened, connectivity=4)
            for index in range(1, count):
                piece = (part_labels == index).astype(np.uint8)
                compact = moment_elongation(cv2.moments(piece, True)) < _CORE_MAX_ELONGATION
                (cores if compact else elongated).append(piece)
        parts = elongated
    records = []
    for core in cores:
        rows, cols = np.nonzero((core.astype(bool) & region)[1:-1, 1:-1])
        if rows.size == 0:  # all in a hole of the region
            continue
        label = first_label + len(records)
        labels[rows + top, cols + left] = label
        x0, y0, w, h = cv2.boundingRect(np.column_stack([cols, rows]).astype(np.int32))
        records.append(
            {
                "label": label,
                "x": float(cols.mean() + left),
                "y": float(rows.mean() + top),
                "area_px": int(rows.size),
                "bbox": [x0 + left, y0 + top, w, h],
                "aspect": max(w, h) / min(w, h),
                "core_of": record["label"],
            }
        )
    return records


@implementation(
    "highlights",
    "lights",
    outputs=HIGHLIGHT_OUTPUTS,
    captions=HIGHLIGHT_CAPTIONS,
    highlight_records=True,
    editable_lights=True,
)
def lights(
    base: np.ndarray,
    *,
    clip_level: float | str = param(
        "auto",
        "auto: where the photo clips (0.96 of its own white); or a share of full",
        choices=("auto", float),
    ),
    min_glow: float = param(
        0.1,
        "glare just outside a light, above its surroundings, as a share of the way to clipping:"
        " less is a glint or a sign",
        bounds=(0.0, 1.0),
    ),
    max_elongation: float = param(
        4.0, "second-moment elongation above this is no light (a strip, a sign)", bounds=(1.0, None)
    ),
    max_rectangularity: float = param(
        0.9, "a region filling its box more than this is a window or a plate", bounds=(0.0, 1.0)
    ),
    min_radius_px: float = param(1.5, "smaller regions (radius in px) are specks"),
    max_radius_fraction: float = param(
        0.04, "larger regions (radius, share of the width) are no light", bounds=(0.0, 1.0)
    ),
) -> dict:
    """Highlights of real photos, PNG or JPEG: Eq. (4) at the level where the image clips
    (``clipped_mask``), Eq. (5) with second-moment shape and glare tests
    (``classify_light_regions``), Eq. (6) centroids. Each record holds the ``clip_threshold``
    used."""
    mean_unit = channel_mean(base)
    mask, threshold = clipped_mask(mean_unit, clip_level)
    max_radius_px = max_radius_fraction * base.shape[1]
    labels, kept, rejected = classify_light_regions(
        mask,
        mean_unit,
        threshold,
        min_glow,
        max_elongation,
        max_rectangularity,
        min_radius_px,
        max_radius_px,
    )
    for record in kept:
        record["clip_threshold"] = threshold
    return highlight_outputs(base, mask, labels, kept, rejected)
