"""Per-pair overrides: a photographer's hand edits of one pair, kept beside the results and
honoured by every run that reads them.

``OVERRIDES/NAME.yaml``, OVERRIDES the folder a run names (``--overrides DIR``; by default
``OUT/starfx-overrides``, where ``starfx tune -o OUT`` saves them)::

    params:                    # over the pipeline's, for this pair only
      render: {size_fraction: 0.35}
    lights:                    # each names a light by a point of it, in image pixels
      - {x: 812, y: 403, star: off}      # no star on the light there
      - {x: 120, y: 88, star: on}        # a star on a light the detector rejected
      - {x: 640, y: 300, scale: 1.5}     # this star's luminance times 1.5
      - {x: 700, y: 310, star: add, radius_px: 4}   # a star where no light was found

The params enter the keys of the nodes they change. The light edits are a node of their own
(``with_light_edits``: ``edits/lights``, named ``NODE+edits``) after each node whose records
are the photo's lights, and the nodes that read those read it instead, so only they compute
again.
"""

from __future__ import annotations

import dataclasses
import math
from collections import ChainMap
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from starfx.engine.graph.nodes import Node, build_node
from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.graph.registry import implementation, param
from starfx.engine.graph.resources import shipped_dir
from starfx.engine.graph.yamlfile import read_yaml
from starfx.engine.shoot.names import OVERRIDES_FOLDER
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.atomic import write_text
from starfx.errors import ConfigError

STARS = ("on", "off", "add")
DEFAULT_ADDED_RADIUS_PX = 3.0
MATCH_MARGIN_PX = 3.0  # a point this far outside a light's radius still names it
_LIGHT_FIELDS = {"x", "y", "star", "scale", "radius_px"}
# The most each number of a light edit may be: past any photo's side (a point), past any lamp
# (a radius), a hundred times as bright; 1e300 would overflow where pixels are counted.
LIGHT_LIMITS = {"x": 1e6, "y": 1e6, "scale": 100.0, "radius_px": 1000.0}


@dataclass(frozen=True)
class LightEdit:
    x: float
    y: float
    star: str | None = None  # STARS, or None: only ``scale``
    scale: float = 1.0  # the star's luminance times this
    radius_px: float = DEFAULT_ADDED_RADIUS_PX  # of an added light

    def as_yaml(self) -> dict[str, Any]:
        document: dict[str, Any] = {"x": _round(self.x), "y": _round(self.y)}
        if self.star is not None:
            document["star"] = self.star
        if self.scale != 1.0:
            document["scale"] = _round(self.scale)
        if self.star == "add":
            document["radius_px"] = _round(self.radius_px)
        return document


@dataclass(frozen=True)
class PairOverrides:
    path: Path
    params: dict[str, dict[str, Any]] = field(default_factory=dict)  # node -> param -> value
    lights: tuple[LightEdit, ...] = ()

    def record(self) -> dict[str, Any]:
        """What a manifest says of them."""
        return {
            "file": str(self.path),
            "params": self.params,
            "lights": edits_document(self.lights),
        }


def overrides_notice(record: dict[str, Any] | None) -> str | None:
    """What a pair's overrides file (its manifest's ``overrides`` record) decides, in a line:
    its params and light edits win over every pipeline run on the pair; None without one."""
    if not record:
        return None
    params = [f"{node}.{name}" for node, values in record["params"].items() for name in values]
    decided = [f"params {', '.join(params)}"] if params else []
    if record["lights"]:
        decided.append(f"{len(record['lights'])} light edits")
    what = " and ".join(decided) or "nothing"
    return f"its overrides file {record['file']} sets {what}, over the pipeline's"


def _round(value: float) -> float | int:
    rounded = round(float(value), 2)
    return int(rounded) if rounded.is_integer() else rounded


def overrides_path(folder: Path, pair: Pair) -> Path:
    """``FOLDER/NAME.yaml``: the pair's overrides file in the overrides folder ``folder``."""
    return folder / f"{pair.name}.yaml"


def unread_overrides(folder: Path | None, pair: Pair) -> str | None:
    """A line when the pair has an overrides file in its photo folder's ``starfx-overrides``,
    where no run reads them unless told (``folder``, the run's overrides folder, is another)."""
    stray = overrides_path(pair.base.parent / OVERRIDES_FOLDER, pair)
    if folder is None or stray.parent.resolve() == folder.resolve() or not stray.is_file():
        return None
    return (
        f"{stray}: not read; this run reads overrides from {folder}"
        f" (move the file there, or pass --overrides {stray.parent})"
    )


def read_overrides(path: Path) -> PairOverrides | None:
    """The overrides in ``path``, or None when there is no such file; a ConfigError naming the
    file and its problem in one line when it is not a valid overrides file."""
    document = read_yaml(path, "overrides", missing_ok=True)
    if document is None and not path.is_file():
        return None
    return parse_overrides(document or {}, path)


