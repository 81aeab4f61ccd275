"""``starfx eval real``: star reach (rendered alone, and along rays), label matching, the JPEG
round trip, the pair layouts, a whole run on a small synthetic pair written as files with its
labels, and the lone photos of a ``labels.json`` folder: their holding rule, totals and run."""

from __future__ import annotations

import json
import sys
import types

import cv2
import numpy as np
import pytest
import yaml

from starfx.cli import main
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.run.execution import compute_node, decoded_file_values
from starfx.engine.shoot.pairs import discover_pairs
from starfx.errors import ConfigError
from starfx.evaluation import night_photos, reach, real, variations
from starfx.evaluation.labels import (
    Label,
    LabelledPair,
    PairLabels,
    load_photo_labels,
    match_labels,
    photo_source,
)
from starfx.synthetic import night_scene

HEIGHT, WIDTH = 120, 160


def cross(diff: np.ndarray, x: int, y: int, arm_x: int, arm_y: int, value: float = 40.0) -> None:
    diff[y, x - arm_x : x + arm_x + 1] = value
    diff[y - arm_y : y + arm_y + 1, x] = value


def no_clipping() -> np.ndarray:
    return np.zeros((HEIGHT, WIDTH), bool)


# --- reach ------------------------------------------------------------------------------------


def test_a_cross_reaches_as_far_as_its_longest_arm():
    diff = np.zeros((HEIGHT, WIDTH), np.float32)
    cross(diff, 80, 60, arm_x=30, arm_y=15)
    assert reach.reach_px(diff, no_clipping(), 80.0, 60.0) == pytest.approx(30.0)
    # off the pixel grid: the farthest arm pixel from the sub-pixel centre
    assert reach.reach_px(diff, no_clipping(), 80.4, 60.0) == pytest.approx(30.4)


def test_a_neighbouring_star_does_not_lend_its_reach():
    diff = np.zeros((HEIGHT, WIDTH), np.float32)
    cross(diff, 40, 60, arm_x=10, arm_y=10)
    cross(diff, 110, 60, arm_x=25, arm_y=25)  # its left arm ends at 85, the first's right at 50
    assert reach.reach_px(diff, no_clipping(), 40.0, 60.0) == pytest.approx(10.0)
    assert reach.reach_px(diff, no_clipping(), 110.0, 60.0) == pytest.approx(25.0)
    # rays that overlap join the stars into one component: what rendering alone avoids
    diff[60, 50:86] = 40.0
    assert reach.reach_px(diff, no_clipping(), 40.0, 60.0) == pytest.approx(95.0)


def test_a_diagonal_ray_is_one_8_connected_component():
    diff = np.zeros((HEIGHT, WIDTH), np.float32)
    for step in range(21):
        diff[60 + step, 80 + step] = 40.0
    assert reach.reach_px(diff, no_clipping(), 80.0, 60.0) == pytest.approx(20 * np.sqrt(2))


def test_nothing_16_levels_up_has_no_reach():
    diff = np.full((HEIGHT, WIDTH), 15.9, np.float32)
    assert reach.reach_px(diff, no_clipping(), 80.0, 60.0) == 0.0
    cross(diff, 20, 20, arm_x=5, arm_y=5)  # a star elsewhere is not this one's
    assert reach.reach_px(diff, no_clipping(), 80.0, 60.0) == 0.0
    assert reach.reach_px(diff, no_clipping(), 20.0, 20.0) == pytest.approx(5.0)


def test_a_clipped_core_of_the_base_does_not_stop_the_component():
    rows, cols = np.mgrid[:HEIGHT, :WIDTH]
    radius = np.hypot(cols - 80, rows - 60)
    diff = np.zeros((HEIGHT, WIDTH), np.float32)
    cross(diff, 80, 60, arm_x=30, arm_y=30, value=50.0)
    diff[radius <= 6] = 0.0  # the base is already at full scale there: the star adds nothing
    core = radius <= 6.5
    assert reach.reach_px(diff, core, 80.0, 60.0) == pytest.approx(30.0)
    assert reach.reach_px(diff, no_clipping(), 80.0, 60.0) == 0.0


def test_a_halo_clipped_in_red_and_green_bridges_to_the_rays():
    """A sodium lamp: white core, a halo with red and green clipped that the yellow star cannot
    raise by 16 levels, the rays beyond it."""
    rows, cols = np.mgrid[:HEIGHT, :WIDTH]
    radius = np.hypot(cols - 80, rows - 60)
    base = np.full((HEIGHT, WIDTH, 3), 30, np.uint8)
    base[radius <= 12] = (255, 255, 90)
    base[radius <= 5] = 255
    diff = np.zeros((HEIGHT, WIDTH), np.float32)
    cross(diff, 80, 60, arm_x=35, arm_y=20, value=30.0)
    diff[radius <= 12] = 5.0  # only the blue channel has room, and the star adds little blue
    assert reach.reach_px(diff, reach.clipped(base), 80.0, 60.0) == pytest.approx(35.0)


