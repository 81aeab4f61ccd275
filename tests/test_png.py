"""The parallel PNG encoder: valid streams every reader opens, bytes independent of threads."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from test_imageio import _random

from starfx.engine.imaging import png
from starfx.engine.imaging.imageio import read_image, write_image


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_png_rows_deflated_in_pieces_open_in_libpng_and_oiio(tmp_path: Path, channels, dtype):
    """Several pieces (the rows are over 2 MB), each ending at a sync flush: one valid zlib
    stream (its Adler-32 checked by zlib), the same pixels through both decoders."""
    import zlib

    import cv2

    pixels = _random((1500, 1500, channels), dtype, seed=channels)
    path = tmp_path / "big.png"
    write_image(path, pixels, {"DateTime": "2024:01:02 03:04:05"})
    chunks = png.png_chunks(path.read_bytes())
    stream = b"".join(body for kind, body in chunks if kind == b"IDAT")
    assert sum(kind == b"IDAT" for kind, _ in chunks) > 2 and zlib.decompress(stream)
    assert np.array_equal(read_image(path).pixels, pixels)
    decoded = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    decoded = decoded[:, :, None] if decoded.ndim == 2 else decoded[:, :, ::-1]
    assert decoded.dtype == dtype and np.array_equal(decoded, pixels)
    assert read_image(path).attributes["DateTime"] == "2024:01:02 03:04:05"


def test_png_bytes_do_not_depend_on_the_number_of_threads(tmp_path: Path):
    pixels = _random((900, 1000, 3), np.uint8)
    before = cv2.getNumThreads()  # the engine's core budget, which the PNG writer follows
    try:
        for threads in (1, 4):
            cv2.setNumThreads(threads)
            write_image(tmp_path / f"{threads}.png", pixels)
    finally:
        cv2.setNumThreads(before)
    assert (tmp_path / "1.png").read_bytes() == (tmp_path / "4.png").read_bytes()


def test_adler32_combine_is_the_checksum_of_the_joined_bytes():
    import zlib

    first, second = bytes(range(256)) * 300, b"\xff" * 70_001
    combined = png.adler32_combine(zlib.adler32(first), zlib.adler32(second), len(second))
    assert combined == zlib.adler32(first + second)
