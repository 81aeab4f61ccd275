"""What the tune page shows of a pair: its look recomputed from the cache for a set of params
and light edits, at preview size.

The stereo nodes come from the cache (a pair is run once through the engine when first
opened); the look nodes (``registry.LOOK_STAGES``) are taken from memory, from the cache or
computed, by their keys, so a change recomputes only the nodes it reaches. The final image is
rendered on the base photo shrunk to the preview's size, its lights scaled with it.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from starfx.engine.graph import registry
from starfx.engine.graph.nodes import Node
from starfx.engine.graph.overrides import (
    LIGHT_EDITS,
    LightEdit,
    PairOverrides,
    edits_node_name,
    is_light_edits,
    outside_files,
    overrides_path,
    read_overrides,
    with_light_edits,
)
from starfx.engine.graph.pipeline import Pipeline, params_that_apply, with_params
from starfx.engine.imaging.userfiles import read_user_bytes
from starfx.engine.run.execution import (
    LazyOutputs,
    compute_node,
    decoded_file_values,
    merged_highlight_rows,
)
from starfx.engine.run.planning import PairFiles, final_image_node, node_keys
from starfx.engine.run.runner import RunOptions, run_shoot
from starfx.engine.run.sources import PairSources
from starfx.engine.run.walk import walk
from starfx.engine.shoot.names import OVERRIDES_FOLDER
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.artifacts import to_json
from starfx.engine.store.atomic import write_with
from starfx.engine.store.cache import Cache
from starfx.errors import StarfxError
from starfx.pixels import to_preview

COMPUTED_HERE = (*registry.LOOK_STAGES, LIGHT_EDITS[0])  # what a preview computes when not cached
PREVIEW_SIDE_PX = 1600  # the preview's long side
# The preview's stars are drawn at twice its size, then shrunk as the result would be: drawn at
# its size, a thin ray's sub-pixel blur differs from the result's shrunk (MAD 2.2 levels on the
# stars of a 6000 x 4000 pair, 0.8 drawn at twice the size).
RENDER_OVERSAMPLE = 2.0
MAX_TEXTURE_BYTES = 1 << 30  # a texture file Save copies beside the overrides
_MEMO_ENTRIES = 32  # node outputs kept in memory, the least recently used dropped first


@dataclass(frozen=True)
class OpenedPair:
    pair: Pair
    sources: dict[str, str]  # "base", "match" -> their keys
    base: np.ndarray  # upright full-size pixels, as the engine decodes them
    preview_base: np.ndarray  # the same, shrunk to the preview's size
    scale: float  # preview px per image px
    render_base: np.ndarray  # the same, shrunk to where the preview's stars are drawn
    render_scale: float  # its px per image px: RENDER_OVERSAMPLE x scale, at most 1


@dataclass(frozen=True)
class Preview:
    jpeg: bytes
    width: int
    height: int
    scale: float
    lights: list[dict[str, Any]]  # every highlight's merged record, by-hand marks included
    rejected: list[dict[str, Any]]  # the regions the highlights node rejected, with why
    computed: list[str]  # the nodes computed for it (not from memory or the cache)
    seconds: float
    warnings: list[str]


class TuneSession:
    """The pairs of a shoot, the pipeline they start from, and the look nodes' outputs."""

    def __init__(
        self,
        pairs: list[Pair],
        pipeline: Pipeline,
        cache: Cache,
        out_dir: Path,
        preview_side: int = PREVIEW_SIDE_PX,
        overrides_dir: Path | None = None,
    ) -> None:
        """``overrides_dir``: where Save writes each pair's overrides file and the runs read
        them (None: ``OUT/starfx-overrides``)."""
        self.pairs = {pair.name: pair for pair in pairs}
        self.pipeline = pipeline
        self.cache = cache
        self.out_dir = out_dir
        self.overrides_dir = overrides_dir or out_dir / OVERRIDES_FOLDER
        self.preview_side = preview_side
        self._opened: dict[str, OpenedPair] = {}
        self._memo: OrderedDict[Any, Mapping[str, Any]] = OrderedDict()
        self._lock = threading.Lock()  # one preview at a time: they share the memo and cores

    def look_nodes(self, lone: bool = False) -> list[Node]:
        """The nodes after depth, of the pipeline's lone shot variant for a ``lone`` shot."""
        pipeline = self.pipeline.for_lone_shot() if lone else self.pipeline
        return [node for node in pipeline.nodes.values() if node.stage in registry.LOOK_STAGES]

    def overrides_file(self, name: str) -> Path:
        return overrides_path(self.overrides_dir, self.pair(name))

    def keep_outside_files(
        self, name: str, params: Mapping[str, Mapping[str, Any]]
    ) -> dict[str, dict[str, Any]]:
        """``params`` as a run of the pair's saved overrides file takes them (a ConfigError for
        one the pipeline refuses): each texture outside the pair's folder and the overrides
        folder copied into ``OVERRIDES/textures/`` (named by its bytes' hash) and named there."""
        pair = self.pair(name)
        pipeline = self.pipeline.for_lone_shot() if pair.lone else self.pipeline
        applying, _ = params_that_apply(pipeline, params, "the tune page")
        tuned = with_params(pipeline, applying, "the tune page")
        kept = {node: dict(values) for node, values in params.items()}
        folders = (pair.base.parent, self.overrides_dir)
        for node, param, path in outside_files(pipeline, tuned, applying, folders):
            data = read_user_bytes(path, "texture", MAX_TEXTURE_BYTES)
            digest = hashlib.sha256(data).hexdigest()[:12]
            copy = self.overrides_dir / "textures" / f"{digest}-{path.name}"
            if not copy.is_file():
                copy.parent.mkdir(parents=True, exist_ok=True)
                write_with(copy, lambda temporary, data=data: temporary.write_bytes(data))
            kept[node][param] = str(copy)
        return kept

    def saved(self, name: str) -> PairOverrides | None:
        """The pair's overrides file as it is now (a ConfigError when malformed)."""
        return read_overrides(self.overrides_file(name))

    def pair(self, name: str) -> Pair:
        if name not in self.pairs:
            raise KeyError(name)
        return self.pairs[name]

    def preview(
        self, name: str, params: Mapping[str, Mapping[str, Any]], lights: tuple[LightEdit, ...]
    ) -> Preview:
        """The pair's result at preview size with ``params`` (node -> param -> value, over the
        pipeline's, or for a lone shot its lone shot variant's) and ``lights``; a ConfigError
        for a param the pipeline refuses."""
        started = time.perf_counter()
        with self._lock:
            pipeline = self.pipeline
            if self.pair(name).lone:  # as a run renders it; a control of another impl left out
                pipeline = pipeline.for_lone_shot()
                params, _ = params_that_apply(pipeline, params, "the tune page")
            pipeline = with_light_edits(with_params(pipeline, params, "the tune page"), lights)
            try:
                opened, outputs, computed, warnings = self._look(name, pipeline)
            except _EntryGone:  # the cache was cleared under the page: run the pair again
                self._opened.pop(name, None)
                opened, outputs, computed, warnings = self._look(name, pipeline)
            image = shrunk_to(outputs[final_image_node(pipeline)]["image"], opened.preview_base)
        return Preview(
            jpeg=_jpeg(image, name),
            width=image.shape[1],
            height=image.shape[0],
            scale=opened.scale,
            lights=_merged_lights(pipeline, outputs),
            rejected=_rejected_regions(pipeline, outputs),
            computed=computed,
            seconds=time.perf_counter() - started,
            warnings=warnings,
        )

    def before(self, name: str) -> bytes:
        """The pair's photo without stars, as a JPEG of the preview's size (the page's Before)."""
        with self._lock:
            opened = self._open(name)
        return _jpeg(to_preview(opened.preview_base, self.preview_side), name)

    def _look(self, name: str, pipeline: Pipeline) -> tuple[OpenedPair, dict, list[str], list[str]]:
        """Every node's outputs for the preview (those ``walk`` names computed, the others from
        memory or the cache), the nodes computed and the light edits that named no light."""
        opened = self._open(name)
        keys = node_keys(pipeline, opened.sources)
        final = final_image_node(pipeline)
        memo_keys = {node: keys[node] for node in pipeline.nodes}
        memo_keys[final] = ("preview", opened.pair.name, keys[final])  # at the preview's size
        found = {node: self._held(key, node == final) for node, key in memo_keys.items()}
        verdicts = walk(pipeline, lambda node: found[node] is not None)
        computed: list[str] = []
        outputs: dict[str, Mapping[str, Any]] = {}
        warnings: list[str] = []
        for node in pipeline.nodes.values():
            if not verdicts[node.name].compute:
                outputs[node.name] = found[node.name]
                self._remember(memo_keys[node.name], found[node.name])
            elif node.stage not in COMPUTED_HERE:
                raise _EntryGone(node.name)
            else:
                inputs = {
                    slot: opened.base if source == "base" else outputs.get(source)
                    for slot, source in node.inputs.items()
                    if source != "match"
                }
                if node.name == final:
                    inputs = _at_preview_size(pipeline, node, inputs, opened)
                outputs[node.name] = compute_node(node, inputs, self._file_values(node))
                computed.append(node.name)
                self._remember(memo_keys[node.name], outputs[node.name])
            if is_light_edits(node):
                warnings += outputs[node.name]["warnings"]
        return opened, outputs, computed, warnings

    def _held(self, key: Any, memo_only: bool) -> Mapping[str, Any] | None:
        """The outputs kept for ``key``: in memory, else (unless ``memo_only``) in the cache."""
        if key in self._memo:
            return self._memo[key]
        entry = None if memo_only else self.cache.get(key)
        return None if entry is None else LazyOutputs(entry)

    def _open(self, name: str) -> OpenedPair:
        """The pair run once through the engine (the cache then holds its stereo nodes), and
        its base photo decoded."""
        if name in self._opened:
            return self._opened[name]
        pair = self.pair(name)
        run = run_shoot(
            [pair],
            self.pipeline,
            self.cache,
            self.out_dir,
            RunOptions(jobs=1, overrides_dir=self.overrides_dir),
        )
        manifest, plan = run.manifests[0], run.plans[0]
        if manifest["status"] != "ok":
            raise StarfxError(f"{name}: {manifest['error']}")
        sources = PairSources(
            pair, PairFiles(), self.cache, plan.keys, plan.stamps, plan.pipeline.decode
        )
        base = sources.pixels("base")
        scale = min(1.0, self.preview_side / max(base.shape[:2]))
        size = (max(1, round(base.shape[1] * scale)), max(1, round(base.shape[0] * scale)))
        shrunk = base if scale == 1.0 else cv2.resize(base, size, interpolation=cv2.INTER_AREA)
        render_scale = min(1.0, RENDER_OVERSAMPLE * scale)
        render_size = tuple(max(1, round(side * render_scale)) for side in base.shape[1::-1])
        render_base = (
            base
            if render_scale == 1.0
            else cv2.resize(base, render_size, interpolation=cv2.INTER_AREA)
        )
        keys = {side: plan.keys[side] for side in registry.PAIR_SOURCES}
        self._opened[name] = OpenedPair(pair, keys, base, shrunk, scale, render_base, render_scale)
        return self._opened[name]

    def _file_values(self, node: Node) -> dict[str, Any]:
        memo_key = ("files", tuple(repr(node.params[param]) for param in node.files))
        if memo_key not in self._memo:
            self._remember(memo_key, decoded_file_values(node))
        return dict(self._memo[memo_key])

    def _remember(self, key: Any, outputs: Mapping[str, Any]) -> None:
        self._memo[key] = outputs
        self._memo.move_to_end(key)
        while len(self._memo) > _MEMO_ENTRIES:
            self._memo.popitem(last=False)