def test_raised_levels_and_clipping_in_every_pixel_type():
    base8 = np.full((4, 4, 3), 100, np.uint8)
    star8 = base8.copy()
    star8[1, 1] = (100, 130, 110)
    assert reach.raise_levels(star8, base8)[1, 1] == pytest.approx(30.0)
    base16 = base8.astype(np.uint16) * 257
    star16 = base16.copy()
    star16[1, 1, 2] += 20 * 257
    assert reach.raise_levels(star16, base16)[1, 1] == pytest.approx(20.0)
    assert reach.raise_levels(star16, base16)[0, 0] == 0.0
    base_float = np.full((4, 4, 3), 0.2, np.float32)
    star_float = base_float.copy()
    star_float[2, 2, 0] = 0.3
    assert reach.raise_levels(star_float, base_float)[2, 2] == pytest.approx(25.5, abs=1e-3)
    base16[0, 0] = (64250, 0, 0)  # 250/255 of full scale is 64250.0
    base16[0, 1] = (64249, 64249, 64249)
    assert reach.clipped(base16)[0, 0] and not reach.clipped(base16)[0, 1]
    base8[0, 0] = (255, 255, 60)  # a sodium halo: red and green clipped
    base8[0, 1] = (249, 249, 249)
    assert reach.clipped(base8)[0, 0] and not reach.clipped(base8)[0, 1]
    assert not reach.clipped(base8)[3, 3]


# --- reach along rays (lone photos) -----------------------------------------------------------


def flat_star(arm_px: int, centre=(81, 61), core_radius: float = 0.0):
    """A flat photo at 30 levels and its result with a star of four arms ``arm_px`` long
    (raised by 40 levels); within ``core_radius`` the photo is clipped white and the result
    the same (a star cannot raise it). The difference D and the photo's clipped components."""
    x, y = centre
    photo = np.full((HEIGHT, WIDTH, 3), 30, np.uint8)
    result = photo.copy()
    result[y, x - arm_px : x + arm_px + 1] += 40
    result[y - arm_px : y + arm_px + 1, x] += 40
    rows, cols = np.mgrid[:HEIGHT, :WIDTH]
    disc = np.hypot(cols - x, rows - y) <= core_radius
    photo[disc] = result[disc] = 255
    difference = reach.raise_levels(result, photo)
    return difference, reach.clipped_components(reach.clipped(photo))


def test_a_drawn_star_reaches_as_far_as_its_arms_along_the_rays():
    # the centre and arms put every arm's end on an odd pixel: the half-step sample past an
    # end rounds (to even) onto the next pixel, not back onto the end's own
    difference, components = flat_star(30)
    assert reach.ray_reach_px(difference, components, 81, 61) == 30.0
    difference, components = flat_star(20)
    assert reach.ray_reach_px(difference, components, 81, 61) == 20.0
    assert reach.ray_reach_px(difference, components, 81, 61) / WIDTH == 0.125
    nothing = np.zeros((HEIGHT, WIDTH), np.float32)
    assert reach.ray_reach_px(nothing, components, 81, 61) == 0.0


def test_a_raised_pixel_beyond_a_gap_does_not_count():
    difference, components = flat_star(20)
    difference[61, 102:104] = 0.0  # a 2 px gap after the right arm's end at 101
    difference[61, 104:140] = 40.0  # raised again beyond it, farther than any arm
    assert reach.ray_reach_px(difference, components, 81, 61) == 20.0
    difference[61, 102:104] = 15.9  # under 16 levels is a gap too
    assert reach.ray_reach_px(difference, components, 81, 61) == 20.0
    difference[61, 102:104] = 16.0
    assert reach.ray_reach_px(difference, components, 81, 61) == 58.0


def test_the_light_s_clipped_core_is_skipped_but_not_counted():
    difference, components = flat_star(24, core_radius=6.0)
    assert difference[61, 81] == 0.0, "the core cannot be raised"
    assert reach.ray_reach_px(difference, components, 81, 61) == 24.0
    # without the core the first sample is neither raised nor core: the ray stops at once
    unclipped = np.zeros_like(components)
    assert reach.ray_reach_px(difference, unclipped, 81, 61) == 0.0
    # a core that is raised (its blue not clipped, say) is still no reach
    raised_core = np.where(components > 0, 40.0, 0.0).astype(np.float32)
    assert reach.ray_reach_px(raised_core, components, 81, 61) == 0.0
    # the core is the clipped component within 2 px of the label (a square), not farther: from
    # 8 px below the centre (the disc's edge 2 px up) the ray up runs through it to the top
    # end (row 37); from 9 px below the disc stops it, and the arm down (to row 85) is longest
    assert reach.ray_reach_px(difference, components, 81, 61 + 8) == 32.0
    assert reach.ray_reach_px(difference, components, 81, 61 + 9) == 15.0


