"""``starfx list [STAGE[/IMPL]]``: what a pipeline may name."""

from __future__ import annotations

import inspect

import yaml

from starfx.engine import registry
from starfx.engine.artifacts import to_json
from starfx.engine.pipeline import choice_name
from starfx.engine.resources import shipped_names
from starfx.errors import EXIT_OK


def list_shipped(target: str | None) -> int:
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
        value = yaml.safe_dump(to_json(default), default_flow_style=True).strip()
        value = value.removesuffix("\n...").strip()
        notes = []
        if param in implementation.choices:
            choices = implementation.choices[param]
            notes.append(f"one of {', '.join(map(choice_name, choices))}")
        if registry.numbers_in(default) and param not in implementation.files:
            notes.append(registry.bounds_phrase(registry.param_bounds(implementation, param)))
        if param in implementation.files:
            notes.append(f"a file, or a shipped {implementation.files[param][:-1]}")
        print(f"    {param}: {value}" + (f"  # {'; '.join(notes)}" if notes else ""))
    outputs = (f"{name} ({kind})" for name, kind in implementation.outputs.items())
    print(f"  outputs: {', '.join(outputs)}")
