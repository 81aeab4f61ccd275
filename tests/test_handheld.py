"""Hand-held pairs keep their depth; a car's step forward, and shots one homography apart, do not.

A second shot by hand differs from a sideways step by a homography (a turn, a zoom, a shifted
crop): the parallax beyond it stays parallel. A step forward makes it radiate from a point in
the frame. Synthetic streets always run; the Oxford RobotCar night pairs (``left/``, ``right/``,
``disp_gt/``) run when their folder is at ``STARFX_OXFORD_NIGHT`` (by default the shared data
folder beside the checkout) and are skipped otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import run_in_memory

from starfx.engine.imaging.imageio import read_image
from starfx.evaluation.depth import DEPTH_NODES, hand_held, score
from starfx.stages import rectification
from starfx.stages.filtering import full_size_disparity
from starfx.stages.rectification import FORWARD_MIN_EVIDENCE
from starfx.synthetic import night_scene

OXFORD = Path(
    os.environ.get(
        "STARFX_OXFORD_NIGHT",
        Path(__file__).resolve().parents[2] / "shared" / "data" / "oxford-night",
    )
)
needs_oxford = pytest.mark.skipif(
    not (OXFORD / "disp_gt").is_dir(), reason=f"no Oxford night pairs at {OXFORD}"
)

# roll (deg), vertical shift (share of the height), zoom, keystone: ordinary second shots
HAND_HELD = {
    "roll 1.5, shift 1 %, zoom 0.8 %": (1.5, 0.01, 1.008),
    "roll 1.5, shift 1 %, zoom -0.8 %": (1.5, 0.01, 0.992),
    "roll -2, shift 2 %, zoom -1 %": (-2.0, 0.02, 0.99),
    "roll 1, shift 1 %, zoom 0.5 %, keystone": (1.0, 0.01, 1.005, 0.01),
}


def stepped_forward(
    image: np.ndarray,
    disparity: np.ndarray,
    zoom: float,
    epipole: tuple[float, float] | None = None,
) -> np.ndarray:
    """The view from a step forward: a point of disparity d moves away from the epipole (the
    centre unless given) by 1 / (1 - k d), k chosen so the median disparity grows by ``zoom``;
    near content grows the most. Mapped back by fixed-point iteration on the base depth."""
    height, width = image.shape[:2]
    centre_x, centre_y = ((width - 1) / 2, (height - 1) / 2) if epipole is None else epipole
    depth = np.nan_to_num(disparity.astype(np.float32), nan=0.0)
    k = (1 - 1 / zoom) / float(np.median(depth))
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    from_x, from_y = cols, rows
    for _ in range(8):
        seen = cv2.remap(depth, from_x, from_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        from_x = (centre_x + (cols - centre_x) * (1 - k * seen)).astype(np.float32)
        from_y = (centre_y + (rows - centre_y) * (1 - k * seen)).astype(np.float32)
    return cv2.remap(image, from_x, from_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _calibration(base: np.ndarray, match: np.ndarray) -> dict:
    return run_in_memory(base, match, ["features", "calibration"])["calibration"]


def _evidence(calibration: dict, size: tuple[int, int]) -> float:
    filtered = calibration["filtered"]
    return rectification.forward_motion_evidence(filtered[:, :2], filtered[:, 2:], size, 1.0)[0]


def _assert_stepped_forward(calibration: dict) -> None:
    summary = calibration["summary"]
    assert not summary["ok"] and "moved forward or back" in summary["fallback"], summary
    assert "stars are sized without depth" in summary["fallback"]
    assert calibration["warnings"] == [summary["fallback"]]


# --- the statistic on matches of known geometry ------------------------------------------------


def _matches(translation, turn_deg=(0.0, 0.0, 0.0), zoom=1.0, seed=0):
    """Matches of 1500 points 4-80 m away seen by a 1200 x 800 camera (f 1000 px) and by one
    moved by ``translation`` (m), turned about x, y, z by ``turn_deg`` and zoomed about the
    centre; 0.3 px noise and 10 % wrong matches, as far off as Eq. (3) lets through."""
    rng = np.random.default_rng(seed)
    camera = np.array([[1000.0, 0, 600], [0, 1000.0, 400], [0, 0, 1]])
    pixels = rng.uniform([0, 0], [1200, 800], (1500, 2))
    depth = 1 / rng.uniform(1 / 80, 1 / 4, 1500)
    points = np.column_stack([pixels, np.ones(1500)]) @ np.linalg.inv(camera).T * depth[:, None]
    rotation = cv2.Rodrigues(np.deg2rad(np.array(turn_deg, np.float64)))[0]
    zoomed = np.array([[1000.0 * zoom, 0, 600], [0, 1000.0 * zoom, 400], [0, 0, 1]])
    seen = (points - np.asarray(translation)) @ rotation.T @ zoomed.T
    match = seen[:, :2] / seen[:, 2:] + rng.normal(0, 0.3, (1500, 2))
    base = pixels + rng.normal(0, 0.3, (1500, 2))
    wrong = rng.random(1500) < 0.1
    match[wrong] += rng.uniform([-150, -8], [150, 8], (wrong.sum(), 2))
    return base, match


@pytest.mark.parametrize(
    "motion",
    [
        {"translation": (0.2, 0.0, 0.0)},
        {"translation": (-0.1, 0.01, 0.01), "turn_deg": (0.5, -0.4, 1.5), "zoom": 1.008},
        {"translation": (0.05, -0.02, -0.01), "turn_deg": (-0.3, 0.8, -2.0), "zoom": 0.99},
    ],
)
def test_a_sideways_step_turned_and_zoomed_gives_no_forward_evidence(motion):
    base, match = _matches(**motion)
    evidence, _ = rectification.forward_motion_evidence(base, match, (1200, 800), 1.0)
    assert evidence < -FORWARD_MIN_EVIDENCE, evidence


@pytest.mark.parametrize(
    "translation, epipole",
    [((0.0, 0.0, 1.0), (600, 400)), ((-0.3, 0.1, 1.0), (300, 500)), ((0.0, 0.0, -0.6), (600, 400))],
)
def test_a_step_forward_or_back_radiates_from_its_epipole(translation, epipole):
    base, match = _matches(translation, turn_deg=(0.3, -0.2, 0.5))
    evidence, found = rectification.forward_motion_evidence(base, match, (1200, 800), 1.0)
    assert evidence > 10 * FORWARD_MIN_EVIDENCE, evidence
    assert np.hypot(*(found - epipole)) < 25, found


def test_one_homography_is_no_step_forward():
    """A camera that only turned and zoomed fits every epipole alike: the homography test
    (after this one) names it."""
    base, match = _matches((0.0, 0.0, 0.0), turn_deg=(0.5, 1.0, 2.0), zoom=1.02)
    evidence, _ = rectification.forward_motion_evidence(base, match, (1200, 800), 1.0)
    assert evidence < FORWARD_MIN_EVIDENCE, evidence


# --- synthetic streets ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def street():
    return night_scene(900, 600, roll_deg=0.0, shift_y_px=0.0, zoom=1.0)


@pytest.mark.parametrize(
    "pose", [(0.0, 0.0, 1.0), (1.5, 6.0, 1.008), (-2.0, -10.0, 0.99), (3.5, 8.0, 1.0)]
)
def test_a_synthetic_street_shot_by_hand_keeps_its_depth(pose):
    roll_deg, shift_y_px, zoom = pose
    scene = night_scene(900, 600, roll_deg=roll_deg, shift_y_px=shift_y_px, zoom=zoom)
    calibration = _calibration(scene.base, scene.match)
    assert calibration["summary"]["ok"], calibration["warnings"]
    assert _evidence(calibration, (900, 600)) < -5 * FORWARD_MIN_EVIDENCE


@pytest.mark.parametrize(
    "view",
    ["forward 3 %", "forward 8 %", "forward off centre", "forward, turned", "backward"],
)
def test_a_synthetic_street_stepped_forward_has_no_depth(street, view):
    forward = {
        "forward 3 %": lambda: stepped_forward(street.base, street.disparity, 1.03),
        "forward 8 %": lambda: stepped_forward(street.base, street.disparity, 1.08),
        "forward off centre": lambda: stepped_forward(
            street.base, street.disparity, 1.05, epipole=(270.0, 300.0)
        ),
        "forward, turned": lambda: hand_held(
            stepped_forward(street.base, street.disparity, 1.05), 0.6, 0.006
        ),
        "backward": lambda: stepped_forward(street.base, street.disparity, 1.05),
    }[view]()
    base, match = (forward, street.base) if view == "backward" else (street.base, forward)
    outputs = run_in_memory(base, match, DEPTH_NODES)
    _assert_stepped_forward(outputs["calibration"])
    assert np.isnan(outputs["filtering"]["disparity"]).all()


@pytest.mark.parametrize(
    "homography", [(0.0, 0.0, 1.05), (1.5, 0.01, 1.008), (-1.0, 0.0, 0.99, 0.02)]
)
def test_a_synthetic_street_only_turned_or_zoomed_has_no_depth(street, homography):
    calibration = _calibration(street.base, hand_held(street.base, *homography))
    summary = calibration["summary"]
    assert not summary["ok"] and "not by a sideways step" in summary["fallback"], summary


# --- Oxford RobotCar night pairs -----------------------------------------------------------------


def _oxford(name: str) -> tuple[np.ndarray, np.ndarray]:
    return tuple(
        read_image(OXFORD / side / f"{name}.png").pixels[:, :, :3] for side in ("left", "right")
    )


def _lidar() -> np.ndarray:
    """Pair 00001's LiDAR disparity (NaN where none)."""
    raw = read_image(OXFORD / "disp_gt" / "00001.png").pixels[:, :, 0]
    return np.where(raw > 0, raw.astype(np.float32) / 256.0, np.nan).astype(np.float32)


