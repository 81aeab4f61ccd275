"""``starfx inspect`` and ``starfx graph``: a run's nodes, a pipeline's graph."""

from __future__ import annotations

import argparse
import json

from starfx.api import read_manifest
from starfx.engine.graph.pipeline import load_pipeline
from starfx.errors import EXIT_OK
from starfx.report import graph as graphs
from starfx.report import inspection


def inspect(args: argparse.Namespace) -> int:
    manifest = read_manifest(args.manifest)
    if args.json:
        print(json.dumps(inspection.as_document(manifest, args.node, args.explain), indent=1))
    elif args.explain:
        print(inspection.explain(manifest), end="")
    elif args.node:
        print(inspection.node_detail(manifest, args.node), end="")
    else:
        print(inspection.node_table(manifest), end="")
    return EXIT_OK


def graph(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    print(graphs.graph_dot(pipeline) if args.dot else graphs.graph_text(pipeline), end="")
    return EXIT_OK
