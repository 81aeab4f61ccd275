"""Depth nodes on the Middlebury motorcycle pair (ground truth shipped by scikit-image), as is
and under hand-held perturbations of the match view that we make ourselves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import run_in_memory
from scipy.stats import spearmanr
from skimage import data

from starfx.engine.pipeline import load_pipeline

DEPTH_NODES = ("features", "calibration", "disparity", "filtering")


@pytest.fixture(scope="module")
def motorcycle():
    base, match, truth = data.stereo_motorcycle()
    return base, match, truth


def _hand_held(image: np.ndarray, roll_deg: float, shift_y_px: float, zoom: float) -> np.ndarray:
    height, width = image.shape[:2]
    warp = cv2.getRotationMatrix2D((width / 2, height / 2), roll_deg, zoom)
    warp[1, 2] += shift_y_px
    return cv2.warpAffine(
        image, warp, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )


def _depth(base: np.ndarray, match: np.ndarray) -> np.ndarray:
    return run_in_memory(base, match, DEPTH_NODES)["filtering"]["disparity"]


def _scores(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Coverage, Spearman rho, and bad-2.0 after a least-squares affine fit to the truth."""
    valid = np.isfinite(truth)
    known = valid & np.isfinite(estimate)
    rho = spearmanr(estimate[known], truth[known]).statistic
    design = np.column_stack([estimate[known], np.ones(known.sum())])
    fit, *_ = np.linalg.lstsq(design, truth[known], rcond=None)
    bad = float(np.mean(np.abs(design @ fit - truth[known]) > 2.0))
    return float(known.sum() / valid.sum()), float(rho), bad


@pytest.mark.parametrize(
    "roll_deg, shift_y_px, zoom",
    [(0.0, 0.0, 1.0), (0.3, 2.0, 1.0), (-0.5, -3.0, 0.995), (0.8, 3.0, 1.01), (-1.5, -6.0, 0.99)],
)
def test_disparity_follows_the_ground_truth_under_hand_held_poses(
    motorcycle, roll_deg, shift_y_px, zoom
):
    base, match, truth = motorcycle
    coverage, rho, bad = _scores(_depth(base, _hand_held(match, roll_deg, shift_y_px, zoom)), truth)
    assert coverage > 0.85 and rho > 0.93 and bad < 0.25, (coverage, rho, bad)


def test_disparity_on_a_pair_darkened_to_night_levels(motorcycle):
    base, match, truth = motorcycle
    night = [(image * 0.15).astype(np.uint8) for image in (base, match)]
    coverage, rho, bad = _scores(_depth(*night), truth)
    assert coverage > 0.85 and rho > 0.9, (coverage, rho, bad)


def test_the_papers_hartley_variant_runs_on_the_rectified_pair(motorcycle):
    """The paper's rectification runs; its depth order is the depth issue's to measure."""
    base, match, _ = motorcycle
    pipeline = load_pipeline("default", ["calibration.impl=hartley"])
    node = pipeline.nodes["calibration"]
    from starfx.stages.features import orb

    result = node.implementation.function(base, match, orb(base, match), **node.params)
    assert result["summary"]["method"] == "hartley" and result["summary"]["inliers"] > 100
