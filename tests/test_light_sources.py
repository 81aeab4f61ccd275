"""The light model's highlights: candidate cores, their features, the model and its fitting."""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import pytest

from starfx.engine.graph.pipeline import load_pipeline
from starfx.errors import ConfigError
from starfx.evaluation.highlights import match_lamps
from starfx.stages.light_candidates import (
    FEATURE_NAMES,
    brightness,
    candidate_cores,
    core_features,
    white_level,
)
from starfx.stages.light_model import LIGHT_MODEL, fit_logistic, load_model, source_probability
from starfx.stages.light_sources import light_sources
from starfx.stages.photometric import unsure_star
from starfx.synthetic.scenes import synthetic_scene


def night_frame() -> np.ndarray:
    """A dark frame with a white lamp, a red signal clipped in red alone, a small unclipped
    lamp of 3 px and a lit box."""
    image = np.full((200, 300, 3), 12, np.uint8)
    cv2.circle(image, (60, 60), 6, (255, 255, 255), -1)
    cv2.circle(image, (150, 60), 5, (255, 40, 30), -1)
    image[139:142, 59:62] = 230
    image[120:170, 200:260] = 250
    return cv2.GaussianBlur(image, (3, 3), 0)


def test_cores_include_one_channel_signals_and_small_unclipped_lamps():
    image = night_frame()
    peak, _, mean = brightness(image)
    labels, cores = candidate_cores(peak, white_level(peak), mean)
    found = {int(labels[y, x]) for x, y in ((60, 60), (150, 60), (60, 140), (230, 145))}
    assert 0 not in found  # every light and the box is a core
    assert len(found) == 4  # each a core of its own
    assert len(cores) == 4


def test_features_tell_size_colour_and_shape():
    image = night_frame()
    peak, low, mean = brightness(image)
    white = white_level(peak)
    labels, cores = candidate_cores(peak, white, mean)
    features, records = core_features(image, peak, low, labels, cores, white)
    assert features.shape == (4, len(FEATURE_NAMES))
    assert np.isfinite(features).all()
    by_place = {
        name: next(i for i, r in enumerate(records) if abs(r["x"] - x) < 4 and abs(r["y"] - y) < 4)
        for name, (x, y) in {"lamp": (60, 60), "signal": (150, 60), "box": (230, 145)}.items()
    }
    column = FEATURE_NAMES.index
    assert features[by_place["signal"], column("chroma")] > 0.5
    assert features[by_place["lamp"], column("chroma")] < 0.1
    rectangular = features[:, column("rectangularity")]
    assert rectangular[by_place["box"]] > rectangular[by_place["lamp"]]
    assert records[by_place["box"]]["area_px"] > 20 * records[by_place["signal"]]["area_px"]


def test_logistic_fit_separates_and_reads_features_by_name():
    rng = np.random.default_rng(0)
    features = rng.normal(size=(400, 3))
    targets = (features[:, 1] > 0).astype(float)
    model = fit_logistic(features, targets, ("a", "b", "c"), l2=0.1)
    p = source_probability(features, ("a", "b", "c"), model)
    assert ((p >= 0.5) == (targets == 1)).mean() > 0.97
    shuffled = features[:, [2, 0, 1]]
    assert np.allclose(source_probability(shuffled, ("c", "a", "b"), model), p)


def test_the_shipped_model_is_small_and_fits_the_stage():
    assert LIGHT_MODEL.stat().st_size < 1_000_000
    model = load_model()
    assert set(model["features"]) <= set(FEATURE_NAMES)
    assert len(model["weights"]) == len(model["features"]) == len(model["scale"])


def test_light_sources_find_every_lamp_of_the_synthetic_street():
    scene = synthetic_scene(hand_held_match=False)
    records = light_sources(scene.base)["records"]
    assert len(match_lamps(scene, records)) == len(scene.lamps)
    assert all(0.3 <= r["source_probability"] <= 1 for r in records)


def test_max_lights_and_spacing_bound_the_stars():
    scene = synthetic_scene(hand_held_match=False)
    outputs = light_sources(scene.base, max_lights=3, spacing_fraction=0.2)
    kept = outputs["records"]
    assert len(kept) <= 3
    spacing = 0.2 * scene.base.shape[1]
    for i, a in enumerate(kept):
        for b in kept[i + 1 :]:
            assert np.hypot(a["x"] - b["x"], a["y"] - b["y"]) >= spacing
    assert {r["reason"] for r in outputs["rejected"]} & {"beside a light", "too many"}


