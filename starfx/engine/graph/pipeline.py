"""Pipelines: YAML graphs of stage nodes, validated completely before any work starts.

A pipeline file::

    extends: default          # optional: a shipped name or a path relative to this file
    nodes:
      render:
        stage: render         # defaults to the node's name
        impl: eq12
        inputs: [base, highlights, color, luminance]   # or {slot: source}
        params: {strength: 2.0}

A node of an extending file overrides the node of the same name field by field; its params are
merged into the parent's, unless it changes ``impl``, which starts from that impl's defaults.

A top-level ``lone:`` mapping has node changes of the same form for a lone shot (a photo with
no match, so no depth): its ``Pipeline.lone`` is the pipeline with them, which planning runs
such a shot through. An extending file inherits them and may change them as it does nodes; a
node whose ``impl`` it (or a ``--set NODE.impl=NAME``) sets drops the inherited lone changes
of that node.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from starfx.engine.graph import registry
from starfx.engine.graph.nodes import Node, build_node
from starfx.engine.graph.resources import shipped_file
from starfx.engine.graph.yamlfile import MAX_VALUES, LinedDict, expanded_size, parse_yaml, read_yaml
from starfx.engine.imaging import raw
from starfx.errors import ConfigError, did_you_mean

_NODE_FIELDS = ("stage", "impl", "inputs", "params")


@dataclass(frozen=True)
class Pipeline:
    path: Path
    nodes: dict[str, Node]  # in topological order
    decode: dict[str, str] = field(default_factory=lambda: dict(raw.DECODE_DEFAULTS))  # RAW
    lone: Pipeline | None = None  # what a lone shot runs: this with the file's ``lone`` changes

    def for_lone_shot(self) -> Pipeline:
        """The pipeline a lone shot runs: ``lone``, or this one where the file has none."""
        return self.lone or self

    def consumers(self, name: str) -> list[str]:
        return [node.name for node in self.nodes.values() if name in node.inputs.values()]


def load_pipeline(name_or_path: str | Path, overrides: list[str] = ()) -> Pipeline:
    """Load, merge ``extends``, apply ``--set NODE.FIELD=VALUE`` overrides and validate; a
    ``--set lone.NODE.FIELD=VALUE`` applies to the lone shot variant only."""
    path = resolve_pipeline(name_or_path, relative_to=Path.cwd())
    raw_nodes, decode, lone_changes = _load_nodes(path, chain=())
    lone_sets = [o.partition(".")[2] for o in overrides if _set_target(o) == LONE_KEY]
    overrides = [override for override in overrides if _set_target(override) != LONE_KEY]
    for override in overrides:
        if _set_target(override) == DECODE_KEY:
            decode = _decode_override(decode, override)
        else:
            _apply_override(raw_nodes, override)
    for override in overrides:
        _refuse_lone_only_param(override, raw_nodes, lone_changes)
    pipeline = _built(path, raw_nodes, decode)
    if not lone_changes and not lone_sets:
        return pipeline
    lone_nodes = copy.deepcopy(raw_nodes)
    # ``--set NODE.impl=NAME`` picks the node's impl for lone shots too, as a file's impl does
    keys = (override.partition("=")[0].strip() for override in overrides)
    picked = {key.removesuffix(".impl") for key in keys if key.endswith(".impl")}
    for name, (fields, where) in lone_changes.items():
        if name in picked:
            continue
        inherited, _ = lone_nodes.get(name, ({}, where))
        lone_nodes[name] = (_merged_node(inherited, fields), where)
    for override in lone_sets:
        _apply_override(lone_nodes, override, f"{LONE_KEY}.")
    return dataclasses.replace(pipeline, lone=_built(path, lone_nodes, decode))


def _refuse_lone_only_param(override: str, nodes: _RawNodes, lone_changes: _RawNodes) -> None:
    """A ``--set NODE.PARAM`` whose param only the lone shots' impl of NODE takes (the default's
    ``highlights.min_probability``): an error that names ``--set lone.NODE.PARAM``, not only
    an unknown param."""
    node_name, _, field_name = override.partition("=")[0].strip().partition(".")
    param = field_name.partition(".")[0]
    if node_name not in nodes:
        return  # decode
    fields, lone_fields = nodes[node_name][0], lone_changes.get(node_name, ({},))[0]
    if param not in (fields.get("params") or {}) or "impl" not in lone_fields:
        return
    try:
        ours = registry.lookup(fields.get("stage", node_name), fields.get("impl"))
        lone = registry.lookup(
            lone_fields.get("stage", fields.get("stage", node_name)), lone_fields["impl"]
        )
    except ConfigError:
        return  # a node the pipeline cannot build: building it says why
    if param in lone.defaults and param not in ours.defaults:
        raise ConfigError(
            f"--set {override}: {param!r} is a param of the lone shots' {lone.ident}, not of"
            f" {ours.ident}: --set lone.{override.strip()}"
        )


def _set_target(override: str) -> str:
    """What a ``--set`` names first: a node, ``decode`` or ``lone``."""
    return override.partition(".")[0].strip()


def _built(path: Path, raw_nodes: _RawNodes, decode: dict[str, str]) -> Pipeline:
    nodes = {
        name: build_node(name, fields, where, path.parent)
        for name, (fields, where) in raw_nodes.items()
    }
    wheres = {name: where for name, (_, where) in raw_nodes.items()}
    return Pipeline(path=path, nodes=_topological(nodes, wheres), decode=decode)


DECODE_KEY = "decode"  # a pipeline's top-level mapping of RAW decode params


def with_params(
    pipeline: Pipeline, params: Mapping[str, Mapping[str, Any]], where: str
) -> Pipeline:
    """``pipeline`` with ``params`` (node -> param -> value) over its nodes' own, checked as a
    pipeline file's are; ``where`` names where they come from in errors."""
    if not params:
        return pipeline
    nodes = dict(pipeline.nodes)
    for name, values in params.items():
        if name not in nodes:
            raise ConfigError(
                f"{where}: no node {name!r}{did_you_mean(name, nodes)} (nodes: {', '.join(nodes)})"
            )
        node = nodes[name]
        fields = {
            "stage": node.stage,
            "impl": node.impl,
            "inputs": node.inputs,
            "params": {**node.params, **values},
        }
        nodes[name] = build_node(name, fields, where, pipeline.path.parent)
    return dataclasses.replace(pipeline, nodes=nodes)


