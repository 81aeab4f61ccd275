"""The default pipeline's stages for real photos: JPEG clipping, lamp shapes, glints, reflections,
per-pair normalisation, and pairs without a sideways baseline."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import run_in_memory

from starfx.stages import highlights, lights, photometric, rectification
from starfx.synthetic import night_scene


def _jpeg(image: np.ndarray, quality: int = 90) -> np.ndarray:
    _, encoded = cv2.imencode(".jpg", image[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(encoded, cv2.IMREAD_COLOR)[:, :, ::-1]


def _lamp(
    image: np.ndarray, x: int, y: int, axes: tuple[int, int], glare_px: float, angle: float = 0
) -> None:
    """A clipped elliptic core at (x, y) with a glare of ``glare_px`` around it, in place."""
    core = np.zeros(image.shape[:2], np.float32)
    cv2.ellipse(core, (x, y), axes, angle, 0, 360, 1.0, -1)
    _light(image, core, glare_px)


def _light(image: np.ndarray, core: np.ndarray, glare_px: float) -> None:
    """A clipped ``core`` (a float mask) with a glare of ``glare_px`` around it, in place."""
    glare = cv2.GaussianBlur(core, (0, 0), glare_px) if glare_px else core
    glow = np.clip(glare / max(float(glare.max()), 1e-6) * 1.5, 0, 1)[..., None]
    lit = image * (1 - glow) + glow * np.array([255, 200, 90], np.float32)
    image[:] = np.where(core[..., None] > 0, 255, lit).astype(image.dtype)


@pytest.fixture(scope="module")
def street() -> np.ndarray:
    image = np.full((400, 600, 3), 20, np.uint8)
    _lamp(image, 100, 100, (6, 6), 4.0)  # round lamp
    _lamp(image, 250, 100, (10, 4), 4.0, angle=10)  # blurred by a shaky hand: axes 2.5 : 1
    _lamp(image, 400, 100, (5, 5), 0.0)  # a speck with a sharp edge: no glare
    image[255:285, 85:107] = 255  # a lit window: a box
    image[300:310, 300:340] = 255  # a licence plate
    return image


def test_auto_clip_level_finds_the_lamps_of_a_jpeg(street):
    for image in (street, _jpeg(street)):
        mask, threshold = lights.clipped_mask(lights.channel_mean(image), "auto")
        assert 0.9 <= threshold <= 0.97
        assert mask[100, 100] and mask[100, 250]
    # The paper's R = G = B = G_max finds far less of the JPEG's cores.
    jpeg = _jpeg(street)
    exact = highlights.overexposed_mask(jpeg, 1.0)
    assert exact.sum() < 0.8 * lights.clipped_mask(lights.channel_mean(jpeg), "auto")[0].sum()


def test_a_dark_photo_has_no_highlight(street):
    dim = (street * 0.5).astype(np.uint8)
    mask, _ = lights.clipped_mask(lights.channel_mean(dim), "auto")
    assert not mask.any()


def test_oval_lamps_pass_and_glints_windows_and_plates_are_rejected(street):
    for image in (street, _jpeg(street)):
        outputs = lights.lights(image)
        kept = {(round(r["x"] / 50), round(r["y"] / 50)) for r in outputs["records"]}
        assert kept == {(2, 2), (5, 2)}, outputs["records"]
        reasons = {
            (round(r["x"] / 50), round(r["y"] / 50)): r["reason"] for r in outputs["rejected"]
        }
        assert reasons[(8, 2)] == "glint"
        assert reasons[(2, 5)] == "window"
        assert reasons[(6, 6)] in {"plate", "elongated"}
        oval = next(r for r in outputs["records"] if round(r["x"]) == 250)
        assert (
            2.0 < oval["elongation"] < 3.0
            and min(abs(oval["orientation_deg"] - a) for a in (10, 170)) < 8
        )


def test_lamps_joined_by_their_glare_or_a_lit_wall_are_split_into_their_cores():
    image = np.full((200, 1200, 3), 20, np.uint8)
    row = np.zeros(image.shape[:2], np.float32)  # a row of lamps, their cores joined by glare
    for x in (60, 82, 104):
        cv2.circle(row, (x, 50), 7, 1.0, -1)
    row[49:52, 60:104] = 1.0
    _light(image, row, 6.0)
    wall = np.zeros(image.shape[:2], np.float32)  # a lamp over the lit wall below it
    cv2.circle(wall, (250, 40), 7, 1.0, -1)
    wall[40:120, 246:255] = 1.0
    _light(image, wall, 6.0)
    _lamp(image, 345, 154, (45, 4), 3.0)  # a glowing strip: no lamp in it
    image[170:178, 500:590] = 255  # a sharp one: none either
    outputs = lights.lights(image)
    cores = sorted((round(r["x"]), round(r["y"])) for r in outputs["records"])
    assert [x for x, _ in cores] == pytest.approx([60, 82, 104, 250], abs=2), cores
    assert all(abs(y - (50 if x < 200 else 40)) <= 3 for x, y in cores), cores
    rejected = {round(r["x"] / 100): r for r in outputs["rejected"]}
    assert rejected[3]["reason"] == rejected[5]["reason"] == "elongated"
    joined = {rejected[1]["label"], rejected[2]["label"]}
    assert {r["core_of"] for r in outputs["records"]} == joined
    for record in outputs["records"]:
        assert record["elongation"] < 2.0 and record["glow"] >= 0.1
        assert (outputs["labels"] == record["label"]).sum() == record["area_px"]


def test_the_paper_box_test_rejects_the_oval_lamp(street):
    outputs = highlights.paper(street)
    assert all(round(r["x"]) != 250 for r in outputs["records"])


def test_clip_level_takes_auto_or_a_number(tmp_path):
    from starfx.engine.graph.pipeline import load_pipeline
    from starfx.errors import ConfigError

    assert load_pipeline("default", ["highlights.clip_level=0.97"]).nodes["highlights"].params[
        "clip_level"
    ] == pytest.approx(0.97)
    with pytest.raises(ConfigError, match="auto, a number"):
        load_pipeline("default", ["highlights.clip_level=bright"])


def _records(xs_ys_areas_radii: list[tuple]) -> list[dict]:
    return [
        {
            "x": x,
            "y": y,
            "area_px": area,
            "radius_px": radius,
            "elongation": 1.1,
            "bbox": [round(x - radius), round(y - radius), round(2 * radius), round(2 * radius)],
        }
        for x, y, area, radius in xs_ys_areas_radii
    ]


def test_a_speck_on_a_lit_surface_has_no_glare():
    image = np.full((120, 240, 3), 120, np.uint8)  # a lit car body or facade
    image[56:63, 56:63] = 255  # a reflector: a sharp-edged clipped dot on it
    _lamp(image, 180, 60, (4, 4), 6.0)
    outputs = lights.lights(image)
    assert [round(r["x"]) for r in outputs["records"]] == [180]
    assert [r["reason"] for r in outputs["rejected"] if round(r["x"]) == 59] == ["glint"]


def test_a_near_speck_is_a_glint_and_depth_orders_the_lamps():
    base = np.zeros((500, 1000, 3), np.uint8)
    # Lamps of one kind whose cores grow with d^2, and a near speck of a glint's size.
    found = _records(
        [(100, 100, 400, 11), (300, 100, 100, 6), (500, 100, 25, 3), (800, 300, 20, 3)]
    )
    disparity = np.full((500, 1000), np.nan, np.float32)
    centres = [(100, 100), (300, 100), (500, 100), (800, 300)]
    for (x, y), d in zip(centres, [40, 20, 10, 50], strict=True):
        disparity[y - 40 : y + 40, x - 40 : x + 40] = d
    colour = {"records": [{"hue_deg": 40.0, "saturation": 0.8}] * 4}
    outputs = photometric.photometric(base, {"records": found}, colour, {"disparity": disparity})
    records = outputs["records"]
    assert records[3]["rejected"] == "glint" and records[3]["luminance"] == 0
    values = [r["luminance"] for r in records[:3]]
    assert values == sorted(values, reverse=True) and values[0] == pytest.approx(1.5)
    assert values[2] > 0.15 * values[0], "compression keeps the far lamp visible"
    assert {r["luminance_scale"] for r in records} == {records[0]["luminance_scale"]}
    plain = photometric.photometric(
        base, {"records": found}, colour, {"disparity": disparity}, normalise="none"
    )
    assert plain["records"][2]["luminance"] == pytest.approx(1.0 * (100 * 10 / 1000) ** 2)


def test_a_streak_below_a_light_and_nearer_is_its_reflection():
    found = _records([(300, 100, 200, 8), (302, 260, 150, 9)])
    found[1].update(elongation=2.2, orientation_deg=88.0)
    kinds = [("yellow", False), ("yellow", False)]
    assert photometric.reflection_of(1, found, kinds, [6.0, 14.0], 800) == 0
    assert photometric.reflection_of(0, found, kinds, [6.0, 14.0], 800) is None
    assert photometric.reflection_of(1, found, [kinds[0], ("red", False)], [6.0, 14.0], 800) is None
    assert (
        photometric.reflection_of(1, found, [("others", True), ("yellow", True)], [6.0, 14.0], 800)
        == 0
    ), "white"
    assert photometric.reflection_of(1, found, kinds, [6.0, 2.0], 800) is None, "farther"
    found[1]["elongation"] = 1.1
    assert photometric.reflection_of(1, found, kinds, [6.0, 14.0], 800) is None, "round, far below"


def test_a_compact_light_below_another_is_no_reflection():
    # A car's headlight under a far street lamp: in its column, nearer, but a disc.
    found = _records([(300, 100, 60, 5), (306, 150, 400, 12)])
    kinds = [("yellow", False)] * 2
    assert photometric.reflection_of(1, found, kinds, [3.0, 14.0], 800) is None
    found[1].update(elongation=2.6, orientation_deg=90.0)
    assert photometric.reflection_of(1, found, kinds, [3.0, 14.0], 800) == 0
    # A tall region's radius is half its length, not its width: beside the column it is no
    # mirror image of the light.
    found[1].update(x=330, bbox=[324, 120, 12, 60], radius_px=30)
    assert photometric.reflection_of(1, found, kinds, [3.0, 14.0], 800) is None


def test_the_road_a_headlight_lights_is_no_light():
    # A wide pool just below a headlight, clearly nearer: the road in front of the car.
    found = _records([(300, 100, 250, 9), (310, 130, 900, 30)])
    found[1].update(elongation=3.5, orientation_deg=178.0, bbox=[280, 112, 60, 36])
    kinds = [("yellow", False)] * 2
    assert photometric.reflection_of(1, found, kinds, [6.0, 15.0], 800) == 0
    assert photometric.reflection_of(1, found, kinds, [6.0, 7.0], 800) is None, "as far"
    speck = _records([(300, 100, 8, 1.8), (310, 130, 900, 30)])
    speck[1].update(found[1])
    assert photometric.reflection_of(1, speck, kinds, [6.0, 15.0], 800) is None, "a speck above"


def test_trust_in_depth_is_bounded_by_the_evidence():
    assert photometric.trusted_share(1.0, 4.0) == 1.0
    assert photometric.trusted_share(3.9, 4.0) == 1.0 and photometric.trusted_share(0.3, 4.0) == 1.0
    assert photometric.trusted_share(40.0, 4.0) == pytest.approx(10.0)
    assert photometric.trusted_share(0.1, 4.0) == pytest.approx(0.4)


@pytest.fixture(scope="module")
def scene():
    return night_scene(900, 600)


def _forward_view(scene) -> np.ndarray:
    """The base seen from a step forward: each pixel moves away from the centre by its depth."""
    height, width = scene.base.shape[:2]
    depth = 1.0 / np.maximum(np.nan_to_num(scene.disparity, nan=0.5), 0.5)
    shrink = np.clip((depth - 0.15 * np.median(depth)) / depth, 0.3, 1.0).astype(np.float32)
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    return cv2.remap(
        scene.base,
        width / 2 + (cols - width / 2) * shrink,
        height / 2 + (rows - height / 2) * shrink,
        cv2.INTER_LINEAR,
    )


@pytest.mark.parametrize("kind", ["identical", "turned", "forward"])
def test_a_pair_without_sideways_baseline_is_flagged_and_its_stars_stay_visible(scene, kind):
    height, width = scene.base.shape[:2]
    focal = 800.0
    camera = np.array([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1]])
    turn = np.radians(2.0)
    rotation = np.array(
        [[np.cos(turn), 0, np.sin(turn)], [0, 1, 0], [-np.sin(turn), 0, np.cos(turn)]]
    )
    match = {
        "identical": lambda: scene.base.copy(),
        "turned": lambda: cv2.warpPerspective(
            scene.base, camera @ rotation @ np.linalg.inv(camera), (width, height)
        ),
        "forward": lambda: _forward_view(scene),
    }[kind]()
    outputs = run_in_memory(scene.base, match)
    warnings = outputs["calibration"]["warnings"]
    assert len(warnings) == 1 and "stars are sized without depth" in warnings[0]
    expected = {"identical": "the same picture as the base", "forward": "moved forward"}.get(
        kind, "not by a sideways step"
    )
    assert expected in warnings[0]
    records = outputs["luminance"]["records"]
    assert {r["depth_source"] for r in records} == {"monocular"}
    assert max(r["luminance"] for r in records) == pytest.approx(1.5)


def test_a_sideways_pair_keeps_its_depth(scene):
    outputs = run_in_memory(scene.base, scene.match, ["features", "calibration"])
    assert outputs["calibration"]["summary"]["ok"], outputs["calibration"]["warnings"]
    inliers = outputs["calibration"]["filtered"][outputs["calibration"]["inliers"]]
    assert rectification.homography_parallax_px(inliers[:, :2], inliers[:, 2:]) > 4.0
