"""Candidate lights of a real photo and what each looks like (Eq. 4-5 for any camera).

A light source in a night photo is a bright core, often clipped in one channel only (a red or
green signal), sometimes only a few pixels across (a far lamp in a small photo), with glare
falling off smoothly around it. Lit surfaces, windows, signs, glints and reflections are bright
too, but they end at an edge, fill a box, lie in a wider bright area, or stand in a row of their
kind. ``candidate_cores`` finds every bright core, from clipped regions to small unclipped
peaks; ``core_features`` measures each one's size, shape, colour, glare profile and
surroundings, the numbers ``starfx.stages.light_model`` weighs.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from starfx.pixels import full_scale
from starfx.stages import lights
from starfx.stages.highlights import circumradius

# Levels, as shares of the photo's white level, at which cores are cut: a core is a region
# above one of them holding no pixel above the next higher one (a peak of its own there).
CORE_LEVELS = (0.96, 0.88, 0.78, 0.66)
_MIN_WHITE = 0.5  # of full scale: a photo darker than this has its lights at its own white
MAX_CANDIDATES = 1000  # the brightest cores by peak and area: a city at night has no more lamps
_CONTEXT_LEVEL = 0.5  # the bright area around a core: above this share of the core's level

FEATURE_NAMES = (
    "log_area_px",
    "log_radius_share",
    "elongation",
    "rectangularity",
    "solidity",
    "level",
    "white",
    "peak_max",
    "chroma",
    "white_share",
    "glow_near",
    "glow_mid",
    "log_surround",
    "edge_drop",
    "context_ratio",
    "log_neighbours",
    "below_share",
    "glare_1px",
    "glare_2px",
    "glare_4px",
    "glare_8px",
    "glare_16px",
    "glare_white_2px",
    "surround_texture",
    "glare_anisotropy",
    "y_share",
    "log_area_rank",
    "hue_cos",
    "hue_sin",
    "context_mean",
    "log_cores",
    "log_halo_px",
    "log_halo_radii",
    "log_photo_contrast",
    "log_bright_fraction",
)


@dataclass(frozen=True)
class Core:
    """A candidate's pixels: its label in the candidate map and the level it was cut at."""

    label: int
    level: float  # of full scale
    bbox: tuple[int, int, int, int]
    area_px: int


