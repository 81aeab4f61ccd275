"""Each stage against known truth: the demo scene's lamps, depths and misalignment."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.stats import spearmanr

from starfx.stages import calibration, color, highlights, luminance, matching, render
from starfx.stages.filtering import full_size_disparity
from starfx.synthetic import night_scene


def _nearest(records, x, y):
    return min(records, key=lambda r: np.hypot(r["x"] - x, r["y"] - y))


# --- features and calibration ------------------------------------------------------------


def test_orb_finds_features_spread_over_both_images(demo_outputs):
    features = demo_outputs["features"]
    for side in ("base", "match"):
        keypoints = features[f"{side}_keypoints"]
        assert len(keypoints) > 1000 and features[f"{side}_descriptors"].shape[1] == 32
        assert np.ptp(keypoints[:, 0]) > 900 and np.ptp(keypoints[:, 1]) > 500


def test_position_test_is_eq3():
    base = np.array([[100.0, 100.0], [100.0, 100.0], [100.0, 100.0]])
    match = np.array([[80.0, 101.0], [100.0, 108.5], [-90.0, 100.0]])
    keep = matching.position_test(base, match, max_dx_px=0.15 * 1200, max_dy_px=0.01 * 800)
    assert keep.tolist() == [True, False, False]


def test_align_rows_undoes_the_hand_held_misalignment(demo_scene, demo_outputs):
    result = demo_outputs["calibration"]
    assert result["summary"]["inliers"] > 300
    assert result["summary"]["residual_y_median_px"] < 0.5
    # H_m (match -> rectified) composed with the true misalignment (ideal -> match) keeps rows.
    combined = result["match_homography"] @ demo_scene.match_homography
    grid = np.array([[x, y] for x in (50, 600, 1150) for y in (50, 400, 750)], np.float64)
    mapped = cv2.perspectiveTransform(grid[None], combined)[0]
    assert np.abs(mapped[:, 1] - grid[:, 1]).max() < 1.0
    assert np.ptp(mapped[:, 0] - grid[:, 0]) < 1.5, "no horizontal distortion beyond a shift"


# Within what Eq. (3)'s T_cross,y = 0.01 * N_rows lets through; larger poses are the depth issue's.
@pytest.mark.parametrize(
    "roll_deg, shift_y_px, zoom", [(0.0, 0.0, 1.0), (-0.4, -3.0, 0.997), (0.3, 2.0, 1.004)]
)
def test_align_rows_across_hand_held_poses(roll_deg, shift_y_px, zoom):
    from starfx.stages.features import orb

    scene = night_scene(width=800, height=540, roll_deg=roll_deg, shift_y_px=shift_y_px, zoom=zoom)
    features = orb(scene.base, scene.match)
    result = calibration.align_rows(scene.base, scene.match, features)
    combined = result["match_homography"] @ scene.match_homography
    grid = np.array([[x, y] for x in (40, 400, 760) for y in (40, 270, 500)], np.float64)
    mapped = cv2.perspectiveTransform(grid[None], combined)[0]
    assert np.abs(mapped[:, 1] - grid[:, 1]).max() < 1.0


def test_the_papers_hartley_calibration_still_runs(demo_scene, demo_outputs):
    result = calibration.hartley(demo_scene.base, demo_scene.match, demo_outputs["features"])
    assert result["summary"]["method"] == "hartley"
    assert result["summary"]["residual_y_median_px"] < 1.0


# --- disparity and filtering -------------------------------------------------------------


def test_disparity_matches_the_truth_in_the_base_frame(demo_scene, demo_outputs):
    """The disparity node's map is at the working size (in full-size px), and so is the filtered
    one, which its upsampling brings to the base image's size."""
    filtering = demo_outputs["filtering"]
    assert filtering["disparity"].shape == demo_outputs["disparity"]["disparity"].shape
    for estimate, min_coverage in (
        (demo_outputs["disparity"]["disparity"], 0.75),
        (filtering["disparity"], 0.85),
        (full_size_disparity(filtering, demo_scene.base), 0.85),
    ):
        size = (estimate.shape[1], estimate.shape[0])
        truth = cv2.resize(demo_scene.disparity, size, interpolation=cv2.INTER_NEAREST)
        assert estimate.dtype == np.float32
        known = np.isfinite(estimate) & np.isfinite(truth)
        assert known.mean() > min_coverage
        rho = spearmanr(estimate[known], truth[known]).statistic
        assert rho > 0.9
        assert np.median(np.abs(estimate[known] - truth[known])) < 1.0


