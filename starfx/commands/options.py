"""What the commands' parsers share: the parser and help format of every ``starfx`` command,
and the options of the commands that find and run pairs (cache, cores, limits, lone shots,
``--set``, the dry run)."""

from __future__ import annotations

import argparse
import math
import os
import re
from pathlib import Path

from starfx.engine.imaging.jpeg import (
    DEFAULT_QUALITY,
    FULL_CHROMA_QUALITY,
    MAX_QUALITY,
    MIN_QUALITY,
)
from starfx.engine.shoot.names import DEFAULT_RESULT_NAME, OVERRIDES_FOLDER, result_name_problem
from starfx.errors import ConfigError, did_you_mean

DEFAULT_MAX_MEGAPIXELS = 100.0


class Formatter(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default shown (unless it is empty, the text gives it, or the
    option is a flag: ``--no-overrides (default: True)`` would read as on), and the examples of
    the epilog kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        flag = action.nargs == 0
        if flag or default in (None, [], argparse.SUPPRESS) or "default" in text or not text:
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """A parser whose errors are ConfigErrors (one line, exit 2), an unknown choice with the
    nearest known one."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # argparse's own exit code is already 2
        choice = re.match(r"argument .*: invalid choice: '(.*)' \(choose from (.*)\)$", message)
        if choice:
            choices = re.findall(r"'([^']*)'", choice[2])
            message += did_you_mean(choice[1], choices)
        raise ConfigError(message)


def add_cache_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cache",
        type=Path,
        help="cache folder (else $STARFX_CACHE, else $XDG_CACHE_HOME/starfx, ~/.cache/starfx;"
        " macOS: ~/Library/Caches/starfx)",
    )


def add_batch_options(parser: argparse.ArgumentParser) -> None:
    """The cache, core budget, size limit and outputs of a command that runs pairs (run,
    compare)."""
    add_cache_option(parser)
    parser.add_argument(
        "-j",
        "--jobs",
        type=int,
        help=f"cores to use, one pair on each (default: all {os.cpu_count() or 1}; a single pair"
        " uses them all)",
    )
    parser.add_argument(
        "--max-megapixels",
        type=positive_number,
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
        "--quality",
        type=_quality,
        metavar=f"{MIN_QUALITY}-{MAX_QUALITY}",
        help="a JPEG result's quality (default: the base photo's, estimated from its JPEG"
        f" tables; {DEFAULT_QUALITY} for other photos); colour at full resolution (4:4:4) from"
        f" {FULL_CHROMA_QUALITY} up, 4:2:0 below",
    )
    parser.add_argument(
        "--name",
        dest="result_name",
        type=_result_name,
        default=DEFAULT_RESULT_NAME,
        metavar="PATTERN",
        help="the result image's name in OUT, from {name} (the pair's) and {stem} (its base"
        " photo's file stem), e.g. '{stem}-star'; the manifest and contact sheet stay"
        " NAME.json and NAME.sheet.png (default: %(default)s)",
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
        help="a contact sheet of every node's preview beside each result (NAME.sheet.png;"
        " the default); --no-sheet is --no-sheets",
    )
    parser.add_argument("--no-sheet", dest="sheets", action="store_false", help=argparse.SUPPRESS)


def _quality(text: str) -> int:
    """``--quality``: a whole number from ``MIN_QUALITY`` to ``MAX_QUALITY``."""
    try:
        value = int(text)
    except ValueError:
        value = MIN_QUALITY - 1
    if not MIN_QUALITY <= value <= MAX_QUALITY:
        raise argparse.ArgumentTypeError(
            f"{text!r}: a JPEG quality is a whole number from {MIN_QUALITY} to {MAX_QUALITY}"
        )
    return value


def _result_name(text: str) -> str:
    """``--name``: a pattern ``names.result_name`` fills in (each pair's result is checked
    once the pairs are found, ``PairFiles.result_names``)."""
    problem = result_name_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r} {problem}")
    return text


def add_lone_option(parser: argparse.ArgumentParser) -> None:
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


def add_dry_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-n",
        "--dry-run",
        action="store_true",
        help="say per pair and node whether it would be computed or cached, and why; run nothing",
    )
    parser.add_argument(
        "--json", action="store_true", help="with --dry-run: print the verdicts as JSON"
    )


def add_set_option(parser: argparse.ArgumentParser, where: str = "") -> None:
    """``--set NODE.PARAM=VALUE``, repeatable, into ``args.overrides``; ``where`` says where
    it applies."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a param, or one entry of one (NODE.PARAM.KEY=VALUE), or"
        f" NODE.impl=NAME{where}; lone.NODE.PARAM=VALUE for lone shots only; VALUE is YAML;"
        " repeatable",
    )


def add_pipeline_option(
    parser: argparse.ArgumentParser, text: str = "YAML path or shipped name"
) -> None:
    parser.add_argument("-p", "--pipeline", default="default", help=text)


def add_overrides_options(parser: argparse.ArgumentParser, ignorable: bool = True) -> None:
    """``--overrides DIR`` (``args.overrides_dir``) and, when ``ignorable``, ``--no-overrides``:
    where the per-pair overrides files that ``starfx tune`` saves are, or that none are read."""
    parser.add_argument(
        "--overrides",
        dest="overrides_dir",
        type=Path,
        metavar="DIR",
        help="the folder of the per-pair overrides files tune saves (default: OUT/"
        f"{OVERRIDES_FOLDER})",
    )
    if ignorable:
        parser.add_argument(
            "--no-overrides",
            dest="use_overrides",
            action="store_false",
            help="read no overrides file: the pipeline and --set alone decide every pair",
        )


def overrides_folder(args: argparse.Namespace, out_dir: Path) -> Path | None:
    """The overrides folder of a command's ``--overrides`` and ``--no-overrides`` (None: read
    none)."""
    if not getattr(args, "use_overrides", True):
        return None
    return (args.overrides_dir or out_dir / OVERRIDES_FOLDER).absolute()


def positive_number(text: str) -> float:
    """A finite number above 0 (``nan`` or ``inf`` would switch a limit off)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number above 0")
    return value
