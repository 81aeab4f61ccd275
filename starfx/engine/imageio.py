"""The one image reader and writer: OpenImageIO, with atomic writes.

Every pixel array in starfx is (H, W, C). OpenImageIO's Python binding scrambles a 2-D (H, W)
array handed to ``ImageOutput.write_image`` without any error, so a single-channel map is always
given a channel axis before it is written.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import OpenImageIO as oiio

from starfx.engine.atomic import write_with
from starfx.errors import InputError

# mkstemp makes owner-only files; a finished image gets the permissions the user's umask asks for.
_NATIVE_DTYPES = {"uint8": np.uint8, "uint16": np.uint16, "float": np.float32}
_PNG_FILTER_SUB = 0x10  # libpng's PNG_FILTER_SUB
# Formats written with zip compression unless the attributes ask for another (or a level).
_ZIP_DEFAULT = (".tif", ".tiff", ".exr")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_PIECE_BYTES = 2 << 20  # pixel rows deflated as one piece; the pieces run in threads
_ADLER_MODULUS = 65521
_TYPEDESCS = {
    np.dtype(np.uint8): "uint8",
    np.dtype(np.uint16): "uint16",
    np.dtype(np.float32): "float",
}


@dataclass(frozen=True)
class ImageFile:
    """Decoded pixels plus the metadata to write an image back in the same style."""

    pixels: np.ndarray  # (H, W, C) uint8, uint16 or float32
    attributes: dict[str, object] = field(default_factory=dict)  # metadata name -> value
    attribute_types: dict[str, str] = field(default_factory=dict)  # name -> OIIO type

    @property
    def orientation(self) -> int:
        """The EXIF Orientation tag: 1 is upright; 2-8 say how to turn the pixels to show them."""
        value = self.attributes.get("Orientation", 1)
        return value if value in _TO_UPRIGHT else 1


# EXIF Orientation -> the pixel turn that shows the image upright, and its inverse.
_TO_UPRIGHT = {
    1: lambda p: p,
    2: lambda p: p[:, ::-1],
    3: lambda p: p[::-1, ::-1],
    4: lambda p: p[::-1, :],
    5: lambda p: p.transpose(1, 0, 2),
    6: lambda p: np.rot90(p, k=-1),
    7: lambda p: p[::-1, ::-1].transpose(1, 0, 2),
    8: lambda p: np.rot90(p, k=1),
}
_FROM_UPRIGHT = {**_TO_UPRIGHT, 6: _TO_UPRIGHT[8], 8: _TO_UPRIGHT[6]}


def upright(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """(H, W, C) pixels turned as their EXIF Orientation says, so they show as shot."""
    return np.ascontiguousarray(_TO_UPRIGHT[orientation](pixels))


def from_upright(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """The inverse of ``upright``: pixels stored the way the Orientation tag expects them."""
    return np.ascontiguousarray(_FROM_UPRIGHT[orientation](pixels))


@contextmanager
def _opened(
    path: Path, max_megapixels: float | None
) -> Iterator[tuple[oiio.ImageInput, oiio.ImageSpec]]:
    """The file opened for reading, its header checked; an ``InputError`` naming it if not."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: file is empty")
    image_input = oiio.ImageInput.open(str(path))
    if image_input is None:
        raise InputError(f"{path}: not a readable image ({_last_oiio_error()})")
    try:
        spec = image_input.spec()
        megapixels = spec.width * spec.height / 1e6
        if max_megapixels is not None and megapixels > max_megapixels:
            raise InputError(
                f"{path}: {spec.width}x{spec.height} is {megapixels:.0f} megapixels, over the"
                f" {max_megapixels:g} this run allows (--max-megapixels)"
            )
        yield image_input, spec
    finally:
        image_input.close()


def _metadata(spec: oiio.ImageSpec) -> tuple[dict[str, object], dict[str, str]]:
    return {a.name: a.value for a in spec.extra_attribs}, {
        a.name: str(a.type) for a in spec.extra_attribs
    }