def test_search_range_covers_the_matches_with_a_margin():
    low, count = pytest.importorskip("starfx.stages.stereo_matching").search_range(
        (3.0, 12.0, 51.0), width=1200, margin=0.25, floor_px=16
    )
    assert low <= 3 - 12 and low + count >= 51 + 12 and count % 16 == 0


def test_joint_bilateral_keeps_edges_and_ignores_holes():
    guide = np.zeros((40, 40, 3), np.float32)
    guide[:, 20:] = 200.0
    disparity = np.where(np.arange(40)[None, :] < 20, 5.0, 30.0).repeat(40, 0).astype(np.float32)
    disparity[10:14, 5:9] = np.nan
    from starfx.stages.filtering import joint_bilateral

    filtered = joint_bilateral(disparity, guide, 9, 25.0, 9.0)
    assert np.all(np.isfinite(filtered[10:14, 5:9])), "small holes are filled from neighbours"
    assert np.allclose(filtered[:, :18], 5.0, atol=0.05) and np.allclose(
        filtered[:, 22:], 30.0, atol=0.05
    )


def test_a_dark_guide_stops_the_fill_at_its_edges_as_a_bright_one_does():
    """A night photo's levels 0-40 are stretched before the colour sigmas apply: the smooth
    fill of a hole across an edge of the guide takes each side's value in both."""
    from starfx.stages.filtering import wls_node

    rng = np.random.default_rng(3)
    bright = np.full((60, 80, 3), 60.0)
    bright[:, 40:] = 200
    bright = np.clip(bright + rng.normal(0, 1, bright.shape), 0, 255).astype(np.uint8)
    dark = (bright * np.float32(0.15) + 0.5).astype(np.uint8)
    disparity = np.where(np.arange(80)[None, :] < 40, 10.0, 30.0).repeat(60, 0)
    disparity[:, 24:56] = np.nan
    outputs = {"disparity": disparity.astype(np.float32), "summary": {}}
    for guide in (bright, dark):
        filled = wls_node(guide, outputs, fill="smooth")["disparity"]
        assert np.allclose(filled[:, 24:39], 10, atol=0.5), filled[30, 24:56]
        assert np.allclose(filled[:, 41:56], 30, atol=0.5), filled[30, 24:56]


def test_noise_level_reads_the_noise_not_the_picture():
    from starfx.stages.filtering import noise_level

    rng = np.random.default_rng(4)
    picture = np.add.outer(np.linspace(20, 200, 300), np.linspace(0, 30, 400))
    picture[100:200, 150:250] += 25  # an edge: the median leaves it out
    for sigma in (0.0, 3.0):
        noisy = np.clip(picture + rng.normal(0, sigma, picture.shape) + 0.5, 0, 255)
        assert noise_level(noisy.astype(np.uint8)) == pytest.approx(sigma, abs=0.35)


# --- highlights, colour, luminance -------------------------------------------------------


def test_every_lamp_is_found_at_its_centroid(demo_scene, demo_outputs):
    found = demo_outputs["highlights"]["records"]
    assert len(found) == len(demo_scene.lamps)
    for lamp in demo_scene.lamps:
        nearest = _nearest(found, lamp.x, lamp.y)
        assert np.hypot(nearest["x"] - lamp.x, nearest["y"] - lamp.y) < 2.0


def test_distractors_are_rejected_with_reasons(demo_outputs):
    reasons = {r["reason"] for r in demo_outputs["highlights"]["rejected"]}
    assert {"elongated", "too large", "too small"} <= reasons


