"""``starfx list [STAGE[/IMPL]]``: what a pipeline may name."""

from __future__ import annotations

import argparse
import inspect
import json
from typing import Any

import yaml

from starfx.engine.graph import registry
from starfx.engine.graph.nodes import choice_name
from starfx.engine.graph.resources import shipped_names
from starfx.engine.imaging import raw
from starfx.engine.store.artifacts import to_json
from starfx.errors import EXIT_OK

EXAMPLES = """examples:
  starfx list                    stages, implementations, pipelines, textures
  starfx list render             each render implementation's params and ranges
  starfx list highlights/lights
  starfx list --markdown > docs/parameters.md"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "target",
        nargs="?",
        metavar="STAGE[/IMPL]",
        help="also each implementation's inputs, params with their defaults, and outputs",
    )
    parser.add_argument(
        "--markdown",
        action="store_true",
        help="every implementation's params as the Markdown of docs/parameters.md",
    )
    parser.add_argument("--json", action="store_true", help="everything it lists, as JSON")


def main(args: argparse.Namespace) -> int:
    return list_shipped(args.target, args.markdown, args.json)


def list_shipped(target: str | None, markdown: bool = False, as_json: bool = False) -> int:
    if markdown:
        print(parameters_markdown(), end="")
        return EXIT_OK
    if as_json:
        print(json.dumps(registry_document(), indent=1))
        return EXIT_OK
    if target is not None:
        stage, _, name = target.partition("/")
        # An unknown stage has no names; looking up "" in it is the error that lists the known.
        names = [name] if name else registry.stages().get(stage, [""])
        for implementation in [registry.lookup(stage, name) for name in names]:
            describe(implementation)
        return EXIT_OK
    for stage, names in registry.stages().items():
        print(f"stage {stage}: {', '.join(names)}")
    print(f"pipelines: {', '.join(shipped_names('pipelines'))}")
    print(f"textures: {', '.join(shipped_names('textures'))}")
    return EXIT_OK


def describe(implementation: registry.Implementation) -> None:
    """An implementation as a pipeline names it: its inputs, params (YAML values, as in a
    pipeline file) and outputs."""
    summary = (inspect.getdoc(implementation.function) or "").split("\n\n")[0]
    print(f"{implementation.ident}: {' '.join(summary.split())}")
    print(f"  inputs: {', '.join(implementation.inputs) or '-'}")
    print("  params:" if implementation.defaults else "  params: -")
    for param, default in implementation.defaults.items():
        value = _yaml(default)
        notes = _allowed(implementation, param)
        print(f"    {param}: {value}" + (f"  # {'; '.join(notes)}" if notes else ""))
        if param in implementation.descriptions:
            print(f"      {implementation.descriptions[param]}")
    outputs = (f"{name} ({kind})" for name, kind in implementation.outputs.items())
    print(f"  outputs: {', '.join(outputs)}")


def _yaml(value: object) -> str:
    """A value as a pipeline file writes it, on one line."""
    return yaml.safe_dump(to_json(value), default_flow_style=True).strip().removesuffix("\n...")


def _allowed(implementation: registry.Implementation, param: str) -> list[str]:
    """What values ``param`` takes: its choices, its range, or a file."""
    notes = []
    default = implementation.defaults[param]
    choices = implementation.choices.get(param)
    if choices is not None:
        notes.append(f"one of {', '.join(map(choice_name, choices))}")
    numbers_chosen = choices is not None and float not in choices
    if registry.numbers_in(default) and param not in implementation.files and not numbers_chosen:
        notes.append(registry.bounds_phrase(registry.param_bounds(implementation, param)))
    if param in implementation.files:
        notes.append(f"a file, or a shipped {implementation.files[param][:-1]}")
    return notes


_DECODE_HELP = {
    "demosaic": "LibRaw's demosaic: AHD (adaptive homogeneity), AAHD, DCB, DHT, PPG, VNG, or"
    " bilinear (LINEAR)",
    "white_balance": "camera: as shot; daylight: LibRaw's daylight multipliers; auto: grey world",
}


def parameters_markdown() -> str:
    """docs/parameters.md: every stage, implementation and param of starfx's own (plugins
    document theirs), from the registrations."""
    lines = [
        "# Parameters",
        "",
        "Every stage's implementations and their params: default, the values they take, and",
        "what they do. Generated from the stages' registrations by `starfx list --markdown`",
        "(`tests/test_usability.py` checks it is current). A pipeline file sets a param under",
        "its node's `params`; `--set NODE.PARAM=VALUE` sets one for a run.",
    ]
    lines += [
        "",
        "## decode",
        "",
        "How a camera RAW photo is decoded (a pipeline's top-level `decode` mapping, or",
        "`--set decode.PARAM=VALUE`); a RAW pair's keys hold them. Other photos ignore them.",
        "",
        "| param | default | takes | what it does |",
        "|---|---|---|---|",
    ]
    for param, choices in raw.DECODE_CHOICES.items():
        takes = f"one of {', '.join(choices)}"
        lines.append(
            f"| `{param}` | `{raw.DECODE_DEFAULTS[param]}` | {takes} | {_DECODE_HELP[param]} |"
        )
    for stage, names in registry.stages().items():
        own = [
            registry.lookup(stage, name)
            for name in names
            if registry.lookup(stage, name).function.__module__.startswith("starfx.")
        ]
        if own:
            lines += ["", f"## {stage}"]
        for implementation in own:
            summary = (inspect.getdoc(implementation.function) or "").split("\n\n")[0]
            lines += ["", f"### {implementation.ident}", "", " ".join(summary.split())]
            if not implementation.defaults:
                lines += ["", "No params."]
                continue
            lines += ["", "| param | default | takes | what it does |", "|---|---|---|---|"]
            for param, default in implementation.defaults.items():
                takes = "; ".join(_allowed(implementation, param)) or "a word"
                described = implementation.descriptions.get(param, "")
                lines.append(f"| `{param}` | `{_yaml(default)}` | {takes} | {described} |")
    return "\n".join(lines) + "\n"


def registry_document() -> dict[str, Any]:
    """``starfx list --json``: every stage's implementations (inputs, outputs, each param's
    default, the values it takes and what it does), and the shipped pipelines and textures."""
    stages = {
        stage: {
            name: {
                "inputs": list(implementation.inputs),
                "outputs": dict(implementation.outputs),
                "params": {
                    param: {
                        "default": to_json(default),
                        "takes": _allowed(implementation, param),
                        "description": implementation.descriptions.get(param, ""),
                    }
                    for param, default in implementation.defaults.items()
                },
            }
            for name in names
            for implementation in [registry.lookup(stage, name)]
        }
        for stage, names in registry.stages().items()
    }
    return {
        "stages": stages,
        "decode": {
            param: {"default": raw.DECODE_DEFAULTS[param], "takes": list(choices)}
            for param, choices in raw.DECODE_CHOICES.items()
        },
        "pipelines": shipped_names("pipelines"),
        "textures": shipped_names("textures"),
    }