def brightness(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, W) float32 maximum, minimum and mean of the channels, full scale 1.0: a signal
    clipped in red alone is as bright as a white lamp by its maximum."""
    scale = np.float32(1.0 / full_scale(image.dtype))
    rgb = np.ascontiguousarray(image[:, :, :3])
    if rgb.dtype != np.float32:
        rgb = rgb.astype(np.float32)
    r, g, b = cv2.split(rgb)
    mean = (r + g + b) * np.float32(1.0 / 3.0)
    return cv2.max(cv2.max(r, g), b) * scale, cv2.min(cv2.min(r, g), b) * scale, mean * scale


def white_level(peak: np.ndarray) -> float:
    """Where the photo's lights clip or peak: the channel maximum its brightest 0.01 % of
    pixels reach, at least ``_MIN_WHITE``."""
    return lights.white_level(peak, _MIN_WHITE)


def candidate_cores(
    peak: np.ndarray, white: float, mean: np.ndarray | None = None
) -> tuple[np.ndarray, list[Core]]:
    """The label map of every core (0: none) and the cores, brightest level first.

    At each of ``CORE_LEVELS`` (of ``white``) the 8-connected regions above it, first of the
    channels' ``mean`` (white cores: a sodium lamp's clipped core inside its yellow glare),
    then of their maximum ``peak`` (a signal clipped in one channel); a region is a core at
    the first level where it appears: it holds no pixel of an earlier level's region. A
    clipped lamp is its clipped core; a small lamp that never clips, the region round its own
    peak; a wide lit surface, one large core. At most ``MAX_CANDIDATES``, by level then area.
    """
    labels = np.zeros(peak.shape, np.int32)
    taken_pixels = np.zeros(peak.shape, bool)
    cores: list[Core] = []
    maps = ([mean] if mean is not None else []) + [peak]
    for values in maps:
        for share in CORE_LEVELS:
            level = share * white
            mask = values >= np.float32(level)
            count, regions, stats, _ = cv2.connectedComponentsWithStats(
                mask.astype(np.uint8), connectivity=8
            )
            if count > 1:
                taken = np.zeros(count, bool)
                taken[np.unique(regions[taken_pixels])] = True
                fresh = np.flatnonzero(~taken[1:]) + 1
                order = fresh[np.argsort(-stats[fresh, cv2.CC_STAT_AREA], kind="stable")]
                for region in order[: max(0, MAX_CANDIDATES - len(cores))]:
                    left, top, width, height, area = (int(v) for v in stats[region, :5])
                    window = regions[top : top + height, left : left + width] == region
                    label = len(cores) + 1
                    labels[top : top + height, left : left + width][window] = label
                    cores.append(Core(label, level, (left, top, width, height), area))
            taken_pixels |= mask
    return labels, cores


def _ring_mean(values: np.ndarray, distance: np.ndarray, low: float, high: float) -> float:
    ring = values[(distance > low) & (distance <= high)]
    return float(ring.mean()) if ring.size else float("nan")


def core_features(
    image: np.ndarray,
    peak: np.ndarray,
    low: np.ndarray,
    labels: np.ndarray,
    cores: list[Core],
    white: float,
) -> tuple[np.ndarray, list[dict]]:
    """(N, len(FEATURE_NAMES)) float64 features of the cores, and a record per core (label,
    centroid, box, area, radius, shape) in the form the highlights node writes.

    Sizes are measured in px and as a share of the width (``log_radius_share``); levels as shares
    of ``white``. The glare profile is the mean channel maximum in rings around the core, scaled
    by its size (``glow_near``: 1-2 radii out; ``glow_mid``: 2-4), each as the share of the way
    from the surround (4-8 radii) to the core's level; ``edge_drop`` how far the level falls
    from the core's edge to just outside (a sign's sharp edge, a lamp's soft glare);
    ``context_ratio`` how much wider the bright area around it is than the core (a lit surface
    lies in one); ``log_neighbours`` how many other cores lie near (windows and signs come in
    rows); ``below_share`` the share of brighter cores directly above it (a reflection, a lit
    road under a lamp).
    """
    height, width = peak.shape
    step = max(1, int(np.sqrt(peak.size / 250_000)))
    peak_small = peak[::step, ::step]
    photo_median = max(float(np.median(peak_small)), 1e-3)
    centres = []
    records = []
    rows_features = []
    for core in cores:
        left, top, w, h = core.bbox
        radius = max(np.sqrt(core.area_px / np.pi), 0.5)
        pad = int(np.ceil(max(8 * radius + 6, 20)))
        r0, r1 = max(0, top - pad), min(height, top + h + pad)
        c0, c1 = max(0, left - pad), min(width, left + w + pad)
        window = labels[r0:r1, c0:c1] == core.label
        inside = window.astype(np.uint8)
        rows, cols = np.nonzero(window)
        shape = lights.window_shape(inside)
        points = np.column_stack([cols, rows]).astype(np.float32)
        hull = cv2.convexHull(points)
        solidity = core.area_px / max(
            cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0, 1.0
        )
        values = peak[r0:r1, c0:c1]
        distance = cv2.distanceTransform(1 - inside, cv2.DIST_L2, 3)
        core_peak = float(values[window].max())
        near = _ring_mean(values, distance, radius, 2 * radius + 1)
        mid = _ring_mean(values, distance, 2 * radius + 1, 4 * radius + 2)
        surround_ring = values[(distance > 4 * radius + 2) & (distance <= 8 * radius + 6)]
        surround = float(np.median(surround_ring)) if surround_ring.size else 0.0
        span = max(core.level - surround, 1e-3)
        edge = values[window & (cv2.erode(inside, None) == 0)]
        edge_in = float(edge.mean()) if edge.size else core_peak
        edge_out = _ring_mean(values, distance, 0.0, 1.5)
        profile = [
            _ring_mean(values, distance, start, end) / core.level
            for start, end in ((0.0, 1.5), (1.5, 2.5), (3.0, 5.0), (6.0, 10.0), (12.0, 20.0))
        ]
        profile = [v if np.isfinite(v) else 0.0 for v in profile]
        halo = max(_halo_px(values, distance, 0.5 * core.level), 0.5)
        core_rgb = image[r0:r1, c0:c1][window].astype(np.float64) / full_scale(image.dtype)
        mean_rgb = core_rgb.mean(axis=0)
        chroma = float((mean_rgb.max() - mean_rgb.min()) / max(mean_rgb.max(), 1e-6))
        white_share = float((low[r0:r1, c0:c1][window] >= 0.9 * white).mean())
        records.append(
            {
                "label": core.label,
                "x": float(cols.mean() + c0),
                "y": float(rows.mean() + r0),
                "area_px": core.area_px,
                "bbox": [left, top, w, h],
                "aspect": max(w, h) / min(w, h),
                "radius_px": max(circumradius(points), 0.5),
                **shape,
                "level": core.level,
            }
        )
        centres.append((records[-1]["x"], records[-1]["y"], radius, core_peak))
        rows_features.append(
            [
                np.log(core.area_px),
                np.log(radius / width),
                shape["elongation"],
                shape["rectangularity"],
                solidity,
                core.level / white,
                core.level,
                core_peak / white,
                chroma,
                white_share,
                _share(near, surround, span),
                _share(mid, surround, span),
                np.log(max(surround, 1e-3) / core.level),
                (edge_in - edge_out) / max(edge_in, 1e-3) if np.isfinite(edge_out) else 1.0,
                0.0,
                0.0,
                0.0,
                *profile,
                _ring_mean(low[r0:r1, c0:c1], distance, 1.0, 3.0) / core.level,
                float(surround_ring.std()) / core.level if surround_ring.size else 0.0,
                _anisotropy(values, distance, rows, cols, radius),
                (rows.mean() + r0) / height,
                0.0,
                *_hue_vector(mean_rgb, chroma),
                _context_mean(peak, records[-1]["x"], records[-1]["y"], width) / core.level,
                np.log(len(cores)),
                np.log(halo),
                np.log(halo / radius),
                np.log(core.level / photo_median),
                np.log(max(float((peak_small >= 0.5 * core.level).mean()), 1e-6)),
            ]
        )
    features = np.asarray(rows_features, np.float64).reshape(len(cores), len(FEATURE_NAMES))
    if cores:
        features[:, FEATURE_NAMES.index("context_ratio")] = _context_ratios(peak, labels, cores)
        near_counts, below = _neighbourhood(centres, width)
        features[:, FEATURE_NAMES.index("log_neighbours")] = np.log1p(near_counts)
        features[:, FEATURE_NAMES.index("below_share")] = below
        areas = np.array([core.area_px for core in cores], float)
        features[:, FEATURE_NAMES.index("log_area_rank")] = np.log(areas / np.median(areas))
    return features, records


def measured_cores(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Every candidate core of the photo: its label map (core i is label i + 1), its features
    and its records (``core_features``)."""
    peak, low, mean = brightness(image)
    white = white_level(peak)
    labels, cores = candidate_cores(peak, white, mean)
    features, records = core_features(image, peak, low, labels, cores, white)
    return labels, features, records


