"""A pair's two images as the nodes get them: decoded once, upright, 3-channel RGB, finite;
and what the decoding changed (an alpha channel dropped, NaN pixels replaced), said in the
manifest's warnings."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from contextlib import suppress
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import OpenImageIO as oiio

from starfx.engine.imaging.imageio import (
    ImageFile,
    read_image,
    read_metadata,
    upright,
)
from starfx.engine.run.planning import PairFiles
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.cache import Cache
from starfx.engine.store.entries import DamagedEntry
from starfx.engine.store.filekeys import file_stamp
from starfx.engine.store.keys import node_key
from starfx.errors import InputError

_DECODER = f"OpenImageIO {oiio.__version__}"  # what decoded a cached base image

MIN_SIDE_PX = 64  # smaller sides leave the features, matchers and filters nothing to work on
# The most one side may be times the other: the stages shrink a photo to a working size (1600
# or 2048 px the longer side), which would leave a narrower strip's shorter side no pixel.
MAX_ASPECT_RATIO = 100


class PairSources:
    """The pair's two images, decoded on first use as upright 3-channel RGB, read-only; a lone
    shot's one image decoded once, the very same array its base and its match.

    With ``keep_decoded`` the base image's decoded pixels are kept in the cache too (an
    integer image, as an uncompressed TIFF): every image stage and the render read it, and
    when only they rerun (a render or highlight param changed) reading that back is about 4 x
    faster than decoding a PNG again (2400 x 1600: 22 against 86 ms), for an entry as large as
    the uncompressed photo. Pixels kept by an earlier run are read whatever the setting. The
    metadata is always read from the file.
    """

    def __init__(
        self,
        pair: Pair,
        files: PairFiles,
        cache: Cache,
        file_keys: dict[str, str],
        stamps: dict[str, tuple[int, ...]] | None = None,
        decode: dict[str, str] | None = None,
    ) -> None:
        self.pair = pair
        self.file_keys = {side: file_keys[side] for side in ("base", "match")}
        self.stamps = stamps or {}  # side -> planning.file_stamp when the keys were made
        self.files = files
        self.decode = decode  # a RAW's decode params (the pipeline's)
        self.cache = cache
        self.decoded_base_key = node_key(
            "engine/decode", _DECODER, {}, {"file": self.file_keys["base"]}
        )
        self._images: dict[str, ImageFile] = {}
        self._notes: dict[str, list[str]] = {}  # side -> what its decoding changed

    def warnings(self) -> list[str]:
        """What decoding changed in each image: from this run's decoding, or as the run that
        decoded it kept in the cache."""
        said = []
        for side in self._sides({"base", "match"}):
            if side in self._notes:
                said.extend(self._notes[side])
            elif (entry := self.cache.get(_notes_key(self.file_keys[side]))) is not None:
                with suppress(DamagedEntry):
                    said.extend(entry.load("warnings"))
        return said

    def _keep_notes(self, side: str, notes: list[str]) -> None:
        self._notes[side] = notes
        key = _notes_key(self.file_keys[side])
        if notes and self.cache.get(key) is None:
            meta = {
                "node": f"{side} (notes)",
                "impl": "engine/decode-notes",
                "pair": self.pair.name,
            }
            self.cache.put(key, {"warnings": notes}, {"warnings": "table"}, meta)

    @property
    def base(self) -> ImageFile:
        return self._read("base")

    def pixels(self, side: str) -> Any:
        return self._read(side).pixels

    def decoded_base(self) -> np.ndarray | None:
        """The base image's upright pixels if this run has decoded them, else None."""
        image = self._images.get("base")
        return None if image is None else image.pixels

    def prefetch(self, sides: set[str]) -> None:
        """Decode ``sides`` now, both at once when both are needed and the core budget allows
        (decoding releases the GIL): the first node that needs the pair then finds it ready."""
        sides = self._sides(sides)
        if len(sides) < 2 or cv2.getNumThreads() < 2:
            return
        with ThreadPoolExecutor(len(sides)) as threads:
            decoded = list(threads.map(self._decode, sides))  # base first: its error
        self._images.update(zip(sides, decoded, strict=True))
        self._check_sizes()

    def _sides(self, sides: set[str]) -> list[str]:
        """The images to decode for ``sides``, base first: a lone shot's match is its base."""
        return sorted({"base" if self.pair.lone else side for side in sides})

    def _read(self, side: str) -> ImageFile:
        (side,) = self._sides({side})
        if side not in self._images:
            self._images[side] = self._decode(side)
            if len(self._images) == 2:
                self._check_sizes()
        return self._images[side]

    def _decode(self, side: str) -> ImageFile:
        path = getattr(self.pair, side)
        if side == "base":
            image = self._base_file()
        else:
            image = read_image(path, self.files.max_megapixels, self.decode)
        if side != "base":
            self._check_unchanged(side)
        height, width = image.pixels.shape[:2]
        if min(height, width) < MIN_SIDE_PX:
            raise InputError(
                f"{path}: image is {width}x{height}; starfx needs at least {MIN_SIDE_PX} px"
                " on each side"
            )
        if max(height, width) > MAX_ASPECT_RATIO * min(height, width):
            raise InputError(
                f"{path}: image is {width}x{height}; starfx takes a side at most"
                f" {MAX_ASPECT_RATIO} times the other"
            )
        pixels, notes = finite(as_rgb(image.pixels), path)
        if image.pixels.shape[2] in (2, 4):
            notes.insert(0, _alpha_note(path, image.pixels[:, :, -1]))
        self._keep_notes(side, notes)
        pixels = upright(pixels, image.orientation)
        pixels.flags.writeable = False  # a stage never changes its inputs; halves are kept
        return ImageFile(pixels, image.attributes, image.attribute_types, image.pixel_type)

    def _base_file(self) -> ImageFile:
        """The base image as read from its file, its pixels from the cache when they are there
        (and stored there when not)."""
        path, key = self.pair.base, self.decoded_base_key
        entry = self.cache.get(key)
        if entry is not None:
            attributes, attribute_types, pixel_type = read_metadata(path, self.files.max_megapixels)
            try:
                return ImageFile(entry.load("pixels"), attributes, attribute_types, pixel_type)
            except DamagedEntry:
                self.cache.discard(key)
        image = read_image(path, self.files.max_megapixels, self.decode)
        self._check_unchanged("base")  # before its pixels are stored under the planned key
        # Not float images: the cache keeps them as EXR, slower to read than most photos.
        if self.files.keep_decoded and image.pixels.dtype != np.float32:
            meta = {
                "node": "base (decoded)",
                "impl": "engine/decode",
                "file": str(path),
                "pair": self.pair.name,
            }
            self.cache.put(key, {"pixels": image.pixels}, {"pixels": "image"}, meta)
        return image

    def _check_unchanged(self, side: str) -> None:
        """An InputError when the file is no longer the one hashed for the pair's keys."""
        path = getattr(self.pair, side)
        if side in self.stamps and file_stamp(path) != self.stamps[side]:
            raise InputError(
                f"{path}: the file changed while the run read it; nothing of it was kept, run again"
            )

    def _check_sizes(self) -> None:
        base, match = (self._images[side].pixels.shape[:2] for side in ("base", "match"))
        if base != match:
            raise InputError(
                f"{self.pair.match}: match image is {match[1]}x{match[0]} but base image"
                f" {self.pair.base.name} is {base[1]}x{base[0]}; a pair needs equal sizes"
            )


