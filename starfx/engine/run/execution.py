"""One pair through the pipeline: each node from the cache or computed, its outputs stored,
the result file and the manifest written. Also the in-memory path for evaluations."""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import OpenImageIO as oiio

from starfx.engine.graph import registry
from starfx.engine.graph.nodes import Node
from starfx.engine.graph.overrides import is_light_edits
from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.imaging import raw
from starfx.engine.imaging.imagefile import check_megapixels
from starfx.engine.imaging.imageio import read_image
from starfx.engine.imaging.userfiles import read_user_bytes
from starfx.engine.run.planning import (
    PairFiles,
    PairPlan,
    final_image_node,
    node_identity,
    result_node,
)
from starfx.engine.run.results import result_file, write_result
from starfx.engine.run.sources import PairSources
from starfx.engine.run.walk import RESULT_REBUILT, to_compute, walk
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.artifacts import as_stored, to_json
from starfx.engine.store.atomic import write_json
from starfx.engine.store.cache import Cache
from starfx.engine.store.entries import DamagedEntry, Entry
from starfx.engine.store.filekeys import file_stamp, written_file_key
from starfx.errors import InputError, OutputError, StarfxError


def openimageio_threads(cores: int) -> int:
    """OpenImageIO's ``threads`` for a budget of ``cores``: a worker of its pool per core (the
    pool has one worker fewer than ``threads``, the calling thread waiting beside them), and
    two at least. Only with two workers does it deflate a zip TIFF's strips itself, at the
    level ``write_image`` asks for; below, libtiff deflates them at its own level 6. On one
    core the two take turns: a 2400 x 1600 zip TIFF result took 0.62 s to write (16-bit:
    1.97 s) through libtiff, 0.17 s (0.25 s) at level 1 this way."""
    return max(cores, 2) + 1


