"""Issue 4's measured must-show: highlights, colour classes and luminance on scenes with known
lights (the synthetic street aligned and hand-held, real textures with inserted lamps)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from starfx.engine.graph.pipeline import load_pipeline
from starfx.evaluation import highlights as evaluation
from starfx.synthetic.scenes import SCENES


@pytest.fixture(scope="module")
def scenes():
    return {name: build() for name, build in SCENES.items()}


@pytest.fixture(scope="module")
def scores(scenes):
    pipeline = load_pipeline("default")
    return {name: evaluation.evaluate(pipeline, scene) for name, scene in scenes.items()}


def test_the_scenes_include_hand_held_views_and_every_kind_of_distractor(scenes, scores):
    assert {"synthetic hand-held", "motorcycle hand-held", "rocket hand-held"} <= set(scenes)
    for name, scene in scenes.items():
        assert len(scene.lamps) == 12
        assert {lamp.color_class for lamp in scene.lamps} == {"red", "yellow", "green", "others"}
        for lamp in scene.lamps:  # the core is clipped in the base view
            assert np.all(scene.base[round(lamp.y), round(lamp.x)] == 255)
        assert {"elongated", "too large", "too small"} <= set(scores[name].rejected), name


def test_recall_precision_and_colour_over_all_scenes(scores):
    total = evaluation.pooled(list(scores.values()))
    assert total["recall"] >= 0.95
    assert total["precision"] >= 0.95, "every distractor rejected"
    assert total["colour_accuracy"] >= 0.95


@pytest.mark.parametrize("name", list(SCENES))
def test_each_scene_meets_the_must_show(scores, name):
    score = scores[name]
    assert score.recall >= 0.95 and score.precision >= 0.95 and score.colour_accuracy >= 0.95
    assert score.spearman >= 0.9
    assert score.depth_fallbacks == 0
    assert score.disparity_error_px < 1.5


def test_the_truth_disparity_gives_the_truth_ranking(scenes):
    pipeline = load_pipeline("default")
    for scene in scenes.values():
        score = evaluation.evaluate(pipeline, scene, depth="truth")
        assert score.spearman >= 0.95 and score.disparity_error_px < 0.5


def test_without_any_depth_every_lamp_still_gets_a_flagged_luminance(scenes):
    pipeline = load_pipeline("default")
    for scene in scenes.values():
        outputs = evaluation.stage_outputs(pipeline, scene, depth="none")
        records = outputs["luminance"]["records"]
        assert records and all(r["depth_source"] == "monocular" for r in records)
        assert all(r["depth_fallback"] and r["luminance"] > 0 for r in records)
        assert evaluation.score(scene, outputs).spearman > 0.6


def test_the_uniform_baseline_gives_up_precision(scenes):
    """All overexposed regions get stars: the distractors count as false highlights."""
    scene = scenes["synthetic hand-held"]
    score = evaluation.evaluate(load_pipeline("uniform-size"), scene, depth="truth")
    assert score.recall == 1.0 and score.precision < 0.8


def test_starfx_eval_highlights_prints_the_table():
    done = subprocess.run(
        [sys.executable, "-m", "starfx", "eval", "highlights", "--scene", "synthetic"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    header, row, total = done.stdout.splitlines()
    assert header.split()[:5] == ["scene", "lamps", "found", "highl.", "recall"]
    assert row.split()[:4] == ["synthetic", "12", "12", "12"]
    assert total.split()[:4] == ["all", "scenes", "recall", "1.000,"]
