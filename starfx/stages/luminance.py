"""Stage 7, luminance: V_S from colour class and depth (Sect. 4.3, Eq. 9-11).

Eq. (11): V_S = C_intensity * C_color(S) * d(p_S)^2, with d the filtered disparity at the
highlight. Here d is taken in percent of the image width, so one C_intensity gives the same
look at any resolution, and V_S is in units of the image's full scale (1.0 = G_max).

Where d comes from, in order (each record says which, in ``depth_source``):

- ``ring``: a high percentile of the known disparities in a ring around the region;
- ``map median``: no known disparity in the ring (an occlusion, the paper's Fig. 10), so the
  median of the whole map; flagged ``depth_fallback``;
- ``monocular``: the map knows nothing at all (self-calibration failed), so d is guessed from
  the light's halo in the base image (nearer lamps look larger); flagged ``depth_fallback``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import to_unit
from starfx.stages.filtering import UpsampledDisparity, filtered_disparity

# Eq. (10) as (class, from_deg, to_deg) ranges; hues in no range are "others".
PAPER_HUE_CLASSES = [
    ["red", 0.0, 30.0],
    ["yellow", 30.0, 75.0],
    ["green", 75.0, 165.0],
    ["red", 330.0, 360.0],
]
# Eq. (9).
PAPER_COLOR_WEIGHTS = {"red": 0.3, "yellow": 1.0, "green": 0.4, "others": 0.2}
# A strongest V_S under this share of full scale makes stars whose rays hardly show (Oxford
# 00001: V_S 0.23, its nearest lamp's star adds at most 30 levels, on a few hundred pixels).
FAINT_LUMINANCE = 0.3


def color_class(hue_deg: float, hue_classes: list[list]) -> str:
    """Eq. (10): the class whose [from, to) range holds the hue, else ``others``."""
    for name, start, stop in hue_classes:
        if start <= hue_deg < stop:
            return name
    return "others"


def color_weight(name: str, color_weights: Mapping[str, float]) -> float:
    """Eq. (9): C_color of a class; a class without a weight counts as ``others``."""
    return float(color_weights.get(name, color_weights.get("others", 0.0)))


def luminance(c_intensity: float, weight: float, disparity_percent: float) -> float:
    """Eq. (11): V_S = C_intensity * C_color * d^2."""
    return c_intensity * weight * disparity_percent**2


def _disc_window(
    shape: tuple[int, ...], x: float, y: float, radius_px: float
) -> tuple[tuple[slice, slice], np.ndarray]:
    """The bounding window of the disc of ``radius_px`` around (x, y), and each window pixel's
    distance to (x, y)."""
    height, width = shape[:2]
    reach = int(np.ceil(radius_px))
    top, bottom = max(0, int(y) - reach), min(height, int(y) + reach + 2)
    left, right = max(0, int(x) - reach), min(width, int(x) + reach + 2)
    rows, cols = np.mgrid[top:bottom, left:right]
    return (slice(top, bottom), slice(left, right)), np.hypot(cols - x, rows - y)


def ring_disparity(
    disparity: np.ndarray | UpsampledDisparity,
    x: float,
    y: float,
    inner_radius_px: float,
    outer_radius_px: float,
    percentile: float,
) -> float | None:
    """The ``percentile`` of the known disparities with inner < r <= outer around (x, y).

    A blown-out core has no texture to match, so its own disparity is unreliable: the ring
    reaches the glow around it, which moves with the lamp. The ring also sees whatever lies
    behind the lamp (sky, facades), which is farther, so has smaller disparities, and the
    filter blurs it into the glow; a high percentile keeps to the lamp. None if nothing is known.
    """
    window, distance = _disc_window(disparity.shape, x, y, outer_radius_px)
    in_ring = (distance > inner_radius_px) & (distance <= outer_radius_px)
    values = disparity[window][in_ring]
    values = values[np.isfinite(values)]
    return float(np.percentile(values, percentile)) if len(values) else None


def halo_radius_px(
    image: np.ndarray,
    x: float,
    y: float,
    core_radius_px: float,
    level: float,
    max_radius_px: float,
) -> float:
    """Monocular size of a light: the radius at which its glow's brightness falls below ``level``.

    Brightness is V = max(R, G, B) (Eq. 7), in units of full scale, averaged over 1-px rings
    around (x, y), starting at the core's circumradius; a light that never falls below ``level``
    within ``max_radius_px`` gets that. Only the window of the search is brought to [0, 1].
    """
    window, distance = _disc_window(image.shape, x, y, max_radius_px)
    rgb = to_unit(image[window])
    value = np.maximum(np.maximum(rgb[:, :, 0], rgb[:, :, 1]), rgb[:, :, 2])  # fast max(axis=2)
    ring_index = np.floor(distance).astype(int).ravel()
    inside = ring_index <= int(max_radius_px)
    sums = np.bincount(ring_index[inside], value.ravel()[inside], minlength=int(max_radius_px) + 1)
    counts = np.bincount(ring_index[inside], minlength=int(max_radius_px) + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ring_mean = sums / counts
    start = int(np.floor(core_radius_px))
    below = np.flatnonzero((ring_mean[start:] < level) & (counts[start:] > 0))
    return float(start + below[0]) if len(below) else float(max_radius_px)


def known_median(disparity: np.ndarray) -> float | None:
    """The median of the map's known (finite) disparities; None if it knows none."""
    known = disparity[np.isfinite(disparity)]
    return float(np.median(known)) if len(known) else None


