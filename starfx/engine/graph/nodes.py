"""A pipeline's node: its stage, implementation, params and inputs, built from its fields in a
pipeline file (or an inline generator's) and checked against its implementation's specs: each
param's type, bounds and choices, its files resolved, its input slots those the implementation
takes."""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from starfx.engine.graph import registry
from starfx.engine.graph.resources import shipped_file, shipped_names
from starfx.engine.store.artifacts import to_json
from starfx.errors import ConfigError, did_you_mean

# The largest magnitude of any number param, bounds or not: 1e308 is finite, but a product of
# it overflows to infinity and the pixels it reaches go NaN.
MAX_PARAM_NUMBER = 1e9


@dataclass(frozen=True)
class Node:
    name: str
    stage: str
    impl: str
    params: dict[str, Any]  # every param of the implementation, defaults filled in
    inputs: dict[str, str]  # input slot -> node name or pair source
    files: dict[str, Path | Node]  # file param -> the file it names, or its generator node

    @property
    def implementation(self) -> registry.Implementation:
        return registry.lookup(self.stage, self.impl)


def build_node(name: str, raw: Mapping[str, Any], where: str, pipeline_dir: Path) -> Node:
    """The node ``name`` of a pipeline file (``raw``: its stage, impl and params), its params
    checked against its implementation's specs; errors name ``where``."""
    stage = raw.get("stage", name)
    impl_name = raw.get("impl")
    if not isinstance(stage, str) or not isinstance(impl_name, str):
        raise ConfigError(
            f"{where}: node {name!r} needs 'impl' (and 'stage' unless named after it)"
        )
    try:
        implementation = registry.lookup(stage, impl_name)
    except ConfigError as error:
        raise ConfigError(f"{where}: node {name!r}: {error}") from None
    params_given = raw.get("params") or {}
    if not isinstance(params_given, dict):
        raise ConfigError(f"{where}: node {name!r}: 'params' must be a mapping")
    params = copy.deepcopy(dict(implementation.defaults))
    for param, value in params_given.items():
        if param not in implementation.defaults:
            known = ", ".join(implementation.defaults) or "none"
            raise ConfigError(
                f"{where}: node {name!r}: unknown param {param!r} for {implementation.ident}"
                f"{did_you_mean(param, implementation.defaults)} (known: {known})"
            )
        if param in implementation.files:
            params[param] = to_json(value)  # a name, a path, or an inline generator node
        else:
            default = implementation.defaults[param]
            allowed = implementation.choices.get(param)
            if allowed is not None and float in allowed and _is_number(value):
                params[param] = float(value)  # a word param that also takes any number
                _check_bounds(params[param], implementation, param, f"{name}.{param}", where)
                continue
            params[param] = _checked(value, default, f"{name}.{param}", where)
            _check_bounds(params[param], implementation, param, f"{name}.{param}", where)
            if allowed is not None and params[param] not in allowed:
                shown = ", ".join(choice_name(choice) for choice in allowed)
                raise ConfigError(
                    f"{where}: param {name}.{param} must be one of {shown}, got {value!r}"
                )
    inputs = _inputs(name, raw.get("inputs"), implementation, where)
    files = {
        param: _file_or_generator(f"{name}.{param}", params[param], kind, where, pipeline_dir)
        for param, kind in implementation.files.items()
    }
    return Node(name=name, stage=stage, impl=impl_name, params=params, inputs=inputs, files=files)


def _file_or_generator(
    name: str, value: Any, kind: str, where: str, pipeline_dir: Path
) -> Path | Node:
    """A file param: a name or path, or ``{impl: ..., params: {...}}`` of a generator stage."""
    if isinstance(value, str):
        return _resolve_file(value, kind, where, pipeline_dir)
    stage = registry.generator_stage(kind)
    if not isinstance(value, dict) or set(value) - {"impl", "params"} or "impl" not in value:
        raise ConfigError(
            f"{where}: param {name} is a {kind[:-1]} name, a path,"
            f" or {{impl: NAME, params: {{...}}}} of stage {stage!r}"
        )
    generator = build_node(name, {"stage": stage, "inputs": {}, **value}, where, pipeline_dir)
    if generator.inputs or generator.files:
        raise ConfigError(f"{where}: param {name}: a {stage} generator takes no inputs")
    return generator


