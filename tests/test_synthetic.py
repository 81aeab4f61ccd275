"""Tests for the synthetic night-street stereo scene and its truth."""

import colorsys

import cv2
import numpy as np
import pytest

from starfx.synthetic import Lamp, Scene, night_scene

WIDTH, HEIGHT = 1200, 800


@pytest.fixture(scope="module")
def scene() -> Scene:
    return night_scene()


@pytest.fixture(scope="module")
def aligned_scene() -> Scene:
    """Scene without hand-held misalignment: the match view is the ideal rectified one."""
    return night_scene(roll_deg=0.0, shift_y_px=0.0, zoom=1.0)


def eq10_class(hue_deg: float) -> str:
    if hue_deg < 30 or hue_deg >= 330:
        return "red"
    if hue_deg < 75:
        return "yellow"
    if hue_deg < 165:
        return "green"
    return "others"


def saturated_components(image: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Label map and (N, 2) x, y pixel coordinates of each 4-connected (255,255,255) region."""
    saturated = np.all(image == 255, axis=2).astype(np.uint8)
    count, labels = cv2.connectedComponents(saturated, connectivity=4)
    regions = []
    for label in range(1, count):
        rows, cols = np.nonzero(labels == label)
        regions.append(np.stack([cols, rows], axis=1))
    return labels, regions


def passes_eq5(region_xy: np.ndarray, width: int) -> bool:
    """The paper's highlight filter: bounding-box aspect < 1.5 and 2 < circumradius < 0.03 W."""
    extent = region_xy.max(axis=0) - region_xy.min(axis=0) + 1
    aspect = extent.max() / extent.min()
    _, circumradius = cv2.minEnclosingCircle(region_xy.astype(np.float32))
    return aspect < 1.5 and 2 < circumradius < 0.03 * width


def region_of_lamp(labels: np.ndarray, regions: list[np.ndarray], lamp: Lamp) -> np.ndarray:
    label = labels[int(round(lamp.y)), int(round(lamp.x))]
    assert label > 0, f"no saturated pixel at lamp centre {lamp}"
    return regions[label - 1]


def hsv_degrees(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue in degrees and saturation in 0..1 (paper Eq. 7)."""
    hsv = cv2.cvtColor(image.astype(np.float32) / 255.0, cv2.COLOR_RGB2HSV)
    return hsv[..., 0], hsv[..., 1]


def test_deterministic_for_same_arguments():
    first, second = night_scene(seed=3), night_scene(seed=3)
    assert np.array_equal(first.base, second.base)
    assert np.array_equal(first.match, second.match)
    assert np.array_equal(first.disparity, second.disparity, equal_nan=True)
    assert np.array_equal(first.match_homography, second.match_homography)
    assert first.lamps == second.lamps
    assert not np.array_equal(first.base, night_scene(seed=4).base)


def test_shapes_and_dtypes(scene):
    assert scene.base.shape == (HEIGHT, WIDTH, 3) and scene.base.dtype == np.uint8
    assert scene.match.shape == (HEIGHT, WIDTH, 3) and scene.match.dtype == np.uint8
    assert scene.disparity.shape == (HEIGHT, WIDTH) and scene.disparity.dtype == np.float32
    assert scene.match_homography.shape == (3, 3)
    assert scene.match_homography.dtype == np.float64
    assert all(isinstance(lamp, Lamp) for lamp in scene.lamps)


def test_custom_size_is_honoured():
    small = night_scene(width=900, height=600)
    assert small.base.shape == (600, 900, 3) and small.disparity.shape == (600, 900)
    labels, regions = saturated_components(small.base)
    for lamp in small.lamps:
        assert passes_eq5(region_of_lamp(labels, regions, lamp), 900)


def test_night_exposure(scene):
    assert 30 <= scene.base.mean() <= 70
    assert 30 <= scene.match.mean() <= 70


def test_lamp_colour_classes_follow_eq10(scene):
    counts = {"red": 0, "yellow": 0, "green": 0, "others": 0}
    for lamp in scene.lamps:
        hue, saturation, _ = colorsys.rgb_to_hsv(*lamp.rgb)
        assert lamp.hue_deg == pytest.approx(hue * 360.0, abs=1e-6)
        assert lamp.color_class == eq10_class(lamp.hue_deg)
        if lamp.color_class == "others":
            assert 0.3 <= saturation <= 0.5
        counts[lamp.color_class] += 1
    assert 10 <= len(scene.lamps) <= 14
    assert counts["yellow"] >= 3 and counts["red"] >= 2
    assert counts["green"] >= 2 and counts["others"] >= 2


def test_lamp_cores_are_round_saturated_regions_with_exact_centroids(scene):
    labels, regions = saturated_components(scene.base)
    for lamp in scene.lamps:
        region = region_of_lamp(labels, regions, lamp)
        assert passes_eq5(region, WIDTH)
        assert region[:, 0].mean() == pytest.approx(lamp.x, abs=0.01)
        assert region[:, 1].mean() == pytest.approx(lamp.y, abs=0.01)
        assert 3.0 <= lamp.radius_px <= 9.0
        assert len(region) == pytest.approx(np.pi * lamp.radius_px**2, rel=0.35)


def test_core_radius_grows_with_disparity(scene):
    by_disparity = sorted(scene.lamps, key=lambda lamp: lamp.disparity)
    radii = [lamp.radius_px for lamp in by_disparity]
    assert radii == sorted(radii)
    assert radii[-1] > radii[0]


def test_saturated_pixels_are_lamp_cores_plus_rejected_distractors(scene):
    labels, regions = saturated_components(scene.base)
    lamp_labels = {labels[int(round(lamp.y)), int(round(lamp.x))] for lamp in scene.lamps}
    assert len(lamp_labels) == len(scene.lamps)
    distractors = [region for i, region in enumerate(regions) if i + 1 not in lamp_labels]
    assert not any(passes_eq5(region, WIDTH) for region in distractors)
    kinds = [distractor_kind(region) for region in distractors]
    assert "unexpected" not in kinds
    assert 2 <= kinds.count("hot pixel") <= 3
    assert kinds.count("elongated") >= 1 and kinds.count("oversized") >= 1


def distractor_kind(region_xy: np.ndarray) -> str:
    """Why Eq. 5 rejects a saturated region."""
    extent = region_xy.max(axis=0) - region_xy.min(axis=0) + 1
    _, circumradius = cv2.minEnclosingCircle(region_xy.astype(np.float32))
    if len(region_xy) == 1:
        return "hot pixel"
    if circumradius >= 0.03 * WIDTH:
        return "oversized"
    if extent.max() / extent.min() >= 1.5:
        return "elongated"
    return "unexpected"


def ring_mean(channel: np.ndarray, lamp: Lamp, radii: float) -> float:
    """Mean of channel on the one-pixel ring at radii * radius_px around the lamp centroid."""
    ys, xs = np.mgrid[0 : channel.shape[0], 0 : channel.shape[1]]
    ring = np.abs(np.hypot(xs - lamp.x, ys - lamp.y) - radii * lamp.radius_px) < 0.5
    return float(channel[ring].mean())


def test_glow_carries_the_lamp_hue_and_falls_off(scene):
    hue, saturation = hsv_degrees(scene.base)
    value = scene.base.max(axis=2).astype(np.float32)
    labels, regions = saturated_components(scene.base)
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH]
    for lamp in scene.lamps:
        # paper Eq. 8: the most saturated pixel within 1.5 circumradii gives the colour
        region = region_of_lamp(labels, regions, lamp)
        _, circumradius = cv2.minEnclosingCircle(region.astype(np.float32))
        neighbourhood = np.hypot(xs - lamp.x, ys - lamp.y) <= 1.5 * circumradius
        found_hue = hue.flat[np.argmax(np.where(neighbourhood, saturation, -1.0))]
        assert eq10_class(found_hue) == lamp.color_class
        assert abs((found_hue - lamp.hue_deg + 180.0) % 360.0 - 180.0) < 10.0

        falloff = [ring_mean(value, lamp, radii) for radii in (1.5, 2.0, 3.0, 4.0)]
        assert falloff == sorted(falloff, reverse=True)
        assert falloff[0] < 255
        assert falloff[2] > ring_mean(value, lamp, 9.0) + 15.0


def test_lamp_layout_keeps_glows_apart_and_off_the_border(scene):
    for lamp in scene.lamps:
        border_gap = min(lamp.x, lamp.y, WIDTH - 1 - lamp.x, HEIGHT - 1 - lamp.y)
        assert border_gap >= 4 * lamp.radius_px
        for other in scene.lamps:
            if other is not lamp:
                gap = np.hypot(lamp.x - other.x, lamp.y - other.y) - 3 * other.radius_px
                assert gap >= 4 * lamp.radius_px


def test_disparities_within_each_colour_class_are_distinct(scene):
    for colour in ("red", "yellow", "green", "others"):
        disparities = sorted(lamp.disparity for lamp in scene.lamps if lamp.color_class == colour)
        assert np.all(np.diff(disparities) >= 3.0), (colour, disparities)


def test_lamp_truth_disparity_matches_map(scene):
    for lamp in scene.lamps:
        local = scene.disparity[
            int(round(lamp.y)) - 2 : int(round(lamp.y)) + 3,
            int(round(lamp.x)) - 2 : int(round(lamp.x)) + 3,
        ]
        assert np.allclose(local, lamp.disparity)


def test_disparity_is_positive_defined_and_spans_far_to_near(scene):
    disparity = scene.disparity
    assert np.isfinite(disparity).mean() > 0.999
    assert np.nanmin(disparity) > 2.5
    assert np.nanmin(disparity) < 4.0
    assert np.nanmax(disparity) == pytest.approx(0.06 * WIDTH, rel=0.05)
    bottom, middle = np.nanmedian(disparity[-5:]), np.nanmedian(disparity[HEIGHT // 2])
    assert bottom > middle  # the ground comes nearer toward the bottom


def test_match_camera_is_on_the_right(aligned_scene):
    """Each lamp core appears in the ideal match at x - d with d > 0, i.e. shifted left."""
    labels, regions = saturated_components(aligned_scene.match)
    for lamp in aligned_scene.lamps:
        label = labels[int(round(lamp.y)), int(round(lamp.x - lamp.disparity))]
        assert label > 0
        centroid = regions[label - 1].mean(axis=0)
        assert centroid[0] == pytest.approx(lamp.x - lamp.disparity, abs=0.2)
        assert centroid[1] == pytest.approx(lamp.y, abs=0.2)
        assert centroid[0] < lamp.x


def sample_patch(view: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Bilinear samples of view on the grid cols x rows (subpixel coordinates)."""
    map_x = np.repeat(cols[None, :], len(rows), axis=0).astype(np.float32)
    map_y = np.repeat(rows[:, None], len(cols), axis=1).astype(np.float32)
    return cv2.remap(view, map_x, map_y, cv2.INTER_LINEAR)


def test_glow_moves_with_its_lamp(aligned_scene):
    """The bloom around a lamp appears in the ideal match shifted by the lamp's disparity."""
    base = aligned_scene.base.astype(np.float32)
    match = aligned_scene.match.astype(np.float32)
    for lamp in aligned_scene.lamps:
        reach = int(np.ceil(3 * lamp.radius_px))
        offsets = np.arange(-reach, reach + 1)
        cols, rows = round(lamp.x) + offsets, round(lamp.y) + offsets
        in_glow = np.hypot(cols[None, :] - lamp.x, rows[:, None] - lamp.y) <= 3 * lamp.radius_px
        glow = sample_patch(base, cols, rows)
        error = np.abs(glow - sample_patch(match, cols - lamp.disparity, rows))[in_glow].mean()
        assert error < 10.0
        assert np.abs(glow - sample_patch(match, cols, rows))[in_glow].mean() > 3.0 * error


def test_truth_disparity_explains_the_views(aligned_scene):
    """base(x, y) ~ ideal_match(x - d, y) on textured, non-occluded pixels."""
    assert np.allclose(aligned_scene.match_homography, np.eye(3))
    base = cv2.cvtColor(aligned_scene.base, cv2.COLOR_RGB2GRAY).astype(np.float32)
    match = cv2.cvtColor(aligned_scene.match, cv2.COLOR_RGB2GRAY).astype(np.float32)
    disparity = aligned_scene.disparity
    xs = np.arange(WIDTH, dtype=np.float32)[None, :]
    match_x = xs - disparity
    # occluded in the match if some pixel further right lands at or left of this one there
    nearest_right = np.minimum.accumulate(match_x[:, ::-1], axis=1)[:, ::-1]
    occluded = np.zeros_like(match_x, dtype=bool)
    occluded[:, :-1] = nearest_right[:, 1:] < match_x[:, :-1] + 0.5
    gradient = np.hypot(cv2.Sobel(base, cv2.CV_32F, 1, 0), cv2.Sobel(base, cv2.CV_32F, 0, 1))
    depth_edge = np.hypot(*np.gradient(disparity)) > 0.5
    depth_edge = cv2.dilate(depth_edge.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    usable = (gradient > 32) & ~occluded & ~depth_edge & (match_x >= 1) & np.isfinite(disparity)
    assert usable.mean() > 0.05

    def median_error(shift_px: float) -> float:
        map_x = (match_x + shift_px).astype(np.float32)
        map_y = np.broadcast_to(np.arange(HEIGHT, dtype=np.float32)[:, None], map_x.shape)
        warped = cv2.remap(match, map_x, np.ascontiguousarray(map_y), cv2.INTER_LINEAR)
        return float(np.median(np.abs(base - warped)[usable]))

    assert median_error(0.0) < 5.0
    assert median_error(2.0) > 2.0 * median_error(0.0)


def test_homography_encodes_the_hand_held_motion(scene):
    homography = scene.match_homography
    centre = np.array([(WIDTH - 1) / 2, (HEIGHT - 1) / 2, 1.0])
    moved = homography @ centre
    assert moved[:2] / moved[2] == pytest.approx([centre[0], centre[1] + 4.0])
    assert np.hypot(homography[0, 0], homography[1, 0]) == pytest.approx(1.005)
    assert np.degrees(np.arctan2(homography[1, 0], homography[0, 0])) == pytest.approx(0.6)


def test_lamp_cores_stay_saturated_after_the_misalignment(scene):
    labels, regions = saturated_components(scene.match)
    base_labels, base_regions = saturated_components(scene.base)
    for lamp in scene.lamps:
        expected = scene.match_homography @ np.array([lamp.x - lamp.disparity, lamp.y, 1.0])
        expected = expected[:2] / expected[2]
        label = labels[int(round(expected[1])), int(round(expected[0]))]
        assert label > 0
        region = regions[label - 1]
        assert region.mean(axis=0) == pytest.approx(expected, abs=0.5)
        base_area = len(region_of_lamp(base_labels, base_regions, lamp))
        assert len(region) == pytest.approx(base_area, rel=0.35)


def test_orb_finds_plenty_of_features(scene):
    gray = cv2.cvtColor(scene.base, cv2.COLOR_RGB2GRAY)
    keypoints = cv2.ORB_create(nfeatures=5000).detect(gray, None)
    assert len(keypoints) >= 500