def _anisotropy(
    values: np.ndarray, distance: np.ndarray, rows: np.ndarray, cols: np.ndarray, radius: float
) -> float:
    """How unevenly the glare just outside the core spreads around it: the spread of the mean
    level over eight sectors of the ring 1 to 1 + max(3, R) px out, over their mean."""
    ring = (distance > 1.0) & (distance <= 1.0 + max(3.0, radius))
    ring_rows, ring_cols = np.nonzero(ring)
    if ring_rows.size < 8:
        return 0.0
    angle = np.arctan2(ring_rows - rows.mean(), ring_cols - cols.mean())
    sector = ((angle + np.pi) / (2 * np.pi) * 8).astype(int) % 8
    level = values[ring_rows, ring_cols]
    sums = np.bincount(sector, level, 8)
    counts = np.bincount(sector, minlength=8)
    means = sums[counts > 0] / counts[counts > 0]
    return float(means.std() / max(means.mean(), 1e-3))


def _halo_px(values: np.ndarray, distance: np.ndarray, level: float) -> float:
    """How far out (px beyond the core's edge) the glare stays above ``level``: the first ring
    of 1 px, (k, k + 1], whose mean falls under it."""
    outside = distance > 0
    rings = np.ceil(distance[outside]).astype(int) - 1
    counts = np.bincount(rings)
    sums = np.bincount(rings, values[outside])
    last = int(distance.max())
    dim = np.flatnonzero((counts[:last] > 0) & (sums[:last] < level * counts[:last]))
    return dim[0] + 0.5 if dim.size else float(distance.max())


