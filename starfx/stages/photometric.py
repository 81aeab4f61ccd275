"""Stage 7 for real photos: V_S from depth checked against the light's own photometric evidence.

Eq. (11) alone, V_S = C_intensity * C_color * d^2, gives the biggest star to whatever clipped
speck is nearest the camera: a glint on a car's paint, the wet road under a headlight. A lens
does not: a star's reach follows the light that reaches the sensor, and a glint carries a tiny
share of a lamp's. That light also shows in the photo itself. A source's clipped core grows with
the light it sends (its glare spreads over more pixels above the clip level), so for lights of
one kind the core's area A_S grows as d^2 does, and

    rho_S = A_S / (C_color(S) * d(p_S)^2)

is about the same for all of them. A region far weaker than its depth predicts (rho_S a small
share of the photo's median) is no source: a ``glint``, or a licence plate, a sign, a reflector
lit by the camera's side. A vertical streak directly below a light of its own colour class, on
the same column and not farther than it, is that light's ``reflection`` on the road or on wet
paint.

What remains keeps Eq. (11)'s order by depth wherever depth and evidence agree within a factor
``depth_trust``; beyond it, the photometric estimate bounds the depth term (a lamp whose ring
sees the sky behind it, a light at the vanishing point). The result is normalised per pair
(``normalise``): the strongest star gets ``strongest_luminance`` and the others follow as
(V / V_max)^``compression``, so the far lamps of a street stay visible while nearer ones stay
larger.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from starfx.engine.graph.registry import implementation, param
from starfx.pixels import to_preview
from starfx.stages.luminance import (
    C_INTENSITY,
    COLOR_WEIGHTS,
    HALO_LEVEL,
    HALO_MAX_RADIUS_FRACTION,
    MONOCULAR_DISPARITY_PER_HALO_PX,
    RING_INNER_FACTOR,
    RING_OUTER_FACTOR,
    RING_PERCENTILE,
    MonocularGuess,
    RingSampling,
    color_class,
    color_weight,
    faint_star_warnings,
    hand_luminance,
    highlight_depths,
    luminance,
)

# Eq. (10) with sodium lamps (hue 25-40 deg, high- and low-pressure alike) in the lamps' class:
# tail lights and red signals sit below 25 deg.
LIGHT_HUE_CLASSES = [
    ["red", 0.0, 25.0],
    ["yellow", 25.0, 75.0],
    ["green", 75.0, 165.0],
    ["red", 330.0, 360.0],
]
NORMALISATIONS = ("pair", "none")
_REFLECTION_MIN_ELONGATION = 1.5  # wet surfaces stretch a reflection along the vertical
_REFLECTION_MAX_TILT_DEG = 30.0
_REFLECTION_DEPTH_SHARE = 0.8  # its disparity at least this share of its light's
_REFLECTION_GAP_RADII = 2.0  # a mirror image lies at least this many radii (both) below its light
_LIT_ROAD_DEPTH_FACTOR = 1.5  # the road a light lights lies clearly in front of it:
_LIT_ROAD_MIN_STEP_PX = 2.0  # this many times its disparity, and this many px more
_LIT_ROAD_REACH_RADII = 4.0  # and lies within this many radii (both) below it
_LIT_ROAD_MIN_LIGHT_RADIUS_PX = 4.0  # a speck lights no road
_LIT_ROAD_MIN_ELONGATION = 1.8  # a lit road is a pool or a streak, a lamp a disc
_WHITE_SATURATION = 0.35  # under it a hue says little: white lights and their reflections match


def evidence_ratio(area_px: float, weight: float, disparity_percent: float) -> float:
    """rho_S = A_S / (C_color * d^2): the clipped area per unit of Eq. (11)'s depth term."""
    return area_px / max(weight * disparity_percent**2, 1e-9)


