"""Errors a user can cause: each carries a one-line message that names the file and the problem."""

import difflib
import unicodedata
from collections.abc import Iterable

# The command line's exit codes: all pairs ok, a pair failed, a usage or config error.
EXIT_OK, EXIT_PAIR_FAILED, EXIT_USAGE = 0, 1, 2


class StarfxError(Exception):
    """A user-facing error; its message is shown as is, without a traceback, on one line: a
    control character in it (a newline in a file's name) is shown escaped."""

    def __str__(self) -> str:
        return printable(super().__str__())


class ConfigError(StarfxError):
    """A pipeline, command line or setting that cannot be run (exit code 2)."""


class InputError(StarfxError):
    """An input image or pair that cannot be processed (the pair fails, the others go on)."""


class OutputError(StarfxError):
    """A file that cannot be written (a full disk, a read-only folder): the pair it belongs to
    fails; outside a pair's work the run ends with exit code 1."""


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``; did you mean 'X'?`` for the choice closest to a mistyped ``word``, else ''."""
    close = difflib.get_close_matches(word, [str(choice) for choice in choices], n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def one_line(error: BaseException) -> str:
    """A library's error message on one line (some span several), or its type's name."""
    return " ".join(str(error).split()) or type(error).__name__


def printable(text: str) -> str:
    """``text`` with each control character (a newline, a NUL, an escape) written as its Python
    escape, so a name holding one still prints on one line and cannot move the terminal."""
    return "".join(
        repr(character)[1:-1] if unicodedata.category(character) == "Cc" else character
        for character in text
    )
