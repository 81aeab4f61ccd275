"""Deterministic synthetic night-street stereo pair with known truth.

The scene is a street at night seen by a pinhole camera: focal length = image width in px,
principal point at the image centre, horizon at 42 % of the height, camera 1.5 m above the
ground. The match camera is displaced to the RIGHT of the base camera, so a scene point at base
column x appears at ideal (rectified) match column x - d with d = f * B / Z > 0. The baseline B
is chosen such that the ground plane reaches d = 0.06 * width at the bottom row; the sky sits at
d ~ 3 px (at 1200 x 800).

Geometry is a stack of planar layers ordered far to near. Each layer has an RGB texture and a
coverage mask defined in the base frame, plus a disparity plane d = a + b*x + c*y over base
pixels: sky, a far skyline closing the street, the ground (road, sidewalks, markings, light
pools; d grows linearly toward the bottom), a facade on each side receding along the street
(d linear in x, with gaps between buildings), parked cars, a scooter, a motorbike, street
furniture and the lamp fixtures (poles, signal housings, brackets). Both views are rendered by
inverse-mapping every layer and keeping the nearest one per pixel (z-test on disparity), so
occlusions are exact and disoccluded match pixels show whatever layer lies behind. The base
z-buffer is the truth disparity map, which is defined everywhere because the sky covers all.

Twelve lamps (4 sodium yellow, 3 red, 2 green, 3 bluish-white LED) sit at distinct depths. Each
has a core disc that is exactly (255, 255, 255) in both views and a bloom of the lamp's colour
that is blended in around the lamp's image position in each view, i.e. it moves with the lamp's
disparity; the truth disparity within 3 core radii of a lamp is the lamp's. Lamp.x/y is the exact
centroid of the core's saturated pixels in the base image.

Apart from lamp cores the base image is capped at 254, except for deliberate distractors that a
highlight filter (paper Eq. 5) must reject: a lit sign strip (elongated), a blown-out shop window
(too large) and three hot pixels (too small; at the same sensor positions in both views).

The hand-held misalignment is a homography (roll and zoom about the image centre, then a
vertical shift) applied to the ideal match with cv2.warpPerspective: a point p of the ideal match
lands at match_homography @ p in the match.

Photometric chain per view: composite layers -> lens blur -> lamp glow -> (match only: warp)
-> sensor noise -> cap at 254 -> paint blown-out regions 255 -> hot pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from starfx.stages.color import rgb_to_hsv
from starfx.stages.luminance import PAPER_HUE_CLASSES, color_class

_CAMERA_HEIGHT_M = 1.5
_HORIZON_FRAC = 0.42
_NEAR_DISPARITY_FRAC = 0.06  # ground disparity at the bottom row, in units of image width
_SKY_Z_M = 93.0
_FAR_Z_M = 70.0
_LEFT_WALL_X_M = -4.0
_RIGHT_WALL_X_M = 5.0
_ROAD_X_M = (-2.8, 3.2)
_GLOW_TRUTH_RADII = 3.0  # the truth disparity is the lamp's within this many core radii
GLOW_EXTENT_RADII = 10.0
_GLOW_SCALE_RADII = 1.5  # bloom half-opacity distance beyond the core edge
_GLOW_PEAK = 250.0  # brightest glow channel; stays below the clip level so cores do not grow
_CAP = 254.0  # everything that is not meant to be blown out stays below (255, 255, 255)
_TILE_PX = 512

_SODIUM = (1.0, 0.75, 0.2)
_SODIUM_DEEP = (1.0, 0.72, 0.18)
_SIGNAL_RED = (1.0, 0.12, 0.06)
_TAIL_RED = (1.0, 0.16, 0.1)
_BEACON_RED = (1.0, 0.2, 0.12)
_SIGNAL_GREEN = (0.15, 1.0, 0.4)
_WALK_GREEN = (0.25, 1.0, 0.35)
_LED_WHITE = (0.6, 0.8, 1.0)
_LED_COOL = (0.62, 0.76, 1.0)
_HEADLIGHT = (0.7, 0.85, 1.0)


@dataclass(frozen=True)
class Lamp:
    """A light source whose core is clipped to white, with its true position, colour and depth."""

    x: float  # centroid of its overexposed core in base image pixel coords (x = column)
    y: float
    radius_px: float  # radius of the saturated (255, 255, 255) core disc
    rgb: tuple[float, float, float]  # the lamp's colour, each 0..1 (used for its glow)
    hue_deg: float  # hue of that colour in degrees, HSV convention
    color_class: str  # "red" | "yellow" | "green" | "others" by the paper's Eq. 10 on hue_deg
    disparity: float  # true disparity of the lamp in px (base x - match x), larger = nearer


@dataclass(frozen=True)
class Scene:
    """A synthetic stereo pair with its truth."""

    base: np.ndarray  # (H, W, 3) uint8 RGB
    match: np.ndarray  # (H, W, 3) uint8 RGB
    disparity: np.ndarray  # (H, W) float32 true disparity in the base frame, NaN where undefined
    lamps: tuple[Lamp, ...]
    match_homography: np.ndarray  # 3x3 float64, match = warp(ideal_match, this)


@dataclass(frozen=True)
class _Camera:
    width: int
    height: int
    canvas_width: int  # layers reach past the right border: match column x shows base x + d
    focal_px: float
    cx: float
    cy: float
    baseline_m: float

    def disparity(self, z_m: float) -> float:
        return self.focal_px * self.baseline_m / z_m

    def project(self, x_m: float, height_m: float, z_m: float) -> tuple[float, float]:
        scale = self.focal_px / z_m
        return self.cx + x_m * scale, self.cy + (_CAMERA_HEIGHT_M - height_m) * scale


@dataclass(frozen=True)
class _Layer:
    x0: int  # base-frame column of the patch's left edge
    y0: int
    rgb: np.ndarray  # (h, w, 3) float32 in 0..255, texture in the base frame
    coverage: np.ndarray  # (h, w) float32, 1 where the layer exists
    plane: tuple[float, float, float]  # disparity d = a + b*x + c*y at base pixel (x, y)
    blown_out: bool = False  # every covered pixel is clipped to (255, 255, 255)


@dataclass(frozen=True)
class _Tiles:
    coarse: np.ndarray  # tileable fractal noise, unit std, for stains and clouds
    fine: np.ndarray  # tileable nearly white noise, unit std, for grain


@dataclass(frozen=True)
class _LampSpec:
    # "street", "signal_top", "signal_bottom", "walk", "bracket", "mast", "scooter", "motorbike"
    fixture: str
    x_m: float
    height_m: float
    z_m: float
    rgb: tuple[float, float, float]


# Positions are chosen so that, at 1200 x 800, the disparities within each colour class differ
# by >= 3.5 px and no lamp sits in front of a nearer surface or near another lamp's glow.
_LAMP_SPECS = (
    _LampSpec("street", -3.3, 5.0, 17.5, _SODIUM),
    _LampSpec("street", -3.3, 5.0, 32.9, _SODIUM_DEEP),
    _LampSpec("street", 4.0, 5.5, 23.3, _SODIUM),
    _LampSpec("street", 4.0, 5.5, 56.0, _SODIUM_DEEP),
    _LampSpec("signal_top", 4.0, 3.0, 10.0, _SIGNAL_RED),
    _LampSpec("scooter", 1.0, 0.9, 14.0, _TAIL_RED),
    _LampSpec("mast", 0.3, 13.2, 65.0, _BEACON_RED),
    _LampSpec("signal_bottom", -3.0, 4.5, 40.0, _SIGNAL_GREEN),
    _LampSpec("walk", -3.2, 2.6, 10.8, _WALK_GREEN),
    _LampSpec("bracket", -3.46, 3.2, 8.5, _LED_WHITE),
    _LampSpec("motorbike", -1.5, 1.0, 6.2, _HEADLIGHT),
    _LampSpec("bracket", 4.5, 4.2, 15.6, _LED_COOL),
)


@dataclass(frozen=True)
class _Building:
    z_start_m: float  # near corner, along the street
    z_end_m: float
    roof_m: float
    wall_rgb: tuple[float, float, float]
    block_courses: bool  # masonry joints, else smooth plaster
    lit_fraction: float  # share of lit windows


_LEFT_BUILDINGS = (
    _Building(3.0, 14.0, 13.0, (64, 42, 34), True, 0.35),
    _Building(14.8, 24.0, 16.0, (50, 50, 54), False, 0.45),
    _Building(26.0, 38.0, 11.0, (60, 54, 44), True, 0.3),
    _Building(38.0, 46.0, 19.0, (38, 40, 46), False, 0.5),
)
_RIGHT_BUILDINGS = (
    _Building(3.0, 10.0, 12.0, (52, 48, 46), False, 0.4),
    _Building(10.0, 19.0, 14.0, (62, 40, 32), True, 0.35),
    _Building(21.0, 33.0, 18.0, (46, 48, 56), False, 0.45),
    _Building(33.0, 52.0, 10.0, (58, 52, 42), True, 0.3),
)


def _core_radius_px(disparity: float) -> float:
    """Nearer lamps look bigger: radius proportional to disparity, clamped to 3..9 px."""
    return float(np.clip(0.2 * disparity, 3.0, 9.0))


def _make_camera(width: int, height: int) -> _Camera:
    cy = _HORIZON_FRAC * (height - 1)
    near_disparity = _NEAR_DISPARITY_FRAC * width
    baseline_m = near_disparity * _CAMERA_HEIGHT_M / (height - 1 - cy)
    pad = int(np.ceil(near_disparity)) + 4
    return _Camera(width, height, width + pad, float(width), (width - 1) / 2.0, cy, baseline_m)


def _fractal_tile(rng: np.random.Generator, size: int, exponent: float) -> np.ndarray:
    """Tileable noise with a 1/f**exponent amplitude spectrum, zero mean and unit std."""
    freq = np.hypot(np.fft.fftfreq(size)[:, None], np.fft.rfftfreq(size)[None, :])
    freq[0, 0] = 1.0
    spectrum = np.fft.rfft2(rng.standard_normal((size, size))) / freq**exponent
    spectrum[0, 0] = 0.0
    tile = np.fft.irfft2(spectrum, s=(size, size))
    return (tile / tile.std()).astype(np.float32)


def _sample_tile(tile: np.ndarray, u_texel: np.ndarray, v_texel: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a tileable texture at (possibly negative) texel coordinates.

    cv2 wraps out-of-range coordinates itself; its fixed-point maps need |coordinate| < 32k.
    """
    u, v = np.broadcast_arrays(u_texel, v_texel)
    map_u = u.astype(np.float32, copy=False)
    map_v = v.astype(np.float32, copy=False)
    return cv2.remap(tile, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def _band(coord: np.ndarray, low: float, high: float, px_per_unit: np.ndarray) -> np.ndarray:
    """Anti-aliased indicator of low <= coord < high."""
    inside = np.minimum(coord - low, high - coord) * px_per_unit + 0.5
    return np.clip(inside, 0.0, 1.0)


def _periodic_box(
    coord: np.ndarray, period: float, start: float, length: float, px_per_unit: np.ndarray
) -> np.ndarray:
    """Anti-aliased indicator of [start, start + length) + k * period along coord.

    Where the period shrinks below ~3 px the pattern fades to its mean instead of aliasing.
    """
    half_period = 0.5 * period
    centre = start + 0.5 * length
    dist_to_centre = np.abs(np.mod(coord - centre + half_period, period) - half_period)
    cover = np.clip((0.5 * length - dist_to_centre) * px_per_unit + 0.5, 0.0, 1.0)
    fade = np.clip(period * px_per_unit / 3.0 - 1.0, 0.0, 1.0)
    mean = length / period
    return mean + fade * (cover - mean)


def _sky_layer(cam: _Camera, tiles: _Tiles, rng: np.random.Generator) -> _Layer:
    """Dark gradient with city glow toward the horizon, soft clouds and faint stars."""
    height, width = cam.height, cam.canvas_width
    ys = np.arange(height, dtype=np.float32)[:, None]
    xs = np.arange(width, dtype=np.float32)[None, :]
    toward_horizon = np.clip(ys / cam.cy, 0.0, 1.3) ** 1.6
    zenith = np.array([7.0, 9.0, 20.0], np.float32)
    horizon = np.array([44.0, 38.0, 46.0], np.float32)
    rgb = zenith + (horizon - zenith) * toward_horizon[..., None]
    clouds = _sample_tile(tiles.coarse, xs / 3.0, ys / 3.0)
    grain = _sample_tile(tiles.fine, xs, ys)
    rgb = rgb * (1.0 + 0.22 * clouds[..., None]) + 1.5 * grain[..., None]
    stars = np.zeros((height, width), np.float32)
    star_count = int(160 * (cam.width / 1200) ** 2)
    star_y = rng.integers(0, int(0.8 * cam.cy), star_count)
    star_x = rng.integers(0, width, star_count)
    stars[star_y, star_x] = rng.uniform(40.0, 130.0, star_count)
    rgb += cv2.GaussianBlur(stars, (0, 0), 0.6)[..., None]
    coverage = np.ones((height, width), np.float32)
    return _Layer(0, 0, rgb.astype(np.float32), coverage, (cam.disparity(_SKY_Z_M), 0.0, 0.0))


def _skyline_layer(cam: _Camera, rng: np.random.Generator) -> _Layer:
    """Fronto-parallel row of far buildings with small lit windows, closing the street."""
    scale = cam.width / 1200
    bottom = int(np.ceil(cam.cy + cam.focal_px * _CAMERA_HEIGHT_M / _FAR_Z_M)) + 2
    rgb = np.zeros((bottom, cam.canvas_width, 3), np.float32)
    coverage = np.zeros((bottom, cam.canvas_width), np.float32)
    xs = np.arange(cam.canvas_width)
    ys = np.arange(bottom)[:, None]
    left = 0
    while left < cam.canvas_width:
        span = int(rng.integers(30, 110) * scale) + 1
        roof = int(cam.cy - rng.uniform(0.03, 0.2) * cam.height)
        cols = slice(left, min(left + span, cam.canvas_width))
        wall = rng.uniform(16.0, 30.0) * np.array([1.0, 1.0, 1.15], np.float32)
        block = rgb[roof:, cols]
        block[:] = wall
        coverage[roof:, cols] = 1.0
        # windows on a pixel grid, about one in five lit, in a warm tone per building
        period_x, period_y = max(int(9 * scale), 4), max(int(11 * scale), 5)
        col = (xs[cols] - left - 2)[None, :]
        row = ys[roof:] - roof - 2
        in_window = (col >= 0) & (row >= 0)
        in_window &= (col % period_x < max(int(4 * scale), 2)) & (
            row % period_y < max(int(5 * scale), 2)
        )
        lit_windows = rng.uniform(0.0, 1.0, (block.shape[0] // period_y + 1, span // period_x + 1))
        lit = in_window & (lit_windows[row // period_y, col // period_x] < 0.2)
        lit_rgb = rng.uniform(60.0, 120.0) * np.array([1.0, 0.78, 0.45], np.float32)
        block[:] = np.where(lit[..., None], lit_rgb, block)
        left += span
    return _Layer(0, 0, rgb, coverage, (cam.disparity(_FAR_Z_M), 0.0, 0.0))


def _ground_layer(cam: _Camera, tiles: _Tiles, pool_centres_m: list[tuple[float, float]]) -> _Layer:
    """Road with markings and a zebra crossing, curbs, paved sidewalks and warm light pools."""
    start_disparity = 0.9 * cam.disparity(_FAR_Z_M)
    slope = cam.baseline_m / _CAMERA_HEIGHT_M  # ground disparity per row below the horizon
    y0 = int(np.ceil(cam.cy + start_disparity / slope))
    ys = np.arange(y0, cam.height, dtype=np.float32)[:, None]
    xs = np.arange(cam.canvas_width, dtype=np.float32)[None, :]
    z_m = cam.focal_px * _CAMERA_HEIGHT_M / (ys - cam.cy)
    x_m = (xs - cam.cx) * z_m / cam.focal_px
    px_per_m_x = cam.focal_px / z_m
    px_per_m_z = cam.focal_px * _CAMERA_HEIGHT_M / z_m**2

    stains = _sample_tile(tiles.coarse, x_m * 2.0, z_m * 2.0)
    grain = _sample_tile(tiles.fine, x_m * 30.0, z_m * 30.0)
    texture = 1.0 + 0.15 * stains + 0.12 * grain
    asphalt = np.array([33.0, 33.0, 36.0], np.float32) * texture[..., None]
    joints = np.maximum(
        _periodic_box(x_m, 0.6, 0.0, 0.03, px_per_m_x),
        _periodic_box(z_m, 0.6, 0.0, 0.03, px_per_m_z),
    )
    paving = np.array([50.0, 48.0, 46.0], np.float32) * (texture * (1.0 - 0.35 * joints))[..., None]
    road = _band(x_m, _ROAD_X_M[0], _ROAD_X_M[1], px_per_m_x)[..., None]
    rgb = paving * (1.0 - road) + asphalt * road

    curb = _band(x_m, _ROAD_X_M[0] - 0.2, _ROAD_X_M[0], px_per_m_x) + _band(
        x_m, _ROAD_X_M[1], _ROAD_X_M[1] + 0.2, px_per_m_x
    )
    rgb += curb[..., None] * (np.array([74.0, 73.0, 70.0], np.float32) - rgb)
    centre_line = _band(x_m, 0.14, 0.26, px_per_m_x) * _periodic_box(z_m, 6.0, 0.0, 3.0, px_per_m_z)
    edge_lines = _band(x_m, -2.65, -2.55, px_per_m_x) + _band(x_m, 2.95, 3.05, px_per_m_x)
    zebra = (
        _band(z_m, 28.0, 32.0, px_per_m_z)
        * _periodic_box(x_m, 1.0, 0.25, 0.5, px_per_m_x)
        * road[..., 0]
    )
    paint = np.clip(centre_line + edge_lines + zebra, 0.0, 1.0) * (0.75 + 0.1 * stains)
    paint_rgb = np.array([122.0, 122.0, 114.0], np.float32) * (1.0 + 0.1 * grain[..., None])
    rgb += paint[..., None] * (paint_rgb - rgb)

    pool = np.zeros_like(x_m)
    for pool_x_m, pool_z_m in pool_centres_m:
        pool += np.exp(-((x_m - pool_x_m) ** 2 + (z_m - pool_z_m) ** 2) / (2.0 * 3.5**2))
    rgb *= 1.0 + pool[..., None] * np.array([0.9, 0.7, 0.35], np.float32)

    coverage = np.ones(x_m.shape, np.float32)
    plane = (-slope * cam.cy, 0.0, slope)
    return _Layer(0, y0, rgb.astype(np.float32), coverage, plane)


def _wall_plane(cam: _Camera, wall_x_m: float) -> tuple[float, float, float]:
    """Disparity plane of a vertical wall parallel to the optical axis at lateral wall_x_m."""
    slope = cam.baseline_m / wall_x_m
    return (-slope * cam.cx, slope, 0.0)


def _wall_coordinates(
    cam: _Camera, wall_x_m: float, z_range_m: tuple[float, float]
) -> tuple[int, np.ndarray, np.ndarray]:
    """First column, per-column depth (1, n) and per-pixel height (H, n) of a wall's pixels."""
    x_ends = [cam.cx + cam.focal_px * wall_x_m / z for z in z_range_m]
    x0 = int(np.clip(np.floor(min(x_ends)), 0, cam.canvas_width))
    x1 = int(np.clip(np.ceil(max(x_ends)) + 1, 0, cam.canvas_width))
    xs = np.arange(x0, x1, dtype=np.float32)[None, :]
    z_m = cam.focal_px * wall_x_m / (xs - cam.cx)
    ys = np.arange(cam.height, dtype=np.float32)[:, None]
    height_m = _CAMERA_HEIGHT_M - (ys - cam.cy) * z_m / cam.focal_px
    return x0, z_m, height_m


def _facade_layer(
    cam: _Camera,
    wall_x_m: float,
    buildings: tuple[_Building, ...],
    tiles: _Tiles,
    rng: np.random.Generator,
) -> _Layer:
    """Buildings along one side of the street: block courses, floors of windows, shop fronts."""
    starts = np.array([b.z_start_m for b in buildings], np.float32)
    ends = np.array([b.z_end_m for b in buildings], np.float32)
    roofs = np.array([b.roof_m for b in buildings], np.float32)
    wall_rgbs = np.array([b.wall_rgb for b in buildings], np.float32)
    has_blocks = np.array([b.block_courses for b in buildings], np.float32)
    lit_fractions = np.array([b.lit_fraction for b in buildings], np.float32)

    x0, z_m, t_m = _wall_coordinates(cam, wall_x_m, (float(starts.min()), float(ends.max())))
    building = np.clip(np.searchsorted(starts, z_m, side="right") - 1, 0, len(buildings) - 1)
    in_building = (z_m >= starts[building]) & (z_m < ends[building])
    coverage = in_building & (t_m >= 0.0) & (t_m <= roofs[building])
    rows = np.flatnonzero(coverage.any(axis=1))
    y0, y1 = int(rows[0]), int(rows[-1]) + 1
    coverage = coverage[y0:y1].astype(np.float32)
    t_m = t_m[y0:y1]
    s_m = z_m - starts[building]  # along the facade from the building's near corner
    px_per_m_t = cam.focal_px / z_m
    px_per_m_s = cam.focal_px * abs(wall_x_m) / z_m**2

    stains = _sample_tile(tiles.coarse, z_m * 4.0, t_m * 4.0)
    grain = _sample_tile(tiles.fine, z_m * 40.0, t_m * 40.0)
    course = np.floor(t_m / 0.3)
    mortar = np.maximum(
        _periodic_box(t_m, 0.3, 0.0, 0.03, px_per_m_t),
        _periodic_box(s_m + 0.3 * np.mod(course, 2.0), 0.6, 0.0, 0.03, px_per_m_s),
    )
    ledges = _periodic_box(t_m - 3.6, 3.2, 0.0, 0.15, px_per_m_t) * (t_m > 3.5)
    street_light = 0.6 + 0.5 * np.exp(-t_m / 5.0)
    wall_shade = (1.0 + 0.18 * stains + 0.1 * grain - 0.35 * mortar * has_blocks[building]) * (
        street_light + 0.25 * ledges
    )
    wall = wall_rgbs[building] * wall_shade[..., None]

    # upper floors: a window grid whose lit state and tone are random per window
    floor_t_m = t_m - 4.0
    upper = (floor_t_m >= 0.0) & (t_m <= roofs[building] - 1.2)
    window = (
        _periodic_box(floor_t_m, 3.2, 0.9, 1.6, px_per_m_t)
        * _periodic_box(s_m, 2.6, 0.7, 1.2, px_per_m_s)
        * upper
    )
    frame = (
        _periodic_box(floor_t_m, 3.2, 0.8, 1.8, px_per_m_t)
        * _periodic_box(s_m, 2.6, 0.6, 1.4, px_per_m_s)
        * upper
    )
    frame = np.clip(frame - window, 0.0, 1.0)
    floor_index = np.clip(np.floor(floor_t_m / 3.2), 0, 7).astype(np.int64)
    column_index = np.mod(np.floor(s_m / 2.6), 32).astype(np.int64)
    lit_draw = rng.uniform(0.0, 1.0, (len(buildings), 8, 32))
    tone_draw = rng.uniform(0.45, 0.95, (len(buildings), 8, 32))
    lit = lit_draw[building, floor_index, column_index] < lit_fractions[building]
    tone = tone_draw[building, floor_index, column_index]
    warm = np.array([196.0, 148.0, 84.0], np.float32)
    cool = np.array([104.0, 124.0, 168.0], np.float32)
    lit_rgb = np.where((tone > 0.85)[..., None], cool, warm) * tone[..., None]
    dark_rgb = np.array([12.0, 14.0, 20.0], np.float32) * (1.0 + 0.5 * stains[..., None])
    glass = np.where(lit[..., None], lit_rgb, dark_rgb)

    shop = (
        _band(t_m, 0.4, 3.0, px_per_m_t)
        * _periodic_box(s_m, 4.5, 0.8, 3.0, px_per_m_s)
        * (s_m < ends[building] - starts[building] - 0.8)
    )
    mullions = np.maximum(
        _periodic_box(s_m, 1.0, 0.0, 0.06, px_per_m_s), _band(t_m, 2.35, 2.45, px_per_m_t)
    )
    shop_shade = (0.55 + 0.4 * tone) * (0.85 + 0.3 * stains) * (1.0 - 0.7 * mullions)
    shop_rgb = np.array([112.0, 96.0, 72.0], np.float32) * shop_shade[..., None]

    rgb = wall * (1.0 - window - frame - shop)[..., None]
    rgb += window[..., None] * glass + frame[..., None] * wall * 1.5 + shop[..., None] * shop_rgb
    return _Layer(x0, y0, rgb.astype(np.float32), coverage, _wall_plane(cam, wall_x_m))


def _shop_window_layer(
    cam: _Camera, wall_x_m: float, z_range_m: tuple[float, float], t_range_m: tuple[float, float]
) -> _Layer:
    """A blown-out shop window on a wall (a distractor too large for a light source)."""
    x0, z_m, t_m = _wall_coordinates(cam, wall_x_m, z_range_m)
    inside = (z_m >= z_range_m[0]) & (z_m <= z_range_m[1]) & (t_m >= t_range_m[0])
    inside &= t_m <= t_range_m[1]
    rows = np.flatnonzero(inside.any(axis=1))
    coverage = inside[rows[0] : rows[-1] + 1].astype(np.float32)
    rgb = np.full(coverage.shape + (3,), 255.0, np.float32)
    return _Layer(x0, int(rows[0]), rgb, coverage, _wall_plane(cam, wall_x_m), blown_out=True)


def _flat_object_layer(cam: _Camera, z_m: float, parts: list[tuple], tiles: _Tiles) -> _Layer:
    """Fronto-parallel object at depth z_m drawn from parts given in metres, in order.

    A part is ("rect", (x0, x1, h0, h1), rgb), ("disc", (x, h, r), rgb) or
    ("poly", ((x, h), ...), rgb), with x lateral and h the height above the ground.
    """
    scale = cam.focal_px / z_m
    points = []
    for shape, geometry, _ in parts:
        if shape == "rect":
            points += [(geometry[0], geometry[2]), (geometry[1], geometry[3])]
        elif shape == "disc":
            x, h, r = geometry
            points += [(x - r, h - r), (x + r, h + r)]
        else:
            points += list(geometry)
    px = np.array([cam.project(x, h, z_m) for x, h in points])
    x0 = int(np.clip(np.floor(px[:, 0].min()) - 2, 0, cam.canvas_width))
    x1 = int(np.clip(np.ceil(px[:, 0].max()) + 3, 0, cam.canvas_width))
    y0 = int(np.clip(np.floor(px[:, 1].min()) - 2, 0, cam.height))
    y1 = int(np.clip(np.ceil(px[:, 1].max()) + 3, 0, cam.height))
    rgb = np.zeros((y1 - y0, x1 - x0, 3), np.float32)
    coverage = np.zeros((y1 - y0, x1 - x0), np.float32)
    subpixel = 16  # cv2 draws with 4 fractional bits

    def to_patch(x_m: float, h_m: float) -> tuple[int, int]:
        x, y = cam.project(x_m, h_m, z_m)
        return int(round((x - x0) * subpixel)), int(round((y - y0) * subpixel))

    for shape, geometry, colour in parts:
        if shape == "disc":
            centre = to_patch(geometry[0], geometry[1])
            radius = int(round(geometry[2] * scale * subpixel))
            for canvas, value in ((rgb, colour), (coverage, 1.0)):
                cv2.circle(canvas, centre, radius, value, -1, cv2.LINE_8, 4)
            continue
        if shape == "rect":
            xa, xb, ha, hb = geometry
            corners = [(xa, ha), (xb, ha), (xb, hb), (xa, hb)]
        else:
            corners = list(geometry)
        polygon = np.array([to_patch(x, h) for x, h in corners], np.int32)
        for canvas, value in ((rgb, colour), (coverage, 1.0)):
            cv2.fillPoly(canvas, [polygon], value, cv2.LINE_8, 4)

    # surface texture for the matchers; offsets by depth keep objects from sharing a pattern
    ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    xs = np.arange(x0, x1, dtype=np.float32)[None, :]
    grain = _sample_tile(tiles.fine, xs * 0.7 + 97.0 * z_m, ys * 0.7)
    stains = _sample_tile(tiles.coarse, xs * 0.2, ys * 0.2 + 31.0 * z_m)
    rgb *= (1.0 + 0.1 * grain + 0.12 * stains)[..., None]
    return _Layer(x0, y0, rgb, coverage, (cam.disparity(z_m), 0.0, 0.0))


def _fixture_parts(spec: _LampSpec) -> list[tuple]:
    """Pole, housing or vehicle around a lamp, in metres (see _flat_object_layer)."""
    x, h = spec.x_m, spec.height_m
    metal = (34.0, 34.0, 37.0)
    housing = (22.0, 22.0, 20.0)
    if spec.fixture == "street":
        pole_x = x - 0.5 if x < 0 else x + 0.6
        return [
            ("rect", (pole_x - 0.07, pole_x + 0.07, 0.0, h + 0.37), metal),
            ("rect", (min(pole_x, x), max(pole_x, x), h + 0.3, h + 0.37), metal),
            (
                "poly",
                (
                    (x - 0.4, h + 0.12),
                    (x + 0.4, h + 0.12),
                    (x + 0.3, h + 0.34),
                    (x - 0.3, h + 0.34),
                ),
                (46.0, 46.0, 50.0),
            ),
        ]
    if spec.fixture in ("signal_top", "signal_bottom"):
        # three lenses 0.33 m apart; the lit one is at the top (red) or bottom (green)
        top = h + 0.2 if spec.fixture == "signal_top" else h + 0.86
        unlit = [(45.0, 32.0, 8.0), (8.0, 40.0, 20.0)]
        if spec.fixture == "signal_bottom":
            unlit = [(50.0, 8.0, 8.0), (45.0, 32.0, 8.0)]
        lens_heights = [top - 0.2 - 0.33 * k for k in range(3)]
        unlit_heights = lens_heights[1:] if spec.fixture == "signal_top" else lens_heights[:2]
        parts = [
            ("rect", (x - 0.06, x + 0.06, 0.0, top - 1.05), metal),
            ("rect", (x - 0.18, x + 0.18, top - 1.05, top), housing),
        ]
        return parts + [
            ("disc", (x, lh, 0.1), c) for lh, c in zip(unlit_heights, unlit, strict=True)
        ]
    if spec.fixture == "walk":
        return [
            ("rect", (x - 0.05, x + 0.05, 0.0, h - 0.2), metal),
            ("rect", (x - 0.17, x + 0.17, h - 0.2, h + 0.5), housing),
            ("rect", (x - 0.09, x + 0.09, h + 0.22, h + 0.4), (48.0, 9.0, 8.0)),
        ]
    if spec.fixture == "bracket":
        wall_x = _LEFT_WALL_X_M if x < 0 else _RIGHT_WALL_X_M
        return [
            ("rect", (min(wall_x, x), max(wall_x, x), h + 0.15, h + 0.2), metal),
            ("rect", (x - 0.15, x + 0.15, h + 0.08, h + 0.25), (40.0, 40.0, 44.0)),
        ]
    if spec.fixture == "mast":
        return [
            ("rect", (x - 0.12, x + 0.12, 0.0, h - 0.3), (26.0, 26.0, 30.0)),
            ("rect", (x - 0.35, x + 0.35, h - 0.45, h - 0.3), (26.0, 26.0, 30.0)),
        ]
    if spec.fixture == "scooter":
        # seen from behind: wheel, tail fairing carrying the light, rider, helmet
        return [
            ("rect", (x - 0.06, x + 0.06, 0.0, 0.55), (10.0, 10.0, 10.0)),
            (
                "poly",
                ((x - 0.22, 0.55), (x + 0.22, 0.55), (x + 0.18, 1.02), (x - 0.18, 1.02)),
                (36.0, 38.0, 66.0),
            ),
            ("rect", (x - 0.09, x + 0.09, 0.6, 0.7), (96.0, 96.0, 88.0)),
            ("rect", (x - 0.24, x + 0.24, 1.0, 1.55), (46.0, 38.0, 32.0)),
            ("disc", (x, 1.68, 0.14), (62.0, 62.0, 66.0)),
        ]
    # motorbike seen from the front: wheel, fork, fairing around the headlight, rider
    return [
        ("rect", (x - 0.07, x + 0.07, 0.0, 0.62), (12.0, 12.0, 12.0)),
        ("rect", (x - 0.12, x + 0.12, 0.55, 0.85), (50.0, 50.0, 55.0)),
        (
            "poly",
            ((x - 0.3, 1.1), (x + 0.3, 1.1), (x + 0.25, 1.7), (x - 0.25, 1.7)),
            (36.0, 34.0, 40.0),
        ),
        ("rect", (x - 0.42, x + 0.42, 1.18, 1.23), (30.0, 30.0, 30.0)),
        ("disc", (x - 0.4, 1.3, 0.05), (60.0, 60.0, 64.0)),
        ("disc", (x + 0.4, 1.3, 0.05), (60.0, 60.0, 64.0)),
        (
            "poly",
            ((x - 0.28, 0.78), (x + 0.28, 0.78), (x + 0.2, 1.22), (x - 0.2, 1.22)),
            (28.0, 28.0, 34.0),
        ),
        ("disc", (x, 1.85, 0.16), (82.0, 82.0, 88.0)),
        ("rect", (x - 0.11, x + 0.11, 1.8, 1.9), (14.0, 14.0, 18.0)),
    ]


def _car_rear_parts(x_m: float, body_rgb: tuple[float, float, float]) -> list[tuple]:
    """Rear face of a parked car centred at lateral offset x_m, unlit tail lights."""
    cabin = tuple(0.85 * c for c in body_rgb)
    return [
        ("rect", (x_m - 0.85, x_m - 0.6, 0.0, 0.35), (12.0, 12.0, 12.0)),
        ("rect", (x_m + 0.6, x_m + 0.85, 0.0, 0.35), (12.0, 12.0, 12.0)),
        ("rect", (x_m - 0.9, x_m + 0.9, 0.25, 0.95), body_rgb),
        (
            "poly",
            ((x_m - 0.86, 0.95), (x_m + 0.86, 0.95), (x_m + 0.64, 1.45), (x_m - 0.64, 1.45)),
            cabin,
        ),
        (
            "poly",
            ((x_m - 0.72, 1.0), (x_m + 0.72, 1.0), (x_m + 0.56, 1.38), (x_m - 0.56, 1.38)),
            (18.0, 20.0, 27.0),
        ),
        ("rect", (x_m - 0.88, x_m - 0.6, 0.7, 0.9), (70.0, 14.0, 12.0)),
        ("rect", (x_m + 0.6, x_m + 0.88, 0.7, 0.9), (70.0, 14.0, 12.0)),
        ("rect", (x_m - 0.9, x_m + 0.9, 0.25, 0.38), (20.0, 20.0, 22.0)),
        ("rect", (x_m - 0.26, x_m + 0.26, 0.42, 0.55), (104.0, 104.0, 96.0)),
    ]


def _core_layer(
    cam: _Camera, centre_px: tuple[float, float], radius_px: float, z_m: float
) -> _Layer:
    """The clipped core disc of a lamp."""
    x0 = int(np.floor(centre_px[0] - radius_px)) - 1
    y0 = int(np.floor(centre_px[1] - radius_px)) - 1
    size = int(np.ceil(2 * radius_px)) + 4
    ys = np.arange(y0, y0 + size, dtype=np.float32)[:, None]
    xs = np.arange(x0, x0 + size, dtype=np.float32)[None, :]
    # a one-pixel ramp at the rim: the 0.5 level is the exact circle in the base view and, as
    # bilinear sampling reproduces a linear ramp, also in the match view at any subpixel shift
    dist_px = np.hypot(xs - centre_px[0], ys - centre_px[1])
    coverage = np.clip(radius_px + 0.5 - dist_px, 0.0, 1.0)
    rgb = np.full((size, size, 3), 255.0, np.float32)
    plane = (cam.disparity(z_m), 0.0, 0.0)
    return _Layer(x0, y0, rgb, coverage, plane, blown_out=True)


def _scene_layers(
    cam: _Camera, rng: np.random.Generator, tiles: _Tiles, lamp_centres_px: list
) -> list[_Layer]:
    """All layers from far to near; on equal disparity the later layer wins."""
    scale = cam.width / 1200
    pools = [(s.x_m, s.z_m) for s in _LAMP_SPECS if s.fixture in ("street", "bracket")]
    layers = [
        _sky_layer(cam, tiles, rng),
        _skyline_layer(cam, rng),
        _ground_layer(cam, tiles, pools),
        _facade_layer(cam, _LEFT_WALL_X_M, _LEFT_BUILDINGS, tiles, rng),
        _facade_layer(cam, _RIGHT_WALL_X_M, _RIGHT_BUILDINGS, tiles, rng),
        _shop_window_layer(cam, _RIGHT_WALL_X_M, (14.0, 17.5), (0.5, 2.9)),
    ]
    # a lit sign strip sticking out of the left facade (a distractor too elongated for a lamp)
    sign_z_m = 11.65
    sign_x = int(round(cam.cx + cam.focal_px * _LEFT_WALL_X_M / sign_z_m)) + 2
    sign_y = int(round(cam.project(0.0, 3.8, sign_z_m)[1]))
    sign_w, sign_h = int(round(60 * scale)), max(int(round(6 * scale)), 4)
    layers.append(
        _Layer(
            sign_x,
            sign_y,
            np.full((sign_h, sign_w, 3), 255.0, np.float32),
            np.ones((sign_h, sign_w), np.float32),
            (cam.disparity(sign_z_m), 0.0, 0.0),
            blown_out=True,
        )
    )
    objects = [
        (24.0, _car_rear_parts(-2.0, (30.0, 36.0, 62.0))),
        (20.0, _car_rear_parts(2.5, (72.0, 72.0, 76.0))),
        (8.0, _car_rear_parts(2.4, (58.0, 22.0, 24.0))),
        (
            5.2,
            [
                ("rect", (1.7, 2.3, 0.0, 0.95), (30.0, 48.0, 36.0)),
                ("rect", (1.68, 2.32, 0.95, 1.05), (24.0, 24.0, 24.0)),
            ],
        ),
        (
            4.6,
            [
                ("rect", (-1.85, -1.65, 0.0, 0.9), (40.0, 40.0, 44.0)),
                ("rect", (-1.85, -1.65, 0.7, 0.78), (150.0, 150.0, 140.0)),
                ("disc", (-1.75, 0.9, 0.1), (40.0, 40.0, 44.0)),
            ],
        ),
    ]
    objects += [(spec.z_m, _fixture_parts(spec)) for spec in _LAMP_SPECS]
    for z_m, parts in sorted(objects, key=lambda item: -item[0]):
        layers.append(_flat_object_layer(cam, z_m, parts, tiles))
    # cores last so that they win over their own fixture at the same depth
    for spec, centre in zip(_LAMP_SPECS, lamp_centres_px, strict=True):
        layers.append(_core_layer(cam, centre, _core_radius_px(cam.disparity(spec.z_m)), spec.z_m))
    return layers


def _z_composite(
    rgb: np.ndarray,
    depth: np.ndarray,
    blown: np.ndarray,
    window: tuple[slice, slice],
    layer: _Layer,
    layer_rgb: np.ndarray,
    layer_coverage: np.ndarray,
    layer_disparity: np.ndarray,
) -> None:
    """Write a layer's pixels into a view's window where it exists and is not behind (in place)."""
    wins = (layer_coverage > 0.5) & (layer_disparity >= depth[window])
    np.copyto(depth[window], layer_disparity, where=wins)
    np.copyto(rgb[window], layer_rgb, where=wins[..., None])
    np.copyto(blown[window], layer.blown_out, where=wins)


def _empty_view(cam: _Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, z-buffer (disparity, -inf = empty) and blown-out mask of a view with no layers."""
    rgb = np.zeros((cam.height, cam.width, 3), np.float32)
    depth = np.full((cam.height, cam.width), -np.inf, np.float32)
    return rgb, depth, np.zeros((cam.height, cam.width), bool)


def _render_base(layers: list[_Layer], cam: _Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Composite layers in the base view: RGB, truth disparity (NaN where empty), blown mask."""
    rgb, depth, blown = _empty_view(cam)
    for layer in layers:
        h, w = layer.coverage.shape
        x1 = min(layer.x0 + w, cam.width)
        if x1 <= layer.x0:
            continue
        a, b, c = layer.plane
        ys = np.arange(layer.y0, layer.y0 + h, dtype=np.float32)[:, None]
        xs = np.arange(layer.x0, x1, dtype=np.float32)[None, :]
        disparity = (a + b * xs + c * ys).astype(np.float32)
        window = (slice(layer.y0, layer.y0 + h), slice(layer.x0, x1))
        visible = slice(0, x1 - layer.x0)
        _z_composite(
            rgb,
            depth,
            blown,
            window,
            layer,
            layer.rgb[:, visible],
            layer.coverage[:, visible],
            disparity,
        )
    depth[np.isinf(depth)] = np.nan
    return rgb, depth, blown


def _render_ideal_match(layers: list[_Layer], cam: _Camera) -> tuple[np.ndarray, np.ndarray]:
    """Composite layers in the rectified match view by inverse mapping: RGB and blown mask.

    Match pixel (xm, y) shows the layer point at base column xb with xb - d(xb, y) = xm, which
    for d = a + b*xb + c*y gives xb = (xm + a + c*y) / (1 - b).
    """
    rgb, depth, blown = _empty_view(cam)
    for layer in layers:
        h, w = layer.coverage.shape
        a, b, c = layer.plane
        corner_x = np.array([layer.x0, layer.x0 + w - 1], np.float64)[:, None]
        corner_y = np.array([layer.y0, layer.y0 + h - 1], np.float64)[None, :]
        corner_xm = corner_x * (1.0 - b) - a - c * corner_y  # the plane is linear: corners bound
        xm0 = max(int(np.floor(corner_xm.min())), 0)
        xm1 = min(int(np.ceil(corner_xm.max())) + 1, cam.width)
        if xm1 <= xm0:
            continue
        ys = np.arange(layer.y0, layer.y0 + h, dtype=np.float32)[:, None]
        xm = np.arange(xm0, xm1, dtype=np.float32)[None, :]
        xb = (xm + a + c * ys) / (1.0 - b)
        map_x = (xb - layer.x0).astype(np.float32)
        map_y = np.broadcast_to(ys - layer.y0, xb.shape).astype(np.float32)
        sampled_rgb = cv2.remap(
            layer.rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        sampled_coverage = cv2.remap(
            layer.coverage, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        disparity = (a + b * xb + c * ys).astype(np.float32)
        window = (slice(layer.y0, layer.y0 + h), slice(xm0, xm1))
        _z_composite(rgb, depth, blown, window, layer, sampled_rgb, sampled_coverage, disparity)
    return rgb, blown


def blend_glow(
    rgb: np.ndarray,
    centre_px: tuple[float, float],
    radius_px: float,
    colour: tuple,
    scale_radii: float = _GLOW_SCALE_RADII,
) -> None:
    """Blend a lamp's bloom into rgb in place.

    Opacity is 1 on the core and 1 / (1 + ((r - R) / g R)**2) outside (with the bloom width g
    ``scale_radii``, 1.5: 0.9 at 1.5 R, 0.36 at 3 R), windowed smoothly to 0 at 10 R; blending
    (not adding) keeps the lamp's hue where the bloom dominates.
    """
    reach = int(np.ceil(GLOW_EXTENT_RADII * radius_px))
    cx, cy = int(round(centre_px[0])), int(round(centre_px[1]))
    y0, y1 = max(cy - reach, 0), min(cy + reach + 1, rgb.shape[0])
    x0, x1 = max(cx - reach, 0), min(cx + reach + 1, rgb.shape[1])
    ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    xs = np.arange(x0, x1, dtype=np.float32)[None, :]
    dist_px = np.hypot(xs - centre_px[0], ys - centre_px[1])
    outside = np.maximum(dist_px - radius_px, 0.0) / (scale_radii * radius_px)
    window = np.clip(1.0 - (dist_px / (GLOW_EXTENT_RADII * radius_px)) ** 4, 0.0, 1.0) ** 2
    alpha = (window / (1.0 + outside**2))[..., None]
    glow_rgb = _GLOW_PEAK * np.array(colour, np.float32) / max(colour)
    patch = rgb[y0:y1, x0:x1]
    patch[:] = patch * (1.0 - alpha) + alpha * glow_rgb


def hand_held_homography(
    width: int, height: int, roll_deg: float, shift_y_px: float, zoom: float
) -> np.ndarray:
    """Ideal match -> the match of a second, hand-held shot: roll (clockwise on screen for a
    positive angle) and isotropic zoom about the image centre, then a vertical shift."""
    centre_x, centre_y = (width - 1) / 2.0, (height - 1) / 2.0
    cos_t, sin_t = np.cos(np.deg2rad(roll_deg)), np.sin(np.deg2rad(roll_deg))
    to_centre = np.array([[1.0, 0.0, -centre_x], [0.0, 1.0, -centre_y], [0.0, 0.0, 1.0]])
    roll_zoom = np.array(
        [[zoom * cos_t, -zoom * sin_t, 0.0], [zoom * sin_t, zoom * cos_t, 0.0], [0.0, 0.0, 1.0]]
    )
    back = np.array([[1.0, 0.0, centre_x], [0.0, 1.0, centre_y + shift_y_px], [0.0, 0.0, 1.0]])
    return back @ roll_zoom @ to_centre


def _sensor_readout(
    rgb: np.ndarray,
    blown: np.ndarray,
    hot_pixels: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
) -> np.ndarray:
    """Shot and read noise, clipping below white, then the blown-out regions and hot pixels.

    The noise is triangular with unit variance (difference of two uniforms): close enough to
    Gaussian for a mild sensor noise and several times cheaper to draw.
    """
    image = rng.random(rgb.shape, dtype=np.float32)
    image -= rng.random(rgb.shape, dtype=np.float32)
    image *= np.sqrt(6.0 * (2.0**2 + 0.03 * rgb))
    image += rgb
    np.clip(image, 0.0, _CAP, out=image)
    image[blown] = 255.0
    image[hot_pixels] = 255.0
    return np.rint(image).astype(np.uint8)


def _check_lamp_layout(centres: list, radii: list, width: int, height: int) -> None:
    """Raise if a lamp is within 4 radii of the border or of another lamp's glow."""
    for i, ((x, y), radius) in enumerate(zip(centres, radii, strict=True)):
        if min(x, y, width - 1 - x, height - 1 - y) < 4.0 * radius:
            raise ValueError(
                f"lamps do not fit a {width}x{height} image: lamp {i} is near the border"
            )
        for j, ((x_other, y_other), radius_other) in enumerate(zip(centres, radii, strict=True)):
            gap = np.hypot(x - x_other, y - y_other) - _GLOW_TRUTH_RADII * radius_other
            if i != j and gap < 4.0 * radius:
                raise ValueError(
                    f"lamps do not fit a {width}x{height} image: lamps {i} and {j} too close"
                )


def night_scene(
    width: int = 1200,
    height: int = 800,
    seed: int = 0,
    roll_deg: float = 0.6,
    shift_y_px: float = 4.0,
    zoom: float = 1.005,
) -> Scene:
    """Render a deterministic night-street stereo pair with truth disparity and lamps.

    The layout is designed for 3:2 images around 1200 x 800; sizes whose lamp layout breaks
    (lamps near the border or each other) raise ValueError.
    """
    rng = np.random.default_rng(seed)
    cam = _make_camera(width, height)
    lamp_disparities = [cam.disparity(spec.z_m) for spec in _LAMP_SPECS]
    lamp_radii = [_core_radius_px(d) for d in lamp_disparities]
    lamp_centres = [cam.project(spec.x_m, spec.height_m, spec.z_m) for spec in _LAMP_SPECS]
    _check_lamp_layout(lamp_centres, lamp_radii, width, height)

    tiles = _Tiles(_fractal_tile(rng, _TILE_PX, 1.6), _fractal_tile(rng, _TILE_PX, 0.4))
    layers = _scene_layers(cam, rng, tiles, lamp_centres)
    base_rgb, disparity, base_blown = _render_base(layers, cam)
    ideal_rgb, ideal_blown = _render_ideal_match(layers, cam)

    # lens softness, then the bloom, which is optical and so sits on top of everything
    base_rgb = cv2.GaussianBlur(base_rgb, (0, 0), 0.7)
    ideal_rgb = cv2.GaussianBlur(ideal_rgb, (0, 0), 0.7)
    for spec, (x, y), d, radius in zip(
        _LAMP_SPECS, lamp_centres, lamp_disparities, lamp_radii, strict=True
    ):
        blend_glow(base_rgb, (x, y), radius, spec.rgb)
        blend_glow(ideal_rgb, (x - d, y), radius, spec.rgb)
        reach = int(np.ceil(_GLOW_TRUTH_RADII * radius))
        x0, y0 = int(round(x)) - reach, int(round(y)) - reach
        ys = np.arange(y0, y0 + 2 * reach + 1)[:, None]
        xs = np.arange(x0, x0 + 2 * reach + 1)[None, :]
        in_glow = (xs - x) ** 2 + (ys - y) ** 2 <= (_GLOW_TRUTH_RADII * radius) ** 2
        disparity[y0 : y0 + 2 * reach + 1, x0 : x0 + 2 * reach + 1][in_glow] = d

    homography = hand_held_homography(width, height, roll_deg, shift_y_px, zoom)
    size = (width, height)
    match_rgb = cv2.warpPerspective(
        ideal_rgb, homography, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
    match_blown = (
        cv2.warpPerspective(
            ideal_blown.astype(np.float32),
            homography,
            size,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT,
        )
        > 0.5
    )

    # hot pixels are sensor defects: the same pixel positions in both views
    hot_pixels = (
        np.array([int(0.06 * height), int(0.04 * height), int(0.93 * height)]),
        np.array([int(0.23 * width), int(0.79 * width), int(0.44 * width)]),
    )
    base = _sensor_readout(base_rgb, base_blown, hot_pixels, rng)
    match = _sensor_readout(match_rgb, match_blown, hot_pixels, rng)

    saturated = np.all(base == 255, axis=2)
    lamps = []
    for spec, (x, y), d, radius in zip(
        _LAMP_SPECS, lamp_centres, lamp_disparities, lamp_radii, strict=True
    ):
        reach = int(np.ceil(radius)) + 2
        x0, y0 = int(round(x)) - reach, int(round(y)) - reach
        rows, cols = np.nonzero(saturated[y0 : y0 + 2 * reach + 1, x0 : x0 + 2 * reach + 1])
        hue = float(rgb_to_hsv(np.array(spec.rgb, np.float64))[0])  # Eq. 7
        lamps.append(
            Lamp(
                x=float(cols.mean() + x0),
                y=float(rows.mean() + y0),
                radius_px=radius,
                rgb=spec.rgb,
                hue_deg=hue,
                color_class=color_class(hue, PAPER_HUE_CLASSES),  # Eq. 10
                disparity=d,
            )
        )
    return Scene(base, match, disparity, tuple(lamps), homography)
