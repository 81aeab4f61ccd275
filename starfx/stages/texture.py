"""Star textures made by the diffraction generator (paper Sect. 2.1 and 5: the N x N alpha).

A texture node has no inputs: its params are the generator's, its ``image`` is the float32 alpha,
(N, N) gray or (N, N, 3) RGB with ``dispersion``. A render node names one inline instead of a
file, ``texture: {impl: aperture, params: {blades: 8, roundness: 0.2}}``, and the engine caches it
like any node. The tone ``gamma`` defaults to 0.6, the tone of the shipped textures.
"""

from __future__ import annotations

from starfx import diffraction
from starfx.engine.graph.registry import implementation, param

# the params both generators take, declared once
ROTATION = param(0.0, "turns the star, counter-clockwise", unit="deg", bounds=(None, None))
SIZE = param(512, "the texture's side", unit="px", bounds=(diffraction.MIN_SIZE_PX, 8192))
GAMMA = param(0.6, "its tone: alpha = intensity ** gamma", bounds=(0.01, None))
DISPERSION = param(
    0.0,
    "0 to 1: the spread of wavelengths, a rainbow along the rays (RGB above 0)",
    bounds=(0.0, 1.0),
)


@implementation(
    "texture",
    "aperture",
    outputs={"image": "image"},
    generates="textures",
)
def aperture(
    *,
    blades: int = param(
        6,
        "iris blades: an even number gives as many rays, an odd one twice as many",
        bounds=(diffraction.MIN_BLADES, 64),
    ),
    roundness: float = param(
        0.0, "0: straight blades; 1: a round iris (the Airy pattern)", bounds=(0.0, 1.0)
    ),
    rotation_deg: float = ROTATION,
    size: int = SIZE,
    gamma: float = GAMMA,
    dispersion: float = DISPERSION,
) -> dict:
    """Fraunhofer star of an iris: even ``blades`` give that many rays, odd twice as many."""
    return {
        "image": diffraction.aperture_star(blades, roundness, rotation_deg, size, gamma, dispersion)
    }


@implementation(
    "texture",
    "star-filter",
    outputs={"image": "image"},
    generates="textures",
)
def star_filter(
    *,
    points: int = param(4, "the filter's rays", choices=diffraction.STAR_FILTER_POINTS),
    rotation_deg: float = ROTATION,
    size: int = SIZE,
    gamma: float = GAMMA,
    dispersion: float = DISPERSION,
) -> dict:
    """Cross-screen star filter with ``points`` thin rays (4, 6 or 8)."""
    return {"image": diffraction.star_filter(points, rotation_deg, size, gamma, dispersion)}