def execute_pair(
    plan: PairPlan,
    cache_root: Path,
    out_dir: Path,
    cores: int,
    files: PairFiles,
    photos: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Compute the pair's missing nodes (of its plan's pipeline, the pair's overrides in it),
    write its final image and manifest; never raises.

    ``cores`` is how many threads OpenCV, OpenImageIO and the engine's own pools may use (0:
    as they are). ``photos``, when given, gets the upright pixels this run held of the photo
    (``before``) and of the result it rendered (``after``): a contact sheet need not decode
    them again."""
    if cores:
        cv2.setNumThreads(cores)
        oiio.attribute("threads", openimageio_threads(cores))
    pair, pipeline = plan.pair, plan.pipeline
    started = time.perf_counter()
    previous = previous_manifest(out_dir, pair)
    manifest: dict[str, Any] = {
        "pair": pair.name,
        "status": "ok",
        "error": None,
        "base": str(pair.base.resolve()),
        "match": None if pair.lone else str(pair.match.resolve()),
        "lone": pair.lone,  # a lone shot: no match image, no depth
        "paired_by": pair.reason,
        "pipeline": str(pipeline.path),
        "cache": str(cache_root),
        "overrides": plan.overrides.record() if plan.overrides else None,
        "nodes": {},
        "highlights": [],
        "warnings": [],
        # What the last run of this pair into OUT used, so a reader can tell what changed.
        "previous": {
            "pipeline": previous.get("pipeline"),
            "nodes": {
                name: {field: record.get(field) for field in _REMEMBERED_FIELDS}
                for name, record in previous.get("nodes", {}).items()
            },
        },
    }
    cache = Cache(cache_root)
    repairs: list[str] = []
    try:
        if plan.error is not None:
            raise InputError(plan.error)
        sources = PairSources(pair, files, cache, plan.keys, plan.stamps, pipeline.decode)
        manifest["decode"] = {
            side: raw.decode_record(path, pipeline.decode)
            for side, path in (("base", pair.base), ("match", pair.match))
            if raw.is_raw(path) and not (pair.lone and side == "match")
        }
        sources.prefetch(
            {
                source
                for name, node in pipeline.nodes.items()
                if not plan.cached[name]
                for source in node.inputs.values()
                if source in registry.PAIR_SOURCES
            }
        )
        for attempt in range(_REPAIR_ATTEMPTS + 1):
            try:
                final = final_image_node(pipeline)
                result = result_file(out_dir, pair, files, plan.keys[final], previous, cache_root)
                run = _run_nodes(plan, cache, sources, manifest["nodes"], result.current)
                entries, computed = run.entries, run.computed
                manifest["highlights"] = _highlight_records(pipeline, entries)
                manifest["warnings"] = (
                    ([pair.lone_warning] if pair.lone else [])
                    + sources.warnings()
                    + repairs
                    + list(plan.left_out)
                    + [
                        f"{name}: {warning}"
                        for name, entry in entries.items()
                        if "warnings" in entry.record["artifacts"]
                        for warning in entry.load("warnings")
                    ]
                )
                if result.current:  # the file's key is the one the previous run wrote
                    result_key = previous["output"]["sha256"]
                else:
                    image = computed.get(final, {}).get("image")
                    write_result(result.path, entries[final], image, sources, result.quality)
                    result_key = written_file_key(cache_root, result.path)
                    if photos is not None and image is not None:
                        photos["after"] = image
                if photos is not None and (before := sources.decoded_base()) is not None:
                    photos["before"] = before
                manifest["output"] = {
                    "path": str(result.path),
                    "key": plan.keys[final],
                    "sha256": result_key,
                    "quality": result.quality,  # a JPEG result's; None for the lossless formats
                }
                break
            except DamagedEntry as damaged:
                if attempt == _REPAIR_ATTEMPTS:
                    raise
                cache.discard(damaged.key)
                repairs.append(f"{damaged}: discarded and recomputed")
    except StarfxError as error:
        manifest.update(status="failed", error=str(error))
    except Exception as error:  # a bug must not stop the other pairs; keep what explains it
        manifest.update(status="failed", error=f"{type(error).__name__}: {error}".splitlines()[0])
        manifest["traceback"] = traceback.format_exc()
    manifest["seconds"] = round(time.perf_counter() - started, 4)
    try:
        _write_json(out_dir / f"{pair.name}.json", manifest)
    except OutputError as error:  # the run summary still says what happened
        manifest.update(status="failed", error=str(error))
    return manifest


def finished_already(plan: PairPlan, out_dir: Path, files: PairFiles, cache_root: Path) -> bool:
    """Whether the pair leaves ``execute_pair`` nothing to compute: every node cached and its
    result file the one the previous run into ``out_dir`` wrote (else the final node, whose
    image the cache does not keep, is rendered again), or it fails before any work."""
    if not plan.complete:
        return False
    if plan.error is not None:
        return True
    key = plan.keys[final_image_node(plan.pipeline)]
    previous = previous_manifest(out_dir, plan.pair)
    return result_file(out_dir, plan.pair, files, key, previous, cache_root).current


_REMEMBERED_FIELDS = ("impl", "key", "params", "inputs", "code", "libraries")

_REPAIR_ATTEMPTS = 3  # damaged cache entries replaced in one pair before it counts as failed


def previous_manifest(out_dir: Path, pair: Pair) -> dict[str, Any]:
    """The manifest the last run of the pair into ``out_dir`` left, or {}."""
    try:
        previous = json.loads(read_user_bytes(out_dir / f"{pair.name}.json", "manifest"))
    except (OSError, ValueError, RecursionError, StarfxError):
        return {}  # none, or not one starfx wrote: nothing to compare with
    if not isinstance(previous, dict):
        return {}
    nodes = previous.get("nodes")
    if not isinstance(nodes, dict) or not all(isinstance(r, dict) for r in nodes.values()):
        previous["nodes"] = {}  # an edited or foreign file: nothing to compare with
    if not isinstance(previous.get("output"), dict):
        previous.pop("output", None)
    return previous


@dataclass
class _NodesRun:
    entries: dict[str, Entry]  # node -> its cache entry
    computed: dict[str, dict[str, Any]]  # node -> its outputs, for the nodes computed


def _run_nodes(
    plan: PairPlan,
    cache: Cache,
    sources: PairSources,
    node_records: dict[str, Any],
    result_current: bool,
) -> _NodesRun:
    """Every node's cache entry, computing those ``walk`` names; and the outputs of those,
    still in memory. The node whose image only the result file keeps (``result_node``) is
    computed again when that file is not ``result_current``."""
    pipeline = plan.pipeline
    run = _NodesRun({}, {})
    in_memory = run.computed
    rebuilt = None if result_current else result_node(pipeline)
    found = {name: cache.get(plan.keys[name]) for name in pipeline.nodes}
    verdicts = walk(pipeline, lambda name: found[name] is not None, rebuild=[rebuilt])
    for name, node in pipeline.nodes.items():
        started = time.perf_counter()
        key = plan.keys[name]
        entry = found[name]
        rebuilding = False
        if verdicts[name].compute:
            with cache.lock(key):
                entry = cache.get(key)  # another process may have made it while we waited
                rebuilding = entry is not None and name == rebuilt
                if entry is None or rebuilding:
                    inputs = {}
                    for slot, source in node.inputs.items():
                        if source in registry.PAIR_SOURCES:
                            inputs[slot] = sources.pixels(source)
                        elif source in in_memory:
                            inputs[slot] = in_memory[source]
                        else:
                            inputs[slot] = LazyOutputs(run.entries[source])
                    file_values = _file_values(node, plan, cache, sources.files.max_megapixels)
                    fresh = compute_node(node, inputs, file_values)
                    outputs = as_stored(fresh, node.implementation.outputs)  # as cached
                    if entry is None:
                        made = {"pair": plan.pair.name, "seconds": time.perf_counter() - started}
                        kinds = stored_outputs(pipeline, node, plan.pair.lone)
                        entry = _store(cache, key, node, outputs, kinds, made)
                    in_memory[name] = outputs
        cached = name not in in_memory
        run.entries[name] = entry
        node_records[name] = {
            **node_identity(node, plan.keys),
            "cached": cached,
            "seconds": round(time.perf_counter() - started, 4),
            "artifacts": entry.artifact_paths,
        }
        if rebuilding:
            node_records[name]["rebuilt"] = RESULT_REBUILT
    return run


def stored_outputs(pipeline: Pipeline, node: Node, lone: bool) -> dict[str, str]:
    """The outputs of ``node`` its cache entry holds: all, but the result's image (the result
    file is that image) and a ``lone`` shot's previews of the depth stages (the photo matched
    with itself, maps of unknown depth: no report shows them)."""
    outputs = dict(node.implementation.outputs)
    if node.name == result_node(pipeline):
        del outputs["image"]
    if lone and node.stage in registry.DEPTH_STAGES:
        outputs = {name: kind for name, kind in outputs.items() if kind != "preview"}
    return outputs


def _store(
    cache: Cache, key: str, node: Node, outputs: dict, kinds: dict[str, str], made: dict
) -> Entry:
    """Store the ``kinds`` of a node's outputs under ``key``; the entry's record also says
    what made it: ``made``'s pair (the first to need it) and compute seconds."""
    meta = {
        "node": node.name,
        "impl": node.implementation.ident,
        "params": node.params,
        "pair": made["pair"],
        "compute_seconds": made["seconds"],
    }
    return cache.put(key, outputs, kinds, meta)


