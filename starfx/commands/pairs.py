"""``starfx pairs SHOOT/``: which images pair, why, which run as lone shots and why, and which
are left out and why."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from starfx.commands import options
from starfx.engine.shoot.pairs import discover_pairs
from starfx.errors import EXIT_OK

EXAMPLES = """examples:
  starfx pairs SHOOT/            each pair with why (names, folder, pairs.csv, capture time),
                                 each lone shot with why it paired with nothing
  starfx pairs SHOOT/ --json"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", type=Path, help="folders or images")
    options.add_lone_option(parser)
    parser.add_argument("--json", action="store_true", help="the same as JSON")


def main(args: argparse.Namespace) -> int:
    discovery = discover_pairs(args.inputs, args.lone_shots)
    if args.json:
        document = {
            "pairs": [
                {
                    "name": pair.name,
                    "base": str(pair.base),
                    "match": None if pair.lone else str(pair.match),
                    "lone": pair.lone,
                    "reason": pair.reason,
                }
                for pair in discovery.pairs
            ],
            "skipped": {str(image): why for image, why in discovery.unpaired.items()},
            "unreadable": discovery.unreadable,
        }
        print(json.dumps(document, indent=1))
        return EXIT_OK
    width = max(len(pair.name) for pair in discovery.pairs)
    for pair in discovery.pairs:
        if pair.lone:
            print(f"{pair.name:<{width}}  {pair.base}  ({pair.reason})")
            continue
        match = pair.match.name if pair.match.parent == pair.base.parent else pair.match
        print(f"{pair.name:<{width}}  {pair.base} + {match}  ({pair.reason})")
    for image, why in discovery.unpaired.items():
        print(f"skipped {image}: {why}")
    for problem in discovery.unreadable:
        print(f"skipped {problem}")
    return EXIT_OK
