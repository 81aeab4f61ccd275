"""Depth nodes on synthetic scenes with known truth across the hand-held range, the camera on
either side, other matchers and filters, and the paths where self-calibration must give up."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import flat_lamp_image, run_in_memory

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.run.execution import run_in_memory as run_pipeline
from starfx.errors import InputError
from starfx.evaluation.depth import DEPTH_NODES, DepthScore, score, targets
from starfx.stages import calibration, matching, rectification, stereo_matching
from starfx.stages.filtering import (
    UpsampledDisparity,
    fill_occlusions,
    full_size_disparity,
    guided_coefficients,
    unit_luma,
)
from starfx.synthetic import night_scene

SIZE = {"width": 900, "height": 600}


def _depth_score(base, match, truth, overrides=()):
    outputs = run_pipeline(load_pipeline("default", list(overrides)), base, match, DEPTH_NODES)
    return score(full_size_disparity(outputs["filtering"], base), truth, ""), outputs


@pytest.mark.parametrize(
    "roll_deg, shift_y_px, zoom",
    [
        (0.0, 0.0, 1.0),
        (-3.0, 0.0, 1.0),
        (3.5, 8.0, 1.0),
        (0.0, -18.0, 1.0),
        (1.0, 5.0, 0.985),
        (-2.0, -10.0, 1.015),
    ],
)
def test_synthetic_depth_across_hand_held_poses(roll_deg, shift_y_px, zoom):
    scene = night_scene(**SIZE, roll_deg=roll_deg, shift_y_px=shift_y_px, zoom=zoom)
    result, outputs = _depth_score(scene.base, scene.match, scene.disparity)
    assert outputs["calibration"]["summary"]["ok"]
    assert result.coverage > 0.99 and result.spearman > 0.97 and result.bad_2 < 0.15, result


def test_match_camera_on_the_left_still_gives_larger_for_nearer():
    scene = night_scene(**SIZE)
    mirrored = [image[:, ::-1].copy() for image in (scene.base, scene.match, scene.disparity)]
    result, outputs = _depth_score(*mirrored)
    assert outputs["disparity"]["summary"]["camera_order"] == "match-left"
    assert result.spearman > 0.9, result


@pytest.mark.parametrize(
    "overrides",
    [
        ["disparity.impl=sgbm-3way"],
        ["disparity.impl=bm"],
        ["disparity.working_scale=0.5"],
        ["filtering.impl=joint-bilateral"],
        ["filtering.fill=smooth"],
        ["calibration.row_model=similarity"],
    ],
)
def test_other_matchers_filters_and_scales_follow_the_truth(overrides):
    scene = night_scene(**SIZE)
    result, _ = _depth_score(scene.base, scene.match, scene.disparity, overrides)
    assert result.coverage > 0.95 and result.spearman > 0.85, (overrides, result)


def test_unfilled_map_is_nan_where_unknown_and_filled_map_is_not(demo_outputs):
    raw = demo_outputs["disparity"]["disparity"]
    assert (
        np.isnan(raw).mean() > 0.05
        and np.isfinite(demo_outputs["filtering"]["disparity"]).mean() > 0.99
    )


def test_occlusion_shaped_holes_take_the_background_and_others_the_smooth_fill():
    def hole(count: int) -> list[float]:
        return [np.nan] * count

    row = np.array(
        [
            hole(2)  # left border strip: the match view does not see it
            + [40]  # a stray near match at its edge
            + [7] * 14
            + [5]
            + hole(3)
            + [20, 20]  # beside a nearer object (20 vs 5): occluded background
            + hole(2)
            + [20, 9]  # between equal depths: not an occlusion
            + hole(8)
            + [12]  # far wider than a step of 3 px can occlude
        ],
        np.float32,
    )
    smooth = np.full_like(row, 99.0)
    filled = fill_occlusions(row, smooth, match_left=False)
    assert filled[0, :2].tolist() == [7, 7], "the median of the first known values"
    assert filled[0, 18:21].tolist() == [5, 5, 5]
    assert filled[0, 23:25].tolist() == [99, 99] and (filled[0, 27:35] == 99).all()
    # With the match camera on the left the occluded strip lies right of the nearer object.
    mirrored = fill_occlusions(row[:, ::-1], smooth, match_left=True)[:, ::-1]
    assert mirrored.tolist() == filled.tolist()


def test_matchers_keep_pixels_near_the_sides_that_the_match_view_sees():
    """OpenCV's matchers give up on a border as wide as the largest disparity; padded, only
    the strip whose match leaves the match view (here 12 px) is lost."""
    rng = np.random.default_rng(5)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (120, 260), dtype=np.uint8), (0, 0), 1.0)
    base, match = texture[:, 0:200], texture[:, 12:212]  # base x is match x - 12
    matcher = stereo_matching.make_matcher("sgbm", 0, 64, 5, 15, 100)
    found = stereo_matching.checked_disparity(
        matcher, base.copy(), match.copy(), np.ones(base.shape, bool), 1.0
    )
    assert np.isnan(found[:, :11]).all()
    inner = found[5:-5, 14:-5]
    assert np.isfinite(inner).mean() > 0.97 and np.nanmedian(np.abs(inner - 12)) < 0.2


def test_the_search_range_reaches_near_content_without_features(demo_scene, demo_outputs):
    """The demo's matches sit mostly on far, textured facades (median ~12 px, 99th percentile
    ~60 px); the road and near lamps go to ~71 px. The coarse pass widens the range to hold
    them."""
    summary = demo_outputs["disparity"]["summary"]
    nearest = np.nanpercentile(demo_scene.disparity, 99.5)
    assert summary["max_disparity_px"] >= nearest
    assert summary["max_disparity_px"] == pytest.approx(
        summary["min_disparity_px"] + summary["num_disparities"] / summary["working_scale"]
    )
    assert demo_outputs["calibration"]["summary"]["match_disparity_px"][2] < 0.9 * nearest
    low, count = stereo_matching.search_range((3.0, 12.0, 51.0), 1200, 0.25, 16, 90.0)
    assert low <= 3 - 12 and low + count >= 90 + stereo_matching.COARSE_FACTOR


def test_refined_matches_undo_orbs_pyramid_grid():
    """Points off by up to 1.8 px (ORB's coarsest level) come back to within 0.05 px."""
    rng = np.random.default_rng(7)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (400, 600)).astype(np.float32), (0, 0), 2)
    base = np.repeat(np.clip(texture, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)
    shift = np.array([-6.3, 15.7])
    match = cv2.warpAffine(base, np.array([[1, 0, shift[0]], [0, 1, shift[1]]]), (600, 400))
    base_points = rng.uniform([60, 60], [540, 340], size=(50, 2))
    orb_points = base_points + shift + rng.uniform(-1.8, 1.8, size=(50, 2))
    refined = matching.refined_match_points(base, match, base_points, orb_points)
    assert np.abs(refined - (base_points + shift)).max() < 0.05


def _flat_pair():
    """Two textureless shots, the lamp 1 px apart: a pair (not a lone shot) with no matches."""
    base = flat_lamp_image()
    return base, np.roll(base, 1, axis=1)


def test_a_pair_without_texture_falls_back_and_says_so():
    base, match = _flat_pair()
    outputs = run_in_memory(base, match)
    summary = outputs["calibration"]["summary"]
    assert not summary["ok"] and "stars are sized without depth" in summary["fallback"]
    assert outputs["calibration"]["warnings"] == [summary["fallback"]]
    assert np.isnan(outputs["filtering"]["disparity"]).all()
    (record,) = outputs["luminance"]["records"]
    assert record["depth_fallback"] and record["luminance"] > 0, "the lamp still gets a star"


def test_on_depth_failure_error_fails_the_pair():
    base, match = _flat_pair()
    pipeline = load_pipeline("default", ["calibration.on_depth_failure=error"])
    with pytest.raises(InputError, match="self-calibration failed"):
        run_pipeline(pipeline, base, match, DEPTH_NODES)


def test_two_shots_from_one_spot_have_no_parallax():
    """The same view twice, each with its own sensor noise."""
    scene = night_scene(**SIZE, roll_deg=0.0, shift_y_px=0.0, zoom=1.0)
    noise = np.random.default_rng(2).normal(0.0, 2.0, scene.base.shape)
    again = np.clip(scene.base + noise, 0, 255).astype(np.uint8)
    outputs = run_in_memory(scene.base, again, DEPTH_NODES)
    assert "not by a sideways step" in outputs["calibration"]["summary"]["fallback"]


@pytest.mark.parametrize("own_match", [lambda base: base, np.copy], ids=["same", "equal"])
def test_a_lone_shot_takes_the_depth_fallback_at_once(own_match):
    """A lone photo runs as its own match (the very array, or an equal one): nothing is
    matched, whatever ``on_depth_failure`` says, and the outputs are those of any pair
    without depth. The very array is the run's lone shot, whose manifest says so: the node
    warns only of an equal copy (two files of one picture)."""
    scene = night_scene(**SIZE)
    outputs = run_in_memory(scene.base, own_match(scene.base), DEPTH_NODES)
    calibrated = outputs["calibration"]
    lone = own_match(scene.base) is scene.base
    why = "a lone shot: no match image" if lone else "the match image is the same picture"
    reason = calibrated["summary"]["fallback"]
    assert reason.startswith(why) and reason.endswith("; stars are sized without depth")
    assert not calibrated["summary"]["ok"]
    assert calibrated["warnings"] == ([] if lone else [reason])
    assert len(calibrated["matches"]) == 0 and len(calibrated["filtered"]) == 0
    assert np.isnan(outputs["filtering"]["disparity"]).all()
    failed = run_in_memory(*_flat_pair(), ["features", "calibration"])["calibration"]
    assert calibrated.keys() == failed.keys() and calibrated["summary"].keys() == (
        failed["summary"].keys()
    )
    for name, value in failed.items():
        if isinstance(value, np.ndarray) and "preview" not in name:
            assert calibrated[name].shape == value.shape and calibrated[name].dtype == value.dtype
    # No features are looked at, and the error setting does not fail a lone shot.
    alone = calibration.align_rows(scene.base, scene.base, {}, on_depth_failure="error")
    assert alone["summary"]["fallback"].startswith("a lone shot: no match image;")


def test_a_rectification_that_tears_the_image_is_a_failure_of_self_calibration():
    """Hartley's homographies on a pair that is nearly rectified can pass the shape test and
    still spread the matches' disparities far past what Eq. (3) let through (on Oxford 00001,
    over 543 px of a 1280 px image); the matcher then finds nothing, so it must say so."""
    scene = night_scene(**SIZE)
    features = run_in_memory(scene.base, scene.match, ["features"])["features"]
    match_filter = matching.MatchFilter(
        ratio=0.8,
        cross_x_fraction=0.15,
        cross_y_fraction=0.01,
        ransac_threshold_px=1.0,
        ransac_confidence=0.999,
        min_inliers=30,
        min_parallax_px=1.0,
        pre_align_rows=True,
        refine_inliers=False,
    )
    stretch = np.array([[2.0, 0, -SIZE["width"] / 2], [0, 1, 0], [0, 0, 1]])

    def calibrated(match_h: np.ndarray) -> dict:
        def rectify(found, size):
            return np.eye(3), match_h, size

        return calibration.self_calibrate(
            scene.base, scene.match, features, "test", match_filter, rectify, "fallback"
        )["summary"]

    assert calibrated(np.eye(3))["fallback"] is None
    torn = calibrated(stretch)
    assert not torn["ok"] and "spreads the matches' disparities" in torn["fallback"]


def test_row_alignment_recovers_a_known_similarity():
    rng = np.random.default_rng(3)
    base = rng.uniform([0, 0], [1000, 700], size=(200, 2))
    disparity = rng.uniform(2, 40, size=200)
    ideal_match = base - np.column_stack([disparity, np.zeros(200)])
    angle, zoom, shift = np.deg2rad(2.5), 1.01, 12.0
    centre = np.array([500.0, 350.0])
    rotation = zoom * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    match = (ideal_match - centre) @ rotation.T + centre + [0.0, shift]
    aligned_h = rectification.row_alignment(base, match, (1000, 700))
    aligned = (np.column_stack([match, np.ones(200)]) @ aligned_h.T)[:, :2]
    assert np.abs(aligned[:, 1] - base[:, 1]).max() < 1e-6
    recovered = base[:, 0] - aligned[:, 0]
    assert np.corrcoef(recovered, disparity)[0, 1] > 0.999


def test_row_alignment_recovers_a_keystone():
    """A camera turned a little sideways and down: y_b = (H_m p_m)_y, with x divided alike."""
    rng = np.random.default_rng(4)
    base = rng.uniform([0, 0], [1000, 700], size=(300, 2))
    disparity = rng.uniform(2, 40, size=300)
    ideal_match = np.column_stack([base[:, 0] - disparity, base[:, 1], np.ones(300)])
    centre = np.array([[1, 0, -500], [0, 1, -350], [0, 0, 1]], np.float64)
    turn = np.array([[1.0, -0.02, 0.0], [0.02, 1.0, 6.0], [2e-5, -1.5e-5, 1.0]])
    warp = np.linalg.inv(centre) @ np.linalg.inv(turn) @ centre  # match = warp(ideal)
    match = ideal_match @ warp.T
    match = match[:, :2] / match[:, 2:]
    aligned_h = rectification.row_alignment(base, match, (1000, 700))
    aligned = np.column_stack([match, np.ones(300)]) @ aligned_h.T
    aligned = aligned[:, :2] / aligned[:, 2:]
    assert np.abs(aligned[:, 1] - base[:, 1]).max() < 1e-6
    recovered = base[:, 0] - aligned[:, 0]
    assert np.corrcoef(recovered, disparity)[0, 1] > 0.9999
    similarity_h = rectification.row_alignment(base, match, (1000, 700), "similarity")
    rows = np.column_stack([match, np.ones(300)]) @ similarity_h.T
    assert np.abs(rows[:, 1] / rows[:, 2] - base[:, 1]).max() > 1.0, "needs the keystone"


def test_depth_targets_name_the_pairs_that_miss_them():
    """`starfx eval depth`'s summary: the worst figures per target and who misses; a NaN
    Spearman (too few pixels) misses; a target whose pairs were not scored is left out."""
    scores = {
        "motorcycle": DepthScore(1.0, 0.96, 0.08, ""),
        "motorcycle night": DepthScore(1.0, 0.91, 0.38, ""),
        "motorcycle roll +4": DepthScore(0.96, 0.95, 0.11, ""),
        "motorcycle zoom +2%": DepthScore(1.0, float("nan"), 1.0, ""),
    }
    (motorcycle,) = targets(scores)
    assert motorcycle["missed_by"] == [
        "motorcycle night",
        "motorcycle roll +4",
        "motorcycle zoom +2%",
    ]
    assert motorcycle["worst"]["coverage"] == 0.96 and motorcycle["worst"]["bad_2"] == 1.0
    assert np.isnan(motorcycle["worst"]["spearman"])
    oxford = targets(
        {"motorcycle": scores["motorcycle"], "oxford 00001": DepthScore(0.99, 0.86, 0.6, "")}
    )
    assert [row["missed_by"] for row in oxford] == [[], []], "Oxford's target has no bad-2.0 limit"


def test_the_upsampled_disparity_is_the_guided_filter_enlarged_and_any_window_of_it():
    """A window of ``UpsampledDisparity`` is that window of the whole map, and the whole map is
    what enlarging the coefficients with ``cv2.resize`` gives (NaN where the map is unknown)."""
    generator = np.random.default_rng(3)
    working = generator.random((60, 90)).astype(np.float32) * 50
    working[10:20, 30:40] = np.nan
    base = (generator.random((400, 600, 3)) * 255).astype(np.uint8)
    guide = cv2.resize(unit_luma(base), (90, 60), interpolation=cv2.INTER_AREA)
    coefficients = guided_coefficients(working, guide, 1, 1e-4)
    size = (600, 400)
    slope, offset = (cv2.resize(c, size, interpolation=cv2.INTER_LINEAR) for c in coefficients)
    expected = slope * unit_luma(base) + offset
    unknown = cv2.resize(np.isnan(working).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
    expected[unknown > 0] = np.nan
    upsampled = UpsampledDisparity(working, coefficients, base)
    whole = upsampled[:, :]
    assert np.array_equal(np.isnan(whole), np.isnan(expected)) and np.isnan(whole).any()
    assert np.nanmax(np.abs(whole - expected)) < 1e-3
    window = (slice(95, 170), slice(180, 290))
    assert np.array_equal(upsampled[window], whole[window], equal_nan=True)
