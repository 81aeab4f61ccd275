"""What a pipeline may name: stage implementations registered under ``stage/name``.

An implementation is a plain function. Its positional parameters are its input slots, each named
after the stage that feeds it (``features``, ``calibration``, ...) or after a pair image (``base``,
``match``); its keyword-only parameters, all with defaults, are its params. Third-party packages
add implementations by exposing a module in the ``starfx.stages`` entry-point group; importing the
module registers what it decorates.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from starfx.engine.graph.codeversion import (
    code_and_data_hash,
    installed_entry_points,
    library_versions,
)
from starfx.errors import ConfigError, did_you_mean

PAIR_SOURCES = ("base", "match")
ARTIFACT_KINDS = ("image", "map", "preview", "table", "array")
ENTRY_POINT_GROUP = "starfx.stages"
ENGINE_NODES = "starfx.engine.graph.overrides"  # the engine's own implementations (light edits)
# The paper's stages that find depth from the two views: a lone shot (no match) has no use for
# what they show. Then the look stages, which find, colour, size and draw the stars.
DEPTH_STAGES = ("features", "calibration", "disparity", "filtering")
LOOK_STAGES = ("highlights", "color", "luminance", "render")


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
    bounds: Mapping[str, Bounds]  # param -> (lowest, highest) of each number in it
    descriptions: Mapping[str, str]  # param -> what it does, with its unit, in one line
    captions: Mapping[str, str]  # preview artifact -> what it shows
    highlight_records: bool  # its "records" hold one row per highlight, for the manifest
    editable_lights: bool  # its records are the photo's lights, which a pair's light edits change
    generates: str | None  # the file kind ("textures") its "image" may stand in for
    data: tuple[Path, ...]  # files of the package its results depend on (a fitted model)

    @property
    def ident(self) -> str:
        return f"{self.stage}/{self.name}"

    @property
    def code_version(self) -> str:
        """Hash of the code of its module and of the modules it uses, and of its ``data``
        files (``code_and_data_hash``)."""
        return code_and_data_hash(self.function.__module__, self.data)

    @property
    def libraries(self) -> dict[str, str]:
        """Versions of Python and of the libraries the code uses (``library_versions``)."""
        return dict(library_versions(self.function.__module__))


Bounds = tuple[float | None, float | None]  # inclusive; None: no limit on that side
DEFAULT_BOUNDS: Bounds = (0.0, None)  # sizes, counts, thresholds, weights: none is negative
C_INT_MAX = 2**31 - 1  # an integer param reaches OpenCV and NumPy as a C int


@dataclass(frozen=True)
class Param:
    """A stage param's facts, declared once as its default in the stage function's signature
    (``param``): from them come the pipeline's checks, ``starfx list``, ``docs/parameters.md``,
    the tune page's controls and ``starfx texture make``'s flags."""

    default: Any
    text: str = ""  # what it does, in one line
    unit: str = ""  # px, deg, ...: what its numbers count
    bounds: Bounds | None = None  # the range each number in it lies in (DEFAULT_BOUNDS if None)
    choices: tuple | None = None  # the only values it may take (``float``: any number too)

    @property
    def described(self) -> str:
        """Its text, with its unit."""
        return f"{self.text} ({self.unit})" if self.unit else self.text


def param(
    default: Any,
    text: str,
    *,
    unit: str = "",
    bounds: Bounds | None = None,
    choices: tuple | None = None,
) -> Any:
    """A param's spec as its default in a stage's signature (as ``dataclasses.field``):
    ``blades: int = param(6, "iris blades", bounds=(3, 64))``."""
    return Param(default, text, unit, bounds, choices)


def param_bounds(implementation: Implementation, param: str) -> Bounds:
    """The range each number of ``param`` must lie in (``DEFAULT_BOUNDS`` unless declared)."""
    return implementation.bounds.get(param, DEFAULT_BOUNDS)


def numbers_in(value: Any) -> list[int | float]:
    """Every number in a param's value, in its lists and mappings too (not its words)."""
    if isinstance(value, bool):
        return []
    if isinstance(value, (int, float)):
        return [value]
    if isinstance(value, list | tuple):
        return [number for item in value for number in numbers_in(item)]
    if isinstance(value, dict):
        return [number for item in value.values() for number in numbers_in(item)]
    return []


def bounds_phrase(bounds: Bounds) -> str:
    """``between 0 and 1``, ``at least 8``, ``at most 3`` or ``any number``."""
    low, high = bounds
    if low is not None and high is not None:
        return f"between {low:g} and {high:g}"
    if low is not None:
        return f"at least {low:g}"
    return f"at most {high:g}" if high is not None else "any number"


