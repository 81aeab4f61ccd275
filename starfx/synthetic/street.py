"""The synthetic street as planar layers in the base frame, far to near: sky, skyline, ground,
facades, the distractors, objects and fixtures, and the lamps' clipped cores."""

from __future__ import annotations

import cv2
import numpy as np

from starfx.synthetic.camera import CAMERA_HEIGHT_M, Camera
from starfx.synthetic.layout import (
    FAR_Z_M,
    LAMP_SPECS,
    LEFT_BUILDINGS,
    LEFT_WALL_X_M,
    RIGHT_BUILDINGS,
    RIGHT_WALL_X_M,
    ROAD_X_M,
    SKY_Z_M,
    Building,
    car_rear_parts,
    fixture_parts,
)
from starfx.synthetic.patterns import Tiles, band, periodic_box, sample_tile
from starfx.synthetic.views import Layer


def core_radius_px(disparity: float) -> float:
    """Nearer lamps look bigger: radius proportional to disparity, clamped to 3..9 px."""
    return float(np.clip(0.2 * disparity, 3.0, 9.0))


def _sky_layer(cam: Camera, tiles: Tiles, rng: np.random.Generator) -> Layer:
    """Dark gradient with city glow toward the horizon, soft clouds and faint stars."""
    height, width = cam.height, cam.canvas_width
    ys = np.arange(height, dtype=np.float32)[:, None]
    xs = np.arange(width, dtype=np.float32)[None, :]
    toward_horizon = np.clip(ys / cam.cy, 0.0, 1.3) ** 1.6
    zenith = np.array([7.0, 9.0, 20.0], np.float32)
    horizon = np.array([44.0, 38.0, 46.0], np.float32)
    rgb = zenith + (horizon - zenith) * toward_horizon[..., None]
    clouds = sample_tile(tiles.coarse, xs / 3.0, ys / 3.0)
    grain = sample_tile(tiles.fine, xs, ys)
    rgb = rgb * (1.0 + 0.22 * clouds[..., None]) + 1.5 * grain[..., None]
    stars = np.zeros((height, width), np.float32)
    star_count = int(160 * (cam.width / 1200) ** 2)
    star_y = rng.integers(0, int(0.8 * cam.cy), star_count)
    star_x = rng.integers(0, width, star_count)
    stars[star_y, star_x] = rng.uniform(40.0, 130.0, star_count)
    rgb += cv2.GaussianBlur(stars, (0, 0), 0.6)[..., None]
    coverage = np.ones((height, width), np.float32)
    return Layer(0, 0, rgb.astype(np.float32), coverage, (cam.disparity(SKY_Z_M), 0.0, 0.0))


def _skyline_layer(cam: Camera, rng: np.random.Generator) -> Layer:
    """Fronto-parallel row of far buildings with small lit windows, closing the street."""
    scale = cam.width / 1200
    bottom = int(np.ceil(cam.cy + cam.focal_px * CAMERA_HEIGHT_M / FAR_Z_M)) + 2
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
    return Layer(0, 0, rgb, coverage, (cam.disparity(FAR_Z_M), 0.0, 0.0))


