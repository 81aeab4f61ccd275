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


def check_file(path: Path) -> None:
    """An InputError naming ``path`` when it is missing or empty."""
    if not Path(path).is_file():
        raise InputError(f"{path}: no such file")
    if Path(path).stat().st_size == 0:
        raise InputError(f"{path}: file is empty")


def check_megapixels(path: Path, width: int, height: int, max_megapixels: float | None) -> None:
    """An InputError when the image is over ``max_megapixels``, before its pixels are decoded."""
    megapixels = width * height / 1e6
    if max_megapixels is not None and megapixels > max_megapixels:
        raise InputError(
            f"{path}: {width}x{height} is {megapixels:.0f} megapixels, over the"
            f" {max_megapixels:g} this run allows (--max-megapixels)"
        )
