"""A pair's two images as the nodes get them: decoded once, upright, 3-channel RGB."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np
import OpenImageIO as oiio

from starfx.engine.cache import Cache, DamagedEntry, node_key
from starfx.engine.imageio import (
    ImageFile,
    read_image,
    read_metadata,
    upright,
)
from starfx.engine.pairs import Pair
from starfx.engine.planning import file_stamp
from starfx.errors import InputError

_DECODER = f"OpenImageIO {oiio.__version__}"  # what decoded a cached base image

MIN_SIDE_PX = 64  # smaller sides leave the features, matchers and filters nothing to work on


class PairSources:
    """The pair's two images, decoded on first use as upright 3-channel RGB.

    The base image's decoded pixels are kept in the cache too (an integer image, as an
    uncompressed TIFF): every image stage and the render read it, and when only they rerun
    (a render or highlight param changed) reading that back is about 10 x faster than decoding
    a PNG or JPEG again. Its metadata is always read from the file. The match image is read
    only by the depth stages, which cost far more than its decoding, so it is not kept.
    """

    def __init__(
        self,
        pair: Pair,
        max_megapixels: float | None,
        cache: Cache,
        base_key: str,
        stamps: dict[str, tuple[int, ...]] | None = None,
    ) -> None:
        self.pair = pair
        self.stamps = stamps or {}  # side -> planning.file_stamp when the keys were made
        self.max_megapixels = max_megapixels
        self.cache = cache
        self.decoded_base_key = node_key("engine/decode", _DECODER, {}, {"file": base_key})
        self._images: dict[str, ImageFile] = {}

    @property
    def base(self) -> ImageFile:
        return self._read("base")

    def pixels(self, side: str) -> Any:
        return self._read(side).pixels

    def prefetch(self, sides: set[str]) -> None:
        """Decode ``sides`` now, both at once when both are needed and the core budget allows
        (decoding releases the GIL): the first node that needs the pair then finds it ready."""
        if len(sides) < 2 or cv2.getNumThreads() < 2:
            return
        with ThreadPoolExecutor(len(sides)) as threads:
            decoded = list(threads.map(self._decode, sorted(sides)))  # base first: its error
        self._images.update(zip(sorted(sides), decoded, strict=True))
        self._check_sizes()

    def _read(self, side: str) -> ImageFile:
        if side not in self._images:
            self._images[side] = self._decode(side)
            if len(self._images) == 2:
                self._check_sizes()
        return self._images[side]

    def _decode(self, side: str) -> ImageFile:
        path = getattr(self.pair, side)
        image = self._base_file() if side == "base" else read_image(path, self.max_megapixels)
        if side != "base":
            self._check_unchanged(side)
        height, width = image.pixels.shape[:2]
        if min(height, width) < MIN_SIDE_PX:
            raise InputError(
                f"{path}: image is {width}x{height}; starfx needs at least {MIN_SIDE_PX} px"
                " on each side"
            )
        pixels = upright(as_rgb(image.pixels), image.orientation)
        return ImageFile(pixels, image.attributes, image.attribute_types)

    def _base_file(self) -> ImageFile:
        """The base image as read from its file, its pixels from the cache when they are there
        (and stored there when not)."""
        path, key = self.pair.base, self.decoded_base_key
        entry = self.cache.get(key)
        if entry is not None:
            attributes, attribute_types = read_metadata(path, self.max_megapixels)
            try:
                return ImageFile(entry.load("pixels"), attributes, attribute_types)
            except DamagedEntry:
                self.cache.discard(key)
        image = read_image(path, self.max_megapixels)
        self._check_unchanged("base")  # before its pixels are stored under the planned key
        if image.pixels.dtype != np.float32:  # the cache keeps float images as EXR: slow
            meta = {"node": "base (decoded)", "impl": "engine/decode", "file": str(path)}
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


def as_rgb(pixels: Any) -> Any:
    """Decoded pixels as 3-channel RGB: gray repeated, alpha dropped."""
    channels = pixels.shape[2]
    if channels == 1:
        return pixels.repeat(3, axis=2)
    if channels == 2:  # gray + alpha
        return pixels[:, :, :1].repeat(3, axis=2)
    return pixels[:, :, :3]
