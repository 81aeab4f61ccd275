"""A decoded image, and the checks every reader (OpenImageIO's, HEIC's, RAW's) makes of a file
before it decodes it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from starfx.errors import InputError

ORIENTATIONS = range(1, 9)  # EXIF Orientation: 1 upright, 2-8 turned or mirrored


@dataclass(frozen=True)
class ImageFile:
    """Decoded pixels plus the metadata to write an image back in the same style."""

    pixels: np.ndarray  # (H, W, C) uint8, uint16 or float32
    attributes: dict[str, object] = field(default_factory=dict)  # metadata name -> value
    attribute_types: dict[str, str] = field(default_factory=dict)  # name -> OIIO type
    pixel_type: str = ""  # as the file stores them (OpenImageIO's name: "uint8", "half", ...)

    @property
    def orientation(self) -> int:
        """The EXIF Orientation tag: 1 is upright; 2-8 say how to turn the pixels to show them."""
        value = self.attributes.get("Orientation", 1)
        return value if value in ORIENTATIONS else 1


# How the files of the common formats begin. A file named as one of them that begins as none
# of them is junk: OpenImageIO would try every format's reader on it, some reading it whole
# (100 s a GB, not interruptible), so it is refused from its first bytes.
SIGNATURES = {
    "PNG": (b"\x89PNG\r\n\x1a\n",),
    "JPEG": (b"\xff\xd8\xff",),
    "TIFF": (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"),
    "OpenEXR": (b"v/1\x01",),
    "BMP": (b"BM",),
    "GIF": (b"GIF87a", b"GIF89a"),
    "WebP": (b"RIFF",),
    "JPEG XL": (b"\xff\x0a", b"\x00\x00\x00\x0cJXL "),
    "JPEG 2000": (b"\xff\x4f\xff\x51", b"\x00\x00\x00\x0cjP  "),
}
_FORMAT_OF_SUFFIX = {
    ".png": "PNG",
    ".jpg": "JPEG",
    ".jpeg": "JPEG",
    ".tif": "TIFF",
    ".tiff": "TIFF",
    ".exr": "OpenEXR",
    ".bmp": "BMP",
    ".gif": "GIF",
    ".webp": "WebP",
}


def check_file(path: Path) -> None:
    """An InputError naming ``path`` when it is missing or empty, or named as a common format
    (``.png``, ``.jpg``, ...) while it begins as none of them (a misnamed photo of another
    format still opens)."""
    if not Path(path).is_file():
        raise InputError(f"{path}: no such file")
    if Path(path).stat().st_size == 0:
        raise InputError(f"{path}: file is empty")
    named = _FORMAT_OF_SUFFIX.get(Path(path).suffix.lower())
    if named is None:
        return
    try:
        with open(path, "rb") as file:
            start = file.read(16)
    except OSError as error:
        raise InputError(f"{path}: cannot read ({error.strerror})") from None
    known = any(start.startswith(s) for signatures in SIGNATURES.values() for s in signatures)
    if not known and start[4:8] != b"ftyp":  # nor an ISO media file (HEIC, AVIF) misnamed
        raise InputError(
            f"{path}: not a readable image (it begins as no {named} file, nor as another common"
            " format)"
        )


def check_megapixels(path: Path, width: int, height: int, max_megapixels: float | None) -> None:
    """An InputError when the image is over ``max_megapixels``, before its pixels are decoded."""
    megapixels = width * height / 1e6
    if max_megapixels is not None and megapixels > max_megapixels:
        raise InputError(
            f"{path}: {width}x{height} is {megapixels:.0f} megapixels, over the"
            f" {max_megapixels:g} this run allows (--max-megapixels)"
        )
