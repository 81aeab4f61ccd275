"""Evaluations of the stages against scenes with known truth (``starfx eval NAME``).

They need the ``eval`` extra (scikit-image, scipy): ``pip install "starfx[eval]"``.
"""

import argparse
import importlib

import numpy as np

from starfx.commands import options
from starfx.errors import ConfigError


def add_pipeline_options(parser: argparse.ArgumentParser, pipeline: bool = True) -> None:
    """``-p PIPELINE`` (unless ``pipeline`` is false) and repeatable ``--set NODE.PARAM=VALUE``."""
    if pipeline:
        options.add_pipeline_option(parser)
    options.add_set_option(parser)


def nearest_matches(
    targets: list[tuple[float, float, float]], found: list[tuple[float, float]]
) -> dict[int, int]:
    """Target index -> found index, nearest pairs first: a found point within the target's
    reach (its third value), each target and each found point used at most once."""
    pairs = sorted(
        (float(np.hypot(fx - tx, fy - ty)), target_index, found_index)
        for target_index, (tx, ty, _) in enumerate(targets)
        for found_index, (fx, fy) in enumerate(found)
    )
    matches: dict[int, int] = {}
    used: set[int] = set()
    for distance, target_index, found_index in pairs:
        if (
            distance <= targets[target_index][2]
            and target_index not in matches
            and found_index not in used
        ):
            matches[target_index] = found_index
            used.add(found_index)
    return matches


def require(module_name: str):
    """Import an evaluation-only dependency, or say how to install it."""
    try:
        return importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigError(
            f'starfx eval needs {module_name.split(".")[0]}: pip install "starfx[eval]"'
        ) from error