def _hue_vector(mean_rgb: np.ndarray, chroma: float) -> tuple[float, float]:
    """The core's hue as a vector on the colour circle, its length the chroma."""
    r, g, b = mean_rgb
    angle = np.arctan2(np.sqrt(3.0) * (g - b), 2 * r - g - b)
    return chroma * float(np.cos(angle)), chroma * float(np.sin(angle))


def _context_mean(peak: np.ndarray, x: float, y: float, width: int) -> float:
    """The mean level in a square 10 % of the width across, centred on the core."""
    half = max(4, int(0.05 * width))
    row, col = int(y), int(x)
    block = peak[max(0, row - half) : row + half + 1, max(0, col - half) : col + half + 1]
    return float(block.mean())


def _share(value: float, surround: float, span: float) -> float:
    return 0.0 if not np.isfinite(value) else float(np.clip((value - surround) / span, -1, 2))


def _context_ratios(peak: np.ndarray, labels: np.ndarray, cores: list[Core]) -> np.ndarray:
    """log of the area of the region above ``_CONTEXT_LEVEL`` of the core's level that holds
    the core, over the core's own area."""
    ratios = np.zeros(len(cores))
    for level in sorted({core.level for core in cores}):
        mask = (peak >= np.float32(_CONTEXT_LEVEL * level)).astype(np.uint8)
        count, regions, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        for index, core in enumerate(cores):
            if core.level != level:
                continue
            left, top, w, h = core.bbox
            window = labels[top : top + h, left : left + w] == core.label
            region = regions[top : top + h, left : left + w][window][0]
            ratios[index] = np.log(stats[region, cv2.CC_STAT_AREA] / core.area_px)
    return ratios


def _neighbourhood(centres: list[tuple[float, float, float, float]], width: int) -> tuple:
    """Per core: how many other cores lie within 6 % of the width, and the share of cores at
    least as bright that lie above it in its column (within 3 radii sideways)."""
    xy = np.array([(c[0], c[1]) for c in centres])
    radii = np.array([c[2] for c in centres])
    peaks = np.array([c[3] for c in centres])
    dx = xy[:, 0][None, :] - xy[:, 0][:, None]
    dy = xy[:, 1][None, :] - xy[:, 1][:, None]
    distance = np.hypot(dx, dy)
    near = (distance < 0.06 * width).sum(axis=1) - 1
    above = (
        (np.abs(dx) <= 3 * np.maximum(radii[:, None], radii[None, :]) + 2)
        & (dy < -2 * radii[:, None])
        & (peaks[None, :] >= peaks[:, None])
        & (radii[None, :] >= 0.5 * radii[:, None])
    )
    return near, np.minimum(above.sum(axis=1), 3) / 3.0
