"""The paper's eight stages and the star-texture generator, one module each; importing this
package registers them."""

from starfx.stages import (  # noqa: F401
    calibration,
    color,
    disparity,
    features,
    filtering,
    highlights,
    luminance,
    photometric,
    render,
    texture,
)