# 4:4:4 at 95: chroma subsampling smears a red star's thin rays (the preview is the export)
_JPEG_QUALITY = [
    cv2.IMWRITE_JPEG_QUALITY,
    95,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
]


class _EntryGone(Exception):
    """A stereo node's cache entry went missing after its pair was opened."""


def _at_preview_size(
    pipeline: Pipeline, node: Node, inputs: dict[str, Any], opened: OpenedPair
) -> dict[str, Any]:
    """The final node's inputs for the preview: the shrunk base, its highlights scaled."""
    shrunk = dict(inputs)
    if "base" in node.inputs:
        shrunk["base"] = opened.render_base
    for slot, source in node.inputs.items():
        if source in pipeline.nodes and _holds_lights(pipeline.nodes[source]):
            shrunk[slot] = scaled_highlights(inputs[slot], opened.render_scale)
    return shrunk


def shrunk_to(image: np.ndarray, like: np.ndarray) -> np.ndarray:
    """The image as an 8-bit picture of ``like``'s size, shrunk as ``to_preview`` shrinks."""
    picture = to_preview(image, max(image.shape[:2]))
    if picture.shape[:2] == like.shape[:2]:
        return picture
    return cv2.resize(picture, like.shape[1::-1], interpolation=cv2.INTER_AREA)


