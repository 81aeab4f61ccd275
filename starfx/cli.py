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
import re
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
    did_you_mean,
)

__all__ = ["EXIT_OK", "EXIT_PAIR_FAILED", "EXIT_USAGE", "build_parser", "main"]

DEFAULT_MAX_MEGAPIXELS = 100.0
TEXTURE_MAKE = "write a diffraction star (or a star-filter star) as a 16-bit PNG, TIFF or EXR"
# Modules of starfx.evaluation, each with add_arguments(parser) and run(args) -> exit code.
EVALUATIONS = ("depth", "highlights", "real", "lightmodel", "bench")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default shown (unless it is empty or the text gives it), and
    the examples of the epilog kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if default in (None, False, [], argparse.SUPPRESS) or "default" in text or not text:
            return text
        return f"{text} (default: %(default)s)"


# Each command's --help ends with these.
EXAMPLES = {
    "starfx": """examples:
  starfx run                               the demo pair, into ./starfx-out
  starfx run SHOOT/ -o out                 every pair in SHOOT (NAME_L / NAME_R images)
  starfx compare SHOOT/ -p default -p star-filter -o ab
  starfx tune SHOOT/ -o out                a local page: the look by hand, light by light
  starfx inspect out/NAME.json --explain   why each node was computed or cached""",
    "run": """examples:
  starfx run                               the demo pair, into ./starfx-out
  starfx run SHOOT/ -o out                 every pair in SHOOT, and every lone shot
  starfx run IMG.jpg -o out                one photo: a lone shot, stars sized without depth
  starfx run SHOOT/ -o out --lone skip     the pairs only
  starfx run SHOOT/ -o out -p star-filter --set render.strength=1.5
  starfx run SHOOT/ -o out -n              what a run would compute, and why
  starfx run SHOOT/ -o out --set luminance.color_weights.red=0.5""",
    "compare": """examples:
  starfx compare SHOOT/ -p default -p star-filter -o ab   then open ab/compare.html
  starfx compare -p default -p my.yaml -n                what each variant would compute""",
    "list": """examples:
  starfx list                    stages, implementations, pipelines, textures
  starfx list render             each render implementation's params and ranges
  starfx list highlights/lights
  starfx list --markdown > docs/parameters.md""",
    "tune": """examples:
  starfx tune SHOOT/ -o out        then open the URL it prints; Ctrl-C stops it
  starfx tune SHOOT/ -o out -p star-filter --port 8800""",
    "pairs": """examples:
  starfx pairs SHOOT/            each pair with why (names, folder, pairs.csv, capture time),
                                 each lone shot with why it paired with nothing
  starfx pairs SHOOT/ --json""",
    "inspect": """examples:
  starfx inspect out/NAME.json             every node: key, cached or computed, seconds
  starfx inspect out/NAME.json filtering   one node in full, with its files in the cache
  starfx inspect out/NAME.json --explain   why each node was recomputed
  starfx inspect out/NAME.json --json""",
    "graph": """examples:
  starfx graph -p star-filter
  starfx graph --dot | dot -Tsvg > graph.svg""",
    "cache": """examples:
  starfx cache ls                  entries, least recently used first
  starfx cache du                  bytes by node, by pair and in all
  starfx cache verify --discard    check every file, remove the damaged entries
  starfx cache prune --max-size 2G --keep-days 30 --dry-run""",
    "eval": """examples:
  starfx eval depth
  starfx eval bench --quick""",
    "texture": """examples:
  starfx texture make --blades 8 --roundness 0.2 -o star8.png --preview star8-small.png
  starfx texture make --star-filter 6 -o cross6.exr""",
}


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # argparse's own exit code is already 2
        choice = re.match(r"argument .*: invalid choice: '(.*)' \(choose from (.*)\)$", message)
        if choice:
            choices = re.findall(r"'([^']*)'", choice[2])
            message += did_you_mean(choice[1], choices)
        raise ConfigError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="starfx",
        description="Depth-aware star effects for night stereo pairs.",
        epilog=EXAMPLES["starfx"],
    )
    parser.add_argument("-V", "--version", action="version", version=f"starfx {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = commands.add_parser(
        "run",
        help="render star effects for stereo pairs and lone shots (or the demo)",
        epilog=EXAMPLES["run"],
    )
    run.add_argument("inputs", nargs="*", type=Path, help="folders or images; none: the demo")
    run.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    run.add_argument("-o", "--out", type=Path, default=Path("starfx-out"), help="output folder")
    _add_batch_options(run)
    _add_lone_option(run)
    run.add_argument("--set", **_set_option(""))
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
        "list",
        help="stages, implementations, shipped pipelines and textures",
        epilog=EXAMPLES["list"],
    )
    listing.add_argument(
        "target",
        nargs="?",
        metavar="STAGE[/IMPL]",
        help="also each implementation's inputs, params with their defaults, and outputs",
    )
    listing.add_argument(
        "--markdown",
        action="store_true",
        help="every implementation's params as the Markdown of docs/parameters.md",
    )
    listing.add_argument("--json", action="store_true", help="everything it lists, as JSON")
    _add_report_commands(commands)

    tuning = commands.add_parser(
        "tune",
        help="a local page to tune the look of each pair by hand (sliders, lights on and off)",
        epilog=EXAMPLES["tune"],
    )
    tuning.add_argument("inputs", nargs="+", type=Path, help="the shoot's folders or images")
    _add_lone_option(tuning)
    tuning.add_argument("-p", "--pipeline", default="default", help="the pipeline to start from")
    tuning.add_argument("--set", **_set_option(", to start from"))
    tuning.add_argument("-o", "--out", type=Path, default=Path("starfx-out"), help="output folder")
    tuning.add_argument(
        "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
    )
    tuning.add_argument("--port", type=_port, default=8765, help="port to serve on (0: any free)")
    tuning.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to serve on; another than loopback lets anyone who has the URL tune",
    )

    pairing = commands.add_parser(
        "pairs",
        help="which images pair and why, which are lone shots and why",
        epilog=EXAMPLES["pairs"],
    )
    pairing.add_argument("inputs", nargs="+", type=Path, help="folders or images")
    _add_lone_option(pairing)
    pairing.add_argument("--json", action="store_true", help="the same as JSON")

    cache = commands.add_parser(
        "cache", help="look after the cache of node outputs", epilog=EXAMPLES["cache"]
    )
    cache_commands = cache.add_subparsers(dest="cache_command", required=True, parser_class=_Parser)
    for name, help_text in (
        ("ls", "list the entries, least recently used first"),
        ("du", "bytes by node, by the pair each entry was made for, and in all"),
        ("verify", "check every entry's files against their checksums"),
        ("prune", "remove entries unused for --keep-days, then the oldest down to --max-size"),
        ("gc", "remove least recently used entries down to --max-size (prune --max-size)"),
    ):
        sub = cache_commands.add_parser(name, help=help_text, epilog=EXAMPLES["cache"])
        sub.add_argument(
            "--cache", type=Path, help="cache folder (else $STARFX_CACHE, ./.starfx-cache)"
        )
        if name in ("ls", "du"):
            sub.add_argument("--json", action="store_true", help="the same as JSON")
        if name == "verify":
            sub.add_argument("--discard", action="store_true", help="remove damaged entries")
        if name == "gc":
            sub.add_argument(
                "--max-size", required=True, type=_size_bytes, metavar="SIZE", help="e.g. 500M, 20G"
            )
        if name == "prune":
            sub.add_argument(
                "--max-size",
                type=_size_bytes,
                metavar="SIZE",
                help="e.g. 500M, 2G: the least recently used go first",
            )
            sub.add_argument(
                "--keep-days",
                type=_days,
                metavar="N",
                help="remove the entries not used in the last N days",
            )
            sub.add_argument(
                "--dry-run", action="store_true", help="say what would be removed; remove nothing"
            )

    evaluate = commands.add_parser(
        "eval", help="measure stages against scenes with known truth", epilog=EXAMPLES["eval"]
    )
    evaluations = evaluate.add_subparsers(dest="evaluation", required=True, parser_class=_Parser)
    for name in EVALUATIONS:
        # Listed for --help; ``main`` hands its arguments to its module's own parser.
        evaluations.add_parser(name, help=_evaluation_summary(name))

    texture = commands.add_parser("texture", help="make star textures", epilog=EXAMPLES["texture"])
    texture_commands = texture.add_subparsers(dest="texture_command", required=True)
    # Listed for --help; ``main`` hands its arguments to the parser its module makes.
    texture_commands.add_parser("make", help=TEXTURE_MAKE, epilog=EXAMPLES["texture"])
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
        "--format",
        choices=("same", "jpg", "png", "tiff", "exr"),
        default="same",
        help="the results' format: same as the base photo where it can be written (HEIC and RAW"
        " photos give TIFF, in their bit depth), or jpg, png, tiff, exr",
    )
    parser.add_argument(
        "--keep-decoded",
        action="store_true",
        help="also cache each base photo's decoded pixels: reruns of the image stages skip"
        " decoding it (about 60 ms per 4 MP PNG) for a cache one uncompressed photo larger",
    )
    parser.add_argument(
        "--sheets",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="a contact sheet of every node's preview beside each result (NAME.sheet.png)",
    )