def params_that_apply(
    pipeline: Pipeline, params: Mapping[str, Mapping[str, Any]], where: str
) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """``params`` (node -> param -> value) split into those ``pipeline``'s nodes take, and a
    line for each left out: a node the pipeline lacks, or a param of another implementation of
    the node's stage (hand edits made on one pipeline, a compare variant using another). A
    param no implementation of the stage knows is kept, for ``with_params`` to refuse."""
    kept: dict[str, dict[str, Any]] = {}
    left_out = []
    for name, values in params.items():
        node = pipeline.nodes.get(name)
        if node is None:
            left_out.append(f"{where}: no node {name!r} in this pipeline, its params left out")
            continue
        own = node.implementation.defaults
        elsewhere = {
            param
            for impl in registry.stages()[node.stage]
            for param in registry.lookup(node.stage, impl).defaults
        } - set(own)
        for param, value in values.items():
            if param in elsewhere:
                left_out.append(
                    f"{where}: {name}.{param} is no param of {node.stage}/{node.impl}, left out"
                )
            else:
                kept.setdefault(name, {})[param] = value
    return kept, left_out


def _checked_decode(given: Any, where: str) -> dict[str, str]:
    """The ``decode`` params over their defaults, each one of its choices."""
    if not isinstance(given, dict):
        raise ConfigError(f"{where}: 'decode' is a mapping of {', '.join(raw.DECODE_CHOICES)}")
    for name, value in given.items():
        if name not in raw.DECODE_CHOICES:
            raise ConfigError(
                f"{where}: unknown decode param {name!r}{did_you_mean(name, raw.DECODE_CHOICES)}"
                f" (known: {', '.join(raw.DECODE_CHOICES)})"
            )
        if value not in raw.DECODE_CHOICES[name]:
            shown = ", ".join(raw.DECODE_CHOICES[name])
            raise ConfigError(f"{where}: decode.{name} must be one of {shown}, got {value!r}")
    return {**raw.DECODE_DEFAULTS, **given}


def _decode_override(decode: dict[str, str], override: str) -> dict[str, str]:
    where = f"--set {override}"
    target, equals, text = override.partition("=")
    name = target.strip().partition(".")[2]
    if not equals or not name:
        raise ConfigError(f"{where}: expected decode.PARAM=VALUE")
    return _checked_decode({**decode, name: text.strip()}, where)


def resolve_pipeline(name_or_path: str | Path, relative_to: Path) -> Path:
    """A path (absolute or relative to ``relative_to``) or the name of a shipped pipeline."""
    text = str(name_or_path)
    candidate = Path(text) if Path(text).is_absolute() else relative_to / text
    if candidate.is_file():
        return candidate.resolve()
    if candidate.exists() and not candidate.is_dir():  # a FIFO or device: the reader refuses it
        return candidate.absolute()
    shipped = shipped_file("pipelines", text)
    if shipped is not None:
        return shipped
    raise ConfigError(f"pipeline {text!r}: no such file, and no shipped pipeline of that name")


def _read_yaml(path: Path) -> LinedDict:
    document = read_yaml(path, "pipeline")
    if not isinstance(document, LinedDict):
        raise ConfigError(f"{path}: a pipeline is a mapping with a 'nodes' key")
    return document


