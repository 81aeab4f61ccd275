"""Fit the light model of the ``light-sources`` highlights on labelled night photos.

Every candidate core under a label (``starfx.stages.light_candidates``) is a sample: a source
label's core a source, a non-source label's a non-source. The other cores of a photo with
fewer than ``MOST_SOURCES`` sources labelled are non-sources of weight ``UNLABELLED_WEIGHT``;
a photo with more has only its largest labelled, and its other cores are left out. Each photo
counts as read and after a JPEG round trip at quality 90, each also at 0.6 and 2 times its
size. The labelled folders are lone photos with a ``labels.json``
(``labels.load_photo_labels``) and, optionally, stereo pairs with a label file (their base
images). The project's synthetic scenes
(``starfx.synthetic.scenes``, base views) are a collection too: their truth names every
lamp, so there every other core is a non-source. Before fitting on all of them, the model is
fitted leaving out one collection at a time (``labels.photo_source``; the pairs are one of
their own) and tested on it: the honest estimate of how it does on photos from elsewhere.
``--write`` stores the model in the package (``light_model.LIGHT_MODEL``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.atomic import write_json
from starfx.errors import EXIT_OK
from starfx.evaluation.labels import (
    Label,
    LabelledPair,
    PairLabels,
    load_labels,
    load_photo_labels,
)
from starfx.evaluation.real import DEFAULT_LABELS, ENCODINGS, encoded, read_rgb
from starfx.evaluation.variations import LARGER, SMALLER, scaled
from starfx.stages.light_candidates import FEATURE_NAMES, measured_cores
from starfx.stages.light_model import LIGHT_MODEL, fit_logistic, source_probability
from starfx.synthetic.scenes import SCENES

L2 = 3.0  # the penalty on the standardised weights: measured best of 0.3-30 leaving one out
MATCH_PX = 3  # a label is its core's when the core has a pixel this near it
PAIRS_SOURCE = "pairs"  # the collection name of the labelled stereo pairs
SCENES_SOURCE = "synthetic"  # and of the synthetic scenes
THRESHOLDS = (0.2, 0.5, 0.7)  # the default lone shot's min_probability and sure_probability too
# each labelled photo also smaller and larger (``variations.scaled``): other cameras' photos
# come at other sizes, and their lamps' cores and glare with them
SCALES = (1.0, SMALLER, LARGER)
UNLABELLED = "unlabelled"  # the kind of a core under no label
# A photo with fewer labelled sources than the labels keep at most has every source labelled
# (but spots under 3 px or too ambiguous to call): its other cores count as non-sources,
# weakly.
MOST_SOURCES = 25
UNLABELLED_WEIGHT = 0.3


@dataclass(frozen=True)
class Samples:
    source: str  # the collection the photo comes from
    features: np.ndarray  # (N, len(FEATURE_NAMES)) of its sampled cores
    targets: np.ndarray  # (N,) 1 source, 0 non-source
    kinds: tuple[str, ...]  # each sample's label kind, UNLABELLED for a core under none
    weights: np.ndarray  # (N,) how much each counts in the fit


def core_under(labels: np.ndarray, x: float, y: float) -> int | None:
    """The index of the core with a pixel nearest (x, y), within ``MATCH_PX``; or None."""
    height, width = labels.shape
    col, row = int(round(x)), int(round(y))
    top, left = max(0, row - MATCH_PX), max(0, col - MATCH_PX)
    window = labels[top : min(height, row + MATCH_PX + 1), left : min(width, col + MATCH_PX + 1)]
    rows, cols = np.nonzero(window)
    if not len(rows):
        return None
    nearest = np.argmin((rows + top - row) ** 2 + (cols + left - col) ** 2)
    return int(window[rows[nearest], cols[nearest]]) - 1


def photo_samples(
    image: np.ndarray, labels: PairLabels, source: str, unlabelled: float = 0.0
) -> Samples:
    """The features of the cores under the labels; a core under a source label is a source.
    Every other core is a non-source of weight ``unlabelled`` (0: left out)."""
    core_labels, features, _ = measured_cores(image)
    # a weight of 1 is complete truth (the synthetic scenes): their other cores are labelled
    other = UNLABELLED if unlabelled < 1.0 else "other"
    targets: dict[int, tuple[int, str]] = (
        {index: (0, other) for index in range(len(features))} if unlabelled else {}
    )
    for target, group in ((0, labels.non_sources), (1, labels.lights)):
        for label in group:
            index = core_under(core_labels, label.x, label.y)
            if index is not None and targets.get(index, (0,))[0] <= target:
                targets[index] = (target, label.kind)
    chosen = sorted(targets)
    kinds = tuple(targets[i][1] for i in chosen)
    return Samples(
        source,
        features[chosen].reshape(len(chosen), len(FEATURE_NAMES)),
        np.array([targets[i][0] for i in chosen], float),
        kinds,
        np.array([unlabelled if kind == UNLABELLED else 1.0 for kind in kinds]),
    )


def scene_samples() -> list[Samples]:
    """The samples of the synthetic scenes' base views, as made and as JPEG: their lamps are
    sources, every other core not."""
    samples = []
    for make in SCENES.values():
        scene = make()
        lamps = tuple(Label(lamp.x, lamp.y, "lamp") for lamp in scene.lamps)
        for encoding in ENCODINGS:
            image = encoded(scene.base, encoding)
            samples.append(photo_samples(image, PairLabels(lamps, ()), SCENES_SOURCE, 1.0))
    return samples


def collect(photos: Path | None, pairs: Path | None, pair_labels: Path) -> list[Samples]:
    """The samples of every labelled photo and pair base, as read and as JPEG, and of the
    synthetic scenes."""
    images: list[tuple[Path, PairLabels, str, float]] = []
    if photos is not None:
        images += [
            (p.path, p.labels, p.source, UNLABELLED_WEIGHT * (len(p.labels.lights) < MOST_SOURCES))
            for p in load_photo_labels(photos)
        ]
    if pairs is not None:
        labelled = load_labels(pair_labels)
        found = discover_pairs([pairs], lone_shots=False).pairs
        images += [
            (p.base, labelled[p.name], PAIRS_SOURCE, 0.0) for p in found if p.name in labelled
        ]
    samples = scene_samples()
    for number, (path, labels, source, unlabelled) in enumerate(images, 1):
        print(f"eval lightmodel: {number} of {len(images)}: {path.name} ...", file=sys.stderr)
        photo = read_rgb(path)
        for scale in SCALES:
            resized = scaled(LabelledPair(path.stem, photo, photo, labels), scale)
            samples += [
                photo_samples(encoded(resized.base, e), resized.labels, source, unlabelled)
                for e in ENCODINGS
            ]
    return samples


def stacked(samples: list[Samples], labelled: bool = False) -> tuple[np.ndarray, ...]:
    """Features, targets and weights of the samples; with ``labelled``, of those under a
    label only (what the figures are measured on)."""
    features = np.vstack([s.features for s in samples])
    targets = np.concatenate([s.targets for s in samples])
    weights = np.concatenate([s.weights for s in samples])
    if labelled:
        under = np.array([kind != UNLABELLED for s in samples for kind in s.kinds], bool)
        return features[under], targets[under], weights[under]
    return features, targets, weights


def held_out_report(samples: list[Samples]) -> list[str]:
    """Per collection left out: the share of its sources and non-sources at each of
    ``THRESHOLDS``, by a model fitted on the others."""
    lines = []
    sources = sorted({s.source for s in samples})
    for held in sources:
        train = [s for s in samples if s.source != held]
        test = [s for s in samples if s.source == held]
        if not train or not any(s.targets.any() for s in train):
            continue
        features, targets, weights = stacked(train)
        model = fit_logistic(features, targets, FEATURE_NAMES, L2, weights)
        features, targets, _ = stacked(test, labelled=True)
        probability = source_probability(features, FEATURE_NAMES, model)
        lines.append(f"{held:18s} " + _shares(probability, targets))
    return lines


def _shares(probability: np.ndarray, targets: np.ndarray) -> str:
    cells = []
    for threshold in THRESHOLDS:
        above = probability >= threshold
        sources = above[targets == 1].mean() if (targets == 1).any() else float("nan")
        others = above[targets == 0].mean() if (targets == 0).any() else float("nan")
        cells.append(f"p>={threshold}: sources {sources:.2f} non-sources {others:.2f}")
    return f"n={len(targets):4d}  " + "  ".join(cells)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--photos", type=Path, help="a folder of lone night photos with a labels.json"
    )
    parser.add_argument(
        "--pairs", type=Path, help="a folder of stereo pairs labelled in --labels (optional)"
    )
    parser.add_argument(
        "--labels", type=Path, default=DEFAULT_LABELS, help="the label file of --pairs"
    )
    parser.add_argument(
        "--write", action="store_true", help=f"store the model fitted on all in {LIGHT_MODEL.name}"
    )


def run(args: argparse.Namespace) -> int:
    samples = collect(args.photos, args.pairs, args.labels)
    features, targets, weights = stacked(samples)
    print(f"{len(targets)} cores ({int(targets.sum())} sources) in {len(samples)} images")
    print("left out, tested on it:")
    for line in held_out_report(samples):
        print("  " + line)
    model = fit_logistic(features, targets, FEATURE_NAMES, L2, weights)
    print("all, tested on itself:")
    features, targets, _ = stacked(samples, labelled=True)
    print("  " + _shares(source_probability(features, FEATURE_NAMES, model), targets))
    if args.write:
        model["fitted_on"] = {
            "cores": len(targets),
            "sources": int(targets.sum()),
            "images": len(samples),
            "l2": L2,
        }
        write_json(LIGHT_MODEL, model)
        print(f"wrote {LIGHT_MODEL} ({LIGHT_MODEL.stat().st_size} bytes)")
    return EXIT_OK
