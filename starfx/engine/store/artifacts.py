"""How each kind of node output is stored: images and maps through OpenImageIO, the rest as files.

| kind    | value                              | file                                       |
|---------|------------------------------------|--------------------------------------------|
| image   | (H, W, C) uint8 / uint16 / float32 | TIFF for integers, EXR for float           |
| map     | (H, W) float32, NaN = unknown      | 16-bit gray PNG of half floats             |
| preview | (H, W, 3) uint8, for a person      | JPEG, quality 90, colour 4:4:4             |
| table   | JSON-able dicts and lists          | JSON                                       |
| array   | any numpy array                    | .npy; .npz (deflated): see below           |

Images are written uncompressed, arrays of 256 KB or more deflated when they hold integers or
one value throughout. A map is rounded to 9 significant bits (``stored_map``) and stored as
half floats (binary16), their 16-bit patterns a gray PNG, the PNG's description saying so; it
is read back as float32. One with a value beyond half's range (65504) is
float32 EXR. Previews are lossy: no node reads a preview.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from starfx.engine.imaging.imageio import read_image, write_image

# Images are stored uncompressed (a decoded photo, a texture: read back often, and zlib costs
# more than it saves on their noise).
_UNCOMPRESSED = {"compression": "none"}
# Maps are half floats: the 24 MP float32 disparity of a 6000 x 4000 pair took 96 MB as float32
# TIFF and takes about 13 MB as half floats' bits deflated in a PNG by starfx's encoder, written
# in about 0.3 s (half-float EXR: 10 MB, but 0.6 to 1.1 s through OpenImageIO). The error is at
# most 2^-11 of each value, relative, so a far light's small disparity keeps its precision (4096
# even steps of the range changed 0.36 % of a real pair's result by a level, half floats
# 0.05 %). A result rendered from it differs by at most 1 level on 8 bits, in under 0.05 % of
# its pixels (docs/performance.md).
# ... and of those, 9 significant bits are kept (8 of the mantissa, rounded to the nearest): the
# other 2 are noise deflate cannot shrink. The 6000 x 4000 disparity takes 7.6 MB instead of
# 12.7 (8 bits: 5.5, 1/16 px steps as 16-bit integers: 13.9); rendered from it, the demo pair's
# result differs by 1 level in 0.03 % of its pixels, an Oxford pair's in 0.04 %, none by more.
MAP_DROPPED_BITS = 15  # of float32's 23 mantissa bits: 8 kept
_HALF_MAX = 65504.0
_HALF_MAP = "starfx map: 16-bit samples are IEEE half floats (binary16)"
# Previews are for a person (contact sheets, compare pages): JPEG at quality 90 is 180 KB for
# a 960 x 640 one where TIFF took 1.8 MB and PNG 0.8 MB, in 5 ms (TIFF 2.4, PNG 17). Colour is
# kept at full resolution (4:4:4): halved, it smeared the thin coloured lines of the matches'
# preview (99th percentile of the error 36 levels, 12 at 4:4:4).
_PREVIEW = {"Compression": "jpeg:90", "jpeg:subsampling": "4:4:4"}
# Larger integer arrays are deflated: the one that large, a label map, is nearly all zeros (a
# 24 MP one: 24 MB as .npy, 110 KB as .npz, 55 ms more to write; a web photo's, 768 x 512 of
# uint16: 786 KB as .npy, 4.4 KB as .npz, in 2.5 ms). ORB's descriptors stay under the size
# at 5000 features (160 KB, which deflate would shrink by 4 % in 3 ms). Float arrays are not:
# the low bits of their mantissas are noise (the filtering stage's guided-upsampling coefficients
# of a 6000 x 4000 pair: 4.3 MB as .npy in 1 ms, 3.7 MB as .npz in 0.33 s). Unless it holds
# one value throughout: those coefficients of a lone shot, which has no depth to bring to full
# size, are 4.3 MB of zeros, and 4 KB deflated.
_DEFLATED_ARRAY_BYTES = 1 << 18


def write_artifact(directory: Path, name: str, kind: str, value: Any) -> Path:
    """Write ``value`` of ``kind`` into ``directory``; return the file's path."""
    if kind == "image":
        value = np.asarray(value)
        path = directory / f"{name}{'.exr' if value.dtype == np.float32 else '.tif'}"
        write_image(path, value, _UNCOMPRESSED)
    elif kind == "map":
        path = _write_map(directory, name, np.asarray(value, dtype=np.float32))
    elif kind == "preview":
        path = directory / f"{name}.jpg"
        write_image(path, np.asarray(value, dtype=np.uint8), _PREVIEW)
    elif kind == "table":
        path = directory / f"{name}.json"
        path.write_text(json.dumps(to_json(value), indent=1, sort_keys=True))
    elif kind == "array":
        value = np.asarray(value)
        if value.nbytes >= _DEFLATED_ARRAY_BYTES and (
            not np.issubdtype(value.dtype, np.floating) or _one_value(value)
        ):
            path = directory / f"{name}.npz"
            _write_npz(path, value)
        else:
            path = directory / f"{name}.npy"
            np.save(path, value, allow_pickle=False)
    else:
        raise ValueError(f"unknown artifact kind {kind!r}")
    return path


