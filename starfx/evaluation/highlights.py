"""Highlights, colour and luminance against scenes with known lights: recall, precision, ...

The scenes (``starfx.synthetic.scenes``): the synthetic street with its match view aligned and
hand-held, and real textures with lamps inserted at known disparities among distractors. Per
scene, the pipeline's highlights, color and luminance nodes run in memory on the disparity of its
depth nodes (or on the truth disparity, or on none at all, which exercises the monocular
fallback). A lamp is found when a highlight's centroid lies within max(3 px, its core radius)
of the lamp's; every other highlight is a false one. Measured:

- recall: found lamps / lamps; precision: highlights on a lamp / highlights;
- colour: share of found lamps in the right class of Eq. (10);
- spearman: rank correlation of the estimated V_S with the truth's C_color * d^2 (Eq. 9, 11);
- d err: median distance in px of the disparity luminance used from the lamp's true one.
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from starfx.engine.graph.pipeline import Pipeline, load_pipeline
from starfx.engine.run.execution import compute_node, run_in_memory
from starfx.engine.store.atomic import write_json
from starfx.errors import ConfigError
from starfx.evaluation import add_pipeline_options, nearest_matches, require
from starfx.evaluation.depth import DEPTH_NODES
from starfx.stages.luminance import PAPER_COLOR_WEIGHTS, color_weight
from starfx.synthetic import Scene
from starfx.synthetic.scenes import SCENES

RECORD_NODES = ("highlights", "color", "luminance")
DEPTH_SOURCES = ("estimated", "truth", "none")
MATCH_MIN_DISTANCE_PX = 3.0


@dataclass(frozen=True)
class HighlightScore:
    lamps: int
    highlights: int
    found: int  # lamps with a highlight on them
    recall: float
    precision: float
    colour_accuracy: float
    spearman: float
    disparity_error_px: float  # median |disparity used - truth| over the found lamps
    depth_fallbacks: int  # found lamps whose luminance used no ring disparity
    rejected: dict[str, int]  # reason -> regions


def stage_outputs(pipeline: Pipeline, scene: Scene, depth: str) -> dict[str, dict]:
    """The outputs of the pipeline's record nodes on the scene, on the chosen disparity."""
    if depth == "estimated":
        return run_in_memory(pipeline, scene.base, scene.match, DEPTH_NODES + RECORD_NODES)
    outputs = run_in_memory(pipeline, scene.base, scene.match, RECORD_NODES[:2])
    disparity = scene.disparity if depth == "truth" else np.full_like(scene.disparity, np.nan)
    outputs["filtering"] = {"disparity": disparity}
    node = pipeline.nodes["luminance"]
    images = {"base": scene.base, "match": scene.match}
    inputs = {slot: images.get(source, outputs.get(source)) for slot, source in node.inputs.items()}
    outputs["luminance"] = compute_node(node, inputs, {})
    return outputs


def match_lamps(scene: Scene, records: list[dict]) -> dict[int, int]:
    """Lamp index -> highlight index, nearest first, each highlight used at most once."""
    return nearest_matches(
        [(lamp.x, lamp.y, max(MATCH_MIN_DISTANCE_PX, lamp.radius_px)) for lamp in scene.lamps],
        [(r["x"], r["y"]) for r in records],
    )


def truth_luminance(scene: Scene) -> np.ndarray:
    """C_color * d^2 of every lamp, d in percent of the width (Eq. 9 and 11, C_intensity 1)."""
    width = scene.base.shape[1]
    return np.array(
        [
            color_weight(lamp.color_class, PAPER_COLOR_WEIGHTS)
            * (100.0 * lamp.disparity / width) ** 2
            for lamp in scene.lamps
        ]
    )