def reflection_of(
    index: int,
    records: list[dict],
    kinds: list[tuple[str, bool]],
    depths: list[float | None],
    height: int,
) -> int | None:
    """The light whose reflection region ``index`` is, or None.

    A reflection lies below its light, in the same column (within 1.5 times the larger half
    width, plus 2 px: the width, as a tall region's radius is half its length) and within a
    third of the image height, of the same kind (``kinds``: colour class and whether near white;
    two near-white regions match whatever their hue). It is either

    - a mirror image: stretched along the vertical (second-moment elongation at least
      ``_REFLECTION_MIN_ELONGATION``, within ``_REFLECTION_MAX_TILT_DEG`` of vertical), at least
      ``_REFLECTION_GAP_RADII`` radii of both below the light and, where both depths are known,
      not farther (a mirror image keeps its light's depth, a matcher finds the wet road in front
      of it; a farther light below is the next lamp down a street); or
    - the road the light lights: a pool or a streak, never a disc (elongation at least
      ``_LIT_ROAD_MIN_ELONGATION``: a car's lamp below a far street lamp is nearer too), below
      its bottom row, within ``_LIT_ROAD_REACH_RADII`` radii of both, the light no speck
      (``_LIT_ROAD_MIN_LIGHT_RADIUS_PX``), and clearly nearer
      (disparity at least ``_LIT_ROAD_DEPTH_FACTOR`` times the
      light's and ``_LIT_ROAD_MIN_STEP_PX`` more), as the road in front of a car's headlights.
    """
    region = records[index]
    upright = abs(region.get("orientation_deg", 0.0) - 90.0) <= _REFLECTION_MAX_TILT_DEG
    streak = region.get("elongation", 1.0) >= _REFLECTION_MIN_ELONGATION and upright
    for other_index, other in enumerate(records):
        if other_index == index or not _same_kind(kinds[index], kinds[other_index]):
            continue
        reach = 0.75 * max(region["bbox"][2], other["bbox"][2]) + 2.0
        below = region["y"] - other["y"]
        if abs(region["x"] - other["x"]) > reach or not 0 < below <= height / 3:
            continue
        depth, light_depth = depths[index], depths[other_index]
        unknown = depth is None or light_depth is None
        gap = below >= _REFLECTION_GAP_RADII * (region["radius_px"] + other["radius_px"])
        if streak and gap and (unknown or depth >= _REFLECTION_DEPTH_SHARE * light_depth):
            return other_index
        lit_road = not unknown and depth >= max(
            _LIT_ROAD_DEPTH_FACTOR * light_depth, light_depth + _LIT_ROAD_MIN_STEP_PX
        )
        close = below <= _LIT_ROAD_REACH_RADII * (region["radius_px"] + other["radius_px"])
        lamp = other["radius_px"] >= _LIT_ROAD_MIN_LIGHT_RADIUS_PX
        pool = region.get("elongation", 1.0) >= _LIT_ROAD_MIN_ELONGATION
        if lit_road and close and lamp and pool and region["bbox"][1] >= sum(other["bbox"][1::2]):
            return other_index
    return None


def _same_kind(a: tuple[str, bool], b: tuple[str, bool]) -> bool:
    return a == b or (a[1] and b[1])


def trusted_share(evidence: float, depth_trust: float) -> float:
    """The factor on the depth term: 1 while evidence is within ``depth_trust`` of 1, and the
    excess beyond, so the term never strays further than that from the photometric estimate."""
    return min(max(1.0, evidence / depth_trust), evidence * depth_trust)


def unsure_star(value: float, highlight: Mapping, sure: float, unsure_value: float) -> float:
    """V_S of a light by how sure its highlights node is of it: as it is from ``sure`` on (and
    for a node that gives no ``source_probability``, or a light marked by hand), else at most
    ``unsure_value``."""
    if highlight.get("source_probability", 1.0) >= sure or highlight.get("by_hand"):
        return value
    return min(value, unsure_value)


def normalised(values: list[float], strongest: float, compression: float) -> tuple[list, float]:
    """Every V scaled so the largest is ``strongest``, compressed as (V / V_max)^compression;
    and the scale that maps V_max to ``strongest``."""
    largest = max(values, default=0.0)
    if largest <= 0:
        return [0.0 for _ in values], 0.0
    return [strongest * (v / largest) ** compression for v in values], strongest / largest


