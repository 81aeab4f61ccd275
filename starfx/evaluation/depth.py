"""Depth against ground truth: coverage, Spearman rho and affine bad-2.0 per pair.

The pairs: the Middlebury motorcycle pair that scikit-image ships (dense ground truth in the
base frame), unchanged and with hand-held perturbations of its match view (roll, vertical
shift, zoom, perspective, a darkened night version, the match camera on the other side), and
the Oxford RobotCar night pair 00001 with its sparse LiDAR disparity when its folder is given.
The self-calibrated disparity has an unknown scale and offset, so bad-2.0 is measured after a
least-squares affine fit of the estimate to the truth.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.registry import DEPTH_STAGES
from starfx.engine.imaging.imageio import read_image
from starfx.engine.run.execution import run_in_memory
from starfx.engine.store.atomic import write_json
from starfx.errors import StarfxError
from starfx.evaluation import add_pipeline_options, require
from starfx.stages.filtering import full_size_disparity

DEPTH_NODES = DEPTH_STAGES  # the shipped pipelines name each node after its stage
OXFORD_PAIR = "00001"


@dataclass(frozen=True)
class DepthCase:
    name: str
    base: np.ndarray  # (H, W, 3) uint8
    match: np.ndarray
    truth: np.ndarray  # (H, W) float32 disparity in the base frame, NaN where unknown


@dataclass(frozen=True)
class DepthScore:
    coverage: float  # share of ground-truth pixels with a finite estimate
    spearman: float
    bad_2: float  # share off by more than 2 px after the affine fit
    calibration: str  # method and fallback, from the calibration node


def hand_held(
    image: np.ndarray,
    roll_deg: float = 0.0,
    shift_y_fraction: float = 0.0,
    zoom: float = 1.0,
    keystone: float = 0.0,
) -> np.ndarray:
    """The image as a second hand-held shot: rolled and zoomed about its centre, shifted
    vertically by a share of its height, with a slight perspective tilt."""
    height, width = image.shape[:2]
    similarity = np.vstack(
        [cv2.getRotationMatrix2D((width / 2, height / 2), roll_deg, zoom), [0, 0, 1]]
    )
    similarity[1, 2] += shift_y_fraction * height
    tilt = np.array([[1, 0, 0], [0, 1, 0], [keystone / width, 0, 1]], np.float64)
    centre = np.array([[1, 0, -width / 2], [0, 1, -height / 2], [0, 0, 1]], np.float64)
    warp = similarity @ np.linalg.inv(centre) @ tilt @ centre
    return cv2.warpPerspective(
        image, warp, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )


def night(image: np.ndarray, seed: int) -> np.ndarray:
    """The image darkened to night levels (gain 0.15, gamma 1.4) with shot and read noise."""
    unit = (image.astype(np.float32) / 255.0) ** 1.4 * 0.15
    rng = np.random.default_rng(seed)
    noisy = unit + rng.normal(0, 1, unit.shape) * np.sqrt(unit * 0.002 + 0.004**2)
    return np.clip(noisy * 255.0 + 0.5, 0, 255).astype(np.uint8)


# Each perturbation of the match view, inside the limits the depth stages must handle.
PERTURBATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "roll +2": lambda m: hand_held(m, roll_deg=2.0),
    "roll -4": lambda m: hand_held(m, roll_deg=-4.0),
    "roll +4": lambda m: hand_held(m, roll_deg=4.0),
    "shift +3%": lambda m: hand_held(m, shift_y_fraction=0.03),
    "shift -3%": lambda m: hand_held(m, shift_y_fraction=-0.03),
    "zoom -2%": lambda m: hand_held(m, zoom=0.98),
    "zoom +2%": lambda m: hand_held(m, zoom=1.02),
    "perspective": lambda m: hand_held(m, keystone=0.02),
    "combined": lambda m: hand_held(m, 3.0, 0.02, 1.015, -0.01),
}


def motorcycle_cases() -> list[DepthCase]:
    base, match, truth = require("skimage.data").stereo_motorcycle()
    truth = np.where(np.isfinite(truth), truth, np.nan).astype(np.float32)
    cases = [DepthCase("motorcycle", base, match, truth)]
    for name, perturb in PERTURBATIONS.items():
        cases.append(DepthCase(f"motorcycle {name}", base, perturb(match), truth))
    cases.append(
        DepthCase("motorcycle night", night(base, 1), night(hand_held(match, 1.0), 2), truth)
    )
    # Both views mirrored: the match camera now sits on the left (base x < match x).
    mirrored = [image[:, ::-1].copy() for image in (base, match, truth)]
    cases.append(DepthCase("motorcycle match-left", *mirrored))
    return cases


def oxford_case(folder: Path) -> DepthCase:
    base = read_image(folder / "left" / f"{OXFORD_PAIR}.png").pixels[:, :, :3]
    match = read_image(folder / "right" / f"{OXFORD_PAIR}.png").pixels[:, :, :3]
    lidar = read_image(folder / "disp_gt" / f"{OXFORD_PAIR}.png").pixels[:, :, 0]
    truth = np.where(lidar > 0, lidar.astype(np.float32) / 256.0, np.nan).astype(np.float32)
    return DepthCase(f"oxford {OXFORD_PAIR}", base, match, truth)


def score(estimate: np.ndarray, truth: np.ndarray, calibration: str) -> DepthScore:
    stats = require("scipy.stats")
    valid = np.isfinite(truth)
    known = valid & np.isfinite(estimate)
    if known.sum() < 10:
        return DepthScore(float(known.sum() / valid.sum()), float("nan"), 1.0, calibration)
    rho = float(stats.spearmanr(estimate[known], truth[known]).statistic)
    design = np.column_stack([estimate[known], np.ones(int(known.sum()))])
    fit, *_ = np.linalg.lstsq(design, truth[known], rcond=None)
    bad = float(np.mean(np.abs(design @ fit - truth[known]) > 2.0))
    return DepthScore(float(known.sum() / valid.sum()), rho, bad, calibration)


def evaluate(case: DepthCase, pipeline) -> DepthScore:
    outputs = run_in_memory(pipeline, case.base, case.match, DEPTH_NODES)
    summary = outputs["calibration"]["summary"]
    method = summary["method"] + (f" ({summary['fallback']})" if summary.get("fallback") else "")
    return score(full_size_disparity(outputs["filtering"], case.base), case.truth, method)


@dataclass(frozen=True)
class DepthTarget:
    """A must-show of the depth issue: the pairs it covers (by name prefix) and its limits."""

    pairs: str
    min_coverage: float
    min_spearman: float
    max_bad_2: float | None = None

    def misses(self, score: DepthScore) -> bool:
        return (
            not score.coverage >= self.min_coverage  # NaN scores miss
            or not score.spearman >= self.min_spearman
            or (self.max_bad_2 is not None and not score.bad_2 <= self.max_bad_2)
        )

    def __str__(self) -> str:
        limits = f"coverage >= {self.min_coverage}, Spearman >= {self.min_spearman}"
        if self.max_bad_2 is not None:
            limits += f", bad-2.0 <= {self.max_bad_2}"
        return f"{self.pairs}: {limits}"


# Must-shows 1 (every motorcycle case) and 2 (Oxford 00001).
TARGETS = (
    DepthTarget("motorcycle", 0.97, 0.93, 0.20),
    DepthTarget(f"oxford {OXFORD_PAIR}", 0.95, 0.85),
)


def targets(scores: dict[str, DepthScore]) -> list[dict]:
    """Each target against the scores of the pairs it covers (pair name -> score): the worst
    value of each figure, and the pairs that miss it. A target with no pair scored is left out
    (the Oxford pair without its folder)."""
    checked = []
    for target in TARGETS:
        covered = {name: s for name, s in scores.items() if name.startswith(target.pairs)}
        if not covered:
            continue
        values = list(covered.values())
        checked.append(
            {
                "target": str(target),
                "worst": {
                    "coverage": min(s.coverage for s in values),
                    # NaN (too few pixels to rank) is the worst
                    "spearman": min((s.spearman for s in values), key=lambda r: (r == r, r)),
                    "bad_2": max(s.bad_2 for s in values),
                },
                "missed_by": [name for name, s in covered.items() if target.misses(s)],
            }
        )
    return checked


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_pipeline_options(parser)
    parser.add_argument("--oxford", type=Path, help="the oxford-night folder (skipped if absent)")
    parser.add_argument(
        "--no-hartley", action="store_true", help="skip the paper's hartley calibration variant"
    )
    parser.add_argument("--json", type=Path, help="also write the table as JSON")


def run(args: argparse.Namespace) -> int:
    variants = {"pipeline": load_pipeline(args.pipeline, args.overrides)}
    if not args.no_hartley:
        hartley = [*args.overrides, "calibration.impl=hartley"]
        variants["hartley"] = load_pipeline(args.pipeline, hartley)
    cases = motorcycle_cases()
    if args.oxford is not None:
        if (args.oxford / "disp_gt").is_dir():
            cases.append(oxford_case(args.oxford))
        else:
            print(f"starfx: {args.oxford}: no oxford-night data there, skipped", file=sys.stderr)
    rows = []
    scores: dict[str, DepthScore] = {}
    print(f"{'pair':28} {'variant':9} {'coverage':>8} {'spearman':>8} {'bad-2.0':>8}  calibration")
    for case in cases:
        for variant, pipeline in variants.items():
            try:
                result = evaluate(case, pipeline)
            except StarfxError as error:
                print(f"{case.name:28} {variant:9} failed: {error}")
                rows.append({"pair": case.name, "variant": variant, "error": str(error)})
                continue
            print(
                f"{case.name:28} {variant:9} {result.coverage:8.3f} {result.spearman:8.3f}"
                f" {result.bad_2:8.3f}  {result.calibration}"
            )
            rows.append({"pair": case.name, "variant": variant, **result.__dict__})
            if variant == "pipeline":
                scores[case.name] = result
    checked = targets(scores)
    print(f"\n{'target (the pipeline variant)':66} {'worst cov/rho/bad':18} met")
    for row in checked:
        worst = "/".join(
            f"{row['worst'][figure]:.3f}" for figure in ("coverage", "spearman", "bad_2")
        )
        met = f"NO: {', '.join(row['missed_by'])}" if row["missed_by"] else "yes"
        print(f"{row['target']:66} {worst:18} {met}")
    if args.json is not None:
        write_json(args.json, {"rows": rows, "targets": checked})
    return 0