def score(scene: Scene, outputs: dict[str, dict]) -> HighlightScore:
    stats = require("scipy.stats")
    records = outputs["highlights"]["records"]
    matches = match_lamps(scene, records)
    found = sorted(matches)
    classes = [outputs["luminance"]["records"][matches[i]].get("color_class") for i in found]
    right_class = [c == scene.lamps[i].color_class for c, i in zip(classes, found, strict=True)]
    estimated = [outputs["luminance"]["records"][matches[i]]["luminance"] for i in found]
    truth = truth_luminance(scene)[found]
    ranked = len(found) > 2 and np.ptp(estimated) > 0  # one V_S for all has no ranking
    spearman = float(stats.spearmanr(estimated, truth).statistic) if ranked else float("nan")
    used = [outputs["luminance"]["records"][matches[i]].get("disparity_used") for i in found]
    errors = [
        abs(d - scene.lamps[i].disparity) for d, i in zip(used, found, strict=True) if d is not None
    ]
    fallbacks = sum(
        bool(outputs["luminance"]["records"][matches[i]].get("depth_fallback")) for i in found
    )
    return HighlightScore(
        lamps=len(scene.lamps),
        highlights=len(records),
        found=len(found),
        recall=len(found) / len(scene.lamps),
        precision=len(found) / len(records) if records else 1.0,
        colour_accuracy=float(np.mean(right_class)) if found else 0.0,
        spearman=spearman,
        disparity_error_px=float(np.median(errors)) if errors else float("nan"),
        depth_fallbacks=fallbacks,
        rejected=dict(Counter(r["reason"] for r in outputs["highlights"]["rejected"])),
    )


def evaluate(pipeline: Pipeline, scene: Scene, depth: str = "estimated") -> HighlightScore:
    return score(scene, stage_outputs(pipeline, scene, depth))


def pooled(scores: list[HighlightScore]) -> dict[str, float]:
    """Recall, precision and colour accuracy over every lamp of every scene."""
    lamps = sum(s.lamps for s in scores)
    found = sum(s.found for s in scores)
    highlights = sum(s.highlights for s in scores)
    right = sum(s.colour_accuracy * s.found for s in scores)
    return {
        "recall": found / lamps,
        "precision": found / highlights if highlights else 1.0,
        "colour_accuracy": right / found if found else 0.0,
        "spearman_min": min(s.spearman for s in scores),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_pipeline_options(parser)
    parser.add_argument(
        "--scene",
        dest="scenes",
        action="append",
        metavar="NAME",
        help=f"a scene (repeatable; default all: {', '.join(SCENES)})",
    )
    parser.add_argument(
        "--depth",
        choices=DEPTH_SOURCES,
        default="estimated",
        help="disparity for luminance: the depth nodes', the truth, or none (monocular)",
    )
    parser.add_argument("--json", type=Path, help="also write the table as JSON")


def run(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    names = args.scenes or list(SCENES)
    unknown = [name for name in names if name not in SCENES]
    if unknown:
        raise ConfigError(f"unknown scene {unknown[0]!r} (known: {', '.join(SCENES)})")
    print(
        f"{'scene':22} {'lamps':>5} {'found':>5} {'highl.':>6} {'recall':>6} {'precis.':>7}"
        f" {'colour':>6} {'spearman':>8} {'d err':>5} {'fallb.':>6}  rejected"
    )
    rows, scores = [], []
    for name in names:
        result = evaluate(pipeline, SCENES[name](), args.depth)
        scores.append(result)
        rejected = ", ".join(
            f"{count} {reason}" for reason, count in sorted(result.rejected.items())
        )
        print(
            f"{name:22} {result.lamps:5d} {result.found:5d} {result.highlights:6d}"
            f" {result.recall:6.3f} {result.precision:7.3f} {result.colour_accuracy:6.3f}"
            f" {result.spearman:8.3f} {result.disparity_error_px:5.1f}"
            f" {result.depth_fallbacks:6d}  {rejected}"
        )
        rows.append({"scene": name, "depth": args.depth, **asdict(result)})
    total = pooled(scores)
    print(
        f"{'all scenes':22} recall {total['recall']:.3f}, precision {total['precision']:.3f},"
        f" colour {total['colour_accuracy']:.3f}, lowest spearman {total['spearman_min']:.3f}"
    )
    if args.json is not None:
        write_json(args.json, {"scenes": rows, "all": total})
    return 0
