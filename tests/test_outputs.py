"""What a run writes, as the photographer asks: a JPEG result's quality and chroma, the result's
name, no contact sheet, the EXIF in its sections, and the cache in the user's cache folder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from conftest import flat_lamp_image, run_starfx

from starfx.engine.imaging import jpeg
from starfx.engine.imaging.jpeg import estimated_quality, quality_table
from starfx.engine.run.planning import PairFiles
from starfx.engine.shoot.pairs import Pair
from starfx.engine.store.cache import default_cache_root
from starfx.errors import ConfigError

LENS = "RF24-105mm F4 L IS USM"
EXIF_IFD, GPS_IFD, LENS_MODEL = 0x8769, 0x8825, 0xA434


def _write_jpeg(path: Path, quality: int, subsampling: str = "4:2:0") -> Path:
    """A 450 x 300 night frame with one lamp, as OpenImageIO (libjpeg) saves it at ``quality``."""
    pixels = flat_lamp_image()
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 3, "uint8")
    spec.attribute("Compression", f"jpeg:{quality}")
    spec.attribute("jpeg:subsampling", subsampling)
    path.parent.mkdir(parents=True, exist_ok=True)
    output = oiio.ImageOutput.create(str(path))
    assert output.open(str(path), spec) and output.write_image(pixels), oiio.geterror()
    output.close()
    return path


def _attributes(path: Path) -> dict:
    image_input = oiio.ImageInput.open(str(path))
    try:
        return {a.name: a.value for a in image_input.spec().extra_attribs}
    finally:
        image_input.close()


def test_the_quality_estimate_reads_libjpegs_tables(tmp_path: Path):
    for quality in (10, 50, 75, 80, 92, 95, 100):
        assert estimated_quality(_write_jpeg(tmp_path / f"q{quality}.jpg", quality)) == quality
    assert quality_table(50)[:3] == (16, 11, 12)  # the standard's table, in zigzag order
    png = tmp_path / "a.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n")
    assert estimated_quality(png) is None


@pytest.mark.parametrize(("quality", "subsampling"), [(80, "4:2:0"), (95, "4:4:4")])
def test_a_jpeg_result_keeps_the_photos_quality(tmp_path: Path, quality: int, subsampling: str):
    # The input's own subsampling is the other one: the result's follows its quality.
    other = "4:4:4" if subsampling == "4:2:0" else "4:2:0"
    photo = _write_jpeg(tmp_path / "shoot" / "night.jpg", quality, other)
    run = run_starfx(str(photo), "--quiet", out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    result = tmp_path / "out" / "night.jpg"
    assert abs(estimated_quality(result) - quality) <= 1
    assert _attributes(result)["jpeg:subsampling"] == subsampling
    assert run.manifest("night")["output"]["quality"] == quality


def test_quality_flag_sets_it_and_a_change_rewrites_the_result(tmp_path: Path):
    photo = _write_jpeg(tmp_path / "shoot" / "night.jpg", 95)
    out, cache = tmp_path / "out", tmp_path / "cache"
    run = run_starfx(str(photo), "--quiet", "--quality", "70", out=out, cache=cache)
    assert run.returncode == 0, run.stderr
    assert estimated_quality(out / "night.jpg") == 70
    assert _attributes(out / "night.jpg")["jpeg:subsampling"] == "4:2:0"
    again = run_starfx(str(photo), "--quiet", "--quality", "90", out=out, cache=cache)
    assert again.returncode == 0, again.stderr
    assert estimated_quality(out / "night.jpg") == 90
    assert _attributes(out / "night.jpg")["jpeg:subsampling"] == "4:4:4"
    for bad in ("0", "101", "high"):
        refused = run_starfx(str(photo), "--quality", bad, out=out, cache=cache)
        assert refused.returncode == 2
        assert len(refused.stderr.strip().splitlines()) == 1, refused.stderr


def test_name_pattern_names_the_result_only(tmp_path: Path):
    photo = _write_jpeg(tmp_path / "shoot" / "DSC_0042.jpg", 90)
    out, cache = tmp_path / "out", tmp_path / "cache"
    run = run_starfx(str(photo), "--quiet", "--name", "{stem}-star", out=out, cache=cache)
    assert run.returncode == 0, run.stderr
    assert (out / "DSC_0042-star.jpg").is_file()
    assert not (out / "DSC_0042.jpg").exists()
    assert (out / "DSC_0042.json").is_file() and (out / "DSC_0042.sheet.png").is_file()
    assert run.manifest("DSC_0042")["output"]["path"] == str(out / "DSC_0042-star.jpg")
    dry = subprocess.run(
        [sys.executable, "-m", "starfx", "run", str(photo), "-o", str(out), "--cache", str(cache)]
        + ["--name", "{stem}-star", "-n", "--json"],
        capture_output=True,
        text=True,
    )
    assert dry.returncode == 0, dry.stderr
    verdicts = json.loads(dry.stdout)["pairs"][0]["nodes"]
    assert all(v["verdict"] == "cached" for v in verdicts.values()), verdicts


@pytest.mark.parametrize(
    "pattern", ["{nope}", "out/{name}", "", "{stem:>9}", "{name", "run", "{name}.sheet"]
)
def test_a_bad_name_pattern_is_one_line_and_exit_2(tmp_path: Path, pattern: str):
    photo = _write_jpeg(tmp_path / "shoot" / "night.jpg", 90)
    for dry in ([], ["-n"]):
        run = run_starfx(
            str(photo), "--name", pattern, *dry, out=tmp_path / "out", cache=tmp_path / "cache"
        )
        assert run.returncode == 2, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr
        assert "--name" in run.stderr
    assert not (tmp_path / "cache").exists()  # nothing computed


def test_two_pairs_of_one_result_name_are_refused(tmp_path: Path):
    pairs = [Pair("a", tmp_path / "x" / "a.jpg", tmp_path / "x" / "a.jpg")]
    pairs.append(Pair("b", tmp_path / "y" / "A.jpg", tmp_path / "y" / "A.jpg"))
    assert PairFiles().result_names(pairs) == {"a": "a.jpg", "b": "b.jpg"}
    with pytest.raises(ConfigError, match="'a' and 'b' would both write the result"):
        PairFiles(result_name="{stem}").result_names(pairs)
    with pytest.raises(ConfigError, match="would both write"):
        PairFiles(result_name="star").result_names(pairs)
    assert PairFiles(result_name="{stem}", result_format="png").result_names(pairs[:1]) == {
        "a": "a.png"
    }


def test_no_sheet_is_no_sheets(tmp_path: Path):
    photo = _write_jpeg(tmp_path / "shoot" / "night.jpg", 90)
    for flag, out in (("--no-sheet", "one"), ("--no-sheets", "two")):
        run = run_starfx(str(photo), "--quiet", flag, out=tmp_path / out, cache=tmp_path / "c")
        assert run.returncode == 0, run.stderr
        assert (tmp_path / out / "night.jpg").is_file()
        assert not list((tmp_path / out).glob("*.sheet.png"))
    text = subprocess.run(
        [sys.executable, "-m", "starfx", "run", "--help"], capture_output=True, text=True
    ).stdout
    assert "--no-sheet is --no-sheets" in " ".join(text.split())


@pytest.mark.parametrize(
    ("result_format", "suffix"), [("same", ".jpg"), ("png", ".png"), ("tiff", ".tif")]
)
def test_lens_model_stays_in_the_exif_ifd(tmp_path: Path, result_format: str, suffix: str):
    image = pytest.importorskip("PIL.Image")  # an EXIF writer and reader of its own
    photo = tmp_path / "shoot" / "IMG_0412.jpg"
    photo.parent.mkdir()
    exif = image.Exif()
    exif[0x010F], exif[0x0110] = "Canon", "EOS R6"
    exif.get_ifd(EXIF_IFD).update({0x9003: "2024:05:01 21:30:00", LENS_MODEL: LENS})
    exif.get_ifd(GPS_IFD).update({1: "N", 2: (52.0, 30.0, 0.0), 3: "E", 4: (13.0, 24.0, 0.0)})
    image.fromarray(flat_lamp_image()).save(photo, quality=88, exif=exif)
    assert image.open(photo).getexif().get_ifd(EXIF_IFD)[LENS_MODEL] == LENS
    run = run_starfx(
        str(photo), "--quiet", "--format", result_format, out=tmp_path / "out", cache=tmp_path / "c"
    )
    assert run.returncode == 0, run.stderr
    result = tmp_path / "out" / f"IMG_0412{suffix}"
    attributes = _attributes(result)
    assert attributes["Exif:LensModel"] == LENS
    assert attributes["Exif:DateTimeOriginal"] == "2024:05:01 21:30:00"
    assert attributes["Software"].startswith("starfx ")
    written = image.open(result).getexif()
    assert LENS_MODEL not in written  # IFD0: where OpenImageIO alone puts it
    assert written.get_ifd(EXIF_IFD)[LENS_MODEL] == LENS
    assert (written[0x010F], written[0x0110]) == ("Canon", "EOS R6")
    assert written.get_ifd(EXIF_IFD)[0x9003] == "2024:05:01 21:30:00"
    gps = written.get_ifd(GPS_IFD)
    assert (gps[1], gps[3]) == ("N", "E")
    assert np.allclose([float(v) for v in gps[2]], (52.0, 30.0, 0.0))
    assert written[0x0131].startswith("starfx ")  # Software, in IFD0


def test_the_default_cache_is_the_users_cache_folder(tmp_path: Path, monkeypatch):
    photo = _write_jpeg(tmp_path / "shoot" / "night.jpg", 90)
    environment = {k: v for k, v in os.environ.items() if k != "STARFX_CACHE"}
    environment.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), HOME=str(tmp_path / "home"))
    work = tmp_path / "work"
    work.mkdir()
    done = subprocess.run(
        [sys.executable, "-m", "starfx", "run", str(photo), "-o", str(tmp_path / "out")]
        + ["--quiet"],
        capture_output=True,
        text=True,
        env=environment,
        cwd=work,
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "xdg" / "starfx" / "entries").is_dir()
    assert not list(work.iterdir())  # nothing in the folder the command ran in
    manifest = json.loads((tmp_path / "out" / "night.json").read_text())
    assert manifest["cache"] == str((tmp_path / "xdg" / "starfx").resolve())

    monkeypatch.delenv("STARFX_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_root(None) == (tmp_path / "home" / ".cache" / "starfx").resolve()
    monkeypatch.setattr(sys, "platform", "darwin")
    mac = tmp_path / "home" / "Library" / "Caches" / "starfx"
    assert default_cache_root(None) == mac.resolve()
    monkeypatch.setenv("XDG_CACHE_HOME", "relative")  # not absolute: ignored, as XDG says
    assert default_cache_root(None) == mac.resolve()


def test_mending_the_exif_keeps_every_tag_and_value(tmp_path: Path):
    image = pytest.importorskip("PIL.Image")
    spec = oiio.ImageSpec(64, 64, 3, "uint8")
    tags = {
        "Exif:LensMake": "Canon",
        "Exif:LensModel": LENS,
        "Exif:BodySerialNumber": "0123",
        "Exif:FocalLength": 35.0,
        "Exif:PhotographicSensitivity": 3200,
        "ImageDescription": "a street at night",
        "Copyright": "me",
    }
    for name, value in tags.items():
        spec.attribute(name, value)
    spec.attribute("Exif:LensSpecification", oiio.TypeDesc("float[4]"), (24.0, 105.0, 4.0, 4.0))
    path = str(tmp_path / "tags.jpg")
    output = oiio.ImageOutput.create(path)
    assert output.open(path, spec) and output.write_image(np.zeros((64, 64, 3), np.uint8))
    output.close()
    assert LENS_MODEL in image.open(path).getexif()  # OpenImageIO's own: in IFD0
    before = _attributes(Path(path))
    jpeg.mend_exif(Path(path))
    assert _attributes(Path(path)) == before
    written = image.open(path).getexif()
    assert LENS_MODEL not in written and written.get_ifd(EXIF_IFD)[LENS_MODEL] == LENS
    assert written.get_ifd(EXIF_IFD)[0xA432] == (24.0, 105.0, 4.0, 4.0)  # LensSpecification
    assert (written[0x010E], written[0x8298]) == ("a street at night", "me")
    mended = Path(path).read_bytes()
    jpeg.mend_exif(Path(path))
    assert Path(path).read_bytes() == mended  # laid out as the standard says: left as it is