def _resolve_file(value: str, kind: str, where: str, pipeline_dir: Path) -> Path:
    """A path (absolute, or relative to the current folder or the pipeline's) or a shipped name."""
    for folder in (Path.cwd(), pipeline_dir):
        candidate = folder / Path(value).expanduser()
        if candidate.is_file():
            return candidate.resolve()
    shipped = shipped_file(kind, value)
    if shipped is None:
        known = ", ".join(shipped_names(kind))
        raise ConfigError(
            f"{where}: {kind[:-1]} {value!r}: no such file and no shipped one (shipped: {known})"
        )
    return shipped


def _inputs(
    name: str, declared: Any, implementation: registry.Implementation, where: str
) -> dict[str, str]:
    if declared is None:
        declared = list(implementation.inputs)
    if isinstance(declared, list) and all(isinstance(item, str) for item in declared):
        declared = {item: item for item in declared}
    if not isinstance(declared, dict) or not all(isinstance(v, str) for v in declared.values()):
        raise ConfigError(
            f"{where}: node {name!r}: 'inputs' is a list of names or {{slot: source}}"
        )
    missing = [slot for slot in implementation.inputs if slot not in declared]
    extra = [slot for slot in declared if slot not in implementation.inputs]
    if missing or extra:
        wanted = ", ".join(implementation.inputs)
        problem = f"missing input {missing[0]!r}" if missing else f"unexpected input {extra[0]!r}"
        raise ConfigError(
            f"{where}: node {name!r}: {problem} ({implementation.ident} takes {wanted})"
        )
    return dict(declared)


def _is_number(value: Any) -> bool:
    """An int or a finite float: NaN and infinity are no value a param can take."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_bounds(
    value: Any, implementation: registry.Implementation, param: str, name: str, where: str
) -> None:
    """A ConfigError when a number in ``value`` lies outside the param's bounds."""
    low, high = registry.param_bounds(implementation, param)
    for number in registry.numbers_in(value):
        if isinstance(number, int) and abs(number) > registry.C_INT_MAX:
            raise ConfigError(f"{where}: param {name}: {number} is too large for an integer")
        if abs(number) > MAX_PARAM_NUMBER:
            raise ConfigError(
                f"{where}: param {name}: {number!r} is too large (any param is at most"
                f" {MAX_PARAM_NUMBER:g} either side of 0)"
            )
        if (low is not None and number < low) or (high is not None and number > high):
            allowed = registry.bounds_phrase((low, high))
            raise ConfigError(f"{where}: param {name} must be {allowed}, got {number!r}")


def choice_name(choice: Any) -> str:
    """A choice as a user reads it: ``float`` in a param's choices stands for any number."""
    return "a number" if choice is float else str(choice)


def _checked(value: Any, default: Any, name: str, where: str) -> Any:
    """``value`` converted to the type of ``default``, recursively for lists and mappings."""
    expected = type(default)
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = _is_number(value)
        value = float(value) if ok else value
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, list):
        ok = isinstance(value, list)
        if ok and default:
            value = [
                _checked_item(item, default[0], f"{name}[{i}]", where)
                for i, item in enumerate(value)
            ]
    elif isinstance(default, dict):
        ok = isinstance(value, dict)
        if ok and default:
            sample = next(iter(default.values()))
            value = {
                k: _checked(v, default.get(k, sample), f"{name}.{k}", where)
                for k, v in value.items()
            }
    else:
        ok = isinstance(value, expected)
    if not ok:
        shown = "null" if value is None else f"{value!r}"
        raise ConfigError(f"{where}: param {name} must be {_type_name(default)}, got {shown}")
    return value


def _checked_item(item: Any, template: Any, name: str, where: str) -> Any:
    """A list param's item; when the template is a row (a list), position by position."""
    if not isinstance(template, list):
        return _checked(item, template, name, where)
    if not isinstance(item, list) or len(item) != len(template):
        raise ConfigError(
            f"{where}: param {name} must be a list of {len(template)} like {template}"
        )
    return [
        _checked(v, t, f"{name}[{i}]", where)
        for i, (v, t) in enumerate(zip(item, template, strict=True))
    ]


def _type_name(default: Any) -> str:
    if isinstance(default, list):
        return "a list"
    if isinstance(default, dict):
        return "a mapping"
    return {bool: "true or false", float: "a number", int: "an integer", str: "a string"}.get(
        type(default), type(default).__name__
    )
