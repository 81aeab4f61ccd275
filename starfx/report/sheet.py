"""``OUT/NAME.sheet.png``: one contact sheet per pair, every node preview labelled."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from starfx.engine.graph.codeversion import module_code_hash
from starfx.engine.imaging.imageio import read_metadata, write_image
from starfx.errors import InputError, OutputError
from starfx.report.previews import Preview, run_previews

TILE_HEIGHT = 300
MAX_WIDTH = 1840
_LABEL_HEIGHT = 32
_TITLE_HEIGHT = 48
_GAP = 6
_SIGNATURE_ATTRIBUTE = "starfx:sheet"  # PNG text chunk: what the sheet was made from
_BACKGROUND = (24, 24, 28)
# Duplex: strokes two pixels wide, legible where a browser shows the sheet at 3/4 size.
_FONT = cv2.FONT_HERSHEY_DUPLEX
_LABEL_SCALE, _TITLE_SCALE = 0.6, 0.9


@dataclass(frozen=True)
class Tile:
    preview: Preview
    left: int
    top: int  # of the picture; its label is the strip just above
    width: int
    height: int


def sheet_path(out_dir: Path, pair_name: str) -> Path:
    return out_dir / f"{pair_name}.sheet.png"


def write_contact_sheets(manifests: list[dict[str, Any]], out_dir: Path) -> list[str]:
    """A sheet for every pair whose nodes left previews, failed pairs included (what ran); the
    errors of the sheets that could not be written (a full disk), one line each.

    A sheet already made of the same previews by the same code is left alone, so a cached
    rerun costs reading one PNG header per pair.
    """
    errors = []
    for manifest in manifests:
        path = sheet_path(out_dir, manifest["pair"])
        signature = _signature(manifest, run_previews(manifest))
        try:
            if read_metadata(path)[0].get(_SIGNATURE_ATTRIBUTE) == signature:
                continue
        except InputError:
            pass  # no sheet yet, or an unreadable one: make it
        sheet = contact_sheet(manifest)
        if sheet is not None:
            try:
                write_image(path, sheet[0], {_SIGNATURE_ATTRIBUTE: signature})
            except OutputError as error:
                errors.append(str(error))
    return errors


def contact_sheet(manifest: dict[str, Any]) -> tuple[np.ndarray, list[Tile]] | None:
    """The sheet of the run of ``manifest`` and where each preview sits on it; None when no
    preview is in the cache. Previews are scaled to one height and laid in rows, graph order."""
    pictures = []
    for preview in run_previews(manifest):
        try:
            pictures.append((preview, preview.pixels()))
        except InputError:
            continue  # removed from the cache since the run: the sheet shows the rest
    if not pictures:
        return None
    tiles = _layout(pictures)
    width = max(tile.left + tile.width for tile in tiles) + _GAP
    height = max(tile.top + tile.height for tile in tiles) + _GAP
    sheet = np.empty((height, width, 3), np.uint8)
    sheet[:] = _BACKGROUND
    title_origin = (_GAP + 4, _TITLE_HEIGHT - 15)
    _put_text(sheet, _title(manifest), title_origin, _TITLE_SCALE, width - 2 * _GAP)
    for tile, (_, pixels) in zip(tiles, pictures, strict=True):
        resized = cv2.resize(pixels, (tile.width, tile.height), interpolation=cv2.INTER_AREA)
        sheet[tile.top : tile.top + tile.height, tile.left : tile.left + tile.width] = resized
        baseline = (tile.left + 4, tile.top - 10)
        _put_text(sheet, tile.preview.caption, baseline, _LABEL_SCALE, tile.width - 8)
    return sheet, tiles


def _layout(pictures: list[tuple[Preview, np.ndarray]]) -> list[Tile]:
    """Rows of tiles TILE_HEIGHT high, filled left to right up to MAX_WIDTH."""
    tiles: list[Tile] = []
    left, row_top = _GAP, _TITLE_HEIGHT
    for preview, pixels in pictures:
        height, width = pixels.shape[:2]
        scale = min(TILE_HEIGHT / height, (MAX_WIDTH - 2 * _GAP) / width)
        tile_width, tile_height = max(1, round(width * scale)), max(1, round(height * scale))
        if left > _GAP and left + tile_width + _GAP > MAX_WIDTH:
            left, row_top = _GAP, row_top + _LABEL_HEIGHT + TILE_HEIGHT + _GAP
        tiles.append(Tile(preview, left, row_top + _LABEL_HEIGHT, tile_width, tile_height))
        left += tile_width + _GAP
    return tiles


def _signature(manifest: dict[str, Any], previews: list[Preview]) -> str:
    """Hash of what the sheet shows and of the code that draws it."""
    shown = [_title(manifest), module_code_hash(__name__)]
    shown += [f"{preview.key}/{preview.artifact}" for preview in previews]
    return hashlib.sha256("\n".join(shown).encode()).hexdigest()


def _title(manifest: dict[str, Any]) -> str:
    pipeline = Path(manifest.get("pipeline") or "?").stem
    found = len(manifest.get("highlights") or [])
    status = manifest["status"] if manifest["status"] == "ok" else f"FAILED: {manifest['error']}"
    return f"{manifest['pair']}   pipeline {pipeline}   {found} highlights   {status}"


def _put_text(
    sheet: np.ndarray, text: str, origin: tuple[int, int], scale: float, max_width: int
) -> None:
    """White text, cut short with '...' to fit ``max_width`` pixels."""
    while text and cv2.getTextSize(text, _FONT, scale, 1)[0][0] > max_width:
        text = text[:-4] + "..." if len(text) > 4 else ""
    cv2.putText(sheet, text, origin, _FONT, scale, (235, 235, 235), 1, cv2.LINE_AA)
