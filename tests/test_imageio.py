"""Every artifact kind round-trips bit-exactly through the engine's writers."""

from pathlib import Path

import numpy as np
import pytest

from starfx.engine.imaging.imageio import read_image, read_metadata, write_image
from starfx.engine.store.artifacts import read_artifact, write_artifact
from starfx.errors import InputError


def _random(shape, dtype, seed=0):
    rng = np.random.default_rng(seed)
    if np.issubdtype(dtype, np.integer):
        return rng.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)
    return (rng.standard_normal(shape) * 100).astype(dtype)


def test_a_large_array_is_deflated_when_integer_or_one_value_throughout(tmp_path: Path):
    """Float noise does not deflate and is kept as .npy; a lone shot's all-zero upsampling
    coefficients (4.3 MB at 24 MP) and integer label maps do, a web photo's too; ORB's
    descriptors (5000 of 32 random bytes) stay as they are."""
    shape = (2, 600, 900)
    web_labels = np.zeros((512, 768), np.uint16)
    web_labels[100:104, 200:205] = 1
    arrays = {
        "noise": (_random(shape, np.float32), ".npy"),
        "zeros": (np.zeros(shape, np.float32), ".npz"),
        "labels": (np.zeros(shape, np.int32), ".npz"),
        "web_labels": (web_labels, ".npz"),
        "descriptors": (_random((5000, 32), np.uint8), ".npy"),
        "unknown": (np.full(shape, np.nan, np.float32), ".npy"),
        "small": (np.zeros((2, 10, 10), np.float32), ".npy"),
    }
    for name, (value, suffix) in arrays.items():
        path = write_artifact(tmp_path, name, "array", value)
        assert path.suffix == suffix, name
        assert np.array_equal(read_artifact(path, "array"), value, equal_nan=True), name
    assert (tmp_path / "zeros.npz").stat().st_size < 50_000
    assert (tmp_path / "web_labels.npz").stat().st_size < 20_000


@pytest.mark.parametrize(
    "kind, value",
    [
        ("image", _random((31, 47, 3), np.uint8)),
        ("image", _random((31, 47, 3), np.uint16)),
        ("image", _random((31, 47, 3), np.float32)),
        ("array", _random((5, 32), np.uint8)),
        ("array", np.eye(3) * 1.0 / 3.0),
        ("table", {"a": [1, 2.5, None], "b": {"c": "text"}}),
    ],
)
def test_artifact_round_trips_exactly(tmp_path: Path, kind, value):
    path = write_artifact(tmp_path, "thing", kind, value)
    loaded = read_artifact(path, kind)
    if isinstance(value, dict):
        assert loaded == value
    else:
        assert loaded.dtype == value.dtype and loaded.shape == value.shape
        assert np.array_equal(loaded, value)


def test_map_keeps_nan_and_is_half_floats_in_a_single_channel_png(tmp_path: Path):
    disparity = np.arange(12 * 17, dtype=np.float32).reshape(12, 17)  # whole: exact in half
    disparity[3, 4] = np.nan
    path = write_artifact(tmp_path, "disparity", "map", disparity)
    assert path.suffix == ".png"
    raw = read_image(path).pixels
    assert raw.shape == (12, 17, 1) and raw.dtype == np.uint16
    # A 2-D array handed straight to OpenImageIO comes out scrambled; rows must stay rows.
    assert np.array_equal(raw[:, :, 0].view(np.float16), disparity, equal_nan=True)
    loaded = read_artifact(path, "map")
    assert loaded.dtype == np.float32 and np.array_equal(loaded, disparity, equal_nan=True)
    noisy = _random((31, 47), np.float32)
    error = np.abs(read_artifact(write_artifact(tmp_path, "n", "map", noisy), "map") - noisy)
    assert 0 < (error / np.abs(noisy)).max() <= 2**-9, "9 significant bits"


def test_a_map_of_an_older_cache_float_tiff_still_reads(tmp_path: Path):
    disparity = _random((12, 17), np.float32)
    write_image(tmp_path / "disparity.tif", disparity, {"compression": "none"})
    assert np.array_equal(read_artifact(tmp_path / "disparity.tif", "map"), disparity)


def test_a_preview_is_a_jpeg_close_to_its_pixels(tmp_path: Path):
    preview = np.linspace((0, 60, 120), (200, 255, 30), 31 * 47).reshape(31, 47, 3)
    preview = preview.astype(np.uint8)
    path = write_artifact(tmp_path, "preview", "preview", preview)
    loaded = read_artifact(path, "preview")
    assert path.suffix == ".jpg" and loaded.dtype == np.uint8 and loaded.shape == preview.shape
    assert np.abs(loaded.astype(int) - preview).mean() < 2


def test_metadata_survives_a_write(tmp_path: Path):
    path = tmp_path / "meta.png"
    write_image(path, _random((8, 9, 3), np.uint8), {"DateTime": "2024:01:02 03:04:05"})
    assert read_image(path).attributes["DateTime"] == "2024:01:02 03:04:05"


@pytest.mark.parametrize("suffix", [".jpg", ".tif"])
def test_metadata_alone_is_what_read_image_gives(tmp_path: Path, suffix):
    path = tmp_path / f"shot{suffix}"
    exif = {"Orientation": 6, "DateTime": "2024:01:02 03:04:05", "Make": "starfx"}
    write_image(path, _random((40, 60, 3), np.uint8), exif)
    image = read_image(path)
    assert read_metadata(path) == (image.attributes, image.attribute_types, image.pixel_type)
    assert image.pixel_type == "uint8"
    assert read_metadata(path)[0]["Orientation"] == 6
    with pytest.raises(InputError, match="--max-megapixels"):
        read_metadata(path, max_megapixels=0.001)
    with pytest.raises(InputError, match="no such file"):
        read_metadata(tmp_path / "gone.jpg")


def test_write_leaves_no_temporary_files(tmp_path: Path):
    write_image(tmp_path / "a.tif", _random((8, 9, 3), np.uint16))
    assert [p.name for p in tmp_path.iterdir()] == ["a.tif"]


@pytest.mark.parametrize(
    "content, words",
    [(b"", "empty"), (b"this is not an image", "not a readable image")],
)
def test_bad_files_give_one_line_errors_naming_the_file(tmp_path: Path, content, words):
    path = tmp_path / "shot.png"
    path.write_bytes(content)
    with pytest.raises(InputError) as raised:
        read_image(path)
    message = str(raised.value)
    assert str(path) in message and words in message and "\n" not in message


def test_a_truncated_png_is_named_damaged_with_its_cause_said_once(tmp_path: Path):
    """libpng's error text repeats the cause over three lines; the message keeps the first."""
    whole = tmp_path / "whole.png"
    write_image(whole, _random((300, 400, 3), np.uint8))
    path = tmp_path / "cut.png"
    path.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    with pytest.raises(InputError) as raised:
        read_image(path)
    message = str(raised.value)
    assert message.startswith(f"{path}: image data is damaged (") and "\n" not in message
    assert message.count("end of file") == 1, message


def test_half_float_pixels_are_written_back_as_half(tmp_path: Path):
    pixels = _random((20, 30, 3), np.float32)
    write_image(tmp_path / "half.exr", pixels, pixel_type="half")
    image = read_image(tmp_path / "half.exr")
    assert image.pixel_type == "half" and image.pixels.dtype == np.float32
    assert np.allclose(image.pixels, pixels, rtol=1e-3, atol=1e-3)  # half: 11 bits
    write_image(tmp_path / "float.exr", image.pixels)
    assert read_image(tmp_path / "float.exr").pixel_type == "float"
