"""What a pipeline may name: stage implementations registered under ``stage/name``.

An implementation is a plain function. Its positional parameters are its input slots, each named
after the stage that feeds it (``features``, ``calibration``, ...) or after a pair image (``base``,
``match``); its keyword-only parameters, all with defaults, are its params. Third-party packages
add implementations by exposing a module in the ``starfx.stages`` entry-point group; importing the
module registers what it decorates.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from importlib.metadata import entry_points
from typing import Any

from starfx.errors import ConfigError

PAIR_SOURCES = ("base", "match")
ARTIFACT_KINDS = ("image", "map", "preview", "table", "array")
ENTRY_POINT_GROUP = "starfx.stages"
# A file param of a kind here may instead be an inline node of this stage (no inputs; its
# "image" output stands in for the file), e.g. a texture made by a generator.
GENERATOR_STAGES = {"textures": "texture"}


@dataclass(frozen=True)
class Implementation:
    stage: str
    name: str
    function: Callable[..., dict[str, Any]]
    inputs: tuple[str, ...]
    outputs: Mapping[str, str]  # artifact name -> kind
    defaults: Mapping[str, Any]
    files: Mapping[str, str]  # param naming a file -> shipped kind ("textures")
    choices: Mapping[str, tuple]  # param -> the values it may take

    @property
    def ident(self) -> str:
        return f"{self.stage}/{self.name}"

    @property
    def code_version(self) -> str:
        """Hash of the source of the defining module and of the starfx modules it uses."""
        return module_code_hash(self.function.__module__)


_REGISTRY: dict[tuple[str, str], Implementation] = {}


def implementation(
    stage: str,
    name: str,
    *,
    outputs: Mapping[str, str],
    files: Mapping[str, str] | None = None,
    choices: Mapping[str, tuple] | None = None,
):
    """Register a function as the implementation ``stage/name`` producing ``outputs``.

    A param listed in ``files`` names an image file (a path, or a shipped name of that kind), or
    is an inline generator node (``GENERATOR_STAGES``): the engine resolves it, keys the cache on
    the file's content (or the generator's key) and hands the function the pixels in its place.
    A param listed in ``choices`` may take only the values given there.
    """

    def register(function: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
        inputs: list[str] = []
        defaults: dict[str, Any] = {}
        for parameter in inspect.signature(function).parameters.values():
            if parameter.kind is inspect.Parameter.KEYWORD_ONLY:
                if parameter.default is inspect.Parameter.empty:
                    raise TypeError(
                        f"{function.__qualname__}: param {parameter.name!r} needs a default"
                    )
                defaults[parameter.name] = parameter.default
            else:
                inputs.append(parameter.name)
        unknown_kinds = set(outputs.values()) - set(ARTIFACT_KINDS)
        if unknown_kinds:
            raise TypeError(
                f"{function.__qualname__}: unknown artifact kinds {sorted(unknown_kinds)}"
            )
        _REGISTRY[(stage, name)] = Implementation(
            stage,
            name,
            function,
            tuple(inputs),
            dict(outputs),
            defaults,
            dict(files or {}),
            dict(choices or {}),
        )
        return function

    return register


def lookup(stage: str, name: str) -> Implementation:
    load_all()
    if not any(known_stage == stage for known_stage, _ in _REGISTRY):
        raise ConfigError(f"unknown stage {stage!r} (known: {', '.join(sorted(stages()))})")
    if (stage, name) not in _REGISTRY:
        known = ", ".join(stages()[stage])
        raise ConfigError(f"unknown implementation {name!r} of stage {stage!r} (known: {known})")
    return _REGISTRY[(stage, name)]


def stages() -> dict[str, list[str]]:
    """Stage name -> sorted implementation names."""
    load_all()
    table: dict[str, list[str]] = {}
    for stage, name in sorted(_REGISTRY):
        table.setdefault(stage, []).append(name)
    return table


@cache
def load_all() -> None:
    """Import the built-in stages and every plugin module of the entry-point group."""
    importlib.import_module("starfx.stages")
    for entry_point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            entry_point.load()
        except Exception as error:  # a broken plugin must name itself, not crash the run
            raise ConfigError(
                f"plugin {entry_point.name!r} ({entry_point.value}): {error}"
            ) from error


@cache
def module_code_hash(module_name: str) -> str:
    """Hash of a module's source and of the sources of the starfx modules it uses."""
    module = importlib.import_module(module_name)
    used = {module_name}
    for value in vars(module).values():
        used_name = value.__name__ if inspect.ismodule(value) else getattr(value, "__module__", "")
        if isinstance(used_name, str) and used_name.startswith("starfx.") and used_name != __name__:
            used.add(used_name)
    digest = hashlib.sha256()
    for name in sorted(used):
        digest.update(name.encode() + b"\0" + inspect.getsource(sys.modules[name]).encode())
    return digest.hexdigest()
