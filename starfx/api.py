"""The Python API for notebooks: a run's node outputs, straight from the cache.

>>> import starfx
>>> filtering = starfx.load("starfx-out/demo.json", "filtering")
>>> filtering["disparity"].shape        # float32 map at the working size, NaN where unknown

``starfx.stages.filtering.full_size_disparity(filtering, base)`` brings it to the size of the
base photo ``base`` (its pixels).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from starfx.engine.imaging.imageio import read_image, upright
from starfx.engine.imaging.userfiles import nesting_problem, read_user_bytes
from starfx.engine.store.cache import Cache
from starfx.engine.store.entries import DamagedEntry, Entry
from starfx.engine.store.keys import file_key
from starfx.errors import ConfigError, StarfxError, one_line


def load(manifest_path: str | Path, node: str, cache: str | Path | None = None) -> dict[str, Any]:
    """Every output of ``node`` in the run that wrote ``manifest_path`` (``OUT/NAME.json``).

    Images, previews and float maps (NaN where unknown) come back as numpy arrays, ``.npy``
    artifacts as arrays, tables as dicts and lists. They are read from the cache the run used
    (found from the manifest's artifact paths), or from ``cache``; the result's image, which
    the cache does not keep, from the result file (upright).
    """
    manifest = read_manifest(manifest_path)
    entry = node_entry(manifest, node, cache)
    outputs = {}
    for name in entry.record["artifacts"]:
        try:
            outputs[name] = entry.load(name)
        except DamagedEntry as damaged:
            raise StarfxError(f"{damaged}; `starfx run` recomputes it") from damaged
    output = manifest.get("output")
    if isinstance(output, dict) and output.get("key") == entry.key and "image" not in outputs:
        outputs["image"] = _result_image(Path(str(output.get("path"))), output.get("sha256"))
    return outputs


def _result_image(path: Path, sha256: object) -> Any:
    """The result file's pixels, upright, when it is still the file the run wrote."""
    try:
        current = file_key(path) == sha256
    except OSError:
        current = False
    if not current:
        raise StarfxError(f"{path}: the result file is gone or another; `starfx run` writes it")
    result = read_image(path)
    return upright(result.pixels, result.orientation)


# What a node's record in a manifest holds, and of which type: what inspect and load read.
_NODE_FIELDS = {
    "stage": str,
    "impl": str,
    "key": str,
    "cached": bool,
    "seconds": (int, float),
    "params": dict,
    "inputs": dict,
    "code": str,
    "artifacts": dict,
}
_KEY = re.compile(r"[0-9a-f]{64}")


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest ``OUT/NAME.json`` that ``starfx run`` wrote, checked to have the shape
    ``inspect`` and ``load`` read (a compare.json, a run.json or an edited file has not)."""
    try:
        manifest = json.loads(read_user_bytes(Path(path), "manifest"))
    except OSError as error:
        raise ConfigError(f"{path}: cannot read the manifest ({error.strerror})") from None
    except (ValueError, RecursionError) as error:
        raise ConfigError(f"{path}: cannot read the manifest ({one_line(error)})") from None
    problem = nesting_problem(manifest)
    if problem:
        raise ConfigError(f"{path}: the manifest is {problem}")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("nodes"), dict):
        raise ConfigError(f"{path}: not a pair's manifest (OUT/NAME.json): no 'nodes'")
    for field in ("pair", "status", "pipeline"):
        if not isinstance(manifest.get(field), str):
            raise ConfigError(f"{path}: not a pair's manifest (OUT/NAME.json): no {field!r}")
    for name, record in manifest["nodes"].items():
        problem = _record_problem(record)
        if problem:
            raise ConfigError(f"{path}: node {name!r}: {problem}")
    return manifest


def _record_problem(record: Any) -> str | None:
    if not isinstance(record, dict):
        return "not a node record"
    for field, kind in _NODE_FIELDS.items():
        if not isinstance(record.get(field), kind):
            return f"no {field!r} of the right type"
    if not _KEY.fullmatch(record["key"]):
        return f"{record['key'][:20]!r} is not a cache key"
    if not all(isinstance(p, str) for p in record["artifacts"].values()):
        return "an artifact path that is not a string"
    return None


def node_entry(manifest: dict[str, Any], node: str, cache: str | Path | None = None) -> Entry:
    """The cache entry holding ``node``'s outputs in the run ``manifest`` describes."""
    nodes = manifest["nodes"]
    if node not in nodes:
        raise ConfigError(
            f"no node {node!r} in pair {manifest.get('pair')!r} (nodes: {', '.join(nodes)})"
        )
    record = nodes[node]
    store = _cache_of(manifest, record, cache)
    entry = store.get(record["key"])
    if entry is None:
        raise StarfxError(
            f"node {node!r}: its cache entry {record['key'][:12]} is gone from {store.root}"
            " (cleared or collected); `starfx run` makes it again"
        )
    return entry


def _cache_of(manifest: dict[str, Any], record: dict[str, Any], cache: str | Path | None) -> Cache:
    """``cache``, else the cache the manifest names, else the one holding the node's artifacts
    (a manifest of an older starfx)."""
    if cache is not None:
        return Cache(Path(cache))
    if manifest.get("cache"):
        return Cache(Path(manifest["cache"]))
    artifact = next(iter(record["artifacts"].values()), None)
    if artifact is None or len(Path(artifact).parents) < 4:
        raise ConfigError("the manifest names no cache folder; name it")
    return Cache.holding(artifact)
