"""``starfx graph``: the pipeline's DAG as text and as Graphviz dot."""

from __future__ import annotations

import re
import subprocess
import sys

from starfx.engine.graph.pipeline import load_pipeline


def graph(*args: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "starfx", "graph", *args], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_text_names_every_node_its_implementation_inputs_and_params():
    pipeline = load_pipeline("default", ["calibration.impl=hartley"])
    text = graph("--set", "calibration.impl=hartley")
    blocks = {block.splitlines()[0]: block for block in text.split("\n\n")[1:]}
    assert list(blocks) == [
        f"{n}  ({node.stage}/{node.impl})" for n, node in pipeline.nodes.items()
    ]
    assert "calibration  (calibration/hartley)" in blocks
    for name, node in pipeline.nodes.items():
        lines = blocks[f"{name}  ({node.stage}/{node.impl})"].splitlines()
        assert lines[1] == f"  <- {', '.join(node.inputs.values())}"
        assert {line.split(" = ")[0].strip() for line in lines if " = " in line} == set(node.params)


def test_dot_has_one_edge_per_input_and_a_note_per_file_param():
    pipeline = load_pipeline("default")
    dot = graph("--dot")
    assert dot.startswith('digraph "default" {') and dot.rstrip().endswith("}")
    edges = set(re.findall(r'^  "([\w.]+)" -> "(\w+)"', dot, re.MULTILINE))
    expected = {
        (source, name) for name, node in pipeline.nodes.items() for source in node.inputs.values()
    }
    expected |= {
        (f"{name}.{param}", name) for name, node in pipeline.nodes.items() for param in node.files
    }
    assert edges == expected
    assert 'shape=note, label="texture: aperture-6' in dot
