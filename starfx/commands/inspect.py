"""``starfx inspect OUT/NAME.json``: a run's nodes, their keys, cache hits and artifacts, and
why each was computed."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from starfx.api import read_manifest
from starfx.errors import EXIT_OK
from starfx.report import inspection

EXAMPLES = """examples:
  starfx inspect out/NAME.json             every node: key, cached or computed, seconds
  starfx inspect out/NAME.json filtering   one node in full, with its files in the cache
  starfx inspect out/NAME.json --explain   why each node was recomputed
  starfx inspect out/NAME.json --json"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("manifest", type=Path, help="OUT/NAME.json")
    parser.add_argument("node", nargs="?", help="show this node in full")
    parser.add_argument(
        "--explain",
        action="store_true",
        help="why each recomputed node was recomputed, since the previous run into OUT",
    )
    parser.add_argument("--json", action="store_true", help="the same as JSON")


def main(args: argparse.Namespace) -> int:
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
