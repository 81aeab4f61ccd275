"""Errors a user can cause: each carries a one-line message that names the file and the problem."""


class StarfxError(Exception):
    """A user-facing error; its message is shown as is, without a traceback."""


class ConfigError(StarfxError):
    """A pipeline, command line or setting that cannot be run (exit code 2)."""


class InputError(StarfxError):
    """An input image or pair that cannot be processed (the pair fails, the others go on)."""
