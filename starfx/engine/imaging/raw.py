"""Camera RAW photos through ``rawpy`` (LibRaw), which OpenImageIO's wheel cannot read.

The decode: LibRaw's AHD demosaic, the camera's own white balance, linear 16-bit output in
sRGB primaries through the camera's colour matrix (the camera's own RGB when LibRaw knows no
matrix for it), no automatic brightening. LibRaw scales each channel so that the sensor's
white level (per channel where the file gives it) is full scale, and clips there: a sensel
the sensor clipped is white, at exactly full scale, so the highlight stage finds a RAW's
clipped lamps where the sensor clipped, not where a JPEG engine put its 255.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from starfx.engine.imaging.imagefile import ImageFile, check_file, check_megapixels
from starfx.errors import ConfigError, InputError, one_line

RAW_SUFFIXES = {".cr2", ".cr3", ".nef", ".arw", ".raf", ".orf", ".rw2", ".dng"}
# A pipeline's ``decode`` params (``--set decode.demosaic=DCB``), and the values they take.
DECODE_DEFAULTS = {"demosaic": "AHD", "white_balance": "camera"}
DECODE_CHOICES = {
    "demosaic": ("AHD", "AAHD", "DCB", "DHT", "PPG", "VNG", "LINEAR"),  # LibRaw's, GPL-free
    "white_balance": ("camera", "daylight", "auto"),  # as shot; LibRaw's daylight; grey world
}
DECODE_FIXED = {
    "output": "linear 16-bit, sRGB primaries (the camera's RGB without a colour matrix)",
    "highlights": "clipped at the sensor's white level",
}


def is_raw(path: Path) -> bool:
    return Path(path).suffix.lower() in RAW_SUFFIXES


def decoder() -> str:
    """What decodes a RAW: rawpy's and LibRaw's versions (part of a RAW pair's keys)."""
    rawpy = _rawpy(None)
    return f"rawpy {rawpy.__version__} (LibRaw {rawpy.libraw_version})"


def read_raw(
    path: Path, max_megapixels: float | None = None, decode: dict[str, str] | None = None
) -> ImageFile:
    """The photo decoded as ``decode`` (``DECODE_DEFAULTS`` when None) and ``DECODE_FIXED``
    say, upright (LibRaw applies its rotation), with the EXIF fields its TIFF structure shows
    OpenImageIO, where it has one."""
    settings = {**DECODE_DEFAULTS, **(decode or {})}
    rawpy = _rawpy(path)
    with _opened(path, rawpy) as raw:
        check_megapixels(path, raw.sizes.width, raw.sizes.height, max_megapixels)
        pixels = raw.postprocess(
            demosaic_algorithm=getattr(rawpy.DemosaicAlgorithm, settings["demosaic"]),
            use_camera_wb=settings["white_balance"] == "camera",
            use_auto_wb=settings["white_balance"] == "auto",
            no_auto_bright=True,
            output_bps=16,
            gamma=(1, 1),
            output_color=_colour_space(raw, rawpy),
            highlight_mode=rawpy.HighlightMode.Clip,
        )
        attributes = _attributes(path, raw)
    return ImageFile(np.ascontiguousarray(pixels), attributes, {}, "uint16")


def read_raw_metadata(
    path: Path, max_megapixels: float | None = None
) -> tuple[dict[str, object], dict[str, str], str]:
    """What ``read_raw`` gives but the pixels, without demosaicing them."""
    with _opened(path, _rawpy(path)) as raw:
        check_megapixels(path, raw.sizes.width, raw.sizes.height, max_megapixels)
        return _attributes(path, raw), {}, "uint16"


def _attributes(path: Path, raw: Any) -> dict[str, object]:
    return {**_exif(path), "raw:WhiteLevel": _white_levels(raw)}


def read_raw_header(path: Path) -> tuple[int, int, dict[str, object]]:
    """Width, height (as decoded) and EXIF, without decoding the pixels."""
    with _opened(path, _rawpy(path)) as raw:
        sizes = raw.sizes
    width, height = (
        (sizes.height, sizes.width) if sizes.flip in (5, 6) else (sizes.width, sizes.height)
    )
    return width, height, _exif(path)


def decode_record(path: Path, decode: dict[str, str] | None = None) -> dict[str, Any]:
    """What the manifest says of a RAW's decode: the decoder, its settings, the white level."""
    rawpy = _rawpy(path)
    with _opened(path, rawpy) as raw:
        white = _white_levels(raw)
        matrix = bool(np.any(raw.rgb_xyz_matrix[:3]))
    colour = "the camera's matrix to sRGB" if matrix else "the camera's RGB (no colour matrix)"
    settings = {**DECODE_DEFAULTS, **(decode or {}), **DECODE_FIXED}
    return {"decoder": decoder(), **settings, "colour": colour, "white_level": white}


def _colour_space(raw: Any, rawpy: Any) -> Any:
    """sRGB through the camera's matrix; its own RGB when the file and LibRaw know none (a
    conversion through a made-up matrix would shift every hue)."""
    return rawpy.ColorSpace.sRGB if np.any(raw.rgb_xyz_matrix[:3]) else rawpy.ColorSpace.raw


def _white_levels(raw: Any) -> str:
    per_channel = raw.camera_white_level_per_channel
    levels = list(per_channel) if per_channel is not None else [raw.white_level]
    return " ".join(str(int(level)) for level in levels)


def _rawpy(path: Path | None) -> Any:
    try:
        import rawpy
    except ImportError as error:
        where = f"{path}: " if path is not None else ""
        raise ConfigError(f"{where}reading RAW needs rawpy: pip install 'starfx[raw]'") from error
    return rawpy


class _opened:
    """``rawpy.imread`` as a context, its failures an InputError naming the file."""

    def __init__(self, path: Path, rawpy: Any) -> None:
        self.path, self.rawpy, self.raw = Path(path), rawpy, None

    def __enter__(self) -> Any:
        check_file(self.path)
        try:
            self.raw = self.rawpy.imread(str(self.path))
        except (self.rawpy.LibRawError, OSError, ValueError) as error:
            raise InputError(f"{self.path}: not a readable RAW ({one_line(error)})") from error
        return self.raw

    def __exit__(self, kind: type | None, error: BaseException | None, trace: object) -> None:
        self.raw.close()
        if isinstance(error, self.rawpy.LibRawError):  # met unpacking the sensor data
            raise InputError(f"{self.path}: RAW data is damaged ({one_line(error)})") from error


def _exif(path: Path) -> dict[str, object]:
    """The EXIF OpenImageIO's TIFF reader finds in the file (DNG, CR2, NEF, ARW...); none
    for the formats that are no TIFF."""
    from starfx.engine.imaging.imageio import read_file_header

    try:
        return {
            name: value
            for name, value in read_file_header(path)[2].items()
            if not name.startswith(("oiio:", "tiff:")) and isinstance(value, (int, float, str))
        }
    except InputError:
        return {}
