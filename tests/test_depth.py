"""Depth nodes on synthetic scenes with known truth across the hand-held range, the camera on
either side, other matchers and filters, and the paths where self-calibration must give up."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_in_memory

from starfx.engine.pipeline import load_pipeline
from starfx.engine.runner import run_in_memory as run_pipeline
from starfx.errors import InputError
from starfx.evaluation.depth import DEPTH_NODES, score
from starfx.stages import calibration
from starfx.synthetic import night_scene

SIZE = {"width": 900, "height": 600}


def _depth_score(base, match, truth, overrides=()):
    outputs = run_pipeline(load_pipeline("default", list(overrides)), base, match, DEPTH_NODES)
    return score(outputs["filtering"]["disparity"], truth, ""), outputs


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
    assert result.coverage > 0.97 and result.spearman > 0.9, result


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
        ["filtering.impl=wls"],
        ["filtering.fill=background"],
    ],
)
def test_other_matchers_filters_and_scales_follow_the_truth(overrides):
    scene = night_scene(**SIZE)
    result, _ = _depth_score(scene.base, scene.match, scene.disparity, overrides)
    assert result.coverage > 0.95 and result.spearman > 0.85, (overrides, result)


def test_unfilled_map_is_nan_where_unknown_and_filled_map_is_not(demo_outputs):
    from starfx.stages.filtering import fill_background

    raw = demo_outputs["disparity"]["disparity"]
    assert (
        np.isnan(raw).mean() > 0.05
        and np.isfinite(demo_outputs["filtering"]["disparity"]).mean() > 0.99
    )
    row = np.array([[5.0, np.nan, np.nan, 20.0, np.nan]], np.float32)
    assert fill_background(row).tolist() == [[5.0, 5.0, 5.0, 20.0, 20.0]]


def _flat_pair():
    image = np.full((300, 450, 3), 40, np.uint8)
    image[150:157, 220:227] = 255  # one lamp, nothing else to match
    return image, image.copy()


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
    scene = night_scene(**SIZE, roll_deg=0.0, shift_y_px=0.0, zoom=1.0)
    outputs = run_in_memory(scene.base, scene.base.copy(), DEPTH_NODES)
    assert "no parallax" in outputs["calibration"]["summary"]["fallback"]


def test_row_alignment_recovers_a_known_similarity():
    rng = np.random.default_rng(3)
    base = rng.uniform([0, 0], [1000, 700], size=(200, 2))
    disparity = rng.uniform(2, 40, size=200)
    ideal_match = base - np.column_stack([disparity, np.zeros(200)])
    angle, zoom, shift = np.deg2rad(2.5), 1.01, 12.0
    centre = np.array([500.0, 350.0])
    rotation = zoom * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    match = (ideal_match - centre) @ rotation.T + centre + [0.0, shift]
    aligned_h = calibration.row_alignment(base, match, (1000, 700))
    aligned = (np.column_stack([match, np.ones(200)]) @ aligned_h.T)[:, :2]
    assert np.abs(aligned[:, 1] - base[:, 1]).max() < 1e-6
    recovered = base[:, 0] - aligned[:, 0]
    assert np.corrcoef(recovered, disparity)[0, 1] > 0.999
