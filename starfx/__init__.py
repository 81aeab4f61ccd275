"""starfx: depth-aware star effects for hand-held night stereo pairs."""

__version__ = "0.1.0"
