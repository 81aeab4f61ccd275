"""Stage 8, render: a star texture added at every highlight (Sect. 5, Eq. 12).

Eq. (12): I(p + p_S) = I(p + p_S) + alpha(p) * (R_S, G_S, B_S), with alpha the N x N star
texture centred on the highlight's centroid p_S and (R_S, G_S, B_S) the RGB of the highlight's
(H_S, S_S, V_S). The pattern keeps its shape at any luminance: a weaker light shows less of it.

``eq12`` adds in the image's own encoding, as the paper does. ``linear`` adds light where light
adds up: it decodes 8- and 16-bit images from sRGB to linear light (float images, EXR, are
linear already), adds each star's light, lets a star's core spill into white where it
overexposes, and encodes back. A texture is gray (N, N) or RGB (N, N, 3) (spectral dispersion).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from functools import cache

import cv2
import numpy as np

from starfx import diffraction
from starfx.engine.graph.registry import implementation, param
from starfx.engine.graph.resources import shipped_dir
from starfx.pixels import full_scale, to_preview, to_unit

CAPTIONS = {"preview": "the result"}
# the params both renderers take, declared once
TEXTURE = param(
    "aperture-6",
    "the star's shape: a shipped texture, an image file, or {impl, params} of a texture stage",
)
SIZE_FRACTION = param(
    0.3, "the largest star's side, as a share of the image's shorter side", bounds=(0.0, 1.0)
)


def texture_alpha(texture: np.ndarray, size_px: int) -> np.ndarray:
    """The texture as a (N, N, C) float32 alpha, C = 1 (gray) or 3 (RGB), peak 1 at the centre.

    Takes a texture as decoded from a file ((N, N, C) of any pixel type) or as a texture node
    makes it ((N, N) or (N, N, 3) float32).
    """
    alpha = to_unit(texture)
    if alpha.ndim == 2:
        alpha = alpha[:, :, np.newaxis]
    alpha = alpha[:, :, :3] if alpha.shape[2] >= 3 else alpha[:, :, :1]
    interpolation = cv2.INTER_AREA if size_px < alpha.shape[0] else cv2.INTER_LINEAR
    resized = cv2.resize(alpha, (size_px, size_px), interpolation=interpolation)
    alpha = resized.reshape(size_px, size_px, alpha.shape[2])
    peak = float(alpha.max())
    return alpha / peak if peak > 0 else alpha


def rotated(alpha: np.ndarray, degrees: float) -> np.ndarray:
    """The (N, N, C) alpha turned counter-clockwise about its centre pixel; as it is at 0."""
    if degrees % 360.0 == 0.0:
        return alpha
    size = alpha.shape[0]
    centre = (size - 1) / 2.0
    turn = cv2.getRotationMatrix2D((centre, centre), degrees, 1.0)
    turned = cv2.warpAffine(alpha, turn, (size, size), flags=cv2.INTER_LINEAR)
    return turned.reshape(alpha.shape)


def srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """The sRGB decoding (IEC 61966-2-1) of values in [0, 1]."""
    encoded = np.asarray(encoded, np.float32)
    return np.where(encoded <= 0.04045, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4).astype(
        np.float32
    )


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """The sRGB encoding (IEC 61966-2-1) of linear values in [0, 1]."""
    linear = np.clip(np.asarray(linear, np.float32), 0.0, 1.0)
    return np.where(
        linear <= 0.0031308, linear * 12.92, 1.055 * linear ** (1 / 2.4) - 0.055
    ).astype(np.float32)


def hsv_to_rgb(hue_deg: float, saturation: float, value: float) -> np.ndarray:
    """(R, G, B) of an HSV colour, the inverse of Eq. (7); ``value`` may exceed 1."""
    sector = (hue_deg % 360.0) / 60.0
    chroma = value * saturation
    second = chroma * (1 - abs(sector % 2 - 1))
    index = int(sector) % 6
    red, green, blue = [
        (chroma, second, 0),
        (second, chroma, 0),
        (0, chroma, second),
        (0, second, chroma),
        (second, 0, chroma),
        (chroma, 0, second),
    ][index]
    floor = value - chroma
    return np.array([red + floor, green + floor, blue + floor], np.float32)


def add_star(region: np.ndarray, patch: np.ndarray, rgb: np.ndarray) -> None:
    """Eq. (12) in place on a window of a float (H, W, 3) canvas: region += alpha * rgb.

    ``patch`` is the star's alpha over the window, (h, w, C); an RGB alpha scales each channel
    of ``rgb`` on its own.
    """
    rgb = np.asarray(rgb)
    # Channel by channel, then interleaved: numpy is slow over a last axis of length 3.
    channels = patch.shape[2]
    region += np.stack([patch[:, :, k % channels] * rgb[k] for k in range(3)], axis=2)


def place_star(alpha: np.ndarray, x: float, y: float) -> tuple[int, int, np.ndarray]:
    """The (N, N) or (N, N, C) alpha moved to a sub-pixel centre (x, y): the image row and
    column of its top-left pixel, and the shifted (N + 1, N + 1, C) alpha."""
    if alpha.ndim == 2:
        alpha = alpha[:, :, np.newaxis]
    size = alpha.shape[0]
    column, row = int(np.floor(x)), int(np.floor(y))
    shift = np.float32([[1, 0, x - column], [0, 1, y - row]])
    patch = cv2.warpAffine(alpha, shift, (size + 1, size + 1), flags=cv2.INTER_LINEAR)
    return row - size // 2, column - size // 2, patch.reshape(size + 1, size + 1, alpha.shape[2])


# Rows and columns of the canvas decoded at a time: tiles follow the stars' outline closely, and
# a star of 0.3 times the shorter side still covers only a few dozen of them.
TILE_SHAPE = (128, 1024)


class _TiledCanvas:
    """An image decoded to a float canvas only where stars land, a tile at a time: decoding a
    24 MP photo whole, and encoding it back, took most of a render's time.

    ``encoded`` is ``encode(decode(image))`` with the stars added, pixel for pixel what the
    whole image decoded would give. Outside the tiles it is ``np.maximum(image, 0)``, which is
    ``encode(decode(v))`` for every pixel v of the types images are read as (uint8, uint16 and
    float32; tests/test_stage_equivalence.py checks every integer value).
    """

    def __init__(self, image: np.ndarray, decode: Callable[[np.ndarray], np.ndarray]) -> None:
        self.image, self.decode = image, decode
        self.tiles: dict[tuple[int, int], np.ndarray] = {}

    def under(
        self, top: int, left: int, patch: np.ndarray
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The canvas under a patch whose top-left pixel is at (top, left), as pairs of a canvas
        view and the part of the patch over it, one pair per tile the patch covers."""
        height, width = self.image.shape[:2]
        tile_rows, tile_cols = TILE_SHAPE
        bottom, right = top + patch.shape[0], left + patch.shape[1]
        rows, cols = range(max(0, top), min(bottom, height)), range(max(0, left), min(right, width))
        if not rows or not cols:
            return  # off the image
        for tile_top in range(rows.start // tile_rows * tile_rows, rows.stop, tile_rows):
            for tile_left in range(cols.start // tile_cols * tile_cols, cols.stop, tile_cols):
                tile = self._tile(tile_top, tile_left)
                r0, r1 = max(top, tile_top), min(bottom, tile_top + tile.shape[0])
                c0, c1 = max(left, tile_left), min(right, tile_left + tile.shape[1])
                yield (
                    tile[r0 - tile_top : r1 - tile_top, c0 - tile_left : c1 - tile_left],
                    patch[r0 - top : r1 - top, c0 - left : c1 - left],
                )

    def _tile(self, tile_top: int, tile_left: int) -> np.ndarray:
        """The decoded tile at (tile_top, tile_left), decoded when first asked for."""
        if (tile_top, tile_left) not in self.tiles:
            tile_rows, tile_cols = TILE_SHAPE
            pixels = self.image[tile_top : tile_top + tile_rows, tile_left : tile_left + tile_cols]
            self.tiles[tile_top, tile_left] = self.decode(pixels)
        return self.tiles[tile_top, tile_left]

    def encoded(self, encode: Callable[[np.ndarray, np.dtype], np.ndarray]) -> np.ndarray:
        """The canvas in the image's pixel type."""
        image = self.image
        # np.maximum(image, 0); for unsigned pixels a copy, which is several times faster
        result = image.copy() if image.dtype.kind == "u" else np.maximum(image, 0)
        for (tile_top, tile_left), tile in self.tiles.items():
            rows, cols = tile.shape[:2]
            result[tile_top : tile_top + rows, tile_left : tile_left + cols] = encode(
                tile, image.dtype
            )
        return result


def from_unit(canvas: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The inverse of ``to_unit``: integers rounded and clipped to full scale, floats kept >= 0."""
    scale = full_scale(dtype)
    if np.issubdtype(dtype, np.integer):
        return np.clip(canvas * scale + 0.5, 0, scale).astype(dtype)
    return np.maximum(canvas, 0).astype(dtype)


def render_stars(
    image: np.ndarray,
    alpha: np.ndarray,
    stars: list[tuple[float, float, np.ndarray]],
) -> np.ndarray:
    """The image with every (x, y, rgb) star added by Eq. (12), in the image's own pixel type."""
    canvas = _TiledCanvas(image, to_unit)
    for x, y, rgb in stars:
        for region, patch in canvas.under(*place_star(alpha, x, y)):
            add_star(region, patch, rgb)
    return canvas.encoded(from_unit)


def texture_size(image_shape: tuple[int, ...], size_fraction: float) -> int:
    """N: an odd side, ``size_fraction`` of the image's shorter side."""
    return max(3, int(round(size_fraction * min(image_shape[:2]))) // 2 * 2 + 1)


REFERENCE_TEXTURE = shipped_dir("textures") / "aperture-6.png"  # whose light ``balance`` keeps


def balanced_gain(alpha: np.ndarray, size_px: int) -> float:
    """The factor that gives a texture's alpha (peak 1) the mean of ``REFERENCE_TEXTURE``'s at
    the same size: 1 for that texture itself."""
    mean = float(alpha.mean())
    return reference_mean(size_px) / mean if mean > 0 else 1.0


@cache
def reference_mean(size_px: int) -> float:
    """The mean alpha of ``REFERENCE_TEXTURE`` at ``size_px`` (as ``texture_alpha`` makes it)."""
    texture = cv2.imread(str(REFERENCE_TEXTURE), cv2.IMREAD_UNCHANGED)
    return float(texture_alpha(texture, size_px).mean())


@implementation(
    "render",
    "eq12",
    outputs={"image": "image", "preview": "preview"},
    files={"texture": "textures"},
    captions=CAPTIONS,
    data=(REFERENCE_TEXTURE,),
)
def eq12(
    base: np.ndarray,
    highlights: Mapping,
    color: Mapping,
    luminance: Mapping,
    *,
    texture: str | np.ndarray = TEXTURE,
    size_fraction: float = SIZE_FRACTION,
    strength: float = param(1.0, "how bright every star is: Eq. 12's alpha times this"),
    balance: bool = param(
        True,
        "every texture's star carries the light of the shipped aperture-6's at its size, so"
        " textures swap at one strength; false: Eq. 12's texture at peak 1",
    ),
    saturation: float = param(
        1.0,
        "the stars' colour: each light's saturation (Eq. 7) times this; 0: white stars",
        bounds=(0.0, 3.0),
    ),
    rotation_deg: float = param(
        0.0, "turns every star, counter-clockwise", unit="deg", bounds=(-360.0, 360.0)
    ),
) -> dict:
    """The paper's rendering. ``texture`` names a shipped texture or an image path in the
    pipeline; the engine hands this function its decoded pixels. ``strength`` scales every
    star; with ``balance``, so does ``balanced_gain``: a star filter's thin rays get the light
    an iris star spreads over its wider ones.
    """
    size = texture_size(base.shape, size_fraction)
    alpha = rotated(texture_alpha(texture, size), rotation_deg)
    if balance:
        strength *= balanced_gain(alpha, size)
    stars = [
        (
            h["x"],
            h["y"],
            strength
            * hsv_to_rgb(c["hue_deg"], min(1.0, saturation * c["saturation"]), v["luminance"]),
        )
        for h, c, v in zip(
            highlights["records"], color["records"], luminance["records"], strict=True
        )
    ]
    image = render_stars(base, alpha, stars)
    return rendered_outputs(image)


def rendered_outputs(image: np.ndarray) -> dict:
    """A renderer's outputs: the result, read-only (no one changes a node's output, and the
    halves its preview and the contact sheet shrink it by are then made once, ``shrink``),
    and its preview."""
    image.flags.writeable = False
    return {"image": image, "preview": to_preview(image)}


SIZINGS = ("luminance", "scale")  # render/linear's ways to size a star, see `linear`


def decode_linear(image: np.ndarray) -> np.ndarray:
    """Linear light, full scale 1.0: 8- and 16-bit images are sRGB-encoded, float ones linear."""
    if np.issubdtype(image.dtype, np.integer):
        return srgb_to_linear(to_unit(image))
    return image.astype(np.float32)


def encode_linear(linear: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The inverse of ``decode_linear``: integers clip at full scale, floats keep the overshoot."""
    return from_unit(linear_to_srgb(linear) if np.issubdtype(dtype, np.integer) else linear, dtype)


def add_star_light(region: np.ndarray, patch: np.ndarray, rgb: np.ndarray, peak: float) -> None:
    """Add a star's light, ``peak`` * pattern * rgb, in place on a window of a linear (H, W, 3)
    canvas; ``patch`` is the pattern over the window.

    ``rgb`` is the light's colour with its largest channel 1. Where the star's own light L
    exceeds full scale, a sensor's channels would all clip: the excess L - 1 spills into every
    channel, L rgb + max(L - 1, 0) (1 - rgb), so the core turns white and the rays keep colour.
    """
    rgb = np.asarray(rgb)
    light = peak * patch
    spill, rest = np.maximum(light - 1.0, 0.0), 1.0 - rgb
    # Channel by channel, then interleaved, as in add_star.
    channels = patch.shape[2]
    region += np.stack(
        [
            light[:, :, k % channels] * rgb[k] + spill[:, :, k % channels] * rest[k]
            for k in range(3)
        ],
        axis=2,
    )


def star_scale(luminance: float, reference_luminance: float, exponent: float) -> float:
    """Explicit sizing: the share of the full tile a star of this luminance gets, at most 1."""
    if luminance <= 0:
        return 0.0
    return min(1.0, (luminance / reference_luminance) ** exponent)


@implementation(
    "render",
    "linear",
    outputs={"image": "image", "preview": "preview"},
    files={"texture": "textures"},
    captions=CAPTIONS,
)
def linear(
    base: np.ndarray,
    highlights: Mapping,
    color: Mapping,
    luminance: Mapping,
    *,
    texture: str | np.ndarray = TEXTURE,
    texture_gamma: float = param(
        0.6, "the tone the texture was made with, undone first (shipped: 0.6)", bounds=(0.01, None)
    ),
    size_fraction: float = SIZE_FRACTION,
    exposure: float = param(
        30000.0, "a light of V_S has its core at exposure * V_S times full scale"
    ),
    sizing: str = param(
        "luminance",
        "luminance: brighter stars show more of the pattern (Fig. 5); scale: they are the"
        " pattern enlarged",
        choices=SIZINGS,
    ),
    reference_luminance: float = param(4.0, "with sizing scale: the V_S of a full-size star"),
    scale_exponent: float = param(
        0.5, "with sizing scale: the side grows as (V_S / reference) to this power"
    ),
) -> dict:
    """Stars added in linear light, the image written back in its own encoding and type.

    The texture's tone is undone first (``texture_gamma``: 0.6 for the shipped textures), so
    the pattern is the diffracted light I / I(0), 1 at the centre and falling over decades
    along the rays. A light of V_S has its core at ``exposure`` * V_S times full scale: a lamp
    is far brighter than what the sensor holds, and at the default, the generator's own
    exposure, a light of V_S = 1 shows the texture as the generator toned it. ``sizing``:

    - ``luminance`` (Fig. 5): every star is that pattern times ``exposure`` * V_S. The shape is
      kept, and a ray shows as far as its light beats the background: since a ray falls as
      1 / r^2, its visible length grows as sqrt(V_S), in proportion to the disparity;
    - ``scale``: a star is the pattern shrunk to N * min(1, (V_S / ``reference_luminance``) **
      ``scale_exponent``), all of them as bright as one of ``reference_luminance``.
    """
    full_size = texture_size(base.shape, size_fraction)
    alpha = texture_alpha(texture, full_size)
    canvas = _TiledCanvas(base, decode_linear)
    decode_colour = srgb_to_linear if np.issubdtype(base.dtype, np.integer) else np.asarray
    for h, c, v in zip(highlights["records"], color["records"], luminance["records"], strict=True):
        rgb = decode_colour(hsv_to_rgb(c["hue_deg"], c["saturation"], 1.0))
        if sizing == "luminance":
            pattern, peak = alpha, exposure * v["luminance"]
        else:
            scale = star_scale(v["luminance"], reference_luminance, scale_exponent)
            if scale == 0:
                continue
            pattern = texture_alpha(alpha, max(3, int(round(scale * full_size)) // 2 * 2 + 1))
            peak = exposure * reference_luminance
        light = diffraction.linear_intensity(pattern, texture_gamma)
        for region, patch in canvas.under(*place_star(light, h["x"], h["y"])):
            add_star_light(region, patch, rgb, peak)
    image = canvas.encoded(encode_linear)
    return rendered_outputs(image)
