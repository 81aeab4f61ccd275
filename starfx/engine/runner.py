"""Running a pipeline over pairs: plan keys in the parent, compute misses in joblib workers.

For each pair the parent hashes the two images and derives every node's key; a pair whose nodes
are all cached is finished in the parent (no worker is started for it), the others go to joblib.
A node's outputs reach its consumers in memory when computed in the same run, else from the cache.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import OpenImageIO as oiio
from joblib import Parallel, delayed, parallel_config
from tqdm import tqdm

from starfx.engine import registry
from starfx.engine.artifacts import to_json
from starfx.engine.atomic import remove_orphans, write_json
from starfx.engine.cache import Cache, DamagedEntry, Entry, file_key, node_key
from starfx.engine.imageio import (
    ImageFile,
    from_upright,
    read_image,
    read_metadata,
    upright,
    write_image,
)
from starfx.engine.pairs import Pair
from starfx.engine.pipeline import Node, Pipeline
from starfx.errors import ConfigError, InputError, StarfxError

ALL_CORES = os.cpu_count() or 1  # the default -j
_DECODER = f"OpenImageIO {oiio.__version__}"  # what decoded a cached base image
ENGINE_LIBRARIES = {"OpenImageIO": oiio.__version__}  # reads every pair image and file param

# The stages whose per-highlight records, merged by index, form the manifest's "highlights".


@dataclass(frozen=True)
class PairPlan:
    pair: Pair
    keys: dict[str, str]  # pair image, node or generator node name -> cache key
    cached: dict[str, bool]  # node name -> an entry exists

    @property
    def complete(self) -> bool:
        return all(self.cached.values())


def plan_pair(pair: Pair, pipeline: Pipeline, cache: Cache) -> PairPlan:
    with ThreadPoolExecutor(2) as threads:  # hashing releases the GIL
        base_key, match_key = threads.map(file_key, (pair.base, pair.match))
    keys = {"base": base_key, "match": match_key}
    for node in pipeline.nodes.values():
        _key_node(node, keys)
    cached = {name: cache.get(keys[name]) is not None for name in pipeline.nodes}
    return PairPlan(pair, keys, cached)


def _key_node(node: Node, keys: dict[str, str]) -> str:
    """The node's key, stored in ``keys`` with those of its generator nodes (file params)."""
    implementation = node.implementation
    input_keys = {slot: keys[source] for slot, source in node.inputs.items()}
    for param, target in node.files.items():
        target_key = file_key(target) if isinstance(target, Path) else _key_node(target, keys)
        input_keys[f"file:{param}"] = target_key
    keys[node.name] = node_key(
        implementation.ident,
        implementation.code_version,
        node.params,
        input_keys,
        node_libraries(node),
    )
    return keys[node.name]


def node_libraries(node: Node) -> dict[str, str]:
    """The library versions in a node's key: its code's, and the decoder every input passed."""
    return {**node.implementation.libraries, **ENGINE_LIBRARIES}


def compute_node(node: Node, inputs: dict[str, Any], file_values: dict[str, Any]) -> dict:
    """Call the node's implementation; its outputs, checked against what it declares."""
    implementation = node.implementation
    outputs = implementation.function(**inputs, **{**node.params, **file_values})
    missing = set(implementation.outputs) - set(outputs)
    if missing:
        raise RuntimeError(f"{implementation.ident} did not return {sorted(missing)}")
    return outputs


def run_in_memory(
    pipeline: Pipeline, base: Any, match: Any, names: Iterable[str] | None = None
) -> dict[str, dict[str, Any]]:
    """The pipeline's nodes (all, or ``names`` in graph order) on two RGB arrays, no cache.

    For evaluations and notebooks: stage algorithms on arrays, the outputs kept in memory.
    """
    wanted = set(pipeline.nodes if names is None else names)
    images = {"base": base, "match": match}
    outputs: dict[str, dict[str, Any]] = {}
    for name, node in pipeline.nodes.items():
        if name in wanted:
            inputs = {
                slot: images.get(source, outputs.get(source))
                for slot, source in node.inputs.items()
            }
            outputs[name] = compute_node(node, inputs, decoded_file_values(node))
    return outputs


def decoded_file_values(node: Node) -> dict[str, Any]:
    """The pixels of the node's file params, without the cache: each file decoded, or its
    generator node's image."""
    return {
        param: read_image(target).pixels
        if isinstance(target, Path)
        else compute_node(target, {}, {})["image"]
        for param, target in node.files.items()
    }


def final_image_node(pipeline: Pipeline) -> str:
    """The last node, in graph order, that makes an ``image``: its image is the pair's result."""
    makers = [n for n, node in pipeline.nodes.items() if "image" in node.implementation.outputs]
    if not makers:
        raise ConfigError(f"{pipeline.path}: no node produces an 'image' to write as the result")
    return makers[-1]


