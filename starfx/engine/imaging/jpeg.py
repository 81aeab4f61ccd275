"""What OpenImageIO leaves out of JPEG files: the quality a JPEG was saved at, and its EXIF as
the standard lays it out.

OpenImageIO reports no quality for a JPEG it reads (its spec has ``jpeg:subsampling``, no
``CompressionQuality``), so ``estimated_quality`` reads it from the file's luminance
quantisation table: libjpeg, and so nearly every camera and editor, scales the standard's
table by the quality in one known way (``quality_table``).

``mend_exif`` puts back in the Exif IFD the tags OpenImageIO writes into IFD0 (``exif``).
"""

from __future__ import annotations

import struct
from functools import cache
from pathlib import Path

from starfx.engine.imaging import exif

MIN_QUALITY, MAX_QUALITY = 1, 100
DEFAULT_QUALITY = 95  # a JPEG result's, from a photo that is no JPEG
FULL_CHROMA_QUALITY = 90  # from this quality up, a JPEG keeps its colour at full resolution

# The standard's luminance table (ITU-T T.81, K.1), row by row, and the zigzag order of the
# 64 entries a DQT segment holds.
_LUMINANCE = (
    [16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55]
    + [14, 13, 16, 24, 40, 57, 69, 56, 14, 17, 22, 29, 51, 87, 80, 62]
    + [18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92]
    + [49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99]
)


def _zigzag_key(index: int) -> tuple[int, int]:
    """Where the entry ``index`` (row by row) comes in zigzag order: by anti-diagonal, each
    walked up (odd ones down) from its first column."""
    row, column = divmod(index, 8)
    return row + column, row if (row + column) % 2 else column


_ZIGZAG = sorted(range(64), key=_zigzag_key)
_HEADER_BYTES = 1 << 20  # the DQT segments come before the pixel data, after EXIF's 64 KB
_APP1, _DQT, _SOS = 0xE1, 0xDB, 0xDA
_EXIF_HEADER = b"Exif\0\0"
_MAX_SEGMENT = 0xFFFF - 2  # a segment's payload, its length field excluded


@cache
def quality_table(quality: int) -> tuple[int, ...]:
    """The luminance table libjpeg writes at ``quality`` (1-100), in zigzag order."""
    scale = 5000 // quality if quality < 50 else 200 - 2 * quality
    return tuple(min(max((_LUMINANCE[i] * scale + 50) // 100, 1), 255) for i in _ZIGZAG)


def estimated_quality(path: Path) -> int | None:
    """The quality (1-100) whose libjpeg luminance table is nearest the file's, or None when
    the file is no JPEG or holds no luminance table."""
    with open(path, "rb") as file:
        data = file.read(_HEADER_BYTES)
    table = _luminance_table(data)
    if table is None:
        return None
    qualities = range(MIN_QUALITY, MAX_QUALITY + 1)
    return min(qualities, key=lambda q: sum(map(abs, map(int.__sub__, quality_table(q), table))))


def writer_attributes(quality: int) -> dict[str, str]:
    """OpenImageIO's JPEG writer settings for ``quality``: colour at full resolution (4:4:4)
    from ``FULL_CHROMA_QUALITY`` up, at half of it each way (4:2:0) below."""
    subsampling = "4:4:4" if quality >= FULL_CHROMA_QUALITY else "4:2:0"
    return {"Compression": f"jpeg:{quality}", "jpeg:subsampling": subsampling}


def _segments(data: bytes) -> list[tuple[int, int, int]]:
    """(marker, start, end of its payload) of each segment before the pixel data; [] when
    ``data`` is no JPEG."""
    if data[:2] != b"\xff\xd8":
        return []
    segments, position = [], 2
    while position + 4 <= len(data) and data[position] == 0xFF:
        marker = data[position + 1]
        if marker == 0xFF:  # a fill byte
            position += 1
            continue
        (length,) = struct.unpack_from(">H", data, position + 2)
        segments.append((marker, position + 4, position + 2 + length))
        if marker == _SOS:
            break
        position += 2 + length
    return segments


def _luminance_table(data: bytes) -> list[int] | None:
    """The 64 entries of quantisation table 0, in zigzag order; None when there is none."""
    for marker, start, end in _segments(data):
        position = start
        while marker == _DQT and position < end:
            precision, table_id = data[position] >> 4, data[position] & 0x0F
            size = 128 if precision else 64
            body = data[position + 1 : position + 1 + size]
            if table_id == 0 and len(body) == size:
                return list(struct.unpack(">64H", body) if precision else body)
            position += 1 + size
    return None


def mend_exif(path: Path) -> None:
    """Rewrite the EXIF of the JPEG at ``path`` with every Exif IFD tag in the Exif IFD and
    each directory's entries in tag order, when it is not so; a file whose EXIF this cannot
    read (or holding a thumbnail or maker note, whose offsets it would move) is left as it is.
    Only the header is read unless the EXIF changes."""
    with open(path, "rb") as file:
        head = file.read(_HEADER_BYTES)
    for marker, start, end in _segments(head):
        if marker == _APP1 and head[start : start + len(_EXIF_HEADER)] == _EXIF_HEADER:
            mended = exif.mended(head[start + len(_EXIF_HEADER) : end])
            if mended is None or len(_EXIF_HEADER) + len(mended) > _MAX_SEGMENT:
                return
            segment = struct.pack(">H", 2 + len(_EXIF_HEADER) + len(mended)) + _EXIF_HEADER
            data = Path(path).read_bytes()
            Path(path).write_bytes(data[: start - 2] + segment + mended + data[end:])
            return
