"""The gallery's pages: ``docs/recipes.md`` from ``gallery.LOOKS`` and ``docs/textures.md`` from
the shipped textures, each picture beside the command that made it."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from starfx.report.gallery import Look

TEXTURE_NOTES = {
    "aperture-5": "Five straight blades: ten rays (an odd iris gives twice its blade count).",
    "aperture-6": "Six straight blades, six rays: the default.",
    "aperture-8": "Eight straight blades, eight rays.",
    "aperture-9": "Nine curved blades (roundness 0.2): eighteen thinner, softer rays.",
    "aperture-6-spectral": "Six straight blades in white light spread over 400-700 nm: a faint"
    " rainbow along each ray.",
    "star-filter-4": "A 4-point cross-screen filter: four long thin streaks (the paper's Fig. 9).",
    "star-filter-6": "A 6-point cross-screen filter: six long thin streaks.",
    "star-filter-8": "An 8-point cross-screen filter: eight long thin streaks.",
}

_MAKE = """\
## Make your own

`starfx texture make` writes a texture from the same diffraction generator: an iris of
`--blades N` (an even count gives N rays, an odd one 2N), `--roundness` 0 to 1 (curved blades:
softer rays; 1 is a round iris), `--rotation` degrees, `--dispersion` 0 to 1 (a rainbow along
the rays, RGB), or a cross-screen filter's `--star-filter 4|6|8`; `--preview` also writes a
small 8-bit PNG to look at. Then name the file as the texture:

```
starfx texture make --blades 7 --roundness 0.1 -o my-star.png --preview my-star-preview.png
starfx run SHOOT/ -o out --set render.texture=my-star.png
```

Any PNG, TIFF or EXR works as a texture: a gray or RGB star on black, its centre at the
image's centre, fading to zero at the border. A pipeline can also name the generator's
parameters instead of a file, made and cached as a node of stage `texture`:

```yaml
  render:
    params: {texture: {impl: aperture, params: {blades: 8, roundness: 0.2}}}
```

`textures/README.md` has the commands that made the shipped textures; `docs/method.md` how the
generator works and how `render` balances the textures' light.
"""


def _wrapped(text: str) -> str:
    """A paragraph wrapped as the docs are, at 96 columns."""
    return textwrap.fill(text, 96, break_long_words=False, break_on_hyphens=False)


def texture_note(name: str) -> str:
    return TEXTURE_NOTES.get(name, "A shipped texture.")


def _made_by(crop: tuple[int, int, int, int], what: str) -> str:
    _, _, width, height = crop
    return _wrapped(
        f"`python -m starfx.report.gallery docs` makes every picture on this page, and the page,"
        f" from a fresh clone. {what} is the built-in demo (the synthetic night street `starfx"
        f" run` renders with no inputs) run through the engine with exactly the command shown,"
        f" cropped to the same {width} x {height} px around its brightest lamps."
    )


def recipes_page(looks: Sequence[Look], crop: tuple[int, int, int, int]) -> str:
    lines = [
        "# Recipes: looks for night photos",
        "",
        _made_by(crop, "Each picture"),
        "",
        "`SHOOT/` is a folder of pairs and lone shots, `IMG.jpg` a single photo. `--set`"
        " flags combine with each other and with `-p` (as `-p star-filter --set"
        " render.saturation=0`); `starfx list render` shows every render param with its range,"
        " `docs/parameters.md` says what each means, and `docs/textures.md` shows every shipped"
        " star shape.",
        "",
    ]
    for look in looks:
        lines += [f"## {look.title}", "", _wrapped(look.sentence), ""]
        lines += ["```", look.command, "```", ""]
        lines += [f"![{look.title}](recipes/{look.slug}.jpg)", ""]
    return "\n".join(lines)


def textures_page(textures: Sequence[Look], crop: tuple[int, int, int, int]) -> str:
    lines = [
        "# Star textures",
        "",
        _wrapped(
            _made_by(crop, "Each star picture")
            + " Beside it is the texture itself, its preview in `textures/previews/`."
        ),
        "",
        _wrapped(
            "A texture is the star's shape: `render.texture` names a shipped one, or any image"
            " file. Every command below is the default pipeline with one texture swapped;"
            " `render` balances them, so each star carries the same light at one"
            " `render.strength`."
        ),
        "",
    ]
    for look in textures:
        name = look.slug
        lines += [f"## {name}", "", _wrapped(look.sentence), "", "```", look.command, "```", ""]
        lines += [
            "| on the demo | the texture |",
            "|---|---|",
            f"| ![{name} on the demo](textures/{name}.jpg) |"
            f" ![{name}](../textures/previews/{name}.png) |",
            "",
        ]
    return "\n".join(lines) + "\n" + _MAKE