def test_eq5_limits_on_drawn_regions():
    image = np.zeros((200, 400, 3), np.uint8)
    cv2.circle(image, (50, 50), 5, (255, 255, 255), -1)  # a lamp
    cv2.rectangle(image, (100, 40), (160, 46), (255, 255, 255), -1)  # an elongated strip
    cv2.circle(image, (300, 100), 30, (255, 255, 255), -1)  # larger than 0.03 * 400 = 12
    image[150, 50] = 255  # a hot pixel
    cv2.circle(image, (200, 150), 5, (255, 255, 254), -1)  # one channel not clipped: Eq. (4)
    result = highlights.paper(image)
    assert [(round(r["x"]), round(r["y"])) for r in result["records"]] == [(50, 50)]
    assert sorted(r["reason"] for r in result["rejected"]) == [
        "elongated",
        "too large",
        "too small",
    ]


@pytest.mark.parametrize(
    "dtype, clipped, below",
    [(np.uint8, 255, 254), (np.uint16, 65535, 65534), (np.float32, 1.0, 0.999)],
)
def test_eq4_clips_at_the_full_scale_of_each_pixel_type(dtype, clipped, below):
    image = np.zeros((60, 400, 3), dtype)
    cv2.circle(image, (50, 30), 5, (clipped,) * 3, -1)
    cv2.circle(image, (200, 30), 5, (below,) * 3, -1)
    assert [round(r["x"]) for r in highlights.paper(image)["records"]] == [50]


def test_a_jpeg_clip_level_counts_highlights_at_250_to_254():
    image = np.zeros((60, 400, 3), np.uint8)
    cv2.circle(image, (50, 30), 5, (252, 253, 251), -1)  # a JPEG's blown-out lamp
    cv2.circle(image, (200, 30), 5, (249, 255, 255), -1)  # one channel below 250
    assert highlights.paper(image)["records"] == []
    kept = highlights.paper(image, clip_level=250 / 255)["records"]
    assert [round(r["x"]) for r in kept] == [50]


def test_centroid_is_eq6_with_mu00_in_both_denominators():
    image = np.zeros((60, 400, 3), np.uint8)
    image[20:27, 30:35] = 255  # 5 wide, 7 tall: aspect 1.4
    (record,) = highlights.paper(image)["records"]
    assert (record["x"], record["y"]) == (32.0, 23.0)


def test_colour_classes_of_the_lamps(demo_scene, demo_outputs):
    found = demo_outputs["highlights"]["records"]
    colours = demo_outputs["color"]["records"]
    classes = demo_outputs["luminance"]["records"]
    for lamp in demo_scene.lamps:
        index = found.index(_nearest(found, lamp.x, lamp.y))
        assert classes[index]["color_class"] == lamp.color_class
        assert abs(colours[index]["hue_deg"] - lamp.hue_deg) < 15.0


def test_rgb_to_hsv_is_eq7():
    rgb = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.5], [0.5] * 3])
    hue, saturation, value = color.rgb_to_hsv(rgb)
    assert np.allclose(hue, [0.0, 120.0, 240.0, 330.0, 0.0])
    assert np.allclose(saturation, [1, 1, 1, 1, 0]) and np.allclose(value, [1, 1, 1, 1, 0.5])


@pytest.mark.parametrize(
    "hue, expected",
    [
        (0.0, "red"),
        (29.9, "red"),
        (30.0, "yellow"),
        (74.9, "yellow"),
        (75.0, "green"),
        (164.9, "green"),
        (165.0, "others"),
        (329.9, "others"),
        (330.0, "red"),
        (359.9, "red"),
    ],
)
def test_colour_class_boundaries_are_eq10(hue, expected):
    assert luminance.color_class(hue, luminance.PAPER_HUE_CLASSES) == expected


def test_luminance_follows_depth_within_each_colour_class(demo_scene, demo_outputs):
    found = demo_outputs["highlights"]["records"]
    records = demo_outputs["luminance"]["records"]
    by_class: dict[str, list[tuple[float, float]]] = {}
    for lamp in demo_scene.lamps:
        record = records[found.index(_nearest(found, lamp.x, lamp.y))]
        assert not record["depth_fallback"]
        assert abs(record["disparity"] - lamp.disparity) < 1.5
        by_class.setdefault(lamp.color_class, []).append((lamp.disparity, record["luminance"]))
    for name, pairs in by_class.items():
        ordered = [value for _, value in sorted(pairs)]
        assert ordered == sorted(ordered), f"{name}: luminance out of depth order"


