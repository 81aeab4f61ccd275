"""Star reach on labelled night photos: do the lights get a visible star, the non-sources none?

Real stereo pairs (``DIR/left/NAME.png`` + ``DIR/right/NAME.png``, or anything ``starfx run``
finds) with a label file, and the labelled synthetic scenes of ``starfx.synthetic.distractors``,
each run through the whole pipeline twice: on the images as read (png) and after a JPEG round
trip at quality 90 (jpeg), as a camera JPEG would arrive. Per star the pipeline placed, its
reach: how far from its centre the star, rendered alone on the base image, still raises a pixel
by 16 levels of 8 (counting only what is connected to the centre, through the star's own light
or the base's clipped core). A label is matched to the nearest star within its radius_px.
Measured per pair and encoding, against three targets:

- the share of the principal lights whose reach is at least 0.015 W (W: the image width);
- the largest reach of a non-source against the lights' median reach;
- the reach of the strongest star of the image.

With ``--photos DIR``, a folder of lone night photos labelled in ``DIR/labels.json`` (the
development set's layout) runs too, each photo as a lone shot in both encodings, measured by
``starfx.evaluation.night_photos``: per photo the sources visible and the non-sources starred,
and per encoding the shares of sources visible, non-sources starred and photos that hold,
against three targets of their own (``PHOTO_TARGETS``).

``docs/evaluation-real.md`` explains the definitions and the label formats.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from starfx.engine.graph.pipeline import Pipeline, load_pipeline
from starfx.engine.imaging.imageio import read_image, upright, write_image
from starfx.engine.run.execution import decoded_file_values
from starfx.engine.run.sources import as_rgb
from starfx.engine.shoot.pairs import Pair, discover_pairs
from starfx.engine.store.artifacts import to_json
from starfx.engine.store.atomic import write_json
from starfx.errors import ConfigError, InputError, StarfxError
from starfx.evaluation import add_pipeline_options, night_photos
from starfx.evaluation.labels import (
    LABEL_DIR,
    PHOTO_LABELS,
    LabelledPair,
    LabelledPhoto,
    PairLabels,
    load_labels,
    load_photo_labels,
    match_labels,
    rejection,
)
from starfx.evaluation.reach import VISIBLE_REACH, Star, measure_stars, render_node
from starfx.evaluation.variations import VARIATIONS
from starfx.pixels import to_uint8

ENCODINGS = ("png", "jpeg")
JPEG_QUALITY = 90
DEFAULT_LABELS = LABEL_DIR / "oxford-night.yaml"
MIN_VISIBLE_SHARE = 0.90
MAX_NON_SOURCE_RATIO = 0.5  # largest non-source reach / the lights' median reach
MIN_STRONGEST_REACH = 0.04
MIN_PHOTO_VISIBLE_SHARE = 0.90  # of all the photos' sources
MAX_PHOTO_STARRED_SHARE = 0.10  # of all the photos' non-sources
MIN_PHOTO_HOLDING_SHARE = 0.80  # of the photos
PHOTO_NAME_WIDTH = 32  # a longer photo name is cut to this in the table (the JSON has it whole)


@dataclass(frozen=True)
class Target:
    key: str  # the row's figure it checks
    text: str
    bound: float
    at_most: bool  # the figure must stay at or under ``bound`` (else reach at least it)

    def holds(self, value: float | None) -> bool | None:
        """Whether the figure meets the target; None when the row has no such figure."""
        if value is None or math.isnan(value):
            return None
        return value <= self.bound if self.at_most else value >= self.bound

    def worst(self, values: list[float]) -> float:
        return max(values) if self.at_most else min(values)


TARGETS = (
    Target(
        "visible_share",
        f"share of lights with reach >= {VISIBLE_REACH} W >= {MIN_VISIBLE_SHARE}",
        MIN_VISIBLE_SHARE,
        at_most=False,
    ),
    Target(
        "non_source_ratio",
        f"largest non-source reach <= {MAX_NON_SOURCE_RATIO} x the lights' median reach",
        MAX_NON_SOURCE_RATIO,
        at_most=True,
    ),
    Target(
        "strongest_reach",
        f"strongest star reach >= {MIN_STRONGEST_REACH} W",
        MIN_STRONGEST_REACH,
        at_most=False,
    ),
)


PHOTO_TARGETS = (
    Target(
        "visible_share",
        f"share of sources visible >= {MIN_PHOTO_VISIBLE_SHARE}",
        MIN_PHOTO_VISIBLE_SHARE,
        at_most=False,
    ),
    Target(
        "starred_share",
        f"share of non-sources starred <= {MAX_PHOTO_STARRED_SHARE}",
        MAX_PHOTO_STARRED_SHARE,
        at_most=True,
    ),
    Target(
        "holding_share",
        f"share of photos that hold >= {MIN_PHOTO_HOLDING_SHARE}",
        MIN_PHOTO_HOLDING_SHARE,
        at_most=False,
    ),
)


# --- pairs and encodings ---------------------------------------------------------------------


def read_rgb(path: Path) -> np.ndarray:
    """The image's pixels, upright, as 3-channel RGB (as ``starfx run`` hands them to stages)."""
    image = read_image(path)
    return upright(as_rgb(image.pixels), image.orientation)