def _ground_layer(cam: Camera, tiles: Tiles, pool_centres_m: list[tuple[float, float]]) -> Layer:
    """Road with markings and a zebra crossing, curbs, paved sidewalks and warm light pools."""
    start_disparity = 0.9 * cam.disparity(FAR_Z_M)
    slope = cam.baseline_m / CAMERA_HEIGHT_M  # ground disparity per row below the horizon
    y0 = int(np.ceil(cam.cy + start_disparity / slope))
    ys = np.arange(y0, cam.height, dtype=np.float32)[:, None]
    xs = np.arange(cam.canvas_width, dtype=np.float32)[None, :]
    z_m = cam.focal_px * CAMERA_HEIGHT_M / (ys - cam.cy)
    x_m = (xs - cam.cx) * z_m / cam.focal_px
    px_per_m_x = cam.focal_px / z_m
    px_per_m_z = cam.focal_px * CAMERA_HEIGHT_M / z_m**2

    stains = sample_tile(tiles.coarse, x_m * 2.0, z_m * 2.0)
    grain = sample_tile(tiles.fine, x_m * 30.0, z_m * 30.0)
    texture = 1.0 + 0.15 * stains + 0.12 * grain
    asphalt = np.array([33.0, 33.0, 36.0], np.float32) * texture[..., None]
    joints = np.maximum(
        periodic_box(x_m, 0.6, 0.0, 0.03, px_per_m_x),
        periodic_box(z_m, 0.6, 0.0, 0.03, px_per_m_z),
    )
    paving = np.array([50.0, 48.0, 46.0], np.float32) * (texture * (1.0 - 0.35 * joints))[..., None]
    road = band(x_m, ROAD_X_M[0], ROAD_X_M[1], px_per_m_x)[..., None]
    rgb = paving * (1.0 - road) + asphalt * road

    curb = band(x_m, ROAD_X_M[0] - 0.2, ROAD_X_M[0], px_per_m_x) + band(
        x_m, ROAD_X_M[1], ROAD_X_M[1] + 0.2, px_per_m_x
    )
    rgb += curb[..., None] * (np.array([74.0, 73.0, 70.0], np.float32) - rgb)
    centre_line = band(x_m, 0.14, 0.26, px_per_m_x) * periodic_box(z_m, 6.0, 0.0, 3.0, px_per_m_z)
    edge_lines = band(x_m, -2.65, -2.55, px_per_m_x) + band(x_m, 2.95, 3.05, px_per_m_x)
    zebra = (
        band(z_m, 28.0, 32.0, px_per_m_z)
        * periodic_box(x_m, 1.0, 0.25, 0.5, px_per_m_x)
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
    return Layer(0, y0, rgb.astype(np.float32), coverage, plane)


def _wall_plane(cam: Camera, wall_x_m: float) -> tuple[float, float, float]:
    """Disparity plane of a vertical wall parallel to the optical axis at lateral wall_x_m."""
    slope = cam.baseline_m / wall_x_m
    return (-slope * cam.cx, slope, 0.0)


def _wall_coordinates(
    cam: Camera, wall_x_m: float, z_range_m: tuple[float, float]
) -> tuple[int, np.ndarray, np.ndarray]:
    """First column, per-column depth (1, n) and per-pixel height (H, n) of a wall's pixels."""
    x_ends = [cam.cx + cam.focal_px * wall_x_m / z for z in z_range_m]
    x0 = int(np.clip(np.floor(min(x_ends)), 0, cam.canvas_width))
    x1 = int(np.clip(np.ceil(max(x_ends)) + 1, 0, cam.canvas_width))
    xs = np.arange(x0, x1, dtype=np.float32)[None, :]
    z_m = cam.focal_px * wall_x_m / (xs - cam.cx)
    ys = np.arange(cam.height, dtype=np.float32)[:, None]
    height_m = CAMERA_HEIGHT_M - (ys - cam.cy) * z_m / cam.focal_px
    return x0, z_m, height_m


def _facade_layer(
    cam: Camera,
    wall_x_m: float,
    buildings: tuple[Building, ...],
    tiles: Tiles,
    rng: np.random.Generator,
) -> Layer:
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

    stains = sample_tile(tiles.coarse, z_m * 4.0, t_m * 4.0)
    grain = sample_tile(tiles.fine, z_m * 40.0, t_m * 40.0)
    course = np.floor(t_m / 0.3)
    mortar = np.maximum(
        periodic_box(t_m, 0.3, 0.0, 0.03, px_per_m_t),
        periodic_box(s_m + 0.3 * np.mod(course, 2.0), 0.6, 0.0, 0.03, px_per_m_s),
    )
    ledges = periodic_box(t_m - 3.6, 3.2, 0.0, 0.15, px_per_m_t) * (t_m > 3.5)
    street_light = 0.6 + 0.5 * np.exp(-t_m / 5.0)
    wall_shade = (1.0 + 0.18 * stains + 0.1 * grain - 0.35 * mortar * has_blocks[building]) * (
        street_light + 0.25 * ledges
    )
    wall = wall_rgbs[building] * wall_shade[..., None]

    # upper floors: a window grid whose lit state and tone are random per window
    floor_t_m = t_m - 4.0
    upper = (floor_t_m >= 0.0) & (t_m <= roofs[building] - 1.2)
    window = (
        periodic_box(floor_t_m, 3.2, 0.9, 1.6, px_per_m_t)
        * periodic_box(s_m, 2.6, 0.7, 1.2, px_per_m_s)
        * upper
    )
    frame = (
        periodic_box(floor_t_m, 3.2, 0.8, 1.8, px_per_m_t)
        * periodic_box(s_m, 2.6, 0.6, 1.4, px_per_m_s)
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
        band(t_m, 0.4, 3.0, px_per_m_t)
        * periodic_box(s_m, 4.5, 0.8, 3.0, px_per_m_s)
        * (s_m < ends[building] - starts[building] - 0.8)
    )
    mullions = np.maximum(
        periodic_box(s_m, 1.0, 0.0, 0.06, px_per_m_s), band(t_m, 2.35, 2.45, px_per_m_t)
    )
    shop_shade = (0.55 + 0.4 * tone) * (0.85 + 0.3 * stains) * (1.0 - 0.7 * mullions)
    shop_rgb = np.array([112.0, 96.0, 72.0], np.float32) * shop_shade[..., None]

    rgb = wall * (1.0 - window - frame - shop)[..., None]
    rgb += window[..., None] * glass + frame[..., None] * wall * 1.5 + shop[..., None] * shop_rgb
    return Layer(x0, y0, rgb.astype(np.float32), coverage, _wall_plane(cam, wall_x_m))


def _shop_window_layer(
    cam: Camera, wall_x_m: float, z_range_m: tuple[float, float], t_range_m: tuple[float, float]
) -> Layer:
    """A blown-out shop window on a wall (a distractor too large for a light source)."""
    x0, z_m, t_m = _wall_coordinates(cam, wall_x_m, z_range_m)
    inside = (z_m >= z_range_m[0]) & (z_m <= z_range_m[1]) & (t_m >= t_range_m[0])
    inside &= t_m <= t_range_m[1]
    rows = np.flatnonzero(inside.any(axis=1))
    coverage = inside[rows[0] : rows[-1] + 1].astype(np.float32)
    rgb = np.full(coverage.shape + (3,), 255.0, np.float32)
    return Layer(x0, int(rows[0]), rgb, coverage, _wall_plane(cam, wall_x_m), blown_out=True)


def _flat_object_layer(cam: Camera, z_m: float, parts: list[tuple], tiles: Tiles) -> Layer:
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
    grain = sample_tile(tiles.fine, xs * 0.7 + 97.0 * z_m, ys * 0.7)
    stains = sample_tile(tiles.coarse, xs * 0.2, ys * 0.2 + 31.0 * z_m)
    rgb *= (1.0 + 0.1 * grain + 0.12 * stains)[..., None]
    return Layer(x0, y0, rgb, coverage, (cam.disparity(z_m), 0.0, 0.0))


def _core_layer(cam: Camera, centre_px: tuple[float, float], radius_px: float, z_m: float) -> Layer:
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
    return Layer(x0, y0, rgb, coverage, plane, blown_out=True)


def scene_layers(
    cam: Camera, rng: np.random.Generator, tiles: Tiles, lamp_centres_px: list
) -> list[Layer]:
    """All layers from far to near; on equal disparity the later layer wins."""
    scale = cam.width / 1200
    pools = [(s.x_m, s.z_m) for s in LAMP_SPECS if s.fixture in ("street", "bracket")]
    layers = [
        _sky_layer(cam, tiles, rng),
        _skyline_layer(cam, rng),
        _ground_layer(cam, tiles, pools),
        _facade_layer(cam, LEFT_WALL_X_M, LEFT_BUILDINGS, tiles, rng),
        _facade_layer(cam, RIGHT_WALL_X_M, RIGHT_BUILDINGS, tiles, rng),
        _shop_window_layer(cam, RIGHT_WALL_X_M, (14.0, 17.5), (0.5, 2.9)),
    ]
    # a lit sign strip sticking out of the left facade (a distractor too elongated for a lamp)
    sign_z_m = 11.65
    sign_x = int(round(cam.cx + cam.focal_px * LEFT_WALL_X_M / sign_z_m)) + 2
    sign_y = int(round(cam.project(0.0, 3.8, sign_z_m)[1]))
    sign_w, sign_h = int(round(60 * scale)), max(int(round(6 * scale)), 4)
    layers.append(
        Layer(
            sign_x,
            sign_y,
            np.full((sign_h, sign_w, 3), 255.0, np.float32),
            np.ones((sign_h, sign_w), np.float32),
            (cam.disparity(sign_z_m), 0.0, 0.0),
            blown_out=True,
        )
    )
    objects = [
        (24.0, car_rear_parts(-2.0, (30.0, 36.0, 62.0))),
        (20.0, car_rear_parts(2.5, (72.0, 72.0, 76.0))),
        (8.0, car_rear_parts(2.4, (58.0, 22.0, 24.0))),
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
    objects += [(spec.z_m, fixture_parts(spec)) for spec in LAMP_SPECS]
    for z_m, parts in sorted(objects, key=lambda item: -item[0]):
        layers.append(_flat_object_layer(cam, z_m, parts, tiles))
    # cores last so that they win over their own fixture at the same depth
    for spec, centre in zip(LAMP_SPECS, lamp_centres_px, strict=True):
        layers.append(_core_layer(cam, centre, core_radius_px(cam.disparity(spec.z_m)), spec.z_m))
    return layers