def test_another_light_s_clipped_core_stops_the_ray():
    difference = np.zeros((HEIGHT, WIDTH), np.float32)
    difference[61, 81:112] = 40.0  # one arm, to the right, 30 px
    clipped = np.zeros((HEIGHT, WIDTH), bool)
    assert reach.ray_reach_px(difference, reach.clipped_components(clipped), 81, 61) == 30.0
    clipped[55:68, 102:108] = True  # another lamp across it, which the star cannot raise
    difference[55:68, 102:108] = 0.0
    assert reach.ray_reach_px(difference, reach.clipped_components(clipped), 81, 61) == 20.0


# --- labels against stars ---------------------------------------------------------------------


def test_a_label_takes_the_nearest_star_within_its_radius_once():
    labels = [Label(10, 10, "street-lamp", 5), Label(13, 10, "glint", 5)]
    stars = [(12.0, 10.0), (30.0, 30.0)]
    # the star is 1 px from the second label, 2 px from the first: the second takes it
    assert match_labels(labels, stars) == {1: 0}
    stars = [(12.0, 10.0), (8.0, 10.0), (30.0, 30.0)]
    assert match_labels(labels, stars) == {1: 0, 0: 1}
    assert match_labels([Label(10, 10, "street-lamp", 3)], [(14.0, 10.0)]) == {}
    assert match_labels([Label(10, 10, "street-lamp", 5)], [(14.0, 10.0)]) == {0: 0}


def test_a_label_without_a_star_has_no_reach_and_its_rejection_is_named():
    labels = PairLabels(
        lights=(Label(50, 50, "street-lamp"), Label(100, 20, "signal")),
        non_sources=(Label(200, 80, "glint", 4),),
    )
    stars = [reach.Star(51, 50, 2.0, 0.05, 0.06), reach.Star(150, 150, 1.0, 0.03, 0.03)]
    # a long streak: its centroid far from the label, its bounding box over it
    rejected = [
        {"x": 180.0, "y": 80.0, "bbox": [150, 79, 60, 3], "reason": "elongated"},
        {"x": 103.0, "y": 20.0, "bbox": [102, 19, 3, 3], "reason": "too small"},
    ]
    row = real.score(labels, stars, rejected, 320)
    reaches = [label["reach"] for label in row["labels"]]
    assert reaches == [0.05, 0.0, 0.0]
    assert [label["rejected"] for label in row["labels"]] == [None, "too small", "elongated"]
    assert row["visible"] == 1 and row["visible_share"] == 0.5
    assert row["median_light_reach"] == pytest.approx(0.025)
    assert row["strongest_reach"] == 0.05 and row["stars"] == 2
    assert row["met"] == {"visible_share": False, "non_source_ratio": True, "strongest_reach": True}
    assert [star["x"] for star in row["unlabelled_stars"]] == [150]


def test_the_targets_name_the_rows_that_miss_them():
    def row(name, share, ratio, strongest):
        figures = {"visible_share": share, "non_source_ratio": ratio, "strongest_reach": strongest}
        met = {target.key: target.holds(figures[target.key]) for target in real.TARGETS}
        return {"name": name, "encoding": "png", **figures, "met": met}

    rows = [row("a", 1.0, 0.2, 0.05), row("b", 0.8, 0.7, 0.03), row("c", float("nan"), 0, 0.1)]
    rows.append({"name": "d", "encoding": "jpeg", "error": "damaged"})
    summary = {target["figure"]: target for target in real.targets(rows)}
    assert summary["visible_share"]["worst"] == 0.8
    assert summary["visible_share"]["missed_by"] == ["b png", "d jpeg"]
    assert summary["non_source_ratio"]["worst"] == 0.7
    assert summary["strongest_reach"]["missed_by"] == ["b png", "d jpeg"]
    assert summary["strongest_reach"]["worst"] == 0.03


def test_a_star_rendered_alone_is_that_star_only():
    pipeline = load_pipeline("default")
    node = reach.render_node(pipeline)
    base = np.full((240, 320, 3), 20, np.uint8)
    records = [{"x": 80.0, "y": 60.0}, {"x": 240.0, "y": 180.0}]
    colour = [{"hue_deg": 40.0, "saturation": 0.6}] * 2
    inputs = {
        "base": base,
        "highlights": {"records": records, "rejected": []},
        "color": {"records": colour},
        "luminance": {"records": [{"luminance": 1.0}, {"luminance": 1.0}]},
    }
    files = decoded_file_values(node)
    first = reach.raise_levels(reach.render_alone(node, inputs, files, 0), base)
    second = reach.raise_levels(reach.render_alone(node, inputs, files, 1), base)
    assert first[60, 80] > 100 and first[180, 240] == 0
    assert second[180, 240] > 100 and second[60, 80] == 0
    assert len(inputs["highlights"]["records"]) == 2, "the inputs are not changed"
    both = reach.raise_levels(compute_node(node, inputs, files)["image"], base)
    assert np.array_equal(both >= 16, (first >= 16) | (second >= 16))


# --- images and pairs -------------------------------------------------------------------------


