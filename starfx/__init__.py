"""starfx: depth-aware star effects for hand-held night stereo pairs."""

__version__ = "0.1.0"


def __getattr__(name: str):
    # `starfx.load` imports the engine (numpy, OpenImageIO) only when first used, so that
    # `import starfx` (for `__version__`, or by a plugin) stays light.
    if name == "load":
        from starfx.api import load

        return load
    raise AttributeError(f"module 'starfx' has no attribute {name!r}")
