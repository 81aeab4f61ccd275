"""The tune page's controls, from the registry, and "save as pipeline"."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from starfx.engine.graph import registry
from starfx.engine.graph.nodes import Node
from starfx.engine.graph.pipeline import Pipeline, load_pipeline
from starfx.engine.graph.resources import shipped_dir, shipped_names
from starfx.engine.store.atomic import write_with
from starfx.errors import ConfigError


def controls(nodes: list[Node]) -> list[dict[str, Any]]:
    """Per node, a control for each param a person can set by hand: a slider for a number
    (its range from the registry's bounds), a choice, a switch, a texture, or a slider per
    entry of a mapping of numbers (colour weights); list params are left to the YAML."""
    table = []
    for node in nodes:
        implementation = node.implementation
        params = []
        for name, value in node.params.items():
            control = _control(implementation, name, value)
            if control is not None:
                description = implementation.descriptions.get(name, "")
                params.append({"name": name, "value": value, "help": description, **control})
        table.append({"node": node.name, "stage": node.stage, "impl": node.impl, "params": params})
    return table


def _control(implementation: registry.Implementation, name: str, value: Any) -> dict | None:
    if name in implementation.files:
        if not isinstance(value, str):
            return None  # an inline generator: its params stay in the YAML
        shipped = shipped_names(implementation.files[name])
        return {"kind": "choice", "choices": ([] if value in shipped else [value]) + shipped}
    choices = implementation.choices.get(name)
    if choices is not None:
        if float in choices:
            words = [choice for choice in choices if choice is not float]
            return {"kind": "word-or-number", "choices": words}
        return {"kind": "choice", "choices": list(choices)}
    if isinstance(value, bool):
        return {"kind": "switch"}
    bounds = registry.param_bounds(implementation, name)
    if isinstance(value, (int, float)):
        return {"kind": "number", **slider_range(value, bounds, isinstance(value, int))}
    if (
        isinstance(value, dict)
        and value
        and all(isinstance(v, (int, float)) for v in value.values())
    ):
        sample = max(value.values())
        return {"kind": "numbers", **slider_range(sample, bounds, False)}
    return None


def slider_range(value: float, bounds: registry.Bounds, integer: bool) -> dict[str, float]:
    """A slider's low, high and step: the bounds where they are finite; an open end reaches
    four times the value (or 1)."""
    low, high = bounds
    low = 0.0 if low is None else low
    if high is None:
        high = max(4.0 * abs(value), low + 1.0)
    step = 1.0 if integer else (high - low) / 400.0
    return {"low": low, "high": high, "step": step}


def saved_nodes(
    started_from: Pipeline, pipeline: Pipeline, params: dict[str, dict[str, Any]]
) -> dict[str, dict[str, Any]]:
    """The nodes of a pipeline file that extends ``started_from`` (the file tune was given) to
    ``pipeline`` (that file with tune's ``--set``) with the page's ``params`` over it: per node,
    the params that differ from the file's, or with another implementation that one and all its
    params."""
    nodes: dict[str, dict[str, Any]] = {}
    for name, node in pipeline.nodes.items():
        values = {**node.params, **params.get(name, {})}
        own = started_from.nodes.get(name)
        if own is None or own.impl != node.impl:
            nodes[name] = {"impl": node.impl, "params": values}
            continue
        changed = {
            param: value for param, value in values.items() if own.params.get(param) != value
        }
        if changed:
            nodes[name] = {"params": changed}
    return nodes


def write_tuned_pipeline(nodes: dict[str, dict[str, Any]], path: Path, parent: Pipeline) -> Path:
    """A pipeline file that ``extends:`` ``parent`` with ``nodes`` (``saved_nodes``); checked
    by loading it before it is kept."""
    document = {
        "extends": _extends(parent.path, path.parent),
        "description": f"{parent.path.stem}, tuned by hand with starfx tune",
        "nodes": nodes,
    }
    header = f"# starfx tune: {parent.path.stem} with the params set on the tune page.\n"
    text = header + yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=100)

    def checked(temporary: Path) -> None:
        temporary.write_text(text, encoding="utf-8")
        try:
            load_pipeline(temporary)
        except ConfigError as error:  # named as the file it would have been
            raise ConfigError(str(error).replace(str(temporary), str(path))) from None

    # Loaded under its temporary name before it is renamed into place: a refused one never
    # replaces the pipeline saved there before.
    write_with(path, checked, suffix=".yaml")
    return path


def _extends(parent: Path, folder: Path) -> str:
    """A shipped pipeline by its name, another by its path relative to ``folder``."""
    if parent.parent == shipped_dir("pipelines").resolve():
        return parent.stem
    return os.path.relpath(parent, folder)
