"""The one image reader and writer: OpenImageIO, with atomic writes.

Every pixel array in starfx is (H, W, C). OpenImageIO's Python binding scrambles a 2-D (H, W)
array handed to ``ImageOutput.write_image`` without any error, so a single-channel map is always
given a channel axis before it is written.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from starfx.engine.imaging import heif, jpeg, png, raw
from starfx.engine.imaging.imagefile import ImageFile, check_file, check_megapixels
from starfx.engine.store.atomic import write_with
from starfx.errors import InputError

# mkstemp makes owner-only files; a finished image gets the permissions the user's umask asks for.
_NATIVE_DTYPES = {"uint8": np.uint8, "uint16": np.uint16, "float": np.float32}
_PNG_FILTER_SUB = 0x10  # libpng's PNG_FILTER_SUB
# Formats written with zip compression unless the attributes ask for another (or a level).
_ZIP_DEFAULT = (".tif", ".tiff", ".exr")
JPEG_SUFFIXES = (".jpg", ".jpeg")
_OTHER_FLOATS = ("half", "double")  # decoded as float32, written back as they were
_TYPEDESCS = {
    np.dtype(np.uint8): "uint8",
    np.dtype(np.uint16): "uint16",
    np.dtype(np.float32): "float",
}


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


def openimageio_suffixes(formats: str) -> set[str]:
    """The file suffixes of OpenImageIO's formats that read (``formats`` "input_format_list")
    or write ("output_format_list") files: every one but the null and terminal formats."""
    named = set(oiio.get_string_attribute(formats).split(",")) - {"null", "term"}
    return {
        f".{suffix}"
        for entry in oiio.get_string_attribute("extension_list").split(";")
        if entry.partition(":")[0] in named
        for suffix in entry.partition(":")[2].split(",")
    }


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
    check_file(path)
    image_input = oiio.ImageInput.open(str(path))
    if image_input is None:
        raise InputError(f"{path}: not a readable image ({_last_oiio_error()})")
    try:
        spec = image_input.spec()
        check_megapixels(path, spec.width, spec.height, max_megapixels)
        yield image_input, spec
    finally:
        image_input.close()


def _metadata(spec: oiio.ImageSpec) -> tuple[dict[str, object], dict[str, str]]:
    return {a.name: a.value for a in spec.extra_attribs}, {
        a.name: str(a.type) for a in spec.extra_attribs
    }


def read_image(
    path: Path, max_megapixels: float | None = None, decode: dict[str, str] | None = None
) -> ImageFile:
    """Read any format OpenImageIO knows, HEIC / HEIF (``heif``) and camera RAW (``raw``, as
    ``decode`` says); 8/16-bit stay integer, everything else becomes float32.

    An image over ``max_megapixels`` is refused before its pixels are decoded, so a photo that
    would not fit in memory is a clear error and not the kernel's out-of-memory killer.
    """
    if heif.is_heif(path):
        return heif.read_heif(path, max_megapixels)
    if raw.is_raw(path):
        return raw.read_raw(path, max_megapixels, decode)
    with _opened(path, max_megapixels) as (image_input, spec):
        dtype = _NATIVE_DTYPES.get(str(spec.format), np.float32)
        pixels = image_input.read_image(0, 0, 0, spec.nchannels, _TYPEDESCS[np.dtype(dtype)])
        if pixels is None or image_input.has_error:
            raise InputError(f"{path}: image data is damaged ({_last_oiio_error(image_input)})")
        attributes, attribute_types = _metadata(spec)
    pixels = np.asarray(pixels, dtype=dtype)
    if pixels.ndim == 2:
        pixels = pixels[:, :, np.newaxis]
    return ImageFile(pixels, attributes, attribute_types, str(spec.format))


def read_header(path: Path) -> tuple[int, int, dict[str, object]]:
    """Width, height and attributes, from the header alone (no limit on the size)."""
    if heif.is_heif(path):
        return heif.read_heif_header(path)
    if raw.is_raw(path):
        return raw.read_raw_header(path)
    return read_file_header(path)


def read_file_header(path: Path) -> tuple[int, int, dict[str, object]]:
    """``read_header`` by OpenImageIO alone (a RAW's TIFF structure, where it has one)."""
    with _opened(path, None) as (_, spec):
        return spec.width, spec.height, _metadata(spec)[0]


def read_metadata(
    path: Path, max_megapixels: float | None = None
) -> tuple[dict[str, object], dict[str, str], str]:
    """The attributes, attribute types and pixel type ``read_image`` gives, from the header
    alone, with the same checks."""
    if heif.is_heif(path):
        return heif.read_heif_metadata(path, max_megapixels)
    if raw.is_raw(path):
        return raw.read_raw_metadata(path, max_megapixels)
    with _opened(path, max_megapixels) as (_, spec):
        return (*_metadata(spec), str(spec.format))


def write_image(
    path: Path,
    pixels: np.ndarray,
    attributes: dict[str, object] | None = None,
    attribute_types: dict[str, str] | None = None,
    pixel_type: str | None = None,
) -> None:
    """Write (H, W), (H, W, C) pixels atomically (``atomic.write_with``). Float pixels are
    stored as ``pixel_type`` when it is another float type ("half": an input's own). A JPEG's
    EXIF tags are kept in the sections the standard puts them in (``jpeg.mend_exif``)."""
    path = Path(path)
    if pixels.ndim == 2:
        pixels = pixels[:, :, np.newaxis]
    pixels = np.ascontiguousarray(pixels)
    height, width, channels = pixels.shape
    if pixels.dtype not in _TYPEDESCS:
        raise TypeError(f"{path}: cannot write {pixels.dtype} pixels")
    stored = _TYPEDESCS[pixels.dtype]
    if pixels.dtype == np.float32 and pixel_type in _OTHER_FLOATS:
        stored = pixel_type
    spec = oiio.ImageSpec(width, height, channels, stored)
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
            _write_png(temporary, pixels, spec, path)
        else:
            _write_with_oiio(str(temporary), pixels, spec, path)
        if suffix in JPEG_SUFFIXES:
            jpeg.mend_exif(temporary)  # the lens tags back in the Exif IFD (``jpeg``)

    write_with(path, write, suffix=path.suffix)


def _write_png(temporary: Path, pixels: np.ndarray, spec: oiio.ImageSpec, path: Path) -> None:
    """``pixels`` through ``png.write_png``, with the header and metadata chunks OpenImageIO
    writes for ``spec``'s attributes (those of a 1 x 1 image)."""
    tiny = oiio.ImageSpec(spec)
    tiny.width = tiny.height = tiny.full_width = tiny.full_height = 1
    _write_with_oiio(str(temporary), np.ascontiguousarray(pixels[:1, :1]), tiny, path)
    png.write_png(temporary, pixels, temporary.read_bytes())


def _write_with_oiio(name: str, pixels: np.ndarray, spec: oiio.ImageSpec, path: Path) -> None:
    image_output = oiio.ImageOutput.create(name)
    if image_output is None:
        raise OSError(f"{path}: cannot write this format (OpenImageIO has no writer for it)")
    try:
        if not image_output.open(name, spec) or not image_output.write_image(pixels):
            raise OSError(f"{path}: write failed ({_last_oiio_error(image_output)})")
    finally:
        image_output.close()


def _last_oiio_error(handle: object | None = None) -> str:
    """OpenImageIO's error, its first line: libpng, for one, repeats the cause in later lines."""
    message = (handle.geterror() if handle is not None else "") or oiio.geterror()
    lines = [line for line in message.splitlines() if line.strip()]
    return " ".join(lines[0].split()) if lines else "unknown error"