@dataclass(frozen=True)
class RingSampling:
    """Where d is read around a region of circumradius R_S: ``inner_factor`` R_S to
    ``outer_factor`` R_S, at ``percentile`` of the known disparities there."""

    inner_factor: float
    outer_factor: float
    percentile: float


@dataclass(frozen=True)
class MonocularGuess:
    """d without a depth map: ``disparity_per_halo_px`` times the halo radius at ``level`` of
    full scale, searched up to ``max_radius_fraction`` of the width."""

    level: float
    max_radius_fraction: float
    disparity_per_halo_px: float


def highlight_depths(
    base: np.ndarray,
    highlights: list[dict],
    filtering: Mapping,
    ring: RingSampling,
    monocular: MonocularGuess,
) -> list[dict]:
    """Per highlight: the ring disparity (None if unknown) in the filtering node's disparity at
    the base's size, the disparity used, where it came from (``depth_source``) and whether
    that is a fallback (see the module docstring)."""
    width = base.shape[1]
    disparity = filtered_disparity(filtering, base)
    sampled_per_highlight = [
        ring_disparity(
            disparity,
            h["x"],
            h["y"],
            ring.inner_factor * h["radius_px"],
            ring.outer_factor * h["radius_px"],
            ring.percentile,
        )
        for h in highlights
    ]
    # The median of the map at its working size, only when a ring knows nothing.
    unsampled = any(s is None for s in sampled_per_highlight)
    map_median = known_median(filtering["disparity"]) if unsampled else None
    depths = []
    for highlight, sampled in zip(highlights, sampled_per_highlight, strict=True):
        depth = {"disparity": sampled, "depth_fallback": sampled is None}
        if sampled is not None:
            used, depth["depth_source"] = sampled, "ring"
        elif map_median is not None:
            used, depth["depth_source"] = map_median, "map median"
        else:
            halo = halo_radius_px(
                base,
                highlight["x"],
                highlight["y"],
                highlight["radius_px"],
                monocular.level,
                monocular.max_radius_fraction * width,
            )
            used = monocular.disparity_per_halo_px * halo
            depth.update(depth_source="monocular", halo_radius_px=halo)
        depths.append({**depth, "disparity_used": used})
    return depths


def hand_luminance(highlight: Mapping, value: float) -> float:
    """V_S after a photographer's marks on the highlight (``starfx.engine.graph.overrides``): 0 for
    a star turned off, else times its ``hand_scale``."""
    if highlight.get("by_hand") == "off":
        return 0.0
    return value * highlight.get("hand_scale", 1.0)


def faint_star_warnings(values: list[float], c_intensity: float) -> list[str]:
    """A warning when even the strongest V_S is under ``FAINT_LUMINANCE``, with the
    C_intensity that would make it 1.0 (V_S grows in proportion to it)."""
    strongest = max(values, default=0.0)
    if not 0.0 < strongest < FAINT_LUMINANCE:
        return []
    return [
        f"the strongest star has V_S {strongest:.2f} of full scale (its lights are far, or the"
        " camera moved little between the shots), so the stars will be faint;"
        f" this node's c_intensity at {c_intensity / strongest:.3g} makes it 1.0"
    ]


# params more than one implementation takes, declared once
C_INTENSITY = param(1.0, "Eq. 11's C_intensity: every star's V_S scales with it")
COLOR_WEIGHTS = param(PAPER_COLOR_WEIGHTS, "Eq. 10's C_color per colour class")
HUE_CLASSES = param(
    PAPER_HUE_CLASSES,
    "Eq. 9: [class, lowest hue, highest hue] in degrees; other hues are others",
    bounds=(0.0, 360.0),
)
RING_INNER_FACTOR = param(1.0, "depth from a ring around the light from this many radii R_S")
RING_OUTER_FACTOR = param(3.0, "out to this many radii R_S")
RING_PERCENTILE = param(
    75.0,
    "the percentile of the ring's disparities taken (high: the light, not what lies behind it)",
    bounds=(0.0, 100.0),
)
HALO_LEVEL = param(
    0.5,
    "no depth: the halo is where the light falls to this share of full scale",
    bounds=(0.0, 1.0),
)
HALO_MAX_RADIUS_FRACTION = param(
    0.05, "no depth: the halo is searched up to this share of the width", bounds=(0.0, 1.0)
)
MONOCULAR_DISPARITY_PER_HALO_PX = param(2.0, "no depth: d is this many px per px of halo radius")


