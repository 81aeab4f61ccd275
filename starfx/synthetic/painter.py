"""The painter of labelled objects: lights and the bright things that are not light sources,
painted at known disparities into both views of a stereo scene, with their labels.

Every painted object sits at one disparity ``d``: a base point (x, y) appears in the ideal
(rectified) match at (x - d, y) and in the match at ``match_homography`` applied to that, exactly
as the scenes place their lamps; shapes (``starfx.synthetic.shapes``) are drawn in the match by
mapping each match pixel back to the base frame, so they stay sharp and consistent with the
hand-held pose.

What is painted, besides the scene's own lamps and distractors (which are labelled too):

- lights (with a coloured glow from ``synthetic.blend_glow`` that widens with the brightness):
  headlight pairs on dark car fronts, and oval (motion-blurred) lamps whose core is a tilted
  ellipse with axis ratio 1.6-2.2 and whose glow is the lamp's glow smeared along the same axis;
- glint: a clipped speck 6-18 px across, round or irregular, with no glow, some on car bodies;
- reflection: a vertical clipped streak (height 2-4 x width) on the wet road right below each
  headlight, at the headlight's disparity (a mirror image in a horizontal plane keeps the depth of
  its source), and streaks on car windows or bodies;
- plate: a clipped 4:1 rectangle between the two headlights of a car front;
- sign: a retroreflective sign, a clipped rectangle or diamond 15-30 px on a post;
- reflector: a clipped dot 5-8 px with a one-pixel coloured rim and no glow;
- window: a lit, clipped 30 x 45 px rectangle with a faint spill around it.

Distractors stand at least ``_CLEARANCE_RADII`` core radii clear of every light in both views
(except the reflections below their headlights and the plates between them) and inside the frame.
Truth: a label is the centroid of its object's clipped pixels in the base view, and its radius is
``max(10, core radius + 4)``, the core radius being the farthest clipped pixel from the centroid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from starfx.evaluation.labels import Label, LabelledPair, PairLabels
from starfx.synthetic import GLOW_EXTENT_RADII, Scene, scenes
from starfx.synthetic.shapes import Shape, box, coverage, disc, ellipse, union

_CAP = 254.0  # what is not a clipped core stays below white, as in the scenes
_CLEARANCE_RADII = 6.0  # free-standing distractors keep this many lamp core radii clear
_MARGIN_PX = 4  # distance of every object from the frame border, in both views
HEADLIGHT = (0.75, 0.87, 1.0)  # bluish-white LED / xenon
WINDOW_WARM = (1.0, 0.8, 0.5)
AMBER = (255.0, 150.0, 30.0)


@dataclass
class _View:
    rgb: np.ndarray  # float32 (H, W, 3)
    original: np.ndarray  # the scene's uint8 view
    core: np.ndarray  # bool (H, W): painted clipped pixels
    is_match: bool


@dataclass(frozen=True)
class _Placed:
    x: float  # base centre
    y: float
    radius: float  # core radius (lights) or reach (distractors), px
    disparity: float


class Painter:
    """Paints objects at a disparity into both views of a scene and keeps their labels."""

    def __init__(self, scene: Scene, lamp_kinds: list[str], seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.truth = scene.disparity.copy()  # updated where a surface is painted
        self.homography = scene.match_homography
        self.inverse = np.linalg.inv(scene.match_homography)
        self.height, self.width = scene.base.shape[:2]
        self.views = [
            _View(image.astype(np.float32), image, np.zeros(image.shape[:2], bool), is_match)
            for image, is_match in ((scene.base, False), (scene.match, True))
        ]
        # (shape, disparity, kind, is_light): clipped cores, painted last so no glow covers one
        self._pending_cores: list[tuple[Shape, float, str, bool]] = []
        self.lights: list[Label] = []
        self.non_sources: list[Label] = []
        self.placed_lights: list[_Placed] = []
        self.placed: list[_Placed] = []
        for lamp, kind in zip(scene.lamps, lamp_kinds, strict=True):
            self.lights.append(Label(lamp.x, lamp.y, kind, max(10.0, lamp.radius_px + 4.0)))
            self.placed_lights.append(_Placed(lamp.x, lamp.y, lamp.radius_px, lamp.disparity))
        self._label_scene_distractors(scene)

    # --- geometry -------------------------------------------------------------------------

    def to_match(self, x: float, y: float, disparity: float) -> tuple[float, float]:
        p = self.homography @ np.array([x - disparity, y, 1.0])
        return float(p[0] / p[2]), float(p[1] / p[2])

    def disparity(self, shape: Shape, nearest: bool = False) -> float:
        """The truth disparity under a shape where known: its median, or its maximum for an
        object that stands on (in front of) what lies behind it."""
        rows, cols = self._window(shape.x, shape.y, shape.reach, self.height, self.width)
        u, v = np.meshgrid(
            np.arange(cols.start, cols.stop, dtype=np.float32),
            np.arange(rows.start, rows.stop, dtype=np.float32),
        )
        values = self.truth[rows, cols][shape.sdf(u, v) <= 0.0]
        known = values[np.isfinite(values)]
        if known.size < max(1, 0.6 * values.size):  # occlusions in the truth: 40 % at most
            raise ValueError(f"no truth disparity under the object at ({shape.x}, {shape.y})")
        return float(known.max() if nearest else np.median(known))

    @staticmethod
    def _window(x: float, y: float, reach: float, height: int, width: int) -> tuple[slice, slice]:
        r = int(np.ceil(reach)) + 2
        cx, cy = int(round(x)), int(round(y))
        return (
            slice(max(cy - r, 0), min(cy + r + 1, height)),
            slice(max(cx - r, 0), min(cx + r + 1, width)),
        )

    def _grids(self, shape: Shape, disparity: float, extra: float = 0.0):
        """Per view: (view, window slices, base-frame coordinates u, v of the window's pixels)."""
        for view in self.views:
            if view.is_match:
                cx, cy = self.to_match(shape.x, shape.y, disparity)
            else:
                cx, cy = shape.x, shape.y
            rows, cols = self._window(cx, cy, shape.reach + extra, self.height, self.width)
            xs, ys = np.meshgrid(
                np.arange(cols.start, cols.stop, dtype=np.float64),
                np.arange(rows.start, rows.stop, dtype=np.float64),
            )
            if view.is_match:
                w = self.inverse[2, 0] * xs + self.inverse[2, 1] * ys + self.inverse[2, 2]
                u = (self.inverse[0, 0] * xs + self.inverse[0, 1] * ys + self.inverse[0, 2]) / w
                v = (self.inverse[1, 0] * xs + self.inverse[1, 1] * ys + self.inverse[1, 2]) / w
                xs, ys = u + disparity, v
            yield view, (rows, cols), xs, ys

    def _check_inside(self, shape: Shape, disparity: float) -> None:
        for x, y in ((shape.x, shape.y), self.to_match(shape.x, shape.y, disparity)):
            rx, ry = shape.half_width + _MARGIN_PX, shape.half_height + _MARGIN_PX
            if not (rx <= x < self.width - rx and ry <= y < self.height - ry):
                raise ValueError(f"object at ({shape.x:.0f}, {shape.y:.0f}) leaves the frame")

    def _check_clear(self, shape: Shape, disparity: float) -> None:
        """A free-standing distractor keeps clear of the lights and the other objects."""
        for light in self.placed_lights:
            for view_xy, light_xy in (
                ((shape.x, shape.y), (light.x, light.y)),
                (
                    self.to_match(shape.x, shape.y, disparity),
                    self.to_match(light.x, light.y, light.disparity),
                ),
            ):
                gap = np.hypot(view_xy[0] - light_xy[0], view_xy[1] - light_xy[1]) - shape.reach
                if gap < _CLEARANCE_RADII * light.radius:
                    raise ValueError(
                        f"object at ({shape.x:.0f}, {shape.y:.0f}) is too near the light at "
                        f"({light.x:.0f}, {light.y:.0f})"
                    )
        for other in self.placed:
            if np.hypot(shape.x - other.x, shape.y - other.y) < shape.reach + other.radius + 4:
                raise ValueError(f"object at ({shape.x:.0f}, {shape.y:.0f}) overlaps another")

    # --- painting -------------------------------------------------------------------------

    def surface(self, shape: Shape, rgb: tuple[float, float, float], disparity: float) -> None:
        """An unlit surface (car body, post, rim) of one colour with a little texture."""
        for view, (rows, cols), u, v in self._grids(shape, disparity):
            alpha = coverage(shape.sdf(u, v))[..., None].astype(np.float32)
            shade = 1.0 + 0.06 * np.sin(0.21 * u + 0.13 * v)[..., None]
            patch = view.rgb[rows, cols]
            patch[:] = patch * (1.0 - alpha) + alpha * np.array(rgb, np.float32) * shade
            if not view.is_match:
                self.truth[rows, cols][alpha[..., 0] > 0.5] = disparity

    def glow(
        self, x: float, y: float, radius: float, colour: tuple, scale: float, disparity: float
    ) -> None:
        """A lamp's bloom (``synthetic.blend_glow``) around (x, y) in both views."""
        light = scenes._Light(x, y, radius, colour, disparity, scale)
        reach = GLOW_EXTENT_RADII * radius
        for view in self.views:
            cx, cy = self.to_match(x, y, disparity) if view.is_match else (x, y)
            rows, cols = self._window(cx, cy, reach, self.height, self.width)
            light.blend(view.rgb[rows, cols], cx - cols.start, cy - rows.start)

    def spill(
        self, shape: Shape, disparity: float, rgb: tuple, strength: float, sigma: float
    ) -> None:
        """A faint halo of light around a bright surface: its blurred outline, ``strength``
        opaque at the edge."""
        extra = 4.0 * sigma
        for view, (rows, cols), u, v in self._grids(shape, disparity, extra):
            cover = coverage(shape.sdf(u, v)).astype(np.float32)
            alpha = strength * cv2.GaussianBlur(cover, (0, 0), sigma)[..., None]
            patch = view.rgb[rows, cols]
            patch[:] = patch * (1.0 - alpha) + alpha * np.array(rgb, np.float32)

    def core(self, shape: Shape, disparity: float) -> tuple[float, float, float]:
        """A clipped (255, 255, 255) core, with anti-aliased edges below the clip level.
        Returns its centroid in the base view and its label radius."""
        centroid = None
        for view, (rows, cols), u, v in self._grids(shape, disparity):
            cover = coverage(shape.sdf(u, v)).astype(np.float32)
            patch = view.rgb[rows, cols]
            patch[:] = patch * (1.0 - cover[..., None]) + 255.0 * cover[..., None]
            full = cover >= 1.0
            view.core[rows, cols] |= full
            if not view.is_match:
                r, c = np.nonzero(full)
                if r.size == 0:
                    raise ValueError(f"object at ({shape.x}, {shape.y}) has no clipped core")
                y0, x0 = float(r.mean() + rows.start), float(c.mean() + cols.start)
                core_radius = float(np.hypot(c + cols.start - x0, r + rows.start - y0).max())
                centroid = (x0, y0, max(10.0, core_radius + 0.5 + 4.0))
        assert centroid is not None
        return centroid

    # --- objects ----------------------------------------------------------------------------

    def light(
        self,
        kind: str,
        x: float,
        y: float,
        radius: float,
        colour: tuple,
        brightness: float,
        disparity: float | None = None,
        axis_ratio: float = 1.0,
        angle_deg: float = 0.0,
    ) -> None:
        """A light: glow then clipped core, round or an ellipse (a motion-blurred lamp: its
        glow is smeared along the blur too). ``radius`` is the core's minor semi-axis;
        ``brightness`` 0..1 widens the glow. Without a disparity it takes the nearest surface's
        within 2 core radii."""
        shape = ellipse(x, y, radius * axis_ratio, radius, angle_deg)
        if disparity is None:
            disparity = self.disparity(disc(x, y, 2.0 * radius * axis_ratio), nearest=True)
        self._check_inside(shape, disparity)
        scale = 0.7 + 0.9 * brightness
        offsets = np.linspace(-1.0, 1.0, 5) * radius * (axis_ratio - 1.0) if axis_ratio > 1 else [0]
        cos_t, sin_t = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))
        for t in offsets:
            self.glow(x + t * cos_t, y + t * sin_t, radius, colour, scale, disparity)
        self._pending_cores.append((shape, disparity, kind, True))
        self.placed_lights.append(_Placed(x, y, radius * axis_ratio, disparity))

    def distractor(
        self, kind: str, shape: Shape, disparity: float, free_standing: bool = True
    ) -> None:
        self._check_inside(shape, disparity)
        if free_standing:
            self._check_clear(shape, disparity)
        self._pending_cores.append((shape, disparity, kind, False))
        self.placed.append(_Placed(shape.x, shape.y, shape.reach, disparity))

    def car_front(
        self,
        x: float,
        y: float,
        width: float,
        headlight_radius: float,
        body_rgb: tuple[float, float, float],
        brightness: float,
        reflection_drop: float | None,
        colour: tuple = HEADLIGHT,
    ) -> float:
        """An oncoming car's front: a dark body with its windscreen, two headlights (lights)
        with the plate between them, and their wet-road reflections ``reflection_drop`` px
        below them. Returns the car's disparity."""
        height = 0.36 * width
        body = box(x, y, width, height)
        disparity = self.disparity(body, nearest=True)
        self._check_inside(body, disparity)
        screen = box(x, y - 0.62 * height, 0.78 * width, 0.42 * height)
        self.surface(box(x, y - 0.58 * height, 0.86 * width, 0.5 * height), body_rgb, disparity)
        self.surface(screen, (12.0, 14.0, 20.0), disparity)
        self.surface(body, body_rgb, disparity)
        self.surface(box(x, y + 0.38 * height, width * 1.02, 0.24 * height), (14.0,) * 3, disparity)
        spacing = 0.36 * width
        for side in (-1.0, 1.0):
            hx = x + side * spacing
            self.light(
                "headlight", hx, y - 0.05 * height, headlight_radius, colour, brightness, disparity
            )
            if reflection_drop is not None:
                self.reflection_below(
                    hx, y - 0.05 * height + reflection_drop, headlight_radius, colour, disparity
                )
        plate = box(x, y + 0.12 * height, 0.26 * width, 0.065 * width)
        self.distractor("plate", plate, disparity, free_standing=False)
        return disparity

    def reflection_below(
        self, x: float, y: float, radius: float, colour: tuple, disparity: float
    ) -> None:
        """A light's reflection in the wet road below it, at the light's disparity: a clipped
        vertical streak 3 x as tall as wide, trailing off in a faint smear of the light's
        colour, with almost no glow."""
        width = 1.6 * radius
        glow_rgb = tuple(255.0 * c / max(colour) for c in colour)
        smear = ellipse(x, y + 0.6 * width, 3.6 * width, 0.7 * width, 90.0)
        self.spill(smear, disparity, glow_rgb, 0.3, 2.0)
        streak = ellipse(x, y, 1.5 * width, width / 2, 90.0)
        self.spill(streak, disparity, glow_rgb, 0.25, 1.2)
        self.distractor("reflection", streak, disparity, free_standing=False)

    def glint(self, x: float, y: float, size: float, irregular: bool) -> None:
        """A specular speck about ``size`` px across, on whatever surface is there."""
        if irregular:
            r = size / 3.2
            angle = self.rng.uniform(0.0, np.pi)
            dx, dy = np.cos(angle) * r * 0.9, np.sin(angle) * r * 0.9
            shape = union(
                disc(x - dx, y - dy, r * 1.1),
                disc(x + dx, y + dy, r * 0.9),
                disc(x + dy * 0.6, y - dx * 0.6, r * 0.8),
            )
        else:
            shape = disc(x, y, size / 2.0)
        self.distractor("glint", shape, self.disparity(shape))

    def sign(self, x: float, y: float, size: float, diamond: bool, post_rgb: tuple) -> None:
        """A retroreflective sign on a post, with two reflector dots on the post."""
        shape = box(x, y, size, size, 45.0) if diamond else box(x, y, size * 1.3, size)
        disparity = self.disparity(shape)
        post_top = y + (0.72 if diamond else 0.5) * size
        post = box(x, post_top + 32.0, 3.0, 64.0)
        self._check_inside(post, disparity)
        self.surface(post, post_rgb, disparity)
        self.spill(shape, disparity, (230.0, 230.0, 210.0), 0.12, 1.0)
        self.distractor("sign", shape, disparity)
        for offset in (30.0, 52.0):
            self.reflector(x, post_top + offset, 3.0, AMBER, disparity)

    def reflector(
        self, x: float, y: float, radius: float, rim: tuple, disparity: float | None = None
    ) -> None:
        dot = disc(x, y, radius)
        disparity = self.disparity(dot) if disparity is None else disparity
        self.surface(disc(x, y, radius + 1.2), rim, disparity)
        self.distractor("reflector", dot, disparity)

    def window(self, x: float, y: float, width: float, height: float) -> None:
        shape = box(x, y, width, height)
        disparity = self.disparity(shape)
        self.surface(box(x, y, width + 6, height + 6), (20.0, 18.0, 16.0), disparity)
        self.spill(shape, disparity, tuple(200.0 * c for c in WINDOW_WARM), 0.22, 2.5)
        self.distractor("window", shape, disparity)

    def streak(self, x: float, y: float, width: float, height: float, colour: tuple) -> None:
        """A lamp's reflection on a window or a car body: a vertical clipped streak."""
        shape = ellipse(x, y, height / 2, width / 2, 90.0)
        disparity = self.disparity(shape)
        self.spill(shape, disparity, tuple(255.0 * c for c in colour), 0.2, 1.0)
        self.distractor("reflection", shape, disparity)

    # --- the end ----------------------------------------------------------------------------

    def finish(self, name: str) -> LabelledPair:
        for shape, disparity, kind, is_light in self._pending_cores:
            x, y, radius = self.core(shape, disparity)
            (self.lights if is_light else self.non_sources).append(Label(x, y, kind, radius))
        out = []
        for view in self.views:
            # sensor noise where the painting replaced the scene's (noisy) pixels
            image = view.rgb
            delta = np.abs(image - view.original).max(axis=2)
            changed = delta > 0.5
            weight = np.clip(delta[changed] / 16.0, 0.0, 1.0)[:, None]
            noise = self.rng.standard_normal((weight.shape[0], 3)).astype(np.float32)
            image[changed] += weight * noise * np.sqrt(4.0 + 0.03 * image[changed])
            np.clip(image, 0.0, _CAP, out=image)
            image[view.core | np.all(view.original == 255, axis=2)] = 255.0
            out.append(np.rint(image).astype(np.uint8))
        labels = PairLabels(tuple(self.lights), tuple(self.non_sources))
        return LabelledPair(name, out[0], out[1], labels)

    def _label_scene_distractors(self, scene: Scene) -> None:
        """The scene's own clipped regions that are not lamps: hot pixels, glints, a lit sign
        strip and a blown-out shop window."""
        clipped = np.all(scene.base == 255, axis=2).astype(np.uint8)
        count, components, stats, centroids = cv2.connectedComponentsWithStats(clipped, 8)
        lamp_ids = {int(components[int(round(lamp.y)), int(round(lamp.x))]) for lamp in scene.lamps}
        for index in range(1, count):
            if index in lamp_ids:
                continue
            left, top, width, height, area = (int(v) for v in stats[index])
            if area <= 2:
                kind = "other"  # a hot pixel
            elif max(width, height) >= 4 * min(width, height):
                kind = "sign"
            elif area >= 900:
                kind = "window"
            else:
                kind = "glint"
            rows, cols = np.nonzero(components[top : top + height, left : left + width] == index)
            x, y = centroids[index]
            core_radius = float(np.hypot(cols + left - x, rows + top - y).max()) + 0.5
            self.non_sources.append(Label(float(x), float(y), kind, max(10.0, core_radius + 4.0)))
            self.placed.append(_Placed(float(x), float(y), core_radius, 0.0))