@pytest.fixture(scope="module")
def oxford_00001_spearman() -> float:
    base, match = _oxford("00001")
    outputs = run_in_memory(base, match, DEPTH_NODES)
    return score(full_size_disparity(outputs["filtering"], base), _lidar(), "").spearman


@needs_oxford
@pytest.mark.parametrize("name", ["00001", "00094", "00701"])
@pytest.mark.parametrize("perturbation", [*HAND_HELD][:1] + [*HAND_HELD][2:])
def test_an_oxford_pair_shot_by_hand_keeps_its_depth(name, perturbation):
    base, match = _oxford(name)
    calibration = _calibration(base, hand_held(match, *HAND_HELD[perturbation]))
    assert calibration["summary"]["ok"], calibration["warnings"]
    assert _evidence(calibration, (base.shape[1], base.shape[0])) < -FORWARD_MIN_EVIDENCE


@needs_oxford
@pytest.mark.parametrize("perturbation", list(HAND_HELD)[:3])
def test_oxford_00001_shot_by_hand_follows_the_lidar_as_the_pair_does(
    oxford_00001_spearman, perturbation
):
    """Unperturbed about 0.90; shot by hand 0.88 to 0.91 (the night matcher's own spread)."""
    base, match = _oxford("00001")
    outputs = run_in_memory(base, hand_held(match, *HAND_HELD[perturbation]), DEPTH_NODES)
    assert outputs["calibration"]["summary"]["ok"], outputs["calibration"]["warnings"]
    spearman = score(full_size_disparity(outputs["filtering"], base), _lidar(), "").spearman
    assert spearman > 0.85 and spearman > oxford_00001_spearman - 0.05, spearman


