"""Evaluations of the stages against scenes with known truth (``starfx eval NAME``).

They need the ``eval`` extra (scikit-image, scipy): ``pip install "starfx[eval]"``.
"""

import argparse
import importlib

from starfx.errors import ConfigError


def add_pipeline_options(parser: argparse.ArgumentParser, pipeline: bool = True) -> None:
    """``-p PIPELINE`` (unless ``pipeline`` is false) and repeatable ``--set NODE.PARAM=VALUE``."""
    if pipeline:
        parser.add_argument("-p", "--pipeline", default="default", help="YAML path or shipped name")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a param; repeatable",
    )


def require(module_name: str):
    """Import an evaluation-only dependency, or say how to install it."""
    try:
        return importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigError(
            f'starfx eval needs {module_name.split(".")[0]}: pip install "starfx[eval]"'
        ) from error
