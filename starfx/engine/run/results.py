"""A pair's result file: its image stored as the base photo is (orientation, metadata, pixel
type), in the format and, for JPEG, at the quality the run asks for."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from starfx import __version__
from starfx.engine.imaging import jpeg
from starfx.engine.imaging.imageio import JPEG_SUFFIXES, from_upright, write_image
from starfx.engine.run.planning import PairFiles, final_image_path
from starfx.engine.run.sources import PairSources
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.entries import Entry
from starfx.engine.store.filekeys import remembered_file_key

SOFTWARE = f"starfx {__version__}"  # a result's Software tag


def write_result(
    path: Path, entry: Entry, image: Any, sources: PairSources, quality: int | None
) -> None:
    """Write the pair's final image, stored as the base photo is (orientation, metadata, pixel
    type), a JPEG at ``quality`` (``output_quality``). ``image`` is the one this run computed
    (None: read from the entry)."""
    base = sources.base
    image = entry.load("image") if image is None else image
    stored = in_format(from_upright(image, base.orientation), path.suffix.lower())
    attributes = {**base.attributes, "Software": SOFTWARE}  # the EXIF and TIFF tag of its maker
    if quality is not None:
        attributes.update(jpeg.writer_attributes(quality))
    write_image(path, stored, attributes, base.attribute_types, base.pixel_type)


@dataclass(frozen=True)
class ResultFile:
    path: Path  # OUT/<--name>.<ext>
    quality: int | None  # a JPEG's (output_quality), else None
    current: bool  # the file there is the one the previous run wrote, from this key and quality


def result_file(
    out_dir: Path,
    pair: Pair,
    files: PairFiles,
    key: str,
    previous: dict[str, Any],
    cache_root: Path,
) -> ResultFile:
    """The pair's result file, and whether the one there is what the previous run into
    ``out_dir`` (its manifest ``previous``) wrote from the final node's entry ``key`` at the
    quality asked for now: the run and its dry run decide from this alone. The file's key is
    remembered in the cache at ``cache_root`` (``remembered_file_key``)."""
    path = final_image_path(out_dir, pair, files)
    quality = output_quality(path, files.quality, pair.base)
    written = previous.get("output")
    current = output_is_current(path, key, written, cache_root)
    return ResultFile(path, quality, current and written.get("quality") == quality)


def output_is_current(path: Path, key: str, previous: dict | None, cache_root: Path) -> bool:
    """Whether the result file at ``path`` is the one the previous run wrote from entry ``key``."""
    try:
        written = previous["sha256"]
        return previous["key"] == key and remembered_file_key(cache_root, path) == written
    except (OSError, KeyError, TypeError):
        return False


def output_quality(path: Path, asked: int | None, base: Path) -> int | None:
    """The quality of a JPEG result at ``path``: ``asked`` (``--quality``), else the base
    photo's, estimated from its quantisation table (``jpeg.estimated_quality``), else
    ``jpeg.DEFAULT_QUALITY`` (a photo that is no JPEG). None for a result in a lossless format."""
    if path.suffix.lower() not in JPEG_SUFFIXES:
        return None
    if asked is not None:
        return asked
    try:
        return jpeg.estimated_quality(base) or jpeg.DEFAULT_QUALITY
    except OSError:
        return jpeg.DEFAULT_QUALITY


def in_format(pixels: np.ndarray, suffix: str) -> np.ndarray:
    """Pixels a format of ``suffix`` holds: 8-bit for JPEG, 8 or 16-bit for PNG (float given
    as 16-bit), float for EXR; TIFF and the base photo's own format as they are. Float is
    clipped to full scale in an integer format."""
    full = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(pixels.dtype, 1.0)
    if suffix in JPEG_SUFFIXES and pixels.dtype != np.uint8:
        return np.round(np.clip(pixels / full, 0.0, 1.0) * 255.0).astype(np.uint8)
    if suffix == ".png" and pixels.dtype == np.float32:
        return np.round(np.clip(pixels, 0.0, 1.0) * 65535.0).astype(np.uint16)
    if suffix == ".exr" and pixels.dtype != np.float32:
        return (pixels / full).astype(np.float32)
    return pixels
