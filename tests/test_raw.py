"""Camera RAW through rawpy: a DNG pair made from a synthetic Bayer mosaic runs end to end, its
highlights where the sensor clipped, its stars those of the same scene as a 16-bit TIFF."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_starfx

from starfx.engine.imaging.imageio import read_image, write_image

rawpy = pytest.importorskip("rawpy", reason="RAW needs the raw extra")
pidng = pytest.importorskip("pidng.core", reason="the DNG writer of the test extra")

WHITE = 4095  # a 12-bit sensor


def _write_dng(path: Path, linear: np.ndarray) -> None:
    """``linear`` RGB (0..1) as the RGGB mosaic of a 12-bit sensor, clipped at its white."""
    from pidng.core import RAW2DNG, DNGTags, Tag
    from pidng.defs import (
        CalibrationIlluminant,
        CFAPattern,
        DNGVersion,
        Orientation,
        PhotometricInterpretation,
        PreviewColorSpace,
    )

    height, width = linear.shape[:2]
    mosaic = np.empty((height, width), np.float64)
    mosaic[0::2, 0::2] = linear[0::2, 0::2, 0]
    mosaic[0::2, 1::2] = linear[0::2, 1::2, 1]
    mosaic[1::2, 0::2] = linear[1::2, 0::2, 1]
    mosaic[1::2, 1::2] = linear[1::2, 1::2, 2]
    sensels = np.round(np.clip(mosaic, 0, 1) * WHITE).astype(np.uint16)
    tags = DNGTags()
    for tag, value in (
        (Tag.ImageWidth, width),
        (Tag.ImageLength, height),
        (Tag.TileWidth, width),
        (Tag.TileLength, height),
        (Tag.Orientation, Orientation.Horizontal),
        (Tag.PhotometricInterpretation, PhotometricInterpretation.Color_Filter_Array),
        (Tag.SamplesPerPixel, 1),
        (Tag.BitsPerSample, 16),
        (Tag.CFARepeatPatternDim, [2, 2]),
        (Tag.CFAPattern, CFAPattern.RGGB),
        (Tag.BlackLevel, 0),
        (Tag.WhiteLevel, WHITE),
        (
            Tag.ColorMatrix1,
            [[1, 1], [0, 1], [0, 1], [0, 1], [1, 1], [0, 1], [0, 1], [0, 1], [1, 1]],
        ),
        (Tag.CalibrationIlluminant1, CalibrationIlluminant.D65),
        (Tag.AsShotNeutral, [[1, 1], [1, 1], [1, 1]]),
        (Tag.BaselineExposure, [[0, 1]]),
        (Tag.Make, "Sony"),
        (Tag.Model, "Synthetic 12-bit"),
        (Tag.DNGVersion, DNGVersion.V1_4),
        (Tag.DNGBackwardVersion, DNGVersion.V1_2),
        (Tag.PreviewColorSpace, PreviewColorSpace.sRGB),
    ):
        tags.set(tag, value)
    writer = RAW2DNG()
    writer.options(tags, path=str(path.parent), compress=False)
    writer.convert(sensels, filename=path.stem)


@pytest.fixture(scope="module")
def shoots(demo_run, tmp_path_factory) -> dict[str, Path]:
    """The demo as a DNG pair and, the same linear light, as a 16-bit TIFF pair."""
    folder = tmp_path_factory.mktemp("raw")
    found = {"raw": folder / "raw", "tiff": folder / "tiff"}
    for shoot in found.values():
        shoot.mkdir()
    for side, suffix in (("base", "L"), ("match", "R")):
        srgb = read_image(demo_run.manifest()[side]).pixels.astype(np.float64) / 255.0
        linear = srgb**2.2
        _write_dng(found["raw"] / f"night_{suffix}.dng", linear)
        write_image(
            found["tiff"] / f"night_{suffix}.tif", np.round(linear * 65535).astype(np.uint16)
        )
    return found


def _run(shoot: Path, tmp_path: Path, name: str) -> dict:
    out = tmp_path / name
    done = run_starfx("--quiet", str(shoot), out=out, cache=tmp_path / "cache")
    assert done.returncode == 0, done.stderr
    return json.loads((out / "night.json").read_text())


def test_a_raw_pair_runs_end_to_end_as_the_tiff_of_its_scene(shoots, tmp_path):
    from scipy.stats import spearmanr

    raw, tiff = _run(shoots["raw"], tmp_path, "raw"), _run(shoots["tiff"], tmp_path, "tiff")
    assert raw["decode"]["base"]["white_level"].split()[0] == str(WHITE)
    assert raw["decode"]["base"]["demosaic"] == "AHD"
    assert raw["decode"]["base"]["colour"] == "the camera's RGB (no colour matrix)"
    lamps = [h for h in tiff["highlights"] if h["luminance"] > 0]
    assert len(lamps) >= 10
    matched = []
    for lamp in lamps:
        near = [
            h
            for h in raw["highlights"]
            if abs(h["x"] - lamp["x"]) < 3 and abs(h["y"] - lamp["y"]) < 3
        ]
        assert near, f"the RAW finds the lamp at {lamp['x']}, {lamp['y']}"
        matched.append((lamp["luminance"], near[0]["luminance"]))
    assert spearmanr(*zip(*matched, strict=False)).statistic >= 0.95
    result = read_image(Path(raw["output"]["path"]))
    assert Path(raw["output"]["path"]).suffix == ".tif" and result.pixels.dtype == np.uint16
    assert result.attributes["Make"] == "Sony"


def test_a_raw_s_highlights_are_where_the_sensor_clipped(shoots):
    from starfx.engine.imaging.imageio import read_metadata

    image = read_image(shoots["raw"] / "night_L.dng")
    metadata = (image.attributes, image.attribute_types, image.pixel_type)
    assert read_metadata(shoots["raw"] / "night_L.dng") == metadata, "the same, undecoded"
    decoded = image.pixels
    assert decoded.dtype == np.uint16 and decoded.max() >= 65534
    srgb = read_image(shoots["tiff"] / "night_L.tif").pixels
    clipped = np.all(srgb >= 65534, axis=2)
    assert clipped.sum() > 100
    assert np.median(decoded[clipped].min(axis=1)) >= 65534, "white, at full scale"


DAMAGES = ("truncated", "empty", "jpeg")  # the last: a JPEG renamed .cr2


@pytest.mark.slow  # a hostile-input variant: CI runs it
def test_a_damaged_raw_fails_its_pair_alone(shoots, demo_run, tmp_path):
    shoot = tmp_path / "shoot"
    shoot.mkdir()
    for side in "LR":
        (shoot / f"good_{side}.dng").write_bytes((shoots["raw"] / f"night_{side}.dng").read_bytes())
    data = (shoots["raw"] / "night_L.dng").read_bytes()
    damaged = {
        "truncated": data[:4000],
        "empty": b"",
        "jpeg": Path(demo_run.manifest()["base"]).read_bytes(),
    }
    for damage in DAMAGES:
        (shoot / f"{damage}_L.cr2").write_bytes(damaged[damage])
        (shoot / f"{damage}_R.cr2").write_bytes(data)
    out = tmp_path / "out"
    done = run_starfx("--quiet", str(shoot), out=out, cache=tmp_path / "cache")
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    summary = json.loads((out / "run.json").read_text())["pairs"]
    assert summary["good"]["status"] == "ok"
    for damage in DAMAGES:
        error = summary[damage]["error"]
        assert summary[damage]["status"] == "failed", damage
        assert error.startswith(str(shoot / f"{damage}_L.cr2")) and "\n" not in error, error


def test_the_decode_params_are_a_pipeline_s_and_part_of_the_keys(shoots, tmp_path):
    from starfx.engine.graph.pipeline import load_pipeline
    from starfx.engine.run.planning import plan_pair
    from starfx.engine.shoot.pairs import discover_pairs
    from starfx.engine.store.cache import Cache
    from starfx.errors import ConfigError

    pair = discover_pairs([shoots["raw"]]).pairs[0]
    cache = Cache(tmp_path / "cache")
    default = plan_pair(pair, load_pipeline("default"), cache)
    daylight = plan_pair(pair, load_pipeline("default", ["decode.white_balance=daylight"]), cache)
    assert all(default.keys[name] != daylight.keys[name] for name in default.keys)
    written = tmp_path / "dcb.yaml"
    written.write_text("extends: default\ndecode: {demosaic: DCB}\n")
    assert load_pipeline(written).decode == {"demosaic": "DCB", "white_balance": "camera"}
    with pytest.raises(ConfigError, match="decode.demosaic must be one of AHD"):
        load_pipeline("default", ["decode.demosaic=AMAZE"])
    with pytest.raises(ConfigError, match="unknown decode param 'demosiac'; did you mean"):
        load_pipeline("default", ["decode.demosiac=DCB"])