def test_eq11_luminance_and_ring_sampling():
    assert luminance.luminance(2.0, 0.3, 10.0) == pytest.approx(60.0)
    disparity = np.full((50, 50), np.nan, np.float32)
    disparity[20:30, 28:31] = 7.0  # known only on the glow beside a blown-out core
    assert luminance.ring_disparity(disparity, 25.0, 25.0, 2.0, 6.0, 75.0) == 7.0
    assert luminance.ring_disparity(disparity, 5.0, 5.0, 1.0, 3.0, 75.0) is None


def test_ring_excludes_the_core_and_its_high_percentile_keeps_to_the_lamp():
    rows, cols = np.mgrid[0:61, 0:61]
    distance = np.hypot(cols - 30.0, rows - 30.0)
    disparity = np.full((61, 61), 4.0, np.float32)  # the far background behind the lamp
    disparity[distance <= 3] = 50.0  # a textureless core matched wrongly
    glow = (distance > 3) & (distance <= 9) & (cols >= 30)  # the glow seen on one side only
    disparity[glow] = 20.0
    sampled = luminance.ring_disparity(disparity, 30.0, 30.0, 3.0, 9.0, 75.0)
    assert sampled == 20.0
    assert luminance.ring_disparity(disparity, 30.0, 30.0, 3.0, 9.0, 25.0) == 4.0


def _luminance_of(disparity: np.ndarray, base: np.ndarray, records: list[dict]) -> list[dict]:
    colours = [{"hue_deg": 45.0, "saturation": 0.8} for _ in records]
    return luminance.paper(
        base, {"records": records}, {"records": colours}, {"disparity": disparity}
    )["records"]


def test_faint_stars_are_warned_of_with_the_c_intensity_that_brightens_them():
    """Far lights (0.1 % of the width in disparity: V_S 0.01) get the warning, and the
    C_intensity it names brings the strongest star to V_S 1.0, without the warning."""
    base = np.zeros((100, 200, 3), np.uint8)
    records = [{"x": 40.0, "y": 50.0, "radius_px": 3.0}, {"x": 150.0, "y": 50.0, "radius_px": 3.0}]
    disparity = np.full((100, 200), 0.2, np.float32)
    colours = {"records": [{"hue_deg": 45.0, "saturation": 0.8} for _ in records]}

    def outputs(c_intensity: float) -> dict:
        return luminance.paper(
            base, {"records": records}, colours, {"disparity": disparity}, c_intensity=c_intensity
        )

    (warning,) = outputs(1.0)["warnings"]
    assert "V_S 0.01" in warning and "faint" in warning
    suggested = float(warning.split("c_intensity at ")[1].split()[0])
    brightened = outputs(suggested)
    assert max(r["luminance"] for r in brightened["records"]) == pytest.approx(1.0, rel=1e-3)
    assert brightened["warnings"] == []
    disparity[:] = 20.0  # near: 10 % of the width, V_S 100
    assert outputs(1.0)["warnings"] == []


def test_depth_fallbacks_are_flagged_with_what_was_used():
    base = np.zeros((100, 200, 3), np.uint8)
    records = [{"x": 40.0, "y": 50.0, "radius_px": 3.0}, {"x": 150.0, "y": 50.0, "radius_px": 3.0}]
    disparity = np.full((100, 200), np.nan, np.float32)
    disparity[:, :100] = 8.0  # known around the first highlight only
    disparity[0, :20] = 2.0
    near, occluded = _luminance_of(disparity, base, records)
    assert near["depth_source"] == "ring" and not near["depth_fallback"]
    assert near["disparity"] == near["disparity_used"] == 8.0
    assert occluded["depth_fallback"] and occluded["depth_source"] == "map median"
    assert occluded["disparity"] is None and occluded["disparity_used"] == 8.0
    assert occluded["luminance"] == pytest.approx(near["luminance"])


