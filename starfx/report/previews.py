"""The node previews of a run (the paper's figures), in graph order, each with a caption."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from starfx.engine.graph import registry
from starfx.engine.store.artifacts import read_artifact
from starfx.errors import ConfigError


@dataclass(frozen=True)
class Preview:
    node: str
    artifact: str
    caption: str  # "filtering: disparity after filtering (Fig. 3)"
    key: str  # of the node's cache entry
    path: Path  # the PNG in the cache

    def pixels(self) -> np.ndarray:
        """(H, W, 3) uint8."""
        return read_artifact(self.path, "preview")


def node_previews(manifest: dict[str, Any], node: str) -> list[Preview]:
    """The previews ``node`` declares, at the paths the manifest lists, if still there.

    Found from the manifest and the registry rather than through ``Cache.get``: a report
    looking at a run is not a use of its entries, and marking them used all at once would
    scramble the least-recently-used order ``starfx cache gc`` goes by.
    """
    record = manifest["nodes"][node]
    try:
        implementation = registry.lookup(record["stage"], record["impl"])
    except ConfigError:  # a plugin that is no longer installed: its kinds are unknown
        return []
    previews = []
    for artifact, kind in implementation.outputs.items():
        path = Path(record["artifacts"].get(artifact, ""))
        if kind == "preview" and path.is_file():
            caption = implementation.captions.get(artifact, artifact.replace("_", " "))
            previews.append(Preview(node, artifact, f"{node}: {caption}", record["key"], path))
    return previews


def artifact_names(record: dict[str, Any], stored: dict[str, Any]) -> list[str]:
    """The artifacts in the order the implementation declares them (an entry's are sorted)."""
    try:
        declared = list(registry.lookup(record["stage"], record["impl"]).outputs)
    except ConfigError:  # a plugin that is no longer installed
        declared = []
    return [name for name in declared if name in stored] + sorted(set(stored) - set(declared))


def run_previews(manifest: dict[str, Any]) -> list[Preview]:
    """Every node's previews in graph order, the node that made the result last (a lone
    shot's depth stages keep none: ``execution.stored_outputs``)."""
    final_node = next(
        (
            name
            for name, record in manifest["nodes"].items()
            if record["key"] == (manifest.get("output") or {}).get("key")
        ),
        None,
    )
    order = [name for name in manifest["nodes"] if name != final_node]
    order += [final_node] if final_node else []
    return [preview for name in order for preview in node_previews(manifest, name)]