def _file_values(
    node: Node, plan: PairPlan, cache: Cache, max_megapixels: float | None
) -> dict[str, Any]:
    """Pixels for each file param: the file decoded (refused over ``max_megapixels``, as the
    pair's images are), or the generator node's cached image."""
    values = {}
    for param, target in node.files.items():
        if isinstance(target, Path):
            values[param] = file_pixels(target, max_megapixels)
            _check_unchanged(target, plan.file_stamps.get(str(target)))
            continue
        entry = cache.get(plan.keys[target.name])
        if entry is None:
            side = target.params.get("size")
            if isinstance(side, int):  # a texture generated this size: limited as a file is
                check_megapixels(Path(f"{node.name}.{param}"), side, side, max_megapixels)
            started = time.perf_counter()
            outputs = compute_node(target, {}, {})
            made = {"pair": plan.pair.name, "seconds": time.perf_counter() - started}
            kinds = dict(target.implementation.outputs)
            _store(cache, plan.keys[target.name], target, outputs, kinds, made)
            values[param] = outputs["image"]
        else:
            values[param] = entry.load("image")
    return values


def _check_unchanged(path: Path, planned: tuple[int, ...] | None) -> None:
    """An InputError when a file param is no longer the file hashed for the node's key: what
    was computed from it would be kept under the other file's key."""
    try:
        changed = planned is not None and file_stamp(path) != planned
    except OSError:
        changed = True
    if changed:
        raise InputError(
            f"{path}: the file changed while the run read it; nothing of it was kept, run again"
        )


