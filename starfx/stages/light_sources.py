"""Stage 5 for photos from any camera: light sources by a model of their cores (Eq. 4-6).

Eq. (4)'s R = G = B = G_max misses a red signal (clipped in red alone) and a far lamp of a
small photo (a few pixels that never clip); Eq. (5)'s size and shape bounds keep lit surfaces,
windows and glints. ``light-sources`` takes every bright core of the photo
(``light_candidates.candidate_cores``), measures it (``core_features``) and keeps the cores the
fitted model (``light_model``) deems likely sources, each with its ``source_probability``: the
luminance stage sizes the uncertain ones small.
"""

from __future__ import annotations

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.stages.highlights import HIGHLIGHT_CAPTIONS, HIGHLIGHT_OUTPUTS, highlight_outputs
from starfx.stages.light_candidates import FEATURE_NAMES, measured_cores
from starfx.stages.light_model import LIGHT_MODEL, load_model, source_probability

_KEPT_REJECTS = 200  # the likeliest rejected cores the manifest lists, with their probability
_LISTED_PROBABILITY = 0.05  # rejected cores less likely than this are not listed


def scored_cores(base: np.ndarray, working_max_side_px: int = 0) -> tuple[np.ndarray, list[dict]]:
    """Every candidate core of the photo: its label map, and its records, each with its
    ``source_probability``.

    A photo whose longer side exceeds ``working_max_side_px`` (0: none does) is measured
    shrunk to it (area-averaged), the size the model was fitted at; its records and label map
    are brought back to the photo's pixels."""
    height, width = base.shape[:2]
    scale = 1.0
    if working_max_side_px and max(height, width) > working_max_side_px:
        scale = working_max_side_px / max(height, width)
        size = (max(1, round(width * scale)), max(1, round(height * scale)))
        base = cv2.resize(base, size, interpolation=cv2.INTER_AREA)
    labels, features, records = measured_cores(base)
    probability = source_probability(features, FEATURE_NAMES, load_model())
    for record, p in zip(records, probability, strict=True):
        record["source_probability"] = float(p)
        if scale != 1.0:
            _to_full_size(record, scale)
    if scale != 1.0:
        labels = cv2.resize(labels, (width, height), interpolation=cv2.INTER_NEAREST)
    return labels, records


def _to_full_size(record: dict, scale: float) -> None:
    """A record measured on the photo shrunk by ``scale``, in the photo's own pixels."""
    record["x"] = (record["x"] + 0.5) / scale - 0.5
    record["y"] = (record["y"] + 0.5) / scale - 0.5
    record["bbox"] = [int(v / scale) for v in record["bbox"][:2]] + [
        max(1, round(v / scale)) for v in record["bbox"][2:]
    ]
    record["area_px"] = max(1, round(record["area_px"] / scale**2))
    record["radius_px"] = record["radius_px"] / scale


@implementation(
    "highlights",
    "light-sources",
    outputs=HIGHLIGHT_OUTPUTS,
    captions=HIGHLIGHT_CAPTIONS,
    highlight_records=True,
    editable_lights=True,
    data=(LIGHT_MODEL,),
)
def light_sources(
    base: np.ndarray,
    *,
    min_probability: float = param(
        0.3,
        "a bright core the light model deems less likely a source than this gets no star",
        bounds=(0.0, 1.0),
    ),
    max_lights: int = param(
        100, "at most this many stars, the likeliest sources first", bounds=(1, None)
    ),
    spacing_fraction: float = param(
        0.01,
        "a core nearer a likelier light than this share of the width is part of its glare, or"
        " clutter beside it: no star",
        bounds=(0.0, 1.0),
    ),
    working_max_side_px: int = param(
        2048,
        "a larger photo is measured shrunk to this longer side (0: never): the sizes the light"
        " model was fitted at, and 10 x faster at 24 MP",
        bounds=(0, None),
    ),
) -> dict:
    """The photo's cores with P(source) at least ``min_probability`` (Eq. 6 centroids), the
    likeliest first, each at least ``spacing_fraction`` of the width from a likelier one, at
    most ``max_lights``; the likeliest of the others as rejects, with their probability and
    why (``no source``, ``beside a light``, ``too many``)."""
    labels, records = scored_cores(base, working_max_side_px)
    spacing = spacing_fraction * base.shape[1]
    kept, rejected = [], []
    for record in sorted(records, key=lambda r: -r["source_probability"]):
        if record["source_probability"] < min_probability:
            reason = "no source"
        elif any(np.hypot(k["x"] - record["x"], k["y"] - record["y"]) < spacing for k in kept):
            reason = "beside a light"
        elif len(kept) >= max_lights:
            reason = "too many"
        else:
            kept.append(record)
            continue
        if record["source_probability"] >= _LISTED_PROBABILITY:
            rejected.append({**record, "reason": reason})
    rejected = rejected[:_KEPT_REJECTS]
    keep = np.zeros(len(records) + 1, bool)
    keep[[r["label"] for r in kept]] = True
    kept_labels = np.where(keep[labels], labels, 0).astype(np.min_scalar_type(len(records)))
    return highlight_outputs(base, labels > 0, kept_labels, kept, rejected)
