"""The gallery: the built-in demo rendered once per look and once per shipped texture.

    python -m starfx.report.gallery docs

renders the demo pair (``starfx.synthetic.night_scene``, the pair ``starfx run`` makes with no
inputs) through the engine, once per look of ``LOOKS`` and once per shipped texture, with one
temporary cache (the looks share every node upstream of what they change), and writes the same
crop of each result as a JPEG into ``DOCS/recipes/`` and ``DOCS/textures/``, then the pages
``DOCS/recipes.md`` and ``DOCS/textures.md`` (``starfx.report.gallery_pages``). ``LOOKS`` is the
one table of each look's title, sentence and command: the pictures and the pages come from it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.resources import shipped_names
from starfx.engine.imaging.imageio import write_image
from starfx.engine.run.runner import RunOptions, run_shoot
from starfx.engine.shoot.pairs import Pair, lone_shot
from starfx.engine.store.atomic import write_with
from starfx.engine.store.cache import Cache

COMMAND = "python -m starfx.report.gallery docs"
DEMO_SIZE = (1200, 800)  # the demo's width and height, as ``starfx run`` makes it
CROP_SHARE = (0.75, 0.625)  # the crop's share of the width and height: 900 x 500 of the demo
JPEG_QUALITY = 85


@dataclass(frozen=True)
class Look:
    """One look: its picture's name, heading, what it does for the photo, and its command's
    shipped pipeline, ``--set`` overrides and input (the demo pair, or its base photo alone)."""

    slug: str
    title: str
    sentence: str
    overrides: tuple[str, ...] = ()
    pipeline: str = "default"
    lone: bool = False

    @property
    def command(self) -> str:
        words = ["starfx", "run", "IMG.jpg" if self.lone else "SHOOT/", "-o", "out"]
        if self.pipeline != "default":
            words += ["-p", self.pipeline]
        for override in self.overrides:
            words += ["--set", override]
        return " ".join(words)


LOOKS: tuple[Look, ...] = (
    Look(
        "default",
        "The default",
        "Depth-aware stars in each lamp's own colour: the near LED, headlight and green signal"
        " get big six-ray stars, the far sodium lamps small ones.",
    ),
    Look(
        "big-lamps",
        "Fewer stars: only the big lamps",
        "Lights whose clipped core is under 4 px in radius (`highlights.min_radius_px`, 1.5 by"
        " default) get no star, so the far lamps stay as they are and only the big near ones"
        " shine (a lone shot's lights: `min_probability`, below).",
        ("highlights.min_radius_px=4",),
    ),
    Look(
        "lone-shot",
        "One photo: a lone shot",
        "With no second shot there is no depth: the fitted light model finds the lights, and"
        " each star is sized by its light's brightness and halo (here the demo's base photo"
        " alone).",
        lone=True,
    ),
    Look(
        "lone-sure-lights",
        "Fewer stars on a lone shot",
        "A lone shot's lights are found by `highlights/light-sources`, whose `min_probability`"
        " (0.2 by default) a light must reach: at 0.5 the faint stars the model gave the lit"
        " sign strip and a hot pixel go (`lone.`: for lone shots only).",
        ("lone.highlights.min_probability=0.5",),
        lone=True,
    ),
    Look(
        "white",
        "White stars",
        "Every star drawn white (`render.saturation`, 1 by default; 2 doubles their colour's"
        " saturation), for a cool, classic look.",
        ("render.saturation=0",),
    ),
    Look(
        "eight-point",
        "8-point stars",
        "An 8-blade iris's eight rays instead of six (`render.texture=star-filter-8` gives a"
        " cross-screen filter's eight thin streaks).",
        ("render.texture=aperture-8",),
    ),
    Look(
        "softer",
        "Softer stars",
        "Every star at 60 % of its brightness, for a subtle touch.",
        ("render.strength=0.6",),
    ),
    Look(
        "bigger",
        "Bigger stars",
        "The largest star spans 45 % of the photo's shorter side (30 % by default), and the"
        " others grow with it.",
        ("render.size_fraction=0.45",),
    ),
    Look(
        "turned",
        "Turned stars",
        "Every star turned 15 degrees counter-clockwise, so no ray runs straight up.",
        ("render.rotation_deg=15",),
    ),
    Look(
        "star-filter",
        "A star filter",
        "The long thin streaks of a 4-point cross-screen filter in front of the lens, still"
        " sized by depth (the paper's Fig. 9).",
        pipeline="star-filter",
    ),
    Look(
        "uniform-size",
        "Uniform size",
        "The tutorials' way: every overexposed region gets the same white star, with no depth,"
        " colour or lamp test (the lit sign strip and a hot pixel get stars too).",
        pipeline="uniform-size",
    ),
)


def texture_looks(names: Iterable[str] | None = None) -> tuple[Look, ...]:
    """A look per texture (every shipped one by default): the default with that texture."""
    from starfx.report.gallery_pages import texture_note

    names = shipped_names("textures") if names is None else names
    return tuple(
        Look(name, name, texture_note(name), (f"render.texture={name}",)) for name in names
    )


@dataclass(frozen=True)
class Rendered:
    """The looks' results (RGB), by slug, with each one's manifest, and the photo before."""

    base: np.ndarray
    results: dict[str, np.ndarray]
    manifests: dict[str, dict[str, Any]]
    seconds: dict[str, float]


def render_looks(
    looks: Sequence[Look], size: tuple[int, int] = DEMO_SIZE, jobs: int = 2
) -> Rendered:
    """Run each look over the demo (of ``size``: width, height) through ``run_shoot``, in a
    temporary folder with one cache; a look that fails raises RuntimeError naming it."""
    from starfx import synthetic

    with tempfile.TemporaryDirectory(prefix="starfx-gallery-") as folder:
        root = Path(folder)
        scene = synthetic.night_scene(*size)
        (root / "shoot").mkdir()
        (root / "lone").mkdir()
        pair = Pair("demo", root / "shoot" / "demo_L.png", root / "shoot" / "demo_R.png")
        write_image(pair.base, scene.base)
        write_image(pair.match, scene.match)
        alone = root / "lone" / "demo.png"
        write_image(alone, scene.base)
        lone = lone_shot(alone, "the only image named")
        cache = Cache(root / "cache")
        results: dict[str, np.ndarray] = {}
        manifests: dict[str, dict[str, Any]] = {}
        seconds: dict[str, float] = {}
        for look in looks:
            started = time.perf_counter()
            pipeline = load_pipeline(look.pipeline, list(look.overrides))
            options = RunOptions(jobs=jobs, progress=False)
            out = root / "out" / look.slug
            shoot = run_shoot([lone if look.lone else pair], pipeline, cache, out, options)
            manifest = shoot.manifests[0]
            if manifest["status"] != "ok":
                raise RuntimeError(f"look {look.slug!r} ({look.command}): {manifest['error']}")
            results[look.slug] = _read_rgb(Path(manifest["output"]["path"]))
            manifests[look.slug] = manifest
            seconds[look.slug] = time.perf_counter() - started
    return Rendered(np.ascontiguousarray(scene.base), results, manifests, seconds)


def _read_rgb(path: Path) -> np.ndarray:
    pixels = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if pixels is None:
        raise RuntimeError(f"{path}: the result cannot be read")
    return cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)


def star_crop(manifest: dict[str, Any], shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """The crop (x, y, width, height) of ``CROP_SHARE`` of the image that holds the most star
    light: the window over the manifest's stars with the largest sum of their luminance."""
    height, width = shape[:2]
    crop_w, crop_h = round(width * CROP_SHARE[0]), round(height * CROP_SHARE[1])
    stars = [h for h in manifest["highlights"] if not h.get("rejected")]
    best, best_light = (0, 0), -1.0
    for y in range(0, height - crop_h + 1, max(1, height // 80)):
        for x in range(0, width - crop_w + 1, max(1, width // 120)):
            light = sum(
                float(star.get("luminance") or 0.0)
                for star in stars
                if x + 0.04 * width <= star["x"] <= x + crop_w - 0.04 * width
                and y + 0.04 * height <= star["y"] <= y + crop_h - 0.04 * height
            )
            if light > best_light + 1e-9:
                best, best_light = (x, y), light
    return best[0], best[1], crop_w, crop_h


def jpeg_bytes(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """``rgb`` as a JPEG of ``quality``, colour at full resolution (4:4:4: 4:2:0 smears the
    thin coloured rays)."""
    flags = [
        cv2.IMWRITE_JPEG_QUALITY,
        quality,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
    ]
    ok, encoded = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), flags)
    if not ok:
        raise RuntimeError("the JPEG encoder failed")
    return encoded.tobytes()


def write_pictures(
    rendered: Rendered, crop: tuple[int, int, int, int], folder: Path
) -> dict[str, Path]:
    """Each result's ``crop`` as ``folder/SLUG.jpg``, written atomically; the paths by slug."""
    x, y, width, height = crop
    folder.mkdir(parents=True, exist_ok=True)
    written = {}
    for slug, result in rendered.results.items():
        data = jpeg_bytes(np.ascontiguousarray(result[y : y + height, x : x + width]))
        path = folder / f"{slug}.jpg"
        write_with(path, lambda temporary, data=data: temporary.write_bytes(data))
        written[slug] = path
    return written


def make_gallery(docs: Path, size: tuple[int, int] = DEMO_SIZE, jobs: int = 2) -> dict[str, Any]:
    """Every look's and every shipped texture's picture under ``docs/recipes/`` and
    ``docs/textures/``, then ``docs/recipes.md`` and ``docs/textures.md``; what was written
    (paths, bytes) and how long each render took."""
    from starfx.report.gallery_pages import recipes_page, textures_page

    started = time.perf_counter()
    textures = texture_looks()
    clashes = {look.slug for look in LOOKS} & {look.slug for look in textures}
    if clashes:
        raise RuntimeError(f"a texture named as a look: {sorted(clashes)}")
    rendered = render_looks((*LOOKS, *textures), size, jobs)
    crop = star_crop(rendered.manifests["default"], rendered.base.shape)
    recipe_slugs = {look.slug for look in LOOKS}
    by_folder = {
        "recipes": {s: r for s, r in rendered.results.items() if s in recipe_slugs},
        "textures": {s: r for s, r in rendered.results.items() if s not in recipe_slugs},
    }
    pictures: dict[str, Path] = {}
    for name, results in by_folder.items():
        subset = Rendered(rendered.base, results, rendered.manifests, rendered.seconds)
        for slug, path in write_pictures(subset, crop, docs / name).items():
            pictures[f"{name}/{slug}"] = path
    write_with(docs / "recipes.md", lambda path: path.write_text(recipes_page(LOOKS, crop)))
    write_with(docs / "textures.md", lambda path: path.write_text(textures_page(textures, crop)))
    return {
        "crop": crop,
        "pictures": {name: path.stat().st_size for name, path in pictures.items()},
        "render_seconds": rendered.seconds,
        "seconds": time.perf_counter() - started,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m starfx.report.gallery",
        description="render the demo once per look and per shipped texture: the pictures of"
        " DOCS/recipes.md and DOCS/textures.md, and the two pages",
    )
    parser.add_argument("docs", type=Path, help="the docs folder (docs)")
    parser.add_argument("-j", "--jobs", type=int, default=2, help="cores per render")
    args = parser.parse_args(argv)
    report = make_gallery(args.docs, jobs=args.jobs)
    for name, size in report["pictures"].items():
        seconds = report["render_seconds"][name.split("/", 1)[1]]
        print(f"{args.docs / name}.jpg: {size / 1024:.0f} KB, rendered in {seconds:.1f} s")
    x, y, width, height = report["crop"]
    print(
        f"gallery: {len(report['pictures'])} pictures ({width} x {height} at {x}, {y}) and 2"
        f" pages in {report['seconds']:.0f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