def read_image(path: Path, max_megapixels: float | None = None) -> ImageFile:
    """Read any format OpenImageIO knows; 8/16-bit stay integer, everything else becomes float32.

    An image over ``max_megapixels`` is refused before its pixels are decoded, so a photo that
    would not fit in memory is a clear error and not the kernel's out-of-memory killer.
    """
    with _opened(path, max_megapixels) as (image_input, spec):
        dtype = _NATIVE_DTYPES.get(str(spec.format), np.float32)
        pixels = image_input.read_image(0, 0, 0, spec.nchannels, _TYPEDESCS[np.dtype(dtype)])
        if pixels is None or image_input.has_error:
            raise InputError(f"{path}: image data is damaged ({_last_oiio_error(image_input)})")
        attributes, attribute_types = _metadata(spec)
    pixels = np.asarray(pixels, dtype=dtype)
    if pixels.ndim == 2:
        pixels = pixels[:, :, np.newaxis]
    return ImageFile(pixels, attributes, attribute_types)


def read_metadata(
    path: Path, max_megapixels: float | None = None
) -> tuple[dict[str, object], dict[str, str]]:
    """The attributes and attribute types ``read_image`` gives, from the header alone, with the
    same checks."""
    with _opened(path, max_megapixels) as (_, spec):
        return _metadata(spec)


def write_image(
    path: Path,
    pixels: np.ndarray,
    attributes: dict[str, object] | None = None,
    attribute_types: dict[str, str] | None = None,
) -> None:
    """Write (H, W), (H, W, C) pixels atomically (``atomic.write_with``)."""
    path = Path(path)
    if pixels.ndim == 2:
        pixels = pixels[:, :, np.newaxis]
    pixels = np.ascontiguousarray(pixels)
    height, width, channels = pixels.shape
    if pixels.dtype not in _TYPEDESCS:
        raise TypeError(f"{path}: cannot write {pixels.dtype} pixels")
    spec = oiio.ImageSpec(width, height, channels, _TYPEDESCS[pixels.dtype])
    types = attribute_types or {}
    for name, value in (attributes or {}).items():
        if name.startswith("oiio:"):
            continue
        if isinstance(value, (int, float, str)):
            # Plain values by value: the binding drops a scalar given as e.g. "uint16".
            spec.attribute(name, value)
        elif name in types:
            spec.attribute(name, oiio.TypeDesc(types[name]), value)
    suffix = path.suffix.lower()
    if suffix in _ZIP_DEFAULT and spec.get_string_attribute("compression", "zip") == "zip":
        # zlib level 1, as for PNG. TIFF: on a photo 3.6 x (16-bit: 7.8 x) faster to write than
        # level 6 for files 4 to 11 % larger; the engine's core budget gives OpenImageIO the
        # two workers it needs to apply the level (see execution.openimageio_threads). EXR, float:
        # 2 x faster for 4.5 % more.
        spec.attribute("compression", "zip:1")
    if suffix == ".png":
        # zlib level 1 with the Sub filter: about 6 x faster to write than libpng's default
        # (level 6, adaptive filters) for files about 10 % larger; PNG stays lossless.
        spec.attribute("png:compressionLevel", 1)
        spec.attribute("png:filter", _PNG_FILTER_SUB)

    def write(temporary: Path) -> None:
        if suffix == ".png" and pixels.dtype != np.float32 and channels in (1, 3):
            _write_png(str(temporary), pixels, spec, path)
        else:
            _write_with_oiio(str(temporary), pixels, spec, path)

    write_with(path, write, suffix=path.suffix)


def _write_with_oiio(name: str, pixels: np.ndarray, spec: oiio.ImageSpec, path: Path) -> None:
    image_output = oiio.ImageOutput.create(name)
    if image_output is None:
        raise OSError(f"{path}: cannot write this format ({_last_oiio_error()})")
    try:
        if not image_output.open(name, spec) or not image_output.write_image(pixels):
            raise OSError(f"{path}: write failed ({_last_oiio_error(image_output)})")
    finally:
        image_output.close()


