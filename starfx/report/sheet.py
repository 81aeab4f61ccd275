"""``OUT/NAME.sheet.png``: one contact sheet per pair. It opens with the photo before and after
(each ``PHOTO_WIDTH`` wide, or the photo's own width if smaller), then every node preview,
labelled."""

from __future__ import annotations

import hashlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from starfx.engine.graph.codeversion import module_code_hash
from starfx.engine.imaging.imageio import (
    JPEG_SUFFIXES,
    read_header,
    read_image,
    read_metadata,
    upright,
    write_image,
)
from starfx.engine.store.filekeys import file_stamp
from starfx.errors import InputError, OutputError
from starfx.pixels import shrink, to_preview
from starfx.report.previews import Preview, run_previews

TILE_HEIGHT = 300
MAX_WIDTH = 1840  # of the rows of previews, unless the photos make the sheet wider
PHOTO_WIDTH = 1200  # px: before and after, each, where the photo is wider
PANORAMA = 2.0  # a photo wider than this (width / height) is shown before above after
_REDUCED_READS = (  # libjpeg's scaled decodings, the smallest first
    (8, cv2.IMREAD_REDUCED_COLOR_8),
    (4, cv2.IMREAD_REDUCED_COLOR_4),
    (2, cv2.IMREAD_REDUCED_COLOR_2),
)
_LABEL_HEIGHT = 32
_TITLE_HEIGHT = 48
_GAP = 6
_SIGNATURE_ATTRIBUTE = "starfx:sheet"  # PNG text chunk: what the sheet was made from
_BACKGROUND = (24, 24, 28)
_NO_PICTURE = (40, 40, 46)
# Duplex: strokes two pixels wide, legible where a browser shows the sheet at 3/4 size.
_FONT = cv2.FONT_HERSHEY_DUPLEX
_LABEL_SCALE, _TITLE_SCALE, _PHOTO_SCALE = 0.6, 0.9, 0.8


@dataclass(frozen=True)
class Tile:
    label: str  # "before", "after", or the preview's caption
    left: int
    top: int  # of the picture; its label is the strip just above
    width: int
    height: int
    preview: Preview | None = None  # a node's tile: the preview it shows

    def area(self, sheet: np.ndarray) -> np.ndarray:
        """The tile's picture on the sheet."""
        return sheet[self.top : self.top + self.height, self.left : self.left + self.width]


@dataclass(frozen=True)
class Sheet:
    pixels: np.ndarray  # (H, W, 3) uint8
    photos: list[Tile]  # before and after, first on the sheet (none: the photo is gone)
    tiles: list[Tile]  # the node previews, after the photos


def sheet_path(out_dir: Path, pair_name: str) -> Path:
    return out_dir / f"{pair_name}.sheet.png"


def write_contact_sheet(
    manifest: dict[str, Any], out_dir: Path, photos: dict[str, np.ndarray] | None = None
) -> str | None:
    """The pair's sheet, if its photo or nodes' previews can be read, a failed pair's too (what
    ran); the error of a sheet that could not be written (a full disk), in one line, or None.
    A ``RunOptions.finish_pair``: the run writes each pair's sheet in the pair's worker, from
    the ``photos`` it still holds (``execute_pair``'s).

    A sheet already made of the same photos and previews by the same code is left alone, so a
    cached rerun costs reading one PNG header per pair.
    """
    path = sheet_path(out_dir, manifest["pair"])
    signature = _signature(manifest, run_previews(manifest))
    try:
        if read_metadata(path)[0].get(_SIGNATURE_ATTRIBUTE) == signature:
            return None
    except InputError:
        pass  # no sheet yet, or an unreadable one: make it
    sheet = contact_sheet(manifest, photos)
    if sheet is None:
        return None
    try:
        write_image(path, sheet.pixels, {_SIGNATURE_ATTRIBUTE: signature})
    except OutputError as error:
        return str(error)
    return None