_RawNodes = dict[str, tuple[dict[str, Any], str]]  # node name -> (fields, "file:line")


LONE_KEY = "lone"  # a pipeline's top-level node changes for a lone shot
_TOP_LEVEL = ("extends", "nodes", "description", DECODE_KEY, LONE_KEY)


def _load_nodes(path: Path, chain: tuple[Path, ...]) -> tuple[_RawNodes, dict[str, str], _RawNodes]:
    """The file's nodes over those it extends, its decode params over theirs, and its lone
    shot's node changes over theirs."""
    if path in chain:
        raise ConfigError(f"{path}: 'extends' loops back to itself")
    document = _read_yaml(path)
    unknown = set(document) - set(_TOP_LEVEL)
    if unknown:
        key = sorted(unknown)[0]
        raise ConfigError(
            f"{path}:{document.lines[key]}: unknown top-level key {key!r}"
            f"{did_you_mean(key, _TOP_LEVEL)}"
        )
    nodes: _RawNodes = {}
    lone: _RawNodes = {}
    decode = dict(raw.DECODE_DEFAULTS)
    if "extends" in document:
        where = f"{path}:{document.lines['extends']}"
        if not isinstance(document["extends"], str):
            raise ConfigError(f"{where}: 'extends' names one pipeline")
        parent = resolve_pipeline(document["extends"], relative_to=path.parent)
        nodes, decode, lone = _load_nodes(parent, chain + (path,))
    if DECODE_KEY in document:
        where = f"{path}:{document.lines[DECODE_KEY]}"
        given = document[DECODE_KEY]
        decode = _checked_decode({**decode, **given} if isinstance(given, dict) else given, where)
    # a file that picks a node's impl picks it for a lone shot too, unless its lone says more
    declared = document.get("nodes", {})
    for name in declared if isinstance(declared, dict) else {}:
        if isinstance(declared[name], dict) and "impl" in declared[name]:
            lone.pop(name, None)
    _merge_nodes(nodes, document, "nodes", path)
    _merge_nodes(lone, document, LONE_KEY, path)
    if not nodes:
        raise ConfigError(f"{path}: the pipeline has no nodes")
    unknown_lone = sorted(set(lone) - set(nodes))
    if unknown_lone:
        where = f"{path}:{document.lines.get(LONE_KEY, 1)}"
        raise ConfigError(f"{where}: lone: no node {unknown_lone[0]!r} in the pipeline")
    return nodes, decode, lone


def _merge_nodes(nodes: _RawNodes, document: LinedDict, key: str, path: Path) -> None:
    """The node changes under ``document[key]`` merged into ``nodes``, field by field."""
    declared = document.get(key, {})
    if not isinstance(declared, dict):
        raise ConfigError(f"{path}:{document.lines.get(key, 1)}: '{key}' must be a mapping")
    for name, fields in declared.items():
        where = f"{path}:{declared.lines[name]}"
        if not isinstance(fields, dict):
            raise ConfigError(
                f"{where}: node {name!r} must be a mapping of {', '.join(_NODE_FIELDS)}"
            )
        for field_name in fields:
            if field_name not in _NODE_FIELDS:
                field_where = f"{path}:{fields.lines[field_name]}"
                raise ConfigError(
                    f"{field_where}: node {name!r}: unknown field {field_name!r}"
                    f"{did_you_mean(field_name, _NODE_FIELDS)}"
                )
        inherited, _ = nodes.get(name, ({}, where))
        nodes[name] = (_merged_node(inherited, fields), _field_location(path, fields, where))


def _merged_node(inherited: Mapping[str, Any], fields: Mapping[str, Any]) -> dict[str, Any]:
    """A node's fields changed by ``fields``: params merged, unless ``impl`` changes, which
    starts from that impl's defaults."""
    merged = {**inherited, **fields}
    changes_impl = "impl" in fields and fields["impl"] != inherited.get("impl")
    if "params" in fields and isinstance(fields["params"], dict) and not changes_impl:
        merged["params"] = {**inherited.get("params", {}), **fields["params"]}
    elif changes_impl and "params" not in fields:
        merged.pop("params", None)
    if changes_impl and "inputs" not in fields:
        merged = _rewired(merged, inherited.get("inputs"))
    return merged


def _rewired(fields: dict[str, Any], inputs: Any) -> dict[str, Any]:
    """A node whose impl changed, its ``inputs`` those the new impl takes: each slot fed as the
    node's ``inputs`` fed it, else by the source named after it (a slot is named after the
    stage or pair image that feeds it). An unknown impl is left to the node's own check."""
    try:
        implementation = registry.lookup(str(fields.get("stage")), str(fields.get("impl")))
    except ConfigError:
        return fields
    if isinstance(inputs, list):
        inputs = {item: item for item in inputs if isinstance(item, str)}
    fed = inputs if isinstance(inputs, dict) else {}
    return {**fields, "inputs": {slot: fed.get(slot, slot) for slot in implementation.inputs}}