def test_monocular_fallback_when_calibration_failed():
    """An all-NaN disparity map: every highlight still gets a luminance, larger for the lamp
    with the larger halo, each record flagged."""
    base = np.full((200, 400, 3), 10, np.uint8)
    rows, cols = np.mgrid[0:200, 0:400]
    records = []
    for x, core_px, halo_px in ((100.0, 3, 8), (300.0, 5, 20)):
        distance = np.hypot(cols - x, rows - 100.0)
        base[distance <= halo_px] = (250, 200, 60)
        base[distance <= core_px] = 255
        records.append({"x": x, "y": 100.0, "radius_px": float(core_px)})
    small, large = _luminance_of(np.full((200, 400), np.nan, np.float32), base, records)
    for record, halo_px in ((small, 8), (large, 20)):
        assert record["depth_fallback"] and record["depth_source"] == "monocular"
        assert abs(record["halo_radius_px"] - halo_px) <= 1
        assert record["disparity"] is None and record["luminance"] > 0
    assert large["luminance"] > 4 * small["luminance"]


# --- render ------------------------------------------------------------------------------


def test_eq12_adds_the_texture_scaled_by_colour_at_the_centroid():
    image = np.full((101, 101, 3), 10, np.uint8)
    alpha = np.zeros((21, 21), np.float32)
    alpha[10, 10], alpha[10, 14] = 1.0, 0.5
    rgb = render.hsv_to_rgb(0.0, 1.0, 0.4)  # pure red at 40 % of full scale
    result = render.render_stars(image, alpha, [(50.0, 60.0, rgb)])
    assert result.dtype == np.uint8
    assert tuple(result[60, 50]) == (10 + 102, 10, 10)
    assert tuple(result[60, 54]) == (10 + 51, 10, 10)
    changed = np.argwhere(np.any(result != image, axis=2))
    assert len(changed) == 2


def test_render_keeps_pixel_type_and_clips_integers():
    alpha = np.ones((5, 5), np.float32)
    for dtype, full in ((np.uint8, 255), (np.uint16, 65535)):
        image = np.full((20, 20, 3), full // 2, dtype)
        out = render.render_stars(image, alpha, [(10.0, 10.0, np.array([3.0, 0.0, 0.0]))])
        assert out.dtype == dtype and out[10, 10, 0] == full and out[10, 10, 1] == full // 2
    hdr = np.full((20, 20, 3), 0.5, np.float32)
    out = render.render_stars(hdr, alpha, [(10.0, 10.0, np.array([3.0, 0.0, 0.0]))])
    assert out.dtype == np.float32 and out[10, 10, 0] == pytest.approx(3.5)


def test_nearer_lamps_get_bigger_stars(demo_scene, demo_outputs):
    """The visible extent of a star grows with its luminance, as in the paper's Fig. 5 (the
    default pipeline compresses V_S, so far lamps stay visible: less than Eq. 11's ratio)."""
    image = demo_outputs["render"]["image"].astype(np.float32)
    added = image - demo_scene.base.astype(np.float32)
    yellow = sorted(
        (lamp for lamp in demo_scene.lamps if lamp.color_class == "yellow"),
        key=lambda lamp: lamp.disparity,
    )
    extents = []
    for lamp in (yellow[0], yellow[-1]):
        row = added[round(lamp.y), :, :].max(axis=1)
        column = added[:, round(lamp.x), :].max(axis=1)
        extents.append(int((column[max(0, round(lamp.y) - 150) : round(lamp.y)] > 8).sum()))
        assert row.max() > 0
    assert extents[1] > extents[0] + 10, extents


def test_hsv_to_rgb_inverts_eq7():
    for hue in range(0, 360, 7):
        rgb = render.hsv_to_rgb(float(hue), 0.6, 0.8)
        back_hue, back_saturation, back_value = color.rgb_to_hsv(rgb)
        assert float(back_hue) == pytest.approx(hue, abs=1e-3)
        assert float(back_saturation) == pytest.approx(0.6) and float(back_value) == pytest.approx(
            0.8
        )
