"""The ``starfx`` command line. Exit: 0 all pairs ok, 1 a pair failed, 2 usage or config error.

Building the parser imports nothing heavy; each command's module (``starfx.commands``, an
evaluation) is imported when that command runs, so ``starfx --version`` and ``--help`` are quick.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import os
import signal
import sys
import threading
from pathlib import Path

from starfx import __version__
from starfx.errors import (
    EXIT_OK,
    EXIT_PAIR_FAILED,
    EXIT_USAGE,
    ConfigError,
    OutputError,
    StarfxError,
)

__all__ = ["EXIT_OK", "EXIT_PAIR_FAILED", "EXIT_USAGE", "build_parser", "main"]

DEFAULT_MAX_MEGAPIXELS = 100.0
# Modules of starfx.evaluation, each with add_arguments(parser) and run(args) -> exit code.
EVALUATIONS = ("depth", "highlights", "real", "bench")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own exit code is already 2
        raise ConfigError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="starfx", description="Depth-aware star effects for night stereo pairs.")
    parser.add_argument("--version", action="version", version=f"starfx {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = commands.add_parser("run", help="render star effects for stereo pairs (or the demo)")
    run.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    run.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    run.add_argument("-o", "--out", type=Path, default=Path("starfx-out"), help="output folder")
    _add_batch_options(run)
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a param (or NODE.impl=NAME); repeatable",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_dry_run_options(run)
    run.add_argument(
        "--backend",
        choices=("loky", "dask"),
        default="loky",
        help="loky: local worker processes; dask: the cluster at --scheduler",
    )
    run.add_argument(
        "--scheduler",
        default=os.environ.get("STARFX_SCHEDULER"),
        metavar="tcp://HOST:PORT",
        help="dask scheduler (else $STARFX_SCHEDULER); cache and -o must be on shared storage",
    )

    listing = commands.add_parser(
        "list", help="stages, implementations, shipped pipelines and textures"
    )
    listing.add_argument(
        "target",
        nargs="?",
        metavar="STAGE[/IMPL]",
        help="also each implementation's inputs, params with their defaults, and outputs",
    )
    _add_report_commands(commands)

    cache = commands.add_parser("cache", help="look after the cache of node outputs")
    cache_commands = cache.add_subparsers(dest="cache_command", required=True, parser_class=_Parser)
    for name, help_text in (
        ("ls", "list the entries, least recently used first"),
        ("verify", "check every entry's files against their checksums"),
        ("gc", "remove least recently used entries down to --max-size"),
    ):
        sub = cache_commands.add_parser(name, help=help_text)
        sub.add_argument(
            "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
        )
        if name == "verify":
            sub.add_argument("--discard", action="store_true", help="remove damaged entries")
        if name == "gc":
            sub.add_argument("--max-size", required=True, type=_size_bytes, help="e.g. 500M, 20G")

    evaluate = commands.add_parser("eval", help="measure stages against scenes with known truth")
    evaluations = evaluate.add_subparsers(dest="evaluation", required=True, parser_class=_Parser)
    for name in EVALUATIONS:
        # Listed for --help; ``main`` hands its arguments to its module's own parser.
        evaluations.add_parser(name, help=_evaluation_summary(name))

    texture = commands.add_parser("texture", help="make star textures")
    texture_commands = texture.add_subparsers(dest="texture_command", required=True)
    make = texture_commands.add_parser(
        "make", help="write a diffraction star (or a star-filter star) as a 16-bit PNG, TIFF or EXR"
    )
    make.add_argument("--blades", type=int, default=6, help="aperture blades (odd N gives 2N rays)")
    make.add_argument("--roundness", type=float, default=0.0, help="blade curvature, 0 to 1")
    make.add_argument("--rotation", type=float, default=0.0, help="degrees, counter-clockwise")
    make.add_argument("--star-filter", type=int, metavar="POINTS", help="4, 6 or 8 point filter")
    make.add_argument("--gamma", type=float, default=0.3, help="tone: alpha = intensity ** gamma")
    make.add_argument(
        "--dispersion", type=float, default=0.0, help="0 to 1: spread of wavelengths (RGB if > 0)"
    )
    make.add_argument("--size", type=int, default=512, help="texture side in pixels")
    make.add_argument("-o", "--out", type=Path, required=True, help="file to write")
    make.add_argument("--preview", type=Path, help="also write an 8-bit PNG preview here")
    return parser


def _add_batch_options(parser: argparse.ArgumentParser) -> None:
    """The cache, core budget and size limit of a command that runs pairs (run, compare)."""
    parser.add_argument(
        "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
    )
    parser.add_argument(
        "-j",
        "--jobs",
        type=int,
        help=f"cores to use, one pair on each (default: all {os.cpu_count() or 1}; a single pair"
        " uses them all)",
    )
    parser.add_argument(
        "--max-megapixels",
        type=_positive_number,
        default=DEFAULT_MAX_MEGAPIXELS,
        help=f"refuse larger images (default {DEFAULT_MAX_MEGAPIXELS:g}: what 2 jobs fit in 24 GB)",
    )
    parser.add_argument(
        "--keep-decoded",
        action="store_true",
        help="also cache each base photo's decoded pixels: reruns of the image stages skip"
        " decoding it (about 60 ms per 4 MP PNG) for a cache one uncompressed photo larger",
    )


def _add_dry_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-n",
        "--dry-run",
        action="store_true",
        help="say per pair and node whether it would be computed or cached, and why; run nothing",
    )
    parser.add_argument(
        "--json", action="store_true", help="with --dry-run: print the verdicts as JSON"
    )


def main(argv: list[str] | None = None) -> int:
    # A terminated run ends as an interrupted one: its workers are stopped, nothing is half written.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        if argv[:1] == ["eval"] and argv[1:2] and argv[1] in EVALUATIONS:
            try:
                module = importlib.import_module(f"starfx.evaluation.{argv[1]}")
            except ModuleNotFoundError as error:
                raise ConfigError(
                    f"starfx eval {argv[1]} needs {error.name}: pip install 'starfx[eval]'"
                ) from error
            return module.run(_evaluation_parser(argv[1], module).parse_args(argv[2:]))
        args = build_parser().parse_args(argv)
        if args.command == "list":
            from starfx.commands.listing import list_shipped

            return list_shipped(args.target)
        if args.command == "texture":
            from starfx.commands.texture import make

            return make(args)
        if args.command == "cache":
            from starfx.commands.cache import cache

            return cache(args)
        if args.command in ("inspect", "graph"):
            from starfx.commands import report

            return getattr(report, args.command)(args)
        from starfx.commands import run

        return run.compare(args) if args.command == "compare" else run.run(args)
    except OutputError as error:  # a full disk, a folder turned read-only: not a usage error
        print(f"starfx: error: {error}", file=sys.stderr)
        return EXIT_PAIR_FAILED
    except StarfxError as error:
        print(f"starfx: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("starfx: interrupted", file=sys.stderr)
        return 130


def _terminated(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _evaluation_summary(name: str) -> str:
    """The first line of the evaluation module's docstring, read from its file: importing it
    (or its package) would import numpy and more for every command."""
    path = Path(__file__).with_name("evaluation") / f"{name}.py"
    with open(path, encoding="utf-8") as source:
        first = source.readline()
    return first.strip().removeprefix('"""').removesuffix('"""').strip() or name


def _evaluation_parser(name: str, module) -> argparse.ArgumentParser:
    parser = _Parser(prog=f"starfx eval {name}", description=_evaluation_summary(name))
    module.add_arguments(parser)
    return parser


def _positive_number(text: str) -> float:
    """A finite number above 0 (``nan`` or ``inf`` would switch a limit off)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number above 0")
    return value