@implementation(
    "luminance",
    "photometric",
    outputs={"records": "table", "warnings": "table", "preview": "preview"},
    captions={"preview": "green ring: a star, sized by V_S; red cross: no source, and why"},
    highlight_records=True,
)
def photometric(
    base: np.ndarray,
    highlights: Mapping,
    color: Mapping,
    filtering: Mapping,
    *,
    normalise: str = param(
        "pair",
        "pair: the strongest star of each pair gets strongest_luminance; none: Eq. 11 as it is,"
        " one c_intensity for a whole shoot",
        choices=("pair", "none"),
    ),
    strongest_luminance: float = param(
        1.5, "with normalise pair: the strongest star's V_S (times c_intensity)"
    ),
    compression: float = param(
        0.4, "with normalise pair: the others get (V / V_max) to this power of it"
    ),
    c_intensity: float = C_INTENSITY,
    color_weights: dict = COLOR_WEIGHTS,
    hue_classes: list = param(
        LIGHT_HUE_CLASSES,
        "Eq. 9: [class, lowest hue, highest hue] in degrees; other hues are others",
        bounds=(0.0, 360.0),
    ),
    min_evidence: float = param(
        0.05, "a light under this share of the pair's median evidence is a glint", bounds=(0.0, 1.0)
    ),
    depth_trust: float = param(
        4.0, "depth stands where it agrees with the light's evidence within this factor"
    ),
    ring_inner_factor: float = RING_INNER_FACTOR,
    ring_outer_factor: float = RING_OUTER_FACTOR,
    ring_percentile: float = RING_PERCENTILE,
    halo_level: float = HALO_LEVEL,
    halo_max_radius_fraction: float = HALO_MAX_RADIUS_FRACTION,
    monocular_disparity_per_halo_px: float = MONOCULAR_DISPARITY_PER_HALO_PX,
    sure_probability: float = param(
        0.7,
        "a light the highlights deem less likely a source than this (their source_probability)"
        " gets a star of at most unsure_luminance",
        bounds=(0.0, 1.0),
    ),
    unsure_luminance: float = param(
        0.12,
        "the V_S of an unsure light's star: visible, well under the lamps'",
        bounds=(0.0, None),
    ),
) -> dict:
    """Per highlight: colour class, depth (as ``luminance/paper``), ``evidence`` (rho_S over the
    pair's median rho), ``rejected`` (``glint``, ``reflection`` or None) and V_S.

    Depth term: C_intensity * C_color * d^2 (Eq. 11, d in percent of the width). A region with
    evidence under ``min_evidence`` is a ``glint`` (V_S 0). Evidence within a factor
    ``depth_trust`` of 1 leaves the depth term as it is; beyond, the term is scaled by the
    excess (evidence * ``depth_trust`` below, evidence / ``depth_trust`` above). Evidence needs
    a measured depth: a region whose d is a fallback counts as 1. ``normalise``: ``pair``
    (the strongest V_S of the pair is ``strongest_luminance`` times C_intensity, the rest
    compressed by ``compression``), or ``none`` (Eq. 11's V_S as it is, one C_intensity for a
    whole shoot). Each record holds ``luminance_scale``, the factor the normalisation applied
    to the depth term. A highlight with a ``source_probability`` under ``sure_probability``
    (``light-sources``) gets at most ``unsure_luminance`` (``unsure_star``).
    """
    records_in = highlights["records"]
    depths = highlight_depths(
        base,
        records_in,
        filtering,
        RingSampling(ring_inner_factor, ring_outer_factor, ring_percentile),
        MonocularGuess(halo_level, halo_max_radius_fraction, monocular_disparity_per_halo_px),
    )
    width, height = base.shape[1], base.shape[0]
    classes = [color_class(c["hue_deg"], hue_classes) for c in color["records"]]
    weights = [color_weight(name, color_weights) for name in classes]
    percents = [100.0 * max(d["disparity_used"], 0.0) / width for d in depths]
    measured = [d["disparity"] if d["depth_source"] == "ring" else None for d in depths]
    ratios = [
        evidence_ratio(h["area_px"], w, p) if m is not None else None
        for h, w, p, m in zip(records_in, weights, percents, measured, strict=True)
    ]
    kinds = [
        (name, c["saturation"] < _WHITE_SATURATION)
        for c, name in zip(color["records"], classes, strict=True)
    ]
    known_ratios = [r for r in ratios if r is not None]
    typical = float(np.median(known_ratios)) if known_ratios else None
    records, depth_terms = [], []
    for index, (depth, name, weight, percent, ratio) in enumerate(
        zip(depths, classes, weights, percents, ratios, strict=True)
    ):
        evidence = 1.0 if ratio is None or not typical else ratio / typical
        by_hand = records_in[index].get("by_hand")
        if by_hand == "off":
            rejected = "off by hand"
        elif by_hand in ("on", "added"):
            rejected = None
        elif evidence < min_evidence:
            rejected = "glint"
        elif reflection_of(index, records_in, kinds, measured, height) is not None:
            rejected = "reflection"
        else:
            rejected = None
        term = luminance(c_intensity, weight, percent) * trusted_share(evidence, depth_trust)
        depth_terms.append(0.0 if rejected else term)
        records.append({"color_class": name, **depth, "evidence": evidence, "rejected": rejected})
    if normalise == "pair":
        values, scale = normalised(depth_terms, c_intensity * strongest_luminance, compression)
        warnings = []
    else:
        values, scale = depth_terms, 1.0
        warnings = faint_star_warnings(values, c_intensity)
    for highlight, record, value in zip(records_in, records, values, strict=True):
        value = unsure_star(value, highlight, sure_probability, unsure_luminance * c_intensity)
        record.update(luminance=hand_luminance(highlight, value), luminance_scale=scale)
    return {
        "records": records,
        "warnings": warnings,
        "preview": decisions_preview(base, records_in, records),
    }


def decisions_preview(base: np.ndarray, highlights: list[dict], records: list[dict]) -> np.ndarray:
    """The base with each highlight's verdict: a green ring sized by its V_S for a star, a red
    cross with the reason for a region judged no source."""
    picture = to_preview(base)
    scale = picture.shape[1] / base.shape[1]
    strongest = max((r["luminance"] for r in records), default=0.0) or 1.0
    for highlight, record in zip(highlights, records, strict=True):
        centre = (round(highlight["x"] * scale), round(highlight["y"] * scale))
        if record["rejected"]:
            cv2.drawMarker(picture, centre, (255, 60, 60), cv2.MARKER_TILTED_CROSS, 12, 2)
            cv2.putText(
                picture,
                record["rejected"],
                (centre[0] + 8, centre[1] - 8),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 60, 60),
                1,
                cv2.LINE_AA,
            )
        else:
            radius = max(3, round(30 * np.sqrt(record["luminance"] / strongest)))
            cv2.circle(picture, centre, radius, (60, 255, 60), 2, cv2.LINE_AA)
    return picture
