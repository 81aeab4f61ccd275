"""Stage 5, highlights: star-capable overexposed regions (Sect. 4.1, Eq. 4-6)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import full_scale, to_preview

HIGHLIGHT_OUTPUTS = {
    "records": "table",
    "rejected": "table",
    "labels": "array",
    "preview": "preview",
    "warnings": "table",
}
HIGHLIGHT_CAPTIONS = {"preview": "overexposed | regions, red = rejected | kept (Fig. 4)"}
NO_HIGHLIGHT = "no star-capable highlight in the base image: the result is unchanged"


def overexposed_mask(image: np.ndarray, clip_level: float) -> np.ndarray:
    """Eq. (4): R = G = B = G_max, with G_max scaled by ``clip_level`` (1.0 = exactly G_max).

    G_max is 255 for 8-bit, 65535 for 16-bit and 1.0 for float images. A JPEG often clips
    highlights at 250-254 rather than 255: ``clip_level`` 250 / 255 = 0.98 counts them.
    """
    threshold = clip_level * full_scale(image.dtype)
    if np.issubdtype(image.dtype, np.integer):
        # An integer reaches the threshold when it reaches its ceiling.
        low, high = math.ceil(threshold), np.iinfo(image.dtype).max
    else:
        # A float image meets the threshold in its own precision, as numpy compares them.
        low, high = float(image.dtype.type(threshold)), np.inf
    channels = image.shape[2]
    return cv2.inRange(image, (low,) * channels, (high,) * channels) > 0


def circumradius(points_xy: np.ndarray) -> float:
    """R_S: radius of the smallest circle holding every pixel centre of the region."""
    if len(points_xy) < 2:
        return 0.0
    _, radius = cv2.minEnclosingCircle(points_xy.astype(np.float32))
    return float(radius)


def overexposed_regions(mask: np.ndarray, compact: bool = True) -> tuple[np.ndarray, list[dict]]:
    """The family F_overexposed: 4-connected regions of ``mask``, as a label map and records.

    A record's centroid is Eq. (6), (mu_10 / mu_00, mu_01 / mu_00), in pixel coordinates; its
    aspect is lambda_S, the longer over the shorter side of its bounding box.

    No region crosses a row without overexposed pixels, so each run of rows with some is
    labelled on its own and the dark rows of a night photo cost nothing. Labels (numbered in
    raster order), boxes and centroids are those of labelling the whole mask at once. The
    labels come in the smallest unsigned type that holds their count: at 24 MP, int32 labels
    are 96 MB to cache for a few hundred lamps. Not ``compact``: int32, for a caller that adds
    labels of its own.
    """
    labels = np.zeros(mask.shape, np.int32)
    records = []
    occupied = np.concatenate([[0], mask.any(axis=1), [0]])
    for top, bottom in np.flatnonzero(np.diff(occupied)).reshape(-1, 2).tolist():
        count, band_labels, stats, centroids = cv2.connectedComponentsWithStats(
            mask[top:bottom].astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
        )
        offset = len(records)
        np.add(band_labels, offset, out=labels[top:bottom], where=band_labels > 0)
        for label in range(1, count):
            left, band_top, width, height, area = (int(v) for v in stats[label])
            records.append(
                {
                    "label": offset + label,
                    "x": float(centroids[label][0]),
                    "y": _moved_mean(float(centroids[label][1]), area, top),
                    "area_px": area,
                    "bbox": [left, top + band_top, width, height],
                    "aspect": max(width, height) / min(width, height),
                }
            )
    return (labels.astype(np.min_scalar_type(len(records))) if compact else labels), records


def _moved_mean(mean: float, count: int, shift: int) -> float:
    """``mean`` of ``count`` integers, each moved by ``shift``, rounded as OpenCV rounds it:
    once, the exact integer sum over the count."""
    return (round(mean * count) + shift * count) / count


def box_radius_bound(bbox: list[int]) -> float:
    """The most R_S can be for a region of this box: half its diagonal (pixel centres)."""
    return float(np.hypot(bbox[2] - 1, bbox[3] - 1) / 2)


def region_circumradius(labels: np.ndarray, record: dict) -> float:
    """R_S of the region of ``record`` in the label map."""
    left, top, width, height = record["bbox"]
    window = labels[top : top + height, left : left + width] == record["label"]
    rows, cols = np.nonzero(window)
    return circumradius(np.column_stack([cols + left, rows + top]))


def classify_regions(
    mask: np.ndarray, max_aspect: float, min_radius_px: float, max_radius_px: float
) -> tuple[np.ndarray, list[dict], list[dict]]:
    """F_highlight by Eq. (5): the regions of ``mask`` split into highlights and rejects.

    Keeps S when lambda_S < max_aspect and min_radius_px < R_S < max_radius_px; a reject's
    record says why (``elongated``, ``too small``, ``too large``). Returns the label map and the
    kept and rejected region records.
    """
    labels, records = overexposed_regions(mask)
    kept, rejected = [], []
    for record in records:
        _, _, width, height = record["bbox"]
        # Cheap bounds first: R_S lies between half the longer box side and half its diagonal.
        if record["aspect"] >= max_aspect:
            reason = "elongated"
        elif box_radius_bound(record["bbox"]) <= min_radius_px:
            reason = "too small"
        elif (max(width, height) - 1) / 2 >= max_radius_px:
            reason = "too large"
        else:
            radius = region_circumradius(labels, record)
            record["radius_px"] = radius
            reason = (
                "too small"
                if radius <= min_radius_px
                else "too large"
                if radius >= max_radius_px
                else None
            )
        if reason is None:
            kept.append(record)
        else:
            rejected.append({**record, "reason": reason})
    return labels, kept, rejected


def regions_preview(
    image: np.ndarray, mask: np.ndarray, kept: list[dict], rejected: list[dict]
) -> np.ndarray:
    """Fig. 4: overexposed map, every region (red: rejected), and the kept highlights (green)."""
    overexposed = to_preview(mask.astype(np.uint8) * 255, 480)
    regions = to_preview(image, 480)
    scale = regions.shape[1] / image.shape[1]
    for records, colour in ((rejected, (255, 60, 60)), (kept, (60, 255, 60))):
        for record in records:
            left, top, width, height = (v * scale for v in record["bbox"])
            corner_a = (int(left) - 2, int(top) - 2)
            corner_b = (int(left + width) + 2, int(top + height) + 2)
            cv2.rectangle(regions, corner_a, corner_b, colour, 1)
    highlights = np.zeros_like(regions)
    for record in kept:
        centre = (round(record["x"] * scale), round(record["y"] * scale))
        cv2.circle(highlights, centre, max(2, round(record["radius_px"] * scale)), (255,) * 3, -1)
    return np.hstack([overexposed, regions, highlights])


def highlight_outputs(
    base: np.ndarray, mask: np.ndarray, labels: np.ndarray, kept: list[dict], rejected: list[dict]
) -> dict:
    """A highlights node's outputs (``HIGHLIGHT_OUTPUTS``) from its regions."""
    return {
        "records": kept,
        "rejected": rejected,
        "labels": labels,
        "preview": regions_preview(base, mask, kept, rejected),
        "warnings": [] if kept else [NO_HIGHLIGHT],
    }


