"""How far each star reaches on a result: a pipeline run in memory, every star rendered alone.

Two measures, both on D, how many 8-bit levels a result lies above its photo
(``docs/evaluation-real.md``, ``docs/evaluation.md``):

- ``reach_px`` (the labelled pairs): how far from its centre the star, rendered alone on the
  base image, still raises a pixel by 16 levels, counting only what is connected to the centre
  through the star's own light or the base's clipped core;
- ``ray_reach_px`` (the labelled lone photos): along 180 rays from a label in the composite
  result, how far the result stays 16 levels above the photo beyond the light's own clipped
  core.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from starfx.engine.graph.nodes import Node
from starfx.engine.graph.pipeline import Pipeline
from starfx.engine.run.execution import compute_node, run_in_memory
from starfx.engine.run.planning import final_image_node
from starfx.errors import ConfigError
from starfx.pixels import full_scale

RAISE_LEVELS = 16.0  # a pixel the star raises by this many 8-bit levels shows the star
CLIP_FRACTION = 250.0 / 255.0  # a base pixel with a channel this near full scale is clipped
CENTRE_PX = 3.0  # the star's component is the one holding the pixels this near its centre
VISIBLE_REACH = 0.015  # a light is visible with a star of this reach (of W) or more
RAYS = 180  # rays from a label, evenly spread over the full turn
RAY_STEP_PX = 0.5  # the distance between two samples along a ray
CORE_PX = 2  # a light's core: the clipped components this near its label (a square)


def levels(image: np.ndarray) -> np.ndarray:
    """float32 pixel values in 8-bit levels (16-bit / 257, float x 255)."""
    return image.astype(np.float32) * np.float32(255.0 / full_scale(image.dtype))


def raise_levels(image: np.ndarray, base: np.ndarray) -> np.ndarray:
    """D: (H, W), how many 8-bit levels the image lies above the base, at the most raised
    channel."""
    raised = levels(image) - levels(base)
    # channel by channel: numpy is slow over a last axis of length 3
    return np.maximum(np.maximum(raised[:, :, 0], raised[:, :, 1]), raised[:, :, 2])


def clipped(base: np.ndarray) -> np.ndarray:
    """(H, W) bool: a channel of the base at 250/255 of full scale or more.

    Any channel, not all: around a sodium lamp's white core lies a halo whose red and green are
    clipped and whose blue is not; the lamp's own yellow star cannot raise it by 16 levels, and
    with only all-channel clipping bridging, that halo cut the rays off from the centre (the
    brightest lamps of the Oxford pairs measured a reach of 0). The bridge only decides which of
    the star's own raised pixels count: a star rendered alone has no other light to pick up."""
    return np.any(base >= CLIP_FRACTION * full_scale(base.dtype), axis=2)


def reach_px(difference: np.ndarray, clipped_base: np.ndarray, x: float, y: float) -> float:
    """The star's reach in px: the farthest pixel from (x, y) with D >= 16 in the 8-connected
    component(s) of (D >= 16 or base clipped) holding the pixels within 3 px of (x, y); 0 when
    there is none."""
    strong = difference >= RAISE_LEVELS
    return _reach(_components(strong | clipped_base), strong, x, y)


def clipped_components(clipped_base: np.ndarray) -> np.ndarray:
    """(H, W) int32: the 8-connected components of the clipped pixels (``clipped``), numbered
    from 1, 0 where not clipped; computed once per photo for ``ray_reach_px``."""
    return _components(clipped_base)


def core_ids(components: np.ndarray, x: float, y: float) -> np.ndarray:
    """The light's own clipped core: the numbers of the clipped components (of
    ``clipped_components``) with a pixel within ``CORE_PX`` of the label's pixel, the
    (2 CORE_PX + 1)^2 square around (round(x), round(y)) cut at the image's edge."""
    height, width = components.shape
    column, row = int(round(x)), int(round(y))
    window = components[
        max(0, row - CORE_PX) : min(height, row + CORE_PX + 1),
        max(0, column - CORE_PX) : min(width, column + CORE_PX + 1),
    ]
    touching = np.unique(window)
    return touching[touching > 0]