def parse_overrides(document: Any, path: Path) -> PairOverrides:
    """Overrides from their YAML document; a one-line ConfigError naming ``path``."""
    if not isinstance(document, dict) or set(document) - {"params", "lights"}:
        raise ConfigError(f"{path}: overrides are a mapping of 'params' and 'lights'")
    params = document.get("params") or {}
    if not isinstance(params, dict) or not all(
        isinstance(node, str) and isinstance(values, dict) for node, values in params.items()
    ):
        raise ConfigError(f"{path}: 'params' maps node names to {{param: value}}")
    lights = document.get("lights") or []
    if not isinstance(lights, list):
        raise ConfigError(f"{path}: 'lights' is a list of {{x, y, star, scale}}")
    edits = tuple(_light(item, index, path) for index, item in enumerate(lights))
    return PairOverrides(path, params, edits)


def _light(item: Any, index: int, path: Path) -> LightEdit:
    where = f"{path}: lights[{index}]"
    if not isinstance(item, dict) or set(item) - _LIGHT_FIELDS:
        raise ConfigError(f"{where}: a light is {{x, y, star: on/off/add, scale, radius_px}}")
    numbers = {}
    for name in ("x", "y", "scale", "radius_px"):
        value = item.get(name)
        if value is None and name in ("x", "y"):
            raise ConfigError(f"{where}: needs x and y, the light's point in image pixels")
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
        if not math.isfinite(value) or value < 0 or (name in ("scale", "radius_px") and value == 0):
            raise ConfigError(f"{where}: {name} must be a positive number, got {value!r}")
        if value > LIGHT_LIMITS[name]:
            raise ConfigError(
                f"{where}: {name} is at most {LIGHT_LIMITS[name]:.10g}, got {value!r}"
            )
        numbers[name] = float(value)
    star = item.get("star")
    if star is False:  # YAML 1.1 reads a bare off as false, on as true
        star = "off"
    elif star is True:
        star = "on"
    if star is not None and star not in STARS:
        raise ConfigError(f"{where}: star must be one of {', '.join(STARS)}, got {star!r}")
    if star is None and "scale" not in numbers:
        raise ConfigError(f"{where}: says nothing: give star (on, off, add) or scale")
    return LightEdit(
        numbers["x"],
        numbers["y"],
        star,
        numbers.get("scale", 1.0),
        numbers.get("radius_px", DEFAULT_ADDED_RADIUS_PX),
    )


def outside_files(
    before: Pipeline,
    after: Pipeline,
    params: Mapping[str, Mapping[str, Any]],
    folders: tuple[Path, ...],
) -> list[tuple[str, str, Path]]:
    """The file params (textures) ``params`` set that name neither a shipped file, nor the
    pipeline's own, nor a file inside one of ``folders``: (node, param, path) each."""
    inside = [folder.resolve() for folder in folders]
    found = []
    for node_name, values in params.items():
        node = after.nodes.get(node_name)
        for name in values:
            target = node.files.get(name) if node is not None else None
            if not isinstance(target, Path):
                continue
            own = before.nodes[node_name].files.get(name) if node_name in before.nodes else None
            kind = node.implementation.files[name]
            if target == own or target.is_relative_to(shipped_dir(kind).resolve()):
                continue
            if not any(target.is_relative_to(folder) for folder in inside):
                found.append((node_name, name, target))
    return found


def check_override_files(
    before: Pipeline,
    after: Pipeline,
    params: Mapping[str, Mapping[str, Any]],
    folders: tuple[Path, ...],
    where: str,
) -> None:
    """A file param (a texture) an overrides file sets names a shipped file, the pipeline's own,
    or a file inside one of ``folders`` (the shoot's, the overrides'): a ConfigError naming
    ``where`` for any other, as ``pairs.csv`` names only images inside its folder."""
    for node_name, name, _ in outside_files(before, after, params, folders)[:1]:
        raise ConfigError(
            f"{where}: {node_name}.{name}: {params[node_name][name]!r} is outside the shoot"
            f" folder {folders[0]}: an overrides file names shipped textures or files inside the"
            " shoot or its own folder"
        )


def write_overrides(overrides: PairOverrides, pair_name: str) -> None:
    """Write ``overrides`` to their file, whole or not at all; no params and no lights remove
    the file."""
    if not overrides.params and not overrides.lights:
        overrides.path.unlink(missing_ok=True)
        return
    document: dict[str, Any] = {}
    if overrides.params:
        document["params"] = overrides.params
    if overrides.lights:
        document["lights"] = edits_document(overrides.lights)
    header = (
        f"# starfx overrides for the pair {pair_name}: read by every run into this folder's OUT\n"
        "# (or given --overrides with this folder).\n"
        "# lights: star on / off / add at a point (image pixels), scale: its luminance times.\n"
    )
    body = yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=100)
    overrides.path.parent.mkdir(parents=True, exist_ok=True)
    write_text(overrides.path, header + body)


LIGHT_EDITS = ("edits", "lights")  # the stage and impl of a pair's light edits node


def is_light_edits(node: Node) -> bool:
    """Whether ``node`` applies a pair's light edits (``with_light_edits``)."""
    return (node.stage, node.impl) == LIGHT_EDITS