def final_image_path(out_dir: Path, pair: Pair) -> Path:
    return out_dir / f"{pair.name}{pair.base.suffix.lower()}"


def run_pairs(
    plans: list[PairPlan],
    pipeline: Pipeline,
    cache: Cache,
    out_dir: Path,
    n_jobs: int,
    progress: bool,
    max_megapixels: float | None = None,
    scheduler: str | None = None,
) -> list[dict[str, Any]]:
    """Run every planned pair; return their manifests in the order of ``plans``.

    Pairs whose nodes are all cached finish here; the others run in joblib workers: local
    (loky) processes, or with ``scheduler`` the workers of that dask.distributed cluster, which
    must see the cache and output folders at the same paths.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    for folder in (out_dir, cache.root / "staging"):
        remove_orphans(folder)
    to_compute = [plan for plan in plans if not plan.complete]
    manifests: dict[str, dict[str, Any]] = {}
    with tqdm(total=len(plans), unit="pair", disable=not progress, desc="starfx") as bar:
        for plan in plans:
            if plan.complete:
                manifests[plan.pair.name] = execute_pair(
                    plan, pipeline, cache.root, out_dir, min(n_jobs, ALL_CORES), max_megapixels
                )
                bar.update()
        for manifest in _computed(
            to_compute, pipeline, cache, out_dir, n_jobs, max_megapixels, scheduler
        ):
            manifests[manifest["pair"]] = manifest
            bar.update()
    return [manifests[plan.pair.name] for plan in plans]


def _computed(
    plans: list[PairPlan],
    pipeline: Pipeline,
    cache: Cache,
    out_dir: Path,
    n_jobs: int,
    max_megapixels: float | None,
    scheduler: str | None,
) -> Iterator[dict[str, Any]]:
    """Manifests of the pairs with work to do, as they finish."""
    if scheduler is not None:
        yield from _on_dask(plans, pipeline, cache, out_dir, max_megapixels, scheduler)
        return
    # -j N is the run's core budget: up to N pairs at once, each worker's threads (OpenCV's,
    # the pair's decoding, the PNG deflate) sharing what the pairs leave.
    workers = max(1, min(n_jobs, len(plans)))
    threads = max(1, min(n_jobs, ALL_CORES) // workers)
    if workers == 1:
        for plan in plans:
            yield execute_pair(plan, pipeline, cache.root, out_dir, threads, max_megapixels)
        return
    yield from Parallel(n_jobs=workers, return_as="generator_unordered")(
        delayed(execute_pair)(p, pipeline, cache.root, out_dir, threads, max_megapixels)
        for p in plans
    )


def _on_dask(
    plans: list[PairPlan],
    pipeline: Pipeline,
    cache: Cache,
    out_dir: Path,
    max_megapixels: float | None,
    scheduler: str,
) -> Iterator[dict[str, Any]]:
    """The pairs on a dask.distributed cluster through joblib's dask backend."""
    try:
        from distributed import Client
    except ImportError as error:
        raise ConfigError('--scheduler needs dask: pip install "starfx[dask]"') from error
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as error:
        raise ConfigError(
            f"--scheduler {scheduler}: cannot reach the scheduler ({error})"
        ) from error
    with client, parallel_config(backend="dask"):
        yield from Parallel(n_jobs=-1, return_as="generator_unordered")(
            delayed(execute_pair)(p, pipeline, cache.root, out_dir, 1, max_megapixels)
            for p in plans
        )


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
    pipeline: Pipeline,
    cache_root: Path,
    out_dir: Path,
    cores: int,
    max_megapixels: float | None,
) -> dict[str, Any]:
    """Compute the pair's missing nodes, write its final image and manifest; never raises.

    ``cores`` is how many threads OpenCV, OpenImageIO and the engine's own pools may use (0:
    as they are)."""
    if cores:
        cv2.setNumThreads(cores)
        oiio.attribute("threads", openimageio_threads(cores))
    pair = plan.pair
    started = time.perf_counter()
    previous = previous_manifest(out_dir, pair)
    manifest: dict[str, Any] = {
        "pair": pair.name,
        "status": "ok",
        "error": None,
        "base": str(pair.base.resolve()),
        "match": str(pair.match.resolve()),
        "pipeline": str(pipeline.path),
        "cache": str(cache_root),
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
        sources = _PairSources(pair, max_megapixels, cache, plan.keys["base"])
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
                entries, computed = _run_nodes(plan, pipeline, cache, sources, manifest["nodes"])
                manifest["highlights"] = _highlight_records(pipeline, entries)
                manifest["warnings"] = repairs + [
                    f"{name}: {warning}"
                    for name, entry in entries.items()
                    if "warnings" in entry.record["artifacts"]
                    for warning in entry.load("warnings")
                ]
                final = final_image_node(pipeline)
                manifest["output"] = _write_output(
                    out_dir,
                    pair,
                    entries[final],
                    computed.get(final, {}).get("image"),
                    sources,
                    previous.get("output"),
                )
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
    _write_json(out_dir / f"{pair.name}.json", manifest)
    return manifest


_REMEMBERED_FIELDS = ("impl", "key", "params", "inputs", "code", "libraries")
_REPAIR_ATTEMPTS = 3  # damaged cache entries replaced in one pair before it counts as failed


def previous_manifest(out_dir: Path, pair: Pair) -> dict[str, Any]:
    """The manifest the last run of the pair into ``out_dir`` left, or {}."""
    try:
        previous = json.loads((out_dir / f"{pair.name}.json").read_text())
    except (OSError, ValueError):
        return {}
    return previous if isinstance(previous, dict) else {}


def _write_output(
    out_dir: Path,
    pair: Pair,
    entry: Entry,
    image: Any,
    sources: _PairSources,
    previous: dict | None,
) -> dict:
    """Write the pair's final image, unless the one there already is this very result.
    ``image`` is the entry's image when this run computed it (None: read from the entry)."""
    path = final_image_path(out_dir, pair)
    if not output_is_current(path, entry.key, previous):
        base = sources.base
        image = entry.load("image") if image is None else image
        stored = from_upright(image, base.orientation)
        write_image(path, stored, base.attributes, base.attribute_types)
    return {"path": str(path), "key": entry.key, "sha256": file_key(path)}


def output_is_current(path: Path, key: str, previous: dict | None) -> bool:
    """Whether the result file at ``path`` is the one the previous run wrote from entry ``key``."""
    try:
        return previous["key"] == key and file_key(path) == previous["sha256"]
    except (OSError, KeyError, TypeError):
        return False


def read_nodes(pipeline: Pipeline) -> set[str]:
    """The nodes whose entries every run of a pair reads, cached or not: the highlight records
    and warnings of the manifest (the final image is read when its file is written)."""
    return {
        name
        for name, node in pipeline.nodes.items()
        if "warnings" in node.implementation.outputs or node.implementation.highlight_records
    }


class _PairSources:
    """The pair's two images, decoded on first use as upright 3-channel RGB.

    The base image's decoded pixels are kept in the cache too (an integer image, as an
    uncompressed TIFF): every image stage and the render read it, and when only they rerun
    (a render or highlight param changed) reading that back is about 10 x faster than decoding
    a PNG or JPEG again. Its metadata is always read from the file. The match image is read
    only by the depth stages, which cost far more than its decoding, so it is not kept.
    """

    def __init__(
        self, pair: Pair, max_megapixels: float | None, cache: Cache, base_key: str
    ) -> None:
        self.pair = pair
        self.max_megapixels = max_megapixels
        self.cache = cache
        self.decoded_base_key = node_key("engine/decode", _DECODER, {}, {"file": base_key})
        self._images: dict[str, ImageFile] = {}

    @property
    def base(self) -> ImageFile:
        return self._read("base")

    def pixels(self, side: str) -> Any:
        return self._read(side).pixels

    def prefetch(self, sides: set[str]) -> None:
        """Decode ``sides`` now, both at once when both are needed and the core budget allows
        (decoding releases the GIL): the first node that needs the pair then finds it ready."""
        if len(sides) < 2 or cv2.getNumThreads() < 2:
            return
        with ThreadPoolExecutor(len(sides)) as threads:
            decoded = list(threads.map(self._decode, sorted(sides)))  # base first: its error
        self._images.update(zip(sorted(sides), decoded, strict=True))
        self._check_sizes()

    def _read(self, side: str) -> ImageFile:
        if side not in self._images:
            self._images[side] = self._decode(side)
            if len(self._images) == 2:
                self._check_sizes()
        return self._images[side]

    def _decode(self, side: str) -> ImageFile:
        path = getattr(self.pair, side)
        image = self._base_file() if side == "base" else read_image(path, self.max_megapixels)
        pixels = upright(as_rgb(image.pixels), image.orientation)
        return ImageFile(pixels, image.attributes, image.attribute_types)

    def _base_file(self) -> ImageFile:
        """The base image as read from its file, its pixels from the cache when they are there
        (and stored there when not)."""
        path, key = self.pair.base, self.decoded_base_key
        entry = self.cache.get(key)
        if entry is not None:
            attributes, attribute_types = read_metadata(path, self.max_megapixels)
            try:
                return ImageFile(entry.load("pixels"), attributes, attribute_types)
            except DamagedEntry:
                self.cache.discard(key)
        image = read_image(path, self.max_megapixels)
        if image.pixels.dtype != np.float32:  # the cache keeps float images as EXR: slow
            meta = {"node": "base (decoded)", "impl": "engine/decode", "file": str(path)}
            self.cache.put(key, {"pixels": image.pixels}, {"pixels": "image"}, meta)
        return image

    def _check_sizes(self) -> None:
        base, match = (self._images[side].pixels.shape[:2] for side in ("base", "match"))
        if base != match:
            raise InputError(
                f"{self.pair.match}: match image is {match[1]}x{match[0]} but base image"
                f" {self.pair.base.name} is {base[1]}x{base[0]}; a pair needs equal sizes"
            )


def as_rgb(pixels: Any) -> Any:
    """Decoded pixels as 3-channel RGB: gray repeated, alpha dropped."""
    channels = pixels.shape[2]
    if channels == 1:
        return pixels.repeat(3, axis=2)
    if channels == 2:  # gray + alpha
        return pixels[:, :, :1].repeat(3, axis=2)
    return pixels[:, :, :3]


def _run_nodes(
    plan: PairPlan,
    pipeline: Pipeline,
    cache: Cache,
    sources: _PairSources,
    node_records: dict[str, Any],
) -> tuple[dict[str, Entry], dict[str, dict[str, Any]]]:
    """Every node's cache entry, computing the missing ones; and the outputs of those, still
    in memory."""
    entries: dict[str, Entry] = {}
    in_memory: dict[str, dict[str, Any]] = {}
    for name, node in pipeline.nodes.items():
        started = time.perf_counter()
        key = plan.keys[name]
        entry = cache.get(key)
        if entry is None:
            with cache.lock(key):
                entry = cache.get(key)  # another process may have made it while we waited
                if entry is None:
                    inputs = {}
                    for slot, source in node.inputs.items():
                        if source in registry.PAIR_SOURCES:
                            inputs[slot] = sources.pixels(source)
                        elif source in in_memory:
                            inputs[slot] = in_memory[source]
                        else:
                            inputs[slot] = _LazyOutputs(entries[source])
                    file_values = _file_values(node, plan.keys, cache)
                    outputs = compute_node(node, inputs, file_values)
                    entry = _store(cache, key, node, outputs, time.perf_counter() - started)
                    in_memory[name] = outputs
        cached = name not in in_memory
        entries[name] = entry
        node_records[name] = {
            **node_identity(node, plan.keys),
            "cached": cached,
            "seconds": round(time.perf_counter() - started, 4),
            "artifacts": entry.artifact_paths,
        }
    return entries, in_memory


def node_identity(node: Node, keys: dict[str, str]) -> dict[str, Any]:
    """What a manifest records of a node to say what it was computed from: its key and what
    went into the key."""
    return {
        "stage": node.stage,
        "impl": node.impl,
        "key": keys[node.name],
        "params": to_json(node.params),
        "inputs": {slot: keys[source] for slot, source in node.inputs.items()},
        "code": node.implementation.code_version,
        "libraries": node_libraries(node),
    }


def _store(cache: Cache, key: str, node: Node, outputs: dict, seconds: float) -> Entry:
    implementation = node.implementation
    meta = {
        "node": node.name,
        "impl": implementation.ident,
        "params": node.params,
        "compute_seconds": seconds,
    }
    return cache.put(key, outputs, dict(implementation.outputs), meta)


def _file_values(node: Node, keys: dict[str, str], cache: Cache) -> dict[str, Any]:
    """Pixels for each file param: the file decoded, or the generator node's cached image."""
    values = {}
    for param, target in node.files.items():
        if isinstance(target, Path):
            values[param] = read_image(target).pixels
            continue
        entry = cache.get(keys[target.name])
        if entry is None:
            started = time.perf_counter()
            outputs = compute_node(target, {}, {})
            _store(cache, keys[target.name], target, outputs, time.perf_counter() - started)
            values[param] = outputs["image"]
        else:
            values[param] = entry.load("image")
    return values


class _LazyOutputs(dict):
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


def _highlight_records(pipeline: Pipeline, entries: dict[str, Entry]) -> list[dict[str, Any]]:
    merged: list[dict[str, Any]] = []
    for name, node in pipeline.nodes.items():
        if node.implementation.highlight_records and "records" in entries[name].record["artifacts"]:
            records = entries[name].load("records")
            if not merged:
                merged = [dict(record) for record in records]
            for target, record in zip(merged, records, strict=True):
                target.update(record)
    return merged


def _write_json(path: Path, document: dict[str, Any]) -> None:
    write_json(path, to_json(document))


def write_run_summary(out_dir: Path, pipeline: Pipeline, manifests: list[dict[str, Any]]) -> Path:
    summary = {
        "pipeline": str(pipeline.path),
        "pairs": {
            m["pair"]: {"status": m["status"], "error": m["error"], "seconds": m["seconds"]}
            for m in manifests
        },
    }
    path = out_dir / "run.json"
    _write_json(path, summary)
    return path