def _size_bytes(text: str) -> int:
    """``500M``, ``20G``, ``1.5GB``, ``123`` (bytes) as a number of bytes."""
    units = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    number = text.strip().upper().removesuffix("B").removesuffix("I")
    unit = number[-1:] if number[-1:] in units else ""
    try:
        value = float(number[: len(number) - len(unit)]) * units[unit]
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):  # "inf", "-5G": no size
        raise argparse.ArgumentTypeError(f"{text!r} is not a size like 500M or 20G")
    return int(value)


def _add_report_commands(commands: argparse._SubParsersAction) -> None:
    """``compare``, ``inspect`` and ``graph``."""
    overrides = {
        "dest": "overrides",
        "action": "append",
        "default": [],
        "metavar": "NODE.PARAM=VALUE",
        "help": "override a param (or NODE.impl=NAME) in every pipeline; repeatable",
    }
    comparing = commands.add_parser(
        "compare", help="run pipeline variants over the same pairs and compare them (A/B)"
    )
    comparing.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    comparing.add_argument(
        "-p",
        "--pipeline",
        dest="pipelines",
        action="append",
        required=True,
        help="YAML path or shipped name; give two or more",
    )
    comparing.add_argument(
        "-o", "--out", type=Path, default=Path("starfx-compare"), help="output folder"
    )
    _add_batch_options(comparing)
    comparing.add_argument("--set", **overrides)
    comparing.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_dry_run_options(comparing)

    inspecting = commands.add_parser(
        "inspect", help="a run's nodes: keys, cache hits, params, artifacts; --explain: why"
    )
    inspecting.add_argument("manifest", type=Path, help="OUT/NAME.json")
    inspecting.add_argument("node", nargs="?", help="show this node in full")
    inspecting.add_argument(
        "--explain",
        action="store_true",
        help="why each recomputed node was recomputed, since the previous run into OUT",
    )

    graphing = commands.add_parser("graph", help="a pipeline's graph, as text or Graphviz dot")
    graphing.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    graphing.add_argument("--set", **overrides)
    graphing.add_argument("--dot", action="store_true", help="Graphviz dot (| dot -Tsvg)")