def test_the_jpeg_round_trip_keeps_shape_colour_and_gives_uint8():
    image = np.zeros((240, 320, 3), np.uint8)
    image[:, :, 1] = np.linspace(0, 200, 320, dtype=np.uint8)[None, :]
    image[100:140, 100:160] = (230, 20, 10)  # red
    trip = real.jpeg_round_trip(image)
    assert trip.shape == image.shape and trip.dtype == np.uint8
    red = trip[110:130, 110:150].reshape(-1, 3).mean(axis=0)
    assert red[0] > 200 and red[2] < 40, "RGB, not BGR"
    assert np.abs(trip.astype(int) - image).mean() < 3
    assert not np.array_equal(trip, image), "it was encoded"
    trip16 = real.jpeg_round_trip(image.astype(np.uint16) * 257)
    assert trip16.dtype == np.uint8 and trip16.shape == image.shape
    assert np.abs(trip16.astype(int) - image).mean() < 3


def write_rgb(path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def test_the_left_right_layout_and_the_suffix_layout_are_found(tmp_path):
    image = np.zeros((8, 8, 3), np.uint8)
    oxford = tmp_path / "oxford"
    for name in ("00001", "00094"):
        write_rgb(oxford / "left" / f"{name}.png", image)
        write_rgb(oxford / "right" / f"{name}.png", image)
    write_rgb(oxford / "left" / "00500.png", image)  # no right image: no pair
    (oxford / "disp_gt").mkdir()
    suffixed = tmp_path / "suffixed"
    write_rgb(suffixed / "street_L.png", image)
    write_rgb(suffixed / "street_R.png", image)
    pairs = discover_pairs([oxford, suffixed], lone_shots=False).pairs
    assert [pair.name for pair in pairs] == ["00001", "00094", "street"]
    assert pairs[1].base == oxford / "left" / "00094.png"
    assert pairs[1].match == oxford / "right" / "00094.png"
    assert pairs[2].base.name == "street_L.png" and pairs[2].match.name == "street_R.png"


def test_a_missing_folder_is_a_one_line_config_error(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    with pytest.raises(ConfigError, match="nowhere") as error:
        discover_pairs([missing])
    assert "\n" not in str(error.value)
    assert main(["eval", "real", "--no-synthetic", str(missing)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and str(missing) in message


# --- whole runs -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """A small synthetic street written as street_L.png/street_R.png, with its lamps labelled
    and a non-source on a hot pixel (which the highlights stage rejects as too small)."""
    scene = night_scene(600, 400)  # the smallest size its lamp layout fits is about this
    folder = tmp_path_factory.mktemp("street")
    write_rgb(folder / "pairs" / "street_L.png", scene.base)
    write_rgb(folder / "pairs" / "street_R.png", scene.match)
    lights = [
        {"x": float(lamp.x), "y": float(lamp.y), "kind": "street-lamp"} for lamp in scene.lamps
    ]
    hot_pixel = {"x": int(0.79 * 600), "y": int(0.04 * 400), "kind": "other", "radius_px": 3}
    document = {
        "description": "test",
        "pairs": {"street": {"lights": lights, "non_sources": [hot_pixel]}},
    }
    (folder / "labels.yaml").write_text(yaml.safe_dump(document))
    return scene, folder


def test_a_run_on_a_labelled_pair_measures_every_label(street, tmp_path, capsys):
    scene, folder = street
    out, saved = tmp_path / "real.json", tmp_path / "saved"
    argv = [
        "eval",
        "real",
        "--no-synthetic",
        str(folder / "pairs"),
        "--labels",
        str(folder / "labels.yaml"),
        "--json",
        str(out),
        "--save",
        str(saved),
    ]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "eval real: street png" in captured.err and "eval real: street jpeg" in captured.err
    document = json.loads(out.read_text())
    rows = {row["encoding"]: row for row in document["rows"]}
    assert set(rows) == {"png", "jpeg"} and all(row["name"] == "street" for row in rows.values())
    assert [target["figure"] for target in document["targets"]] == [
        "visible_share",
        "non_source_ratio",
        "strongest_reach",
    ]
    for row in rows.values():
        assert row["width"] == 600 and row["lights"] == len(scene.lamps)
        assert 0 <= row["visible"] <= row["lights"]
        assert set(row["met"]) == {"visible_share", "non_source_ratio", "strongest_reach"}
        assert len(row["labels"]) == len(scene.lamps) + 1
        for label in row["labels"]:
            assert {
                "role",
                "kind",
                "x",
                "y",
                "star_x",
                "star_y",
                "luminance",
                "reach",
                "reach_composite",
                "rejected",
            } <= set(label)
            assert 0.0 <= label["reach"] <= 1.0 and 0.0 <= label["reach_composite"] <= 1.0
            # the composite adds every other star's light to this one's
            assert label["reach_composite"] >= label["reach"] - 1e-9
        assert 0.0 <= row["strongest_reach"] <= 1.0
        picture = cv2.imread(str(saved / f"street-{row['encoding']}.png"))
        assert picture.shape == scene.base.shape
    png = rows["png"]
    lamps = [label for label in png["labels"] if label["role"] == "light"]
    starred = [label for label in lamps if label["star_x"] is not None]
    assert len(starred) >= 10, "the lamps of the png pair get their stars"
    assert all(label["luminance"] > 0 for label in starred)
    assert sum(label["reach"] > 0 for label in starred) >= 10
    assert max(label["reach"] for label in starred) == png["strongest_reach"] > 0.02
    hot = png["labels"][-1]
    assert hot["role"] == "non-source" and hot["star_x"] is None and hot["reach"] == 0.0
    assert hot["rejected"] == "too small"
    assert "street           png" in captured.out and "met" in captured.out


def test_check_fails_when_a_non_source_gets_a_light_s_star(street, tmp_path):
    scene, folder = street
    brightest = max(range(len(scene.lamps)), key=lambda i: scene.lamps[i].disparity)
    lamps = [
        {"x": float(lamp.x), "y": float(lamp.y), "kind": "street-lamp"} for lamp in scene.lamps
    ]
    lamp = scene.lamps[brightest]
    wrong = {"x": float(lamp.x), "y": float(lamp.y), "kind": "glint"}
    del lamps[brightest]
    labels = tmp_path / "labels.yaml"
    labels.write_text(
        yaml.safe_dump({"pairs": {"street": {"lights": lamps, "non_sources": [wrong]}}})
    )
    out = tmp_path / "real.json"
    argv = [
        "eval",
        "real",
        "--no-synthetic",
        str(folder / "pairs"),
        "--labels",
        str(labels),
        "--encoding",
        "png",
        "--json",
        str(out),
    ]
    assert main(argv) == 0, "a measurement"
    assert main([*argv, "--check"]) == 1
    (row,) = json.loads(out.read_text())["rows"]
    assert row["max_non_source_kind"] == "glint" and row["met"]["non_source_ratio"] is False
    assert row["max_non_source_reach"] > 0.5 * row["median_light_reach"]


def tiny_pair() -> LabelledPair:
    """320 x 240: two clipped lamps with a warm glow on a dark noisy street, the match view
    shifted 6 px; and a dim patch labelled as a non-source."""
    rng = np.random.default_rng(3)
    rows, cols = np.mgrid[:240, :320]
    views = []
    for shift in (0, 6):
        image = rng.normal(18, 3, (240, 320, 3)).clip(0, 255)
        image[150:, :] += 15  # a road below the kerb
        for x, y in ((80 - shift, 60), (230 - shift, 90)):
            distance = np.hypot(cols - x, rows - y)
            glow = 200 * np.exp(-np.maximum(distance - 4, 0) / 3)[:, :, None]
            image += glow * np.array([1.0, 0.75, 0.3])
            image[distance <= 4] = 255
        image[200:204, 40:44] = 90
        views.append(image.clip(0, 255).astype(np.uint8))
    lamps = (Label(80, 60, "street-lamp"), Label(230, 90, "wall-lamp"))
    return LabelledPair("tiny", views[0], views[1], PairLabels(lamps, (Label(41, 201, "sign"),)))


def test_without_folders_the_synthetic_scenes_run(monkeypatch, tmp_path, capsys):
    module = types.ModuleType("starfx.synthetic.distractors")
    module.DISTRACTOR_SCENES = {"tiny": tiny_pair}
    monkeypatch.setitem(sys.modules, "starfx.synthetic.distractors", module)
    out = tmp_path / "real.json"
    assert main(["eval", "real", "--encoding", "png", "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert (row["name"], row["encoding"], row["lights"]) == ("tiny", "png", 2)
    assert row["stars"] >= 2
    assert all(label["reach"] > 0 for label in row["labels"][:2])
    assert row["labels"][2]["reach"] == 0.0
    assert main(["eval", "real", "--no-synthetic"]) == 2
    assert "nothing to evaluate" in capsys.readouterr().err


def test_a_scene_that_cannot_be_built_is_a_failed_row_that_misses_every_target(
    monkeypatch, tmp_path, capsys
):
    def broken() -> LabelledPair:
        raise ValueError("no room for the lamps\nsecond line")

    module = types.ModuleType("starfx.synthetic.distractors")
    module.DISTRACTOR_SCENES = {"broken": broken, "tiny": tiny_pair}
    monkeypatch.setitem(sys.modules, "starfx.synthetic.distractors", module)
    out = tmp_path / "real.json"
    argv = ["eval", "real", "--encoding", "png", "--json", str(out), "--check"]
    assert main(argv) == 1
    assert (
        "broken           png  failed: ValueError: no room for the lamps" in capsys.readouterr().out
    )
    document = json.loads(out.read_text())
    assert [row["name"] for row in document["rows"]] == ["broken", "tiny"]
    assert all("broken png" in target["missed_by"] for target in document["targets"])


def test_without_the_distractors_module_synthetic_scenes_are_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "starfx.synthetic.distractors", None)
    with pytest.raises(ConfigError, match="--no-synthetic"):
        real.synthetic_cases()


# --- variations -------------------------------------------------------------------------------


def test_variations_move_the_labels_with_the_images():
    pair = tiny_pair()
    larger = variations.scaled(pair, 2.0)
    assert larger.base.shape == (2 * pair.base.shape[0], 2 * pair.base.shape[1], 3)
    assert larger.match.dtype == pair.match.dtype
    lamp, bigger = pair.labels.lights[1], larger.labels.lights[1]
    assert (bigger.x, bigger.y, bigger.radius_px, bigger.kind) == (
        2 * lamp.x,
        2 * lamp.y,
        2 * lamp.radius_px,
        lamp.kind,
    )
    # a lamp's clipped core stays under its label in the smaller pair
    smaller = variations.scaled(pair, 0.6)
    label = smaller.labels.lights[0]
    assert smaller.base[round(label.y), round(label.x)].min() >= 250
    brighter = variations.exposed(pair)
    assert brighter.labels == pair.labels and brighter.base.max() == 255
    assert (brighter.base >= pair.base).all() and (brighter.base > pair.base).any()
    noisier = variations.noisier(pair)
    assert np.array_equal(noisier.base, variations.noisier(pair).base), "seeded"
    assert 3.0 < np.std(noisier.base.astype(float) - pair.base) < 7.0
    held = variations.hand_held(pair)
    assert np.array_equal(held.base, pair.base) and not np.array_equal(held.match, pair.match)


def test_vary_adds_a_row_per_variation_named_after_it(monkeypatch, tmp_path):
    module = types.ModuleType("starfx.synthetic.distractors")
    module.DISTRACTOR_SCENES = {"tiny": tiny_pair}
    monkeypatch.setitem(sys.modules, "starfx.synthetic.distractors", module)
    out = tmp_path / "real.json"
    argv = ["eval", "real", "--encoding", "png", "--vary", "larger", "--vary", "hand-held"]
    assert main([*argv, "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [row["name"] for row in rows] == ["tiny", "tiny larger", "tiny hand-held"]
    assert [row["width"] for row in rows] == [320, 2 * 320, 320]
    assert all(row["lights"] == 2 and row["stars"] >= 2 for row in rows)
    assert main(["eval", "real", "--encoding", "png", "--vary", "all", "--json", str(out)]) == 0
    names = [row["name"] for row in json.loads(out.read_text())["rows"]]
    assert names == ["tiny", *(f"tiny {name}" for name in variations.VARIATIONS)]


# --- lone photos ------------------------------------------------------------------------------


def test_the_development_set_s_photos_are_named_by_their_collection():
    assert photo_source("DSC00701.JPG") == "night-enhancement"
    assert photo_source("DSC01713") == "night-enhancement"
    assert photo_source("038_real_B.png") == "nighttime-dehaze"
    assert photo_source("37021269170_7bc5e8905e_b_real_B.png") == "nighttime-dehaze"
    assert photo_source("0640.jpg") == "nighttime-dehaze"
    assert photo_source("15007930006_f5475f5ef1_b.jpg") == "nighttime-dehaze"
    assert photo_source("llvip_190001.jpg") == "llvip"
    assert photo_source("IMG_0412.JPG") == "other"
    assert photo_source("06400.jpg") == "other"


def photo_labels(sources=(), non=()) -> PairLabels:
    return PairLabels(
        tuple(Label(10.0 * i, 0.0, kind, 5.0) for i, kind in enumerate(sources)),
        tuple(Label(10.0 * i, 50.0, kind, 5.0) for i, kind in enumerate(non)),
    )


def test_a_photo_holds_with_90_percent_of_its_sources_visible_and_no_non_source_starred():
    ten = photo_labels(["lamp"] * 10, ["glint", "sign"])
    # 9 of 10 visible (median 0.03); non-sources at half the median or under are not starred
    reaches = [0.03] * 9 + [0.01, 0.015, 0.014]
    row = night_photos.score_photo(ten, reaches, [], [])
    assert (row["visible"], row["starred"], row["holds"]) == (9, 0, True)
    assert row["median_source_reach"] == 0.03
    assert [label["starred"] for label in row["labels"][10:]] == [False, False]
    row = night_photos.score_photo(ten, [0.03] * 8 + [0.01] * 2 + [0.0, 0.0], [], [])
    assert (row["visible"], row["holds"]) == (8, False)
    # a non-source visible and over half the median is starred: the photo does not hold
    row = night_photos.score_photo(ten, [0.03] * 10 + [0.0151, 0.0], [], [])
    assert (row["starred"], row["holds"]) == (1, False)
    # visible but under half a large median: not starred
    row = night_photos.score_photo(ten, [0.1] * 10 + [0.04, 0.0], [], [])
    assert (row["starred"], row["holds"]) == (0, True)
    # without sources any visible star on a label is one too many
    none = photo_labels([], ["surface", "window"])
    row = night_photos.score_photo(none, [0.0149, 0.0], [], [])
    assert (row["sources"], row["starred"], row["holds"]) == (0, 0, True)
    assert np.isnan(row["median_source_reach"])
    row = night_photos.score_photo(none, [0.015, 0.0], [], [])
    assert (row["starred"], row["holds"]) == (1, False)


def test_a_photo_label_names_its_highlight_and_the_rejection_under_it():
    two = photo_labels(["lamp", "signal"], ["glint"])  # at (0, 0), (10, 0); (0, 50)
    records = [{"x": 12.0, "y": 1.0}, {"x": 30.0, "y": 30.0}]
    rejected = [{"x": 1.0, "y": 52.0, "bbox": [0, 51, 3, 3], "reason": "too small"}]
    row = night_photos.score_photo(two, [0.0, 0.02, 0.0], records, rejected)
    assert [label["highlight"] for label in row["labels"]] == [None, [12.0, 1.0], None]
    assert [label["rejected"] for label in row["labels"]] == [None, None, "too small"]
    assert [label["role"] for label in row["labels"]] == ["source", "source", "non-source"]
    assert [label["kind"] for label in row["labels"]] == ["lamp", "signal", "glint"]


def test_the_totals_sum_the_photos_by_kind_and_by_collection():
    def row(name, source, sources, non, reaches):
        figures = night_photos.score_photo(photo_labels(sources, non), reaches, [], [])
        return {"name": name, "source": source, "encoding": "png", **figures}

    rows = [
        row("a", "llvip", ["lamp", "signal"], ["glint"], [0.05, 0.05, 0.0]),  # holds
        row("b", "llvip", ["lamp", "bulb"], ["glint", "sign"], [0.05, 0.0, 0.04, 0.0]),
        row("c", "night-enhancement", [], ["surface"], [0.0]),  # holds
        {"name": "d", "source": "night-enhancement", "encoding": "png", "error": "damaged"},
    ]
    total = night_photos.totals(rows)
    assert (total["photos"], total["holding"], total["holding_share"]) == (4, 2, 0.5)
    assert (total["sources"], total["visible"], total["visible_share"]) == (4, 3, 0.75)
    assert (total["non_sources"], total["starred"], total["starred_share"]) == (4, 1, 0.25)
    assert total["failed"] == ["d"]
    assert total["by_kind"]["source"] == {
        "bulb": {"labels": 1, "visible": 0, "share": 0.0},
        "lamp": {"labels": 2, "visible": 2, "share": 1.0},
        "signal": {"labels": 1, "visible": 1, "share": 1.0},
    }
    assert total["by_kind"]["non-source"]["glint"] == {"labels": 2, "starred": 1, "share": 0.5}
    assert total["by_kind"]["non-source"]["surface"]["starred"] == 0
    llvip, night = total["by_source"]["llvip"], total["by_source"]["night-enhancement"]
    assert (llvip["photos"], llvip["holding"], llvip["visible_share"]) == (2, 1, 0.75)
    assert (night["photos"], night["holding"], night["sources"]) == (2, 1, 0)
    assert np.isnan(night["visible_share"])
    met = {t.key: t.holds(total[t.key]) for t in real.PHOTO_TARGETS}
    assert met == {"visible_share": False, "starred_share": False, "holding_share": False}


@pytest.fixture(scope="module")
def photo_folder(tmp_path_factory):
    """A folder with labels.json and one made-up night photo, 320 x 240: three clipped lamps
    (a white one) with a glow, a lit panel and a dark corner as non-sources; and a photo
    without sources, one dark frame."""
    folder = tmp_path_factory.mktemp("photos")
    rng = np.random.default_rng(5)
    photo = rng.normal(20, 2, (240, 320, 3)).clip(0, 255)
    lamps = [(80, 60, 5, (255, 220, 150)), (240, 70, 4, (255, 255, 255)), (160, 150, 6, (255,) * 3)]
    for x, y, radius, colour in lamps:  # each a clipped core in its lens glare
        light = np.zeros_like(photo)
        cv2.circle(light, (x, y), radius, colour, -1, cv2.LINE_AA)
        photo += light + 3.0 * cv2.GaussianBlur(light, (0, 0), 2.0 * radius)
    photo = photo.clip(0, 255).astype(np.uint8)
    photo[200:230, 20:60] = (120, 120, 110)
    write_rgb(folder / "DSC00001.png", photo)
    write_rgb(folder / "llvip_000001.png", np.full((240, 320, 3), 12, np.uint8))
    document = {
        "DSC00001": {
            "file": "DSC00001.png",
            "size": [320, 240],
            "sources": [[x, y, "lamp"] for x, y, _, _ in lamps],
            "non": [[40, 215, "surface"], [300, 220, "glint"]],
        },
        "llvip_000001": {"file": "llvip_000001.png", "size": [320, 240], "non": [[5, 5, "sign"]]},
    }
    (folder / "labels.json").write_text(json.dumps(document))
    return folder


def test_a_run_on_labelled_photos_measures_every_label_per_encoding(photo_folder, tmp_path, capsys):
    out, saved = tmp_path / "real.json", tmp_path / "saved"
    argv = ["eval", "real", "--no-synthetic", "--photos", str(photo_folder), "--json", str(out)]
    assert main([*argv, "--save", str(saved)]) == 0
    captured = capsys.readouterr()
    assert "eval real: DSC00001 jpeg" in captured.err
    document = json.loads(out.read_text())
    assert "rows" not in document, "no pairs ran"
    photos = document["photos"]
    assert [(row["name"], row["encoding"]) for row in photos["rows"]] == [
        ("DSC00001", "png"),
        ("DSC00001", "jpeg"),
        ("llvip_000001", "png"),
        ("llvip_000001", "jpeg"),
    ]
    for row in photos["rows"]:
        assert row["width"] == 320 and row["file"].endswith(".png")
        assert row["holds"] == night_photos.holds(row["sources"], row["visible"], row["starred"])
        assert all(0.0 <= label["reach"] <= 1.0 for label in row["labels"])
        assert cv2.imread(str(saved / f"{row['name']}-{row['encoding']}.png")).shape == (
            240,
            320,
            3,
        )
    png = photos["rows"][0]
    assert (png["source"], png["sources"], png["non_sources"]) == ("night-enhancement", 3, 2)
    white = png["labels"][1]
    assert white["highlight"] is not None and white["reach"] >= 0.015, "a lone white lamp shows"
    assert [label["reach"] for label in png["labels"][3:]] == [0.0, 0.0], "nothing lit there"
    dark = photos["rows"][2]
    assert (dark["source"], dark["sources"], dark["starred"], dark["holds"]) == (
        "llvip",
        0,
        0,
        True,
    )
    totals = {total["encoding"]: total for total in photos["totals"]}
    for encoding, total in totals.items():
        rows = [row for row in photos["rows"] if row["encoding"] == encoding]
        assert total["photos"] == 2 and total["sources"] == 3 and total["non_sources"] == 3
        assert total["visible"] == sum(row["visible"] for row in rows)
        assert total["holding"] == sum(row["holds"] for row in rows)
        assert set(total["by_source"]) == {"llvip", "night-enhancement"}
        assert set(total["met"]) == {"visible_share", "starred_share", "holding_share"}
    assert [target["figure"] for target in photos["targets"]] == [
        "visible_share",
        "starred_share",
        "holding_share",
    ]
    assert "sources visible by kind, png: lamp" in captured.out
    assert "share of photos that hold >= 0.8" in captured.out
    missed = any(target["missed_by"] for target in photos["targets"])
    assert main([*argv, "--check"]) == (1 if missed else 0)


def test_a_photo_not_the_size_it_was_labelled_at_is_a_failed_row(photo_folder, tmp_path, capsys):
    folder = tmp_path / "photos"
    folder.mkdir()
    write_rgb(folder / "DSC00001.png", cv2.imread(str(photo_folder / "DSC00001.png"))[:200])
    document = {"DSC00001": {"file": "DSC00001.png", "size": [320, 240], "sources": []}}
    (folder / "labels.json").write_text(json.dumps(document))
    out = tmp_path / "real.json"
    argv = ["eval", "real", "--no-synthetic", "--photos", str(folder), "--encoding", "png"]
    assert main([*argv, "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["photos"]["rows"]
    assert "320 x 200 px, labelled at 320 x 240" in row["error"]
    assert "failed: " in capsys.readouterr().out
    assert main([*argv, "--check"]) == 1


def test_a_malformed_photo_label_names_the_file_the_photo_and_the_entry(tmp_path):
    document = {"a": {"file": "a.png", "size": [8, 8], "sources": [[1, 2, "lamp"], [3, 4, "sun"]]}}
    (tmp_path / "labels.json").write_text(json.dumps(document))
    with pytest.raises(ConfigError, match=r"labels.json: photo 'a', sources\[1\]: kind 'sun'"):
        load_photo_labels(tmp_path)
    document["a"]["sources"] = [[1, "lamp"]]
    (tmp_path / "labels.json").write_text(json.dumps(document))
    with pytest.raises(ConfigError, match=r"sources\[0\]: must be \[x, y, kind\]"):
        load_photo_labels(tmp_path)
    (photo,) = load_photo_labels(
        _labelled(tmp_path / "ok", {"b": {"file": "b.png", "size": [8, 8]}})
    )
    assert (photo.name, photo.size, photo.labels.lights, photo.source) == ("b", (8, 8), (), "other")


def _labelled(folder, document):
    folder.mkdir()
    (folder / "labels.json").write_text(json.dumps(document))
    return folder


def test_an_absent_photo_folder_is_skipped_with_a_one_line_note(monkeypatch, tmp_path, capsys):
    module = types.ModuleType("starfx.synthetic.distractors")
    module.DISTRACTOR_SCENES = {"tiny": tiny_pair}
    monkeypatch.setitem(sys.modules, "starfx.synthetic.distractors", module)
    missing, out = tmp_path / "night-photos", tmp_path / "real.json"
    argv = ["eval", "real", "--encoding", "png", "--photos", str(missing), "--json", str(out)]
    assert main(argv) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "photos" in line]
    assert len(notes) == 1 and str(missing) in notes[0] and "skipped" in notes[0]
    document = json.loads(out.read_text())
    assert [row["name"] for row in document["rows"]] == ["tiny"] and "photos" not in document
    assert main(["eval", "real", "--no-synthetic", "--photos", str(missing)]) == 2
    assert "nothing to evaluate" in capsys.readouterr().err