def _field_location(path: Path, fields: LinedDict, node_where: str) -> str:
    """Where the node's params live, for errors about params; else the node itself."""
    if "params" in fields and isinstance(fields["params"], LinedDict) and fields["params"]:
        return f"{path}:{min(fields['params'].lines.values())}"
    return node_where


def _apply_override(nodes: _RawNodes, override: str, prefix: str = "") -> None:
    """``NODE.PARAM=VALUE``, ``NODE.PARAM.KEY=VALUE`` (one entry of a mapping or list param)
    or ``NODE.impl=NAME``; VALUE is YAML. ``prefix``: what the ``--set`` named before NODE."""
    where = f"--set {prefix}{override}"
    target, equals, text = override.partition("=")
    node_name, dot, field_name = target.strip().partition(".")
    if not equals or not dot or not node_name or not field_name:
        raise ConfigError(f"{where}: expected NODE.PARAM=VALUE (or NODE.impl=NAME)")
    if node_name not in nodes:
        raise ConfigError(
            f"{where}: no node {node_name!r}{did_you_mean(node_name, nodes)}"
            f" (nodes: {', '.join(nodes)})"
        )
    try:
        value = parse_yaml(text, where) if text.strip() else ""
    except yaml.YAMLError as error:
        raise ConfigError(f"{where}: value is not YAML ({' '.join(str(error).split())})") from None
    if expanded_size(value) > MAX_VALUES:
        raise ConfigError(f"{where}: expands to over {MAX_VALUES} values: not a param value")
    fields, _ = nodes[node_name]
    fields = dict(fields)
    if field_name in ("impl", "stage"):
        if fields.get(field_name) != value:
            fields.pop("params", None)
            fields = _rewired(
                {"stage": node_name, **fields, field_name: value}, fields.get("inputs")
            )
        fields[field_name] = value
    else:
        param, _, inner = field_name.partition(".")
        params = fields.get("params") or {}
        if inner:
            current = params[param] if param in params else _default(node_name, fields, param)
            try:
                value = _with_entry(current, inner.split("."), value)
            except LookupError:
                raise ConfigError(f"{where}: param {param} has no entry {inner!r}") from None
        fields["params"] = {**params, param: value}
    nodes[node_name] = (fields, where)


def _default(node_name: str, fields: Mapping[str, Any], param: str) -> Any:
    """The default of ``param`` for the node's implementation (None when it names none)."""
    try:
        implementation = registry.lookup(str(fields.get("stage", node_name)), str(fields["impl"]))
    except (ConfigError, KeyError):
        return None  # the node's own validation names the problem
    return implementation.defaults.get(param)


def _with_entry(container: Any, path: list[str], value: Any) -> Any:
    """A copy of the mapping or list ``container`` with the entry at ``path`` set to ``value``
    (a mapping may gain a key); a LookupError when there is no such place."""
    key, rest = path[0], path[1:]
    if isinstance(container, dict):
        copied = dict(container)
        copied[key] = _with_entry(copied.get(key), rest, value) if rest else value
        return copied
    if isinstance(container, list) and key.isdigit() and int(key) < len(container):
        copied = list(container)
        copied[int(key)] = _with_entry(copied[int(key)], rest, value) if rest else value
        return copied
    raise LookupError(key)


def _topological(nodes: dict[str, Node], wheres: dict[str, str]) -> dict[str, Node]:
    for node in nodes.values():
        where = f"{wheres[node.name]}: node {node.name!r}"
        for slot, source in node.inputs.items():
            if source in registry.PAIR_SOURCES:
                if slot not in registry.PAIR_SOURCES:
                    raise ConfigError(f"{where}: input {slot!r} cannot be the pair's {source}")
                continue
            if source not in nodes:
                raise ConfigError(f"{where}: input {slot!r} names no node {source!r}")
            if nodes[source].stage != slot:
                raise ConfigError(
                    f"{where}: input {slot!r} needs a {slot} node,"
                    f" but {source!r} is a {nodes[source].stage} node"
                )
    ordered: dict[str, Node] = {}
    remaining = dict(nodes)
    while remaining:
        ready = [
            name
            for name, node in remaining.items()
            if all(s in ordered or s in registry.PAIR_SOURCES for s in node.inputs.values())
        ]
        if not ready:
            first = min(remaining, key=lambda name: list(nodes).index(name))
            cycle = ", ".join(sorted(remaining))
            raise ConfigError(f"{wheres[first]}: the graph has a cycle through nodes {cycle}")
        for name in ready:
            ordered[name] = remaining.pop(name)
    return ordered
