"""The gallery: docs/recipes.md and docs/textures.md agree with the looks table and the shipped
textures, their pictures exist, and a look's picture differs from the default's as it says."""

from __future__ import annotations

import shlex
from pathlib import Path

import cv2
import numpy as np
import pytest

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.resources import shipped_names
from starfx.report.gallery import (
    CROP_SHARE,
    DEMO_SIZE,
    LOOKS,
    jpeg_bytes,
    render_looks,
    star_crop,
    texture_looks,
)
from starfx.report.gallery_pages import recipes_page, textures_page

DOCS = Path(__file__).resolve().parents[1] / "docs"
CROP = (0, 0, round(DEMO_SIZE[0] * CROP_SHARE[0]), round(DEMO_SIZE[1] * CROP_SHARE[1]))
BY_SLUG = {look.slug: look for look in LOOKS}


def _commands(page: str) -> list[str]:
    """The ``starfx run`` lines of the page's plain code blocks (not its YAML ones)."""
    commands, fence = [], None
    for line in page.splitlines():
        if line.startswith("```"):
            fence = line if fence is None else None
        elif fence == "```" and line.startswith("starfx run"):
            commands.append(line)
    return commands


def _parsed(command: str) -> tuple[bool, str, tuple[str, ...]]:
    """A command's input (a lone photo or a shoot), pipeline and ``--set`` overrides."""
    words = shlex.split(command)
    assert words[:2] == ["starfx", "run"] and words[3:5] == ["-o", "out"], command
    pipeline, overrides, rest = "default", [], words[5:]
    while rest:
        flag, value, *rest = rest
        assert flag in ("-p", "--set"), command
        if flag == "-p":
            pipeline = value
        else:
            overrides.append(value)
    return words[2] == "IMG.jpg", pipeline, tuple(overrides)


def test_every_command_on_the_recipes_page_is_a_look_and_every_look_is_there():
    page = (DOCS / "recipes.md").read_text()
    on_page = [_parsed(command) for command in _commands(page)]
    in_table = [(look.lone, look.pipeline, look.overrides) for look in LOOKS]
    assert sorted(on_page) == sorted(in_table)
    assert len(LOOKS) >= 6 and len(BY_SLUG) == len(LOOKS)
    for look in LOOKS:
        assert f"## {look.title}\n" in page and look.sentence in " ".join(page.split())
        assert f"](recipes/{look.slug}.jpg)" in page
        assert (DOCS / "recipes" / f"{look.slug}.jpg").is_file(), look.slug
    assert page == recipes_page(LOOKS, CROP), "docs/recipes.md is stale: run the gallery"


def test_every_shipped_texture_is_on_the_textures_page_with_its_pictures():
    page = (DOCS / "textures.md").read_text()
    names = shipped_names("textures")
    assert len(names) >= 8
    commands = {_parsed(command) for command in _commands(page)}
    for name in names:
        assert f"## {name}\n" in page
        assert (False, "default", (f"render.texture={name}",)) in commands
        assert (DOCS / "textures" / f"{name}.jpg").is_file(), name
        assert f"](../textures/previews/{name}.png)" in page
        assert (DOCS.parent / "textures" / "previews" / f"{name}.png").is_file(), name
    assert page == textures_page(texture_looks(), CROP), "docs/textures.md is stale"


def test_the_gallery_section_of_the_method_points_to_the_textures_page():
    method = (DOCS / "method.md").read_text()
    assert "`docs/textures.md`" in method
    assert "textures/previews/aperture-5.png" not in method  # the gallery lives in one place


def test_every_look_is_a_pipeline_the_command_line_accepts():
    for look in LOOKS:
        pipeline = load_pipeline(look.pipeline, list(look.overrides))
        assert pipeline.for_lone_shot() is not None


def _jpeg_sampling(data: bytes) -> list[int]:
    """The sampling factor byte of each component of a baseline JPEG's frame header."""
    start = data.index(b"\xff\xc0")
    count = data[start + 9]
    return [data[start + 10 + 3 * i + 1] for i in range(count)]


@pytest.mark.parametrize("folder", ["recipes", "textures"])
def test_the_pictures_are_small_full_colour_jpegs(folder: str):
    pictures = sorted((DOCS / folder).glob("*.jpg"))
    assert pictures
    for picture in pictures:
        data = picture.read_bytes()
        assert len(data) < 150 * 1024, picture.name
        assert _jpeg_sampling(data) == [0x11, 0x11, 0x11], picture.name  # 4:4:4
        assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR).shape == (
            CROP[3],
            CROP[2],
            3,
        )


def _saturation(rgb: np.ndarray, where: np.ndarray) -> float:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return float(hsv[..., 1][where].mean())


def test_a_real_run_white_stars_are_white_and_big_lamps_only_are_fewer():
    looks = [BY_SLUG["default"], BY_SLUG["white"], BY_SLUG["big-lamps"]]
    rendered = render_looks(looks, size=(960, 640))
    base, default = rendered.base, rendered.results["default"]
    assert default.shape == base.shape
    # star pixels: where the default's stars brightened the photo
    added = default.astype(np.int16) - base.astype(np.int16)
    stars = added.max(axis=2) > 40
    assert stars.sum() > 500
    white = rendered.results["white"]
    assert _saturation(white, stars) < 0.6 * _saturation(default, stars)

    def lit(slug: str) -> int:
        return sum(not h.get("rejected") for h in rendered.manifests[slug]["highlights"])

    assert 0 < lit("big-lamps") < lit("default")
    x, y, width, height = star_crop(rendered.manifests["default"], base.shape)
    assert (width, height) == (720, 400) and 0 <= x <= 960 - width and 0 <= y <= 640 - height
    assert len(jpeg_bytes(default[y : y + height, x : x + width])) < 150 * 1024
