"""``starfx inspect``: a manifest's nodes as a table, one node in full, and why nodes recomputed.

The explanation compares each node's record with ``manifest["previous"]``, what the run before
into the same output folder used for that pair: a node's key changes when its implementation,
its code, a param, or an input's key changes (or a file a param names, e.g. a texture).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from starfx.api import node_entry
from starfx.engine.graph.registry import PAIR_SOURCES
from starfx.engine.store.entries import DamagedEntry
from starfx.report.previews import artifact_names

_SHORT_KEY = 12


def node_table(manifest: dict[str, Any]) -> str:
    """Every node: implementation, key, cached, seconds; under it its params and artifacts."""
    nodes = manifest["nodes"]
    width = max([len("node"), *map(len, nodes)])
    impl_width = max([len("impl"), *(len(r["impl"]) for r in nodes.values())])
    lines = [
        _run_line(manifest),
        f"{'node':<{width}}  {'impl':<{impl_width}}  {'key':<{_SHORT_KEY}}  cached  seconds",
    ]
    for name, record in nodes.items():
        cached = "yes" if record["cached"] else "no"
        lines.append(
            f"{name:<{width}}  {record['impl']:<{impl_width}}  {record['key'][:_SHORT_KEY]}"
            f"  {cached:<6}  {record['seconds']:>7.3f}"
        )
        params = ", ".join(f"{param}={_value(v)}" for param, v in record["params"].items())
        lines.append(f"  params     {params or '-'}")
        lines.append(f"  artifacts  {', '.join(record['artifacts']) or '-'}")
    return "\n".join(lines) + "\n"


def node_detail(manifest: dict[str, Any], node: str) -> str:
    """One node in full: key, code, where each input came from, params, and every artifact with
    its kind, a summary of its value and its file in the cache."""
    entry = node_entry(manifest, node)
    record = manifest["nodes"][node]
    timing = "from the cache" if record["cached"] else "computed"
    lines = [
        f"node {node}  ({record['stage']}/{record['impl']})",
        f"key     {record['key']}",
        f"cached  {'yes' if record['cached'] else 'no'} ({timing}, {record['seconds']:.3f} s)",
        f"code    {record['code']}",
        "inputs",
    ]
    for slot, key in record["inputs"].items():
        lines.append(f"  {slot:<12} {_source_name(manifest, slot, key):<24} {key}")
    lines.append("params")
    for param, value in record["params"].items():
        lines.append(f"  {param:<28} {_value(value)}")
    lines.append("artifacts")
    for name in artifact_names(record, entry.record["artifacts"]):
        stored = entry.record["artifacts"][name]
        try:
            summary = _summary(entry.load(name))
        except DamagedEntry as damaged:
            summary = f"DAMAGED ({damaged})"
        lines.append(f"  {name:<20} {stored['kind']:<8} {summary}")
        lines.append(f"  {'':<20} {entry.directory / stored['file']}")
    for name in artifact_names(record, entry.record["artifacts"]):
        if entry.record["artifacts"][name]["kind"] == "table":
            lines += _point_rows(name, entry.load(name))
    return "\n".join(lines) + "\n"


POINT_FIELDS = ("reason", "radius_px", "probability", "luminance")  # shown where a row has them
MAX_POINT_ROWS = 25


def _point_rows(name: str, rows: Any) -> list[str]:
    """A table of points (lights, rejected regions) as lines: each row's position and what it
    holds of ``POINT_FIELDS``, the first ``MAX_POINT_ROWS``; nothing for another table."""
    if not (isinstance(rows, list) and rows and all(isinstance(r, dict) for r in rows)):
        return []
    if not all("x" in row and "y" in row for row in rows):
        return []
    lines = [f"{name} ({len(rows)})"]
    for row in rows[:MAX_POINT_ROWS]:
        fields = [f"{field} {_brief(row[field])}" for field in POINT_FIELDS if field in row]
        lines.append(f"  ({row['x']:.0f}, {row['y']:.0f})  " + "  ".join(fields))
    if len(rows) > MAX_POINT_ROWS:
        lines.append(f"  ... {len(rows) - MAX_POINT_ROWS} more: inspect --json, or the file above")
    return lines


def as_document(manifest: dict[str, Any], node: str | None, explain: bool) -> dict[str, Any]:
    """``inspect --json``: the pair's node records (or the one ``node``'s, with its entry's
    artifact files), and with ``explain`` why each recomputed node was recomputed."""
    document: dict[str, Any] = {"pair": manifest["pair"], "status": manifest["status"]}
    if node is not None:
        entry = node_entry(manifest, node)
        files = {
            name: str(entry.directory / a["file"]) for name, a in entry.record["artifacts"].items()
        }
        document["node"] = {"name": node, **manifest["nodes"][node], "files": files}
    else:
        document["nodes"] = manifest["nodes"]
    if explain:
        document["reasons"] = change_reasons(manifest)
    return document


def change_reasons(manifest: dict[str, Any]) -> dict[str, list[str]]:
    """For each node recomputed, or whose key changed since the previous run into the same
    folder, what changed: impl, code, params (old -> new), inputs (named), or a named file."""
    previous_nodes = (manifest.get("previous") or {}).get("nodes") or {}
    reasons: dict[str, list[str]] = {}
    for name, record in manifest["nodes"].items():
        before = previous_nodes.get(name)
        if isinstance(record.get("rebuilt"), str):  # computed again for its result file
            reasons[name] = [record["rebuilt"]]
            continue
        if before is None:
            if not record["cached"]:
                reasons[name] = ["not in the previous run: no earlier result to compare with"]
            continue
        if before.get("key") == record["key"]:
            if not record["cached"]:
                reasons[name] = [
                    "same key as before, but its cache entry was gone (cleared, collected"
                    " or damaged)"
                ]
            continue
        reasons[name] = _what_changed(manifest, record, before)
    return reasons


def explain(manifest: dict[str, Any]) -> str:
    """``starfx inspect --explain``: why each recomputed node was recomputed."""
    previous = manifest.get("previous") or {}
    lines = [_run_line(manifest)]
    if not previous.get("nodes"):
        computed = [name for name, record in manifest["nodes"].items() if not record["cached"]]
        cached = [name for name in manifest["nodes"] if name not in computed]
        lines.append("no previous run of this pair into this folder: nothing to compare with")
        lines.append(f"computed, their keys not in the cache: {', '.join(computed) or '-'}")
        lines.append(f"from the cache: {', '.join(cached) or '-'}")
        return "\n".join(lines) + "\n"
    lines.append(f"compared with the previous run into this folder ({previous['pipeline']})")
    if previous.get("pipeline") != manifest.get("pipeline"):
        lines.append(f"note: that run used another pipeline than {manifest['pipeline']}")
    reasons = change_reasons(manifest)
    for name, why in reasons.items():
        record = manifest["nodes"][name]
        state = "recomputed" if not record["cached"] else "changed, found in the cache"
        lines.append(f"{name}: {state}")
        lines.extend(f"  - {reason}" for reason in why)
    unchanged = [name for name in manifest["nodes"] if name not in reasons]
    if unchanged:
        lines.append(f"unchanged, from the cache: {', '.join(unchanged)}")
    return "\n".join(lines) + "\n"


def _what_changed(manifest: dict[str, Any], record: dict, before: dict) -> list[str]:
    changes = []
    if before.get("impl") != record["impl"]:
        changes.append(f"impl: {before.get('impl')} -> {record['impl']}")
    elif before.get("code") != record["code"]:
        changes.append(
            f"code of the {record['stage']}/{record['impl']} module (or a module it uses)"
            f" changed: {_short(before.get('code'))} -> {_short(record['code'])}"
        )
    old_libraries, new_libraries = before.get("libraries") or {}, record.get("libraries") or {}
    for library in sorted({*old_libraries, *new_libraries}):
        if old_libraries.get(library) != new_libraries.get(library):
            old, new = (v.get(library, "(none)") for v in (old_libraries, new_libraries))
            changes.append(f"library {library}: {old} -> {new}")
    old_params, new_params = before.get("params") or {}, record["params"]
    for param in [*new_params, *(p for p in old_params if p not in new_params)]:
        if old_params.get(param, "(none)") != new_params.get(param, "(none)"):
            old, new = (_value(values.get(param, "(none)")) for values in (old_params, new_params))
            changes.append(f"param {param}: {old} -> {new}")
    old_inputs = before.get("inputs") or {}
    for slot, key in record["inputs"].items():
        if old_inputs.get(slot) != key:
            source = _source_name(manifest, slot, key)
            what = "content changed" if source.endswith("image") else "changed"
            changes.append(
                f"input {slot}: {source} {what} ({_short(old_inputs.get(slot))} -> {_short(key)})"
            )
    if not changes:
        # The key also hashes the content of files named by params (textures).
        changes.append("a file named by its params changed content (e.g. a texture file)")
    return changes


def _source_name(manifest: dict[str, Any], slot: str, key: str) -> str:
    """'node NAME' for the node of this run whose key ``key`` is, else the pair image."""
    for name, record in manifest["nodes"].items():
        if record["key"] == key:
            return f"node {name}"
    if slot in PAIR_SOURCES:
        return f"{slot} image"
    return "an unknown source"


def _run_line(manifest: dict[str, Any]) -> str:
    status = manifest["status"] if manifest["status"] == "ok" else f"failed: {manifest['error']}"
    seconds = manifest.get("seconds", 0.0)
    kind = "lone shot" if manifest.get("lone") else "pair"
    return f"{kind} {manifest['pair']}: {status}, {seconds:.2f} s, pipeline {manifest['pipeline']}"


def _summary(value: Any) -> str:
    if isinstance(value, np.ndarray):
        text = f"{value.dtype} {'x'.join(map(str, value.shape))}"
        if np.issubdtype(value.dtype, np.floating) and value.size:
            finite = np.isfinite(value)
            if finite.any():
                low, high = value[finite].min(), value[finite].max()
                text += f", {finite.mean():.0%} known, {low:.4g} to {high:.4g}"
        return text
    if isinstance(value, list):
        return f"{len(value)} items"
    if isinstance(value, dict):
        shown = ", ".join(list(value)[:6]) + (", ..." if len(value) > 6 else "")
        return f"{{{shown}}}"
    return _value(value)


def _brief(value: Any) -> str:
    """A value for a line of text: a number to 3 significant digits."""
    return f"{value:.3g}" if isinstance(value, float) else _value(value)


def _value(value: Any) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


def _short(key: str | None) -> str:
    return key[:_SHORT_KEY] if key else "none"