def contact_sheet(
    manifest: dict[str, Any], photos: dict[str, np.ndarray] | None = None
) -> Sheet | None:
    """The sheet of the run of ``manifest``: the photo before and after, then the previews
    scaled to one height in rows, graph order; None when neither the photo nor any preview can
    be read. ``photos`` may hold the upright pixels of either (``before``, ``after``): a 24 MP
    photo shrinks in a quarter of the time its file takes to decode at a quarter size."""
    held = photos or {}
    output = manifest.get("output")
    files = {"before": (Path(manifest["base"]), manifest.get("decode"))}
    if output:
        files["after"] = (Path(output["path"]), None)
    with ThreadPoolExecutor(2) as decoding:  # the decoders let go of the GIL: both at once
        jobs = {
            side: decoding.submit(_photo, *file) for side, file in files.items() if side not in held
        }
        shown = {side: _shown(pixels, 1) for side, pixels in held.items()}
        shown.update({side: job.result() for side, job in jobs.items()})
    before = shown.get("before")
    after = shown.get("after") if before is not None else None
    pictures = []
    for preview in run_previews(manifest):
        try:
            pictures.append((preview, preview.pixels()))
        except InputError:
            continue  # removed from the cache since the run: the sheet shows the rest
    if before is None and not pictures:
        return None
    photos = [] if before is None else photo_layout(before.shape[1], before.shape[0])
    top = max((p.top + p.height for p in photos), default=_TITLE_HEIGHT - _GAP) + _GAP
    sheet_width = max((p.left + p.width + _GAP for p in photos), default=0)
    tiles = _layout(pictures, top, max(MAX_WIDTH, sheet_width))
    width = max([sheet_width, *(tile.left + tile.width + _GAP for tile in tiles)])
    height = max([top, *(tile.top + tile.height + _GAP for tile in tiles)])
    sheet = _filled(np.empty((height, width, 3), np.uint8), _BACKGROUND)
    title_origin = (_GAP + 4, _TITLE_HEIGHT - 15)
    _put_text(sheet, _title(manifest), title_origin, _TITLE_SCALE, width - 2 * _GAP)
    for tile, pixels in zip(photos, (before, after), strict=False):
        label = tile.label
        if pixels is None:
            _filled(tile.area(sheet), _NO_PICTURE)
            label += ": none, " + (manifest.get("error") or "the result cannot be read")
        else:
            tile.area(sheet)[:] = _shrunk(pixels, tile.width, tile.height)
        _put_text(sheet, label, (tile.left + 4, tile.top - 9), _PHOTO_SCALE, tile.width - 8)
    for tile, (_, pixels) in zip(tiles, pictures, strict=True):
        tile.area(sheet)[:] = _shrunk(pixels, tile.width, tile.height)
        _put_text(sheet, tile.label, (tile.left + 4, tile.top - 10), _LABEL_SCALE, tile.width - 8)
    return Sheet(sheet, photos, tiles)