def _add_lone_option(parser: argparse.ArgumentParser) -> None:
    """``--lone``, of every command that finds pairs in the user's folders: whether an image
    that pairs with nothing runs alone, without depth (``args.lone_shots`` True), or is
    skipped."""
    parser.add_argument(
        "--lone",
        dest="lone_shots",
        type=_lone_choice,
        default=True,
        metavar="{run,skip}",
        help="an image that pairs with nothing: run, the default, renders it as a lone shot"
        " (stars sized without depth); skip leaves it out, with why",
    )


_LONE_CHOICES = {"run": True, "skip": False}


def _lone_choice(text: str) -> bool:
    if text not in _LONE_CHOICES:
        raise argparse.ArgumentTypeError(
            f"{text!r}: choose run or skip" + did_you_mean(text, list(_LONE_CHOICES))
        )
    return _LONE_CHOICES[text]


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
        if not argv:
            build_parser().print_help()
            return EXIT_OK
        if argv[:1] == ["eval"] and argv[1:2] and argv[1] in EVALUATIONS:
            try:
                module = importlib.import_module(f"starfx.evaluation.{argv[1]}")
            except ModuleNotFoundError as error:
                raise ConfigError(
                    f"starfx eval {argv[1]} needs {error.name}: pip install 'starfx[eval]'"
                ) from error
            return module.run(_evaluation_parser(argv[1], module).parse_args(argv[2:]))
        if argv[:2] == ["texture", "make"]:
            from starfx.commands import texture

            return texture.make(_texture_make_parser(texture).parse_args(argv[2:]))
        args = build_parser().parse_args(argv)
        if args.command == "list":
            from starfx.commands.listing import list_shipped

            return list_shipped(args.target, args.markdown, args.json)
        if args.command == "tune":
            from starfx.commands.tune import tune

            return tune(args)
        if args.command == "pairs":
            from starfx.commands.pairs import pairs

            return pairs(args)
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
    except BrokenPipeError:  # the reader went away (starfx cache ls | head): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush
        return EXIT_OK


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