def ray_reach_px(
    difference: np.ndarray,
    components: np.ndarray,
    x: float,
    y: float,
    rays: int = RAYS,
    step_px: float = RAY_STEP_PX,
) -> float:
    """The reach in px of the light labelled at (x, y), along rays in the composite result.

    Ray k leaves (x, y) at the angle 2 pi k / ``rays``. It is sampled every ``step_px`` from
    distance 0 to the image's diagonal, each sample at its nearest pixel (``np.round``),
    samples outside the image left out. A sample is *raised* when D >= 16 (``RAISE_LEVELS``)
    there and the pixel is not in the light's core (``core_ids``). The ray runs on over raised
    and core pixels and stops at the first pixel that is neither; its reach is the distance of
    its last raised sample before that stop (0 with none). The light's reach is its longest
    ray's. So a raised pixel beyond a gap does not count (a ray fading out and in over texture
    does not make the star look longer), and the light's clipped core, which its star cannot
    raise, neither stops a ray nor counts as reach.

    Parameters
    ----------
    difference : (H, W) float array
        D: how many 8-bit levels the result lies above the photo (``raise_levels``).
    components : (H, W) int array
        The photo's clipped components (``clipped_components``).
    x, y : float
        The label, in pixels (x right, y down), inside the image.
    rays : int
        The number of rays, >= 1.
    step_px : float
        The sampling step along a ray in px, > 0.

    Returns
    -------
    float
        The reach in px; divide by the width W for the share the targets use.
    """
    height, width = difference.shape
    core = core_ids(components, x, y)
    angles = 2.0 * np.pi * np.arange(rays) / rays
    cosines, sines = np.cos(angles), np.sin(angles)
    distances = np.arange(0.0, math.hypot(width, height), step_px)
    reach = np.zeros(rays)
    running = np.arange(rays)  # the rays not stopped yet
    begin, size = 0, 64
    # most rays stop within a few px: sample the running rays in blocks of doubling length
    while len(running) and begin < len(distances):
        along = distances[begin : begin + size]
        columns = np.round(x + along[None, :] * cosines[running, None]).astype(np.intp)
        rows = np.round(y + along[None, :] * sines[running, None]).astype(np.intp)
        inside = (columns >= 0) & (columns < width) & (rows >= 0) & (rows < height)
        columns, rows = np.where(inside, columns, 0), np.where(inside, rows, 0)
        in_core = np.isin(components[rows, columns], core) & inside
        raised = (difference[rows, columns] >= RAISE_LEVELS) & ~in_core & inside
        # a sample outside the image neither stops the ray nor counts, as if left out
        stops = inside & ~raised & ~in_core
        before_stop = np.cumsum(stops, axis=1) == 0
        counted = np.where(raised & before_stop, along[None, :], 0.0).max(axis=1)
        reach[running] = np.maximum(reach[running], counted)
        running = running[before_stop[:, -1]]
        begin, size = begin + size, 2 * size
    return float(reach.max(initial=0.0))


def _components(mask: np.ndarray) -> np.ndarray:
    _, labelled = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    return labelled


def _reach(labelled: np.ndarray, strong: np.ndarray, x: float, y: float) -> float:
    height, width = labelled.shape
    r = int(math.ceil(CENTRE_PX))
    top, left = max(0, int(math.floor(y)) - r), max(0, int(math.floor(x)) - r)
    rows, cols = np.mgrid[top : min(height, int(y) + r + 2), left : min(width, int(x) + r + 2)]
    near = (cols - x) ** 2 + (rows - y) ** 2 <= CENTRE_PX**2
    seeds = np.unique(labelled[rows[near], cols[near]])
    seeds = seeds[seeds > 0]
    if not len(seeds):
        return 0.0
    found_rows, found_cols = np.nonzero(np.isin(labelled, seeds) & strong)
    if not len(found_rows):
        return 0.0
    return float(np.sqrt(((found_cols - x) ** 2 + (found_rows - y) ** 2).max()))


def render_node(pipeline: Pipeline) -> Node:
    """The node that draws the stars: the last one of the render stage."""
    renders = [node for node in pipeline.nodes.values() if node.stage == "render"]
    if not renders:
        raise ConfigError(f"{pipeline.path}: no render node to draw the stars with")
    node = renders[-1]
    if "highlights" not in node.inputs:
        raise ConfigError(f"{pipeline.path}: node {node.name!r} has no highlights input")
    return node


def node_inputs(node: Node, images: dict[str, Any], outputs: dict[str, dict]) -> dict[str, Any]:
    return {slot: images.get(source, outputs.get(source)) for slot, source in node.inputs.items()}


def render_alone(
    node: Node, inputs: dict[str, Any], files: dict[str, Any], index: int
) -> np.ndarray:
    """The render node's image with only the ``index``-th star: every input holding records
    (highlights, color, luminance) handed as a copy with that one record."""
    alone = {
        slot: {**value, "records": [value["records"][index]]}
        if isinstance(value, Mapping) and "records" in value
        else value
        for slot, value in inputs.items()
    }
    return compute_node(node, alone, files)["image"]


@dataclass(frozen=True)
class Star:
    x: float
    y: float
    luminance: float | None
    reach: float  # of W, rendered alone
    reach_composite: float  # of W, in the result with every star


def measure_stars(
    pipeline: Pipeline, files: dict[str, Any], base: np.ndarray, match: np.ndarray
) -> tuple[list[Star], list[dict], np.ndarray]:
    """Every star the pipeline places on the pair, the regions its highlights node rejected, and
    the result image."""
    outputs = run_in_memory(pipeline, base, match)
    result = outputs[final_image_node(pipeline)]["image"]
    node = render_node(pipeline)
    highlights = outputs[node.inputs["highlights"]]
    luminance = outputs.get(node.inputs.get("luminance", ""), {}).get("records")
    inputs = node_inputs(node, {"base": base, "match": match}, outputs)
    clipped_base = clipped(base)
    width = base.shape[1]
    composite = raise_levels(result, base) >= RAISE_LEVELS
    composite_components = _components(composite | clipped_base)
    stars = []
    for index, record in enumerate(highlights["records"]):
        x, y = float(record["x"]), float(record["y"])
        alone = raise_levels(render_alone(node, inputs, files, index), base)
        stars.append(
            Star(
                x,
                y,
                float(luminance[index]["luminance"]) if luminance else None,
                reach_px(alone, clipped_base, x, y) / width,
                _reach(composite_components, composite, x, y) / width,
            )
        )
    return stars, list(highlights.get("rejected", [])), result