def read_pair(pair: Pair, labels: PairLabels) -> LabelledPair:
    base, match = read_rgb(pair.base), read_rgb(pair.match)
    if base.shape != match.shape:
        raise InputError(f"{pair.match}: its size differs from the base image {pair.base.name}")
    return LabelledPair(pair.name, base, match, labels)


def jpeg_round_trip(image: np.ndarray, quality: int = JPEG_QUALITY) -> np.ndarray:
    """The RGB image as a camera JPEG would give it back: 8-bit, encoded, decoded (uint8)."""
    bgr = cv2.cvtColor(to_uint8(image), cv2.COLOR_RGB2BGR)
    ok, encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise InputError("the image could not be encoded as JPEG")
    return cv2.cvtColor(cv2.imdecode(encoded, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def encoded(image: np.ndarray, encoding: str) -> np.ndarray:
    return jpeg_round_trip(image) if encoding == "jpeg" else image


# --- labels against stars ---------------------------------------------------------------------


def score(
    labels: PairLabels, stars: list[Star], rejected: list[dict], width: int
) -> dict[str, Any]:
    """A row's figures and per-label detail."""
    every = [*labels.lights, *labels.non_sources]
    matches = match_labels(every, [(s.x, s.y) for s in stars])
    detail = []
    for index, label in enumerate(every):
        star = stars[matches[index]] if index in matches else None
        detail.append(
            {
                "role": "light" if index < len(labels.lights) else "non-source",
                "kind": label.kind,
                "x": label.x,
                "y": label.y,
                "radius_px": label.radius_px,
                "star_x": star.x if star else None,
                "star_y": star.y if star else None,
                "luminance": star.luminance if star else None,
                "reach": star.reach if star else 0.0,
                "reach_composite": star.reach_composite if star else 0.0,
                "rejected": rejection(label, rejected),
            }
        )
    lights = [d["reach"] for d in detail if d["role"] == "light"]
    non_sources = [d for d in detail if d["role"] == "non-source"]
    worst_non_source = max(non_sources, key=lambda d: d["reach"], default=None)
    median = float(np.median(lights)) if lights else float("nan")
    largest = worst_non_source["reach"] if worst_non_source else 0.0
    visible = sum(reach >= VISIBLE_REACH for reach in lights)
    if not lights:
        ratio = float("nan")
    elif median > 0:
        ratio = largest / median
    else:
        ratio = 0.0 if largest == 0 else float("inf")
    figures = {
        "width": width,
        "lights": len(lights),
        "visible": visible,
        "visible_share": visible / len(lights) if lights else float("nan"),
        "median_light_reach": median,
        "max_non_source_reach": largest,
        "max_non_source_kind": worst_non_source["kind"] if worst_non_source else None,
        "non_source_ratio": ratio,
        "strongest_reach": max((s.reach for s in stars), default=0.0),
        "stars": len(stars),
    }
    figures["met"] = {target.key: target.holds(figures[target.key]) for target in TARGETS}
    return {
        **figures,
        "labels": detail,
        "unlabelled_stars": [
            {"x": s.x, "y": s.y, "luminance": s.luminance, "reach": s.reach}
            for index, s in enumerate(stars)
            if index not in matches.values()
        ],
    }


def targets(rows: list[dict]) -> list[dict]:
    """Each target: the worst figure over the rows that have it, and the rows that miss it (a
    failed row misses every target)."""
    summary = []
    for target in TARGETS:
        values = [
            row[target.key]
            for row in rows
            if "error" not in row and row["met"][target.key] is not None
        ]
        summary.append(
            {
                "target": target.text,
                "figure": target.key,
                "worst": target.worst(values) if values else None,
                "missed_by": [
                    row_name(row)
                    for row in rows
                    if "error" in row or row["met"][target.key] is False
                ],
            }
        )
    return summary


def row_name(row: dict) -> str:
    return f"{row['name']} {row['encoding']}"


# --- output -----------------------------------------------------------------------------------


def draw_labels(result: np.ndarray, row: dict) -> np.ndarray:
    """The result as 8-bit RGB with its labels: green circle a light (a source), red a
    non-source, in white the reach in % of W."""
    picture = np.ascontiguousarray(to_uint8(result))
    for label in row["labels"]:
        centre = (int(round(label["x"])), int(round(label["y"])))
        colour = (255, 0, 0) if label["role"] == "non-source" else (0, 255, 0)
        radius = max(4, int(round(label["radius_px"])))
        cv2.circle(picture, centre, radius, colour, 1, cv2.LINE_AA)
        text = f"{100 * label['reach']:.1f}"
        where = (centre[0] + radius + 2, centre[1] + 4)
        cv2.putText(picture, text, where, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(
            picture, text, where, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA
        )
    return picture


def file_stem(name: str) -> str:
    """The row's name as a file name: spaces and path separators as '-'."""
    return "".join("-" if c in " /\\" else c for c in name)


def _fixed(value: float | None, width: int = 6) -> str:
    if value is None or math.isnan(value):
        return f"{'-':>{width}}"
    return f"{value:{width}.3f}"


def _met(value: bool | None) -> str:
    return {True: "yes", False: "NO", None: "-"}[value]


def photo_header(name_width: int = 16) -> str:
    return (
        f"{'photo':{name_width}} {'source':17} {'enc':4} {'sources':>7} {'visible':>7}"
        f" {'non-src':>7} {'starred':>7} {'median':>6}  holds"
    )


def format_photo_row(row: dict, name_width: int = 16) -> str:
    name = row["name"] if len(row["name"]) <= name_width else row["name"][: name_width - 2] + ".."
    start = f"{name:{name_width}} {row['source']:17} {row['encoding']:4}"
    if "error" in row:
        return f"{start} failed: {row['error']}"
    return (
        f"{start} {row['sources']:7d} {row['visible']:7d} {row['non_sources']:7d}"
        f" {row['starred']:7d} {_fixed(row['median_source_reach'])}  {_met(row['holds'])}"
    )


def format_photo_totals(totals: list[dict]) -> str:
    """Per encoding: the shares over all photos and over each collection's, the shares by
    label kind, then each target against each encoding's figure."""
    lines = [
        f"{'photos of':17} {'enc':4} {'photos':>6} {'hold':>5} {'share':>6} {'sources':>7}"
        f" {'visible':>7} {'share':>6} {'non-src':>7} {'starred':>7} {'share':>6}"
    ]
    for total in totals:
        groups = [("all", total), *total["by_source"].items()]
        for group, figures in groups:
            lines.append(
                f"{group:17} {total['encoding']:4} {figures['photos']:6d} {figures['holding']:5d}"
                f" {_fixed(figures['holding_share'])} {figures['sources']:7d}"
                f" {figures['visible']:7d} {_fixed(figures['visible_share'])}"
                f" {figures['non_sources']:7d} {figures['starred']:7d}"
                f" {_fixed(figures['starred_share'])}"
            )
    for total in totals:
        for role, field, title in (
            ("source", "visible", "sources visible"),
            ("non-source", "starred", "non-sources starred"),
        ):
            kinds = total["by_kind"][role]
            counts = ", ".join(
                f"{kind} {tally[field]}/{tally['labels']} {tally['share']:.3f}"
                for kind, tally in kinds.items()
            )
            lines.append(f"{title} by kind, {total['encoding']}: {counts or '-'}")
        if total["failed"]:
            lines.append(f"failed, {total['encoding']}: {', '.join(total['failed'])}")
    lines.append("")
    lines.append(
        f"{'target (photos)':45}"
        + "".join(f" {total['encoding']:>6}     " for total in totals).rstrip()
    )
    for target in PHOTO_TARGETS:
        cells = "".join(
            f" {_fixed(total[target.key])} {_met(total['met'][target.key]):4}" for total in totals
        )
        lines.append(f"{target.text:45}{cells}".rstrip())
    return "\n".join(lines)


def header(name_width: int = 16) -> str:
    return (
        f"{'pair':{name_width}} {'enc':4} {'lights':>6} {'visible':>7} {'share':>6} {'median':>6}"
        f" {'non-src max':>18} {'strong':>6} {'stars':>5}  {'visible':7} {'non-src':7} strongest"
    )


def format_row(row: dict, name_width: int = 16) -> str:
    start = f"{row['name']:{name_width}} {row['encoding']:4}"
    if "error" in row:
        return f"{start} failed: {row['error']}"
    kind = row["max_non_source_kind"] or "-"
    met = row["met"]
    return (
        f"{start} {row['lights']:6d} {row['visible']:7d} {_fixed(row['visible_share'])}"
        f" {_fixed(row['median_light_reach'])} {_fixed(row['max_non_source_reach'])} {kind:11}"
        f" {_fixed(row['strongest_reach'])} {row['stars']:5d}  {_met(met['visible_share']):7}"
        f" {_met(met['non_source_ratio']):7} {_met(met['strongest_reach'])}"
    )


# --- the command ------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs",
        nargs="*",
        type=Path,
        metavar="DIR",
        help="folders of pairs (DIR/left/NAME + DIR/right/NAME, or NAME_L/NAME_R); none: only"
        " the synthetic scenes",
    )
    parser.add_argument(
        "--labels", type=Path, help=f"label file of the pairs (default: {DEFAULT_LABELS.name})"
    )
    add_pipeline_options(parser)
    parser.add_argument(
        "--encoding",
        dest="encodings",
        action="append",
        choices=ENCODINGS,
        help="png: as read; jpeg: after a quality-90 JPEG round trip (repeatable; default both)",
    )
    parser.add_argument(
        "--vary",
        dest="variations",
        action="append",
        choices=[*VARIATIONS, "all"],
        help="also run each pair varied: smaller, larger, brighter, noisier, hand-held, or all"
        " (repeatable)",
    )
    parser.add_argument(
        "--no-synthetic", action="store_true", help="skip the labelled synthetic scenes"
    )
    parser.add_argument(
        "--photos",
        type=Path,
        metavar="DIR",
        help=f"also a folder of lone night photos labelled in DIR/{PHOTO_LABELS}, each run as a"
        " lone shot (skipped with a note when absent)",
    )
    parser.add_argument("--json", type=Path, help="also write the rows and targets as JSON")
    parser.add_argument(
        "--save", type=Path, metavar="DIR", help="write each result with its labels drawn"
    )
    parser.add_argument("--check", action="store_true", help="exit 1 when a target is missed")


def synthetic_cases() -> list[tuple[str, Callable[[], LabelledPair]]]:
    try:
        distractors = importlib.import_module("starfx.synthetic.distractors")
    except ModuleNotFoundError as error:
        if error.name != "starfx.synthetic.distractors":
            raise
        raise ConfigError(
            "the synthetic scenes need starfx.synthetic.distractors, which is not installed:"
            " pass --no-synthetic"
        ) from error
    return list(distractors.DISTRACTOR_SCENES.items())


def cases(args: argparse.Namespace) -> list[tuple[str, Callable[[], LabelledPair]]]:
    """(name, loader) of every labelled pair to evaluate."""
    found: list[tuple[str, Callable[[], LabelledPair]]] = []
    if args.inputs:
        pairs = discover_pairs(args.inputs, lone_shots=False).pairs
        labels_path = args.labels or DEFAULT_LABELS
        labels = load_labels(labels_path)
        for pair in pairs:
            if pair.name not in labels:
                print(
                    f"eval real: {pair.base}: pair {pair.name!r} has no labels in {labels_path},"
                    " skipped",
                    file=sys.stderr,
                )
                continue
            found.append((pair.name, lambda p=pair: read_pair(p, labels[p.name])))
    if not args.no_synthetic:
        found.extend(synthetic_cases())
    return found


def photo_cases(folder: Path | None) -> list[LabelledPhoto]:
    """The labelled lone photos of ``folder``: none without ``--photos``, and none, with a
    one-line note on stderr, when the folder or its labels.json is absent."""
    if folder is None:
        return []
    if not (folder / PHOTO_LABELS).is_file():
        print(
            f"eval real: no {folder / PHOTO_LABELS}: the labelled photos are skipped",
            file=sys.stderr,
        )
        return []
    return load_photo_labels(folder)


def read_photo(photo: LabelledPhoto) -> np.ndarray:
    """The photo as RGB, upright; an InputError when it is not the size it was labelled at."""
    image = read_rgb(photo.path)
    height, width = image.shape[:2]
    if (width, height) != photo.size:
        raise InputError(
            f"{photo.path}: {width} x {height} px, labelled at {photo.size[0]} x {photo.size[1]}"
        )
    return image


def varied(
    todo: list[tuple[str, Callable[[], LabelledPair]]], names: list[str]
) -> list[tuple[str, Callable[[], LabelledPair]]]:
    """Each case as read, then as each variation ``names`` lists (``all``: every one), named
    ``NAME VARIATION``."""
    chosen = list(VARIATIONS) if "all" in names else list(dict.fromkeys(names))
    return [
        (f"{name} {variation}" if variation else name, _varied_loader(load, variation))
        for name, load in todo
        for variation in [None, *chosen]
    ]


def _varied_loader(
    load: Callable[[], LabelledPair], variation: str | None
) -> Callable[[], LabelledPair]:
    if variation is None:
        return load
    return lambda: VARIATIONS[variation](load())


def _message(error: Exception) -> str:
    if isinstance(error, StarfxError):
        return str(error)
    return f"{type(error).__name__}: {error}".splitlines()[0]


def run(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    encodings = list(dict.fromkeys(args.encodings or ENCODINGS))
    todo = varied(cases(args), args.variations or [])
    photos = photo_cases(args.photos)
    if not todo and not photos:
        raise ConfigError("nothing to evaluate: no labelled pair or photo (and --no-synthetic)")
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
    document: dict[str, Any] = {"pipeline": str(pipeline.path)}
    missed = False
    if todo:
        rows, checked = evaluate_pairs(pipeline, todo, encodings, args.save)
        document.update(rows=rows, targets=checked)
        missed = any(target["missed_by"] for target in checked)
    if photos:
        if todo:
            print()
        document["photos"] = evaluate_photos(pipeline, photos, encodings, args.save)
        document["photos"]["folder"] = str(args.photos)
        missed = missed or any(target["missed_by"] for target in document["photos"]["targets"])
    if args.json is not None:
        write_json(args.json, to_json(document))
    return 1 if args.check and missed else 0


def evaluate_pairs(
    pipeline: Pipeline,
    todo: list[tuple[str, Callable[[], LabelledPair]]],
    encodings: list[str],
    save: Path | None,
) -> tuple[list[dict], list[dict]]:
    """Every labelled pair in every encoding, a row each printed as it comes, then the targets;
    the rows and the targets."""
    files = decoded_file_values(render_node(pipeline))
    width = max([16, *(len(name) for name, _ in todo)])
    print(header(width))
    rows = []
    for name, load in todo:
        try:
            pair = load()
        except Exception as error:  # a scene that cannot be built must not stop the others
            for encoding in encodings:
                rows.append({"name": name, "encoding": encoding, "error": _message(error)})
                print(format_row(rows[-1], width))
            continue
        for encoding in encodings:
            print(f"eval real: {name} {encoding} ...", file=sys.stderr, flush=True)
            base, match = encoded(pair.base, encoding), encoded(pair.match, encoding)
            try:
                stars, rejected, result = measure_stars(pipeline, files, base, match)
            except Exception as error:  # as `starfx run`: a failing pair, the others go on
                rows.append({"name": name, "encoding": encoding, "error": _message(error)})
                print(format_row(rows[-1], width))
                continue
            row = {"name": name, "encoding": encoding}
            row.update(score(pair.labels, stars, rejected, base.shape[1]))
            rows.append(row)
            print(format_row(row, width), flush=True)
            if save is not None:
                picture = draw_labels(result, row)
                write_image(save / f"{file_stem(name)}-{encoding}.png", picture)
    checked = targets(rows)
    print(f"\n{'target':70} {'worst':>6}  met")
    for target in checked:
        met = f"NO: {', '.join(target['missed_by'])}" if target["missed_by"] else "yes"
        print(f"{target['target']:70} {_fixed(target['worst'])}  {met}")
    return rows, checked


def evaluate_photos(
    pipeline: Pipeline, photos: list[LabelledPhoto], encodings: list[str], save: Path | None
) -> dict[str, Any]:
    """Every labelled photo as a lone shot in every encoding, a row each printed as it comes,
    then the totals per encoding and the targets: {"rows", "totals", "targets"}."""
    width = min(PHOTO_NAME_WIDTH, max([16, *(len(photo.name) for photo in photos)]))
    print(photo_header(width))
    rows = []
    for photo in photos:
        identity = {"name": photo.name, "file": photo.path.name, "source": photo.source}
        try:
            image = read_photo(photo)
        except Exception as error:  # a photo that cannot be read must not stop the others
            for encoding in encodings:
                rows.append({**identity, "encoding": encoding, "error": _message(error)})
                print(format_photo_row(rows[-1], width))
            continue
        for encoding in encodings:
            print(f"eval real: {photo.name} {encoding} ...", file=sys.stderr, flush=True)
            try:
                figures, result = night_photos.measure_photo(
                    pipeline, photo.labels, encoded(image, encoding)
                )
            except Exception as error:  # as `starfx run`: a failing photo, the others go on
                rows.append({**identity, "encoding": encoding, "error": _message(error)})
                print(format_photo_row(rows[-1], width))
                continue
            row = {**identity, "encoding": encoding, **figures}
            rows.append(row)
            print(format_photo_row(row, width), flush=True)
            if save is not None:
                picture = draw_labels(result, row)
                write_image(save / f"{file_stem(photo.name)}-{encoding}.png", picture)
    totals = []
    for encoding in encodings:
        total = night_photos.totals([row for row in rows if row["encoding"] == encoding])
        total["met"] = {target.key: target.holds(total[target.key]) for target in PHOTO_TARGETS}
        totals.append({"encoding": encoding, **total})
    checked = [
        {
            "target": target.text,
            "figure": target.key,
            "missed_by": [t["encoding"] for t in totals if t["met"][target.key] is False],
        }
        for target in PHOTO_TARGETS
    ]
    print()
    print(format_photo_totals(totals))
    return {"rows": rows, "totals": totals, "targets": checked}