@implementation(
    "luminance",
    "paper",
    outputs={"records": "table", "warnings": "table"},
    highlight_records=True,
)
def paper(
    base: np.ndarray,
    highlights: Mapping,
    color: Mapping,
    filtering: Mapping,
    *,
    c_intensity: float = C_INTENSITY,
    color_weights: dict = COLOR_WEIGHTS,
    hue_classes: list = HUE_CLASSES,
    ring_inner_factor: float = RING_INNER_FACTOR,
    ring_outer_factor: float = RING_OUTER_FACTOR,
    ring_percentile: float = RING_PERCENTILE,
    halo_level: float = HALO_LEVEL,
    halo_max_radius_fraction: float = HALO_MAX_RADIUS_FRACTION,
    monocular_disparity_per_halo_px: float = MONOCULAR_DISPARITY_PER_HALO_PX,
) -> dict:
    """Per highlight: color_class, disparity (px in the ring, None if unknown), the disparity
    used, where it came from, and V_S (Eq. 11); a warning when every star will be faint.

    The ring around a region of circumradius R_S spans ``ring_inner_factor`` R_S to
    ``ring_outer_factor`` R_S. The monocular guess is d = ``monocular_disparity_per_halo_px``
    times the halo radius (``halo_radius_px`` at ``halo_level`` of full scale, searched up to
    ``halo_max_radius_fraction`` of the width): the lamps of the built-in demo street have d
    about 2 x their halo radius.
    """
    depths = highlight_depths(
        base,
        highlights["records"],
        filtering,
        RingSampling(ring_inner_factor, ring_outer_factor, ring_percentile),
        MonocularGuess(halo_level, halo_max_radius_fraction, monocular_disparity_per_halo_px),
    )
    width = base.shape[1]
    records = []
    for highlight, depth, colour in zip(
        highlights["records"], depths, color["records"], strict=True
    ):
        name = color_class(colour["hue_deg"], hue_classes)
        used = depth["disparity_used"]
        value = luminance(
            c_intensity, color_weight(name, color_weights), 100.0 * max(used, 0.0) / width
        )
        value = hand_luminance(highlight, value)
        records.append({"color_class": name, **depth, "luminance": value})
    values = [record["luminance"] for record in records]
    return {"records": records, "warnings": faint_star_warnings(values, c_intensity)}


@implementation(
    "luminance",
    "uniform",
    outputs={"records": "table"},
    highlight_records=True,
)
def uniform(
    highlights: Mapping, *, value: float = param(4.0, "the V_S every highlight gets")
) -> dict:
    """The same V_S for every highlight: the tutorials' uniform-size stars (paper Fig. 8)."""
    return {
        "records": [
            {"luminance": hand_luminance(highlight, value)} for highlight in highlights["records"]
        ]
    }


@implementation(
    "luminance",
    "random",
    outputs={"records": "table"},
    highlight_records=True,
)
def random_size(
    highlights: Mapping,
    color: Mapping,
    *,
    seed: int = param(0, "the random generator's seed: the same seed, the same sizes"),
    min_disparity_percent: float = param(
        0.5, "d is drawn from this percent of the width", bounds=(0.0, 100.0)
    ),
    max_disparity_percent: float = param(
        2.5, "up to this percent of the width", bounds=(0.0, 100.0)
    ),
    c_intensity: float = C_INTENSITY,
    color_weights: dict = COLOR_WEIGHTS,
    hue_classes: list = HUE_CLASSES,
) -> dict:
    """Eq. (11) with d drawn uniformly at random, not measured: the paper's random-size
    baseline (Fig. 8), with colour but no depth. ``seed`` makes it repeatable."""
    generator = np.random.default_rng(seed)
    records = []
    for highlight, colour in zip(highlights["records"], color["records"], strict=True):
        name = color_class(colour["hue_deg"], hue_classes)
        drawn = float(generator.uniform(min_disparity_percent, max_disparity_percent))
        value = luminance(c_intensity, color_weight(name, color_weights), drawn)
        records.append(
            {
                "color_class": name,
                "disparity_percent": drawn,
                "luminance": hand_luminance(highlight, value),
            }
        )
    return {"records": records}
