"""Star reach on labelled lone night photos: a visible star on every source, none on the rest?

A folder of single night shots with a ``labels.json`` (``labels.load_photo_labels``; the
development set is one) is run through the whole pipeline in memory, each photo as a lone
shot: the photo is both base and match, so the depth stages take their no-depth fallback.
Each label's reach is measured on the composite result against the photo, along 180 rays
from the label (``reach.ray_reach_px``), as a share of the photo's width W:

- a source is *visible* when its reach is at least 0.015 W (``reach.VISIBLE_REACH``);
- a non-source is *starred* when its reach is visible and above half its photo's median
  source reach; in a photo without sources, when it is visible at all;
- a photo *holds* when at least 90 % of its sources are visible and none of its non-sources
  is starred (a photo without sources: no visible star on any of its labels).

``totals`` sums the photos of one encoding: the shares of sources visible, of non-sources
starred and of photos that hold, by label kind and by the collection a photo comes from
(``labels.photo_source``). ``docs/evaluation.md`` has the measure and the current figures.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.run.execution import run_in_memory
from starfx.engine.run.planning import final_image_node
from starfx.evaluation.labels import PairLabels, match_labels, rejection
from starfx.evaluation.reach import (
    VISIBLE_REACH,
    clipped,
    clipped_components,
    raise_levels,
    ray_reach_px,
    render_node,
)

HOLDING_VISIBLE_SHARE = 0.90  # a photo holds with at least this share of its sources visible
STARRED_RATIO = 0.5  # a non-source is starred above this share of the median source reach


def measure_photo(
    pipeline: Pipeline, labels: PairLabels, photo: np.ndarray
) -> tuple[dict[str, Any], np.ndarray]:
    """The photo's figures and per-label detail (``score_photo``), and the result image: the
    pipeline's lone shot variant run on the photo (base and match the same RGB array)."""
    pipeline = pipeline.for_lone_shot()
    outputs = run_in_memory(pipeline, photo, photo)
    result = outputs[final_image_node(pipeline)]["image"]
    highlights = outputs[render_node(pipeline).inputs["highlights"]]
    difference = raise_levels(result, photo)
    components = clipped_components(clipped(photo))
    width = photo.shape[1]
    reaches = [
        ray_reach_px(difference, components, label.x, label.y) / width
        for label in (*labels.lights, *labels.non_sources)
    ]
    figures = score_photo(
        labels, reaches, highlights["records"], list(highlights.get("rejected", []))
    )
    return {"width": width, **figures}, result


def score_photo(
    labels: PairLabels, reaches: list[float], records: list[dict], rejected: list[dict]
) -> dict[str, Any]:
    """A photo's figures from each label's reach (of W; sources first, in ``labels``' order):
    its sources and how many are visible, its non-sources and how many are starred, the median
    source reach, whether it holds; and per label its kind, reach, the highlight record
    matched to it (nearest first, within its radius_px, one each) and the rejection reason of
    the rejected region it lies on."""
    every = [*labels.lights, *labels.non_sources]
    sources = reaches[: len(labels.lights)]
    median = float(np.median(sources)) if sources else float("nan")
    matches = match_labels(every, [(float(r["x"]), float(r["y"])) for r in records])
    detail = []
    for index, (label, reach) in enumerate(zip(every, reaches, strict=True)):
        is_source = index < len(labels.lights)
        record = records[matches[index]] if index in matches else None
        detail.append(
            {
                "role": "source" if is_source else "non-source",
                "kind": label.kind,
                "x": label.x,
                "y": label.y,
                "radius_px": label.radius_px,
                "reach": reach,
                "visible": reach >= VISIBLE_REACH,
                "starred": None if is_source else starred(reach, median),
                "highlight": None if record is None else [record["x"], record["y"]],
                "rejected": rejection(label, rejected),
            }
        )
    visible = sum(d["visible"] for d in detail if d["role"] == "source")
    starred_count = sum(bool(d["starred"]) for d in detail)
    return {
        "sources": len(sources),
        "visible": visible,
        "non_sources": len(labels.non_sources),
        "starred": starred_count,
        "median_source_reach": median,
        "holds": holds(len(sources), visible, starred_count),
        "labels": detail,
    }


def starred(reach: float, median_source_reach: float) -> bool:
    """A non-source's star counts against the photo: visible, and above half the photo's median
    source reach (NaN, a photo without sources: visible is enough)."""
    if reach < VISIBLE_REACH:
        return False
    return bool(np.isnan(median_source_reach) or reach > STARRED_RATIO * median_source_reach)


def holds(sources: int, visible: int, starred_count: int) -> bool:
    """At least 90 % of the sources visible and no non-source starred (without sources: no
    non-source starred, which is then no visible star at all)."""
    shows = sources == 0 or visible / sources >= HOLDING_VISIBLE_SHARE
    return shows and starred_count == 0


def totals(rows: list[dict]) -> dict[str, Any]:
    """The photos of one encoding summed: counts and shares of sources visible, non-sources
    starred, photos holding; the same by label kind and by collection. A failed photo (a row
    with ``error``) counts as a photo that does not hold; its labels, never measured, count in
    no share."""
    by_source: dict[str, list[dict]] = {}
    for row in rows:
        by_source.setdefault(row["source"], []).append(row)
    return {
        **_counts(rows),
        "failed": [row["name"] for row in rows if "error" in row],
        "by_kind": _by_kind(row for row in rows if "error" not in row),
        "by_source": {source: _counts(group) for source, group in sorted(by_source.items())},
    }


def _counts(rows: list[dict]) -> dict[str, Any]:
    measured = [row for row in rows if "error" not in row]
    sources = sum(row["sources"] for row in measured)
    visible = sum(row["visible"] for row in measured)
    non_sources = sum(row["non_sources"] for row in measured)
    starred_count = sum(row["starred"] for row in measured)
    holding = sum(row["holds"] for row in measured)
    return {
        "photos": len(rows),
        "holding": holding,
        "holding_share": _share(holding, len(rows)),
        "sources": sources,
        "visible": visible,
        "visible_share": _share(visible, sources),
        "non_sources": non_sources,
        "starred": starred_count,
        "starred_share": _share(starred_count, non_sources),
    }


def _by_kind(rows: Iterable[dict]) -> dict[str, dict[str, dict[str, Any]]]:
    """{"source": {kind: {labels, visible, share}}, "non-source": {kind: {labels, starred,
    share}}}, kinds by name."""
    counts: dict[tuple[str, str], list[int]] = {}
    for row in rows:
        for label in row["labels"]:
            hit = label["visible"] if label["role"] == "source" else label["starred"]
            tally = counts.setdefault((label["role"], label["kind"]), [0, 0])
            tally[0] += 1
            tally[1] += bool(hit)
    kinds: dict[str, dict[str, dict[str, Any]]] = {"source": {}, "non-source": {}}
    for (role, kind), (labels, hits) in sorted(counts.items()):
        field = "visible" if role == "source" else "starred"
        kinds[role][kind] = {"labels": labels, field: hits, "share": _share(hits, labels)}
    return kinds


def _share(part: int, whole: int) -> float:
    return part / whole if whole else float("nan")