_REGISTRY: dict[tuple[str, str], Implementation] = {}


def implementation(
    stage: str,
    name: str,
    *,
    outputs: Mapping[str, str],
    files: Mapping[str, str] | None = None,
    captions: Mapping[str, str] | None = None,
    highlight_records: bool = False,
    editable_lights: bool = False,
    generates: str | None = None,
    data: tuple[Path, ...] = (),
):
    """Register a function as the implementation ``stage/name`` producing ``outputs``.

    A param listed in ``files`` names an image file (a path, or a shipped name of that kind), or
    is an inline node of the stage that ``generates`` that kind (``generator_stage``): the
    engine resolves it, keys the cache on the file's content (or the generator's key) and hands
    the function the pixels in its place. Each keyword-only param's default is its ``param``
    spec (its default, text, unit, bounds or choices), the one place those are declared.
    ``captions``
    say what each preview shows (contact sheets, compare pages). With ``highlight_records``,
    the rows of its ``records`` output, one per highlight, join the manifest's ``highlights``
    (merged in graph order); with ``editable_lights``, they are the photo's lights, and a pair's
    light edits (its overrides file's) run as a node after it (``overrides.with_light_edits``).
    ``data`` names the files besides its code that its results depend
    on (a fitted model): their bytes are in its cache key.
    """

    def register(function: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
        inputs: list[str] = []
        specs: dict[str, Param] = {}
        for parameter in inspect.signature(function).parameters.values():
            if parameter.kind is inspect.Parameter.KEYWORD_ONLY:
                if parameter.default is inspect.Parameter.empty:
                    raise TypeError(
                        f"{function.__qualname__}: param {parameter.name!r} needs a default"
                    )
                spec = parameter.default
                specs[parameter.name] = spec if isinstance(spec, Param) else Param(spec)
            else:
                inputs.append(parameter.name)
        defaults = {name: spec.default for name, spec in specs.items()}
        # called directly (tests, notebooks), the function sees plain defaults, not the specs
        function.__kwdefaults__ = dict(defaults)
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
            {name: spec.choices for name, spec in specs.items() if spec.choices is not None},
            {name: spec.bounds for name, spec in specs.items() if spec.bounds is not None},
            {name: spec.described for name, spec in specs.items() if spec.text},
            dict(captions or {}),
            highlight_records,
            editable_lights,
            generates,
            tuple(data),
        )
        return function

    return register


def lookup(stage: str, name: str) -> Implementation:
    load_all()
    if not any(known_stage == stage for known_stage, _ in _REGISTRY):
        known = sorted(stages())
        raise ConfigError(
            f"unknown stage {stage!r}{did_you_mean(stage, known)} (known: {', '.join(known)})"
        )
    if (stage, name) not in _REGISTRY:
        known = stages()[stage]
        raise ConfigError(
            f"unknown implementation {name!r} of stage {stage!r}{did_you_mean(name, known)}"
            f" (known: {', '.join(known)})"
        )
    return _REGISTRY[(stage, name)]


def stages() -> dict[str, list[str]]:
    """Stage name -> sorted implementation names."""
    load_all()
    table: dict[str, list[str]] = {}
    for stage, name in sorted(_REGISTRY):
        table.setdefault(stage, []).append(name)
    return table


def generator_stage(kind: str) -> str:
    """The stage whose implementations make images of file kind ``kind`` (``textures``)."""
    load_all()
    for (stage, _), registered in sorted(_REGISTRY.items()):
        if registered.generates == kind:
            return stage
    raise ConfigError(f"no stage generates {kind}")


@cache
def load_all() -> None:
    """Import every module of the entry-point group: the built-in stages (``starfx.stages``,
    registered by starfx's own package metadata) and the plugins."""
    importlib.import_module(ENGINE_NODES)
    for name, value in installed_entry_points(ENTRY_POINT_GROUP):
        try:
            _load_entry_point(value)
        except Exception as error:  # a broken plugin must name itself, not crash the run
            raise ConfigError(f"plugin {name!r} ({value}): {error}") from error
    if "starfx.stages" not in sys.modules:
        raise ConfigError(
            f"starfx's own stages are not in the {ENTRY_POINT_GROUP!r} entry points:"
            " its package metadata is missing or old; reinstall starfx (pip install .)"
        )


def _load_entry_point(value: str) -> Any:
    """What an entry point's ``module:attribute`` value names (a module alone: the module)."""
    module, _, attribute = value.partition(":")
    loaded = importlib.import_module(module.strip())
    for part in attribute.strip().split(".") if attribute.strip() else ():
        loaded = getattr(loaded, part)
    return loaded
