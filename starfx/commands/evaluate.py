"""``starfx eval NAME``: one of the evaluations of ``starfx.evaluation``; each module owns its
arguments (``add_arguments(parser)``) and runs them (``run(args) -> exit code``), and is
imported only when it runs."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from starfx.commands.options import Parser
from starfx.errors import ConfigError

EVALUATIONS = ("depth", "highlights", "real", "lightmodel", "bench")


def _summary(name: str) -> str:
    """The first line of the evaluation module's docstring, read from its file: importing it
    (or its package) would import numpy and more for every command."""
    path = Path(__file__).parents[1] / "evaluation" / f"{name}.py"
    with open(path, encoding="utf-8") as source:
        first = source.readline()
    return first.strip().removeprefix('"""').removesuffix('"""').strip() or name


EXAMPLES = "\n".join(
    [
        "evaluations (starfx eval NAME --help for each one's options):",
        *(f"  {name:<12} {_summary(name)}" for name in EVALUATIONS),
        "",
        "examples:",
        "  starfx eval depth",
        "  starfx eval bench --quick",
    ]
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("evaluation", choices=EVALUATIONS, help="the evaluation to run")
    parser.add_argument(
        "arguments", nargs=argparse.REMAINDER, help="its own options (see NAME --help)"
    )


def main(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(f"starfx.evaluation.{args.evaluation}")
    except ModuleNotFoundError as error:
        raise ConfigError(
            f"starfx eval {args.evaluation} needs {error.name}: pip install 'starfx[eval]'"
        ) from error
    parser = Parser(prog=f"starfx eval {args.evaluation}", description=_summary(args.evaluation))
    module.add_arguments(parser)
    return module.run(parser.parse_args(args.arguments))
