"""The shipped texture library, spectral dispersion, and textures made by texture nodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_diffraction import expected_ray_angles_deg, ray_angles_deg

from starfx import cli, diffraction
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.registry import lookup
from starfx.engine.graph.resources import shipped_dir, shipped_file, shipped_names
from starfx.engine.imaging.imageio import read_image
from starfx.engine.run.execution import run_in_memory
from starfx.pixels import to_unit
from starfx.synthetic import night_scene

SHIPPED_RAYS = {
    "aperture-5": 10,
    "aperture-6": 6,
    "aperture-8": 8,
    "aperture-9": 18,
    "aperture-6-spectral": 6,
    "star-filter-4": 4,
    "star-filter-6": 6,
    "star-filter-8": 8,
}


def _shipped(name: str) -> np.ndarray:
    return to_unit(read_image(shipped_file("textures", name)).pixels)


def test_the_library_has_what_the_issue_asks_each_with_a_preview():
    assert set(SHIPPED_RAYS) == set(shipped_names("textures"))
    for name in SHIPPED_RAYS:
        preview = read_image(shipped_dir("textures") / "previews" / f"{name}.png").pixels
        assert preview.dtype == np.uint8 and preview.shape[0] == preview.shape[1] == 256


@pytest.mark.parametrize("name", sorted(SHIPPED_RAYS))
def test_shipped_texture_has_its_rays_and_a_dark_border(name):
    alpha = _shipped(name)
    peak = alpha.max()
    centre = alpha.shape[0] // 2
    assert np.all(alpha[centre, centre] == peak)
    border = np.concatenate([alpha[0], alpha[-1], alpha[:, 0], alpha[:, -1]])
    assert border.max() <= 1e-3 * peak
    rays = SHIPPED_RAYS[name]
    angles = ray_angles_deg(alpha.mean(axis=2))
    assert len(angles) == rays
    difference = (angles[:, None] - expected_ray_angles_deg(rays)[None, :] + 180) % 360 - 180
    assert np.abs(difference).min(axis=1).max() <= 1.0


@pytest.mark.parametrize(
    ("name", "args"),
    [
        ("aperture-6", ["--blades", "6"]),
        ("aperture-9", ["--blades", "9", "--roundness", "0.2"]),
        ("star-filter-4", ["--star-filter", "4"]),
    ],
)
def test_shipped_textures_are_the_generators_output(tmp_path: Path, name, args):
    """As textures/README.md says they were made: `starfx texture make ... --gamma 0.6`."""
    out, preview = tmp_path / f"{name}.png", tmp_path / "preview.png"
    command = [
        "texture",
        "make",
        *args,
        "--gamma",
        "0.6",
        "-o",
        str(out),
        "--preview",
        str(preview),
    ]
    assert cli.main(command) == 0
    made = read_image(out).pixels
    assert np.array_equal(made, read_image(shipped_file("textures", name)).pixels)
    shipped_preview = shipped_dir("textures") / "previews" / f"{name}.png"
    assert np.array_equal(read_image(preview).pixels, read_image(shipped_preview).pixels)


def test_make_writes_float_exr_and_rgb_with_dispersion(tmp_path: Path):
    out = tmp_path / "rainbow.exr"
    assert (
        cli.main(["texture", "make", "--blades", "8", "--dispersion", "0.5", "-o", str(out)]) == 0
    )
    pixels = read_image(out).pixels
    assert pixels.dtype == np.float32 and pixels.shape == (512, 512, 3)
    assert np.allclose(pixels[256, 256], 1.0)


def test_dispersion_spreads_the_long_wavelengths_farther():
    """Red light diffracts at larger angles than blue: across a ray, red reaches wider."""
    gray = diffraction.aperture_star(6, size=256)
    rgb = diffraction.aperture_star(6, size=256, dispersion=1.0)
    assert gray.ndim == 2 and rgb.shape == (256, 256, 3) and rgb.dtype == np.float32
    assert np.all(rgb[128, 128] == 1.0), "a white core"
    beside_ray = rgb[128 - 60, 128 + 3]  # 3 px beside the upward ray, 60 px out
    assert beside_ray[0] > 1.1 * beside_ray[2]
    for channel in range(3):  # each colour keeps the star's six rays
        assert len(ray_angles_deg(rgb[:, :, channel])) == 6
    np.testing.assert_allclose(rgb.mean(axis=2), gray, atol=0.12)


def test_dispersion_of_the_star_filter_and_its_limits():
    rgb = diffraction.star_filter(4, size=256, dispersion=0.7)
    assert rgb.shape == (256, 256, 3) and len(ray_angles_deg(rgb.mean(axis=2))) == 4
    with pytest.raises(ValueError, match="dispersion"):
        diffraction.aperture_star(dispersion=1.5)


def test_linear_intensity_undoes_the_tone():
    alpha = diffraction.aperture_star(6, size=128, gamma=0.6)
    light = diffraction.linear_intensity(alpha, 0.6)
    assert light[64, 64] == pytest.approx(1.0, rel=1e-3)
    ray = light[:64, 64][::-1]  # from the centre up the ray
    assert np.all(np.diff(ray[5:40]) < 0)
    assert ray[30] < 1e-3 < ray[2], "light falls over decades along a ray"


@pytest.mark.parametrize(
    ("impl", "params", "rays"),
    [
        ("aperture", {"blades": 5, "size": 256}, 10),
        ("aperture", {"blades": 8, "roundness": 0.2, "size": 256, "dispersion": 0.5}, 8),
        ("star-filter", {"points": 6, "size": 256}, 6),
    ],
)
def test_texture_stage_impls_make_float_textures(impl, params, rays):
    implementation = lookup("texture", impl)
    assert implementation.inputs == () and dict(implementation.outputs) == {"image": "image"}
    image = implementation.function(**{**implementation.defaults, **params})["image"]
    assert image.dtype == np.float32 and image.shape[:2] == (256, 256)
    gray = image.mean(axis=2) if image.ndim == 3 else image
    assert len(ray_angles_deg(gray)) == rays


def test_a_pipeline_renders_with_an_inline_texture(tmp_path: Path):
    scene = night_scene(width=800, height=540)
    pipeline_path = tmp_path / "eight.yaml"
    pipeline_path.write_text(
        "extends: default\n"
        "nodes:\n"
        "  render:\n"
        "    params:\n"
        "      texture: {impl: aperture, params: {blades: 8, size: 256}}\n"
    )
    names = ("highlights", "color", "luminance", "render")
    depth = run_in_memory(load_pipeline("default"), scene.base, scene.match)
    eight = run_in_memory(load_pipeline(pipeline_path), scene.base, scene.match)
    assert eight["render"]["image"].dtype == np.uint8
    assert not np.array_equal(eight["render"]["image"], depth["render"]["image"])
    for name in names[:3]:
        assert eight[name]["records"] == depth[name]["records"]
