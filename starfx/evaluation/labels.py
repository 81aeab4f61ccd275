"""Labels of real and synthetic night photos: where the principal lights and the non-sources are.

A label file is YAML (``starfx/evaluation/labels/*.yaml``; the format is in
``docs/evaluation-real.md``)::

    description: what the photos are
    pairs:
      "00094":                          # the pair's name, as ``starfx run`` finds it
        lights:                         # light sources a photographer wants starred
          - {x: 408, y: 25, kind: street-lamp}
        non_sources:                    # bright regions that must not get a large star
          - {x: 1160, y: 600, kind: glint, radius_px: 12}

Positions are base-image pixels (x right, y down) of the centre of the light's bright core;
``radius_px`` (default ``DEFAULT_RADIUS_PX``) is how far from it a star's centre may sit and
still count as that light's.

Lone photos (the development set) are labelled in a folder's ``labels.json`` instead::

    {"NAME": {"file": "NAME.JPG", "size": [w, h],
              "sources": [[x, y, "lamp"], ...], "non": [[x, y, "glint"], ...]}, ...}

with their own kinds (``PHOTO_SOURCE_KINDS``, ``PHOTO_NON_SOURCE_KINDS``); ``photo_source``
names the public collection a photo of that set comes from.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path

import numpy as np

from starfx.engine.graph.yamlfile import read_yaml
from starfx.errors import ConfigError
from starfx.evaluation import nearest_matches

LIGHT_KINDS = ("street-lamp", "wall-lamp", "headlight", "tail-light", "signal", "other-light")
NON_SOURCE_KINDS = ("glint", "reflection", "plate", "sign", "reflector", "window", "other")
DEFAULT_RADIUS_PX = 10.0
LABEL_DIR = Path(__file__).with_name("labels")

PHOTO_LABELS = "labels.json"  # the labels of a folder of lone photos
PHOTO_SOURCE_KINDS = ("lamp", "taillight", "signal", "bulb", "headlight")
PHOTO_NON_SOURCE_KINDS = ("surface", "sign", "window", "glint", "reflection", "plate", "reflector")
# a lone photo's label marks its spot's brightest pixel: a highlight's centroid this near it is
# that spot's, and so is a rejected region whose centroid is
PHOTO_RADIUS_PX = 5.0
# The development set's photos by the public collection each comes from (file-name pattern,
# collection), first match wins: what a leave-one-source-out report or fit groups them by.
PHOTO_SOURCES = (
    ("DSC*", "night-enhancement"),
    ("*_real_B*", "nighttime-dehaze"),
    ("0640", "nighttime-dehaze"),
    ("15007930006_*", "nighttime-dehaze"),
    ("llvip_*", "llvip"),
)
OTHER_SOURCE = "other"  # a photo none of the patterns names


@dataclass(frozen=True)
class Label:
    x: float
    y: float
    kind: str
    radius_px: float = DEFAULT_RADIUS_PX

    @property
    def is_light(self) -> bool:
        return self.kind in LIGHT_KINDS


@dataclass(frozen=True)
class PairLabels:
    lights: tuple[Label, ...]
    non_sources: tuple[Label, ...]


@dataclass(frozen=True)
class LabelledPair:
    """A stereo pair (uint8 or uint16 RGB arrays) with its labels."""

    name: str
    base: np.ndarray
    match: np.ndarray
    labels: PairLabels


@dataclass(frozen=True)
class LabelledPhoto:
    """A lone photo of a ``labels.json`` folder: its file, its size as labelled (width,
    height) and its labels, the sources as ``lights``."""

    name: str
    path: Path
    size: tuple[int, int]
    labels: PairLabels

    @property
    def source(self) -> str:
        return photo_source(self.path.name)


def photo_source(file_name: str) -> str:
    """The public collection a development-set photo comes from, by its file name (with or
    without its extension; ``PHOTO_SOURCES``): ``night-enhancement`` (``DSC*``),
    ``nighttime-dehaze`` (``*_real_B*``, ``0640``, ``15007930006_*``), ``llvip``
    (``llvip_*``); ``other`` for a name none of them matches."""
    stem = Path(file_name).stem
    return next(
        (source for pattern, source in PHOTO_SOURCES if fnmatchcase(stem, pattern)), OTHER_SOURCE
    )


def load_photo_labels(folder: Path) -> list[LabelledPhoto]:
    """Every photo of ``folder/labels.json``, in the file's order; a malformed file is a
    ConfigError naming the file, the photo and the entry."""
    path = Path(folder) / PHOTO_LABELS
    try:
        document = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ConfigError(f"{path}: not readable as JSON: {error}".splitlines()[0]) from error
    if not isinstance(document, dict):
        raise ConfigError(f"{path}: not a label file (a mapping of photo names)")
    return [_photo(path, str(name), entry) for name, entry in document.items()]


def _photo(path: Path, name: str, entry: object) -> LabelledPhoto:
    where = f"{path}: photo {name!r}"
    if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
        raise ConfigError(f"{where}: needs a 'file'")
    size = entry.get("size")
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(n, int) and n > 0 for n in size)
    ):
        raise ConfigError(f"{where}: size must be [width, height] in px")
    return LabelledPhoto(
        name,
        path.parent / entry["file"],
        (size[0], size[1]),
        PairLabels(
            lights=_photo_labels(where, entry, "sources", PHOTO_SOURCE_KINDS),
            non_sources=_photo_labels(where, entry, "non", PHOTO_NON_SOURCE_KINDS),
        ),
    )


def _photo_labels(where: str, entry: dict, field: str, kinds: tuple[str, ...]) -> tuple:
    items = entry.get(field, [])
    if not isinstance(items, list):
        raise ConfigError(f"{where}: {field} must be a list")
    labels = []
    for index, item in enumerate(items):
        at = f"{where}, {field}[{index}]"
        if not (
            isinstance(item, list)
            and len(item) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in item[:2])
        ):
            raise ConfigError(f"{at}: must be [x, y, kind]")
        if item[2] not in kinds:
            raise ConfigError(f"{at}: kind {item[2]!r} is not one of {', '.join(kinds)}")
        labels.append(Label(float(item[0]), float(item[1]), item[2], PHOTO_RADIUS_PX))
    return tuple(labels)


def match_labels(labels: list[Label], stars: list[tuple[float, float]]) -> dict[int, int]:
    """Label index -> star index: nearest pairs first, a star's centre within the label's
    radius_px, each star and each label used at most once."""
    return nearest_matches([(label.x, label.y, label.radius_px) for label in labels], stars)


def rejection(label: Label, rejected: list[dict]) -> str | None:
    """The reason the highlights node rejected the region the label lies on (its bounding box
    holds the label, or its centroid is within radius_px), the nearest such region's; or None."""
    best: tuple[float, str] | None = None
    for region in rejected:
        left, top, w, h = region["bbox"]
        inside = left - 0.5 <= label.x <= left + w - 0.5 and top - 0.5 <= label.y <= top + h - 0.5
        distance = float(np.hypot(region["x"] - label.x, region["y"] - label.y))
        if (inside or distance <= label.radius_px) and (best is None or distance < best[0]):
            best = (distance, str(region["reason"]))
    return None if best is None else best[1]