def edits_node_name(node: str) -> str:
    """The name of the node holding the light edits of ``node``'s records."""
    return f"{node}+edits"


def with_light_edits(pipeline: Pipeline, lights: tuple[LightEdit, ...]) -> Pipeline:
    """``pipeline`` with, after each node whose records are the photo's lights (its
    implementation's ``editable_lights``), a node applying ``lights`` to them; the nodes that
    read that node read the edits node instead. As it is without ``lights``."""
    if not lights:
        return pipeline
    nodes: dict[str, Any] = {}
    renamed: dict[str, str] = {}
    for name, node in pipeline.nodes.items():
        inputs = {slot: renamed.get(source, source) for slot, source in node.inputs.items()}
        nodes[name] = dataclasses.replace(node, inputs=inputs)
        if node.implementation.editable_lights:
            edits = edits_node_name(name)
            fields = {
                "stage": LIGHT_EDITS[0],
                "impl": LIGHT_EDITS[1],
                "inputs": {"highlights": name},
                "params": {"lights": edits_document(lights)},
            }
            nodes[edits] = build_node(edits, fields, "light edits", pipeline.path.parent)
            renamed[name] = edits
    return dataclasses.replace(pipeline, nodes=nodes)


@implementation(
    *LIGHT_EDITS,
    outputs={"records": "table", "rejected": "table", "warnings": "table"},
    highlight_records=True,
)
def light_edits(
    highlights: Mapping[str, Any],
    *,
    lights: list = param([], "the light edits, each {x, y, star, scale, radius_px}"),
) -> dict[str, Any]:
    """A highlights node's lights with a pair's edits (its overrides file's ``lights:``)
    applied, and a warning for each edit that named no light."""
    edited, unmatched = edited_highlights(highlights, tuple(LightEdit(**one) for one in lights))
    return {"records": edited["records"], "rejected": edited["rejected"], "warnings": unmatched}


def edits_document(lights: tuple[LightEdit, ...]) -> list[dict[str, Any]]:
    """The light edits as their key and manifest hold them."""
    return [light.as_yaml() for light in lights]


def edited_highlights(
    highlights: Mapping[str, Any], lights: tuple[LightEdit, ...]
) -> tuple[Mapping[str, Any], list[str]]:
    """A highlights node's outputs with the hand edits applied, and a line for each edit that
    named no light.

    An edit names the light whose centre lies within its radius plus ``MATCH_MARGIN_PX`` of
    the point, the nearest when several do. ``star: on`` moves a rejected region into the
    records (marked ``by_hand: on``) or, on a kept one, overrules a later stage's rejection;
    ``off`` marks a kept one ``by_hand: off``; ``scale`` sets its ``hand_scale``; ``add`` makes
    a record of a light of ``radius_px`` at the point (``by_hand: added``). Luminance stages
    honour the marks (``starfx.stages.luminance.hand_luminance``)."""
    records = [dict(record) for record in highlights["records"]]
    rejected = [dict(record) for record in highlights.get("rejected", [])]
    unmatched = []
    for light in lights:
        if light.star == "add":
            records.append(_added_record(light))
            continue
        kept = _nearest(records, light)
        if kept is None and light.star == "on":
            found = _nearest(rejected, light)
            if found is not None:
                moved = rejected.pop(found)
                moved.pop("reason", None)
                moved.setdefault("radius_px", _bbox_radius(moved["bbox"]))
                records.append({**moved, "by_hand": "on"})
                continue
        if kept is None:
            unmatched.append(f"override at ({light.x:g}, {light.y:g}): no light there")
            continue
        if light.star is not None:
            records[kept]["by_hand"] = light.star
        if light.scale != 1.0:
            records[kept]["hand_scale"] = light.scale
    return ChainMap({"records": records, "rejected": rejected}, highlights), unmatched


def _nearest(records: list[dict[str, Any]], light: LightEdit) -> int | None:
    best, best_distance = None, math.inf
    for index, record in enumerate(records):
        radius = record.get("radius_px") or _bbox_radius(record["bbox"])
        distance = math.hypot(record["x"] - light.x, record["y"] - light.y)
        if distance <= radius + MATCH_MARGIN_PX and distance < best_distance:
            best, best_distance = index, distance
    return best


def _bbox_radius(bbox: list[int]) -> float:
    return max(1.0, math.hypot(bbox[2] - 1, bbox[3] - 1) / 2)


def _added_record(light: LightEdit) -> dict[str, Any]:
    """A highlight record for a light added by hand: a disc of ``radius_px`` at the point."""
    radius = light.radius_px
    side = max(1, round(2 * radius))
    left, top = round(light.x - radius), round(light.y - radius)
    return {
        "x": light.x,
        "y": light.y,
        "radius_px": radius,
        "area_px": round(math.pi * radius * radius),
        "bbox": [left, top, side, side],
        "elongation": 1.0,
        "orientation_deg": 0.0,
        "by_hand": "added",
    }
