"""Rendering: Eq. 12 with gray and RGB textures, the linear-light mode, and formats end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from conftest import run_starfx

from starfx import diffraction
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.resources import shipped_dir
from starfx.engine.imaging.imageio import read_image, write_image
from starfx.errors import ConfigError
from starfx.stages import render
from starfx.synthetic import night_scene

RED = {"hue_deg": 0.0, "saturation": 0.9}


def _star(image: np.ndarray, luminance: float, colour: dict = RED, **params) -> np.ndarray:
    """``render.linear`` of one highlight at the image centre."""
    height, width = image.shape[:2]
    highlight = {"records": [{"x": width / 2, "y": height / 2, "radius_px": 3.0}]}
    params.setdefault("texture", diffraction.aperture_star(6, size=128, gamma=0.6))
    params.setdefault("size_fraction", 0.9)
    return render.linear(
        image,
        highlight,
        {"records": [colour]},
        {"records": [{"luminance": luminance}]},
        **params,
    )["image"]


def _visible_radius_px(before: np.ndarray, after: np.ndarray, level: float) -> float:
    """The farthest distance from the centre at which the star raised a channel by ``level``."""
    added = (after.astype(np.float64) - before.astype(np.float64)).max(axis=2)
    rows, cols = np.nonzero(added >= level)
    height, width = before.shape[:2]
    return float(np.hypot(cols - width / 2, rows - height / 2).max()) if len(rows) else 0.0


def _stored_format(path: Path) -> str:
    """The pixel format in the file (uint8, uint16, half, float), as OpenImageIO reads it."""
    image_input = oiio.ImageInput.open(str(path))
    try:
        return str(image_input.spec().format)
    finally:
        image_input.close()


def test_srgb_transfer_round_trips_and_matches_the_standard():
    encoded = np.linspace(0.0, 1.0, 1001, dtype=np.float32)
    np.testing.assert_allclose(render.linear_to_srgb(render.srgb_to_linear(encoded)), encoded, 1e-5)
    assert render.srgb_to_linear(np.float32(0.5)) == pytest.approx(0.2140, abs=1e-4)
    assert render.linear_to_srgb(np.float32(0.0031308)) == pytest.approx(0.04045, abs=1e-5)


def test_eq12_scales_each_channel_by_an_rgb_texture():
    image = np.zeros((41, 41, 3), np.uint8)
    alpha = np.zeros((5, 5, 3), np.float32)
    alpha[2, 2] = (1.0, 0.5, 0.25)
    result = render.render_stars(image, alpha, [(20.0, 20.0, np.array([1.0, 1.0, 1.0]))])
    assert tuple(result[20, 20]) == (255, 128, 64)


@pytest.mark.parametrize(
    "texture",
    [
        np.ones((9, 9), np.float32),  # a texture node's gray output
        np.ones((9, 9, 1), np.float32),  # the same read back from its EXR
        np.full((9, 9, 1), 65535, np.uint16),  # a shipped 16-bit PNG
        np.ones((9, 9, 4), np.float32),  # RGBA: the alpha channel is ignored
    ],
)
def test_texture_alpha_takes_every_texture_layout(texture):
    alpha = render.texture_alpha(texture, 7)
    assert alpha.dtype == np.float32 and alpha.shape[:2] == (7, 7)
    assert alpha.shape[2] == (3 if texture.ndim == 3 and texture.shape[2] == 4 else 1)
    assert alpha.max() == 1.0


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_linear_mode_keeps_the_pixel_type_and_leaves_the_rest_alone(dtype):
    image = np.full((151, 151, 3), 0.05, np.float32)
    if dtype is not np.float32:
        image = np.round(image * np.iinfo(dtype).max).astype(dtype)
    result = _star(image, 1.0)
    assert result.dtype == dtype and result.shape == image.shape
    assert np.array_equal(result[:8], image[:8]), "outside the tile nothing changes"
    assert np.any(result != image)


def test_linear_mode_adds_light_not_code_values():
    """The same star raises a dark pixel more in code values than a bright one (sRGB)."""
    dark = _star(np.full((151, 151, 3), 10, np.uint8), 0.2)
    bright = _star(np.full((151, 151, 3), 150, np.uint8), 0.2)
    ray = (slice(30, 60), 75)  # straight up from the centre, along a ray
    assert (dark[ray][:, 0].astype(int) - 10).max() > (bright[ray][:, 0].astype(int) - 150).max()


def test_the_core_is_white_hot_and_the_rays_keep_their_colour():
    image = np.full((151, 151, 3), 5, np.uint8)
    result = _star(image, 2.0).astype(int)
    assert tuple(result[75, 75]) == (255, 255, 255)
    ray = result[60, 75]  # 15 px up the vertical ray
    assert ray[0] > ray[1] + 40 and ray[0] > ray[2] + 40


def test_float_input_keeps_the_overshoot_of_a_bright_core():
    result = _star(np.full((151, 151, 3), 0.01, np.float32), 2.0)
    assert result[75, 75].min() > 10.0


def test_a_brighter_light_shows_more_of_the_same_pattern():
    """Fig. 5: the visible star grows with V_S, about as sqrt(V_S) for 1 / r^2 rays, while the
    pattern itself (light at one place over light at another) keeps its shape."""
    image = np.full((301, 301, 3), 0.002, np.float32)
    texture = diffraction.aperture_star(6, size=256, gamma=0.6)
    radii = [
        _visible_radius_px(image, _star(image, value, texture=texture), 0.002)
        for value in (0.001, 0.004, 0.016)
    ]
    assert radii[0] < radii[1] < radii[2]
    assert 1.5 < radii[1] / radii[0] < 2.6 and 1.5 < radii[2] / radii[1] < 2.6
    weak, strong = (_star(image, value, texture=texture) - image for value in (0.001, 0.016))
    probes = (slice(60, 130), 150)  # on the upward ray, where nothing saturates
    assert weak[probes][:, 0].min() > 5e-6
    np.testing.assert_allclose(strong[probes][:, 0] / weak[probes][:, 0], 16.0, rtol=1e-3)


def test_scale_sizing_shrinks_the_star_of_a_weaker_light():
    image = np.full((301, 301, 3), 0.002, np.float32)
    texture = diffraction.aperture_star(6, size=256, gamma=0.6)
    radii = [
        _visible_radius_px(
            image, _star(image, value, texture=texture, sizing="scale", size_fraction=0.8), 0.01
        )
        for value in (0.25, 1.0, 4.0)
    ]
    # Tile sides 1/4, 1/2 and 1 of the full one: the star doubles at each step.
    assert 1.6 < radii[1] / radii[0] < 2.8 and 1.6 < radii[2] / radii[1] < 2.8


def test_an_unknown_sizing_is_refused_when_the_pipeline_is_read():
    with pytest.raises(ConfigError, match="render.sizing must be one of luminance, scale"):
        load_pipeline("default", ["render.impl=linear", "render.sizing=huge"])


def test_16_bit_tiff_and_float_exr_round_trip_through_starfx_run(tmp_path: Path):
    """Linear light on a 16-bit TIFF and a float EXR pair: same type, bit depth and metadata
    out, the pixels away from stars untouched, the EXR keeping light above 1.0."""
    scene = night_scene(width=800, height=540)
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    meta = {"Artist": "night shooter", "ImageDescription": "f/2 hand-held"}
    for side, image in (("L", scene.base), ("R", scene.match)):
        write_image(pairs / f"deep_{side}.tif", image.astype(np.uint16) * 257, meta)
        linear = render.srgb_to_linear(image.astype(np.float32) / 255.0)
        write_image(pairs / f"hdr_{side}.exr", linear, meta)
    run = run_starfx(
        str(pairs),
        "--quiet",
        "-j",
        "2",
        "--set",
        "render.impl=linear",
        out=tmp_path / "out",
        cache=tmp_path / "cache",
    )
    assert run.returncode == 0, run.stderr
    for name, dtype in (("deep.tif", np.uint16), ("hdr.exr", np.float32)):
        source_name = name.replace(".", "_L.")
        source = read_image(pairs / source_name)
        result = read_image(tmp_path / "out" / name)
        assert result.pixels.dtype == dtype and result.pixels.shape == source.pixels.shape
        assert _stored_format(tmp_path / "out" / name) == _stored_format(pairs / source_name)
        for key, value in meta.items():
            assert result.attributes[key] == value
        assert run.manifest(name.split(".")[0])["nodes"]["render"]["impl"] == "linear"
        changed = np.any(result.pixels != source.pixels, axis=2)
        assert changed.mean() > 0.001, "stars were added"
        corner = (slice(-60, None), slice(0, 60))  # no lamp's star reaches this corner
        assert not changed[corner].any()
    hdr = read_image(tmp_path / "out" / "hdr.exr").pixels
    assert hdr.max() > 1.5, "a float image keeps the light of the star cores"


def test_balance_gives_every_texture_the_light_of_the_reference_star():
    """At one strength a star filter's thin rays reach as far as the default iris's; the
    default texture itself is unchanged (gain exactly 1)."""
    image = np.full((301, 301, 3), 20, np.uint8)
    highlight = {"records": [{"x": 150.0, "y": 150.0, "radius_px": 3.0}]}
    reaches = {}
    for name in ("aperture-6", "star-filter-4"):
        texture = read_image(shipped_dir("textures") / f"{name}.png").pixels
        gain = render.balanced_gain(render.texture_alpha(texture, 91), 91)
        assert gain == (1.0 if name == "aperture-6" else pytest.approx(2.48, abs=0.05))
        for balance in (True, False):
            drawn = render.eq12(
                image,
                highlight,
                {"records": [{"hue_deg": 0.0, "saturation": 0.0}]},
                {"records": [{"luminance": 0.5}]},
                texture=texture,
                balance=balance,
            )["image"]
            reaches[name, balance] = _visible_radius_px(image, drawn, 16)
    assert reaches["aperture-6", True] == reaches["aperture-6", False]
    assert reaches["star-filter-4", False] < 0.8 * reaches["aperture-6", True]
    assert reaches["star-filter-4", True] >= 0.9 * reaches["aperture-6", True]


def test_rotation_turns_the_star_and_zero_keeps_it():
    texture = read_image(shipped_dir("textures") / "aperture-6.png").pixels
    alpha = render.texture_alpha(texture, 91)
    assert render.rotated(alpha, 0.0) is alpha and render.rotated(alpha, 360.0) is alpha
    turned = render.rotated(alpha, 30.0)  # a 6-ray star: its rays where the gaps were, and 60:
    assert turned[45, 45, 0] == pytest.approx(1.0, abs=0.02)
    assert turned.mean() == pytest.approx(alpha.mean(), rel=0.05)
    rows, cols = np.mgrid[:91, :91]
    rays = np.hypot(rows - 45, cols - 45) > 8  # beyond the central glow

    def likeness(degrees: float) -> float:
        return np.corrcoef(render.rotated(alpha, degrees)[rays, 0], alpha[rays, 0])[0, 1]

    assert likeness(30.0) < 0.3 < 0.8 < likeness(60.0)