@implementation(
    "highlights",
    "paper",
    outputs=HIGHLIGHT_OUTPUTS,
    captions=HIGHLIGHT_CAPTIONS,
    highlight_records=True,
    editable_lights=True,
)
def paper(
    base: np.ndarray,
    *,
    clip_level: float = param(
        1.0, "Eq. 4: a pixel is overexposed when R, G and B all reach this share of full"
    ),
    max_aspect: float = param(
        1.5, "Eq. 5: a region whose box is this elongated or more is no light", bounds=(1.0, None)
    ),
    min_radius_px: float = param(
        2.0, "Eq. 5: smaller regions (radius in px) are specks, not lights"
    ),
    max_radius_fraction: float = param(
        0.03, "Eq. 5: larger regions (radius, share of the width) are no light", bounds=(0.0, 1.0)
    ),
) -> dict:
    """Highlights by Eq. (4)-(6); ``max_radius_fraction`` is the 0.03 of 0.03 * N_cols."""
    mask = overexposed_mask(base, clip_level)
    max_radius_px = max_radius_fraction * base.shape[1]
    labels, kept, rejected = classify_regions(mask, max_aspect, min_radius_px, max_radius_px)
    return highlight_outputs(base, mask, labels, kept, rejected)


@implementation(
    "highlights",
    "all-overexposed",
    outputs=HIGHLIGHT_OUTPUTS,
    captions=HIGHLIGHT_CAPTIONS,
    highlight_records=True,
    editable_lights=True,
)
def all_overexposed(
    base: np.ndarray,
    *,
    clip_level: float = param(
        1.0, "Eq. 4: a pixel is overexposed when R, G and B reach this share"
    ),
) -> dict:
    """Every overexposed region of Eq. (4), without Eq. (5)'s filter: the tutorials' way that the
    paper compares against (Sect. 6, Fig. 8), sparkles and blown-out windows included."""
    mask = overexposed_mask(base, clip_level)
    labels, records = overexposed_regions(mask)
    for record in records:
        record["radius_px"] = region_circumradius(labels, record)
    return highlight_outputs(base, mask, labels, records, [])