def load_labels(path: Path) -> dict[str, PairLabels]:
    """Pair name -> its labels, from a label file; a malformed file is a ConfigError."""
    document = read_yaml(Path(path), "labels")
    if not isinstance(document, dict) or not isinstance(document.get("pairs"), dict):
        raise ConfigError(f"{path}: not a label file (no 'pairs' mapping)")
    return {
        str(name): PairLabels(
            lights=_labels(path, name, entry, "lights", LIGHT_KINDS),
            non_sources=_labels(path, name, entry, "non_sources", NON_SOURCE_KINDS),
        )
        for name, entry in document["pairs"].items()
    }


def _labels(path: Path, name: str, entry: object, field: str, kinds: tuple[str, ...]) -> tuple:
    items = (entry or {}).get(field, []) if isinstance(entry, dict) else None
    if not isinstance(items, list):
        raise ConfigError(f"{path}: pair {name!r}: {field} must be a list")
    labels = []
    for index, item in enumerate(items):
        where = f"{path}: pair {name!r}, {field}[{index}]"
        if not isinstance(item, dict) or not {"x", "y", "kind"} <= set(item):
            raise ConfigError(f"{where}: needs x, y and kind")
        if item["kind"] not in kinds:
            raise ConfigError(f"{where}: kind {item['kind']!r} is not one of {', '.join(kinds)}")
        try:
            label = Label(
                float(item["x"]),
                float(item["y"]),
                str(item["kind"]),
                float(item.get("radius_px", DEFAULT_RADIUS_PX)),
            )
        except (TypeError, ValueError) as error:
            raise ConfigError(f"{where}: x, y and radius_px must be numbers") from error
        labels.append(label)
    return tuple(labels)