@pytest.mark.parametrize(
    ("highlight", "expected"),
    [
        ({"source_probability": 0.9}, 1.2),
        ({"source_probability": 0.5}, 0.12),
        ({"source_probability": 0.5, "by_hand": "on"}, 1.2),
        ({}, 1.2),  # a highlights node without the model's probability
    ],
)
def test_unsure_lights_get_small_stars(highlight, expected):
    assert unsure_star(1.2, highlight, 0.7, 0.12) == pytest.approx(expected)


def test_a_lone_shot_runs_the_light_model_where_a_pair_keeps_lights():
    pipeline = load_pipeline("default")
    lone = pipeline.for_lone_shot()
    assert pipeline.nodes["highlights"].impl == "lights"
    assert lone.nodes["highlights"].impl == "light-sources"
    assert lone.nodes["luminance"].params["unsure_luminance"] == pytest.approx(0.12)
    assert lone.nodes["render"] == pipeline.nodes["render"]
    # a variant inherits the lone changes; one that picks a node's impl keeps it for lone shots
    assert load_pipeline("star-filter").for_lone_shot().nodes["highlights"].impl == "light-sources"
    assert load_pipeline("uniform-size").for_lone_shot().nodes["highlights"].impl == (
        "all-overexposed"
    )
    assert load_pipeline("paper").lone is None
    picked = load_pipeline("default", ["highlights.impl=paper"]).for_lone_shot()
    assert picked.nodes["highlights"].impl == "paper"  # as --set asked, for lone shots too


def test_lone_changes_are_checked_as_nodes_are(tmp_path):
    variant = tmp_path / "v.yaml"
    variant.write_text("extends: default\nlone:\n  highlights:\n    params: {min_probability: 2}\n")
    with pytest.raises(ConfigError, match="min_probability"):
        load_pipeline(variant)
    variant.write_text("extends: default\nlone:\n  nowhere:\n    params: {a: 1}\n")
    with pytest.raises(ConfigError, match="lone: no node 'nowhere'"):
        load_pipeline(variant)
    variant.write_text("extends: default\nlone:\n  highlights:\n    params: {max_lights: 5}\n")
    lone = load_pipeline(variant).for_lone_shot()
    assert lone.nodes["highlights"].params["max_lights"] == 5
    assert lone.nodes["highlights"].params["min_probability"] == pytest.approx(0.2)


@pytest.mark.slow  # a whole fit: CI runs it
def test_fitting_command_reports_each_collection_left_out(tmp_path, capsys):
    from starfx.evaluation import lightmodel

    folder = tmp_path / "photos"
    folder.mkdir()
    document = {}
    for name in ("DSC0001", "llvip_0001", "0640"):
        image = night_frame()
        cv2.imwrite(str(folder / f"{name}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        document[name] = {
            "file": f"{name}.png",
            "size": [300, 200],
            "sources": [[60, 60, "lamp"], [150, 60, "signal"]],
            "non": [[230, 145, "window"]],
        }
    (folder / "labels.json").write_text(json.dumps(document))
    parser = argparse.ArgumentParser()
    lightmodel.add_arguments(parser)
    assert lightmodel.run(parser.parse_args(["--photos", str(folder)])) == 0
    printed = capsys.readouterr()
    for collection in ("llvip", "night-enhancement", "nighttime-dehaze", "synthetic"):
        assert collection in printed.out
    assert printed.err.splitlines() == [  # progress, a line a photo
        f"eval lightmodel: {number} of 3: {name}.png ..." for number, name in enumerate(document, 1)
    ]


def test_unlabelled_cores_count_as_weak_non_sources():
    from starfx.evaluation.labels import Label, PairLabels
    from starfx.evaluation.lightmodel import UNLABELLED, photo_samples

    labels = PairLabels((Label(60, 60, "lamp"),), (Label(230, 145, "window"),))
    labelled = photo_samples(night_frame(), labels, "test")
    assert sorted(labelled.kinds) == ["lamp", "window"]
    assert labelled.weights.tolist() == [1.0, 1.0]
    every = photo_samples(night_frame(), labels, "test", unlabelled=0.3)
    assert len(every.kinds) == 4  # the signal and the small lamp too, as non-sources
    weak = [kind == UNLABELLED for kind in every.kinds]
    assert every.weights[weak].tolist() == [0.3, 0.3]
    assert every.targets[weak].tolist() == [0.0, 0.0]