def _notes_key(file_key: str) -> str:
    """The cache key of what decoding the file of ``file_key`` changed in it."""
    return node_key("engine/decode-notes", _DECODER, {}, {"file": file_key})


def finite(pixels: np.ndarray, path: Path) -> tuple[np.ndarray, list[str]]:
    """Float pixels with NaN and -infinity made 0 and +infinity the image's largest finite
    value; and a note saying so when any were there."""
    if pixels.dtype.kind != "f":
        return pixels, []
    bad = ~np.isfinite(pixels)
    if not bad.any():
        return pixels, []
    good = pixels[~bad]
    fixed = np.nan_to_num(
        pixels, nan=0.0, posinf=float(good.max()) if good.size else 1.0, neginf=0.0
    )
    count = int(bad.any(axis=2).sum())
    return fixed, [
        f"{path.name}: {count} pixels were NaN or infinite; NaN made black, infinity the"
        " image's brightest finite value"
    ]


def as_rgb(pixels: Any) -> Any:
    """Decoded pixels as 3-channel RGB: gray repeated, alpha dropped."""
    channels = pixels.shape[2]
    if channels == 1:
        return pixels.repeat(3, axis=2)
    if channels == 2:  # gray + alpha
        return pixels[:, :, :1].repeat(3, axis=2)
    return pixels[:, :, :3]


def _alpha_note(path: Path, alpha: np.ndarray) -> str:
    """What decoding did to an image's alpha: dropped; and where it was partly transparent,
    the colours composited over black first (OpenImageIO associates alpha as it reads)."""
    opaque = np.iinfo(alpha.dtype).max if np.issubdtype(alpha.dtype, np.integer) else 1.0
    transparent = int(np.count_nonzero(alpha < opaque))
    if not transparent:
        return f"{path.name}: its alpha channel is dropped; the result has none"
    return (
        f"{path.name}: {transparent} of its pixels ({transparent / alpha.size:.1%}) are partly"
        " transparent: composited over black (darker by their alpha), then the alpha channel"
        " dropped; export the photo opaque to keep their colours"
    )