@pytest.fixture(scope="module")
def oxford_00001_depth() -> tuple[np.ndarray, np.ndarray]:
    """Base 00001 and its LiDAR disparity made dense: each pixel takes its nearest return's."""
    ndimage = pytest.importorskip("scipy.ndimage")
    lidar = _lidar()
    _, (rows, cols) = ndimage.distance_transform_edt(np.isnan(lidar), return_indices=True)
    return _oxford("00001")[0], cv2.medianBlur(lidar[rows, cols], 5)


@needs_oxford
@pytest.mark.parametrize(
    "view", ["forward 2 %", "forward 5 %", "forward 8 %", "off centre", "back"]
)
def test_consecutive_oxford_frames_of_a_car_driving_forward_have_no_depth(oxford_00001_depth, view):
    """The LiDAR depth of 00001 steps the base forward, as the car's next frame would (2 % to
    8 % at the median depth: 0.4 to 1.6 m); an epipole in the frame fits 70 to 350 matches
    better than any sideways one."""
    base, depth = oxford_00001_depth
    zoom = {"forward 2 %": 1.02, "forward 8 %": 1.08}.get(view, 1.05)
    epipole = (400.0, 440.0) if view == "off centre" else None
    forward = stepped_forward(base, depth, zoom, epipole)
    _assert_stepped_forward(
        _calibration(forward, base) if view == "back" else _calibration(base, forward)
    )


@needs_oxford
def test_an_oxford_photo_zoomed_is_one_homography():
    base, _ = _oxford("00001")
    summary = _calibration(base, hand_held(base, 0.0, 0.0, 1.05))["summary"]
    assert not summary["ok"] and "not by a sideways step" in summary["fallback"], summary
