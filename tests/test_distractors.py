"""The labelled distractor scenes: shapes, labels on clipped cores, every kind of non-source,
lights with glow and distractors without, both views consistent."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from starfx.evaluation.labels import LIGHT_KINDS, NON_SOURCE_KINDS, Label, LabelledPair
from starfx.synthetic.distractors import DISTRACTOR_SCENES

_MADE: dict[str, LabelledPair] = {}  # each scene made once per worker, looked up by its name


@pytest.fixture(params=sorted(DISTRACTOR_SCENES))
def pair(request) -> LabelledPair:
    """The scene of the test's own param, by name: a module-scoped parametrized fixture once
    handed a test of one scene the other scene's pair under pytest-xdist's work stealing."""
    if request.param not in _MADE:
        _MADE[request.param] = DISTRACTOR_SCENES[request.param]()
    return _MADE[request.param]


def _clipped(image: np.ndarray) -> np.ndarray:
    return np.all(image >= 250, axis=2)


_COMPONENTS: dict[int, np.ndarray] = {}


def _core(pair: LabelledPair, label: Label) -> np.ndarray:
    """The 8-connected clipped region of the base view under a label."""
    if id(pair.base) not in _COMPONENTS:
        clipped = _clipped(pair.base).astype(np.uint8)
        _COMPONENTS[id(pair.base)] = cv2.connectedComponents(clipped, connectivity=8)[1]
    components = _COMPONENTS[id(pair.base)]
    index = components[int(round(label.y)), int(round(label.x))]
    assert index > 0, f"{label} is not on a clipped pixel"
    return components == index


def _annulus_level(image: np.ndarray, core: np.ndarray, inner: float, outer: float) -> float:
    """Mean max-channel of the pixels ``inner``..``outer`` px outside a core."""
    rows, cols = np.nonzero(core)
    reach = int(np.ceil(outer)) + 2
    window = (
        slice(max(rows.min() - reach, 0), rows.max() + reach + 1),
        slice(max(cols.min() - reach, 0), cols.max() + reach + 1),
    )
    distance = cv2.distanceTransform((~core[window]).astype(np.uint8), cv2.DIST_L2, 5)
    ring = (distance > inner) & (distance <= outer)
    return float(image[window].max(axis=2)[ring].mean())


def _extent(core: np.ndarray) -> tuple[int, int]:
    rows, cols = np.nonzero(core)
    return int(cols.max() - cols.min() + 1), int(rows.max() - rows.min() + 1)


def _axis_ratio(core: np.ndarray) -> float:
    rows, cols = np.nonzero(core)
    eigen = np.linalg.eigvalsh(np.cov(np.vstack([cols, rows]).astype(float)))
    return float(np.sqrt(eigen[1] / max(eigen[0], 1e-9)))


def _of_kind(pair: LabelledPair, kind: str) -> list[Label]:
    return [label for label in pair.labels.non_sources if label.kind == kind]


def test_scenes_are_uint8_pairs_of_equal_shape(pair):
    assert pair.name in DISTRACTOR_SCENES
    for image in (pair.base, pair.match):
        assert image.dtype == np.uint8
        assert image.ndim == 3 and image.shape[2] == 3
    assert pair.base.shape == pair.match.shape
    assert pair.base.shape[0] <= 800 and pair.base.shape[1] <= 1200


def test_labels_lie_in_the_frame_with_known_kinds(pair):
    height, width = pair.base.shape[:2]
    assert pair.labels.lights and pair.labels.non_sources
    for label in pair.labels.lights + pair.labels.non_sources:
        assert 0 <= label.x < width and 0 <= label.y < height
        assert label.radius_px >= 10.0
    assert all(label.kind in LIGHT_KINDS for label in pair.labels.lights)
    assert all(label.kind in NON_SOURCE_KINDS for label in pair.labels.non_sources)


def test_every_label_sits_on_a_clipped_pixel(pair):
    clipped = _clipped(pair.base)
    for label in pair.labels.lights + pair.labels.non_sources:
        assert clipped[int(round(label.y)), int(round(label.x))], label


def test_label_is_the_centroid_of_its_core(pair):
    for label in pair.labels.lights + pair.labels.non_sources:
        rows, cols = np.nonzero(_core(pair, label))
        assert abs(cols.mean() - label.x) < 0.75 and abs(rows.mean() - label.y) < 0.75, label
        core_radius = np.hypot(cols - label.x, rows - label.y).max()
        assert label.radius_px == pytest.approx(max(10.0, core_radius + 4.0), abs=1.0), label


def test_every_non_source_kind_appears_twice(pair):
    for kind in ("glint", "reflection", "plate", "sign", "reflector", "window"):
        assert len(_of_kind(pair, kind)) >= 2, kind


def test_at_least_two_lamps_are_oval(pair):
    ratios = [_axis_ratio(_core(pair, light)) for light in pair.labels.lights]
    ovals = [r for r in ratios if r >= 1.5]
    assert len(ovals) >= 2
    assert all(r <= 2.4 for r in ovals)


def test_lights_glow_and_glints_do_not(pair):
    lights = [_annulus_level(pair.base, _core(pair, light), 3, 6) for light in pair.labels.lights]
    light_level = float(np.median(lights))
    glints = [_annulus_level(pair.base, _core(pair, g), 3, 6) for g in _of_kind(pair, "glint")]
    assert light_level > 120
    assert max(glints) < 0.5 * light_level, (glints, light_level)


def test_painted_glints_are_specks_with_sharp_edges(pair):
    specks = 0
    for glint in _of_kind(pair, "glint"):
        core = _core(pair, glint)
        if max(_extent(core)) < 6:
            continue  # the scene's own tiny glints
        assert max(_extent(core)) <= 18
        edge = _annulus_level(pair.base, core, 1.5, 3)
        surface = _annulus_level(pair.base, core, 6, 10)
        assert edge < surface + 25, (glint, edge, surface)
        specks += 1
    assert specks >= 2


def test_plates_sit_between_two_headlights(pair):
    for plate in _of_kind(pair, "plate"):
        width, height = _extent(_core(pair, plate))
        assert 3.0 <= width / height <= 5.0
        beside = [
            light
            for light in pair.labels.lights
            if light.kind == "headlight" and abs(light.y - plate.y) < 2 * width
        ]
        assert any(light.x < plate.x - width / 2 for light in beside)
        assert any(light.x > plate.x + width / 2 for light in beside)


def test_reflections_are_vertical_streaks_some_right_below_a_light(pair):
    below = 0
    for reflection in _of_kind(pair, "reflection"):
        width, height = _extent(_core(pair, reflection))
        assert 2.0 <= height / width <= 4.5, (reflection, width, height)
        above = [
            light
            for light in pair.labels.lights
            if abs(light.x - reflection.x) <= 2.0 and 0 < reflection.y - light.y < 80
        ]
        below += bool(above)
    assert below >= 2


def test_signs_reflectors_and_windows_have_their_sizes(pair):
    def sizes(kind: str) -> list[int]:
        return [max(_extent(_core(pair, label))) for label in _of_kind(pair, kind)]

    assert sum(15 <= size <= 32 for size in sizes("sign")) >= 2
    assert sum(5 <= size <= 8 for size in sizes("reflector")) >= 2
    assert all(size >= 30 for size in sizes("window"))


def test_distractors_keep_clear_of_the_lights(pair):
    loose = [
        label for label in pair.labels.non_sources if label.kind not in ("reflection", "plate")
    ]
    for light in pair.labels.lights:
        core_radius = max(light.radius_px - 4.0, 3.0)
        for label in loose:
            gap = np.hypot(label.x - light.x, label.y - light.y) - (label.radius_px - 4.0)
            assert gap >= 3.0 * core_radius, (label, light)


def test_each_core_is_in_the_match_too_at_a_plausible_disparity(pair):
    """A clipped region of about the same size lies on about the same row in the match, shifted
    left (by the disparity) and moved a little by the hand-held pose."""
    count, components, stats, centroids = cv2.connectedComponentsWithStats(
        _clipped(pair.match).astype(np.uint8), connectivity=8
    )
    for label in pair.labels.lights + pair.labels.non_sources:
        area = _core(pair, label).sum()
        if area < 20:
            continue
        found = [
            i
            for i in range(1, count)
            if abs(centroids[i][1] - label.y) < 12
            and -5 < label.x - centroids[i][0] < 90
            and 0.6 < stats[i, cv2.CC_STAT_AREA] / area < 1.6
        ]
        assert found, label


def test_scenes_are_deterministic():
    name = "synthetic street distractors"
    first, second = DISTRACTOR_SCENES[name](), DISTRACTOR_SCENES[name]()
    assert first is not second
    assert np.array_equal(first.base, second.base)
    assert np.array_equal(first.match, second.match)
    assert first.labels == second.labels
