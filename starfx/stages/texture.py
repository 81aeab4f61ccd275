"""Star textures made by the diffraction generator (paper Sect. 2.1 and 5: the N x N alpha).

A texture node has no inputs: its params are the generator's, its ``image`` is the float32 alpha,
(N, N) gray or (N, N, 3) RGB with ``dispersion``. A render node names one inline instead of a
file, ``texture: {impl: aperture, params: {blades: 8, roundness: 0.2}}``, and the engine caches it
like any node. The tone ``gamma`` defaults to 0.6, the tone of the shipped textures.
"""

from __future__ import annotations

from starfx import diffraction
from starfx.engine.registry import implementation

TEXTURE_BOUNDS = {
    "rotation_deg": (None, None),
    "size": (diffraction.MIN_SIZE_PX, 8192),
    "gamma": (0.01, None),
    "dispersion": (0.0, 1.0),
}
TEXTURE_PARAMS = {
    "rotation_deg": "turns the star, counter-clockwise, in degrees",
    "size": "the texture's side, in px",
    "gamma": "its tone: alpha = intensity ** gamma",
    "dispersion": "0 to 1: the spread of wavelengths, a rainbow along the rays (RGB above 0)",
}


@implementation(
    "texture",
    "aperture",
    outputs={"image": "image"},
    bounds={**TEXTURE_BOUNDS, "blades": (2, 64), "roundness": (0.0, 1.0)},
    descriptions={
        **TEXTURE_PARAMS,
        "blades": "iris blades: an even number gives as many rays, an odd one twice as many",
        "roundness": "0: straight blades; 1: a round iris (the Airy pattern)",
    },
    generates="textures",
)
def aperture(
    *,
    blades: int = 6,
    roundness: float = 0.0,
    rotation_deg: float = 0.0,
    size: int = 512,
    gamma: float = 0.6,
    dispersion: float = 0.0,
) -> dict:
    """Fraunhofer star of an iris: even ``blades`` give that many rays, odd twice as many."""
    return {
        "image": diffraction.aperture_star(blades, roundness, rotation_deg, size, gamma, dispersion)
    }


@implementation(
    "texture",
    "star-filter",
    outputs={"image": "image"},
    bounds={**TEXTURE_BOUNDS, "points": (1, 64)},
    descriptions={**TEXTURE_PARAMS, "points": "the filter's rays (4, 6 or 8)"},
    generates="textures",
)
def star_filter(
    *,
    points: int = 4,
    rotation_deg: float = 0.0,
    size: int = 512,
    gamma: float = 0.6,
    dispersion: float = 0.0,
) -> dict:
    """Cross-screen star filter with ``points`` thin rays (4, 6 or 8)."""
    return {"image": diffraction.star_filter(points, rotation_deg, size, gamma, dispersion)}
