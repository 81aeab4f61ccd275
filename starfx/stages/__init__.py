"""The paper's eight stages and the star-texture generator, one module each (``lights`` and
``photometric``: the highlights and luminance stages for real photos); importing this package
registers them. ``matching`` and ``rectification`` hold calibration's algorithms, ``_pixels``
what several stages share."""

from starfx.stages import (  # noqa: F401
    calibration,
    color,
    disparity,
    features,
    filtering,
    highlights,
    lights,
    luminance,
    photometric,
    render,
    texture,
)
