"""``starfx texture make``: a diffraction or star-filter star as an image file."""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np

from starfx import diffraction
from starfx.engine.imageio import write_image
from starfx.errors import EXIT_OK, ConfigError, OutputError

TEXTURE_SUFFIXES = (".png", ".tif", ".tiff", ".exr")  # 16-bit or float: a texture's tones
PREVIEW_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")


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
    try:
        if args.star_filter is not None:
            alpha = diffraction.star_filter(
                args.star_filter, args.rotation, args.size, args.gamma, args.dispersion
            )
        else:
            alpha = diffraction.aperture_star(
                args.blades, args.roundness, args.rotation, args.size, args.gamma, args.dispersion
            )
    except ValueError as error:
        raise ConfigError(str(error)) from error
    if args.out.suffix.lower() in (".exr", ".hdr"):
        pixels = alpha
    else:
        pixels = np.round(alpha * 65535.0).astype(np.uint16)
    _write(args.out, pixels)
    print(f"starfx: wrote {args.out}", file=sys.stderr)
    if args.preview is not None:
        side = min(args.size, 256)  # a thumbnail: textures/previews/ is for looking at
        small = cv2.resize(alpha, (side, side), interpolation=cv2.INTER_AREA)
        _write(args.preview, np.round(np.clip(small, 0, 1) * 255.0).astype(np.uint8))
        print(f"starfx: wrote {args.preview}", file=sys.stderr)
    return EXIT_OK


def _write(path, pixels: np.ndarray) -> None:
    try:
        write_image(path, pixels)
    except OutputError as error:  # a format OpenImageIO cannot write, a folder not there
        raise ConfigError(str(error)) from error