def file_pixels(path: Path, max_megapixels: float | None = None) -> np.ndarray:
    """A file param's pixels (a texture); one holding NaN or infinite values is an InputError
    naming it: a star drawn from it would be a black square."""
    pixels = read_image(path, max_megapixels).pixels
    if np.issubdtype(pixels.dtype, np.floating):
        bad = int(np.count_nonzero(~np.isfinite(pixels)))
        if bad:
            raise InputError(f"{path}: {bad} values are NaN or infinite: not usable as a texture")
    return pixels


class LazyOutputs(dict):
    """A cached node's outputs, each read from its entry the first time a consumer asks."""

    def __init__(self, entry: Entry):
        super().__init__()
        self._entry = entry

    def __missing__(self, name: str) -> Any:
        value = self._entry.load(name)
        self[name] = value
        return value

    def __contains__(self, name: object) -> bool:
        return name in self._entry.record["artifacts"]

    def get(self, name: str, default: Any = None) -> Any:
        """An output, read as ``[name]`` reads it (dict's own get would not read it)."""
        if name not in self:
            return default
        return self[name]


def _highlight_records(pipeline: Pipeline, entries: dict[str, Entry]) -> list[dict[str, Any]]:
    """The manifest's highlights, from the cache entries."""
    return merged_highlight_rows(pipeline, lambda name: LazyOutputs(entries[name]).get("records"))


def merged_highlight_rows(
    pipeline: Pipeline, rows_of: Callable[[str], list[dict[str, Any]] | None]
) -> list[dict[str, Any]]:
    """Each highlight's rows of every node with highlight records (``rows_of`` a node's
    records, None when it has none), merged in graph order; a light edits node's rows stand
    for the lights' rows so far (it adds and moves lights)."""
    merged: list[dict[str, Any]] = []
    for name, node in pipeline.nodes.items():
        rows = rows_of(name) if node.implementation.highlight_records else None
        if rows is None:
            continue
        if not merged or is_light_edits(node):
            merged = [dict(row) for row in rows]
            continue
        for target, row in zip(merged, rows, strict=True):
            target.update(row)
    return merged


def _write_json(path: Path, document: dict[str, Any]) -> None:
    write_json(path, to_json(document))


def compute_node(node: Node, inputs: dict[str, Any], file_values: dict[str, Any]) -> dict:
    """Call the node's implementation; its outputs, checked against what it declares."""
    implementation = node.implementation
    outputs = implementation.function(**inputs, **{**node.params, **file_values})
    missing = set(implementation.outputs) - set(outputs)
    if missing:
        raise RuntimeError(f"{implementation.ident} did not return {sorted(missing)}")
    return outputs


def run_in_memory(
    pipeline: Pipeline,
    base: Any,
    match: Any,
    names: Iterable[str] | None = None,
    as_run: bool = False,
) -> dict[str, dict[str, Any]]:
    """The pipeline's nodes (all, or ``names`` and what they need) on two RGB arrays, no cache.

    For evaluations and notebooks: stage algorithms on arrays, the outputs kept in memory, the
    maps in float32; ``as_run``: at the precision a run's nodes see them (``as_stored``), so the
    outputs are a run's.
    """
    images = {"base": base, "match": match}
    outputs: dict[str, dict[str, Any]] = {}
    for name in to_compute(walk(pipeline, lambda name: False, names)):
        node = pipeline.nodes[name]
        inputs = {
            slot: images.get(source, outputs.get(source)) for slot, source in node.inputs.items()
        }
        outputs[name] = compute_node(node, inputs, decoded_file_values(node))
        if as_run:
            outputs[name] = as_stored(outputs[name], node.implementation.outputs)
    return outputs


def decoded_file_values(node: Node) -> dict[str, Any]:
    """The pixels of the node's file params, without the cache: each file decoded, or its
    generator node's image."""
    return {
        param: file_pixels(target)
        if isinstance(target, Path)
        else compute_node(target, {}, {})["image"]
        for param, target in node.files.items()
    }
