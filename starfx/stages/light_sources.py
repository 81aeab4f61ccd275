"""Stage 5 for photos from any camera: light sources by a model of their cores (Eq. 4-6).

Eq. (4)'s R = G = B = G_max misses a red signal (clipped in red alone) and a far lamp of a
small photo (a few pixels that never clip); Eq. (5)'s size and shape bounds keep lit surfaces,
windows and glints. ``light-sources`` takes every bright core of the photo
(``light_candidates.candidate_cores``), measures it (``core_features``) and keeps the cores the
fitted model (``light_model``) deems likely sources, each with its ``source_probability``: the
luminance stage sizes the uncertain ones small.
"""

from __future__ import annotations

import numpy as np

from starfx.engine.registry import implementation
from starfx.stages.highlights import HIGHLIGHT_CAPTIONS, HIGHLIGHT_OUTPUTS, highlight_outputs
from starfx.stages.light_candidates import FEATURE_NAMES, measured_cores
from starfx.stages.light_model import load_model, source_probability

_KEPT_REJECTS = 200  # the likeliest rejected cores the manifest lists, with their probability
_LISTED_PROBABILITY = 0.05  # rejected cores less likely than this are not listed


def scored_cores(base: np.ndarray) -> tuple[np.ndarray, list[dict], np.ndarray]:
    """Every candidate core of the photo: its label map, records and P(source)."""
    labels, features, records = measured_cores(base)
    probability = source_probability(features, FEATURE_NAMES, load_model())
    for record, p in zip(records, probability, strict=True):
        record["source_probability"] = float(p)
    return labels, records, probability


@implementation(
    "highlights",
    "light-sources",
    outputs=HIGHLIGHT_OUTPUTS,
    captions=HIGHLIGHT_CAPTIONS,
    highlight_records=True,
    bounds={
        "min_probability": (0.0, 1.0),
        "max_lights": (1, None),
        "spacing_fraction": (0.0, 1.0),
    },
    descriptions={
        "min_probability": "a bright core the light model deems less likely a source than this"
        " gets no star",
        "max_lights": "at most this many stars, the likeliest sources first",
        "spacing_fraction": "a core nearer a likelier light than this share of the width is"
        " part of its glare, or clutter beside it: no star",
    },
)
def light_sources(
    base: np.ndarray,
    *,
    min_probability: float = 0.3,
    max_lights: int = 100,
    spacing_fraction: float = 0.01,
) -> dict:
    """The photo's cores with P(source) at least ``min_probability`` (Eq. 6 centroids), the
    likeliest first, each at least ``spacing_fraction`` of the width from a likelier one, at
    most ``max_lights``; the likeliest of the others as rejects, with their probability and
    why (``no source``, ``beside a light``, ``too many``)."""
    labels, records, _ = scored_cores(base)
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
    kept_labels = np.where(keep[labels], labels, 0)
    return highlight_outputs(base, labels > 0, kept_labels, kept, rejected)
