"""``starfx graph``: a pipeline's DAG as text, or as Graphviz dot."""

from __future__ import annotations

import json
from pathlib import Path

from starfx.engine.graph.nodes import Node
from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.graph.registry import PAIR_SOURCES


def graph_text(pipeline: Pipeline) -> str:
    """One block per node in graph order: its implementation, its inputs, its params."""
    lines = [f"pipeline {pipeline.path}", "base, match: the pair's images"]
    for name, node in pipeline.nodes.items():
        consumers = pipeline.consumers(name)
        lines.append("")
        lines.append(f"{name}  ({node.stage}/{node.impl})")
        lines.append(f"  <- {', '.join(_input_labels(node))}")
        if consumers:
            lines.append(f"  -> {', '.join(consumers)}")
        for param, value in node.params.items():
            lines.append(f"  {param} = {_param_text(node, param, value)}")
    return "\n".join(lines) + "\n"


def graph_dot(pipeline: Pipeline) -> str:
    """Graphviz dot: pair images as ellipses, nodes as boxes, edges labelled by input slot
    where the slot is not the source's own name; file params as notes."""
    lines = [
        f"digraph {_quoted(pipeline.path.stem)} {{",
        "  rankdir=LR;",
        '  node [fontname="Helvetica", fontsize=11];',
    ]
    for source in PAIR_SOURCES:
        lines.append(f"  {_quoted(source)} [shape=ellipse, label={_quoted(source + ' image')}];")
    for name, node in pipeline.nodes.items():
        label = f'"{_escaped(name)}\\n{_escaped(f"{node.stage}/{node.impl}")}"'
        lines.append(f"  {_quoted(name)} [shape=box, style=rounded, label={label}];")
        for slot, source in node.inputs.items():
            attributes = f" [label={_quoted(slot)}]" if slot != source else ""
            lines.append(f"  {_quoted(source)} -> {_quoted(name)}{attributes};")
        for param in node.files:
            note = f"{name}.{param}"
            text = f"{param}: {_param_text(node, param, node.params[param])}"
            lines.append(f"  {_quoted(note)} [shape=note, label={_quoted(text)}];")
            lines.append(f"  {_quoted(note)} -> {_quoted(name)} [style=dashed];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _input_labels(node: Node) -> list[str]:
    return [
        source if slot == source else f"{source} (as {slot})"
        for slot, source in node.inputs.items()
    ]


def _param_text(node: Node, param: str, value: object) -> str:
    target = node.files.get(param)
    if isinstance(target, Path):
        return f"{value} ({target})" if str(value) != str(target) else str(target)
    if isinstance(target, Node):
        return f"made by {target.stage}/{target.impl} {json.dumps(target.params)}"
    return json.dumps(value)


def _quoted(text: str) -> str:
    return f'"{_escaped(text)}"'


def _escaped(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"')
