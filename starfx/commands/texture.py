"""``starfx texture make``: a diffraction or star-filter star as an image file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from starfx.commands import options
from starfx.engine.graph import registry
from starfx.engine.graph.nodes import build_node
from starfx.engine.imaging.imageio import write_image
from starfx.engine.run.execution import compute_node
from starfx.errors import EXIT_OK, ConfigError, OutputError

TEXTURE_SUFFIXES = (".png", ".tif", ".tiff", ".exr")  # 16-bit or float: a texture's tones
PREVIEW_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
FLAGS = {"rotation_deg": "--rotation"}  # a param's flag, where not its own name
STAR_FILTER = "star-filter"  # --star-filter POINTS makes this generator's star, else an iris's


EXAMPLES = """examples:
  starfx texture make --blades 8 --roundness 0.2 -o star8.png --preview star8-small.png
  starfx texture make --star-filter 6 -o cross6.exr"""
MAKE = "write a diffraction star (or a star-filter star) as a 16-bit PNG, TIFF or EXR"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    commands = parser.add_subparsers(
        dest="texture_command", required=True, parser_class=options.Parser
    )
    make_flags(commands.add_parser("make", help=MAKE, description=MAKE, epilog=EXAMPLES))


def main(args: argparse.Namespace) -> int:
    return make(args)


def make_flags(parser: argparse.ArgumentParser) -> None:
    """A flag per param of the texture generators, made from their specs (the registry's)."""
    iris = registry.lookup("texture", "aperture")
    star_filter = registry.lookup("texture", STAR_FILTER)
    for generator in (iris, star_filter):
        for name, default in generator.defaults.items():
            if name == "points" or (generator is star_filter and name in iris.defaults):
                continue
            words = generator.descriptions.get(name, "")
            limits = registry.bounds_phrase(registry.param_bounds(generator, name))
            flag = FLAGS.get(name, "--" + name.replace("_", "-"))
            parser.add_argument(
                flag,
                dest=name,
                metavar=flag[2:].upper(),
                type=type(default),
                default=default,
                help=f"{words}; {limits}" + ("" if name in star_filter.defaults else " (iris)"),
            )
    points = star_filter.choices["points"]
    parser.add_argument(
        "--star-filter",
        type=int,
        choices=points,
        metavar="POINTS",
        help=f"a star filter's star of POINTS rays ({', '.join(map(str, points))}), not an iris's",
    )
    parser.add_argument("-o", "--out", type=Path, required=True, help="file to write")
    parser.add_argument("--preview", type=Path, help="also write an 8-bit PNG preview here")


def make(args: argparse.Namespace) -> int:
    if args.out.suffix.lower() not in TEXTURE_SUFFIXES:
        raise ConfigError(
            f"{args.out}: a texture is written as 16-bit PNG or TIFF, or float EXR"
            f" ({', '.join(TEXTURE_SUFFIXES)})"
        )
    if args.preview is not None and args.preview.suffix.lower() not in PREVIEW_SUFFIXES:
        raise ConfigError(
            f"{args.preview}: a preview is an 8-bit image ({', '.join(PREVIEW_SUFFIXES)})"
        )
    impl = "aperture" if args.star_filter is None else STAR_FILTER
    generator = registry.lookup("texture", impl)
    given = {name: getattr(args, name) for name in generator.defaults if name != "points"}
    if args.star_filter is not None:
        given["points"] = args.star_filter
    # the checks a pipeline's inline texture gets: the same bounds, the same one-line errors
    node = build_node("texture", {"impl": impl, "params": given}, "starfx texture make", Path())
    alpha = compute_node(node, {}, {})["image"]
    if args.out.suffix.lower() in (".exr", ".hdr"):
        pixels = alpha
    else:
        pixels = np.round(alpha * 65535.0).astype(np.uint16)
    _write(args.out, pixels)
    print(f"starfx: wrote {args.out}", file=sys.stderr)
    if args.preview is not None:
        side = min(alpha.shape[0], 256)  # a thumbnail: textures/previews/ is for looking at
        small = cv2.resize(alpha, (side, side), interpolation=cv2.INTER_AREA)
        _write(args.preview, np.round(np.clip(small, 0, 1) * 255.0).astype(np.uint8))
        print(f"starfx: wrote {args.preview}", file=sys.stderr)
    return EXIT_OK


def _write(path, pixels: np.ndarray) -> None:
    try:
        write_image(path, pixels)
    except OutputError as error:  # a format OpenImageIO cannot write, a folder not there
        raise ConfigError(str(error)) from error
