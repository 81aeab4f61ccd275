"""The paper's eight stages and the star-texture generator, one module each (``lights``,
``light_sources`` and ``photometric``: the highlights and luminance stages for real photos);
importing this package registers them. ``matching`` and ``rectification`` hold calibration's
algorithms, ``stereo_matching`` those of ``disparity``, ``light_candidates`` and
``light_model`` those of ``light_sources``; the pixel helpers they share with the reports and
the engine are ``starfx.pixels``."""

from starfx.stages import (  # noqa: F401
    calibration,
    color,
    disparity,
    features,
    filtering,
    highlights,
    light_sources,
    lights,
    luminance,
    photometric,
    render,
    texture,
)