def _write_png(name: str, pixels: np.ndarray, spec: oiio.ImageSpec, path: Path) -> None:
    """Gray or RGB, 8 or 16-bit ``pixels`` as a PNG whose rows are deflated on as many threads
    as OpenCV may use (the engine sets that from ``-j``).

    libpng deflates on one core: at 24 MP that was a third of a cold run. OpenImageIO still
    writes the header and every metadata chunk (those of a 1 x 1 image with ``spec``'s
    attributes); the rows are Sub-filtered here and deflated in pieces of about
    ``_PNG_PIECE_BYTES``, each ending at a sync flush, so that together they are one zlib
    stream (pigz's way) that any PNG reader opens. zlib's run-length strategy: on the filtered
    rows of photos 1.5 x faster than level 1 and 5-15 % smaller (a black frame: 5 x smaller).
    The pieces depend on the image alone, so the file's bytes do not depend on the number of
    cores.
    """
    tiny = oiio.ImageSpec(spec)
    tiny.width = tiny.height = tiny.full_width = tiny.full_height = 1
    _write_with_oiio(name, np.ascontiguousarray(pixels[:1, :1]), tiny, path)
    chunks = _png_chunks(Path(name).read_bytes())
    kinds = [kind for kind, _ in chunks]
    first, last = kinds.index(b"IDAT"), len(kinds) - 1 - kinds[::-1].index(b"IDAT")
    height, width, channels = pixels.shape
    header = struct.pack(">II", width, height) + chunks[0][1][8:]
    rows = pixels.astype(pixels.dtype.newbyteorder(">"), copy=False).reshape(height, -1)
    rows = rows.view(np.uint8)
    step = channels * pixels.itemsize  # the Sub filter's "bytes per pixel"
    rows_per_piece = max(1, _PNG_PIECE_BYTES // rows.shape[1])
    starts = range(0, height, rows_per_piece)

    def idat(top: int) -> tuple[bytes, int, int]:
        piece = rows[top : top + rows_per_piece]
        filtered = np.empty((len(piece), 1 + piece.shape[1]), np.uint8)
        filtered[:, 0] = 1  # Sub: each byte minus the one a pixel to its left
        filtered[:, 1 : 1 + step] = piece[:, :step]
        np.subtract(piece[:, step:], piece[:, :-step], out=filtered[:, 1 + step :])
        deflate = zlib.compressobj(1, zlib.DEFLATED, -15, 9, zlib.Z_RLE)
        final = top + rows_per_piece >= height
        body = deflate.compress(filtered) + deflate.flush(
            zlib.Z_FINISH if final else zlib.Z_SYNC_FLUSH
        )
        if top == 0:
            body = b"\x78\x01" + body  # the zlib header: deflate, 32 KB window, fastest
        return _png_chunk(b"IDAT", body), zlib.adler32(filtered), filtered.size

    with ThreadPoolExecutor(cv2.getNumThreads()) as threads:  # the engine's core budget
        pieces = list(threads.map(idat, starts))
    checksum = 1
    for _, adler, length in pieces:
        checksum = _adler32_combine(checksum, adler, length)
    with open(name, "wb") as file:
        file.write(_PNG_SIGNATURE + _png_chunk(b"IHDR", header))
        file.writelines(_png_chunk(kind, body) for kind, body in chunks[1:first])
        file.writelines(chunk for chunk, _, _ in pieces)
        file.write(_png_chunk(b"IDAT", struct.pack(">I", checksum)))
        file.writelines(_png_chunk(kind, body) for kind, body in chunks[last + 1 :])


def _png_chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, data) of every chunk of a PNG file, in order."""
    chunks, position = [], len(_PNG_SIGNATURE)
    while position < len(data):
        (length,) = struct.unpack_from(">I", data, position)
        kind = data[position + 4 : position + 8]
        chunks.append((kind, data[position + 8 : position + 8 + length]))
        position += 12 + length
    return chunks


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return (
        struct.pack(">I", len(body))
        + kind
        + body
        + struct.pack(">I", zlib.crc32(body, zlib.crc32(kind)))
    )


def _adler32_combine(first: int, second: int, second_length: int) -> int:
    """The Adler-32 of two byte strings joined, from theirs (zlib's adler32_combine): the
    second's running sums all start higher by the first's sum A - 1."""
    low = ((first & 0xFFFF) + (second & 0xFFFF) - 1) % _ADLER_MODULUS
    high = (
        (first >> 16) + (second >> 16) + second_length * ((first & 0xFFFF) - 1)
    ) % _ADLER_MODULUS
    return low | (high << 16)


def _last_oiio_error(handle: object | None = None) -> str:
    """OpenImageIO's error, its first line: libpng, for one, repeats the cause in later lines."""
    message = (handle.geterror() if handle is not None else "") or oiio.geterror()
    lines = [line for line in message.splitlines() if line.strip()]
    return " ".join(lines[0].split()) if lines else "unknown error"