def _texture_make_parser(module) -> argparse.ArgumentParser:
    parser = _Parser(
        prog="starfx texture make", description=TEXTURE_MAKE, epilog=EXAMPLES["texture"]
    )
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


def _port(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    if not (text.strip().isdigit() and 0 <= int(text) <= 65535):
        raise argparse.ArgumentTypeError(f"{text!r} is not a port: 0 (any free one) to 65535")
    return int(text)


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


def _days(text: str) -> float:
    """A number of days, 0 or more (``cache prune --keep-days``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of days, 0 or more")
    return value


def _set_option(where: str) -> dict:
    """The keywords of a ``--set`` option; ``where`` says where it applies."""
    return {
        "dest": "overrides",
        "action": "append",
        "default": [],
        "metavar": "NODE.PARAM=VALUE",
        "help": "override a param, or one entry of one (NODE.PARAM.KEY=VALUE), or"
        f" NODE.impl=NAME{where}; VALUE is YAML; repeatable",
    }


def _add_report_commands(commands: argparse._SubParsersAction) -> None:
    """``compare``, ``inspect`` and ``graph``."""
    overrides = _set_option(", in every pipeline")
    comparing = commands.add_parser(
        "compare",
        help="run pipeline variants over the same pairs and compare them (A/B)",
        epilog=EXAMPLES["compare"],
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
    _add_lone_option(comparing)
    comparing.add_argument("--set", **overrides)
    comparing.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_dry_run_options(comparing)

    inspecting = commands.add_parser(
        "inspect",
        help="a run's nodes: keys, cache hits, params, artifacts; --explain: why",
        epilog=EXAMPLES["inspect"],
    )
    inspecting.add_argument("manifest", type=Path, help="OUT/NAME.json")
    inspecting.add_argument("node", nargs="?", help="show this node in full")
    inspecting.add_argument(
        "--explain",
        action="store_true",
        help="why each recomputed node was recomputed, since the previous run into OUT",
    )
    inspecting.add_argument("--json", action="store_true", help="the same as JSON")

    graphing = commands.add_parser(
        "graph", help="a pipeline's graph, as text or Graphviz dot", epilog=EXAMPLES["graph"]
    )
    graphing.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    graphing.add_argument("--set", **overrides)
    graphing.add_argument("--dot", action="store_true", help="Graphviz dot (| dot -Tsvg)")
