"""The YAML that users write (pipelines, per-pair overrides, labels), read one way.

Safe YAML with YAML 1.2's numbers (``3e4`` is a float), duplicate keys refused, the line of
every mapping key remembered, aliases of aliases refused before they expand to billions, and
documents nested deeper than ``MAX_NESTING_DEPTH`` refused before they are built. The file is
read by ``starfx.engine.imaging.userfiles`` (regular files of a bounded size only). Every
problem is one ``ConfigError`` line naming the file and, where known, the line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from starfx.engine.imaging.userfiles import MAX_NESTING_DEPTH, read_user_text
from starfx.errors import ConfigError

MAX_VALUES = 100_000  # a pipeline has a few hundred; YAML aliases can nest to billions


class _LineLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """Safe YAML (libyaml's parser when PyYAML has it: 10 x faster) that remembers the line
    of every mapping key and refuses duplicate keys."""


class LinedDict(dict):
    """A mapping read from YAML, with ``lines``: key -> its line in the file."""

    lines: dict[str, int]


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> LinedDict:
    mapping = LinedDict()
    mapping.lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if key in mapping:
            raise ConfigError(f"{loader.name}:{line}: duplicate key {key!r}")
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.lines[key] = line
    return mapping


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# YAML 1.2's floats, which 1.1 (PyYAML's) reads as strings: 3e4, 1E-3, 5.e2 (no dot needed).
_LineLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def parse_yaml(text: str, name: str) -> Any:
    """A YAML document in this dialect; its problems raise ``yaml.YAMLError`` (a duplicate key
    or nesting past ``MAX_NESTING_DEPTH``: ``ConfigError`` naming ``name`` and the line)."""
    _check_depth(text, name)
    loader = _LineLoader(text)
    loader.name = name
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _check_depth(text: str, name: str) -> None:
    """Refuse a document nested deeper than ``MAX_NESTING_DEPTH`` from its parse events,
    before building it (which recurses once per level)."""
    loader = _LineLoader(text)
    depth = 0
    try:
        while loader.check_event():
            event = loader.get_event()
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                depth += 1
                if depth > MAX_NESTING_DEPTH:
                    raise ConfigError(
                        f"{name}:{event.start_mark.line + 1}: nested deeper than"
                        f" {MAX_NESTING_DEPTH} levels, the most starfx reads"
                    )
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                depth -= 1
    finally:
        loader.dispose()


def expanded_size(value: Any, budget: int = MAX_VALUES) -> int:
    """How many values ``value`` holds once its aliases are expanded, counted up to just past
    ``budget`` (so an alias bomb costs ``budget`` steps, not billions)."""
    count, todo = 0, [value]
    while todo and count <= budget:
        item = todo.pop()
        count += 1
        if isinstance(item, dict):
            todo.extend(item.values())
        elif isinstance(item, list):
            todo.extend(item)
    return count


def read_yaml(path: Path, what: str, missing_ok: bool = False) -> Any:
    """The document in ``path``, ``what`` it is named in errors ("pipeline", "overrides", ...);
    None for a missing file if ``missing_ok``. Any problem is one ConfigError line naming the
    file."""
    try:
        text = read_user_text(path, what)
    except FileNotFoundError as error:
        if missing_ok:
            return None
        raise ConfigError(f"{path}: cannot read the {what} ({error.strerror})") from None
    except OSError as error:
        raise ConfigError(f"{path}: cannot read the {what} ({error.strerror or error})") from None
    try:
        document = parse_yaml(text, str(path))
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        line = f":{mark.line + 1}" if mark else ""
        problem = error.problem or error.context
        raise ConfigError(f"{path}{line}: invalid YAML in the {what}: {problem}") from None
    except yaml.YAMLError as error:
        problem = " ".join(str(error).split())
        raise ConfigError(f"{path}: invalid YAML in the {what}: {problem}") from None
    if expanded_size(document) > MAX_VALUES:
        raise ConfigError(f"{path}: the {what} expands to over {MAX_VALUES} values (aliases?)")
    return document