def _filled(area: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    """``area`` (H, W, 3) all ``colour``: set in one row, then row by row (numpy sets a colour
    over every pixel of a 5 MP sheet in 26 ms, this in 0.4)."""
    area[0] = colour
    area[1:] = area[0]
    return area


def photo_layout(width: int, height: int) -> list[Tile]:
    """Where before and after go on the sheet for a photo of ``width`` x ``height``: each
    ``PHOTO_WIDTH`` wide (or ``width``, if smaller), side by side, or one above the other for
    a panorama (wider than ``PANORAMA``), where side by side would leave each a strip."""
    shown_width = min(width, PHOTO_WIDTH)
    shown_height = max(1, round(height * shown_width / width))
    stacked = width > PANORAMA * height
    tiles = []
    for number, label in enumerate(("before", "after")):
        left = _GAP + (0 if stacked else number * (shown_width + _GAP))
        row = number if stacked else 0
        top = _TITLE_HEIGHT + _LABEL_HEIGHT + row * (shown_height + _GAP + _LABEL_HEIGHT)
        tiles.append(Tile(label, left, top, shown_width, shown_height))
    return tiles


def _photo(path: Path, decode: dict[str, str] | None = None) -> np.ndarray | None:
    """The photo upright, shrunk to what the sheet shows (uint8); None when it is unreadable."""
    reduced = _jpeg_reduced(path)
    if reduced is not None:
        pixels, orientation = reduced
    else:
        try:
            photo = read_image(path, decode=decode or None)
        except InputError:
            return None
        pixels, orientation = photo.pixels, photo.orientation
    return _shown(pixels, orientation)


def _shown(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """A photo's pixels (as stored with EXIF ``orientation``, 1 when upright) upright, uint8,
    shrunk to what the sheet shows."""
    if pixels.shape[2] != 3:  # gray, gray and alpha, RGBA: the colour channels as RGB
        pixels = pixels[:, :, :1].repeat(3, axis=2) if pixels.shape[2] < 3 else pixels[:, :, :3]
    scale = PHOTO_WIDTH / pixels.shape[1 if orientation <= 4 else 0]
    if scale < 1:  # shrunk first: the conversion to 8 bits and the turn handle fewer pixels
        size = (max(1, round(pixels.shape[1] * scale)), max(1, round(pixels.shape[0] * scale)))
        pixels = shrink(pixels, size)
    pixels = to_preview(np.ascontiguousarray(pixels), max_side=max(pixels.shape[:2]))
    return upright(pixels, orientation)


def _jpeg_reduced(path: Path) -> tuple[np.ndarray, int] | None:
    """A large JPEG decoded at 1/2, 1/4 or 1/8 of its size by libjpeg's scaled decoding (at
    24 MP about half the time of the whole), the most it can be while still at least
    ``PHOTO_WIDTH`` wide upright; RGB, as stored, and its EXIF Orientation. None for another
    format, a JPEG too small to reduce, or one OpenCV cannot read."""
    if path.suffix.lower() not in JPEG_SUFFIXES:
        return None
    try:
        width, height, attributes = read_header(path)
    except InputError:
        return None
    orientation = attributes.get("Orientation", 1)
    orientation = orientation if orientation in range(1, 9) else 1
    shown_width = width if orientation <= 4 else height
    for factor, flag in _REDUCED_READS:
        if shown_width >= factor * PHOTO_WIDTH:
            pixels = cv2.imread(str(path), flag | cv2.IMREAD_IGNORE_ORIENTATION)
            return None if pixels is None else (pixels[:, :, ::-1], orientation)
    return None


def _shrunk(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    if pixels.shape[:2] == (height, width):
        return pixels
    return cv2.resize(pixels, (width, height), interpolation=cv2.INTER_AREA)


def _layout(pictures: list[tuple[Preview, np.ndarray]], top: int, max_width: int) -> list[Tile]:
    """Rows of tiles TILE_HEIGHT high from ``top``, filled left to right up to ``max_width``."""
    tiles: list[Tile] = []
    left, row_top = _GAP, top
    for preview, pixels in pictures:
        height, width = pixels.shape[:2]
        scale = min(TILE_HEIGHT / height, (max_width - 2 * _GAP) / width)
        tile_width, tile_height = max(1, round(width * scale)), max(1, round(height * scale))
        if left > _GAP and left + tile_width + _GAP > max_width:
            left, row_top = _GAP, row_top + _LABEL_HEIGHT + TILE_HEIGHT + _GAP
        top = row_top + _LABEL_HEIGHT
        tiles.append(Tile(preview.caption, left, top, tile_width, tile_height, preview))
        left += tile_width + _GAP
    return tiles


def _signature(manifest: dict[str, Any], previews: list[Preview]) -> str:
    """Hash of what the sheet shows and of the code that draws it."""
    shown = [_title(manifest), module_code_hash(__name__), _photo_stamp(Path(manifest["base"]))]
    shown.append(str((manifest.get("output") or {}).get("sha256")))
    shown += [f"{preview.key}/{preview.artifact}" for preview in previews]
    return hashlib.sha256("\n".join(shown).encode()).hexdigest()


def _photo_stamp(path: Path) -> str:
    """The base photo as the signature knows it: its path and stamp (``file_stamp``)."""
    try:
        return f"{path} {file_stamp(path)}"
    except OSError:
        return f"{path} gone"


def _title(manifest: dict[str, Any]) -> str:
    pipeline = Path(manifest.get("pipeline") or "?").stem
    found = len(manifest.get("highlights") or [])
    status = manifest["status"] if manifest["status"] == "ok" else f"FAILED: {manifest['error']}"
    lone = "   lone shot: no depth" if manifest.get("lone") else ""
    return f"{manifest['pair']}   pipeline {pipeline}{lone}   {found} highlights   {status}"


def _put_text(
    sheet: np.ndarray, text: str, origin: tuple[int, int], scale: float, max_width: int
) -> None:
    """White text, cut short with '...' to fit ``max_width`` pixels."""
    while text and cv2.getTextSize(text, _FONT, scale, 1)[0][0] > max_width:
        text = text[:-4] + "..." if len(text) > 4 else ""
    cv2.putText(sheet, text, origin, _FONT, scale, (235, 235, 235), 1, cv2.LINE_AA)
