"""Phones' HEIC photos: read through pillow-heif, paired by capture time, results in a format
starfx writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_starfx

from starfx.engine.imaging.imageio import read_header, read_image, read_metadata

pillow_heif = pytest.importorskip("pillow_heif", reason="HEIC needs the heic extra")


def _write_heic(path: Path, pixels: np.ndarray, when: str) -> None:
    from PIL import Image

    exif = Image.Exif()
    exif[271], exif[272] = "Apple", "iPhone 15"
    inner = exif.get_ifd(0x8769)
    inner[36867] = when
    height, width = pixels.shape[:2]
    image = pillow_heif.from_bytes(mode="RGB", size=(width, height), data=pixels.tobytes())
    image.save(path, quality=95, exif=exif.tobytes())


@pytest.fixture(scope="module")
def phone_shoot(demo_run, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("phone") / "shoot"
    folder.mkdir()
    for number, side in ((1, "base"), (2, "match")):
        pixels = read_image(demo_run.manifest()[side]).pixels
        _write_heic(folder / f"IMG_{number:04d}.HEIC", pixels, f"2026:12:01 21:00:0{number}")
    return folder


def test_a_heic_reads_with_its_camera_and_capture_time(phone_shoot: Path):
    image = read_image(phone_shoot / "IMG_0001.HEIC")
    assert image.pixels.dtype == np.uint8 and image.pixels.shape[2] == 3
    width, height, attributes = read_header(phone_shoot / "IMG_0001.HEIC")
    assert (height, width) == image.pixels.shape[:2]
    assert attributes["Make"] == "Apple" and attributes["Exif:DateTimeOriginal"].endswith("01")
    metadata = (image.attributes, image.attribute_types, image.pixel_type)
    assert read_metadata(phone_shoot / "IMG_0001.HEIC") == metadata


@pytest.mark.parametrize("chosen, suffix", [("same", ".tif"), ("jpg", ".jpg")])
def test_a_heic_pair_runs_end_to_end_into_the_format_chosen(phone_shoot, tmp_path, chosen, suffix):
    out = tmp_path / "out"
    args = ("--quiet", str(phone_shoot), "--format", chosen)
    done = run_starfx(*args, out=out, cache=tmp_path / "cache")
    assert done.returncode == 0, done.stderr
    manifest = json.loads((out / "IMG_0001.json").read_text())
    assert manifest["paired_by"] == "capture time: 1.0 s apart"
    assert len(manifest["highlights"]) >= 10, "the demo's lamps, through HEVC"
    result = out / f"IMG_0001{suffix}"
    assert Path(manifest["output"]["path"]) == result
    written = read_image(result)
    assert written.pixels.dtype == np.uint8 and written.attributes["Make"] == "Apple"
    photo = read_image(phone_shoot / "IMG_0001.HEIC").pixels.astype(np.int16)
    assert np.abs(written.pixels.astype(np.int16) - photo).max() > 100, "stars were added"


@pytest.mark.slow  # a hostile-input variant: CI runs it
def test_a_damaged_heic_fails_its_pair_alone(phone_shoot, tmp_path):
    shoot = tmp_path / "shoot"
    shoot.mkdir()
    for name in ("IMG_0001.HEIC", "IMG_0002.HEIC"):
        (shoot / name).write_bytes((phone_shoot / name).read_bytes())
    (shoot / "broken").mkdir()  # a folder of two: a pair
    (shoot / "broken" / "a.heic").write_bytes((phone_shoot / "IMG_0001.HEIC").read_bytes()[:600])
    (shoot / "broken" / "b.heic").write_bytes(b"")
    out = tmp_path / "out"
    done = run_starfx("--quiet", str(shoot), out=out, cache=tmp_path / "cache")
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    summary = json.loads((out / "run.json").read_text())["pairs"]
    assert summary["IMG_0001"]["status"] == "ok"
    assert summary["broken"]["status"] == "failed"
    error = summary["broken"]["error"]
    assert error.startswith(str(shoot / "broken" / "a.heic")) and "\n" not in error
