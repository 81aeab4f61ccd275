"""``starfx graph``: a pipeline's graph, as text or Graphviz dot."""

from __future__ import annotations

import argparse

from starfx.commands import options
from starfx.engine.graph.pipeline import load_pipeline
from starfx.errors import EXIT_OK
from starfx.report import graph as graphs

EXAMPLES = """examples:
  starfx graph -p star-filter
  starfx graph --dot | dot -Tsvg > graph.svg"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_pipeline_option(parser)
    options.add_set_option(parser, ", in every pipeline")
    parser.add_argument("--dot", action="store_true", help="Graphviz dot (| dot -Tsvg)")


def main(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    print(graphs.graph_dot(pipeline) if args.dot else graphs.graph_text(pipeline), end="")
    return EXIT_OK
