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
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from starfx.engine.yamlfile import read_yaml
from starfx.errors import ConfigError

LIGHT_KINDS = ("street-lamp", "wall-lamp", "headlight", "tail-light", "signal", "other-light")
NON_SOURCE_KINDS = ("glint", "reflection", "plate", "sign", "reflector", "window", "other")
DEFAULT_RADIUS_PX = 10.0
LABEL_DIR = Path(__file__).with_name("labels")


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
