"""HEIC / HEIF photos (phones), which OpenImageIO's wheel cannot read, through ``pillow-heif``
(libheif), with the EXIF fields starfx uses: camera, capture time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from starfx.engine.imaging.imagefile import ImageFile, check_file, check_megapixels
from starfx.errors import ConfigError, InputError, one_line

HEIF_SUFFIXES = {".heic", ".heif", ".hif"}
# EXIF tags kept, by the names OpenImageIO gives them (the base IFD, then the Exif IFD).
_BASE_TAGS = {271: "Make", 272: "Model", 306: "DateTime"}
_EXIF_TAGS = {36867: "Exif:DateTimeOriginal", 37521: "Exif:SubsecTimeOriginal"}
_EXIF_IFD = 0x8769


def is_heif(path: Path) -> bool:
    return Path(path).suffix.lower() in HEIF_SUFFIXES


def read_heif(path: Path, max_megapixels: float | None = None) -> ImageFile:
    """The photo's pixels (8-bit, or 16-bit for 10/12-bit files), turned as its HEIF
    transforms say (so Orientation is 1), and its camera and capture-time EXIF."""
    opened = _open(path)
    check_megapixels(path, *opened.size, max_megapixels)
    try:
        pixels = np.asarray(opened)
    except (OSError, ValueError, RuntimeError) as error:
        raise InputError(f"{path}: image data is damaged ({one_line(error)})") from error
    if pixels.ndim == 2:
        pixels = pixels[:, :, np.newaxis]
    attributes = _exif(opened.info.get("exif"))
    return ImageFile(np.ascontiguousarray(pixels), attributes, {}, _pixel_type(opened))


def read_heif_header(path: Path) -> tuple[int, int, dict[str, object]]:
    opened = _open(path)
    width, height = opened.size
    return width, height, _exif(opened.info.get("exif"))


def read_heif_metadata(
    path: Path, max_megapixels: float | None = None
) -> tuple[dict[str, object], dict[str, str], str]:
    """What ``read_heif`` gives but the pixels, without decoding them."""
    opened = _open(path)
    check_megapixels(path, *opened.size, max_megapixels)
    return _exif(opened.info.get("exif")), {}, _pixel_type(opened)


def _pixel_type(opened: Any) -> str:
    """uint16 for 10 and 12-bit files (their mode "RGB;16", decoded to 16 bits), else uint8."""
    return "uint16" if "16" in opened.mode else "uint8"


def _open(path: Path) -> Any:
    try:
        import pillow_heif
    except ImportError as error:
        raise ConfigError(
            f"{path}: reading HEIC needs pillow-heif: pip install 'starfx[heic]'"
        ) from error
    check_file(path)
    try:
        return pillow_heif.open_heif(path, convert_hdr_to_8bit=False)
    except (OSError, ValueError, RuntimeError) as error:
        raise InputError(f"{path}: not a readable HEIC ({one_line(error)})") from error


def _exif(blob: bytes | None) -> dict[str, object]:
    """Camera and capture time from an EXIF blob (Pillow's parser; nothing when damaged)."""
    if not blob:
        return {}
    from PIL import Image

    exif = Image.Exif()
    try:
        exif.load(blob)
        inner = exif.get_ifd(_EXIF_IFD)
    except (SyntaxError, ValueError, OSError, KeyError, TypeError):
        return {}
    found = {name: exif.get(tag) for tag, name in _BASE_TAGS.items()}
    found.update({name: inner.get(tag) for tag, name in _EXIF_TAGS.items()})
    return {name: str(value).strip("\x00 ") for name, value in found.items() if value}
