"""The paper's baselines (Fig. 8, 9) as shipped pipelines, and the stage impls they use."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import PAPER_NODES

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image
from starfx.engine.run.execution import compute_node
from starfx.stages import color, highlights, luminance

BASELINES = ("uniform-size", "random-size", "star-filter")


def _run_after_depth(pipeline_name: str, scene, demo_outputs) -> dict[str, dict]:
    """The pipeline's record and render nodes in memory, on the default's depth outputs."""
    pipeline = load_pipeline(pipeline_name)
    images = {"base": scene.base, "match": scene.match}
    outputs = {"filtering": demo_outputs["filtering"]}
    for name in ("highlights", "color", "luminance", "render"):
        node = pipeline.nodes[name]
        inputs = {
            slot: images.get(source, outputs.get(source)) for slot, source in node.inputs.items()
        }
        files = {param: read_image(path).pixels for param, path in node.files.items()}
        outputs[name] = compute_node(node, inputs, files)
    return outputs


@pytest.fixture(scope="module")
def baseline_outputs(demo_scene, demo_outputs):
    return {name: _run_after_depth(name, demo_scene, demo_outputs) for name in BASELINES}


@pytest.mark.parametrize("name", ["default", *BASELINES])
def test_every_shipped_pipeline_has_the_papers_eight_nodes(name):
    assert set(load_pipeline(name).nodes) == PAPER_NODES


def test_uniform_size_gives_every_overexposed_region_the_same_white_star(
    demo_scene, demo_outputs, baseline_outputs
):
    outputs = baseline_outputs["uniform-size"]
    records = outputs["highlights"]["records"]
    paper = demo_outputs["highlights"]
    assert len(records) == len(paper["records"]) + len(paper["rejected"]), "no Eq. 5 filter"
    assert outputs["highlights"]["rejected"] == []
    assert {c["saturation"] for c in outputs["color"]["records"]} == {0.0}
    assert len({v["luminance"] for v in outputs["luminance"]["records"]}) == 1
    # Each region's star alone on a black canvas: one and the same white pattern for all.
    render_node = load_pipeline("uniform-size").nodes["render"]
    texture = read_image(render_node.files["texture"]).pixels
    patches, totals = [], []
    for index in range(len(records)):
        one = {k: {"records": [outputs[k]["records"][index]]} for k in ("highlights", "color")}
        one["luminance"] = {"records": [outputs["luminance"]["records"][index]]}
        alone = compute_node(
            render_node, {"base": np.zeros_like(demo_scene.base), **one}, {"texture": texture}
        )["image"]
        assert np.all(alone[..., 0] == alone[..., 1]) and np.all(alone[..., 1] == alone[..., 2])
        x, y = round(records[index]["x"]), round(records[index]["y"])
        patches.append(alone[y - 30 : y + 31, x - 30 : x + 31, 0].astype(int))
        totals.append(int(alone[..., 0].sum(dtype=np.int64)))
    hot_pixels = [i for i, r in enumerate(records) if r["area_px"] == 1]
    assert len(hot_pixels) >= 2 and patches[hot_pixels[0]].max() > 200
    assert np.array_equal(patches[hot_pixels[0]], patches[hot_pixels[1]])
    # Whole stars inside the image carry the same light, at any sub-pixel centroid.
    half = render_node.params["size_fraction"] * min(demo_scene.base.shape[:2]) / 2
    height, width = demo_scene.base.shape[:2]
    inside = [
        total
        for total, r in zip(totals, records, strict=True)
        if half < r["x"] < width - half and half < r["y"] < height - half
    ]
    assert len(inside) >= 5 and max(inside) < 1.05 * min(inside)


def test_random_size_ignores_depth_but_keeps_colour(demo_scene, demo_outputs, baseline_outputs):
    outputs = baseline_outputs["random-size"]
    paper_records = demo_outputs["luminance"]["records"]
    random_records = outputs["luminance"]["records"]
    assert [r["color_class"] for r in random_records] == [r["color_class"] for r in paper_records]
    assert outputs["color"]["records"] == demo_outputs["color"]["records"]
    drawn = [r["disparity_percent"] for r in random_records]
    assert all(0.5 <= d <= 2.5 for d in drawn)
    # Depth does not drive the sizes: the random draw does not follow the true disparities.
    found = demo_outputs["highlights"]["records"]
    truth = [
        min(demo_scene.lamps, key=lambda lamp: np.hypot(lamp.x - r["x"], lamp.y - r["y"])).disparity
        for r in found
    ]
    assert abs(np.corrcoef(drawn, truth)[0, 1]) < 0.6
    again = luminance.random_size(outputs["highlights"], outputs["color"], seed=0)["records"]
    other = luminance.random_size(outputs["highlights"], outputs["color"], seed=1)["records"]
    assert again == random_records and other != random_records


def test_star_filter_pipeline_draws_four_thin_rays(demo_scene, demo_outputs, baseline_outputs):
    image = baseline_outputs["star-filter"]["render"]["image"].astype(np.int16)
    added = (image - demo_scene.base.astype(np.int16)).max(axis=2)
    nearest = max(demo_scene.lamps, key=lambda lamp: lamp.disparity)
    x, y = round(nearest.x), round(nearest.y)
    distance_px = 60
    up = added[y - distance_px, x - 6 : x + 7]
    diagonal = added[y - distance_px, x + distance_px]
    assert up.max() > 30 and np.count_nonzero(up > 0.5 * up.max()) <= 3
    assert diagonal < 0.2 * up.max(), "no rays but the four of the cross"


def test_all_overexposed_keeps_what_eq5_rejects():
    image = np.zeros((200, 400, 3), np.uint8)
    cv2.circle(image, (50, 50), 5, (255, 255, 255), -1)
    cv2.rectangle(image, (100, 40), (160, 46), (255, 255, 255), -1)
    image[150, 50] = 255
    result = highlights.all_overexposed(image)
    assert len(result["records"]) == 3 and result["rejected"] == []
    assert all("radius_px" in r for r in result["records"])
    assert len(highlights.paper(image)["records"]) == 1


def test_white_colour_and_uniform_luminance():
    found = {"records": [{"x": 1.0, "y": 1.0, "radius_px": 3.0}] * 3}
    assert {c["saturation"] for c in color.white(found)["records"]} == {0.0}
    assert [v["luminance"] for v in luminance.uniform(found, value=2.5)["records"]] == [2.5] * 3