def _one_value(value: np.ndarray) -> bool:
    """Whether every element is the same number (not NaN)."""
    return value.size > 0 and bool(value.min() == value.max())


def _write_npz(path: Path, value: np.ndarray) -> None:
    """``value`` as ``np.savez_compressed`` stores it (``array`` in the archive), deflated at
    zlib's level 1: a 24 MP label map in 0.055 s instead of level 6's 0.12, 110 KB instead of
    28."""
    with (
        zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive,
        archive.open("array.npy", "w", force_zip64=True) as member,
    ):
        np.lib.format.write_array(member, value, allow_pickle=False)


def stored_map(value: np.ndarray) -> np.ndarray:
    """A float32 map at the precision the cache keeps: 9 significant bits, rounded to the
    nearest (NaN and infinities as they are). A run hands this to the nodes reading the map,
    whether it computed the map or read it back: a result does not depend on the cache."""
    bits = np.asarray(value, dtype=np.float32).view(np.uint32)
    half_step = np.uint32(1 << (MAP_DROPPED_BITS - 1))
    kept = np.uint32((0xFFFFFFFF >> MAP_DROPPED_BITS) << MAP_DROPPED_BITS)
    rounded = ((bits + half_step) & kept).view(np.float32)
    return np.where(np.isfinite(value), rounded, value).astype(np.float32)


def as_stored(outputs: dict[str, Any], kinds: dict[str, str]) -> dict[str, Any]:
    """A node's outputs as the cache keeps them: its maps at ``stored_map``'s precision."""
    return {
        name: stored_map(value) if kinds.get(name) == "map" else value
        for name, value in outputs.items()
    }


def _write_map(directory: Path, name: str, value: np.ndarray) -> Path:
    """``value`` at ``stored_map``'s precision, as half floats in a 16-bit PNG (NaN and
    infinities too), or as float32 EXR when a finite value lies beyond half's range."""
    value = stored_map(value)
    magnitude = np.abs(value)
    largest = np.fmax.reduce(magnitude, axis=None, initial=0.0, where=magnitude != np.inf)
    if float(largest) > _HALF_MAX:
        path = directory / f"{name}.exr"
        write_image(path, value)
        return path
    path = directory / f"{name}.png"
    write_image(path, value.astype(np.float16).view(np.uint16), {"ImageDescription": _HALF_MAP})
    return path


def _read_map(path: Path) -> np.ndarray:
    """A map as float32: from half floats in a PNG, or from a float image (EXR; the float32
    TIFF of caches of format 3, which an older run's manifest may still name)."""
    image = read_image(path)
    if path.suffix != ".png":
        return image.pixels[:, :, 0]
    if image.attributes.get("ImageDescription") != _HALF_MAP:
        raise ValueError(f"{path}: not a starfx map (its description does not say half floats)")
    return image.pixels[:, :, 0].view(np.float16).astype(np.float32)


def read_artifact(path: Path, kind: str) -> Any:
    if kind in ("image", "preview"):
        return read_image(path).pixels
    if kind == "map":
        return _read_map(path)
    if kind == "table":
        return json.loads(path.read_text())
    if kind == "array" and path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as archive:
            return archive["array"]
    if kind == "array":
        return np.load(path, allow_pickle=False)
    raise ValueError(f"unknown artifact kind {kind!r}")


def to_json(value: Any) -> Any:
    """Plain JSON values from numpy scalars and arrays; non-finite floats become null."""
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value