def scaled_highlights(highlights: Mapping[str, Any], scale: float) -> Mapping[str, Any]:
    """Highlight records with their positions and sizes in the preview's pixels: a point at the
    place that shrinking the image (``cv2.resize``, pixel centres at +0.5) moves it to."""
    if scale == 1.0:
        return highlights
    records = []
    for record in highlights["records"]:
        scaled = dict(record)
        scaled["x"] = (record["x"] + 0.5) * scale - 0.5
        scaled["y"] = (record["y"] + 0.5) * scale - 0.5
        scaled["radius_px"] = record["radius_px"] * scale
        scaled["bbox"] = [round(value * scale) for value in record["bbox"]]
        records.append(scaled)
    return {"records": records}


def _holds_lights(node: Node) -> bool:
    """Whether the node's records are the photo's lights: a highlights node's, or their edits."""
    return node.implementation.editable_lights or is_light_edits(node)


def _merged_lights(
    pipeline: Pipeline, outputs: dict[str, Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """Each highlight's merged record, as a manifest's highlights."""
    return to_json(merged_highlight_rows(pipeline, lambda name: outputs[name].get("records")))


def _rejected_regions(
    pipeline: Pipeline, outputs: dict[str, Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """The regions the highlights nodes rejected (after the light edits, where a pair has
    them), with why: the ``_MAX_REJECTED`` largest."""
    regions = []
    for name, node in pipeline.nodes.items():
        latest = edits_node_name(name) not in pipeline.nodes
        if _holds_lights(node) and latest and "rejected" in outputs[name]:
            regions += outputs[name]["rejected"]
    regions.sort(key=lambda region: -region.get("area_px", 1))
    fields = ("x", "y", "bbox", "reason", "area_px")
    return to_json([{k: r[k] for k in fields if k in r} for r in regions[:_MAX_REJECTED]])


_MAX_REJECTED = 300  # a noisy photo has thousands of rejected specks; the page shows these


def _jpeg(image: np.ndarray, name: str) -> bytes:
    """An RGB preview as the JPEG the page shows."""
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), _JPEG_QUALITY)
    if not ok:
        raise StarfxError(f"{name}: the preview could not be encoded")
    return jpeg.tobytes()
