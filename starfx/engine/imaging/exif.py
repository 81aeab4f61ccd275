"""EXIF blocks (a TIFF header and its IFDs) laid out as the standard says.

OpenImageIO 3.2 writes the Exif 2.3 tags of the Exif IFD (``LensModel``, ``LensMake``,
``LensSpecification``, ``BodySerialNumber``, ...: 0xA430 to 0xA43C, and ``CompositeImage``,
``Gamma``) into IFD0, and IFD0's entries out of tag order, in the EXIF of the JPEG and PNG files
it writes (its TIFF files, written through libtiff, are right): readers that follow the standard
(exiftool, photo libraries) then find no lens model, or a directory they reject. ``mended``
moves such tags into the Exif IFD and sorts every directory.
"""

from __future__ import annotations

import struct

_TYPE_BYTES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 13: 4}
_LONG = 4
_EXIF_POINTER, _GPS_POINTER, _INTEROP_POINTER, _MAKER_NOTE = 0x8769, 0x8825, 0xA005, 0x927C
_POINTERS = {  # the sub-IFDs each directory points to
    "ifd0": {_EXIF_POINTER: "exif", _GPS_POINTER: "gps"},
    "exif": {_INTEROP_POINTER: "interop"},
}
_ORDER = ("ifd0", "exif", "gps", "interop")

Entry = tuple[int, int, int, bytes]  # tag, type, count, value


def _in_exif_ifd(tag: int) -> bool:
    """A tag of the Exif IFD (CIPA DC-008): exposure, date, lens and image-taking tags."""
    return (
        tag in (0x829A, 0x829D, 0x8822, 0x8824)  # not 0x8825: the GPS IFD's pointer
        or 0x8827 <= tag <= 0x8835
        or 0x9000 <= tag <= 0x92FF
        or 0xA000 <= tag <= 0xA5FF
    )


def mended(tiff: bytes) -> bytes | None:
    """The EXIF block ``tiff`` with every Exif IFD tag in the Exif IFD and each directory's
    entries in tag order; None when it already is so, or when this cannot read it or would
    move what it holds (a thumbnail's IFD1, a maker note: offsets inside them would break)."""
    try:
        return _mended(tiff)
    except (struct.error, KeyError, ValueError):
        return None


def _mended(tiff: bytes) -> bytes | None:
    order = {b"II": "<", b"MM": ">"}[tiff[:2]]
    ifds: dict[str, list[Entry]] = {}
    (first,) = struct.unpack_from(order + "I", tiff, 4)
    if _read_ifd(tiff, order, first, "ifd0", ifds):
        return None  # an IFD1 follows: a thumbnail, whose offsets would move
    misplaced = [entry for entry in ifds["ifd0"] if _in_exif_ifd(entry[0])]
    unsorted = any(entries != sorted(entries) for entries in ifds.values())
    if any(tag == _MAKER_NOTE for entries in ifds.values() for tag, *_ in entries):
        return None
    if not misplaced and not unsorted:
        return None
    ifds["ifd0"] = [entry for entry in ifds["ifd0"] if entry not in misplaced]
    exif = ifds.setdefault("exif", [])
    exif += misplaced
    if not any(tag == _EXIF_POINTER for tag, *_ in ifds["ifd0"]):
        ifds["ifd0"].append((_EXIF_POINTER, _LONG, 1, bytes(4)))
    return _tiff_bytes(order, {name: sorted(ifds[name]) for name in _ORDER if name in ifds})


def _read_ifd(tiff: bytes, order: str, offset: int, name: str, ifds: dict) -> int:
    """Read the IFD at ``offset`` as ``name`` into ``ifds``, and the sub-IFDs it points to;
    the offset of the IFD after it (0: none)."""
    (count,) = struct.unpack_from(order + "H", tiff, offset)
    entries = []
    for index in range(count):
        at = offset + 2 + 12 * index
        tag, kind, number = struct.unpack_from(order + "HHI", tiff, at)
        size = _TYPE_BYTES[kind] * number
        if size > 4:
            (where,) = struct.unpack_from(order + "I", tiff, at + 8)
            value = tiff[where : where + size]
            if len(value) != size:
                raise ValueError("an EXIF value past the block's end")
        else:
            value = tiff[at + 8 : at + 12]
        entries.append((tag, kind, number, value))
        if tag in _POINTERS.get(name, {}):
            (where,) = struct.unpack_from(order + "I", value)
            _read_ifd(tiff, order, where, _POINTERS[name][tag], ifds)
    ifds[name] = entries
    (following,) = struct.unpack_from(order + "I", tiff, offset + 2 + 12 * count)
    return following


def _tiff_bytes(order: str, ifds: dict[str, list[Entry]]) -> bytes:
    """A TIFF header and ``ifds`` one after another, each followed by its values longer than
    4 bytes, the pointers to the sub-IFDs set."""
    offsets, position = {}, 8
    for name, entries in ifds.items():
        offsets[name] = position
        position += 6 + 12 * len(entries) + sum(_padded(len(v)) for *_, v in entries if len(v) > 4)
    out = bytearray(struct.pack(order + "2sHI", _order_mark(order), 42, 8))
    for name, entries in ifds.items():
        values = offsets[name] + 6 + 12 * len(entries)
        directory, data = bytearray(struct.pack(order + "H", len(entries))), bytearray()
        for tag, kind, number, value in entries:
            target = _POINTERS.get(name, {}).get(tag)
            if target is not None:
                value = struct.pack(order + "I", offsets[target]) if target in offsets else value
            if len(value) > 4:
                field = struct.pack(order + "I", values + len(data))
                data += value + bytes(_padded(len(value)) - len(value))
            else:
                field = value.ljust(4, b"\0")
            directory += struct.pack(order + "HHI", tag, kind, number) + field
        out += directory + struct.pack(order + "I", 0) + data
    return bytes(out)


def _order_mark(order: str) -> bytes:
    return b"II" if order == "<" else b"MM"


def _padded(size: int) -> int:
    return size + size % 2
