"""Evaluations of the stages against scenes with known truth (``starfx eval NAME``).

They need the ``eval`` extra (scikit-image, scipy): ``pip install "starfx[eval]"``.
"""

import importlib

from starfx.errors import ConfigError


def require(module_name: str):
    """Import an evaluation-only dependency, or say how to install it."""
    try:
        return importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigError(
            f'starfx eval needs {module_name.split(".")[0]}: pip install "starfx[eval]"'
        ) from error
