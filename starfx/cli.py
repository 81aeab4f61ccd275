"""The ``starfx`` command line: a table of commands, each a module of ``starfx.commands`` that
owns its parser (``EXAMPLES``, ``add_arguments(parser)``, ``main(args) -> exit code``).

Exit: 0 all pairs ok, 1 a pair failed, 2 usage or config error. Only the module of the command
given is imported, so ``starfx --version`` and ``--help`` are quick.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from types import ModuleType

from starfx import __version__
from starfx.commands.options import Parser
from starfx.errors import EXIT_OK, EXIT_PAIR_FAILED, EXIT_USAGE, OutputError, StarfxError

__all__ = ["COMMANDS", "EXIT_OK", "EXIT_PAIR_FAILED", "EXIT_USAGE", "main", "parse"]

# name -> (its module in starfx.commands, its line of help)
COMMANDS = {
    "run": ("run", "render star effects for stereo pairs and lone shots (or the demo)"),
    "compare": ("compare", "run pipeline variants over the same pairs and compare them (A/B)"),
    "tune": ("tune", "a local page to tune the look of each pair by hand (sliders, lights on/off)"),
    "pairs": ("pairs", "which images pair and why, which are lone shots and why"),
    "inspect": ("inspect", "a run's nodes: keys, cache hits, params, artifacts; --explain: why"),
    "graph": ("graph", "a pipeline's graph, as text or Graphviz dot"),
    "list": ("listing", "stages, implementations, shipped pipelines and textures"),
    "cache": ("cache", "look after the cache of node outputs"),
    "eval": ("evaluate", "measure stages against scenes with known truth"),
    "texture": ("texture", "make star textures"),
}

EXAMPLES = """examples:
  starfx run                               the demo pair, into ./starfx-out
  starfx run SHOOT/ -o out                 every pair in SHOOT (NAME_L / NAME_R images)
  starfx compare SHOOT/ -p default -p star-filter -o ab
  starfx tune SHOOT/ -o out                a local page: the look by hand, light by light
  starfx inspect out/NAME.json --explain   why each node was computed or cached"""


def main(argv: list[str] | None = None) -> int:
    # A terminated run ends as an interrupted one: its workers are stopped, nothing is half written.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
    try:
        module, args = parse(sys.argv[1:] if argv is None else list(argv))
        return EXIT_OK if module is None else module.main(args)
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


def parse(argv: list[str]) -> tuple[ModuleType | None, argparse.Namespace | None]:
    """The command's module and its arguments, parsed by the parser the module builds; no
    module when only the command line's own help or version was asked (printed here)."""
    if argv and argv[0] in COMMANDS:
        module_name, text = COMMANDS[argv[0]]
        module = importlib.import_module(f"starfx.commands.{module_name}")
        parser = Parser(prog=f"starfx {argv[0]}", description=text, epilog=module.EXAMPLES)
        module.add_arguments(parser)
        return module, parser.parse_args(argv[1:])
    parser = Parser(
        prog="starfx",
        description="Depth-aware star effects for night stereo pairs.",
        epilog=EXAMPLES,
    )
    parser.add_argument("-V", "--version", action="version", version=f"starfx {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for name, (_, text) in COMMANDS.items():
        commands.add_parser(name, help=text)
    if not argv:
        parser.print_help()
        return None, None
    return None, parser.parse_args(argv)  # --help, --version, or an unknown command's error


def _terminated(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
