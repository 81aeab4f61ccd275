"""Depth nodes on the Middlebury motorcycle pair (ground truth shipped by scikit-image), as is
and under our own hand-held perturbations of its match view: the cases of ``starfx eval depth``.
"""

from __future__ import annotations

import numpy as np
import pytest

from starfx.engine.graph.pipeline import load_pipeline
from starfx.evaluation import depth

CASES = {case.name: case for case in depth.motorcycle_cases()}
DAYLIGHT = [name for name in CASES if name != "motorcycle night"]


@pytest.fixture(scope="module")
def filled():
    return load_pipeline("default")


@pytest.fixture(scope="module")
def unfilled():
    """The left-right checked map alone: no fill, no smaller match in its holes."""
    return load_pipeline("default", ["filtering.fill=none", "disparity.hole_pass_factor=0"])


@pytest.mark.parametrize("name", DAYLIGHT)
def test_filled_depth_meets_the_depth_targets_under_hand_held_poses(filled, name):
    """The depth issue's targets: filled everywhere, in order, and accurate after the affine
    fit (the least-squares fit is pulled by every gross error, filled ones included)."""
    result = depth.evaluate(CASES[name], filled)
    assert result.coverage >= 0.97 and result.spearman >= 0.93 and result.bad_2 <= 0.20, result


@pytest.mark.parametrize("name", DAYLIGHT)
def test_trusted_depth_is_accurate_before_filling(unfilled, name):
    """The left-right checked, smoothed map: over 4/5 of the pixels, 9 in 10 within 2 px."""
    result = depth.evaluate(CASES[name], unfilled)
    assert result.coverage > 0.8 and result.spearman > 0.96 and result.bad_2 < 0.1, result


def test_a_pair_darkened_to_night_levels(filled):
    """Below the daylight targets (Spearman 0.91, bad-2.0 0.38 measured): the open part of
    the depth issue. This keeps what is reached from sliding back."""
    result = depth.evaluate(CASES["motorcycle night"], filled)
    assert result.coverage >= 0.97 and result.spearman > 0.895 and result.bad_2 < 0.40, result


def test_the_smaller_match_fills_night_holes_and_the_result_improves(filled, unfilled):
    """At night the full-size match loses the floor; the 1/3-size match in its holes brings
    the unfilled map's coverage up by over a tenth, and the filled map gets better."""
    night = CASES["motorcycle night"]
    checked = depth.evaluate(night, unfilled)
    with_pass = depth.evaluate(night, load_pipeline("default", ["filtering.fill=none"]))
    assert with_pass.coverage > checked.coverage + 0.1, (checked, with_pass)
    without = depth.evaluate(night, load_pipeline("default", ["disparity.hole_pass_factor=0"]))
    result = depth.evaluate(night, filled)
    assert result.spearman > without.spearman and result.bad_2 < without.bad_2, (without, result)


def test_colour_matches_better_by_day_and_auto_takes_luma_on_the_noisy_night(filled):
    combined = CASES["motorcycle combined"]
    rgb = depth.evaluate(combined, filled)
    luma = depth.evaluate(combined, load_pipeline("default", ["disparity.colour=luma"]))
    assert rgb.bad_2 < luma.bad_2 - 0.02 and rgb.spearman > luma.spearman, (rgb, luma)
    for name, expected in (("motorcycle combined", "rgb"), ("motorcycle night", "luma")):
        case = CASES[name]
        outputs = depth.run_in_memory(filled, case.base, case.match, depth.DEPTH_NODES)
        assert outputs["disparity"]["summary"]["matched_on"] == expected


def test_the_match_camera_on_the_left_keeps_larger_equals_nearer(filled):
    outputs = depth.run_in_memory(
        filled,
        CASES["motorcycle match-left"].base,
        CASES["motorcycle match-left"].match,
        depth.DEPTH_NODES,
    )
    assert outputs["disparity"]["summary"]["camera_order"] == "match-left"
    assert depth.evaluate(CASES["motorcycle match-left"], filled).spearman > 0.9


def test_the_papers_hartley_calibration_scrambles_depth_order_here(filled):
    """Why align-rows is the default: on this nearly rectified pair Hartley's matching
    transform removes the depth gradient (negative rank correlation)."""
    hartley = load_pipeline("default", ["calibration.impl=hartley"])
    result = depth.evaluate(CASES["motorcycle"], hartley)
    assert result.calibration == "hartley" and result.spearman < 0.5


def test_score_is_affine_invariant_and_counts_coverage():
    truth = np.arange(100, dtype=np.float32).reshape(10, 10)
    truth[0, :5] = np.nan
    estimate = 0.5 * truth + 3.0
    estimate[9, :] = np.nan
    result = depth.score(estimate, truth, "test")
    assert result.coverage == pytest.approx(85 / 95)
    assert result.spearman == pytest.approx(1.0) and result.bad_2 == 0.0
